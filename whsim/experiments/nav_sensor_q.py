"""``nav-sensor-q``: Q-learning vs sparse Q-learning on seed 001's static maze.

Seed 001, sections V (Algorithm) and VI (Standard Q-learning and Sparse
Q-learning Performance, Figures 3a-3c): alpha 0.1, gamma 0.9, epsilon 0.01,
Q initialised to 0, reward -10 collision / +100 goal / -1 otherwise, the
405 sensor states; steps per episode averaged over 50 runs, and the size of
the Q table over episodes (seed: dense 2025 entries, sparse saturating near
550 from the 5th episode, "approximately 73% memory saved").

Both storages run the same algorithm from the same seeds, so their learning
curves are identical (asserted here, and in the tests); what differs is the
memory. The seed's 2025 = 405 x 5 implies five actions although it names
four moves, so the table size is reported for both action sets: the 4-move
run, and a run with the extra ``stay`` action.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from whsim.experiments.base import Experiment, ExperimentReport, Progress, Section
from whsim.experiments.navlab import (
    GOAL,
    START,
    curves_figure,
    make_env,
    make_learner,
    option,
    run_tabular,
    settle_episode,
    tail_stats,
)

__all__ = ["EXPERIMENT", "NavSensorQConfig", "run"]


@dataclass(frozen=True)
class NavSensorQConfig:
    """Config of ``nav-sensor-q`` (seed 001's optimum hyper-parameters)."""

    runs: int = option(50, "Independent runs averaged (seed 001: 50).")
    episodes: int = option(300, "Episodes (trials) per run.")
    alpha: float = option(0.1, "Learning rate (seed 001's optimum).")
    gamma: float = option(0.9, "Discount factor (seed 001's optimum).")
    epsilon: float = option(0.01, "Exploration rate (seed 001's optimum).")
    max_steps: int = option(1000, "Step limit of an episode (not given by the seed).")
    stay_variant: bool = option(True, "Also run sparse Q with the 5th action 'stay'.")
    seed: int = option(1, "Root seed; run k uses SeedSequence(seed) child k.")


def run(config: NavSensorQConfig, progress: Progress) -> ExperimentReport:
    """Run the experiment (see the module docstring)."""
    from whsim.envs.gridnav import N_SENSOR_STATES

    t0 = time.perf_counter()
    cfg = config
    env0 = make_env(max_steps=cfg.max_steps)
    env0.reset(seed=0)
    shortest = int(env0.shortest_path)

    def learner(sparse: bool, n_actions: int):
        return lambda rng: make_learner(
            sparse=sparse,
            n_actions=n_actions,
            alpha=cfg.alpha,
            gamma=cfg.gamma,
            epsilon=cfg.epsilon,
            rng=rng,
        )

    common = {"runs": cfg.runs, "episodes": cfg.episodes, "seed": cfg.seed, "progress": progress}
    dense = run_tabular(
        lambda: make_env(max_steps=cfg.max_steps), learner(False, 4), what="dense Q", **common
    )
    sparse = run_tabular(
        lambda: make_env(max_steps=cfg.max_steps), learner(True, 4), what="sparse Q", **common
    )
    identical = bool(
        np.array_equal(dense.steps, sparse.steps) and np.array_equal(dense.returns, sparse.returns)
    )
    variants = [("4 moves", 4, sparse)]
    if cfg.stay_variant:
        stay = run_tabular(
            lambda: make_env(max_steps=cfg.max_steps, stay=True),
            learner(True, 5),
            what="sparse Q + stay",
            **common,
        )
        variants.append(("4 moves + stay", 5, stay))

    tail = max(1, min(50, cfg.episodes // 4))
    perf_rows = []
    for label, curves in (("Q (dense)", dense), ("sparse Q", sparse)) + (
        (("sparse Q + stay", variants[1][2]),) if cfg.stay_variant else ()
    ):
        mean_steps = curves.steps.mean(axis=0)
        median_steps = np.median(curves.steps, axis=0)
        perf_rows.append(
            {
                "method": label,
                "first_episode_steps": float(mean_steps[0]),
                "settles_at_episode": settle_episode(median_steps, shortest, 0.5),
                **tail_stats(curves.steps, shortest, tail),
                "success_rate_tail": float(curves.success[:, -tail:].mean()),
                "seconds": curves.seconds,
            }
        )
    perf = pd.DataFrame(perf_rows)

    mem_rows = []
    for label, n_actions, curves in variants:
        final_states = curves.states[:, -1]
        entries = final_states * n_actions
        dense_entries = N_SENSOR_STATES * n_actions
        sat5 = float(curves.states[:, min(4, cfg.episodes - 1)].mean())
        mem_rows.append(
            {
                "actions": label,
                "dense_entries": dense_entries,
                "dense_bytes": dense_entries * 8,
                "sparse_states_mean": float(final_states.mean()),
                "sparse_states_max": int(final_states.max()),
                "sparse_entries_mean": float(entries.mean()),
                "sparse_bytes_mean": float(np.mean([lr.table.nbytes for lr in curves.learners])),
                "states_at_episode_5": sat5,
                "memory_saved_pct": 100.0 * (1.0 - float(entries.mean()) / dense_entries),
            }
        )
    memory = pd.DataFrame(mem_rows)
    seed_vs = pd.DataFrame(
        [
            {
                "figure": "steps settle (Fig. 3a/3b)",
                "seed 001": "converges ~175th trial, ~25 steps",
                "measured": _settle_text(perf_rows[0], shortest),
            },
            {
                "figure": "dense table (Fig. 3c)",
                "seed 001": "2025 entries",
                "measured": ", ".join(f"{r['dense_entries']} ({r['actions']})" for r in mem_rows),
            },
            {
                "figure": "sparse table (Fig. 3c)",
                "seed 001": "~550, saturated by the 5th episode",
                "measured": ", ".join(
                    f"{r['sparse_entries_mean']:.0f} entries ({r['actions']}), "
                    f"{r['states_at_episode_5']:.0f} of {r['sparse_states_mean']:.0f} states "
                    "by episode 5"
                    for r in mem_rows
                ),
            },
            {
                "figure": "memory saved",
                "seed 001": "~73%",
                "measured": ", ".join(
                    f"{r['memory_saved_pct']:.1f}% ({r['actions']})" for r in mem_rows
                ),
            },
            {
                "figure": "Q vs sparse Q learning",
                "seed 001": "comparable",
                "measured": "identical curves (same seeds)"
                if identical
                else "curves differ (a bug: same algorithm, same seeds)",
            },
        ]
    )

    steps_fig = curves_figure(
        [
            ("Q (dense), mean", dense.steps.mean(axis=0)),
            ("sparse Q, mean", sparse.steps.mean(axis=0)),
            ("sparse Q, median", np.median(sparse.steps, axis=0)),
        ],
        ylabel=f"steps to goal (mean of {cfg.runs} runs)",
        title="Q-learning vs sparse Q-learning, static maze (seed 001 Fig. 3a/3b)",
        reference=shortest,
        reference_label=f"shortest path ({shortest})",
        logy=True,
    )
    size_curves = [("dense, 4 moves", np.full(cfg.episodes, N_SENSOR_STATES * 4.0))]
    size_curves += [
        (f"sparse, {label}", curves.states.mean(axis=0) * n) for label, n, curves in variants
    ]
    if cfg.stay_variant:
        size_curves.insert(
            1, ("dense, 4 moves + stay", np.full(cfg.episodes, N_SENSOR_STATES * 5.0))
        )
    size_fig = curves_figure(
        size_curves,
        ylabel="Q-table entries (states x actions)",
        title="Size of the Q table (seed 001 Fig. 3c)",
    )
    curves_frame = pd.concat(
        [dense.frame("Q (dense)"), sparse.frame("sparse Q")]
        + ([variants[1][2].frame("sparse Q + stay")] if cfg.stay_variant else []),
        ignore_index=True,
    )
    p0, m0 = perf_rows[0], mem_rows[0]
    summary = (
        f"On seed 001's static maze (shortest path {shortest} moves), Q-learning and sparse "
        f"Q-learning, averaged over {cfg.runs} runs, go from {p0['first_episode_steps']:.0f} "
        f"steps in the first episode to {p0['steps_tail']:.1f} on average over the last "
        f"{tail} episodes ({100 * p0['optimal_tail']:.0f}% of those at the shortest path). "
        f"The two storages give {'identical' if identical else 'DIFFERENT'} curves. "
        "The sparse table "
        f"ends with {m0['sparse_states_mean']:.0f} of 405 sensor states "
        f"({m0['sparse_entries_mean']:.0f} entries against {m0['dense_entries']} "
        f"dense): {m0['memory_saved_pct']:.0f}% memory saved (seed 001: ~73%)."
    )
    sections = [
        Section(
            "Setup",
            "Floor: seed 001's maze as we read its Figure 1 (10 x 10, 67 free cells, "
            f"start {START}, goal {GOAL}). Sensors: distance-to-goal in 5 bins (edges 2, 4, 7, 11 "
            "cells, Manhattan), 4 proximity sensors reading 0/1/2. Reward: -10 collision or "
            f"boundary, +100 goal, -1 otherwise. Step limit {cfg.max_steps} (seed: not given).",
        ),
        Section(
            "Seed 001 against this run",
            tables=[("seed_vs_measured", seed_vs, "Seed 001's figures and ours")],
        ),
        Section(
            "Learning (Figures 3a, 3b)",
            "Steps are the mean over runs per episode (the figure also shows the median, which "
            "the rare episodes caught in a two-state loop until epsilon breaks it do not move); "
            "'settles at' is the first episode from which the rolling-10 median over runs stays "
            "within 1.5x the shortest path; the tail columns are "
            f"over the last {tail} episodes (spikes: episodes longer than twice the shortest "
            "path).",
            tables=[
                ("performance", perf, "Learning performance"),
            ],
            figures=[("steps", steps_fig, "Steps to goal per episode, mean over runs")],
        ),
        Section(
            "Memory (Figure 3c)",
            "Dense: 405 rows x actions, 8-byte values. Sparse: only states the robot visited, "
            "each row plus an 8-byte state key.",
            tables=[("memory", memory, "Dense vs sparse table size at the last episode")],
            figures=[("table_size", size_fig, "Q-table entries over episodes, mean over runs")],
        ),
        Section(
            "Curves",
            tables=[("curves", curves_frame, "Per-episode means over runs")],
        ),
    ]
    return ExperimentReport(
        name="nav-sensor-q",
        title="Sensor-state Q-learning vs sparse Q-learning (seed 001)",
        seeds_doc="seed 001 (sensor-state Q-learning), sections V and VI, Figures 3a-3c",
        config=cfg,
        seeds={
            "root": cfg.seed,
            "run_k": "SeedSequence(seed).spawn(runs)[k] -> (env reset seed, learner rng)",
            "note": "dense and sparse runs use the same seeds",
        },
        summary=summary,
        sections=sections,
        wall_seconds=time.perf_counter() - t0,
    )


def _settle_text(row: dict[str, Any], shortest: int) -> str:
    ep = row["settles_at_episode"]
    where = f"median settles at episode {ep}" if ep is not None else "median does not settle"
    return f"{where}; mean {row['steps_tail']:.1f} steps over the tail (shortest {shortest})"


EXPERIMENT = Experiment(
    name="nav-sensor-q",
    summary="Q vs sparse Q on seed 001's maze: steps over 50 runs, table size (seed 001 Fig. 3)",
    config_cls=NavSensorQConfig,
    run=run,
    quick={"runs": 3, "episodes": 40},
)
