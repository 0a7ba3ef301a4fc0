"""Batteries and chargers, breakdowns, delays and handling times (whsim.operations)."""

from __future__ import annotations

import numpy as np
import pytest

from whsim.engine import DayEngine, resolve_policies, simulate
from whsim.errors import ScenarioError
from whsim.layout import Layout
from whsim.operations import DELAYS, Operations, draw_dwell, operations_stream
from whsim.scenario import Scenario, load_scenario, parse_scenario
from whsim.scenario.schema import BatterySpec, DwellDist
from whsim.world import NO_ORDER, World

NEW_COLUMNS = {
    "charging_steps",
    "battery_empty",
    "empty_steps",
    "failures",
    "failed_steps",
    "delayed_moves",
    "handling_steps",
}


def battery(**kw) -> BatterySpec:
    base = dict(capacity=10, per_move=0.125, per_step=0.5, charge_per_step=2)
    base |= dict(recharge_below=0.5, resume_above=0.9, rescue_steps=5, start="full")
    return BatterySpec(**(base | kw))


def drive(world: World, t: int) -> None:
    """One tick the way the engine runs it, with a shortest-path navigator."""
    world.now = float(t)
    world.begin_tick(t)
    moves = world.layout.next_action(world.goals(), world.view.robot_cell)
    world.step(moves, t + 1)
    world.check_invariants()


def line_world(spec: BatterySpec, charge: float) -> tuple[World, Operations, Layout]:
    """``C.....E``: one robot on the entrance, six cells from the charger."""
    layout = Layout.from_ascii("C.....E")
    ops = Operations(
        1,
        1000,
        chargers=np.array([layout.cell_at(0, 0)]),
        battery=spec,
        start_charge=np.array([charge]),
    )
    return World(layout, [layout.cell_at(0, 6)], operations=ops), ops, layout


def small(horizon: int, name: str) -> Scenario:
    data = load_scenario(name).to_yaml_dict()
    data.update(horizon=horizon, days=1)
    return Scenario.model_validate(data)


# ------------------------------------------------------------- batteries
def test_battery_arithmetic_and_thresholds() -> None:
    spec = battery()
    world, ops, layout = line_world(spec, 10.0)
    charger = layout.cell_at(0, 0)
    t = 0
    # Idle on the entrance: per_step only, until the charge is under 50%.
    while ops.available[0]:
        before = float(ops.charge[0])
        drive(world, t)
        t += 1
        assert t < 50
    assert t == 12 and before == 10 - 0.5 * 11  # 4.5 < 5 seen at the start of tick 11
    assert not world.view.available[0] and ops.due[0]
    # Six moves to the charger, each per_step + per_move.
    while world.view.robot_cell[0] != charger:
        drive(world, t)
        t += 1
        assert t < 50
    assert ops.charge[0] == 4.5 - 6 * (0.5 + 0.125)
    # Charging: +2 a step, no per_step drain, until at least 90%.
    steps = 0
    while not ops.available[0]:
        drive(world, t)
        t += 1
        steps += 1
        assert steps < 50
    assert steps == 5 and ops.charge[0] == 10.0  # 0.75 + 5 x 2, capped at capacity
    assert ops.charging_steps[0] == 6 + 5  # due from tick 11 through the last charge
    assert ops.battery_empty[0] == 0
    # Back to work: an idle robot steps off the charger (towards its nearest
    # entrance), leaving it to the next robot; then it stays (fleet.idle: stay).
    drive(world, t)
    assert world.view.robot_cell[0] == layout.cell_at(0, 1)
    drive(world, t + 1)
    assert world.view.robot_cell[0] == layout.cell_at(0, 1)


def test_due_robot_delivers_its_load_first() -> None:
    world, ops, layout = line_world(battery(per_step=0.0, per_move=1.0), 8.0)
    world.add_order(layout.cell_at(0, 3), 0, 0.0)
    world.add_order(layout.cell_at(0, 1), 0, 0.0)
    world.assign(np.array([0]))
    t = 0
    while world.view.robot_load[0] == NO_ORDER:
        drive(world, t)
        t += 1
        assert t < 50
    assert ops.charge[0] == 5 and world.view.available[0]  # 3 moves: not yet under 5
    drive(world, t)
    t += 1
    world.begin_tick(t)
    assert ops.due[0] and not world.view.available[0]  # under 5, carrying its order
    with pytest.raises(ValueError, match="unavailable"):
        world.assign(np.array([1]))  # a chained next order: refused
    while world.view.robot_load[0] != NO_ORDER:
        drive(world, t)
        t += 1
        assert t < 50
    assert world.view.robot_cell[0] == layout.cell_at(0, 6) and world.fulfilled[0] == 1
    assert ops.charger_of[0] == -1  # a charger is reserved only once empty-handed
    world.begin_tick(t)
    assert ops.charger_of[0] == 0 and world.goals()[0] == layout.cell_at(0, 0)


