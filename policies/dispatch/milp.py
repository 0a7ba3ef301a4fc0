"""Rolling-horizon dispatch by exact optimisation, with the solve latency modelled.

Seed 000, section Solution Approaches: "Mixed Integer Linear Programs (MILPs)
with stochasticity ... t_solve ≈ 1-2 minutes ... if the system changes
immediately after a solution is computed, we must wait t_solve -> miss window
to make optimal decisions". This dispatcher is that approach, with the wait
made part of the simulation: a plan computed from the state at time ``t``
takes effect at ``t + L`` (the solve latency, in steps), and until then the
fleet keeps executing its previous plan.

**The model** (one per decision epoch, built from the current state). Robots
``r`` and the candidate waiting orders ``j`` (see *Model size* below) are the
nodes of a routing graph with a depot ``0``; a robot's route is
``0 -> r -> j1 -> j2 -> ... -> 0`` with at most ``k`` orders, every order on
at most one route (one robot per order), and one order at a time per robot
(capacity one: every order is a round trip that ends at the entrance
nearest its cell, where the next one starts). Decision variables:

* ``x[r, j]`` (bool): order ``j`` is robot ``r``'s first order;
* ``y[i, j]`` (bool): order ``j`` follows order ``i`` on some route (legs
  after the first do not depend on the robot, so ``y`` is not per robot);
* ``idle[r]``, ``skip[j]``, ``last[j]`` (bool): the arcs ``r -> 0``,
  ``j -> j`` (order not planned) and ``j -> 0`` (last of its route);
* ``T[j]`` (int): steps from now until ``j`` is dropped off; ``P[j]`` (int,
  ``1..k``): its position on its route; ``on_time[j]`` (bool).

Constraints: ``AddMultipleCircuit`` over all those arcs (every robot node is
entered only from the depot, so each route starts at its own robot and no
two routes are interchangeable: the model has no robot symmetry);
``x[r, j] => T[j] = a[r, j] + e[j], P[j] = 1``; ``y[i, j] => T[j] = T[i] +
d[i, j] + e[j], P[j] = P[i] + 1``; ``on_time[j] => not skip[j], T[j] <= H``.
Here ``a[r, j]`` is the robot's time to reach ``j`` (an empty robot: its
distance; a loaded one: its drop-off trip, then from that entrance, as
:func:`~policies.dispatch.asnas.assignment_costs` with chaining computes it),
``d[i, j]`` the distance from ``i``'s drop-off entrance to ``j``, ``e[j]``
``j``'s distance to its nearest entrance, ``H`` the ``horizon`` parameter.

Objective, lexicographic through weights: maximise ``W1 * on_time +
W2 * busy - travel``, where ``on_time`` counts orders dropped off within
``H`` steps, ``busy`` the robots with a non-empty route, and ``travel`` the
planned steps (each planned order's approach leg and its trip to the
entrance; a loaded robot's current delivery is sunk and not counted). With
``TB`` a bound on ``travel`` (each order's longest possible approach plus
its return) ``W2 = TB + 1`` and ``W1 = W2 * (robots + 1)``, so one more
order on time outweighs any change in the other two terms, and one more busy
robot any change in travel. ``busy`` keeps the policy live: without it an
order that no robot can deliver within ``H`` (a far corner of a large map)
would never be served, as serving it adds travel and no on-time order.

**Solvers** (the ``solver`` parameter). The objective is a sum over robots
of what each route earns, and routes interact only through the orders they
share, so a small model is solved exactly by enumeration
(:mod:`policies.dispatch.milp_kernels`, compiled with numba): every route of
every robot, then a dynamic programme over the sets of orders the robots
take. It returns an optimal plan always, and among the optimal ones a fixed
one: the smallest list of routes, robot by robot, in the order Python
compares lists of columns but with the empty route last (on a tie the
lower-numbered robot works, the earlier orders go first). Its cost grows as
``2^n`` and as the number of routes, so ``solver=auto`` (the default) uses
it within a size gate, :func:`exact_fits`: at most :data:`EXACT_MAX_ORDERS`
orders, a complete graph (``n <= neighbours``: the model CP-SAT would
solve) and :func:`~policies.dispatch.milp_kernels.exact_work` at most
:data:`EXACT_MAX_WORK` (some 30 ms of compiled loops), and CP-SAT above it.
Every seed-replica model (two robots, ``k = 3``: at most 12 orders) is
within the gate; a solve takes tens of microseconds. ``solver=cp-sat``
solves every model with CP-SAT (the behaviour before the exact solver);
``solver=exact`` every model exactly, and is refused for a fleet whose
models may pass :data:`EXACT_MAX_ORDERS` (``2 * k * robots`` orders). The
two solvers reach the same optimum (``on_time``, ``busy``, ``travel`` and
the objective; tested against each other and a brute force), but CP-SAT
picks an arbitrary plan among tied optima, so the plans, and the day
after the first tie, may differ. Each solve's solver is in the trace
(``solver``) and the day's summary counts them.

CP-SAT (``ortools.sat.python.cp_model``), not the MIP solvers behind
``ortools.linear_solver``: the data are integers (BFS distances), the
routes constraint and the enforcement literals state the model without
big-M rows, CP-SAT ships with OR-Tools (no licence or extra backend), and
with ``num_workers=1`` and a fixed ``random_seed`` its search is
deterministic, so with no time limit every solve replays exactly. A
``time_limit`` (wall clock) makes the result depend on the machine; a
``work_limit`` (CP-SAT's ``max_deterministic_time``, in its deterministic
work units of roughly a second) caps a solve and still replays exactly.
Neither limit applies to the exact solver. CP-SAT is fast on the models a
day mostly makes (one or two waiting orders: milliseconds; about 0.1 s
with 50 robots and a dozen waiting orders on warehouse-10-20) but not on
every model: a seed-replica floor with 12 waiting orders and a 40-step
horizon is not proved optimal in 20 s (the exact solver: well under a
millisecond). A large backlog is a team orienteering problem that CP-SAT
may not close for minutes, so give large fleets a ``work_limit``.

**Deadline and Ctrl-C.** Every solve has a wall-clock deadline:
``time_limit``, or :data:`SOLVE_DEADLINE` seconds when it is 0, so no solve
runs unbounded (a solve that reaches it keeps its best plan, ``FEASIBLE`` in
the trace, and that run no longer replays exactly). CP-SAT's own SIGINT
catcher is off (it would end the one solve as if its time were up and swallow
the Ctrl-C, so a run went on to the next solve): in the main thread the
solve runs in a helper thread (one per process) while the main thread
waits, so Ctrl-C (or the CLI's SIGTERM) raises there at once, stops the
search (``CpSolver.stop_search``) and propagates within milliseconds. The
helper thread changes nothing in the search, which stays single-threaded
and deterministic. The exact solver runs in the calling thread, within the
gate's tens of milliseconds at most, so a Ctrl-C waits for it.

**Model size.** At most ``2 * k * robots`` waiting orders enter a model:
first each robot's ``k`` nearest (by ``a[r, j]``), then the orders nearest
to any robot or to an entrance, ties to the earlier order. Each robot's first
arcs go to its :data:`NEIGHBOURS` nearest candidates and each order's
successor arcs to the candidates nearest its drop-off entrance; below that
many candidates the graph is complete and the model exact (the exact solver
always takes the complete graph, and ``auto`` gives it only such models).

**Epochs.** A solve starts at every event (an order arrives, a robot drops
an order off and becomes free) and every ``epoch`` steps, when the solver is
not busy with the previous solve; events seen while it is busy start the
next solve as soon as the pending plan takes effect (one solver, like a real
control room). Between solves the dispatcher keeps its plan: orders no
longer waiting are dropped from it, so a robot that picked its order up
moves on to the next one of its route. Each robot is given the first order
of its route; without ``chaining`` a loaded robot is given it only after its
drop-off.

**Latency.** ``latency`` is ``"0"`` (the plan takes effect in the tick it is
computed), a whole number of steps (``"5"``), ``"measured"``: ``ceil(wall
seconds of the decision / step_seconds)`` (build, solve and read-out; the
one setting whose results depend on the machine), or ``"trace:PATH"``: the
``latency_steps`` of a saved ``latency_trace.csv`` (or of a run folder
holding one), replayed solve by solve for the day, so a measured run
replays exactly. Every solve is recorded in the day's ``latency_trace``.
"""

