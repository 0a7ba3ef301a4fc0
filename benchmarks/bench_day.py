"""Benchmark: seconds per simulated day, beside the bare SimPy floor (issue 14).

Prints (does not assert), all measured in this one run:

* the **floor**: two bare SimPy processes ticking every one of a day's
  64,800 steps (what any SimPy day of this horizon costs at least);
* per scenario (``seed-replica``, asnas-swap; ``seed-replica-congested``),
  per 18-hour day of days 2..N (the days the CLI figure covers too): the
  seconds spent simulating (``simulate``), the seconds spent writing the
  report (``write_run`` without plots after the days the CLI writes after,
  :class:`whsim.cli.run.PartialWrites`, and once more with plots at the end;
  read as ``(report time of N days - of 1 day) / (N - 1)``),
  and the CLI total ``whsim run SCENARIO --days N --out DIR`` read the same
  way, so the start-up (imports, numba cache loads) cancels out; each figure
  also as a multiple of the floor (targets: 3x for seed-replica, 5x for the
  congested one);
* optionally (``--scale``) fleet robot-steps per second with 2, 20 and 200
  robots on the Moving AI map ``warehouse-10-20-10-2-1``.

Timings on a shared machine are noisy: the floor is measured again beside
each timed run, and each figure is the best multiple of ``--repeat`` runs.

Run: ``python benchmarks/bench_day.py [--days N] [--repeat R] [--scale]``.
"""

from __future__ import annotations

import argparse
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import simpy

from whsim.cli.run import PartialWrites
from whsim.engine import simulate, simulate_day
from whsim.report.render import write_run
from whsim.scenario import load_scenario

HORIZON = 64_800
SCENARIOS = ("seed-replica", "seed-replica-congested")


def floor(horizon: int = HORIZON) -> float:
    """Seconds for two bare SimPy processes ticking every step of a day."""

    def ticker(env: simpy.Environment):
        for _ in range(horizon):
            yield env.timeout(1)

    env = simpy.Environment()
    env.process(ticker(env))
    env.process(ticker(env))
    start = time.perf_counter()
    env.run()
    return time.perf_counter() - start


def simulate_and_report(name: str, days: int, out: Path) -> tuple[list[float], float, int]:
    """Simulate ``days`` days, writing the report as the CLI does (``PartialWrites``).

    Returns:
        ``(simulate seconds of each day, report seconds in all, ticks of day 1)``.
    """
    scenario = load_scenario(name, days=days)
    writes = PartialWrites(days)
    marks = [time.perf_counter()]
    sim: list[float] = []

    def after_day(partial) -> None:
        sim.append(time.perf_counter() - marks[0])
        if writes.due(len(partial.days)):
            writes.write(lambda: write_run(partial, out, force=True, plots=False))
        marks[0] = time.perf_counter()

    run = simulate(scenario, on_day=after_day)
    start = time.perf_counter()
    write_run(run, out, force=True)
    return sim, writes.writing + time.perf_counter() - start, run.days[0].ticks


def cli_seconds(name: str, days: int, out: Path) -> float:
    """Wall seconds of ``whsim run NAME --days N --out DIR`` in a subprocess."""
    cmd = [sys.executable, "-m", "whsim.cli", "--quiet", "run", name, "--days", str(days)]
    cmd += ["--out", str(out), "--force"]
    start = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True)
    return time.perf_counter() - start


def per_day(name: str, days: int, repeat: int) -> None:
    """Print one scenario's simulate, report and CLI seconds per day.

    The floor is measured again just before each timed run, and each run's
    multiple is taken against that floor: on a shared machine the load drifts
    between runs more than the figures differ. The best multiple is kept.
    """
    sims, reports, clis = [], [], []
    ticks = 0
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(repeat):
            fl = floor()
            _, rep1, ticks = simulate_and_report(name, 1, Path(tmp) / f"a{r}")
            simn, repn, _ = simulate_and_report(name, days, Path(tmp) / f"b{r}")
            sim = float(np.mean(simn[1:]))  # days 2..N, as the CLI figure
            rep = (repn - rep1) / (days - 1)
            sims.append((sim / fl, sim, fl))
            reports.append((rep / fl, rep, fl))
            fl = floor()
            one = cli_seconds(name, 1, Path(tmp) / f"c{r}")
            many = cli_seconds(name, days, Path(tmp) / f"d{r}")
            cli = (many - one) / (days - 1)
            clis.append((cli / fl, cli, fl, one, many))
    print(f"{name} ({ticks} of {HORIZON} ticks computed on day 1), per day of days 2..{days}:")
    for label, rows in (("simulate", sims), ("report", reports)):
        x, sec, fl = min(rows)
        print(f"  {label:<14} {sec:7.3f} s/day  ({x:5.1f}x the floor of {fl:.3f} s beside it)")
    x, sec, fl, one, many = min(clis)
    print(
        f"  CLI total      {sec:7.3f} s/day  ({x:5.1f}x the floor of {fl:.3f} s beside it; "
        f"({days}-day run {many:.2f} s - 1-day run {one:.2f} s) / {days - 1})"
    )


def fleet_scale(robots: int, steps: int) -> None:
    """Print robot-steps per second of a fleet that ticks every step."""
    from whsim.scenario import parse_scenario

    base = load_scenario("warehouse-10-20", horizon=steps)
    data = base.model_dump(mode="json")
    data["fleet"]["robots"] = robots
    data["demand"]["orders_per_hour"] = 120.0 * robots
    scenario = parse_scenario(
        _yaml(data), source=f"warehouse-10-20 ({robots} robots)", base_dir=base.base_dir
    )
    scenario.build_layout()
    start = time.perf_counter()
    result = simulate_day(scenario, 1, "asnas-swap", skip_idle=False)
    wall = time.perf_counter() - start
    print(
        f"warehouse-10-20, {robots:>3} robots: {robots * result.ticks / wall:>10,.0f} "
        f"robot-steps/s ({result.ticks} ticks in {wall:.2f} s, "
        f"{1000 * result.decision_seconds / result.ticks:.3f} ms/tick in policies, "
        f"{int(result.fulfilled.sum())} orders fulfilled)"
    )


def _yaml(data: dict) -> str:
    import io

    from ruamel.yaml import YAML

    buf = io.StringIO()
    YAML(typ="safe", pure=True).dump(data, buf)
    return buf.getvalue()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--days", type=int, default=5, help="days of the long run (>= 2)")
    parser.add_argument("--repeat", type=int, default=3, help="runs per figure (best kept)")
    parser.add_argument("--scenario", action="append", help="scenario(s) to time")
    parser.add_argument("--scale", action="store_true", help="also time 2/20/200 robots")
    parser.add_argument("--steps", type=int, default=600, help="ticks per fleet-scale run")
    args = parser.parse_args()
    if args.days < 2:
        parser.error("--days must be >= 2 (figures are per extra day)")
    print(
        f"machine: {platform.machine()}, {platform.python_implementation()} "
        f"{platform.python_version()}, numpy {np.__version__}, simpy {simpy.__version__}"
    )
    # Warm up: imports, numba cache loads, layouts; not part of any figure.
    simulate_day(load_scenario("seed-replica", horizon=2_000), 1)
    fl = min(floor() for _ in range(max(3, args.repeat)))
    print(f"floor: two bare SimPy processes ticking {HORIZON:,} steps: {fl:.3f} s (best of 3)")
    for name in args.scenario or SCENARIOS:
        per_day(name, args.days, args.repeat)
    if args.scale:
        for robots in (2, 20, 200):
            fleet_scale(robots, args.steps)


if __name__ == "__main__":
    main()
