"""``nav-hyperparams``: seed 001's learning-rate, discount and epsilon sweep.

Seed 001, section VI (Parameter Selection, Figures 2a-2c): each of alpha
(0, 0.25, 0.5, 1), gamma (0.25, 0.5, 0.75, 1) and epsilon (0, 0.01, 0.25,
0.5) varied alone on the static maze, judged on the spikes in step count
after settling, the number of steps, and the variability of the paths;
the seed's optimum is alpha 0.1, gamma 0.9, epsilon 0.01. Here each value
also includes the optimum itself, and every setting is averaged over
``runs`` runs (the seed shows one run of 2000 trials per value).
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

__all__ = ["EXPERIMENT", "NavHyperparamsConfig", "run"]


@dataclass(frozen=True)
class NavHyperparamsConfig:
    """Config of ``nav-hyperparams``."""

    alphas: tuple[float, ...] = option((0.0, 0.1, 0.25, 0.5, 1.0), "Learning rates swept.")
    gammas: tuple[float, ...] = option((0.25, 0.5, 0.75, 0.9, 1.0), "Discount factors swept.")
    epsilons: tuple[float, ...] = option((0.0, 0.01, 0.25, 0.5), "Exploration rates swept.")
    alpha: float = option(0.1, "Learning rate held while another parameter is swept.")
    gamma: float = option(0.9, "Discount held while another parameter is swept.")
    epsilon: float = option(0.01, "Epsilon held while another parameter is swept.")
    runs: int = option(5, "Runs per setting.")
    episodes: int = option(400, "Episodes per run (seed 001: 2000 trials).")
    max_steps: int = option(500, "Step limit of an episode.")
    tail: int = option(100, "Last episodes the settled figures are computed over.")
    seed: int = option(2, "Root seed; every setting uses the same run seeds.")


def run(config: NavHyperparamsConfig, progress: Progress) -> ExperimentReport:
    """Run the sweep (see the module docstring)."""
    t0 = time.perf_counter()
    cfg = config
    env0 = make_env(max_steps=cfg.max_steps)
    env0.reset(seed=0)
    shortest = int(env0.shortest_path)
    settings = (
        [("alpha", a, a, cfg.gamma, cfg.epsilon) for a in cfg.alphas]
        + [("gamma", g, cfg.alpha, g, cfg.epsilon) for g in cfg.gammas]
        + [("epsilon", e, cfg.alpha, cfg.gamma, e) for e in cfg.epsilons]
    )
    tail = max(1, min(cfg.tail, cfg.episodes))
    rows, curves = [], {}
    cache: dict[tuple[float, float, float], object] = {}
    for i, (param, value, a, g, e) in enumerate(settings):
        key = (a, g, e)
        if key not in cache:
            cache[key] = run_tabular(
                lambda: make_env(max_steps=cfg.max_steps),
                lambda rng, a=a, g=g, e=e: make_learner(
                    sparse=True, n_actions=4, alpha=a, gamma=g, epsilon=e, rng=rng
                ),
                runs=cfg.runs,
                episodes=cfg.episodes,
                seed=cfg.seed,
            )
        res = cache[key]
        curves[(param, value)] = res.steps.mean(axis=0)
        rows.append(
            {
                "parameter": param,
                "value": value,
                "alpha": a,
                "gamma": g,
                "epsilon": e,
                **tail_stats(res.steps, shortest, tail),
                "success_tail": float(res.success[:, -tail:].mean()),
                "steps_all": float(res.steps.mean()),
            }
        )
        progress(i + 1, len(settings), f"{param}={value}")
    table = pd.DataFrame(rows)
    best = {}
    for param in ("alpha", "gamma", "epsilon"):
        sub = table[table.parameter == param]
        # Seed 001's criteria, in its order: spikes, steps, variability.
        order = sub.sort_values(["spikes_tail", "steps_tail", "sd_tail"], kind="stable")
        best[param] = float(order.iloc[0]["value"])
    seed_vs = pd.DataFrame(
        [
            {"parameter": "alpha", "seed 001": "0.1", "measured": best["alpha"]},
            {"parameter": "gamma", "seed 001": "0.9", "measured": best["gamma"]},
            {
                "parameter": "epsilon",
                "seed 001": "0.01 (its best raw results were at 0.0; it kept 0.01 to escape "
                "unplanned situations)",
                "measured": best["epsilon"],
            },
        ]
    )
    figs = []
    for param in ("alpha", "gamma", "epsilon"):
        figs.append(
            (
                f"sweep_{param}",
                _sweep_figure(param, curves, shortest),
                f"Steps per episode for each {param} (rolling 10, mean of {cfg.runs} runs; "
                f"seed 001 Fig. 2{'abc'[('alpha', 'gamma', 'epsilon').index(param)]})",
            )
        )
    summary = (
        f"Sweeping one parameter at a time around alpha {cfg.alpha}, gamma {cfg.gamma}, "
        f"epsilon {cfg.epsilon} ({cfg.runs} runs x {cfg.episodes} episodes each), ranking by "
        f"seed 001's criteria (spikes after settling, then steps, then variability, over the last "
        f"{tail} episodes), the best values here are alpha {best['alpha']}, gamma "
        f"{best['gamma']}, epsilon {best['epsilon']} (seed 001: 0.1, 0.9, 0.01)."
    )
    sections = [
        Section(
            "Setup",
            f"Static maze of seed 001 (shortest path {shortest}), sparse Q-learning, Q init 0, "
            "reward -10 / +100 / -1, 4 moves. 'spikes_tail' is the share of the last "
            f"{tail} episodes longer than twice the shortest path, 'sd_tail' the standard "
            "deviation of their steps, 'optimal_tail' the share at the shortest path.",
        ),
        Section(
            "Seed 001 against this run",
            tables=[("seed_vs_measured", seed_vs, "Optimal values (best by seed 001's criteria)")],
        ),
        Section(
            "Sweep",
            tables=[("sweep", table, "Figures per setting (last episodes)")],
            figures=figs,
        ),
    ]
    return ExperimentReport(
        name="nav-hyperparams",
        title="Seed 001's alpha / gamma / epsilon sweep",
        seeds_doc="seed 001, section VI Parameter Selection, Figures 2a-2c",
        config=cfg,
        seeds={
            "root": cfg.seed,
            "run_k": "SeedSequence(seed).spawn(runs)[k], the same for every setting",
        },
        summary=summary,
        sections=sections,
        wall_seconds=time.perf_counter() - t0,
    )


def _sweep_figure(param: str, curves: dict, shortest: int) -> bytes:
    return curves_figure(
        [(f"{param} = {value}", y) for (p, value), y in curves.items() if p == param],
        ylabel="steps to goal",
        title=f"Seed 001 sweep: {param}",
        window=10,
        reference=shortest,
        reference_label=f"shortest path ({shortest})",
        logy=True,
    )


EXPERIMENT = Experiment(
    name="nav-hyperparams",
    summary="Seed 001's alpha / gamma / epsilon sweep on its maze (Fig. 2a-2c)",
    config_cls=NavHyperparamsConfig,
    run=run,
    quick={
        "runs": 2,
        "episodes": 40,
        "alphas": (0.1, 0.5),
        "gammas": (0.5, 0.9),
        "epsilons": (0.01, 0.25),
        "tail": 10,
    },
)
