"""The ``park`` navigator: shortest-path, with idle robots sent to their dispatcher's park cell.

A dispatcher only assigns orders; an idle robot's goal is the world's rule
(stay, or return to an entrance). The learned ``ddqn`` dispatcher also picks a
park cell for an idle robot (near the day's hot cells); this navigator reads
that choice (:func:`policies.dispatch.ddqn.park_target_of`) and sends the idle
robot there, then moves every robot as :class:`ShortestPath` does. With any
other dispatcher it is plain shortest-path.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from policies.navigation.shortest_path import ShortestPath
from whsim.world import NO_ORDER, WorldView

__all__ = ["ParkNavigator"]


class ParkNavigator(ShortestPath):
    """Shortest-path; an idle robot heads for the park cell its ddqn dispatcher chose.

    Args:
        give_way: Idle robots step aside for blocked working robots.
    """

    name: ClassVar[str] = "park"

    def moves(self, view: WorldView, goals: np.ndarray) -> np.ndarray:
        """One action per robot toward ``goals`` (idle robots: their park cell)."""
        from policies.dispatch.ddqn import park_target_of

        park = park_target_of(view)
        if park is not None and len(park) == view.n_robots and park.max(initial=-1) >= 0:
            idle = (view.robot_load == NO_ORDER) & (view.robot_order == NO_ORDER) & (park >= 0)
            # An idle robot on an entrance that a loaded robot needs keeps the
            # world's goal (it vacates the entrance first).
            cells = view.robot_cell
            idle &= ~(view.layout.is_entrance[cells] & (goals != cells))
            if np.count_nonzero(idle):
                goals = goals.copy()
                goals[idle] = park[idle]
        return super().moves(view, goals)
