"""The ``whsim`` command line (Typer).

Commands: ``run``, ``compare``, ``validate``, ``schema``, ``policies``,
``experiment NAME`` (see :mod:`whsim.cli_experiment`), ``train`` (see
:mod:`whsim.cli_train`).
Global flags (accepted anywhere on the line): ``--debug`` (tracebacks),
``--quiet`` (no tables or progress), ``--json`` (a machine-readable summary
on stdout). Bad input prints a one- or two-line error and exits 2; Ctrl-C
keeps the finished days, marks the run ``incomplete`` and exits 130; SIGTERM
does the same and exits 143.

Output folders: the default is ``reports/runs/<scenario slug>/<label>``
(:func:`whsim.report.compare.scenario_slug`), and must resolve under
``reports/runs``; an ``--out`` is checked before anything is simulated (not a
file, not under a file, writable). Each folder is held with a lock while a
command writes it (a second writer exits 2 naming the holder's pid) and is
replaced by one rename per write (see :mod:`whsim.atomic`), so it is
consistent after any kill.
"""

from __future__ import annotations

import contextlib
import json
import signal
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from whsim.errors import WhsimError

app = typer.Typer(
    name="whsim",
    help="Simulate warehouse robot fleets and compare dispatch policies.",
    no_args_is_help=False,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)

EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 130
EXIT_TERMINATED = 143
REPORTS_ROOT = Path("reports") / "runs"
"""Where ``run`` and ``compare`` write by default (relative to the working folder)."""
GLOBAL_FLAGS = ("--debug", "--quiet", "--json")


@dataclass
class _Options:
    debug: bool = False
    quiet: bool = False
    json: bool = False


OPTS = _Options()
out = Console(soft_wrap=True)
err = Console(stderr=True, soft_wrap=True)


@app.callback()
def _global(
    debug: Annotated[bool, typer.Option("--debug", help="Show tracebacks on errors.")] = False,
    quiet: Annotated[bool, typer.Option("--quiet", help="No tables or progress.")] = False,
    json_: Annotated[
        bool, typer.Option("--json", help="Print a machine-readable summary on stdout.")
    ] = False,
) -> None:
    """Simulate warehouse robot fleets and compare dispatch policies."""
    OPTS.debug |= debug
    OPTS.quiet |= quiet
    OPTS.json |= json_


# ------------------------------------------------------------------ helpers
def _command_line() -> list[str]:
    return ["whsim", *sys.argv[1:]]


def _load(scenario: str, seed: int | None, horizon: int | None, days: int | None):
    from whsim.scenario import load_scenario

    return load_scenario(scenario, seed=seed, horizon=horizon, days=days)


def _progress() -> Progress:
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


def _seeds(scenario) -> dict[str, Any]:
    return {
        "scenario_seed": scenario.seed,
        "day_seed": "SeedSequence(scenario_seed, spawn_key=(day,))",
        "streams": ["arrivals", "classes", "humans", "dispatcher", "navigator"],
        "days": list(range(1, scenario.days + 1)),
    }


def _run_json(run, out_dir: Path) -> dict[str, Any]:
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


def _warn_gridlock(runs, *, labels: bool) -> None:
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


