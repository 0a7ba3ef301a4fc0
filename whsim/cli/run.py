"""``whsim run``: simulate days of a scenario under one policy and write its report."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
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
    day_line,
    default_target,
    interrupted,
    load,
    out,
    output_folder,
    progress_bar,
    run_json,
    seeds_json,
    warn_gridlock,
)
from whsim.errors import WhsimError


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
    replay: Annotated[
        bool,
        typer.Option("--replay", help="Also write replay.html, day 1 animated (`whsim replay`)."),
    ] = False,
) -> None:
    """Simulate days of a scenario under one policy and write its report."""
    from whsim.engine import policy_label, resolve_policies, scenario_navigator
    from whsim.report.terminal import print_run

    scn = load(scenario, seed, horizon, days)
    d_spec, n_spec = resolve_policies(scn, policy, navigator)
    if model is not None:
        d_spec = _with_model(d_spec, model)
    label = policy_label(d_spec, n_spec, scenario_navigator(scn))
    from whsim.report.compare import run_folder_name

    target = out_dir or default_target(scn.name, run_folder_name(label))
    option = "--out" if out_dir is not None else "report folder"
    with output_folder(target, force, option=option):
        try:
            with progress_bar() as progress:
                task = progress.add_task(f"{scn.name} / {label}", total=scn.days)
                result = _simulate_into(
                    scn, str(d_spec), str(n_spec), target, progress, task, label
                )
        except KeyboardInterrupt as exc:
            interrupted(exc, target)
        page = None
        if replay:  # re-simulates day 1 and checks it against the tables just written
            from whsim.replay import write_replay

            page, _ = write_replay(target, 1)
    if OPTS.json:
        data = run_json(result, target)
        if page is not None:
            data["replay"] = str(page)
        out.print_json(data=data)
    elif not OPTS.quiet:
        print_run(result, out, warnings=False)
        out.print(f"Report: {target / 'report.md'}")
        if page is not None:
            out.print(f"Replay: {page}")
    warn_gridlock([result], labels=False)


class PartialWrites:
    """When ``whsim run`` rewrites its folder after a finished day.

    Never after the last day (the final write, with the figures, follows);
    otherwise once at least ``every`` seconds of simulating have passed since
    the last write (or the start) and at least ``1 / share`` times the last
    write's own time, so the partial writes cost at most ``share`` of the
    simulating. At the seed's scale a day simulates in about 0.1 s and a
    write of its tables costs nearly as much: writing after every day would
    double a run. The default share, a twentieth, leaves room for the final
    write within a tenth of the simulating (issue 14's budget for reports);
    the default ``every``, 2 s, is what a first write of about 0.1 s (a
    seed-scale folder, the process's one-time costs included) needs to stay
    within that share too.
    A day that takes longer than ``every`` (a large floor) is written as soon
    as it is done. A Ctrl-C or SIGTERM writes every finished day (the
    caller's except path); only a kill that skips that (``kill -9``, power
    loss) loses the days since the last write, at most ``every`` seconds of
    simulating or ``1 / share`` writes' worth.

    Args:
        days: Days the run was asked for.
        every: The fewest seconds of simulating between two writes.
        share: The most the partial writes may cost, as a share of simulating.
    """

    def __init__(self, days: int, every: float = 2.0, share: float = 0.05) -> None:
        self.days = int(days)
        self.every = float(every)
        self.share = float(share)
        self.writes = 0
        self.writing = 0.0  # seconds spent in partial writes
        self._last = 0.0  # the last write's seconds
        self._since = time.perf_counter()  # the end of the last write, or the start

    def due(self, finished: int) -> bool:
        """Whether to write the folder now, ``finished`` days in."""
        if finished >= self.days:
            return False
        simulating = time.perf_counter() - self._since
        return simulating >= max(self.every, self._last / self.share)

    def write(self, write: Callable[[], object]) -> None:
        """Run ``write`` (one partial write) and account its time."""
        start = time.perf_counter()
        write()
        self._since = time.perf_counter()
        self._last = self._since - start
        self.writing += self._last
        self.writes += 1


def _simulate_into(scenario, policy, navigator, out_dir: Path, progress, task, label: str):
    """Simulate, writing the run folder as :class:`PartialWrites` says; returns the run."""
    from whsim.engine import simulate
    from whsim.report.render import write_run

    lines = ProgressLines()
    partial_writes = PartialWrites(scenario.days)

    def after_day(partial) -> None:
        if partial_writes.due(len(partial.days)):
            partial_writes.write(
                lambda: write_run(
                    partial,
                    out_dir,
                    command=command_line(),
                    seeds=seeds_json(scenario),
                    force=True,
                    plots=False,
                )
            )
        progress.advance(task)
        lines(day_line(scenario.name, label, partial.days[-1], scenario.days))

    try:
        run = simulate(scenario, policy, navigator=navigator, on_day=after_day)
    except KeyboardInterrupt as exc:
        partial = getattr(exc, "result", None)
        if partial is not None and partial.days:
            write_run(
                partial, out_dir, command=command_line(), seeds=seeds_json(scenario), force=True
            )
        raise
    lines(f"{scenario.name}: all {len(run.days)} days done; drawing the report", force=True)
    write_run(run, out_dir, command=command_line(), seeds=seeds_json(scenario), force=True)
    return run


def _with_model(spec: Any, model: Path) -> Any:
    """``spec`` with ``model=PATH``; a clear error if its dispatcher takes no model file."""
    from policies.base import PolicySpec, policy_params

    if "model" not in policy_params("dispatcher", spec.name):
        raise WhsimError(
            f"--model: dispatcher {spec.name!r} takes no model file; use a learned one, "
            "e.g. --policy ddqn or --policy ddqn-m1"
        )
    return PolicySpec(spec.name, {**spec.params, "model": str(model)})
