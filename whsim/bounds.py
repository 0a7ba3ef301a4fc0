"""An upper bound on the orders any policy can fulfil in a day.

The bound depends only on the floor, the fleet size and start cells, the
horizon and the day's whole attempted arrival stream (lost arrivals
included), never on a policy: every policy run on day k shares it, and
``fulfilled / bound`` compares them on one scale. It holds for any
dispatcher and navigator, even a clairvoyant one that moves robots toward
orders before they arrive, because it uses only the rules below.

Timing, from :mod:`whsim.engine` and :mod:`whsim.world` (``H`` = horizon):

* Fleet ticks run at integer times ``t = 0 .. H-1``. In tick ``t`` every
  robot makes at most one move, then a loaded robot on an entrance drops
  its order off, then an empty robot on its assigned order's cell picks it
  up; both are stamped ``t + 1``. Only drop-offs in ticks ``<= H - 1`` count.
* An order arriving at time ``a`` is first visible to the tick at
  ``s = ceil(a)`` (an arrival in ``(t - 1, t)`` is seen by tick ``t``).
* ``d(c)`` is the BFS distance from cell ``c`` to its nearest entrance.

**Lemma (one robot).** Let a robot drop off orders ``k_1, ..., k_m`` in
ticks ``q_1 < ... < q_m``, having picked them up in ticks ``p_j``; write
``d_j = d(c_{k_j})`` and ``w_j = max(2 d_j, 1)``. Then

1. ``p_j >= s_{k_j}`` and ``q_j >= p_j + max(d_j, 1)``;
2. ``q_j >= q_{j-1} + w_j`` for ``j >= 2``;
3. ``q_1 >= w_1 - 1 - e`` where ``e = d(start cell)``.

*Proof.* (1) The order must be visible to be assigned; from its cell the
robot needs ``d_j`` moves, one per tick, to an entrance, and the drop-off
comes in a later tick than the pickup because in a tick drop-offs come
before pickups. (2) Capacity one: ``k_j`` is picked up no earlier than the
tick ``q_{j-1}`` that emptied the robot on an entrance, so ``p_j >=
q_{j-1} + d_j`` (``d_j`` moves to the cell; equality with ``d_j = 0`` is a
pickup on the entrance right after the drop-off); add (1):
``d_j + max(d_j, 1) = w_j``. (3) The same from the start cell ``x`` at the
end of "tick -1": the robot needs ``dist(x, c) >= d(c) - d(x)`` moves (the
triangle inequality through ``x``'s nearest entrance). ∎

**Constraints.** Let ``S`` be the orders some policy fulfils, ``R`` the
robots that can reach an entrance at all (the others fulfil nothing),
``e_i`` their start distances and ``D = max d`` over the eligible orders.

* *Eligibility.* ``s_k + max(d_k, 1) <= H - 1`` for ``k`` in ``S`` (by (1)).
* *Budget.* ``sum_{k in S} w_k <= R H + sum_i e_i``: per robot, summing (2)
  and (3) telescopes to ``sum_j w_j <= q_m + 1 + e <= H + e``.
* *Suffixes.* For every tick ``T``:
  ``sum_{k in S, s_k >= T} w_k <= R (H - 1 - T + D)``. Per robot, the orders
  picked up at ``p >= T`` (which include those with ``s >= T``) are a
  suffix ``k_u, ..., k_m`` of its sequence; by (2) the ones after ``k_u``
  weigh at most ``q_m - q_u <= H - 1 - q_u`` and by (1) ``q_u >= T +
  max(d_u, 1)``, so the suffix weighs at most ``H - 1 - T + w_u -
  max(d_u, 1) = H - 1 - T + d_u``.
* *Same cell, same tick.* Two orders at one cell arriving in the same open
  interval ``(t - 1, t)``: no tick runs between them, so the cell cannot be
  emptied in between, and the later one is lost whenever the earlier is
  accepted (or the cell was already taken). At most one of each such group
  is fulfilled; all have the same cell and ``s``.

**Bound.** ``orders_upper_bound`` is the most orders of the day's arrivals
that meet all four constraints. Every policy's ``S`` meets them, so the
bound is at least ``|S|``. Solving it exactly: keep one order per
same-cell-same-tick group, then process orders by decreasing ``s``; the
orders processed so far are exactly those with ``s`` at least the current
one, and their total weight must stay within ``cap(s) = min(budget,
R (H - 1 - s + D))``, which never decreases along the processing order.
That is the single-machine problem of maximising on-time jobs
(``1 || sum U_j``: jobs ``w_k`` with deadlines ``cap(s_k)``), which the
Moore-Hodgson algorithm solves exactly in ``O(n log n)``: take the jobs in
deadline order and, whenever the total exceeds the current deadline, drop
the heaviest job taken so far (Moore, Management Science 15, 1968).
With only the budget binding this is "cheapest orders first", which is
optimal for a one-constraint cardinality knapsack: if any ``m`` orders fit,
the ``m`` lightest weigh no more and fit too.

What the bound ignores (so it stays valid, and may be loose): collisions
and entrance capacity, humans, which robot can reach which order, and
losses other than the same-tick rule (a policy that leaves an order waiting
while another arrives at its cell loses the newcomer; the bound lets every
other arrival be served). On seed-replica robot time is far from binding
(about a fifth of it is needed), so the bound is close to the day's
arrivals and the gap to a policy is mostly its lost orders; on busy floors
the budget and suffix constraints bind.
"""

