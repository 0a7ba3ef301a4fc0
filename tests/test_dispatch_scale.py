"""Dispatch at scale: the exact path below the threshold, the pruned path above it.

Below their threshold (``exact_max_pairs``: robots x waiting orders, 4,096
for ASNAS, 16,384 for hungarian) the dispatchers must give exactly the
seed-scale answer; above it the pruned path must give a valid assignment
close to the exact one (``asnas`` the very same), and the same answer for the
same state whatever the dispatcher saw before. Instances are random states
on the warehouse-10-20 floor: robots on random cells, a third loaded, orders
on shelf-adjacent cells.

The pruned path's numba kernels are checked against their own source run as
plain Python, and the swap rounds against the numpy formulation they replace
(:func:`swap_nearest_numpy`, commit 93d472f), answer for answer.
"""

from __future__ import annotations

import io
from functools import cache

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from ruamel.yaml import YAML

from policies.base import make_navigator
from policies.dispatch import asnas
from policies.dispatch.asnas import (
    EXACT_MAX_PAIRS,
    Asnas,
    AsnasSwap,
    MatrixDispatcher,
    OrderFields,
    asnas_columns,
    asnas_columns_at_scale,
    assignment_costs,
    greedy_assign,
    greedy_nearest,
    nearest_columns,
    nearest_rows,
    swap_nearest,
)
from policies.dispatch.hungarian import EXACT_MAX_PAIRS as HUNGARIAN_EXACT_MAX_PAIRS
from policies.dispatch.hungarian import Hungarian, optimal_columns, sparse_optimal_columns
from whsim.engine import DayEngine
from whsim.layout import UNREACHABLE, Layout
from whsim.scenario import Scenario, load_scenario, parse_scenario
from whsim.world import NO_ORDER, OrderStatus, World

U = UNREACHABLE
DISPATCHERS = {"asnas": Asnas, "asnas-swap": AsnasSwap, "hungarian": Hungarian}

SWAP_COST_BOUND = 1.05
"""Pruned ``asnas-swap`` total cost / exact ``asnas-swap``, worst case allowed
on the medium instances below. Measured over 40 seeds of them, with and
without chaining: at most 1.031, mean 1.000, at best 0.914 (a different
local optimum of the same swaps, as often cheaper as dearer)."""

HUNGARIAN_COST_BOUND = 1.04
"""Sparse ``hungarian`` total cost / exact optimum, worst case allowed
(measured over 40 seeds, with and without chaining: at most 1.028, mean
1.002; always the same number of pairs)."""


@cache
def warehouse() -> tuple[Layout, np.ndarray]:
    """The warehouse-10-20 floor (5,699 cells) and its shelf-adjacent cells."""
    scenario = load_scenario("warehouse-10-20")
    layout = scenario.build_layout()
    return layout, scenario.demand_cells(layout)


def random_world(layout: Layout, demand: np.ndarray, robots: int, orders: int, seed: int) -> World:
    """Robots on distinct random cells (a third loaded), ``orders`` waiting on demand cells."""
    rng = np.random.default_rng(seed)
    n_loaded = robots // 3
    pick = rng.choice(demand, n_loaded + orders, replace=False)
    rest = np.setdiff1d(np.flatnonzero(~layout.is_entrance), pick)
    cells = np.concatenate([pick[:n_loaded], rng.choice(rest, robots - n_loaded, replace=False)])
    world = World(layout, cells)
    for cell in pick[:n_loaded].tolist():
        world.add_order(cell, 0, 0.0)
    plan = np.full(robots, NO_ORDER, dtype=np.int64)
    plan[:n_loaded] = np.arange(n_loaded)
    world.assign(plan)
    world.step(np.zeros(robots, dtype=np.int64), 0.0)  # the first third pick theirs up
    for cell in pick[n_loaded:].tolist():
        world.add_order(cell, 0, 0.5)
    return world


def exact(view, orders: np.ndarray, name: str, chaining: bool) -> np.ndarray:
    """The seed-scale answer: the exact functions on the full cost matrix."""
    cost = assignment_costs(view, orders, chaining)
    columns = optimal_columns(cost) if name == "hungarian" else asnas_columns(cost, name != "asnas")
    out = np.full(view.n_robots, NO_ORDER, dtype=np.int64)
    out[columns >= 0] = orders[columns[columns >= 0]]
    return out


