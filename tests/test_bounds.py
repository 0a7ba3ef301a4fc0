"""The day's order bound: against exhaustive search, simulated policies, and its own rules."""

from __future__ import annotations

import itertools
from functools import cache

import numpy as np
import pytest

from policies.base import make_dispatcher, make_navigator
from whsim.bounds import day_bound, max_on_time, orders_upper_bound
from whsim.demand import Arrivals
from whsim.engine import DayEngine, day_demand, simulate_day, start_cells
from whsim.layout import Layout
from whsim.scenario import Scenario, parse_scenario

POLICIES = ("asnas-swap", "hungarian", "random")

FLOORS = [
    "E....",
    "..E..",
    "E..\n...",
    "#E#\n...\n...",
    "E.#\n...",
    "E...E",
]


def arrivals(pairs: list[tuple[float, int]]) -> Arrivals:
    pairs = sorted(pairs)
    return Arrivals(
        np.array([t for t, _ in pairs], dtype=float),
        np.array([c for _, c in pairs], dtype=np.int64),
        np.zeros(len(pairs), dtype=np.int64),
    )


# -------------------------------------------------------- exhaustive search
def best_achievable(layout: Layout, starts: list[int], arr: Arrivals, horizon: int) -> int:
    """The most orders any behaviour of the fleet fulfils (exhaustive search).

    Every tick each robot makes any legal move (or stays), drops off on an
    entrance if loaded, then may pick up the order waiting on its cell;
    arrivals (at non-integer times) are added before the first tick after
    them and are lost on a cell that holds a waiting order. With one robot
    this is the exact optimum of the world's rules for any dispatcher and
    navigator, clairvoyant ones included; with two it also ignores
    collisions, a relaxation, so it is still at least any policy's result.
    """
    assert not np.any(arr.times == np.floor(arr.times)), "use non-integer times"
    nb, is_ent = layout.neighbors, layout.is_entrance
    targets = [sorted({int(c) for c in nb[cell] if c >= 0}) for cell in range(layout.n_cells)]
    cell_of = arr.cells.tolist()
    at_tick: dict[int, list[int]] = {}
    for o, t in enumerate(arr.times.tolist()):
        at_tick.setdefault(int(np.ceil(t)), []).append(o)

    @cache
    def value(t: int, cells: tuple[int, ...], loads: tuple[int, ...], waiting: frozenset) -> int:
        if t >= horizon:
            return 0
        wait = dict.fromkeys(waiting)
        taken = {cell_of[o] for o in wait}
        for o in at_tick.get(t, []):
            if cell_of[o] not in taken:  # else lost: two orders never share a cell
                wait[o] = None
                taken.add(cell_of[o])
        order_at = {cell_of[o]: o for o in wait}
        best = 0
        for moved in itertools.product(*(targets[c] for c in cells)):
            dropped = sum(1 for c, ld in zip(moved, loads, strict=True) if ld >= 0 and is_ent[c])
            empty = [ld < 0 or is_ent[c] for c, ld in zip(moved, loads, strict=True)]
            options = [
                [-1, order_at[c]] if e and c in order_at else [-1]
                for c, e in zip(moved, empty, strict=True)
            ]
            for picks in itertools.product(*options):
                chosen = [p for p in picks if p >= 0]
                if len(set(chosen)) != len(chosen):
                    continue
                new_loads = tuple(
                    p if p >= 0 else (-1 if e else ld)
                    for p, e, ld in zip(picks, empty, loads, strict=True)
                )
                rest = frozenset(wait) - set(chosen)
                best = max(best, dropped + value(t + 1, moved, new_loads, rest))
        return best

    return value(0, tuple(starts), tuple([-1] * len(starts)), frozenset())


def random_instance(rng: np.random.Generator, robots: int, max_orders: int, max_h: int):
    layout = Layout.from_ascii(FLOORS[int(rng.integers(len(FLOORS)))])
    horizon = int(rng.integers(3, max_h + 1))
    n = int(rng.integers(1, max_orders + 1))
    # Mostly storage cells; now and then an entrance (distance 0).
    pool = np.arange(layout.n_cells) if rng.random() < 0.2 else np.flatnonzero(~layout.is_entrance)
    times = rng.integers(0, horizon, size=n) + rng.choice([0.25, 0.5, 0.75], size=n)
    cells = rng.choice(pool, size=n)
    if rng.random() < 0.5:
        starts = [int(c) for c in rng.choice(layout.n_cells, size=robots, replace=False)]
    else:
        starts = [int(layout.entrances[0])] * robots
    return layout, arrivals(list(zip(times.tolist(), cells.tolist(), strict=True))), horizon, starts


@pytest.mark.slow
def test_bound_is_at_least_the_one_robot_optimum():
    rng = np.random.default_rng(11)
    tight = 0
    for _ in range(300):
        layout, arr, h, starts = random_instance(rng, robots=1, max_orders=6, max_h=16)
        best = best_achievable(layout, starts, arr, h)
        bound = orders_upper_bound(layout, arr, 1, h, np.array(starts))
        assert bound >= best, (layout.to_ascii(), arr, h, starts)
        tight += bound == best
    assert tight >= 240  # tiny instances: usually exact