from __future__ import annotations

import heapq
from typing import TYPE_CHECKING

import numpy as np

from whsim.demand import Arrivals, day_demand, start_cells
from whsim.layout import UNREACHABLE, Layout

if TYPE_CHECKING:
    from whsim.scenario import Scenario

__all__ = ["day_bound", "max_on_time", "orders_upper_bound"]


def max_on_time(weights: np.ndarray, caps: np.ndarray) -> int:
    """Most items, taken in the given order, whose running total stays within its cap.

    Maximises ``|S|`` subject to ``sum(weights[i] for i in S if i <= j) <=
    caps[j]`` for every ``j`` in ``S`` (Moore-Hodgson; see the module
    docstring).

    Args:
        weights: Non-negative item weights, in processing order.
        caps: Each item's cap, non-decreasing along the order.

    Returns:
        The largest such ``|S|``.

    Raises:
        ValueError: The caps decrease somewhere.
    """
    w = np.asarray(weights, dtype=np.int64)
    c = np.asarray(caps, dtype=np.int64)
    if len(w) == 0:
        return 0
    if np.any(np.diff(c) < 0):
        raise ValueError("max_on_time: caps must be non-decreasing along the processing order")
    if np.all(np.cumsum(w) <= c):
        return len(w)  # everything fits: the usual light day
    taken: list[int] = []  # max-heap of the kept weights (negated)
    total = 0
    for wi, ci in zip(w.tolist(), c.tolist(), strict=True):
        heapq.heappush(taken, -wi)
        total += wi
        while total > ci:
            total += heapq.heappop(taken)
    return len(taken)


def orders_upper_bound(
    layout: Layout,
    arrivals: Arrivals,
    robots: int,
    horizon: int,
    start_cells: np.ndarray | None = None,
) -> int:
    """An upper bound on the orders any policy can fulfil (see the module docstring).

    Args:
        layout: The floor.
        arrivals: Every attempted arrival of the day (lost ones included).
        robots: Fleet size.
        horizon: Steps in the day.
        start_cells: Each robot's start cell; default: all on entrances.

    Returns:
        The largest number of arrivals that meet the eligibility, budget,
        suffix and same-cell-same-tick constraints; at least the orders
        fulfilled by any dispatcher and navigator on this day.

    Raises:
        ValueError: ``robots < 1`` or ``start_cells`` does not have one
            cell per robot.
    """
    robots = int(robots)
    if robots < 1:
        raise ValueError(f"orders_upper_bound: robots must be >= 1, got {robots}")
    h = int(horizon)
    if start_cells is None:
        start_d = np.zeros(robots, dtype=np.int64)
    else:
        start = np.asarray(start_cells, dtype=np.int64)
        if start.shape != (robots,):
            raise ValueError(
                f"orders_upper_bound: start_cells must give one cell per robot ({robots}), "
                f"got {start.shape[0] if start.ndim else 'a scalar'}"
            )
        start_d = layout.entrance_distance[start].astype(np.int64)
    can_deliver = start_d < UNREACHABLE
    n_robots = int(np.count_nonzero(can_deliver))
    if n_robots == 0 or len(arrivals) == 0 or h < 2:
        return 0
    budget = n_robots * h + int(start_d[can_deliver].sum())

    times = np.asarray(arrivals.times, dtype=np.float64)
    cells = np.asarray(arrivals.cells, dtype=np.int64)
    d = layout.entrance_distance[cells].astype(np.int64)
    first = np.ceil(times).astype(np.int64)  # the first tick that sees the order
    eligible = (d < UNREACHABLE) & (first + np.maximum(d, 1) <= h - 1)

    # One order per (cell, tick) group of arrivals strictly between ticks.
    between = eligible & (times != first)
    idx = np.flatnonzero(between)
    _, rep = np.unique(cells[idx] * (h + 1) + first[idx], return_index=True)
    keep = np.concatenate([idx[rep], np.flatnonzero(eligible & ~between)])
    if len(keep) == 0:
        return 0

    d, s = d[keep], first[keep]
    weight = np.maximum(2 * d, 1)
    dmax = int(d.max())
    order = np.argsort(-s, kind="stable")  # latest first
    caps = np.minimum(budget, n_robots * (h - 1 - s[order] + dmax))
    return max_on_time(weight[order], caps)


def day_bound(scenario: Scenario, day: int) -> int:
    """The bound for day ``day`` (1-based) of ``scenario``: the same for every policy.

    Args:
        scenario: The resolved scenario.
        day: 1-based day number (selects the day's seed).

    Returns:
        :func:`orders_upper_bound` on the day's whole arrival stream
        (:func:`whsim.demand.day_demand`) with the fleet's start cells
        (:func:`whsim.demand.start_cells`).
    """
    _, arrivals = day_demand(scenario, day)
    starts = start_cells(scenario)
    return orders_upper_bound(
        scenario.build_layout(), arrivals, len(starts), int(scenario.horizon), starts
    )
