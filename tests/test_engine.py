"""The SimPy day: idle skipping, determinism, common random numbers, bookkeeping."""

from __future__ import annotations

import dataclasses
from functools import cache

import numpy as np
import pandas as pd
import pytest

from policies.base import make_dispatcher, make_navigator
from whsim.demand import assign_class_cells, draw_arrivals
from whsim.engine import DayEngine, day_streams, resolve_policies, simulate, simulate_day
from whsim.metrics import ORDER_LOG_COLUMNS, DayResult
from whsim.scenario import Scenario, load_scenario

HORIZON = 3600
SHORT = 1200  # the aisles floor has eight robots and two people: a shorter day

NOT_ARRAYS = {
    "day",
    "horizon",
    "orders",
    "ticks",
    "decision_seconds",
    "wall_seconds",
    "extra",
    "timing_extra",
    "traces",
}
ARRAYS = [f.name for f in dataclasses.fields(DayResult) if f.name not in NOT_ARRAYS]


@cache
def scenario(name: str, horizon: int = HORIZON, seed: int | None = None) -> Scenario:
    return load_scenario(name, horizon=horizon, days=2, seed=seed)


@cache
def day(
    name: str,
    k: int = 1,
    policy: str | None = None,
    horizon: int = HORIZON,
    skip_idle: bool = True,
    seed: int | None = None,
) -> DayResult:
    return simulate_day(scenario(name, horizon, seed), k, policy, skip_idle=skip_idle)


def new_engine(sc: Scenario, k: int, policy: str | None = None, **kw) -> DayEngine:
    d_spec, n_spec = resolve_policies(sc, policy)
    return DayEngine(sc, k, make_dispatcher(d_spec), make_navigator(n_spec), **kw)


def assert_same_day(a: DayResult, b: DayResult) -> None:
    assert a.day == b.day and a.horizon == b.horizon
    for name in ARRAYS:
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype, name
        assert np.array_equal(x, y), name
    pd.testing.assert_frame_equal(a.orders, b.orders)
    assert a.extra == b.extra


CASES = [
    ("seed-replica", None, HORIZON),
    ("seed-replica-congested", None, HORIZON),
    ("aisles", None, SHORT),
    ("seed-replica", "random", HORIZON),
]


@pytest.mark.slow
@pytest.mark.parametrize(("name", "policy", "horizon"), CASES)
def test_skip_idle_gives_identical_results(name, policy, horizon):
    fast = day(name, 1, policy, horizon, skip_idle=True)
    slow = day(name, 1, policy, horizon, skip_idle=False)
    assert_same_day(fast, slow)
    assert slow.ticks == horizon
    assert fast.ticks <= horizon
    if name == "seed-replica":
        assert fast.ticks < horizon  # there were idle stretches to skip


def test_skip_idle_is_really_skipping_on_the_seed_floor():
    # A quiet day: the seed floor at a tenth of its order rate.
    sc = scenario("seed-replica")
    quiet = sc.model_copy(deep=True)
    quiet.demand.orders_per_hour = 16.7
    quiet._layout = sc._layout
    fast = simulate_day(quiet, 1, skip_idle=True)
    slow = simulate_day(quiet, 1, skip_idle=False)
    assert_same_day(fast, slow)
    assert fast.ticks < HORIZON // 2


@pytest.mark.slow
@pytest.mark.parametrize(("name", "policy", "horizon"), CASES)
def test_same_seed_same_results(name, policy, horizon):
    again = simulate_day(scenario(name, horizon), 1, policy)
    assert_same_day(day(name, 1, policy, horizon), again)


@pytest.mark.slow
def test_different_seeds_differ():
    a = day("seed-replica")
    b = day("seed-replica", seed=12345)
    assert not a.orders["arrival"].equals(b.orders["arrival"])
    assert not np.array_equal(a.arrivals_by_cell, b.arrivals_by_cell)


