"""Seed 002's manipulator lab: kinematics, rewards, Eq. 8 actions, collisions, experiments."""

from __future__ import annotations

import json

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")
pytest.importorskip("torch")

from whsim.envs import arm  # noqa: E402
from whsim.envs.arm import (  # noqa: E402
    B_GOAL,
    K_O,
    K_S,
    P_COLLISION,
    P_JOINT,
    R1_K,
    R1_K1,
    R1_K2,
    ArmEnv,
    action_increments,
    action_index,
    action_table,
    kuka_chain,
    shaping,
)


def test_kuka_zero_pose_is_the_sum_of_the_chain_offsets() -> None:
    chain = kuka_chain()
    pts = chain.points(np.zeros(5))
    # URDF zero: every link along +x; z = 0.675 - 0.035; x = 0.26 + 0.68 + 0.67 + 0.158.
    np.testing.assert_allclose(pts[-1], [1.768, 0.0, 0.64], atol=1e-12)
    np.testing.assert_allclose(pts[0], [0.0, 0.0, 0.675], atol=1e-12)
    # A1 about -z by +90 deg turns +x into -y.
    q = np.radians([90.0, 0, 0, 0, 0])
    np.testing.assert_allclose(chain.points(q)[-1], [0.0, -1.768, 0.64], atol=1e-12)


def test_kuka_seed_convention_start_pose() -> None:
    env = ArmEnv(project=3)
    # theta = 0 (KUKA convention): A2 -90 / A3 +90 in the URDF: lower arm up, upper arm level.
    np.testing.assert_allclose(env.effector(np.zeros(5)), [1.088, 0.0, 1.32], atol=1e-12)
    pts = env.chain.points(env.chain_angles(np.zeros(5)))
    np.testing.assert_allclose(pts[2], [0.26, 0.0, 1.355], atol=1e-12)


def test_fk_is_vectorised() -> None:
    env = ArmEnv(project=3)
    rng = np.random.default_rng(0)
    th = rng.uniform(env.limits_deg[:, 0], env.limits_deg[:, 1], size=(7, 5))
    batch = env.effector(th)
    assert batch.shape == (7, 3)
    for i in range(7):
        np.testing.assert_allclose(batch[i], env.effector(th[i]), atol=1e-12)


def test_planar_two_dof_pose() -> None:
    env = ArmEnv(project=2)  # links 0.6, 0.4
    pts = env.chain.points(np.radians([90.0, -90.0]))
    np.testing.assert_allclose(pts[1], [0.0, 0.6, 0.0], atol=1e-12)
    np.testing.assert_allclose(pts[-1], [0.4, 0.6, 0.0], atol=1e-12)
    # The goal is the effector at (60, 60) deg.
    g = [0.6 * np.cos(np.pi / 3) + 0.4 * np.cos(2 * np.pi / 3), 0.6 * np.sin(np.pi / 3)]
    g[1] += 0.4 * np.sin(2 * np.pi / 3)
    np.testing.assert_allclose(env.goal[:2], g, atol=1e-12)


def test_r1_absolute_distances() -> None:
    goal, obs = np.array([1.0, 0, 0]), np.array([0, 1.0, 0])
    p, p2 = np.zeros(3), np.array([0.5, 0, 0])
    expected = R1_K * (-R1_K1 * 0.5 + R1_K2 * np.hypot(0.5, 1.0) + arm.R1_C)
    assert shaping("r1", p, p2, goal, obs) == pytest.approx(expected)


def test_r2_approach_and_distancing() -> None:
    goal, far_obs = np.array([1.0, 0, 0]), np.array([0, 5.0, 0])
    p = np.zeros(3)
    assert shaping("r2", p, np.array([0.1, 0, 0]), goal, far_obs) == K_S
    assert shaping("r2", p, np.array([-0.1, 0, 0]), goal, far_obs) == -K_S
    assert shaping("r2", p, np.array([0, 0, 0.0]), goal, far_obs) == 0.0
    near_obs = np.array([0, 0.3, 0])  # inside r_infl
    # Away from the obstacle and towards the goal: +k_s + k_o.
    assert shaping("r2", p, np.array([0.05, -0.05, 0]), goal, near_obs) == K_S + K_O
    # Towards the obstacle, sideways to the goal's sphere (equal distance): -k_o.
    step = np.array([0.0, 0.1, 0])
    d_goal = np.linalg.norm(goal - step) - 1.0
    assert shaping("r2", p, step, goal, near_obs) == pytest.approx(-K_S * np.sign(d_goal) - K_O)


