"""The sensor-state Q-table navigator: seed 001's learned policy drives the fleet.

Seed 001 (section III "Sensor-state based Q-learning" and its abstract's
"radar, lidar, and GPS") learns a Q table over a small sensor state instead
of over the robot's cell, so one table serves any start, any goal and any
floor. :class:`SensorQ` loads such a table (trained on
:class:`~whsim.envs.gridnav.GridNavEnv` by :mod:`policies.navigation.train`)
and, every tick, lets each robot with a goal take the table's greedy move in
its current sensor state, computed by :mod:`whsim.envs.features` exactly as
in training. Other robots count as obstacles for the proximity sensors.

Model files are :meth:`QLearner.save` ``.npz`` files whose ``schema`` names
the observation (``"sensor"`` or ``"sensor-gps"``), the actions, the distance
bins and the feature version; :func:`check_schema` refuses any other file
with a :class:`~whsim.errors.ModelFileError` naming the path.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from policies.base import PolicyContext
from policies.learning.tabular import DenseQTable, QLearner, SparseQTable
from whsim.envs import features
from whsim.errors import ModelFileError, PolicyParamError
from whsim.layout import Action
from whsim.world import WorldView

__all__ = [
    "ACTIONS",
    "DEFAULT_EPSILON",
    "DEFAULT_MODEL",
    "MODEL_DIR",
    "SCHEMA_KIND",
    "SensorQ",
    "check_schema",
    "choose_moves",
    "model_path",
    "random_free_moves",
    "side_steps",
]

MODEL_DIR = Path(__file__).with_name("models")
"""Where the shipped navigator files live (package data)."""

DEFAULT_MODEL = MODEL_DIR / "sensor-q-aisles.npz"
"""The shipped table: sensor-gps Q-learning on the aisles floor."""

DEFAULT_EPSILON = 0.1
"""Default share of random free moves of :class:`SensorQ` (see its docs)."""

SCHEMA_KIND = "whsim.navigation.sensor-q"
"""The ``kind`` of a sensor-q model schema."""

ACTIONS = ("up", "down", "left", "right")
"""The table's actions 0..3 (GridNav without STAY), in :data:`features.MOVES` order."""

_STAY = int(Action.STAY)
_MOVE_ACTIONS = np.array([int(m) for m in features.MOVES], dtype=np.int64)
_N_STATES = {"sensor": features.N_SENSOR_STATES, "sensor-gps": features.N_GPS_STATES}


def model_path(model: str, default: Path) -> Path:
    """The file a ``model=`` parameter names: ``default`` (shipped) when empty."""
    return default if not model else Path(model).expanduser()


def check_schema(path: Path, schema: Any, want: Mapping[str, Any]) -> dict[str, Any]:
    """Check a model's schema against the fields a navigator needs.

    Args:
        path: The model file (named in the error).
        schema: The schema stored in the file.
        want: Field -> required value; a tuple of values means "one of".

    Returns:
        The schema as a dict.

    Raises:
        ModelFileError: No schema, or a field is missing or has another value.
    """
    if not isinstance(schema, Mapping):
        raise ModelFileError(
            f"{path}: the file has no navigation schema (got {schema!r}); "
            "train it with `python -m policies.navigation.train`"
        )
    for key, value in want.items():
        allowed = value if isinstance(value, tuple) else (value,)
        got = schema.get(key)
        if got not in allowed:
            shown = " or ".join(repr(v) for v in allowed)
            raise ModelFileError(
                f"{path}: incompatible model: schema field {key!r} is {got!r}, "
                f"this navigator needs {shown}; retrain it with "
                "`python -m policies.navigation.train`"
            )
    return dict(schema)


def choose_moves(q: np.ndarray, prox: np.ndarray, mask_blocked: bool) -> np.ndarray:
    """Greedy :class:`~whsim.layout.Action` per row of Q-values over (up, down, left, right).

    With ``mask_blocked`` a move whose proximity sensor reads 0 (an obstacle
    right there: the world would refuse it) is never chosen; a robot whose
    four moves all read 0 stays. Ties go to the lowest action index.
    """
    q = np.array(q, dtype=np.float64, copy=True)
    if mask_blocked:
        blocked = prox == 0
        q[blocked] = -np.inf
        best = np.argmax(q, axis=1)
        return np.where(blocked.all(axis=1), _STAY, _MOVE_ACTIONS[best])
    return _MOVE_ACTIONS[np.argmax(q, axis=1)]