@pytest.mark.slow
def test_bound_is_at_least_the_two_robot_optimum_without_collisions():
    rng = np.random.default_rng(12)
    for _ in range(40):
        layout, arr, h, starts = random_instance(rng, robots=2, max_orders=4, max_h=9)
        best = best_achievable(layout, starts, arr, h)
        assert orders_upper_bound(layout, arr, 2, h, np.array(starts)) >= best


# ------------------------------------------- the engine, on given arrivals
def tiny_scenario(grid: str, robots: int, horizon: int, start: list | None = None) -> Scenario:
    lines = "\n".join("    " + row for row in grid.splitlines())
    start_line = f"\n  start: {start}" if start is not None else ""
    return parse_scenario(
        f"""
schema_version: 1
name: tiny
seed: 5
horizon: {horizon}
days: 1
layout:
  grid: |
{lines}
fleet:
  robots: {robots}{start_line}
demand:
  orders_per_hour: 60
  classes:
    - {{name: A, cells: 1.0, orders: 1.0}}
dispatch:
  policy: asnas-swap
"""
    )


def run_given(sc: Scenario, arr: Arrivals, policy: str) -> int:
    """Fulfilled orders of the real engine on the given arrival stream."""
    engine = DayEngine(
        sc, 1, make_dispatcher(policy), make_navigator("shortest-path"), arrivals=arr
    )
    res = engine.run()
    assert res.extra["orders_bound"] >= res.fulfilled.sum()
    assert len(res.orders) == len(arr)
    return int(res.fulfilled.sum())


@pytest.mark.slow
def test_exhaustive_search_is_at_least_the_policies_on_the_same_arrivals():
    # Checks the search's rules are no stricter than the engine's.
    rng = np.random.default_rng(13)
    grid = "E..\n..."
    sc = tiny_scenario(grid, 1, 14)
    layout = sc.build_layout()
    start = start_cells(sc).tolist()
    for _ in range(25):
        n = int(rng.integers(1, 6))
        times = rng.integers(0, 14, size=n) + 0.5
        cells = rng.choice(np.flatnonzero(~layout.is_entrance), size=n)
        arr = arrivals(list(zip(times.tolist(), cells.tolist(), strict=True)))
        best = best_achievable(layout, start, arr, 14)
        bound = orders_upper_bound(layout, arr, 1, 14, start_cells(sc))
        for policy in POLICIES:
            assert bound >= best >= run_given(sc, arr, policy)


@pytest.mark.slow
@pytest.mark.parametrize(("horizon", "expected"), [(3, 0), (4, 1)])
def test_earliest_drop_off_matches_the_engine(horizon, expected):
    # E . .  the robot stands on cell 2 (distance 2); the order arrives at
    # 0.5, is seen by tick 1 and picked up there; moves in ticks 2 and 3; the
    # drop-off is in tick 3 = ceil(a) + d, stamped 4: it needs a horizon of 4.
    sc = tiny_scenario("E..", 1, horizon, start=[[0, 2]])
    arr = arrivals([(0.5, 2)])
    assert run_given(sc, arr, "asnas-swap") == expected
    assert orders_upper_bound(sc.build_layout(), arr, 1, horizon, start_cells(sc)) == expected
    assert best_achievable(sc.build_layout(), [2], arr, horizon) == expected


def test_an_order_on_an_entrance_costs_one_tick():
    layout = Layout.from_ascii("E..")
    arr = arrivals([(0.5, 0), (1.5, 0), (2.5, 0)])
    # Seen by ticks 1, 2, 3; picked up there, dropped off one tick later.
    assert orders_upper_bound(layout, arr, 1, 4) == 2
    assert best_achievable(layout, [0], arr, 4) == 2
    assert orders_upper_bound(layout, arr, 1, 5) == best_achievable(layout, [0], arr, 5) == 3


def test_same_cell_same_tick_arrivals_count_once():
    layout = Layout.from_ascii("E..")
    same = arrivals([(0.25, 1), (0.75, 1)])  # both in (0, 1): the second is lost
    assert orders_upper_bound(layout, same, 2, 20) == best_achievable(layout, [0, 0], same, 20) == 1
    apart = arrivals([(0.75, 1), (1.25, 1)])  # a tick between them
    assert orders_upper_bound(layout, apart, 2, 20) == best_achievable(layout, [0, 0], apart, 20)
    assert orders_upper_bound(layout, apart, 2, 20) == 2


def test_a_robot_off_the_entrance_gets_its_head_start():
    # E . . .  the robot starts on the order's cell (distance 3): order,
    # then the trip back. Without the credit the budget would say 2 * 3 > 4.
    layout = Layout.from_ascii("E...")
    arr = arrivals([(0.5, 3)])
    assert orders_upper_bound(layout, arr, 1, 5, np.array([3])) == 1
    assert best_achievable(layout, [3], arr, 5) == 1
    # From the entrance the round trip (6 ticks) does not fit in the day (5).
    assert orders_upper_bound(layout, arr, 1, 5) == best_achievable(layout, [0], arr, 5) == 0