from __future__ import annotations

import functools
import math
import os
import queue
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import ortools
import pandas as pd
from ortools.sat.python import cp_model

from policies.base import PolicyContext
from policies.dispatch import milp_kernels as _kernels
from policies.dispatch.asnas import assignment_costs
from whsim.errors import ModelFileError, PolicyParamError
from whsim.layout import UNREACHABLE
from whsim.world import NO_ORDER, WorldView

__all__ = [
    "EXACT",
    "EXACT_MAX_ORDERS",
    "EXACT_MAX_WORK",
    "NEIGHBOURS",
    "SOLVER",
    "SOLVERS",
    "SOLVE_DEADLINE",
    "TRACE_COLUMNS",
    "Instance",
    "MilpDispatcher",
    "Solution",
    "brute_force",
    "build_instance",
    "candidate_orders",
    "exact_fits",
    "route_figures",
    "solve_exact",
    "solve_instance",
]

SOLVER = "CP-SAT"
"""CP-SAT's name, as reported in the summary and the trace (``solver``)."""

EXACT = "exact"
"""The exact enumeration solver's name (:mod:`policies.dispatch.milp_kernels`)."""

SOLVERS = ("auto", "cp-sat", "exact")
"""Values of the ``solver`` parameter (see the module docstring)."""

EXACT_MAX_ORDERS = 16
"""The gate: the exact solver takes models of at most this many orders ..."""

EXACT_MAX_WORK = 1 << 24
"""... and of at most this :func:`~policies.dispatch.milp_kernels.exact_work` (some 30 ms)."""

SOLVE_DEADLINE = 120.0
"""Wall-clock seconds a solve may take when ``time_limit`` is 0 (see the module docstring)."""

NEIGHBOURS = 24
"""Arcs kept per robot (to its first order) and per order (to the next)."""

TRACE_COLUMNS = [
    "time",
    "orders",
    "robots",
    "solve_seconds",
    "latency_steps",
    "status",
    "objective",
    "planned_on_time",
    "planned_travel",
    "solver",
]
"""Columns of the ``latency_trace`` (the run folder's file adds ``day`` first).

``solver`` (:data:`EXACT` or :data:`SOLVER`) is new in the trace; replaying a
trace reads ``time`` and ``latency_steps`` only, so older traces replay too."""

_clock = time.perf_counter  # the wall clock of ``latency=measured`` (tests replace it)

Plan = list[list[int]]
"""Per robot, the order ids of its route, first to last."""


