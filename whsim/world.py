"""The one mutable warehouse state and its movement rules.

The SimPy engine and every warehouse Gymnasium environment drive this module;
nothing else in whsim moves a robot, picks an order up or drops it off.

Rules (seed 000, section Problem Definition, plus the operating options):

* Each robot serves one order at a time; each order has at most one robot;
  a robot carries at most one order (capacity one). A loaded robot never
  picks up another order, but with task chaining it may already hold the
  assignment of its next one.
* Two robots never occupy the same non-entrance cell at the same time, and
  two robots never swap cells head-on. An entrance holds up to
  ``entrance_capacity`` robots (no limit by default).
* Two orders never occupy one cell: an order arriving at a cell that already
  holds a waiting order is lost and counted. An order may arrive under a
  standing robot; it waits there until a robot assigned to it picks it up.
* A robot picks its assigned order up when it stands on the order's cell
  and is empty, and fulfils it on reaching any entrance.
* Humans block cells: no robot enters a human's cell and no human enters a
  robot's. Humans keep off entrances (robot-only docking cells).

Conflicts are resolved deterministically, lower robot id first: a robot
whose target cell is taken keeps its cell; chains (a robot entering a cell
its occupant leaves in the same tick) and rotations of three or more robots
move; head-on swaps do not.

All state lives in numpy arrays indexed by robot id, human id, cell id or
order id; policies get a :class:`WorldView` of read-only arrays.
"""

from __future__ import annotations

import enum
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from whsim import world_kernel as _k
from whsim.layout import Action, Cell, Layout

if TYPE_CHECKING:
    from whsim.operations import Operations

__all__ = ["NO_ORDER", "OrderStatus", "StepOutcome", "World", "WorldView"]

NO_ORDER = -1
"""Marker for "no order" in robot and cell arrays."""

_STAY = int(Action.STAY)
_NO_FLAGS = np.zeros(0, dtype=bool)  # "no waiting flags" for the compiled tick
_SWAP_MATRIX_MAX = 64  # fleets up to this size test head-on swaps with an r x r matrix


class OrderStatus(enum.IntEnum):
    """Where an order is in its life."""

    WAITING = 0
    CARRIED = 1
    FULFILLED = 2
    LOST = 3


class StepOutcome(NamedTuple):
    """What one tick did, per robot (boolean arrays of length ``robots``).

    Attributes:
        moved: The robot changed cell.
        blocked: The robot asked to move and could not (wall, robot, human,
            full entrance, head-on swap).
        picked: The robot picked up its assigned order this tick.
        dropped: The robot fulfilled an order this tick.
        stalled: The robot's blocked streak reached the patience this tick.
    """

    moved: np.ndarray
    blocked: np.ndarray
    picked: np.ndarray
    dropped: np.ndarray
    stalled: np.ndarray


def _readonly(a: np.ndarray) -> np.ndarray:
    v = a.view()
    v.flags.writeable = False
    return v