def test_r3_projection_sign() -> None:
    goal, far_obs = np.array([1.0, 0, 0]), np.array([0, 5.0, 0])
    p = np.zeros(3)
    assert shaping("r3", p, np.array([0.01, 0, 0]), goal, far_obs) == pytest.approx(K_S)
    assert shaping("r3", p, np.array([-0.01, 0, 0]), goal, far_obs) == pytest.approx(-K_S)
    assert shaping("r3", p, np.array([0, 0.01, 0]), goal, far_obs) == pytest.approx(0.0)
    near_obs = np.array([0, 0.3, 0])
    # Straight at the obstacle: goal term 0, obstacle term -k_o.
    assert shaping("r3", p, np.array([0, 0.01, 0]), goal, near_obs) == pytest.approx(-K_O)
    diag = np.array([0.01, -0.01, 0])  # half towards the goal, half away from the obstacle
    assert shaping("r3", p, diag, goal, near_obs) == pytest.approx((K_S + K_O) / np.sqrt(2))
    assert shaping("r3", p, p, goal, near_obs) == 0.0


def test_eq8_action_ordering_round_trip() -> None:
    table = action_table(5)
    assert table.shape == (243, 5)
    assert table[0].tolist() == [1, 1, 1, 1, 1]
    assert table[1].tolist() == [1, 1, 1, 1, 0]
    assert table[2].tolist() == [1, 1, 1, 1, -1]
    assert table[3].tolist() == [1, 1, 1, 0, 1]
    assert table[8].tolist() == [1, 1, 1, -1, -1]
    assert table[-1].tolist() == [-1, -1, -1, -1, -1]
    assert table[-3].tolist() == [-1, -1, -1, -1, 1]
    assert len({tuple(r) for r in table}) == 243
    for i in range(243):
        assert action_index(action_increments(i, 5)) == i
        assert action_increments(i, 5).tolist() == table[i].tolist()
    assert action_index([0] * 5) == 121
    with pytest.raises(ValueError):
        action_index([2, 0, 0, 0, 0])
    with pytest.raises(ValueError):
        action_increments(243, 5)


def test_obstacle_collision_terminates_with_penalty() -> None:
    env = ArmEnv(project=3, obstacle=(0.6, 0.0, 1.355))  # on the upper arm at the start
    env.reset(seed=0)
    _, r, term, trunc, info = env.step(action_index([0] * 5))
    assert term and not trunc
    assert info["collision"] == "obstacle"
    assert r == pytest.approx(P_COLLISION)  # the effector did not move: r3 shaping is 0
    assert ArmEnv(project=3).collision(np.zeros(5)) is None


def test_table_and_wall_collisions() -> None:
    env = ArmEnv(project=3, wall=True)
    env.reset(seed=0)
    low = env.limits_deg[:, 1].copy()
    low[0] = 0.0
    pts = env.chain.points(env.chain_angles(low))
    assert pts[:, 2].min() < arm.TABLE_Z + arm.CLEARANCE  # arm folded down onto the table
    assert env.collision(low) == "table"
    rng = np.random.default_rng(1)
    th = rng.uniform(env.limits_deg[:, 0], env.limits_deg[:, 1], size=(50_000, 5))
    tips = env.effector(th)
    inside = np.all((tips > np.array(arm.WALL_LOW)) & (tips < np.array(arm.WALL_HIGH)), axis=1)
    assert inside.any()
    theta = th[np.flatnonzero(inside)[0]]
    hit = env.collision(theta)
    assert hit in ("wall", "table", "obstacle")
    no_wall = ArmEnv(project=3)
    no_wall.reset(seed=0)
    if no_wall.collision(theta) is None:
        assert hit == "wall"


def test_joint_limit_ends_the_episode() -> None:
    env = ArmEnv(project=1, goal=(-5.0, -5.0, 0.0), obstacle=(5.0, 5.0, 0.0))
    env.reset(seed=0)
    for _ in range(18):  # 0 -> 90 deg in 5-degree steps
        _, _, term, _, info = env.step(0)
        assert not term
    _, r, term, _, info = env.step(0)
    assert term and info["joint_limit"] and not info["is_success"]
    assert r == pytest.approx(P_JOINT)  # no motion, far obstacle: only the penalty
    assert env.theta_deg().tolist() == [90.0]


