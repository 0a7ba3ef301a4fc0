"""Tests of policies.learning.dqn: targets, heads, target updates, seeding, files, learning.

The target formulas are seed 003 section III (DQN, Double DQN, Dueling DQN)
and seed 000's Objective/Update slide (``Y = R + gamma Q_target(S',
argmax_a Q_current(S', a))``). The learning test is issue 4's CI bar: a greedy
mean return >= 195 over 10 episodes of CartPole-v1 within 30,000 env steps.
"""

from __future__ import annotations

import csv
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")
gym = pytest.importorskip("gymnasium")

from policies.learning.dqn import (  # noqa: E402
    CARTPOLE_CONFIG,
    FORMAT,
    FORMAT_VERSION,
    DQNAgent,
    DQNConfig,
    QNetwork,
    evaluate,
)
from policies.learning.replay import Batch  # noqa: E402
from whsim.envs.bitflip import BitFlipEnv  # noqa: E402
from whsim.errors import ModelFileError  # noqa: E402


@pytest.fixture(autouse=True)
def _one_thread():
    # Single-threaded torch: identical floating-point reductions run to run.
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


class _FixedQ(torch.nn.Module):
    """A Q "network" that returns the same row of Q-values for every input."""

    def __init__(self, row: list[float]) -> None:
        super().__init__()
        self.row = torch.tensor(row, dtype=torch.float32)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.row.expand(obs.shape[0], -1)


def _batch(rewards, terminated, truncated) -> Batch:
    b = len(rewards)
    return Batch(
        obs=np.zeros((b, 1), np.float32),
        actions=np.zeros(b, np.int64),
        rewards=np.asarray(rewards, np.float32),
        next_obs=np.zeros((b, 1), np.float32),
        terminated=np.asarray(terminated, bool),
        truncated=np.asarray(truncated, bool),
        indices=np.arange(b),
        weights=np.ones(b, np.float32),
    )


def _agent_with_fixed_q(double: bool, online: list[float], target: list[float]) -> DQNAgent:
    agent = DQNAgent(1, len(online), DQNConfig(gamma=0.5, double=double, hidden=(4,)))
    agent.online = _FixedQ(online)
    agent.target = _FixedQ(target)
    return agent


# Online argmax is action 1 (5.0); the target's own argmax is action 0 (4.0).
ONLINE = [1.0, 5.0, 2.0]
TARGET = [4.0, 0.0, 3.0]


def test_plain_target_is_max_of_target_network():
    agent = _agent_with_fixed_q(False, ONLINE, TARGET)
    y = agent.td_target(_batch([1.0], [False], [False]))
    assert y.tolist() == [1.0 + 0.5 * 4.0]


def test_double_target_evaluates_the_online_argmax_with_the_target_network():
    agent = _agent_with_fixed_q(True, ONLINE, TARGET)
    y = agent.td_target(_batch([1.0], [False], [False]))
    # a* = argmax Q_online = 1; Q_target(s', 1) = 0.
    assert y.tolist() == [1.0 + 0.5 * 0.0]


@pytest.mark.parametrize("double", [False, True])
def test_no_bootstrap_on_termination_bootstrap_on_truncation(double):
    agent = _agent_with_fixed_q(double, ONLINE, TARGET)
    bootstrap = 0.5 * (0.0 if double else 4.0)
    y = agent.td_target(
        _batch([1.0, 2.0, 3.0, -1.0], [True, False, False, True], [False, True, False, True])
    )
    assert y.tolist() == [1.0, 2.0 + bootstrap, 3.0 + bootstrap, -1.0]


def test_dueling_head_is_value_plus_mean_subtracted_advantage():
    net = QNetwork(3, 4, (8,), dueling=True)
    x = torch.randn(5, 3, generator=torch.Generator().manual_seed(0))
    z = net.body(x)
    v, a = net.value(z), net.advantage(z)
    q = net(x)
    torch.testing.assert_close(q, v + a - a.mean(dim=1, keepdim=True))
    torch.testing.assert_close(q.mean(dim=1, keepdim=True), v)