class World:
    """The mutable state of one warehouse day.

    Args:
        layout: The static floor.
        start_cells: Cell of each robot at the start (defines the fleet size).
            Non-entrance start cells must be distinct.
        entrance_capacity: Robots an entrance holds at once; None = no limit.
        patience: Blocked steps in a row that count as a stall (navigators
            side-step from then on).
        human_cells: Cell of each human at the start (none by default).
        expected_orders: Initial size of the order arrays (they grow as needed).
        station_cells: Entrances with a pick station (:mod:`whsim.pickstation`): a
            loaded robot reaching one dwells there for its order's handling ticks
            (``add_order(..., handling=)``) before the order is fulfilled. None: none.
        compiled: Run :meth:`step` and :meth:`goals` as the compiled loops of
            :mod:`whsim.world_kernel` (the default where numba is installed);
            False runs the numpy reference, which gives the same results
            (tested), a few times slower on small fleets.
        operations: Batteries, breakdowns, delays and handling times
            (:class:`whsim.operations.Operations`); None: none. Operations
            features run the reference tick (``compiled`` is then False).

    The world does not keep time; the driver passes the time stamp of each
    event (``add_order(..., time)``, ``step(..., time)``).
    """

    def __init__(
        self,
        layout: Layout,
        start_cells: np.ndarray | list[int],
        *,
        entrance_capacity: int | None = None,
        patience: int = 10,
        human_cells: np.ndarray | list[int] | None = None,
        expected_orders: int = 1024,
        station_cells: np.ndarray | list[int] | None = None,
        compiled: bool | None = None,
        operations: Operations | None = None,
    ) -> None:
        self.layout = layout
        n = layout.n_cells
        start = np.asarray(start_cells, dtype=np.int64)
        if start.ndim != 1 or len(start) == 0:
            raise ValueError("a world needs at least one robot")
        if np.any((start < 0) | (start >= n)):
            raise ValueError(f"start cells must be cell ids in 0..{n - 1}")
        self.n_robots = len(start)
        self.entrance_capacity = entrance_capacity
        self.patience = int(patience)

        # Capacity of each cell: one robot, or the entrance capacity.
        cap = np.ones(n, dtype=np.int64)
        cap[layout.entrances] = entrance_capacity if entrance_capacity else self.n_robots
        self._cell_capacity = cap
        occupancy = np.bincount(start, minlength=n)
        if np.any(occupancy > cap):
            bad = int(np.flatnonzero(occupancy > cap)[0])
            raise ValueError(
                f"start cells put {occupancy[bad]} robots on cell {bad} "
                f"{tuple(layout.coords[bad])}, which holds {cap[bad]}"
            )

        r = self.n_robots
        self.compiled = _k.COMPILED if compiled is None else bool(compiled) and _k.COMPILED
        self._ops = operations
        if operations is not None:
            self.compiled = False  # the hooks live in the reference tick
        # The per-robot integer state is one block, each field a row view, so
        # the compiled tick takes it as one argument (see whsim.world_kernel).
        self._robots = block = np.zeros((_k.N_ROWS, r), dtype=np.int64)
        self._robot_cell = block[_k.CELL]
        self._robot_cell[:] = start
        self._robot_load = block[_k.LOAD]
        self._robot_order = block[_k.ORDER]
        self._robot_load[:] = NO_ORDER
        self._robot_order[:] = NO_ORDER
        self._blocked_streak = block[_k.STREAK]
        self._occupancy = occupancy.astype(np.int64)

        humans = np.asarray([] if human_cells is None else human_cells, dtype=np.int64)
        self._human_cell = humans.copy()
        self._n_humans = len(humans)
        self._human_at = np.zeros(n, dtype=bool)
        if len(humans):
            if len(np.unique(humans)) != len(humans):
                raise ValueError("two humans cannot start on one cell")
            if np.any(layout.is_entrance[humans]) or np.any(occupancy[humans] > 0):
                raise ValueError("humans cannot start on an entrance or a robot's cell")
            self._human_at[humans] = True

        self._cell_order = np.full(n, NO_ORDER, dtype=np.int64)
        self._n_waiting = 0
        m = max(int(expected_orders), 16)
        self._n_orders = 0
        self._order_cell = np.zeros(m, dtype=np.int64)
        self._order_class = np.zeros(m, dtype=np.int64)
        self._order_arrival = np.zeros(m, dtype=np.float64)
        self._order_pickup = np.full(m, np.nan)
        self._order_dropoff = np.full(m, np.nan)
        self._order_robot = np.full(m, -1, dtype=np.int64)  # robot that picked it up
        self._order_status = np.zeros(m, dtype=np.int8)
        self._order_handling = np.zeros(m, dtype=np.int64)  # pick-station dwell ticks

        self._is_station = np.zeros(n, dtype=bool)
        if station_cells is not None:
            st = np.asarray(station_cells, dtype=np.int64)
            if len(st) and not np.all(layout.is_entrance[st]):
                raise ValueError("pick-station cells must be entrances")
            self._is_station[st] = True
        self._has_station = bool(self._is_station.any())
        self._dwell_left = block[_k.DWELL_LEFT]

        # Per-robot counters for the day.
        self.distance = block[_k.DISTANCE]
        self.fulfilled = block[_k.FULFILLED]
        self.pickups = block[_k.PICKUPS]
        self.idle_steps = block[_k.IDLE]
        self.blocked_steps = block[_k.BLOCKED]
        self.stalls = block[_k.STALLS]
        self.dwell_steps = block[_k.DWELL]
        # Time stamp of each robot's last move (0: not moved yet): gridlock
        # detection reads which working robots stood still at the end of the day.
        self.last_moved = block[_k.LAST_MOVED]
        self.blocked_by_cell = np.zeros(n, dtype=np.int64)  # congestion heatmap
        self.visits = np.zeros((r, n), dtype=np.int64)
        self._visits_flat = self.visits.reshape(-1)  # a view: robot i's row starts at i * n
        self._visit_base = np.arange(r, dtype=np.int64) * n
        self.arrivals_by_cell = np.zeros(n, dtype=np.int64)
        self.lost = 0
        self.now = 0.0  # time of the tick being computed; the driver sets it
        # The last tick moved, picked up and dropped off nothing (see repeat_frozen).
        self.frozen = False

        self._robot_ids = np.arange(r, dtype=np.int64)
        self._no_robot = np.zeros(r, dtype=bool)
        self._no_robot.flags.writeable = False
        # A human_at lookup with index -1 (a move off the grid) reads False.
        self._human_at = np.concatenate([self._human_at, [False]])
        self._count = np.zeros(n, dtype=np.int64)  # the kernels' per-cell scratch, kept zero
        self._step_args: tuple | None = None  # see _kernel_args
        self._goals_args: tuple | None = None
        self._all_available = np.ones(r, dtype=bool)
        self._all_available.flags.writeable = False
        self._no_charge = np.full(r, np.inf)
        if operations is not None:
            operations.bind(self)
        self._view = WorldView(self)

    # ---------------------------------------------------------------- views
    @property
    def view(self) -> WorldView:
        """The read-only view handed to policies."""
        return self._view

    @property
    def n_orders(self) -> int:
        """Orders that have arrived so far (lost ones included)."""
        return self._n_orders

    @property
    def n_waiting(self) -> int:
        """Orders waiting on a cell for pickup."""
        return self._n_waiting

    # --------------------------------------------------------------- orders
    def add_order(
        self, cell: Cell, order_class: int, time: float, *, handling: int = 0
    ) -> tuple[int, bool]:
        """An order arrives at ``cell``.

        ``handling``: ticks a robot dwells at a pick-station entrance before this
        order is fulfilled (0: fulfilled on arrival there, as at any entrance).

        Returns:
            ``(order_id, lost)``. An order arriving on a cell that already
            holds a waiting order is lost: two orders never share a cell.
        """
        oid = self._n_orders
        if oid == len(self._order_cell):
            self._grow_orders()
        self._n_orders += 1
        self._order_cell[oid] = cell
        self._order_class[oid] = order_class
        self._order_arrival[oid] = time
        self._order_handling[oid] = handling
        self.arrivals_by_cell[cell] += 1
        if self._cell_order[cell] != NO_ORDER:
            self._order_status[oid] = OrderStatus.LOST
            self.lost += 1
            return oid, True
        self._order_status[oid] = OrderStatus.WAITING
        self._cell_order[cell] = oid
        self._n_waiting += 1
        return oid, False

    def _grow_orders(self) -> None:
        m = len(self._order_cell)
        for name, fill in (
            ("_order_cell", 0),
            ("_order_class", 0),
            ("_order_arrival", 0.0),
            ("_order_pickup", np.nan),
            ("_order_dropoff", np.nan),
            ("_order_robot", -1),
            ("_order_status", 0),
            ("_order_handling", 0),
        ):
            old = getattr(self, name)
            new = np.full(2 * m, fill, dtype=old.dtype)
            new[:m] = old
            setattr(self, name, new)
        # Rebind, not replace: a policy holding the view must see the new orders.
        self._view._bind_orders()
        self._step_args = self._goals_args = None  # they hold the old arrays

    def waiting_orders(self) -> np.ndarray:
        """Ids of the orders waiting for pickup, ascending (arrival order)."""
        if self._n_waiting == 0:
            return np.empty(0, dtype=np.int64)
        ids = self._cell_order[self._cell_order != NO_ORDER]
        ids.sort()
        return ids

    # ----------------------------------------------------------- assignment
    def assign(self, assignment: np.ndarray) -> None:
        """Apply a dispatcher's decision.

        Args:
            assignment: For each robot the order it serves next (to pick up;
                for a loaded robot, after its drop-off), or ``NO_ORDER``.
                Replaces the previous assignment: a robot may be reassigned
                on its way.

        Raises:
            ValueError: An order is given to two robots or is not waiting, or
                to a robot that is unavailable (failed, empty, due to charge).
        """
        a = np.asarray(assignment, dtype=np.int64)
        if a.shape != (self.n_robots,):
            raise ValueError(f"assignment must have one entry per robot ({self.n_robots})")
        if (
            self.compiled
            and _k.assign_kernel(a, self._robots, self._n_orders, self._order_status) >= 0
        ):
            return  # unchanged, or checked and applied
        if not np.count_nonzero(a != self._robot_order):
            return  # unchanged (the usual case): nothing to check
        given = a[a != NO_ORDER]
        if len(given):
            if given.max() >= self._n_orders or given.min() < 0:
                raise ValueError(f"assignment names unknown orders: {given.tolist()}")
            if len(given) > 1 and len(np.unique(given)) != len(given):
                raise ValueError(f"an order may have only one robot: {a.tolist()}")
            if np.any(self._order_status[given] != OrderStatus.WAITING):
                raise ValueError(f"only waiting orders can be assigned: {given.tolist()}")
            if self._ops is not None:
                bad = np.flatnonzero((a != NO_ORDER) & ~self._ops.available)
                if len(bad):
                    raise ValueError(
                        f"robots {(bad + 1).tolist()} are unavailable (failed, run empty or "
                        "due to charge) and cannot take an order; the dispatcher must "
                        "leave robots with view.available False out"
                    )
        self._robot_order[:] = a

    # ----------------------------------------------------------------- goals
    def goals(self, idle_return: bool = False) -> np.ndarray:
        """The cell each robot is heading for under the rules.

        A loaded robot heads to the nearest entrance; an empty robot with an
        order to its order's cell. An idle robot stays where it is, or with
        ``idle_return`` parks at its nearest entrance if that has spare room.
        Spare room is the capacity left after the robots standing there and
        the loaded robots heading there: parking never takes a drop-off slot.
        For the same reason an idle robot parked on an entrance that loaded
        robots need steps off to a free neighbouring cell (highest robot ids
        first, as many as needed), whatever the idle mode, so an idle robot
        never blocks a delivery.
        """
        if not self.compiled:
            goal = self._goals_arrays(idle_return)
            if self._ops is not None:
                self._ops.goals(goal)
            return goal
        goal = np.empty(self.n_robots, dtype=np.int64)
        args = self._goals_args
        if args is None:
            args = self._goals_args = self._goals_kernel_args()
        _k.goals_kernel(idle_return, goal, *args)
        return goal

    def _goals_kernel_args(self) -> tuple:
        """The arguments of :func:`~whsim.world_kernel.goals_kernel` after its first two
        (kept like :meth:`_kernel_args`, and dropped with it when the orders grow)."""
        lay = self.layout
        cells = (self._occupancy, self._cell_capacity, self._human_at, self._count)
        args = (self._order_cell, self._robots, lay.nearest_entrance, lay.is_entrance)
        return (*args, lay.neighbors, *cells)

    def _goals_arrays(self, idle_return: bool) -> np.ndarray:
        """:meth:`goals` in numpy: the reference the compiled loop is tested against."""
        layout = self.layout
        cell = self._robot_cell
        goal = cell.copy()
        loaded = self._robot_load != NO_ORDER
        assigned = (self._robot_order != NO_ORDER) & ~loaded
        goal[assigned] = self._order_cell[self._robot_order[assigned]]
        any_loaded = np.count_nonzero(loaded)
        if any_loaded:
            goal[loaded] = layout.nearest_entrance[cell[loaded]]
        if not (any_loaded or idle_return):
            return goal
        idle = ~loaded & ~assigned
        if not np.count_nonzero(idle):
            return goal
        spare = self._cell_capacity - self._occupancy
        if any_loaded:
            spare = spare - np.bincount(goal[loaded], minlength=layout.n_cells)
            short = idle & layout.is_entrance[cell] & (spare[cell] < 0)
            if np.count_nonzero(short):
                self._vacate(np.flatnonzero(short), spare, goal)
        if idle_return:
            away = np.flatnonzero(idle & ~layout.is_entrance[cell])
            if len(away):
                ent = layout.nearest_entrance[cell[away]]
                room = spare[ent] > 0
                goal[away[room]] = ent[room]
        return goal

    def _vacate(self, robots: np.ndarray, spare: np.ndarray, goal: np.ndarray) -> None:
        """Send idle robots off entrances that loaded robots need (see :meth:`goals`)."""
        nb = self.layout.neighbors
        needed = {}
        for robot in robots[::-1].tolist():  # highest id first
            e = int(self._robot_cell[robot])
            left = needed.setdefault(e, -int(spare[e]))
            if left <= 0:
                continue
            for c in nb[e, 1:].tolist():
                if (
                    c >= 0
                    and not self.layout.is_entrance[c]
                    and self._occupancy[c] == 0
                    and not self._human_at[c]
                ):
                    goal[robot] = c
                    needed[e] = left - 1
                    break

    def has_work(self, idle_return: bool = False) -> bool:
        """Whether a fleet tick could change anything now.

        False when no robot carries or is assigned an order, no order waits,
        and (with ``idle_return``) every idle robot is parked or cannot park.
        The engine skips ahead while this is False.
        """
        if self._n_waiting or self._ops is not None:
            return True  # operations: failures, charging and dwells run on the clock
        if self.compiled:
            if _k.busy(self._robots):
                return True
        elif np.count_nonzero(self._robot_load != NO_ORDER) or np.count_nonzero(
            self._robot_order != NO_ORDER
        ):
            return True
        if idle_return:
            return bool(np.count_nonzero(self.goals(True) != self._robot_cell))
        return False

    # ------------------------------------------------------------------ tick
    def step(
        self, moves: np.ndarray, time: float, *, waiting: np.ndarray | None = None
    ) -> StepOutcome:
        """One fleet tick: resolve and apply moves, then drop-offs and pickups.

        Args:
            moves: One :class:`~whsim.layout.Action` per robot.
            time: Time stamp of the end of the tick (pickup / drop-off time).
            waiting: Per robot, from a navigator that plans around the rules
                (``pibt``): it wanted to move but its plan keeps it in place.
                Counted as blocked, like a refused move, so blocked steps,
                stalls and the congestion map mean the same for every navigator.
        """
        moves = np.asarray(moves, dtype=np.int64)
        r = self.n_robots
        if self.compiled and moves.shape == (r,):
            flags = _NO_FLAGS if waiting is None else np.asarray(waiting, dtype=bool)
            out = np.empty((5, r), dtype=bool)
            args = self._step_args
            if args is None:
                args = self._step_args = self._kernel_args()
            picked = _k.step_kernel(moves, flags, float(time), out, *args)
            if picked != -1:  # else a move was no action: nothing changed
                self.frozen = picked == _k.FROZEN
                if not self.frozen:
                    self._n_waiting -= picked
                return StepOutcome(out[0], out[1], out[2], out[3], out[4])
        return self._step_arrays(moves, time, waiting)

    def compiled_arrays(self) -> tuple[tuple, tuple] | None:
        """The compiled tick's state, for a loop that runs many ticks in one call.

        Returns:
            ``(step, goals)``: the arguments of
            :func:`~whsim.world_kernel.step_kernel` after its first four and
            of :func:`~whsim.world_kernel.goals_kernel` after its first two,
            the world's own arrays (valid until the next :meth:`add_order`,
            which may grow the order arrays); None when the world runs the
            numpy tick. The caller reports what its ticks did through
            :meth:`note_compiled_ticks`.
        """
        if not self.compiled:
            return None
        if self._step_args is None:
            self._step_args = self._kernel_args()
        if self._goals_args is None:
            self._goals_args = self._goals_kernel_args()
        return self._step_args, self._goals_args

    def note_compiled_ticks(self, now: float, picked: int, frozen: bool) -> None:
        """Account ticks computed by the compiled kernels outside :meth:`step`.

        Args:
            now: The time of the last of them.
            picked: Pickups made in them (each takes an order off the waiting).
            frozen: The last one moved, picked up and dropped off nothing.
        """
        self.now = float(now)
        self._n_waiting -= int(picked)
        self.frozen = bool(frozen)

    def _kernel_args(self) -> tuple:
        """The arguments of :func:`~whsim.world_kernel.step_kernel` after the tick's own.

        Taken once and kept (a tick then reads no attribute); the order arrays
        are rebound when they grow, which drops this (see :meth:`_grow_orders`).
        """
        layout = self.layout
        return (self._robots, self.patience, self._has_station, self._n_humans,
                layout.neighbors, layout.is_entrance, self._is_station, self._human_at,
                self._occupancy, self._cell_capacity, self._cell_order, self.blocked_by_cell,
                self.visits, self._count, self._order_cell, self._order_status,
                self._order_pickup, self._order_dropoff, self._order_robot,
                self._order_handling)  # fmt: skip

    def _step_arrays(
        self, moves: np.ndarray, time: float, waiting: np.ndarray | None
    ) -> StepOutcome:
        """:meth:`step` in numpy: the reference the compiled loop is tested against.

        Also the path of moves the kernel refuses (not one action per robot),
        so they fail or index exactly as before.
        """
        if self._has_station:
            dwelling = self._dwell_left > 0
            if np.count_nonzero(dwelling):
                moves = np.where(dwelling, _STAY, moves)  # the arm is handling its order
                self.dwell_steps += dwelling
        ops = self._ops
        if ops is not None:
            # Stopped and dwelling robots stay; delayed moves fail (whsim.operations).
            moves = ops.forced_moves(
                moves, int(time) - 1, self._robot_load != NO_ORDER, self._robot_order
            )
        cur = self._robot_cell
        asked = moves != _STAY
        final = self._resolve(cur, self.layout.neighbors[cur, moves])
        moved = final != cur
        blocked = asked & ~moved
        if waiting is not None:
            blocked |= waiting & ~moved

        if np.count_nonzero(blocked):
            # Counted where the robot stood: the cell it could not leave.
            self.blocked_by_cell += np.bincount(cur[blocked], minlength=self.layout.n_cells)
        if np.count_nonzero(moved):
            self._occupancy[:] = np.bincount(final, minlength=self.layout.n_cells)
            self._visits_flat[self._visit_base + final] += moved
            cur[:] = final
            self.distance += moved
            self.last_moved[moved] = int(time)
        if ops is not None:
            ops.after_moves(moved)

        load, order = self._robot_load, self._robot_order
        loaded = load != NO_ORDER
        # Idle = no load and no assignment during this tick.
        self.idle_steps += ~loaded & (order == NO_ORDER)

        streak = self._blocked_streak
        if np.count_nonzero(blocked):
            streak += 1
            streak *= blocked
            stalled = streak == self.patience
            self.blocked_steps += blocked
            self.stalls += stalled
        else:
            # The usual tick: nobody blocked, every streak ends.
            streak[:] = 0
            stalled = self._no_robot

        # Drop-offs: a loaded robot on any entrance fulfils its order; at a pick
        # station only after dwelling its order's handling ticks there.
        dropped = loaded & self.layout.is_entrance[cur]
        if ops is not None:
            dropped = ops.gate_drops(dropped, load)  # the drop's handling comes first
        if self._has_station and np.count_nonzero(dropped):
            left = self._dwell_left
            left[dwelling] -= 1
            new = dropped & ~dwelling & self._is_station[cur]
            if np.count_nonzero(new):
                left[new] = self._order_handling[load[new]]
            dropped &= left == 0
        if np.count_nonzero(dropped):
            oids = load[dropped]
            self._order_status[oids] = OrderStatus.FULFILLED
            self._order_dropoff[oids] = time
            self.fulfilled += dropped
            load[dropped] = NO_ORDER
            loaded &= ~dropped

        # Pickups: an empty robot standing on its assigned order's cell. A
        # robot that just dropped off is on an entrance, where no order waits.
        picked = ~loaded & (order != NO_ORDER)
        if np.count_nonzero(picked):
            picked &= self._order_cell[np.maximum(order, 0)] == cur
            if np.count_nonzero(picked):
                oids = order[picked]
                self._order_status[oids] = OrderStatus.CARRIED
                self._order_pickup[oids] = time
                self._order_robot[oids] = self._robot_ids[picked]
                self._cell_order[self._order_cell[oids]] = NO_ORDER
                self._n_waiting -= len(oids)
                load[picked] = oids
                order[picked] = NO_ORDER
                self.pickups += picked
                if ops is not None:
                    ops.on_pickups(picked, oids)
        if ops is not None:
            ops.end_tick()
            self.frozen = False  # counters and clocks run on: never repeat such a tick
            return StepOutcome(moved, blocked, picked, dropped, stalled)
        self.frozen = not (np.count_nonzero(moved) or np.count_nonzero(picked)) and not (
            np.count_nonzero(dropped)
        )
        return StepOutcome(moved, blocked, picked, dropped, stalled)

    def _resolve(self, cur: np.ndarray, want: np.ndarray) -> np.ndarray:
        """Final cell of each robot after conflict resolution (lower id first)."""
        barred = want < 0
        if self._n_humans:
            barred |= self._human_at[want]
        tgt = np.where(barred, cur, want)
        moving = tgt != cur
        if not np.count_nonzero(moving):
            return cur.copy()
        if self.n_robots == 1:
            return tgt
        cap = self._cell_capacity
        if not np.count_nonzero(self._occupancy[tgt[moving]]):
            # Every mover heads for an empty cell: no head-on swap and no
            # robot keeping its cell is in the way; only movers can collide.
            occ = np.bincount(tgt, minlength=self.layout.n_cells)
            if not np.count_nonzero(occ[tgt] > cap[tgt]):
                return tgt
        else:
            # Head-on: i goes to j's cell while j goes to i's. Neither moves.
            moving &= ~self._head_on(cur, tgt, moving)
        ids = self._robot_ids
        r = self.n_robots
        pos = np.arange(r)
        # A robot that keeps its cell holds it; among movers into one cell the
        # lower id goes first, up to the cell's capacity. Reverting a mover
        # can block the robot behind it, so repeat until nothing changes.
        while True:
            final = np.where(moving, tgt, cur)
            order = np.lexsort((ids, moving, final))
            f = final[order]
            start = np.ones(r, dtype=bool)
            start[1:] = f[1:] != f[:-1]
            rank = pos - np.maximum.accumulate(np.where(start, pos, 0))
            over = order[(rank >= cap[f]) & moving[order]]
            if len(over) == 0:
                return final
            moving[over] = False

    def _head_on(self, cur: np.ndarray, tgt: np.ndarray, moving: np.ndarray) -> np.ndarray:
        """Per robot: it moves and some other mover goes the opposite way between the same cells."""
        if self.n_robots <= _SWAP_MATRIX_MAX:
            swap = (tgt[:, None] == cur[None, :]) & (cur[:, None] == tgt[None, :])
            swap &= moving[:, None] & moving[None, :]
            return swap.any(axis=1)
        # Large fleets: the same test in O(r log r) on (from, to) edge keys,
        # instead of an r x r matrix (1M entries at 1,000 robots).
        n = self.layout.n_cells
        idx = np.flatnonzero(moving)
        edges = np.sort(cur[idx] * n + tgt[idx])
        back = tgt[idx] * n + cur[idx]
        pos = np.minimum(np.searchsorted(edges, back), len(edges) - 1)
        out = np.zeros(self.n_robots, dtype=bool)
        out[idx] = edges[pos] == back
        return out

    # ---------------------------------------------------------------- humans
    def move_humans(self, directions: np.ndarray) -> None:
        """Move each human one cell in the given direction, if it is free.

        Humans move one after another in id order; a human whose target cell
        is a wall, an entrance, a robot or another human stays.
        """
        nb = self.layout.neighbors
        is_ent = self.layout.is_entrance
        for h, d in enumerate(directions):
            c = self._human_cell[h]
            t = nb[c, d]
            if t < 0 or t == c or is_ent[t] or self._occupancy[t] or self._human_at[t]:
                continue
            self._human_at[c] = False
            self._human_at[t] = True
            self._human_cell[h] = t

    # ------------------------------------------------------------ operations
    @property
    def operations(self) -> Operations | None:
        """The day's batteries, breakdowns, delays and handling times, if any."""
        return self._ops

    def begin_tick(self, t: int) -> None:
        """Operations due at the start of tick ``t`` (before the dispatcher decides).

        Failures start, robots under the battery threshold become unavailable
        (see :meth:`whsim.operations.Operations.begin_tick`). Nothing without
        operations; a driver calls it before each tick's ``assign``.
        """
        if self._ops is not None:
            self._ops.begin_tick(int(t))

    # ------------------------------------------------------------ bookkeeping
    def repeat_frozen(self, steps: int, blocked: np.ndarray) -> bool:
        """Account ``steps`` more ticks like the last one, in which no robot
        moved, picked up or dropped off and the ``blocked`` robots were refused.

        Such a tick changes only counters: each blocked robot's streak, blocked
        steps and its cell's congestion count grow by one a tick (a stall when
        the streak reaches the patience), idle robots count idle steps. The
        driver must know the ticks repeat (the same moves against the same
        state, no arrival); the result is then that of stepping them one by
        one (tested).

        Returns:
            False, changing nothing, where a tick does more than that here
            (humans walk, pick-station dwells count down).
        """
        if self._n_humans or self._has_station or self._ops is not None:
            return False
        k = int(steps)
        b = np.asarray(blocked, dtype=bool)
        if self.compiled:
            _k.repeat_kernel(k, b, self._robots, self.blocked_by_cell, self.patience)
            return True
        idle = (self._robot_load == NO_ORDER) & (self._robot_order == NO_ORDER)
        self.idle_steps += idle * k
        if np.count_nonzero(b):
            streak = self._blocked_streak
            np.add.at(self.blocked_by_cell, self._robot_cell[b], k)
            self.blocked_steps += b * k
            self.stalls += b & (streak < self.patience) & (streak + k >= self.patience)
            streak[b] += k
        return True

    def skip_idle(self, steps: int) -> None:
        """Account ``steps`` ticks in which no robot had anything to do."""
        self.idle_steps += steps
        self._blocked_streak[:] = 0

    def order_table(self) -> dict[str, np.ndarray]:
        """Per-order arrays for the day's log (copies)."""
        m = self._n_orders
        return {
            "id": np.arange(m),
            "cell": self._order_cell[:m].copy(),
            "class": self._order_class[:m].copy(),
            "arrival": self._order_arrival[:m].copy(),
            "pickup": self._order_pickup[:m].copy(),
            "dropoff": self._order_dropoff[:m].copy(),
            "robot": self._order_robot[:m].copy(),
            "status": self._order_status[:m].copy(),
        }

    def check_invariants(self) -> None:
        """Raise AssertionError when a rule is broken (for tests)."""
        n = self.layout.n_cells
        occ = np.bincount(self._robot_cell, minlength=n)
        assert np.array_equal(occ, self._occupancy), "occupancy out of sync"
        assert np.all(occ <= self._cell_capacity), "a cell holds too many robots"
        assert not np.any(self._human_at[self._robot_cell]), "a robot stands on a human"
        ro = self._robot_order[self._robot_order != NO_ORDER]
        assert len(np.unique(ro)) == len(ro), "an order has two robots"
        ld = self._robot_load[self._robot_load != NO_ORDER]
        assert len(np.unique(ld)) == len(ld), "an order is carried twice"
        st = self._order_status[: self._n_orders]
        waiting = np.flatnonzero(st == OrderStatus.WAITING)
        assert len(waiting) == self._n_waiting, "waiting count out of sync"
        assert np.all(self._cell_order[self._order_cell[waiting]] == waiting)
        assert int((st == OrderStatus.CARRIED).sum()) == len(ld), "carried count out of sync"


