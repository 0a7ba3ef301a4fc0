"""The pibt navigator: priority inheritance, backtracking, world rules, and no gridlock."""

from __future__ import annotations

import numpy as np
import pytest
from floors import random_scenario
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from policies.base import PolicyContext, make_dispatcher, make_navigator
from policies.navigation.pibt import PIBT
from policies.navigation.pibt_kernel import plan, plan_reference
from whsim.engine import DayEngine, simulate
from whsim.layout import Action, Layout
from whsim.scenario import load_scenario, parse_scenario
from whsim.world import World

CONTEXT = PolicyContext(idle_return=False, horizon=1000, day=1)


def kernel(layout: Layout, cur, cands, *, order=None, goal=None, loaded=None, fixed=None,
           clear=(), cap=None, humans=(), compiled=True):  # fmt: skip
    """Run one planning step on a hand-made instance; returns the next cells."""
    n, cells = len(cur), layout.n_cells
    cur = np.asarray(cur, dtype=np.int64)
    cands = np.array([list(c) + [-1] * (5 - len(c)) for c in cands], dtype=np.int64)
    human_at = np.zeros(cells, dtype=bool)
    human_at[list(humans)] = True
    cap = np.ones(cells, dtype=np.int64) if cap is None else np.asarray(cap, dtype=np.int64)
    args = (
        np.arange(n) if order is None else np.asarray(order, dtype=np.int64),
        cur,
        np.asarray(cur if goal is None else goal, dtype=np.int64),
        np.zeros(n, dtype=bool) if loaded is None else np.asarray(loaded, dtype=bool),
        np.zeros(n, dtype=bool) if fixed is None else np.asarray(fixed, dtype=bool),
        np.asarray(clear, dtype=np.int64),
        cands,
        cap,
        human_at,
        layout.is_entrance,
        cap.copy(),
        np.full(cells, -1, dtype=np.int64),
        np.full(n, -1, dtype=np.int64),
        np.zeros(cells, dtype=np.int64),
        np.zeros(cells, dtype=np.int64),
    )
    nxt = (plan if compiled else plan_reference)(*args)
    # The scratch arrays come back clean for the next tick.
    assert (args[11] == -1).all() and not args[13].any() and not args[14].any()
    return nxt.tolist()


CORRIDOR = Layout.from_ascii(
    """
####.#
E.....
"""
)


def c(layout: Layout, r: int, col: int) -> int:
    return layout.cell_at(r, col)


@pytest.mark.parametrize("compiled", [True, False])
def test_pushed_robot_takes_the_pocket_not_the_pushers_cell(compiled: bool) -> None:
    """Corridor swap with a pocket: B, pushed by A, may not swap with A: it takes the pocket."""
    lay = CORRIDOR
    a, b = c(lay, 1, 3), c(lay, 1, 4)
    pocket, end = c(lay, 0, 4), c(lay, 1, 5)
    # B prefers A's cell (its goal lies behind A), then the pocket, then the end.
    nxt = kernel(lay, [a, b], [[b, a], [a, pocket, end, b]], compiled=compiled)
    assert nxt == [b, pocket]


@pytest.mark.parametrize("compiled", [True, False])
def test_backtracking_when_the_pushed_robot_is_boxed_in(compiled: bool) -> None:
    """B cannot leave (its only free move is A's cell): A backtracks to its second choice."""
    lay = CORRIDOR
    a, b, left = c(lay, 1, 4), c(lay, 1, 5), c(lay, 1, 3)
    nxt = kernel(lay, [a, b], [[b, left, a], [a, b]], compiled=compiled)
    assert nxt == [left, b]


@pytest.mark.parametrize("compiled", [True, False])
def test_inheritance_runs_down_a_chain(compiled: bool) -> None:
    lay = CORRIDOR
    cells = [c(lay, 1, k) for k in range(1, 6)]
    # Robots on columns 1-4 each want the next cell right; column 5 is free.
    cur = cells[:4]
    cands = [[cells[k + 1], cells[k]] for k in range(4)]
    nxt = kernel(lay, cur, cands, order=[0, 1, 2, 3], compiled=compiled)
    assert nxt == cells[1:5]


