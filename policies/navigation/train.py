"""Train the shipped learned navigators on GridNav and measure them.

``python -m policies.navigation.train sensor-q`` and ``... dqn`` write
``policies/navigation/models/sensor-q-aisles.npz`` and ``dqn-aisles.pt``
(or ``--out``), each with its learner config, seed, observation schema,
training settings and the greedy evaluation below.

Training setup (both learners): :class:`~whsim.envs.gridnav.GridNavEnv` on
the floor of the shipped ``aisles`` scenario (``Scenario.build_layout``, the
layout the engine drives), a random start and a random reachable goal per
episode, ``humans`` random walkers (default 2, the scenario's count), and
the ``"hospital"`` reward of seed 003 (-1 per step, -2 for a refused move,
+2 / -0.5 for a move that shortens / lengthens the Manhattan distance, a
small novelty bonus, +100 at the goal). We use it for the table too: seed
001's sparse reward (+100 / -10 / -1) makes a random-goal task learn from
the rare arrivals only, while the distance shaping gives every step a
signal that the GPS direction can explain.

* ``sensor-q`` (seed 001, section III): sparse Q-learning over the
  ``"sensor-gps"`` state (3240 states: radar bin, 4 lidar readings, GPS
  direction); epsilon decays linearly over the episodes.
  ``--obs sensor`` trains on seed 001's 405-state radar-only state instead,
  for comparison: without a direction it cannot tell where a random goal
  lies and mostly wanders.
* ``dqn`` (seed 003, section III): Double DQN on the ``"local"``
  observation (7 x 7 window, goal offset).

Evaluation (:func:`evaluate`): greedy, with the navigators' own move rule
(:func:`policies.navigation.sensor_q.choose_moves`, obstacle moves masked),
and for the table also with the navigator's default ``epsilon`` random moves,
on held-out random start-goal pairs (their own seed) with the same number of
humans; success = goal reached within ``max_steps``; ``steps_ratio`` = mean
over successes of steps taken / BFS shortest path.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from policies.learning.schedules import Linear
from policies.learning.tabular import QLearner, SparseQTable
from policies.navigation import sensor_q
from whsim.envs import features
from whsim.envs.gridnav import GridNavEnv
from whsim.layout import UNREACHABLE, Layout

__all__ = [
    "EVAL_SEED",
    "aisles_layout",
    "evaluate",
    "heldout_pairs",
    "main",
    "train_dqn",
    "train_sensor_q",
]

EVAL_SEED = 2024
"""Seed of the held-out start-goal pairs (training uses ``seed``, default 0)."""

Policy = Callable[[GridNavEnv, Any], int]


def aisles_layout() -> Layout:
    """The floor of the shipped ``aisles`` scenario, as the engine builds it."""
    from whsim.scenario import load_scenario

    return load_scenario("aisles").build_layout()


def heldout_pairs(layout: Layout, n: int, seed: int = EVAL_SEED) -> list[tuple[int, int]]:
    """``n`` random (start, goal) pairs of distinct, connected cells."""
    rng = np.random.default_rng(seed)
    pairs: list[tuple[int, int]] = []
    while len(pairs) < n:
        s, g = (int(v) for v in rng.integers(layout.n_cells, size=2))
        if s != g and layout.distance(s, g) < UNREACHABLE:
            pairs.append((s, g))
    return pairs


def evaluate(
    policy: Policy,
    layout: Layout,
    obs: str,
    pairs: Sequence[tuple[int, int]],
    humans: int = 2,
    max_steps: int = 200,
    seed: int = EVAL_SEED,
) -> dict[str, float]:
    """Greedy success rate and steps / shortest path on fixed start-goal pairs.

    Args:
        policy: ``policy(env, obs) -> action index``.
        layout: The floor.
        obs: GridNav observation mode the policy reads.
        pairs: (start, goal) cells.
        humans: Random walkers per episode.
        max_steps: Episode limit.
        seed: Pair ``k`` resets with ``seed + k`` (human placement and walks).
    """
    ok, ratios, steps_all = 0, [], []
    for k, (s, g) in enumerate(pairs):
        env = GridNavEnv(
            layout, obs=obs, reward="hospital", humans=humans, start=s, goal=g, max_steps=max_steps
        )
        o, info = env.reset(seed=seed + k)
        done, n = False, 0
        while not done:
            o, _, term, trunc, info = env.step(policy(env, o))
            n += 1
            done = term or trunc
        steps_all.append(n)
        if info["is_success"]:
            ok += 1
            ratios.append(n / max(info["shortest_path"], 1))
    return {
        "pairs": len(pairs),
        "success": ok / len(pairs),
        "steps_ratio": float(np.mean(ratios)) if ratios else float("nan"),
        "mean_steps": float(np.mean(steps_all)),
        "humans": humans,
        "max_steps": max_steps,
        "seed": seed,
    }


def _table_policy(
    q: np.ndarray, obs: str, mask_blocked: bool = True, epsilon: float = 0.0, seed: int = 0
) -> Policy:
    """The navigator's move rule on a GridNav sensor state (``epsilon``: random free moves)."""
    rng = np.random.default_rng(seed)

    def act(env: GridNavEnv, state: Any) -> int:
        prox = np.array([env.sensors_observed[1:5]])
        if epsilon > 0.0 and rng.random() < epsilon:
            free = np.flatnonzero(prox[0] > 0)
            if len(free):
                return int(free[int(rng.integers(len(free)))])
        move = sensor_q.choose_moves(q[[int(state)]], prox, mask_blocked)[0]
        return max(int(move) - 1, 0)  # Action -> GridNav index (all blocked: up, refused)

    return act


