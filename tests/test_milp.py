"""The milp dispatcher: optimal on small instances, rules kept, latency in the loop, replay."""

from __future__ import annotations

import dataclasses
import itertools
from functools import cache

import numpy as np
import pandas as pd
import pytest

import policies.dispatch.milp as milp
from policies.base import PolicyContext, make_dispatcher
from policies.dispatch.milp import (
    TRACE_COLUMNS,
    Instance,
    MilpDispatcher,
    brute_force,
    build_instance,
    route_figures,
    solve_instance,
)
from policies.navigation.shortest_path import ShortestPath
from whsim.engine import simulate_day
from whsim.errors import ModelFileError, PolicyParamError
from whsim.layout import UNREACHABLE, Layout
from whsim.metrics import DayResult
from whsim.scenario import load_scenario
from whsim.world import NO_ORDER, World

U = UNREACHABLE
SHORT = 1200
# Wall-clock figures: the only trace column that differs between identical runs.
REPLAYED = [c for c in TRACE_COLUMNS if c != "solve_seconds"]


def context(day: int = 1) -> PolicyContext:
    return PolicyContext(idle_return=False, horizon=10_000, day=day)


def drive(w: World, d: MilpDispatcher, ticks: int, arrivals=(), start: int = 0) -> list[list[int]]:
    """Tick the world as the engine does; ``arrivals``: (time, cell). Returns the assignments."""
    nav = ShortestPath()
    nav.reset(w.view, np.random.default_rng(0), context())
    pending = sorted(arrivals)
    out = []
    for t in range(start, start + ticks):
        while pending and pending[0][0] <= t:
            w.add_order(pending.pop(0)[1], 0, float(t))
        w.now = float(t)
        a = d.assign(w.view)
        w.assign(a)
        out.append(a.tolist())
        w.step(nav.moves(w.view, w.goals()), t + 1)
        w.check_invariants()
    return out


# ------------------------------------------------- optimal vs brute force
def random_instance(rng: np.random.Generator, robots: int, n: int, k: int) -> Instance:
    first = rng.integers(0, 9, size=(robots, n))
    first[rng.random((robots, n)) < 0.15] = U
    sunk = rng.integers(0, 3, size=robots)
    travel = np.where(first < U, np.maximum(first - sunk[:, None], 0), U)
    first = np.where(first < U, travel + sunk[:, None], U)
    succ = rng.integers(0, 9, size=(n, n))
    succ[rng.random((n, n)) < 0.15] = U
    np.fill_diagonal(succ, U)
    ret = rng.integers(0, 6, size=n)
    return Instance(first, travel, succ, ret, k, int(rng.integers(3, 30)))


SIZES = [(1, 4, 3), (2, 4, 2), (2, 5, 2), (3, 4, 2), (2, 3, 3), (1, 0, 2), (3, 2, 1)]


@pytest.mark.parametrize("solver", ["cp-sat", "exact"])
@pytest.mark.parametrize(("robots", "n", "k"), SIZES)
def test_solution_is_optimal_against_brute_force(robots, n, k, solver):
    rng = np.random.default_rng(robots * 100 + n * 10 + k)
    for _ in range(6):
        inst = random_instance(rng, robots, n, k)
        sol = solve_instance(inst, solver=solver)
        on_time, busy, travel = route_figures(inst, sol.routes)
        assert (sol.on_time, sol.busy, sol.travel) == (on_time, busy, travel)
        assert (on_time, busy, -travel) == brute_force(inst)


@pytest.mark.slow
@pytest.mark.parametrize("solver", ["cp-sat", "exact"])
def test_routes_keep_the_rules(solver):
    rng = np.random.default_rng(7)
    for _ in range(20):
        inst = random_instance(rng, 3, 6, 3)
        sol = solve_instance(inst, solver=solver)
        planned = [j for route in sol.routes for j in route]
        assert len(planned) == len(set(planned))  # one robot per order
        assert all(len(route) <= inst.k for route in sol.routes)
        for r, route in enumerate(sol.routes):
            legs = [inst.first_time[r, route[0]]] if route else []
            legs += [inst.succ[i, j] for i, j in itertools.pairwise(route)]
            assert all(leg < U for leg in legs)  # only reachable legs


def test_late_orders_are_not_planned_and_horizon_orders_routes():
    # E . . . .   robot on the entrance; orders at cells 1 and 3.
    w = World(Layout.from_ascii("E...."), [0])
    w.add_order(1, 0, 0.0)
    w.add_order(3, 0, 0.0)
    inst, orders = build_instance(w.view, w.view.waiting_orders(), k=2, horizon=6)
    # 1 then 3 drops off at 2 and 8; 3 then 1 at 6 and 8: one on time either
    # way, so the second order (late, six more steps) stays out of the plan.
    sol = solve_instance(inst)
    assert [[int(orders[j]) for j in r] for r in sol.routes] == [[0]]
    assert (sol.on_time, sol.travel) == (1, 2)
    sol = solve_instance(dataclasses.replace(inst, horizon=8))
    assert sorted(sol.routes[0]) == [0, 1] and sol.on_time == 2


