"""The fleet tick's loops, compiled: :meth:`World.step` and :meth:`World.goals`.

A seed-scale tick moves two robots; its numpy version makes some sixty
array calls on two-element arrays, each costing more than the arithmetic it
does (issue 14). These functions are the same rules as plain loops over the
robots, compiled with numba (a core dependency) at the end of the module.
The numpy methods of :class:`~whsim.world.World` stay the reference: a world
built with ``compiled=False`` runs them, and the tests drive both on random
states and whole days and compare every array, byte for byte.

Each loop is the definition of its result, in the numpy version's terms:
where the numpy code reverts every over-capacity mover of a pass at once,
so does :func:`resolve` (a pass decides on the pass's start state), so
the fixed point reached is the same one.
"""

from __future__ import annotations

import numpy as np

__all__ = ["assign_kernel", "busy", "goals_kernel", "repeat_kernel", "resolve", "step_kernel"]

NO_ORDER = -1
STAY = 0
# Rows of World._robots, the per-robot integer state (see World.__init__).
CELL, LOAD, ORDER, STREAK, DWELL_LEFT = 0, 1, 2, 3, 4
DISTANCE, FULFILLED, PICKUPS, IDLE, BLOCKED, STALLS, DWELL, LAST_MOVED = 5, 6, 7, 8, 9, 10, 11, 12
N_ROWS = 13
# Rows of the outcome block (StepOutcome's fields, in order).
MOVED, OUT_BLOCKED, PICKED, DROPPED, STALLED = 0, 1, 2, 3, 4
WAITING_STATUS, CARRIED_STATUS, FULFILLED_STATUS = 0, 1, 2
FROZEN = -2  # step_kernel: nothing moved, picked up or dropped off
_SWAP_MATRIX_MAX = 64  # as World._head_on: pairs test below, edge keys above


def resolve(cur, want, human_at, n_humans, occupancy, cap, count, final):
    """Final cell of each robot after conflict resolution (lower id first).

    ``count`` is a per-cell scratch of zeros (left zero). Rules as
    :meth:`World._resolve`: a move off the grid or onto a human is refused;
    head-on swaps do not move; a robot that keeps its cell holds it; among
    movers into one cell the lower ids go first up to its capacity, and a
    reverted mover may block the one behind it, pass after pass.
    """
    r = cur.shape[0]
    tgt = np.empty(r, dtype=np.int64)
    moving = np.zeros(r, dtype=np.bool_)
    n_moving = 0
    for i in range(r):
        w = want[i]
        if w < 0 or (n_humans > 0 and human_at[w]):
            tgt[i] = cur[i]
        else:
            tgt[i] = w
        if tgt[i] != cur[i]:
            moving[i] = True
            n_moving += 1
    if n_moving == 0 or r == 1:
        for i in range(r):
            final[i] = tgt[i]
        return
    # Head-on: i goes to j's cell while j goes to i's; neither moves. (When
    # every mover heads for an empty cell there is none: the numpy path's
    # shortcut there changes nothing.)
    head = np.zeros(r, dtype=np.bool_)
    if r <= _SWAP_MATRIX_MAX:
        for i in range(r):
            if moving[i] and occupancy[tgt[i]] > 0:
                for j in range(r):
                    if moving[j] and tgt[i] == cur[j] and cur[i] == tgt[j]:
                        head[i] = True
                        break
    else:
        n = human_at.shape[0]
        edges = np.empty(n_moving, dtype=np.int64)
        e = 0
        for i in range(r):
            if moving[i]:
                edges[e] = cur[i] * n + tgt[i]
                e += 1
        edges.sort()
        for i in range(r):
            if moving[i]:
                back = tgt[i] * n + cur[i]
                p = min(np.searchsorted(edges, back), n_moving - 1)
                head[i] = edges[p] == back
    for i in range(r):
        if head[i]:
            moving[i] = False
    over = np.zeros(r, dtype=np.bool_)
    while True:
        # Robots keeping their cell count first, then movers by id.
        for i in range(r):
            if not moving[i]:
                count[cur[i]] += 1
        n_over = 0
        for i in range(r):
            if moving[i]:
                f = tgt[i]
                if count[f] >= cap[f]:
                    over[i] = True
                    n_over += 1
                count[f] += 1
        for i in range(r):
            count[cur[i]] = 0
            count[tgt[i]] = 0
        if n_over == 0:
            break
        for i in range(r):
            if over[i]:
                moving[i] = False
                over[i] = False
    for i in range(r):
        final[i] = tgt[i] if moving[i] else cur[i]