def _schema_sensor_q(obs: str, bins: Sequence[int]) -> dict[str, Any]:
    return {
        "kind": sensor_q.SCHEMA_KIND,
        "obs": obs,
        "n_states": features.N_GPS_STATES if obs == "sensor-gps" else features.N_SENSOR_STATES,
        "n_actions": len(sensor_q.ACTIONS),
        "actions": list(sensor_q.ACTIONS),
        "distance_bins": [int(b) for b in bins],
        "feature_version": features.FEATURE_VERSION,
    }


def train_sensor_q(
    out: str | Path | None = None,
    steps: int = 600_000,
    seed: int = 0,
    obs: str = "sensor-gps",
    humans: int = 2,
    max_steps: int = 200,
    eval_pairs: int = 200,
) -> dict[str, Any]:
    """Sparse Q-learning on GridNav's sensor state (seed 001); optionally save the table.

    Args:
        out: File to write (``.npz``); None trains and evaluates only.
        steps: Env-step budget.
        seed: Seeds the env and the learner.
        obs: ``"sensor-gps"`` (shipped) or ``"sensor"`` (seed 001's 405 states).
        humans: Random walkers per episode.
        max_steps: Episode limit.
        eval_pairs: Held-out pairs for :func:`evaluate`.

    Returns:
        The training record saved in the schema (settings, wall time, evaluation).
    """
    layout = aisles_layout()
    env = GridNavEnv(
        layout, obs=obs, reward="hospital", humans=humans, start="random", max_steps=max_steps
    )  # type: ignore[arg-type]
    episodes_guess = max(1, steps // 60)
    learner = QLearner(
        SparseQTable(len(sensor_q.ACTIONS)),
        alpha=0.1,
        gamma=0.95,
        epsilon=Linear(1.0, 0.05, max(1, episodes_guess // 2), clock="episode"),
        rng=seed,
    )
    start = time.perf_counter()
    state, _ = env.reset(seed=seed)
    for _ in range(int(steps)):
        action = learner.act(state)
        nxt, reward, term, trunc, _ = env.step(action)
        learner.update(state, action, reward, nxt, term, trunc)
        state = env.reset()[0] if term or trunc else nxt
    wall = time.perf_counter() - start
    q = np.zeros((env.observation_space.n, len(sensor_q.ACTIONS)))  # type: ignore[attr-defined]
    for s in learner.table.states():
        q[int(s)] = learner.table.values(s)
    pairs = heldout_pairs(layout, eval_pairs)
    result = evaluate(_table_policy(q, obs), layout, obs, pairs, humans, max_steps)
    result_eps = evaluate(
        _table_policy(q, obs, epsilon=sensor_q.DEFAULT_EPSILON),
        layout,
        obs,
        pairs,
        humans,
        max_steps,
    )
    result_eps["epsilon"] = sensor_q.DEFAULT_EPSILON
    record = {
        "learner": "sparse Q-learning (seed 001)",
        "layout": layout.name,
        "scenario": "aisles",
        "reward": "hospital",
        "humans": humans,
        "max_steps": max_steps,
        "steps": int(steps),
        "episodes": learner.episodes,
        "seed": seed,
        "states_visited": len(learner.table),
        "train_seconds": round(wall, 1),
        "command": f"python -m policies.navigation.train sensor-q --steps {steps} --seed {seed}"
        + ("" if obs == "sensor-gps" else f" --obs {obs}"),
        "eval": result,
        "eval_epsilon": result_eps,
    }
    if out is not None:
        schema = _schema_sensor_q(obs, env.distance_bins.tolist())
        schema["training"] = record
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        learner.save(out, schema=schema)
    return record


def train_dqn(
    out: str | Path | None = None,
    steps: int = 120_000,
    seed: int = 0,
    humans: int = 2,
    max_steps: int = 200,
    window: int = features.DEFAULT_WINDOW,
    eval_pairs: int = 200,
) -> dict[str, Any]:
    """Double DQN on GridNav's ``"local"`` observation (seed 003); optionally save it.

    Args:
        out: File to write; None trains and evaluates only.
        steps: Env-step budget.
        seed: Seeds torch, the agent's streams and the env.
        humans: Random walkers per episode.
        max_steps: Episode limit.
        window: Side of the local window.
        eval_pairs: Held-out pairs for :func:`evaluate`.

    Returns:
        The training record saved in the ``obs_schema``.
    """
    import torch

    from policies.learning.dqn import DQNAgent, DQNConfig
    from policies.navigation.dqn import SCHEMA_KIND, NumpyQNetwork

    torch.set_num_threads(1)
    layout = aisles_layout()
    env = GridNavEnv(
        layout,
        obs="local",
        reward="hospital",
        humans=humans,
        start="random",
        max_steps=max_steps,
        window=window,
    )
    config = DQNConfig(
        hidden=(128, 128),
        lr=5e-4,
        gamma=0.97,
        batch_size=64,
        buffer_size=100_000,
        learning_starts=2_000,
        train_freq=2,
        target_update=2_000,
        double=True,
        eps_fraction=0.3,
        eps_end=0.05,
        seed=seed,
    )
    agent = DQNAgent(env.observation_space.shape[0], len(sensor_q.ACTIONS), config)
    start = time.perf_counter()
    episodes = agent.train(env, steps)
    wall = time.perf_counter() - start
    net = NumpyQNetwork(agent.online.state_dict(), config.dueling)

    def act(env_: GridNavEnv, o: Any) -> int:
        prox = features.proximity(layout, env_.obstacles(), env_.robot_cell)
        move = sensor_q.choose_moves(net(np.asarray(o, np.float32)[None]), prox, True)[0]
        return max(int(move) - 1, 0)

    result = evaluate(act, layout, "local", heldout_pairs(layout, eval_pairs), humans, max_steps)
    assert env.local_obs is not None
    schema: dict[str, Any] = {
        "kind": SCHEMA_KIND,
        **env.local_obs.schema(),
        "n_actions": len(sensor_q.ACTIONS),
        "actions": list(sensor_q.ACTIONS),
    }
    record = {
        "learner": "Double DQN (seed 003)",
        "layout": layout.name,
        "scenario": "aisles",
        "reward": "hospital",
        "humans": humans,
        "max_steps": max_steps,
        "steps": int(steps),
        "episodes": len(episodes),
        "seed": seed,
        "train_seconds": round(wall, 1),
        "command": f"python -m policies.navigation.train dqn --steps {steps} --seed {seed}",
        "eval": result,
    }
    if out is not None:
        schema["training"] = record
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        agent.save(out, obs_schema=schema)
    return record


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: ``python -m policies.navigation.train sensor-q|dqn [options]``."""
    parser = argparse.ArgumentParser(prog="python -m policies.navigation.train")
    parser.add_argument("learner", choices=["sensor-q", "dqn"])
    parser.add_argument("--steps", type=int, default=None, help="env-step budget")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--humans", type=int, default=2)
    parser.add_argument("--obs", default="sensor-gps", choices=["sensor-gps", "sensor"])
    parser.add_argument("--eval-pairs", type=int, default=200)
    parser.add_argument("--out", default=None, help="file to write (default: the shipped one)")
    parser.add_argument("--no-save", action="store_true", help="train and evaluate only")
    args = parser.parse_args(argv)
    if args.learner == "sensor-q":
        out = None if args.no_save else (args.out or sensor_q.DEFAULT_MODEL)
        record = train_sensor_q(
            out,
            steps=args.steps or 600_000,
            seed=args.seed,
            obs=args.obs,
            humans=args.humans,
            eval_pairs=args.eval_pairs,
        )
    else:
        from policies.navigation.dqn import DEFAULT_MODEL

        out = None if args.no_save else (args.out or DEFAULT_MODEL)
        record = train_dqn(
            out,
            steps=args.steps or 120_000,
            seed=args.seed,
            humans=args.humans,
            eval_pairs=args.eval_pairs,
        )
    json.dump({"out": None if out is None else str(out), **record}, sys.stdout, indent=2)
    print()
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
