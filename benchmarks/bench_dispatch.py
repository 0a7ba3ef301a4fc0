"""Benchmark: decision time per tick of each dispatcher at 2, 20 and 200 robots.

Prints the mean and 99th percentile of the wall time of ``assign`` per fleet
tick (the dispatcher alone; navigation and world updates excluded) on the
Moving AI map ``warehouse-10-20-10-2-1`` with demand scaled to the fleet
(120 orders per robot-hour), every tick computed. Figures, not assertions.

Run: ``python benchmarks/bench_dispatch.py [--steps S] [--policies a,b,...]``.
"""

from __future__ import annotations

import argparse
import io
import time

import numpy as np
from ruamel.yaml import YAML

from policies.base import make_dispatcher, make_navigator
from whsim.engine import DayEngine, resolve_policies
from whsim.scenario import load_scenario, parse_scenario

DEFAULT_POLICIES = "random,asnas,asnas-swap,hungarian,milp:latency=0;work_limit=0.5"


class Timed:
    """Wraps a dispatcher and records the wall time of each ``assign`` call."""

    def __init__(self, inner) -> None:
        self.inner = inner
        self.name = inner.name
        self.needs_every_tick = getattr(inner, "needs_every_tick", False)
        self.samples: list[float] = []

    def reset(self, view, rng, context) -> None:
        self.inner.reset(view, rng, context)

    def assign(self, view):
        start = time.perf_counter()
        out = self.inner.assign(view)
        self.samples.append(time.perf_counter() - start)
        return out


def scaled(robots: int, steps: int):
    base = load_scenario("warehouse-10-20", horizon=steps)
    data = base.model_dump(mode="json")
    data["fleet"]["robots"] = robots
    data["demand"]["orders_per_hour"] = 120.0 * robots
    buf = io.StringIO()
    YAML(typ="safe", pure=True).dump(data, buf)
    scenario = parse_scenario(buf.getvalue(), source=f"{robots} robots", base_dir=base.base_dir)
    layout = scenario.build_layout()
    # Warm the distance-field cache so that no dispatcher pays the first BFS.
    for cell in scenario.demand_cells(layout).tolist():
        layout.distance_field(cell)
    return scenario


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=300, help="ticks per run")
    parser.add_argument("--policies", default=DEFAULT_POLICIES)
    parser.add_argument("--robots", default="2,20,200")
    args = parser.parse_args()
    print(
        f"{'dispatcher':<34} {'robots':>6} {'mean ms':>9} {'p99 ms':>9} {'ticks':>6} {'orders':>7}"
    )
    for robots in [int(r) for r in args.robots.split(",")]:
        scenario = scaled(robots, args.steps)
        for spec in args.policies.split(","):
            d_spec, n_spec = resolve_policies(scenario, spec)
            timed = Timed(make_dispatcher(d_spec))
            engine = DayEngine(scenario, 1, timed, make_navigator(n_spec), skip_idle=False)
            result = engine.run()
            ms = 1000.0 * np.asarray(timed.samples)
            print(
                f"{spec:<34} {robots:>6} {ms.mean():>9.3f} {np.percentile(ms, 99):>9.3f} "
                f"{len(ms):>6} {int(result.fulfilled.sum()):>7}"
            )


if __name__ == "__main__":
    main()
