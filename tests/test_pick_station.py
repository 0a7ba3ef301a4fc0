"""The pick station: the learned arm sets the handling time of orders at entrances."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from whsim.errors import ScenarioError, WhsimError
from whsim.layout import Action, Layout
from whsim.scenario import load_scenario, parse_scenario
from whsim.world import OrderStatus, World

S, L, R = Action.STAY, Action.LEFT, Action.RIGHT


def _with_station(text: str) -> str:
    return load_scenario("default").to_yaml() + text


@pytest.mark.parametrize(
    ("block", "message"),
    [
        ("pick_station:\n  sample: 3\n", "did you mean 'samples'"),
        ("pick_station:\n  entrances: [[0, 0]]\n", "is not an entrance"),
        ("pick_station:\n  seconds_per_action: 0\n", "must be > 0"),
        ("pick_station:\n  samples: 0\n", "pick_station.samples"),
        ("pick_station:\n  entrances: some\n", "pick_station.entrances"),
    ],
)
def test_scenario_rejects_a_bad_pick_station(block: str, message: str) -> None:
    with pytest.raises(ScenarioError, match=message):
        parse_scenario(_with_station(block))


def test_scenario_field_is_optional_and_round_trips() -> None:
    sc = load_scenario("default")
    assert sc.pick_station is None
    assert "pick_station" not in sc.to_yaml()
    sc2 = parse_scenario(_with_station("pick_station:\n  entrances: [[0, 4]]\n  samples: 7\n"))
    assert sc2.pick_station.samples == 7 and sc2.pick_station.seconds_per_action == 0.5
    assert parse_scenario(sc2.to_yaml()) == sc2


def test_world_dwell_holds_the_robot_for_the_handling_ticks() -> None:
    lay = Layout.from_ascii("E..")
    w = World(lay, [2], station_cells=[0])
    w.add_order(2, 0, 0.0, handling=3)
    w.assign(np.array([0]))
    w.step(np.array([int(S)]), 1.0)  # picks up where it stands
    assert w.view.robot_load.tolist() == [0]
    w.step(np.array([int(L)]), 2.0)
    w.step(np.array([int(L)]), 3.0)  # reaches the station: the dwell starts
    assert w.order_table()["status"][0] == OrderStatus.CARRIED
    for t in (4.0, 5.0):
        w.step(np.array([int(R)]), t)  # asks to leave: held by the arm
        assert w.view.robot_cell.tolist() == [0]
        assert w.order_table()["status"][0] == OrderStatus.CARRIED
    out = w.step(np.array([int(R)]), 6.0)
    assert out.dropped.tolist() == [True] and w.order_table()["dropoff"][0] == 6.0
    assert w.dwell_steps.tolist() == [3] and w.blocked_steps.tolist() == [0]
    w.check_invariants()
    # Handling 0, or an entrance without a station: fulfilled on arrival as before.
    w2 = World(lay, [1], station_cells=[])
    w2.add_order(1, 0, 0.0, handling=5)
    w2.assign(np.array([0]))
    w2.step(np.array([int(S)]), 1.0)
    assert w2.step(np.array([int(L)]), 2.0).dropped.tolist() == [True]


def test_world_rejects_a_station_off_the_entrances() -> None:
    with pytest.raises(ValueError, match="entrances"):
        World(Layout.from_ascii("E.."), [2], station_cells=[1])


def test_missing_torch_names_the_field_and_the_fix(monkeypatch: pytest.MonkeyPatch) -> None:
    from whsim import pickstation

    monkeypatch.setitem(sys.modules, "torch", None)  # import torch -> ImportError
    sc = parse_scenario(_with_station("pick_station: {}\n"))
    with pytest.raises(WhsimError, match=r"pick_station.*pip install whsim\[learn\]"):
        pickstation.day_handling(sc, sc.build_layout(), 5, np.random.default_rng(0))


# -- with torch: a learned table --------------------------------------------------------

torch = pytest.importorskip("torch")
pytest.importorskip("gymnasium")


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A REINFORCE project-4 arm policy after a few epochs (stochastic, varied steps)."""
    from whsim.experiments.arm_kuka import EXPERIMENT, save_agent, train_reinforce

    cfg = EXPERIMENT.make_config({"project": 4, "reinforce_epochs": 2}, quick=True)
    res = train_reinforce(cfg)
    return save_agent(res["agent"], tmp_path_factory.mktemp("arm") / "p4.pt", cfg)


def _scenario(model: Path, extra: str = "") -> object:
    text = f"pick_station:\n  model: {model}\n  samples: 40\n{extra}"
    return parse_scenario(_with_station(text).replace("horizon: 64800", "horizon: 6000"))


def _recompute(path: Path, samples: int) -> list[int]:
    """The table's actions, rolled out here independently of whsim.pickstation."""
    from whsim.envs.arm import ArmEnv, greedy_rollout, sampler
    from whsim.pickstation import FAIL_ACTIONS, TABLE_SEED, load_arm_policy

    agent, info = load_arm_policy(path)
    if info["algo"] == "reinforce":
        policy = sampler(agent, np.random.default_rng([TABLE_SEED, 5]))
    else:
        policy = agent.greedy
    env = ArmEnv(project=info["project"])
    out = []
    for i in range(samples):
        ok, steps, _, _ = greedy_rollout(env, policy, None, seed=TABLE_SEED * 1_000_003 + i)
        out.append(steps if ok else FAIL_ACTIONS)
    return out


