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

At scale (more than :data:`EXACT_MAX_PAIRS` robot-order pairs, e.g. 400
robots and a few hundred waiting orders) the dispatchers switch to a pruned
path; below it they run the exact code above, unchanged:

* Costs come from :class:`OrderFields`, the waiting orders' distance fields
  kept across ticks (a new order's field is copied in once, a taken order's
  is dropped), so a tick reads one row per robot instead of one field per
  order, and only for the robots that may take an order. The matrix is
  identical to :func:`assignment_costs` (tested).
* One pass over each robot's row (:func:`greedy_nearest`) gives step 2,
  exactly :func:`greedy_assign`'s assignment (``asnas`` gives the same
  answer on both paths), and the robot's :data:`CANDIDATES` nearest orders
  (:func:`nearest_columns`' lists). Last tick's list of each robot seeds the
  pass: it bounds the new list from the start, so few entries are sorted;
  robots on one cell (parked at an entrance) share one list. Neither
  changes a list.
* Steps 3-4 (:func:`swap_nearest`) consider only the pairs in which one
  robot holds an order among the other's candidates, or one robot has no
  order, and apply in each round a set of disjoint improving exchanges, best
  first, instead of the single best one. Every exchange still strictly
  lowers the cost and the assigned orders are the same as greedy's; the
  result has no improving candidate pair but may differ from the exact
  path's, a different local optimum (on random medium instances: on average
  the same cost, at worst 3% more, sometimes less; tested).
* A tick whose free robots, their cells and the waiting orders are those of
  the previous call returns the previous answer: the assignment is a pure
  function of that state.

The pruned path's loops are numba kernels (``_top_k``, ``_swap_rounds``,
``_gather``: plain Python that numba compiles, as the BFS and the pibt
planner are): at 1,000 robots a tick reads every robot's row of several
hundred orders, and per-robot numpy calls cost more than the reading. Their
answers are those of the numpy version of commit 93d472f, tick for tick, on
real saturated days (``benchmarks/bench_dispatch_scale.py --real
--baseline``) and on random instances (tested); only the time changes.
"""

from __future__ import annotations

import abc
from typing import ClassVar

import numpy as np
import numpy.typing as npt

from policies.base import PolicyContext
from policies.dispatch import asnas_kernels as _kernels
from whsim.layout import UNREACHABLE, Layout
from whsim.world import NO_ORDER, WorldView

__all__ = [
    "CANDIDATES",
    "EXACT_MAX_PAIRS",
    "Asnas",
    "AsnasSwap",
    "MatrixDispatcher",
    "OrderFields",
    "asnas_columns",
    "asnas_columns_at_scale",
    "assignment_costs",
    "greedy_assign",
    "greedy_nearest",
    "nearest_columns",
    "nearest_rows",
    "pairwise_swap",
    "swap_nearest",
]

SMALL = 64
"""Instances with at most this many robot-order pairs run in plain Python:
at the seed's scale (2 robots, a few orders) a handful of numpy calls cost
more than the whole computation. Both paths give the same assignment (tested)."""

EXACT_MAX_PAIRS = 4096
"""Instances (robots x waiting orders, every robot counted) up to this size
take the exact path (:func:`assignment_costs` and each dispatcher's
``columns``), unchanged, so the seed-scale tables stay byte-identical; larger
ones take the pruned path (``columns_at_scale``). At 4096 the exact path
costs about a millisecond (64 robots, 64 orders); the shipped 50-robot
scenarios stay below it unless more than 80 orders wait."""

CANDIDATES = 16
"""Nearest orders each robot keeps on the pruned path (:func:`nearest_columns`)."""

FIELD_POOL_MAX_BYTES = 128 * 2**20
"""Memory :class:`OrderFields` may hold (uint16 per cell per waiting order on
floors under 65,535 cells): 11,700 orders on the 5,699-cell warehouse-10-20
floor, 2,900 on the 22,599-cell warehouse-20-40 (a saturated day of 1,000
robots there keeps 600 to 900 waiting). Beyond it a tick reads the fields
through ``Layout.pairwise`` instead (same costs, much slower)."""


def assignment_costs(view: WorldView, orders: np.ndarray, chaining: bool) -> np.ndarray:
    """``C[robot, j]``: travel to reach ``orders[j]``; ``UNREACHABLE`` if barred.

    Empty robots pay their distance to the order. Loaded robots pay the trip
    through the nearest entrance with ``chaining``, and cannot take an order
    without it. Unavailable robots (``view.available`` False) take none.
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
    if view.n_unavailable:  # failed, run empty or due to charge (whsim.operations)
        cost[~view.available] = UNREACHABLE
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


# ------------------------------------------------------------ the pruned path
# The kernels below are plain Python over numpy arrays, compiled with numba
# (a core dependency) at the end of the module; each loop is the definition
# of its result, so the uncompiled functions give the same answers (slowly).
_BIG = np.int64(UNREACHABLE)