@dataclass(frozen=True)
class Instance:
    """The data of one solve (times and travel in steps, from the decision time).

    Attributes:
        first_time: ``(robots, n)``: steps until robot ``r`` stands on order
            ``j`` if ``j`` is its first order; ``>= UNREACHABLE`` when barred.
        first_travel: ``(robots, n)``: the travel of that leg (``first_time``
            less a loaded robot's sunk drop-off trip).
        succ: ``(n, n)``: steps from order ``i``'s drop-off entrance to order
            ``j``; ``>= UNREACHABLE`` when barred (and on the diagonal).
        ret: ``(n,)``: steps from each order to its nearest entrance.
        k: Orders per route at most.
        horizon: An order counts as served when dropped off within this many steps.
    """

    first_time: np.ndarray
    first_travel: np.ndarray
    succ: np.ndarray
    ret: np.ndarray
    k: int
    horizon: int

    @property
    def n_robots(self) -> int:
        """Robots in the model."""
        return self.first_time.shape[0]

    @property
    def n_orders(self) -> int:
        """Orders in the model."""
        return self.first_time.shape[1]


@dataclass(frozen=True)
class Solution:
    """A solved instance.

    Attributes:
        routes: Per robot, the columns (order indices of the instance) of its
            route, first to last.
        on_time: Planned orders dropped off within the horizon.
        busy: Robots with a non-empty route.
        travel: Planned travel in steps.
        status: The solver's status name (``OPTIMAL``, ``FEASIBLE``, ...).
        objective: The solver's objective value (``W1 * on_time + W2 * busy - travel``).
        solver: Which solver ran (:data:`EXACT` or :data:`SOLVER`).
    """

    routes: list[list[int]]
    on_time: int
    busy: int
    travel: int
    status: str
    objective: float
    solver: str = SOLVER


def candidate_orders(cost: np.ndarray, ret: np.ndarray, k: int) -> np.ndarray:
    """Columns of the waiting orders that enter the model, ascending.

    Each robot's ``k`` nearest orders first, then the orders nearest to any
    robot or entrance, up to ``2 * k * robots``; ties go to the lower column
    (the earlier order). Orders that cannot reach an entrance never enter.

    Args:
        cost: ``(robots, orders)`` robot-to-order times (``first_time``).
        ret: Each order's distance to its nearest entrance.
        k: Orders per route at most.
    """
    n_robots, n = cost.shape
    ok = ret < UNREACHABLE
    cap = 2 * k * n_robots
    if np.count_nonzero(ok) <= cap:
        return np.flatnonzero(ok)
    cols = np.arange(n)
    chosen = np.zeros(n, dtype=bool)
    for r in range(n_robots):
        row = np.where(ok & (cost[r] < UNREACHABLE), cost[r], UNREACHABLE)
        order = np.lexsort((cols, row))
        near = order[row[order] < UNREACHABLE][:k]
        chosen[near] = True
    score = np.minimum(cost.min(axis=0), ret)
    score = np.where(ok & ~chosen, score, np.iinfo(np.int64).max)
    order = np.lexsort((cols, score))
    room = cap - int(chosen.sum())
    chosen[order[: max(room, 0)]] = True
    chosen &= ok
    return np.flatnonzero(chosen)


def build_instance(
    view: WorldView, orders: np.ndarray, k: int, horizon: int, *, compiled: bool = True
) -> tuple[Instance, np.ndarray]:
    """The model data for the current state, and the order ids of its columns.

    Args:
        view: The world.
        orders: Waiting order ids (ascending).
        k: Orders per route at most.
        horizon: Steps within which a drop-off counts.
        compiled: Where the floor has an all-pairs table and every waiting
            order enters the model (at most ``2 * k * robots`` of them), build
            it in one compiled call
            (:func:`~policies.dispatch.milp_kernels.build_kernel`); the
            numpy path below is its reference (the same arrays, tested).
    """
    layout = view.layout
    if compiled and _kernels.COMPILED and layout.all_pairs is not None:
        first, travel, succ, ret, cols = _kernels.build_kernel(
            layout.all_pairs,
            np.asarray(orders, dtype=np.int64),
            view.order_cell,
            view.robot_cell,
            view.robot_load,
            view.available,
            layout.nearest_entrance,
            layout.entrance_distance,
            2 * int(k) * view.n_robots,
        )
        if len(cols) == 0 or cols[0] >= 0:
            return Instance(first, travel, succ, ret, int(k), int(horizon)), np.asarray(orders)[
                cols
            ]
    cost = assignment_costs(view, orders, chaining=True)
    cells = view.order_cell[orders]
    ret = layout.entrance_distance[cells].astype(np.int64)
    cols = candidate_orders(cost, ret, k)
    orders, cells, cost, ret = orders[cols], cells[cols], cost[:, cols], ret[cols]
    loaded = view.robot_load != NO_ORDER
    sunk = np.where(loaded, layout.entrance_distance[view.robot_cell], 0).astype(np.int64)
    succ = layout.pairwise(layout.nearest_entrance[cells], cells).astype(np.int64)
    np.fill_diagonal(succ, UNREACHABLE)
    travel = np.where(cost < UNREACHABLE, cost - sunk[:, None], UNREACHABLE)
    return Instance(cost, travel, succ, ret, int(k), int(horizon)), orders


def _nearest(row: np.ndarray, limit: int) -> list[int]:
    """Columns of the ``limit`` smallest finite entries, ascending (ties: lower column)."""
    order = np.lexsort((np.arange(len(row)), row))
    keep = order[row[order] < UNREACHABLE][:limit]
    return sorted(keep.tolist())