def test_goal_bonus_and_time_limit() -> None:
    env = ArmEnv(project=1)
    env.reset(seed=0)
    ends = [env.step(0)[2] for _ in range(12)]  # 0 -> 60 deg in 5-degree steps
    assert ends == [False] * 11 + [True]
    env.reset(seed=0)
    for _ in range(11):
        env.step(0)
    _, r, term, _, info = env.step(0)
    assert term and info["is_success"] and r == pytest.approx(B_GOAL + K_S)
    env = ArmEnv(project=3, max_steps=3)
    env.reset(seed=0)
    flags = [env.step(action_index([0] * 5))[2:4] for _ in range(3)]
    assert flags == [(False, False), (False, False), (False, True)]


def test_project_4_draws_in_w_and_is_seeded() -> None:
    env = ArmEnv(project=4)
    o1, _ = env.reset(seed=3)
    o2, _ = env.reset(seed=3)
    np.testing.assert_array_equal(o1, o2)
    for s in range(20):
        env.reset(seed=s)
        for p in (env.goal, env.obstacle):
            assert np.all(p > np.array(arm.KUKA_W_LOW)) and np.all(p < np.array(arm.KUKA_W_HIGH))
        assert np.linalg.norm(env.goal - env.obstacle) >= arm.MIN_SEPARATION
    obs, _ = ArmEnv(project=3).reset(seed=0)
    assert obs.shape == (11,)
    np.testing.assert_allclose(obs[5:], [1.05, 0.45, 0.75, 1.05, -0.55, 0.75], atol=1e-6)


@pytest.mark.parametrize("project", [1, 2, 3, 4])
def test_env_checker_and_registration(project: int) -> None:
    from gymnasium.utils.env_checker import check_env

    import whsim.envs  # noqa: F401 - registers the ids

    env = gym.make("whsim/Arm-v0", project=project)
    check_env(env.unwrapped)
    assert env.action_space.n == {1: 3, 2: 9, 3: 243, 4: 243}[project]


def test_kuka_yaml_is_package_data() -> None:
    data = arm.load_kuka_yaml()
    assert data["seed_002_table_1_implemented_limits_deg"]["A2"] == [-20, 40]
    assert ArmEnv(project=3).limits_deg[:, 0].tolist() == [-30, -20, -30, -40, -40]


def test_tabular_training_is_deterministic() -> None:
    from whsim.experiments.arm_rewards import train_tabular

    a = train_tabular(1, "r3", 30, 0.2, 0.9, 0.1, 70, 5)
    b = train_tabular(1, "r3", 30, 0.2, 0.9, 0.1, 70, 5)
    np.testing.assert_array_equal(a["returns"], b["returns"])
    assert a["success"].any()


@pytest.mark.slow
def test_kuka_training_is_deterministic() -> None:
    from whsim.experiments.arm_kuka import EXPERIMENT, train_dqn, train_reinforce

    cfg = EXPERIMENT.make_config(quick=True)
    for train in (train_reinforce, train_dqn):
        a, b = train(cfg), train(cfg)
        np.testing.assert_array_equal(a["curve"]["mean_return"], b["curve"]["mean_return"])
    r = train_reinforce(cfg)
    assert set(r["dists"]) == set(range(1, cfg.reinforce_epochs + 2))
    assert all(d.shape == (243,) and d.sum() == pytest.approx(1.0) for d in r["dists"].values())


@pytest.mark.slow
@pytest.mark.parametrize(
    ("name", "overrides"),
    [("arm-rewards", {"runs": 1, "episodes": 15}), ("arm-kuka", {"algo": "both", "project": 4})],
)
def test_tiny_experiment_writes_a_complete_report(name: str, overrides: dict, tmp_path) -> None:
    from whsim.experiments import get_experiment, write_experiment
    from whsim.experiments.base import no_progress

    exp = get_experiment(name)
    cfg = exp.make_config(overrides, quick=True)
    out = write_experiment(exp.run(cfg, no_progress), tmp_path / name)
    meta = json.loads((out / "run.json").read_text())
    assert meta["status"] == "complete"
    for f in meta["files"]:
        assert (out / f).is_file(), f
    assert "seed_vs_measured.csv" in meta["files"]
    assert "training_time.csv" in meta["files"]
    if name == "arm-kuka":
        assert {"trajectory.png", "pi_s0.png", "learning_curves.png"} <= set(meta["files"])
    assert "Seed 002" in (out / "report.md").read_text()


def test_convergence_needs_success_to_the_end() -> None:
    from whsim.experiments.arm_kuka import converged

    rows = [(5, 1.0), (10, 0.0), (15, 1.0), (20, 0.95)]
    evals = [{"epoch": e, "policy_success": g, "train_s": float(e)} for e, g in rows]
    assert converged(evals, 0.9) == (15, 15.0)
    assert converged(evals[:2], 0.9) == (None, None)


