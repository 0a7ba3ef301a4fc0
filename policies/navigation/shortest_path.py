"""The shortest-path navigator: follow the static distance field."""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from policies.base import PolicyContext
from whsim.compiled_rng import below, stream
from whsim.layout import UNREACHABLE, Action
from whsim.world import NO_ORDER, WorldView

__all__ = ["ShortestPath"]

_STAY = int(Action.STAY)
_MOVES = (int(Action.UP), int(Action.DOWN), int(Action.LEFT), int(Action.RIGHT))
_TIE_BREAK = np.arange(4)
_NO_LIMIT = 2**62  # steady_ticks: no limit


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
        self._fast: tuple | None = None  # (view, arguments of the compiled tick, rng)
        self._table: tuple | None = None  # (layout, its first-move table)
        self._backed_to = np.empty(0, dtype=np.int64)  # the compiled path's _backed
        self._last_plan = _PLAN_PATIENCE  # _plan's answer last tick (see steady_ticks)

    def reset(self, view: WorldView, rng: np.random.Generator, context: PolicyContext) -> None:
        """Take the day's policy stream (used only for side-steps after patience)."""
        self._rng = rng
        self._backed = {}
        self._fast = None  # rebuilt (with an empty _backed_to) on the first tick
        self._last_plan = _PLAN_PATIENCE

    def moves(self, view: WorldView, goals: np.ndarray) -> np.ndarray:
        """One action per robot toward ``goals``."""
        compiled = self.compiled_plan(view)
        if compiled is None:
            return self._moves_arrays(view, goals)
        # The deterministic rules (first choices, equally short free moves,
        # head-on conflicts) in one compiled call (:func:`_plan`), then, where
        # it says so, the rules that draw from the policy stream
        # (:func:`_patience_moves`, the same draws in the same order).
        plan, patience = compiled
        acts = np.empty(view.n_robots, dtype=np.int64)
        self._last_plan = status = _plan(goals, acts, *plan)
        if status == _PLAN_PATIENCE:
            _patience_moves(goals, acts, *patience)
        return acts

    def compiled_plan(self, view: WorldView) -> tuple[tuple, tuple] | None:
        """The arguments of the compiled tick's two calls, after ``goals, acts``.

        ``(plan, patience)``: :func:`_plan`'s and, where it answers
        ``_PLAN_PATIENCE``, :func:`_patience_moves`'s (the policy stream
        among them, as :func:`whsim.compiled_rng.stream`). None on a floor
        without an all-pairs table (or without numba), where :meth:`moves`
        runs the array path. A compiled fleet loop (:mod:`policies.fleet_loop`)
        plans with these inside its own loop; it reports each plan's status
        back through :meth:`planned`.
        """
        fast = self._fast
        if fast is None or fast[0] is not view or fast[2] is not self._rng:
            # Kept with the generator whose addresses the patience call holds,
            # so they stay valid (and a new generator is taken at once).
            fast = self._fast = (view, self._fast_args(view), self._rng)
        return fast[1]

    def __getstate__(self) -> dict:
        """Pickle without the compiled call's arguments: they hold this
        process's memory addresses (the policy stream's), rebuilt on use."""
        state = self.__dict__.copy()
        state["_fast"] = None
        return state

    def planned(self, status: int) -> None:
        """Take the status of the last plan made outside :meth:`moves` (a
        compiled fleet loop's), which :meth:`steady_ticks` reads."""
        self._last_plan = status

    def steady_ticks(self, view: WorldView) -> int:
        """Ticks for which :meth:`moves` would repeat its last answer, were the
        world to repeat a tick in which no robot moved, picked up or dropped
        off (the blocked robots' streaks growing by one a tick).

        Its answer depends on such a world only through the streaks: the
        patience rules act once a blocked robot's streak reaches the patience
        (side-steps, drawn from the stream), and with ``give_way`` while any
        robot is blocked; and on its memory of head-on pairs. So: 0 after a
        tick in which those rules ran or a pair was settled (or on the array
        path, which does not say), ``patience - max(streak)`` while robots are
        blocked, and no limit (the horizon) when none is.
        """
        fast = self._fast
        if fast is None or fast[0] is not view or fast[1] is None:
            return 0
        status = self._last_plan
        if status in (_PLAN_PATIENCE, _PLAN_PAIRED):
            return 0
        streak = int(view.blocked_streak.max())
        if streak == 0 or status == _PLAN_IDLE:
            return _NO_LIMIT
        if self.give_way and view.n_robots > 1:
            return 0
        return max(view.patience - streak, 0)

    def _fast_args(self, view: WorldView) -> tuple | None:
        """The fixed arguments of :func:`_plan` and :func:`_patience_moves` for
        ``view``; None on a floor without an all-pairs table (its first moves
        cost a search each)."""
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
        # Who backed up for whom last tick (the dict _backed of the array path).
        self._backed_to = np.full(view.n_robots, -1, dtype=np.int64)
        give_way = self.give_way and view.n_robots > 1
        plan = (view.robot_cell, self._table[1], layout.all_pairs, layout.neighbors,
                layout.is_entrance, view.occupancy, view.cell_capacity, view.human_at,
                view.blocked_streak, self._backed_to, view.patience, give_way)  # fmt: skip
        # The stream's addresses stay valid while self._rng lives (reset()
        # replaces both together).
        patience = (view.robot_cell, view.robot_load, view.robot_order, layout.neighbors,
                    layout.is_entrance, view.occupancy, view.cell_capacity, view.human_at,
                    view.blocked_streak, view.patience, give_way, stream(self._rng))  # fmt: skip
        return plan, patience

    def _moves_arrays(self, view: WorldView, goals: np.ndarray) -> np.ndarray:
        """:meth:`moves` in numpy: the reference the compiled path is tested against."""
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
            self._patience(view, cells, acts, active, idx)
        return acts

    def _patience(
        self,
        view: WorldView,
        cells: np.ndarray,
        acts: np.ndarray,
        active: np.ndarray,
        idx: np.ndarray,
    ) -> None:
        """Side-steps after patience, then giving way (both draw from the stream)."""
        layout = view.layout
        full = (view.occupancy >= view.cell_capacity) | view.human_at
        if view.blocked_streak.max() >= view.patience:
            stuck = idx[view.blocked_streak[idx] >= view.patience]
            for robot in stuck.tolist():
                acts[robot] = self._random_side_step(layout.neighbors[cells[robot]], full)
        if self.give_way and view.n_robots > 1:
            self._give_way(view, cells, acts, active, full)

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
        movers = np.flatnonzero(idle & _member(cells, wanted))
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


