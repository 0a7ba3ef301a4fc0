"""ASNAS's exact path as one compiled loop, for floors with an all-pairs table.

At the seed's scale (two robots, a few waiting orders) a tick of
:meth:`MatrixDispatcher.assign <policies.dispatch.asnas.MatrixDispatcher.assign>`
makes a dozen numpy calls (the waiting orders, :func:`assignment_costs
<policies.dispatch.asnas.assignment_costs>`, the answer) around a
computation of a few dozen additions (issue 14). :func:`asnas_exact` does
all of it in one compiled call: the same costs, then
``_asnas_small``'s steps 1-4 (in robot order each robot takes its cheapest
free order, lowest order id on ties; then the best strictly improving
exchange, lowest pair on ties, until none improves). The numpy path stays the
reference it is tested against (``tests/test_fast_tick.py``).
"""

from __future__ import annotations

import numpy as np

from whsim.layout import UNREACHABLE

__all__ = ["COMPILED", "asnas_exact", "exact_kernel_args", "robot_costs", "waiting_orders"]

_NO_ORDER = -1
_BIG = np.int64(UNREACHABLE)


def waiting_orders(cell_order):
    """The waiting orders' ids, ascending (``World.waiting_orders``, as a loop)."""
    orders = np.empty(cell_order.shape[0], dtype=np.int64)
    m = 0
    for c in range(cell_order.shape[0]):
        if cell_order[c] != _NO_ORDER:
            orders[m] = cell_order[c]
            m += 1
    orders = orders[:m]
    orders.sort()
    return orders


def robot_costs(
    all_pairs, orders, robot_cell, robot_load, nearest_entrance, entrance_distance, order_cell,
    chaining,
):  # fmt: skip
    """:func:`~policies.dispatch.asnas.assignment_costs` (all robots available) as a loop:
    ``(robots, orders)`` steps to reach each order, ``UNREACHABLE`` where barred."""
    r, m = robot_cell.shape[0], orders.shape[0]
    cost = np.empty((r, m), dtype=np.int64)
    for i in range(r):
        c = robot_cell[i]
        if robot_load[i] == _NO_ORDER:
            for j in range(m):
                cost[i, j] = all_pairs[c, order_cell[orders[j]]]
        elif chaining:
            via = nearest_entrance[c]
            for j in range(m):
                cost[i, j] = np.int64(entrance_distance[c]) + all_pairs[via, order_cell[orders[j]]]
        else:
            for j in range(m):
                cost[i, j] = _BIG
    return cost


def asnas_exact(
    all_pairs,
    cell_order,
    robot_cell,
    robot_load,
    nearest_entrance,
    entrance_distance,
    order_cell,
    chaining,
    swap,
    max_pairs,
    out,
):
    """ASNAS on the exact path: each robot's order id, or -1, into ``out``.

    Args:
        all_pairs: The layout's all-pairs distance table.
        cell_order: Per cell, the waiting order there or -1.
        robot_cell: Per robot, its cell.
        robot_load: Per robot, the order it carries or -1.
        nearest_entrance: Per cell, its nearest entrance.
        entrance_distance: Per cell, the distance to that entrance.
        order_cell: Per order id, its cell.
        chaining: A loaded robot may take an order, costed through the entrance
            where it drops off; without it a loaded robot takes none.
        swap: Run steps 3-4 (ASNAS with swap).
        max_pairs: The exact path's limit on robots x waiting orders.
        out: Per robot, written with the order it serves next or -1.

    Returns:
        False, having written nothing, when the instance is past ``max_pairs``
        (the pruned path's); True otherwise.
    """
    r = robot_cell.shape[0]
    orders = waiting_orders(cell_order)  # the columns of the cost matrix
    m = orders.shape[0]
    if r * m > max_pairs:
        return False
    for i in range(r):
        out[i] = _NO_ORDER
    if m == 0:
        return True
    cost = robot_costs(all_pairs, orders, robot_cell, robot_load, nearest_entrance,
                       entrance_distance, order_cell, chaining)  # fmt: skip
    # Steps 1-2: in robot order, the cheapest free column (lowest on ties).
    cols = np.full(r, -1, dtype=np.int64)
    taken = np.zeros(m, dtype=np.bool_)
    for i in range(r):
        best, best_c = -1, _BIG
        for j in range(m):
            if not taken[j] and cost[i, j] < best_c:
                best, best_c = j, cost[i, j]
        if best >= 0:
            cols[i] = best
            taken[best] = True
    if swap:
        # Steps 3-4: the best strictly cheaper exchange (lowest pair on ties);
        # a robot without an order costs 0.
        while True:
            best_gain, bi, bk = np.int64(0), -1, -1
            for i in range(r):
                ci = cost[i, cols[i]] if cols[i] >= 0 else 0
                for k in range(i + 1, r):
                    ck = cost[k, cols[k]] if cols[k] >= 0 else 0
                    ik = cost[i, cols[k]] if cols[k] >= 0 else 0
                    ki = cost[k, cols[i]] if cols[i] >= 0 else 0
                    gain = ci + ck - ik - ki
                    if gain > best_gain:
                        best_gain, bi, bk = gain, i, k
            if bi < 0:
                break
            cols[bi], cols[bk] = cols[bk], cols[bi]
    for i in range(r):
        if cols[i] >= 0:
            out[i] = orders[cols[i]]
    return True


def exact_kernel_args(view) -> tuple | None:
    """The fixed arguments (``all_pairs`` .. ``entrance_distance``) of the
    compiled small-fleet paths (:func:`asnas_exact`,
    :func:`~policies.dispatch.hungarian_kernels.hungarian_small`) for ``view``;
    None without numba or without an all-pairs table."""
    layout = view.layout
    if not COMPILED or layout.all_pairs is None:
        return None
    return (layout.all_pairs, view.cell_order, view.robot_cell, view.robot_load,
            layout.nearest_entrance, layout.entrance_distance)  # fmt: skip


COMPILED = False
try:  # compiled: this runs every tick of a seed-scale day
    from numba import njit

    waiting_orders = njit(cache=True)(waiting_orders)
    robot_costs = njit(cache=True)(robot_costs)
    asnas_exact = njit(cache=True)(asnas_exact)
    COMPILED = True
except ImportError:  # pragma: no cover - numba is a core dependency
    pass
