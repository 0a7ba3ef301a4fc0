"""Benchmark: ms per dispatch call at 100 to 1,000 robots, exact path against pruned.

On the warehouse-10-20 floor (Moving AI map 63 x 161, 5,699 cells), for each
fleet size: robots on distinct random cells, a third of them loaded, and a
few hundred orders waiting on shelf-adjacent cells. The fleet then runs
``--ticks`` ticks: the pruned dispatcher assigns, the shortest-path
navigator moves, and new orders replace the ones picked up, so the waiting
count stays put and the caches see real tick-to-tick changes (robots move,
orders arrive and are taken).

On the same states the exact path (``exact_max_pairs`` raised so it is
always taken) is timed on the first ``--exact-ticks`` ticks (at 1,000 robots
one exact ``asnas-swap`` call takes seconds), and the total cost of the
pruned assignment is compared with the exact one's (``cost ratio`` mean and
``worst``, pruned / exact; ``pairs``: how many fewer orders the pruned path
assigned, 0 when as many). ``pruned ms`` and ``p99 ms`` leave out the first
call, which copies in the fields of all the waiting orders at once (``first
ms``); in a day they arrive a few per tick. Figures, not assertions.

Run: ``python benchmarks/bench_dispatch_scale.py [--robots 100,200,400,1000]
[--orders 100,200,300,600] [--ticks 30] [--exact-ticks 5] [--policies ...]``.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from policies.base import PolicyContext, make_dispatcher
from policies.dispatch.asnas import assignment_costs
from policies.navigation.shortest_path import ShortestPath
from whsim.layout import Layout
from whsim.scenario import load_scenario
from whsim.world import NO_ORDER, World

POLICIES = "asnas,asnas-swap,hungarian"
CONTEXT = PolicyContext(idle_return=False, horizon=64800, day=1, scenario_name="bench")


def start_world(
    layout: Layout, demand: np.ndarray, robots: int, orders: int, rng: np.random.Generator
) -> World:
    """``robots`` on distinct random cells, a third of them loaded, ``orders`` waiting."""
    # A third of the robots start on an order of their own and pick it up.
    n_loaded = robots // 3
    pick = rng.choice(demand, n_loaded, replace=False)
    rest = np.setdiff1d(np.flatnonzero(~layout.is_entrance), pick)
    cells = np.concatenate([pick, rng.choice(rest, robots - n_loaded, replace=False)])
    world = World(layout, cells)
    for cell in pick.tolist():
        world.add_order(cell, 0, 0.0)
    plan = np.full(robots, NO_ORDER, dtype=np.int64)
    plan[:n_loaded] = np.arange(n_loaded)
    world.assign(plan)
    world.step(np.zeros(robots, dtype=np.int64), 0.0)
    top_up(world, demand, orders, rng, 0.0)
    return world


def top_up(
    world: World, demand: np.ndarray, orders: int, rng: np.random.Generator, now: float
) -> None:
    """New orders on free demand cells until ``orders`` wait."""
    free = demand[world.view.cell_order[demand] == NO_ORDER]
    need = orders - world.n_waiting
    if need > 0:
        for cell in rng.choice(free, min(need, len(free)), replace=False).tolist():
            world.add_order(cell, 0, now)


def total_cost(world: World, out: np.ndarray, chaining: bool) -> tuple[int, int]:
    """(pairs, total cost) of an assignment on the world's current state."""
    view = world.view
    orders = view.waiting_orders()
    cost = assignment_costs(view, orders, chaining)
    robots = np.flatnonzero(out != NO_ORDER)
    columns = np.searchsorted(orders, out[robots])
    return len(robots), int(cost[robots, columns].sum())


def run(layout, demand, spec, robots, orders, ticks, exact_ticks, seed) -> dict[str, float]:
    rng = np.random.default_rng(seed)
    world = start_world(layout, demand, robots, orders, rng)
    view = world.view
    pruned, exact = make_dispatcher(spec), make_dispatcher(spec)
    exact.exact_max_pairs = math.inf  # the exact path, whatever the size
    navigator = ShortestPath()
    for policy in (pruned, exact, navigator):
        policy.reset(view, np.random.default_rng(0), CONTEXT)
    fast, slow, ratios, pair_gap = [], [], [], 0
    for tick in range(ticks):
        start = time.perf_counter()
        out = pruned.assign(view)
        fast.append(time.perf_counter() - start)
        if tick < exact_ticks:
            start = time.perf_counter()
            ref = exact.assign(view)
            slow.append(time.perf_counter() - start)
            pairs, cost = total_cost(world, out, pruned.chaining)
            ref_pairs, ref_cost = total_cost(world, ref, exact.chaining)
            pair_gap = max(pair_gap, ref_pairs - pairs)
            ratios.append(cost / ref_cost if ref_cost else 1.0)
        world.assign(out)
        world.step(navigator.moves(view, world.goals()), float(tick + 1))
        top_up(world, demand, orders, rng, float(tick + 1))
    # The first call copies in the fields of every waiting order at once (a
    # day's orders arrive a few per tick): it is shown on its own.
    steady = fast[1:] or fast
    return {
        "exact": 1000.0 * float(np.mean(slow)) if slow else math.nan,
        "first": 1000.0 * fast[0],
        "pruned": 1000.0 * float(np.mean(steady)),
        "pruned_p99": 1000.0 * float(np.percentile(steady, 99)),
        "ratio": float(np.mean(ratios)) if ratios else math.nan,
        "worst": float(np.max(ratios)) if ratios else math.nan,
        "pair_gap": pair_gap,
        "free": int(np.count_nonzero(view.robot_load == NO_ORDER)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", default="100,200,400,1000")
    parser.add_argument("--orders", default="100,200,300,600", help="waiting, per fleet size")
    parser.add_argument("--ticks", type=int, default=30)
    parser.add_argument("--exact-ticks", type=int, default=5)
    parser.add_argument("--policies", default=POLICIES)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    scenario = load_scenario("warehouse-10-20")
    layout = scenario.build_layout()
    demand = scenario.demand_cells(layout)
    # Warm the layout's field cache: neither path pays a first BFS.
    for cell in demand.tolist():
        layout.distance_field(cell)
    print(
        f"{'dispatcher':<26} {'robots':>6} {'orders':>6} {'exact ms':>9} {'pruned ms':>9} "
        f"{'p99 ms':>7} {'first ms':>8} {'speed-up':>8} {'cost ratio':>10} {'worst':>6} "
        f"{'pairs':>5}"
    )
    sizes = zip(
        [int(r) for r in args.robots.split(",")],
        [int(m) for m in args.orders.split(",")],
        strict=True,
    )
    for robots, orders in sizes:
        for spec in args.policies.split(","):
            f = run(layout, demand, spec, robots, orders, args.ticks, args.exact_ticks, args.seed)
            print(
                f"{spec:<26} {robots:>6} {orders:>6} {f['exact']:>9.2f} {f['pruned']:>9.3f} "
                f"{f['pruned_p99']:>7.3f} {f['first']:>8.2f} {f['exact'] / f['pruned']:>7.0f}x "
                f"{f['ratio']:>10.4f} {f['worst']:>6.3f} {-f['pair_gap']:>5}"
            )


if __name__ == "__main__":
    main()
