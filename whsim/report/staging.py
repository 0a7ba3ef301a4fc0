"""Files of a staging folder: plain writes with fsync, the order log from cached days.

A report folder is filled in a staging folder and committed with one rename
(:mod:`whsim.atomic`); what is written inside it needs no rename of its own.
"""

from __future__ import annotations

import json
import os
import re
import weakref
from collections import OrderedDict
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pandas as pd

if TYPE_CHECKING:
    from whsim.metrics import DayResult, RunResult

__all__ = [
    "cache_orders_csv",
    "carry_replay",
    "csv_rows",
    "orders_log_csv",
    "stage_write",
    "stage_write_csv",
    "sync_files",
]

_SYNC_THREADS = 8


def stage_write(path: Path, data: bytes | str) -> None:
    """Write one file of a staging folder: a plain write; :func:`sync_files` makes it durable.

    A staging folder is invisible until its commit (one rename, see
    :mod:`whsim.atomic`), so a temporary file and a rename per file, and a
    folder fsync per file, buy nothing there; the commit fsyncs the folder
    once. The files' own fsyncs stay (the commit must never publish a file
    whose bytes are not on disk) but come together at the end, in
    :func:`sync_files`.

    Args:
        path: A new file inside a staging folder.
        data: Its content (text is written as UTF-8, no newline translation).
    """
    raw = data.encode("utf-8") if isinstance(data, str) else data
    with open(path, "wb") as fh:
        fh.write(raw)


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def sync_files(folder: Path) -> None:
    """fsync every file directly in ``folder``, several at once; call before its commit.

    Concurrent fsyncs on one file system share journal commits, so a
    folder of fifteen small files syncs in about the time of five serial
    ones: fsync was half of a table-only write.
    """
    from concurrent.futures import ThreadPoolExecutor

    files = [p for p in folder.iterdir() if p.is_file()]
    if len(files) <= 1:
        for p in files:
            _fsync(p)
        return
    with ThreadPoolExecutor(min(_SYNC_THREADS, len(files))) as pool:
        list(pool.map(_fsync, files))


def stage_write_csv(path: Path, df: pd.DataFrame, **to_csv_kwargs: Any) -> None:
    """:func:`stage_write` of ``df.to_csv`` (``"\\n"`` line ends, as ``atomic_write_csv``)."""
    to_csv_kwargs.setdefault("lineterminator", "\n")
    stage_write(path, df.to_csv(None, **to_csv_kwargs))


_DAY_CSV: OrderedDict[int, tuple[Any, str, tuple[str, ...]]] = OrderedDict()
"""``id(day) -> (weak reference to the day, its CSV rows, its column types)``."""
_DAY_CSV_MAX = 64


def orders_log_csv(run: RunResult) -> str:
    """``run.orders_log().to_csv(index=False)``, built from cached per-day chunks.

    ``whsim run`` rewrites the folder after every day, and the order log is
    its largest table: a finished day's rows never change, so each day is
    turned into CSV text once (cached by the day object, a bounded LRU that
    holds the days only weakly: a day's entry goes when the day does) and
    the file is the header plus the days' chunks. When the days' column
    types differ (then ``concat`` would convert a column and change its
    text), the whole log is written by pandas as before.
    """
    from whsim.metrics import ORDER_LOG_COLUMNS

    if not run.days:
        return pd.DataFrame(columns=ORDER_LOG_COLUMNS).to_csv(index=False, lineterminator="\n")
    chunks, kinds = [], set()
    for day in run.days:
        hit = _day_chunk(day)
        chunks.append(hit[1])
        kinds.add(hit[2])
    if len(kinds) != 1:
        return run.orders_log().to_csv(index=False, lineterminator="\n")
    header = ",".join(c.split(":", 1)[0] for c in next(iter(kinds))) + "\n"
    return header + "".join(chunks)


def cache_orders_csv(day: DayResult) -> None:
    """Turn a finished day's order log into its CSV rows now, for :func:`orders_log_csv`.

    ``whsim compare`` calls it as the days arrive, while its workers
    simulate the others, so that its report does not start with all of them.
    """
    _day_chunk(day)


