"""The report's tables, as pandas frames.

:func:`seed_table` is the layout of the seed's result tables ("Distance
Travelled, No Swap", "Orders Fulfilled, No Swap"): one row per day, one
column per robot, a ``Total`` column and an ``Average`` row. ``distance.csv``
and ``orders.csv`` are these frames written with :data:`SEED_FLOAT_FORMAT`.
"""

from __future__ import annotations

import contextlib
import math
import weakref
from collections import OrderedDict
from collections.abc import Iterator
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import pandas as pd
from scipy.special import stdtrit  # the t quantile (scipy.stats.t.ppf, without its import)

from whsim.metrics import SUMMARY_COLUMNS

if TYPE_CHECKING:
    from whsim.metrics import RunResult

__all__ = [
    "SEED_FLOAT_FORMAT",
    "SEED_TABLE_TITLES",
    "column_label",
    "labelled",
    "paired_difference",
    "seed_table",
    "seed_table_csv",
    "summaries_once",
    "summary_frame",
]

SEED_FLOAT_FORMAT = "%.1f"
"""How seed-table values are written: ``21866.0`` for a day, ``21430.4`` for the average."""

SEED_TABLE_TITLES = {"distance": "Distance Travelled", "fulfilled": "Orders Fulfilled"}
"""The seed's caption of each :func:`seed_table`."""

SeedWhat = Literal["distance", "fulfilled"]

COLUMN_LABELS = {
    "day": "Day",
    "orders_arrived": "Orders arrived",
    "orders_fulfilled": "Orders fulfilled",
    "orders_lost": "Orders lost",
    "orders_waiting_end": "Waiting at end",
    "orders_carried_end": "Carried at end",
    "distance_total": "Distance (moves)",
    "wait_mean": "Wait, mean (steps)",
    "wait_p95": "Wait, p95 (steps)",
    "lead_time_mean": "Lead time, mean (steps)",
    "utilisation": "Utilisation",
    "blocked_steps": "Blocked steps",
    "stalls": "Stalls",
    "ticks": "Fleet ticks",
    "orders_bound": "Upper bound on orders",
    "frozen_end": "Robots frozen at end",
    "throughput_min_hour": "Orders in worst hour",
    "wall_seconds": "Wall time (s)",
    "decision_seconds": "Decision time (s)",
    "decision_ms_per_tick": "Decision time per tick (ms)",
}
"""Human labels of the normative column names, for the rendered reports only.

The CSV files keep the normative names (``orders_fulfilled``): scripts and
the golden tables read those; people read the labels.
"""


def column_label(name: str) -> str:
    """The report label of a column: :data:`COLUMN_LABELS`, else ``snake_case`` spelt out."""
    if name in COLUMN_LABELS:
        return COLUMN_LABELS[name]
    text = str(name).replace("_", " ").strip()
    return text[:1].upper() + text[1:]


def labelled(df: pd.DataFrame) -> pd.DataFrame:
    """``df`` with :func:`column_label` headers (a copy; values unchanged)."""
    return df.rename(columns={c: column_label(str(c)) for c in df.columns})


def seed_table(run: RunResult, what: SeedWhat) -> pd.DataFrame:
    """A per-robot counter in the seed's table layout.

    Args:
        run: The run to tabulate.
        what: ``"distance"`` (moves made) or ``"fulfilled"`` (orders dropped off).

    Returns:
        Columns ``Day, Robot 1, ..., Robot R, Total``; rows ``Day 1`` ..
        ``Day N`` (the finished days' numbers) then ``Average`` (the column
        means over those days). Values are floats so that a ``float_format``
        applies to every cell. A run with no finished day gives the header
        only (an average of nothing is not a number worth printing).

    Raises:
        ValueError: ``what`` is not one of the two counters.
    """
    if what not in SEED_TABLE_TITLES:
        raise ValueError(f"seed_table: what must be 'distance' or 'fulfilled', got {what!r}")
    robots = [f"Robot {i + 1}" for i in range(run.robots)]
    if run.days:
        per_robot = run.per_robot(what).astype(float)
    else:
        per_robot = pd.DataFrame(columns=robots, dtype=float)
    per_robot["Total"] = per_robot.sum(axis=1)
    if len(per_robot):
        per_robot.loc["Average"] = per_robot.mean(axis=0)
    return per_robot.rename_axis("Day").reset_index()


def seed_table_csv(run: RunResult, what: SeedWhat) -> str:
    """:func:`seed_table` as the text of ``distance.csv`` / ``orders.csv``."""
    return seed_table(run, what).to_csv(
        index=False, float_format=SEED_FLOAT_FORMAT, lineterminator="\n"
    )


def summary_frame(run: RunResult) -> pd.DataFrame:
    """One row per finished day (``summary.csv``).

    Columns start with :data:`whsim.metrics.SUMMARY_COLUMNS` in that order;
    extra columns (stalls, ticks, policy figures) follow in the order the
    days report them. Inside :func:`summaries_once`, each run's frame is
    computed once and a copy returned.
    """
    if _SUMMARIES is not None:
        hit = _SUMMARIES.get(id(run))
        if hit is None:
            hit = _SUMMARIES[id(run)] = (run, _summary_frame(run))
        return hit[1].copy()
    return _summary_frame(run)