def step_kernel(
    moves,
    waiting,
    time,
    out,
    robots,
    patience,
    has_station,
    n_humans,
    neighbors,
    is_entrance,
    is_station,
    human_at,
    occupancy,
    cap,
    cell_order,
    blocked_by_cell,
    visits,
    count,
    order_cell,
    order_status,
    order_pickup,
    order_dropoff,
    order_robot,
    order_handling,
):
    """One fleet tick in place (see :meth:`World.step`); returns the pickups made.

    ``robots`` is the per-robot state block (rows ``CELL`` .. ``LAST_MOVED``),
    ``waiting`` a per-robot flag array or an empty one, ``count`` a per-cell
    scratch of zeros, ``out`` the outcome block (five rows of flags). Returns
    -1, having changed nothing, when a move is not an action (the caller's
    numpy path then fails or indexes as it always did), and ``FROZEN`` when
    no robot moved, picked up or dropped off.
    """
    r = robots.shape[1]
    for i in range(r):
        if moves[i] < 0 or moves[i] >= neighbors.shape[1]:
            return -1
    cur = robots[CELL]
    load = robots[LOAD]
    order = robots[ORDER]
    streak = robots[STREAK]
    left = robots[DWELL_LEFT]
    mv = np.empty(r, dtype=np.int64)
    dwelling = np.zeros(r, dtype=np.bool_)
    for i in range(r):
        mv[i] = moves[i]
        if has_station and left[i] > 0:
            dwelling[i] = True
            mv[i] = STAY  # the arm is handling its order
            robots[DWELL, i] += 1
    want = np.empty(r, dtype=np.int64)
    for i in range(r):
        want[i] = neighbors[cur[i], mv[i]]
    final = np.empty(r, dtype=np.int64)
    resolve(cur, want, human_at, n_humans, occupancy, cap, count, final)
    moved, blocked = out[MOVED], out[OUT_BLOCKED]
    picked, dropped, stalled = out[PICKED], out[DROPPED], out[STALLED]
    n_blocked = 0
    n_moved = 0
    for i in range(r):
        moved[i] = final[i] != cur[i]
        blocked[i] = (mv[i] != STAY or (waiting.shape[0] > 0 and waiting[i])) and not moved[i]
        if blocked[i]:
            # Counted where the robot stood: the cell it could not leave.
            blocked_by_cell[cur[i]] += 1
            n_blocked += 1
        n_moved += moved[i]
    if n_moved:
        stamp = np.int64(time)
        for i in range(r):
            if moved[i]:
                occupancy[cur[i]] -= 1
                occupancy[final[i]] += 1
                visits[i, final[i]] += 1
                cur[i] = final[i]
                robots[DISTANCE, i] += 1
                robots[LAST_MOVED, i] = stamp
    n_picked = 0
    for i in range(r):
        loaded = load[i] != NO_ORDER
        # Idle = no load and no assignment during this tick.
        if not loaded and order[i] == NO_ORDER:
            robots[IDLE, i] += 1
        if n_blocked:
            streak[i] = streak[i] + 1 if blocked[i] else 0
            stalled[i] = streak[i] == patience
            robots[BLOCKED, i] += blocked[i]
            robots[STALLS, i] += stalled[i]
        else:
            streak[i] = 0
            stalled[i] = False
        # Drop-offs: a loaded robot on any entrance fulfils its order; at a pick
        # station only after dwelling its order's handling ticks there.
        drop = loaded and is_entrance[cur[i]]
        if has_station and drop:
            if dwelling[i]:
                left[i] -= 1
            elif is_station[cur[i]]:
                left[i] = order_handling[load[i]]
            drop = left[i] == 0
        dropped[i] = drop
        if drop:
            oid = load[i]
            order_status[oid] = FULFILLED_STATUS
            order_dropoff[oid] = time
            robots[FULFILLED, i] += 1
            load[i] = NO_ORDER
            loaded = False
        # Pickups: an empty robot standing on its assigned order's cell. A
        # robot that just dropped off is on an entrance, where no order waits.
        pick = not loaded and order[i] != NO_ORDER and order_cell[order[i]] == cur[i]
        picked[i] = pick
        if pick:
            oid = order[i]
            order_status[oid] = CARRIED_STATUS
            order_pickup[oid] = time
            order_robot[oid] = i
            cell_order[order_cell[oid]] = NO_ORDER
            load[i] = oid
            order[i] = NO_ORDER
            robots[PICKUPS, i] += 1
            n_picked += 1
    if n_moved == 0 and n_picked == 0:
        for i in range(r):
            if dropped[i]:
                return n_picked
        return FROZEN
    return n_picked


