"""A random dispatcher: a floor for comparisons."""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from policies.base import PolicyContext
from whsim.world import NO_ORDER, WorldView

__all__ = ["RandomDispatcher"]


class RandomDispatcher:
    """Each free robot takes a uniformly random waiting order and keeps it.

    A robot keeps its order until it picks it up (no reassignment); robots
    without an order, in id order, draw one among the waiting orders that no
    robot has. Draws come from the policy's own stream, and none are made
    while nothing waits, so idle skipping does not change the results.
    """

    name: ClassVar[str] = "random"
    needs_every_tick: ClassVar[bool] = False

    def __init__(self) -> None:
        self._rng = np.random.default_rng(0)

    def reset(self, view: WorldView, rng: np.random.Generator, context: PolicyContext) -> None:
        """Take the day's policy stream."""
        self._rng = rng

    def assign(self, view: WorldView) -> np.ndarray:
        """Keep current assignments; give free robots random unassigned orders."""
        out = np.array(view.robot_order, dtype=np.int64)
        free = np.flatnonzero((out == NO_ORDER) & (view.robot_load == NO_ORDER) & view.available)
        if len(free) == 0 or view.n_waiting == 0:
            return out
        pool = np.setdiff1d(view.waiting_orders(), out[out != NO_ORDER])
        for robot in free:
            if len(pool) == 0:
                break
            k = int(self._rng.integers(len(pool)))
            out[robot] = pool[k]
            pool = np.delete(pool, k)
        return out
