"""Dispatch at scale: the exact path below the threshold, the pruned path above it.

Below their threshold (``exact_max_pairs``: robots x waiting orders, 4,096
for ASNAS, 16,384 for hungarian) the dispatchers must give exactly the
seed-scale answer; above it the pruned path must give a valid assignment
close to the exact one (``asnas`` the very same), and the same answer for the
same state whatever the dispatcher saw before. Instances are random states
on the warehouse-10-20 floor: robots on random cells, a third loaded, orders
on shelf-adjacent cells.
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
    greedy_assign_nearest,
    nearest_columns,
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


@settings(max_examples=400, deadline=None)
@given(costs, st.integers(1, 6))
def test_greedy_through_candidate_lists_is_greedy(cost, k):
    # The claim that makes `asnas` identical on both paths, ties included.
    near, _ = nearest_columns(cost, k)
    assert greedy_assign_nearest(cost, near).tolist() == greedy_assign(cost).tolist()


@settings(max_examples=200, deadline=None)
@given(costs, st.integers(1, 6))
def test_nearest_columns_are_a_prefix_of_cost_then_column(cost, k):
    near, near_cost = nearest_columns(cost, k)
    for i, row in enumerate(cost.tolist()):
        order = sorted((c, j) for j, c in enumerate(row) if c < U)[:k]
        want = [j for _, j in order] + [-1] * (near.shape[1] - len(order))
        assert near[i].tolist() == want
        assert near_cost[i].tolist() == [c for c, _ in order] + [U] * (near.shape[1] - len(order))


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


def test_order_fields_over_budget_fall_back_to_the_layout():
    layout, demand = warehouse()
    world = random_world(layout, demand, 150, 100, seed=4)
    view = world.view
    small = OrderFields(layout, max_bytes=4 * layout.n_cells * 50)  # 50 orders at most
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


# -------------------------------------------------------- above the threshold
MEDIUM = [(140, 120), (200, 150), (80, 250), (300, 60)]  # above both thresholds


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
