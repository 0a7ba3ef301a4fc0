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
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from scipy.optimize import linear_sum_assignment

from policies.dispatch.asnas import MatrixDispatcher
from whsim.layout import UNREACHABLE

__all__ = ["Hungarian", "optimal_columns"]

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
    Stateless between ticks; re-plans from scratch every tick, as ASNAS does.
    """

    name: ClassVar[str] = "hungarian"

    def columns(self, cost: np.ndarray) -> np.ndarray:
        """The optimal assignment (see :func:`optimal_columns`)."""
        return optimal_columns(cost)