def repeat_kernel(k, blocked, robots, blocked_by_cell, patience):
    """Account ``k`` more frozen ticks in place (see :meth:`World.repeat_frozen`)."""
    for i in range(robots.shape[1]):
        if robots[LOAD, i] == NO_ORDER and robots[ORDER, i] == NO_ORDER:
            robots[IDLE, i] += k
        if blocked[i]:
            s = robots[STREAK, i]
            if s < patience <= s + k:
                robots[STALLS, i] += 1  # the streak reaches the patience on the way
            robots[STREAK, i] = s + k
            robots[BLOCKED, i] += k
            blocked_by_cell[robots[CELL, i]] += k


def goals_kernel(
    idle_return,
    goal,
    order_cell,
    robots,
    nearest_entrance,
    is_entrance,
    neighbors,
    occupancy,
    cap,
    human_at,
    count,
):
    """Each robot's goal cell into ``goal`` (see :meth:`World.goals`).

    ``count`` is a per-cell scratch of zeros (left zero).
    """
    r = robots.shape[1]
    cell = robots[CELL]
    load = robots[LOAD]
    order = robots[ORDER]
    n_loaded = 0
    n_idle = 0
    for i in range(r):
        if load[i] != NO_ORDER:
            goal[i] = nearest_entrance[cell[i]]
            n_loaded += 1
        elif order[i] != NO_ORDER:
            goal[i] = order_cell[order[i]]
        else:
            goal[i] = cell[i]
            n_idle += 1
    if not (n_loaded or idle_return) or n_idle == 0:
        return
    # Spare room of a cell: its capacity less the robots standing there and
    # the loaded robots heading there (parking never takes a drop-off slot).
    for i in range(r):
        if load[i] != NO_ORDER:
            count[goal[i]] += 1
    if n_loaded:
        # Idle robots on an entrance that loaded robots need step off, highest
        # id first, as many as needed, each to its first free non-entrance
        # neighbour (as World._vacate).
        needed = np.zeros(0, dtype=np.int64)
        for i in range(r - 1, -1, -1):
            c = cell[i]
            if load[i] != NO_ORDER or order[i] != NO_ORDER or not is_entrance[c]:
                continue
            if cap[c] - occupancy[c] - count[c] >= 0:
                continue
            if needed.shape[0] == 0:
                needed = np.full(cap.shape[0], np.iinfo(np.int64).min, dtype=np.int64)
            if needed[c] == np.iinfo(np.int64).min:
                needed[c] = -(cap[c] - occupancy[c] - count[c])
            if needed[c] <= 0:
                continue
            for a in range(1, neighbors.shape[1]):
                nb = neighbors[c, a]
                if nb >= 0 and not is_entrance[nb] and occupancy[nb] == 0 and not human_at[nb]:
                    goal[i] = nb
                    needed[c] -= 1
                    break
    if idle_return:
        for i in range(r):
            c = cell[i]
            if load[i] != NO_ORDER or order[i] != NO_ORDER or is_entrance[c]:
                continue
            e = nearest_entrance[c]
            if cap[e] - occupancy[e] - count[e] > 0:
                goal[i] = e
    for i in range(r):
        if load[i] != NO_ORDER:
            count[goal[i]] = 0


def assign_kernel(a, robots, n_orders, order_status):
    """Apply assignment ``a`` to ``robots[ORDER]`` if it is valid (see :meth:`World.assign`).

    Returns 0 when it is unchanged, 1 when it was valid and applied, -1 when
    it was not checked here (it changed, and names an unknown, taken or
    duplicated order, or the fleet is past the pairwise check's size): then
    nothing changed and the caller's numpy checks decide and explain.
    """
    r = a.shape[0]
    order = robots[ORDER]
    same = True
    for i in range(r):
        if a[i] != order[i]:
            same = False
            break
    if same:
        return 0
    if r > _SWAP_MATRIX_MAX:
        return -1
    for i in range(r):
        v = a[i]
        if v == NO_ORDER:
            continue
        if v < 0 or v >= n_orders or order_status[v] != WAITING_STATUS:
            return -1
        for k in range(i):
            if a[k] == v:
                return -1
    for i in range(r):
        order[i] = a[i]
    return 1


def busy(robots):
    """Some robot carries or is assigned an order."""
    for i in range(robots.shape[1]):
        if robots[LOAD, i] != NO_ORDER or robots[ORDER, i] != NO_ORDER:
            return True
    return False


COMPILED = False
try:  # compiled: these loops run every tick
    from numba import njit

    resolve = njit(cache=True)(resolve)
    step_kernel = njit(cache=True)(step_kernel)
    goals_kernel = njit(cache=True)(goals_kernel)
    assign_kernel = njit(cache=True)(assign_kernel)
    busy = njit(cache=True)(busy)
    repeat_kernel = njit(cache=True)(repeat_kernel)
    COMPILED = True
except ImportError:  # pragma: no cover - numba is a core dependency
    pass