def exact_fits(n_robots: int, n: int, k: int, neighbours: int = NEIGHBOURS) -> bool:
    """The size gate: whether ``solver=auto`` solves such a model exactly.

    At most :data:`EXACT_MAX_ORDERS` orders, no more than ``neighbours`` (so
    CP-SAT's graph would be complete: the same model), and
    :func:`~policies.dispatch.milp_kernels.exact_work` at most
    :data:`EXACT_MAX_WORK`.
    """
    return (
        n <= EXACT_MAX_ORDERS and n <= neighbours and _exact_work(n_robots, n, k) <= EXACT_MAX_WORK
    )


_exact_work = functools.lru_cache(maxsize=4096)(_kernels.exact_work)


def solve_exact(inst: Instance) -> Solution:
    """Solve one instance by enumeration (:mod:`policies.dispatch.milp_kernels`).

    The complete graph (every arc below ``UNREACHABLE``), an optimal plan
    always (status ``OPTIMAL``), the lexicographically smallest list of
    routes among the optimal ones, and CP-SAT's objective value.

    Raises:
        ValueError: More than :data:`EXACT_MAX_ORDERS` orders (its tables
            grow as ``2^n``).
    """
    n_robots, n = inst.n_robots, inst.n_orders
    if n == 0:
        return Solution([[] for _ in range(n_robots)], 0, 0, 0, "EMPTY", 0.0, EXACT)
    if n > EXACT_MAX_ORDERS:
        raise ValueError(
            f"the exact solver takes at most {EXACT_MAX_ORDERS} orders, not {n}; use CP-SAT"
        )
    k = max(int(inst.k), 1)
    out = np.empty((n_robots, min(k, n)), dtype=np.int64)
    figures = np.empty(3, dtype=np.int64)
    value = _kernels.exact_routes(
        _int64(inst.first_time),
        _int64(inst.first_travel),
        _int64(inst.succ),
        _int64(inst.ret),
        k,
        int(inst.horizon),
        out,
        figures,
    )
    routes = [[c for c in row if c >= 0] for row in out.tolist()]
    on_time, busy, travel = figures.tolist()  # route_figures' (tested)
    return Solution(routes, on_time, busy, travel, "OPTIMAL", float(value), EXACT)


def _int64(a: np.ndarray) -> np.ndarray:
    return a if a.dtype == np.int64 and a.flags.c_contiguous else np.ascontiguousarray(a, np.int64)


def solve_instance(
    inst: Instance,
    *,
    time_limit: float = 0.0,
    work_limit: float = 0.0,
    threads: int = 1,
    seed: int = 0,
    neighbours: int = NEIGHBOURS,
    solver: str = "auto",
) -> Solution:
    """Solve one instance (see the module docstring for the model and the solvers).

    Args:
        inst: The data.
        time_limit: Wall-clock seconds for the search; 0 = none (CP-SAT).
        work_limit: Deterministic work units for the search; 0 = none (CP-SAT).
        threads: CP-SAT workers (1 = deterministic search).
        seed: CP-SAT's ``random_seed``.
        neighbours: Arcs kept per robot and per order (CP-SAT).
        solver: ``"auto"`` (exact within :func:`exact_fits`, else CP-SAT),
            ``"cp-sat"`` or ``"exact"`` (:func:`solve_exact` whatever the size).
    """
    if solver == "exact" or (
        solver == "auto" and exact_fits(inst.n_robots, inst.n_orders, inst.k, neighbours)
    ):
        return solve_exact(inst)
    if solver not in SOLVERS:
        raise ValueError(f"solver={solver!r}: use one of {', '.join(SOLVERS)}")
    return _solve_cp_sat(inst, time_limit, work_limit, threads, seed, neighbours)


class _CpModel(cp_model.CpModel):
    """``CpModel`` without its camel-case aliases of every method.

    OR-Tools 9.15 builds them (``_add_pre_pep8_methods``) in each model's
    constructor, about 1.4 ms, more than a small solve; this module calls
    the snake-case names only, and the model proto is the same.
    """

    def _add_pre_pep8_methods(self) -> None:
        pass


