"""Optimal assignment of robots to waiting orders (the Hungarian method).

ASNAS (seed 000) assigns greedily and then exchanges the orders of two
robots while an exchange is strictly cheaper; with two robots that single
check is all there is. Solving the assignment problem outright is the
natural generalisation to any number of robots: no exchange of orders among
any number of robots (pairwise swaps, three-way rotations, ...) can lower
the total distance of the result. Like ASNAS, the whole assignment is
recomputed every tick from the current state, so a robot on its way may be
reassigned.

Costs are :func:`policies.dispatch.asnas.assignment_costs` (BFS distances;
with ``chaining`` a loaded robot is costed through the entrance where it
drops off), so both dispatchers optimise the same objective.

The objective, exactly: among the assignments that pair as many robots with
orders as possible (a maximum matching over the pairs with cost below
``UNREACHABLE``), one of least total cost. With every pair reachable that
is ``min(robots, orders)`` pairs. Ties in total cost go to lower robot ids
and earlier orders (see :func:`optimal_columns`).

At scale (more than :data:`EXACT_MAX_PAIRS` robot-order pairs) the problem
is solved on a sparse graph instead (:func:`sparse_optimal_columns`): each
robot's :data:`NEIGHBORS` nearest orders, each order's :data:`NEIGHBORS`
nearest robots and the pairs of the pruned ASNAS-swap assignment, solved with
``scipy.sparse.csgraph.min_weight_full_bipartite_matching``. Below the
threshold nothing changes.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import min_weight_full_bipartite_matching

from policies.dispatch import hungarian_kernels as _kernels
from policies.dispatch.asnas import (
    MatrixDispatcher,
    greedy_nearest,
    nearest_rows,
    swap_nearest,
)
from policies.dispatch.asnas_kernels import exact_kernel_args
from whsim.layout import UNREACHABLE
from whsim.world import WorldView

__all__ = [
    "EXACT_MAX_PAIRS",
    "NEIGHBORS",
    "Hungarian",
    "optimal_columns",
    "sparse_optimal_columns",
]

EXACT_MAX_PAIRS = 16384
"""Instances (robots x waiting orders) up to this size take the exact path,
:func:`optimal_columns`, unchanged; larger ones :func:`sparse_optimal_columns`.
Higher than ASNAS's threshold: the dense solver stays faster than the sparse
one up to about 150 robots and 150 orders on warehouse-10-20 (100 x 100: 0.9
against 1.1 ms; 200 x 200: 2.5 against 1.5 ms)."""

NEIGHBORS = 16
"""Nearest orders of each robot, and nearest robots of each order, that
:func:`sparse_optimal_columns` keeps as the graph's edges."""

_EXACT = 2.0**53
"""Integers up to this are exact in float64, which scipy's solver works in."""


def optimal_columns(cost: np.ndarray) -> np.ndarray:
    """A maximum-cardinality, minimum-cost assignment: the column of each robot, or -1.

    Args:
        cost: ``(robots, orders)`` integer costs; entries ``>= UNREACHABLE``
            are pairs that may never be assigned.

    Returns:
        For each row, its column, or -1. As many rows as possible get a
        column (a maximum matching over the reachable pairs); among those
        assignments the total cost is least.

    Ties: scipy's ``linear_sum_assignment`` (a shortest augmenting path
    method) is deterministic, but which of several optimal assignments it
    returns is unspecified. So the costs are scaled and a perturbation
    ``p[i, j] = n * i + (r - i) * j`` (rows ``i < r``, columns ``j < n`` of
    the reachable sub-matrix) is added, smaller in total than one unit of
    cost. Among optimal assignments it prefers: for one order, the lower
    robot; for one robot, the earlier order; for two robots and two
    orders, the lower robot with the earlier order. Where the scaled
    figures would not be exact in float64 (thousands of robots and orders)
    the perturbation is dropped and scipy's choice stands.

    Rows or columns with no reachable pair are removed before solving;
    reachable pairs keep the exact costs, the others get a cost ``M``
    larger than any assignment's reachable total, so the solver first
    minimises the number of ``M`` pairs (it maximises the matching) and
    then the cost.
    """
    n_robots, n = cost.shape
    out = np.full(n_robots, -1, dtype=np.int64)
    ok = cost < UNREACHABLE
    if n_robots == 1 or n == 1:
        # One robot: its cheapest order (the earliest on ties); one order:
        # its cheapest robot (the lowest id on ties). Same as the solver.
        flat = np.where(ok, cost, UNREACHABLE).ravel()
        best = int(np.argmin(flat))
        if flat[best] < UNREACHABLE:
            if n == 1:
                out[best] = 0
            else:
                out[0] = best
        return out
    rows = np.flatnonzero(ok.any(axis=1))
    cols = np.flatnonzero(ok.any(axis=0))
    if len(rows) == 0:
        return out
    full = len(rows) == n_robots and len(cols) == n
    sub = cost if full else cost[np.ix_(rows, cols)]
    sub_ok = ok if full else ok[np.ix_(rows, cols)]
    r, m = sub.shape
    k = min(r, m)
    every = bool(sub_ok.all())
    big = int(sub[sub_ok].max())

    # Each assignment has k pairs; its perturbation is below k * 2 r m.
    weight = k * 2 * r * m
    finite_max = k * (big * weight + 2 * r * m)
    scale = finite_max + 1 if not every else 0
    worst = finite_max if every else k * scale
    if worst < _EXACT:
        i = np.arange(r, dtype=np.int64)[:, None]
        j = np.arange(m, dtype=np.int64)[None, :]
        c = sub.astype(np.int64) * weight + (m * i + (r - i) * j)
    else:
        c = sub.astype(np.int64)
        scale = k * big + 1
    if not every:
        c = np.where(sub_ok, c, scale)
    ri, ci = linear_sum_assignment(c.astype(np.float64))
    keep = sub_ok[ri, ci]
    out[rows[ri[keep]]] = cols[ci[keep]]
    return out


