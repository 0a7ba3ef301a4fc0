"""What every ``whsim`` command shares: global options, consoles, exit codes,
output folders and the interrupt path.

The commands (one module each in this package) import from here; nothing here
imports a command, so the package has no import circles.
"""

from __future__ import annotations

import contextlib
import json
import math
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from whsim.errors import WhsimError

EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 130
EXIT_TERMINATED = 143
REPORTS_ROOT = Path("reports") / "runs"
"""Where ``run`` and ``compare`` write by default (relative to the working folder)."""
GLOBAL_FLAGS = ("--debug", "--quiet", "--json")


@dataclass
class Options:
    """The global flags, set once per command line."""

    debug: bool = False
    quiet: bool = False
    json: bool = False


OPTS = Options()
out = Console(soft_wrap=True)
err = Console(stderr=True, soft_wrap=True)


def command_line() -> list[str]:
    return ["whsim", *sys.argv[1:]]


def load(scenario: str, seed: int | None, horizon: int | None, days: int | None):
    from whsim.scenario import load_scenario

    return load_scenario(scenario, seed=seed, horizon=horizon, days=days)


def progress_bar() -> Progress:
    return Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=err,
        # A bar in a log file is noise, and its last refresh leaves a blank line there.
        disable=OPTS.quiet or OPTS.json or not err.is_terminal,
        transient=True,
    )


class ProgressLines:
    """Plain progress lines on stderr, for a run whose stderr is a pipe or a log file.

    The rich bar (:func:`progress_bar`) shows nothing there, and a compare
    that is silent for a minute looks hung; one line per finished piece of
    work says otherwise. Nothing is printed on a terminal (the bar is
    there) or with ``--quiet`` / ``--json``. The lines never start with
    ``warning:`` or ``error:``, so whoever filters those is not misled.

    Args:
        every: Least seconds between two lines; 0 prints each one. A line
            passed with ``force=True`` (the last one, an evaluation) is
            printed whatever the time.
    """

    def __init__(self, every: float = 0.0) -> None:
        self.enabled = not (OPTS.quiet or OPTS.json) and not err.is_terminal
        self.every = float(every)
        self._last = -math.inf

    def __call__(self, text: str, *, force: bool = False) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if not force and now - self._last < self.every:
            return
        self._last = now
        # print, not the rich console: a log wants the text as is, unwrapped,
        # and flushed now (stderr may be block-buffered when it is a file).
        print(text, file=sys.stderr, flush=True)


def day_line(scenario: str, label: str, day, days: int) -> str:
    """``seed-replica: asnas-swap day 3/10 done (2,912 orders, 1.8 s)`` for a finished day."""
    orders = int(day.fulfilled.sum())
    took = f"{orders:,} orders, {day.wall_seconds:.1f} s"
    return f"{scenario}: {label} day {day.day}/{days} done ({took})"


def seeds_json(scenario) -> dict[str, Any]:
    return {
        "scenario_seed": scenario.seed,
        "day_seed": "SeedSequence(scenario_seed, spawn_key=(day,))",
        "streams": ["arrivals", "classes", "humans", "dispatcher", "navigator"],
        "days": list(range(1, scenario.days + 1)),
    }


def run_json(run, out_dir: Path) -> dict[str, Any]:
    from whsim.report.render import gridlock_warnings

    summary = run.summary()
    return {
        "scenario": run.scenario.name,
        "label": run.label,
        "dispatcher": run.dispatcher,
        "navigator": run.navigator,
        "out": str(out_dir),
        "complete": run.complete,
        "days": json.loads(summary.to_json(orient="records")),
        "mean": json.loads(summary.drop(columns=["day"]).mean(numeric_only=True).to_json()),
        "warnings": gridlock_warnings(run),
    }


def warn_gridlock(runs, *, labels: bool) -> None:
    """Print each run's gridlock warnings on stderr as ``warning: ...``.

    Printed with ``--quiet`` and ``--json`` too (stdout stays the JSON): a
    day that ended in gridlock is worth a line however the results are read.
    The run still succeeded, so the exit code stays 0.
    """
    from whsim.report.render import gridlock_warnings

    for r in runs:
        prefix = f"{r.label}: " if labels else ""
        for line in gridlock_warnings(r):
            err.print(f"warning: {prefix}{line}", markup=False, highlight=False)


