"""Benchmark: what writing the report costs beside simulating the days (issue 14).

For each scenario (``seed-replica``, ``seed-replica-congested``) it simulates
``--days`` days and writes the run folder the way ``whsim run`` does: without
figures after the finished days :class:`whsim.cli.run.PartialWrites` picks
(two seconds of simulating apart and at most 5 % of it; never
the last day) and once at the end with them. It prints, per day:

* ``simulate``: seconds of simulation (the engine alone);
* ``report``: seconds of all those writes, divided by the days;
* the share ``report / simulate`` (target: at most 10 %), and the report
  split into its parts: ``tables s/day``, the partial table-only writes
  divided by the days (and how many there were), and ``final s/run``, the
  one last write with the figures (tables included).

Timings on a shared machine are noisy: each figure is from the best of
``--repeat`` runs (by report seconds).

Run: ``python benchmarks/bench_report.py [--days N] [--repeat R] [SCENARIO ...]``.
"""

from __future__ import annotations

import argparse
import platform
import tempfile
import time
from pathlib import Path

from whsim.cli.run import PartialWrites
from whsim.engine import simulate
from whsim.metrics import RunResult
from whsim.report.render import write_run
from whsim.scenario import load_scenario

SCENARIOS = ("seed-replica", "seed-replica-congested")


def cli_run(name: str, days: int, out: Path) -> tuple[float, float, float, int]:
    """Simulate ``days`` days writing as ``whsim run`` does.

    Returns:
        ``(simulate seconds, partial-write seconds, final-write seconds, partial writes)``.
    """
    scenario = load_scenario(name, days=days)
    writes = PartialWrites(days)

    def after_day(partial: RunResult) -> None:
        if writes.due(len(partial.days)):
            writes.write(lambda: write_run(partial, out, force=True, plots=False))

    start = time.perf_counter()
    run = simulate(scenario, on_day=after_day)
    sim = time.perf_counter() - start - writes.writing
    start = time.perf_counter()
    write_run(run, out, force=True, plots=True)
    return sim, writes.writing, time.perf_counter() - start, writes.writes


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("scenarios", nargs="*", default=list(SCENARIOS))
    parser.add_argument("--days", type=int, default=10)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    print(f"python {platform.python_version()} on {platform.machine()}, {args.days} days each")
    print(
        f"{'scenario':<24} {'simulate s/day':>14} {'report s/day':>13} {'share':>7} "
        f"{'tables s/day':>13} {'final s/run':>12}"
    )
    for name in args.scenarios:
        with tempfile.TemporaryDirectory() as tmp:
            runs = [cli_run(name, args.days, Path(tmp) / f"r{i}") for i in range(args.repeat)]
        sim, tables, final, n_writes = min(runs, key=lambda r: r[1] + r[2])
        sim /= args.days
        report = (tables + final) / args.days
        print(
            f"{name:<24} {sim:>14.3f} {report:>13.3f} {report / sim:>7.1%} "
            f"{tables / args.days:>13.3f} {final:>12.3f}  ({n_writes} partial writes)"
        )


if __name__ == "__main__":
    main()