def test_an_order_no_robot_can_deliver_in_time_is_still_served():
    w = World(Layout.from_ascii("E......"), [0])
    w.add_order(6, 0, 0.0)
    d = MilpDispatcher(horizon=5)
    d.reset(w.view, np.random.default_rng(0), context())
    assert d.assign(w.view).tolist() == [0]  # 12 steps > 5, but the robot would idle


def test_world_instances_match_brute_force(seed_layout):
    rng = np.random.default_rng(3)
    for _ in range(8):
        starts = rng.choice(seed_layout.n_cells, size=2, replace=False)
        w = World(seed_layout, starts)
        for cell in rng.choice(np.flatnonzero(~seed_layout.is_entrance), 4, replace=False):
            w.add_order(int(cell), 0, 0.0)
        w.now = 0.0
        inst, orders = build_instance(w.view, w.view.waiting_orders(), k=2, horizon=30)
        sol = solve_instance(inst)
        assert (sol.on_time, sol.busy, -sol.travel) == brute_force(inst)
        d = MilpDispatcher(k=2, horizon=30)
        d.reset(w.view, np.random.default_rng(0), context())
        expect = [int(orders[r[0]]) if r else NO_ORDER for r in sol.routes]
        assert d.assign(w.view).tolist() == expect


def test_the_model_keeps_at_most_2k_orders_per_robot(seed_layout):
    w = World(seed_layout, [0, 0])
    for cell in range(1, 30):
        w.add_order(cell, 0, 0.0)
    inst, orders = build_instance(w.view, w.view.waiting_orders(), k=3, horizon=120)
    assert inst.n_orders == 2 * 3 * 2
    assert np.all(np.diff(orders) > 0)


# ---------------------------------------------------------------- latency
@pytest.mark.parametrize("latency", [0, 5])
def test_latency_delays_the_plan_by_exactly_l_steps(latency):
    # E . . . .  one robot on the entrance, an order at cell 3 from t = 0.
    w = World(Layout.from_ascii("E...."), [0])
    d = MilpDispatcher(latency=str(latency))
    d.reset(w.view, np.random.default_rng(0), context())
    got = drive(w, d, 12, arrivals=[(0, 3)])
    assert got[:latency] == [[NO_ORDER]] * latency
    assert got[latency] == [0]
    pickup = w.order_table()["pickup"][0]
    assert pickup == latency + 3  # three steps away, starting L steps late
    assert d.day_report()["traces"]["latency_trace"]["latency_steps"].tolist() == [latency]


def test_robots_keep_their_previous_plan_while_a_solve_is_pending():
    # E . . . . .  the robot heads for the order at cell 5 (plan of t = 0, in
    # effect at 5). At t = 7, on cell 2, a nearer order arrives at cell 3.
    w = World(Layout.from_ascii("E....."), [0])
    d = MilpDispatcher(latency="5", horizon=8)
    d.reset(w.view, np.random.default_rng(0), context())
    got = drive(w, d, 7, arrivals=[(0, 5)])
    assert got == [[NO_ORDER]] * 5 + [[0]] * 2
    got = drive(w, d, 3, arrivals=[(7, 3)], start=7)
    # The plan of t = 7 serves the new order (cell 3 drops off at 4 <= 8;
    # cell 5 at 8, the other one then at 14), but only from t = 12: the
    # robot keeps going and picks order 0 up at t = 10.
    assert d._pending is not None
    assert (d._pending.effective, d._pending.plan) == (12.0, [[1]])
    assert got == [[0]] * 3
    drive(w, d, 2, start=10)
    assert w.order_table()["pickup"][0] == 10
    drive(w, d, 1, start=12)
    assert d._plan == [[1]]
    trace = d.day_report()["traces"]["latency_trace"]
    assert trace["time"].tolist() == [0.0, 7.0]


# ----------------------------------------------------------- whole days
@cache
def scenario():
    return load_scenario("seed-replica", horizon=SHORT)


def run_day(policy: str, **kw) -> DayResult:
    return simulate_day(scenario(), 1, policy, **kw)


