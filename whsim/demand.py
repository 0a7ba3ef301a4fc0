"""Class-based stochastic order arrivals (seed 000, section Results).

Each demand cell belongs to one class; a class has a share of the cells and
a share of the orders (seed 000: class 1 is 5% of the grid and receives most
orders, class 3 is 70% and receives the fewest). Orders arrive as a Poisson
process over the day; each arrival picks its class by the order shares and
its cell uniformly within the class.

A day's whole arrival stream is drawn up front from the day's own random
stream, so it cannot depend on what a policy does: every policy run on day
k sees the same arrivals (common random numbers).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from whsim.layout import Layout
    from whsim.scenario import Scenario

__all__ = [
    "STREAMS",
    "Arrivals",
    "DayStreams",
    "assign_class_cells",
    "cells_of",
    "day_demand",
    "day_streams",
    "default_start_cells",
    "draw_arrivals",
    "pick_station_stream",
    "start_cells",
]


@dataclass(frozen=True)
class Arrivals:
    """One day's arrival stream, sorted by time.

    Attributes:
        times: Arrival times in steps (floats in ``[0, horizon)``).
        cells: The cell each order arrives at.
        classes: The demand class index of each order.
        dropped: Orders of an order file that arrive at or past the horizon
            and were left out (always 0 for drawn arrivals).
    """

    times: np.ndarray
    cells: np.ndarray
    classes: np.ndarray
    dropped: int = 0

    def __len__(self) -> int:
        return len(self.times)


def assign_class_cells(
    demand_cells: np.ndarray, counts: Sequence[int], rng: np.random.Generator
) -> list[np.ndarray]:
    """Draw which demand cells belong to each class.

    Args:
        demand_cells: The cells that can receive orders.
        counts: Cells in each class; they sum to at most ``len(demand_cells)``.
        rng: The class-assignment stream.

    Returns:
        One sorted array of cell ids per class, disjoint.
    """
    if sum(counts) > len(demand_cells):
        raise ValueError(f"classes need {sum(counts)} cells, only {len(demand_cells)} exist")
    perm = rng.permutation(np.asarray(demand_cells, dtype=np.int64))
    out, at = [], 0
    for k in counts:
        out.append(np.sort(perm[at : at + k]))
        at += k
    return out


def draw_arrivals(
    rate_per_step: float,
    horizon: int,
    order_shares: Sequence[float],
    class_cells: Sequence[np.ndarray],
    rng: np.random.Generator,
) -> Arrivals:
    """Draw a day of Poisson arrivals.

    The number of arrivals is Poisson(``rate_per_step * horizon``) and their
    times are uniform order statistics, which is a homogeneous Poisson
    process; classes follow ``order_shares`` and cells are uniform within the
    class.

    Args:
        rate_per_step: Mean orders per step.
        horizon: Steps in the day.
        order_shares: Share of the orders of each class (sums to 1).
        class_cells: Cells of each class (from :func:`assign_class_cells`).
        rng: The arrivals stream.
    """
    shares = np.asarray(order_shares, dtype=float)
    n = int(rng.poisson(rate_per_step * horizon))
    times = np.sort(rng.uniform(0.0, float(horizon), size=n))
    classes = rng.choice(len(shares), size=n, p=shares / shares.sum())
    cells = np.empty(n, dtype=np.int64)
    for k, cells_k in enumerate(class_cells):
        mine = classes == k
        if mine.any():
            if len(cells_k) == 0:
                raise ValueError(f"class {k} receives orders but has no cells")
            cells[mine] = cells_k[rng.integers(0, len(cells_k), size=int(mine.sum()))]
    return Arrivals(times, cells, classes.astype(np.int64))


# --- A day's setup: its random streams, its demand and the fleet's start cells.
# Here, below the engine, so bounds and sweeps use them without running a day.

STREAMS = ("arrivals", "classes", "humans", "dispatcher", "navigator")


@dataclass(frozen=True)
class DayStreams:
    """The independent random streams of one day (see the module docstring)."""

    arrivals: np.random.Generator
    classes: np.random.Generator
    humans: np.random.Generator
    dispatcher: np.random.Generator
    navigator: np.random.Generator
    seed_sequence: np.random.SeedSequence


def day_streams(seed: int, day: int) -> DayStreams:
    """Day ``day``'s streams from the scenario seed (day 0 = run-wide draws)."""
    ss = np.random.SeedSequence(seed, spawn_key=(day,))
    gens = [np.random.default_rng(child) for child in ss.spawn(len(STREAMS))]
    return DayStreams(*gens, seed_sequence=ss)


def pick_station_stream(seed: int, day: int) -> np.random.Generator:
    """Day ``day``'s pick-station stream: child ``len(STREAMS)`` of the day's seed.

    Separate from :func:`day_streams` so the other streams stay as they were.
    """
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(day, len(STREAMS))))


def default_start_cells(layout: Layout, robots: int, entrance_capacity: int | None) -> np.ndarray:
    """Robots start on the entrances, round-robin, as far as they hold them.

    Robots that do not fit (``entrance_capacity``) start on the free cells
    nearest an entrance (lowest cell id on ties).
    """
    cap = entrance_capacity or robots
    slots = [int(e) for _ in range(cap) for e in layout.entrances][:robots]
    if len(slots) < robots:
        others = np.flatnonzero(~layout.is_entrance)
        order = np.lexsort((others, layout.entrance_distance[others]))
        slots += others[order][: robots - len(slots)].tolist()
    if len(slots) < robots:
        raise ValueError(f"{robots} robots do not fit on the {layout.n_cells} cells")
    return np.array(slots, dtype=np.int64)


def day_demand(
    scenario: Scenario, day: int, streams: DayStreams | None = None
) -> tuple[list[np.ndarray], Arrivals]:
    """Day ``day``'s class cells and its whole arrival stream.

    The same for every policy (common random numbers): it depends only on
    the scenario and the day's seed. Bounds and sweeps call this without
    running the day. With ``demand.source`` the day is the order file's day
    ``day`` (:mod:`whsim.orders`), read once per scenario, and nothing is drawn.
    """
    if scenario.demand.source is not None:
        book = scenario.order_book()
        return book.day_demand(day, int(scenario.horizon), float(scenario.step_seconds))
    streams = streams or day_streams(scenario.seed, day)
    layout = scenario.build_layout()
    explicit = scenario.explicit_class_cells(layout)
    if explicit is not None:
        class_cells = explicit
    else:
        rng = streams.classes
        if scenario.demand.reshuffle == "never":
            rng = day_streams(scenario.seed, 0).classes
        class_cells = assign_class_cells(
            scenario.demand_cells(layout), scenario.class_cell_counts(layout), rng
        )
    rate = scenario.demand.orders_per_hour * scenario.step_seconds / 3600.0
    arrivals = draw_arrivals(
        rate,
        int(scenario.horizon),
        [c.orders for c in scenario.demand.classes],
        class_cells,
        streams.arrivals,
    )
    return class_cells, arrivals


def start_cells(scenario: Scenario) -> np.ndarray:
    """The robots' start cells: ``fleet.start`` or :func:`default_start_cells`."""
    layout = scenario.build_layout()
    fleet = scenario.fleet
    if fleet.start is not None:
        return cells_of(layout, fleet.start)
    return default_start_cells(layout, fleet.robots, fleet.entrance_capacity)


def cells_of(layout: Layout, pairs: list) -> np.ndarray:
    """The cell ids of ``[row, col]`` pairs."""
    return np.array([layout.cell_at(int(r), int(c)) for r, c in pairs], dtype=np.int64)
