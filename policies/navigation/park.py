"""The ``park`` navigator: shortest-path, with idle robots sent to their dispatcher's park cell.

A dispatcher only assigns orders; an idle robot's goal is the world's rule
(stay, or return to an entrance). The learned ``ddqn`` dispatcher also picks a
park cell for an idle robot (near the day's hot cells); this navigator reads
that choice (the ``park_target`` of :func:`policies.dispatch.ddqn.paired_dispatcher`)
and sends the idle robot there, then moves every robot as :class:`ShortestPath`
does. With any other dispatcher it is plain shortest-path.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from policies.base import PolicyContext
from policies.navigation.shortest_path import ShortestPath
from whsim.world import NO_ORDER, WorldView

__all__ = ["ParkNavigator"]


def park_goals(goals, park, robot_load, robot_order, robot_cell, is_entrance, out):
    """Each robot's goal, an idle one's park cell instead where it has one.

    Writes ``out`` and returns whether any goal changed. An idle robot on an
    entrance whose world goal lies elsewhere (a loaded robot needs the
    entrance) keeps that goal: it vacates the entrance first.
    """
    changed = False
    for i in range(goals.shape[0]):
        g = goals[i]
        p = park[i]
        c = robot_cell[i]
        if (
            p >= 0
            and robot_load[i] == NO_ORDER
            and robot_order[i] == NO_ORDER
            and not (is_entrance[c] and g != c)
        ):
            g = p
            changed = True
        out[i] = g
    return changed


try:  # compiled: it runs every tick of a ddqn day
    from numba import njit

    park_goals = njit(cache=True)(park_goals)
except ImportError:  # pragma: no cover - numba is a core dependency
    pass


class ParkNavigator(ShortestPath):
    """Shortest-path; an idle robot heads for the park cell its ddqn dispatcher chose.

    Args:
        give_way: Idle robots step aside for blocked working robots.
    """

    name: ClassVar[str] = "park"

    def reset(self, view: WorldView, rng: np.random.Generator, context: PolicyContext) -> None:
        """Start a day (the paired dispatcher is looked up on the first tick)."""
        super().reset(view, rng, context)
        self._paired: tuple | None = None

    def moves(self, view: WorldView, goals: np.ndarray) -> np.ndarray:
        """One action per robot toward ``goals`` (idle robots: their park cell)."""
        paired = getattr(self, "_paired", None)
        if paired is None or paired[0] is not view:
            from policies.dispatch.ddqn import paired_dispatcher

            paired = self._paired = (view, paired_dispatcher(view))
        dispatcher = paired[1]
        if dispatcher is not None:
            park = dispatcher.park_target  # replaced at the dispatcher's reset
            if len(park) == view.n_robots:
                out = np.empty_like(goals)
                layout = view.layout
                if park_goals(
                    goals, park, view.robot_load, view.robot_order, view.robot_cell,
                    layout.is_entrance, out,
                ):  # fmt: skip
                    goals = out
        return super().moves(view, goals)
