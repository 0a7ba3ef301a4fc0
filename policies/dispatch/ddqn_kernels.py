"""The ``ddqn`` dispatcher's per-decision loops, compiled (issue 14).

A ddqn decision builds a ``(robots, candidates, features)`` array of a few
hundred numbers and matches robots to candidates greedily. In numpy that is
about a hundred calls on arrays of two rows, so a seed-replica day spent
most of its time in call overhead (8,000 decisions a day). These loops do
the same arithmetic in the same floating-point types as
:meth:`DDQNDispatcher.features <policies.dispatch.ddqn.DDQNDispatcher.features>`
and :func:`~policies.dispatch.ddqn.greedy_match` (float32 where numpy computes
in float32 under NEP 50's weak Python scalars, float64 where it computes in
float64), so their results are bit-identical; the numpy code stays the
reference they are tested against (``tests/test_ddqn_dispatcher.py``).

Reductions whose result depends on the order of summation (the day's rate
total, the hot-cell matrix product) stay in numpy and come in as arguments.
"""

from __future__ import annotations

import numpy as np

from policies.dispatch.asnas_kernels import waiting_orders

__all__ = ["COMPILED", "fill_features", "finish_decision", "greedy_match_kernel"]

_NO_ORDER = -1


def fill_features(
    cell_order,
    order_cell,
    order_arrival,
    robot_order,
    robot_cell,
    robot_load,
    available,
    nearest_entrance,
    entrance_distance,
    dist,
    ent_d,
    hot,
    rates,
    park,
    park_target,
    now,
    dmax,
    n_dem,
    total,
    k_ord,
    c_all,
    n_features,
    chaining,
):
    """One decision's candidates: ``robots, feats, mask, keys, excl``.

    The same values, in the same types, as
    :meth:`DDQNDispatcher._features_arrays <policies.dispatch.ddqn.DDQNDispatcher._features_arrays>`
    (see there for what each feature means).

    Args:
        cell_order: Per cell, the waiting order there or -1.
        order_cell: Per order id, its cell.
        order_arrival: Per order id, its arrival time.
        robot_order: Per robot, the order it is assigned or -1.
        robot_cell: Per robot, its cell.
        robot_load: Per robot, the order it carries or -1.
        available: Per robot, whether it may take an order.
        nearest_entrance: Per cell, its nearest entrance.
        entrance_distance: Per cell, the steps to that entrance.
        dist: float32 all-pairs distances.
        ent_d: float32 entrance distance per cell over ``dmax``.
        hot: float32 expected distance to the next arrival per cell.
        rates: Observed arrivals per step per cell (float64).
        park: The park cells (hottest first).
        park_target: Per robot, its standing park cell or -1.
        now: The time (float64).
        dmax: The floor's largest distance (exact in float32).
        n_dem: Cells that receive orders.
        total: ``max(rates.sum(), 1e-12)``.
        k_ord: Order candidates per robot at most.
        c_all: Candidates per robot.
        n_features: Features per candidate.
        chaining: Loaded robots decide too.
    """
    n_all = robot_cell.shape[0]
    dmax32 = np.float32(dmax)
    inf32 = np.float32(np.inf)
    loaded = np.empty(n_all, dtype=np.bool_)
    pos = np.empty(n_all, dtype=np.int64)
    base = np.empty(n_all, dtype=np.float32)
    r = 0
    n_idle = 0
    for j in range(n_all):
        c = robot_cell[j]
        loaded[j] = robot_load[j] != _NO_ORDER
        pos[j] = nearest_entrance[c] if loaded[j] else c
        base[j] = np.float32(entrance_distance[c]) if loaded[j] else np.float32(0.0)
        if (not loaded[j] or chaining) and available[j]:
            r += 1
        if not loaded[j] and robot_order[j] == _NO_ORDER:
            n_idle += 1
    robots = np.empty(r, dtype=np.int64)
    r = 0
    for j in range(n_all):
        if (not loaded[j] or chaining) and available[j]:
            robots[r] = j
            r += 1
    feats = np.zeros((r, c_all, n_features), dtype=np.float32)
    mask = np.zeros((r, c_all), dtype=np.bool_)
    keys = np.full((r, c_all), -1, dtype=np.int64)
    excl = np.zeros((r, c_all), dtype=np.bool_)
    if r == 0:
        return robots, feats, mask, keys, excl
    orders = waiting_orders(cell_order)  # ascending ids, as view.waiting_orders()
    m = orders.shape[0]
    n_waiting_feat = min(m / (2.0 * n_all), 2.0)
    idle_feat = n_idle / n_all
    n_park = park.shape[0]
    k = min(k_ord, m)
    cand_cell = np.zeros(c_all, dtype=np.int64)
    d_ro = np.empty(m, dtype=np.float32)
    idx = np.empty(m, dtype=np.int64)
    for i in range(r):
        rb = robots[i]
        cand_cell[:] = 0
        if m:
            # The k nearest orders, ties to the earlier order (numpy's stable argsort).
            for j in range(m):
                d_ro[j] = base[rb] + dist[pos[rb], order_cell[orders[j]]]
                idx[j] = j
            for a in range(k):  # selection of the k smallest, stable
                best = a
                for b in range(a + 1, m):
                    jb, jbest = idx[b], idx[best]
                    if d_ro[jb] < d_ro[jbest] or (d_ro[jb] == d_ro[jbest] and jb < jbest):
                        best = b
                idx[a], idx[best] = idx[best], idx[a]
            for c in range(k):
                o = orders[idx[c]]
                keys[i, c] = o
                excl[i, c] = True
                mask[i, c] = True
                cand_cell[c] = order_cell[o]
                age = (now - order_arrival[o]) / dmax
                feats[i, c, 0] = 1.0
                feats[i, c, 3] = min(max(age, 0.0), 4.0)
                feats[i, c, 11] = 1.0 if o == robot_order[rb] else 0.0
        for p in range(n_park):
            c = k_ord + p
            keys[i, c] = -2 - park[p]
            excl[i, c] = True
            mask[i, c] = not loaded[rb]
            cand_cell[c] = park[p]
            feats[i, c, 11] = 1.0 if park[p] == park_target[rb] else 0.0
        last = c_all - 1
        keys[i, last] = -2 - pos[rb]
        mask[i, last] = True
        cand_cell[last] = pos[rb]
        feats[i, last, 12] = 1.0
        stay_current = park_target[rb] < 0 and robot_order[rb] == _NO_ORDER
        feats[i, last, 11] = 1.0 if stay_current else 0.0
        for c in range(c_all):
            if not mask[i, c]:
                for f in range(n_features):
                    feats[i, c, f] = 0.0
                continue
            cc = cand_cell[c]
            d_me = base[rb] + dist[pos[rb], cc]
            f1 = min(d_me / dmax32, np.float32(4.0))
            feats[i, c, 1] = f1
            feats[i, c, 2] = ent_d[cc]
            rate_rel = rates[cc] * n_dem / total
            f4 = np.float32(min(rate_rel / 10.0, 2.0))
            feats[i, c, 4] = f4
            if n_all > 1:
                nearest = inf32
                for j in range(n_all):
                    if j == rb or not (chaining or not loaded[j]):
                        continue
                    d = base[j] + dist[pos[j], cc]
                    if d < nearest:
                        nearest = d
                gap = (nearest - d_me) / dmax32
                feats[i, c, 5] = min(max(gap, np.float32(-1.0)), np.float32(1.0))
            else:
                feats[i, c, 5] = 1.0
            feats[i, c, 6] = hot[cc]
            feats[i, c, 7] = hot[robot_cell[rb]]
            feats[i, c, 8] = n_waiting_feat
            feats[i, c, 9] = idle_feat
            feats[i, c, 10] = 1.0 if loaded[rb] else 0.0
            feats[i, c, 13] = f4 * f1
    return robots, feats, mask, keys, excl