def test_robot_that_runs_empty_stops_until_rescued() -> None:
    world, ops, layout = line_world(battery(per_step=1.0, per_move=0.0, rescue_steps=5), 3.0)
    t = 0
    while ops.battery_empty[0] == 0:
        drive(world, t)
        t += 1
        assert t < 20
    cell = int(world.view.robot_cell[0])
    assert ops.charge[0] == 0 and cell != layout.cell_at(0, 0)  # short of the charger
    stood = 0
    while not world.view.available[0]:
        drive(world, t)
        t += 1
        stood += 1
        assert stood < 50
        if not world.view.available[0]:
            assert world.view.robot_cell[0] == cell  # an obstacle where it stopped
    assert stood == 5 and ops.empty_steps[0] == 5 and ops.charge[0] == 10.0
    assert ops.battery_empty[0] == 1


# ------------------------------------------------------------- handling
def test_handling_dwell_at_pick_and_drop() -> None:
    layout = Layout.from_ascii("E.....")
    ops = Operations(1, 100, pick_steps=np.array([3]), drop_steps=np.array([2]))
    world = World(layout, [layout.cell_at(0, 0)], operations=ops)
    world.add_order(layout.cell_at(0, 4), 0, 0.0)
    world.assign(np.array([0]))
    for t in range(30):
        drive(world, t)
    log = world.order_table()
    pickup, dropoff = log["pickup"][0], log["dropoff"][0]
    assert pickup == 4  # four moves
    assert dropoff == pickup + 3 + 4 + 2  # pick dwell, four moves back, drop dwell
    assert ops.handling_steps[0] == 5 and world.distance[0] == 8


def test_draw_dwell_distributions() -> None:
    rng = np.random.default_rng(0)
    assert draw_dwell(4, 3, rng).tolist() == [4, 4, 4]
    u = draw_dwell(DwellDist(dist="uniform", low=1, high=3), 2000, rng)
    assert set(u.tolist()) == {1, 2, 3}
    ln = draw_dwell(DwellDist(dist="lognormal", mean=20, sigma=0.5), 20000, rng)
    assert ln.min() >= 0 and abs(ln.mean() - 20) < 0.5


# ------------------------------------------------------ common random numbers
def test_delay_rows_are_the_same_whichever_steps_are_computed() -> None:
    def ops() -> Operations:
        rng = operations_stream(3, 1, DELAYS)
        return Operations(4, 10_000, delay_probability=0.3, delay_rng=rng)

    a, b = ops(), ops()
    a._draw_delays(0)
    rows_a = {}
    for t in range(0, 6000):
        if t - a._delay_first >= len(a._delay_block):
            a._draw_delays(t)
        rows_a[t] = a._delay_block[t - a._delay_first].copy()
    for t in (5, 4100, 5999):  # b skips most steps
        b._draw_delays(t) if t - b._delay_first >= len(b._delay_block) else None
        assert np.array_equal(b._delay_block[t - b._delay_first], rows_a[t])


def test_failures_identical_across_policies_and_arrivals_untouched() -> None:
    sc = small(900, "breakdowns")
    days = {p: simulate(sc, p).days[0] for p in ("asnas-swap", "hungarian")}
    a, b = days["asnas-swap"], days["hungarian"]
    names = a.robot_counter_names.tolist()
    fa = a.robot_counters[names.index("failed_steps")]
    assert fa.sum() > 0
    assert np.array_equal(fa, b.robot_counters[names.index("failed_steps")])
    assert np.array_equal(
        a.robot_counters[names.index("failures")], b.robot_counters[names.index("failures")]
    )
    # The operations streams are children of their own: arrivals are aisles' arrivals.
    plain = small(900, "aisles")
    d_spec, n_spec = resolve_policies(plain)
    from policies.base import make_dispatcher, make_navigator

    base = DayEngine(plain, 1, make_dispatcher(d_spec), make_navigator(n_spec))
    np.testing.assert_array_equal(a.orders["arrival"].to_numpy(), base.arrivals.times)


# ----------------------------------------------------------- availability
def test_assign_refuses_an_unavailable_robot() -> None:
    layout = Layout.from_ascii("E.....")
    fail = (np.array([[0, 10**9]]), np.array([[50, 1]]))  # fails at tick 0 for 50 ticks
    ops = Operations(1, 100, failures=fail)
    world = World(layout, [layout.cell_at(0, 0)], operations=ops)
    world.add_order(layout.cell_at(0, 4), 0, 0.0)
    world.begin_tick(0)
    assert not world.view.available[0] and world.view.n_unavailable == 1
    with pytest.raises(ValueError, match=r"robots \[1\] are unavailable"):
        world.assign(np.array([0]))
    for t in range(50):
        drive(world, t)
    assert world.view.robot_cell[0] == layout.cell_at(0, 0)  # stood all along
    assert ops.failed_steps[0] == 50 and ops.failures[0] == 1
    world.begin_tick(50)
    assert world.view.available[0]
    world.assign(np.array([0]))