def _solve_cp_sat(
    inst: Instance,
    time_limit: float,
    work_limit: float,
    threads: int,
    seed: int,
    neighbours: int,
) -> Solution:
    """Solve one instance with CP-SAT (the model of the module docstring)."""
    n_robots, n = inst.n_robots, inst.n_orders
    if n == 0:
        return Solution([[] for _ in range(n_robots)], 0, 0, 0, "EMPTY", 0.0)
    m = _CpModel()
    robot_node = [1 + r for r in range(n_robots)]
    order_node = [1 + n_robots + j for j in range(n)]
    arcs: list[tuple[int, int, Any]] = []
    first: dict[tuple[int, int], Any] = {}
    nxt: dict[tuple[int, int], Any] = {}
    max_in = np.zeros(n, dtype=np.int64)
    for r in range(n_robots):
        for j in _nearest(inst.first_time[r], neighbours):
            first[r, j] = m.new_bool_var(f"x{r}_{j}")
            max_in[j] = max(max_in[j], inst.first_travel[r, j])
    for i in range(n):
        for j in _nearest(inst.succ[i], neighbours):
            nxt[i, j] = m.new_bool_var(f"y{i}_{j}")
            max_in[j] = max(max_in[j], inst.succ[i, j])
    leg_max = max(
        [int(inst.first_time[r, j]) for r, j in first]
        + [int(inst.succ[i, j]) for i, j in nxt]
        + [0]
    )
    t_max = leg_max + int(inst.ret.max()) + (inst.k - 1) * (leg_max + int(inst.ret.max()))

    idle = [m.new_bool_var(f"idle{r}") for r in range(n_robots)]
    skip = [m.new_bool_var(f"skip{j}") for j in range(n)]
    last = [m.new_bool_var(f"last{j}") for j in range(n)]
    done = [m.new_int_var(0, t_max, f"T{j}") for j in range(n)]
    pos = [m.new_int_var(1, inst.k, f"P{j}") for j in range(n)]
    on_time = [m.new_bool_var(f"on{j}") for j in range(n)]
    for r in range(n_robots):
        arcs.append((0, robot_node[r], True))
        arcs.append((robot_node[r], 0, idle[r]))
    for (r, j), lit in first.items():
        arcs.append((robot_node[r], order_node[j], lit))
        m.add(done[j] == int(inst.first_time[r, j] + inst.ret[j])).only_enforce_if(lit)
        m.add(pos[j] == 1).only_enforce_if(lit)
    for (i, j), lit in nxt.items():
        arcs.append((order_node[i], order_node[j], lit))
        m.add(done[j] == done[i] + int(inst.succ[i, j] + inst.ret[j])).only_enforce_if(lit)
        m.add(pos[j] == pos[i] + 1).only_enforce_if(lit)
    for j in range(n):
        arcs.append((order_node[j], order_node[j], skip[j]))
        arcs.append((order_node[j], 0, last[j]))
        m.add_implication(on_time[j], ~skip[j])
        m.add(done[j] <= inst.horizon).only_enforce_if(on_time[j])
    m.add_multiple_circuit(arcs)

    travel = sum(int(inst.first_travel[r, j]) * lit for (r, j), lit in first.items())
    travel += sum(int(inst.succ[i, j]) * lit for (i, j), lit in nxt.items())
    travel += sum(int(inst.ret[j]) * (1 - skip[j]) for j in range(n))
    bound = int((max_in + inst.ret).sum())
    w2 = bound + 1
    w1 = w2 * (n_robots + 1)
    m.maximize(w1 * sum(on_time) + w2 * sum(1 - b for b in idle) - travel)

    solver = cp_model.CpSolver()
    solver.parameters.num_workers = int(threads)
    solver.parameters.random_seed = int(seed)
    solver.parameters.max_time_in_seconds = float(time_limit if time_limit > 0 else SOLVE_DEADLINE)
    if work_limit > 0:
        solver.parameters.max_deterministic_time = float(work_limit)
    status = _solve_interruptibly(solver, m)
    name = solver.status_name(status)
    if status not in (cp_model.OPTIMAL, cp_model.FEASIBLE):
        return Solution([[] for _ in range(n_robots)], 0, 0, 0, name, math.nan)

    succ_of = {i: j for (i, j), lit in nxt.items() if solver.boolean_value(lit)}
    routes: list[list[int]] = [[] for _ in range(n_robots)]
    for (r, j), lit in first.items():
        if solver.boolean_value(lit):
            routes[r].append(j)
    for route in routes:
        # The routes constraint allows no cycle away from the depot: this ends.
        while route and route[-1] in succ_of:
            route.append(succ_of[route[-1]])
    # Figures from the routes themselves: exact whatever the search proved.
    got_on_time, busy, got_travel = route_figures(inst, routes)
    return Solution(routes, got_on_time, busy, got_travel, name, float(solver.objective_value))


def _solve_interruptibly(solver: cp_model.CpSolver, model: cp_model.CpModel) -> Any:
    """``solver.solve(model)``, stopped at once by Ctrl-C (see the module docstring).

    Raises:
        KeyboardInterrupt: A signal arrived during the solve (the search is
            stopped first).
    """
    # CP-SAT's catcher would turn Ctrl-C into an early, silent "time limit".
    solver.parameters.catch_sigint_signal = False
    if threading.current_thread() is not threading.main_thread():
        return solver.solve(model)  # signals reach the main thread only
    done = threading.Event()
    box: dict[str, Any] = {}
    _solve_queue().put((solver, model, box, done))
    try:
        # Event.wait is interrupted by a signal on POSIX; the timeout keeps the
        # handler running promptly where lock waits are not interruptible.
        while not done.wait(0.25):
            pass
    except BaseException:
        solver.stop_search()
        done.wait()
        raise
    if "error" in box:
        raise box["error"]
    return box["status"]


_SOLVER_THREAD: tuple[int, queue.SimpleQueue] | None = None
"""(pid, queue) of this process's CP-SAT thread, started at the first solve."""


def _solve_queue() -> queue.SimpleQueue:
    """The queue of the one long-lived CP-SAT thread of this process.

    One thread for the life of the process, not one per solve: a thread that
    ends runs CP-SAT's thread-local destructors, and an interpreter exiting
    meanwhile (right after Ctrl-C) aborts in C++.
    """
    global _SOLVER_THREAD
    if _SOLVER_THREAD is None or _SOLVER_THREAD[0] != os.getpid():
        jobs: queue.SimpleQueue = queue.SimpleQueue()
        threading.Thread(target=_serve, args=(jobs,), name="whsim-cp-sat", daemon=True).start()
        _SOLVER_THREAD = (os.getpid(), jobs)
    return _SOLVER_THREAD[1]