def _top_k(cost, k, seed, twin, taken, out):
    """Each row's ``k`` cheapest reachable columns, by (cost, column).

    ``seed[i]`` lists columns (any, -1 for none) of row ``i``, e.g. last
    tick's list: the ``k``-th of them (topped up with the last columns when
    fewer are given) bounds the row's ``k``-th entry from above, so from the
    start only entries up to that bound enter the list. The result is the
    same whatever the seeds. A row whose ``twin`` is an earlier row (its
    index; -1 for none) equal to it copies that row's list.

    With ``out`` (one entry per row), also ASNAS step 2 in the same pass:
    in row order, each row takes its cheapest column not yet ``taken``
    (lowest column on ties) and marks it. Once every column is taken the
    pass only makes lists; a twin takes the first free column of its list,
    and reads its row only when the whole list is taken.

    Entries are compared by one key, ``cost * m + column``. The list's pass
    reads columns last first: the orders that have waited longest (the first
    columns) are mostly the ones far from every robot, so read in column
    order a row tends to get cheaper as it goes and nearly every entry would
    enter.
    """
    r, m = cost.shape
    near = np.full((r, k), -1, dtype=np.int64)
    near_cost = np.full((r, k), _BIG, dtype=np.int64)
    keys = np.empty(max(k, 1), dtype=np.int64)  # the row's list, ascending
    greedy = out.shape[0] > 0
    listed = np.full(m, -1, dtype=np.int64)  # the row whose bound counts this column
    n_free = m - np.count_nonzero(taken) if greedy else 0
    for i in range(r):
        row = cost[i]
        if twin.shape[0] > 0 and twin[i] >= 0:
            n_kept = 0
            for t in range(k):
                near[i, t], near_cost[i, t] = near[twin[i], t], near_cost[twin[i], t]
                n_kept += near[i, t] >= 0
        else:
            # While orders are free, the pass also finds the row's cheapest
            # free one (most robots of a crowd find their whole list taken).
            n_kept, best = _list_row(row, i, k, seed, listed, keys, taken if n_free else _NO_TAKEN)
            for t in range(n_kept):
                near[i, t] = keys[t] % m
                near_cost[i, t] = keys[t] // m
        if not greedy or n_free == 0:
            continue
        if twin.shape[0] > 0 and twin[i] >= 0:
            best = -1
            for t in range(n_kept):
                if not taken[near[i, t]]:
                    best = near[i, t]  # the cheapest free column: the list is a prefix
                    break
            if best < 0 and n_kept == k:
                # Every listed column is taken and more may be reachable: the row.
                best_c = _BIG
                for j in range(m):
                    if row[j] < best_c and not taken[j]:
                        best, best_c = j, row[j]
        if best >= 0:
            out[i] = best
            taken[best] = True
            n_free -= 1
    return near, near_cost


def _list_row(row, i, k, seed, listed, keys, taken):
    """Row ``i``'s ``k`` smallest keys ``cost * m + column`` into ``keys``,
    ascending (see :func:`_top_k`), and, unless ``taken`` is empty, its
    cheapest column not taken (-1 if none): ``(count, column)``."""
    m = row.shape[0]
    bound = _BIG * m - 1 if k > 0 else np.int64(-1)  # reachable keys are below _BIG * m
    if k > 0 and seed.shape[1] > 0:
        n_seeds = 0
        for t in range(seed.shape[1]):
            j = seed[i, t]
            if j >= 0 and listed[j] != i and row[j] < _BIG:
                listed[j] = i
                n_seeds = _insert(keys, n_seeds, k, np.int64(row[j]) * m + j)
        j = m - 1
        while 0 < n_seeds < k and j >= 0:
            if listed[j] != i and row[j] < _BIG:
                listed[j] = i
                n_seeds = _insert(keys, n_seeds, k, np.int64(row[j]) * m + j)
            j -= 1
        if n_seeds == k:
            bound = keys[k - 1]
    # Costs first (the row's own type), keys only for the few that pass.
    bound_c = bound // m
    n_kept = 0
    best, best_c = -1, _BIG - 1
    if taken.shape[0] == 0:
        for j in range(m - 1, -1, -1):
            if row[j] <= bound_c:
                key = np.int64(row[j]) * m + j
                if key <= bound:
                    n_kept = _insert(keys, n_kept, k, key)
                    if n_kept == k:
                        bound = keys[k - 1]
                        bound_c = bound // m
        return n_kept, best
    for j in range(m - 1, -1, -1):
        c = row[j]
        if c <= best_c and not taken[j]:
            best, best_c = j, c  # read last first: on a tie the earlier column wins
        if c <= bound_c:
            key = np.int64(c) * m + j
            if key <= bound:
                n_kept = _insert(keys, n_kept, k, key)
                if n_kept == k:
                    bound = keys[k - 1]
                    bound_c = bound // m
    return n_kept, best


def _insert(keys, n_kept, k, key):
    """Put ``key`` in its place among the first ``n_kept`` of an ascending list
    that keeps ``k``; a full list loses its largest (or ``key`` is larger)."""
    if n_kept == k:
        if key > keys[k - 1]:
            return n_kept
        p = k - 1
    else:
        p = n_kept
        n_kept += 1
    while p > 0 and keys[p - 1] > key:
        keys[p] = keys[p - 1]
        p -= 1
    keys[p] = key
    return n_kept


def _top_k_by_column(cost, k):
    """Each column's ``k`` cheapest reachable rows, by (cost, row); rows read in order."""
    r, m = cost.shape
    near = np.full((m, k), -1, dtype=np.int64)
    near_cost = np.full((m, k), _BIG, dtype=np.int64)
    n_kept = np.zeros(m, dtype=np.int64)
    last = np.full(m, _BIG if k > 0 else -1, dtype=np.int64)
    for i in range(r):
        for j in range(m):
            c = cost[i, j]
            if c >= last[j]:  # unreachable, or no cheaper than a full list's last
                continue
            if n_kept[j] == k:
                p = k - 1
            else:
                p = n_kept[j]
                n_kept[j] += 1
            while p > 0 and near_cost[j, p - 1] > c:
                near_cost[j, p] = near_cost[j, p - 1]
                near[j, p] = near[j, p - 1]
                p -= 1
            near_cost[j, p] = c
            near[j, p] = i
            if n_kept[j] == k:
                last[j] = near_cost[j, k - 1]
    return near, near_cost


_OFFERS = 8  # orders a full scan keeps per robot without one (see _offers)
_OFFER_ROOM = 16  # room for them as the round's exchanges add more