def side_steps(
    view: WorldView,
    idx: np.ndarray,
    acts: np.ndarray,
    obstacles: np.ndarray,
    rng: np.random.Generator,
) -> None:
    """The fleet's patience rule: a robot blocked ``patience`` ticks in a row side-steps.

    Robots in ``idx`` whose ``blocked_streak`` reached the world's patience
    take a uniformly random move into a free neighbour (as
    :class:`~policies.navigation.shortest_path.ShortestPath` does), which
    breaks head-on deadlocks between robots whose learned moves face each
    other. ``acts`` is changed in place.
    """
    if not len(idx) or not np.count_nonzero(view.blocked_streak):
        return
    stuck = idx[view.blocked_streak[idx] >= view.patience]
    random_free_moves(view, stuck, acts, obstacles, rng)


class SensorQ:
    """Moves from a sensor-state Q table (seed 001) trained on GridNav.

    Each robot whose goal is not its cell reads its sensor state (radar
    distance bin, four proximity sensors that see shelves, walls, humans and
    cells full of other robots, and with ``"sensor-gps"`` tables the goal's
    compass direction; :mod:`whsim.envs.features`) and takes the greedy
    action of the table. Robots on their goal stay. Three fleet rules sit on
    top of the table, all documented: moves into an adjacent obstacle are
    masked (``mask_blocked``); with probability ``epsilon`` a robot takes a
    random free move instead (breaks cycles of the aliased state, see
    below); and a robot blocked ``fleet.patience`` ticks in a row
    side-steps at random (the same patience rule as ``shortest-path``), so
    two robots whose learned moves face each other cannot deadlock for the
    rest of the day.

    Args:
        model: Path of a ``.npz`` table saved by :meth:`QLearner.save` with a
            sensor-q schema; empty means the shipped ``sensor-q-aisles.npz``.
        mask_blocked: Never choose a move whose proximity sensor reads 0.
        epsilon: Probability per robot and tick of a random free move instead
            of the greedy one; 0 = pure greedy. The sensor state is aliased
            (many cells share it), and a deterministic memoryless policy on an
            aliased state can cycle for ever between two cells (e.g. goal to
            the west behind a shelf end: "W, left blocked" says down, the cell
            below reads "NW, left blocked" and says up). A little randomness
            breaks such cycles (a stochastic memoryless policy; Singh, Jaakkola
            & Jordan 1994); the default 0.1 is what the training record's
            ``eval_epsilon`` measures.

    Raises:
        ModelFileError: The file is missing, corrupt or not a sensor-q table.
    """

    name: ClassVar[str] = "sensor-q"
    param_ranges: ClassVar[dict[str, tuple[float | None, float | None]]] = {"epsilon": (0, 1)}

    def __init__(
        self, model: str = "", mask_blocked: bool = True, epsilon: float = DEFAULT_EPSILON
    ) -> None:
        if not 0.0 <= epsilon <= 1.0:
            raise PolicyParamError(
                f"navigator 'sensor-q': epsilon must be in [0, 1], got {epsilon}"
            )
        self.path = model_path(model, DEFAULT_MODEL)
        self.mask_blocked = bool(mask_blocked)
        self.epsilon = float(epsilon)
        learner = QLearner.load(self.path)
        self.schema = check_schema(
            self.path,
            learner.schema,
            {
                "kind": SCHEMA_KIND,
                "obs": ("sensor", "sensor-gps"),
                "n_actions": len(ACTIONS),
                "actions": list(ACTIONS),
                "feature_version": features.FEATURE_VERSION,
            },
        )
        bins = self.schema.get("distance_bins")
        if (
            not isinstance(bins, list)
            or len(bins) != 4
            or not all(isinstance(b, int) for b in bins)
            or any(b >= a for b, a in itertools.pairwise(bins))
        ):
            raise ModelFileError(
                f"{self.path}: incompatible model: distance_bins must be 4 increasing "
                f"integers, got {bins!r}"
            )
        if learner.n_actions != len(ACTIONS):
            raise ModelFileError(
                f"{self.path}: the table has {learner.n_actions} actions, the schema 4"
            )
        self.obs: str = self.schema["obs"]
        self.distance_bins = tuple(bins)
        self.q = _dense_values(learner, _N_STATES[self.obs], self.path)
        self._rng = np.random.default_rng(0)

    def reset(self, view: WorldView, rng: np.random.Generator, context: PolicyContext) -> None:
        """Take the day's policy stream (side-steps and ``epsilon`` moves)."""
        self._rng = rng

    def states(self, view: WorldView, cells: np.ndarray, goals: np.ndarray) -> np.ndarray:
        """Sensor tuples ``(B, 5)`` or ``(B, 6)`` (with direction) of robots on ``cells``."""
        obstacles = features.obstacle_mask(
            view.layout, view.human_at, view.occupancy, view.cell_capacity
        )
        return self._tuples(view, obstacles, cells, goals)

    def _tuples(
        self, view: WorldView, obstacles: np.ndarray, cells: np.ndarray, goals: np.ndarray
    ) -> np.ndarray:
        t = features.sensor_tuples(view.layout, obstacles, cells, goals, self.distance_bins)
        if self.obs == "sensor-gps":
            t = np.concatenate([t, features.direction(view.layout, cells, goals)[:, None]], axis=1)
        return t

    def moves(self, view: WorldView, goals: np.ndarray) -> np.ndarray:
        """One action per robot: the table's greedy move, STAY on the goal."""
        cells = view.robot_cell
        acts = np.zeros(view.n_robots, dtype=np.int64)
        idx = np.flatnonzero(goals != cells)
        if not len(idx):
            return acts
        layout = view.layout
        obstacles = features.obstacle_mask(
            layout, view.human_at, view.occupancy, view.cell_capacity
        )
        t = self._tuples(view, obstacles, cells[idx], goals[idx])
        index = features.encode_gps(t) if self.obs == "sensor-gps" else features.encode_sensors(t)
        acts[idx] = choose_moves(self.q[np.atleast_1d(index)], t[:, 1:5], self.mask_blocked)
        if self.epsilon > 0.0:
            explore = idx[self._rng.random(len(idx)) < self.epsilon]
            random_free_moves(view, explore, acts, obstacles, self._rng)
        side_steps(view, idx, acts, obstacles, self._rng)
        return acts


