"""``nav-sensor-fault``: robustness of sensor-state Q-learning to a failing sensor.

Seed 001, section VI (Robustness to Sensor Failure, Figures 10-11): one
proximity sensor returns a completely random value X% of the time, X = 50,
75 and 95; the seed found learning slower but the robot "still managed to
make it to the goal eventually", performance "within 20% or so" after 100
trials, and total reward comparable. Every fault level runs from the same
seeds as the perfect sensors.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import pandas as pd

from whsim.experiments.base import Experiment, ExperimentReport, Progress, Section
from whsim.experiments.navlab import curves_figure, make_env, make_learner, option, run_tabular

__all__ = ["EXPERIMENT", "NavSensorFaultConfig", "run"]


@dataclass(frozen=True)
class NavSensorFaultConfig:
    """Config of ``nav-sensor-fault``."""

    faults: tuple[float, ...] = option(
        (0.0, 0.5, 0.75, 0.95), "Probabilities that the faulty sensor reads at random."
    )
    fault_sensor: int = option(0, "Which proximity sensor fails: 0 up, 1 down, 2 left, 3 right.")
    runs: int = option(50, "Independent runs averaged.")
    episodes: int = option(300, "Episodes per run.")
    after: int = option(100, "Compare performance after this many trials (seed 001: 100).")
    alpha: float = option(0.1, "Learning rate.")
    gamma: float = option(0.9, "Discount factor.")
    epsilon: float = option(0.01, "Exploration rate.")
    max_steps: int = option(1000, "Step limit of an episode.")
    seed: int = option(5, "Root seed (every fault level shares it).")


def run(config: NavSensorFaultConfig, progress: Progress) -> ExperimentReport:
    """Run the experiment (see the module docstring)."""
    t0 = time.perf_counter()
    cfg = config

    def learner(rng):
        return make_learner(
            sparse=True,
            n_actions=4,
            alpha=cfg.alpha,
            gamma=cfg.gamma,
            epsilon=cfg.epsilon,
            rng=rng,
        )

    def env_with(fault: float):
        return lambda: make_env(
            sensor_fault=fault, fault_sensor=cfg.fault_sensor, max_steps=cfg.max_steps
        )

    results = {}
    for i, fault in enumerate(cfg.faults):
        results[fault] = run_tabular(
            env_with(fault),
            learner,
            runs=cfg.runs,
            episodes=cfg.episodes,
            seed=cfg.seed,
        )
        progress(i + 1, len(cfg.faults), f"fault {fault:.0%}")
    after = max(0, min(cfg.after, cfg.episodes - 1))
    base = results[cfg.faults[0]]
    base_steps = float(base.steps[:, after:].mean())
    rows = []
    for fault, res in results.items():
        steps_after = float(res.steps[:, after:].mean())
        rows.append(
            {
                "fault_pct": 100 * fault,
                "steps_all": float(res.steps.mean()),
                f"steps_after_{after}": steps_after,
                "steps_vs_first_row_pct": 100.0 * (steps_after / base_steps - 1.0),
                f"return_after_{after}": float(res.returns[:, after:].mean()),
                "return_all": float(res.returns.mean()),
                "success_rate": float(res.success.mean()),
                f"success_after_{after}": float(res.success[:, after:].mean()),
                "states_final": float(res.states[:, -1].mean()),
            }
        )
    table = pd.DataFrame(rows)
    worst = table.iloc[-1]
    seed_vs = pd.DataFrame(
        [
            {
                "figure": "reaches the goal (Fig. 10)",
                "seed 001": "yes at every fault level, even 95%",
                "measured": ", ".join(
                    f"{r['fault_pct']:.0f}%: {100 * r['success_rate']:.0f}% of episodes"
                    for r in rows
                ),
            },
            {
                "figure": f"steps after {after} trials",
                "seed 001": "within ~20% of perfect sensors",
                "measured": ", ".join(
                    f"{r['fault_pct']:.0f}%: {r['steps_vs_first_row_pct']:+.0f}%" for r in rows[1:]
                ),
            },
            {
                "figure": "total reward (Fig. 11)",
                "seed 001": "comparable to the undamaged robot",
                "measured": ", ".join(
                    f"{r['fault_pct']:.0f}%: {r[f'return_after_{after}']:.1f}" for r in rows
                )
                + f" (after {after})",
            },
        ]
    )
    steps_fig = curves_figure(
        [(f"fault {100 * f:.0f}%", r.steps.mean(axis=0)) for f, r in results.items()],
        ylabel=f"steps to goal (mean of {cfg.runs} runs)",
        title="Steps to goal with a faulty sensor (seed 001 Fig. 10)",
        window=5,
        logy=True,
    )
    reward_fig = curves_figure(
        [(f"fault {100 * f:.0f}%", r.returns.mean(axis=0)) for f, r in results.items()],
        ylabel=f"total reward (mean of {cfg.runs} runs)",
        title="Total reward with a faulty sensor (seed 001 Fig. 11)",
        window=5,
    )
    curves = pd.concat(
        [r.frame(f"fault {100 * f:.0f}%") for f, r in results.items()], ignore_index=True
    )
    summary = (
        f"With the {('up', 'down', 'left', 'right')[cfg.fault_sensor]} sensor reading at random "
        f"{worst['fault_pct']:.0f}% of the time, the robot still reaches the goal in "
        f"{100 * worst['success_rate']:.0f}% of episodes; after {after} trials it takes "
        f"{worst[f'steps_after_{after}']:.1f} steps per episode, "
        f"{worst['steps_vs_first_row_pct']:+.0f}% against perfect sensors "
        f"({base_steps:.1f}; seed 001: within ~20%)."
    )
    sections = [
        Section(
            "Setup",
            "Seed 001's static maze, sparse Q-learning. The faulty sensor's reading is replaced "
            "by a uniform draw from {0, 1, 2} with the given probability at each observation; "
            "the others are exact. Rewards use the true collisions.",
        ),
        Section("Seed 001 against this run", tables=[("seed_vs_measured", seed_vs, "")]),
        Section(
            "Results (Figures 10, 11)",
            tables=[("faults", table, "Per fault level (first row: the reference)")],
            figures=[
                ("steps", steps_fig, "Steps to goal per trial (rolling 5)"),
                ("reward", reward_fig, "Total reward per trial (rolling 5)"),
            ],
        ),
        Section("Curves", tables=[("curves", curves, "Per-episode means over runs")]),
    ]
    return ExperimentReport(
        name="nav-sensor-fault",
        title="Robustness to a failing proximity sensor (seed 001)",
        seeds_doc="seed 001, section VI Robustness to Sensor Failure, Figures 10-11",
        config=cfg,
        seeds={"root": cfg.seed, "run_k": "SeedSequence(seed).spawn(runs)[k], every level"},
        summary=summary,
        sections=sections,
        wall_seconds=time.perf_counter() - t0,
    )


EXPERIMENT = Experiment(
    name="nav-sensor-fault",
    summary="One proximity sensor reads at random 50/75/95% of the time (seed 001 Fig. 10-11)",
    config_cls=NavSensorFaultConfig,
    run=run,
    quick={"runs": 3, "episodes": 40, "after": 20},
)