def _before(g, j, bg, bj):
    """Offer ``(g, j)`` ranks before ``(bg, bj)``: a larger gain, then an earlier order."""
    return g > bg or (g == bg and j < bj)


def _offers(cost, i, holder, own, oj, og):
    """Robot ``i``'s best :data:`_OFFERS` held orders by (gain, order) among
    those it gains by taking: their count."""
    n_kept = 0
    for j in range(cost.shape[1]):
        h = holder[j]
        if h < 0 or own[h] <= 0:
            continue
        g = own[h] - cost[i, j]
        if g <= 0:
            continue
        if n_kept == _OFFERS and not _before(g, j, og[i, n_kept - 1], oj[i, n_kept - 1]):
            continue
        p = min(n_kept, _OFFERS - 1)
        n_kept = min(n_kept + 1, _OFFERS)
        while p > 0 and _before(g, j, og[i, p - 1], oj[i, p - 1]):
            og[i, p], oj[i, p] = og[i, p - 1], oj[i, p - 1]
            p -= 1
        og[i, p], oj[i, p] = g, j
    return n_kept


def _swap_rounds(cost, a, near, near_cost, twin):
    """:func:`swap_nearest`'s rounds, in place on ``a`` (see there)."""
    r, n = cost.shape
    k = near.shape[1]
    holder = np.full(n, -1, dtype=np.int64)
    own = np.zeros(r, dtype=np.int64)  # a robot without an order costs 0
    for i in range(r):
        if a[i] >= 0:
            holder[a[i]] = i
            own[i] = cost[i, a[i]]
    size = r * k + r
    lo = np.empty(size, dtype=np.int64)
    hi = np.empty(size, dtype=np.int64)
    gain = np.empty(size, dtype=np.int64)
    used = np.zeros(r, dtype=np.bool_)
    # Each robot without an order offers the held order it gains most by
    # taking, if it gains. A scan of every held order keeps its best few
    # gainful ones, `oj` and `og`, and their bound: the last of them, or
    # (0, -1), "any gain", when fewer were found. From then on its list holds
    # exactly the held orders that rank no later than the bound, at their
    # current gains. Only the orders that changed hands in a round change
    # gains, so a round updates the list with those; the list's first is
    # the best offer, and a list that fills up, or empties above "any gain",
    # asks for a new scan (`fresh` false).
    oj = np.empty((r, _OFFER_ROOM), dtype=np.int64)
    og = np.empty((r, _OFFER_ROOM), dtype=np.int64)
    n_off = np.zeros(r, dtype=np.int64)
    bound_g = np.zeros(r, dtype=np.int64)
    bound_j = np.zeros(r, dtype=np.int64)
    fresh = np.zeros(r, dtype=np.bool_)
    moved = np.empty(r, dtype=np.int64)
    n_moved = 0
    chg = np.empty(r, dtype=np.int64)
    chg_own = np.empty(r, dtype=np.int64)
    changed = np.zeros(n, dtype=np.bool_)
    while True:
        n_cand = 0
        n_idle = 0
        for o in range(r):
            if a[o] < 0:
                n_idle += 1
            for t in range(k):
                j = near[o, t]
                if j < 0:
                    break  # the list's reachable columns end here
                h = holder[j]
                if h < 0 or h == o:
                    continue
                # o takes h's order (its candidate); h takes o's order, or none.
                cross = cost[h, a[o]] if a[o] >= 0 else 0
                g = own[o] + own[h] - near_cost[o, t] - cross
                if g > 0:
                    lo[n_cand], hi[n_cand], gain[n_cand] = min(o, h), max(o, h), g
                    n_cand += 1
        if 0 < n_idle < r:
            # The orders that changed hands last round, largest holder's cost
            # first: a gain is at most that cost, so a robot's pass over them
            # stops at the first below its bound.
            n_chg = 0
            for e in range(n_moved):
                if a[moved[e]] >= 0:
                    chg[n_chg] = a[moved[e]]
                    chg_own[n_chg] = -own[moved[e]]
                    n_chg += 1
            by_own = np.argsort(chg_own[:n_chg])
            for i in range(r):
                if a[i] >= 0:
                    continue
                if fresh[i]:
                    q = 0
                    for p in range(n_off[i]):  # the changed orders leave the list ...
                        if not changed[oj[i, p]]:
                            oj[i, q], og[i, q] = oj[i, p], og[i, p]
                            q += 1
                    n_off[i] = q
                    for e in by_own:  # ... and come back at their new gains
                        j = chg[e]
                        # A gain is at most the holder's cost (costs are >= 0).
                        if -chg_own[e] < bound_g[i] + (bound_j[i] < 0):
                            break
                        g = own[holder[j]] - cost[i, j]
                        if not (
                            _before(g, j, bound_g[i], bound_j[i])
                            or (g == bound_g[i] and j == bound_j[i])
                        ):
                            continue
                        if n_off[i] == _OFFER_ROOM:
                            fresh[i] = False
                            break
                        p = n_off[i]
                        n_off[i] += 1
                        while p > 0 and _before(g, j, og[i, p - 1], oj[i, p - 1]):
                            og[i, p], oj[i, p] = og[i, p - 1], oj[i, p - 1]
                            p -= 1
                        og[i, p], oj[i, p] = g, j
                    if n_off[i] == 0 and bound_j[i] >= 0:
                        fresh[i] = False
                t = twin[i] if twin.shape[0] > 0 else -1
                if not fresh[i] and t >= 0 and a[t] < 0:
                    # An equal row, earlier in this pass: its list holds now.
                    n_off[i], bound_g[i], bound_j[i] = n_off[t], bound_g[t], bound_j[t]
                    oj[i, : n_off[t]] = oj[t, : n_off[t]]
                    og[i, : n_off[t]] = og[t, : n_off[t]]
                    fresh[i] = True
                if not fresh[i]:
                    n_off[i] = _offers(cost, i, holder, own, oj, og)
                    fresh[i] = True
                    if n_off[i] == _OFFERS:
                        bound_g[i], bound_j[i] = og[i, _OFFERS - 1], oj[i, _OFFERS - 1]
                    else:  # every gainful order is listed
                        bound_g[i], bound_j[i] = 0, -1
                if n_off[i] > 0:
                    h = holder[oj[i, 0]]
                    lo[n_cand], hi[n_cand], gain[n_cand] = min(i, h), max(i, h), og[i, 0]
                    n_cand += 1
        if n_cand == 0:
            return a
        # Disjoint pairs, best first: largest gain, then lowest robot ids. A
        # pair listed twice has one rank; its second copy finds its robots used.
        top = gain[:n_cand].max()
        rank = (top - gain[:n_cand]) * (r * r) + lo[:n_cand] * r + hi[:n_cand]
        used[:] = False
        for e in range(n_moved):
            if a[moved[e]] >= 0:
                changed[a[moved[e]]] = False
        n_moved = 0
        for e in np.argsort(rank):
            x, y = lo[e], hi[e]
            if used[x] or used[y]:
                continue
            used[x] = used[y] = True
            a[x], a[y] = a[y], a[x]
            for z in (x, y):
                moved[n_moved] = z
                n_moved += 1
                fresh[z] = False
                if a[z] >= 0:
                    holder[a[z]] = z
                    own[z] = cost[z, a[z]]
                    changed[a[z]] = True
                else:
                    own[z] = 0


