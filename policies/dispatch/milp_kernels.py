"""The milp dispatcher's exact solver: every route enumerated, robots combined over order sets.

At the seed's scale a model has two robots and at most twelve orders
(``2 * k * robots``, ``k = 3``; one or two on average), and CP-SAT's
milliseconds per solve, thousands of times a day, are most of a day's time
(issue 14). The model's objective is a sum over robots of what each one's
route earns (``W1 * on_time + W2 * busy - travel``, see
:mod:`policies.dispatch.milp`), and routes only interact through the orders
they share, so small models are solved exactly by enumeration:

1. every route of every robot: each sequence of at most ``k`` distinct
   orders whose legs are all below ``UNREACHABLE``, valued as
   :func:`~policies.dispatch.milp.route_figures` counts it, with the CP-SAT
   model's weights (so the best value is CP-SAT's optimal objective);
   ``best[r, S]``: robot ``r``'s best route over the order set ``S`` (the
   empty route, worth 0, included);
2. ``rest[r, A]``: the best total of robots ``r..R-1`` using orders of the
   set ``A`` only (bitmasks over the model's orders): the last robot's by a
   subset-max transform of its ``best`` row, each earlier robot's (but the
   first) from the next one's by trying each of its order sets inside
   ``A``;
3. robot by robot from the first, with the orders the robots before it took
   removed: the first route, in the order below, that with the best of the
   robots after it reaches the optimum.

**Tie rule.** Routes are ordered as Python compares lists of columns
(``[0] < [0, 1] < [0, 1, 2] < [0, 2] < [1]``), except that the empty route
comes after every other. Among the optimal plans the one chosen is the
smallest list of routes in that order: robot 0's route as small as any
optimum allows, then robot 1's given it, and so on. So on a tie the
lower-numbered robot works and the lower columns (the earlier orders) go
first. CP-SAT returns an arbitrary optimum, so the plans may differ on ties;
the figures (``on_time``, ``busy``, ``travel``) and the objective never do.

:func:`exact_routes` is plain Python (the reference the tests compare with),
compiled with numba (a core dependency) at the end of the module. Its cost
grows as ``2^n`` and as the number of routes (``n!/(n-k)!``), so
:mod:`policies.dispatch.milp` uses it below a size gate only
(:func:`exact_work`).
"""

from __future__ import annotations

import math

import numpy as np

from whsim.layout import UNREACHABLE

__all__ = ["COMPILED", "build_kernel", "exact_routes", "exact_work", "route_count"]

_U = np.int64(UNREACHABLE)
_NEG = np.int64(-(2**62))  # no route over this order set


def route_count(n: int, k: int) -> int:
    """Routes one robot can have at most: ordered choices of 1..k of n orders."""
    return sum(math.perm(n, size) for size in range(1, min(k, n) + 1))


def exact_work(n_robots: int, n: int, k: int) -> int:
    """A bound on :func:`exact_routes`' inner-loop steps (the size gate's measure).

    Route enumeration and the final pass (twice every route of every robot),
    the last robot's subset-max transform (``n 2^n``), and each middle
    robot's pass over its order sets (``2^n`` times the sets of at most
    ``k`` orders).
    """
    sets = sum(math.comb(n, size) for size in range(min(k, n) + 1))
    middle = max(n_robots - 2, 0)
    return 2 * n_robots * route_count(n, k) + (n << n) + middle * (sets << n)


