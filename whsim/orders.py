"""Orders from data: a site's own order history as the day's arrivals.

A scenario with ``demand.source: PATH`` replays the orders of a file (CSV, or
Parquet when pyarrow is installed) instead of drawing them. The file has a
header row and one order a row:

=============  ==========================================================
column         meaning
=============  ==========================================================
``time``       seconds from the start of the day (a number >= 0), or an ISO
               timestamp (``2026-03-02T07:15:02``); a timestamp's day is its
               date and its time the seconds since that date's midnight
``day``        optional, with numeric times only: the day an order belongs to,
               an integer or an ISO date (default: every order on one day)
``row, col``   the order's cell (integers, row 0 at the top) ...
``location``   ... or a name that ``layout.locations`` maps to a cell
``class``      optional: a label of the order's demand class (reports group
               by it); without it every order is of class ``all``
=============  ==========================================================

Other columns (an order id, a SKU) are ignored. The file's days in order
(dates in date order, integers in numeric order) are simulated days 1, 2, ...;
a day without orders is not in the file, so it is not simulated. Arrivals at
or past the horizon are dropped and counted (:attr:`~whsim.demand.Arrivals.dropped`).

Every bad value is reported at its line, ``orders.csv:7: row, col: is a
blocked cell (shelf or wall), got [0, 3]``, as a
:class:`~whsim.errors.ScenarioError` (the CLI prints it and exits 2). A
Parquet file has no lines: its data row ``k`` is reported as line ``k + 1``,
where it would stand in a CSV export with a header.

The file is user input, so it is bounded: at most
:data:`~whsim.scenario.problems.MAX_ORDER_FILE_BYTES` bytes and
:data:`~whsim.scenario.problems.MAX_ORDER_ROWS` orders.
"""

from __future__ import annotations

import csv
import difflib
import io
import math
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from datetime import date, datetime
from pathlib import Path
from typing import Any

import numpy as np

from whsim.demand import Arrivals
from whsim.errors import ScenarioError, did_you_mean
from whsim.layout import Layout
from whsim.scenario.problems import (
    MAX_ORDER_FILE_BYTES,
    MAX_ORDER_ROWS,
    MAX_SHOWN_CELLS,
    _got,
)

__all__ = [
    "DEFAULT_CLASS",
    "OrderBook",
    "OrderDay",
    "OrderFileError",
    "RawOrders",
    "read_order_rows",
    "read_orders",
]

DEFAULT_CLASS = "all"
"""The class of every order of a file without a ``class`` column."""


class OrderFileError(ScenarioError):
    """An order file that cannot be read: one ``file:line: column: message`` per problem."""


@dataclass(frozen=True)
class OrderDay:
    """One day of an order file, in time order (ties in file order).

    Attributes:
        label: The file's name for the day (``2026-03-02``, ``3``).
        seconds: Arrival times in seconds from the start of the day.
        cells: Each order's cell id.
        classes: Each order's class index (into :attr:`OrderBook.class_names`).
    """

    label: str
    seconds: np.ndarray
    cells: np.ndarray
    classes: np.ndarray


@dataclass(frozen=True)
class OrderBook:
    """An order file's days, checked against a layout.

    Attributes:
        source: The file as messages name it.
        days: The file's days, in day order (simulated day k is ``days[k - 1]``).
        class_names: The classes' labels, sorted.
    """

    source: str
    days: tuple[OrderDay, ...]
    class_names: tuple[str, ...]

    def day_demand(
        self, day: int, horizon: int, step_seconds: float
    ) -> tuple[list[np.ndarray], Arrivals]:
        """Simulated day ``day``'s class cells and arrivals, as :func:`~whsim.demand.day_demand`.

        Times become steps (``seconds / step_seconds``); orders at or past
        ``horizon`` are dropped and counted in ``Arrivals.dropped``. A class's
        cells are the cells its orders of that day arrive at.

        Raises:
            ScenarioError: The file has no day ``day``.
        """
        if not 1 <= day <= len(self.days):
            raise ScenarioError(
                f"{self.source}: has {len(self.days)} day(s) of orders, so there is no day {day}; "
                f"simulate at most {len(self.days)} day(s)"
            )
        d = self.days[day - 1]
        steps = d.seconds / float(step_seconds)
        keep = steps < horizon
        cells, classes = d.cells[keep], d.classes[keep]
        class_cells = [np.unique(cells[classes == k]) for k in range(len(self.class_names))]
        arrivals = Arrivals(steps[keep], cells, classes, dropped=int((~keep).sum()))
        return class_cells, arrivals


