"""``whsim compare``: several policies on the same days (common random numbers)."""

from __future__ import annotations

import contextlib
import queue
import threading
from pathlib import Path
from typing import Annotated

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

ExecutorOpt = Annotated[
    str | None,
    typer.Option(
        "--executor",
        help="Where the days run: serial, process (a local process pool) or dask. "
        "Default: process when there is more than one (policy, day) and more than one "
        "job, else serial; dask with --scheduler.",
        metavar="serial|process|dask",
    ),
]


JobsOpt = Annotated[
    int | None,
    typer.Option(
        "--jobs", help="Worker processes (default: the CPU cores; 1 runs serially).", min=1
    ),
]


SchedulerOpt = Annotated[
    str | None,
    typer.Option(
        "--scheduler",
        help="Send the days to the Dask cluster at tcp://HOST:PORT (implies --executor dask).",
    ),
]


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

    The (policy, day) runs go to a process pool by default (one worker per
    core) when there are several; the tables are the same whatever the
    executor.
    """
    # Only what starts the pool is imported before it starts: its workers
    # boot while this process imports the engine and the report (seconds).
    from whsim.sweep import WarmPool, default_jobs

    executor = _executor(executor, scheduler)
    d_list = [p.strip() for p in policies.split(",") if p.strip()]
    n_list = [n.strip() for n in navigators.split(",") if n.strip()] if navigators else [None]
    if not d_list:
        raise WhsimError("--policies: give at least one dispatcher, e.g. asnas,asnas-swap")
    pairs = [(d, n) for d in d_list for n in n_list]
    n_jobs = jobs if jobs is not None else default_jobs()
    pool = None
    if executor in (None, "process") and n_jobs > 1 and len(pairs) > 1:
        # Several pairs on several cores: the sweep will use a pool (see
        # run_sweep), so its workers boot now, beside the loading below.
        pool = WarmPool(n_jobs, d_list)
    with pool if pool is not None else contextlib.nullcontext():
        from whsim.sweep import check_pairs

        scn = load(scenario, seed, horizon, days)
        labels = check_pairs(scn, pairs)  # a bad name or parameter fails before the folder
        target = out_dir or default_target(scn.name, "compare")
        option = "--out" if out_dir is not None else "report folder"
        with output_folder(target, force, option=option):
            try:
                runs = _compare_days(scn, pairs, labels, target, executor, jobs, scheduler, pool)
            except KeyboardInterrupt as exc:
                interrupted(exc, target)
    if OPTS.json:
        out.print_json(data={"out": str(target), "runs": [run_json(r, target) for r in runs]})
    elif not OPTS.quiet:
        from whsim.report.terminal import print_compare

        print_compare(runs, out, warnings=False)
        out.print(f"Report: {target / 'compare.md'}")
    warn_gridlock(runs, labels=True)


def _executor(executor: str | None, scheduler: str | None) -> str | None:
    """The ``--executor`` to use; ``--scheduler`` implies (and needs) dask.

    None lets :func:`whsim.sweep.run_sweep` choose: a pool for several days
    on several cores, serial otherwise.
    """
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
    return executor


def _compare_days(
    scn, pairs, labels: list[str], target: Path, executor: str | None, jobs, scheduler, pool
) -> list:
    """Run the sweep with a progress bar (or lines); write the comparison, partial on Ctrl-C."""
    from whsim.sweep import run_sweep

    total = len(pairs) * scn.days
    lines = ProgressLines()
    done = 0
    prep = _ReportPrep()

    def on_result(pair: int, day) -> None:
        nonlocal done
        done += 1
        prep.add(day)
        progress.advance(task)
        lines(f"{day_line(scn.name, labels[pair], day, scn.days)} [{done}/{total}]")

    with progress_bar() as progress:
        task = progress.add_task(f"{scn.name}: {len(pairs)} policies", total=total)
        try:
            runs = run_sweep(
                scn,
                pairs,
                executor=executor,  # type: ignore[arg-type]
                jobs=jobs,
                scheduler=scheduler,
                on_result=on_result,
                pool=pool,
            )
        except KeyboardInterrupt as exc:
            prep.close()
            partial = [r for r in getattr(exc, "result", None) or [] if r.days]
            if partial:
                from whsim.report.compare import write_compare

                write_compare(
                    partial, target, command=command_line(), seeds=seeds_json(scn), force=True
                )
            raise
    if pool is not None:
        pool.release()  # its workers' exit would cost the report half a second
    # The figures take seconds per policy: say so, or the log looks stuck.
    lines(f"{scn.name}: all {total} days done; drawing the report", force=True)
    prep.close()
    from whsim.report.compare import write_compare

    write_compare(runs, target, command=command_line(), seeds=seeds_json(scn), force=True)
    return runs


class _ReportPrep:
    """The report's groundwork, done in a thread while the workers simulate.

    This process only waits for days meanwhile, so a thread imports the
    report's modules (pandas: a second) and turns each finished day's order
    log into CSV rows (:func:`whsim.report.staging.cache_orders_csv`, the
    report's largest table), starting with the first day back: by then all
    the first work is sent, so the GIL it takes delays none of it. The
    report uses whatever is done and makes the rest; so it does after an
    error here, which it then raises itself.
    """

    def __init__(self) -> None:
        self._days: queue.SimpleQueue = queue.SimpleQueue()
        self._thread: threading.Thread | None = None

    def add(self, day) -> None:
        """Queue a finished day (the first one starts the thread)."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, daemon=True)
            self._thread.start()
        self._days.put(day)

    def close(self) -> None:
        """Wait for the queued days (call before writing the report)."""
        if self._thread is not None:
            self._days.put(None)
            self._thread.join()
            self._thread = None

    def _run(self) -> None:
        try:
            from whsim.report.staging import cache_orders_csv

            while (day := self._days.get()) is not None:
                cache_orders_csv(day)
        except Exception:  # the report makes what is missing, and raises the error itself
            while self._days.get() is not None:  # let close() return
                pass