def exact_routes(first_time, first_travel, succ, ret, k, horizon, routes, figures):
    """The optimal plan under the tie rule (module docstring); its objective.

    Args:
        first_time: ``(R, n)`` int64, as :class:`~policies.dispatch.milp.Instance`.
        first_travel: ``(R, n)`` int64.
        succ: ``(n, n)`` int64 (the diagonal barred).
        ret: ``(n,)`` int64.
        k: Orders per route at most (>= 1).
        horizon: Steps within which a drop-off counts.
        routes: ``(R, k)`` int64, written with each robot's route (columns,
            first to last, then -1).
        figures: ``(3,)`` int64, written with the plan's ``on_time``,
            ``busy`` and ``travel``.

    Returns:
        The objective ``W1 * on_time + W2 * busy - travel`` with the CP-SAT
        model's weights (``W2`` one more than the sum over orders of the
        longest leg into it plus its return, ``W1 = W2 * (R + 1)``).
    """
    n_robots = first_time.shape[0]
    n = first_time.shape[1]
    kk = min(k, n)
    for r in range(n_robots):
        for p in range(routes.shape[1]):
            routes[r, p] = -1
    for p in range(3):
        figures[p] = 0
    if n == 0 or n_robots == 0:
        return np.int64(0)
    # The CP-SAT model's weights (every finite arc is in its graph here).
    bound = np.int64(0)
    for j in range(n):
        top = np.int64(0)
        for r in range(n_robots):
            if first_time[r, j] < _U and first_travel[r, j] > top:
                top = first_travel[r, j]
        for i in range(n):
            if succ[i, j] < _U and succ[i, j] > top:
                top = succ[i, j]
        bound += top + ret[j]
    w2 = bound + 1
    w1 = w2 * (n_robots + 1)

    # 1. Every route of every robot, in lexicographic order (depth first).
    cap = 0
    size = 1
    for p in range(kk):
        size *= n - p
        cap += size
    route_cols = np.empty((n_robots, cap, kk), dtype=np.int64)
    route_len = np.empty((n_robots, cap), dtype=np.int64)
    route_mask = np.empty((n_robots, cap), dtype=np.int64)
    route_val = np.empty((n_robots, cap), dtype=np.int64)
    route_on = np.empty((n_robots, cap), dtype=np.int64)
    route_tr = np.empty((n_robots, cap), dtype=np.int64)
    count = np.zeros(n_robots, dtype=np.int64)
    n_sets = 1 << n
    best = np.full((n_robots, n_sets), _NEG, dtype=np.int64)
    path = np.empty(kk, dtype=np.int64)
    nxt = np.empty(kk + 1, dtype=np.int64)
    t_at = np.empty(kk + 1, dtype=np.int64)
    on_at = np.empty(kk + 1, dtype=np.int64)
    tr_at = np.empty(kk + 1, dtype=np.int64)
    for r in range(n_robots):
        best[r, 0] = 0
        c = 0
        depth = 0
        mask = 0
        nxt[0] = 0
        t_at[0] = 0
        on_at[0] = 0
        tr_at[0] = 0
        while True:
            if depth == kk or nxt[depth] >= n:
                if depth == 0:
                    break
                depth -= 1
                mask ^= 1 << path[depth]
                continue
            j = nxt[depth]
            nxt[depth] += 1
            if (mask >> j) & 1:
                continue
            if depth == 0:
                leg = first_time[r, j]
                leg_travel = first_travel[r, j]
            else:
                leg = succ[path[depth - 1], j]
                leg_travel = leg
            if leg >= _U:
                continue
            t = t_at[depth] + leg + ret[j]
            on = on_at[depth] + (1 if t <= horizon else 0)
            tr = tr_at[depth] + leg_travel + ret[j]
            path[depth] = j
            mask |= 1 << j
            for p in range(depth + 1):
                route_cols[r, c, p] = path[p]
            route_len[r, c] = depth + 1
            route_mask[r, c] = mask
            val = w1 * on + w2 - tr
            route_val[r, c] = val
            route_on[r, c] = on
            route_tr[r, c] = tr
            if val > best[r, mask]:
                best[r, mask] = val
            c += 1
            depth += 1
            nxt[depth] = 0
            t_at[depth] = t
            on_at[depth] = on
            tr_at[depth] = tr
        count[r] = c

    # 2. rest[r, A] for r >= 1: the best of robots r.. within the order set A.
    rest = np.zeros((n_robots + 1, n_sets), dtype=np.int64)
    if n_robots >= 2:
        last = n_robots - 1
        for a in range(n_sets):
            rest[last, a] = best[last, a]
        for b in range(n):
            bit = 1 << b
            for a in range(n_sets):
                if a & bit and rest[last, a ^ bit] > rest[last, a]:
                    rest[last, a] = rest[last, a ^ bit]
        sets = np.empty(n_sets, dtype=np.int64)
        for r in range(n_robots - 2, 0, -1):
            m = 0
            for s in range(n_sets):
                if best[r, s] > _NEG:
                    sets[m] = s
                    m += 1
            for a in range(n_sets):
                top = _NEG
                for q in range(m):
                    s = sets[q]
                    if s & a == s:
                        v = best[r, s] + rest[r + 1, a ^ s]
                        if v > top:
                            top = v
                rest[r, a] = top

    # 3. Robot by robot, the first route (lexicographic, the empty one last)
    # that keeps the optimum.
    avail = n_sets - 1
    total = np.int64(0)
    for r in range(n_robots):
        top = _NEG
        pick = -1
        for c in range(count[r]):
            s = route_mask[r, c]
            if s & avail == s:
                v = route_val[r, c] + rest[r + 1, avail ^ s]
                if v > top:
                    top = v
                    pick = c
        if pick >= 0 and top >= rest[r + 1, avail]:  # else the empty route is better
            for p in range(route_len[r, pick]):
                routes[r, p] = route_cols[r, pick, p]
            total += route_val[r, pick]
            avail ^= route_mask[r, pick]
            figures[0] += route_on[r, pick]
            figures[1] += 1
            figures[2] += route_tr[r, pick]
    return total