def test_the_budget_binds_on_a_busy_floor_and_cheapest_orders_go_first():
    # One robot, H = 21 ticks; orders at distance 1 cost 2, at distance 4 cost 8.
    layout = Layout.from_ascii("E....")
    arr = arrivals([(0.5, 1), (0.6, 4), (1.5, 1), (2.5, 4), (3.5, 1), (4.5, 1), (5.5, 1)])
    bound = orders_upper_bound(layout, arr, 1, 21)
    # The five cheap ones (10 ticks) and one dear one (8) fit in 21; not both dear ones.
    assert bound == 6
    assert bound >= best_achievable(layout, [0], arr, 21)


# ------------------------------------------------------------ max_on_time
def test_max_on_time_matches_brute_force():
    rng = np.random.default_rng(14)
    for _ in range(400):
        n = int(rng.integers(0, 8))
        w = rng.integers(0, 9, size=n)
        caps = np.sort(rng.integers(0, 30, size=n))
        best = 0
        for k in range(n, 0, -1):
            if any(
                all(sum(w[i] for i in sub if i <= j) <= caps[j] for j in sub)
                for sub in itertools.combinations(range(n), k)
            ):
                best = k
                break
        assert max_on_time(w, caps) == best, (w, caps)


def test_max_on_time_rejects_decreasing_caps():
    with pytest.raises(ValueError, match="non-decreasing"):
        max_on_time(np.array([1, 1]), np.array([5, 4]))


def test_bad_inputs_are_named():
    layout = Layout.from_ascii("E..")
    with pytest.raises(ValueError, match="robots must be >= 1, got 0"):
        orders_upper_bound(layout, arrivals([]), 0, 10)
    with pytest.raises(ValueError, match="one cell per robot"):
        orders_upper_bound(layout, arrivals([]), 2, 10, np.array([0]))
    assert orders_upper_bound(layout, arrivals([]), 1, 10) == 0


# ------------------------------------------------ scenarios and policies
GRID = "E...\n....\n...."


def day_scenario(robots: int, rate: float, horizon: int, dispatch: str = "asnas-swap") -> Scenario:
    lines = "\n".join("    " + row for row in GRID.splitlines())
    return parse_scenario(
        f"""
schema_version: 1
name: tiny-day
seed: 3
horizon: {horizon}
days: 3
layout:
  grid: |
{lines}
fleet:
  robots: {robots}
demand:
  orders_per_hour: {rate}
  classes:
    - {{name: A, cells: 2, orders: 0.7}}
    - {{name: B, cells: 9, orders: 0.3}}
dispatch:
  policy: {dispatch}
"""
    )


@cache
def fulfilled(robots: int, rate: float, horizon: int, day: int, policy: str) -> int:
    return int(simulate_day(day_scenario(robots, rate, horizon), day, policy).fulfilled.sum())


@pytest.mark.slow
@pytest.mark.parametrize(("robots", "rate"), [(1, 300), (2, 900), (1, 3600), (2, 7200)])
def test_bound_is_at_least_every_simulated_policy(robots, rate):
    sc = day_scenario(robots, rate, 600)
    for day in (1, 2, 3):
        bound = day_bound(sc, day)
        for policy in POLICIES:
            assert bound >= fulfilled(robots, rate, 600, day, policy), (day, policy)


def test_bound_is_tight_for_one_robot_and_sparse_orders():
    # About one order a minute, each served in under 15 steps: every order
    # that can be served is, and the bound counts exactly those.
    sc = day_scenario(1, 60, 1800)
    for day in (1, 2, 3):
        assert day_bound(sc, day) == fulfilled(1, 60, 1800, day, "asnas-swap")


def test_bound_is_the_same_for_every_policy_and_matches_the_day_demand():
    bounds = {p: day_bound(day_scenario(2, 900, 600, dispatch=p), 1) for p in POLICIES}
    assert len(set(bounds.values())) == 1
    sc = day_scenario(2, 900, 600)
    _, arr = day_demand(sc, 1)
    assert bounds["random"] == orders_upper_bound(sc.build_layout(), arr, 2, 600, start_cells(sc))


def test_bound_is_monotone_in_robots_and_horizon():
    sc = day_scenario(1, 7200, 600)
    layout = sc.build_layout()
    _, arr = day_demand(sc, 1)
    by_robots = [orders_upper_bound(layout, arr, r, 600) for r in range(1, 6)]
    assert by_robots == sorted(by_robots) and by_robots[0] < by_robots[-1] <= len(arr)
    by_horizon = [orders_upper_bound(layout, arr, 2, h) for h in range(0, 700, 25)]
    assert by_horizon == sorted(by_horizon) and by_horizon[0] == 0
