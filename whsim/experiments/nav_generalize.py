"""``nav-generalize``: does experience in one warehouse help in another?

Seed 001, section VI (Generalizability, Figures 4-6): a Q table trained on
the default maze is (1) used unchanged on an alternative maze, where the
seed's robot "would tend to get stuck in infinite loops", and (2) trained
further there, against a blank table; the seed found that prior experience
"only degrades performance" early on and is comparable afterwards, for
steps (Fig. 5) and total reward (Fig. 6), averaged over 50 runs. Both arms
use the same run seeds on the new maze (common random numbers).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import pandas as pd

from whsim.experiments.base import Experiment, ExperimentReport, Progress, Section
from whsim.experiments.navlab import (
    ALT_GRID,
    SEED001_GRID,
    curves_figure,
    make_env,
    make_learner,
    option,
    run_tabular,
)

__all__ = ["EXPERIMENT", "NavGeneralizeConfig", "run"]


@dataclass(frozen=True)
class NavGeneralizeConfig:
    """Config of ``nav-generalize``."""

    runs: int = option(50, "Independent runs averaged (seed 001: 50).")
    pretrain_episodes: int = option(300, "Episodes on the default maze before the switch.")
    episodes: int = option(200, "Episodes on the alternative maze.")
    zero_shot_episodes: int = option(20, "Episodes of the unchanged table on the new maze.")
    alpha: float = option(0.1, "Learning rate.")
    gamma: float = option(0.9, "Discount factor.")
    epsilon: float = option(0.01, "Exploration rate.")
    max_steps: int = option(1000, "Step limit of an episode.")
    early: int = option(20, "First episodes on the new maze compared in the summary.")
    seed: int = option(3, "Root seed of the pre-training runs; the new maze uses seed + 1.")


def _zero_shot(learners: list, cfg: NavGeneralizeConfig) -> pd.DataFrame:
    """The pre-trained tables acting on the new maze without learning."""
    rows = []
    for k, learner in enumerate(learners):
        env = make_env(ALT_GRID, max_steps=cfg.max_steps)
        obs, _ = env.reset(seed=10_000 + k)
        rng = np.random.default_rng(10_000 + k)
        for e in range(cfg.zero_shot_episodes):
            if e:
                obs, _ = env.reset()
            n, done = 0, False
            while not done:
                # epsilon-greedy with the run's epsilon, but no update.
                if rng.random() < cfg.epsilon:
                    action = int(rng.integers(learner.n_actions))
                else:
                    action = learner.greedy(obs)
                obs, _, terminated, truncated, info = env.step(action)
                n += 1
                done = terminated or truncated
            rows.append({"run": k, "episode": e + 1, "steps": n, "success": info["is_success"]})
    return pd.DataFrame(rows)


def run(config: NavGeneralizeConfig, progress: Progress) -> ExperimentReport:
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

    pre = run_tabular(
        lambda: make_env(SEED001_GRID, max_steps=cfg.max_steps),
        learner,
        runs=cfg.runs,
        episodes=cfg.pretrain_episodes,
        seed=cfg.seed,
        progress=progress,
        what="pre-training (default maze)",
    )
    zero = _zero_shot(pre.learners, cfg)
    experienced = run_tabular(
        lambda: make_env(ALT_GRID, max_steps=cfg.max_steps),
        learner,
        runs=cfg.runs,
        episodes=cfg.episodes,
        seed=cfg.seed + 1,
        progress=progress,
        what="experienced (new maze)",
        learners=pre.learners,
    )
    blank = run_tabular(
        lambda: make_env(ALT_GRID, max_steps=cfg.max_steps),
        learner,
        runs=cfg.runs,
        episodes=cfg.episodes,
        seed=cfg.seed + 1,
        progress=progress,
        what="blank (new maze)",
    )
    env_alt = make_env(ALT_GRID)
    env_alt.reset(seed=0)
    shortest = int(env_alt.shortest_path)
    early = max(1, min(cfg.early, cfg.episodes))
    rows = []
    for label, res in (("blank table", blank), ("experienced table", experienced)):
        rows.append(
            {
                "start": label,
                f"steps_first_{early}": float(res.steps[:, :early].mean()),
                f"return_first_{early}": float(res.returns[:, :early].mean()),
                f"collisions_first_{early}": float(res.collisions[:, :early].mean()),
                f"steps_after_{early}": float(res.steps[:, early:].mean())
                if cfg.episodes > early
                else float("nan"),
                f"return_after_{early}": float(res.returns[:, early:].mean())
                if cfg.episodes > early
                else float("nan"),
                "first_episode_steps": float(res.steps[:, 0].mean()),
                "success_rate": float(res.success.mean()),
            }
        )
    table = pd.DataFrame(rows)
    zs = pd.DataFrame(
        [
            {
                "policy": "default-maze table, no learning, on the new maze",
                "episodes": len(zero),
                "success_rate": float(zero.success.mean()),
                "mean_steps": float(zero.steps.mean()),
                "max_steps": cfg.max_steps,
            }
        ]
    )
    b, x = rows
    verdict = (
        "prior experience hurt early on"
        if x[f"steps_first_{early}"] > b[f"steps_first_{early}"]
        else "prior experience helped early on"
    )
    seed_vs = pd.DataFrame(
        [
            {
                "test": "unchanged table on the new maze",
                "seed 001": "generally unable to reach the goal (loops)",
                "measured": f"success {100 * zs.success_rate[0]:.0f}%, "
                f"{zs.mean_steps[0]:.0f} steps on average",
            },
            {
                "test": f"steps, first {early} episodes (Fig. 5)",
                "seed 001": "experienced much larger",
                "measured": f"blank {b[f'steps_first_{early}']:.0f}, "
                f"experienced {x[f'steps_first_{early}']:.0f}",
            },
            {
                "test": f"total reward, first {early} episodes (Fig. 6)",
                "seed 001": "experienced much more negative",
                "measured": f"blank {b[f'return_first_{early}']:.0f}, "
                f"experienced {x[f'return_first_{early}']:.0f}",
            },
            {
                "test": "afterwards",
                "seed 001": "comparable",
                "measured": f"steps blank {b[f'steps_after_{early}']:.1f}, "
                f"experienced {x[f'steps_after_{early}']:.1f}",
            },
        ]
    )
    steps_fig = curves_figure(
        [
            ("blank table", blank.steps.mean(axis=0)),
            ("experienced", experienced.steps.mean(axis=0)),
        ],
        ylabel=f"steps to goal (mean of {cfg.runs} runs)",
        title="New maze: blank vs experienced Q table (seed 001 Fig. 5)",
        reference=shortest,
        reference_label=f"shortest path ({shortest})",
        logy=True,
    )
    reward_fig = curves_figure(
        [
            ("blank table", blank.returns.mean(axis=0)),
            ("experienced", experienced.returns.mean(axis=0)),
        ],
        ylabel=f"total reward (mean of {cfg.runs} runs)",
        title="New maze: total reward per trial (seed 001 Fig. 6)",
    )
    curves = pd.concat([blank.frame("blank"), experienced.frame("experienced")], ignore_index=True)
    after_b, after_x = b[f"steps_after_{early}"], x[f"steps_after_{early}"]
    if cfg.episodes <= early:
        later = "no later episodes were run"
    elif abs(after_x - after_b) <= 0.1 * after_b:
        later = f"afterwards comparable ({after_x:.1f} vs {after_b:.1f} steps)"
    else:
        better = "fewer" if after_x < after_b else "more"
        later = (
            f"afterwards the experienced table needs {abs(1 - after_x / after_b):.0%} {better} "
            f"steps ({after_x:.1f} vs {after_b:.1f}; seed 001: comparable)"
        )
    summary = (
        f"A table trained {cfg.pretrain_episodes} episodes on the default maze, used unchanged "
        f"on the alternative maze, reaches the goal in {100 * zs.success_rate[0]:.0f}% of "
        f"{len(zero)} episodes. Trained further there, over the first {early} episodes it takes "
        f"{x[f'steps_first_{early}']:.0f} steps per episode against "
        f"{b[f'steps_first_{early}']:.0f} for a blank table ({verdict}; seed 001: experience "
        f"degraded performance); {later}."
    )
    sections = [
        Section(
            "Setup",
            "Default maze: seed 001 Figure 1 as we read it. Alternative maze (Figure 4, our "
            f"layout):\n\n{ALT_GRID}\nSame start (0, 0) and goal (9, 9); shortest path "
            f"{shortest}. Sparse Q-learning, alpha {cfg.alpha}, gamma {cfg.gamma}, epsilon "
            f"{cfg.epsilon}, 4 moves, reward -10 / +100 / -1.",
        ),
        Section("Seed 001 against this run", tables=[("seed_vs_measured", seed_vs, "")]),
        Section(
            "Without further learning",
            tables=[("zero_shot", zs, "Default-maze table acting on the new maze")],
        ),
        Section(
            "Learning on the new maze (Figures 5, 6)",
            tables=[("transfer", table, "Blank vs experienced table on the new maze")],
            figures=[
                ("steps", steps_fig, "Steps to goal per trial"),
                ("reward", reward_fig, "Total reward per trial"),
            ],
        ),
        Section("Curves", tables=[("curves", curves, "Per-episode means over runs")]),
    ]
    return ExperimentReport(
        name="nav-generalize",
        title="Generalizability of sensor-state Q-learning (seed 001)",
        seeds_doc="seed 001, section VI Generalizability, Figures 4-6",
        config=cfg,
        seeds={
            "pretraining": f"SeedSequence({cfg.seed}).spawn(runs)",
            "new maze": f"SeedSequence({cfg.seed + 1}).spawn(runs), same for both arms",
            "zero_shot": "env and action rng seeded 10000 + run",
        },
        summary=summary,
        sections=sections,
        wall_seconds=time.perf_counter() - t0,
    )


EXPERIMENT = Experiment(
    name="nav-generalize",
    summary="Train on one maze, continue on another vs a blank table (seed 001 Fig. 4-6)",
    config_cls=NavGeneralizeConfig,
    run=run,
    quick={"runs": 3, "pretrain_episodes": 40, "episodes": 30, "zero_shot_episodes": 3},
)
