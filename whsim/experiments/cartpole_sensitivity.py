"""``cartpole-sensitivity``: how the learning rate and the epsilon decay change DQN on CartPole.

Seed 000 (the warehouse multi-robot DQN slides), slide "Discussion -
Sensitivity of Q-Learning" (Figure: Good Training (Left) vs Poor Training
(Right) of Cartpole): "we slightly change two hyper-parameters, the learning
rate and the epsilon decay yet it has a huge impact in training". The seed
gives neither the values nor the curves' numbers; this experiment trains
Gymnasium's CartPole-v1 with the toolkit's DQN (``CARTPOLE_CONFIG``) on a grid
of learning rates x epsilon-decay fractions, all else and the seed equal.

Each cell is evaluated greedily (10 episodes, :func:`policies.learning.dqn.evaluate`)
every ``eval_every`` env steps; reported are its learning curves, the first
step whose evaluation mean reaches 195 (the classic "solved" level) and 475
(CartPole-v1's threshold), and its wall time. Epsilon decays linearly from
1.0 to 0.05 over ``eps_fraction x total_steps`` env steps.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import pandas as pd

from whsim.experiments.base import Experiment, ExperimentReport, Progress, Section, figure_png
from whsim.experiments.navlab import option, rolling

__all__ = ["EXPERIMENT", "CartpoleSensitivityConfig", "run"]


@dataclass(frozen=True)
class CartpoleSensitivityConfig:
    """Config of ``cartpole-sensitivity`` (all other DQN settings: ``CARTPOLE_CONFIG``)."""

    lrs: tuple[float, ...] = option((2.5e-4, 1e-3, 4e-3), "Adam learning rates of the grid.")
    eps_fractions: tuple[float, ...] = option(
        (0.1, 0.5), "Epsilon-decay fractions of the grid (decay over fraction x total steps)."
    )
    total_steps: int = option(50_000, "Env-step budget of every cell.")
    eval_every: int = option(2_500, "Env steps between greedy evaluations.")
    eval_episodes: int = option(10, "Greedy episodes per evaluation.")
    solved: float = option(195.0, "First evaluation level reported (classic CartPole 'solved').")
    target: float = option(475.0, "Second level (CartPole-v1's reward threshold).")
    stop_at_target: bool = option(
        True, "Stop a cell at its first evaluation >= target (saves time)."
    )
    seed: int = option(0, "Seed of every cell's agent and env (same for all cells).")
    eval_seed: int = option(10_000, "Evaluation episode k resets with eval_seed + k.")


def _cell_label(lr: float, frac: float) -> str:
    return f"lr {lr:g}, eps decay {frac:g}"


def _train_cell(
    cfg: CartpoleSensitivityConfig, lr: float, frac: float, progress: Progress, i: int, n: int
):
    import gymnasium as gym

    from policies.learning.dqn import CARTPOLE_CONFIG, DQNAgent, evaluate

    dqn_cfg = replace(CARTPOLE_CONFIG, lr=lr, eps_fraction=frac, seed=cfg.seed)
    env = gym.make("CartPole-v1")
    eval_env = gym.make("CartPole-v1")
    agent = DQNAgent(int(np.prod(env.observation_space.shape)), int(env.action_space.n), dqn_cfg)
    evals: list[dict[str, Any]] = []
    state = {"next": cfg.eval_every, "eval_s": 0.0}

    def do_eval(step: int, episode: int) -> float:
        t = time.perf_counter()
        returns = evaluate(agent, eval_env, cfg.eval_episodes, seed=cfg.eval_seed)
        state["eval_s"] += time.perf_counter() - t
        mean = float(np.mean(returns))
        evals.append(
            {"step": step, "episode": episode, "eval_mean": mean, "eval_min": min(returns)}
        )
        progress(i, n, f"{_cell_label(lr, frac)}: step {step}, greedy mean {mean:.0f}")
        return mean

    def callback(_agent: Any, record: dict[str, Any]) -> bool:
        if record["step"] >= state["next"]:
            state["next"] = (record["step"] // cfg.eval_every + 1) * cfg.eval_every
            mean = do_eval(record["step"], record["episode"] + 1)
            if cfg.stop_at_target and mean >= cfg.target:
                return False
        return True

    t0 = time.perf_counter()
    records = agent.train(env, cfg.total_steps, callback=callback)
    steps = agent.num_steps
    if not evals or evals[-1]["step"] != steps:
        stopped = cfg.stop_at_target and evals and evals[-1]["eval_mean"] >= cfg.target
        if not stopped:
            do_eval(steps, len(records))
    seconds = time.perf_counter() - t0
    env.close()
    eval_env.close()
    episodes = pd.DataFrame(
        {
            "episode": np.arange(1, len(records) + 1),
            "step": [r["step"] for r in records],
            "return": [r["return"] for r in records],
            "epsilon": [r["epsilon"] for r in records],
        }
    )
    return pd.DataFrame(evals), episodes, seconds, steps, state["eval_s"]


def _first_step(evals: pd.DataFrame, level: float) -> int | None:
    hit = evals[evals["eval_mean"] >= level]
    return int(hit["step"].iloc[0]) if len(hit) else None


def run(config: CartpoleSensitivityConfig, progress: Progress) -> ExperimentReport:
    """Run the experiment (see the module docstring)."""
    import torch

    t_start = time.perf_counter()
    cfg = config
    if not cfg.lrs or not cfg.eps_fractions:
        raise ValueError("lrs and eps_fractions need at least one value each")
    cells = [(lr, frac) for frac in cfg.eps_fractions for lr in cfg.lrs]
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # single-threaded torch: identical curves for identical seeds
    try:
        results = []
        for i, (lr, frac) in enumerate(cells):
            results.append((lr, frac, *_train_cell(cfg, lr, frac, progress, i, len(cells))))
            progress(i + 1, len(cells), f"{_cell_label(lr, frac)} done")
    finally:
        torch.set_num_threads(threads)

    rows, eval_frames, ep_frames = [], [], []
    for lr, frac, evals, episodes, seconds, steps, eval_s in results:
        decay_steps = max(1, int(frac * cfg.total_steps))
        rows.append(
            {
                "lr": lr,
                "eps_fraction": frac,
                "eps_decay_steps": decay_steps,
                "first_step_eval_ge_solved": _first_step(evals, cfg.solved),
                "first_step_eval_ge_target": _first_step(evals, cfg.target),
                "best_eval_mean": float(evals["eval_mean"].max()),
                "final_eval_mean": float(evals["eval_mean"].iloc[-1]),
                "train_return_last20": float(episodes["return"].tail(20).mean())
                if len(episodes)
                else float("nan"),
                "episodes": len(episodes),
                "env_steps": steps,
                "wall_s": seconds,
                "eval_s": eval_s,
                "train_steps_per_s": steps / max(seconds - eval_s, 1e-9),
            }
        )
        eval_frames.append(evals.assign(lr=lr, eps_fraction=frac))
        ep_frames.append(episodes.assign(lr=lr, eps_fraction=frac))
    perf = pd.DataFrame(rows)
    eval_curves = pd.concat(eval_frames, ignore_index=True)[
        ["lr", "eps_fraction", "step", "episode", "eval_mean", "eval_min"]
    ]
    train_curves = pd.concat(ep_frames, ignore_index=True)[
        ["lr", "eps_fraction", "episode", "step", "return", "epsilon"]
    ]

    def pivot(column: str) -> pd.DataFrame:
        table = perf.pivot(index="lr", columns="eps_fraction", values=column)
        table.columns = [f"eps decay {c:g}" for c in table.columns]
        return table.reset_index()

    # best: highest greedy mean, then the earliest to the target, then to "solved"
    best = perf.sort_values(
        ["best_eval_mean", "first_step_eval_ge_target", "first_step_eval_ge_solved"],
        ascending=[False, True, True],
        na_position="last",
    ).iloc[0]
    worst = perf.sort_values("best_eval_mean").iloc[0]
    spread = float(best["best_eval_mean"] - worst["best_eval_mean"])
    n_solved = int(perf["first_step_eval_ge_solved"].notna().sum())
    n_target = int(perf["first_step_eval_ge_target"].notna().sum())
    seed_vs = pd.DataFrame(
        [
            {
                "claim": "a slight change of lr and epsilon decay has a huge impact",
                "seed 000": "good vs poor training curve (figure, no numbers)",
                "measured": (
                    f"best cell {_cell_label(best['lr'], best['eps_fraction'])}: greedy mean "
                    f"{best['best_eval_mean']:.0f} (>= {cfg.solved:g} at step "
                    f"{_text(best['first_step_eval_ge_solved'])}); worst cell "
                    f"{_cell_label(worst['lr'], worst['eps_fraction'])}: best greedy mean "
                    f"{worst['best_eval_mean']:.0f}"
                ),
            },
            {
                "claim": f"cells reaching {cfg.solved:g} / {cfg.target:g}",
                "seed 000": "not given",
                "measured": f"{n_solved} / {n_target} of {len(perf)} within "
                f"{cfg.total_steps} steps",
            },
        ]
    )
    summary = (
        f"CartPole-v1, DQN (CARTPOLE_CONFIG, seed {cfg.seed}) on a {len(cfg.lrs)} x "
        f"{len(cfg.eps_fractions)} grid of learning rates {list(cfg.lrs)} x epsilon-decay "
        f"fractions {list(cfg.eps_fractions)} of {cfg.total_steps} steps. {n_solved} of "
        f"{len(perf)} cells reach a greedy mean >= {cfg.solved:g}, {n_target} reach >= "
        f"{cfg.target:g}. Best: {_cell_label(best['lr'], best['eps_fraction'])} (best greedy "
        f"mean {best['best_eval_mean']:.0f}, >= {cfg.solved:g} at step "
        f"{_text(best['first_step_eval_ge_solved'])}, >= {cfg.target:g} at step "
        f"{_text(best['first_step_eval_ge_target'])}); worst: "
        f"{_cell_label(worst['lr'], worst['eps_fraction'])} (best greedy mean "
        f"{worst['best_eval_mean']:.0f}). "
        + (
            "As seed 000 says, the same algorithm on the same seed trains well or poorly "
            "depending on these two settings"
            if spread >= 0.5 * cfg.solved
            else "Unlike seed 000's good-vs-poor pair, the grid's best greedy means are close"
        )
        + f" (spread of best greedy means {spread:.0f}); one seed per cell, so differences "
        "between neighbouring cells are partly seed noise."
    )
    sections = [
        Section(
            "Setup",
            "Gymnasium CartPole-v1 (500-step limit). Agent: policies.learning.dqn "
            "CARTPOLE_CONFIG (MLP [64, 64], gamma 0.99, batch 64, replay 50k, learning starts "
            "1000, hard target copy every 500 steps, Huber loss, epsilon 1.0 -> 0.05) with "
            "only lr and eps_fraction changed per cell. Greedy evaluation: "
            f"{cfg.eval_episodes} episodes (reset seeds {cfg.eval_seed} + k) at the first "
            f"episode end after every {cfg.eval_every} env steps and at the end"
            + (
                f"; a cell stops at its first evaluation >= {cfg.target:g}."
                if cfg.stop_at_target
                else "."
            ),
        ),
        Section(
            "Seed 000 against this run",
            tables=[("seed_vs_measured", seed_vs, "Seed 000's claim and our measurement")],
        ),
        Section(
            "Sensitivity grid",
            "Steps are env steps at the evaluation; empty: never reached within the budget. "
            "Wall time includes the evaluations (eval_s).",
            tables=[
                ("grid", perf, "Every cell of the grid"),
                (
                    "first_step_solved",
                    pivot("first_step_eval_ge_solved"),
                    f"First step with greedy mean >= {cfg.solved:g} (rows: lr)",
                ),
                ("best_eval", pivot("best_eval_mean"), "Best greedy mean (rows: lr)"),
            ],
            figures=[
                ("eval_curves", _eval_fig(eval_curves, cfg), "Greedy evaluation curves"),
                ("train_curves", _train_fig(train_curves, cfg), "Training episode returns"),
            ],
        ),
        Section(
            "Curves",
            tables=[
                ("eval_curves", eval_curves, "Greedy evaluations of every cell"),
                ("train_curves", train_curves, "Training episodes of every cell"),
            ],
        ),
    ]
    return ExperimentReport(
        name="cartpole-sensitivity",
        title="Sensitivity of DQN on CartPole to learning rate and epsilon decay (seed 000)",
        seeds_doc="seed 000 (warehouse DQN slides), 'Discussion - Sensitivity of Q-Learning'",
        config=cfg,
        seeds={
            "agent": cfg.seed,
            "env_first_reset": cfg.seed,
            "eval_resets": f"{cfg.eval_seed} + k",
            "note": "every cell uses the same seeds; torch single-threaded",
        },
        summary=summary,
        sections=sections,
        wall_seconds=time.perf_counter() - t_start,
    )


def _text(value: Any) -> str:
    if value is None or (isinstance(value, float) and np.isnan(value)):
        return "never"
    return str(int(value))


def _panels(cfg: CartpoleSensitivityConfig):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(cfg.eps_fractions)
    fig, axes = plt.subplots(1, n, figsize=(5.5 * n, 3.8), squeeze=False, sharey=True)
    return fig, axes[0]


def _eval_fig(curves: pd.DataFrame, cfg: CartpoleSensitivityConfig) -> bytes:
    fig, axes = _panels(cfg)
    for ax, frac in zip(axes, cfg.eps_fractions, strict=True):
        for lr in cfg.lrs:
            c = curves[(curves["lr"] == lr) & (curves["eps_fraction"] == frac)]
            ax.plot(c["step"], c["eval_mean"], marker="o", ms=3, lw=1.3, label=f"lr {lr:g}")
        ax.axhline(cfg.solved, color="0.4", ls="--", lw=1, label=f"{cfg.solved:g}")
        ax.axhline(cfg.target, color="red", ls="--", lw=1, label=f"{cfg.target:g}")
        ax.set_title(f"eps decay over {frac:g} x {cfg.total_steps} steps")
        ax.set_xlabel("env step")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    axes[0].set_ylabel(f"greedy mean return ({cfg.eval_episodes} episodes)")
    return figure_png(fig)


def _train_fig(curves: pd.DataFrame, cfg: CartpoleSensitivityConfig) -> bytes:
    fig, axes = _panels(cfg)
    for ax, frac in zip(axes, cfg.eps_fractions, strict=True):
        for lr in cfg.lrs:
            c = curves[(curves["lr"] == lr) & (curves["eps_fraction"] == frac)]
            ax.plot(c["step"], rolling(c["return"].to_numpy(float), 20), lw=1.3, label=f"lr {lr:g}")
        ax.set_title(f"eps decay over {frac:g} x {cfg.total_steps} steps")
        ax.set_xlabel("env step")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    axes[0].set_ylabel("training return (20-episode mean)")
    return figure_png(fig)


EXPERIMENT = Experiment(
    name="cartpole-sensitivity",
    summary="DQN on CartPole-v1: learning rate x epsilon decay grid (seed 000 sensitivity slide)",
    config_cls=CartpoleSensitivityConfig,
    run=run,
    quick={
        "lrs": (1e-3, 4e-3),
        "eps_fractions": (0.1,),
        "total_steps": 3_000,
        "eval_every": 1_500,
        "eval_episodes": 3,
    },
)
