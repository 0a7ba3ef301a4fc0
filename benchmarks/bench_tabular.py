"""Benchmark: tabular Q-learning on GridNav (seed 001's maze and sensor states).

Prints env steps per second for the env alone (random actions) and with
dense and sparse Q-learning, and the wall time of one ``nav-sensor-q``-sized
run (one learner, ``--episodes`` episodes). Figures, not assertions.

Run: ``python benchmarks/bench_tabular.py [--steps N] [--episodes N]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from whsim.experiments.navlab import make_env, make_learner, run_tabular


def env_alone(steps: int) -> float:
    env = make_env(max_steps=1000)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = rng.integers(4, size=steps)
    t0 = time.perf_counter()
    for a in actions:
        _, _, terminated, truncated, _ = env.step(int(a))
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - t0)


def with_learning(steps: int, sparse: bool) -> float:
    env = make_env(max_steps=1000)
    obs, _ = env.reset(seed=0)
    learner = make_learner(
        sparse=sparse,
        n_actions=4,
        alpha=0.1,
        gamma=0.9,
        epsilon=0.01,
        rng=np.random.default_rng(0),
    )
    t0 = time.perf_counter()
    for _ in range(steps):
        a = learner.act(obs)
        nxt, r, terminated, truncated, _ = env.step(a)
        learner.update(obs, a, r, nxt, terminated, truncated)
        obs = env.reset()[0] if terminated or truncated else nxt
    return steps / (time.perf_counter() - t0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=50_000)
    parser.add_argument("--episodes", type=int, default=300)
    args = parser.parse_args()
    print(f"GridNav sensor env alone:     {env_alone(args.steps):>9,.0f} steps/s")
    print(f"  + dense Q-learning:         {with_learning(args.steps, False):>9,.0f} steps/s")
    print(f"  + sparse Q-learning:        {with_learning(args.steps, True):>9,.0f} steps/s")
    curves = run_tabular(
        lambda: make_env(max_steps=1000),
        lambda rng: make_learner(
            sparse=True, n_actions=4, alpha=0.1, gamma=0.9, epsilon=0.01, rng=rng
        ),
        runs=1,
        episodes=args.episodes,
        seed=1,
    )
    total = int(curves.steps.sum())
    print(
        f"one sparse-Q run, {args.episodes} episodes: {total:,} steps in {curves.seconds:.2f} s "
        f"({total / curves.seconds:,.0f} steps/s)"
    )


if __name__ == "__main__":
    main()