class WorldView:
    """Read-only access to a :class:`World` for policies.

    Every array is a non-writeable view of the live state (the world updates
    its arrays in place, so a view stays current): a policy that tries to
    change the world gets ``ValueError: assignment destination is read-only``.

    Attributes:
        layout: The static floor.
        n_robots: Fleet size.
        patience: Blocked steps in a row after which a robot should side-step.
        robot_cell: Cell of each robot.
        robot_load: Order each robot carries, or ``NO_ORDER``.
        robot_order: Order each robot is assigned (to serve next), or ``NO_ORDER``.
        blocked_streak: Steps each robot has been blocked in a row.
        human_cell: Cell of each human.
        human_at: Per cell: a human stands there.
        occupancy: Per cell: robots standing there.
        cell_capacity: Per cell: robots it holds (1, or the entrance capacity).
        cell_order: Per cell: the waiting order there, or ``NO_ORDER``.
        dwell_left: Per robot: ticks it still dwells at a pick station (it
            cannot move while this is > 0).
        available: Per robot: it may take an order (False while failed, run
            empty or due to charge, see :mod:`whsim.operations`; always True
            without operations). A dispatcher must not assign the others.
        charge: Per robot: battery charge (``inf`` without batteries).
        order_cell: Per order id: its cell.
        order_class: Per order id: its demand class index.
        order_arrival: Per order id: its arrival time in steps.
    """

    def __init__(self, world: World) -> None:
        w = world
        self._w = w
        self.layout: Layout = w.layout
        self.n_robots: int = w.n_robots
        self.patience: int = w.patience
        self.robot_cell = _readonly(w._robot_cell)
        self.robot_load = _readonly(w._robot_load)
        self.robot_order = _readonly(w._robot_order)
        self.blocked_streak = _readonly(w._blocked_streak)
        self.human_cell = _readonly(w._human_cell)
        self.human_at = _readonly(w._human_at[: w.layout.n_cells])
        self.occupancy = _readonly(w._occupancy)
        self.cell_capacity = _readonly(w._cell_capacity)
        self.cell_order = _readonly(w._cell_order)
        self.dwell_left = _readonly(w._dwell_left)
        ops = w._ops
        self.available = _readonly(ops.available) if ops is not None else w._all_available
        self.charge = _readonly(ops.charge if ops is not None else w._no_charge)
        self._bind_orders()

    def _bind_orders(self) -> None:
        """(Re)take views of the per-order arrays (the world grows them by copying)."""
        w = self._w
        self.order_cell = _readonly(w._order_cell)
        self.order_class = _readonly(w._order_class)
        self.order_arrival = _readonly(w._order_arrival)

    @property
    def n_waiting(self) -> int:
        """Orders waiting for pickup."""
        return self._w._n_waiting

    @property
    def n_unavailable(self) -> int:
        """Robots that may not take an order now (see ``available``)."""
        ops = self._w._ops
        return 0 if ops is None else int(np.count_nonzero(~ops.available))

    @property
    def now(self) -> float:
        """Time (steps) of the tick being decided."""
        return self._w.now

    @property
    def n_orders(self) -> int:
        """Orders that have arrived so far."""
        return self._w._n_orders

    def waiting_orders(self) -> np.ndarray:
        """Ids of the waiting orders, ascending."""
        return self._w.waiting_orders()

    def goals(self, idle_return: bool = False) -> np.ndarray:
        """Each robot's goal cell under the rules (see :meth:`World.goals`)."""
        return self._w.goals(idle_return)
