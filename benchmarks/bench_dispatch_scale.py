"""Benchmark: ms per dispatch call at 100 to 1,000 robots, exact path against pruned.

Two tables. The default one times synthetic states; ``--real`` times the
states of real saturated days (below).

Synthetic states: on the warehouse-10-20 floor (Moving AI map 63 x 161, 5,699 cells), for each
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

Real states (``--real``): for each map and fleet size, day 1 of the shipped
scenario with ``--robots`` robots, demand ``--per-robot`` orders an hour per
robot (24: saturated, as in ``bench_traffic.py``), ``asnas-swap`` and the pibt
navigator, runs to ``--warm`` seconds; then ``--record`` consecutive ticks
run with every dispatcher call's state kept. Printed per run: the waiting
orders, empty robots and free ones (empty, no order) at the last tick, and
the engine's own ms per tick over the recorded ticks (whole tick, dispatch,
navigation). Then the recorded states are replayed, in order, through fresh
dispatchers (``--repeats`` times, taking turns with the baseline's, the
per-tick minimum kept, the first ticks left out: they copy in every waiting
order's field at once): wall ms
per call, its 90th percentile and the thread's CPU ms (what the machine's
other load does not inflate). ``--baseline FILE`` replays the same states
through the same-named dispatcher class of another copy of the module
(e.g. ``git show HEAD~1:policies/dispatch/asnas.py > /tmp/asnas_old.py``) and
says whether every answer is the same; ``--profile`` prints a cProfile of the
first replay; ``--cache DIR`` keeps the recorded states between runs.

Run: ``python benchmarks/bench_dispatch_scale.py [--robots 100,200,400,1000]
[--orders 100,200,300,600] [--ticks 30] [--exact-ticks 5] [--policies ...]``,
or ``python benchmarks/bench_dispatch_scale.py --real [--maps
warehouse-10-20,warehouse-20-40] [--robots 400,1000] [--warm 1800] [--record
200] [--baseline FILE] [--profile] [--cache DIR]``.
"""

from __future__ import annotations

import argparse
import cProfile
import functools
import importlib.util
import math
import pickle
import pstats
import time
from pathlib import Path

import numpy as np

from policies.base import PolicyContext, make_dispatcher, make_navigator, parse_policy_spec
from policies.dispatch.asnas import assignment_costs
from policies.navigation.shortest_path import ShortestPath
from whsim.engine import DayEngine
from whsim.layout import Layout
from whsim.scenario import load_scenario
from whsim.world import NO_ORDER, World

POLICIES = "asnas,asnas-swap,hungarian"
CONTEXT = PolicyContext(idle_return=False, horizon=64800, day=1, scenario_name="bench")
WARM_TICKS = 20  # replayed ticks left out of the figures: the caches fill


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


# ------------------------------------------------------------ real saturated states
class Recorder:
    """Wraps a dispatcher in a running engine: times each call and, once
    ``recording``, keeps the state each call saw (what a matrix dispatcher reads)."""

    def __init__(self, dispatcher) -> None:
        self._inner = dispatcher
        self.name = dispatcher.name
        self.needs_every_tick = getattr(dispatcher, "needs_every_tick", False)
        self.recording = False
        self.states: list[tuple[np.ndarray, ...]] = []
        self.seconds = self.cpu = 0.0

    def reset(self, *args) -> None:
        self._inner.reset(*args)

    def assign(self, view):
        if self.recording:
            self.states.append(
                (view.robot_cell.copy(), view.robot_load.copy(), view.robot_order.copy(),
                 view.waiting_orders().copy())
            )  # fmt: skip
        start, start_cpu = time.perf_counter(), time.thread_time()
        out = self._inner.assign(view)
        self.cpu += time.thread_time() - start_cpu
        self.seconds += time.perf_counter() - start
        return out


class TimedNavigator:
    """Wraps a navigator, adding up the wall and CPU time of its ``moves`` calls."""

    def __init__(self, navigator) -> None:
        self._inner = navigator
        self.seconds = self.cpu = 0.0

    def __getattr__(self, name):
        return getattr(self._inner, name)

    def reset(self, *args) -> None:
        self._inner.reset(*args)

    def moves(self, view, goals):
        start, start_cpu = time.perf_counter(), time.thread_time()
        out = self._inner.moves(view, goals)
        self.cpu += time.thread_time() - start_cpu
        self.seconds += time.perf_counter() - start
        return out


