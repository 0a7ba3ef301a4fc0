"""``whsim train``: train seed 000's Double-DQN super-agent (methods m1 ... m5)
or the ``ddqn`` assignment policy (``--method assign``).

The training itself is :func:`whsim.training.train_superagent` and
:func:`policies.learning.assign.train_assign`; this module reads the options,
shows progress and prints the result.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Annotated, Any

import typer

from whsim.cli.common import EXIT_INTERRUPTED, OPTS, ProgressLines, err, out
from whsim.errors import WhsimError
from whsim.training import (
    TrainSettings,
    default_eval_horizon,
    default_train_dir,
    eval_plan,
    train_superagent,
)

__all__ = ["train"]


def _training_bar(recent: str) -> Any:
    """The training progress bar: steps, steps per second, a recent figure, time."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    return Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[sps]:,.0f} steps/s"),
        TextColumn(f"{recent} {{task.fields[ret]}}"),
        TimeElapsedColumn(),
        console=err,
        disable=OPTS.quiet or OPTS.json,
        transient=True,
    )


TRAIN_LINE_SECONDS = 10.0
"""Least seconds between two progress lines of a piped ``train``."""


class _TrainLines:
    """Progress lines of a ``train`` whose stderr is a pipe or a log (see ``ProgressLines``).

    One line every :data:`TRAIN_LINE_SECONDS`, one on the first progress
    report after each evaluation (the trainer reports no evaluation of its
    own, so it is seen as a crossing of a multiple of ``eval_every``) and
    one at the last step.
    """

    def __init__(self, name: str, recent: str, eval_every: int) -> None:
        self.lines = ProgressLines(every=TRAIN_LINE_SECONDS)
        self.name = name
        self.recent = recent
        self.eval_every = eval_every
        self.evals = 0

    def __call__(self, t: int, total: int, sps: float, shown: str) -> None:
        evals = t // self.eval_every if self.eval_every else 0
        evaluated, self.evals = evals > self.evals, evals
        text = f"{self.name}: step {t:,}/{total:,} ({sps:,.0f} steps/s, {self.recent} {shown})"
        if evaluated:
            text += f"; evaluated at step {evals * self.eval_every:,}"
        self.lines(text, force=evaluated or t >= total)


def train(
    scenario: Annotated[str, typer.Argument(help="A scenario YAML path or a shipped name.")],
    method: Annotated[
        str, typer.Option("--method", help="m1 ... m5 (super-agent) or assign (ddqn).")
    ] = "m1",
    steps: Annotated[int, typer.Option("--steps", help="Total env steps.", min=1)] = 100_000,
    out_dir: Annotated[
        Path | None,
        typer.Option("--out", help="Output folder (default: reports/training/SCENARIO/METHOD)."),
    ] = None,
    seed: Annotated[int, typer.Option("--seed", help="Training seed.", min=0)] = 0,
    resume: Annotated[bool, typer.Option("--resume", help="Continue DIR/checkpoint.pt.")] = False,
    eval_every: Annotated[
        int, typer.Option("--eval-every", help="Evaluate every K steps (0: at the end).", min=0)
    ] = 0,
    episode_steps: Annotated[
        int, typer.Option("--episode-steps", help="Ticks per training episode.", min=1)
    ] = 1_000,
    obs: Annotated[str, typer.Option("--obs", help="flat (MLP) or grid (CNN).")] = "flat",
    eval_days: Annotated[
        int, typer.Option("--eval-days", help="Held-out days per evaluation.", min=0)
    ] = 1,
    eval_horizon: Annotated[
        int | None,
        typer.Option(
            "--eval-horizon",
            help="Steps per eval day (default: as many as --steps, 3,600 to a whole day).",
        ),
    ] = None,
    checkpoint_every: Annotated[
        int, typer.Option("--checkpoint-every", help="Steps between checkpoints.", min=1)
    ] = 10_000,
    force: Annotated[bool, typer.Option("--force", help="Overwrite DIR.")] = False,
) -> None:
    """Train seed 000's Double-DQN super-agent (ddqn-m1 ... ddqn-m5)."""
    import torch

    torch.set_num_threads(1)
    target = out_dir or default_train_dir(scenario, method)
    if (target / "model.pt").exists() and not (resume or force):
        raise WhsimError(f"{target} holds a model; pass --resume to continue or --force")
    eval_horizon, plan = _eval_horizon(scenario, steps, eval_days, eval_horizon)
    if method == "assign":
        _train_assign_cli(
            scenario, steps, target, seed, resume, eval_days, eval_horizon, eval_every, plan
        )
        return
    s = TrainSettings(
        scenario=scenario,
        method=method,
        steps=steps,
        out=target,
        seed=seed,
        resume=resume,
        eval_every=eval_every,
        episode_steps=episode_steps,
        obs=obs,
        eval_days=eval_days,
        eval_horizon=eval_horizon,
        checkpoint_every=checkpoint_every,
    )
    bar = _training_bar("return")
    try:
        with bar:
            task = bar.add_task(f"train ddqn-{method}", total=steps, sps=0.0, ret="-")
            lines = _TrainLines(f"train ddqn-{method}", "return", eval_every)

            def progress(t: int, total: int, sps: float, ret: float) -> None:
                plan()
                shown = "-" if math.isnan(ret) else f"{ret:.2f}"
                bar.update(task, completed=t, sps=sps, ret=shown)
                lines(t, total, sps, shown)

            result = train_superagent(s, progress)
    except KeyboardInterrupt as exc:
        partial = getattr(exc, "result", None)
        if partial is None:
            msg = "interrupted before training started; no checkpoint was written"
        else:
            msg = (
                f"interrupted at step {partial.steps}: --resume continues "
                f"{target / 'checkpoint.pt'} from step {partial.resume_step}"
            )
        print(msg, file=sys.stderr, flush=True)
        raise typer.Exit(EXIT_INTERRUPTED) from None
    last = result.evals[-1] if result.evals else {}
    if OPTS.json:
        out.print_json(
            data={
                "out": str(target),
                "steps": result.steps,
                "episodes": len(result.episodes),
                "steps_per_sec": result.steps_per_sec,
                **last,
            }
        )
        return
    if not OPTS.quiet:
        msg = f"trained ddqn-{method}: {result.steps:,} steps at {result.steps_per_sec:,.0f}/s"
        if last:
            msg += f"; greedy orders per eval day {last['eval_orders']:.1f}"
            msg += f" ({eval_horizon:,}-step days)"
        out.print(msg, markup=False)
        out.print(f"Report: {target / 'report.md'}; model: {target / 'model.pt'}", markup=False)