def test_seed_settings_have_no_deviations_and_defaults_list_theirs() -> None:
    from whsim.experiments.arm_kuka import SEED_SETTINGS, ArmKukaConfig, deviations

    assert deviations(ArmKukaConfig(**SEED_SETTINGS)).empty
    listed = set(deviations(ArmKukaConfig())["option"])
    assert {"reinforce_epochs", "dqn_loss", "dqn_reward_scale", "dqn_keep_epochs"} <= listed
    assert "reinforce_lr" not in listed and "gamma" not in listed


def test_best_checkpoint_is_a_copy_of_the_best_evaluation() -> None:
    import torch

    from policies.learning.reinforce import ReinforceAgent, ReinforceConfig
    from whsim.experiments.arm_kuka import _Best

    agent = ReinforceAgent(11, 243, ReinforceConfig(hidden_sizes=(4,), seed=0))
    best = _Best()
    best.offer(agent, 5, 0.5)
    with torch.no_grad():
        next(agent.policy.parameters()).add_(1.0)
    best.offer(agent, 10, 1.0)
    snapshot = [p.clone() for p in best.agent.policy.parameters()]
    with torch.no_grad():
        next(agent.policy.parameters()).add_(1.0)
    best.offer(agent, 15, 1.0)  # a tie keeps the earlier checkpoint
    best.offer(agent, 20, 0.2)
    out = best.result(agent)
    assert out["best_epoch"] == 10
    for a, b in zip(out["best_agent"].policy.parameters(), snapshot, strict=True):
        assert torch.equal(a, b)


def test_distance_greedy_planner_reaches_project_3_and_not_the_unreachable() -> None:
    from whsim.experiments.arm_kuka import oracle_steps

    env = ArmEnv(project=3)
    steps = oracle_steps(env)
    assert steps is not None and 10 <= steps <= 70
    # 1 deg per action moves the effector at most ~3 cm: a goal 2.5 m away is out of T.
    assert oracle_steps(env, {"goal": (1.088, 0.0, 3.8)}) is None


def test_sampler_draws_from_its_own_generator() -> None:
    from policies.learning.reinforce import ReinforceAgent, ReinforceConfig
    from whsim.experiments.arm_kuka import sampler

    agent = ReinforceAgent(11, 243, ReinforceConfig(hidden_sizes=(8,), seed=1))
    obs = ArmEnv(project=3).reset(seed=0)[0]
    a = [sampler(agent, np.random.default_rng(3))(obs) for _ in range(2)]
    pol = sampler(agent, np.random.default_rng(3))
    b = [pol(obs) for _ in range(30)]
    assert a[0] == a[1] == b[0]
    assert len(set(b)) > 5  # a near-uniform policy: many different actions


@pytest.mark.slow
def test_dqn_learns_project_3_in_a_ci_budget() -> None:
    """Measured (seed 0, defaults, 40 epochs, ~8 s): greedy success 0 at epoch 5, the goal
    reached greedily from epoch 20; the best checkpoint keeps that policy."""
    from whsim.experiments.arm_kuka import ArmKukaConfig, greedy_rollout, train_dqn

    res = train_dqn(ArmKukaConfig(algo="dqn", dqn_epochs=40, eval_every=5))
    evals = res["evals"]
    assert evals["policy_success"].iloc[0] == 0.0
    assert evals["policy_success"].max() == 1.0
    assert res["best_epoch"] <= 40
    ok, steps, _, info = greedy_rollout(ArmEnv(project=3), res["best_policy"])
    assert ok and steps <= 70 and info["collision"] is None


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"reinforce_eval": "mode"}, "reinforce_eval must be sampled or greedy"),
        ({"dqn_loss": "l1"}, "dqn_loss must be mse or huber"),
        ({"dqn_reward_scale": 0.0}, "dqn_reward_scale must be > 0"),
        ({"dqn_keep_epochs": 0}, "dqn_keep_epochs must be > 0"),
        ({"dqn_max_grad_norm": -1.0}, "dqn_max_grad_norm must be >= 0"),
    ],
)
def test_bad_arm_kuka_options_are_named(overrides: dict, message: str) -> None:
    from whsim.experiments.arm_kuka import ArmKukaConfig, train_dqn

    with pytest.raises(ValueError, match=message):
        train_dqn(ArmKukaConfig(**overrides))