def _gather(pool, slots, slot_cols, recent, rows, row_cols, src, add, barred, sentinel, out):
    """``out[i, col]``: the pooled distance from ``src[i]`` to each order, plus ``add[i]``.

    Pool entries equal to ``sentinel`` (a compact pool's "unreachable") read
    as ``UNREACHABLE``; ``barred`` rows are ``UNREACHABLE`` throughout. When
    the pool holds the first columns in order and ``recent`` the rest (the
    usual case: ids only grow), each row is written front to back.
    """
    m1 = slots.shape[0]
    split = m1 == 0 or slot_cols[m1 - 1] == m1 - 1  # slot_cols ascend: then 0..m1-1
    for i in range(src.shape[0]):
        o = out[i]
        if barred[i]:
            o[:] = _BIG
            continue
        s = src[i]
        extra = add[i]
        line = pool[s]
        if split:
            for t in range(m1):
                v = np.int64(line[slots[t]])
                o[t] = (_BIG if v == sentinel else v) + extra
            for t in range(rows.shape[0]):
                v = np.int64(recent[rows[t], s])
                o[m1 + t] = (_BIG if v == sentinel else v) + extra
        else:
            for t in range(m1):
                v = np.int64(line[slots[t]])
                o[slot_cols[t]] = (_BIG if v == sentinel else v) + extra
            for t in range(rows.shape[0]):
                v = np.int64(recent[rows[t], s])
                o[row_cols[t]] = (_BIG if v == sentinel else v) + extra


def _place(dst, src, columns, start):
    """``dst[:, start + t] = src[:, columns[t]]``, row by row (src may be dst)."""
    for c in range(dst.shape[0]):
        for t in range(columns.shape[0]):
            dst[c, start + t] = src[c, columns[t]]


def _place_rows(dst, src, rows, start):
    """``dst[:, start + t] = src[rows[t], :]``: order-major rows into pool columns."""
    n = dst.shape[0]
    block = 256  # cells per block: the source rows' lines stay in cache across it
    for c0 in range(0, n, block):
        for t in range(rows.shape[0]):
            row = rows[t]
            for c in range(c0, min(c0 + block, n)):
                dst[c, start + t] = src[row, c]


def _c_integers(cost: np.ndarray) -> np.ndarray:
    """``cost`` as the kernels take it: C-ordered int32 (the pruned path's) or int64."""
    cost = np.asarray(cost)
    dtype = cost.dtype if cost.dtype in (np.int32, np.int64) else np.int64
    return np.ascontiguousarray(cost, dtype=dtype)