@pytest.mark.slow
def test_different_days_differ():
    a, b = day("seed-replica", 1), day("seed-replica", 2)
    assert a.day == 1 and b.day == 2
    assert not a.orders["arrival"].equals(b.orders["arrival"])


@pytest.mark.slow
@pytest.mark.parametrize("name", ["seed-replica", "seed-replica-congested"])
def test_common_random_numbers_across_policies(name):
    logs = [day(name, 1, p).orders for p in ("asnas", "asnas-swap", "random")]
    cols = ["id", "cell", "class", "arrival"]
    for other in logs[1:]:
        pd.testing.assert_frame_equal(logs[0][cols], other[cols])
    # ... while what the policies did with them differs.
    assert not logs[0]["robot"].equals(logs[2]["robot"])


@pytest.mark.parametrize(("name", "policy", "horizon"), CASES)
def test_orders_are_conserved_and_counters_agree(name, policy, horizon):
    r = day(name, 1, policy, horizon)
    c = r.order_counts()
    assert c["arrived"] == c["fulfilled"] + c["carried"] + c["waiting"] + c["lost"]
    assert c["fulfilled"] == int(r.fulfilled.sum())
    assert c["fulfilled"] + c["carried"] == int(r.pickups.sum())
    assert c["carried"] <= r.robots
    assert c["arrived"] == int(r.arrivals_by_cell.sum())
    o = r.orders
    for i in range(r.robots):
        mine = o["robot"] == i + 1
        assert int(mine.sum()) == r.pickups[i]
        assert int((mine & o["dropoff"].notna()).sum()) == r.fulfilled[i]
    assert int(r.visits.sum()) == int(r.distance.sum())
    assert np.array_equal(r.visits.sum(axis=1), r.distance)


@pytest.mark.slow
@pytest.mark.parametrize(("name", "policy", "horizon"), CASES)
def test_order_log_has_one_row_per_arrival(name, policy, horizon):
    sc = scenario(name, horizon)
    engine = new_engine(sc, 1, policy)
    arrivals = engine.arrivals
    r = engine.run()
    o = r.orders
    assert list(o.columns) == ORDER_LOG_COLUMNS
    assert len(o) == len(arrivals) > 0
    assert o["id"].tolist() == list(range(len(arrivals)))
    assert (o["day"] == 1).all()
    assert np.array_equal(o["arrival"].to_numpy(), arrivals.times)
    assert np.array_equal(o["cell"].to_numpy(), arrivals.cells)
    names = [cl.name for cl in sc.demand.classes]
    assert o["class"].tolist() == [names[k] for k in arrivals.classes]
    lay = engine.layout
    assert np.array_equal(o[["row", "col"]].to_numpy(), lay.coords[arrivals.cells])
    # Times are ordered: arrival < pickup <= dropoff <= horizon, pickups at tick ends.
    picked = o[o["pickup"].notna()]
    assert (picked["pickup"] > picked["arrival"]).all()
    assert (picked["pickup"] == np.floor(picked["pickup"])).all()
    done = picked[picked["dropoff"].notna()]
    assert (done["dropoff"] > done["pickup"]).all() and (done["dropoff"] <= horizon).all()
    assert (o.loc[o["lost"], "robot"] == 0).all() and o.loc[o["lost"], "pickup"].isna().all()


@pytest.mark.parametrize(("name", "policy", "horizon"), CASES)
def test_step_accounting_within_the_horizon(name, policy, horizon):
    r = day(name, 1, policy, horizon)
    assert r.horizon == horizon
    for arr in (r.idle_steps, r.distance, r.blocked_steps):
        assert arr.shape == (r.robots,)
        assert np.all((arr >= 0) & (arr <= horizon))
    assert np.all(r.stalls <= r.blocked_steps)
    # Every robot worked at some point, and no robot was busy all day.
    assert np.all(r.idle_steps < horizon) and np.all(r.idle_steps > 0)