def check_out_dir(out_dir: Path, force: bool) -> None:
    """The experiments' check: a usable path (as for runs), and a non-empty folder
    only with ``force``."""
    from whsim.atomic import check_folder_target

    check_folder_target(out_dir)
    if out_dir.exists() and any(out_dir.iterdir()) and not force:
        raise WhsimError(f"{out_dir} exists; pass --force to overwrite it")


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised like Ctrl-C so that every interrupt path keeps the finished days."""


def on_sigterm(signum: int, frame: Any) -> None:
    raise Terminated()


def default_target(scenario_name: str, folder: str) -> Path:
    """``reports/runs/<scenario slug>/<folder>``, refused unless it resolves under the root.

    The slug cannot climb out of the root, but a symlinked folder inside it can.
    """
    from whsim.report.compare import scenario_slug

    target = REPORTS_ROOT / scenario_slug(scenario_name) / folder
    root = REPORTS_ROOT.resolve()
    try:
        inside = target.resolve().is_relative_to(root)
    except (OSError, RuntimeError):  # a symlink loop
        inside = False
    if not inside:
        raise WhsimError(
            f"the report folder {target} resolves to {target.resolve()}, outside {REPORTS_ROOT}; "
            "remove the symlink or give --out"
        )
    return target


@contextlib.contextmanager
def output_folder(target: Path, force: bool, *, option: str) -> Iterator[None]:
    """Check ``target`` before any work and hold its lock while the command writes it."""
    from whsim.atomic import FolderLock, check_folder_target
    from whsim.report.render import _prepare_dir

    check_folder_target(target, option=option)
    try:
        lock = FolderLock(target)
        lock.acquire()
    except OSError as exc:
        raise WhsimError(
            f"{option} {target}: cannot lock it ({exc.strerror or exc}); "
            "choose a folder you can write to"
        ) from None
    try:
        _prepare_dir(target, force)
        yield
    finally:
        lock.release()


def interrupted(exc: KeyboardInterrupt, target: Path) -> None:
    """Ctrl-C or SIGTERM: say what was kept and exit 130 or 143.

    The report was already written (and marked incomplete) when a day had
    finished; with none finished nothing was written, and the message says so.
    ``exc.result`` is the run of ``run`` or the list of runs of ``compare``.
    """
    if OPTS.debug:
        raise exc
    how = "terminated" if isinstance(exc, Terminated) else "interrupted"
    code = EXIT_TERMINATED if isinstance(exc, Terminated) else EXIT_INTERRUPTED
    partial = getattr(exc, "result", None)
    if isinstance(partial, list):
        done = sum(len(r.days) for r in partial)
        kept = sum(1 for r in partial if r.days)
        what = f"{done} day(s) of {kept} polic{'y' if kept == 1 else 'ies'} finished and kept"
    else:
        done = len(partial.days) if partial is not None else 0
        what = f"{done} day(s) of the current run finished and kept"
    if done:
        message = f"{how}: {what} in {target}; the report is marked incomplete"
    else:
        message = f"{how} before the first day finished; nothing was written to {target}"
    print(message, file=sys.stderr, flush=True)
    raise typer.Exit(code)


# Options shared by several commands.
ScenarioArg = Annotated[
    str, typer.Argument(help="A scenario YAML path or a shipped scenario name.")
]

DaysOpt = Annotated[int | None, typer.Option("--days", help="Days to simulate.", min=1)]

SeedOpt = Annotated[int | None, typer.Option("--seed", help="Override the scenario seed.", min=0)]

HorizonOpt = Annotated[
    int | None, typer.Option("--horizon", help="Override the steps per day.", min=1)
]

OutOpt = Annotated[Path | None, typer.Option("--out", help="Report folder.")]

ForceOpt = Annotated[bool, typer.Option("--force", help="Overwrite an existing report folder.")]