def _is_taken(taken, n_taken, key):
    """Whether ``key`` is among the first ``n_taken`` entries of ``taken``."""
    for s in range(n_taken):  # noqa: SIM110 - a loop, which numba compiles (any() of a generator it does not)
        if taken[s] == key:
            return True
    return False


def greedy_match_kernel(q, mask, keys, exclusive, declines, budget, limited, out):
    """:func:`~policies.dispatch.ddqn.greedy_match` as a loop (same order, same ties).

    ``out`` (``-1`` on entry) receives the column per robot; ``declines`` and
    ``budget`` count only when ``limited``.
    """
    r, c = q.shape
    flat = np.empty(r * c, dtype=q.dtype)
    for i in range(r):
        for j in range(c):
            flat[i * c + j] = -q[i, j] if mask[i, j] else np.inf
    order = np.argsort(flat, kind="mergesort")  # stable, as numpy's on -flat
    taken = np.empty(r * c, dtype=np.int64)
    n_taken = 0
    skipped = np.empty(r * c, dtype=np.int64)
    n_skipped = 0
    left = r
    spent = 0
    for t in range(r * c):
        idx = order[t]
        if flat[idx] == np.inf:
            break
        i = idx // c
        j = idx - i * c
        if out[i] >= 0:
            continue
        key = keys[i, j]
        if exclusive[i, j] and _is_taken(taken, n_taken, key):
            continue
        if limited and declines[i, j] and spent >= budget:
            skipped[n_skipped] = idx
            n_skipped += 1
            continue
        if exclusive[i, j]:
            taken[n_taken] = key
            n_taken += 1
        if limited and declines[i, j]:
            spent += 1
        out[i] = j
        left -= 1
        if left == 0:
            return
    for s in range(n_skipped):
        idx = skipped[s]
        i = idx // c
        j = idx - i * c
        if out[i] >= 0:
            continue
        key = keys[i, j]
        if exclusive[i, j]:
            if _is_taken(taken, n_taken, key):
                continue
            taken[n_taken] = key
            n_taken += 1
        out[i] = j


