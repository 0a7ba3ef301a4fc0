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
* Each robot keeps its :data:`CANDIDATES` nearest orders
  (:func:`nearest_columns`). Step 2 walks those lists and falls back to the
  robot's whole row only when all its candidates are taken, so the greedy
  assignment is exactly :func:`greedy_assign`'s (``asnas`` gives the same
  answer on both paths).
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
"""

from __future__ import annotations

import abc
from typing import ClassVar

import numpy as np

from policies.base import PolicyContext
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
    "greedy_assign_nearest",
    "nearest_columns",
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
"""Memory :class:`OrderFields` may hold (int32 per cell per waiting order):
11,000 orders on the 5,699-cell warehouse-10-20 floor. Beyond it a tick reads
the fields through ``Layout.pairwise`` instead (same costs, slower)."""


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


# ------------------------------------------------------------ the pruned path
def nearest_columns(cost: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Each row's ``k`` cheapest reachable columns, cheapest first.

    Ties go to the lowest column, so a row's list is a prefix of the order
    :func:`greedy_assign` reads it in: cost, then column.

    Returns:
        ``(columns, costs)``, both ``(rows, min(k, columns))``; entries past a
        row's reachable columns are -1 and ``UNREACHABLE``.
    """
    m = cost.shape[1]
    k = min(k, m)
    # One integer key per entry, cost * m + column, orders by (cost, column)
    # and has no ties, so the partition keeps the same k columns whatever
    # its internal order. A C-ordered copy: a transposed input's rows become
    # contiguous for the partition.
    key = np.minimum(cost, UNREACHABLE, dtype=np.int64, order="C")
    key *= m
    key += np.arange(m, dtype=np.int64)
    if k < m:
        key.partition(k - 1, axis=1)  # in place: np.partition would copy the matrix
        key = key[:, :k]
    key.sort(axis=1)
    near = key % m
    near_cost = key // m
    near[near_cost >= UNREACHABLE] = -1
    return near, near_cost


def greedy_assign_nearest(cost: np.ndarray, nearest: np.ndarray) -> np.ndarray:
    """:func:`greedy_assign` through each row's candidate list; the same result.

    A robot takes the first of its ``nearest`` columns (from
    :func:`nearest_columns`) still free. That is its closest free column,
    because every column that sorts before it is in the list and taken. Only
    a robot that finds its whole list taken reads its full row.
    """
    n_robots, n = cost.shape
    out = np.full(n_robots, -1, dtype=np.int64)
    taken = [False] * n  # a list: the loop reads it once per candidate
    # UNREACHABLE on taken columns: a full row's argmin skips them.
    penalty = np.zeros(n, dtype=np.int64)
    n_free = n
    longer = nearest.shape[1] < n  # a row may have reachable columns past its list
    for i, row in enumerate(nearest.tolist()):
        if n_free == 0:
            break
        for j in row:
            if j < 0 or not taken[j]:
                break  # the closest free column, or nothing reachable is left
        else:
            j = -1
            if longer:
                masked = cost[i] + penalty
                j = int(masked.argmin())  # the method: a third of np.argmin's overhead
                if masked[j] >= UNREACHABLE:
                    j = -1
        if j >= 0:
            out[i] = j
            taken[j] = True
            penalty[j] = UNREACHABLE
            n_free -= 1
    return out


_NO_RANK = np.iinfo(np.int64).max


def _greedy_pairs(
    lo: np.ndarray, hi: np.ndarray, gain: np.ndarray, n_robots: int
) -> tuple[np.ndarray, np.ndarray]:
    """Disjoint pairs, best first: largest gain, then lowest robot ids.

    The greedy matching by rank, built in passes: a pass keeps every pair
    that is the best of both its robots (the best remaining pair always is),
    then drops the pairs that share a robot with a kept one. A pair listed
    twice has one rank and is kept once.

    Returns:
        ``(lo, hi)`` of the kept pairs, ``lo`` ascending.
    """
    rank = (int(gain.max()) - gain) * (n_robots * n_robots) + lo * n_robots + hi
    best = np.empty(n_robots, dtype=np.int64)
    used = np.zeros(n_robots, dtype=bool)
    partner = np.full(n_robots, -1, dtype=np.int64)
    while len(rank):
        best.fill(_NO_RANK)
        np.minimum.at(best, lo, rank)
        np.minimum.at(best, hi, rank)
        mine = (best[lo] == rank) & (best[hi] == rank)
        # A pair listed twice writes the same partner twice: order moot.
        partner[lo[mine]] = hi[mine]
        used[lo[mine]] = True
        used[hi[mine]] = True
        rest = ~(used[lo] | used[hi])
        lo, hi, rank = lo[rest], hi[rest], rank[rest]
    kept = np.flatnonzero(partner >= 0)
    return kept, partner[kept]


