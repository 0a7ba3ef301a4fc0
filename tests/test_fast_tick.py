"""The fast tick equals the plain one (issue 14).

Every shortcut of the tick is driven beside the path it replaces and compared
byte for byte:

* the compiled world (:mod:`whsim.world_kernel`) against the numpy reference
  (``World(compiled=False)``), on random floors, fleets, humans, pick
  stations, assignments and moves, every array after every tick;
* the policies' small-fleet fast paths against their array paths, on the
  same random states;
* whole days with every shortcut on against every shortcut off: the tables
  are identical.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
import pytest

from policies.base import PolicyContext, make_dispatcher, make_navigator
from policies.dispatch.asnas import Asnas, AsnasSwap, MatrixDispatcher
from policies.navigation.shortest_path import ShortestPath
from whsim import world_kernel
from whsim.engine import DayEngine, resolve_policies, simulate_day
from whsim.layout import Layout
from whsim.metrics import DayResult
from whsim.scenario import load_scenario
from whsim.world import NO_ORDER, OrderStatus, World

STATE = [
    "_robots",
    "_occupancy",
    "_cell_order",
    "_order_cell",
    "_order_status",
    "_order_pickup",
    "_order_dropoff",
    "_order_robot",
    "_human_at",
    "blocked_by_cell",
    "visits",
    "arrivals_by_cell",
    "_count",
]
needs_numba = pytest.mark.skipif(not world_kernel.COMPILED, reason="numba not installed")


def random_floor(rng: np.random.Generator) -> tuple[Layout, int | None, int]:
    """A random floor with 1-3 entrances, its entrance capacity and a fleet size."""
    rows, cols = int(rng.integers(1, 6)), int(rng.integers(2, 8))
    free = rng.random((rows, cols)) < 0.8
    cells = [(r, c) for r in range(rows) for c in range(cols)]
    picks = rng.choice(len(cells), size=min(len(cells), int(rng.integers(1, 4))), replace=False)
    entrances = [cells[i] for i in picks]
    for r, c in entrances:
        free[r, c] = True
    layout = Layout(free, entrances)
    capacity = [None, 1, 2][int(rng.integers(3))]
    return layout, capacity, int(rng.integers(1, 7))


def pair_of_worlds(rng: np.random.Generator, robots: int | None = None):
    """The same random world twice: compiled, and the numpy reference."""
    layout, capacity, n = random_floor(rng)
    if robots is not None:
        n, capacity = robots, None
    cap = np.ones(layout.n_cells, dtype=int)
    cap[layout.entrances] = capacity or n
    starts: list[int] = []
    for _ in range(n):
        room = [c for c in range(layout.n_cells) if starts.count(c) < cap[c]]
        if not room:
            break
        starts.append(int(rng.choice(room)))
    pool = [c for c in range(layout.n_cells) if c not in starts and not layout.is_entrance[c]]
    humans = (
        sorted(rng.choice(pool, size=min(len(pool), int(rng.integers(0, 3))), replace=False))
        if pool
        else []
    )
    stations = layout.entrances[: int(rng.integers(0, 2))]
    kw = {
        "entrance_capacity": capacity,
        "patience": int(rng.integers(1, 4)),
        "human_cells": humans,
        "expected_orders": 16,  # small: the order arrays grow during the test
        "station_cells": stations,
    }
    return World(layout, starts, compiled=True, **kw), World(layout, starts, compiled=False, **kw)


def assert_same_world(a: World, b: World) -> None:
    for name in STATE:
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and np.array_equal(x, y, equal_nan=True), name
    assert (a.n_waiting, a.n_orders, a.lost) == (b.n_waiting, b.n_orders, b.lost)


def random_assignment(w: World, rng: np.random.Generator) -> np.ndarray:
    """A valid assignment: distinct waiting orders to random robots, some kept."""
    a = w.view.robot_order.copy()
    waiting = w.waiting_orders()
    if len(waiting) and rng.random() < 0.5:
        a[:] = NO_ORDER
        robots = rng.permutation(w.n_robots)[: len(waiting)]
        a[robots] = rng.permutation(waiting)[: len(robots)]
        a[rng.random(w.n_robots) < 0.2] = NO_ORDER
    return a


@pytest.mark.slow
@needs_numba
@pytest.mark.parametrize("seed", range(60))
def test_compiled_tick_equals_numpy_tick_on_random_worlds(seed: int) -> None:
    rng = np.random.default_rng(seed)
    fast, ref = pair_of_worlds(rng, robots=70 if seed % 15 == 14 else None)
    r = fast.n_robots
    for t in range(60):
        for _ in range(int(rng.poisson(0.7))):
            cell = int(rng.integers(fast.layout.n_cells))
            handling = int(rng.integers(0, 3))
            assert fast.add_order(cell, 0, t, handling=handling) == ref.add_order(
                cell, 0, t, handling=handling
            )
        a = random_assignment(ref, rng)
        fast.assign(a)
        ref.assign(a)
        for idle_return in (False, True):
            assert np.array_equal(fast.goals(idle_return), ref.goals(idle_return))
            assert fast.has_work(idle_return) == ref.has_work(idle_return)
        # Mostly moves toward the goals, so robots meet, queue and deliver.
        goals = ref.goals(bool(t % 2))
        toward = fast.layout.next_action(goals, ref.view.robot_cell)
        moves = np.where(rng.random(r) < 0.7, toward, rng.integers(0, 5, size=r))
        waiting = rng.random(r) < 0.2 if t % 3 == 0 else None
        out_fast = fast.step(moves, t + 1.0, waiting=waiting)
        out_ref = ref.step(moves, t + 1.0, waiting=waiting)
        for name, x, y in zip(out_ref._fields, out_fast, out_ref, strict=True):
            assert x.dtype == y.dtype and np.array_equal(x, y), (t, name)
        assert_same_world(fast, ref)
        assert fast.frozen == ref.frozen
        if fast._n_humans and t % 2:
            directions = rng.integers(1, 5, size=fast._n_humans)
            fast.move_humans(directions)
            ref.move_humans(directions)
        fast.check_invariants()


@needs_numba
def test_compiled_tick_refuses_a_bad_move_like_numpy() -> None:
    layout = Layout(np.ones((1, 3), dtype=bool), [(0, 0)])
    for compiled in (True, False):
        w = World(layout, [1], compiled=compiled)
        with pytest.raises(IndexError):
            w.step(np.array([7]), 1.0)
        assert w.view.robot_cell.tolist() == [1]  # nothing changed


def test_world_falls_back_to_numpy_without_numba(monkeypatch) -> None:
    monkeypatch.setattr(world_kernel, "COMPILED", False)
    w = World(Layout(np.ones((1, 3), dtype=bool), [(0, 0)]), [1])
    assert not w.compiled
    w.add_order(2, 0, 0.0)
    w.assign(np.array([0]))
    w.step(np.array([w.layout.next_action(np.array([2]), np.array([1]))[0]]), 1.0)
    assert w.view.robot_load.tolist() == [0]
    assert w.order_table()["status"].tolist() == [OrderStatus.CARRIED]


@pytest.mark.parametrize("seed", range(40))
@pytest.mark.parametrize("compiled", [True, False])
def test_repeating_a_frozen_tick_equals_stepping_it(seed: int, compiled: bool) -> None:
    # Two identical worlds: one repeats a frozen tick k times at once, the
    # other steps the same moves k times.
    a = pair_of_worlds(np.random.default_rng(seed))[0 if compiled else 1]
    b = pair_of_worlds(np.random.default_rng(seed))[0 if compiled else 1]
    rng = np.random.default_rng(1000 + seed)
    repeated = 0
    for t in range(80):
        if rng.random() < 0.3:
            cell = int(rng.integers(a.layout.n_cells))
            a.add_order(cell, 0, t)
            b.add_order(cell, 0, t)
        assignment = random_assignment(a, rng)
        a.assign(assignment)
        b.assign(assignment)
        moves = rng.integers(0, 5, size=a.n_robots)
        out = a.step(moves, t + 1.0)
        b.step(moves, t + 1.0)
        assert a.frozen == (not (out.moved.any() or out.picked.any() or out.dropped.any()))
        if not a.frozen:
            continue
        k = int(rng.integers(1, a.patience + 3))
        if not a.repeat_frozen(k, out.blocked):
            assert a._n_humans or a._has_station  # nothing changed: step b alike
            continue
        for j in range(k):
            again = b.step(moves, t + 2.0 + j)
            assert not (again.moved.any() or again.picked.any() or again.dropped.any())
            assert np.array_equal(again.blocked, out.blocked)
        repeated += 1
        assert_same_world(a, b)
        for name in ("distance", "fulfilled", "pickups", "idle_steps", "blocked_steps", "stalls"):
            assert np.array_equal(getattr(a, name), getattr(b, name)), name
        assert np.array_equal(a.last_moved, b.last_moved)
    assert repeated or a._n_humans or a._has_station


# ------------------------------------------------------ the policies' fast paths
def random_states(seed: int, ticks: int = 40):
    """A random world after each of ``ticks`` random ticks (orders, assignments, moves)."""
    rng = np.random.default_rng(seed)
    w, _ = pair_of_worlds(rng, robots=int(rng.integers(1, 9)) if seed % 2 else None)
    for t in range(ticks):
        for _ in range(int(rng.poisson(1.0))):
            w.add_order(int(rng.integers(w.layout.n_cells)), 0, t)
        w.assign(random_assignment(w, rng))
        yield w, rng
        goals = w.goals(bool(t % 2))
        toward = w.layout.next_action(goals, w.view.robot_cell)
        moves = np.where(rng.random(w.n_robots) < 0.8, toward, rng.integers(0, 5, w.n_robots))
        w.step(moves, t + 1.0)


@needs_numba
@pytest.mark.parametrize("seed", range(30))
def test_asnas_compiled_exact_path_equals_the_array_path(seed: int) -> None:
    dispatchers = [cls(chaining=c) for cls in (Asnas, AsnasSwap) for c in (False, True)]
    for w, _ in random_states(seed):
        for d in dispatchers:
            got = d.assign(w.view)
            want = MatrixDispatcher.assign(d, w.view)
            assert got.dtype == want.dtype and np.array_equal(got, want), d


@needs_numba
@pytest.mark.parametrize("seed", range(30))
def test_hungarian_compiled_small_path_equals_scipy(seed: int) -> None:
    from policies.dispatch import hungarian_kernels
    from policies.dispatch.hungarian import Hungarian

    dispatchers = [Hungarian(chaining=c) for c in (False, True)]
    taken = 0
    for w, _ in random_states(seed):
        v = w.view
        for d in dispatchers:
            want = MatrixDispatcher.assign(d, v)  # costs, then scipy's solver
            out = np.empty(v.n_robots, dtype=np.int64)
            args = d._kernel_args(v)
            if hungarian_kernels.hungarian_small(*args, v.order_cell, d.chaining, out):
                taken += 1
                assert np.array_equal(out, want), d
            assert np.array_equal(d.assign(v), want)
    assert taken > 10  # the compiled path answers (it declines only ties and big instances)


@needs_numba
def test_asnas_compiled_path_leaves_the_pruned_path_past_its_limit() -> None:
    for w, _ in random_states(3):
        d = AsnasSwap()
        d.exact_max_pairs = 0  # every instance with an order takes the pruned path
        assert np.array_equal(d.assign(w.view), MatrixDispatcher.assign(d, w.view))


@needs_numba
@pytest.mark.parametrize("seed", range(30))
@pytest.mark.parametrize("give_way", [True, False])
def test_shortest_path_fast_tick_equals_the_array_path(seed: int, give_way: bool) -> None:
    fast, ref = ShortestPath(give_way=give_way), ShortestPath(give_way=give_way)
    context = PolicyContext(idle_return=False, horizon=100, day=1)
    reset = False
    for w, rng in random_states(seed):
        if not reset:
            fast.reset(w.view, np.random.default_rng(seed), context)
            ref.reset(w.view, np.random.default_rng(seed), context)
            reset = True
        goals = w.goals(bool(rng.random() < 0.5))
        got, want = fast.moves(w.view, goals), ref._moves_arrays(w.view, goals)
        assert got.dtype == want.dtype and np.array_equal(got, want)
        backed = {i: int(b) for i, b in enumerate(fast._backed_to) if b >= 0}
        assert backed == ref._backed
        assert fast._rng.bit_generator.state == ref._rng.bit_generator.state


@needs_numba
@pytest.mark.parametrize("seed", range(20))
def test_puppet_assignment_compiled_equals_numpy(seed: int) -> None:
    from policies.dispatch.superagent import puppet_assignment, puppet_assignment_arrays

    for w, rng in random_states(seed):
        moves = rng.integers(0, 5, size=w.n_robots)
        got = puppet_assignment(w.view, moves)
        want = puppet_assignment_arrays(w.view, moves)
        assert got.dtype == want.dtype and np.array_equal(got, want)


# ------------------------------------------------------------------ whole days
NOT_ARRAYS = {"day", "horizon", "orders", "ticks", "decision_seconds", "wall_seconds"}
NOT_ARRAYS |= {"extra", "timing_extra", "traces"}
ARRAYS = [f.name for f in dataclasses.fields(DayResult) if f.name not in NOT_ARRAYS]


def assert_same_day(a: DayResult, b: DayResult) -> None:
    for name in ARRAYS:
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and np.array_equal(x, y), name
    assert a.orders.to_csv() == b.orders.to_csv()
    pd.testing.assert_frame_equal(a.orders, b.orders)
    assert a.extra == b.extra and a.ticks == b.ticks


def plain_day(monkeypatch, scenario, day: int, policy: str | None = None) -> DayResult:
    """The day with every shortcut off: the numpy world and policies, every tick
    computed, each through the event queue (an observer keeps ticks from chaining)."""
    from policies.dispatch import asnas_kernels, ddqn_kernels, hungarian_kernels
    from policies.navigation import shortest_path

    seen: list[float] = []
    with monkeypatch.context() as m:
        m.setattr(world_kernel, "COMPILED", False)
        m.setattr(asnas_kernels, "COMPILED", False)
        m.setattr(ddqn_kernels, "COMPILED", False)
        m.setattr(hungarian_kernels, "COMPILED", False)
        m.setattr(shortest_path, "_COMPILED", False)
        d_spec, n_spec = resolve_policies(scenario, policy)
        policies = (make_dispatcher(d_spec), make_navigator(n_spec))
        engine = DayEngine(
            scenario, day, *policies, skip_idle=False, observer=lambda now, w: seen.append(now)
        )
        result = engine.run()
    assert set(range(scenario.horizon)) <= set(seen)  # each tick was observed at its own time
    return result


DAYS = [
    ("seed-replica", None, 6_000),
    ("seed-replica-congested", None, 6_000),
    ("seed-replica", "asnas", 4_000),
    ("aisles", None, 1_200),
    # ddqn: frozen stretches of a parked fleet (its answer repeats in a repeated state)
    ("seed-replica", "ddqn", 6_000),
    ("seed-replica", "hungarian", 4_000),
]


@pytest.mark.slow
@needs_numba
@pytest.mark.parametrize(("name", "policy", "horizon"), DAYS)
def test_fast_day_equals_plain_day(monkeypatch, name: str, policy: str | None, horizon: int):
    scenario = load_scenario(name, horizon=horizon)
    fast = simulate_day(scenario, 2, policy)
    plain = plain_day(monkeypatch, scenario, 2, policy)
    assert_same_day(fast, dataclasses.replace(plain, ticks=fast.ticks))
