"""``her-bitflip``: DQN vs DQN + Hindsight Experience Replay on n-bit flipping.

Seed 000, section Extensions and Future Work - HER: Hindsight Experience
Replay on the bit-flipping task (the seed replicates n = 11 with DDQN and
DDQN + HER). Reference: Andrychowicz et al. 2017, section 3.1 and Figure 1,
where DQN alone fails beyond about n = 13 bits and DQN + HER solves n up to
50. This run sweeps n; each cell trains double DQN with and without HER
(future, k = 4; optionally final) for budget_per_bit * n env steps and
measures the greedy success rate over training on a fixed evaluation set.

Everything is trained with the toolkit: :func:`policies.learning.goal.train_goal_dqn`
(the episodic loop), :class:`policies.learning.her.HerRelabeler` (the
relabelling) and :class:`policies.learning.dqn.DQNAgent` (the learner), on
:class:`whsim.envs.bitflip.BitFlipEnv` (episodes of ``n`` flips, reward -1
until the state equals the goal, terminated on success). The methods of one
``(n, seed)`` pair share the same seeds, so they differ only by the replay.

Budget: ``budget_per_bit * n`` env steps per cell (linear in n; the HER paper
trains far longer at n = 50, so the largest n this budget solves is reported
as measured, not assumed). Evaluation protocol (:func:`policies.learning.goal.evaluate_goal`):
``eval_episodes`` greedy episodes on a fresh ``BitFlipEnv(n)``, episode ``k``
reset with ``eval_seed + k`` (disjoint from the training seeds), after each
of ``eval_points`` equal slices of the budget (at the first episode end past
the mark; the last one exactly at the budget).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from whsim.experiments.base import Experiment, ExperimentReport, Progress, Section
from whsim.experiments.navlab import option

__all__ = ["EXPERIMENT", "METHODS", "HerBitflipConfig", "run"]

METHODS: dict[str, tuple[str, str | None]] = {
    "dqn": ("DQN", None),
    "her-future": ("DQN+HER (future)", "future"),
    "her-final": ("DQN+HER (final)", "final"),
}
"""Method key -> (table label, HER strategy or None for plain DQN)."""

PAPER_DQN_FAILS_BEYOND = 13
PAPER_HER_SOLVES_UP_TO = 50
SEED_N = 11


@dataclass(frozen=True)
class HerBitflipConfig:
    """Config of ``her-bitflip`` (DQN settings of ``tests/test_her_dqn.py``)."""

    n_bits: tuple[int, ...] = option((5, 11, 15, 20, 25), "Numbers of bits n swept (seed: 11).")
    budget_per_bit: int = option(600, "Env steps per bit: a cell trains budget_per_bit * n steps.")
    seeds: int = option(2, "Training seeds per (n, method) cell.")
    seed: int = option(0, "Root seed; training seed i is seed + i (shared by the methods).")
    final_strategy: bool = option(True, "Also run HER with the 'final' strategy.")
    her_k: int = option(4, "Relabels per transition of the 'future' strategy (paper: 4).")
    eval_episodes: int = option(100, "Greedy evaluation episodes per evaluation point.")
    eval_points: int = option(12, "Evaluation points over a cell's budget (the curve).")
    eval_seed: int = option(10_000, "Evaluation episode k resets with eval_seed + k.")
    threshold: float = option(0.9, "Success rate that counts as solved (steps-to-threshold).")
    hidden: int = option(256, "Width of the Q-network's one hidden layer (HER paper: 256).")
    lr: float = option(1e-3, "Adam learning rate.")
    gamma: float = option(0.98, "Discount factor (HER paper: 0.98).")
    batch_size: int = option(128, "Minibatch size (HER paper: 128).")
    buffer_size: int = option(50_000, "Replay capacity (transitions, relabels included).")
    learning_starts: int = option(200, "Env steps before the first gradient step.")
    tau: float = option(0.05, "Soft target-update rate per env step.")
    eps_start: float = option(0.3, "Exploration epsilon at step 0.")
    eps_end: float = option(0.05, "Exploration epsilon after the decay.")
    eps_fraction: float = option(0.5, "Fraction of the budget over which epsilon decays.")

    def __post_init__(self) -> None:
        object.__setattr__(self, "n_bits", tuple(int(n) for n in self.n_bits))
        problems = []
        if not self.n_bits or min(self.n_bits) < 1:
            problems.append(f"n_bits: need one or more values >= 1, got {self.n_bits}")
        if len(set(self.n_bits)) != len(self.n_bits):
            problems.append(f"n_bits: values repeat in {self.n_bits}")
        for name in ("budget_per_bit", "seeds", "eval_episodes", "eval_points", "hidden"):
            if int(getattr(self, name)) < 1:
                problems.append(f"{name}: must be >= 1, got {getattr(self, name)}")
        if self.her_k < 1:
            problems.append(f"her_k: must be >= 1, got {self.her_k}")
        if not 0.0 < self.threshold <= 1.0:
            problems.append(f"threshold: must be in (0, 1], got {self.threshold}")
        if problems:
            raise ValueError("; ".join(problems))

    @property
    def methods(self) -> tuple[str, ...]:
        """The method keys this config runs (see :data:`METHODS`)."""
        return ("dqn", "her-future") + (("her-final",) if self.final_strategy else ())


@dataclass
class _Cell:
    n: int
    method: str
    seed: int
    budget: int
    steps: list[int]
    success: list[float]
    train_seconds: float
    eval_seconds: float

    def first_reach(self, threshold: float) -> int | None:
        for step, rate in zip(self.steps, self.success, strict=True):
            if rate >= threshold:
                return step
        return None


def _train_cell(cfg: HerBitflipConfig, n: int, method: str, seed: int) -> _Cell:
    from policies.learning.dqn import DQNAgent, DQNConfig
    from policies.learning.goal import evaluate_goal, train_goal_dqn
    from policies.learning.her import HerRelabeler
    from whsim.envs.bitflip import BitFlipEnv

    budget = cfg.budget_per_bit * n
    dqn = DQNConfig(
        hidden=(cfg.hidden,),
        lr=cfg.lr,
        gamma=cfg.gamma,
        batch_size=cfg.batch_size,
        buffer_size=cfg.buffer_size,
        learning_starts=cfg.learning_starts,
        train_freq=1,
        gradient_steps=1,
        tau=cfg.tau,
        double=True,
        eps_start=cfg.eps_start,
        eps_end=cfg.eps_end,
        eps_fraction=cfg.eps_fraction,
        seed=seed,
    )
    env = BitFlipEnv(n)
    agent = DQNAgent(2 * n, n, dqn)
    strategy = METHODS[method][1]
    her = None
    if strategy is not None:
        her = HerRelabeler(
            env.compute_reward,
            strategy,
            cfg.her_k,
            rng=np.random.default_rng(seed),
            terminal_fn=lambda ag, g, info: env.compute_reward(ag, g, info) == 0,
        )
    marks = [budget * (j + 1) // cfg.eval_points for j in range(cfg.eval_points)]
    steps: list[int] = []
    success: list[float] = []
    eval_seconds = 0.0

    def callback(agent_: Any, record: dict[str, Any]) -> None:
        nonlocal eval_seconds
        if len(steps) < len(marks) and record["step"] >= marks[len(steps)]:
            t_eval = time.perf_counter()
            rate = evaluate_goal(agent_, BitFlipEnv(n), cfg.eval_episodes, cfg.eval_seed)
            eval_seconds += time.perf_counter() - t_eval
            steps.append(int(record["step"]))
            success.append(float(rate))
            # Marks passed within the same episode share this evaluation.
            while len(steps) < len(marks) and record["step"] >= marks[len(steps)]:
                steps.append(int(record["step"]))
                success.append(float(rate))

    t0 = time.perf_counter()
    train_goal_dqn(env, agent, budget, her, seed=seed, callback=callback)
    total = time.perf_counter() - t0
    return _Cell(n, method, seed, budget, steps, success, total - eval_seconds, eval_seconds)


def run(config: HerBitflipConfig, progress: Progress) -> ExperimentReport:
    """Run the experiment (see the module docstring)."""
    import torch

    t0 = time.perf_counter()
    cfg = config
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # identical reductions run to run: reproducible tables
    cells: list[_Cell] = []
    train_seeds = [cfg.seed + i for i in range(cfg.seeds)]
    jobs = [(n, m, s) for n in cfg.n_bits for m in cfg.methods for s in train_seeds]
    try:
        for done, (n, method, seed) in enumerate(jobs):
            progress(done, len(jobs), f"n={n} {method} seed {seed}")
            cells.append(_train_cell(cfg, n, method, seed))
        progress(len(jobs), len(jobs), "done")
    finally:
        torch.set_num_threads(threads)

    results = _results(cfg, cells)
    by_n = results.pivot(index="n", columns="method", values="final_success_mean")
    by_n = by_n[[METHODS[m][0] for m in cfg.methods]].reset_index()
    by_n.columns.name = None
    by_n.insert(1, "budget_steps", [cfg.budget_per_bit * n for n in by_n["n"]])
    curves = pd.DataFrame(
        [
            {
                "n": c.n,
                "method": METHODS[c.method][0],
                "seed": c.seed,
                "step": step,
                "success": rate,
            }
            for c in cells
            for step, rate in zip(c.steps, c.success, strict=True)
        ]
    )
    timing = pd.DataFrame(
        [
            {
                "n": c.n,
                "method": METHODS[c.method][0],
                "seed": c.seed,
                "budget_steps": c.budget,
                "train_seconds": c.train_seconds,
                "eval_seconds": c.eval_seconds,
                "steps_per_second": c.budget / max(c.train_seconds, 1e-9),
            }
            for c in cells
        ]
    )
    seed_vs = _seed_vs_measured(cfg, results)
    label_her = METHODS["her-future"][0]
    solved_dqn = _largest_solved(cfg, results, "DQN")
    solved_her = _largest_solved(cfg, results, label_her)
    her_row = results[results["method"] == label_her].set_index("n")["final_success_mean"]
    dqn_row = results[results["method"] == "DQN"].set_index("n")["final_success_mean"]
    summary = (
        f"Bit flipping with n in {list(cfg.n_bits)}, {cfg.budget_per_bit} env steps per bit, "
        f"{cfg.seeds} seed(s) per cell, greedy success over {cfg.eval_episodes} fixed "
        f"evaluation episodes. Final success, DQN: "
        + ", ".join(f"n={n}: {dqn_row[n]:.2f}" for n in cfg.n_bits)
        + f"; {label_her}: "
        + ", ".join(f"n={n}: {her_row[n]:.2f}" for n in cfg.n_bits)
        + ". Largest n solved (mean final success >= "
        f"{cfg.threshold:g}): DQN {_n_text(solved_dqn)}, {label_her} {_n_text(solved_her)} "
        f"(HER paper: DQN fails beyond ~{PAPER_DQN_FAILS_BEYOND}, HER solves up to "
        f"{PAPER_HER_SOLVES_UP_TO}; n > {max(cfg.n_bits)} was not run)."
    )
    sections = [
        Section(
            "Setup",
            "Env: BitFlipEnv(n): state and goal drawn uniformly (distinct) per reset, action i "
            "flips bit i, reward -1 until the state equals the goal (0 then, and the episode "
            "terminates), episodes truncated after n flips. Learner: double DQN, one hidden "
            f"layer of {cfg.hidden} ReLU units, Adam lr {cfg.lr:g}, gamma {cfg.gamma:g}, batch "
            f"{cfg.batch_size}, replay {cfg.buffer_size} transitions, learning starts after "
            f"{cfg.learning_starts} steps, one gradient step per env step, soft target updates "
            f"tau {cfg.tau:g}, epsilon {cfg.eps_start:g} -> {cfg.eps_end:g} over "
            f"{cfg.eps_fraction:g} of the budget. HER: strategy future with k = {cfg.her_k} "
            "(each transition stored with k relabels drawn from later achieved goals of its "
            "episode)"
            + (
                "; strategy final relabels each transition once with the episode's last state"
                if cfg.final_strategy
                else ""
            )
            + "; a relabelled transition that reaches its goal is terminal.\n\n"
            f"Budget: {cfg.budget_per_bit} * n env steps per cell. Evaluation: "
            f"{cfg.eval_episodes} greedy episodes, episode k reset with {cfg.eval_seed} + k, "
            f"at {cfg.eval_points} points over the budget. Steps to {cfg.threshold:g}: the env "
            "step of the first evaluation at or above the threshold (per seed; the mean over "
            "the seeds that reached it). Training seed i = "
            f"{cfg.seed} + i, used by every method.",
        ),
        Section(
            "Seed 000 and the HER paper against this run",
            tables=[("seed_vs_measured", seed_vs, "What the seed and the paper report, and ours")],
        ),
        Section(
            "Success by n and method",
            tables=[
                ("success_by_n", by_n, "Final greedy success rate, mean over seeds"),
                ("results", results, "Per cell: final success over seeds, steps to threshold"),
            ],
            figures=[
                ("success_vs_n", _success_vs_n_figure(cfg, results), "Final success vs n"),
                ("success_curves", _curves_figure(cfg, curves), "Greedy success over training"),
            ],
        ),
        Section(
            "Curves and timing",
            "Wall times depend on the machine and its load; they are kept out of the other "
            "tables so that those are reproducible.",
            tables=[
                ("curves", curves, "Greedy success at each evaluation point"),
                ("timing", timing, "Training and evaluation wall time per cell"),
            ],
        ),
    ]
    return ExperimentReport(
        name="her-bitflip",
        title="DQN vs DQN + HER on n-bit flipping (seed 000, Extensions: HER)",
        seeds_doc=(
            "seed 000, Extensions and Future Work - HER (bit flipping, n = 11); "
            "Andrychowicz et al. 2017, section 3.1, Figure 1"
        ),
        config=cfg,
        seeds={
            "training": train_seeds,
            "per_cell": "DQNConfig.seed, env.reset/action_space seed and HER rng "
            "default_rng = training seed",
            "evaluation": f"episode k resets with {cfg.eval_seed} + k",
            "torch_threads": 1,
        },
        summary=summary,
        sections=sections,
        wall_seconds=time.perf_counter() - t0,
    )


def _results(cfg: HerBitflipConfig, cells: list[_Cell]) -> pd.DataFrame:
    rows = []
    for n in cfg.n_bits:
        for method in cfg.methods:
            group = [c for c in cells if c.n == n and c.method == method]
            finals = np.array([c.success[-1] for c in group])
            reach = [c.first_reach(cfg.threshold) for c in group]
            hit = [r for r in reach if r is not None]
            rows.append(
                {
                    "n": n,
                    "method": METHODS[method][0],
                    "budget_steps": group[0].budget,
                    "seeds": len(group),
                    "final_success_mean": float(finals.mean()),
                    "final_success_min": float(finals.min()),
                    "final_success_max": float(finals.max()),
                    "best_success_mean": float(np.mean([max(c.success) for c in group])),
                    "reached_threshold": f"{len(hit)}/{len(group)}",
                    "steps_to_threshold_mean": float(np.mean(hit)) if hit else float("nan"),
                }
            )
    return pd.DataFrame(rows)


def _largest_solved(cfg: HerBitflipConfig, results: pd.DataFrame, label: str) -> int | None:
    rows = results[(results["method"] == label) & (results["final_success_mean"] >= cfg.threshold)]
    return int(rows["n"].max()) if len(rows) else None


def _smallest_failed(cfg: HerBitflipConfig, results: pd.DataFrame, label: str) -> int | None:
    rows = results[(results["method"] == label) & (results["final_success_mean"] < cfg.threshold)]
    return int(rows["n"].min()) if len(rows) else None


def _n_text(n: int | None) -> str:
    return f"n = {n}" if n is not None else "none"


def _seed_vs_measured(cfg: HerBitflipConfig, results: pd.DataFrame) -> pd.DataFrame:
    label_her = METHODS["her-future"][0]
    table = results.set_index(["n", "method"])

    def at(n: int, label: str) -> str:
        row = table.loc[(n, label)]
        return (
            f"{row['final_success_mean']:.2f} (seeds {row['final_success_min']:.2f}-"
            f"{row['final_success_max']:.2f}, {row['budget_steps']} steps)"
        )

    if SEED_N in cfg.n_bits:
        seed_n = f"n = {SEED_N}: DQN {at(SEED_N, 'DQN')}; {label_her} {at(SEED_N, label_her)}"
    else:
        seed_n = f"n = {SEED_N} is not in this grid ({list(cfg.n_bits)})"
    dqn_solved = _largest_solved(cfg, results, "DQN")
    dqn_failed = _smallest_failed(cfg, results, "DQN")
    her_solved = _largest_solved(cfg, results, label_her)
    her_failed = _smallest_failed(cfg, results, label_her)
    top = max(cfg.n_bits)
    her_text = f"largest n solved: {_n_text(her_solved)}" + (
        f"; first n not solved: {her_failed}" if her_failed is not None else ""
    )
    her_text += f"; n above {top} not run (budget {cfg.budget_per_bit} * n steps)"
    if top < PAPER_HER_SOLVES_UP_TO:
        her_text += f", so n = {PAPER_HER_SOLVES_UP_TO} is not reproduced here"
    rows = [
        {
            "claim": "bit flipping replicated at n = 11",
            "reference": "seed 000: DDQN fails, DDQN + HER learns (n = 11)",
            "measured": seed_n,
        },
        {
            "claim": "DQN without HER",
            "reference": f"HER paper: fails beyond ~{PAPER_DQN_FAILS_BEYOND} bits "
            "(seed 000: fails for n > 14)",
            "measured": f"largest n solved: {_n_text(dqn_solved)}"
            + (f"; first n not solved: {dqn_failed}" if dqn_failed is not None else ""),
        },
        {
            "claim": "DQN + HER (future, k = 4)",
            "reference": f"HER paper: solves n up to {PAPER_HER_SOLVES_UP_TO} "
            f"(seed 000: n >= {PAPER_HER_SOLVES_UP_TO})",
            "measured": her_text,
        },
    ]
    if cfg.final_strategy:
        label_final = METHODS["her-final"][0]
        final_solved = _largest_solved(cfg, results, label_final)
        rows.append(
            {
                "claim": "DQN + HER (final)",
                "reference": "HER paper: final works, future better (robotics tasks)",
                "measured": f"largest n solved: {_n_text(final_solved)}",
            }
        )
    return pd.DataFrame(rows)


def _success_vs_n_figure(cfg: HerBitflipConfig, results: pd.DataFrame) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from whsim.experiments.base import figure_png

    fig, ax = plt.subplots(figsize=(6.5, 4.0))
    for method in cfg.methods:
        rows = results[results["method"] == METHODS[method][0]].sort_values("n")
        mean = rows["final_success_mean"].to_numpy()
        err = np.vstack(
            [mean - rows["final_success_min"].to_numpy(), rows["final_success_max"] - mean]
        )
        ax.errorbar(rows["n"], mean, yerr=err, marker="o", capsize=3, label=METHODS[method][0])
    ax.axhline(cfg.threshold, color="0.4", ls="--", lw=1, label=f"threshold {cfg.threshold:g}")
    ax.axvline(
        PAPER_DQN_FAILS_BEYOND,
        color="0.7",
        ls=":",
        lw=1,
        label=f"paper: DQN fails beyond ~{PAPER_DQN_FAILS_BEYOND}",
    )
    ax.set_xlabel("n (bits)")
    ax.set_ylabel(f"final greedy success ({cfg.eval_episodes} episodes)")
    ax.set_ylim(-0.05, 1.05)
    ax.set_title(f"Bit flipping, {cfg.budget_per_bit} * n steps, {cfg.seeds} seed(s)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return figure_png(fig)


def _curves_figure(cfg: HerBitflipConfig, curves: pd.DataFrame) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from whsim.experiments.base import figure_png

    count = len(cfg.n_bits)
    cols = min(count, 3)
    rows = -(-count // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.0 * cols, 3.0 * rows), squeeze=False)
    for ax, n in zip(axes.flat, cfg.n_bits, strict=False):
        for method in cfg.methods:
            label = METHODS[method][0]
            part = curves[(curves["n"] == n) & (curves["method"] == label)]
            # Evaluation steps differ slightly between seeds: average by point index.
            per_seed = [g.sort_values("step") for _, g in part.groupby("seed")]
            x = np.mean([g["step"].to_numpy() for g in per_seed], axis=0)
            y = np.mean([g["success"].to_numpy() for g in per_seed], axis=0)
            ax.plot(x, y, marker=".", lw=1.2, label=label)
        ax.axhline(cfg.threshold, color="0.4", ls="--", lw=0.8)
        ax.set_title(f"n = {n}")
        ax.set_ylim(-0.05, 1.05)
        ax.set_xlabel("env steps")
        ax.set_ylabel("greedy success")
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[count:]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=7)
    fig.tight_layout()
    return figure_png(fig)


EXPERIMENT = Experiment(
    name="her-bitflip",
    summary="DQN vs DQN+HER on n-bit flipping over n (seed 000 Extensions; HER paper Fig. 1)",
    config_cls=HerBitflipConfig,
    run=run,
    quick={
        "n_bits": (5, 8),
        "budget_per_bit": 250,
        "seeds": 1,
        "eval_points": 5,
        "eval_episodes": 50,
        "final_strategy": False,
    },
)
