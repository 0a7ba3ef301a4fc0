"""Tests of policies.learning.goal: DQN + HER on BitFlip, issue 4's learning bar.

Seed 000 (Extensions: HER on bit flipping) replays the bit-flipping result of
Andrychowicz et al. 2017 (Hindsight Experience Replay, section 3.1, Figure
1): plain DQN fails on n-bit flipping because a random walk almost never
hits the goal, while DQN with HER (strategy "future", k = 4) solves it. The
CI bar (issue 4): with n = 10, seed 0 and 5,000 env steps, DQN + HER reaches
a greedy success rate >= 0.90 over 100 evaluation episodes, and plain DQN
with the same config stays below 0.10.

Evaluation protocol: :func:`evaluate_goal` on a fresh ``BitFlipEnv(10)``,
100 greedy episodes, episode ``k`` reset with seed ``10_000 + k`` (disjoint
from the training seed). Single-threaded torch, so the run is reproducible.
"""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")
gym = pytest.importorskip("gymnasium")

from policies.learning.dqn import DQNAgent, DQNConfig  # noqa: E402
from policies.learning.goal import evaluate_goal, train_goal_dqn  # noqa: E402
from policies.learning.her import HerRelabeler  # noqa: E402
from whsim.envs.bitflip import BitFlipEnv  # noqa: E402

N_BITS = 10
BUDGET = 5_000
SEED = 0
EVAL_EPISODES = 100
EVAL_SEED = 10_000


@pytest.fixture(autouse=True)
def _one_thread():
    # Single-threaded torch: identical floating-point reductions run to run.
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def _config(**overrides) -> DQNConfig:
    """The shared config of the HER and no-HER runs (only HER differs)."""
    base = dict(
        hidden=(256,),
        lr=1e-3,
        gamma=0.98,
        batch_size=128,
        buffer_size=50_000,
        learning_starts=200,
        train_freq=1,
        gradient_steps=1,
        tau=0.05,
        double=True,
        eps_start=0.3,
        eps_end=0.05,
        eps_fraction=0.5,
        seed=SEED,
    )
    base.update(overrides)
    return DQNConfig(**base)


def _relabeler(env: BitFlipEnv, seed: int = SEED, k: int = 4) -> HerRelabeler:
    return HerRelabeler(
        env.compute_reward,
        "future",
        k,
        rng=np.random.default_rng(seed),
        terminal_fn=lambda ag, g, info: env.compute_reward(ag, g, info) == 0,
    )


def _run(use_her: bool, budget: int = BUDGET, **overrides) -> tuple[DQNAgent, list[dict]]:
    env = BitFlipEnv(N_BITS)
    agent = DQNAgent(2 * N_BITS, N_BITS, _config(**overrides))
    her = _relabeler(env) if use_her else None
    episodes = train_goal_dqn(env, agent, budget, her, seed=SEED)
    return agent, episodes


@pytest.mark.slow
def test_her_dqn_solves_bitflip_10_and_plain_dqn_does_not():
    her_agent, her_eps = _run(use_her=True)
    plain_agent, plain_eps = _run(use_her=False)
    assert her_eps[-1]["step"] == BUDGET and plain_eps[-1]["step"] == BUDGET
    her_rate = evaluate_goal(her_agent, BitFlipEnv(N_BITS), EVAL_EPISODES, EVAL_SEED)
    plain_rate = evaluate_goal(plain_agent, BitFlipEnv(N_BITS), EVAL_EPISODES, EVAL_SEED)
    assert her_rate >= 0.90, f"DQN+HER greedy success {her_rate:.2f} < 0.90"
    assert plain_rate < 0.10, f"plain DQN greedy success {plain_rate:.2f} >= 0.10"


def test_her_stores_original_plus_k_relabels_per_step():
    env = BitFlipEnv(N_BITS)
    agent = DQNAgent(2 * N_BITS, N_BITS, _config(learning_starts=10_000))
    episodes = train_goal_dqn(env, agent, 60, _relabeler(env, k=4), seed=SEED)
    assert all(e["stored"] == 5 * e["length"] for e in episodes)
    assert len(agent.buffer) == 5 * 60
    assert agent.num_updates == 0  # learning_starts not reached: no gradient step


def test_relabelled_successes_are_terminal_and_rewarded():
    env = BitFlipEnv(N_BITS)
    agent = DQNAgent(2 * N_BITS, N_BITS, _config(learning_starts=10_000))
    train_goal_dqn(env, agent, 100, _relabeler(env), seed=SEED)
    batch = agent.buffer.sample(len(agent.buffer))
    state, goal = batch.next_obs[:, :N_BITS], batch.next_obs[:, N_BITS:]
    reached = np.all(state == goal, axis=1)
    assert reached.any()
    np.testing.assert_array_equal(batch.terminated, reached)
    np.testing.assert_array_equal(batch.rewards, np.where(reached, 0.0, -1.0))


@pytest.mark.slow
def test_same_seed_same_curve_and_parameters():
    a, eps_a = _run(use_her=True, budget=400)
    b, eps_b = _run(use_her=True, budget=400)
    assert [e["return"] for e in eps_a] == [e["return"] for e in eps_b]
    assert a.num_updates == b.num_updates > 0
    for pa, pb in zip(a.online.parameters(), b.online.parameters(), strict=True):
        assert torch.equal(pa, pb)


def test_evaluate_goal_is_a_fixed_protocol():
    agent = DQNAgent(2 * N_BITS, N_BITS, _config())
    env = BitFlipEnv(N_BITS)
    first = evaluate_goal(agent, env, 20, EVAL_SEED)
    assert 0.0 <= first <= 1.0
    assert evaluate_goal(agent, env, 20, EVAL_SEED) == first
    with pytest.raises(ValueError, match="n_episodes"):
        evaluate_goal(agent, env, 0, EVAL_SEED)


def test_mismatched_env_is_refused():
    agent = DQNAgent(2 * 5, 5, _config())
    with pytest.raises(ValueError, match="built for"):
        train_goal_dqn(BitFlipEnv(N_BITS), agent, 10, None, seed=SEED)
    with pytest.raises(TypeError, match="goal Dict"):
        train_goal_dqn(gym.make("CartPole-v1"), DQNAgent(4, 2, _config()), 10, None, seed=SEED)
