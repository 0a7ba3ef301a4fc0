"""The milp dispatcher's exact solver: CP-SAT's figures, the tie rule, the gate, the kernel."""

from __future__ import annotations

import itertools
from types import SimpleNamespace

import numpy as np
import pytest
from test_milp import context, random_instance

import policies.dispatch.milp as milp
from policies.base import make_dispatcher
from policies.dispatch import milp_kernels
from policies.dispatch.milp import (
    EXACT,
    EXACT_MAX_ORDERS,
    SOLVER,
    Instance,
    MilpDispatcher,
    brute_force,
    build_instance,
    exact_fits,
    route_figures,
    solve_exact,
    solve_instance,
)
from whsim.engine import simulate_day
from whsim.errors import PolicyParamError
from whsim.layout import UNREACHABLE, Layout
from whsim.scenario import load_scenario
from whsim.world import NO_ORDER, World

U = UNREACHABLE


def figures(inst: Instance, routes: list[list[int]]) -> tuple[int, int, int]:
    on_time, busy, travel = route_figures(inst, routes)
    return on_time, busy, -travel


def robot_routes(inst: Instance, r: int) -> list[list[int]]:
    """Every route of robot ``r`` (legs below UNREACHABLE), the empty one first."""
    out: list[list[int]] = [[]]
    for size in range(1, min(inst.k, inst.n_orders) + 1):
        for route in itertools.permutations(range(inst.n_orders), size):
            legs = [inst.first_time[r, route[0]]]
            legs += [inst.succ[i, j] for i, j in itertools.pairwise(route)]
            if all(leg < U for leg in legs):
                out.append(list(route))
    return out


def reference(inst: Instance) -> tuple[int, int, int]:
    """The best ``(on_time, busy, -travel)`` without weights, by a DP over order sets.

    Each robot's best figures per order set (lexicographic maximum, which
    adds up: the order is translation-invariant), combined robot by robot
    over disjoint sets. Faster than :func:`brute_force`, so larger instances.
    """
    states: dict[int, tuple[int, int, int]] = {0: (0, 0, 0)}
    for r in range(inst.n_robots):
        best: dict[int, tuple[int, int, int]] = {}
        for route in robot_routes(inst, r):
            mask = sum(1 << j for j in route)
            routes = [[] for _ in range(inst.n_robots)]
            routes[r] = route
            f = figures(inst, routes)
            best[mask] = max(best.get(mask, f), f)
        nxt: dict[int, tuple[int, int, int]] = {}
        for used, a in states.items():
            for mask, b in best.items():
                if used & mask == 0:
                    key = used | mask
                    total = (a[0] + b[0], a[1] + b[1], a[2] + b[2])
                    nxt[key] = max(nxt.get(key, total), total)
        states = nxt
    return max(states.values())


def tie_rule_plan(inst: Instance) -> list[list[int]]:
    """The plan the tie rule names, from every plan (tiny instances)."""

    def key(route: list[int]) -> tuple:
        return (1,) if not route else (0, route)

    plans = []

    def walk(r: int, used: set[int], chosen: list[list[int]]) -> None:
        if r == inst.n_robots:
            plans.append(chosen)
            return
        for route in robot_routes(inst, r):
            if not used & set(route):
                walk(r + 1, used | set(route), [*chosen, route])

    walk(0, set(), [])
    best = max(figures(inst, p) for p in plans)
    return min((p for p in plans if figures(inst, p) == best), key=lambda p: [key(x) for x in p])


def tight_instance(rng: np.random.Generator, robots: int, n: int, k: int) -> Instance:
    """Random data with many ties (few distinct legs) and barred entries."""
    inst = random_instance(rng, robots, n, k)
    first = np.where(inst.first_time < U, inst.first_time % 3, U)
    succ = np.where(inst.succ < U, inst.succ % 3, U)
    np.fill_diagonal(succ, U)
    return Instance(first, first.copy(), succ, inst.ret % 2, k, int(rng.integers(1, 8)))