def _member(values: np.ndarray, of: np.ndarray) -> np.ndarray:
    """``np.isin(values, of)``, by one broadcast comparison while that is small
    (``np.isin`` sorts, about 80 us even for two robots)."""
    if len(values) * len(of) <= 4096:
        return (values[:, None] == of[None, :]).any(axis=1)
    return np.isin(values, of)


_PLAN_IDLE, _PLAN_DONE, _PLAN_PATIENCE, _PLAN_PAIRED = 0, 1, 2, 3
_BIG = np.int64(UNREACHABLE)


def _plan(
    goals,
    acts,
    cells,
    table,
    dist,
    neighbors,
    is_entrance,
    occupancy,
    capacity,
    human_at,
    streak,
    backed,
    patience,
    give_way,
):
    """The deterministic part of :meth:`ShortestPath._moves_arrays`, as loops.

    Writes each robot's action into ``acts``: its first choice
    (``table[goal, cell]``, ``layout.next_action``), or where that cell is
    taken right now the equally short free move (then the action order);
    then head-on conflicts are settled as :meth:`ShortestPath._head_on` does,
    with ``backed[i]`` (-1: none) for its dict of who backed up for whom.
    ``dist`` is the all-pairs table (``dist[goal, cell]``).

    Returns:
        ``_PLAN_IDLE`` when no robot is away from its goal (all ``STAY``);
        ``_PLAN_PATIENCE`` when :meth:`ShortestPath._patience` may change an
        action (a robot away from its goal has waited ``patience`` steps, or
        ``give_way`` and some robot is blocked): it follows in Python, as it
        draws from the policy stream; else ``_PLAN_PAIRED`` when head-on
        pairs were settled, ``_PLAN_DONE`` when none were.
    """
    r = cells.shape[0]
    n_active = 0
    crowded = False
    paired = False
    taken = np.zeros(r, dtype=np.bool_)
    for i in range(r):
        acts[i] = _STAY
        if goals[i] != cells[i]:
            n_active += 1
            a = table[goals[i], cells[i]]
            acts[i] = a
            nxt = neighbors[cells[i], a]
            if occupancy[nxt] >= capacity[nxt] or human_at[nxt]:
                taken[i] = True
                crowded = True
    if n_active == 0:
        return _PLAN_IDLE
    if crowded:
        for i in range(r):
            if not taken[i]:
                continue
            best, best_key, best_d = -1, _BIG * 64, _BIG
            for k in range(4):
                c = neighbors[cells[i], k + 1]
                d = np.int64(dist[goals[i], c]) if c >= 0 else _BIG
                # A wall's "full" reads the last cell, as the array path's
                # full[-1] does; it only orders unreachable moves.
                full = occupancy[c] >= capacity[c] or human_at[c]
                key = d * 16 + full * 8 + k
                if key < best_key:
                    best, best_key, best_d = k, key, d
            if best_d < _BIG:
                acts[i] = best + 1
        if r > 1:
            paired = _settle_head_on(goals, cells, dist, neighbors, is_entrance, occupancy,
                                     capacity, human_at, backed, acts) > 0  # fmt: skip
    for i in range(r):
        if streak[i] != 0 and (give_way or (goals[i] != cells[i] and streak[i] >= patience)):
            return _PLAN_PATIENCE
    return _PLAN_PAIRED if paired else _PLAN_DONE