def swap_nearest(
    cost: np.ndarray, columns: np.ndarray, nearest: np.ndarray, nearest_cost: np.ndarray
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
    shares a robot with one already taken (:func:`_greedy_pairs`). Pairs
    that share no robot do not change each other's gains, so applying them
    together is applying them one by one, best first. It ends when no
    candidate pair gains; only the entries that touch an exchanged robot or
    order are recomputed between rounds.

    Differs from :func:`pairwise_swap` in two ways: a pair of robots that
    both hold orders, neither among the other's candidates, is never tried,
    and a round applies several exchanges where the exact path would
    recompute after the first. Like it, it only exchanges orders (the
    assigned set stays greedy's), never gives a robot an unreachable order,
    and strictly lowers the cost with every exchange.
    """
    n_robots, n = cost.shape
    flat = np.ascontiguousarray(cost).ravel()
    a = columns.copy()
    rows = np.arange(n_robots, dtype=np.int64)
    # Entry e: robot o[e] could take order j[e] (its candidate) from the
    # robot holding it; c_oj[e] is that cost.
    o = np.repeat(rows, nearest.shape[1])
    j = nearest.ravel()
    c_oj = nearest_cost.ravel()
    listed = j >= 0
    o, j, c_oj = o[listed], j[listed], c_oj[listed]
    holder = np.full(n, -1, dtype=np.int64)
    has = a >= 0
    holder[a[has]] = rows[has]
    own = np.where(has, flat[rows * n + np.maximum(a, 0)], 0)  # a robot without an order: 0
    gain = np.zeros(len(o), dtype=np.int64)
    in_pair = np.zeros(n_robots, dtype=bool)
    held_by_pair = np.zeros(n + 1, dtype=bool)  # index n: "no order"
    stale = np.arange(len(o))
    while True:
        # An entry's gain reads a[o], own[o], holder[j] and own[holder]:
        # only entries touching a robot or an order of the last round change.
        so, sj = o[stale], j[stale]
        h = holder[sj]
        ok = (h >= 0) & (h != so)
        h = np.where(ok, h, 0)
        a_o = a[so]
        # o takes h's order (its candidate); h takes o's order, or none.
        cross = np.where(a_o >= 0, flat[h * n + np.maximum(a_o, 0)], 0)
        gain[stale] = np.where(ok, own[so] + own[h] - c_oj[stale] - cross, 0)
        up = np.flatnonzero(gain > 0)
        po, ph, g = o[up], holder[j[up]], gain[up]
        # A robot without an order may take any held order, near or not: its
        # holder's cost minus its own. Each such robot offers its best one.
        idle = np.flatnonzero(a < 0)
        if len(idle) and len(idle) < n_robots:
            held = np.flatnonzero(holder >= 0)
            offer = own[holder[held]] - cost[idle][:, held]
            best_j = np.argmax(offer, axis=1)  # the earliest order on ties
            best_g = offer[np.arange(len(idle)), best_j]
            takes = best_g > 0
            po = np.concatenate([po, idle[takes]])
            ph = np.concatenate([ph, holder[held[best_j[takes]]]])
            g = np.concatenate([g, best_g[takes]])
        if not len(g):
            break
        lo, hi = _greedy_pairs(np.minimum(po, ph), np.maximum(po, ph), g, n_robots)
        a[lo], a[hi] = a[hi], a[lo]  # fancy reads copy: a true exchange
        moved = np.concatenate([lo, hi])
        in_pair[:] = False
        in_pair[moved] = True
        mine_now = a[moved]
        holder[mine_now[mine_now >= 0]] = moved[mine_now >= 0]
        own[moved] = np.where(mine_now >= 0, flat[moved * n + np.maximum(mine_now, 0)], 0)
        held_by_pair[:] = False
        held_by_pair[mine_now] = True  # -1 lands on index n, never a candidate
        stale = np.flatnonzero(in_pair[o] | held_by_pair[j])
    return a


def asnas_columns_at_scale(cost: np.ndarray, swap: bool, k: int = CANDIDATES) -> np.ndarray:
    """ASNAS steps 1-4 on the pruned path: the column of each robot, or -1.

    Steps 1-2 give exactly :func:`greedy_assign`'s result; with ``swap``,
    steps 3-4 are :func:`swap_nearest` over each robot's ``k`` nearest orders.
    """
    nearest, near_cost = nearest_columns(cost, k)
    columns = greedy_assign_nearest(cost, nearest)
    if swap and cost.shape[0] > 1:
        columns = swap_nearest(cost, columns, nearest, near_cost)
    return columns


class OrderFields:
    """The waiting orders' distance fields, kept from tick to tick.

    ``pool[cell, slot]`` is the BFS distance from ``cell`` to the order in
    ``slot``: cell-major, so a robot's costs to every order are one row and
    a tick's matrix is one row read per robot. Each tick :meth:`costs` drops
    the orders no longer waiting and copies in the fields of new ones, one
    ``Layout.distance_field`` read per order over its whole wait. It holds
    copies, not the layout's cached arrays, so the layout may evict its
    fields at will; the copies are at most ``max_bytes``.

    Writing one column of a cell-major array touches a cache line per cell,
    so new orders first go to a small order-major block, ``recent`` (one
    contiguous row each), read there column by column; when it is full its
    live rows move to the pool in one blocked transpose, into the slots after
    the last used one. When those run out the live slots are packed to the
    front and the pool grows to twice the live orders (a copy every few
    dozen ticks).

    Args:
        layout: The floor; a pool serves one world's orders (ids are per world).
        max_bytes: Memory the pool may hold.
        recent: Orders the order-major block holds before it is moved.
    """

    def __init__(
        self, layout: Layout, max_bytes: int = FIELD_POOL_MAX_BYTES, recent: int = 64
    ) -> None:
        self.layout = layout
        self.max_slots = max(1, max_bytes // (4 * layout.n_cells))
        n = layout.n_cells
        self._pool = np.empty((n, 0), dtype=np.int32)
        self._held = np.empty(0, dtype=np.int64)  # order id in each pool slot, -1 when free
        self._top = 0  # pool slots from here on are unused since the last packing
        self._recent = np.empty((recent, n), dtype=np.int32)
        self._recent_ids = np.full(recent, -1, dtype=np.int64)
        self._n_recent = 0
        self._picked = np.empty(0, dtype=np.int32)  # scratch for costs()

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
            fields = [self.layout.distance_field(cell) for cell in cells[new].tolist()]
            if len(new) > len(self._recent_ids):  # a burst: straight to the pool
                self._reserve(len(new))
                self._pool[:, self._top : self._top + len(new)] = np.stack(fields, axis=1)
                self._held[self._top : self._top + len(new)] = orders[new]
                self._top += len(new)
            else:
                start, stop = self._n_recent, self._n_recent + len(new)
                self._recent[start:stop] = fields
                self._recent_ids[start:stop] = orders[new]
                self._n_recent = stop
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
            stop = self._top + len(live)
            self._pool[:, self._top : stop] = self._recent[live].T
            self._held[self._top : stop] = self._recent_ids[live]
            self._top = stop
        self._recent_ids[:] = -1
        self._n_recent = 0

    def _reserve(self, arriving: int) -> None:
        """Make room for ``arriving`` more slots after ``_top``: pack, and grow if need be."""
        if self._top + arriving <= len(self._held):
            return
        live = np.flatnonzero(self._held[: self._top] >= 0)
        need = len(live) + arriving
        size = len(self._held)
        if need > size // 2:
            size = min(max(2 * need, 64), self.max_slots)  # need <= max_slots: all wait
        pool = np.empty((self.layout.n_cells, size), dtype=np.int32)
        pool[:, : len(live)] = self._pool[:, live]
        held = np.full(size, -1, dtype=np.int64)
        held[: len(live)] = self._held[live]
        self._pool, self._held, self._top = pool, held, len(live)

    def costs(
        self, view: WorldView, orders: np.ndarray, robots: np.ndarray, chaining: bool
    ) -> np.ndarray | None:
        """``assignment_costs(view, orders, chaining)[robots]``, from the pool.

        Returns None, and changes nothing, when the orders do not fit in
        ``max_bytes`` (then ``Layout.pairwise`` is the way).
        """
        m = len(orders)
        if m > self.max_slots:
            return None
        slots, slot_cols, rows_, row_cols = self._sync(orders, view.order_cell[orders])
        layout = view.layout
        cells = view.robot_cell[robots]
        loaded = view.robot_load[robots] != NO_ORDER
        any_loaded = bool(np.count_nonzero(loaded))
        src = np.where(loaded, layout.nearest_entrance[cells], cells) if any_loaded else cells
        # Pool columns: whole rows (the used slots), then the columns, so the
        # result is C-ordered (a fancy index on the second axis would not be,
        # and every row operation downstream would run strided). The column
        # take writes to a buffer kept between ticks: fresh large arrays
        # each tick cost page faults that can exceed the work.
        r, m1 = len(src), len(slots)
        if self._picked.size < r * m1:
            self._picked = np.empty(2 * r * m1, dtype=np.int32)
        picked = self._picked[: r * m1].reshape(r, m1)
        np.take(self._pool[src, : self._top], slots, axis=1, out=picked)
        cost = np.empty((r, m), dtype=np.int64)
        # Robots' cells read off each recent row (not the rows copied first).
        fresh = np.take(self._recent[: self._n_recent], src, axis=1)[rows_].T
        if m1 == 0 or slot_cols[-1] == m1 - 1:
            # The pool holds the older orders, `recent` the newer: the columns
            # split in two (always, as ids only grow; checked all the same).
            cost[:, :m1] = picked
            cost[:, m1:] = fresh
        else:
            cost[:, slot_cols] = picked
            cost[:, row_cols] = fresh
        if any_loaded:
            if chaining:
                cost[loaded] += layout.entrance_distance[cells[loaded]][:, None]
            else:
                cost[loaded] = UNREACHABLE
        return cost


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
    fields and the last answer with the state it answered), never anything
    that changes an answer.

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

    def reset(self, view: WorldView, rng: np.random.Generator, context: PolicyContext) -> None:
        """Drop the previous day's caches (order ids are per world); nothing else to prepare."""
        self._view = None

    @abc.abstractmethod
    def columns(self, cost: np.ndarray) -> np.ndarray:
        """The column (order) of each robot, or -1: each dispatcher's own rule."""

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
            self._view, self._last = view, None
        loaded = view.robot_load != NO_ORDER
        # Without chaining a loaded robot's row is all UNREACHABLE: it takes
        # no order and no exchange, so it is left out of the matrix.
        robots = np.arange(view.n_robots) if self.chaining else np.flatnonzero(~loaded)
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
            cost = fields.costs(view, orders, robots, self.chaining)
            if cost is None:
                cost = assignment_costs(view, orders, self.chaining)[robots]
            columns = self.columns_at_scale(cost)
            has = columns >= 0
            out[robots[has]] = orders[columns[has]]
        self._last = (out.copy(), orders.copy(), robots, cells.copy(), loaded[robots])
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

    def columns_at_scale(self, cost: np.ndarray) -> np.ndarray:
        """Steps 1-4 on the pruned path (see :func:`asnas_columns_at_scale`)."""
        return asnas_columns_at_scale(cost, self.swap)


class AsnasSwap(Asnas):
    """ASNAS with swap: greedy, then pairwise swaps while strictly cheaper (seed 000).

    Args:
        chaining: Let a loaded robot be assigned its next order, costed
            through the entrance where it drops off.
    """

    name: ClassVar[str] = "asnas-swap"
    swap: ClassVar[bool] = True