class ReplayView:
    """The part of a :class:`~whsim.world.WorldView` a matrix dispatcher reads,
    set to one recorded state after another (one object, so caches carry over
    from tick to tick as in the day)."""

    def __init__(self, layout: Layout, order_cell: np.ndarray, n_robots: int) -> None:
        self.layout = layout
        self.order_cell = order_cell
        self.n_robots = n_robots

    def show(self, state: tuple[np.ndarray, ...]) -> None:
        self.robot_cell, self.robot_load, self.robot_order, self._waiting = state

    def waiting_orders(self) -> np.ndarray:
        return self._waiting

    @property
    def n_waiting(self) -> int:
        return len(self._waiting)


def scenario_for(map_name: str, robots: int, per_robot: float, horizon: int):
    """A shipped map's scenario with ``robots`` robots and ``per_robot`` orders an hour each."""
    sc = load_scenario(map_name, horizon=horizon, days=1)
    return sc.model_copy(
        update={
            "fleet": sc.fleet.model_copy(update={"robots": robots}),
            "demand": sc.demand.model_copy(update={"orders_per_hour": per_robot * robots}),
        }
    )


def record(map_name: str, robots: int, args) -> dict:
    """Run day 1 to ``args.warm`` s, then record ``args.record`` ticks of dispatcher states."""
    sc = scenario_for(map_name, robots, args.per_robot, max(64800, args.warm + args.record + 1))
    dispatcher = Recorder(make_dispatcher(args.policy))
    navigator = TimedNavigator(make_navigator("pibt"))
    engine = DayEngine(sc, 1, dispatcher, navigator)
    engine.run_until(args.warm)
    dispatcher.recording = True
    dispatcher.seconds = navigator.seconds = dispatcher.cpu = navigator.cpu = 0.0
    ticks, start, start_cpu = engine.ticks, time.perf_counter(), time.thread_time()
    engine.run_until(args.warm + args.record)
    wall, cpu = time.perf_counter() - start, time.thread_time() - start_cpu
    ticks = max(engine.ticks - ticks, 1)
    view = engine.world.view
    return {
        "map": map_name,
        "robots": robots,
        "states": dispatcher.states,
        "order_cell": view.order_cell[: view.n_orders].copy(),
        "tick_ms": 1000 * wall / ticks,
        "dispatch_ms": 1000 * dispatcher.seconds / ticks,
        "navigation_ms": 1000 * navigator.seconds / ticks,
        "tick_cpu_ms": 1000 * cpu / ticks,
        "dispatch_cpu_ms": 1000 * dispatcher.cpu / ticks,
        "navigation_cpu_ms": 1000 * navigator.cpu / ticks,
    }


def replay(rec: dict, layout: Layout, makers: list, repeats: int, profile: bool) -> list[dict]:
    """ms per call of fresh dispatchers from each of ``makers`` on the recorded states.

    Each repeat runs every maker in turn (so all see the same machine load)
    and starts fresh dispatchers (empty caches); the per-tick minimum over
    repeats filters out the machine's other load. The layout's fields of
    every order are computed first: a day's BFS per new order is the same for
    every dispatcher and is left out (the engine's figures include it).
    """
    waiting = np.unique(np.concatenate([state[3] for state in rec["states"]]))
    for cell in np.unique(rec["order_cell"][waiting]).tolist():
        layout.distance_field(cell)
    wall = [np.full(len(rec["states"]), np.inf) for _ in makers]
    cpu = [np.full(len(rec["states"]), np.inf) for _ in makers]
    answers: list[list[np.ndarray]] = [[] for _ in makers]
    profiler = cProfile.Profile() if profile else None
    for rep in range(repeats):
        for k, make in enumerate(makers):
            view = ReplayView(layout, rec["order_cell"], rec["robots"])
            dispatcher = make()
            dispatcher.reset(view, np.random.default_rng(0), CONTEXT)
            answers[k] = []
            for tick, state in enumerate(rec["states"]):
                view.show(state)
                if profiler is not None and rep == k == 0 and tick == WARM_TICKS:
                    profiler.enable()
                start, start_cpu = time.perf_counter(), time.thread_time()
                answers[k].append(dispatcher.assign(view))
                cpu[k][tick] = min(cpu[k][tick], time.thread_time() - start_cpu)
                wall[k][tick] = min(wall[k][tick], time.perf_counter() - start)
            if profiler is not None and rep == k == 0:
                profiler.disable()
    if profiler is not None:
        pstats.Stats(profiler).sort_stats("tottime").print_stats(18)
    # The first calls copy in the fields of every waiting order at once.
    return [
        {
            "ms": 1000 * float(w[WARM_TICKS:].mean()),
            "p90": 1000 * float(np.percentile(w[WARM_TICKS:], 90)),
            "cpu_ms": 1000 * float(c[WARM_TICKS:].mean()),
            "answers": a,
        }
        for w, c, a in zip(wall, cpu, answers, strict=True)
    ]