def _patience_moves(
    goals, acts, cells, load, order, neighbors, is_entrance, occupancy, capacity, human_at,
    streak, patience, give_way, rng_stream,
):  # fmt: skip
    """:meth:`ShortestPath._patience` as loops, drawing from the policy stream.

    After :func:`_plan` answered ``_PLAN_PATIENCE``: robots away from their
    goal that have waited ``patience`` steps side-step to a random free
    neighbour (in id order), then (``give_way``) idle robots standing where
    blocked robots want to go step to a random refuge, as the array path
    does, draw for draw (``rng_stream``: :func:`whsim.compiled_rng.stream`
    of the navigator's generator).
    """
    r = cells.shape[0]
    top = 0
    for i in range(r):
        top = max(top, streak[i])
    if top >= patience:
        for i in range(r):
            if goals[i] != cells[i] and streak[i] >= patience:
                n_opt = 0
                opts = np.empty(4, dtype=np.int64)
                for a in range(1, 5):
                    c = neighbors[cells[i], a]
                    if c >= 0 and not (occupancy[c] >= capacity[c] or human_at[c]):
                        opts[n_opt] = a
                        n_opt += 1
                acts[i] = opts[below(rng_stream, n_opt)] if n_opt else _STAY
    if give_way:
        _give_way_moves(goals, acts, cells, load, order, neighbors, is_entrance, occupancy,
                        capacity, human_at, streak, top, rng_stream)  # fmt: skip


def _give_way_moves(
    goals, acts, cells, load, order, neighbors, is_entrance, occupancy, capacity, human_at,
    streak, top, rng_stream,
):  # fmt: skip
    """:meth:`ShortestPath._give_way` as loops (see :func:`_patience_moves`)."""
    if top == 0:
        return
    r = cells.shape[0]
    # The blocked robots that want to move, ascending, and the cell each wants.
    waiting = np.empty(r, dtype=np.int64)
    wanted = np.empty(r, dtype=np.int64)
    n_wait = 0
    for i in range(r):
        if goals[i] != cells[i] and streak[i] > 0 and acts[i] != _STAY:
            waiting[n_wait] = i
            wanted[n_wait] = neighbors[cells[i], acts[i]]
            n_wait += 1
    if n_wait == 0:
        return
    for robot in range(r):
        # Movers: idle robots standing on a wanted cell, in id order.
        if goals[robot] != cells[robot] or load[robot] != NO_ORDER or order[robot] != NO_ORDER:
            continue
        here = cells[robot]
        if not _among(here, wanted, n_wait):
            continue
        step = _refuge(here, -1, goals, cells, wanted, n_wait, neighbors, is_entrance,
                       occupancy, capacity, human_at, rng_stream)  # fmt: skip
        if step != _STAY or not is_entrance[here]:
            acts[robot] = step
            continue
        # Boxed in at a dead-end entrance: the robot that wants in backs off
        # and the parked one moves out into its cell.
        for w in range(n_wait):
            if wanted[w] != here:
                continue
            other = waiting[w]
            there = cells[other]
            full = occupancy[there] >= capacity[there] or human_at[there]
            if not full and neighbors[there, acts[other]] != here:
                continue
            back = _refuge(there, here, goals, cells, wanted, n_wait, neighbors, is_entrance,
                           occupancy, capacity, human_at, rng_stream)  # fmt: skip
            if back != _STAY:
                acts[other] = back
                for a in range(1, 5):
                    if neighbors[here, a] == there:
                        acts[robot] = a
                        break
                break


def _among(cell, cells, n):
    """``cell`` is one of ``cells[:n]``."""
    for k in range(n):  # noqa: SIM110 - compiled: numba takes no generator here
        if cells[k] == cell:
            return True
    return False


