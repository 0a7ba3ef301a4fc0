"""What a day produced: per-robot counters, the order log, and system figures.

:class:`DayResult` is built from the world at the end of a day and is plain
data (numpy arrays and a pandas DataFrame), so it pickles across processes
and feeds the report writers. :class:`RunResult` collects the days of one
policy on one scenario.

Gridlock figures (issue 12): :func:`frozen_robots` finds the robots with work
that stood still through the last ``gridlock_window`` steps of a day, and
:func:`hourly_fulfilled` counts the orders fulfilled in each whole hour; the
summary row ends with :data:`GRIDLOCK_COLUMNS` built from them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from whsim.world import NO_ORDER

if TYPE_CHECKING:
    from whsim.scenario import Scenario
    from whsim.world import World

__all__ = [
    "DEFAULT_GRIDLOCK_WINDOW",
    "GRIDLOCK_COLUMNS",
    "ORDER_LOG_COLUMNS",
    "SUMMARY_COLUMNS",
    "DayResult",
    "RunResult",
    "frozen_robots",
    "gridlock_window",
    "hourly_fulfilled",
]

SUMMARY_COLUMNS = [
    "day",
    "orders_arrived",
    "orders_fulfilled",
    "orders_lost",
    "orders_waiting_end",
    "orders_carried_end",
    "distance_total",
    "wait_mean",
    "wait_p95",
    "lead_time_mean",
    "utilisation",
    "blocked_steps",
]
"""Columns of ``summary.csv``, in order. Later features add columns, never rename."""

GRIDLOCK_COLUMNS = ["frozen_end", "throughput_min_hour"]
"""The last columns of a day's summary row, after ``stalls``, ``ticks`` and ``extra``.

