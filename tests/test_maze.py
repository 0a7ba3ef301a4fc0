"""Tests of seed 004's maze lab: env geometry, rewards, method B, experiment report."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env

from policies.learning.schedules import ExponentialEpisode, InverseCount
from policies.learning.tabular import DenseQTable, QLearner
from whsim.envs import ENV_IDS
from whsim.envs.maze import (
    ACTION_NAMES,
    DT,
    LEVEL_PARAMS,
    N_ACTIONS,
    MazeEnv,
    cone_sees,
    integrate,
    make_maze,
    run_episode,
    sensor_state,
)
from whsim.experiments import get_experiment, write_experiment
from whsim.experiments.base import no_progress
from whsim.experiments.maze import MazeConfig, train_curriculum


def _wall_across(distance: float, bearing_deg: float = 0.0, half: float = 0.05) -> np.ndarray:
    """A short wall perpendicular to a ray from the origin at ``bearing_deg``."""
    b = math.radians(bearing_deg)
    c = np.array([distance * math.cos(b), distance * math.sin(b)])
    n = np.array([-math.sin(b), math.cos(b)])
    return np.array([[c - half * n, c + half * n]])


def test_ir_cone_sees_a_wall_at_15_cm_not_at_25_cm_nor_outside_the_cone() -> None:
    assert cone_sees((0.0, 0.0), 0.0, _wall_across(0.15))
    assert not cone_sees((0.0, 0.0), 0.0, _wall_across(0.25))
    # 15 cm away but 40 degrees off the axis: outside the 20 degree cone
    assert not cone_sees((0.0, 0.0), 0.0, _wall_across(0.15, bearing_deg=40.0, half=0.02))
    # near the cone edge (8 degrees off axis) it is seen
    assert cone_sees((0.0, 0.0), 0.0, _wall_across(0.15, bearing_deg=8.0, half=0.01))
    # rotating the sensor rotates the cone
    assert cone_sees((0.0, 0.0), math.radians(40.0), _wall_across(0.15, 40.0, 0.02))


def test_corridor_centre_sees_nothing_and_a_front_wall_is_seen_by_both() -> None:
    maze = make_maze(1)
    assert sensor_state(maze.start, maze.walls) == 0
    wall = np.array([[[0.3, -0.25], [0.3, 0.25]]])
    assert sensor_state((0.3 - 0.08 - 0.12, 0.0, 0.0), wall) == 3
    # a wall ahead-right only -> "right obstacle" (1); ahead-left -> 2
    right = np.array([[[0.2, -0.25], [0.2, -0.02]]])
    left = np.array([[[0.2, 0.02], [0.2, 0.25]]])
    assert sensor_state((0.0, 0.0, 0.0), right) == 1
    assert sensor_state((0.0, 0.0, 0.0), left) == 2


def test_kinematics_straight_distance_and_spin_in_place() -> None:
    pose = (0.0, 0.0, 0.3)
    v, n = 0.1, 17
    for _ in range(n):
        pose = integrate(pose, v, v, DT)
    assert math.hypot(pose[0], pose[1]) == pytest.approx(v * DT * n)
    assert pose[2] == pytest.approx(0.3)
    spin = (0.5, 0.2, 0.0)
    for _ in range(10):
        spin = integrate(spin, 0.06, -0.06, DT)
    assert spin[:2] == pytest.approx((0.5, 0.2))
    assert spin[2] < 0.0  # right spin turns clockwise
    # a left turn (right wheel faster) turns counter-clockwise and moves forward
    arc = integrate((0.0, 0.0, 0.0), 0.04, 0.12, DT)
    assert arc[2] > 0.0 and arc[0] > 0.0


def test_reward_tables_per_level_and_method() -> None:
    assert len(ACTION_NAMES) == N_ACTIONS == 14
    a1, a2, a3 = (LEVEL_PARAMS[("A", lv)] for lv in (1, 2, 3))
    b1, b2, b3 = (LEVEL_PARAMS[("B", lv)] for lv in (1, 2, 3))
    assert (a1.alpha_ini, a2.alpha_ini, a3.alpha_ini) == (0.1, 0.01, 0.0001)
    assert (b1.alpha_ini, b2.alpha_ini, b3.alpha_ini) == (0.008, 0.001, 0.0001)
    assert (a2.collision, a2.success) == (-4000, 5000)  # Table I wins over Eq. 4
    assert (b2.collision, b2.success) == (-40000, 50000)  # = Eq. 4
    for p in (a3, b3):
        assert (p.collision, p.success, p.timeout_ticks) == (-1600000, 2500000, 6000)
    assert [p.timeout for p in (b1, b2, b3)] == [-1000, 0, 0]
    assert [p.epsilon_ini for p in (a1, a2, a3)] == [0.05, 0.01, 0.01]
    # the env hands them out: a collision on level 2 (method A), a timeout on level 1
    env = MazeEnv(level=2, method="A", theta_deg=0.0)
    env.reset(seed=0)
    env.pose = (0.3, 0.25 - 0.085, math.pi / 2)
    _, r, term, trunc, info = env.step(ACTION_NAMES.index("front strong"))
    assert (r, term, trunc, info["outcome"]) == (-4000.0, True, False, "collision")
    env = MazeEnv(level=1, method="B", theta_deg=0.0, timeout_ticks=3)
    env.reset(seed=0)
    spin = ACTION_NAMES.index("spin left")
    rewards = [env.step(spin)[1] for _ in range(3)]
    assert rewards == [-1.0, -1.0, -1000.0]


def test_straight_drive_reaches_the_end_line_of_level_1() -> None:
    env = MazeEnv(level=1, method="B", theta_deg=0.0)
    env.reset(seed=0)
    strong = ACTION_NAMES.index("front strong")
    for _ in range(200):
        _, r, term, _, info = env.step(strong)
        if term:
            break
    assert info["outcome"] == "success" and r == 1000.0
    # 1.05 m at 1.5 cm per tick: 70 ticks (71 when rounding leaves it a hair short)
    assert info["ticks"] in (70, 71)


def _learner(seed: int = 0) -> QLearner:
    return QLearner(
        DenseQTable(4, N_ACTIONS),
        alpha=InverseCount(0.008),
        gamma=0.99,
        epsilon=ExponentialEpisode(0.3),
        rng=seed,
        optimistic_init=100.0,
    )


def test_method_b_holds_its_action_until_the_state_changes() -> None:
    env = MazeEnv(level=2, method="B")
    res = run_episode(env, _learner(), hold=True, record=True, seed=3)
    assert len(res.actions) == res.ticks == len(res.states)
    # states[i] is the sensor state at the start of tick i
    changes = [i for i in range(1, res.ticks) if res.states[i] != res.states[i - 1]]
    for i in range(1, res.ticks):
        if res.actions[i] != res.actions[i - 1]:
            assert i in changes, f"tick {i}: a new action without a state change"
    assert res.decisions == 1 + len(changes)
    assert res.decisions < res.ticks  # it held actions
    # method A decides every tick
    res_a = run_episode(MazeEnv(level=2, method="A"), _learner(), hold=False, seed=3)
    assert res_a.decisions == res_a.ticks


def test_method_b_uses_the_smdp_discount() -> None:
    learner = QLearner(DenseQTable(4, N_ACTIONS), alpha=1.0, gamma=0.9, epsilon=0.0, rng=0)
    # action 0 (front slow) in the empty-sensor state of level 1: the first decision
    # lasts until the state changes or the episode ends; alpha 1 makes Q the target.
    env = MazeEnv(level=1, method="B", theta_deg=0.0, timeout_ticks=5)
    res = run_episode(env, learner, hold=True, seed=0)
    assert res.decisions == 1 and res.ticks == 5 and res.outcome == "timeout"
    expected = sum(-(0.9**i) for i in range(4)) + 0.9**4 * -1000.0 + 0.9**5 * 0.0
    assert learner.table.get(0, 0) == pytest.approx(expected)
    assert learner.gamma == 0.9  # restored


def test_env_checker_and_registration() -> None:
    import gymnasium

    assert "whsim/Maze-v0" in ENV_IDS
    check_env(MazeEnv(level=3, method="A"), skip_render_check=True)
    env = gymnasium.make("whsim/Maze-v0", level=2, method="B")
    obs, _ = env.reset(seed=1)
    assert env.observation_space.contains(obs)
    env.close()


@pytest.mark.slow
def test_tiny_experiment_writes_a_complete_report(tmp_path) -> None:
    exp = get_experiment("maze")
    cfg = exp.make_config({"levels": (1, 2), "episodes": 4, "eval_episodes": 1, "bands": 2})
    report = exp.run(cfg, no_progress)
    out = write_experiment(report, tmp_path / "maze")
    run = json.loads((out / "run.json").read_text())
    assert run["status"] == "complete"
    for name in (
        "report.md",
        "report.html",
        "config.json",
        "seed_vs_measured.csv",
        "levels.csv",
        "episodes.csv",
        "rewards.png",
        "max_q_change.png",
        "occurrences.png",
        "right_obstacle_q.png",
        "trajectories.png",
    ):
        assert (out / name).is_file(), name
    assert json.loads((out / "config.json").read_text())["levels"] == [1, 2]
    assert "seed 004" in (out / "report.md").read_text()


@pytest.mark.slow
def test_same_seed_gives_identical_tables() -> None:
    cfg = MazeConfig(method="A", levels=(1,), episodes=6, eval_episodes=1, seed=5)
    one, two = train_curriculum(cfg), train_curriculum(cfg)
    assert np.array_equal(one["q"], two["q"])
    assert one["episodes"].equals(two["episodes"])
    other = train_curriculum(MazeConfig(method="A", levels=(1,), episodes=6, seed=6))
    assert not np.array_equal(one["q"], other["q"])


@pytest.mark.slow
@pytest.mark.parametrize("method", ["A", "B"])
def test_level_1_is_learned(method: str) -> None:
    cfg = MazeConfig(method=method, levels=(1,), episodes=60, eval_episodes=10, seed=0)
    out = train_curriculum(cfg)
    eps = out["episodes"]
    tail = eps.tail(20)
    assert (tail.outcome == "success").mean() >= 0.5
    assert (out["evals"].outcome == "success").mean() >= 0.5


@pytest.mark.slow
def test_method_a_learns_the_curriculum_through_level_3() -> None:
    """Levels 2 and 3 (the curves and the sharp turns) are learned by method A.

    60 episodes per level, root seed 0 (about 17 s); greedy success measured 1.0
    at every level. The diagnostics of the report are checked on the way.
    """
    from whsim.experiments.maze import _level_summary

    cfg = MazeConfig(method="A", levels=(1, 2, 3), episodes=60, eval_episodes=5, seed=0)
    levels = _level_summary(cfg, train_curriculum(cfg)).set_index("level")
    assert (levels.greedy_success_rate >= 0.8).all(), levels.greedy_success_rate.to_dict()
    assert (levels.decisions_per_tick == 1.0).all()  # method A decides every tick
    assert (levels.obstacle_q_moved > 0.0).all()


def test_replicates_table_has_a_row_per_seed_and_level() -> None:
    from whsim.experiments.maze import _level_summary, _replicates

    cfg = MazeConfig(method="B", levels=(1,), episodes=3, eval_episodes=1, replicates=3, seed=7)
    first = _level_summary(cfg, train_curriculum(cfg))
    table = _replicates(cfg, first, None)
    assert list(table.seed) == [7, 8, 9] and list(table.level) == [1, 1, 1]
    assert (table.decisions_per_tick < 1.0).all()  # method B holds actions
    with pytest.raises(ValueError, match="replicates"):
        MazeConfig(replicates=0)


def test_config_defaults_mirror_the_env_constants() -> None:
    from whsim.envs.maze import GAMMA, Q_INIT, THETA_DEG, UPDATE_INCREMENT

    cfg = MazeConfig()
    assert (cfg.gamma, cfg.q_init, cfg.theta_deg, cfg.update_increment) == (
        GAMMA,
        Q_INIT,
        THETA_DEG,
        UPDATE_INCREMENT,
    )
    assert cfg.levels == (1, 2, 3) and cfg.method == "B"
    with pytest.raises(ValueError, match="method"):
        MazeConfig(method="C")
    with pytest.raises(ValueError, match="levels"):
        MazeConfig(levels=(1, 4))


def test_method_b_tick_update_updates_every_tick_while_holding() -> None:
    learner = _learner(1)
    res = run_episode(MazeEnv(level=2, method="B"), learner, hold=True, seed=4, smdp=False)
    assert learner.steps == res.ticks > res.decisions
    smdp = _learner(1)
    res2 = run_episode(MazeEnv(level=2, method="B"), smdp, hold=True, seed=4)
    assert smdp.steps == res2.decisions
    with pytest.raises(ValueError, match="b_update"):
        MazeConfig(b_update="often")
