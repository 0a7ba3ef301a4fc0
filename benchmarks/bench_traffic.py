"""Traffic at scale: orders fulfilled per hour and ms per tick, pibt beside shortest-path.

For each map (warehouse-10-20, warehouse-20-40), fleet size (10 ... 1,000
robots) and navigator, one hour (3,600 ticks) of asnas-swap with demand at
24 orders an hour per robot. Prints, per run: orders fulfilled in the hour,
lost arrivals, the day's order bound, robots frozen at the end (work, no move
in the last 300 steps), and milliseconds per tick split into dispatch,
navigation and the rest (world, SimPy, bookkeeping).

Then the planning step alone at 400 robots on warehouse-10-20: the compiled
PIBT kernel beside the plain-Python reference (``plan_reference``, the same
algorithm interpreted; Kei18/pypibt itself is not installable here).

``--day`` runs one whole 18-h day of warehouse-20-40 at 1,000 robots and
prints its wall time.

Usage::

    python benchmarks/bench_traffic.py                       # the whole table
    python benchmarks/bench_traffic.py --robots 100,400 --maps warehouse-10-20
    python benchmarks/bench_traffic.py --day                 # the 18-h day only
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np

from policies.base import make_dispatcher, make_navigator
from whsim.engine import DayEngine
from whsim.scenario import load_scenario

PER_ROBOT = 24.0  # orders an hour per robot
WINDOW = 300


class Timed:
    """Wraps a policy, adding up the wall time of its decision calls."""

    def __init__(self, policy, method: str) -> None:
        self._policy = policy
        self._method = method
        self.seconds = 0.0
        for attr in ("name", "needs_every_tick", "navigator"):
            if hasattr(policy, attr):
                setattr(self, attr, getattr(policy, attr))

    def reset(self, *args) -> None:
        self._policy.reset(*args)

    @property
    def waiting(self):
        return getattr(self._policy, "waiting", None)

    def __getattr__(self, name):
        return getattr(self._policy, name)

    def _call(self, *args):
        start = time.perf_counter()
        out = getattr(self._policy, self._method)(*args)
        self.seconds += time.perf_counter() - start
        return out

    def assign(self, view):
        return self._call(view)

    def moves(self, view, goals):
        return self._call(view, goals)


def scenario_for(map_name: str, robots: int, horizon: int):
    sc = load_scenario(map_name, horizon=horizon, days=1)
    return sc.model_copy(
        update={
            "fleet": sc.fleet.model_copy(update={"robots": robots}),
            "demand": sc.demand.model_copy(update={"orders_per_hour": PER_ROBOT * robots}),
        }
    )


def one_run(map_name: str, robots: int, navigator: str, horizon: int) -> dict:
    sc = scenario_for(map_name, robots, horizon)
    dispatcher = Timed(make_dispatcher("asnas-swap"), "assign")
    nav = Timed(make_navigator(navigator), "moves")
    engine = DayEngine(sc, 1, dispatcher, nav)
    start = time.perf_counter()
    day = engine.run()
    wall = time.perf_counter() - start
    world = engine.world
    work = (world.view.robot_load >= 0) | (world.view.robot_order >= 0)
    frozen = work & (horizon - world.last_moved >= min(WINDOW, horizon))
    ticks = max(engine.ticks, 1)
    counts = day.order_counts()
    return {
        "map": map_name,
        "robots": robots,
        "navigator": navigator,
        "fulfilled": counts["fulfilled"],
        "lost": counts["lost"],
        "bound": day.extra.get("orders_bound"),
        "frozen": int(frozen.sum()),
        "dispatch_ms": 1000 * dispatcher.seconds / ticks,
        "navigation_ms": 1000 * nav.seconds / ticks,
        "rest_ms": 1000 * (wall - dispatcher.seconds - nav.seconds) / ticks,
        "tick_ms": 1000 * wall / ticks,
        "wall_s": wall,
    }


def kernel_step_times(robots: int = 400, ticks: int = 200) -> tuple[float, float]:
    """ms per planning step, compiled vs reference, on states of a real warehouse-10-20 hour."""
    from policies.navigation import pibt as pibt_module

    sc = scenario_for("warehouse-10-20", robots, 3600)
    nav = make_navigator("pibt")
    engine = DayEngine(sc, 1, make_dispatcher("asnas-swap"), nav)
    engine.run_until(600)  # a busy floor
    times = {}
    for compiled in (True, False):
        calls: list[float] = []
        kernel = pibt_module.plan if compiled else pibt_module.plan_reference

        def timed(*args, kernel=kernel, calls=calls):
            start = time.perf_counter()
            out = kernel(*args)
            calls.append(time.perf_counter() - start)
            return out

        nav._plan = timed
        engine.run_until(engine.now + ticks)
        times[compiled] = 1000 * float(np.median(calls))
    nav._plan = pibt_module.plan
    return times[True], times[False]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--maps", default="warehouse-10-20,warehouse-20-40")
    ap.add_argument("--robots", default="10,50,100,200,400,1000")
    ap.add_argument("--navigators", default="pibt,shortest-path")
    ap.add_argument("--horizon", type=int, default=3600)
    ap.add_argument("--day", action="store_true", help="only the 18-h day at 1,000 robots")
    args = ap.parse_args()
    print(f"# {platform.processor() or platform.machine()}, {os.cpu_count()} cores")

    if args.day:
        row = one_run("warehouse-20-40", 1000, "pibt", 64800)
        print(
            f"warehouse-20-40, 1,000 robots, pibt, 18-h day: {row['fulfilled']} orders, "
            f"frozen {row['frozen']}, wall {row['wall_s']:.0f} s ({row['tick_ms']:.2f} ms/tick: "
            f"dispatch {row['dispatch_ms']:.2f}, navigation {row['navigation_ms']:.2f}, "
            f"rest {row['rest_ms']:.2f})"
        )
        return

    # Compile the kernels outside the timed runs.
    one_run("warehouse-10-20", 10, "pibt", 50)
    print(
        "| map | robots | navigator | fulfilled / h | lost | bound | frozen | "
        "dispatch ms | navigation ms | rest ms | tick ms |"
    )
    print("|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for map_name in args.maps.split(","):
        for robots in (int(r) for r in args.robots.split(",")):
            for navigator in args.navigators.split(","):
                r = one_run(map_name, robots, navigator, args.horizon)
                print(
                    f"| {r['map']} | {r['robots']} | {r['navigator']} | {r['fulfilled']} | "
                    f"{r['lost']} | {r['bound']} | {r['frozen']} | {r['dispatch_ms']:.2f} | "
                    f"{r['navigation_ms']:.2f} | {r['rest_ms']:.2f} | {r['tick_ms']:.2f} |",
                    flush=True,
                )
    compiled, reference = kernel_step_times()
    print(
        f"\nPIBT planning step, 400 robots on warehouse-10-20 (median of 200 ticks): "
        f"compiled {compiled:.3f} ms, plain-Python reference {reference:.2f} ms"
    )


if __name__ == "__main__":
    main()