@pytest.mark.parametrize("compiled", [True, False])
def test_ring_rotation_moves_every_robot(compiled: bool) -> None:
    lay = Layout.from_ascii("E..\n...\n")
    ring = [c(lay, 0, 1), c(lay, 0, 2), c(lay, 1, 2), c(lay, 1, 1)]
    cands = [[ring[(k + 1) % 4], ring[k]] for k in range(4)]
    nxt = kernel(lay, ring, cands, compiled=compiled)
    assert nxt == [ring[(k + 1) % 4] for k in range(4)]
    # The world accepts the rotation as planned.
    world = World(lay, ring)
    acts = [int(np.flatnonzero(lay.neighbors[ring[k]] == nxt[k])[0]) for k in range(4)]
    out = world.step(np.array(acts), 1.0)
    assert out.moved.all() and world.view.robot_cell.tolist() == nxt


@pytest.mark.parametrize("compiled", [True, False])
def test_humans_block_cells_and_fixed_robots_cannot_be_pushed(compiled: bool) -> None:
    lay = CORRIDOR
    a, b, left = c(lay, 1, 3), c(lay, 1, 4), c(lay, 1, 2)
    assert kernel(lay, [a], [[b, a]], humans=[b], compiled=compiled) == [a]
    nxt = kernel(lay, [a, b], [[b, left, a], [c(lay, 1, 5), b]], fixed=[False, True],
                 compiled=compiled)  # fmt: skip
    assert nxt == [left, b]


@pytest.mark.parametrize("compiled", [True, False])
def test_entrance_capacity_and_drop_off_room(compiled: bool) -> None:
    lay = Layout.from_ascii("..E..\n")
    e = c(lay, 0, 2)
    cap = np.ones(lay.n_cells, dtype=np.int64)
    cap[e] = 2
    # Two loaded robots enter an entrance of capacity 2; a third one waits.
    cur = [c(lay, 0, 1), c(lay, 0, 3)]
    nxt = kernel(lay, cur, [[e, cur[0]], [e, cur[1]]], goal=[e, e], loaded=[True, True],
                 cap=cap, compiled=compiled)  # fmt: skip
    assert nxt == [e, e]
    # An empty robot passing through needs spare drop-off room (``room``): none is left
    # when a robot already stands there and a loaded one is heading in.
    far = c(lay, 0, 4)
    nxt = kernel(lay, [c(lay, 0, 1), e], [[e, c(lay, 0, 1)], [e, far]], goal=[far, e],
                 cap=cap, compiled=compiled)  # fmt: skip
    assert nxt == [e, e]


@pytest.mark.parametrize("compiled", [True, False])
def test_cleared_cell_is_vacated_and_kept_empty(compiled: bool) -> None:
    lay = CORRIDOR
    a, b, left = c(lay, 1, 3), c(lay, 1, 4), c(lay, 1, 2)
    nxt = kernel(lay, [a, b], [[b, a], [b, a, c(lay, 1, 5)]], clear=[b], compiled=compiled)
    assert nxt == [a, c(lay, 1, 5)]
    nxt = kernel(lay, [left], [[a, left]], clear=[a], compiled=compiled)
    assert nxt == [left]


def test_dead_ends_are_the_cells_off_the_two_core() -> None:
    lay = Layout.from_ascii(
        """
##E##
.....
.#.#.
.....
"""
    )
    core, depth, attach = lay.dead_ends()
    e = lay.cell_at(0, 2)
    assert not core[e] and depth[e] == 1 and attach[e] == lay.cell_at(1, 2)
    assert core.sum() == lay.n_cells - 1
    assert not CORRIDOR.two_core().any()  # a tree has no core


def navigator_day(grid: str, robots: int, **fleet) -> tuple[DayEngine, World]:
    fleet_yaml = "\n".join(f"  {k}: {v}" for k, v in fleet.items())
    text = f"""
schema_version: 1
name: micro
seed: 3
horizon: 3000
layout:
  grid: |
{chr(10).join("    " + row for row in grid.strip().splitlines())}
fleet:
  robots: {robots}
{fleet_yaml}
demand:
  orders_per_hour: 3600
  classes:
    - {{name: A, cells: 1.0, orders: 1.0}}
dispatch:
  policy: asnas-swap
navigation:
  policy: pibt
"""
    sc = parse_scenario(text)
    eng = DayEngine(sc, 1, make_dispatcher("asnas-swap"), make_navigator("pibt"), skip_idle=False)
    return eng, eng.world


