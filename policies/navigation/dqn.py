"""The DQN navigator: seed 003's learned Q network drives the fleet.

Seed 003 (section III "Deep Q-Network" and "State representation") trains a
DQN to steer one robot on a hospital grid. :class:`DQNNavigator` loads a
:class:`~policies.learning.dqn.DQNAgent` file trained on
:class:`~whsim.envs.gridnav.GridNavEnv` with the egocentric ``"local"``
observation (:class:`whsim.envs.features.LocalObs`: a window of static
blocked squares, a window of dynamic obstacles, the goal offset) and moves
every active robot greedily on its Q-values. The observations of all
active robots are built in one numpy batch and go through the network in
one forward pass per tick, evaluated in numpy from the file's weights (no
torch call in the engine's hot path).

The file must carry an ``obs_schema`` of kind ``whsim.navigation.dqn`` with
``obs="local"``, the window, the goal scale, the actions and the feature
version; anything else is a :class:`~whsim.errors.ModelFileError`.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from policies.base import PolicyContext
from policies.navigation.sensor_q import (
    ACTIONS,
    MODEL_DIR,
    check_schema,
    choose_moves,
    model_path,
    random_free_moves,
    side_steps,
)
from whsim.envs import features
from whsim.errors import ModelFileError, PolicyParamError
from whsim.world import WorldView

__all__ = ["DEFAULT_MODEL", "SCHEMA_KIND", "DQNNavigator", "NumpyQNetwork"]

DEFAULT_MODEL = MODEL_DIR / "dqn-aisles.pt"
"""The shipped network: Double DQN on the aisles floor, ``"local"`` observation."""

SCHEMA_KIND = "whsim.navigation.dqn"
"""The ``kind`` of a DQN navigation model's ``obs_schema``."""


