"""``arm-rewards``: reward functions r1/r2/r3 on seed 002's planar arms (projects 1-2).

Seed 002, section 5 (Eqs. 4-6) and Figs. 3 and 5: the normalized average
reward per epoch of a Q-Learning (Q-table) agent on the 1-DOF robot (r1 vs r2,
Fig. 3b) and the 2-DOF robot (r2 vs r3, Fig. 5b); the seed finds r2 better
than r1 and r3 better than r2, and trains them in 6.9 and 7.4 min (Table 4).

Table 4 also gives REINFORCE times for these projects (6.8 and 11.7 min):
:func:`train_reinforce_planar` runs Algorithm 1 with Table 2's settings and
r3 once per project for that column.

Here every reward runs on both projects with tabular Q-learning
(:class:`~policies.learning.tabular.QLearner` on a dense table over the
discretised joint angles, ``ArmEnv.state_index``); goal and obstacle are fixed,
so the joint grid is the whole state. The seed gives no Q-table
hyper-parameters: alpha, gamma and epsilon below are chosen. Curves are
normalized per reward (min-max of the mean curve), as the seed's figures are,
because the three rewards have different scales; the success rate is the
scale-free comparison.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import pandas as pd

from whsim.experiments.base import Experiment, ExperimentReport, Progress, Section
from whsim.experiments.navlab import option, rolling

__all__ = ["EXPERIMENT", "ArmRewardsConfig", "run", "train_reinforce_planar", "train_tabular"]

SEED_TIMES_MIN = {1: 6.9, 2: 7.4}
"""Seed 002 Table 4, Q-Learning column, minutes."""
SEED_REINFORCE_MIN = {1: 6.8, 2: 11.7}
"""Seed 002 Table 4, REINFORCE column, minutes."""


@dataclass(frozen=True)
class ArmRewardsConfig:
    """Config of ``arm-rewards`` (seed 002 section 5, Figs. 3 and 5)."""

    projects: tuple[int, ...] = option((1, 2), "Test projects (1: 1-DOF, 2: 2-DOF planar arm).")
    rewards: tuple[str, ...] = option(("r1", "r2", "r3"), "Reward functions (Eqs. 4-6).")
    runs: int = option(5, "Independent runs per (project, reward).")
    episodes: int = option(300, "Training episodes per run.")
    alpha: float = option(0.2, "Q-learning step size (chosen; the seed gives none).")
    gamma: float = option(0.9, "Discount factor (chosen).")
    epsilon: float = option(0.1, "Exploration rate (chosen).")
    max_steps: int = option(70, "T, actions per episode (seed 002 Table 2).")
    window: int = option(10, "Rolling window of the plotted curves (episodes).")
    seed: int = option(0, "Root seed; run k of a cell uses SeedSequence(seed) child k.")
    reinforce_epochs: int = option(
        50, "REINFORCE (Table 2) epochs per project with r3 for Table 4's column; 0: skip."
    )
    reinforce_trajectories: int = option(30, "REINFORCE trajectories per epoch (Table 2: 30).")
    reinforce_lr: float = option(0.0005, "REINFORCE learning rate (Table 2).")


def train_tabular(
    project: int,
    reward: str,
    episodes: int,
    alpha: float,
    gamma: float,
    epsilon: float,
    max_steps: int,
    seed: np.random.SeedSequence | int,
) -> dict[str, object]:
    """Tabular Q-learning on ``ArmEnv(project, reward)``; per-episode curves and a greedy test.

    Returns:
        ``returns``, ``success``, ``lengths`` (arrays over episodes),
        ``greedy_success``, ``greedy_steps``, ``seconds``.
    """
    from policies.learning.tabular import DenseQTable, QLearner
    from whsim.envs.arm import ArmEnv

    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    env_ss, agent_ss = ss.spawn(2)
    env = ArmEnv(project=project, reward=reward, max_steps=max_steps)
    learner = QLearner(
        DenseQTable(env.n_states, int(env.action_space.n)),
        alpha=alpha,
        gamma=gamma,
        epsilon=epsilon,
        rng=np.random.default_rng(agent_ss),
    )
    env_seed = int(env_ss.generate_state(1)[0])
    t0 = time.perf_counter()
    returns = np.zeros(episodes)
    success = np.zeros(episodes, dtype=bool)
    lengths = np.zeros(episodes, dtype=np.int64)
    for ep in range(episodes):
        env.reset(seed=env_seed + ep)
        s = env.state_index()
        total, n = 0.0, 0
        while True:
            a = learner.act(s)
            _, r, term, trunc, info = env.step(a)
            s2 = env.state_index()
            learner.update(s, a, r, s2, term, trunc)
            total += r
            n += 1
            s = s2
            if term or trunc:
                break
        returns[ep], success[ep], lengths[ep] = total, bool(info["is_success"]), n
    seconds = time.perf_counter() - t0
    env.reset(seed=env_seed)
    steps, ok = 0, False
    for steps in range(1, max_steps + 1):  # noqa: B007 - steps is the result
        _, _, term, trunc, info = env.step(learner.greedy(env.state_index()))
        if term or trunc:
            ok = bool(info["is_success"])
            break
    return {
        "returns": returns,
        "success": success,
        "lengths": lengths,
        "greedy_success": ok,
        "greedy_steps": steps,
        "seconds": seconds,
    }


def train_reinforce_planar(
    project: int, epochs: int, trajectories: int, lr: float, max_steps: int, seed: int
) -> dict[str, object]:
    """Seed 002 Algorithm 1 with Table 2's settings (gamma 0.3, network (100, 300)), r3.

    Returns:
        ``seconds``, ``success`` (per-epoch training success rate), ``first_90``
        (first epoch whose trajectories succeed >= 90%, or None).
    """
    import torch

    from policies.learning.reinforce import ReinforceAgent, ReinforceConfig
    from whsim.envs.arm import ArmEnv

    torch.set_num_threads(1)
    env = ArmEnv(project=project, reward="r3", max_steps=max_steps)
    agent = ReinforceAgent(
        int(env.observation_space.shape[0]),
        int(env.action_space.n),
        ReinforceConfig(
            hidden_sizes=(100, 300),
            lr=lr,
            gamma=0.3,
            trajectories_per_epoch=trajectories,
            epochs=epochs,
            baseline=None,
            normalize_returns=True,
            max_steps=max_steps,
            seed=seed,
        ),
    )
    t0 = time.perf_counter()
    history = agent.train(env)
    seconds = time.perf_counter() - t0
    success = np.array([h["success_rate"] for h in history], dtype=float)
    hits = np.flatnonzero(success >= 0.9)
    return {
        "seconds": seconds,
        "success": success,
        "first_90": int(hits[0]) + 1 if hits.size else None,
    }


def _normalized(curve: np.ndarray) -> np.ndarray:
    lo, hi = float(curve.min()), float(curve.max())
    return (curve - lo) / (hi - lo) if hi > lo else np.zeros_like(curve)


def _first_at(curve: np.ndarray, level: float) -> int | None:
    hits = np.flatnonzero(curve >= level)
    return int(hits[0]) + 1 if hits.size else None


def run(config: ArmRewardsConfig, progress: Progress) -> ExperimentReport:
    """Run the experiment (see the module docstring)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from whsim.envs.arm import PLANAR
    from whsim.experiments.base import figure_png

    t0 = time.perf_counter()
    cfg = config
    cells = [(p, r) for p in cfg.projects for r in cfg.rewards]
    total = len(cells) * cfg.runs
    done = 0
    rows, curve_rows, results = [], [], {}
    root = np.random.SeedSequence(cfg.seed)
    run_seeds = root.spawn(cfg.runs)
    for project, reward in cells:
        outs = []
        for k in range(cfg.runs):
            outs.append(
                train_tabular(
                    project,
                    reward,
                    cfg.episodes,
                    cfg.alpha,
                    cfg.gamma,
                    cfg.epsilon,
                    cfg.max_steps,
                    run_seeds[k],
                )
            )
            done += 1
            progress(done, total, f"project {project} {reward} run {k + 1}")
        ret = np.stack([o["returns"] for o in outs])
        suc = np.stack([o["success"] for o in outs]).astype(float)
        results[(project, reward)] = (ret.mean(0), suc.mean(0))
        tail = max(1, min(50, cfg.episodes // 5))
        succ_curve = rolling(suc.mean(0), cfg.window)
        rows.append(
            {
                "project": project,
                "reward": reward,
                "success_rate_tail": float(suc[:, -tail:].mean()),
                "greedy_success": float(np.mean([o["greedy_success"] for o in outs])),
                "greedy_steps": float(np.mean([o["greedy_steps"] for o in outs])),
                "episodes_to_90pct": _first_at(succ_curve, 0.9),
                "mean_return_tail": float(ret[:, -tail:].mean()),
                "seconds_per_run": float(np.mean([o["seconds"] for o in outs])),
            }
        )
        for ep in range(cfg.episodes):
            curve_rows.append(
                {
                    "project": project,
                    "reward": reward,
                    "episode": ep + 1,
                    "mean_return": float(ret[:, ep].mean()),
                    "success_rate": float(suc[:, ep].mean()),
                }
            )
    perf = pd.DataFrame(rows)
    curves = pd.DataFrame(curve_rows)

    figures = []
    for project in cfg.projects:
        fig, axes = plt.subplots(1, 2, figsize=(11, 3.8))
        for reward in cfg.rewards:
            mean_ret, mean_suc = results[(project, reward)]
            x = np.arange(1, cfg.episodes + 1)
            axes[0].plot(x, _normalized(rolling(mean_ret, cfg.window)), label=reward, lw=1.3)
            axes[1].plot(x, rolling(mean_suc, cfg.window), label=reward, lw=1.3)
        axes[0].set_ylabel("normalized average reward")
        axes[1].set_ylabel("success rate")
        for ax in axes:
            ax.set_xlabel("episode")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
        fig.suptitle(
            f"Q-table agent, project {project} ({project}-DOF), mean of {cfg.runs} runs, "
            f"rolling {cfg.window} (seed 002 Fig. {3 if project == 1 else 5}b)"
        )
        figures.append((f"rewards_project{project}", figure_png(fig), f"Project {project}"))

    def cell(project: int, reward: str, key: str) -> float:
        sel = perf[(perf.project == project) & (perf.reward == reward)]
        return float(sel[key].iloc[0]) if len(sel) else float("nan")

    seed_rows = []
    if 1 in cfg.projects and {"r1", "r2"} <= set(cfg.rewards):
        seed_rows.append(
            {
                "item": "Fig. 3b, project 1: r1 vs r2",
                "seed 002": "r2 better than r1",
                "measured": f"tail success r1 {cell(1, 'r1', 'success_rate_tail'):.2f}, "
                f"r2 {cell(1, 'r2', 'success_rate_tail'):.2f}",
            }
        )
    if 2 in cfg.projects and {"r2", "r3"} <= set(cfg.rewards):
        seed_rows.append(
            {
                "item": "Fig. 5b, project 2: r2 vs r3",
                "seed 002": "r3 better, but more drops (obstacle on the direct path)",
                "measured": f"tail success r2 {cell(2, 'r2', 'success_rate_tail'):.2f}, "
                f"r3 {cell(2, 'r3', 'success_rate_tail'):.2f}",
            }
        )
    time_rows = []
    for project in cfg.projects:
        sel = perf[perf.project == project]
        time_rows.append(
            {
                "project": f"{project}: {project}-DOF planar arm",
                "seed_q_learning_min": SEED_TIMES_MIN.get(project),
                "measured_q_learning_s_per_run": float(sel.seconds_per_run.mean()),
                "episodes_per_run": cfg.episodes,
            }
        )
        seed_rows.append(
            {
                "item": f"Table 4, project {project}, Q-Learning",
                "seed 002": f"{SEED_TIMES_MIN.get(project)} min",
                "measured": f"{float(sel.seconds_per_run.mean()):.1f} s per run of "
                f"{cfg.episodes} episodes",
            }
        )
    for row in time_rows:
        row["seed_reinforce_min"] = None
        row["measured_reinforce_s"] = None
        row["reinforce_first_epoch_90pct"] = None
        row["reinforce_last_epoch_success"] = None
    if cfg.reinforce_epochs > 0:
        for row, project in zip(time_rows, cfg.projects, strict=True):
            out = train_reinforce_planar(
                project,
                cfg.reinforce_epochs,
                cfg.reinforce_trajectories,
                cfg.reinforce_lr,
                cfg.max_steps,
                cfg.seed,
            )
            row["seed_reinforce_min"] = SEED_REINFORCE_MIN.get(project)
            row["measured_reinforce_s"] = float(out["seconds"])
            row["reinforce_first_epoch_90pct"] = out["first_90"]
            row["reinforce_last_epoch_success"] = float(out["success"][-1])
            seed_rows.append(
                {
                    "item": f"Table 4, project {project}, REINFORCE",
                    "seed 002": f"{SEED_REINFORCE_MIN.get(project)} min",
                    "measured": f"{out['seconds']:.1f} s for {cfg.reinforce_epochs} x "
                    f"{cfg.reinforce_trajectories} trajectories (r3); "
                    + (
                        f"90% of an epoch's trajectories succeed first at epoch {out['first_90']}"
                        if out["first_90"] is not None
                        else "no epoch reaches 90% success"
                    )
                    + f", last epoch {out['success'][-1]:.2f}",
                }
            )
    times = pd.DataFrame(time_rows)
    seed_vs = pd.DataFrame(seed_rows)

    best = perf.sort_values("success_rate_tail", ascending=False).groupby("project").head(1)
    summary = (
        "Tabular Q-learning on seed 002's planar arms, every reward on every project, "
        f"{cfg.runs} runs x {cfg.episodes} episodes. Best reward by tail success rate: "
        + "; ".join(
            f"project {int(r.project)}: {r.reward} ({r.success_rate_tail:.2f} tail success, "
            f"greedy success {r.greedy_success:.2f})"
            for r in best.itertuples()
        )
        + ". Training takes "
        + ", ".join(
            f"{r.measured_q_learning_s_per_run:.1f} s per run on project {r.project[0]}"
            for r in times.itertuples()
        )
        + " (seed 002: 6.9 / 7.4 min)."
    )
    geometry = "; ".join(
        f"project {p}: links {PLANAR[p]['links']} m, limits {PLANAR[p]['limits_deg']} deg, "
        f"goal pose {PLANAR[p]['goal_deg']} deg, obstacle {tuple(round(float(v), 3) for v in PLANAR[p]['obstacle'])}, "  # noqa: E501
        f"step {PLANAR[p]['step_deg']} deg"
        for p in cfg.projects
    )
    sections = [
        Section(
            "Setup",
            f"Planar arms in z = 0, start pose all joints 0. {geometry}. Goal tolerance, "
            "obstacle radius and clearance are the ArmEnv constants (0.05, 0.05, 0.02 m). "
            "Rewards: r1 k=10, k1=1, k2=0.5, c=0 (chosen); r2/r3 k_s=100, k_o=70, r_infl=0.5 m; "
            "B_goal 400, P_collision -400, P_joint -400 (seed 002 Table 2). Q-learning "
            f"alpha {cfg.alpha}, gamma {cfg.gamma}, epsilon {cfg.epsilon} (chosen), "
            "table initialised to 0, state = joint grid index. Table 4's REINFORCE column: "
            f"Algorithm 1 with Table 2's settings ({cfg.reinforce_epochs} x "
            f"{cfg.reinforce_trajectories}, alpha {cfg.reinforce_lr}, gamma 0.3, network "
            "(100, 300)) with r3, one run per project (0 epochs: skipped).",
        ),
        Section(
            "Seed 002 against this run",
            tables=[("seed_vs_measured", seed_vs, "Seed 002's findings and ours")],
        ),
        Section(
            "Reward comparison (Figs. 3 and 5)",
            "tail = the last fifth of the episodes (at most 50); greedy = one epsilon-0 "
            "episode after training; episodes_to_90pct = first episode at which the rolling "
            "success rate (mean over runs) reaches 0.9.",
            tables=[("performance", perf, "Per project and reward")],
            figures=figures,
        ),
        Section(
            "Training time (Table 4, projects 1-2)",
            tables=[("training_time", times, "Measured here vs seed 002 Table 4")],
        ),
        Section("Curves", tables=[("curves", curves, "Per-episode means over runs")]),
    ]
    return ExperimentReport(
        name="arm-rewards",
        title="Reward functions r1/r2/r3 on planar arms (seed 002, projects 1-2)",
        seeds_doc="seed 002 (RL control of a robot manipulator), section 5, Figs. 3, 5, Table 4",
        config=cfg,
        seeds={
            "root": cfg.seed,
            "run_k": "SeedSequence(seed).spawn(runs)[k] -> (env reset seeds, learner rng); "
            "the same seeds for every (project, reward)",
        },
        summary=summary,
        sections=sections,
        wall_seconds=time.perf_counter() - t0,
    )


EXPERIMENT = Experiment(
    name="arm-rewards",
    summary="Rewards r1/r2/r3 with Q-tables on 1- and 2-DOF arms (seed 002 Figs. 3, 5)",
    config_cls=ArmRewardsConfig,
    run=run,
    quick={"runs": 2, "episodes": 40, "reinforce_epochs": 2, "reinforce_trajectories": 3},
)
