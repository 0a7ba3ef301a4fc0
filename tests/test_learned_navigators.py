"""Learned navigators: shared features, GridNav's new modes, sensor-q and dqn in the engine."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from policies.base import make_navigator, navigator_names
from policies.learning.tabular import QLearner, SparseQTable
from policies.navigation import sensor_q
from policies.navigation.sensor_q import SensorQ
from policies.navigation.train import _table_policy, evaluate, heldout_pairs
from whsim.envs import features
from whsim.envs.gridnav import GridNavEnv
from whsim.errors import ModelFileError
from whsim.layout import Action, Layout
from whsim.scenario import load_scenario

torch = pytest.importorskip("torch")

SMALL = """\
E....
..#..
.....
"""

OPEN = "E" + "." * 7 + "\n" + ("." * 8 + "\n") * 7


@pytest.fixture(autouse=True)
def _one_thread() -> None:
    torch.set_num_threads(1)


def _small() -> Layout:
    return Layout.from_ascii(SMALL)


# ------------------------------------------------------------------ features
def test_proximity_reads_walls_boundary_and_obstacles() -> None:
    lay = _small()
    free = features.obstacle_mask(lay)
    assert free[-1] and not free[:-1].any()  # the pad entry reads "no cell"
    here = lay.cell_at(1, 1)
    # up: (0,1) free then boundary -> 1; down 1; left 1; right: shelf at (1,2) -> 0.
    assert features.proximity(lay, free, [here]).tolist() == [[1, 1, 1, 0]]
    corner = lay.cell_at(0, 0)
    assert features.proximity(lay, free, [corner]).tolist() == [[0, 2, 0, 2]]
    # A human one cell right of the corner: adjacent obstacle reads 0.
    human = np.zeros(lay.n_cells, dtype=bool)
    human[lay.cell_at(0, 1)] = True
    mask = features.obstacle_mask(lay, human)
    assert features.proximity(lay, mask, [corner]).tolist() == [[0, 2, 0, 0]]
    # A robot two cells right: one free cell then the obstacle reads 1.
    occ = np.zeros(lay.n_cells, dtype=np.int64)
    occ[lay.cell_at(0, 2)] = 1
    mask = features.obstacle_mask(lay, None, occ, np.ones(lay.n_cells, dtype=np.int64))
    assert features.proximity(lay, mask, [corner]).tolist() == [[0, 2, 0, 1]]
    # An entrance with room for more robots is no obstacle.
    occ[:] = 0
    occ[lay.cell_at(0, 0)] = 1
    cap = np.ones(lay.n_cells, dtype=np.int64)
    cap[lay.cell_at(0, 0)] = 3
    assert not features.obstacle_mask(lay, None, occ, cap)[lay.cell_at(0, 0)]


def test_gps_direction_and_distance_bin() -> None:
    lay = _small()
    here = lay.cell_at(1, 1)
    cases = {
        (0, 1): 0,  # N
        (0, 4): 1,  # NE
        (1, 4): 2,  # E
        (2, 4): 3,  # SE
        (2, 1): 4,  # S
        (2, 0): 5,  # SW
        (1, 0): 6,  # W
        (0, 0): 7,  # NW
        (1, 1): 0,  # the goal cell itself
    }
    goals = [lay.cell_at(*rc) for rc in cases]
    got = features.direction(lay, np.full(len(goals), here), goals)
    assert got.tolist() == list(cases.values())
    assert features.distance_bin(lay, [here, here], [lay.cell_at(2, 4), here]).tolist() == [
        2,
        0,
    ]  # d = 4, 0


def test_gps_index_is_a_bijection() -> None:
    tuples = list(itertools.product(range(5), range(3), range(3), range(3), range(3), range(8)))
    idx = features.encode_gps(np.array(tuples))
    assert sorted(idx.tolist()) == list(range(features.N_GPS_STATES)) == list(range(3240))
    assert all(
        features.decode_gps(int(i)) == t for i, t in zip(idx[::37], tuples[::37], strict=False)
    )
    with pytest.raises(ValueError):
        features.decode_gps(3240)


def test_local_observation_window_and_goal_offset() -> None:
    lay = _small()
    local = features.LocalObs(lay, window=3, goal_scale=2.0)
    assert local.dim == 2 * 9 + 2
    human = np.zeros(lay.n_cells, dtype=bool)
    human[lay.cell_at(0, 1)] = True
    here = lay.cell_at(1, 1)
    obs = local(features.obstacle_mask(lay, human), [here], [lay.cell_at(2, 4)])[0]
    static = obs[:9].reshape(3, 3)
    dynamic = obs[9:18].reshape(3, 3)
    assert static.tolist() == [[0, 0, 0], [0, 0, 1], [0, 0, 0]]  # the shelf right of the robot
    assert dynamic.tolist() == [[0, 1, 0], [0, 0, 0], [0, 0, 0]]  # the human above
    assert obs[18:].tolist() == [0.5, 1.0]  # (1, 3) / 2, clipped
    corner = local(features.obstacle_mask(lay), [lay.cell_at(0, 0)], [lay.cell_at(0, 0)])[0]
    assert corner[:9].reshape(3, 3)[0].tolist() == [1, 1, 1]  # off the grid
    with pytest.raises(ValueError):
        features.LocalObs(lay, window=4)


# ------------------------------------------------------------------- GridNav
@pytest.mark.parametrize("obs", ["sensor-gps", "local"])
def test_gridnav_new_modes_pass_check_env(obs: str) -> None:
    check_env(GridNavEnv(obs=obs, humans=2, start="random"), skip_render_check=True)  # type: ignore[arg-type]


def test_gridnav_observations_are_the_feature_functions() -> None:
    envs = {
        m: GridNavEnv(obs=m, humans=3, start="random") for m in ("sensor", "sensor-gps", "local")
    }  # type: ignore[arg-type]
    rng = np.random.default_rng(1)
    for mode, env in envs.items():
        env.reset(seed=3)
        local = features.LocalObs(env.layout)
        for t in range(150):
            o, _, term, trunc, _ = env.step(int(rng.integers(4)))
            lay, cell, goal = env.layout, env.robot_cell, env.goal_cell
            mask = features.obstacle_mask(lay, env.world.view.human_at)
            if mode == "sensor":
                assert o == features.sensor_index(lay, mask, [cell], [goal])[0], t
            elif mode == "sensor-gps":
                assert o == features.gps_index(lay, mask, [cell], [goal])[0], t
            else:
                np.testing.assert_array_equal(o, local(mask, [cell], [goal])[0])
            if term or trunc:
                env.reset()


# ---------------------------------------------------------------- navigators
def test_registry_lists_the_learned_navigators() -> None:
    assert {"sensor-q", "dqn", "shortest-path"} <= set(navigator_names())
    assert isinstance(make_navigator("sensor-q"), SensorQ)
    assert make_navigator("dqn:epsilon=0.1").epsilon == 0.1


def test_shipped_files_carry_schema_and_training_record() -> None:
    nav = make_navigator("sensor-q")
    assert nav.path == sensor_q.DEFAULT_MODEL and nav.path.is_file()
    assert nav.schema["obs"] == "sensor-gps" and nav.schema["distance_bins"] == [2, 4, 7, 11]
    assert "command" in nav.schema["training"] and "seed" in nav.schema["training"]
    dqn = make_navigator("dqn")
    assert dqn.schema["obs"] == "local" and dqn.schema["window"] == dqn.window
    assert dqn.path.stat().st_size < 500_000 and nav.path.stat().st_size < 500_000


@pytest.mark.slow
def test_shipped_table_reaches_goals_on_an_easy_floor() -> None:
    # An open 8 x 8 floor the table never saw, no humans, pure greedy: deterministic.
    lay = Layout.from_ascii(OPEN, name="open")
    nav = make_navigator("sensor-q")
    pairs = heldout_pairs(lay, 40, seed=5)
    result = evaluate(_table_policy(nav.q, "sensor-gps"), lay, "sensor-gps", pairs, humans=0)
    assert result["success"] >= 0.75, result
    assert result["steps_ratio"] <= 1.2, result


def test_dqn_forward_pass_in_numpy_matches_torch() -> None:
    from policies.learning.dqn import DQNAgent

    nav = make_navigator("dqn")
    agent = DQNAgent.load(nav.path)
    x = np.random.default_rng(0).random((5, agent.obs_dim), dtype=np.float32)
    with torch.no_grad():
        want = agent.online(torch.as_tensor(x)).numpy()
    np.testing.assert_allclose(nav.net(x), want, rtol=1e-4, atol=1e-4)


@pytest.mark.slow
@pytest.mark.parametrize("navigator", ["sensor-q", "dqn"])
def test_learned_navigators_drive_an_engine_day_deterministically(navigator: str) -> None:
    from whsim.engine import simulate

    scn = load_scenario("aisles", horizon=400, days=1)
    runs = [simulate(scn, navigator=navigator, days=1).summary() for _ in range(2)]
    assert runs[0].equals(runs[1])
    row = runs[0].iloc[0]
    assert row["distance_total"] > 0 and row["ticks"] > 0


def test_robots_on_their_goal_stay() -> None:
    from whsim.world import World

    lay = Layout.from_ascii(OPEN)
    world = World(lay, [lay.cell_at(0, 0), lay.cell_at(3, 3)])
    for name in ("sensor-q", "dqn"):
        nav = make_navigator(name)
        nav.reset(world.view, np.random.default_rng(0), None)  # type: ignore[arg-type]
        goals = np.array([lay.cell_at(0, 0), lay.cell_at(3, 6)])
        acts = nav.moves(world.view, goals)
        assert acts[0] == Action.STAY and acts[1] != Action.STAY


# ---------------------------------------------------------------- bad files
def _bad_table(path: Path, schema: dict | None) -> Path:
    learner = QLearner(SparseQTable(4))
    learner.update(0, 1, 1.0, 1, False)
    return learner.save(path, schema=schema)


def test_bad_model_files_raise_model_file_error(tmp_path: Path) -> None:
    from policies.learning.dqn import DQNAgent, DQNConfig

    missing = tmp_path / "nope.npz"
    corrupt = tmp_path / "corrupt.npz"
    corrupt.write_bytes(b"\x00garbage, not a zip")
    good_schema = make_navigator("sensor-q").schema
    wrong_obs = _bad_table(tmp_path / "grid.npz", {**good_schema, "obs": "grid"})
    no_schema = _bad_table(tmp_path / "none.npz", None)
    old_feat = _bad_table(tmp_path / "old.npz", {**good_schema, "feature_version": 0})
    bad_bins = _bad_table(tmp_path / "bins.npz", {**good_schema, "distance_bins": [3, 2, 1, 0]})
    for path in (missing, corrupt, wrong_obs, no_schema, old_feat, bad_bins):
        with pytest.raises(ModelFileError, match=str(path.name)):
            make_navigator(f"sensor-q:model={path}")
    # A DQN file with the wrong schema, and a table given to the DQN navigator.
    agent = DQNAgent(10, 4, DQNConfig(hidden=(8,)))
    agent.save(tmp_path / "plain.pt", obs_schema={"env": "CartPole-v1"})
    dqn_schema = make_navigator("dqn").schema
    agent.save(tmp_path / "dim.pt", obs_schema=dqn_schema)  # obs_dim 10 != 100
    for path in (tmp_path / "plain.pt", tmp_path / "dim.pt", corrupt, missing, wrong_obs):
        with pytest.raises(ModelFileError, match=str(path.name)):
            make_navigator(f"dqn:model={path}")


# ----------------------------------------------------------------------- CLI
@pytest.mark.slow
def test_cli_runs_sensor_q(tmp_path: Path) -> None:
    from whsim.cli import main

    out = tmp_path / "run"
    argv = ["run", "aisles", "--navigator", "sensor-q", "--days", "1", "--horizon", "600"]
    try:
        code = main([*argv, "--out", str(out), "--force"])
    except SystemExit as exc:
        code = exc.code
    assert code in (0, None)
    assert any(out.rglob("summary.csv"))


@pytest.mark.slow
def test_training_is_deterministic(tmp_path: Path) -> None:
    from policies.navigation.train import train_sensor_q

    tables = []
    for k in range(2):
        path = tmp_path / f"t{k}.npz"
        record = train_sensor_q(path, steps=2_000, seed=3, eval_pairs=3)
        nav = make_navigator(f"sensor-q:model={path}")
        assert nav.schema["training"]["seed"] == 3 and record["steps"] == 2_000
        tables.append(nav.q)
    np.testing.assert_array_equal(tables[0], tables[1])


def test_scenario_yaml_selects_a_learned_navigator(tmp_path: Path) -> None:
    from whsim.engine import simulate

    text = (Path(__file__).parents[1] / "scenarios" / "aisles.yaml").read_text()
    model = sensor_q.DEFAULT_MODEL
    text = text.replace(
        "navigation:\n  policy: shortest-path",
        f"navigation:\n  policy: sensor-q\n  params: {{model: '{model}', epsilon: 0.0}}",
    )
    path = tmp_path / "learned.yaml"
    path.write_text(text)
    run = simulate(load_scenario(path, horizon=200, days=1))
    assert run.navigator.startswith("sensor-q") and "epsilon=0.0" in run.navigator


@pytest.mark.slow
def test_sensor_q_navigator_imports_without_gymnasium() -> None:
    """The core install has no gymnasium; the tabular navigator must not need it."""
    import subprocess
    import sys

    code = (
        "import sys; sys.modules['gymnasium'] = None\n"
        "import whsim.envs, whsim.envs.features\n"
        "from policies.navigation.sensor_q import SensorQ\n"
        "assert not hasattr(whsim.envs, 'GridNavEnv')\n"
        "try:\n"
        "    whsim.envs.register_envs()\n"
        "except ModuleNotFoundError as exc:\n"
        "    assert 'whsim[learn]' in str(exc)\n"
        "else:\n"
        "    raise SystemExit('register_envs should need gymnasium')\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_sensor_reader_matches_the_batch_features_everywhere() -> None:
    """GridNav's one-robot fast path equals the fleet's batch functions."""
    from whsim.envs import features
    from whsim.envs.gridnav import DEFAULT_GRID
    from whsim.layout import Layout

    layout = Layout.from_ascii(DEFAULT_GRID)
    rng = np.random.default_rng(5)
    reader = features.SensorReader(layout)
    cells = np.arange(layout.n_cells)
    for _ in range(5):
        human_at = rng.random(layout.n_cells) < 0.15
        obstacles = features.obstacle_mask(layout, human_at)
        goals = rng.integers(layout.n_cells, size=layout.n_cells)
        batch = features.sensor_tuples(layout, obstacles, cells, goals)
        pairs = zip(cells.tolist(), goals.tolist(), strict=True)
        one = np.array([reader.sensors(obstacles, c, g) for c, g in pairs])
        assert np.array_equal(batch, one)