def _check_out_dir(out_dir: Path, force: bool) -> None:
    """The experiments' check: a usable path (as for runs), and a non-empty folder
    only with ``force``."""
    from whsim.atomic import check_folder_target

    check_folder_target(out_dir)
    if out_dir.exists() and any(out_dir.iterdir()) and not force:
        raise WhsimError(f"{out_dir} exists; pass --force to overwrite it")


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised like Ctrl-C so that every interrupt path keeps the finished days."""


def _on_sigterm(signum: int, frame: Any) -> None:
    raise Terminated()


def _default_target(scenario_name: str, folder: str) -> Path:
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
def _output_folder(target: Path, force: bool, *, option: str) -> Iterator[None]:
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


def _simulate_into(scenario, policy, navigator, out_dir: Path, progress, task):
    """Simulate, writing the run folder after each day; returns the run."""
    from whsim.engine import simulate
    from whsim.report.render import write_run

    def after_day(partial) -> None:
        write_run(
            partial,
            out_dir,
            command=_command_line(),
            seeds=_seeds(scenario),
            force=True,
            plots=False,
        )
        progress.advance(task)

    try:
        run = simulate(scenario, policy, navigator=navigator, on_day=after_day)
    except KeyboardInterrupt as exc:
        partial = getattr(exc, "result", None)
        if partial is not None and partial.days:
            write_run(partial, out_dir, command=_command_line(), seeds=_seeds(scenario), force=True)
        raise
    write_run(run, out_dir, command=_command_line(), seeds=_seeds(scenario), force=True)
    return run


# ----------------------------------------------------------------- commands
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


@app.command()
def run(
    scenario: ScenarioArg = "default",
    policy: Annotated[
        str | None, typer.Option("--policy", help="Dispatcher: NAME or NAME:key=value;...")
    ] = None,
    navigator: Annotated[
        str | None, typer.Option("--navigator", help="Navigator: NAME or NAME:key=value;...")
    ] = None,
    days: DaysOpt = None,
    seed: SeedOpt = None,
    horizon: HorizonOpt = None,
    out_dir: OutOpt = None,
    force: ForceOpt = False,
    model: Annotated[
        Path | None,
        typer.Option("--model", help="Model file of a learned dispatcher (its model= parameter)."),
    ] = None,
) -> None:
    """Simulate days of a scenario under one policy and write its report."""
    from whsim.engine import policy_label, resolve_policies, scenario_navigator
    from whsim.report.terminal import print_run

    scn = _load(scenario, seed, horizon, days)
    d_spec, n_spec = resolve_policies(scn, policy, navigator)
    if model is not None:
        d_spec = _with_model(d_spec, model)
    label = policy_label(d_spec, n_spec, scenario_navigator(scn))
    from whsim.report.compare import run_folder_name

    target = out_dir or _default_target(scn.name, run_folder_name(label))
    option = "--out" if out_dir is not None else "report folder"
    with _output_folder(target, force, option=option):
        try:
            with _progress() as progress:
                task = progress.add_task(f"{scn.name} / {label}", total=scn.days)
                result = _simulate_into(scn, str(d_spec), str(n_spec), target, progress, task)
        except KeyboardInterrupt as exc:
            _interrupted(exc, target)
    if OPTS.json:
        out.print_json(data=_run_json(result, target))
    elif not OPTS.quiet:
        print_run(result, out, warnings=False)
        out.print(f"Report: {target / 'report.md'}")
    _warn_gridlock([result], labels=False)


def _with_model(spec: Any, model: Path) -> Any:
    """``spec`` with ``model=PATH``; a clear error if its dispatcher takes no model file."""
    from policies.base import PolicySpec, policy_params

    if "model" not in policy_params("dispatcher", spec.name):
        raise WhsimError(
            f"--model: dispatcher {spec.name!r} takes no model file; use a learned one, "
            "e.g. --policy ddqn or --policy ddqn-m1"
        )
    return PolicySpec(spec.name, {**spec.params, "model": str(model)})


ExecutorOpt = Annotated[
    str | None,
    typer.Option(
        "--executor",
        help="Where the days run: serial, process (a local process pool) or dask. "
        "Default: process, or dask with --scheduler.",
        metavar="serial|process|dask",
    ),
]
JobsOpt = Annotated[
    int | None,
    typer.Option("--jobs", help="Worker processes (default: the CPU cores).", min=1),
]
SchedulerOpt = Annotated[
    str | None,
    typer.Option(
        "--scheduler",
        help="Send the days to the Dask cluster at tcp://HOST:PORT (implies --executor dask).",
    ),
]


@app.command()
def compare(
    scenario: ScenarioArg = "default",
    policies: Annotated[
        str, typer.Option("--policies", help="Comma-separated dispatcher specs.")
    ] = "asnas,asnas-swap",
    navigators: Annotated[
        str | None, typer.Option("--navigators", help="Comma-separated navigator specs.")
    ] = None,
    days: DaysOpt = None,
    seed: SeedOpt = None,
    horizon: HorizonOpt = None,
    out_dir: OutOpt = None,
    force: ForceOpt = False,
    executor: ExecutorOpt = None,
    jobs: JobsOpt = None,
    scheduler: SchedulerOpt = None,
) -> None:
    """Run several policies on the same days (same arrivals) and compare them.

    The (policy, day) runs go to a process pool by default; the tables are the
    same whatever the executor.
    """
    from whsim.report.terminal import print_compare
    from whsim.sweep import check_pairs

    executor = _executor(executor, scheduler)
    scn = _load(scenario, seed, horizon, days)
    d_list = [p.strip() for p in policies.split(",") if p.strip()]
    n_list = [n.strip() for n in navigators.split(",") if n.strip()] if navigators else [None]
    if not d_list:
        raise WhsimError("--policies: give at least one dispatcher, e.g. asnas,asnas-swap")
    pairs = [(d, n) for d in d_list for n in n_list]
    check_pairs(scn, pairs)  # a bad name or parameter fails before the folder is touched
    target = out_dir or _default_target(scn.name, "compare")
    option = "--out" if out_dir is not None else "report folder"
    with _output_folder(target, force, option=option):
        try:
            runs = _compare_days(scn, pairs, target, executor, jobs, scheduler)
        except KeyboardInterrupt as exc:
            _interrupted(exc, target)
    if OPTS.json:
        out.print_json(data={"out": str(target), "runs": [_run_json(r, target) for r in runs]})
    elif not OPTS.quiet:
        print_compare(runs, out, warnings=False)
        out.print(f"Report: {target / 'compare.md'}")
    _warn_gridlock(runs, labels=True)


def _executor(executor: str | None, scheduler: str | None) -> str:
    """The ``--executor`` to use; ``--scheduler`` implies (and needs) dask."""
    from whsim.sweep import EXECUTORS

    if executor is not None and executor not in EXECUTORS:
        raise WhsimError(f"--executor: must be one of {', '.join(EXECUTORS)}, got {executor!r}")
    if scheduler is not None:
        if executor not in (None, "dask"):
            raise WhsimError(
                f"--scheduler sends the days to a Dask cluster, so it needs --executor dask, "
                f"got --executor {executor}; drop --executor or make it dask"
            )
        return "dask"
    return executor or "process"


def _compare_days(scn, pairs, target: Path, executor: str, jobs, scheduler) -> list:
    """Run the sweep with a progress bar; write the comparison, partial on Ctrl-C."""
    from whsim.report.compare import write_compare
    from whsim.sweep import run_sweep

    with _progress() as progress:
        task = progress.add_task(f"{scn.name}: {len(pairs)} policies", total=len(pairs) * scn.days)
        try:
            runs = run_sweep(
                scn,
                pairs,
                executor=executor,
                jobs=jobs,
                scheduler=scheduler,
                on_result=lambda _i, _day: progress.advance(task),
            )
        except KeyboardInterrupt as exc:
            partial = [r for r in getattr(exc, "result", None) or [] if r.days]
            if partial:
                write_compare(
                    partial, target, command=_command_line(), seeds=_seeds(scn), force=True
                )
            raise
    write_compare(runs, target, command=_command_line(), seeds=_seeds(scn), force=True)
    return runs


def _interrupted(exc: KeyboardInterrupt, target: Path) -> None:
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


@app.command()
def validate(
    files: Annotated[list[str], typer.Argument(help="Scenario YAML paths or shipped names.")],
) -> None:
    """Check scenario files; print each problem as file:line: field: message."""
    from whsim.scenario import load_scenario
    from whsim.traffic import traffic_warnings

    problems: list[str] = []
    warnings: list[str] = []
    for f in files:
        try:
            scn = load_scenario(f)
            scn.build_layout()
        except WhsimError as exc:
            problems.extend(str(exc).splitlines())
        else:
            found = [f"{f}: warning: {w}" for w in traffic_warnings(scn)]
            warnings += found
            if not OPTS.quiet and not OPTS.json:
                out.print(f"{f}: ok ({scn.name})" + (" with warnings" if found else ""))
    for w in warnings:
        err.print(w, markup=False, highlight=False)
    if OPTS.json:
        out.print_json(data={"ok": not problems, "problems": problems, "warnings": warnings})
    for p in problems:
        err.print(p, markup=False, highlight=False)
    if problems:
        raise typer.Exit(EXIT_BAD_INPUT)


@app.command()
def schema() -> None:
    """Print the JSON Schema of scenario YAML (for editor completion)."""
    from whsim.scenario import scenario_json_schema

    sys.stdout.write(json.dumps(scenario_json_schema(), indent=2) + "\n")


@app.command("policies")
def list_policies() -> None:
    """List the dispatchers and navigators, with one-line docs."""
    from policies.base import available_dispatchers, available_navigators

    d, n = available_dispatchers(), available_navigators()
    if OPTS.json:
        out.print_json(data={"dispatchers": d, "navigators": n})
        return
    for title, table in (("Dispatchers", d), ("Navigators", n)):
        out.print(f"{title}:", markup=False)
        width = max(map(len, table)) if table else 0
        for name, doc in table.items():
            out.print(f"  {name:<{width}}  {doc}", markup=False, highlight=False)


def _attach_experiments() -> None:
    from whsim.cli_experiment import experiment_app

    app.add_typer(experiment_app, name="experiment")


def _attach_train() -> None:
    from whsim.cli_train import train

    app.command("train")(train)


_attach_experiments()
_attach_train()


# --------------------------------------------------------------------- main
def _split_global_flags(argv: list[str]) -> list[str]:
    rest = []
    for arg in argv:
        if arg == "--debug":
            OPTS.debug = True
        elif arg == "--quiet":
            OPTS.quiet = True
        elif arg == "--json":
            OPTS.json = True
        else:
            rest.append(arg)
    return rest


def main(argv: list[str] | None = None) -> None:
    """Entry point of the ``whsim`` console script."""
    # Typer >= 0.29 carries its own copy of click, with these exception types.
    from typer.exceptions import Abort, Exit, TyperException

    with contextlib.suppress(ValueError):  # not the main thread: leave signals alone
        signal.signal(signal.SIGTERM, _on_sigterm)
    args = _split_global_flags(list(sys.argv[1:] if argv is None else argv))
    try:
        if "experiment" in args:
            from whsim.cli_experiment import register_experiments

            register_experiments()
        code = app(args=args, prog_name="whsim", standalone_mode=False)
        # Without standalone mode Typer returns typer.Exit's code instead of exiting.
        if isinstance(code, int) and code:
            sys.exit(code)
    except WhsimError as exc:
        if OPTS.debug:
            raise
        for line in str(exc).splitlines() or ["error"]:
            err.print(
                f"error: {line}" if not line.startswith(" ") else line,
                markup=False,
                highlight=False,
            )
        sys.exit(EXIT_BAD_INPUT)
    except Exit as exc:
        sys.exit(exc.exit_code)
    except TyperException as exc:  # usage errors: unknown option, bad value, ...
        if OPTS.debug:
            raise
        show = getattr(exc, "show", None)
        if callable(show):
            show()
        else:
            print(f"error: {exc.format_message()}", file=sys.stderr)
        sys.exit(EXIT_BAD_INPUT)
    except (Abort, KeyboardInterrupt) as exc:
        term = isinstance(exc, Terminated) or isinstance(exc.__cause__, Terminated)
        print("terminated" if term else "interrupted", file=sys.stderr, flush=True)
        sys.exit(EXIT_TERMINATED if term else EXIT_INTERRUPTED)
    except OSError as exc:  # e.g. the disk filled up while writing a report
        if OPTS.debug:
            raise
        where = f"{exc.filename}: " if exc.filename else ""
        print(
            f"error: {where}{exc.strerror or exc}; free space or fix permissions and rerun",
            file=sys.stderr,
        )
        sys.exit(EXIT_BAD_INPUT)


if __name__ == "__main__":
    main()
