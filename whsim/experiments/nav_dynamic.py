"""``nav-dynamic``: sparse Q-learning with a human walking the maze.

Seed 001, section VI (Dynamic Environment, Figures 7-9): one human starts in
the centre of the maze and moves one cell per step in a random direction
(staying put when that cell is a wall, the robot or another obstacle); the
robot learns with sparse Q-learning. The seed's figures: steps converge
around the 250th run at about 65 steps (against ~20-25 static), with more
peaks; the sparse table reaches 550 by the 5th run and levels out at about
1850 of 2025 entries, "about 10%" saved (73% static). The static maze is
run beside it from the same seeds.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import pandas as pd

from whsim.experiments.base import Experiment, ExperimentReport, Progress, Section
from whsim.experiments.navlab import (
    curves_figure,
    make_env,
    make_learner,
    option,
    run_tabular,
    tail_stats,
)

__all__ = ["EXPERIMENT", "NavDynamicConfig", "run"]

CENTRE = (4, 4)
"""The human's start cell: the free cell at the maze's centre."""


@dataclass(frozen=True)
class NavDynamicConfig:
    """Config of ``nav-dynamic``."""

    runs: int = option(50, "Independent runs averaged (seed 001: 50).")
    episodes: int = option(400, "Episodes per run.")
    humans: int = option(1, "Humans walking at random (seed 001: 1, from the centre).")
    alpha: float = option(0.1, "Learning rate.")
    gamma: float = option(0.9, "Discount factor.")
    epsilon: float = option(0.01, "Exploration rate.")
    max_steps: int = option(1000, "Step limit of an episode.")
    stay: bool = option(False, "Add the 5th action 'stay' (seed 001's 2025 = 405 x 5).")
    tail: int = option(100, "Last episodes the settled figures are computed over.")
    seed: int = option(4, "Root seed (static and dynamic runs share it).")


def run(config: NavDynamicConfig, progress: Progress) -> ExperimentReport:
    """Run the experiment (see the module docstring)."""
    from whsim.envs.gridnav import N_SENSOR_STATES

    t0 = time.perf_counter()
    cfg = config
    n_actions = 5 if cfg.stay else 4

    def learner(rng):
        return make_learner(
            sparse=True,
            n_actions=n_actions,
            alpha=cfg.alpha,
            gamma=cfg.gamma,
            epsilon=cfg.epsilon,
            rng=rng,
        )

    human_start = [CENTRE] if cfg.humans == 1 else None
    common = {"runs": cfg.runs, "episodes": cfg.episodes, "seed": cfg.seed, "progress": progress}
    dynamic = run_tabular(
        lambda: make_env(
            humans=cfg.humans, human_start=human_start, max_steps=cfg.max_steps, stay=cfg.stay
        ),
        learner,
        what="with a human",
        **common,
    )
    static = run_tabular(
        lambda: make_env(max_steps=cfg.max_steps, stay=cfg.stay),
        learner,
        what="static",
        **common,
    )
    env0 = make_env()
    env0.reset(seed=0)
    shortest = int(env0.shortest_path)
    tail = max(1, min(cfg.tail, cfg.episodes))
    dense_entries = N_SENSOR_STATES * n_actions
    rows = []
    for label, res in (("static", static), (f"{cfg.humans} human(s)", dynamic)):
        entries = res.states * n_actions
        rows.append(
            {
                "floor": label,
                **tail_stats(res.steps, shortest, tail),
                "success_tail": float(res.success[:, -tail:].mean()),
                "collisions_tail": float(res.collisions[:, -tail:].mean()),
                "entries_at_5": float(entries[:, min(4, cfg.episodes - 1)].mean()),
                "entries_final": float(entries[:, -1].mean()),
                "dense_entries": dense_entries,
                "memory_saved_pct": 100.0 * (1.0 - float(entries[:, -1].mean()) / dense_entries),
            }
        )
    table = pd.DataFrame(rows)
    s, d = rows
    seed_vs = pd.DataFrame(
        [
            {
                "figure": "settled steps (Fig. 9a)",
                "seed 001": "~65 with the human, ~20-25 static",
                "measured": f"{d['steps_tail']:.1f} with, {s['steps_tail']:.1f} static "
                f"(last {tail} episodes)",
            },
            {
                "figure": "table size (Fig. 8b/9b)",
                "seed 001": "550 by the 5th run, then ~1850 of 2025",
                "measured": f"{d['entries_at_5']:.0f} by the 5th, {d['entries_final']:.0f} of "
                f"{dense_entries} at the end",
            },
            {
                "figure": "memory saved",
                "seed 001": "~10% (73% static)",
                "measured": f"{d['memory_saved_pct']:.0f}% ({s['memory_saved_pct']:.0f}% static)",
            },
        ]
    )
    steps_fig = curves_figure(
        [("static", static.steps.mean(axis=0)), ("with a human", dynamic.steps.mean(axis=0))],
        ylabel=f"steps to goal (mean of {cfg.runs} runs)",
        title="Sparse Q-learning with a walking human (seed 001 Fig. 9a)",
        reference=shortest,
        reference_label=f"shortest path ({shortest})",
        logy=True,
    )
    size_fig = curves_figure(
        [
            ("dense", [dense_entries] * cfg.episodes),
            ("sparse, static", static.states.mean(axis=0) * n_actions),
            ("sparse, with a human", dynamic.states.mean(axis=0) * n_actions),
        ],
        ylabel="Q-table entries",
        title="Size of the Q table (seed 001 Fig. 9b)",
    )
    curves = pd.concat([static.frame("static"), dynamic.frame("human")], ignore_index=True)
    summary = (
        f"With {cfg.humans} human(s) walking at random from the maze's centre, sparse Q-learning "
        f"settles at {d['steps_tail']:.1f} steps per episode over the last {tail} episodes "
        f"(static: {s['steps_tail']:.1f}; shortest path {shortest}); its table grows to "
        f"{d['entries_final']:.0f} of {dense_entries} entries, {d['memory_saved_pct']:.0f}% saved "
        f"against {s['memory_saved_pct']:.0f}% on the static maze (seed 001: ~10% vs 73%)."
    )
    sections = [
        Section(
            "Setup",
            f"Seed 001's maze, start (0, 0), goal (9, 9), the human starting at {CENTRE}. Each "
            "step the robot moves first, then the human takes one step up/down/left/right at "
            "random and stays put if that cell is a wall, the boundary, an entrance, the robot "
            "or another human (whsim.world.World.move_humans). The proximity sensors see the "
            f"human as an obstacle. {n_actions} actions.",
        ),
        Section("Seed 001 against this run", tables=[("seed_vs_measured", seed_vs, "")]),
        Section(
            "Learning and memory (Figures 8, 9)",
            tables=[("dynamic", table, f"Static vs dynamic, last {tail} episodes")],
            figures=[
                ("steps", steps_fig, "Steps to goal per episode"),
                ("table_size", size_fig, "Q-table entries over episodes"),
            ],
        ),
        Section("Curves", tables=[("curves", curves, "Per-episode means over runs")]),
    ]
    return ExperimentReport(
        name="nav-dynamic",
        title="Sparse Q-learning with a dynamic obstacle (seed 001)",
        seeds_doc="seed 001, section VI Dynamic Environment, Figures 7-9",
        config=cfg,
        seeds={"root": cfg.seed, "run_k": "SeedSequence(seed).spawn(runs)[k], both floors"},
        summary=summary,
        sections=sections,
        wall_seconds=time.perf_counter() - t0,
    )


EXPERIMENT = Experiment(
    name="nav-dynamic",
    summary="Sparse Q with a human walking the maze: steps and table size (seed 001 Fig. 7-9)",
    config_cls=NavDynamicConfig,
    run=run,
    quick={"runs": 3, "episodes": 40, "tail": 10},
)