def sparse_optimal_columns(cost: np.ndarray, k: int = NEIGHBORS) -> np.ndarray:
    """:func:`optimal_columns` restricted to near pairs: the column of each robot, or -1.

    Args:
        cost: ``(robots, orders)`` integer costs; entries ``>= UNREACHABLE``
            are pairs that may never be assigned.
        k: The pairs that may be assigned are each robot's ``k`` nearest
            orders, each order's ``k`` nearest robots (by cost, lower index on
            ties) and the pairs of ASNAS-swap's pruned assignment
            (:func:`~policies.dispatch.asnas.asnas_columns_at_scale`).

    Returns:
        For each row, its column, or -1: among the assignments that use only
        those pairs, one with as many pairs as possible and, among those, the
        least total cost.

    How it differs from :func:`optimal_columns`: a pair that is near for
    neither its robot nor its order is never used, so the result may cost
    more, but never more than the ASNAS-swap assignment whose pairs it holds,
    and it pairs at least as many robots (with every pair reachable,
    ``min(robots, orders)``: as many as the exact path). Those pairs matter:
    they reach the far orders that no robot has among its nearest (measured
    at 1,000 robots, 600 orders and chaining: 1.017 times the optimum with
    them, 1.14 without). Ties go to whichever optimum the sparse solver
    returns (deterministic, but not the documented perturbation).

    The graph has the smaller side (robots or orders) as rows, so that
    ``min_weight_full_bipartite_matching`` must match every row. Where the
    ASNAS pairs do not already match every row, each row also gets a
    stand-in column that costs more than any set of real pairs: a row left
    to its stand-in is unassigned, and the solver first assigns as many real
    pairs as it can, then minimises their cost. Weights are the costs plus
    one (the solver needs non-zero weights; every full matching has one edge
    per row, so the shift changes no comparison).
    """
    n_robots, n = cost.shape
    out = np.full(n_robots, -1, dtype=np.int64)
    near, near_cost, start = greedy_nearest(cost, k)
    near_robots, _ = nearest_rows(cost, k)
    if n_robots > 1:
        start = swap_nearest(cost, start, near, near_cost)
    by_start = np.flatnonzero(start >= 0)
    if not len(by_start):
        return out  # greedy pairs a robot wherever any pair is reachable
    robot = np.concatenate(
        [np.repeat(np.arange(n_robots), near.shape[1]), near_robots.ravel(), by_start]
    )
    order = np.concatenate(
        [near.ravel(), np.repeat(np.arange(n), near_robots.shape[1]), start[by_start]]
    )
    ok = (robot >= 0) & (order >= 0)
    robot, order = robot[ok], order[ok]
    by_robot = n_robots <= n
    rows, cols = (robot, order) if by_robot else (order, robot)
    n_rows, n_cols = min(n_robots, n), max(n_robots, n)
    stand_ins = len(by_start) < n_rows
    width = n_cols + n_rows if stand_ins else n_cols
    # Mark the edges on a (rows, width) grid: a pair listed twice is kept
    # once, and the marks read back in row-major order are the CSR layout.
    grid = np.zeros(n_rows * width, dtype=bool)
    grid[rows * width + cols] = True
    if stand_ins:
        grid[np.arange(n_rows) * width + n_cols + np.arange(n_rows)] = True
    edge = np.flatnonzero(grid)
    rows, cols = edge // width, edge % width
    real = cols < n_cols
    weight = np.empty(len(edge), dtype=np.float64)
    weight[real] = (cost[rows[real], cols[real]] if by_robot else cost[cols[real], rows[real]]) + 1
    if stand_ins:
        weight[~real] = weight[real].max() * n_rows + 1.0
    indptr = np.zeros(n_rows + 1, dtype=np.int64)
    np.cumsum(np.bincount(rows, minlength=n_rows), out=indptr[1:])
    graph = csr_matrix((weight, cols, indptr), shape=(n_rows, width))
    matched_rows, matched_cols = min_weight_full_bipartite_matching(graph)
    real = matched_cols < n_cols
    matched_rows, matched_cols = matched_rows[real], matched_cols[real]
    if by_robot:
        out[matched_rows] = matched_cols
    else:
        out[matched_cols] = matched_rows
    return out


