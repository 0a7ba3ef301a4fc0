"""Benchmark: our DQN against Stable-Baselines3 DQN on CartPole-v1, same budget.

Both learners get the hyperparameters of ``tests/test_dqn.py``'s CartPole
test (64x64 ReLU MLP, Adam lr 1e-3, gamma 0.99, batch 64, buffer 50k,
learning_starts 1000, train_freq 1, 1 gradient step, hard target copy every
500 steps, Huber loss, grad-norm clip 10, epsilon 1.0 -> 0.05 over the first
10% of the budget) and the same evaluation protocol: at the first episode end
at or after every ``--eval-every`` env steps, the greedy mean return over 10
episodes reset with seeds 1000..1009 on a separate env. The wall clock is
paused during evaluation, so steps/s and times measure training only. The
whole budget is always run (no early stop at the bar). Figures, not
assertions.

Run: ``python benchmarks/bench_learning.py [--steps N] [--seed S]
[--eval-every N] [--bar R]`` (needs the ``learn`` extra and stable-baselines3).
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass, field, replace

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import DQN
from stable_baselines3.common.callbacks import BaseCallback

from policies.learning.dqn import CARTPOLE_CONFIG, DQNAgent, evaluate

ENV_ID = "CartPole-v1"
EVAL_EPISODES = 10
EVAL_SEED = 1_000


@dataclass
class Tracker:
    """Evaluation bookkeeping shared by both runs; time excludes evaluation."""

    eval_every: int
    bar: float
    start: float = 0.0
    eval_time: float = 0.0
    next_eval: int = 0
    evals: list[tuple[int, float]] = field(default_factory=list)
    bar_step: int | None = None
    bar_time: float | None = None

    def begin(self) -> None:
        self.next_eval = self.eval_every
        self.eval_time = 0.0
        self.start = time.perf_counter()

    def train_time(self, now: float | None = None) -> float:
        now = time.perf_counter() if now is None else now
        return now - self.start - self.eval_time

    def maybe_eval(self, step: int, run_eval) -> None:
        """Evaluate at an episode end once ``step`` passed the next multiple."""
        if step < self.next_eval:
            return
        self.next_eval += self.eval_every
        t0 = time.perf_counter()
        elapsed = self.train_time(t0)
        mean = float(np.mean(run_eval()))
        self.evals.append((step, mean))
        if mean >= self.bar and self.bar_step is None:
            self.bar_step, self.bar_time = step, elapsed
        self.eval_time += time.perf_counter() - t0


def sb3_evaluate(model: DQN, env: gym.Env) -> list[float]:
    """The greedy protocol of ``policies.learning.dqn.evaluate`` via ``model.predict``."""
    returns = []
    for k in range(EVAL_EPISODES):
        obs, _ = env.reset(seed=EVAL_SEED + k)
        total, done = 0.0, False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, terminated, truncated, _ = env.step(int(action))
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
    return returns


class EvalCallback(BaseCallback):
    """Runs the shared protocol at SB3 episode ends; time spent here is excluded."""

    def __init__(self, tracker: Tracker, eval_env: gym.Env) -> None:
        super().__init__()
        self.tracker = tracker
        self.eval_env = eval_env

    def _on_step(self) -> bool:
        if bool(self.locals["dones"][0]):
            self.tracker.maybe_eval(
                self.num_timesteps, lambda: sb3_evaluate(self.model, self.eval_env)
            )
        return True


def run_ours(steps: int, seed: int, tracker: Tracker) -> tuple[float, int]:
    config = replace(CARTPOLE_CONFIG, seed=seed)
    env, eval_env = gym.make(ENV_ID), gym.make(ENV_ID)
    agent = DQNAgent(4, 2, config)

    def check(agent: DQNAgent, episode: dict) -> bool:
        tracker.maybe_eval(
            episode["step"], lambda: evaluate(agent, eval_env, EVAL_EPISODES, seed=EVAL_SEED)
        )
        return True

    tracker.begin()
    agent.train(env, steps, callback=check)
    return tracker.train_time(), agent.num_steps


def run_sb3(steps: int, seed: int, tracker: Tracker) -> tuple[float, int]:
    env, eval_env = gym.make(ENV_ID), gym.make(ENV_ID)
    model = DQN(
        "MlpPolicy",
        env,
        learning_rate=1e-3,
        buffer_size=50_000,
        learning_starts=1_000,
        batch_size=64,
        tau=1.0,
        gamma=0.99,
        train_freq=1,
        gradient_steps=1,
        target_update_interval=500,
        exploration_fraction=0.1,
        exploration_initial_eps=1.0,
        exploration_final_eps=0.05,
        max_grad_norm=10.0,
        policy_kwargs={"net_arch": [64, 64]},
        seed=seed,
        device="cpu",
        verbose=0,
    )
    tracker.begin()
    model.learn(total_timesteps=steps, callback=EvalCallback(tracker, eval_env))
    return tracker.train_time(), int(model.num_timesteps)


def env_alone(steps: int, seed: int) -> float:
    """Random-action CartPole-v1 steps per second (the env's own cost)."""
    env = gym.make(ENV_ID)
    env.action_space.seed(seed)
    env.reset(seed=seed)
    start = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=30_000, help="env-step budget per learner")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--eval-every", type=int, default=2_000)
    parser.add_argument("--bar", type=float, default=195.0, help="greedy mean return to reach")
    args = parser.parse_args()
    torch.set_num_threads(1)

    print(
        f"{ENV_ID}, budget {args.steps} env steps, seed {args.seed}, greedy mean of "
        f"{EVAL_EPISODES} episodes (reset seeds {EVAL_SEED}..{EVAL_SEED + EVAL_EPISODES - 1}) "
        f"every {args.eval_every} steps, bar {args.bar:g}; torch threads 1"
    )
    print(f"env alone (random actions): {env_alone(20_000, args.seed):,.0f} steps/s")
    print()

    rows = []
    for name, runner in (("whsim DQNAgent", run_ours), ("SB3 DQN", run_sb3)):
        tracker = Tracker(args.eval_every, args.bar)
        wall, done_steps = runner(args.steps, args.seed, tracker)
        rows.append((name, tracker, wall, done_steps))

    header = (
        f"{'implementation':<16} {'steps/s':>9} {'steps to bar':>13} {'time to bar':>12} "
        f"{'best mean':>10} {'train wall':>11}"
    )
    print(header)
    print("-" * len(header))
    for name, tracker, wall, done_steps in rows:
        best = max((m for _, m in tracker.evals), default=float("nan"))
        if tracker.bar_step is None:
            steps_bar, time_bar = "not reached", "not reached"
        else:
            steps_bar, time_bar = f"{tracker.bar_step}", f"{tracker.bar_time:.1f} s"
        print(
            f"{name:<16} {done_steps / wall:>9,.0f} {steps_bar:>13} {time_bar:>12} "
            f"{best:>10.1f} {wall:>9.1f} s"
        )
    print()
    for name, tracker, _, _ in rows:
        curve = ", ".join(f"{s}:{m:.0f}" for s, m in tracker.evals)
        print(f"{name} evaluations (step:mean): {curve}")


if __name__ == "__main__":
    main()