# ------------------------------------------------------ figures and optimum
@pytest.mark.parametrize(
    ("robots", "n", "k"),
    [(1, 5, 3), (2, 5, 2), (3, 4, 2), (2, 6, 1), (3, 5, 3), (1, 1, 1), (2, 0, 3), (3, 2, 3)],
)
def test_exact_equals_cp_sat_and_brute_force(robots, n, k):
    rng = np.random.default_rng(robots * 100 + n * 10 + k)
    for _ in range(8):
        inst = random_instance(rng, robots, n, k)
        ex = solve_exact(inst)
        cp = solve_instance(inst, solver="cp-sat")
        assert (ex.solver, cp.solver) == (EXACT, SOLVER)
        assert figures(inst, ex.routes) == (ex.on_time, ex.busy, -ex.travel)
        assert (ex.on_time, ex.busy, ex.travel) == (cp.on_time, cp.busy, cp.travel)
        assert ex.objective == cp.objective
        assert (ex.on_time, ex.busy, -ex.travel) == brute_force(inst)


@pytest.mark.parametrize(
    ("robots", "n", "k"),
    [(1, 12, 3), (2, 9, 3), (2, 12, 2), (2, 12, 3), (3, 8, 3), (3, 12, 1), (2, 16, 1)],
)
def test_exact_equals_the_reference_up_to_the_gate(robots, n, k):
    rng = np.random.default_rng(robots * 1000 + n * 10 + k)
    for _ in range(3):
        inst = random_instance(rng, robots, n, k)
        assert exact_fits(robots, n, k)
        sol = solve_instance(inst)
        assert sol.solver == EXACT and sol.status == "OPTIMAL"
        planned = [j for route in sol.routes for j in route]
        assert len(planned) == len(set(planned)) and all(len(x) <= k for x in sol.routes)
        assert (sol.on_time, sol.busy, -sol.travel) == reference(inst)


def test_world_instances_match_cp_sat(seed_layout):
    # CP-SAT proves small world models optimal in milliseconds; with 12 orders
    # and a 40-step horizon it does not within 20 s, so there the reference.
    rng = np.random.default_rng(11)
    for n_orders, repeat in ((1, 3), (2, 3), (4, 3), (6, 2), (12, 1), (20, 1)):
        for _ in range(repeat):
            starts = rng.choice(seed_layout.n_cells, size=2, replace=False)
            w = World(seed_layout, starts)
            cells = np.flatnonzero(~seed_layout.is_entrance)
            for cell in rng.choice(cells, n_orders, replace=False):
                w.add_order(int(cell), 0, 0.0)
            inst, _ = build_instance(w.view, w.view.waiting_orders(), k=3, horizon=40)
            ex = solve_instance(inst)
            assert ex.solver == EXACT and inst.n_orders == min(n_orders, 12)
            if n_orders <= 6:
                cp = solve_instance(inst, solver="cp-sat")
                assert cp.status == "OPTIMAL"
                got = (ex.on_time, ex.busy, ex.travel, ex.objective)
                assert got == (cp.on_time, cp.busy, cp.travel, cp.objective)
            else:
                assert (ex.on_time, ex.busy, -ex.travel) == reference(inst)


def test_every_solve_of_a_day_matches_cp_sat(monkeypatch):
    """A seed-replica stretch: each exact solve's figures are CP-SAT's on the same data."""
    solved = []

    def both(inst, **kw):
        ex = solve_instance(inst, **kw)
        cp = solve_instance(inst, **{**kw, "solver": "cp-sat"})
        assert ex.solver == EXACT
        assert (ex.on_time, ex.busy, ex.travel, ex.objective) == (
            cp.on_time,
            cp.busy,
            cp.travel,
            cp.objective,
        )
        solved.append(inst.n_orders)
        return ex

    monkeypatch.setattr(milp, "solve_instance", both)
    simulate_day(load_scenario("seed-replica", horizon=1500), 1, "milp:latency=2")
    assert len(solved) > 50 and max(solved) >= 3