def _summary_frame(run: RunResult) -> pd.DataFrame:
    # run.summary(), from each day's row kept between writes (see _day_row).
    df = pd.DataFrame([dict(_day_row(d)) for d in run.days])
    if df.empty:
        df = pd.DataFrame(columns=SUMMARY_COLUMNS)
    extra = [c for c in df.columns if c not in SUMMARY_COLUMNS]
    return df.reindex(columns=[*SUMMARY_COLUMNS, *extra])


_DAY_ROWS: OrderedDict[int, tuple[Any, dict[str, Any]]] = OrderedDict()
"""``id(day) -> (weak reference to the day, its summary row)``, a bounded LRU."""
_DAY_ROWS_MAX = 1024


def _day_row(day: Any) -> dict[str, Any]:
    """``day.summary()``, computed once per finished day.

    ``whsim run`` rewrites its folder as the days finish, and each write
    asks every day so far for its row; a finished day's row never changes.
    The entry holds the day weakly and goes when the day does.
    """
    key = id(day)
    hit = _DAY_ROWS.get(key)
    if hit is None or hit[0]() is not day:
        ref = weakref.ref(day)
        hit = _DAY_ROWS[key] = (ref, day.summary())
        weakref.finalize(day, _forget_row, key, ref)
        while len(_DAY_ROWS) > _DAY_ROWS_MAX:
            _DAY_ROWS.popitem(last=False)
    _DAY_ROWS.move_to_end(key)
    return hit[1]


def _forget_row(key: int, ref: Any) -> None:
    """Drop a collected day's row (unless its id was already reused by a newer day)."""
    hit = _DAY_ROWS.get(key)
    if hit is not None and hit[0] is ref:
        del _DAY_ROWS[key]


_SUMMARIES: dict[int, tuple[RunResult, pd.DataFrame]] | None = None
"""``id(run) -> (run, its summary frame)`` while :func:`summaries_once` is active
(the run is held, so its id is not reused meanwhile)."""


@contextlib.contextmanager
def summaries_once() -> Iterator[None]:
    """Within: :func:`summary_frame` computes each run's summary once.

    A comparison asks for each run's summary a dozen times (its own tables,
    the totals, every paired difference with the baseline, the day totals),
    and each asks every day for its row: a fifth of writing the report. The
    runs must not change meanwhile, which holds while one report is written.
    Nested uses share the outer one's frames.
    """
    global _SUMMARIES
    if _SUMMARIES is not None:
        yield
        return
    _SUMMARIES = {}
    try:
        yield
    finally:
        _SUMMARIES = None


def paired_difference(
    a: RunResult, b: RunResult, column: str, *, confidence: float = 0.95
) -> dict[str, Any]:
    """Per-day differences ``b - a`` of a summary column, with a t-interval.

    Days are matched by day number, so with common random numbers (day k of
    every policy sees the same arrivals) the differences are paired and their
    spread excludes the day-to-day variation of demand.

    Args:
        a: The baseline run.
        b: The run compared with it.
        column: A :func:`summary_frame` column, e.g. ``"orders_fulfilled"``.
        confidence: Coverage of the interval.

    Returns:
        ``column``, ``days`` (the matched day numbers), ``differences`` (one
        per matched day), ``n``, ``mean``, ``std`` (sample, ``ddof=1``),
        ``ci_low``, ``ci_high`` (Student-t interval of the mean),
        ``confidence``, and the two runs' means over the matched days
        ``mean_a`` and ``mean_b``. With ``n == 1`` std and the interval are
        NaN; with ``n == 0`` every number is NaN.

    Raises:
        KeyError: ``column`` is not a summary column of both runs.
    """
    sa = _day_series(a, column)
    sb = _day_series(b, column)
    days = sorted(set(sa.index) & set(sb.index))
    diff = (sb.loc[days] - sa.loc[days]).to_numpy(dtype=float)
    n = len(diff)
    nan = float("nan")
    mean = float(diff.mean()) if n else nan
    std = float(diff.std(ddof=1)) if n > 1 else nan
    if n > 1:
        half = float(stdtrit(n - 1, 0.5 + confidence / 2)) * std / math.sqrt(n)
        low, high = mean - half, mean + half
    else:
        low = high = nan
    return {
        "column": column,
        "days": [int(d) for d in days],
        "differences": diff.tolist(),
        "n": n,
        "mean": mean,
        "std": std,
        "ci_low": low,
        "ci_high": high,
        "confidence": confidence,
        "mean_a": float(sa.loc[days].mean()) if n else nan,
        "mean_b": float(sb.loc[days].mean()) if n else nan,
    }


def _day_series(run: RunResult, column: str) -> pd.Series:
    df = summary_frame(run)
    if column not in df.columns:
        raise KeyError(
            f"{column!r} is not a summary column of run {run.label!r}; "
            f"choose one of {', '.join(map(str, df.columns))}"
        )
    return pd.Series(df[column].to_numpy(dtype=float), index=df["day"].to_numpy(dtype=np.int64))
