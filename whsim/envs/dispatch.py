"""Dispatch: seed 000's super-agent moving the whole fleet through the SimPy day.

The env owns no world rules: each step advances a real
:class:`~whsim.engine.DayEngine` (``skip_idle=False``) by one tick with
``engine.run_until(t + 1)``. The engine's dispatcher and navigator are puppets:
the navigator plays the moves the agent chose, the dispatcher assigns orders by
:func:`policies.dispatch.superagent.puppet_assignment` (an empty robot whose
move ends on a waiting order's cell is assigned it, and the world picks it up
there). Arrivals, collisions, pickups and drop-offs are the engine's and the
world's, exactly as in ``whsim run``; the trained agent runs there as the
``ddqn-m1`` ... ``ddqn-m5`` dispatcher with the ``superagent`` navigator.
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from policies.dispatch.superagent import (
    JOINT_METHODS,
    METHODS,
    N_MOVES,
    decode_joint,
    encode_obs,
    obs_shape,
    puppet_assignment,
)
from whsim.engine import DayEngine
from whsim.scenario import Scenario, load_scenario
from whsim.world import NO_ORDER

__all__ = ["TRAIN_DAY_BASE", "DispatchEnv", "reward_terms"]

_NOTHING = np.zeros(0, dtype=np.int64)

TRAIN_DAY_BASE = 1_000_000
"""Training episodes draw day numbers from ``TRAIN_DAY_BASE + k``; days 1..N
(the scenario's report days) stay held out for evaluation."""


def reward_terms(
    method: str,
    layout: Any,
    cells: np.ndarray,
    loaded: np.ndarray,
    picked: int,
    dropped: int,
    fulfilled: np.ndarray,
    waiting_cells: np.ndarray,
    distance: str = "euclidean",
) -> float:
    """The seed's reward of one tick, computed on the state after it.

    Args:
        method: ``"m1"`` ... ``"m5"``.
        layout: The floor (coordinates, entrances).
        cells: Each robot's cell after the tick.
        loaded: Each robot carries an order after the tick.
        picked: Orders picked up this tick.
        dropped: Orders fulfilled this tick.
        fulfilled: Orders fulfilled by each robot so far this episode.
        waiting_cells: Cells holding a waiting order after the tick.
        distance: ``"euclidean"`` (the seed's ``||.||_2``) or ``"manhattan"``.

    Rewards (see :class:`DispatchEnv`): R1 for m1 and m4; R2 = R1 - 0.01
    (max O - min O) for m2; R3 for m3; R4 for m5.
    """
    coords = layout.coords
    if method == "m5":
        r = 20.0 * picked - 0.1
        r += 0.25 * int(np.count_nonzero(layout.is_entrance[cells]))
        if len(waiting_cells):
            empty = cells[~loaded]
            if len(empty):
                d = _dist(coords[empty][:, None, :], coords[waiting_cells][None, :, :], distance)
                r += float(np.sum(1.0 / np.maximum(d.min(axis=1), 1.0)))
        return r
    r = 1.0 * dropped + 1.0 * picked - 0.01
    if method == "m2":
        r -= 0.01 * float(fulfilled.max() - fulfilled.min())
    elif method == "m3":
        r += 0.05 * int(np.count_nonzero(layout.is_entrance[cells]))
        if np.count_nonzero(loaded):
            ents = coords[layout.entrances]
            d = _dist(coords[cells[loaded]][:, None, :], ents[None, :, :], distance).min(axis=1)
            r += float(np.sum(10.5 - d))
    return r


def _total(counts: np.ndarray) -> int:
    """``int(counts.sum())``; a small fleet's few counters add faster as Python ints."""
    return sum(counts.tolist()) if len(counts) <= 64 else int(counts.sum())


def _dist(a: np.ndarray, b: np.ndarray, kind: str) -> np.ndarray:
    diff = (a - b).astype(np.float64)
    if kind == "manhattan":
        return np.abs(diff).sum(axis=-1)
    return np.sqrt((diff**2).sum(axis=-1))


class _PuppetDispatcher:
    """Assigns orders for the moves the env set (see the module docstring)."""

    name: ClassVar[str] = "puppet"
    needs_every_tick: ClassVar[bool] = True

    def __init__(self) -> None:
        self.moves: np.ndarray | None = None

    def reset(self, view, rng, context) -> None:
        self.moves = np.zeros(view.n_robots, dtype=np.int64)

    def assign(self, view) -> np.ndarray:
        return puppet_assignment(view, self.moves)


class _PuppetNavigator:
    """Plays the moves the env set on its puppet dispatcher."""

    name: ClassVar[str] = "puppet"

    def __init__(self, dispatcher: _PuppetDispatcher) -> None:
        self.dispatcher = dispatcher

    def reset(self, view, rng, context) -> None:
        """Nothing to reset: the moves live on the puppet dispatcher."""

    def moves(self, view, goals) -> np.ndarray:
        return self.dispatcher.moves


class DispatchEnv(gym.Env[np.ndarray, Any]):
    """Seed 000's super-agent: one decision per tick moves every robot.

    **Action space.** Methods m1, m2, m3, m5 (split output):
    ``MultiDiscrete([5] * n_robots)``, robot ``i``'s move in
    :class:`~whsim.layout.Action` order (0 stay, 1 up, 2 down, 3 left,
    4 right). Method m4 (joint output): ``Discrete(5 ** n_robots)``, decoded by
    :func:`~policies.dispatch.superagent.decode_joint` (robot 0 the most
    significant base-5 digit: 0 = all stay, 24 = both right for two robots).

    **Observation.** ``obs="flat"``: ``Box(0, 1, ((n + 1) * cells + n,))``,
    each robot's one-hot cell, the loaded flags, the order map.
    ``obs="grid"``: ``Box(0, 1, (2n + 3, rows, cols))`` image for a CNN
    (:func:`~policies.dispatch.superagent.encode_obs`).

    **Rewards** (per env step = one tick; "a step" costs once per tick, not per robot):

    * R1 (m1, m4): +1 per order fulfilled, +1 per order picked up, -0.01.
    * R2 (m2): R1 - 0.01 (max_i O_i - min_i O_i), ``O_i`` the orders robot
      ``i`` fulfilled so far this episode (``|O1 - O2|`` for two robots).
    * R3 (m3): R1 + 0.05 per robot standing on an entrance + for each loaded
      robot ``10.5 - ||entrance - robot||`` (nearest entrance). The seed writes
      ``||.||_2``: Euclidean distance in squares by default
      (``distance="manhattan"`` for the L1 reading, where 10.5 is the replica
      grid's largest distance plus one half). Holding an order one square
      from the entrance pays 9.5 per tick, delivering it +1 once: the seed's
      "robots pick up an order and stagnate near the entrance".
    * R4 (m5, the pickup subtask): +20 per pickup, -0.1, +0.25 per robot on
      an entrance, and for each empty robot ``1 / max(1, ||order - robot||_2)``
      to its nearest waiting order when one waits. The episode terminates at
      the first pickup (the seed's "ends upon a robot becoming loaded").

    **Episodes.** A reset starts a fresh day at time 0 (``day`` fixed, or drawn
    from ``TRAIN_DAY_BASE + k`` with ``self.np_random``: the scenario's own
    days 1..N stay held out) and runs ``episode_steps`` ticks (truncation);
    m5 also terminates at a pickup. ``info``: ``fulfilled``, ``picked``,
    ``orders`` (fulfilled this episode), ``day``, ``time``.

    Args:
        scenario: A :class:`~whsim.scenario.Scenario`, a YAML path or a shipped name.
        method: ``"m1"`` ... ``"m5"``.
        episode_steps: Ticks per episode.
        obs: ``"flat"`` or ``"grid"``.
        day: Fixed day number, or None to draw one per reset.
        seed: Seeds ``self.np_random`` at the first reset when ``reset`` gets none.
        distance: Distance of R3 and R4: ``"euclidean"`` or ``"manhattan"``.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}

    def __init__(
        self,
        scenario: Scenario | str = "seed-replica",
        method: str = "m1",
        episode_steps: int = 1_000,
        obs: str = "flat",
        day: int | None = None,
        seed: int | None = None,
        distance: str = "euclidean",
    ) -> None:
        if method not in METHODS:
            raise ValueError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
        if distance not in ("euclidean", "manhattan"):
            raise ValueError(f"distance must be 'euclidean' or 'manhattan', got {distance!r}")
        if int(episode_steps) < 1:
            raise ValueError(f"episode_steps must be >= 1, got {episode_steps}")
        self.scenario = load_scenario(scenario) if not isinstance(scenario, Scenario) else scenario
        self.method = method
        self.episode_steps = int(episode_steps)
        self.obs_mode = obs
        self.fixed_day = day
        self.distance = distance
        self._seed = seed
        self.layout = self.scenario.build_layout()
        self.n_robots = int(self.scenario.fleet.robots)
        shape = obs_shape(self.layout, self.n_robots, obs)
        self.observation_space = spaces.Box(0.0, 1.0, shape, dtype=np.float32)
        if method in JOINT_METHODS:
            self.action_space = spaces.Discrete(N_MOVES**self.n_robots)
        else:
            self.action_space = spaces.MultiDiscrete([N_MOVES] * self.n_robots)
        self.engine: DayEngine | None = None
        self._puppet = _PuppetDispatcher()
        self._navigator = _PuppetNavigator(self._puppet)

    @property
    def obs_schema(self) -> dict[str, Any]:
        """What the observation encodes (recorded in model files)."""
        rows, cols = self.layout.shape
        return {
            "env": "whsim/Dispatch-v0",
            "obs": self.obs_mode,
            "shape": list(self.observation_space.shape),
            "scenario": self.scenario.name,
            "n_robots": self.n_robots,
            "n_cells": int(self.layout.n_cells),
            "rows": int(rows),
            "cols": int(cols),
            "method": self.method,
        }

    @property
    def world(self):
        """The live world of the current episode."""
        return self.engine.world

    def moves_of(self, action: Any) -> np.ndarray:
        """Per-robot moves of an action of this env's action space."""
        if self.method in JOINT_METHODS:
            return decode_joint(int(np.asarray(action).reshape(-1)[0]), self.n_robots)
        moves = np.asarray(action, dtype=np.int64).reshape(-1)
        if moves.shape != (self.n_robots,):
            raise ValueError(f"action must hold {self.n_robots} moves, got {action!r}")
        return moves

    def _observe(self) -> np.ndarray:
        return encode_obs(self.engine.world.view, self.obs_mode)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        if seed is None and self._seed is not None and self.engine is None:
            seed = self._seed
        super().reset(seed=seed)
        options = options or {}
        day = options.get("day", self.fixed_day)
        if day is None:
            day = TRAIN_DAY_BASE + int(self.np_random.integers(0, 1_000_000))
        self.day = int(day)
        self.engine = DayEngine(
            self.scenario, self.day, self._puppet, self._navigator, skip_idle=False
        )
        self.t = 0
        self._fulfilled0 = self.engine.world.fulfilled.copy()
        return self._observe(), self._info(0, 0)

    def _info(self, picked: int, dropped: int, orders: int | None = None) -> dict[str, Any]:
        return {
            "picked": picked,
            "fulfilled": dropped,
            "orders": _total(self.engine.world.fulfilled) if orders is None else orders,
            "day": self.day,
            "time": self.t,
        }

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self.engine is None:
            raise RuntimeError("call reset() before step()")
        world = self.engine.world
        self._puppet.moves = self.moves_of(action)
        picks0, drops0 = _total(world.pickups), _total(world.fulfilled)
        self.engine.run_until(self.t + 1)
        self.t += 1
        picked = _total(world.pickups) - picks0
        dropped = _total(world.fulfilled) - drops0
        view = world.view
        if self.method in ("m3", "m5"):
            loaded = view.robot_load != NO_ORDER
            waiting = np.flatnonzero(view.cell_order != NO_ORDER)
        else:  # R1 and R2 read neither
            loaded = waiting = _NOTHING
        reward = reward_terms(
            self.method,
            self.layout,
            view.robot_cell,
            loaded,
            picked,
            dropped,
            world.fulfilled,
            waiting,
            self.distance,
        )
        terminated = self.method == "m5" and picked > 0
        truncated = not terminated and (
            self.t >= self.episode_steps or self.t >= self.engine.horizon
        )
        info = self._info(picked, dropped, drops0 + dropped)
        return self._observe(), float(reward), terminated, truncated, info