STRESS = """\
name: stress
horizon: {horizon}
seed: 3
layout:
  grid: |
    C..........C
    .##.##.##.#.
    ............
    .##.##.##.#.
    ...E....E...
fleet:
  robots: 5
  idle: return
  battery: {{capacity: 30, per_step: 0.05, per_move: 0.1, charge_per_step: 1,
             recharge_below: 0.4, resume_above: 0.8, rescue_steps: 30}}
demand:
  orders_per_hour: 1500
  cells_from: shelf-adjacent
  classes: [{{name: A, cells: 1.0, orders: 1.0}}]
failures: {{mtbf_steps: 150, mttr_steps: 40}}
delays: {{probability: 0.05}}
handling: {{pick_steps: 2, drop_steps: {{dist: uniform, low: 0, high: 2}}}}
"""


def _stress_day(policy: str, horizon: int = 400):
    sc = parse_scenario(STRESS.format(horizon=horizon))
    d_spec, n_spec = resolve_policies(sc, policy)
    from policies.base import make_dispatcher, make_navigator

    engine = DayEngine(sc, 1, make_dispatcher(d_spec), make_navigator(n_spec))
    seen = {"unavailable": 0}

    def check(_now, world) -> None:
        view = world.view
        bad = ~view.available & (view.robot_order != NO_ORDER)
        assert not bad.any(), "an unavailable robot holds an assignment"
        seen["unavailable"] += int(np.count_nonzero(~view.available))

    engine.observer = check
    result = engine.run()
    engine.world.check_invariants()
    return result, seen["unavailable"]


@pytest.mark.parametrize(
    "policy",
    [
        "asnas",
        "asnas-swap",
        "hungarian",
        # Small routes and a work limit: a solve per availability change stays quick.
        pytest.param("milp:k=1;work_limit=0.5", marks=pytest.mark.slow),
        pytest.param("ddqn", marks=pytest.mark.slow),
    ],
)
@pytest.mark.filterwarnings("ignore:ddqn has no model")
def test_every_dispatcher_respects_unavailable_robots(policy: str) -> None:
    if policy.startswith("milp"):
        pytest.importorskip("ortools")
    if policy == "ddqn":
        pytest.importorskip("torch")
    result, unavailable = _stress_day(policy)
    assert unavailable > 0  # robots were failed or charging, and World.assign never refused
    s = result.summary()
    assert s["orders_fulfilled"] > 0 and s["failures"] > 0 and s["charging_steps"] > 0
    c = result.order_counts()
    assert c["arrived"] == c["fulfilled"] + c["carried"] + c["waiting"] + c["lost"]


# ------------------------------------------------------ scenarios and tables
@pytest.mark.slow
@pytest.mark.parametrize("name", ["charging", "breakdowns"])
def test_new_scenarios_conserve_orders_and_replay(name: str) -> None:
    sc = small(2400, name)
    a, b = simulate(sc), simulate(sc)
    pd = pytest.importorskip("pandas")
    pd.testing.assert_frame_equal(a.summary(), b.summary())
    pd.testing.assert_frame_equal(a.robots_frame(), b.robots_frame())
    pd.testing.assert_frame_equal(
        a.days[0].traces["availability"], b.days[0].traces["availability"]
    )
    c = a.days[0].order_counts()
    assert c["arrived"] == c["fulfilled"] + c["carried"] + c["waiting"] + c["lost"]
    assert c["fulfilled"] > 0
    row = a.summary().iloc[0]
    used = {"charging": {"charging_steps", "battery_empty", "empty_steps"}}.get(
        name, {"failures", "failed_steps", "delayed_moves", "handling_steps"}
    )
    assert used <= set(row.index) and not (NEW_COLUMNS - used) & set(row.index)
    assert used <= set(a.robots_frame().columns)
    # Every robot-step is in exactly one state of the availability table.
    av = a.days[0].traces["availability"]
    assert int(av.drop(columns="hour").to_numpy().sum()) == sc.fleet.robots * sc.horizon


def test_scenarios_without_the_fields_dump_and_tabulate_as_before() -> None:
    sc = small(300, "aisles")
    data = sc.to_yaml_dict()
    for key in ("failures", "delays", "handling"):
        assert key not in data
    assert "battery" not in data["fleet"] and "chargers" not in data["layout"]
    assert not sc.operations
    run = simulate(sc)
    assert not NEW_COLUMNS & set(run.summary().columns)
    assert not NEW_COLUMNS & set(run.robots_frame().columns)
    assert "availability" not in run.days[0].traces