@dataclass(frozen=True)
class RawOrders:
    """An order file's rows, read and typed but not placed on a floor.

    Attributes:
        source: The file as messages name it.
        lines: Each order's line in the file.
        day_keys: Each order's day, sortable (an int, or a date's ordinal).
        day_labels: Each order's day as the file names it.
        seconds: Each order's time from the start of its day.
        places: Each order's place: a ``(row, col)`` pair or a location name.
        classes: Each order's class label.
        timestamps: True when ``time`` held ISO timestamps.
    """

    source: str
    lines: list[int]
    day_keys: list[int]
    day_labels: list[str]
    seconds: list[float]
    places: list[tuple[int, int] | str]
    classes: list[str]
    timestamps: bool


class _Problems:
    """Row problems in line order, at most :data:`MAX_SHOWN_CELLS` of them.

    Reading stops once that many are found: a file with a wrong column has a
    problem on every line, and ten say enough.
    """

    def __init__(self, source: str) -> None:
        self.source = source
        self.found: list[tuple[int, str]] = []

    def add(self, line: int, column: str, message: str, value: Any = None) -> None:
        text = message if value is None else _got(message, value)
        self.found.append((line, f"{self.source}:{line}: {column}: {text}"))

    @property
    def full(self) -> bool:
        return len(self.found) >= MAX_SHOWN_CELLS

    def raise_any(self) -> None:
        if self.found:
            lines = [text for _, text in sorted(self.found, key=lambda item: item[0])]
            if self.full:
                lines = lines[:MAX_SHOWN_CELLS]
                lines.append(f"{self.source}: stopped after {MAX_SHOWN_CELLS} problems")
            raise OrderFileError(lines)


# ------------------------------------------------------------- reading
def _csv_rows(path: Path, source: str) -> Iterator[tuple[int, list[str]]]:
    """``(line, cells)`` of each non-blank record; the header first."""
    size = path.stat().st_size
    if size > MAX_ORDER_FILE_BYTES:
        message = f"size must be <= {MAX_ORDER_FILE_BYTES} bytes"
        raise OrderFileError(f"{source}:1: (file): {_got(message, size)}")
    try:
        text = path.read_bytes().decode("utf-8-sig")  # a spreadsheet's BOM is no column name
    except UnicodeDecodeError as exc:
        raise OrderFileError(f"{source}: (file): not UTF-8 text ({exc})") from None
    reader = csv.reader(io.StringIO(text, newline=""))
    try:
        for record in reader:
            if record and "".join(record).strip():  # a blank line holds no order
                yield reader.line_num, record
    except csv.Error as exc:
        raise OrderFileError(f"{source}:{reader.line_num}: (file): not CSV ({exc})") from None


def _parquet_rows(path: Path, source: str) -> Iterator[tuple[int, list[str]]]:
    """A Parquet file's rows as text cells, line ``k + 1`` for data row ``k``."""
    try:
        import pyarrow.parquet as pq
    except ImportError:
        raise OrderFileError(
            f"{source}: (file): reading Parquet needs pyarrow (pip install pyarrow), "
            "or export the orders as CSV"
        ) from None
    size = path.stat().st_size
    if size > MAX_ORDER_FILE_BYTES:
        message = f"size must be <= {MAX_ORDER_FILE_BYTES} bytes"
        raise OrderFileError(f"{source}:1: (file): {_got(message, size)}")
    try:
        meta = pq.ParquetFile(path).metadata
        if meta.num_rows > MAX_ORDER_ROWS:
            message = f"must have <= {MAX_ORDER_ROWS} order rows"
            raise OrderFileError(f"{source}:1: (file): {_got(message, meta.num_rows)}")
        table = pq.read_table(path)
    except OrderFileError:
        raise
    except Exception as exc:  # pyarrow raises its own error types for a corrupt file
        raise OrderFileError(f"{source}: (file): not a Parquet file ({exc})") from None
    columns = table.column_names
    yield 1, list(columns)
    data = table.to_pydict()

    def text(value: Any) -> str:
        if value is None:
            return ""
        return value.isoformat() if isinstance(value, (date, datetime)) else str(value)

    for k in range(table.num_rows):
        yield k + 2, [text(data[c][k]) for c in columns]