@pytest.mark.slow
def test_a_reinforce_model_file_gives_its_own_rollouts(tiny_model: Path) -> None:
    from whsim.pickstation import build_table, load_arm_policy

    _, info = load_arm_policy(tiny_model)
    assert info == {"algo": "reinforce", "project": 4, "reward": "r3", "wall": False}
    table = build_table(tiny_model, 10)
    assert table.algo == "reinforce" and table.project == 4
    np.testing.assert_array_equal(table.actions, _recompute(tiny_model, 10))


@pytest.mark.slow
def test_the_learned_table_is_what_sets_the_times() -> None:
    from policies.base import make_dispatcher, make_navigator
    from whsim.engine import DayEngine, pick_station_stream
    from whsim.pickstation import build_table, resolve_model

    model = resolve_model("default")
    table = build_table(model, 40)
    expect = _recompute(model, 40)
    np.testing.assert_array_equal(table.actions, expect)
    assert len(set(expect)) > 5  # goal-dependent: the learned policy's steps vary by draw

    sc = _scenario(model)
    eng = DayEngine(sc, 1, make_dispatcher("asnas-swap"), make_navigator("shortest-path"))
    n = len(eng.arrivals)
    picks = pick_station_stream(sc.seed, 1).integers(0, 40, size=n)
    actions = np.array(expect)[picks]
    np.testing.assert_array_equal(eng.handling, np.ceil(actions * 0.5).astype(int))
    assert len(set(eng.handling.tolist())) > 5
    # seconds_per_action scales the ticks; step_seconds divides them.
    text = sc.to_yaml().replace("seconds_per_action: 0.5", "seconds_per_action: 2.0")
    sc2 = parse_scenario(text.replace("step_seconds: 1.0", "step_seconds: 4.0"))
    eng2 = DayEngine(sc2, 1, make_dispatcher("asnas-swap"), make_navigator("shortest-path"))
    picks2 = pick_station_stream(sc2.seed, 1).integers(0, 40, size=len(eng2.arrivals))
    np.testing.assert_array_equal(eng2.handling, np.ceil(np.array(expect)[picks2] * 0.5))


@pytest.mark.slow
def test_a_day_with_the_station_dwells_and_conserves_orders() -> None:
    from whsim.engine import simulate_day
    from whsim.pickstation import resolve_model

    plain = parse_scenario(
        load_scenario("default").to_yaml().replace("horizon: 64800", "horizon: 6000")
    )
    sc = _scenario(resolve_model("default"))
    a, b = simulate_day(plain, 1), simulate_day(sc, 1)
    assert b.extra["pick_station_dwell_steps"] > 0
    assert "pick_station_dwell_steps" not in a.extra
    assert b.fulfilled.sum() <= a.fulfilled.sum()
    assert len(a.orders) == len(b.orders)  # the same arrivals
    log = b.orders
    done = log["dropoff"].notna()
    carried = log["pickup"].notna() & ~done
    waiting = log["pickup"].isna() & ~log["lost"]
    assert int(done.sum()) == int(b.fulfilled.sum())
    assert int(done.sum() + carried.sum() + waiting.sum() + log["lost"].sum()) == len(log)
    # Deterministic: the same day twice is identical.
    pd_testing = pytest.importorskip("pandas.testing")
    pd_testing.assert_frame_equal(simulate_day(sc, 1).orders, log)


def test_policies_on_one_day_see_the_same_handling_times() -> None:
    from policies.base import make_dispatcher, make_navigator
    from whsim.engine import DayEngine
    from whsim.pickstation import resolve_model

    sc = _scenario(resolve_model("default"))
    nav = "shortest-path"
    e1 = DayEngine(sc, 1, make_dispatcher("asnas-swap"), make_navigator(nav))
    e2 = DayEngine(sc, 1, make_dispatcher("asnas"), make_navigator(nav))
    np.testing.assert_array_equal(e1.handling, e2.handling)
    e3 = DayEngine(sc, 2, make_dispatcher("asnas-swap"), make_navigator(nav))
    assert not np.array_equal(e1.handling[:20], e3.handling[:20])


def test_bad_model_files_give_clear_errors(tmp_path: Path) -> None:
    from whsim.errors import ModelFileError
    from whsim.pickstation import build_table, resolve_model

    with pytest.raises(ScenarioError, match=r"pick_station\.model: no such file"):
        resolve_model("nope.pt", tmp_path)
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not torch")
    with pytest.raises(ModelFileError, match="not a readable torch model"):
        build_table(junk, 3)
    torch.save({"format": "whsim.reinforce", "version": 1}, tmp_path / "bad.pt")
    with pytest.raises(ModelFileError):
        build_table(tmp_path / "bad.pt", 3)


@pytest.mark.slow
def test_shipped_default_model_loads_and_reaches_goals() -> None:
    from whsim.pickstation import build_table, resolve_model

    path = resolve_model("default")
    assert path.is_file() and path.stat().st_size < 600_000
    table = build_table(path, 20)
    assert table.project == 4
    assert table.success.mean() >= 0.3  # measured 0.38 on the first 200 draws (0.45 on 20)