def build_kernel(
    all_pairs,
    orders,
    order_cell,
    robot_cell,
    robot_load,
    available,
    nearest_entrance,
    entrance_distance,
    cap,
):
    """:func:`~policies.dispatch.milp.build_instance`'s arrays, from an all-pairs table.

    The same data as the numpy path (costs with chaining, as
    :func:`~policies.dispatch.asnas.assignment_costs`), for the case where
    no more than ``cap`` (``2 * k * robots``) waiting orders can reach an
    entrance, so that every one of them enters the model.

    Returns:
        ``(first_time, first_travel, succ, ret, columns)``, int64, or five
        empty arrays and ``columns`` of length one holding -1 when more
        than ``cap`` orders qualify (the numpy path's candidate choice).
    """
    n_all = orders.shape[0]
    n_robots = robot_cell.shape[0]
    keep = np.empty(n_all, dtype=np.int64)
    m = 0
    for q in range(n_all):
        if np.int64(entrance_distance[order_cell[orders[q]]]) < _U:
            keep[m] = q
            m += 1
    if m > cap:
        none = np.empty((0, 0), dtype=np.int64)
        return none, none, none, np.empty(0, dtype=np.int64), np.full(1, -1, dtype=np.int64)
    cols = keep[:m].copy()
    cells = np.empty(m, dtype=np.int64)
    ret = np.empty(m, dtype=np.int64)
    for j in range(m):
        cells[j] = order_cell[orders[cols[j]]]
        ret[j] = entrance_distance[cells[j]]
    first_time = np.empty((n_robots, m), dtype=np.int64)
    first_travel = np.empty((n_robots, m), dtype=np.int64)
    for r in range(n_robots):
        c = robot_cell[r]
        loaded = robot_load[r] != -1
        sunk = np.int64(entrance_distance[c]) if loaded else np.int64(0)
        via = nearest_entrance[c]
        for j in range(m):
            if not available[r]:
                t = _U
            elif loaded:
                t = np.int64(entrance_distance[c]) + np.int64(all_pairs[via, cells[j]])
            else:
                t = np.int64(all_pairs[c, cells[j]])
            first_time[r, j] = t
            first_travel[r, j] = t - sunk if t < _U else _U
    succ = np.empty((m, m), dtype=np.int64)
    for i in range(m):
        e = nearest_entrance[cells[i]]
        for j in range(m):
            succ[i, j] = _U if i == j else np.int64(all_pairs[e, cells[j]])
    return first_time, first_travel, succ, ret, cols


COMPILED = False
try:  # compiled: a seed-replica day runs some 3,400 solves
    from numba import njit

    exact_routes = njit(cache=True)(exact_routes)
    build_kernel = njit(cache=True)(build_kernel)
    COMPILED = True
except ImportError:  # pragma: no cover - numba is a core dependency
    pass