def _header(line: int, record: list[str], source: str, locations: bool) -> dict[str, int]:
    """Column positions of the header; what is missing or ambiguous is an error."""
    names = [cell.strip().lower() for cell in record]
    where = f"{source}:{line}: (header)"
    seen: dict[str, int] = {}
    for i, name in enumerate(names):
        if name in seen and name:
            raise OrderFileError(f"{where}: column {name!r} is given twice")
        seen.setdefault(name, i)
    listed = ", ".join(repr(n) for n in names)
    if "time" not in seen:
        hint = did_you_mean("time", names)
        raise OrderFileError(f"{where}: missing column 'time'.{hint} The columns are {listed}")
    has_cell = "row" in seen or "col" in seen
    if has_cell and "location" in seen:
        raise OrderFileError(f"{where}: give either 'location' or 'row' and 'col', not both")
    if has_cell and not ("row" in seen and "col" in seen):
        missing = "col" if "row" in seen else "row"
        raise OrderFileError(f"{where}: missing column {missing!r}; 'row' and 'col' go together")
    if not has_cell and "location" not in seen:
        raise OrderFileError(
            f"{where}: missing the order's place: columns 'row' and 'col', or 'location'. "
            f"The columns are {listed}"
        )
    if "location" in seen and not locations:
        raise OrderFileError(
            f"{where}: the 'location' column needs layout.locations in the scenario "
            "(NAME: [row, col]), or give columns 'row' and 'col'"
        )
    return seen


def _integer(text: str) -> int | None:
    try:
        return int(text)  # the common case, and exact past 2**53
    except ValueError:
        pass
    try:
        value = float(text)  # '3.0' and '3e2' are integers too
    except ValueError:
        return None
    return int(value) if math.isfinite(value) and value.is_integer() else None


def read_order_rows(
    path: str | Path, source: str | None = None, *, locations: bool = True
) -> RawOrders:
    """Read and type an order file's rows (no floor needed: ``fit-demand`` uses this).

    Args:
        path: The CSV or Parquet (``.parquet``, ``.pq``) file.
        source: How messages name the file (default: ``path``).
        locations: Whether a ``location`` column can be resolved (the
            scenario has ``layout.locations``).

    Raises:
        OrderFileError: The file is missing, too large, or has bad rows.
    """
    raw, problems = _read_rows(Path(path), source or str(path), locations)
    problems.raise_any()
    return raw