def random_free_moves(
    view: WorldView,
    robots: np.ndarray,
    acts: np.ndarray,
    obstacles: np.ndarray,
    rng: np.random.Generator,
) -> None:
    nb = view.layout.neighbors
    for robot in robots.tolist():
        options = [int(a) for a in _MOVE_ACTIONS if not obstacles[nb[view.robot_cell[robot], a]]]
        if options:
            acts[robot] = options[int(rng.integers(len(options)))]


def _dense_values(learner: QLearner, n_states: int, path: Path) -> np.ndarray:
    """The greedy values as a dense ``(n_states, 4)`` array (unseen states read ``init``)."""
    tables = learner.tables if learner.double == "two-table" else (learner.table,)
    out = np.zeros((n_states, learner.n_actions), dtype=np.float64)
    for table in tables:
        if isinstance(table, DenseQTable):
            if table.n_states != n_states:
                raise ModelFileError(
                    f"{path}: the table has {table.n_states} states, the schema {n_states}"
                )
            out += table.as_array()
        elif isinstance(table, SparseQTable):
            dense = np.full((n_states, learner.n_actions), table.init, dtype=np.float64)
            for state in table.states():
                if not isinstance(state, int) or not 0 <= state < n_states:
                    raise ModelFileError(
                        f"{path}: state {state!r} is outside 0..{n_states - 1} of the schema"
                    )
                dense[state] = table.values(state)
            out += dense
        else:  # pragma: no cover - QLearner.load builds only these two
            raise ModelFileError(f"{path}: unsupported table {type(table).__name__}")
    return out
