"""The learned assignment dispatcher ``ddqn`` (issue 5, part 3)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch

from policies.base import PolicyContext, make_dispatcher
from policies.dispatch.ddqn import (
    FEATURES,
    AssignConfig,
    DDQNDispatcher,
    QModel,
    default_model_path,
    greedy_match,
)
from whsim.engine import simulate
from whsim.errors import ModelFileError
from whsim.layout import Layout
from whsim.scenario import load_scenario
from whsim.world import World

GRID = "##E##\n.....\n.....\n"


def _model(meta: dict | None = None) -> QModel:
    cfg = AssignConfig(k_orders=3, n_park=2, hidden=8)
    return QModel(QModel.init(cfg, np.random.default_rng(0)), cfg, meta or {})


def _ctx(name: str = "") -> PolicyContext:
    return PolicyContext(idle_return=False, horizon=100, day=1, scenario_name=name)


def _world(robots: int = 3) -> World:
    layout = Layout.from_ascii(GRID)
    world = World(
        layout, [layout.cell_at(0, 2), layout.cell_at(1, 0), layout.cell_at(2, 4)][:robots]
    )
    for i, (r, c) in enumerate([(1, 1), (2, 2), (1, 4), (2, 0)]):
        world.add_order(layout.cell_at(r, c), 0, float(i))
    world.now = 5.0
    return world


def test_feature_shapes_and_masks():
    world = _world()
    d = DDQNDispatcher.from_model(_model())
    d.reset(world.view, np.random.default_rng(0), _ctx())
    robots, feats, mask, keys, excl, _ = d.features(world.view)
    assert robots.tolist() == [0, 1, 2]
    assert feats.shape == (3, 3 + 2 + 1, len(FEATURES))
    assert feats.dtype == np.float32 and np.isfinite(feats).all()
    assert mask.all()  # 4 orders >= k, parks and stay for empty robots
    assert (keys[:, :3] >= 0).all() and (keys[:, 3:] < 0).all()
    assert excl[:, :5].all() and not excl[:, 5].any()


def test_matching_never_shares_an_order_and_skips_loaded_robots():
    rng = np.random.default_rng(1)
    for _ in range(200):
        r, c = rng.integers(1, 5), rng.integers(2, 7)
        q = rng.standard_normal((r, c))
        mask = rng.random((r, c)) < 0.7
        mask[:, -1] = True
        keys = rng.integers(0, 3, size=(r, c))
        excl = np.ones((r, c), dtype=bool)
        excl[:, -1] = False
        chosen = greedy_match(q, mask, keys, excl)
        assert (chosen >= 0).all() and mask[np.arange(r), chosen].all()
        taken = [keys[i, j] for i, j in enumerate(chosen) if excl[i, j]]
        assert len(taken) == len(set(taken))
    # In the engine: a loaded robot is never assigned an order (no chaining).
    world = _world(2)
    d = DDQNDispatcher.from_model(_model())
    d.reset(world.view, np.random.default_rng(0), _ctx())
    world._robot_load[0] = 0  # robot 0 carries order 0 (test-only state)
    world._cell_order[world._order_cell[0]] = -1
    world._n_waiting -= 1
    a = d.assign(world.view)
    assert a[0] == -1
    given = a[a >= 0]
    assert len(given) == len(set(given.tolist()))


def test_model_round_trip(tmp_path):
    m = _model({"scenario": "seed-replica", "seed": 3, "whsim_version": "0.1.0"})
    path = tmp_path / "m.pt"
    path.write_bytes(m.to_bytes())
    back = QModel.load(path)
    assert back.config == m.config and back.meta["seed"] == 3
    x = np.random.default_rng(0).standard_normal((5, len(FEATURES))).astype(np.float32)
    np.testing.assert_array_equal(back.q(x), m.q(x))
    data = torch.load(path, weights_only=True)
    assert {"format", "version", "features", "config", "scenario", "seed", "whsim_version"} <= set(
        data
    )


def test_bad_files_raise_model_file_error(tmp_path):
    bad = tmp_path / "corrupt.pt"
    bad.write_bytes(b"not a model")
    with pytest.raises(ModelFileError, match=r"corrupt\.pt"):
        QModel.load(bad)
    with pytest.raises(ModelFileError, match=r"missing\.pt"):
        QModel.load(tmp_path / "missing.pt")
    m = _model()
    data = torch.load(__import__("io").BytesIO(m.to_bytes()), weights_only=True)
    for key, value in (("version", 99), ("features", ["x"]), ("format", "other")):
        path = tmp_path / f"{key}.pt"
        torch.save({**data, key: value}, path)
        with pytest.raises(ModelFileError, match=rf"{key}\.pt"):
            QModel.load(path)


def test_other_scenario_only_warns(tmp_path):
    m = _model({"scenario": "seed-replica"})
    path = tmp_path / "m.pt"
    path.write_bytes(m.to_bytes())
    world = _world()
    d = make_dispatcher(f"ddqn:model={path}")
    with pytest.warns(UserWarning, match="trained on scenario 'seed-replica'"):
        d.reset(world.view, np.random.default_rng(0), _ctx("aisles"))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        d.reset(world.view, np.random.default_rng(0), _ctx("seed-replica"))


@pytest.mark.slow
def test_shipped_model_runs_a_short_day_deterministically():
    assert default_model_path().is_file()
    scn = load_scenario("seed-replica", horizon=3600, days=1)
    a = simulate(scn, "ddqn").summary()
    b = simulate(scn, "ddqn").summary()
    assert a.equals(b)
    assert int(a["orders_fulfilled"].iloc[0]) > 0.8 * int(a["orders_arrived"].iloc[0])


@pytest.mark.slow
def test_short_training_is_deterministic(tmp_path):
    from policies.learning.assign import train_assign

    scn = load_scenario("seed-replica")
    over = {"train_horizon": 900, "warmup": 100, "buffer": 2000, "target_every": 20}
    runs = []
    for k in range(2):
        train_assign(scn, 400, tmp_path / str(k), seed=5, overrides=over)
        runs.append(QModel.load(tmp_path / str(k) / "model.pt"))
    for w0, w1 in zip(runs[0].weights, runs[1].weights, strict=True):
        np.testing.assert_array_equal(w0, w1)
    assert runs[0].meta["scenario"] == "seed-replica" and runs[0].meta["seed"] == 5


def test_decline_budget_makes_the_matching_serve_before_declining():
    # Two robots, two orders; both robots score "stay" (column 2) highest.
    q = np.array([[0.1, 0.2, 5.0], [0.3, 0.1, 4.0]])
    mask = np.ones((2, 3), dtype=bool)
    keys = np.array([[10, 11, -2], [10, 11, -3]])
    excl = np.array([[True, True, False], [True, True, False]])
    declines = np.array([[False, False, True], [False, False, True]])
    assert greedy_match(q, mask, keys, excl).tolist() == [2, 2]  # no budget: both decline
    assert greedy_match(q, mask, keys, excl, declines, 1).tolist() == [2, 0]  # one serves
    assert greedy_match(q, mask, keys, excl, declines, 0).tolist() == [1, 0]  # both serve
    # A robot with no work left still declines, whatever the budget.
    solo = greedy_match(
        q[:, [0, 2]], mask[:, :2], keys[:, [0, 2]], excl[:, [0, 2]], declines[:, [0, 2]], 0
    )
    assert solo.tolist() == [1, 0]


def _stay_lover() -> QModel:
    """A scorer that always prefers staying (the last weight reads ``is_stay``)."""
    cfg = AssignConfig(k_orders=3, n_park=2, hidden=8)
    w = [np.zeros_like(x) for x in QModel.init(cfg, np.random.default_rng(0))]
    w[0][FEATURES.index("is_stay"), 0] = 1.0
    w[2][0, 0] = 1.0
    w[4][0, 0] = 1.0
    return QModel(w, cfg, {})


def test_bounded_decline_rule_serves_overdue_orders():
    world = _world(2)  # orders 0..3 arrived at t = 0..3, now = 5
    d = DDQNDispatcher.from_model(_stay_lover(), max_decline_age=np.inf)
    d.reset(world.view, np.random.default_rng(0), _ctx())
    assert (d.assign(world.view) == -1).all()  # free declining: nobody serves
    d = DDQNDispatcher.from_model(_stay_lover(), max_decline_age=20.0)
    d.reset(world.view, np.random.default_rng(0), _ctx())
    assert (d.assign(world.view) == -1).all()  # nothing overdue yet: declining allowed
    world.now = 2.5 + 20.0  # orders 0, 1 and 2 are overdue now
    d.reset(world.view, np.random.default_rng(0), _ctx())
    a = d.assign(world.view)
    assert (a >= 0).all() and len(set(a.tolist())) == 2


def test_default_model_is_chosen_by_scenario(tmp_path):
    assert default_model_path("aisles") == default_model_path()
    own = default_model_path("seed-replica-congested")
    assert own.name in ("ddqn-seed-replica-congested.pt", "ddqn-seed-replica.pt")
    d = make_dispatcher("ddqn")
    world = _world()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        d.reset(world.view, np.random.default_rng(0), _ctx("seed-replica-congested"))
    assert d.model.meta["path"] == str(own)


@pytest.mark.slow
def test_training_validates_periodically_and_keeps_the_best(tmp_path):
    from policies.learning.assign import VALIDATION_DAY0, train_assign

    scn = load_scenario("seed-replica")
    over = {"train_horizon": 600, "warmup": 50, "buffer": 2000, "target_every": 20}
    summary = train_assign(
        scn,
        300,
        tmp_path,
        seed=1,
        overrides=over,
        eval_every=100,
        eval_horizon=600,
        val_days=1,
        command="whsim train seed-replica --method assign",
    )
    val = summary["validation"]
    assert len(val) >= 2 and all(v["step"] >= 100 for v in val)
    assert [v["asnas-swap"] for v in val] == [val[0]["asnas-swap"]] * len(val)  # same days
    best = max(v["mean_diff"] for v in val)
    assert QModel.load(tmp_path / "best.pt").meta["scenario"] == "seed-replica"
    for name in ("validation.csv", "learning_curve.png", "model.pt", "report.md"):
        assert (tmp_path / name).is_file(), name
    report = (tmp_path / "report.md").read_text()
    assert f"Validation days {VALIDATION_DAY0}..{VALIDATION_DAY0}" in report
    assert f"({best:+.1f}/day)" in report and "Command: `whsim train" in report


@pytest.mark.slow
def test_run_model_option(tmp_path, capsys):
    from whsim.cli import main

    def cli(args: list[str]) -> int:
        try:
            main(args)
        except SystemExit as exc:
            return int(exc.code or 0)
        return 0

    model = default_model_path()
    out = tmp_path / "run"
    args = ["--quiet", "run", "seed-replica", "--days", "1", "--horizon", "300"]
    assert cli([*args, "--policy", "ddqn", "--model", str(model), "--out", str(out)]) == 0
    assert f"ddqn:model={model}" in (out / "run.json").read_text()
    assert cli([*args, "--policy", "asnas", "--model", str(model), "--out", str(out)]) == 2
    assert "takes no model file" in capsys.readouterr().err
