"""Many fleet ticks in one compiled call: the dispatcher, shortest-path and the world's tick.

Between two events of a seed-scale day (an order's arrival, the end of a
stretch) the engine computes tick after tick without the event queue, each
one five Python calls around five compiled kernels: the dispatcher's
(:func:`~policies.dispatch.asnas_kernels.asnas_exact` for ASNAS with or
without swap, :func:`~policies.dispatch.hungarian_kernels.hungarian_small`
for Hungarian), the world's :func:`~whsim.world_kernel.assign_kernel` and
:func:`~whsim.world_kernel.goals_kernel`, the navigator's
:func:`~policies.navigation.shortest_path._plan` and the world's
:func:`~whsim.world_kernel.step_kernel`. The Python around them (argument
unpacking, result objects, the engine's loop) cost about four times the
kernels (issue 14). :func:`run_ticks` calls the same kernels, in the same
order on the same arrays, for as many ticks as the engine allows, so the
day is the one the Python loop computes, byte for byte (tested, and the
engine's whole-day tests run it).

The loop leaves a tick to the engine, before touching anything but the
assignment (which the engine's tick then gives again, unchanged), where that
tick's Python would do more than the kernels: ASNAS past its exact path's
size, Hungarian on a tie or a large instance (scipy decides those), or an
assignment the world must check in numpy (and explain). The navigator's
patience rules draw from its policy stream inside the loop, through
:mod:`whsim.compiled_rng`, the draws numpy's. The loop stops after a tick in
which nothing moved (the engine repeats such ticks at once) and, when the
engine skips idle stretches, before a tick with no work.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from policies.dispatch.asnas_kernels import asnas_exact
from policies.dispatch.hungarian_kernels import hungarian_small
from policies.navigation.shortest_path import _PLAN_PATIENCE, ShortestPath, _patience_moves, _plan
from whsim.world import StepOutcome, World
from whsim.world_kernel import (
    FROZEN,
    assign_kernel,
    busy,
    goals_kernel,
    step_kernel,
)

__all__ = [
    "COMPILED",
    "CompiledFleet",
    "FleetRun",
    "asnas_ticks",
    "build",
    "hungarian_ticks",
    "run_ticks",
]

# The dispatcher's compiled path (the first entry of its compiled_exact()).
ASNAS = 0  # asnas_kernels.asnas_exact
HUNGARIAN = 1  # hungarian_kernels.hungarian_small

# Why run_ticks stopped.
END = 0  # it reached ``end``
IDLE = 1  # the next tick has no work (the engine sleeps)
FROZEN_TICK = 2  # the last tick moved, picked up and dropped off nothing
BEFORE = 3  # the next tick is the engine's to compute (see the module docstring)

_NO_FLAGS = np.zeros(0, dtype=np.bool_)


def run_ticks(kind, clock, dispatch, order_cell, plan, patience_args, step, goals_args, scratch):
    """Compute ticks ``t, t + 1, ...`` before ``end`` as the engine's tick does.

    Args:
        kind: The dispatcher's compiled path, ``dispatch[0]`` (``ASNAS``,
            ``HUNGARIAN``); compiled code calls this through
            :func:`asnas_ticks` or :func:`hungarian_ticks`, which fix it, so
            that each compiles only its own dispatcher's kernel.
        clock: ``(t, end, skip_idle, idle_return, n_waiting, n_orders)``: the
            first tick (always computed unless the engine must compute it),
            the first tick not to compute, whether to stop before a tick
            with no work (the engine sleeps then), the goals' idle rule
            (idle robots park at entrances), the orders waiting now and the
            orders that have arrived.
        dispatch: The dispatcher's ``compiled_exact`` tuple (``Asnas`` or ``Hungarian``).
        order_cell: The view's ``order_cell`` (rebound as the orders grow).
        plan, patience_args: :meth:`ShortestPath.compiled_plan`'s two tuples.
        step: The world's step-kernel arguments (:meth:`World.compiled_arrays`).
        goals_args: The world's goals-kernel arguments (the same).
        scratch: ``(assignment, goal, acts, out)``: per-robot scratch, and the
            outcome block of the last tick (five rows of flags).

    Returns:
        ``(next tick, why it stopped, the last plan's status, pickups made)``;
        the status is -1 when no tick was computed.
    """
    # The dispatcher reads the view's arrays, as its own assign does (so the
    # compiled kernels are the ones its Python path uses); the world its own.
    t, end, skip_idle, idle_return, n_waiting, n_orders = clock
    assignment, goal, acts, out = scratch
    _, all_pairs, cell_order, cells, load = dispatch[:5]
    nearest_entrance, entrance_distance, chaining, swap, max_pairs = dispatch[5:]
    robots = step[0]
    order_status = step[15]
    status = -1
    picked_all = 0
    first = t
    while t < end:
        if skip_idle and t > first and n_waiting == 0 and not busy(robots):
            if not idle_return:
                return t, IDLE, status, picked_all
            goals_kernel(idle_return, goal, *goals_args)
            parked = True
            for i in range(cells.shape[0]):
                if goal[i] != cells[i]:
                    parked = False
                    break
            if parked:
                return t, IDLE, status, picked_all
        if kind == ASNAS:
            answered = asnas_exact(all_pairs, cell_order, cells, load, nearest_entrance,
                                   entrance_distance, order_cell, chaining, swap, max_pairs,
                                   assignment)  # fmt: skip
        else:
            answered = hungarian_small(all_pairs, cell_order, cells, load, nearest_entrance,
                                       entrance_distance, order_cell, chaining,
                                       assignment)  # fmt: skip
        if not answered:
            return t, BEFORE, status, picked_all
        if assign_kernel(assignment, robots, n_orders, order_status) < 0:
            return t, BEFORE, status, picked_all
        goals_kernel(idle_return, goal, *goals_args)
        status = _plan(goal, acts, *plan)
        if status == _PLAN_PATIENCE:
            _patience_moves(goal, acts, *patience_args)
        picked = step_kernel(acts, _NO_FLAGS, float(t + 1), out, *step)
        if picked == -1:  # pragma: no cover - _plan's actions are all moves
            raise RuntimeError("the fleet loop's plan gave a move that is not an action")
        t += 1
        if picked == FROZEN:
            return t, FROZEN_TICK, status, picked_all
        picked_all += picked
        n_waiting -= picked
    return t, END, status, picked_all


def asnas_ticks(clock, dispatch, order_cell, plan, patience, step, goals, scratch):
    """:func:`run_ticks` for ASNAS (with or without swap)."""
    return run_ticks(ASNAS, clock, dispatch, order_cell, plan, patience, step, goals, scratch)


def hungarian_ticks(clock, dispatch, order_cell, plan, patience, step, goals, scratch):
    """:func:`run_ticks` for Hungarian."""
    return run_ticks(HUNGARIAN, clock, dispatch, order_cell, plan, patience, step, goals, scratch)


@dataclass(frozen=True)
class FleetRun:
    """What one :meth:`CompiledFleet.run` did.

    Attributes:
        next_tick: The first tick it did not compute.
        ticks: Ticks it computed.
        before: It left ``next_tick`` (before ``end``) for the engine to compute.
        outcome: The last computed tick's outcome (None when it computed none).
    """

    next_tick: int
    ticks: int
    before: bool
    outcome: StepOutcome | None


class CompiledFleet:
    """The compiled fleet loop bound to one world, dispatcher and navigator.

    Build it with :func:`build`, which says whether the three qualify.
    """

    def __init__(
        self, world: World, dispatcher: object, navigator: ShortestPath, idle_return: bool
    ) -> None:
        self.world = world
        self.dispatcher = dispatcher
        self.navigator = navigator
        self.idle_return = bool(idle_return)
        r = world.n_robots
        self._assignment = np.empty(r, dtype=np.int64)
        self._goal = np.empty(r, dtype=np.int64)
        self._acts = np.empty(r, dtype=np.int64)

    def run(self, t: int, end: int, skip_idle: bool) -> FleetRun:
        """Compute ticks from ``t`` up to (not including) ``end`` (see :func:`run_ticks`)."""
        world, view = self.world, self.world.view
        # Taken again each call: an arrival may have grown the order arrays.
        dispatch = self.dispatcher.compiled_exact(view)
        plan = self.navigator.compiled_plan(view)
        arrays = world.compiled_arrays()
        if dispatch is None or plan is None or arrays is None:
            return FleetRun(t, 0, True, None)
        out = np.empty((5, world.n_robots), dtype=bool)
        ticks_of = asnas_ticks if dispatch[0] == ASNAS else hungarian_ticks
        clock = (t, end, skip_idle, self.idle_return, world.n_waiting, world.n_orders)
        scratch = (self._assignment, self._goal, self._acts, out)
        nxt, why, status, picked = ticks_of(
            clock, dispatch, view.order_cell, *plan, arrays[0], arrays[1], scratch
        )
        ticks = nxt - t
        if not ticks:  # it left tick t itself to the engine
            return FleetRun(t, 0, True, None)
        world.note_compiled_ticks(nxt - 1, picked, why == FROZEN_TICK)
        self.navigator.planned(status)
        return FleetRun(
            nxt, ticks, why == BEFORE, StepOutcome(out[0], out[1], out[2], out[3], out[4])
        )


def build(
    world: World, dispatcher: object, navigator: object, idle_return: bool
) -> CompiledFleet | None:
    """The compiled fleet loop for these three, or None where it does not apply.

    It applies to a compiled world (no operations features: those run the
    reference tick), a dispatcher whose assignment is one compiled call on
    this floor (ASNAS with or without swap, Hungarian: their
    ``compiled_exact``), and the shortest-path navigator on its compiled
    path, none of them a subclass with its own ``assign`` or ``moves``. Pick
    stations and humans are handled by the world's kernel as in any tick.
    """
    if not COMPILED or world.compiled_arrays() is None:
        return None
    compiled_exact = getattr(dispatcher, "compiled_exact", None)
    if not callable(compiled_exact) or not isinstance(navigator, ShortestPath):
        return None
    if type(navigator).moves is not ShortestPath.moves or getattr(navigator, "waiting", None):
        return None
    view = world.view
    dispatch = compiled_exact(view)
    if dispatch is None or dispatch[0] not in (ASNAS, HUNGARIAN):
        return None
    if navigator.compiled_plan(view) is None:
        return None
    return CompiledFleet(world, dispatcher, navigator, idle_return)


COMPILED = False
try:  # compiled: the loop runs every tick of a seed-scale day
    from numba import njit

    from policies.dispatch import asnas_kernels, hungarian_kernels
    from policies.navigation import shortest_path
    from whsim import world_kernel

    kernels = (asnas_kernels, hungarian_kernels, world_kernel)
    if all(k.COMPILED for k in kernels) and shortest_path._COMPILED:
        # Inlined into each wrapper with its kind fixed, so numba prunes the
        # other dispatcher's branch (and never compiles its kernel there).
        run_ticks = njit(cache=True, inline="always")(run_ticks)
        asnas_ticks = njit(cache=True)(asnas_ticks)
        hungarian_ticks = njit(cache=True)(hungarian_ticks)
        COMPILED = True
except ImportError:  # pragma: no cover - numba is a core dependency
    pass
