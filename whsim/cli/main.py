"""The ``whsim`` command line (Typer).

Commands: ``run``, ``compare``, ``validate``, ``schema``, ``policies``,
``experiment NAME``, ``train``, ``replay``, ``fit-demand`` and ``size``: one
module each in this package, the shared options and helpers in
:mod:`whsim.cli.common`.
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
import signal
import sys
from typing import Annotated

import typer

from whsim.cli.common import (
    EXIT_BAD_INPUT,
    EXIT_INTERRUPTED,
    EXIT_TERMINATED,
    OPTS,
    Terminated,
    err,
    on_sigterm,
)
from whsim.cli.compare import compare
from whsim.cli.demand import fit_demand
from whsim.cli.experiment import experiment_app
from whsim.cli.info import list_policies, schema, validate
from whsim.cli.replay import replay
from whsim.cli.run import run
from whsim.cli.size import size
from whsim.cli.train import train
from whsim.errors import WhsimError

__all__ = ["app", "main"]

app = typer.Typer(
    name="whsim",
    help="Simulate warehouse robot fleets and compare dispatch policies.",
    no_args_is_help=False,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)
app.command()(run)
app.command()(compare)
app.command()(validate)
app.command()(schema)
app.command("policies")(list_policies)
app.command("train")(train)
app.command()(replay)
app.command("fit-demand")(fit_demand)
app.command()(size)
app.add_typer(experiment_app, name="experiment")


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


def _split_global_flags(argv: list[str]) -> list[str]:
    # Fresh flags for each command line, so that main() can run again in one process.
    OPTS.debug = OPTS.quiet = OPTS.json = False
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
        signal.signal(signal.SIGTERM, on_sigterm)
    args = _split_global_flags(list(sys.argv[1:] if argv is None else argv))
    try:
        if "experiment" in args:
            from whsim.cli.experiment import register_experiments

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