def finish_decision(
    q,
    mask,
    keys,
    excl,
    robots,
    cell_order,
    robot_cell,
    robot_load,
    order_arrival,
    now,
    max_decline_age,
    chosen,
    assignment,
    park_target,
):
    """The rest of a decision after scoring, as
    :meth:`DDQNDispatcher._finish_arrays <policies.dispatch.ddqn.DDQNDispatcher._finish_arrays>`.

    An empty robot standing on a waiting order takes it; the bounded-decline
    budget; the greedy matching (into ``chosen``, -1 on entry); then each
    robot's order (``assignment``, -1 on entry) or park cell (``park_target``,
    -1 on entry). ``q`` and ``mask`` change in place as in the numpy path.
    """
    r, c_all = q.shape
    for i in range(r):
        under = cell_order[robot_cell[robots[i]]]
        if under != _NO_ORDER and robot_load[robots[i]] == _NO_ORDER:
            for c in range(c_all):
                hit = keys[i, c] == under
                mask[i, c] = mask[i, c] and hit
                if hit:
                    q[i, c] = np.inf
    limited = False
    budget = 0
    declines = np.zeros((r, c_all), dtype=np.bool_)
    if np.isfinite(max_decline_age):
        overdue = 0
        waiting = 0
        for cell in range(cell_order.shape[0]):
            o = cell_order[cell]
            if o != _NO_ORDER:
                waiting += 1
                if now - order_arrival[o] > max_decline_age:
                    overdue += 1
        if waiting:
            limited = True
            empty = 0
            for i in range(r):
                if robot_load[robots[i]] == _NO_ORDER:
                    empty += 1
                    for c in range(c_all):
                        declines[i, c] = keys[i, c] < -1 and mask[i, c]
            budget = max(empty - overdue, 0)
    greedy_match_kernel(q, mask, keys, excl, declines, budget, limited, chosen)
    for i in range(r):
        j = chosen[i]
        key = keys[i, j]
        if key >= 0:
            assignment[robots[i]] = key
        elif j < c_all - 1:
            park_target[robots[i]] = -2 - key


COMPILED = False
try:  # compiled: a seed-replica day makes 8,000 decisions
    from numba import njit

    _is_taken = njit(cache=True)(_is_taken)
    fill_features = njit(cache=True)(fill_features)
    greedy_match_kernel = njit(cache=True)(greedy_match_kernel)
    finish_decision = njit(cache=True)(finish_decision)
    COMPILED = True
except ImportError:  # pragma: no cover - numba is a core dependency
    pass