def _serve(jobs: queue.SimpleQueue) -> None:
    while True:
        solver, model, box, done = jobs.get()
        try:
            box["status"] = solver.solve(model)
        except BaseException as exc:  # re-raised in the caller's thread
            box["error"] = exc
        finally:
            del solver, model
            done.set()


def route_figures(inst: Instance, routes: list[list[int]]) -> tuple[int, int, int]:
    """``(on_time, busy, travel)`` of routes given as instance columns."""
    on_time = busy = travel = 0
    for r, route in enumerate(routes):
        if not route:
            continue
        busy += 1
        t = 0
        prev = -1
        for j in route:
            leg = inst.first_time[r, j] if prev < 0 else inst.succ[prev, j]
            travel += int(inst.first_travel[r, j] if prev < 0 else leg) + int(inst.ret[j])
            t += int(leg) + int(inst.ret[j])
            on_time += t <= inst.horizon
            prev = j
    return on_time, busy, travel


def brute_force(inst: Instance) -> tuple[int, int, int]:
    """The best ``(on_time, busy, -travel)`` over every set of routes (tiny instances).

    The reference for tests: enumerates, robot by robot, every route of up
    to ``k`` distinct unplanned reachable orders.
    """
    n_robots, n = inst.n_robots, inst.n_orders
    best = (-1, -1, -(10**18))

    def routes_from(r: int, used: frozenset[int]):
        yield []
        stack: list[tuple[list[int], frozenset[int]]] = [([], used)]
        while stack:
            route, taken = stack.pop()
            if len(route) == inst.k:
                continue
            for j in range(n):
                if j in taken:
                    continue
                leg = inst.first_time[r, j] if not route else inst.succ[route[-1], j]
                if leg >= UNREACHABLE:
                    continue
                new = [*route, j]
                yield new
                stack.append((new, taken | {j}))

    def walk(r: int, used: frozenset[int], chosen: list[list[int]]) -> None:
        nonlocal best
        if r == n_robots:
            on_time, busy, travel = route_figures(inst, chosen)
            best = max(best, (on_time, busy, -travel))
            return
        for route in routes_from(r, used):
            walk(r + 1, used | set(route), [*chosen, route])

    walk(0, frozenset(), [])
    return best


@dataclass
class _Pending:
    """A plan computed at ``time`` that takes effect at ``effective``."""

    time: float
    effective: float
    plan: Plan


def _parse_latency(value: Any) -> tuple[str, int, Path | None]:
    """``(mode, steps, path)`` from a ``latency`` parameter; mode fixed|measured|trace."""
    text = str(value).strip()
    hint = (
        "use 'measured', a whole number of steps ('0', '5') or 'trace:PATH' "
        "(a latency_trace.csv or the run folder holding one)"
    )
    if text == "measured":
        return "measured", 0, None
    if text.startswith("trace:"):
        path = Path(text[len("trace:") :])
        if not text[len("trace:") :]:
            raise PolicyParamError(f"policy 'milp': latency={text!r} names no file; {hint}")
        return "trace", 0, path
    try:
        steps = int(text)
    except ValueError:
        raise PolicyParamError(f"policy 'milp': latency={text!r} is not valid; {hint}") from None
    if steps < 0:
        raise PolicyParamError(f"policy 'milp': latency={text!r} must be >= 0 steps; {hint}")
    return "fixed", steps, None