def _read_rows(path: Path, source: str, locations: bool) -> tuple[RawOrders, _Problems]:
    """The rows that are well typed, and the problems of the others."""
    if not path.is_file():
        raise OrderFileError(f"{source}: no such order file")
    reader = _parquet_rows if path.suffix.lower() in (".parquet", ".pq") else _csv_rows
    rows = reader(path, source)
    first = next(rows, None)
    if first is None:
        raise OrderFileError(
            f"{source}:1: (header): the file is empty; the first line names the columns"
        )
    cols = _header(*first, source, locations)
    problems = _Problems(source)
    out = RawOrders(source, [], [], [], [], [], [], timestamps=False)
    kind: str | None = None  # 'seconds' or 'timestamps', from the first row
    day_kind: str | None = None  # 'int' or 'date', from the first row

    # Positions of the columns read, and the width a row needs to hold them all.
    used = [(n, cols[n]) for n in ("time", "row", "col", "location", "class", "day") if n in cols]
    width = max(i for _, i in used) + 1
    i_time, i_day, i_loc = cols["time"], cols.get("day"), cols.get("location")
    i_row, i_col, i_cls = cols.get("row"), cols.get("col"), cols.get("class")
    days_seen: dict[str, tuple[int, str] | None] = {}  # a day's text repeats on every row

    for line, record in rows:
        if len(out.lines) >= MAX_ORDER_ROWS:
            message = f"must have <= {MAX_ORDER_ROWS} order rows"
            raise OrderFileError(f"{source}:{line}: (file): {message}, got more")
        if problems.full:
            break
        if len(record) < width:
            first = next(n for n, i in used if i >= len(record))
            message = f"is missing (the row has {len(record)} of {len(cols)} columns)"
            problems.add(line, first, message)
            continue
        ok = True
        time_text = record[i_time].strip()
        if kind is None:
            if _number(time_text) is None and _timestamp(time_text) is None:
                # The first good row decides the kind: this one tells nothing.
                message = (
                    "must be seconds from the start of the day (a number >= 0) "
                    "or an ISO timestamp (YYYY-MM-DDTHH:MM:SS)"
                )
                problems.add(line, "time", message, time_text)
                continue
            kind = "seconds" if _number(time_text) is not None else "timestamps"
            if kind == "timestamps" and "day" in cols:
                raise OrderFileError(
                    f"{source}:1: (header): a 'day' column goes with times in seconds; "
                    "timestamps carry their day (their date)"
                )
        if kind == "seconds":
            seconds = _number(time_text)
            if seconds is None or seconds < 0:
                message = "must be seconds from the start of the day (a number >= 0)"
                if _timestamp(time_text) is not None:
                    message += "; earlier rows give seconds, not timestamps"
                problems.add(line, "time", message, time_text)
                ok = False
            day_key, day_label = 1, "1"
            if i_day is not None:
                day_text = record[i_day].strip()
                if day_kind is None:
                    day_kind = "int" if _integer(day_text) is not None else "date"
                if day_text not in days_seen:
                    days_seen[day_text] = _day(day_text, day_kind)
                parsed = days_seen[day_text]
                if parsed is None:
                    what = "an integer" if day_kind == "int" else "an ISO date (YYYY-MM-DD)"
                    problems.add(line, "day", f"must be {what}, as in the first row", day_text)
                    ok = False
                else:
                    day_key, day_label = parsed
        else:
            stamp = _timestamp(time_text)
            if stamp is None:
                message = "must be an ISO timestamp (YYYY-MM-DDTHH:MM:SS), as in the first row"
                problems.add(line, "time", message, time_text)
                ok = False
                seconds, day_key, day_label = 0.0, 0, ""
            else:
                midnight = stamp.replace(hour=0, minute=0, second=0, microsecond=0)
                seconds = (stamp - midnight).total_seconds()
                day_key, day_label = stamp.date().toordinal(), stamp.date().isoformat()

        place: tuple[int, int] | str
        if i_loc is not None:
            place = record[i_loc].strip()
            if not place:
                problems.add(line, "location", "must not be empty")
                ok = False
        else:
            r_text, c_text = record[i_row].strip(), record[i_col].strip()  # type: ignore[index]
            r, c = _integer(r_text), _integer(c_text)
            if r is None or c is None:
                bad, text = ("row", r_text) if r is None else ("col", c_text)
                problems.add(line, bad, "must be an integer", text)
                ok = False
            place = (r or 0, c or 0)
        label = DEFAULT_CLASS
        if i_cls is not None:
            label = record[i_cls].strip()
            if not label:
                problems.add(line, "class", "must not be empty (or leave out the column)")
                ok = False
        if ok:
            out.lines.append(line)
            out.day_keys.append(day_key)
            out.day_labels.append(day_label)
            out.seconds.append(float(seconds))  # type: ignore[arg-type]
            out.places.append(place)
            out.classes.append(label)
    if not out.lines and not problems.found:
        raise OrderFileError(f"{source}: has no orders (only its header); add one order a row")
    raw = RawOrders(
        source,
        out.lines,
        out.day_keys,
        out.day_labels,
        out.seconds,
        out.places,
        out.classes,
        timestamps=kind == "timestamps",
    )
    return raw, problems