def frozen_end(engine: DayEngine) -> int:
    """The day's ``frozen_end``: robots with work and no progress in the last 300 steps."""
    return int(engine.result().summary()["frozen_end"])


@pytest.mark.slow
def test_dead_end_entrance_below_the_fleet_size_does_not_deadlock() -> None:
    """A notch entrance (one neighbour) holding 1 robot, 8 robots returning to it when idle."""
    grid = """
###E####
........
..####..
........
"""
    eng, world = navigator_day(grid, 8, idle="return", entrance_capacity=1)
    for t in range(eng.horizon):
        eng.run_until(t + 1)
        world.check_invariants()
    day = eng.result()
    assert frozen_end(eng) == 0
    # Every robot delivers; a one-slot entrance at the end of a notch caps the
    # rate near one drop-off per 4 ticks (in, out, and the next one in).
    assert day.fulfilled.sum() >= 400
    assert (day.fulfilled > 0).all()


def test_human_standing_in_a_corridor_is_waited_for() -> None:
    """The plan never enters a human's cell; the robot waits (counted blocked), then passes."""
    lay = Layout.from_ascii("E.....\n")
    start, goal, human = lay.cell_at(0, 1), lay.cell_at(0, 5), lay.cell_at(0, 3)
    world = World(lay, [start], human_cells=[human])
    nav = PIBT()
    nav.reset(world.view, np.random.default_rng(0), CONTEXT)
    goals = np.array([goal])
    for t in range(5):
        out = world.step(nav.moves(world.view, goals), t + 1, waiting=nav.waiting)
        world.check_invariants()
    assert world.view.robot_cell[0] == lay.cell_at(0, 2)  # waiting next to the human
    assert nav.waiting[0] and out.blocked[0] and world.blocked_steps[0] >= 4
    world.move_humans(np.array([int(Action.RIGHT)]))  # the human walks on to (0, 4)
    world.move_humans(np.array([int(Action.UP)]))  # and bumps the wall: it stays
    for t in range(5, 7):
        world.step(nav.moves(world.view, goals), t + 1, waiting=nav.waiting)
    assert world.view.robot_cell[0] == lay.cell_at(0, 3)


class Twin(PIBT):
    """Runs the compiled kernel and the plain-Python reference and insists they agree."""

    def __init__(self) -> None:
        super().__init__()
        self.ref = PIBT(compiled=False)

    def reset(self, view, rng, context) -> None:
        state = rng.bit_generator.state
        super().reset(view, rng, context)
        twin_rng = np.random.default_rng()
        twin_rng.bit_generator.state = state
        self.ref.reset(view, twin_rng, context)

    def moves(self, view, goals):
        got = super().moves(view, goals)
        want = self.ref.moves(view, goals)
        assert np.array_equal(got, want)
        assert np.array_equal(self.waiting, self.ref.waiting)
        return got


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 4, 18, 21, 38])
def test_compiled_kernel_equals_the_reference_on_random_floors(seed: int) -> None:
    sc = random_scenario(seed, horizon=400)
    eng = DayEngine(sc, 1, make_dispatcher("asnas-swap"), Twin(), skip_idle=False)
    eng.run()


@pytest.mark.slow
@settings(
    max_examples=30, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)
@given(st.integers(0, 2**31 - 1))
@example(131073)  # an order arriving under a robot at the very end: progress, not a freeze
def test_no_gridlock_on_random_floors(seed: int) -> None:
    """One-lane aisles, dead-end entrances and pockets, capacity 1-3, 0-3 humans,
    robots up to a third of the free cells: invariants hold every tick and
    no robot with work stands still for the last 300 of 2,000 ticks."""
    sc = random_scenario(seed)
    eng = DayEngine(sc, 1, make_dispatcher("asnas-swap"), make_navigator("pibt"), skip_idle=False)
    world = eng.world
    for t in range(sc.horizon):
        eng.run_until(t + 1)
        world.check_invariants()
    assert frozen_end(eng) == 0, (seed, world.layout.to_ascii())