def test_day_k_uses_seed_sequence_child_k():
    for k in (0, 1, 2, 5):
        s = day_streams(2019, k)
        assert s.seed_sequence.spawn_key == (k,)
        assert s.seed_sequence.entropy == 2019
    # Day k's sequence is the k-th child of the scenario seed.
    child = np.random.SeedSequence(2019).spawn(3)[2]
    assert np.array_equal(
        day_streams(2019, 2).seed_sequence.generate_state(4), child.generate_state(4)
    )


def test_engine_arrivals_come_from_the_day_child_streams():
    sc = scenario("seed-replica")
    engine = new_engine(sc, 2, "asnas")
    # Rebuild day 2's arrivals by hand from SeedSequence(seed).spawn(3)[2].
    arrivals_ss, classes_ss, *_ = np.random.SeedSequence(sc.seed).spawn(3)[2].spawn(5)
    lay = sc.build_layout()
    cells = assign_class_cells(
        sc.demand_cells(lay), sc.class_cell_counts(lay), np.random.default_rng(classes_ss)
    )
    rate = sc.demand.orders_per_hour * sc.step_seconds / 3600.0
    shares = [cl.orders for cl in sc.demand.classes]
    want = draw_arrivals(rate, sc.horizon, shares, cells, np.random.default_rng(arrivals_ss))
    assert [c.tolist() for c in engine.class_cells] == [c.tolist() for c in cells]
    assert np.array_equal(engine.arrivals.times, want.times)
    assert np.array_equal(engine.arrivals.cells, want.cells)
    assert np.array_equal(engine.arrivals.classes, want.classes)


@pytest.mark.slow
def test_simulate_runs_days_in_order_with_their_own_seeds():
    sc = scenario("seed-replica")
    run = simulate(sc, "asnas", days=2)
    assert run.complete and [d.day for d in run.days] == [1, 2]
    assert_same_day(run.days[0], day("seed-replica", 1, "asnas"))
    assert_same_day(run.days[1], day("seed-replica", 2, "asnas"))
    log = run.orders_log()
    assert len(log) == sum(len(d.orders) for d in run.days)


@pytest.mark.slow
def test_run_until_then_run_equals_one_run():
    sc = scenario("seed-replica-congested")
    e = new_engine(sc, 1)
    for t in (0.5, 17.25, 600, 601, 2000.9):
        e.run_until(t)
        assert e.now == t
    assert_same_day(e.run(), new_engine(sc, 1).run())
    assert_same_day(e.result(), day("seed-replica-congested"))


class _InterruptedKernel:
    """A dispatcher whose call into a compiled kernel is hit by Ctrl-C at tick ``at``.

    numba reports a ``KeyboardInterrupt`` raised while compiled code calls back
    into Python (to unpickle a constant) as a ``SystemError`` caused by it.
    """

    name = "interrupted-kernel"

    def __init__(self, at: int, cause: BaseException) -> None:
        self.at, self.cause, self.calls = at, cause, 0

    def reset(self, view, rng, context) -> None:
        self.calls = 0

    def assign(self, view) -> np.ndarray:
        self.calls += 1
        if self.calls == self.at:
            try:
                raise self.cause
            except BaseException as exc:
                raise SystemError("CPUDispatcher returned a result with an exception set") from exc
        return np.full(view.n_robots, -1, dtype=np.int64)


def test_ctrl_c_inside_a_compiled_kernel_stops_the_day_as_an_interrupt() -> None:
    sc = scenario("seed-replica", 2_000, None)
    _, n_spec = resolve_policies(sc, None)
    engine = DayEngine(sc, 1, _InterruptedKernel(5, KeyboardInterrupt()), make_navigator(n_spec))
    with pytest.raises(KeyboardInterrupt):
        engine.run()
    # Any other SystemError stays what it is.
    other = DayEngine(sc, 1, _InterruptedKernel(5, ValueError("bad")), make_navigator(n_spec))
    with pytest.raises(SystemError):
        other.run()
