"""What a day produced: per-robot counters, the order log, and system figures.

:class:`DayResult` is built from the world at the end of a day and is plain
data (numpy arrays and a pandas DataFrame), so it pickles across processes
and feeds the report writers. :class:`RunResult` collects the days of one
policy on one scenario.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

if TYPE_CHECKING:
    from whsim.scenario import Scenario

__all__ = ["ORDER_LOG_COLUMNS", "SUMMARY_COLUMNS", "DayResult", "RunResult"]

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
        decision_seconds: Wall time spent in the dispatcher and navigator.
        wall_seconds: Wall time of the whole day.
        extra: Policy- or feature-specific figures that replay exactly (added
            to the summary row, e.g. the day's order bound).
        timing_extra: Machine-dependent figures (added to the timings row,
            e.g. a MILP's solve latency).
        traces: Named per-event tables of the day (e.g. ``latency_trace``);
            a run folder gets one ``<name>.csv`` per name, all days stacked.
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

    @property
    def robots(self) -> int:
        """Number of robots in the fleet."""
        return len(self.distance)

    def order_counts(self) -> dict[str, int]:
        """Arrived, fulfilled, lost, waiting and carried at the end of the day.

        Conservation: ``arrived == fulfilled + carried + waiting + lost``.
        """
        o = self.orders
        lost = o["lost"].to_numpy(bool)
        picked = o["pickup"].notna().to_numpy()
        dropped = o["dropoff"].notna().to_numpy()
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
        wait = (o["pickup"] - o["arrival"]).dropna().to_numpy()
        lead = (o["dropoff"] - o["arrival"]).dropna().to_numpy()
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