class _SayOnce:
    """Print a line on stderr at the first call (unless ``--quiet``/``--json``), then never.

    The evaluation plan is said when training starts, not before: a refused
    ``--resume`` stays one error line.
    """

    def __init__(self, text: str) -> None:
        self.text: str | None = None if OPTS.quiet or OPTS.json else text

    def __call__(self) -> None:
        if self.text is not None:
            err.print(self.text, markup=False, highlight=False)
            self.text = None


def _eval_horizon(
    scenario: str, steps: int, eval_days: int, given: int | None
) -> tuple[int, _SayOnce]:
    """``--eval-horizon``, or the default suited to ``--steps``, and the line that says so.

    The line goes to stderr on the first progress report, so a piped run
    says what its evaluation will cost as soon as it starts.
    """
    from whsim.scenario import load_scenario

    scn = load_scenario(scenario)
    horizon = int(given) if given is not None else default_eval_horizon(steps, scn.horizon)
    plan = eval_plan(eval_days, horizon, scn.horizon, float(scn.step_seconds))
    how = "" if given is not None else " for this budget; --eval-horizon N to change"
    return horizon, _SayOnce(f"{plan}{how if eval_days else ''}")


def _train_assign_cli(
    scenario: str,
    steps: int,
    target: Path,
    seed: int,
    resume: bool,
    eval_days: int,
    eval_horizon: int | None,
    eval_every: int = 0,
    plan: _SayOnce | None = None,
) -> None:
    """``--method assign``: train the ``ddqn`` dispatcher (:mod:`policies.learning.assign`).

    ``--eval-every K`` scores the greedy model every K transitions on
    validation days (501, 502, 503) and keeps the best as ``DIR/best.pt``;
    ``--eval-days N`` scores the final model on test days 1..N at the end.
    """

    from policies.learning.assign import train_assign
    from policies.learning.logger import TrainLogger
    from whsim.scenario import load_scenario

    scn = load_scenario(scenario)
    target.mkdir(parents=True, exist_ok=True)
    # train_assign writes (and on --resume appends to) log.csv; this logger is
    # TensorBoard only.
    logger = TrainLogger(None, target / "tb")
    bar = _training_bar("lost")
    try:
        with bar:
            task = bar.add_task("train ddqn (assign)", total=steps, sps=0.0, ret="-")
            lines = _TrainLines("train ddqn (assign)", "lost", eval_every)

            def progress(t: int, total: int, sps: float, ret: float) -> None:
                if plan is not None:
                    plan()
                bar.update(task, completed=t, sps=sps, ret=f"{-ret:.0f}")
                lines(t, total, sps, f"{-ret:.0f}")

            summary = train_assign(
                scn,
                steps,
                target,
                seed=seed,
                eval_days=eval_days,
                eval_horizon=eval_horizon,
                eval_every=eval_every,
                resume=resume,
                progress=progress,
                command=" ".join(["whsim", *sys.argv[1:]]),
                log=lambda row: logger.log(row, step=int(row["step"]), kind="episode"),
            )
    except KeyboardInterrupt as exc:
        logger.close()
        day = getattr(exc, "resume_day", None)
        where = f" from training day {day}" if day is not None else ""
        print(
            f"interrupted: {target / 'model.pt'} is usable; --resume continues "
            f"{target / 'checkpoint.pt'}{where}",
            file=sys.stderr,
            flush=True,
        )
        raise typer.Exit(EXIT_INTERRUPTED) from None
    logger.close()
    if OPTS.json:
        out.print_json(data={k: v for k, v in summary.items() if k != "history"})
        return
    if not OPTS.quiet:
        msg = f"trained ddqn: {summary['steps']:,} transitions in {summary['seconds']:.0f} s"
        if "eval_mean_diff" in summary:
            msg += f"; mean paired difference vs asnas-swap {summary['eval_mean_diff']:+.1f}/day"
        out.print(msg, markup=False)
        out.print(f"Report: {target / 'report.md'}; model: {target / 'model.pt'}", markup=False)