def nearest_columns(cost: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Each row's ``k`` cheapest reachable columns, cheapest first.

    Ties go to the lowest column, so a row's list is a prefix of the order
    :func:`greedy_assign` reads it in: cost, then column.

    Returns:
        ``(columns, costs)``, both ``(rows, min(k, columns))``; entries past a
        row's reachable columns are -1 and ``UNREACHABLE``.
    """
    cost = _c_integers(cost)
    return _top_k(cost, min(k, cost.shape[1]), _NO_SEED, _NO_TWIN, _NO_TAKEN, _NO_OUT)


def nearest_rows(cost: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """``nearest_columns(cost.T, k)`` without the transposed copy: each column's rows."""
    cost = _c_integers(cost)
    return _top_k_by_column(cost, min(k, cost.shape[0]))


def greedy_nearest(
    cost: np.ndarray, k: int, seed: np.ndarray | None = None, twin: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`nearest_columns` and :func:`greedy_assign` in one pass over ``cost``.

    Args:
        cost: ``(rows, columns)`` integer costs.
        k: Length of the lists.
        seed: Optional ``(rows, s)`` columns (-1 for none) believed near each
            row, e.g. its list of the last tick: with ``k`` of them the pass
            starts from their bound and most entries never enter the list.
            The result is the same whatever the seeds.
        twin: Optional, per row: an earlier row equal to it (its index), or
            -1; a twin copies that row's list (robots on one cell, e.g. an
            entrance, have equal rows).

    Returns:
        ``(columns, costs, assignment)``: each row's ``k`` nearest columns and
        their costs, and greedy's column for each row (or -1), exactly
        :func:`greedy_assign`'s.
    """
    cost = _c_integers(cost)
    r, m = cost.shape
    out = np.full(r, -1, dtype=np.int64)
    seed = _NO_SEED if seed is None else np.asarray(seed, dtype=np.int64)
    twin = _NO_TWIN if twin is None else np.asarray(twin, dtype=np.int64)
    taken = np.zeros(m, dtype=np.bool_)
    near, near_cost = _top_k(cost, min(k, m), seed, twin, taken, out)
    return near, near_cost, out


def swap_nearest(
    cost: np.ndarray,
    columns: np.ndarray,
    nearest: np.ndarray,
    nearest_cost: np.ndarray,
    twin: np.ndarray | None = None,
) -> np.ndarray:
    """Steps 3-4 over candidate pairs, in rounds of disjoint exchanges.

    The candidate pairs are: robot ``o`` and the robot holding one of ``o``'s
    ``nearest`` columns; and a robot without an order and the holder of the
    order it would gain most by taking (far orders included: after greedy,
    orders that ended up with a far robot are exactly where an idle robot
    helps). Each round computes the gain of exchanging every candidate
    pair's orders (a robot without an order costs 0, as in
    :func:`pairwise_swap`) and applies, at once, the improving pairs taken
    best first (largest gain, then lowest robot ids) and skipping any that
    shares a robot with one already taken. Pairs that share no robot do not
    change each other's gains, so applying them together is applying them
    one by one, best first. It ends when no candidate pair gains.

    Differs from :func:`pairwise_swap` in two ways: a pair of robots that
    both hold orders, neither among the other's candidates, is never tried,
    and a round applies several exchanges where the exact path would
    recompute after the first. Like it, it only exchanges orders (the
    assigned set stays greedy's), never gives a robot an unreachable order,
    and strictly lowers the cost with every exchange.

    ``twin`` (per row, an earlier equal row or -1; see :func:`greedy_nearest`)
    only saves work: a robot without an order copies the offers of an equal
    row without one.
    """
    cost = _c_integers(cost)
    a = np.array(columns, dtype=np.int64)
    twin = _NO_TWIN if twin is None else np.asarray(twin, dtype=np.int64)
    near = np.asarray(nearest, dtype=np.int64)
    return _swap_rounds(cost, a, near, np.asarray(nearest_cost, dtype=np.int64), twin)


def asnas_columns_at_scale(
    cost: np.ndarray,
    swap: bool,
    k: int = CANDIDATES,
    seed: np.ndarray | None = None,
    twin: np.ndarray | None = None,
) -> np.ndarray:
    """ASNAS steps 1-4 on the pruned path: the column of each robot, or -1.

    Steps 1-2 give exactly :func:`greedy_assign`'s result; with ``swap``,
    steps 3-4 are :func:`swap_nearest` over each robot's ``k`` nearest orders.
    ``seed`` and ``twin`` only save work (see :func:`greedy_nearest`).
    """
    return _asnas_at_scale(cost, swap, k, seed, twin)[0]


def _asnas_at_scale(
    cost: np.ndarray, swap: bool, k: int, seed: np.ndarray | None, twin: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`asnas_columns_at_scale`, and each row's nearest columns."""
    near, near_cost, columns = greedy_nearest(cost, k, seed, twin)
    if swap and cost.shape[0] > 1:
        columns = swap_nearest(cost, columns, near, near_cost, twin)
    return columns, near


class OrderFields:
    """The waiting orders' distance fields, kept from tick to tick.

    ``pool[cell, slot]`` is the BFS distance from ``cell`` to the order in
    ``slot``: cell-major, so a robot's costs to every order are one row and
    a tick's matrix is one row read per robot. Each tick :meth:`costs` drops
    the orders no longer waiting and copies in the fields of new ones, one
    ``Layout.distance_field`` read per order over its whole wait. It holds
    copies, not the layout's cached arrays, so the layout may evict its
    fields at will; the copies are at most ``max_bytes``. On floors of fewer
    than 65,535 cells every finite distance fits in 16 bits, so the copies
    are ``uint16`` (65,535 standing for ``UNREACHABLE``): half the memory and
    half the bytes a tick reads.

    Writing one column of a cell-major array touches a cache line per cell,
    so new orders first go to a small order-major block, ``recent`` (one
    contiguous row each), read there column by column; when it is full its
    live rows move to the pool in one blocked transpose, into the slots after
    the last used one. When those run out the live slots are packed to the
    front, in place while that frees at least half the pool, else into a
    pool twice the live orders (at most ``max_bytes``): a packing, which
    moves every live column, comes once per half a pool of arrivals.

    Args:
        layout: The floor; a pool serves one world's orders (ids are per world).
        max_bytes: Memory the pool may hold.
        recent: Orders the order-major block holds before it is moved.
    """

    def __init__(
        self, layout: Layout, max_bytes: int = FIELD_POOL_MAX_BYTES, recent: int = 64
    ) -> None:
        self.layout = layout
        n = layout.n_cells
        compact = n < np.iinfo(np.uint16).max  # finite distances are < n
        self._dtype = np.dtype(np.uint16 if compact else np.int32)
        self._sentinel = int(np.iinfo(np.uint16).max) if compact else UNREACHABLE
        self.max_slots = max(1, max_bytes // (self._dtype.itemsize * n))
        self._pool = np.empty((n, 0), dtype=self._dtype)
        self._held = np.empty(0, dtype=np.int64)  # order id in each pool slot, -1 when free
        self._top = 0  # pool slots from here on are unused since the last packing
        self._recent = np.empty((recent, n), dtype=self._dtype)
        self._recent_ids = np.full(recent, -1, dtype=np.int64)
        self._n_recent = 0
        self._out = np.empty(0, dtype=np.int64)  # the cost matrix's buffer

    def _store(self, cell: int, out: np.ndarray) -> None:
        """Write the order's field as the pool stores it (``UNREACHABLE`` as the sentinel)."""
        np.minimum(self.layout.distance_field(cell), self._sentinel, out=out, casting="unsafe")

    def _sync(self, orders: np.ndarray, cells: np.ndarray) -> tuple[np.ndarray, ...]:
        """Hold exactly ``orders`` (ascending ids, at ``cells``).

        Returns ``(pool_slots, pool_columns, recent_rows, recent_columns)``:
        where each order's field is, and its column in ``orders``.
        """
        m = len(orders)
        known = np.zeros(m, dtype=bool)
        for ids in (self._held[: self._top], self._recent_ids[: self._n_recent]):
            pos = np.minimum(np.searchsorted(orders, ids), max(m - 1, 0))
            waiting = (ids >= 0) & (orders[pos] == ids) if m else np.zeros(len(ids), bool)
            ids[~waiting] = -1  # taken or lost: dropped at the next move or packing
            known[pos[waiting]] = True
        new = np.flatnonzero(~known)
        if len(new):
            if self._n_recent + len(new) > len(self._recent_ids):
                self._flush()
            if len(new) > len(self._recent_ids):  # a burst: straight to the pool
                self._reserve(len(new))
                fields = np.empty((len(new), self.layout.n_cells), dtype=self._dtype)
                for t, cell in enumerate(cells[new].tolist()):
                    self._store(cell, fields[t])
                _place_rows(self._pool, fields, np.arange(len(new)), self._top)
                self._held[self._top : self._top + len(new)] = orders[new]
                self._top += len(new)
            else:
                start = self._n_recent
                for t, cell in enumerate(cells[new].tolist()):
                    self._store(cell, self._recent[start + t])
                self._recent_ids[start : start + len(new)] = orders[new]
                self._n_recent = start + len(new)
        out = []
        for ids in (self._held[: self._top], self._recent_ids[: self._n_recent]):
            where = np.flatnonzero(ids >= 0)
            where = where[np.argsort(ids[where], kind="stable")]
            out += [where, np.searchsorted(orders, ids[where])]
        return tuple(out)

    def _flush(self) -> None:
        """Move the live rows of ``recent`` into the pool."""
        live = np.flatnonzero(self._recent_ids[: self._n_recent] >= 0)
        if len(live):
            self._reserve(len(live))
            _place_rows(self._pool, self._recent, live, self._top)
            self._held[self._top : self._top + len(live)] = self._recent_ids[live]
            self._top += len(live)
        self._recent_ids[:] = -1
        self._n_recent = 0

    def _reserve(self, arriving: int) -> None:
        """Make room for ``arriving`` more slots after ``_top``: pack, and grow if need be."""
        size = len(self._held)
        if self._top + arriving <= size:
            return
        live = np.flatnonzero(self._held[: self._top] >= 0)
        need = len(live) + arriving  # at most max_slots: costs() checked that all fit
        if need <= size // 2 or size == self.max_slots:
            # Packing in place frees half the pool or more: the next packing
            # is at least size / 2 arrivals away. The live slots
            # before the first free one stay where they are (the oldest
            # orders, far from every robot, wait longest).
            stay = int(np.argmax(live != np.arange(len(live)))) if len(live) else 0
            if len(live) and live[-1] == len(live) - 1:
                stay = len(live)
            _place(self._pool, self._pool, live[stay:], stay)
            held = self._held
        else:
            size = min(max(2 * need, 64), self.max_slots)
            pool = np.empty((self.layout.n_cells, size), dtype=self._dtype)
            _place(pool, self._pool, live, 0)
            held = np.full(size, -1, dtype=np.int64)
            self._pool = pool
        held[: len(live)] = self._held[live]
        held[len(live) :] = -1
        self._held, self._top = held, len(live)

    def costs(
        self,
        view: WorldView,
        orders: np.ndarray,
        robots: np.ndarray,
        chaining: bool,
        dtype: npt.DTypeLike = np.int64,
    ) -> np.ndarray | None:
        """``assignment_costs(view, orders, chaining)[robots]``, from the pool.

        ``dtype`` may be ``int32`` (every cost fits: a distance plus a
        distance to an entrance, each at most ``UNREACHABLE``), half the bytes
        to write and read. The matrix lives in a buffer that the next call
        overwrites (fresh megabyte arrays each tick cost page faults that can
        exceed the work).

        Returns None, and changes nothing, when the orders do not fit in
        ``max_bytes`` (then ``Layout.pairwise`` is the way).
        """
        m = len(orders)
        if m > self.max_slots:
            return None
        slots, slot_cols, rows, row_cols = self._sync(orders, view.order_cell[orders])
        layout = view.layout
        cells = view.robot_cell[robots]
        loaded = view.robot_load[robots] != NO_ORDER
        src, add = cells, np.zeros(len(robots), dtype=np.int64)
        if chaining and np.count_nonzero(loaded):
            # A loaded robot's trip runs through the entrance where it drops off.
            src = np.where(loaded, layout.nearest_entrance[cells], cells)
            add = np.where(loaded, layout.entrance_distance[cells], 0).astype(np.int64)
        barred = loaded if not chaining else np.zeros(len(robots), dtype=bool)
        size = len(robots) * m
        dtype = np.dtype(dtype)
        if self._out.size < size or self._out.dtype != dtype:
            self._out = np.empty(2 * size, dtype=dtype)
        out = self._out[:size].reshape(len(robots), m)
        _gather(self._pool, slots, slot_cols, self._recent, rows, row_cols,
                src, add, barred, self._sentinel, out)  # fmt: skip
        return out


class MatrixDispatcher(abc.ABC):
    """Base of the dispatchers that re-plan every tick from the cost matrix.

    Each tick it builds :func:`assignment_costs` over the waiting orders and
    asks :meth:`columns` for the order column of each robot. The assignment
    is a function of the current state alone, so a robot may be reassigned
    on its way.

    Instances with more than :attr:`exact_max_pairs` robot-order pairs
    (:data:`EXACT_MAX_PAIRS` for ASNAS) take the pruned path instead: costs only for the
    robots that may take an order, read from :class:`OrderFields`, and
    :meth:`columns_at_scale`. Between ticks it keeps only caches (the order
    fields, the last answer with the state it answered, each robot's last
    nearest orders as seeds), never anything that changes an answer.

    Args:
        chaining: Let a loaded robot be assigned its next order, costed
            through the entrance where it drops off.
    """

    needs_every_tick: ClassVar[bool] = False
    exact_max_pairs: float = EXACT_MAX_PAIRS
    """Largest robots x orders that takes the exact path (per class; an
    instance may raise it, e.g. to time the exact path at scale)."""

    def __init__(self, chaining: bool = False) -> None:
        self.chaining = chaining
        self._view: WorldView | None = None
        self._fields: OrderFields | None = None
        self._last: tuple[np.ndarray, ...] | None = None
        self._near: np.ndarray | None = None  # each robot's last nearest orders (ids)
        self._tick: tuple[np.ndarray, ...] | None = None  # (orders, robots, cells, loaded)
        self._column_of = np.empty(0, dtype=np.int64)  # see _seeds
        self._columned = np.empty(0, dtype=np.int64)
        self._fast: tuple | None = None  # (view, arguments of a compiled exact path)

    def reset(self, view: WorldView, rng: np.random.Generator, context: PolicyContext) -> None:
        """Drop the previous day's caches (order ids are per world); nothing else to prepare."""
        self._view = None

    @abc.abstractmethod
    def columns(self, cost: np.ndarray) -> np.ndarray:
        """The column (order) of each robot, or -1: each dispatcher's own rule."""

    def _compiled_call(
        self, view: WorldView, kind: int, own_assign: object, swap: bool, max_pairs: float
    ) -> tuple | None:
        """A subclass's ``compiled_exact`` tuple: ``(kind, *kernel arguments,
        chaining, swap, max_pairs)``, or None when ``assign`` is not
        ``own_assign`` (a subclass's own) or ``_kernel_args`` has none."""
        if type(self).assign is not own_assign:
            return None
        args = self._kernel_args(view)
        if args is None:
            return None
        return (kind, *args, bool(self.chaining), bool(swap), float(max_pairs))

    def columns_at_scale(self, cost: np.ndarray) -> np.ndarray:
        """:meth:`columns` on the pruned path; by default the same rule.

        ``cost`` has only the rows of the robots that may take an order.
        """
        return self.columns(cost)

    def assign(self, view: WorldView) -> np.ndarray:
        """Recompute the whole assignment from the current state."""
        orders = view.waiting_orders()
        out = np.full(view.n_robots, NO_ORDER, dtype=np.int64)
        if len(orders) == 0:
            return out
        if view.n_robots * len(orders) > self.exact_max_pairs:
            return self._assign_at_scale(view, orders)
        columns = self.columns(assignment_costs(view, orders, self.chaining))
        has = columns >= 0
        out[has] = orders[columns[has]]
        return out

    def _assign_at_scale(self, view: WorldView, orders: np.ndarray) -> np.ndarray:
        fields = self._fields
        if view is not self._view or fields is None:
            # Another world (a new day, or a test's): its order ids are its own.
            fields = self._fields = OrderFields(view.layout)
            self._view, self._last, self._near = view, None, None
        loaded = view.robot_load != NO_ORDER
        # Without chaining a loaded robot's row is all UNREACHABLE: it takes
        # no order and no exchange, so it is left out of the matrix.
        robots = np.arange(view.n_robots) if self.chaining else np.flatnonzero(~loaded)
        if view.n_unavailable:  # unavailable robots take no order (whsim.operations)
            robots = robots[view.available[robots]]
        cells = view.robot_cell[robots]
        # The answer is a function of this state alone: the same state, the
        # same answer (the usual tick of a fleet that waits for orders).
        state = (orders, robots, cells, loaded[robots])
        if self._last is not None and all(
            np.array_equal(x, y) for x, y in zip(state, self._last[1:], strict=True)
        ):
            return self._last[0].copy()
        out = np.full(view.n_robots, NO_ORDER, dtype=np.int64)
        if len(robots):
            cost = fields.costs(view, orders, robots, self.chaining, dtype=np.int32)
            if cost is None:
                cost = assignment_costs(view, orders, self.chaining)[robots]
            self._tick = (orders, robots, cells, loaded[robots])
            try:
                columns = self.columns_at_scale(cost)
            finally:
                self._tick = None
            has = columns >= 0
            out[robots[has]] = orders[columns[has]]
        self._last = (out.copy(), orders.copy(), robots, cells.copy(), loaded[robots])
        return out

    def _twins(self) -> np.ndarray | None:
        """Per row, an earlier row with the same robot cell and load (so the
        same costs), or -1; None outside :meth:`_assign_at_scale`."""
        if self._tick is None:
            return None
        cells, loaded = self._tick[2:]
        # Only an entrance holds two robots: the others have no twin.
        shared = np.flatnonzero(self._view.layout.is_entrance[cells])
        if len(shared) < 2:
            return None
        key = 2 * cells[shared] + loaded[shared]
        _, first, inverse = np.unique(key, return_index=True, return_inverse=True)
        twin = np.full(len(cells), -1, dtype=np.int64)
        twin[shared] = np.where(first[inverse] == np.arange(len(key)), -1, shared[first[inverse]])
        return twin

    def _seeds(self) -> np.ndarray | None:
        """This tick's columns of each row's last nearest orders still waiting (a
        hint for :func:`greedy_nearest`); None outside :meth:`_assign_at_scale`."""
        if self._tick is None or self._near is None:
            return None
        orders, robots = self._tick[:2]
        # column_of[id]: the order's column now, -1 if not waiting; its last
        # entry stays -1, so an id of -1 (no order) reads -1.
        need = int(orders[-1]) + 2
        if len(self._column_of) < need:
            self._column_of = np.full(2 * need, -1, dtype=np.int64)
        else:
            self._column_of[self._columned] = -1
        self._column_of[orders] = np.arange(len(orders))
        self._columned = orders
        return self._column_of[self._near[robots]]

    def _keep(self, near: np.ndarray) -> None:
        """Remember each row's nearest columns, as order ids, for the next tick's seeds."""
        if self._tick is None:
            return
        orders, robots = self._tick[:2]
        if self._near is None or self._near.shape[1] != near.shape[1]:
            self._near = np.full((self._view.n_robots, near.shape[1]), -1, dtype=np.int64)
        self._near[robots] = np.where(near >= 0, orders[np.maximum(near, 0)], -1)


class Asnas(MatrixDispatcher):
    """ASNAS without swap: each robot in id order takes its closest order (seed 000).

    Args:
        chaining: Let a loaded robot be assigned its next order, costed
            through the entrance where it drops off.
    """

    name: ClassVar[str] = "asnas"
    swap: ClassVar[bool] = False

    @property
    def pure(self) -> bool:
        """Its answer is a function of the robots' cells and loads and the
        waiting orders alone (not of time, history or a random stream), and
        asking changes nothing: the engine may skip ticks that repeat a state
        (see ``DayEngine``). A subclass with its own :meth:`assign` (which may
        count or log its calls) is not taken to be pure unless it says so."""
        return type(self).assign is Asnas.assign

    def assign(self, view: WorldView) -> np.ndarray:
        """Recompute the whole assignment from the current state.

        On the exact path over a floor with an all-pairs table, one compiled
        call (:func:`~policies.dispatch.asnas_kernels.asnas_exact`) gives
        :meth:`MatrixDispatcher.assign`'s answer (tested), without its dozen
        numpy calls on two-element arrays; a subclass with its own
        :meth:`columns` keeps the array path.
        """
        fast = self._fast
        if fast is None or fast[0] is not view:
            fast = self._fast = (view, self._kernel_args(view))
        if fast[1] is not None and not view.n_unavailable:
            out = np.empty(view.n_robots, dtype=np.int64)
            # order_cell is read each tick: the world rebinds it as orders grow.
            if _kernels.asnas_exact(*fast[1], view.order_cell, self.chaining, self.swap,
                                    float(self.exact_max_pairs), out):  # fmt: skip
                return out
        return super().assign(view)

    def compiled_exact(self, view: WorldView) -> tuple | None:
        """What a compiled fleet loop needs to call this dispatcher's exact path itself.

        Returns:
            ``(kind, all_pairs, cell_order, robot_cell, robot_load,
            nearest_entrance, entrance_distance, chaining, swap, max_pairs)``,
            ``kind`` 0 (``policies.fleet_loop.ASNAS``): :meth:`assign` on
            ``view`` is then
            :func:`~policies.dispatch.asnas_kernels.asnas_exact` with these
            and the view's ``order_cell``, wherever that call answers (it
            declines past ``max_pairs``), while no robot is unavailable. None
            when :meth:`assign` or :meth:`columns` is a subclass's own, or
            there is no compiled exact path on this floor.
        """
        return self._compiled_call(view, 0, Asnas.assign, self.swap, self.exact_max_pairs)

    def _kernel_args(self, view: WorldView) -> tuple | None:
        """The fixed arguments of the compiled exact path for ``view``, or None without one."""
        if type(self).columns is not Asnas.columns:
            return None
        return _kernels.exact_kernel_args(view)

    def columns(self, cost: np.ndarray) -> np.ndarray:
        """Steps 1-2 (and 3-4 with swap) of ASNAS."""
        return asnas_columns(cost, self.swap)

    def columns_at_scale(self, cost: np.ndarray) -> np.ndarray:
        """Steps 1-4 on the pruned path (see :func:`asnas_columns_at_scale`)."""
        seed, twin = self._seeds(), self._twins()
        columns, near = _asnas_at_scale(cost, self.swap, CANDIDATES, seed, twin)
        self._keep(near)
        return columns


class AsnasSwap(Asnas):
    """ASNAS with swap: greedy, then pairwise swaps while strictly cheaper (seed 000).

    Args:
        chaining: Let a loaded robot be assigned its next order, costed
            through the entrance where it drops off.
    """

    name: ClassVar[str] = "asnas-swap"
    swap: ClassVar[bool] = True


_NO_SEED = np.zeros((0, 0), dtype=np.int64)
_NO_TWIN = np.zeros(0, dtype=np.int64)
_NO_TAKEN = np.zeros(0, dtype=np.bool_)
_NO_OUT = np.zeros(0, dtype=np.int64)

try:  # compiled: the pruned path's loops run over every robot and order each tick
    from numba import njit

    _insert = njit(cache=True, inline="always")(_insert)
    _list_row = njit(cache=True)(_list_row)
    _top_k = njit(cache=True)(_top_k)
    _top_k_by_column = njit(cache=True)(_top_k_by_column)
    _before = njit(cache=True, inline="always")(_before)
    _offers = njit(cache=True)(_offers)
    _swap_rounds = njit(cache=True)(_swap_rounds)
    _gather = njit(cache=True)(_gather)
    _place = njit(cache=True)(_place)
    _place_rows = njit(cache=True)(_place_rows)
except ImportError:  # pragma: no cover - numba is a core dependency; the loops are the reference
    pass