def _read_trace(path: Path) -> pd.DataFrame:
    """The ``latency_trace`` at ``path`` (a CSV file or a run folder)."""
    file = path / "latency_trace.csv" if path.is_dir() else path
    try:
        df = pd.read_csv(file)
    except (OSError, pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise ModelFileError(
            f"{file}: cannot read the latency trace ({exc}); give the latency_trace.csv "
            "of a milp run, or its run folder"
        ) from None
    missing = [c for c in ("time", "latency_steps") if c not in df.columns]
    if missing:
        raise ModelFileError(
            f"{file}: not a latency trace (no column {', '.join(missing)}); give the "
            "latency_trace.csv of a milp run"
        )
    return df


class MilpDispatcher:
    """Rolling-horizon routes by exact optimisation, with the solve latency in the loop (seed 000).

    At each decision epoch a model (solved exactly by enumeration within the
    size gate, by CP-SAT above it; see ``solver``) assigns robots routes of up to
    ``k`` waiting orders over ``horizon`` steps, maximising orders dropped
    off within the horizon and then minimising travel (see the module
    docstring). The plan computed at ``t`` takes effect at ``t + latency``;
    meanwhile the robots keep the previous plan.

    Args:
        epoch: Steps between scheduled solves (events always start one: an
            arrival, a drop-off); 0 = events only.
        k: Orders per robot route at most.
        horizon: Steps within which a planned drop-off counts as served.
        time_limit: Wall-clock seconds per solve; 0 = none (exact, and
            deterministic with one thread).
        work_limit: CP-SAT deterministic work units per solve (about
            seconds); 0 = none. Unlike ``time_limit`` it replays exactly.
        threads: CP-SAT workers; 1 keeps solves deterministic.
        seed: CP-SAT's random seed.
        latency: ``"0"``, a number of steps (``"5"``), ``"measured"`` or
            ``"trace:PATH"`` (replay a saved ``latency_trace.csv``).
        chaining: Give a loaded robot its next order before its drop-off.
        solver: ``"auto"`` (the exact solver on models within the size gate,
            :func:`exact_fits`; CP-SAT above it), ``"cp-sat"`` (every solve,
            as before the exact solver) or ``"exact"`` (every solve; refused
            for fleets whose models may pass :data:`EXACT_MAX_ORDERS`).

    Raises:
        PolicyParamError: A parameter out of range, a bad ``latency`` or
            ``solver`` (``solver=exact`` on too large a fleet: at ``reset``).
        ModelFileError: ``trace:PATH`` cannot be read.

    Invariants: the assignment returned names only waiting orders, each at
    most once (a plan's routes are disjoint); a plan takes effect exactly
    ``latency`` steps after the state it was computed from.
    """

    name: ClassVar[str] = "milp"
    needs_every_tick: ClassVar[bool] = False

    def __init__(
        self,
        epoch: int = 10,
        k: int = 3,
        horizon: int = 120,
        time_limit: float = 0.0,
        work_limit: float = 0.0,
        threads: int = 1,
        seed: int = 0,
        latency: str = "0",
        chaining: bool = False,
        solver: str = "auto",
    ) -> None:
        for key, value, low in (
            ("epoch", epoch, 0),
            ("k", k, 1),
            ("horizon", horizon, 1),
            ("threads", threads, 1),
        ):
            if int(value) != value or value < low:
                raise PolicyParamError(
                    f"policy 'milp': {key}={value!r} must be a whole number >= {low}"
                )
        for key, value in (("time_limit", time_limit), ("work_limit", work_limit)):
            if not value >= 0:
                raise PolicyParamError(
                    f"policy 'milp': {key}={value!r} must be >= 0 (0 = no limit)"
                )
        solver = str(solver).strip().lower()
        if solver not in SOLVERS:
            raise PolicyParamError(
                f"policy 'milp': solver={solver!r} is not valid; use auto (exact below the "
                "size gate, CP-SAT above), cp-sat or exact"
            )
        self.solver = solver
        self.epoch = int(epoch)
        self.k = int(k)
        self.horizon = int(horizon)
        self.time_limit = float(time_limit)
        self.work_limit = float(work_limit)
        self.threads = int(threads)
        self.seed = int(seed)
        self.latency = str(latency).strip()
        self.chaining = bool(chaining)
        self._mode, self._fixed, path = _parse_latency(latency)
        self._trace_all = _read_trace(path) if path is not None else None
        self._trace_path = path
        self._step_seconds = 1.0
        self._day = 0
        self._replay: list[tuple[float, int]] = []
        self._reset_state(0)

    def _reset_state(self, n_robots: int) -> None:
        self._plan: Plan = [[] for _ in range(n_robots)]
        self._pending: _Pending | None = None
        self._dirty = True
        self._last_solve = -math.inf
        self._seen_orders = 0
        # Python lists: the per-tick checks compare two-element lists, not arrays.
        self._prev_load: list[int] = [NO_ORDER] * n_robots
        self._prev_available: list[bool] = [True] * n_robots
        self._rows: list[dict[str, Any]] = []
        self._out: np.ndarray | None = None  # the last answer, while plan, loads, availability hold

    # ------------------------------------------------------------- protocol
    def reset(self, view: WorldView, rng: np.random.Generator, context: PolicyContext) -> None:
        """Start a day: an empty plan, an empty trace (``rng`` is unused: CP-SAT has ``seed``).

        Raises:
            PolicyParamError: ``solver=exact`` and this fleet's models may
                have more than :data:`EXACT_MAX_ORDERS` orders.
        """
        most = 2 * self.k * view.n_robots
        if self.solver == "exact" and most > EXACT_MAX_ORDERS:
            raise PolicyParamError(
                f"policy 'milp': solver=exact takes models of at most {EXACT_MAX_ORDERS} "
                f"orders, and this fleet's reach 2 * k * robots = {most}; use solver=auto "
                "(exact below the size gate, CP-SAT above) or a smaller k"
            )
        self._step_seconds = float(getattr(context, "step_seconds", 1.0))
        self._day = int(context.day)
        self._reset_state(view.n_robots)
        self._prev_load = view.robot_load.tolist()
        if self._trace_all is not None:
            df = self._trace_all
            if "day" in df.columns:
                df = df[df["day"] == self._day]
            times = df["time"].astype(float).tolist()
            self._replay = list(zip(times, df["latency_steps"].astype(int).tolist(), strict=True))

    def assign(self, view: WorldView) -> np.ndarray:
        """Each robot's first planned order (or -1); solve when an epoch is due."""
        now = float(view.now)
        load = view.robot_load.tolist()
        picked = load != self._prev_load  # a pickup changes a load, and only it ends a wait
        self._note_events(view, load)
        if self._pending is not None and now >= self._pending.effective:
            self._plan = self._pending.plan
            self._pending = None
            picked = True  # computed some ticks ago: orders may have been picked up since
        if picked:
            self._plan = self._clean(view, self._plan)
            self._out = None
        due = self._dirty or (self.epoch > 0 and now >= self._last_solve + self.epoch)
        if self._pending is None and due:
            if view.n_waiting == 0:
                self._dirty = False  # nothing to plan; the next arrival is an event
            else:
                self._solve(view, now, view.waiting_orders())
        if self._out is None:
            self._out = self._first_orders(load)
        return self._out.copy()

    def day_report(self) -> dict[str, Any]:
        """Solvers run, solve counts (summary) and solve times (timing); the latency trace.

        ``solver`` names the solvers that ran (``exact``, ``CP-SAT``,
        ``exact+CP-SAT``, ``none``), ``solves_exact`` and ``solves_cp_sat``
        count their solves; with ``latency=measured`` they go to the timing
        figures with the other counts (the solves made depend on the machine).
        """
        trace = pd.DataFrame(self._rows, columns=TRACE_COLUMNS)
        solves = len(trace)
        used = trace["solver"].tolist()
        n_exact = used.count(EXACT)
        n_cp_sat = used.count(SOLVER)
        ran = [name for name, n in ((EXACT, n_exact), (SOLVER, n_cp_sat)) if n]
        counts = {
            "solver": "+".join(ran) or "none",  # which ran: exact, CP-SAT or exact+CP-SAT
            "solves": solves,
            "orders_per_solve": float(trace["orders"].mean()) if solves else 0.0,
            "solves_exact": n_exact,
            "solves_cp_sat": n_cp_sat,
        }
        summary: dict[str, Any] = {"solver_version": ortools.__version__}
        secs = trace["solve_seconds"].to_numpy(float)
        timing: dict[str, Any] = {
            "solve_seconds_mean": float(secs.mean()) if solves else 0.0,
            "solve_seconds_p95": float(np.percentile(secs, 95)) if solves else 0.0,
            "latency_steps_mean": float(trace["latency_steps"].mean()) if solves else 0.0,
        }
        # Measured latency moves the solve times with the machine, so its counts do not replay.
        (timing if self._mode == "measured" else summary).update(counts)
        return {"summary": summary, "timing": timing, "traces": {"latency_trace": trace}}

    # -------------------------------------------------------------- helpers
    def _note_events(self, view: WorldView, load: list[int]) -> None:
        """Flag a solve for new waiting orders and for robots that dropped off.

        ``load``: ``view.robot_load`` as a list (the previous call's is kept).
        """
        n = view.n_orders
        seen = self._seen_orders
        if n > seen:
            # A lost arrival changes nothing: only an order now waiting on its cell counts.
            if not self._dirty:
                cell_order, order_cell = view.cell_order, view.order_cell
                if n - seen <= 4:
                    self._dirty = any(int(cell_order[order_cell[o]]) == o for o in range(seen, n))
                else:
                    new = np.arange(seen, n)
                    self._dirty = bool(np.any(cell_order[order_cell[new]] == new))
            self._seen_orders = n
        prev = self._prev_load
        if load != prev:
            if any(p != NO_ORDER and c == NO_ORDER for p, c in zip(prev, load, strict=True)):
                self._dirty = True
            self._prev_load = load
        # A robot failing, running down or back to work: its orders are re-planned.
        available = view.available.tolist()
        if available != self._prev_available:
            self._dirty = True
            self._prev_available = available
            self._out = None

    @staticmethod
    def _clean(view: WorldView, plan: Plan) -> Plan:
        """The plan less its orders that no longer wait (picked up since)."""
        cell_order = view.cell_order
        order_cell = view.order_cell
        return [[o for o in route if cell_order[order_cell[o]] == o] for route in plan]

    def _first_orders(self, load: list[int]) -> np.ndarray:
        """Each robot's first planned order, or -1 (``load``: ``view.robot_load`` as a list)."""
        out = [NO_ORDER] * len(load)
        available = self._prev_available  # this tick's (see _note_events)
        chaining = self.chaining
        for r, route in enumerate(self._plan):
            if route and (chaining or load[r] == NO_ORDER) and available[r]:
                out[r] = route[0]
        return np.array(out, dtype=np.int64)

    def _latency_steps(self, now: float, seconds: float) -> int:
        if self._mode == "fixed":
            return self._fixed
        if self._mode == "measured":
            return math.ceil(seconds / self._step_seconds)
        i = len(self._rows)
        if i >= len(self._replay):
            raise ModelFileError(
                f"{self._trace_path}: the latency trace has {len(self._replay)} solves for "
                f"day {self._day}; this run needs more. Replay it with the scenario, day "
                "and milp parameters of the run that recorded it"
            )
        t, steps = self._replay[i]
        if t != now:
            raise ModelFileError(
                f"{self._trace_path}: solve {i + 1} of day {self._day} is at time {t:g} in "
                f"the trace but at {now:g} in this run; replay it with the scenario, day and "
                "milp parameters of the run that recorded it"
            )
        return steps

    def _solve(self, view: WorldView, now: float, waiting: np.ndarray) -> None:
        start = _clock()
        inst, orders = build_instance(view, waiting, self.k, self.horizon)
        sol = solve_instance(
            inst,
            time_limit=self.time_limit,
            work_limit=self.work_limit,
            threads=self.threads,
            seed=self.seed,
            solver=self.solver,
        )
        plan = [[int(orders[j]) for j in route] for route in sol.routes]
        seconds = _clock() - start
        steps = self._latency_steps(now, seconds)
        self._rows.append(
            {
                "time": now,
                "orders": inst.n_orders,
                "robots": inst.n_robots,
                "solve_seconds": seconds,
                "latency_steps": steps,
                "status": sol.status,
                "objective": sol.objective,
                "planned_on_time": sol.on_time,
                "planned_travel": sol.travel,
                "solver": sol.solver,
            }
        )
        self._dirty = False
        self._last_solve = now
        if sol.status not in ("OPTIMAL", "FEASIBLE"):
            return  # no plan found in the time limit: keep the current one
        if steps == 0:
            self._plan = plan
            self._out = None
        else:
            self._pending = _Pending(now, now + steps, plan)