class Hungarian(MatrixDispatcher):
    """Optimal assignment of robots to orders at least total distance, re-planned every tick.

    Args:
        chaining: Let a loaded robot be assigned its next order, costed
            through the entrance where it drops off.

    ``assign`` solves the assignment problem on the robot-by-order distance
    matrix with ``scipy.optimize.linear_sum_assignment``: as many robots as
    possible get an order, at least total distance, lower robot ids and
    earlier orders first on ties. It is ASNAS's pairwise swap carried to
    its end: no exchange among any number of robots lowers the total.
    Re-plans from the current state every tick, as ASNAS does. Above
    ``exact_max_pairs`` robot-order pairs it solves the sparse problem of
    :func:`sparse_optimal_columns` instead.
    """

    name: ClassVar[str] = "hungarian"
    exact_max_pairs: float = EXACT_MAX_PAIRS

    @property
    def pure(self) -> bool:
        """Its answer is a function of the robots' cells and loads and the
        waiting orders alone, and asking changes nothing (the scale path's
        cache returns what it would compute): the engine may skip ticks that
        repeat a state (see ``DayEngine``). A subclass with its own
        :meth:`assign` or :meth:`columns` is not taken to be pure unless it says so."""
        return type(self).assign is Hungarian.assign and type(self).columns is Hungarian.columns

    def assign(self, view: WorldView) -> np.ndarray:
        """The optimal assignment for the current state.

        On a floor with an all-pairs table, a small instance is one compiled
        call (:func:`~policies.dispatch.hungarian_kernels.hungarian_small`),
        which gives scipy's answer or declines (tested); otherwise, and when
        it declines, :meth:`MatrixDispatcher.assign` with scipy.
        """
        fast = self._fast
        if fast is None or fast[0] is not view:
            fast = self._fast = (view, self._kernel_args(view))
        if fast[1] is not None and not view.n_unavailable:
            out = np.empty(view.n_robots, dtype=np.int64)
            # order_cell is read each tick: the world rebinds it as orders grow.
            if _kernels.hungarian_small(*fast[1], view.order_cell, self.chaining, out):
                return out
        return super().assign(view)

    def compiled_exact(self, view: WorldView) -> tuple | None:
        """What a compiled fleet loop needs to call the small path itself.

        Returns:
            ``(kind, all_pairs, cell_order, robot_cell, robot_load,
            nearest_entrance, entrance_distance, chaining, swap, max_pairs)``,
            ``kind`` 1 (``policies.fleet_loop.HUNGARIAN``; ``swap`` and
            ``max_pairs`` unused): :meth:`assign` on ``view`` is then
            :func:`~policies.dispatch.hungarian_kernels.hungarian_small` with
            these and the view's ``order_cell``, wherever that call answers
            (it declines ties and large instances), while no robot is
            unavailable. None when :meth:`assign` or :meth:`columns` is a
            subclass's own, or there is no compiled small path on this floor.
        """
        return self._compiled_call(view, 1, Hungarian.assign, False, 0.0)

    def _kernel_args(self, view: WorldView) -> tuple | None:
        """The fixed arguments of the compiled small path for ``view``, or None without one."""
        if not _kernels.COMPILED or type(self).columns is not Hungarian.columns:
            return None
        return exact_kernel_args(view)

    def columns(self, cost: np.ndarray) -> np.ndarray:
        """The optimal assignment (see :func:`optimal_columns`)."""
        return optimal_columns(cost)

    def columns_at_scale(self, cost: np.ndarray) -> np.ndarray:
        """The optimal assignment over near pairs (see :func:`sparse_optimal_columns`)."""
        return sparse_optimal_columns(cost)
