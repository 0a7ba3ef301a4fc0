"""Benchmark: seconds per simulated day, and robot-steps per second at scale.

Prints (does not assert):

* seconds per 18-hour seed-replica day with asnas-swap (mean over days),
* fleet robot-steps per second with 2, 20 and 200 robots on the Moving AI
  map ``warehouse-10-20-10-2-1`` (asnas-swap + shortest-path, every tick
  computed: ``skip_idle=False``; demand scaled with the fleet).

Run: ``python benchmarks/bench_day.py [--days N] [--steps S]``.
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

from whsim.engine import simulate_day
from whsim.scenario import load_scenario


def seed_replica_day(days: int) -> None:
    scenario = load_scenario("seed-replica")
    walls, ticks = [], []
    for day in range(1, days + 1):
        start = time.perf_counter()
        result = simulate_day(scenario, day, "asnas-swap")
        walls.append(time.perf_counter() - start)
        ticks.append(result.ticks)
    print(
        f"seed-replica, asnas-swap: {np.mean(walls):.3f} s per 18-hour day "
        f"(min {min(walls):.3f}, max {max(walls):.3f}, {days} days; "
        f"{np.mean(ticks):.0f} of 64800 ticks computed, the rest skipped as idle)"
    )


def fleet_scale(robots: int, steps: int) -> None:
    base = load_scenario("warehouse-10-20", horizon=steps)
    data = base.model_dump(mode="json")
    data["fleet"]["robots"] = robots
    data["demand"]["orders_per_hour"] = 120.0 * robots
    from whsim.scenario import parse_scenario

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
    parser.add_argument("--days", type=int, default=5, help="seed-replica days to time")
    parser.add_argument("--steps", type=int, default=600, help="ticks per fleet-scale run")
    args = parser.parse_args()
    print(
        f"machine: {platform.machine()}, {platform.python_implementation()} "
        f"{platform.python_version()}, numpy {np.__version__}"
    )
    seed_replica_day(args.days)
    for robots in (2, 20, 200):
        fleet_scale(robots, args.steps)


if __name__ == "__main__":
    main()
