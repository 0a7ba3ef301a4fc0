"""The ``pibt`` navigator: Priority Inheritance with Backtracking, lifelong.

Okumura, Machida, Défago and Tamura, *Priority Inheritance with Backtracking
for Iterative Multi-agent Path Finding* (IJCAI 2019; AIJ 2022). Every robot
is an agent, idle ones included, and the whole fleet is planned again every
tick (:mod:`policies.navigation.pibt_kernel` holds one planning step):

* **Priorities.** A robot's priority is the number of ticks it has been
  away from its goal, plus a fixed tie-breaker in ``[0, 1)`` drawn from the
  day's navigator stream; a robot on its goal drops back to its tie-breaker
  (the lifelong rule of the paper and of Kei18/pypibt). The count restarts
  when the robot reaches its goal, not when a dispatcher swaps its order on
  the way: ASNAS re-plans every tick, and resetting on every swap would let
  a robot lose its turn forever.
* **Moves.** In priority order, each robot takes the free candidate (its
  cell or a neighbour) nearest its goal; ties go to a cell nobody stands on,
  then at random. Entering an occupied cell pushes its occupant, which plans
  next with the pusher's priority; when it cannot move, the pusher backtracks.
* **World rules win.** One robot per non-entrance cell and ``entrance_capacity``
  per entrance; no head-on swaps; a human's cell is blocked this tick (no
  stall logic: the plan is made anew every tick). A robot that is neither
  loaded nor bound for an entrance crosses one only while it has drop-off
  room to spare, as the world's parking rule asks; robots dwelling at a pick
  station stay and cannot be pushed. The world accepts every plan as it is,
  so nobody is "blocked" by the world; a robot away from its goal that the
  plan keeps in place is reported as *waiting* (:attr:`PIBT.waiting`), which
  the world counts as a blocked step.

**Dead ends.** PIBT's guarantee (the top-priority robot reaches its goal)
needs every cell on a cycle. Where the floor has dead ends (cells off its
2-core: dead-end entrances, one-lane pockets), a robot inside one that must
come out meets robots going in, and without swaps neither could pass: the
one going in would keep the higher priority and keep pushing it back. Two
rules make dead ends safe here:

1. *Out first.* A robot on a dead-end cell whose next step leads out (toward
   the 2-core) plans before every robot that is not, so it pushes the robots
   coming in back out to the 2-core, where PIBT can move them aside.
2. *Idle robots leave dead ends.* An idle robot standing in a dead end heads
   for the cell where its branch meets the 2-core, unless it is parked on an
   entrance that no loaded robot needs (spare room left). So the loaded
   robots queued for a dead-end entrance find it emptied, and the robot that
   just dropped off steps out of the way first.

3. *Humans keep a way out.* Humans walk at random and never step onto a
   robot, so robots waiting around a human (in a one-lane aisle, or at the
   mouth of a dead-end entrance) could pin it, and it them, for good. When
   every cell a human could step to holds a robot, the robot with the lowest
   priority among them is pushed out, and its cell is kept clear for up to
   ``_ESCAPE_TICKS`` ticks or until the human moves.

The cost: robots going into a dead end back off while one comes out, an
idle robot does not rest inside a pocket, and a cell beside each human is
off limits while its human is boxed in. A floor with no cycle at all has no
2-core; there the rules are off and PIBT gives no guarantee (``whsim
validate`` warns about such floors).

Args:
    compiled: Plan with the numba kernel (default); False runs the
        plain-Python reference (same results, tested; for checks only).
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from policies.base import PolicyContext
from policies.navigation.pibt_kernel import plan, plan_reference
from whsim.layout import UNREACHABLE, Layout
from whsim.world import NO_ORDER, WorldView

__all__ = ["PIBT"]

_NO_CELLS = np.empty(0, dtype=np.int64)
_ESCAPE_TICKS = 8  # a boxed-in human's cleared cell is held this long (it moves there w.p. 1/4)
_OUT_FIRST = 1e9  # priority bonus of a robot leaving a dead end (above any tick count)
_SLOT_BYTES = 128 * 2**20  # memory for the goal distance fields of one day


class PIBT:
    """Lifelong PIBT over the whole fleet, re-planned every tick (see the module docstring).

    Args:
        compiled: Use the compiled kernel (default) or the plain-Python reference.

    Attributes:
        waiting: After :meth:`moves`, per robot: it is away from its goal and
            the plan keeps it in place (the world counts it as blocked).
    """

    name: ClassVar[str] = "pibt"

    def __init__(self, compiled: bool = True) -> None:
        self.compiled = compiled
        self._plan = plan if compiled else plan_reference
        self.waiting: np.ndarray | None = None

    def reset(self, view: WorldView, rng: np.random.Generator, context: PolicyContext) -> None:
        """Start a day: tie-breakers from the navigator stream, the floor's dead ends."""
        layout = view.layout
        n, cells = view.n_robots, layout.n_cells
        self._tie = rng.random(n)
        # Tick-by-tick tie-breaks come from (day key, tick), not from a running
        # stream, so ticks the engine skips draw nothing (skip == tick).
        self._key = int(rng.integers(2**63))
        self._away = np.zeros(n, dtype=np.int64)  # ticks away from the goal
        self._core, self._depth, self._attach = layout.dead_ends()
        self._has_dead_ends = bool(self._core.any() and not self._core.all())
        self._cap = np.asarray(view.cell_capacity, dtype=np.int64)
        self._is_ent = layout.is_entrance
        # Kernel scratch: clean between ticks (the kernel restores them).
        self._head = np.full(cells, -1, dtype=np.int64)
        self._link = np.full(n, -1, dtype=np.int64)
        self._resv = np.zeros(cells, dtype=np.int64)
        self._pend = np.zeros(cells, dtype=np.int64)
        self._robots = np.arange(n)
        self._fields = _GoalFields(layout, n)
        self.waiting = np.zeros(n, dtype=bool)
        self._escape: np.ndarray | None = None

    def moves(self, view: WorldView, goals: np.ndarray) -> np.ndarray:
        """One action per robot: this tick's PIBT plan toward ``goals``."""
        layout = view.layout
        cur = view.robot_cell
        loaded = view.robot_load != NO_ORDER
        goal = np.asarray(goals, dtype=np.int64)
        if self._has_dead_ends:
            goal = self._leave_dead_ends(view, goal, loaded)

        cand = layout.neighbors[cur]  # column 0 is the cell itself (STAY)
        dist = self._fields.distances(goal, cand)
        occupied = view.occupancy[np.maximum(cand, 0)] > 0
        occupied[:, 0] = False
        ties = np.random.default_rng((self._key, int(view.now))).random(cand.shape)
        key = dist * 4.0 + occupied * 2.0 + ties
        key[cand < 0] = np.inf
        by_key = np.argsort(key, axis=1, kind="stable")
        cands = np.take_along_axis(cand, by_key, axis=1)

        away = cur != goal
        self._away = np.where(away, self._away + 1, 0)
        priority = self._away + self._tie
        if self._has_dead_ends:
            # Out first: the best move of a robot on a dead-end cell leads toward the core.
            best = cands[:, 0]
            out = ~self._core[cur] & (self._depth[best] < self._depth[cur])
            priority = priority + out * _OUT_FIRST
        order = np.argsort(-priority, kind="stable")

        room = self._cap - view.occupancy
        if np.count_nonzero(loaded):
            room = room - np.bincount(goal[loaded], minlength=layout.n_cells)
        fixed = view.dwell_left > 0
        clear = self._escape_cells(view, fixed, priority) if len(view.human_cell) else _NO_CELLS
        nxt = self._plan(
            order, cur, goal, loaded, fixed, clear, cands, self._cap, view.human_at, self._is_ent,
            room, self._head, self._link, self._resv, self._pend,
        )  # fmt: skip
        self.waiting = (nxt == cur) & away & ~fixed
        return np.argmax(cand == nxt[:, None], axis=1)

    def needs_tick(self, view: WorldView) -> bool:
        """Whether a tick would move a robot although no robot has work.

        The engine sleeps through stretches with no work; it asks this first,
        so that idle robots still leave dead ends (rule 2) and boxed-in humans
        still get their cell (rule 3), exactly as when every tick is computed.
        """
        if self._escape is not None and np.count_nonzero(self._escape[:, 0] >= 0):
            return True
        cur = view.robot_cell
        if self._has_dead_ends and np.count_nonzero(~self._core[cur] & ~self._is_ent[cur]):
            return True  # with no work, no idle robot is parked off an entrance for good
        layout = view.layout
        for c in view.human_cell.tolist():
            around = [
                e
                for e in layout.neighbors[c, 1:].tolist()
                if e >= 0 and not self._is_ent[e] and not view.human_at[e]
            ]
            if around and all(view.occupancy[e] > 0 for e in around):
                return True
        return False

    def _escape_cells(self, view: WorldView, fixed: np.ndarray, priority: np.ndarray) -> np.ndarray:
        """Rule 3 of the module docstring: a boxed-in human gets a cell cleared beside it."""
        layout = view.layout
        humans = view.human_cell
        if self._escape is None or len(self._escape) != len(humans):
            self._escape = np.full((len(humans), 3), -1, dtype=np.int64)  # cell, from, age
        robot_at = np.full(layout.n_cells, -1, dtype=np.int64)
        robot_at[view.robot_cell] = self._robots  # non-entrance cells hold one robot
        for h, c in enumerate(humans.tolist()):
            cell, since, age = self._escape[h].tolist()
            if cell >= 0 and since == c and age < _ESCAPE_TICKS:
                self._escape[h, 2] += 1  # still boxed in: keep the cell a little longer
                continue
            self._escape[h] = -1
            around = [
                e
                for e in layout.neighbors[c, 1:].tolist()
                if e >= 0 and not self._is_ent[e] and not view.human_at[e]
            ]
            if not around or any(robot_at[e] < 0 for e in around):
                continue  # the human can step somewhere (or nowhere, whatever robots do)
            movable = [e for e in around if not fixed[robot_at[e]]]
            if movable:
                # Ask the robot with the lowest priority to make room.
                e = min(movable, key=lambda e: priority[robot_at[e]])
                self._escape[h] = (e, c, 0)
        cells = self._escape[:, 0]
        return cells[cells >= 0]

    def _leave_dead_ends(self, view: WorldView, goal: np.ndarray, loaded: np.ndarray) -> np.ndarray:
        """Rule 2 of the module docstring: idle robots in dead ends head for the core."""
        cur = view.robot_cell
        idle = ~loaded & (view.robot_order == NO_ORDER) & (goal == cur) & ~self._core[cur]
        if not np.count_nonzero(idle):
            return goal
        parked = idle & self._is_ent[cur]
        if np.count_nonzero(parked):
            # Parked on an entrance: stay unless a loaded robot needs the slot.
            heading = np.bincount(goal[loaded], minlength=view.layout.n_cells)
            spare = self._cap - view.occupancy - heading
            idle &= ~(parked & (spare[cur] >= 0))
        goal = goal.copy()
        goal[idle] = self._attach[cur[idle]]
        return goal