def test_dueling_head_with_hand_set_weights():
    net = QNetwork(2, 3, (2,), dueling=True)
    with torch.no_grad():
        net.value.weight.zero_()
        net.value.bias.fill_(2.0)
        net.advantage.weight.zero_()
        net.advantage.bias.copy_(torch.tensor([1.0, 2.0, 6.0]))
    q = net(torch.ones(1, 2))
    # V + A - mean(A) = 2 + [1, 2, 6] - 3.
    assert q.tolist() == [[0.0, 1.0, 5.0]]


def _perturb(net: torch.nn.Module) -> None:
    with torch.no_grad():
        for p in net.parameters():
            p.add_(1.0)


def _params(net: torch.nn.Module) -> list[torch.Tensor]:
    return [p.detach().clone() for p in net.parameters()]


def _observe_dummy(agent: DQNAgent) -> None:
    zero = np.zeros(agent.obs_dim, np.float32)
    agent.observe(zero, 0, 0.0, zero, False, False)


def test_hard_copy_every_m_steps():
    # learning_starts beyond the test: only the copy can change the target.
    agent = DQNAgent(3, 2, DQNConfig(target_update=3, learning_starts=10**6, hidden=(4,)))
    _perturb(agent.online)
    old = _params(agent.target)
    for _ in range(2):
        _observe_dummy(agent)
        assert all(torch.equal(a, b) for a, b in zip(_params(agent.target), old, strict=True))
    _observe_dummy(agent)
    online = _params(agent.online)
    assert all(torch.equal(a, b) for a, b in zip(_params(agent.target), online, strict=True))
    assert not torch.equal(online[0], old[0])


def test_soft_update_with_tau():
    tau = 0.25
    agent = DQNAgent(3, 2, DQNConfig(tau=tau, learning_starts=10**6, hidden=(4,)))
    _perturb(agent.online)
    old, online = _params(agent.target), _params(agent.online)
    _observe_dummy(agent)
    for got, t_old, p in zip(_params(agent.target), old, online, strict=True):
        assert torch.equal(got, t_old * (1.0 - tau) + p * tau)
        assert not torch.equal(got, p)


def _short_run(seed: int, **overrides):
    cfg = DQNConfig(seed=seed, learning_starts=100, target_update=50, hidden=(16, 16), **overrides)
    env = gym.make("CartPole-v1")
    agent = DQNAgent(4, 2, cfg)
    episodes = agent.train(env, 1_200)
    return [e["return"] for e in episodes], _params(agent.online)


@pytest.mark.slow
@pytest.mark.parametrize(
    "overrides", [{}, {"double": True, "dueling": True, "prioritized": True, "tau": 0.01}]
)
def test_same_seed_same_learning_curve_and_parameters(overrides):
    returns_a, params_a = _short_run(7, **overrides)
    returns_b, params_b = _short_run(7, **overrides)
    assert returns_a == returns_b
    assert all(torch.equal(a, b) for a, b in zip(params_a, params_b, strict=True))
    returns_c, params_c = _short_run(8, **overrides)
    assert returns_c != returns_a or not torch.equal(params_c[0], params_a[0])


@pytest.mark.slow
def test_train_logs_episodes_and_steps_to_csv_with_success(tmp_path):
    env = BitFlipEnv(4)
    agent = DQNAgent(8, 4, DQNConfig(learning_starts=32, batch_size=16, hidden=(16,)))
    log = tmp_path / "dqn.csv"
    episodes = agent.train(env, 300, log_path=log, log_every=100)
    assert episodes and all(isinstance(e["success"], bool) for e in episodes)
    with log.open() as f:
        rows = list(csv.DictReader(f))
    kinds = [r["kind"] for r in rows]
    assert kinds.count("episode") == len(episodes)
    assert kinds.count("step") == 3
    last = episodes[-1]
    assert np.isfinite(last["td_loss"]) and np.isfinite(last["mean_q"])
    assert last["steps_per_sec"] > 0


def test_train_rejects_a_mismatched_env():
    with pytest.raises(ValueError, match="obs_dim"):
        DQNAgent(3, 2).train(gym.make("CartPole-v1"), 10)


