"""Adaptive Single Neighbor Assign with Swap (ASNAS), seed 000.

Seed 000 (Reinforcement Learning for Automated Robotic Fleets in a
Warehouse), section "Adaptive Single Neighbor Assign with Swap (ASNAS)":

1. sort the unassigned orders by distance for each robot;
2. in robot order, assign each robot its closest unassigned order;
3. compute the current cost and the swapped cost;
4. swap the assignments if the swap is strictly cheaper.

A robot without an order counts 0 in the cost, so the swap can hand a
single order to the nearer robot (the seed's t=1 case: current 2 + 0 against
swapped 0 + 2, no swap). The whole assignment is recomputed every tick
from the current state (the "adaptive" part), so a robot on its way may be
reassigned.

With more than two robots the seed's single check becomes pairwise swaps:
repeatedly take the pair whose exchange lowers the total cost most (lowest
robot ids on ties) until no exchange lowers it. Each swap strictly lowers
the cost, so this ends; with two robots it is exactly the seed's step 4.

Distances are BFS distances over the static layout. With ``chaining``, a
loaded robot also takes part: its cost to an order is its distance to the
nearest entrance plus that entrance's distance to the order (it drops off
first), and the order becomes its next task.
"""

from __future__ import annotations

import abc
from typing import ClassVar

import numpy as np

from policies.base import PolicyContext
from whsim.layout import UNREACHABLE
from whsim.world import NO_ORDER, WorldView

__all__ = [
    "Asnas",
    "AsnasSwap",
    "MatrixDispatcher",
    "asnas_columns",
    "assignment_costs",
    "greedy_assign",
    "pairwise_swap",
]

SMALL = 64
"""Instances with at most this many robot-order pairs run in plain Python:
at the seed's scale (2 robots, a few orders) a handful of numpy calls cost
more than the whole computation. Both paths give the same assignment (tested)."""


def assignment_costs(view: WorldView, orders: np.ndarray, chaining: bool) -> np.ndarray:
    """``C[robot, j]``: travel to reach ``orders[j]``; ``UNREACHABLE`` if barred.

    Empty robots pay their distance to the order. Loaded robots pay the trip
    through the nearest entrance with ``chaining``, and cannot take an order
    without it.
    """
    layout = view.layout
    cells = view.robot_cell
    cost = layout.pairwise(cells, view.order_cell[orders])
    cost = cost.astype(np.int64)
    loaded = view.robot_load != NO_ORDER
    if np.count_nonzero(loaded):
        if chaining:
            via = layout.nearest_entrance[cells[loaded]]
            cost[loaded] = layout.entrance_distance[cells[loaded]][:, None] + layout.pairwise(
                via, view.order_cell[orders]
            )
        else:
            cost[loaded] = UNREACHABLE
    return cost


def greedy_assign(cost: np.ndarray) -> np.ndarray:
    """Steps 1-2: in robot order, each robot takes its closest free column.

    Ties go to the lowest column (the earliest order). Returns the column of
    each robot, or -1.
    """
    n_robots, n = cost.shape
    out = np.full(n_robots, -1, dtype=np.int64)
    free = np.ones(n, dtype=bool)
    for i in range(n_robots):
        if not np.count_nonzero(free):
            break
        row = np.where(free, cost[i], UNREACHABLE)
        j = int(np.argmin(row))
        if row[j] < UNREACHABLE:
            out[i] = j
            free[j] = False
    return out


def pairwise_swap(cost: np.ndarray, columns: np.ndarray) -> np.ndarray:
    """Steps 3-4: exchange two robots' orders while that is strictly cheaper.

    A robot without an order (column -1) costs 0, so an exchange may move a
    single order to the other robot. Robots that can take no order at all
    (a whole row ``UNREACHABLE``) never gain one through a swap because the
    swapped cost would be ``UNREACHABLE``.
    """
    n_robots, n = cost.shape
    ext = np.concatenate([cost, np.zeros((n_robots, 1), dtype=cost.dtype)], axis=1)
    a = np.where(columns < 0, n, columns)
    rows = np.arange(n_robots)
    while True:
        d = ext[rows, a]
        cross = ext[:, a]  # cross[i, k] = cost of robot i doing robot k's order
        # gain is symmetric with a zero diagonal, so the first maximum in
        # row-major order is the lowest pair (i < k) among the best.
        gain = d[:, None] + d[None, :] - cross - cross.T
        best = int(np.argmax(gain))
        i, k = divmod(best, n_robots)
        if gain[i, k] <= 0:
            break
        a[i], a[k] = a[k], a[i]
    return np.where(a == n, -1, a)