def _refuge(
    cell, also_avoid, goals, cells, wanted, n_wait, neighbors, is_entrance, occupancy, capacity,
    human_at, rng_stream,
):  # fmt: skip
    """A random free neighbour of ``cell`` off the blocked robots' way (as the
    array path's ``refuge``): not full, an entrance only while it has room for
    two, not a wanted cell, not a working robot's cell, not ``also_avoid``."""
    opts = np.empty(4, dtype=np.int64)
    n_opt = 0
    for a in range(1, 5):
        c = neighbors[cell, a]
        if c < 0 or c == also_avoid or occupancy[c] >= capacity[c] or human_at[c]:
            continue
        if is_entrance[c] and capacity[c] - occupancy[c] < 2:
            continue
        if _among(c, wanted, n_wait):
            continue
        taken = False
        for j in range(cells.shape[0]):
            if goals[j] != cells[j] and cells[j] == c:
                taken = True
                break
        if taken:
            continue
        opts[n_opt] = a
        n_opt += 1
    return opts[below(rng_stream, n_opt)] if n_opt else _STAY


def _settle_head_on(
    goals, cells, dist, neighbors, is_entrance, occupancy, capacity, human_at, backed, acts
):
    """:meth:`ShortestPath._head_on` as loops (``backed`` for its ``_backed``);
    returns the number of head-on pairs it settled."""
    r = cells.shape[0]
    tgt = np.empty(r, dtype=np.int64)
    for i in range(r):
        tgt[i] = neighbors[cells[i], acts[i]]
    prev = backed.copy()  # last tick's; kept one tick only
    backed[:] = -1
    # The pairs, from the actions as they stand now, lower pair first.
    n_pairs = 0
    pair_i = np.empty(r * (r - 1) // 2, dtype=np.int64)
    pair_j = np.empty(r * (r - 1) // 2, dtype=np.int64)
    for i in range(r):
        if acts[i] == _STAY:
            continue
        for j in range(i + 1, r):
            if acts[j] != _STAY and tgt[i] == cells[j] and cells[i] == tgt[j]:
                pair_i[n_pairs], pair_j[n_pairs] = i, j
                n_pairs += 1
    for p in range(n_pairs):
        i, j = pair_i[p], pair_j[p]
        waited = False
        for a in (i, j):
            c = cells[a]
            if is_entrance[c] and occupancy[c] < capacity[c]:
                acts[a] = _STAY  # on an entrance with room the other comes in
                waited = True
                break
        if not waited:
            # Tries in order: j then i off the other's way; then backing up,
            # the one that backed up for the same robot last tick first.
            first_back = i if prev[i] == j else j
            moved = False
            for t in range(4):
                if t == 0:
                    a, b = j, i
                elif t == 1:
                    a, b = i, j
                elif t == 2:
                    a = first_back
                    b = j if a == i else i
                else:
                    a = j if first_back == i else i
                    b = j if a == i else i
                clear_of = goals[b] if t < 2 else -1
                step = _aside(goals[a], cells[a], cells[b], tgt, dist, neighbors, occupancy,
                              capacity, human_at, clear_of)  # fmt: skip
                if step != _STAY:
                    acts[a] = step
                    if t >= 2:
                        backed[a] = b
                    moved = True
                    break
            if not moved:
                acts[i] = _STAY
                acts[j] = _STAY
        for k in range(r):
            tgt[k] = neighbors[cells[k], acts[k]]
    return n_pairs


def _aside(goal, cell, other, tgt, dist, neighbors, occupancy, capacity, human_at, clear_of):
    """:meth:`ShortestPath._step_aside` as a loop."""
    limit = dist[clear_of, cell] if clear_of >= 0 else 0
    best, best_d = _STAY, _BIG + 1
    for a in range(1, 5):
        c = neighbors[cell, a]
        if c < 0 or c == other or occupancy[c] >= capacity[c] or human_at[c]:
            continue
        hit = False
        for k in range(tgt.shape[0]):
            if tgt[k] == c:
                hit = True
                break
        if hit:
            continue
        if clear_of >= 0 and dist[clear_of, c] < limit:
            continue
        d = dist[goal, c]
        if d < best_d:
            best, best_d = a, d
    return best


_COMPILED = False
try:  # compiled: this check runs every tick
    from numba import njit

    _aside = njit(cache=True)(_aside)
    _settle_head_on = njit(cache=True)(_settle_head_on)
    _among = njit(cache=True, inline="always")(_among)
    _refuge = njit(cache=True)(_refuge)
    _give_way_moves = njit(cache=True)(_give_way_moves)
    _patience_moves = njit(cache=True)(_patience_moves)
    _plan = njit(cache=True)(_plan)
    _COMPILED = True
except ImportError:  # pragma: no cover - numba is a core dependency
    pass