def _number(text: str) -> float | None:
    try:
        value = float(text)
    except ValueError:
        return None
    return value if math.isfinite(value) else None


def _timestamp(text: str) -> datetime | None:
    try:
        return datetime.fromisoformat(text)
    except ValueError:
        return None


def _day(text: str, kind: str) -> tuple[int, str] | None:
    if kind == "int":
        value = _integer(text)
        return None if value is None else (value, str(value))
    try:
        day = date.fromisoformat(text)
    except ValueError:
        return None
    return day.toordinal(), day.isoformat()


# ------------------------------------------------------------ placing
def read_orders(
    path: str | Path,
    layout: Layout,
    locations: Mapping[str, Sequence[int]] | None = None,
    source: str | None = None,
) -> OrderBook:
    """Read an order file and place its orders on ``layout``.

    Args:
        path: The CSV or Parquet file.
        layout: The floor; each order's cell must be a free cell that is not an entrance.
        locations: ``layout.locations`` of the scenario (NAME -> [row, col]).
        source: How messages name the file (default: ``path``).

    Raises:
        OrderFileError: One line per bad row (the first :data:`MAX_SHOWN_CELLS`).
    """
    raw, problems = _read_rows(Path(path), source or str(path), bool(locations))
    names = dict(locations or {})
    rows, cols = layout.free.shape
    cells = np.empty(len(raw.lines), dtype=np.int64)
    placed: dict[tuple[int, int] | str, tuple[int, tuple[str, str, Any] | None]] = {}
    for i, (line, place) in enumerate(zip(raw.lines, raw.places, strict=True)):
        if problems.full:
            break
        hit = placed.get(place)
        if hit is None:  # a site has far fewer bins than orders: place each once
            hit = placed[place] = _place(place, names, layout, rows, cols)
        cell, problem = hit
        if problem is not None:
            problems.add(line, *problem)
            continue
        cells[i] = cell
    problems.raise_any()

    class_names = tuple(sorted(set(raw.classes)))
    class_index = {name: k for k, name in enumerate(class_names)}
    keys = np.asarray(raw.day_keys, dtype=np.int64)
    seconds = np.asarray(raw.seconds, dtype=float)
    classes = np.array([class_index[c] for c in raw.classes], dtype=np.int64)
    days = []
    for key in np.unique(keys):  # sorted: day order
        mine = np.flatnonzero(keys == key)
        # Stable: orders at the same second arrive in file order.
        order = mine[np.argsort(seconds[mine], kind="stable")]
        days.append(
            OrderDay(raw.day_labels[int(mine[0])], seconds[order], cells[order], classes[order])
        )
    return OrderBook(raw.source, tuple(days), class_names)


def _place(
    place: tuple[int, int] | str,
    names: Mapping[str, Sequence[int]],
    layout: Layout,
    rows: int,
    cols: int,
) -> tuple[int, tuple[str, str, Any] | None]:
    """An order's cell id, or -1 and its problem ``(column, message, value)``."""
    if isinstance(place, str):
        if place not in names:
            match = difflib.get_close_matches(place, list(names), n=1, cutoff=0.5)
            hint = f" (did you mean {match[0]!r}?)" if match else ""
            return -1, ("location", f"is not a name in layout.locations{hint}", place)
        r, c = (int(v) for v in names[place])
        column, value = "location", place
    else:
        r, c = place
        column, value = "row, col", [r, c]
    message = _cell_problem(layout, rows, cols, r, c)
    if message is not None:
        return -1, (column, message, value)
    return layout.cell_at(r, c), None


def _cell_problem(layout: Layout, rows: int, cols: int, r: int, c: int) -> str | None:
    """Why ``(r, c)`` cannot receive an order, or None."""
    if not (0 <= r < rows and 0 <= c < cols):
        return f"is outside the {rows} x {cols} grid (rows 0-{rows - 1}, columns 0-{cols - 1})"
    if not layout.free[r, c]:
        return "is a blocked cell (shelf or wall)"
    if layout.is_entrance[layout.cell_at(r, c)]:
        return "is an entrance; orders arrive at storage cells"
    return None