def _asnas_small(cost: list[list[int]], swap: bool) -> list[int]:
    """:func:`greedy_assign` then (if ``swap``) :func:`pairwise_swap`, on lists."""
    n_robots = len(cost)
    n = len(cost[0]) if n_robots else 0
    taken = [False] * n
    cols = [-1] * n_robots
    for i, row in enumerate(cost):
        best, best_c = -1, UNREACHABLE
        for j in range(n):
            if not taken[j] and row[j] < best_c:
                best, best_c = j, row[j]
        if best >= 0:
            cols[i] = best
            taken[best] = True
    if not swap:
        return cols

    def c(i: int, j: int) -> int:
        return 0 if j < 0 else cost[i][j]

    while True:
        best_gain, pair = 0, None
        for i in range(n_robots):
            for k in range(i + 1, n_robots):
                gain = c(i, cols[i]) + c(k, cols[k]) - c(i, cols[k]) - c(k, cols[i])
                if gain > best_gain:
                    best_gain, pair = gain, (i, k)
        if pair is None:
            return cols
        i, k = pair
        cols[i], cols[k] = cols[k], cols[i]


def asnas_columns(cost: np.ndarray, swap: bool) -> np.ndarray:
    """ASNAS steps 1-4 on a cost matrix: the column of each robot, or -1."""
    if cost.size <= SMALL:
        return np.array(_asnas_small(cost.tolist(), swap), dtype=np.int64)
    columns = greedy_assign(cost)
    if swap and cost.shape[0] > 1:
        columns = pairwise_swap(cost, columns)
    return columns


class MatrixDispatcher(abc.ABC):
    """Base of the dispatchers that re-plan every tick from the cost matrix.

    Each tick it builds :func:`assignment_costs` over the waiting orders and
    asks :meth:`columns` for the order column of each robot. Stateless
    between ticks, so a robot may be reassigned on its way.

    Args:
        chaining: Let a loaded robot be assigned its next order, costed
            through the entrance where it drops off.
    """

    needs_every_tick: ClassVar[bool] = False

    def __init__(self, chaining: bool = False) -> None:
        self.chaining = chaining

    def reset(  # noqa: B027 - deliberately empty: stateless between days too
        self, view: WorldView, rng: np.random.Generator, context: PolicyContext
    ) -> None:
        """Nothing to prepare: the assignment is recomputed every tick."""

    @abc.abstractmethod
    def columns(self, cost: np.ndarray) -> np.ndarray:
        """The column (order) of each robot, or -1: each dispatcher's own rule."""

    def assign(self, view: WorldView) -> np.ndarray:
        """Recompute the whole assignment from the current state."""
        orders = view.waiting_orders()
        out = np.full(view.n_robots, NO_ORDER, dtype=np.int64)
        if len(orders) == 0:
            return out
        columns = self.columns(assignment_costs(view, orders, self.chaining))
        has = columns >= 0
        out[has] = orders[columns[has]]
        return out


class Asnas(MatrixDispatcher):
    """ASNAS without swap: each robot in id order takes its closest order (seed 000).

    Args:
        chaining: Let a loaded robot be assigned its next order, costed
            through the entrance where it drops off.
    """

    name: ClassVar[str] = "asnas"
    swap: ClassVar[bool] = False

    def columns(self, cost: np.ndarray) -> np.ndarray:
        """Steps 1-2 (and 3-4 with swap) of ASNAS."""
        return asnas_columns(cost, self.swap)


class AsnasSwap(Asnas):
    """ASNAS with swap: greedy, then pairwise swaps while strictly cheaper (seed 000).

    Args:
        chaining: Let a loaded robot be assigned its next order, costed
            through the entrance where it drops off.
    """

    name: ClassVar[str] = "asnas-swap"
    swap: ClassVar[bool] = True
