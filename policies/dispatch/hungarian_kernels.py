"""The Hungarian dispatcher's small instances as one compiled call (issue 14).

At the seed's scale (two robots, a handful of waiting orders) a tick of
:class:`~policies.dispatch.hungarian.Hungarian` spends its time in numpy and
scipy call overhead around a problem with a few dozen feasible assignments.
:func:`hungarian_small` builds the same costs as
:func:`~policies.dispatch.asnas.assignment_costs`, the same perturbed matrix
as :func:`~policies.dispatch.hungarian.optimal_columns` and enumerates every
assignment of ``min(robots, orders)`` pairs. The perturbation makes the
optimum unique in all but rare cases; when the best perturbed total is
reached by two assignments (scipy's choice between them is its own), when
the scaled figures would not be exact, or when there are too many
assignments to enumerate, it declines and the dispatcher takes the scipy
path. So its answers are scipy's answers (tested on random states).
"""

from __future__ import annotations

import numpy as np

from policies.dispatch.asnas_kernels import robot_costs, waiting_orders
from whsim.layout import UNREACHABLE

__all__ = ["COMPILED", "MAX_ASSIGNMENTS", "hungarian_small"]

MAX_ASSIGNMENTS = 20_000
"""Assignments :func:`hungarian_small` enumerates at most (2 robots x 141 orders,
3 x 27, 4 x 13, ...); above, scipy solves."""

_NO_ORDER = -1
_BIG = np.int64(UNREACHABLE)
_EXACT = 2**53


def hungarian_small(
    all_pairs,
    cell_order,
    robot_cell,
    robot_load,
    nearest_entrance,
    entrance_distance,
    order_cell,
    chaining,
    out,
):
    """Each robot's order (or -1) into ``out``; False (``out`` unspecified) to decline.

    Args:
        all_pairs: The layout's all-pairs distance table.
        cell_order: Per cell, the waiting order there or -1.
        robot_cell: Per robot, its cell.
        robot_load: Per robot, the order it carries or -1.
        nearest_entrance: Per cell, its nearest entrance.
        entrance_distance: Per cell, the distance to that entrance.
        order_cell: Per order id, its cell.
        chaining: A loaded robot may take an order, costed through its drop-off.
        out: Per robot, written with its order id or -1.
    """
    n_robots = robot_cell.shape[0]
    orders = waiting_orders(cell_order)
    n = orders.shape[0]
    for i in range(n_robots):
        out[i] = _NO_ORDER
    if n == 0:
        return True
    cost = robot_costs(all_pairs, orders, robot_cell, robot_load, nearest_entrance,
                       entrance_distance, order_cell, chaining)  # fmt: skip
    if n_robots == 1 or n == 1:
        # optimal_columns' special case: the first smallest reachable entry.
        best, bi, bj = _BIG, -1, -1
        for i in range(n_robots):
            for j in range(n):
                if cost[i, j] < best:
                    best, bi, bj = cost[i, j], i, j
        if bi >= 0:
            out[bi] = orders[bj]
        return True
    # The rows and columns with a reachable pair (optimal_columns' sub-matrix).
    rows = np.empty(n_robots, dtype=np.int64)
    r = 0
    for i in range(n_robots):
        for j in range(n):
            if cost[i, j] < _BIG:
                rows[r] = i
                r += 1
                break
    if r == 0:
        return True
    cols = np.empty(n, dtype=np.int64)
    m = 0
    for j in range(n):
        for i in range(n_robots):
            if cost[i, j] < _BIG:
                cols[m] = j
                m += 1
                break
    k = min(r, m)
    count = 1
    for t in range(k):
        count *= max(r, m) - t
        if count > MAX_ASSIGNMENTS:
            return False
    every = True
    big = np.int64(0)
    for a in range(r):
        for b in range(m):
            x = cost[rows[a], cols[b]]
            if x < _BIG:
                big = max(big, x)
            else:
                every = False
    weight = k * 2 * r * m
    finite_max = k * (big * weight + 2 * r * m)
    scale = finite_max + 1 if not every else 0
    worst = finite_max if every else k * scale
    if worst >= _EXACT:
        return False  # scipy's unperturbed problem: its tie choice is its own
    sub = np.empty((r, m), dtype=np.int64)
    for a in range(r):
        for b in range(m):
            x = cost[rows[a], cols[b]]
            sub[a, b] = x * weight + (m * a + (r - a) * b) if x < _BIG else scale
    # Every injective map of the smaller side into the larger, depth first.
    small_rows = r <= m
    size_b = m if small_rows else r
    choice = np.full(k, -1, dtype=np.int64)
    used = np.zeros(size_b, dtype=np.bool_)
    partial = np.zeros(k + 1, dtype=np.int64)
    best_choice = np.empty(k, dtype=np.int64)
    best = np.int64(np.iinfo(np.int64).max)
    ties = 0
    level = 0
    while level >= 0:
        prev = choice[level]
        if prev >= 0:
            used[prev] = False
        nxt = prev + 1
        while nxt < size_b and used[nxt]:
            nxt += 1
        if nxt >= size_b:
            choice[level] = -1
            level -= 1
            continue
        choice[level] = nxt
        used[nxt] = True
        val = sub[level, nxt] if small_rows else sub[nxt, level]
        total = partial[level] + val
        partial[level + 1] = total
        if total > best:
            continue  # costs are >= 0: no completion reaches the best
        if level == k - 1:
            if total < best:
                best = total
                ties = 0
                best_choice[:] = choice
            else:
                ties += 1
        else:
            level += 1
    if ties:
        return False
    for a in range(k):
        i, j = (a, best_choice[a]) if small_rows else (best_choice[a], a)
        if cost[rows[i], cols[j]] < _BIG:
            out[rows[i]] = orders[cols[j]]
    return True


COMPILED = False
try:  # compiled: this runs every tick of a seed-scale day
    from numba import njit

    hungarian_small = njit(cache=True)(hungarian_small)
    COMPILED = True
except ImportError:  # pragma: no cover - numba is a core dependency
    pass
