"""The compiled fleet loop gives the days the Python tick gives (issue 14).

* :mod:`whsim.compiled_rng` draws numpy's numbers from numpy's stream;
* the shortest-path navigator's compiled patience rules (side-steps, giving
  way) equal its array path, on a hand-made dead end and random states (the
  random states are ``tests/test_fast_tick.py``'s, which compares the rng
  state after every tick);
* whole days with :mod:`policies.fleet_loop` on equal the same days ticked
  one Python tick at a time (fleet loop off, every other shortcut as usual),
  array for array and order for order, on seed floors and variants of them
  with humans, bigger fleets, one-robot entrances, chaining and both idle
  rules; and the loop really computes those days' ticks.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from test_fast_tick import assert_same_day

from policies import fleet_loop
from policies.base import PolicyContext
from policies.navigation import shortest_path
from policies.navigation.shortest_path import ShortestPath
from whsim import compiled_rng
from whsim.engine import simulate_day
from whsim.layout import Action, Layout
from whsim.scenario import load_scenario
from whsim.scenario.loading import parse_scenario
from whsim.world import World

needs_numba = pytest.mark.skipif(not fleet_loop.COMPILED, reason="numba not installed")
SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"


# ------------------------------------------------------------------ the stream
@needs_numba
@pytest.mark.parametrize("bits", [np.random.PCG64, np.random.MT19937, np.random.Philox])
def test_compiled_draws_are_numpys_draws_from_numpys_stream(bits) -> None:
    from numba import njit

    @njit
    def draw(stream, ns, out):
        for i in range(ns.shape[0]):
            out[i] = compiled_rng.below(stream, ns[i])

    ours, theirs = np.random.Generator(bits(7)), np.random.Generator(bits(7))
    pick = np.random.default_rng(1)
    for _ in range(40):
        # Small ranges (the navigator's 1-4 options, 1 drawing nothing), large
        # ones (rejections are likelier) and Python draws in between, which
        # leave a half-used 64-bit word to the compiled draws and back.
        ns = np.where(pick.random(50) < 0.7, pick.integers(1, 5, 50), pick.integers(1, 2**32, 50))
        out = np.empty(len(ns), dtype=np.int64)
        draw(compiled_rng.stream(ours), ns, out)
        want = np.array([theirs.integers(n) for n in ns.tolist()])
        assert np.array_equal(out, want)
        k = int(pick.integers(1, 4))
        assert np.array_equal(ours.integers(0, 10, size=k, dtype=np.int32),
                              theirs.integers(0, 10, size=k, dtype=np.int32))  # fmt: skip
        assert same_state(ours.bit_generator.state, theirs.bit_generator.state)


def same_state(a, b) -> bool:
    """Two bit generators' state dicts are equal (MT19937's holds an array)."""
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(same_state(a[k], b[k]) for k in a)
    return bool(np.array_equal(a, b))


# ----------------------------------------------------------- patience, compiled
@needs_numba
def test_give_way_out_of_a_dead_end_entrance_compiled_equals_arrays() -> None:
    # E . . .   robot 0 parked (idle) on the one-robot entrance, robot 1 loaded
    # beside it and blocked: robot 1 backs off so robot 0 can come out.
    layout = Layout(np.ones((1, 4), dtype=bool), [(0, 0)])
    world = World(layout, [0, 2], entrance_capacity=1, patience=10)
    world.add_order(3, 0, 0.0)
    world.assign(np.array([-1, 0]))
    right, left, stay = int(Action.RIGHT), int(Action.LEFT), int(Action.STAY)
    world.step(np.array([stay, right]), 1.0)  # robot 1 picks the order up at cell 3
    for t, move in enumerate((left, left, left), start=2):
        world.step(np.array([stay, move]), float(t))  # to cell 1, then blocked by robot 0
    view = world.view
    assert view.robot_cell.tolist() == [0, 1] and view.blocked_streak.tolist() == [0, 1]
    context = PolicyContext(idle_return=False, horizon=100, day=1)
    fast, ref = ShortestPath(), ShortestPath()
    fast.reset(view, np.random.default_rng(3), context)
    ref.reset(view, np.random.default_rng(3), context)
    goals = world.goals()
    got, want = fast.moves(view, goals), ref._moves_arrays(view, goals)
    assert fast._last_plan == shortest_path._PLAN_PATIENCE  # the compiled rules ran
    assert got.tolist() == want.tolist() == [right, right]
    assert fast._rng.bit_generator.state == ref._rng.bit_generator.state


@needs_numba
def test_compiled_patience_rules_equal_the_array_path_on_random_states() -> None:
    # Straight at the rules: random streaks (some past the patience), goals
    # and first actions on random worlds, give-way on and off.
    from test_fast_tick import random_states

    context = PolicyContext(idle_return=False, horizon=100, day=1)
    drew = 0
    for seed, (w, rng) in ((s, x) for s in range(40) for x in random_states(s, ticks=30)):
        view = w.view
        for give_way in (True, False):
            nav = ShortestPath(give_way=give_way)
            nav.reset(view, np.random.default_rng(seed), context)
            streak = rng.integers(0, view.patience + 2, w.n_robots) * (rng.random(w.n_robots) < 0.6)
            w._blocked_streak[:] = streak
            goals = w.goals(bool(rng.random() < 0.5))
            move = rng.random(w.n_robots) < 0.3
            goals[move] = rng.integers(0, w.layout.n_cells, int(move.sum()))
            acts = rng.integers(0, 5, w.n_robots)
            acts[goals == view.robot_cell] = int(Action.STAY)
            want, got = acts.copy(), acts.copy()
            ref_rng = np.random.default_rng(seed)
            nav_ref = ShortestPath(give_way=give_way)
            nav_ref.reset(view, ref_rng, context)
            active = goals != view.robot_cell
            nav_ref._patience(view, view.robot_cell, want, active, active.nonzero()[0])
            _, patience = nav.compiled_plan(view)
            shortest_path._patience_moves(goals, got, *patience)
            assert got.tolist() == want.tolist()
            assert nav._rng.bit_generator.state == ref_rng.bit_generator.state
            drew += nav._rng.bit_generator.state != np.random.default_rng(seed).bit_generator.state
        w._blocked_streak[:] = 0
    assert drew > 100, drew  # the rules drew from the stream


# ------------------------------------------------------------------ whole days
def variant(name: str, **edits: str) -> object:
    """A shipped scenario with lines of its YAML replaced (``old=new`` pairs)."""
    text = (SCENARIOS / f"{name}.yaml").read_text()
    for old, new in edits.values():
        assert old in text, old
        text = text.replace(old, new)
    return parse_scenario(text, source=f"{name} (variant)", base_dir=SCENARIOS)


def scenario_case(case: str):
    if case == "seed-replica-humans":
        return variant("seed-replica", h=("count: 0", "count: 3"))
    if case == "seed-replica-fleet-6":
        return variant(
            "seed-replica",
            r=("robots: 2", "robots: 6"),
            e=("entrance_capacity: null", "entrance_capacity: 2"),
            i=("idle: stay", "idle: return"),
        )
    if case == "seed-replica-chaining-no-give-way":
        return variant(
            "seed-replica",
            d=("policy: asnas-swap", "policy: asnas\n  params: {chaining: true}"),
            n=("policy: shortest-path", "policy: shortest-path\n  params: {give_way: false}"),
        )
    return load_scenario(case)


CASES = [
    ("seed-replica", None, 64_800),
    ("seed-replica", "asnas", 20_000),
    ("seed-replica", "hungarian", 20_000),
    ("seed-replica-congested", "hungarian:chaining=true", 20_000),
    ("seed-replica-congested", None, 64_800),
    ("seed-replica-humans", None, 6_000),
    ("seed-replica-fleet-6", None, 8_000),
    ("seed-replica-chaining-no-give-way", None, 20_000),
    ("aisles", None, 3_000),
    ("pick-station", None, 10_000),  # robots dwell at the station (handling by the arm policy)
]


def day_without_the_loop(monkeypatch, scenario, day: int, policy: str | None):
    with monkeypatch.context() as m:
        m.setattr(fleet_loop, "COMPILED", False)
        return simulate_day(scenario, day, policy)


@pytest.mark.slow
@needs_numba
@pytest.mark.parametrize(("case", "policy", "horizon"), CASES)
def test_fleet_loop_day_equals_the_python_ticks(monkeypatch, case, policy, horizon) -> None:
    if case == "pick-station":
        pytest.importorskip("torch")  # the arm policy sets the handling times
    scenario = scenario_case(case).model_copy(update={"horizon": horizon})
    fast = simulate_day(scenario, 2, policy)
    plain = day_without_the_loop(monkeypatch, scenario, 2, policy)
    assert plain.timing_extra["ticks_compiled"] == 0
    assert_same_day(fast, plain)
    # The loop ran: it computed most of the ticks (those it leaves are the
    # frozen ticks the engine repeats, and each human move's tick boundary).
    compiled = fast.timing_extra["ticks_compiled"]
    assert compiled > (0.3 if case == "seed-replica-congested" else 0.6) * fast.ticks, compiled


@needs_numba
def test_fleet_loop_stays_off_where_it_does_not_apply() -> None:
    sc = load_scenario("seed-replica", horizon=3_000)
    for policy, navigator in (("milp", None), ("asnas-swap", "pibt"), ("random", None)):
        day = simulate_day(sc, 1, policy, navigator)
        assert day.timing_extra["ticks_compiled"] == 0, policy
    assert simulate_day(sc, 1).timing_extra["ticks_compiled"] > 0


@needs_numba
def test_a_short_day_through_the_loop_equals_the_python_ticks(monkeypatch) -> None:
    # The fast subset's check (the slow one above runs whole days).
    sc = load_scenario("seed-replica-congested", horizon=4_000)
    fast = simulate_day(sc, 1)
    assert fast.timing_extra["ticks_compiled"] > 0
    assert_same_day(fast, dataclasses.replace(day_without_the_loop(monkeypatch, sc, 1, None)))


@needs_numba
def test_the_loop_stops_where_run_until_does() -> None:
    # A day advanced in uneven slices (as the Gymnasium envs drive it) is the
    # day run straight: the loop ends its chain before the slice's end.
    from policies.base import make_dispatcher, make_navigator
    from whsim.engine import DayEngine, resolve_policies

    sc = load_scenario("seed-replica-congested", horizon=6_000)

    def engine() -> DayEngine:
        d, n = resolve_policies(sc, None, None)
        return DayEngine(sc, 1, make_dispatcher(d), make_navigator(n))

    straight = engine().run()
    sliced = engine()
    for t in range(137, sc.horizon + 137, 137):
        sliced.run_until(t)
        assert sliced.world.now < t
    assert_same_day(straight, sliced.result())
    assert sliced.ticks_compiled > 0


@needs_numba
def test_a_navigator_pickled_after_use_draws_from_its_own_stream() -> None:
    # The compiled patience call holds the stream's memory addresses: a copy
    # (compare sends policies to its workers) must take its own, not the old.
    import pickle

    from test_fast_tick import random_states

    context = PolicyContext(idle_return=False, horizon=100, day=1)
    for seed in range(6):
        nav = None
        for w, rng in random_states(seed, ticks=20):
            view = w.view
            if nav is None:
                nav = ShortestPath()
                nav.reset(view, np.random.default_rng(seed), context)
            w._blocked_streak[:] = rng.integers(0, view.patience + 2, w.n_robots)
            goals = w.goals()
            twin = pickle.loads(pickle.dumps(nav))
            assert twin._fast is None
            got, want = twin.moves(view, goals), nav.moves(view, goals)
            assert got.tolist() == want.tolist()
            assert twin._rng.bit_generator.state == nav._rng.bit_generator.state
            assert twin._rng is not nav._rng
            w._blocked_streak[:] = 0