class NumpyQNetwork:
    """A :class:`~policies.learning.dqn.QNetwork`'s forward pass in numpy.

    Same maths as the torch module (ReLU MLP, optional dueling head
    ``V + A - mean(A)``), float32, for batched inference without torch calls.

    Args:
        state_dict: The network's ``state_dict()`` (torch tensors or arrays).
        dueling: The network has the dueling head.
    """

    def __init__(self, state_dict: dict[str, object], dueling: bool) -> None:
        def arr(key: str) -> np.ndarray:
            value = state_dict[key]
            return np.asarray(value.detach().cpu().numpy() if hasattr(value, "detach") else value)

        self.layers: list[tuple[np.ndarray, np.ndarray]] = []
        k = 0
        while f"body.{k}.weight" in state_dict:
            self.layers.append((arr(f"body.{k}.weight").T.copy(), arr(f"body.{k}.bias")))
            k += 2  # Linear, ReLU, Linear, ...
        self.dueling = bool(dueling)
        if self.dueling:
            self.value = (arr("value.weight").T.copy(), arr("value.bias"))
            self.advantage = (arr("advantage.weight").T.copy(), arr("advantage.bias"))
        else:
            self.head = (arr("head.weight").T.copy(), arr("head.bias"))

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Q-values ``(B, n_actions)`` of a ``(B, obs_dim)`` float32 batch."""
        z = x
        for w, b in self.layers:
            z = np.maximum(z @ w + b, 0.0)
        if not self.dueling:
            return z @ self.head[0] + self.head[1]
        adv = z @ self.advantage[0] + self.advantage[1]
        return z @ self.value[0] + self.value[1] + adv - adv.mean(axis=1, keepdims=True)


class DQNNavigator:
    """Greedy moves from a DQN trained on GridNav's local view (seed 003).

    Each robot whose goal is not its cell observes the ``k x k`` window
    around it (shelves, walls and the grid edge; humans and cells full of
    other robots) and its goal offset, and takes the network's greedy move;
    one batched forward pass per tick. Robots on their goal stay. As for
    ``sensor-q``, moves into an adjacent obstacle are masked
    (``mask_blocked``) and a robot blocked ``fleet.patience`` ticks in a row
    side-steps at random, so a day never deadlocks for good.

    Args:
        model: Path of a file saved by :meth:`DQNAgent.save` with a DQN
            navigation ``obs_schema``; empty means the shipped ``dqn-aisles.pt``.
        mask_blocked: Never choose a move into an adjacent obstacle.
        epsilon: Probability per robot and tick of a random free move.

    Raises:
        ModelFileError: The file is missing, corrupt or not a navigation DQN.
    """

    name: ClassVar[str] = "dqn"
    param_ranges: ClassVar[dict[str, tuple[float | None, float | None]]] = {"epsilon": (0, 1)}

    def __init__(self, model: str = "", mask_blocked: bool = True, epsilon: float = 0.0) -> None:
        if not 0.0 <= epsilon <= 1.0:
            raise PolicyParamError(f"navigator 'dqn': epsilon must be in [0, 1], got {epsilon}")
        from policies.learning.dqn import DQNAgent  # torch only when this navigator is used

        self.path = model_path(model, DEFAULT_MODEL)
        self.mask_blocked = bool(mask_blocked)
        self.epsilon = float(epsilon)
        agent = DQNAgent.load(self.path, n_actions=len(ACTIONS))
        self.schema = check_schema(
            self.path,
            agent.obs_schema,
            {
                "kind": SCHEMA_KIND,
                "obs": "local",
                "n_actions": len(ACTIONS),
                "actions": list(ACTIONS),
                "feature_version": features.FEATURE_VERSION,
            },
        )
        window, scale = self.schema.get("window"), self.schema.get("goal_scale")
        if not isinstance(window, int) or window < 1 or window % 2 == 0:
            raise ModelFileError(f"{self.path}: incompatible model: window {window!r} is not odd")
        if not isinstance(scale, int | float) or scale <= 0:
            raise ModelFileError(f"{self.path}: incompatible model: goal_scale {scale!r}")
        if agent.obs_dim != 2 * window * window + 2:
            raise ModelFileError(
                f"{self.path}: incompatible model: obs_dim {agent.obs_dim} does not match "
                f"window {window} (needs {2 * window * window + 2})"
            )
        self.window = window
        self.goal_scale = float(scale)
        self.net = NumpyQNetwork(agent.online.state_dict(), agent.config.dueling)
        self._local: features.LocalObs | None = None
        self._rng = np.random.default_rng(0)

    def reset(self, view: WorldView, rng: np.random.Generator, context: PolicyContext) -> None:
        """Build the floor's window tables and take the day's policy stream."""
        self._rng = rng
        if self._local is None or self._local.layout is not view.layout:
            self._local = features.LocalObs(view.layout, self.window, self.goal_scale)

    def q_values(self, view: WorldView, cells: np.ndarray, goals: np.ndarray) -> np.ndarray:
        """Q-values ``(B, 4)`` of robots on ``cells`` heading to ``goals`` (one batch)."""
        obstacles = features.obstacle_mask(
            view.layout, view.human_at, view.occupancy, view.cell_capacity
        )
        return self.net(self._obs(view)(obstacles, cells, goals))

    def _obs(self, view: WorldView) -> features.LocalObs:
        if self._local is None or self._local.layout is not view.layout:
            self._local = features.LocalObs(view.layout, self.window, self.goal_scale)
        return self._local

    def moves(self, view: WorldView, goals: np.ndarray) -> np.ndarray:
        """One action per robot: the network's greedy move, STAY on the goal."""
        cells = view.robot_cell
        acts = np.zeros(view.n_robots, dtype=np.int64)
        idx = np.flatnonzero(goals != cells)
        if not len(idx):
            return acts
        layout = view.layout
        obstacles = features.obstacle_mask(
            layout, view.human_at, view.occupancy, view.cell_capacity
        )
        here, there = cells[idx], goals[idx]
        q = self.net(self._obs(view)(obstacles, here, there))
        prox = features.proximity(layout, obstacles, here)
        acts[idx] = choose_moves(q, prox, self.mask_blocked)
        if self.epsilon > 0.0:
            explore = idx[self._rng.random(len(idx)) < self.epsilon]
            random_free_moves(view, explore, acts, obstacles, self._rng)
        side_steps(view, idx, acts, obstacles, self._rng)
        return acts