``frozen_end``: robots frozen at the end of the day (:func:`frozen_robots`).
``throughput_min_hour``: orders fulfilled in the day's worst whole hour
(:func:`hourly_fulfilled`; the whole day's count when the day is shorter
than an hour). They come after every older column so that adding them
appended to ``summary.csv`` and left each older column where it was.
"""

DEFAULT_GRIDLOCK_WINDOW = 300
"""Steps of the scenario field ``gridlock_window`` when a scenario does not set it."""

ORDER_LOG_COLUMNS = [
    "day",
    "id",
    "cell",
    "row",
    "col",
    "class",
    "arrival",
    "pickup",
    "dropoff",
    "robot",
    "lost",
]
"""Columns of the per-order log (``orders_log.csv``)."""


@dataclass
class DayResult:
    """The outcome of one simulated day.

    Per-robot arrays have one entry per robot (robot ``i`` is "Robot i+1" in
    the tables). Per-cell arrays are indexed by the layout's cell ids.

    Attributes:
        day: 1-based day number (day k uses seed child k).
        horizon: Steps simulated.
        distance: Moves made by each robot (both legs of each trip).
        fulfilled: Orders each robot dropped off at an entrance.
        pickups: Orders each robot picked up.
        idle_steps: Steps each robot had neither an order assigned nor a load.
        blocked_steps: Steps each robot asked to move and could not.
        stalls: Times each robot was blocked ``patience`` steps in a row.
        orders: One row per arrival (columns :data:`ORDER_LOG_COLUMNS`);
            times are in steps, ``NaN`` where the event did not happen;
            ``robot`` is the 1-based robot that picked it up, 0 if none.
        arrivals_by_cell: Orders that arrived at each cell (lost ones included).
        visits: ``(robots, cells)`` count of moves of each robot into each cell.
        ticks: Fleet ticks actually computed (the rest were skipped as idle).
        decision_seconds: Wall time spent in the dispatcher and navigator;
            for the ticks the compiled fleet loop computes
            (``timing_extra["ticks_compiled"]``, :mod:`policies.fleet_loop`),
            the loop's whole time, its moves included (they cannot be
            timed apart there).
        wall_seconds: Wall time of the whole day.
        extra: Policy- or feature-specific figures that replay exactly (added
            to the summary row, e.g. the day's order bound).
        timing_extra: Machine-dependent figures (added to the timings row,
            e.g. a MILP's solve latency).
        traces: Named per-event tables of the day (e.g. ``latency_trace``);
            a run folder gets one ``<name>.csv`` per name, all days stacked.
        blocked_by_cell: Per cell: blocked steps of the robots standing there
            (the congestion heatmap). Empty when the driver did not record it.
        last_moved: Per robot: time stamp of its last move (``t + 1`` of the
            tick it moved in; 0 if it never moved).
        frozen_robots: 1-based ids (as in the tables) of the robots frozen at
            the end of the day (:func:`frozen_robots`), ascending.
        frozen_cells: ``(len(frozen_robots), 2)`` ``(row, col)`` where each
            frozen robot stood at the end of the day.
        hourly_fulfilled: Orders fulfilled in each whole hour of the day
            (:func:`hourly_fulfilled`). Empty when the driver did not record it.
        robot_counters: ``(len(robot_counter_names), robots)`` per-robot
            counters of the operations features in use (:mod:`whsim.operations`),
            appended to ``robots.csv``; empty without them.
        robot_counter_names: The column name of each row of ``robot_counters``
            (``charging_steps``, ``failures``, ...).
    """

    day: int
    horizon: int
    distance: np.ndarray
    fulfilled: np.ndarray
    pickups: np.ndarray
    idle_steps: np.ndarray
    blocked_steps: np.ndarray
    stalls: np.ndarray
    orders: pd.DataFrame
    arrivals_by_cell: np.ndarray
    visits: np.ndarray
    ticks: int = 0
    decision_seconds: float = 0.0
    wall_seconds: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)
    timing_extra: dict[str, Any] = field(default_factory=dict)
    traces: dict[str, pd.DataFrame] = field(default_factory=dict)
    # Gridlock figures; the defaults keep hand-built results (tests, older
    # pickles) valid: nobody frozen, hours not recorded.
    blocked_by_cell: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    last_moved: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    frozen_robots: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    frozen_cells: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), dtype=np.int64))
    hourly_fulfilled: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    robot_counters: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), dtype=np.int64))
    robot_counter_names: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype="<U32"))

    @property
    def robots(self) -> int:
        """Number of robots in the fleet."""
        return len(self.distance)

    @property
    def frozen_end(self) -> int:
        """Robots frozen at the end of the day (the ``frozen_end`` column)."""
        return len(self.frozen_robots)

    @property
    def throughput_min_hour(self) -> int | float:
        """Orders fulfilled in the worst whole hour; NaN when the hours were not recorded."""
        h = self.hourly_fulfilled
        return int(h.min()) if len(h) else float("nan")

    def throughput_collapse(self) -> tuple[int, int, int] | None:
        """``(last, best, best_hour)`` when the last whole hour fulfilled under half the best.

        ``best_hour`` is 1-based. None when the day has fewer than two whole
        hours (a lone hour is its own best) or the last hour kept up.
        """
        h = self.hourly_fulfilled
        if len(h) < 2:
            return None
        last, best = int(h[-1]), int(h.max())
        if 2 * last >= best:
            return None
        return last, best, int(np.argmax(h)) + 1

    def order_counts(self) -> dict[str, int]:
        """Arrived, fulfilled, lost, waiting and carried at the end of the day.

        Conservation: ``arrived == fulfilled + carried + waiting + lost``.
        """
        o = self.orders
        lost = o["lost"].to_numpy(bool)
        # numpy on the columns: pandas' notna per call costs more than the counts.
        picked = ~np.isnan(o["pickup"].to_numpy(float))
        dropped = ~np.isnan(o["dropoff"].to_numpy(float))
        return {
            "arrived": len(o),
            "fulfilled": int(dropped.sum()),
            "lost": int(lost.sum()),
            "waiting": int((~lost & ~picked).sum()),
            "carried": int((picked & ~dropped).sum()),
        }

    def summary(self) -> dict[str, Any]:
        """The day's row of ``summary.csv`` (see :data:`SUMMARY_COLUMNS`)."""
        c = self.order_counts()
        o = self.orders
        arrival = o["arrival"].to_numpy(float)
        wait = o["pickup"].to_numpy(float) - arrival
        wait = wait[~np.isnan(wait)]
        lead = o["dropoff"].to_numpy(float) - arrival
        lead = lead[~np.isnan(lead)]
        robot_steps = self.robots * self.horizon
        row: dict[str, Any] = {
            "day": self.day,
            "orders_arrived": c["arrived"],
            "orders_fulfilled": c["fulfilled"],
            "orders_lost": c["lost"],
            "orders_waiting_end": c["waiting"],
            "orders_carried_end": c["carried"],
            "distance_total": int(self.distance.sum()),
            "wait_mean": float(wait.mean()) if len(wait) else float("nan"),
            "wait_p95": float(np.percentile(wait, 95)) if len(wait) else float("nan"),
            "lead_time_mean": float(lead.mean()) if len(lead) else float("nan"),
            "utilisation": 1.0 - float(self.idle_steps.sum()) / robot_steps,
            "blocked_steps": int(self.blocked_steps.sum()),
            "stalls": int(self.stalls.sum()),
            "ticks": self.ticks,
        }
        row.update(self.extra)
        # Last, after the extra figures: columns are only ever appended (GRIDLOCK_COLUMNS).
        row["frozen_end"] = self.frozen_end
        row["throughput_min_hour"] = self.throughput_min_hour
        return row

    def timing(self) -> dict[str, Any]:
        """Wall-clock figures of the day (machine-dependent, so not in the summary)."""
        return {
            "day": self.day,
            "ticks": self.ticks,
            "wall_seconds": self.wall_seconds,
            "decision_seconds": self.decision_seconds,
            "decision_ms_per_tick": (
                1000.0 * self.decision_seconds / self.ticks if self.ticks else 0.0
            ),
            **self.timing_extra,
        }


@dataclass
class RunResult:
    """The days one policy ran on one scenario.

    Attributes:
        scenario: The resolved scenario the days ran on.
        label: The policy label (dispatcher spec, plus ``+navigator`` when not
            the default); also the run folder's name.
        dispatcher: The dispatcher spec string.
        navigator: The navigator spec string.
        days: One :class:`DayResult` per finished day, in day order.
        complete: False when the run was interrupted before its last day.
    """

    scenario: Scenario
    label: str
    dispatcher: str
    navigator: str
    days: list[DayResult] = field(default_factory=list)
    complete: bool = True

    @property
    def robots(self) -> int:
        """Fleet size."""
        return self.scenario.fleet.robots

    def summary(self) -> pd.DataFrame:
        """One row per day (``summary.csv``)."""
        rows = [d.summary() for d in self.days]
        df = pd.DataFrame(rows)
        if df.empty:
            df = pd.DataFrame(columns=SUMMARY_COLUMNS)
        return df

    def robots_frame(self) -> pd.DataFrame:
        """One row per robot per day (``robots.csv``): every per-robot counter."""
        rows = []
        for d in self.days:
            for i in range(d.robots):
                rows.append(
                    {
                        "day": d.day,
                        "robot": i + 1,
                        "distance": int(d.distance[i]),
                        "orders_fulfilled": int(d.fulfilled[i]),
                        "pickups": int(d.pickups[i]),
                        "idle_steps": int(d.idle_steps[i]),
                        "blocked_steps": int(d.blocked_steps[i]),
                        "stalls": int(d.stalls[i]),
                        # Operations counters, only for the features a scenario uses.
                        **{
                            str(k): int(v[i])
                            for k, v in zip(d.robot_counter_names, d.robot_counters, strict=True)
                        },
                    }
                )
        return pd.DataFrame(rows)

    def traces(self) -> dict[str, pd.DataFrame]:
        """Each named trace of the days, stacked with a ``day`` column first."""
        names = sorted({name for d in self.days for name in d.traces})
        out = {}
        for name in names:
            parts = [
                d.traces[name].assign(day=d.day)[["day", *d.traces[name].columns]]
                for d in self.days
                if name in d.traces
            ]
            out[name] = pd.concat(parts, ignore_index=True)
        return out

    def timings(self) -> pd.DataFrame:
        """One row per day of wall-clock figures (``timings.csv``; not reproducible)."""
        return pd.DataFrame([d.timing() for d in self.days])

    def per_robot(self, what: str) -> pd.DataFrame:
        """A ``days x robots`` frame of a per-robot counter (e.g. ``"distance"``).

        Rows are labelled ``Day k``, columns ``Robot 1..R``; no totals.
        """
        data = np.array([getattr(d, what) for d in self.days]).reshape(len(self.days), -1)
        return pd.DataFrame(
            data,
            index=[f"Day {d.day}" for d in self.days],
            columns=[f"Robot {i + 1}" for i in range(data.shape[1])],
        )

    def orders_log(self) -> pd.DataFrame:
        """All days' order logs stacked (columns :data:`ORDER_LOG_COLUMNS`)."""
        if not self.days:
            return pd.DataFrame(columns=ORDER_LOG_COLUMNS)
        return pd.concat([d.orders for d in self.days], ignore_index=True)

    def throughput_frame(self) -> pd.DataFrame:
        """Orders fulfilled per whole hour (``throughput.csv``): ``day, hour, fulfilled``.

        ``hour`` is 1-based; a day shorter than an hour has one row, the whole
        day (see :func:`hourly_fulfilled`). Days that did not record their
        hours have no rows.
        """
        rows = [
            {"day": d.day, "hour": h + 1, "fulfilled": int(n)}
            for d in self.days
            for h, n in enumerate(d.hourly_fulfilled)
        ]
        return pd.DataFrame(rows, columns=["day", "hour", "fulfilled"])

    def frozen_frame(self) -> pd.DataFrame:
        """One row per robot frozen at the end of a day (``frozen.csv``).

        Columns ``day, robot, row, col, last_moved``: the 1-based robot, the
        cell it stood on at the end of the day, and the time stamp of its
        last move (0: it never moved).
        """
        rows = []
        for d in self.days:
            for k, robot in enumerate(d.frozen_robots.tolist()):
                moved = d.last_moved[robot - 1] if len(d.last_moved) >= robot else 0
                rows.append(
                    {
                        "day": d.day,
                        "robot": int(robot),
                        "row": int(d.frozen_cells[k, 0]),
                        "col": int(d.frozen_cells[k, 1]),
                        "last_moved": int(moved),
                    }
                )
        return pd.DataFrame(rows, columns=["day", "robot", "row", "col", "last_moved"])


# ------------------------------------------------------------------ gridlock
def gridlock_window(scenario: Any, horizon: int) -> int:
    """The steps a working robot must stand still to count as frozen on a day.

    The scenario's ``gridlock_window`` (:data:`DEFAULT_GRIDLOCK_WINDOW` when it
    has none), cut to ``horizon``: on a day shorter than the window, frozen
    means "did not move all day".
    """
    window = int(getattr(scenario, "gridlock_window", DEFAULT_GRIDLOCK_WINDOW))
    return max(1, min(window, int(horizon)))


def frozen_robots(world: World, end: int, window: int) -> np.ndarray:
    """Robots with work that made no progress in the last ``window`` steps before ``end``.

    A robot is frozen when all of these hold:

    * it carries an order or has one assigned at ``end`` (an idle robot
      standing still is not stuck);
    * it did not move in the ticks ``end - w .. end - 1``, with
      ``w = min(window, end)``: its last move is stamped ``<= end - w``
      (a tick ``t`` stamps ``t + 1``; 0 means never). Robots with work never
      sleep through skipped idle stretches, so the stamp is exact for them;
    * it did not pick an order up or drop one off in that window either: a
      robot may pick up an order that arrived under it without moving, and a
      pick-station dwell (the robot held by the arm) ends in a drop-off, so a
      robot that dwelt during the window is busy by rule, not stuck;
    * it is not dwelling at a pick station now (``dwell_left > 0``).

    Args:
        world: The world at ``end``.
        end: Time stamp of the end of the last tick computed (the horizon at
            the end of a day).
        window: The scenario's ``gridlock_window`` (steps, >= 1).

    Returns:
        0-based ids of the frozen robots, ascending.
    """
    if end <= 0:
        return np.zeros(0, dtype=np.int64)  # no tick yet: nobody had a chance to move
    view = world.view
    since = end - min(int(window), int(end))
    has_work = (view.robot_load != NO_ORDER) | (view.robot_order != NO_ORDER)
    still = world.last_moved <= since
    candidates = has_work & still & (view.dwell_left == 0)
    if not np.count_nonzero(candidates):
        return np.zeros(0, dtype=np.int64)
    # Latest pickup or drop-off stamp of each robot (orders record who picked them up).
    table = world.order_table()
    robot = table["robot"]
    last_event = np.zeros(world.n_robots)
    for stamps in (table["pickup"], table["dropoff"]):
        done = (robot >= 0) & ~np.isnan(stamps)
        np.maximum.at(last_event, robot[done], stamps[done])
    return np.flatnonzero(candidates & (last_event <= since)).astype(np.int64)


def hourly_fulfilled(dropoff: np.ndarray, horizon: int, step_seconds: float) -> np.ndarray:
    """Orders fulfilled in each whole hour of a day.

    An hour is ``3600 / step_seconds`` steps; hour ``k`` (0-based) holds the
    ticks ``t`` with ``k <= t * step_seconds / 3600 < k + 1``, and a drop-off
    stamped ``t + 1`` counts in the hour of its tick ``t``. The last, partial
    hour of the day is left out (its count would look like a collapse). A day
    shorter than one hour gives a single entry, the whole day's count, so the
    worst hour of such a day is the day itself.

    Args:
        dropoff: Drop-off time stamps of the day's orders (NaN: not fulfilled).
        horizon: Steps of the day.
        step_seconds: Seconds per step.

    Returns:
        One count per whole hour (int64), at least one entry.
    """
    t = np.asarray(dropoff, dtype=float)
    t = t[~np.isnan(t)]
    hours_per_step = float(step_seconds) / 3600.0
    # The small slack keeps exact hour boundaries exact under float rounding
    # (e.g. 36,000 steps of 0.1 s are 1.0 hours, not 0.9999...).
    whole = math.floor(int(horizon) * hours_per_step + 1e-9)
    if whole == 0:
        return np.array([len(t)], dtype=np.int64)
    hour = np.floor((t - 1.0) * hours_per_step + 1e-9).astype(np.int64)
    return np.bincount(hour[(hour >= 0) & (hour < whole)], minlength=whole).astype(np.int64)