def _day_chunk(day: DayResult) -> tuple[Any, str, tuple[str, ...]]:
    """The day's cache entry: (weak reference, CSV rows, column types); made if missing."""
    hit = _DAY_CSV.get(id(day))
    if hit is None or hit[0]() is not day:
        frame = day.orders
        text = csv_rows(frame)
        if text is None:
            text = frame.to_csv(index=False, header=False, lineterminator="\n")
        hit = (weakref.ref(day), text, tuple(f"{c}:{t}" for c, t in frame.dtypes.items()))
        _DAY_CSV[id(day)] = hit
        weakref.finalize(day, _forget, id(day), hit[0])
        while len(_DAY_CSV) > _DAY_CSV_MAX:
            _DAY_CSV.popitem(last=False)
    _DAY_CSV.move_to_end(id(day))
    return hit


def csv_rows(frame: pd.DataFrame) -> str | None:
    """``frame.to_csv(index=False, header=False, lineterminator="\n")``, faster, or None.

    The order log is the report's largest table (3,000 rows a day), and
    pandas turns each float into a numpy string first. This writes the
    values pandas would hand its :mod:`csv` writer: Python ints and bools,
    each float as ``str`` (its ``repr``: the very text of numpy's
    ``astype(str)``, both being the shortest round-trip digits with the same
    exponent rules; tested on millions of bit patterns), ``""`` for a
    missing float, strings as they are. Rows are one ``%`` format each when
    no string needs quoting, else that :mod:`csv` writer with pandas'
    dialect (``,``, minimal quoting, ``"`` doubled). A frame with another
    column type, or a missing value outside a float64 column, returns None:
    the caller writes it with pandas. Tested equal to pandas.
    """
    import numpy as np

    names = list(frame.columns)
    if not names or len(names) != len(set(names)):
        return None
    columns: list[list[Any]] = []
    quoted = len(names) == 1  # the csv writer quotes a row's only field when it is empty
    for name in names:
        series = frame[name]
        dtype = series.dtype
        if isinstance(dtype, np.dtype) and dtype.kind in "iub":
            columns.append(series.to_numpy().tolist())
        elif isinstance(dtype, np.dtype) and dtype == np.float64:
            values = series.to_numpy()
            cells: list[Any] = values.tolist()
            for i in np.flatnonzero(np.isnan(values)).tolist():
                cells[i] = ""
            columns.append(cells)
        elif pd.api.types.is_string_dtype(dtype) and not series.isna().any():
            cells = series.tolist()
            if not all(type(c) is str for c in cells):
                return None
            quoted = quoted or any(_NEEDS_QUOTES.search(c) for c in set(cells))
            columns.append(cells)
        else:
            return None
    rows = zip(*columns, strict=True)
    if quoted:
        import csv
        import io

        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerows(rows)
        return buf.getvalue()
    line = ",".join(["%s"] * len(columns)) + "\n"
    return "".join([line % row for row in rows])


_NEEDS_QUOTES = re.compile(r'[,"\r\n]')
"""A character that makes the csv writer quote a field (delimiter, quote, line ends)."""


def _forget(key: int, ref: Any) -> None:
    """Drop a collected day's entry (unless its id was already reused by a newer one)."""
    hit = _DAY_CSV.get(key)
    if hit is not None and hit[0] is ref:
        del _DAY_CSV[key]


def carry_replay(run: RunResult, previous: Path | None, out_dir: Path) -> bool:
    """Keep the folder's ``replay.html`` across a rewrite of the same run; True if kept.

    A rewrite replaces the whole folder, and ``whsim replay`` writes its
    page into the folder afterwards; the page stays valid while the folder
    holds the same policy on the same scenario (days already finished never
    change), which is what ``run.json`` of the previous write says.
    """
    if previous is None:
        return False
    page = previous.parent / "replay.html"
    if not page.is_file():
        return False
    try:
        old = json.loads(previous.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    same = old.get("label") == run.label and old.get("scenario") == run.scenario.model_dump(
        mode="json"
    )
    if same:
        stage_write(out_dir / "replay.html", page.read_bytes())
    return same