# ----------------------------------------------------------------- ties
def test_the_tie_rule_gives_the_lower_robot_and_the_lower_columns():
    # Two identical robots, three identical orders, one order per route: all
    # assignments tie; robot 0 takes column 0, robot 1 column 1.
    first = np.full((2, 3), 2)
    succ = np.full((3, 3), 1)
    np.fill_diagonal(succ, U)
    inst = Instance(first, first, succ, np.ones(3, dtype=np.int64), 1, 100)
    assert solve_exact(inst).routes == [[0], [1]]
    # One order both reach alike: robot 0 works, robot 1 idles.
    one = Instance(first[:, :1], first[:, :1], succ[:1, :1], np.ones(1, dtype=np.int64), 3, 100)
    assert solve_exact(one).routes == [[0], []]
    # One robot, k = 2, two orders: [0, 1] and [1, 0] tie; [0, 1] is smaller.
    inst = Instance(first[:1, :2], first[:1, :2], succ[:2, :2], np.ones(2, dtype=np.int64), 2, 100)
    assert solve_exact(inst).routes == [[0, 1]]


@pytest.mark.parametrize(("robots", "n", "k"), [(1, 4, 3), (2, 4, 2), (3, 3, 2), (2, 3, 3)])
def test_the_tie_rule_is_the_docstrings(robots, n, k):
    rng = np.random.default_rng(robots + 10 * n + 100 * k)
    for _ in range(10):
        inst = tight_instance(rng, robots, n, k)
        assert solve_exact(inst).routes == tie_rule_plan(inst)


# ----------------------------------------------------------------- gate
def test_above_the_gate_cp_sat_runs(monkeypatch):
    # One robot, k = 1: 17 orders is past EXACT_MAX_ORDERS, and easy for CP-SAT.
    n = EXACT_MAX_ORDERS + 1
    rng = np.random.default_rng(5)
    first = rng.integers(1, 20, size=(1, n))
    succ = np.full((n, n), 3)
    np.fill_diagonal(succ, U)
    inst = Instance(first, first, succ, rng.integers(0, 5, size=n), 1, 30)
    assert not exact_fits(1, n, 1) and exact_fits(1, n - 1, 1)
    assert solve_instance(inst).solver == SOLVER
    with pytest.raises(ValueError, match="at most 16 orders"):
        solve_instance(inst, solver="exact")
    small = Instance(first[:, :-1], first[:, :-1], succ[:-1, :-1], inst.ret[:-1], 1, 30)
    assert solve_instance(small).solver == EXACT
    assert solve_instance(small, solver="cp-sat").solver == SOLVER
    # The work bound: a model exactly at it is exact, one step past it is not.
    work = milp_kernels.exact_work(3, 6, 2)
    monkeypatch.setattr(milp, "EXACT_MAX_WORK", work)
    assert exact_fits(3, 6, 2) and not exact_fits(3, 7, 2)
    monkeypatch.setattr(milp, "EXACT_MAX_WORK", work - 1)
    assert not exact_fits(3, 6, 2)
    assert solve_instance(random_instance(rng, 3, 6, 2)).solver == SOLVER
    # A graph that CP-SAT would prune (neighbours < n) is not the exact model.
    assert not exact_fits(1, 5, 1, neighbours=4)


def test_solver_cp_sat_and_exact_days():
    sc = load_scenario("seed-replica", horizon=600)
    cp = simulate_day(sc, 1, "milp:solver=cp-sat")
    assert cp.extra["solver"] == "CP-SAT" and cp.extra["solves_exact"] == 0
    assert set(cp.traces["latency_trace"]["solver"]) == {"CP-SAT"}
    ex = simulate_day(sc, 1, "milp:solver=exact")
    assert ex.extra["solver"] == "exact" and ex.extra["solves_cp_sat"] == 0
    assert ex.extra["solves_exact"] == ex.extra["solves"] > 0
    auto = simulate_day(sc, 1, "milp")
    assert auto.extra == ex.extra
    assert auto.orders.equals(ex.orders)


def test_a_bad_solver_is_a_clear_error():
    with pytest.raises(PolicyParamError, match=r"solver='fast' is not valid; use auto"):
        make_dispatcher("milp:solver=fast")
    assert make_dispatcher("milp:solver=CP-SAT").solver == "cp-sat"
    assert MilpDispatcher().solver == "auto"


