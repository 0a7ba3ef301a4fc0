"""The shortest-path navigator: follow the static distance field."""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from policies.base import PolicyContext
from whsim.layout import UNREACHABLE, Action
from whsim.world import NO_ORDER, WorldView

__all__ = ["ShortestPath"]

_STAY = int(Action.STAY)
_MOVES = (int(Action.UP), int(Action.DOWN), int(Action.LEFT), int(Action.RIGHT))
_TIE_BREAK = np.arange(4)


class ShortestPath:
    """Follow the BFS distance field to the goal; wait when blocked, side-step after patience.

    Each robot takes a move that lowers its distance to its goal, preferring
    a cell that is free right now (no robot at capacity, no human), then the
    action order up, down, left, right. The navigator plans the fleet
    jointly, so it sees head-on conflicts before the world refuses them: a
    robot on an entrance with room waits for the robot coming in; otherwise
    the higher-id robot steps aside (to the free neighbour nearest its goal),
    or the lower-id one if the higher cannot. A robot blocked ``patience``
    steps in a row (``fleet.patience``) side-steps to a random free neighbour,
    which breaks the remaining deadlocks at the cost of detours. With
    ``give_way``, an idle robot standing on the cell a blocked robot needs
    steps aside (so a robot parked at a full entrance lets a loaded one in).

    Args:
        give_way: Idle robots step aside for blocked working robots.
    """

    name: ClassVar[str] = "shortest-path"

    def __init__(self, give_way: bool = True) -> None:
        self.give_way = give_way
        self._rng = np.random.default_rng(0)
        self._backed: dict[int, int] = {}
        self._fast: tuple | None = None  # (view, arguments of the compiled usual tick)
        self._table: tuple | None = None  # (layout, its first-move table)

    def reset(self, view: WorldView, rng: np.random.Generator, context: PolicyContext) -> None:
        """Take the day's policy stream (used only for side-steps after patience)."""
        self._rng = rng
        self._backed = {}

    def moves(self, view: WorldView, goals: np.ndarray) -> np.ndarray:
        """One action per robot toward ``goals``."""
        fast = self._fast
        if fast is None or fast[0] is not view:
            fast = self._fast = (view, self._fast_args(view))
        if fast[1] is not None:
            # The usual tick: every first choice is free and nobody is
            # blocked, so no rule below changes an action. The compiled loop
            # answers it; any other tick takes the array path in full.
            acts = np.empty(view.n_robots, dtype=np.int64)
            if _first_choices(goals, *fast[1], acts):
                return acts
        return self._moves_arrays(view, goals)

    def _fast_args(self, view: WorldView) -> tuple | None:
        """The fixed arguments of :func:`_first_choices` for ``view``; None on a
        floor without an all-pairs table (its first moves cost a search each)."""
        layout = view.layout
        if not _COMPILED or layout.all_pairs is None:
            return None
        if self._table is None or self._table[0] is not layout:
            # The whole first-move table, read once per floor through the
            # layout's public lookup (days of one scenario share their floor).
            n = layout.n_cells
            goal, cell = np.divmod(np.arange(n * n), n)
            table = np.ascontiguousarray(layout.next_action(goal, cell).reshape(n, n))
            self._table = (layout, table)
        return (view.robot_cell, self._table[1], layout.neighbors, view.occupancy,
                view.cell_capacity, view.human_at, view.blocked_streak)  # fmt: skip

    def _moves_arrays(self, view: WorldView, goals: np.ndarray) -> np.ndarray:
        """:meth:`moves` in numpy: the reference the fast path is tested against."""
        cells = view.robot_cell
        acts = np.zeros(view.n_robots, dtype=np.int64)
        active = goals != cells
        if not np.count_nonzero(active):
            return acts
        layout = view.layout
        idx = active.nonzero()[0]
        here = cells[idx]
        first = layout.next_action(goals[idx], here)
        acts[idx] = first
        nxt = layout.neighbors[here, first]
        taken = (view.occupancy[nxt] >= view.cell_capacity[nxt]) | view.human_at[nxt]
        crowded = np.count_nonzero(taken) > 0
        if crowded:
            # Some first choices are taken right now: prefer an equally short
            # free move (then the action order), else keep the first choice.
            full = (view.occupancy >= view.cell_capacity) | view.human_at
            sub = idx[taken]
            nb = layout.neighbors[cells[sub], 1:]
            dist = layout.move_distances(goals[sub], cells[sub])
            key = dist.astype(np.int64) * 16 + full[nb] * 8 + _TIE_BREAK
            best = np.argmin(key, axis=1)
            ok = dist[np.arange(len(sub)), best] < UNREACHABLE
            acts[sub[ok]] = best[ok] + 1
            if view.n_robots > 1:
                self._head_on(view, goals, cells, acts, full)
        # Patience applies to a lone robot too: a standing human blocks it.
        if np.count_nonzero(view.blocked_streak):
            full = (view.occupancy >= view.cell_capacity) | view.human_at
            if view.blocked_streak.max() >= view.patience:
                stuck = idx[view.blocked_streak[idx] >= view.patience]
                for robot in stuck.tolist():
                    acts[robot] = self._random_side_step(layout.neighbors[cells[robot]], full)
            if self.give_way and view.n_robots > 1:
                self._give_way(view, cells, acts, active, full)
        return acts

    def _head_on(
        self,
        view: WorldView,
        goals: np.ndarray,
        cells: np.ndarray,
        acts: np.ndarray,
        full: np.ndarray,
    ) -> None:
        nbrs = view.layout.neighbors
        tgt = nbrs[cells, acts]
        moving = acts != _STAY
        pair = (tgt[:, None] == cells[None, :]) & (cells[:, None] == tgt[None, :])
        pair &= moving[:, None] & moving[None, :]
        # Who backed up for whom last tick (see below); kept one tick only.
        backed, self._backed = self._backed, {}
        if not np.count_nonzero(pair):
            return
        is_ent = view.layout.is_entrance
        for i, j in zip(*np.nonzero(np.triu(pair, 1)), strict=True):
            i, j = int(i), int(j)
            # On an entrance with room the other robot can come in if we wait.
            for a in (i, j):
                c = cells[a]
                if is_ent[c] and view.occupancy[c] < view.cell_capacity[c]:
                    acts[a] = _STAY
                    break
            else:
                # The higher id steps aside first, and to a cell off the other's
                # way forward if either robot has one: backing up along the
                # other's path only moves the meeting one cell on (a livelock
                # in a corridor with a side pocket). Backing up is the fallback,
                # and a robot that backed up last tick for the same robot keeps
                # backing up: swapping roles each tick is a livelock too.
                back = ((i, j), (j, i)) if backed.get(i) == j else ((j, i), (i, j))
                tries = [(j, i, True), (i, j, True), *((a, b, False) for a, b in back)]
                for a, b, off in tries:
                    clear_of = int(goals[b]) if off else -1
                    step = self._step_aside(view, goals[a], cells[a], cells[b], tgt, full, clear_of)
                    if step != _STAY:
                        acts[a] = step
                        if not off:
                            self._backed[a] = b
                        break
                else:
                    acts[i] = acts[j] = _STAY
            tgt = nbrs[cells, acts]

    @staticmethod
    def _step_aside(
        view: WorldView,
        goal: int,
        cell: int,
        other: int,
        tgt: np.ndarray,
        full: np.ndarray,
        clear_of: int = -1,
    ) -> int:
        # clear_of >= 0: only cells no nearer to that goal than ``cell`` is, i.e.
        # not the next cell of the robot that moves into ``cell`` toward it.
        layout = view.layout
        nb = layout.neighbors[cell]
        limit = layout.distance(cell, clear_of) if clear_of >= 0 else 0
        best, best_d = _STAY, UNREACHABLE + 1
        for a in _MOVES:
            c = nb[a]
            if c < 0 or c == other or full[c] or np.any(tgt == c):
                continue
            if clear_of >= 0 and layout.distance(c, clear_of) < limit:
                continue
            d = view.layout.distance(c, goal)
            if d < best_d:
                best, best_d = a, d
        return best

    def _random_side_step(self, neighbours: np.ndarray, full: np.ndarray) -> int:
        options = [a for a in _MOVES if neighbours[a] >= 0 and not full[neighbours[a]]]
        if not options:
            return _STAY
        return options[int(self._rng.integers(len(options)))]

    def _give_way(
        self,
        view: WorldView,
        cells: np.ndarray,
        acts: np.ndarray,
        active: np.ndarray,
        full: np.ndarray,
    ) -> None:
        if not np.count_nonzero(view.blocked_streak):
            return
        waiting = active & (view.blocked_streak > 0) & (acts != _STAY)
        if not np.count_nonzero(waiting):
            return
        layout = view.layout
        nbrs = layout.neighbors
        wanted = nbrs[cells[waiting], acts[waiting]]
        idle = (~active) & (view.robot_load == NO_ORDER) & (view.robot_order == NO_ORDER)
        movers = np.flatnonzero(idle & np.isin(cells, wanted))
        if len(movers) == 0:
            return
        avoid = set(wanted.tolist()) | set(cells[active].tolist())
        # An entrance is a refuge only while it keeps room for a drop-off.
        roomy = (view.cell_capacity - view.occupancy) >= 2

        def refuge(cell: int, also_avoid: set[int]) -> int:
            # A free neighbour off the blocked robots' way.
            nb = nbrs[cell]
            options = [
                a
                for a in _MOVES
                if nb[a] >= 0
                and not full[nb[a]]
                and (roomy[nb[a]] or not layout.is_entrance[nb[a]])
                and nb[a] not in avoid
                and nb[a] not in also_avoid
            ]
            return options[int(self._rng.integers(len(options)))] if options else _STAY

        waiting_robots = np.flatnonzero(waiting)
        for robot in movers.tolist():
            step = refuge(cells[robot], set())
            if step != _STAY or not layout.is_entrance[cells[robot]]:
                acts[robot] = step
                continue
            # Boxed in at a dead-end entrance: the robot that wants in backs
            # off and the parked one moves out into its cell.
            for other in waiting_robots[wanted == cells[robot]].tolist():
                if not full[cells[other]] and nbrs[cells[other], acts[other]] != cells[robot]:
                    continue
                back = refuge(cells[other], {int(cells[robot])})
                if back != _STAY:
                    acts[other] = back
                    exit_cell = cells[other]
                    acts[robot] = next(a for a in _MOVES if nbrs[cells[robot], a] == exit_cell)
                    break


def _first_choices(goals, cells, table, neighbors, occupancy, capacity, human_at, streak, acts):
    """Each robot's first choice into ``acts`` (``STAY`` at its goal); False,
    leaving ``acts`` unfinished, when the full rules may change one: a first
    choice is taken right now (robot at capacity or human) or a robot is blocked.

    ``table[goal, cell]`` is ``layout.next_action``; read only where a robot
    is away from its goal, as :meth:`ShortestPath._moves_arrays` reads it.
    """
    for i in range(cells.shape[0]):
        if streak[i] != 0:
            return False
    for i in range(cells.shape[0]):
        if goals[i] == cells[i]:
            acts[i] = _STAY
            continue
        a = table[goals[i], cells[i]]
        nxt = neighbors[cells[i], a]
        if occupancy[nxt] >= capacity[nxt] or human_at[nxt]:
            return False
        acts[i] = a
    return True


_COMPILED = False
try:  # compiled: this check runs every tick
    from numba import njit

    _first_choices = njit(cache=True)(_first_choices)
    _COMPILED = True
except ImportError:  # pragma: no cover - numba is a core dependency
    pass