def test_save_load_round_trip(tmp_path):
    agent = DQNAgent(4, 2, DQNConfig(dueling=True, double=True, seed=3, hidden=(8, 8)))
    _perturb(agent.online)
    path = tmp_path / "dqn.pt"
    agent.save(path, obs_schema={"env": "CartPole-v1"})
    back = DQNAgent.load(path, obs_dim=4, n_actions=2)
    assert back.config == agent.config
    assert back.obs_schema == {"env": "CartPole-v1"}
    obs = np.array([0.1, -0.2, 0.3, 0.0], np.float32)
    assert np.array_equal(back.q_values(obs), agent.q_values(obs))
    for a, b in zip(_params(back.target), _params(agent.target), strict=True):
        assert torch.equal(a, b)


def test_load_missing_file(tmp_path):
    with pytest.raises(ModelFileError, match="not found"):
        DQNAgent.load(tmp_path / "nope.pt")


def test_load_corrupt_file(tmp_path):
    path = tmp_path / "bad.pt"
    path.write_bytes(b"this is not a torch file")
    with pytest.raises(ModelFileError, match="not a readable"):
        DQNAgent.load(path)


class _Payload:
    """An arbitrary object: weights_only loading must refuse to unpickle it."""


def test_load_refuses_pickled_code(tmp_path):
    path = tmp_path / "pickle.pt"
    torch.save({"format": FORMAT, "obj": _Payload()}, path)
    with pytest.raises(ModelFileError, match="not a readable"):
        DQNAgent.load(path)


def test_load_incompatible_files(tmp_path):
    agent = DQNAgent(4, 2, DQNConfig(hidden=(8,)))
    good = tmp_path / "good.pt"
    agent.save(good)
    data = torch.load(good, weights_only=True)

    wrong_format = tmp_path / "format.pt"
    torch.save({**data, "format": "other"}, wrong_format)
    with pytest.raises(ModelFileError, match="format must be"):
        DQNAgent.load(wrong_format)

    wrong_version = tmp_path / "version.pt"
    torch.save({**data, "version": FORMAT_VERSION + 1}, wrong_version)
    with pytest.raises(ModelFileError, match="version"):
        DQNAgent.load(wrong_version)

    with pytest.raises(ModelFileError, match="obs_dim"):
        DQNAgent.load(good, obs_dim=5)

    wrong_shape = tmp_path / "shape.pt"
    torch.save({**data, "config": {**data["config"], "hidden": (16,)}}, wrong_shape)
    with pytest.raises(ModelFileError, match="incompatible"):
        DQNAgent.load(wrong_shape)


def test_import_without_torch_names_the_extra():
    code = (
        "import sys; sys.modules['torch'] = None\n"
        "try:\n    import policies.learning.dqn\n"
        "except ImportError as e:\n    print(e)\n"
    )
    root = Path(__file__).resolve().parents[1]
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=root
    )
    assert "install whsim[learn]" in out.stdout


def test_config_rejects_bad_values():
    with pytest.raises(ValueError, match="tau"):
        DQNConfig(tau=0.0)
    with pytest.raises(ValueError, match="loss"):
        DQNConfig(loss="l1")


# The CI bar of issue 4 and its fixed evaluation protocol.
CARTPOLE_BUDGET = 30_000
CARTPOLE_BAR = 195.0
EVAL_EVERY = 2_000
EVAL_EPISODES = 10
EVAL_SEED = 1_000


@pytest.mark.slow
def test_dqn_solves_cartpole_within_budget():
    config = replace(CARTPOLE_CONFIG, seed=0)
    env, eval_env = gym.make("CartPole-v1"), gym.make("CartPole-v1")
    agent = DQNAgent(4, 2, config)
    evals: list[tuple[int, float]] = []
    next_eval = EVAL_EVERY

    def check(agent: DQNAgent, episode: dict) -> bool:
        nonlocal next_eval
        if episode["step"] < next_eval:
            return True
        next_eval += EVAL_EVERY
        mean = float(np.mean(evaluate(agent, eval_env, EVAL_EPISODES, seed=EVAL_SEED)))
        evals.append((episode["step"], mean))
        return mean < CARTPOLE_BAR  # stop once the bar is reached

    agent.train(env, CARTPOLE_BUDGET, callback=check)
    best = max(evals, key=lambda e: e[1])
    assert best[1] >= CARTPOLE_BAR, f"greedy evaluations (step, mean): {evals}"
    assert best[0] <= CARTPOLE_BUDGET
