"""Episodic REINFORCE (seed 002 Algorithm 1): returns, the update, seeding, files, learning."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")
gym = pytest.importorskip("gymnasium")

from gymnasium import spaces  # noqa: E402

from policies.learning.reinforce import (  # noqa: E402
    FORMAT,
    FORMAT_VERSION,
    ReinforceAgent,
    ReinforceConfig,
    Trajectory,
    discounted_returns,
)
from whsim.errors import ModelFileError  # noqa: E402


class Corridor(gym.Env):
    """1-D corridor: start at cell 0, goal at cell ``length - 1``.

    Actions 0 = left (blocked at cell 0), 1 = right. Observation: one-hot
    position. Reward -1 per step; the episode terminates at the goal with
    ``info["is_success"] = True`` and is truncated after ``limit`` steps.
    """

    def __init__(self, length: int = 4, limit: int = 10):
        self.length, self.limit = length, limit
        self.observation_space = spaces.Box(0.0, 1.0, (length,), np.float32)
        self.action_space = spaces.Discrete(2)

    def _obs(self) -> np.ndarray:
        x = np.zeros(self.length, np.float32)
        x[self.pos] = 1.0
        return x

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.pos, self.t = 0, 0
        return self._obs(), {}

    def step(self, action):
        self.pos = max(0, self.pos - 1) if action == 0 else self.pos + 1
        self.t += 1
        done = self.pos == self.length - 1
        return self._obs(), -1.0, done, self.t >= self.limit and not done, {"is_success": done}


def _traj(obs, actions, rewards) -> Trajectory:
    return Trajectory(
        observations=np.asarray(obs, np.float32),
        actions=np.asarray(actions, np.int64),
        rewards=np.asarray(rewards, np.float64),
    )


def _linear_agent(baseline=None, normalize=False, lr=1e-3) -> ReinforceAgent:
    """obs_dim 2, 3 actions, a linear policy with fixed weights."""
    cfg = ReinforceConfig(hidden_sizes=(), lr=lr, baseline=baseline, normalize_returns=normalize)
    agent = ReinforceAgent(2, 3, cfg)
    layer = agent.policy.net[0]
    with torch.no_grad():
        layer.weight.copy_(torch.tensor([[0.5, -1.0], [0.2, 0.3], [-0.4, 0.8]]))
        layer.bias.copy_(torch.tensor([0.1, 0.0, -0.2]))
    if agent.value is not None:
        with torch.no_grad():
            agent.value.net[0].weight.copy_(torch.tensor([[1.5, -0.5]]))
            agent.value.net[0].bias.copy_(torch.tensor([0.25]))
    return agent


W = np.array([[0.5, -1.0], [0.2, 0.3], [-0.4, 0.8]])
B = np.array([0.1, 0.0, -0.2])
BATCH = [
    ([[1.0, 0.0], [0.5, 2.0], [-1.0, 1.0]], [0, 2, 1], [1.0, -2.0, 3.0]),
    ([[0.0, 1.0], [2.0, -1.0]], [1, 1], [0.5, 4.0]),
]


def _log_pi(obs, actions) -> np.ndarray:
    logits = np.asarray(obs) @ W.T + B
    logp = logits - np.log(np.exp(logits).sum(axis=1, keepdims=True))
    return logp[np.arange(len(actions)), actions]


# -- discounted returns --------------------------------------------------------


@pytest.mark.parametrize(
    ("gamma", "expected"),
    [
        (0.3, [1 + 0.3 * 2 + 0.09 * 3, 2 + 0.3 * 3, 3.0]),  # 1.87, 2.9, 3
        (0.9, [1 + 0.9 * 2 + 0.81 * 3, 2 + 0.9 * 3, 3.0]),  # 5.23, 4.7, 3
        (0.0, [1.0, 2.0, 3.0]),
        (1.0, [6.0, 5.0, 3.0]),
    ],
)
def test_discounted_returns_hand_examples(gamma, expected):
    np.testing.assert_allclose(discounted_returns([1.0, 2.0, 3.0], gamma), expected, rtol=1e-12)


def test_discounted_returns_edge_cases():
    assert discounted_returns([], 0.9).shape == (0,)
    np.testing.assert_allclose(discounted_returns([0, 0, 10], 0.3), [0.9, 3.0, 10.0])
    with pytest.raises(ValueError, match="gamma"):
        discounted_returns([1.0], 1.5)


# -- the update ----------------------------------------------------------------


@pytest.mark.parametrize("baseline", [None, "mean", "value"])
def test_update_loss_matches_hand_computation(baseline):
    gamma = 0.9
    agent = _linear_agent(baseline=baseline)
    agent.config = ReinforceConfig(
        hidden_sizes=(), lr=1e-3, gamma=gamma, baseline=baseline, normalize_returns=False
    )
    returns = [discounted_returns(r, gamma) for _, _, r in BATCH]
    flat = np.concatenate(returns)
    total = 0.0
    for (obs, actions, _), g in zip(BATCH, returns, strict=True):
        if baseline == "mean":
            b = flat.mean()
        elif baseline == "value":
            b = np.asarray(obs) @ np.array([1.5, -0.5]) + 0.25
        else:
            b = 0.0
        total += np.sum((g - b) * _log_pi(obs, actions))
    expected = -total / len(BATCH)
    stats = agent.update([_traj(*t) for t in BATCH])
    assert stats["loss"] == pytest.approx(expected, rel=1e-5)
    assert stats["mean_return"] == pytest.approx(np.mean([2.0, 4.5]))
    assert stats["steps"] == 5
    assert math.isnan(stats["value_loss"]) == (baseline != "value")


def test_mean_baseline_subtracts_batch_mean():
    agent = _linear_agent(baseline="mean")
    trajs = [_traj(*t) for t in BATCH]
    g = np.concatenate([discounted_returns(t.rewards, agent.config.gamma) for t in trajs])
    np.testing.assert_allclose(agent.advantages(trajs), g - g.mean())
    assert agent.advantages(trajs).mean() == pytest.approx(0.0, abs=1e-12)


def test_normalized_advantages_have_unit_scale():
    agent = _linear_agent(baseline=None, normalize=True)
    adv = agent.advantages([_traj(*t) for t in BATCH])
    assert adv.mean() == pytest.approx(0.0, abs=1e-12)
    assert adv.std() == pytest.approx(1.0)


@pytest.mark.parametrize(("reward", "sign"), [(1.0, 1), (-1.0, -1)])
def test_gradient_ascent_moves_log_prob_with_return(reward, sign):
    agent = _linear_agent(lr=1e-3)
    obs, action = np.array([1.0, 0.5], np.float32), 2
    before = np.log(agent.action_distribution(obs)[action])
    agent.update([_traj([obs], [action], [reward])])
    after = np.log(agent.action_distribution(obs)[action])
    assert sign * (after - before) > 0


@pytest.mark.slow
def test_act_samples_and_reports_log_prob():
    agent = _linear_agent()
    obs = np.array([0.3, -0.7], np.float32)
    probs = agent.action_distribution(obs)
    assert probs.shape == (3,) and probs.sum() == pytest.approx(1.0)
    counts = np.zeros(3)
    for _ in range(3000):
        action, logp = agent.act(obs)
        assert logp == pytest.approx(np.log(probs[action]), rel=1e-6)
        counts[action] += 1
    np.testing.assert_allclose(counts / counts.sum(), probs, atol=0.03)
    assert agent.greedy(obs) == int(np.argmax(probs))
    with pytest.raises(ValueError, match="obs_dim=2"):
        agent.act(np.zeros(3))


def test_config_rejects_bad_values():
    with pytest.raises(ValueError, match="baseline"):
        ReinforceConfig(baseline="median")
    with pytest.raises(ValueError, match="gamma"):
        ReinforceConfig(gamma=-0.1)
    with pytest.raises(ValueError, match="trajectories_per_epoch"):
        ReinforceConfig(trajectories_per_epoch=0)


# -- seeding -------------------------------------------------------------------


def _short_run(seed: int, baseline="value"):
    cfg = ReinforceConfig(
        hidden_sizes=(16,), trajectories_per_epoch=3, baseline=baseline, seed=seed
    )
    agent = ReinforceAgent(4, 2, cfg)
    history = agent.train(gym.make("CartPole-v1"), epochs=3)
    return [h["mean_return"] for h in history], [p.detach().clone() for p in agent.parameters()]


@pytest.mark.slow
def test_same_seed_gives_identical_runs():
    returns_a, params_a = _short_run(7)
    returns_b, params_b = _short_run(7)
    assert returns_a == returns_b
    assert all(torch.equal(a, b) for a, b in zip(params_a, params_b, strict=True))
    returns_c, _ = _short_run(8)
    assert returns_c != returns_a


def test_agent_leaves_global_torch_rng_alone():
    state = torch.random.get_rng_state()
    ReinforceAgent(4, 2, ReinforceConfig(seed=3))
    assert torch.equal(state, torch.random.get_rng_state())


# -- training loop and log ------------------------------------------------------


def test_train_reports_success_rate_and_writes_csv(tmp_path):
    cfg = ReinforceConfig(hidden_sizes=(8,), trajectories_per_epoch=4, seed=1)
    agent = ReinforceAgent(4, 2, cfg)
    seen: list[int] = []
    history = agent.train(
        Corridor(),
        epochs=5,
        callback=lambda row: seen.append(row["epoch"]) or len(seen) < 3,
        log_path=tmp_path / "log.csv",
    )
    assert [h["epoch"] for h in history] == [1, 2, 3] == seen  # callback False stops
    for h in history:
        assert 0.0 <= h["success_rate"] <= 1.0
        assert h["min_return"] <= h["mean_return"] <= h["max_return"]
        assert h["steps_per_sec"] > 0
    with (tmp_path / "log.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 3 and float(rows[0]["mean_return"]) == history[0]["mean_return"]
    assert {"loss", "steps_per_sec", "success_rate", "entropy"} <= set(rows[0])


def test_max_steps_cuts_trajectories():
    cfg = ReinforceConfig(hidden_sizes=(8,), trajectories_per_epoch=2, max_steps=3, seed=0)
    history = ReinforceAgent(4, 2, cfg).train(Corridor(limit=50), epochs=2)
    assert all(h["mean_length"] <= 3 for h in history)


# -- model files ---------------------------------------------------------------


@pytest.mark.parametrize("baseline", [None, "value"])
def test_save_load_round_trip(tmp_path, baseline):
    cfg = ReinforceConfig(hidden_sizes=(8, 4), trajectories_per_epoch=2, baseline=baseline)
    agent = ReinforceAgent(4, 2, cfg)
    agent.train(Corridor(), epochs=2)
    path = agent.save(tmp_path / "pi.pt", schema={"obs": "corridor one-hot", "length": 4})
    loaded = ReinforceAgent.load(path)
    assert loaded.config == cfg and loaded.epoch == 2
    assert loaded.schema == {"obs": "corridor one-hot", "length": 4}
    obs = np.eye(4, dtype=np.float32)[1]
    np.testing.assert_array_equal(loaded.action_distribution(obs), agent.action_distribution(obs))
    for a, b in zip(agent.parameters(), loaded.parameters(), strict=True):
        assert torch.equal(a, b)
    data = torch.load(path, weights_only=True)
    assert data["format"] == FORMAT and data["version"] == FORMAT_VERSION


def test_load_errors(tmp_path):
    with pytest.raises(ModelFileError, match="no such"):
        ReinforceAgent.load(tmp_path / "missing.pt")
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"not a torch file")
    with pytest.raises(ModelFileError, match="not a readable"):
        ReinforceAgent.load(garbage)
    other = tmp_path / "other.pt"
    torch.save({"format": "whsim.dqn", "version": 1}, other)
    with pytest.raises(ModelFileError, match=r"expected 'whsim\.reinforce'"):
        ReinforceAgent.load(other)

    agent = ReinforceAgent(4, 2, ReinforceConfig(hidden_sizes=(8,)))
    path = agent.save(tmp_path / "pi.pt")
    data = torch.load(path, weights_only=True)
    torch.save({**data, "version": FORMAT_VERSION + 1}, tmp_path / "future.pt")
    with pytest.raises(ModelFileError, match="version"):
        ReinforceAgent.load(tmp_path / "future.pt")
    torch.save({**data, "obs_dim": 5}, tmp_path / "mismatch.pt")
    with pytest.raises(ModelFileError, match="incompatible"):
        ReinforceAgent.load(tmp_path / "mismatch.pt")
    # weights_only=True refuses pickled objects: no code runs from a model file.
    torch.save({**data, "config": ReinforceConfig()}, tmp_path / "pickled.pt")
    with pytest.raises(ModelFileError, match="not a readable"):
        ReinforceAgent.load(tmp_path / "pickled.pt")


# -- learning ------------------------------------------------------------------


def _greedy_eval(agent: ReinforceAgent, env, episodes: int = 10) -> float:
    totals = []
    for i in range(episodes):
        obs, _ = env.reset(seed=10_000 + i)
        total, done = 0.0, False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(agent.greedy(obs))
            total += float(reward)
            done = terminated or truncated
        totals.append(total)
    return float(np.mean(totals))


@pytest.mark.slow
def test_reinforce_learns_cartpole():
    """Greedy mean >= 195 over 10 fixed episodes of CartPole-v1 within 40 epochs x 10.

    Training stops early once an epoch's sampled trajectories average >= 195;
    the bar (the issue's CartPole bar) is then checked on the greedy policy
    over reset seeds training never used. Seeds 0-5 all stop within 19-36
    epochs (13-23k env steps, about 1-2 s on one CPU thread) with greedy
    means of 468-500.
    """
    torch.set_num_threads(1)
    env = gym.make("CartPole-v1")
    cfg = ReinforceConfig(
        hidden_sizes=(32,),
        lr=1e-2,
        gamma=0.99,
        trajectories_per_epoch=10,
        baseline="value",
        normalize_returns=True,
        max_steps=500,
        seed=0,
    )
    agent = ReinforceAgent(4, 2, cfg)
    untrained = _greedy_eval(agent, env)
    history = agent.train(env, epochs=40, callback=lambda row: row["mean_return"] < 195)
    score = _greedy_eval(agent, env)
    assert untrained < 100
    assert score >= 195, f"greedy mean {score} after {len(history)} epochs"
