"""BitFlip: the bit-flipping task of the Hindsight Experience Replay paper.

Andrychowicz et al., 2017, section 3.1 (and seed 000's extensions). No
warehouse is involved, so the env stands alone.
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

__all__ = ["BitFlipEnv"]

ObsDict = dict[str, np.ndarray]


class BitFlipEnv(gym.Env[ObsDict, int]):
    """Flip bits of an ``n``-bit state until it equals a goal bit string.

    A goal-conditioned environment in the Gymnasium-Robotics ``GoalEnv``
    layout, so Stable-Baselines3's ``HerReplayBuffer`` can relabel it.

    **Action space.** ``Discrete(n)``: action ``i`` flips bit ``i``.

    **Observation.** ``Dict`` of three ``MultiBinary(n)`` arrays (``int8``):
    ``observation`` (the state ``s``), ``achieved_goal`` (also ``s``) and
    ``desired_goal`` (the goal ``g``).

    **Reward.** ``-[s != g]``: 0 when the state equals the goal after the
    flip, -1 otherwise. :meth:`compute_reward` gives the same value for any
    batch of ``(achieved_goal, desired_goal)`` pairs.

    **Start.** ``s`` and ``g`` are drawn uniformly at random per reset with
    ``s != g`` (from ``self.np_random``).

    **Episode end.** Terminated when ``s == g``; truncated after ``n`` steps
    (the HER paper's episode length).

    **Info.** ``is_success`` (``s == g``).

    Args:
        n: Number of bits (>= 1; the HER paper goes up to 50).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}

    def __init__(self, n: int = 10) -> None:
        if int(n) < 1:
            raise ValueError(f"n must be >= 1, got {n}")
        self.n = int(n)
        self.max_steps = self.n
        self.action_space = spaces.Discrete(self.n)
        bits = spaces.MultiBinary(self.n)
        self.observation_space = spaces.Dict(
            {"observation": bits, "achieved_goal": bits, "desired_goal": spaces.MultiBinary(self.n)}
        )
        self._state = np.zeros(self.n, dtype=np.int8)
        self._goal = np.ones(self.n, dtype=np.int8)
        self._steps = 0

    def _obs(self) -> ObsDict:
        return {
            "observation": self._state.copy(),
            "achieved_goal": self._state.copy(),
            "desired_goal": self._goal.copy(),
        }

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[ObsDict, dict[str, Any]]:
        """Draw a new start and goal (distinct)."""
        super().reset(seed=seed)
        rng = self.np_random
        self._state = rng.integers(0, 2, size=self.n).astype(np.int8)
        while True:
            self._goal = rng.integers(0, 2, size=self.n).astype(np.int8)
            if not np.array_equal(self._goal, self._state):
                break
        self._steps = 0
        return self._obs(), {"is_success": False}

    def step(self, action: int) -> tuple[ObsDict, float, bool, bool, dict[str, Any]]:
        """Flip bit ``action``."""
        if not self.action_space.contains(action):
            raise ValueError(f"invalid action {action!r} for {self.action_space}")
        self._state[int(action)] ^= 1
        self._steps += 1
        success = bool(np.array_equal(self._state, self._goal))
        info = {"is_success": success}
        reward = float(self.compute_reward(self._state, self._goal, info))
        truncated = not success and self._steps >= self.max_steps
        return self._obs(), reward, success, truncated, info

    def compute_reward(
        self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any
    ) -> np.ndarray:
        """Reward ``-[achieved != desired]`` over the last axis, vectorised.

        Args:
            achieved_goal: Shape ``(..., n)``.
            desired_goal: Shape ``(..., n)`` (broadcast against ``achieved_goal``).
            info: Ignored (a dict, or an array of dicts from a replay buffer).

        Returns:
            float32 array of shape ``(...)``: 0.0 where the goals match, -1.0 elsewhere.
        """
        a = np.asarray(achieved_goal)
        d = np.asarray(desired_goal)
        return -np.any(a != d, axis=-1).astype(np.float32)