def score(view, out: np.ndarray, chaining: bool) -> tuple[int, int]:
    """(pairs, total cost) of an assignment on the view's state."""
    orders = view.waiting_orders()
    cost = assignment_costs(view, orders, chaining)
    robots = np.flatnonzero(out != NO_ORDER)
    return len(robots), int(cost[robots, np.searchsorted(orders, out[robots])].sum())


class Spy:
    """Counts the calls of a dispatcher's ``columns_at_scale`` (the pruned path)."""

    def __init__(self, dispatcher: MatrixDispatcher) -> None:
        self.calls = 0
        inner = dispatcher.columns_at_scale

        def counted(cost: np.ndarray) -> np.ndarray:
            self.calls += 1
            return inner(cost)

        dispatcher.columns_at_scale = counted  # type: ignore[method-assign]


# ------------------------------------------------------- below the threshold
@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(DISPATCHERS))
@pytest.mark.parametrize("chaining", [False, True])
def test_below_the_threshold_the_answer_is_the_exact_one(name, chaining):
    layout, demand = warehouse()
    rng = np.random.default_rng(7)
    limit = int(DISPATCHERS[name].exact_max_pairs)
    for seed in range(12):
        robots = int(rng.integers(2, 64))
        orders = int(rng.integers(1, min(limit // robots, 600) + 1))
        assert robots * orders <= limit
        world = random_world(layout, demand, robots, orders, seed)
        view = world.view
        dispatcher = DISPATCHERS[name](chaining=chaining)
        spy = Spy(dispatcher)
        out = dispatcher.assign(view)
        assert out.tolist() == exact(view, view.waiting_orders(), name, chaining).tolist()
        assert spy.calls == 0


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(DISPATCHERS))
def test_the_threshold_is_robots_times_waiting_orders(name):
    layout, demand = warehouse()
    limit = int(DISPATCHERS[name].exact_max_pairs)
    assert limit == (HUNGARIAN_EXACT_MAX_PAIRS if name == "hungarian" else EXACT_MAX_PAIRS)
    world = random_world(layout, demand, 64, limit // 64, seed=1)
    dispatcher = DISPATCHERS[name]()
    spy = Spy(dispatcher)
    dispatcher.assign(world.view)  # 64 x (limit / 64) = the limit: exact
    assert spy.calls == 0
    free = np.setdiff1d(demand, world.view.order_cell[: world.n_orders])
    world.add_order(int(free[0]), 0, 1.0)  # one more order: pruned
    dispatcher.assign(world.view)
    assert spy.calls == 1


costs = st.integers(1, 12).flatmap(
    lambda r: st.integers(1, 12).flatmap(
        lambda n: arrays(
            np.int64, (r, n), elements=st.one_of(st.integers(0, 9), st.just(UNREACHABLE))
        )
    )
)


def with_twins(cost: np.ndarray, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """``cost`` with some rows made copies of earlier ones, and each row's twin (or -1)."""
    rng = np.random.default_rng(seed)
    cost = cost.copy()
    twin = np.full(cost.shape[0], -1, dtype=np.int64)
    for i in range(1, cost.shape[0]):
        if rng.random() < 0.4:
            twin[i] = int(rng.integers(0, i))
            twin[i] = twin[i] if twin[twin[i]] < 0 else twin[twin[i]]  # the first of its kind
            cost[i] = cost[twin[i]]
    return cost, twin


@pytest.mark.slow
@settings(max_examples=400, deadline=None)
@given(costs, st.integers(0, 6), st.integers(0, 2**32 - 1))
def test_greedy_through_candidate_lists_is_greedy(cost, k, seed):
    # The claim that makes `asnas` identical on both paths, ties included;
    # and the seeds (any columns, repeats and -1 included) and twins (rows
    # known to equal an earlier one) change nothing.
    cost, twin = with_twins(cost, seed)
    want = greedy_assign(cost).tolist()
    near, near_cost, cols = greedy_nearest(cost, k)
    assert cols.tolist() == want
    hints = np.random.default_rng(seed).integers(-1, cost.shape[1], (cost.shape[0], 8))
    for matrix in (cost, cost.astype(np.int32)):
        for seeded in (greedy_nearest(matrix, k, hints), greedy_nearest(matrix, k, hints, twin)):
            assert seeded[2].tolist() == want
            assert np.array_equal(seeded[0], near) and np.array_equal(seeded[1], near_cost)


@pytest.mark.slow
@settings(max_examples=200, deadline=None)
@given(costs, st.integers(1, 6))
def test_nearest_columns_are_a_prefix_of_cost_then_column(cost, k):
    near, near_cost = nearest_columns(cost, k)
    for i, row in enumerate(cost.tolist()):
        order = sorted((c, j) for j, c in enumerate(row) if c < U)[:k]
        want = [j for _, j in order] + [-1] * (near.shape[1] - len(order))
        assert near[i].tolist() == want
        assert near_cost[i].tolist() == [c for c, _ in order] + [U] * (near.shape[1] - len(order))
    by_rows, by_rows_cost = nearest_rows(cost, k)
    by_t, by_t_cost = nearest_columns(cost.T, k)
    assert np.array_equal(by_rows, by_t) and np.array_equal(by_rows_cost, by_t_cost)


@pytest.mark.parametrize("chaining", [False, True])
def test_asnas_without_swap_is_exact_above_the_threshold_too(chaining):
    layout, demand = warehouse()
    for seed, (robots, orders) in enumerate([(120, 100), (200, 150), (90, 300), (300, 40)]):
        world = random_world(layout, demand, robots, orders, seed)
        view = world.view
        dispatcher = Asnas(chaining=chaining)
        spy = Spy(dispatcher)
        out = dispatcher.assign(view)
        assert spy.calls == 1
        assert out.tolist() == exact(view, view.waiting_orders(), "asnas", chaining).tolist()


# ------------------------------------------------------------ the cost cache
@pytest.mark.slow
@pytest.mark.parametrize("chaining", [False, True])
@pytest.mark.parametrize("recent", [3, 64])
def test_order_fields_give_the_exact_costs_tick_by_tick(chaining, recent):
    # Orders arrive and are picked up, robots move; the pool must give
    # assignment_costs' matrix every tick. With a 3-order `recent` block the
    # first 30 orders go straight to the pool, and it moves, packs and grows
    # many times.
    layout, demand = warehouse()
    world = random_world(layout, demand, 60, 30, seed=3)
    view = world.view
    pool = OrderFields(layout, recent=recent)
    navigator = make_navigator("shortest-path")
    rng = np.random.default_rng(3)
    dispatcher = AsnasSwap(chaining=chaining)
    for tick in range(80):
        orders = view.waiting_orders()
        robots = np.arange(view.n_robots) if chaining else np.flatnonzero(view.robot_load < 0)
        got = pool.costs(view, orders, robots, chaining)
        want = assignment_costs(view, orders, chaining)[robots]
        assert got is not None and got.dtype == want.dtype
        assert np.array_equal(got, want), tick
        assert got.flags.c_contiguous
        narrow = pool.costs(view, orders, robots, chaining, dtype=np.int32)
        assert narrow.dtype == np.int32 and np.array_equal(narrow, want), tick
        world.assign(dispatcher.assign(view))
        world.step(navigator.moves(view, world.goals()), tick + 1.0)
        free = demand[view.cell_order[demand] == NO_ORDER]
        for cell in rng.choice(free, int(rng.integers(0, 5)), replace=False).tolist():
            world.add_order(cell, 0, tick + 1.0)
    status = world.order_table()["status"]
    assert world.n_orders > 50  # orders arrived ...
    assert np.count_nonzero(status == OrderStatus.CARRIED) > 5  # ... and were taken


def test_order_fields_with_orders_seen_out_of_id_order():
    # A world's new orders always have the largest ids; the pool does not
    # rely on it. Order 1 is first seen after orders 2 and 3 went to the pool.
    layout, demand = warehouse()
    world = random_world(layout, demand, 80, 6, seed=6)
    view = world.view
    pool = OrderFields(layout, recent=1)
    waiting = view.waiting_orders()
    robots = np.flatnonzero(view.robot_load == NO_ORDER)
    for orders in (waiting[2:4], waiting[1:4], waiting[[1, 3, 5]], waiting):
        got = pool.costs(view, orders, robots, False)
        assert np.array_equal(got, assignment_costs(view, orders, False)[robots])


@pytest.mark.slow
def test_order_fields_over_budget_fall_back_to_the_layout():
    layout, demand = warehouse()
    world = random_world(layout, demand, 150, 100, seed=4)
    view = world.view
    # uint16 fields on this floor (under 65,535 cells): 50 orders at most.
    small = OrderFields(layout, max_bytes=2 * layout.n_cells * 50)
    orders = view.waiting_orders()
    assert small.costs(view, orders, np.arange(150), False) is None
    assert small.costs(view, orders[:50], np.arange(150), False) is not None
    big, tight = AsnasSwap(), AsnasSwap()
    out = big.assign(view)
    tight.assign(view)  # builds the pool; then shrink it below the orders
    assert tight._fields is not None
    tight._fields.max_slots = 50
    tight._last = None
    assert tight.assign(view).tolist() == out.tolist()


def split_floor(rows: int, cols: int) -> Layout:
    """An open floor cut in two by a wall: the far half reaches no entrance."""
    free = np.ones((rows, cols), dtype=bool)
    free[rows // 2, :] = False
    return Layout(free, [(0, 0), (0, cols - 1)], name=f"split {rows}x{cols}")


@pytest.mark.slow
@pytest.mark.parametrize(("rows", "cols"), [(12, 30), (260, 260)])
@pytest.mark.parametrize("chaining", [False, True])
def test_order_fields_keep_unreachable_pairs_unreachable(rows, cols, chaining):
    # 12 x 30 stores uint16 fields (65,535 standing for UNREACHABLE); 260 x
    # 260, 67,340 cells, is past 16 bits and stores int32. Robots and orders
    # on both halves, a third of the robots loaded: every barred pair and
    # every trip through an unreachable entrance reads as assignment_costs.
    layout = split_floor(rows, cols)
    cells = np.flatnonzero(~layout.is_entrance)
    world = random_world(layout, cells, 30, 40, seed=rows)
    view = world.view
    pool = OrderFields(layout, recent=8)
    assert pool._dtype == (np.uint16 if layout.n_cells < 65535 else np.int32)
    orders = view.waiting_orders()
    robots = np.arange(view.n_robots)
    want = assignment_costs(view, orders, chaining)
    assert (want >= U).any() and (want < U).any()
    for dtype in (np.int64, np.int32):
        got = pool.costs(view, orders, robots, chaining, dtype=dtype)
        assert np.array_equal(got, want)
    got = pool.costs(view, orders[::2], robots, chaining)  # a pool with holes
    assert np.array_equal(got, assignment_costs(view, orders[::2], chaining))


# --------------------------------------------------------------- the kernels
def _greedy_pairs_numpy(lo, hi, gain, n_robots):
    """Disjoint pairs, best first (largest gain, then lowest ids), in passes."""
    rank = (int(gain.max()) - gain) * (n_robots * n_robots) + lo * n_robots + hi
    best = np.empty(n_robots, dtype=np.int64)
    used = np.zeros(n_robots, dtype=bool)
    partner = np.full(n_robots, -1, dtype=np.int64)
    while len(rank):
        best.fill(np.iinfo(np.int64).max)
        np.minimum.at(best, lo, rank)
        np.minimum.at(best, hi, rank)
        mine = (best[lo] == rank) & (best[hi] == rank)
        partner[lo[mine]] = hi[mine]
        used[lo[mine]] = True
        used[hi[mine]] = True
        rest = ~(used[lo] | used[hi])
        lo, hi, rank = lo[rest], hi[rest], rank[rest]
    kept = np.flatnonzero(partner >= 0)
    return kept, partner[kept]


def swap_nearest_numpy(cost, columns, nearest, nearest_cost):
    """:func:`swap_nearest` as numpy of commit 93d472f wrote it: the reference.

    Rounds over the candidate pairs (each robot and the holders of its
    nearest orders; each robot without an order and the holder of its best
    offer), recomputing only the entries an exchange touched.
    """
    cost = np.asarray(cost, dtype=np.int64)
    n_robots, n = cost.shape
    flat = np.ascontiguousarray(cost).ravel()
    a = columns.copy()
    rows = np.arange(n_robots, dtype=np.int64)
    o = np.repeat(rows, nearest.shape[1])
    j = nearest.ravel()
    c_oj = nearest_cost.ravel()
    listed = j >= 0
    o, j, c_oj = o[listed], j[listed], c_oj[listed]
    holder = np.full(n, -1, dtype=np.int64)
    has = a >= 0
    holder[a[has]] = rows[has]
    own = np.where(has, flat[rows * n + np.maximum(a, 0)], 0)
    gain = np.zeros(len(o), dtype=np.int64)
    in_pair = np.zeros(n_robots, dtype=bool)
    held_by_pair = np.zeros(n + 1, dtype=bool)
    stale = np.arange(len(o))
    while True:
        so, sj = o[stale], j[stale]
        h = holder[sj]
        ok = (h >= 0) & (h != so)
        h = np.where(ok, h, 0)
        a_o = a[so]
        cross = np.where(a_o >= 0, flat[h * n + np.maximum(a_o, 0)], 0)
        gain[stale] = np.where(ok, own[so] + own[h] - c_oj[stale] - cross, 0)
        up = np.flatnonzero(gain > 0)
        po, ph, g = o[up], holder[j[up]], gain[up]
        idle = np.flatnonzero(a < 0)
        if len(idle) and len(idle) < n_robots:
            held = np.flatnonzero(holder >= 0)
            offer = own[holder[held]] - cost[idle][:, held]
            best_j = np.argmax(offer, axis=1)
            best_g = offer[np.arange(len(idle)), best_j]
            takes = best_g > 0
            po = np.concatenate([po, idle[takes]])
            ph = np.concatenate([ph, holder[held[best_j[takes]]]])
            g = np.concatenate([g, best_g[takes]])
        if not len(g):
            break
        lo, hi = _greedy_pairs_numpy(np.minimum(po, ph), np.maximum(po, ph), g, n_robots)
        a[lo], a[hi] = a[hi], a[lo]
        moved = np.concatenate([lo, hi])
        in_pair[:] = False
        in_pair[moved] = True
        mine_now = a[moved]
        holder[mine_now[mine_now >= 0]] = moved[mine_now >= 0]
        own[moved] = np.where(mine_now >= 0, flat[moved * n + np.maximum(mine_now, 0)], 0)
        held_by_pair[:] = False
        held_by_pair[mine_now] = True
        stale = np.flatnonzero(in_pair[o] | held_by_pair[j])
    return a


@pytest.mark.slow
@settings(max_examples=300, deadline=None)
@given(costs, st.integers(1, 6), st.integers(0, 2**32 - 1))
def test_swap_rounds_give_the_numpy_formulation_s_answer(cost, k, seed):
    cost, twin = with_twins(cost, seed)
    near, near_cost, greedy = greedy_nearest(cost, k)
    want = swap_nearest_numpy(cost, greedy, near, near_cost).tolist()
    assert swap_nearest(cost, greedy, near, near_cost).tolist() == want
    narrow = cost.astype(np.int32)
    assert swap_nearest(narrow, greedy, near, near_cost).tolist() == want
    assert swap_nearest(narrow, greedy, near, near_cost, twin).tolist() == want


@pytest.mark.parametrize("seed", range(8))
def test_swap_rounds_give_the_numpy_answer_with_many_robots_without_orders(seed):
    # More robots than orders: most end greedy without one, and their offers
    # are kept across several rounds of exchanges (the incremental part).
    rng = np.random.default_rng(seed)
    robots, orders = int(rng.integers(80, 300)), int(rng.integers(10, 120))
    cost = rng.integers(0, 60, (robots, orders))
    cost[rng.random(cost.shape) < 0.1] = U
    cost, twin = with_twins(cost, seed)
    near, near_cost, greedy = greedy_nearest(cost, 16)
    want = swap_nearest_numpy(cost, greedy, near, near_cost).tolist()
    assert swap_nearest(cost, greedy, near, near_cost).tolist() == want
    assert swap_nearest(cost, greedy, near, near_cost, twin).tolist() == want


def _plain(kernel):
    """A kernel's plain-Python source (itself where numba is missing)."""
    return getattr(kernel, "py_func", kernel)


@pytest.mark.slow
@settings(max_examples=60, deadline=None)
@given(costs, st.integers(0, 5), st.integers(0, 2**32 - 1))
def test_compiled_kernels_equal_their_python_source(cost, k, seed):
    cost, twin = with_twins(cost, seed)
    r, m = cost.shape
    k = min(k, m)
    hints = np.random.default_rng(seed).integers(-1, m, (r, 4))
    runs = []
    for top_k, swap in (
        (asnas._top_k, asnas._swap_rounds),
        (_plain(asnas._top_k), _plain(asnas._swap_rounds)),
    ):
        out = np.full(r, -1, dtype=np.int64)
        near, near_cost = top_k(cost, k, hints, twin, np.zeros(m, dtype=np.bool_), out)
        a = swap(cost, out.copy(), near, near_cost, twin)
        runs.append((near.tolist(), near_cost.tolist(), out.tolist(), a.tolist()))
    assert runs[0] == runs[1]


# -------------------------------------------------------- above the threshold
MEDIUM = [(140, 120), (200, 150), (80, 250), (300, 60)]  # above both thresholds


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(DISPATCHERS))
@pytest.mark.parametrize("chaining", [False, True])
def test_pruned_assignments_are_valid(name, chaining):
    layout, demand = warehouse()
    for seed, (robots, orders) in enumerate(MEDIUM):
        world = random_world(layout, demand, robots, orders, seed)
        view = world.view
        dispatcher = DISPATCHERS[name](chaining=chaining)
        spy = Spy(dispatcher)
        out = dispatcher.assign(view)
        assert spy.calls == 1
        given_ = out[out != NO_ORDER]
        assert len(np.unique(given_)) == len(given_)  # an order has at most one robot
        assert np.isin(given_, view.waiting_orders()).all()  # only waiting orders
        if not chaining:
            assert (out[view.robot_load != NO_ORDER] == NO_ORDER).all()
        cost = assignment_costs(view, view.waiting_orders(), chaining)
        robots_ = np.flatnonzero(out != NO_ORDER)
        columns = np.searchsorted(view.waiting_orders(), out[robots_])
        assert (cost[robots_, columns] < U).all()
        world.assign(out)  # the world's own checks accept it


@pytest.mark.slow
@pytest.mark.parametrize("chaining", [False, True])
def test_pruned_costs_stay_within_the_stated_factor(chaining):
    layout, demand = warehouse()
    worst = {"asnas-swap": 0.0, "hungarian": 0.0}
    for seed in range(6):
        for robots, orders in MEDIUM:
            world = random_world(layout, demand, robots, orders, 100 + seed)
            view = world.view
            for name in worst:
                pruned = DISPATCHERS[name](chaining=chaining).assign(view)
                ref = exact(view, view.waiting_orders(), name, chaining)
                pairs, cost = score(view, pruned, chaining)
                ref_pairs, ref_cost = score(view, ref, chaining)
                assert pairs == ref_pairs, (name, robots, orders)
                worst[name] = max(worst[name], cost / ref_cost)
    assert worst["asnas-swap"] <= SWAP_COST_BOUND, worst
    assert worst["hungarian"] <= HUNGARIAN_COST_BOUND, worst
    assert worst["hungarian"] >= 1.0  # never below the optimum


@pytest.mark.slow
@settings(max_examples=300, deadline=None)
@given(costs, st.integers(1, 6))
def test_pruned_swap_only_exchanges_and_never_costs_more(cost, k):
    near, near_cost = nearest_columns(cost, k)
    greedy = greedy_assign(cost)
    cols = swap_nearest(cost, greedy, near, near_cost)

    def total(c: np.ndarray) -> int:
        return int(sum(cost[i, j] for i, j in enumerate(c.tolist()) if j >= 0))

    assert sorted(cols[cols >= 0].tolist()) == sorted(greedy[greedy >= 0].tolist())
    assert np.all(cost[cols >= 0, cols[cols >= 0]] < U)
    assert total(cols) <= total(greedy)
    # No candidate pair is left that would gain.
    a = cols.tolist()
    holder = {j: i for i, j in enumerate(a) if j >= 0}
    for o, row in enumerate(near.tolist()):
        for j in row:
            h = holder.get(j, -1)
            if j < 0 or h < 0 or h == o:
                continue
            own_o = cost[o, a[o]] if a[o] >= 0 else 0
            cross = cost[h, a[o]] if a[o] >= 0 else 0
            assert own_o + cost[h, j] - cost[o, j] - cross <= 0


@pytest.mark.slow
@settings(max_examples=300, deadline=None)
@given(costs, st.integers(1, 6))
def test_sparse_hungarian_is_valid_and_exact_with_every_pair(cost, k):
    cols = sparse_optimal_columns(cost, k)
    has = cols >= 0
    assert len(set(cols[has].tolist())) == int(has.sum())
    assert np.all(cost[has, cols[has]] < U)
    # At least as many pairs as greedy; never dearer than the pruned ASNAS-swap
    # assignment it holds, never cheaper than the optimum at as many pairs.
    assert has.sum() >= (greedy_assign(cost) >= 0).sum()
    swap = asnas_columns_at_scale(cost, swap=True, k=k)
    if has.sum() == (swap >= 0).sum():
        assert cost[has, cols[has]].sum() <= cost[swap >= 0, swap[swap >= 0]].sum()
    best = optimal_columns(cost)
    if has.sum() == (best >= 0).sum():
        assert cost[has, cols[has]].sum() >= cost[best >= 0, best[best >= 0]].sum()
    # With every pair near, the sparse problem is the full one.
    full = sparse_optimal_columns(cost, max(cost.shape))
    fh = full >= 0
    assert fh.sum() == (best >= 0).sum()
    assert cost[fh, full[fh]].sum() == cost[best >= 0, best[best >= 0]].sum()


# ---------------------------------------------------------------- determinism
@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(DISPATCHERS))
def test_same_state_same_answer_whatever_came_before(name):
    # A dispatcher that ran 30 ticks (its order pool in some slot order, its
    # last answer cached) answers the state as a fresh one does.
    layout, demand = warehouse()
    world = random_world(layout, demand, 150, 120, seed=5)
    view = world.view
    navigator = make_navigator("shortest-path")
    rng = np.random.default_rng(5)
    seasoned = DISPATCHERS[name]()
    for tick in range(30):
        out = seasoned.assign(view)
        assert seasoned.assign(view).tolist() == out.tolist()  # asked twice
        assert DISPATCHERS[name]().assign(view).tolist() == out.tolist()
        world.assign(out)
        world.step(navigator.moves(view, world.goals()), tick + 1.0)
        free = demand[view.cell_order[demand] == NO_ORDER]
        for cell in rng.choice(free, int(rng.integers(0, 6)), replace=False).tolist():
            world.add_order(cell, 0, tick + 1.0)


def scaled(robots: int, per_hour: float, horizon: int) -> Scenario:
    base = load_scenario("warehouse-10-20", horizon=horizon)
    data = base.model_dump(mode="json")
    data["fleet"]["robots"] = robots
    data["demand"]["orders_per_hour"] = per_hour
    buf = io.StringIO()
    YAML(typ="safe", pure=True).dump(data, buf)
    return parse_scenario(buf.getvalue(), source=f"{robots} robots", base_dir=base.base_dir)


@pytest.mark.slow
def test_a_day_on_the_pruned_path_replays_exactly():
    scenario = scaled(100, 20000.0, 240)

    def day():
        dispatcher = AsnasSwap()
        spy = Spy(dispatcher)
        engine = DayEngine(scenario, 1, dispatcher, make_navigator("shortest-path"))
        return engine.run(), spy.calls

    (first, calls), (second, _) = day(), day()
    assert calls > 50  # most ticks took the pruned path
    assert np.array_equal(first.distance, second.distance)
    assert np.array_equal(first.fulfilled, second.fulfilled)
    assert first.orders.equals(second.orders)
