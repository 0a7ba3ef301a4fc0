"""``whsim size``: run a scenario for each fleet size; the smallest that meets a target.

The sizing itself (targets, fleet variants, the report) is :mod:`whsim.sizing`;
this module reads the options, shows progress and prints the table.
"""

from __future__ import annotations

from typing import Annotated, Any

import typer

from whsim.cli.common import (
    OPTS,
    DaysOpt,
    ForceOpt,
    HorizonOpt,
    OutOpt,
    ProgressLines,
    ScenarioArg,
    SeedOpt,
    command_line,
    default_target,
    load,
    out,
    output_folder,
    progress_bar,
)
from whsim.errors import WhsimError
from whsim.sizing import (
    MEASURES,
    fleet_variant,
    markdown_table,
    parse_robots,
    parse_target,
    size_row,
    verdict,
    write_size_report,
)


def size(
    scenario: ScenarioArg = "default",
    robots: Annotated[
        str,
        typer.Option("--robots", help="Fleet sizes: FROM..TO, FROM..TO:STEP or a list (2,4,8)."),
    ] = "2..40",
    policy: Annotated[
        str | None,
        typer.Option("--policy", help="Dispatcher spec (default: the scenario's)."),
    ] = None,
    navigator: Annotated[
        str | None,
        typer.Option("--navigator", help="Navigator spec (default: the scenario's)."),
    ] = None,
    target: Annotated[
        str | None,
        typer.Option(
            "--target",
            help="What a fleet must meet, e.g. wait_p95<=120 (commas: all of them), on the "
            f"mean over the days; measures: {', '.join(MEASURES)}.",
        ),
    ] = None,
    days: DaysOpt = None,
    seed: SeedOpt = None,
    horizon: HorizonOpt = None,
    out_dir: OutOpt = None,
    force: ForceOpt = False,
    executor: Annotated[
        str | None,
        typer.Option(
            "--executor",
            help="Where each size's days run: serial, process or dask (default: as compare).",
            metavar="serial|process|dask",
        ),
    ] = None,
    jobs: Annotated[
        int | None, typer.Option("--jobs", help="Worker processes (default: the cores).", min=1)
    ] = None,
) -> None:
    """Run the scenario for each fleet size and find the smallest that meets --target.

    Plots orders fulfilled, wait p95 and utilisation against the fleet size;
    every size sees the same days (common random numbers).
    """
    from whsim.sweep import EXECUTORS, check_pairs

    if executor is not None and executor not in EXECUTORS:
        raise WhsimError(f"--executor: must be one of {', '.join(EXECUTORS)}, got {executor!r}")
    sizes = parse_robots(robots)
    targets = parse_target(target) if target else []
    scn = load(scenario, seed, horizon, days)
    label = check_pairs(scn, [(policy, navigator)])[0]
    variants = [fleet_variant(scn, n) for n in sizes]  # every size checked before any runs
    folder = out_dir or default_target(scn.name, "size")
    option = "--out" if out_dir is not None else "report folder"
    with output_folder(folder, force, option=option):
        rows = _run_sizes(scn, variants, sizes, (policy, navigator), label, executor, jobs)
        for row in rows:
            row["meets_target"] = bool(targets) and all(t.holds(row) for t in targets)
        smallest = next((r["robots"] for r in rows if r["meets_target"]), None)
        write_size_report(
            folder, scn, label, rows, targets, smallest, command=" ".join(command_line())
        )
    if OPTS.json:
        out.print_json(
            data={
                "out": str(folder),
                "label": label,
                "target": [str(t) for t in targets],
                "smallest": smallest,
                "sizes": rows,
            }
        )
    elif not OPTS.quiet:
        out.print(markdown_table(rows), markup=False, highlight=False)
        out.print(verdict(targets, smallest, sizes), markup=False, highlight=False)
        out.print(f"Report: {folder / 'size.md'}", markup=False, highlight=False)


def _run_sizes(scn, variants, sizes, pair, label, executor, jobs) -> list[dict[str, Any]]:
    """Each fleet size's days on the sweep executor; one row of means per size."""
    from whsim.sweep import run_sweep

    lines = ProgressLines()
    rows = []
    with progress_bar() as progress:
        task = progress.add_task(f"{scn.name}: {len(sizes)} fleet sizes", total=len(sizes))
        for n, variant in zip(sizes, variants, strict=True):
            (run,) = run_sweep(variant, [pair], executor=executor, jobs=jobs)  # type: ignore[arg-type]
            rows.append(size_row(n, run))
            progress.advance(task)
            lines(f"{scn.name}: {label} with {n} robots done ({len(rows)}/{len(sizes)})")
    return rows
