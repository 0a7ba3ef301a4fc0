"""One PIBT planning step over cell ids: the plain-Python reference and its compiled twin.

Priority Inheritance with Backtracking (Okumura, Machida, Défago and Tamura,
IJCAI 2019; AIJ 2022, Algorithm 1), generalised to the world's rules:

* a cell holds ``cap[cell]`` robots (1, or an entrance's capacity);
* no two robots swap cells head-on (the world refuses it);
* a human's cell is blocked this tick;
* a robot that is not loaded and whose goal is not an entrance passes an
  entrance only while it has drop-off room to spare (``room``), so passers
  and idle robots never take a slot a loaded robot needs;
* robots marked ``fixed`` (dwelling at a pick station) stay and cannot be pushed;
* cells marked ``clear`` (a human's escape cell) take no robot: the robots
  standing there plan first, as if pushed.

Robots are planned in decreasing priority. A robot tries its candidate cells
best first (``cands``: its cell and its neighbours, already sorted by
distance to its goal); entering a cell that is full asks one of the robots
still standing there, not yet planned, to leave: that robot inherits the
asker's turn and plans next, never back into the asker's cell. When it cannot
leave, the asker backtracks to its next candidate; a robot with no candidate
left stays. Each robot is planned once, so a step is linear in the fleet.

Bookkeeping per cell: ``resv`` robots planned to be there next tick (those
still planning included), ``pend`` robots standing there not planned yet.
A cell may take one more robot while ``resv + pend < cap``; the one
transient excess is the asker's while the robot it pushed plans.

:func:`plan_reference` is the algorithm as plain Python (recursive, as in the
paper); :func:`plan` is the same source compiled by numba, tested equal to
the reference. Both fill ``nxt`` (next cell of each robot).
"""

from __future__ import annotations

import types

import numpy as np

__all__ = ["plan", "plan_reference"]


def _visit(i, cur, goal, loaded, cands, cap, human_at, is_ent, room, head, link, nxt, resv, pend):
    ci = cur[i]
    for k in range(cands.shape[1]):
        v = cands[i, k]
        if v < 0 or human_at[v]:
            continue
        if v == ci:
            if resv[v] + pend[v] <= cap[v]:
                nxt[i] = v
                resv[v] += 1
                pend[v] -= 1
                return True
            continue  # the robot that pushed us holds our cell
        needs_room = is_ent[v] and not loaded[i] and goal[i] != v
        if needs_room and room[v] <= 0:
            continue
        # No head-on swap: nobody standing on v may be planned into our cell.
        j = head[v]
        swap = False
        while j >= 0:
            if nxt[j] == ci:
                swap = True
                break
            j = link[j]
        if swap:
            continue
        # Reserve v and leave our cell (tentatively, until the push succeeds).
        nxt[i] = v
        resv[v] += 1
        pend[ci] -= 1
        if needs_room:
            room[v] -= 1
        if resv[v] + pend[v] <= cap[v]:
            return True
        # v is full: priority inheritance to a robot standing there, unplanned.
        j = head[v]
        while j >= 0:
            if nxt[j] < 0 and _visit(
                j, cur, goal, loaded, cands, cap, human_at, is_ent, room, head, link, nxt,
                resv, pend,
            ):  # fmt: skip
                return True
            j = link[j]
        # Backtrack: nobody could make room.
        nxt[i] = -1
        resv[v] -= 1
        pend[ci] += 1
        if needs_room:
            room[v] += 1
    nxt[i] = ci
    resv[ci] += 1
    pend[ci] -= 1
    return False


def _plan(order, cur, goal, loaded, fixed, clear, cands, cap, human_at, is_ent, room, head, link,
          resv, pend):  # fmt: skip
    n = cur.shape[0]
    nxt = np.full(n, -1, dtype=np.int64)
    # Occupants of each cell as linked lists (head[cell] -> link[robot] -> ...).
    for i in range(n - 1, -1, -1):
        c = cur[i]
        link[i] = head[c]
        head[c] = i
        pend[c] += 1
    for i in range(n):
        if fixed[i]:
            c = cur[i]
            nxt[i] = c
            resv[c] += 1
            pend[c] -= 1
    # Cells to clear (a human's escape cell): full to everyone, occupants pushed out first.
    for k in range(clear.shape[0]):
        resv[clear[k]] += cap[clear[k]]
    for k in range(clear.shape[0]):
        j = head[clear[k]]
        while j >= 0:
            if nxt[j] < 0:
                _visit(j, cur, goal, loaded, cands, cap, human_at, is_ent, room, head, link, nxt,
                       resv, pend)  # fmt: skip
            j = link[j]
    for idx in range(n):
        i = order[idx]
        if nxt[i] < 0:
            _visit(i, cur, goal, loaded, cands, cap, human_at, is_ent, room, head, link, nxt,
                   resv, pend)  # fmt: skip
    # Clean the scratch arrays (sized by cells) for the next tick.
    for i in range(n):
        head[cur[i]] = -1
        resv[nxt[i]] = 0
        pend[cur[i]] = 0
    for k in range(clear.shape[0]):
        resv[clear[k]] = 0
    return nxt


def plan_reference(order, cur, goal, loaded, fixed, clear, cands, cap, human_at, is_ent, room,
                   head, link, resv, pend):  # fmt: skip
    """One PIBT step in plain Python (the reference; see the module docstring).

    Args:
        order: Robot ids in decreasing priority.
        cur: Cell of each robot.
        goal: Goal cell of each robot.
        loaded: Per robot: it carries an order (it may use any entrance slot).
        fixed: Per robot: it must stay (a pick station holds it).
        clear: Cells no robot may stay on or enter this tick (the robots
            there plan first and leave if they can).
        cands: ``(robots, 5)`` candidate cells, best first; ``-1`` pads.
        cap: Per cell: robots it holds.
        human_at: Per cell: a human stands there this tick.
        is_ent: Per cell: it is an entrance.
        room: Per cell: drop-off room to spare for robots that are not
            loaded (changed in place).
        head, link, resv, pend: Scratch arrays (cells, robots, cells, cells);
            ``head`` all -1 and ``resv``, ``pend`` all 0 on entry, and so on exit.

    Returns:
        The next cell of each robot.
    """
    return _plan(order, cur, goal, loaded, fixed, clear, cands, cap, human_at, is_ent, room, head,
                 link, resv, pend)  # fmt: skip


def _compile():
    """The compiled twin: the same code objects, jitted in a namespace of their own
    (so the reference above keeps calling the plain-Python ``_visit``)."""
    from numba import njit

    ns = dict(globals())  # __name__ included: numba's cache re-imports this module
    ns["_visit"] = njit(cache=True)(types.FunctionType(_visit.__code__, ns, "_visit"))
    return njit(cache=True)(types.FunctionType(_plan.__code__, ns, "_plan"))


try:
    plan = _compile()
except ImportError:  # pragma: no cover - numba is a core dependency
    plan = plan_reference
