"""Shared pieces of the seed-001 navigation experiments (``nav-*``).

Seed 001 (*Generalizability and Robustness of a Sensor-State Based RL
Strategy*) shows its floors only as figures, and gives neither the distance
bins, the step limit nor the start and goal cells. The values here are ours,
written into every experiment's config and report, and kept fixed:

* :data:`SEED001_GRID`: the 10 x 10 maze of :data:`whsim.envs.gridnav.DEFAULT_GRID`
  (67 free cells), start top-left (0, 0), goal bottom-right (9, 9): the
  shortest path is 18 moves, close to the ~20-25 steps the seed's curves
  settle at.
* :data:`ALT_GRID`: seed 001's Figure 4 "alternative environment", a
  different obstacle distribution on the same 10 x 10 floor, same start and
  goal.
* Distance bins (2, 4, 7, 11) (:data:`~whsim.envs.gridnav.DEFAULT_DISTANCE_BINS`);
  episodes cut at ``max_steps`` (1,000 by default).

:func:`run_tabular` is the one training loop of those experiments: ``runs``
independent learners (seed 001 averages 50), each seeded from one
``SeedSequence`` child, episodes on a fixed start and goal.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from whsim.envs.gridnav import DEFAULT_GRID
from whsim.experiments.base import Progress, no_progress

__all__ = [
    "ALT_GRID",
    "GOAL",
    "SEED001_GRID",
    "START",
    "TabularCurves",
    "curves_figure",
    "make_env",
    "make_learner",
    "option",
    "rolling",
    "run_tabular",
    "settle_episode",
    "tail_stats",
]

SEED001_GRID = DEFAULT_GRID
"""The default environment of seed 001 (our reading of its Figure 1)."""

ALT_GRID = """\
E.........
.###.####.
.#......#.
.#.####.#.
...#..#...
##.#.##.##
...#......
.###.####.
.....#....
.###...#..
"""
"""The alternative environment for generalizability (seed 001 Figure 4, our layout)."""

START = (0, 0)
GOAL = (9, 9)


def make_env(
    grid: str = SEED001_GRID,
    *,
    humans: int = 0,
    sensor_fault: float = 0.0,
    max_steps: int = 1000,
    stay: bool = False,
    human_start: Sequence[tuple[int, int]] | None = None,
    fault_sensor: int = 0,
) -> Any:
    """A sensor-state GridNav env with seed 001's reward on ``grid``, start (0,0), goal (9,9)."""
    from whsim.envs.gridnav import GridNavEnv

    return GridNavEnv(
        grid,
        obs="sensor",
        reward="sensor-q",
        humans=humans,
        sensor_fault=sensor_fault,
        max_steps=max_steps,
        stay=stay,
        start=START,
        goal=GOAL,
        human_start=human_start,
        fault_sensor=fault_sensor,
    )


def make_learner(
    *,
    sparse: bool,
    n_actions: int,
    alpha: float,
    gamma: float,
    epsilon: float,
    rng: np.random.Generator,
) -> Any:
    """Seed 001's learner: Q-learning on a dense 405-row table or a sparse one, Q init 0."""
    from policies.learning.tabular import DenseQTable, QLearner, SparseQTable
    from whsim.envs.gridnav import N_SENSOR_STATES

    table = SparseQTable(n_actions) if sparse else DenseQTable(N_SENSOR_STATES, n_actions)
    return QLearner(table, alpha=alpha, gamma=gamma, epsilon=epsilon, rng=rng)


@dataclass
class TabularCurves:
    """Per-run, per-episode figures of :func:`run_tabular` (arrays ``[runs, episodes]``).

    Attributes:
        steps: Steps taken in the episode.
        returns: Total reward.
        collisions: Moves refused (wall, boundary, human).
        success: Reached the goal before ``max_steps``.
        states: States stored in the learner's table at the episode's end
            (dense: always 405).
        learners: The trained learners, one per run.
        seconds: Wall time of the whole loop.
    """

    steps: np.ndarray
    returns: np.ndarray
    collisions: np.ndarray
    success: np.ndarray
    states: np.ndarray
    learners: list[Any]
    seconds: float

    def frame(self, label: str) -> Any:
        """Means over runs per episode, as a long frame with a ``label`` column."""
        import pandas as pd

        episodes = np.arange(1, self.steps.shape[1] + 1)
        return pd.DataFrame(
            {
                "label": label,
                "episode": episodes,
                "steps_mean": self.steps.mean(axis=0),
                "steps_sd": self.steps.std(axis=0),
                "steps_median": np.median(self.steps, axis=0),
                "return_mean": self.returns.mean(axis=0),
                "collisions_mean": self.collisions.mean(axis=0),
                "success_rate": self.success.mean(axis=0),
                "states_mean": self.states.mean(axis=0),
            }
        )


