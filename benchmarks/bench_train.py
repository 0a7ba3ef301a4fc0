"""Benchmark: super-agent training speed on ``whsim/Dispatch-v0`` (issues 5 and 14).

Prints, in one run and on the same env (``seed-replica``, method ``m4``: the
joint 25-action output, which Stable-Baselines3's DQN can also train):

* env steps per second alone (random actions; flat and grid observations);
* env steps per second with learning, for our super-agent (``SUPERAGENT_CONFIG``:
  256x256 MLP, batch 64, one gradient step every 4 env steps, Double DQN) and
  for Stable-Baselines3's DQN with the same network, batch, train frequency
  and target interval;
* the implied wall time of 1M training steps (issue 5: under 30 minutes;
  issue 14: method m1 in 10 minutes, about 1,700 steps/s with learning).

The learning rates are measured after ``learning_starts`` (so they include
gradient steps). Figures, not assertions.

``--checkpoint`` also times ``whsim train``'s checkpoint with the replay buffer
full (100,000 slots): the whole buffer inline in ``checkpoint.pt`` (as before
the chunk files) against the chunk files rewritten after one
``--checkpoint-every`` interval (10,000 new transitions).

Run: ``python benchmarks/bench_train.py [--steps N] [--method m1..m5] [--checkpoint]``.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np
import torch

from policies.learning.branching import SUPERAGENT_CONFIG, SuperAgent
from whsim.envs.dispatch import DispatchEnv

SCENARIO = "seed-replica"
EPISODE = 1_000
WARMUP = 1_000


def env_alone(obs: str, steps: int, method: str) -> float:
    env = DispatchEnv(SCENARIO, method, episode_steps=EPISODE, obs=obs)
    env.reset(seed=0)
    env.action_space.seed(0)
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - t0)


def ours(steps: int, method: str) -> float:
    env = DispatchEnv(SCENARIO, method, episode_steps=EPISODE)
    heads = [5] * env.n_robots if method != "m4" else [5**env.n_robots]
    config = replace(SUPERAGENT_CONFIG, learning_starts=WARMUP)
    agent = SuperAgent(env.observation_space.shape, heads, config, obs_schema=env.obs_schema)
    obs, _ = env.reset(seed=0)
    t0 = 0.0
    for i in range(WARMUP + steps):
        if i == WARMUP:
            t0 = time.perf_counter()
        action = agent.act(obs, 0.1)
        nxt, reward, terminated, truncated, _ = env.step(action)
        agent.observe(obs, action, reward, nxt, terminated, truncated)
        obs = nxt
        if terminated or truncated:
            obs, _ = env.reset()
    return steps / (time.perf_counter() - t0)


def sb3(steps: int) -> float:
    from stable_baselines3 import DQN
    from stable_baselines3.common.callbacks import BaseCallback

    class Clock(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.t0 = 0.0

        def _on_step(self) -> bool:
            if self.num_timesteps == WARMUP:
                self.t0 = time.perf_counter()
            return True

    env = DispatchEnv(SCENARIO, "m4", episode_steps=EPISODE)
    cfg = SUPERAGENT_CONFIG
    model = DQN(
        "MlpPolicy",
        env,
        learning_rate=cfg.lr,
        buffer_size=cfg.buffer_size,
        learning_starts=WARMUP,
        batch_size=cfg.batch_size,
        train_freq=cfg.train_freq,
        target_update_interval=cfg.target_update,
        gamma=cfg.gamma,
        policy_kwargs={"net_arch": list(cfg.hidden)},
        seed=0,
        device="cpu",
        verbose=0,
    )
    clock = Clock()
    model.learn(total_timesteps=WARMUP + steps, callback=clock)
    return steps / (time.perf_counter() - clock.t0)


def checkpoint_cost(method: str, interval: int = 10_000) -> None:
    """Seconds and MB of one checkpoint with a full buffer: inline, then chunk files."""
    import tempfile
    from pathlib import Path

    from policies.learning.replay import ReplayChunkFiles
    from whsim.atomic import atomic_write_bytes

    env = DispatchEnv(SCENARIO, method, episode_steps=EPISODE)
    heads = [5] * env.n_robots if method != "m4" else [5**env.n_robots]
    agent = SuperAgent(env.observation_space.shape, heads, SUPERAGENT_CONFIG)
    obs, _ = env.reset(seed=0)
    seen = [obs]
    for _ in range(2_000):  # real observations, recycled to fill the buffer
        obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            obs, _ = env.reset()
        seen.append(obs)
    rng = np.random.default_rng(0)

    def add(n: int) -> None:
        for i in rng.integers(0, len(seen) - 1, size=n):
            agent.buffer.add(seen[i], [0] * len(heads), 0.0, seen[i + 1], False, False)

    add(agent.buffer.capacity)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        t0 = time.perf_counter()
        data = agent.to_bytes(checkpoint=True)
        atomic_write_bytes(out / "inline.pt", data)
        inline = time.perf_counter() - t0, len(data) / 1e6
        files = ReplayChunkFiles(out / "checkpoint.replay")
        agent.to_bytes(checkpoint=True, replay_files=files)  # the first: every chunk
        files.commit()
        before = set(files.folder.iterdir())
        add(interval)
        t0 = time.perf_counter()
        data = agent.to_bytes(checkpoint=True, replay_files=files)
        atomic_write_bytes(out / "checkpoint.pt", data)
        files.commit()
        chunked = time.perf_counter() - t0
        written = len(set(files.folder.iterdir()) - before)
    print(f"checkpoint, full buffer, inline:        {inline[0]:6.2f} s ({inline[1]:.0f} MB)")
    print(
        f"checkpoint after {interval:,} steps, chunks: {chunked:6.2f} s "
        f"({written} of {-(-agent.buffer.capacity // files.chunk_slots)} chunk files rewritten)"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20_000, help="timed learning steps")
    parser.add_argument("--method", default="m4", help="method of our super-agent (m1..m5)")
    parser.add_argument("--checkpoint", action="store_true", help="also time a checkpoint")
    args = parser.parse_args()
    torch.set_num_threads(1)
    np.random.seed(0)
    print(f"whsim/Dispatch-v0 on {SCENARIO}, {EPISODE}-step episodes, torch threads 1")
    for obs in ("flat", "grid"):
        print(
            f"env alone ({obs}):                {env_alone(obs, args.steps, 'm1'):>9,.0f} steps/s"
        )
    rates = [(f"whsim SuperAgent ({args.method})", ours(args.steps, args.method))]
    rates.append(("Stable-Baselines3 DQN (m4)", sb3(args.steps)))
    for name, rate in rates:
        minutes = 1_000_000 / rate / 60
        print(f"{name + ' + learning:':<38}{rate:>9,.0f} steps/s  (1M steps: {minutes:.1f} min)")
    if args.checkpoint:
        checkpoint_cost(args.method)


if __name__ == "__main__":
    main()