def assert_same_day(a: DayResult, b: DayResult, same_ticks: bool = True) -> None:
    for name in ("distance", "fulfilled", "pickups", "idle_steps", "blocked_steps", "visits"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    pd.testing.assert_frame_equal(a.orders, b.orders)
    assert a.ticks == b.ticks or not same_ticks
    assert a.extra == b.extra
    ta, tb = a.traces["latency_trace"], b.traces["latency_trace"]
    pd.testing.assert_frame_equal(ta[REPLAYED], tb[REPLAYED])


@pytest.mark.slow
@pytest.mark.parametrize(("latency", "solver"), [("0", "auto"), ("3", "auto"), ("3", "cp-sat")])
def test_same_seed_days_replay_exactly(latency, solver):
    a = run_day(f"milp:latency={latency};solver={solver}")
    b = run_day(f"milp:latency={latency};solver={solver}")
    assert_same_day(a, b)
    assert a.extra["solves"] > 10
    name = "exact" if solver == "auto" else "CP-SAT"  # seed-replica: always within the gate
    assert a.extra["solver"] == name and a.extra["solver_version"]
    assert a.extra["solves_exact" if solver == "auto" else "solves_cp_sat"] == a.extra["solves"]
    assert set(a.traces["latency_trace"]["solver"]) == {name}
    assert set(a.traces["latency_trace"]["status"]) == {"OPTIMAL"}


@pytest.mark.slow
def test_skip_idle_gives_identical_results():
    assert_same_day(run_day("milp:latency=3"), run_day("milp:latency=3", skip_idle=False), False)


@pytest.mark.slow
def test_orders_are_conserved():
    c = run_day("milp:latency=3").order_counts()
    assert c["arrived"] == c["fulfilled"] + c["carried"] + c["waiting"] + c["lost"]
    assert c["fulfilled"] > 0


def save_trace(day: DayResult, path) -> None:
    trace = day.traces["latency_trace"]
    trace.assign(day=day.day)[["day", *trace.columns]].to_csv(path, index=False)


@pytest.mark.slow
def test_a_trace_replays_the_day_that_recorded_it(tmp_path):
    rec = run_day("milp:latency=3")
    save_trace(rec, tmp_path / "latency_trace.csv")
    # A run folder or the file itself.
    assert_same_day(rec, run_day(f"milp:latency=trace:{tmp_path}"))
    assert_same_day(rec, run_day(f"milp:latency=trace:{tmp_path / 'latency_trace.csv'}"))


@pytest.mark.slow
def test_a_trace_from_before_the_solver_column_replays(tmp_path):
    rec = run_day("milp:latency=3")
    trace = rec.traces["latency_trace"].drop(columns="solver")
    trace.assign(day=rec.day)[["day", *trace.columns]].to_csv(tmp_path / "old.csv", index=False)
    assert_same_day(rec, run_day(f"milp:latency=trace:{tmp_path / 'old.csv'}"))


@pytest.mark.slow
def test_a_measured_trace_replays_exactly(tmp_path, monkeypatch):
    # A fake wall clock: solve i "takes" 0.5 .. 4.5 s, so latencies vary 1..5 steps.
    calls = itertools.count()

    def clock() -> float:
        c = next(calls)
        i, end = divmod(c, 2)
        return 100.0 * i + (0.5 + (i * 7) % 5 if end else 0.0)

    monkeypatch.setattr(milp, "_clock", clock)
    rec = run_day("milp:latency=measured")
    steps = rec.traces["latency_trace"]["latency_steps"]
    assert set(steps) == {1, 2, 3, 4, 5}
    assert "solves" in rec.timing_extra and "solves" not in rec.extra
    save_trace(rec, tmp_path / "latency_trace.csv")
    monkeypatch.setattr(milp, "_clock", lambda: 0.0)
    replay = run_day(f"milp:latency=trace:{tmp_path}")
    counts = ("solver", "solves", "orders_per_solve", "solves_exact", "solves_cp_sat")
    rec.extra.update({k: rec.timing_extra[k] for k in counts})
    assert_same_day(rec, replay)


@pytest.mark.slow
def test_a_trace_from_another_run_is_refused(tmp_path):
    save_trace(run_day("milp:latency=3"), tmp_path / "latency_trace.csv")
    with pytest.raises(ModelFileError, match="replay it with the scenario"):
        run_day(f"milp:latency=trace:{tmp_path};epoch=7")


# ------------------------------------------------------------- parameters
def test_parameters_parse_from_the_spec():
    d = make_dispatcher("milp:latency=measured;horizon=120;k=3")
    assert isinstance(d, MilpDispatcher)
    assert (d.latency, d.horizon, d.k, d.epoch, d.threads) == ("measured", 120, 3, 10, 1)
    d = make_dispatcher("milp:latency=5;time_limit=0.5;chaining=true;seed=4")
    assert (d.latency, d.time_limit, d.chaining, d.seed) == ("5", 0.5, True, 4)
    assert make_dispatcher("milp:work_limit=2").work_limit == 2.0


@pytest.mark.parametrize("bad", ["fast", "-2", "1.5", "trace:"])
def test_a_bad_latency_is_a_clear_error(bad):
    with pytest.raises(PolicyParamError, match=r"latency=.*'measured', a whole number"):
        make_dispatcher(f"milp:latency={bad}")


def test_a_missing_trace_file_is_a_clear_error(tmp_path):
    with pytest.raises(ModelFileError, match="cannot read the latency trace"):
        make_dispatcher(f"milp:latency=trace:{tmp_path / 'nope.csv'}")


@pytest.mark.parametrize(
    "bad", ["k=0", "horizon=0", "epoch=-1", "threads=0", "time_limit=-1", "work_limit=-1"]
)
def test_out_of_range_parameters_are_refused(bad):
    with pytest.raises(PolicyParamError, match=bad.partition("=")[0]):
        make_dispatcher(f"milp:{bad}")