def run_tabular(
    env_factory: Callable[[], Any],
    learner_factory: Callable[[np.random.Generator], Any],
    *,
    runs: int,
    episodes: int,
    seed: int,
    progress: Progress = no_progress,
    what: str = "",
    learners: Sequence[Any] | None = None,
) -> TabularCurves:
    """Train ``runs`` learners for ``episodes`` episodes each on fresh envs.

    Run ``k`` takes child ``k`` of ``SeedSequence(seed)``: one generator for
    the learner's epsilon-greedy draws and an integer seed for the env's
    first reset (humans and sensor faults follow the env's own generator).
    Two calls with the same ``seed`` and factories give the same curves;
    so do a dense and a sparse learner (same algorithm, other storage).

    Args:
        env_factory: Builds one env per run.
        learner_factory: ``rng -> QLearner``.
        runs: Independent runs (seed 001: 50).
        episodes: Episodes per run.
        seed: Root seed.
        progress: Called once per finished run.
        what: Progress label.
        learners: Continue training these learners (one per run) instead of
            new ones; ``learner_factory`` is then unused.
    """
    import time

    from policies.learning.tabular import SparseQTable

    t0 = time.perf_counter()
    shape = (runs, episodes)
    steps = np.zeros(shape, dtype=np.int64)
    returns = np.zeros(shape)
    collisions = np.zeros(shape, dtype=np.int64)
    success = np.zeros(shape, dtype=bool)
    states = np.zeros(shape, dtype=np.int64)
    trained = []
    children = np.random.SeedSequence(seed).spawn(runs)
    for k, child in enumerate(children):
        env_seed, learner_seed = child.spawn(2)
        env = env_factory()
        if learners is not None:
            learner = learners[k]
            learner.rng = np.random.default_rng(learner_seed)
        else:
            learner = learner_factory(np.random.default_rng(learner_seed))
        obs, _ = env.reset(seed=int(env_seed.generate_state(1)[0]))
        sparse = isinstance(learner.table, SparseQTable)
        for e in range(episodes):
            if e:
                obs, _ = env.reset()
            total, n, hits, done = 0.0, 0, 0, False
            while not done:
                action = learner.act(obs)
                nxt, reward, terminated, truncated, info = env.step(action)
                learner.update(obs, action, reward, nxt, terminated, truncated)
                total += reward
                n += 1
                hits += info["collision"]
                obs = nxt
                done = terminated or truncated
            steps[k, e], returns[k, e], collisions[k, e] = n, total, hits
            success[k, e] = bool(info["is_success"])
            states[k, e] = len(learner.table) if sparse else learner.table.n_states
        trained.append(learner)
        progress(k + 1, runs, what)
    return TabularCurves(
        steps, returns, collisions, success, states, trained, time.perf_counter() - t0
    )


def rolling(values: np.ndarray, window: int) -> np.ndarray:
    """Trailing moving average (shorter windows at the start)."""
    values = np.asarray(values, dtype=float)
    c = np.cumsum(np.insert(values, 0, 0.0))
    idx = np.arange(1, len(values) + 1)
    lo = np.maximum(idx - window, 0)
    return (c[idx] - c[lo]) / (idx - lo)


def settle_episode(curve: np.ndarray, level: float, tolerance: float = 0.2) -> int | None:
    """First 1-based episode from which a curve's rolling-10 mean stays within
    ``(1 + tolerance) * level``; None if it never does."""
    smooth = rolling(curve, 10)
    ok = smooth <= (1.0 + tolerance) * level
    bad = np.flatnonzero(~ok)
    if len(bad) == 0:
        return 1
    if bad[-1] == len(curve) - 1:
        return None
    return int(bad[-1]) + 2


def option(default: Any, help: str) -> Any:
    """A config dataclass field whose ``help`` becomes the CLI option's help."""
    from dataclasses import field

    if isinstance(default, (list, dict, set)):
        raise TypeError("use a tuple for sequence defaults (configs are frozen)")
    return field(default=default, metadata={"help": help})


def curves_figure(
    curves: Sequence[tuple[str, np.ndarray]],
    *,
    ylabel: str,
    title: str,
    window: int = 1,
    reference: float | None = None,
    reference_label: str = "",
    logy: bool = False,
) -> bytes:
    """Line plot of per-episode curves (optionally smoothed), as PNG bytes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from whsim.experiments.base import figure_png

    fig, ax = plt.subplots(figsize=(7.5, 4.0))
    for label, y in curves:
        x = np.arange(1, len(y) + 1)
        ax.plot(x, rolling(y, window) if window > 1 else y, label=label, lw=1.3)
    if reference is not None:
        ax.axhline(reference, color="0.3", ls="--", lw=1, label=reference_label or None)
    if logy:
        ax.set_yscale("log")
    ax.set_xlabel("episode (trial)")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return figure_png(fig)


def tail_stats(steps: np.ndarray, shortest: int, tail: int) -> dict[str, float]:
    """Figures of the last ``tail`` episodes of ``steps[runs, episodes]``.

    ``steps_tail``: mean steps; ``sd_tail``: standard deviation of the steps
    (seed 001's "variability in the paths taken"); ``spikes_tail``: share of
    episodes longer than twice the shortest path (its "spikes in step count
    after settling"); ``optimal_tail``: share of episodes at the shortest path.
    """
    last = steps[:, -tail:].astype(float)
    return {
        "steps_tail": float(last.mean()),
        "sd_tail": float(last.std()),
        "spikes_tail": float((last > 2 * shortest).mean()),
        "optimal_tail": float((last == shortest).mean()),
    }