class _GoalFields:
    """The distance fields of the robots' goals as rows of one array.

    Small floors read the layout's all-pairs table. Large ones keep a slot
    per goal cell in use (a slot is refilled only when no robot needs it), so
    a tick reads every robot's candidate distances with one fancy index.
    """

    def __init__(self, layout: Layout, robots: int) -> None:
        self.layout = layout
        self.table = layout.all_pairs
        if self.table is not None:
            return
        cells = layout.n_cells
        slots = max(robots + 1, min(cells, robots + 256, _SLOT_BYTES // (4 * cells)))
        self.table = np.empty((slots, cells), dtype=np.int32)
        self.slot_of = np.full(cells, -1, dtype=np.int64)
        self.goal_of = np.full(slots, -1, dtype=np.int64)
        self.users = np.zeros(slots, dtype=np.int64)
        self.used = np.zeros(slots, dtype=np.int64)  # last tick a slot was needed
        self.robot_slot = np.full(robots, -1, dtype=np.int64)
        self.robot_goal = np.full(robots, -1, dtype=np.int64)
        self.tick = 0

    def distances(self, goal: np.ndarray, cells: np.ndarray) -> np.ndarray:
        """``out[i, k]``: distance from ``cells[i, k]`` to ``goal[i]`` (``inf`` where no cell)."""
        rows = self._rows(goal) if self.layout.all_pairs is None else goal
        d = self.table[rows[:, None], np.maximum(cells, 0)].astype(np.float64)
        d[d >= UNREACHABLE] = UNREACHABLE
        return d

    def _rows(self, goal: np.ndarray) -> np.ndarray:
        self.tick += 1
        changed = np.flatnonzero(goal != self.robot_goal)
        for i in changed.tolist():
            old = self.robot_slot[i]
            if old >= 0:
                self.users[old] -= 1
            g = int(goal[i])
            s = self.slot_of[g]
            if s < 0:
                s = self._free_slot()
                self.table[s] = self.layout.distance_field(g)
                self.slot_of[g] = s
                self.goal_of[s] = g
            self.users[s] += 1
            self.robot_slot[i] = s
            self.robot_goal[i] = g
        self.used[self.robot_slot] = self.tick
        return self.robot_slot

    def _free_slot(self) -> int:
        # Least recently needed slot that no robot uses now (one always exists:
        # there are more slots than robots).
        idle = np.flatnonzero(self.users == 0)
        s = int(idle[np.argmin(self.used[idle])])
        if self.goal_of[s] >= 0:
            self.slot_of[self.goal_of[s]] = -1
        return s
