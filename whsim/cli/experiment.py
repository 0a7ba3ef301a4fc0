"""``whsim experiment ...``: one sub-command per registered experiment.

Each experiment's config dataclass fields become the command's options
(``runs`` -> ``--runs``, ``stay_variant`` -> ``--stay-variant/--no-stay-variant``,
tuples -> a comma-separated value), so ``whsim experiment nav-sensor-q --runs 10``
and ``whsim experiment list`` work without a hand-written command per
experiment. The commands are built only when the command line asks for
``experiment``, so other commands never import the experiment modules.
"""

from __future__ import annotations

import dataclasses
import inspect
import sys
import time
import types
import typing
from pathlib import Path
from typing import Annotated, Any

import typer

from whsim.cli.common import (
    EXIT_INTERRUPTED,
    OPTS,
    ProgressLines,
    check_out_dir,
    command_line,
    err,
    out,
)
from whsim.errors import WhsimError

__all__ = ["experiment_app", "register_experiments"]

EXPERIMENT_LINE_SECONDS = 5.0
"""Least seconds between two progress lines of a piped experiment (some report per episode)."""

experiment_app = typer.Typer(
    help="Run an experiment that reproduces a seed document's results; "
    "reports go under reports/runs/experiments/.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)

_registered = False


@experiment_app.command("list")
def list_experiments() -> None:
    """List the experiments and what each reproduces."""
    import importlib.util

    from whsim.experiments import EXPERIMENTS, get_experiment

    rows = {
        name: get_experiment(name).summary
        for name, module in EXPERIMENTS.items()
        if importlib.util.find_spec(module) is not None
    }
    if OPTS.json:
        out.print_json(data=rows)
        return
    width = max(map(len, rows))
    for name, summary in rows.items():
        out.print(f"  {name:<{width}}  {summary}", markup=False, highlight=False)


def _option_type(hint: Any) -> tuple[Any, Any]:
    """(CLI type, converter back to the field's type) for a config field's type."""
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin in (typing.Union, types.UnionType) and type(None) in args:
        inner = next(a for a in args if a is not type(None))
        cli, conv = _option_type(inner)
        return cli | None, conv
    if origin is tuple:
        elem = args[0] if args else str

        def to_tuple(text: str) -> tuple:
            try:
                return tuple(elem(p.strip()) for p in str(text).split(",") if p.strip())
            except ValueError as exc:
                raise WhsimError(
                    f"expected comma-separated {elem.__name__} values, got {text!r}"
                ) from exc

        return str, to_tuple
    if hint in (int, float, str, bool):
        return hint, hint
    return str, str


def _build_command(name: str) -> None:
    from whsim.experiments import get_experiment

    exp = get_experiment(name)
    hints = typing.get_type_hints(exp.config_cls)
    params = []
    converters: dict[str, Any] = {}
    defaults = exp.config_cls()
    for f in dataclasses.fields(exp.config_cls):
        cli_type, conv = _option_type(hints[f.name])
        converters[f.name] = conv
        default = getattr(defaults, f.name)
        show = ",".join(map(str, default)) if isinstance(default, tuple) else default
        flag = "--" + f.name.replace("_", "-")
        help_text = f.metadata.get("help", "")
        decl = [f"{flag}/--no-{flag[2:]}"] if cli_type is bool else [flag]
        opt = typer.Option(*decl, help=f"{help_text} [default: {show}]", show_default=False)
        params.append(
            inspect.Parameter(
                f.name,
                inspect.Parameter.KEYWORD_ONLY,
                default=None,
                annotation=Annotated[cli_type | None, opt],
            )
        )
    common = {
        "out_dir": Annotated[
            Path | None,
            typer.Option("--out", help=f"Report folder [default: reports/runs/experiments/{name}]"),
        ],
        "force": Annotated[
            bool, typer.Option("--force", help="Overwrite an existing report folder.")
        ],
        "quick": Annotated[
            bool,
            typer.Option(
                "--quick",
                help=f"A smoke-sized run ({_quick_text(exp.quick)}); explicit options win.",
            ),
        ],
    }
    for key, annotation in common.items():
        default = False if key in ("force", "quick") else None
        params.append(
            inspect.Parameter(
                key, inspect.Parameter.KEYWORD_ONLY, default=default, annotation=annotation
            )
        )

    def command(**kwargs: Any) -> None:
        out_dir = kwargs.pop("out_dir")
        force = kwargs.pop("force")
        quick = kwargs.pop("quick")
        overrides = {k: converters[k](v) for k, v in kwargs.items() if v is not None}
        _run_experiment(exp, overrides, quick, out_dir, force)

    command.__signature__ = inspect.Signature(params)  # type: ignore[attr-defined]
    command.__doc__ = f"{exp.summary}\n\n{_module_doc(exp)}"
    command.__name__ = name.replace("-", "_")
    experiment_app.command(name)(command)


def _quick_text(quick: dict[str, Any]) -> str:
    return ", ".join(f"{k}={v}" for k, v in quick.items()) or "the defaults"


def _module_doc(exp: Any) -> str:
    doc = inspect.getdoc(sys.modules[exp.run.__module__]) or ""
    parts = doc.split("\n\n")
    return parts[1] if len(parts) > 1 else ""


def _run_experiment(
    exp: Any, overrides: dict[str, Any], quick: bool, out_dir: Path | None, force: bool
) -> None:
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from whsim.experiments.base import write_experiment, write_interrupted

    try:
        config = exp.make_config(overrides, quick=quick)
    except (TypeError, ValueError) as exc:
        raise WhsimError(f"experiment {exp.name}: {exc}") from exc
    target = out_dir or Path("reports") / "runs" / "experiments" / exp.name
    check_out_dir(target, force)
    started = time.perf_counter()
    bar = Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=err,
        disable=OPTS.quiet or OPTS.json,
        transient=True,
    )
    try:
        with bar:
            task = bar.add_task(exp.name, total=None)
            lines = ProgressLines(every=EXPERIMENT_LINE_SECONDS)

            def progress(done: int, total: int, what: str) -> None:
                bar.update(task, completed=done, total=total, description=f"{exp.name} {what}")
                lines(f"{exp.name}: {what} [{done}/{total}]", force=done >= total)

            report = exp.run(config, progress)
    except KeyboardInterrupt:
        if OPTS.debug:
            raise
        write_interrupted(exp.name, config, target, command=command_line(), started=started)
        print(
            f"interrupted: experiment {exp.name} did not finish; no results were written, "
            f"{target / 'run.json'} says so",
            file=sys.stderr,
            flush=True,
        )
        raise typer.Exit(EXIT_INTERRUPTED) from None
    write_experiment(report, target, command=command_line())
    if OPTS.json:
        out.print_json(
            data={
                "experiment": exp.name,
                "out": str(target),
                "summary": report.summary,
                "wall_seconds": report.wall_seconds,
            }
        )
        return
    if not OPTS.quiet:
        out.print(report.summary, markup=False, highlight=False)
        out.print(f"Report: {target / 'report.md'} ({report.wall_seconds:.1f} s)", markup=False)


def register_experiments() -> None:
    """Add one command per registered experiment (idempotent)."""
    global _registered
    if _registered:
        return
    import importlib.util

    from whsim.experiments import EXPERIMENTS

    for name, module in EXPERIMENTS.items():
        # A registry line whose module is not written yet is left out here;
        # tests/test_experiments.py checks that every entry imports.
        if importlib.util.find_spec(module) is not None:
            _build_command(name)
    _registered = True