def load_classes(path: str) -> dict[str, type]:
    """The dispatcher classes of another copy of ``asnas.py`` / ``hungarian.py``."""
    spec = importlib.util.spec_from_file_location(f"baseline_{Path(path).stem}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return {getattr(cls, "name", ""): cls for cls in vars(module).values() if isinstance(cls, type)}


def real_states(args) -> None:
    """The ``--real`` table: engine timings, then replayed dispatch timings."""
    baseline = {}
    for path in args.baseline or []:
        baseline.update(load_classes(path))
    print(
        f"{'':<30} {'':>10} | {'engine ms/tick: wall':^22} | {'cpu':^17} | "
        f"{'replayed ms/call':^22}" + (f" | {'baseline':^19}" if baseline else "")
    )
    print(
        f"{'map':<16} {'robots':>6} {'waiting':>7} {'empty':>5} {'free':>4} | "
        f"{'tick':>6} {'disp':>6} {'nav':>6} | {'tick':>5} {'disp':>5} {'nav':>5} | "
        f"{'wall':>6} {'p90':>6} {'cpu':>6}"
        + (f" | {'wall':>6} {'cpu':>6} {'same':>5}" if baseline else "")
    )
    spec = parse_policy_spec(args.policy)
    for map_name in args.maps.split(","):
        layout = load_scenario(map_name).build_layout()
        for robots in (int(r) for r in args.robots.split(",")):
            cache = Path(args.cache) / f"{map_name}-{robots}-{args.warm}-{args.record}.pkl"
            if args.cache and cache.exists():
                rec = pickle.loads(cache.read_bytes())
            else:
                rec = record(map_name, robots, args)
                if args.cache:
                    cache.parent.mkdir(parents=True, exist_ok=True)
                    cache.write_bytes(pickle.dumps(rec))
            last = rec["states"][-1]
            empty = last[1] == NO_ORDER
            makers = [functools.partial(make_dispatcher, spec)]
            if baseline:
                chaining = make_dispatcher(spec).chaining
                makers.append(functools.partial(baseline[spec.name], chaining=chaining))
            new, *old = replay(rec, layout, makers, args.repeats, args.profile)
            line = (
                f"{map_name:<16} {robots:>6} {len(last[3]):>7} {int(empty.sum()):>5} "
                f"{int((empty & (last[2] == NO_ORDER)).sum()):>4} | {rec['tick_ms']:>6.2f} "
                f"{rec['dispatch_ms']:>6.2f} {rec['navigation_ms']:>6.2f} | "
                f"{rec['tick_cpu_ms']:>5.2f} {rec['dispatch_cpu_ms']:>5.2f} "
                f"{rec['navigation_cpu_ms']:>5.2f} | {new['ms']:>6.3f} {new['p90']:>6.3f} "
                f"{new['cpu_ms']:>6.3f}"
            )
            if old:
                pairs = zip(old[0]["answers"], new["answers"], strict=True)
                same = all(np.array_equal(x, y) for x, y in pairs)
                line += f" | {old[0]['ms']:>6.3f} {old[0]['cpu_ms']:>6.3f} {same!s:>5}"
            print(line, flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", default="100,200,400,1000")
    parser.add_argument("--orders", default="100,200,300,600", help="waiting, per fleet size")
    parser.add_argument("--ticks", type=int, default=30)
    parser.add_argument("--exact-ticks", type=int, default=5)
    parser.add_argument("--policies", default=POLICIES)
    parser.add_argument("--seed", type=int, default=1)
    real = parser.add_argument_group("real states (--real)")
    real.add_argument("--real", action="store_true", help="time real saturated days instead")
    real.add_argument("--maps", default="warehouse-10-20,warehouse-20-40")
    real.add_argument("--policy", default="asnas-swap")
    real.add_argument("--per-robot", type=float, default=24.0, help="orders an hour per robot")
    real.add_argument("--warm", type=int, default=1800, help="seconds simulated first")
    real.add_argument("--record", type=int, default=200, help="ticks recorded and replayed")
    real.add_argument("--repeats", type=int, default=5)
    real.add_argument("--baseline", action="append", help="another asnas.py / hungarian.py")
    real.add_argument("--profile", action="store_true")
    real.add_argument("--cache", default="", help="folder that keeps recorded states")
    args = parser.parse_args()
    if args.real:
        if args.robots == parser.get_default("robots"):
            args.robots = "400,1000"
        real_states(args)
        return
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
