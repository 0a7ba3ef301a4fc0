"""``whsim replay``: write the animated replay page of one day of a run folder."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from whsim.cli.common import OPTS, out


def replay(
    run_dir: Annotated[Path, typer.Argument(help="A run folder written by `whsim run`.")],
    day: Annotated[int, typer.Option("--day", help="The day to replay (1-based).")] = 1,
    page: Annotated[
        Path | None,
        typer.Option(
            "--out", help="The page (default: RUN_DIR/replay.html; replay_dayN.html for N > 1)."
        ),
    ] = None,
) -> None:
    """Write RUN_DIR/replay.html: the day re-simulated from run.json, checked, animated.

    Runs are deterministic: the day is simulated again from the folder's
    run.json (resolved scenario, seeds, policies) and its tables must equal
    the folder's before the page is written.
    """
    from whsim.replay import write_replay

    target, _ = write_replay(run_dir, day, page)
    report(target, day)


def report(target: Path, day: int) -> None:
    """Say where the page is and how big (``--json``: as a JSON object)."""
    size = target.stat().st_size
    if OPTS.json:
        out.print_json(data={"replay": str(target), "day": day, "bytes": size})
    elif not OPTS.quiet:
        out.print(f"Replay of day {day}: {target} ({size / 1e6:.2f} MB)")
