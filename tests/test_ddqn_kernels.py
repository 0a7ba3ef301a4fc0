"""The ddqn dispatcher's compiled decision loops equal their numpy references (issue 14)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import policies.dispatch.ddqn as ddqn
from policies.base import make_dispatcher, make_navigator
from policies.dispatch import ddqn_kernels
from policies.navigation.park import park_goals
from whsim.engine import DayEngine, resolve_policies, simulate_day
from whsim.scenario import load_scenario

needs_numba = pytest.mark.skipif(not ddqn_kernels.COMPILED, reason="numba is not installed")

# Floors and settings that reach every branch: orders beyond k, loaded robots
# (chaining), unavailable robots (breakdowns), many robots (aisles).
DAYS = [
    ("seed-replica", "ddqn", 3_000),
    ("seed-replica-congested", "ddqn", 2_000),
    ("seed-replica", "ddqn:chaining=true", 2_000),
    ("breakdowns", "ddqn", 1_200),
    ("aisles", "ddqn", 600),
]


def _day_engine(name: str, policy: str, horizon: int) -> DayEngine:
    scenario = load_scenario(name, horizon=horizon)
    d_spec, n_spec = resolve_policies(scenario, policy)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the shipped model runs on other floors
        return DayEngine(scenario, 2, make_dispatcher(d_spec), make_navigator(n_spec))


@needs_numba
@pytest.mark.parametrize(("name", "policy", "horizon"), DAYS)
def test_compiled_features_equal_the_numpy_features(monkeypatch, name, policy, horizon):
    compiled = ddqn.DDQNDispatcher.features
    checked = []

    def both(self, view):
        got = compiled(self, view)
        want = self._features_arrays(view)
        for x, y in zip(got, want, strict=True):
            assert x.dtype == y.dtype and x.shape == y.shape
            assert np.array_equal(x, y)
        checked.append(len(got[0]))
        return got

    monkeypatch.setattr(ddqn.DDQNDispatcher, "features", both)
    _day_engine(name, policy, horizon).run()
    assert len(checked) > 50 and max(checked) >= 1  # real decisions were compared


def _random_match_inputs(rng: np.random.Generator):
    r, c = int(rng.integers(1, 6)), int(rng.integers(2, 9))
    q = rng.standard_normal((r, c)).astype(np.float32)
    q[rng.random((r, c)) < 0.1] = np.inf  # forced pickups
    mask = rng.random((r, c)) < 0.7
    mask[:, -1] = True
    keys = rng.integers(-4, 4, size=(r, c))
    excl = rng.random((r, c)) < 0.8
    excl[:, -1] = False
    declines = (keys < -1) & mask
    budget = int(rng.integers(0, r + 1))
    return q, mask, keys, excl, declines, budget


@needs_numba
def test_compiled_matching_equals_the_python_matching():
    rng = np.random.default_rng(7)
    for _ in range(2_000):
        q, mask, keys, excl, declines, budget = _random_match_inputs(rng)
        for args in ((), (declines, budget)):
            want = ddqn._greedy_match_python(q, mask, keys, excl, *args)
            assert np.array_equal(ddqn.greedy_match(q, mask, keys, excl, *args), want)


def test_park_goals_send_only_idle_robots_off_an_entrance_they_may_keep():
    rng = np.random.default_rng(3)
    for _ in range(500):
        n, cells = int(rng.integers(1, 8)), 20
        goals = rng.integers(0, cells, n)
        park = rng.integers(-1, cells, n)
        load = rng.integers(-1, 2, n)
        order = rng.integers(-1, 2, n)
        cell = rng.integers(0, cells, n)
        is_entrance = rng.random(cells) < 0.3
        idle = (load == -1) & (order == -1) & (park >= 0)
        idle &= ~(is_entrance[cell] & (goals != cell))
        out = np.empty_like(goals)
        assert park_goals(goals, park, load, order, cell, is_entrance, out) == bool(idle.any())
        assert np.array_equal(out, np.where(idle, park, goals))


@needs_numba
@pytest.mark.parametrize(("name", "policy", "horizon"), DAYS[:4])
def test_a_compiled_day_equals_the_numpy_day(monkeypatch, name, policy, horizon):
    scenario = load_scenario(name, horizon=horizon)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        fast = simulate_day(scenario, 3, policy)
        monkeypatch.setattr(ddqn_kernels, "COMPILED", False)
        plain = simulate_day(scenario, 3, policy)
    assert fast.orders.to_csv() == plain.orders.to_csv()
    assert np.array_equal(fast.distance, plain.distance)
    assert fast.ticks == plain.ticks