def test_solver_exact_is_refused_for_a_fleet_past_the_gate(seed_layout):
    w = World(seed_layout, [0, 1, 2])  # 2 * 3 * 3 = 18 orders > 16
    d = MilpDispatcher(solver="exact")
    with pytest.raises(PolicyParamError, match="solver=exact takes models of at most 16"):
        d.reset(w.view, np.random.default_rng(0), context())
    MilpDispatcher(solver="exact", k=2).reset(w.view, np.random.default_rng(0), context())


# --------------------------------------------------------------- kernel
@pytest.mark.skipif(not milp_kernels.COMPILED, reason="numba not installed")
def test_the_compiled_kernel_equals_its_python_reference():
    rng = np.random.default_rng(2)
    python = milp_kernels.exact_routes.py_func
    for robots, n, k in [(1, 5, 3), (2, 6, 3), (3, 5, 2), (2, 8, 2), (4, 4, 1), (2, 0, 2)]:
        for make in (random_instance, tight_instance):
            for _ in range(4):
                inst = make(rng, robots, n, k)
                args = (inst.first_time, inst.first_travel, inst.succ, inst.ret, k, inst.horizon)
                a = np.zeros((robots, max(min(k, n), 1)), dtype=np.int64)
                b = a.copy()
                fa, fb = np.ones(3, dtype=np.int64), np.zeros(3, dtype=np.int64)
                assert milp_kernels.exact_routes(*args, a, fa) == python(*args, b, fb)
                assert np.array_equal(a, b) and np.array_equal(fa, fb)
                routes = [[c for c in row if c >= 0] for row in a.tolist()]
                assert fa.tolist() == list(route_figures(inst, routes))


def test_the_work_bound_and_route_count():
    assert milp_kernels.route_count(12, 3) == 12 + 12 * 11 + 12 * 11 * 10
    assert milp_kernels.route_count(2, 3) == 2 + 2
    # Seed-replica's largest model (2 robots, 12 orders, k = 3) is well inside.
    assert exact_fits(2, 12, 3)
    assert milp_kernels.exact_work(2, 12, 3) < milp.EXACT_MAX_WORK // 100


def fake_view(rng: np.random.Generator, layout, robots: int, n_orders: int) -> SimpleNamespace:
    """A stand-in view: random robots (some loaded, some unavailable) and waiting orders."""
    cells = rng.choice(layout.n_cells, size=n_orders, replace=n_orders > layout.n_cells)
    load = np.where(rng.random(robots) < 0.4, rng.integers(0, 99, size=robots), NO_ORDER)
    available = rng.random(robots) < 0.8
    return SimpleNamespace(
        layout=layout,
        n_robots=robots,
        robot_cell=rng.integers(0, layout.n_cells, size=robots),
        robot_load=load.astype(np.int64),
        available=available,
        n_unavailable=int(np.count_nonzero(~available)),
        order_cell=cells.astype(np.int64),
    )


@pytest.mark.skipif(not milp_kernels.COMPILED, reason="numba not installed")
@pytest.mark.parametrize("grid", ["seed", "E.#...\n..#..E\n......"])
def test_the_compiled_build_equals_the_numpy_build(seed_layout, grid):
    layout = seed_layout if grid == "seed" else Layout.from_ascii(grid)
    rng = np.random.default_rng(4)
    for robots, n_orders, k in [
        (2, 3, 3),
        (2, 12, 3),
        (2, 13, 3),
        (3, 7, 1),
        (1, 0, 2),
        (4, 30, 2),
    ]:
        for _ in range(5):
            view = fake_view(rng, layout, robots, n_orders)
            waiting = np.sort(
                rng.choice(n_orders, size=rng.integers(0, n_orders + 1), replace=False)
            )
            a, oa = build_instance(view, waiting, k, 50)
            b, ob = build_instance(view, waiting, k, 50, compiled=False)
            assert np.array_equal(oa, ob) and (a.k, a.horizon) == (b.k, b.horizon)
            for name in ("first_time", "first_travel", "succ", "ret"):
                x, y = getattr(a, name), getattr(b, name)
                assert x.dtype == y.dtype == np.int64 and np.array_equal(x, y), name