def test_operations_fields_round_trip() -> None:
    sc = load_scenario("charging")
    again = parse_scenario(sc.to_yaml())
    assert again == sc and again.layout.charger_coords() == [(1, 15), (13, 0), (13, 31)]
    b = load_scenario("breakdowns")
    assert parse_scenario(b.to_yaml()) == b


@pytest.mark.parametrize(
    ("patch", "message"),
    [
        ("fleet:\n  robots: 1\n  battery: {capacity: 5, charge_per_step: 1}\n", "needs chargers"),
        (
            "fleet:\n  robots: 1\n  battery: {capacity: 5, charge_per_step: 1, "
            "recharge_below: 0.5, resume_above: 0.4}\n",
            "must be above recharge_below",
        ),
        ("handling: {pick_steps: {dist: lognormal, mean: 3}}\n", "sigma: is required"),
        ("handling: {pick_steps: {dist: uniform, low: 3, high: 1}}\n", "must be >= low"),
        ("delays: {probability: 1.5}\n", "delays.probability"),
        ("failures: {mtbf_steps: 0, mttr_steps: 5}\n", "failures.mtbf_steps"),
    ],
)
def test_bad_operations_fields(patch: str, message: str) -> None:
    text = "name: t\nlayout:\n  grid: |\n    E...\n"
    text += "demand: {orders_per_hour: 1, classes: [{name: A, cells: 1.0, orders: 1.0}]}\n"
    if not patch.startswith("fleet"):
        text += "fleet: {robots: 1}\n"
    with pytest.raises(ScenarioError, match=message):
        parse_scenario(text + patch)


def test_chargers_listed_with_a_grid_are_refused() -> None:
    text = (
        "name: t\nlayout:\n  grid: |\n    E..C\n  chargers: [[0, 1]]\nfleet: {robots: 1}\n"
        "demand: {orders_per_hour: 1, classes: [{name: A, cells: 1.0, orders: 1.0}]}\n"
    )
    with pytest.raises(ScenarioError, match="mark the chargers with 'C'"):
        parse_scenario(text)


def test_report_draws_fleet_availability_only_with_operations() -> None:
    from whsim.report.run_figures import draw_figures

    sc = parse_scenario(STRESS.format(horizon=200))
    run = simulate(sc)
    figures = draw_figures(run, sc.build_layout())
    svg = figures.charts["availability.svg"]
    assert svg.startswith("<svg") and all(s in svg for s in ("working", "charging", "failed"))
    assert "availability.svg" in [name for name, _, _ in figures.files]
    plain = small(200, "aisles")
    assert "availability.svg" not in draw_figures(simulate(plain), plain.build_layout()).charts


def test_replay_shows_chargers_and_failed_robots() -> None:
    from whsim.replay import FAILED, record_day, render_html

    sc = parse_scenario(STRESS.format(horizon=300))
    _, rec = record_day(sc, 1)
    layout = sc.build_layout()
    assert rec.meta["chargers"] == [layout.cell_at(0, 0), layout.cell_at(0, 11)]
    assert rec.meta["operations"] is True
    failed = [rec.state(s)["codes"].count(FAILED) for s in range(1, 301, 10)]
    assert max(failed) > 0  # the failure schedule of this seed stops robots
    assert "charger" in render_html(rec)
    plain = small(100, "aisles")
    _, rec_plain = record_day(plain, 1)
    assert "chargers" not in rec_plain.meta and "operations" not in rec_plain.meta


def test_a_dispatcher_may_plan_charging() -> None:
    world, ops, _ = line_world(battery(per_step=0.0, per_move=0.0), 8.0)
    world.begin_tick(0)
    ops.request_charging(np.array([True]))  # 80%: under resume_above, so it goes
    assert ops.due[0] and not world.view.available[0] and ops.charger_of[0] == 0
    full, ops_full, _ = line_world(battery(), 10.0)
    full.begin_tick(0)
    ops_full.request_charging(np.array([True]))  # full enough: left alone
    assert not ops_full.due[0] and full.view.available[0]

    from policies.dispatch.asnas import AsnasSwap

    class Planner(AsnasSwap):
        def plan_charging(self, view) -> np.ndarray:
            return view.charge < 0.95 * 30  # top up early

    sc = parse_scenario(STRESS.format(horizon=150))
    _, n_spec = resolve_policies(sc)
    from policies.base import make_navigator

    planned = DayEngine(sc, 1, Planner(), make_navigator(n_spec)).run()
    plain = simulate(sc).days[0]
    assert planned.summary()["charging_steps"] > plain.summary()["charging_steps"]