@pytest.mark.slow
@pytest.mark.parametrize("seed", [2, 21, 38, 77])
def test_skipping_quiet_stretches_equals_ticking_every_step(seed: int) -> None:
    """Low demand on random floors with dead ends and humans: long quiet stretches."""
    sc = random_scenario(seed, horizon=3000)
    sc = sc.model_copy(update={"demand": sc.demand.model_copy(update={"orders_per_hour": 30.0})})
    days = []
    for skip in (True, False):
        eng = DayEngine(sc, 1, make_dispatcher("asnas-swap"), make_navigator("pibt"),
                        skip_idle=skip)  # fmt: skip
        days.append((eng.run(), eng.ticks))
    (a, ticks_a), (b, ticks_b) = days
    assert ticks_a < ticks_b == sc.horizon
    assert a.summary() == b.summary() | {"ticks": a.ticks}
    for name in ("distance", "fulfilled", "blocked_steps", "idle_steps", "visits"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert a.orders.equals(b.orders)


def test_a_pibt_scenario_run_on_shortest_path_is_labelled_so() -> None:
    from whsim.engine import policy_label, resolve_policies, scenario_navigator

    scn = load_scenario("aisles-one-lane")
    d, n = resolve_policies(scn, None, "shortest-path")
    assert policy_label(d, n, scenario_navigator(scn)) == "asnas-swap+shortest-path"
    d, n = resolve_policies(scn, None, None)
    assert policy_label(d, n, scenario_navigator(scn)) == "asnas-swap"


@pytest.mark.slow
def test_same_seed_same_tables() -> None:
    sc = load_scenario("aisles", horizon=1200, days=1)
    a = simulate(sc, "asnas-swap", navigator="pibt")
    b = simulate(sc, "asnas-swap", navigator="pibt")
    pd_a, pd_b = a.summary(), b.summary()
    assert pd_a.equals(pd_b)
    assert np.array_equal(a.days[0].distance, b.days[0].distance)


def test_large_fleet_head_on_test_equals_the_matrix_test() -> None:
    rng = np.random.default_rng(5)
    lay = Layout.from_ascii("E" + "." * 199 + "\n" + "." * 200 + "\n")
    for _ in range(20):
        start = rng.choice(np.arange(1, lay.n_cells), size=120, replace=False)
        world = World(lay, start)
        cur = world.view.robot_cell.copy()
        tgt = lay.neighbors[cur, rng.integers(0, 5, size=len(cur))]
        tgt = np.where(tgt < 0, cur, tgt)
        moving = tgt != cur
        swap = (tgt[:, None] == cur[None, :]) & (cur[:, None] == tgt[None, :])
        swap &= moving[:, None] & moving[None, :]
        assert np.array_equal(world._head_on(cur, tgt, moving), swap.any(axis=1))


def test_validate_warns_about_floors_pibt_cannot_keep_moving(tmp_path) -> None:
    import subprocess
    import sys

    from whsim.traffic import traffic_warnings

    base = """
schema_version: 1
name: {name}
layout:
  grid: |
    {grid}
fleet:
  robots: {robots}
demand:
  orders_per_hour: 60
  classes:
    - {{name: A, cells: 1.0, orders: 1.0}}
navigation:
  policy: pibt
"""
    line = base.format(name="line", grid="E.....", robots=2)
    (warning,) = traffic_warnings(parse_scenario(line))
    assert warning.startswith("layout: the floor has no cycle")
    crowded = base.format(name="crowded", grid="E....\n    ....#", robots=8)
    (warning,) = traffic_warnings(parse_scenario(crowded))
    assert "8 robots and 0 humans do not fit on the floor's 8 cells" in warning
    ok = base.format(name="ok", grid="E...\n    ....", robots=2)
    assert traffic_warnings(parse_scenario(ok)) == []
    path = tmp_path / "line.yaml"
    path.write_text(line)
    done = subprocess.run(
        [sys.executable, "-m", "whsim.cli", "validate", str(path)], capture_output=True, text=True
    )
    assert done.returncode == 0
    assert f"{path}: warning: layout: the floor has no cycle" in done.stderr
