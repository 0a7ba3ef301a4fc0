"""Benchmark: what writing the report costs beside simulating the days (issue 14).

For each scenario (``seed-replica``, ``seed-replica-congested``) it simulates
``--days`` days, then writes the run folder the way ``whsim run`` does: once
after each finished day without figures (``write_run(..., plots=False)`` on
the days so far) and once at the end with them. It prints, per day:

* ``simulate``: seconds of simulation (the engine alone);
* ``report``: seconds of all those writes, divided by the days;
* the share ``report / simulate`` (target: at most 10 %), and the report
  split into its parts: ``tables s/day``, the per-day table-only writes
  divided by the days, and ``final s/run``, the one last write with the
  figures (tables included).

Timings on a shared machine are noisy: each report figure is the best of
``--repeat`` writes of the same days (the simulation runs once).

Run: ``python benchmarks/bench_report.py [--days N] [--repeat R] [SCENARIO ...]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import platform
import tempfile
import time
from pathlib import Path

from whsim.engine import simulate
from whsim.metrics import RunResult
from whsim.report.render import write_run
from whsim.scenario import load_scenario

SCENARIOS = ("seed-replica", "seed-replica-congested")


def cli_writes(run: RunResult, out: Path) -> tuple[float, float]:
    """Seconds of the per-day table writes, and of the final write with figures."""
    tables = 0.0
    for k in range(1, len(run.days) + 1):
        partial = dataclasses.replace(run, days=run.days[:k], complete=k == len(run.days))
        start = time.perf_counter()
        write_run(partial, out, force=True, plots=False)
        tables += time.perf_counter() - start
    start = time.perf_counter()
    write_run(run, out, force=True, plots=True)
    return tables, time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("scenarios", nargs="*", default=list(SCENARIOS))
    parser.add_argument("--days", type=int, default=3)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    print(f"python {platform.python_version()} on {platform.machine()}, {args.days} days each")
    print(
        f"{'scenario':<24} {'simulate s/day':>14} {'report s/day':>13} {'share':>7} "
        f"{'tables s/day':>13} {'final s/run':>12}"
    )
    for name in args.scenarios:
        scenario = load_scenario(name, days=args.days)
        start = time.perf_counter()
        run = simulate(scenario)
        sim = (time.perf_counter() - start) / args.days
        with tempfile.TemporaryDirectory() as tmp:
            best = min(
                (cli_writes(run, Path(tmp) / f"r{i}") for i in range(args.repeat)),
                key=sum,
            )
        tables, final = best
        report = (tables + final) / args.days
        print(
            f"{name:<24} {sim:>14.3f} {report:>13.3f} {report / sim:>7.1%} "
            f"{tables / args.days:>13.3f} {final:>12.3f}"
        )


if __name__ == "__main__":
    main()
