"""Observation features shared by GridNav and the learned fleet navigators.

One implementation of every feature a learned navigator sees, so that a
table or network trained on :class:`~whsim.envs.gridnav.GridNavEnv` reads the
same numbers when it drives robots in the SimPy engine
(:mod:`policies.navigation.sensor_q`, :mod:`policies.navigation.dqn`).

Every function works on a :class:`~whsim.layout.Layout` plus an **obstacle
mask**: a boolean array over the cells, padded with one trailing ``True``
(:func:`obstacle_mask`), so that the ``-1`` of ``layout.neighbors`` (a move
off the free cells: a shelf, a wall, the grid boundary) reads "blocked".
Dynamic obstacles are humans and, in a fleet, cells whose robot count is at
their capacity (other robots; an entrance with room is no obstacle). All
functions are vectorised over a batch of robots (``cells``, ``goals``).

Feature sets (:data:`FEATURE_VERSION` names their definition; model files
record it and navigators refuse a file of another version):

* ``"sensor"`` (seed 001, section III "State Space"): the tuple
  ``(distance_bin, up, down, left, right)``, 5 x 3^4 = 405 states. The
  distance bin is the radar: the Manhattan distance to the goal cut at
  four edges, no direction. Each proximity sensor (lidar) reads 0 when the
  adjacent cell in its direction is an obstacle, 1 when the obstacle is one
  free cell away, 2 when it is two or more cells away.
* ``"sensor-gps"``: the same tuple plus the goal's compass direction
  (seed 001's abstract: "radar, lidar, and GPS"), the sign of the row
  difference times the sign of the column difference: 8 directions, so
  5 x 81 x 8 = 3240 states. Direction codes (:data:`DIRECTIONS`): 0 N,
  1 NE, 2 E, 3 SE, 4 S, 5 SW, 6 W, 7 NW; the goal cell itself (never acted
  on: the episode ends there, a fleet robot stays) reads 0.
* ``"local"`` (for DQN, seed 003 section III "State representation", here
  egocentric so one network serves any robot on any floor): a float32
  vector of ``2 * k * k + 2`` values, ``k`` odd (default 7). The first
  ``k * k`` are the **static** plane of the ``k x k`` window centred on the
  robot (row-major, top-left first): 1 where the square is a shelf, a wall
  or off the grid, else 0. The next ``k * k`` are the **dynamic** plane:
  1 where a free square holds an obstacle (human, or a cell full of other
  robots), the robot's own square always 0. The last two are the goal
  offset ``(goal_row - row, goal_col - col) / goal_scale`` clipped to
  ``[-1, 1]`` (default scale 16 squares).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from whsim.layout import Action, Layout

__all__ = [
    "DEFAULT_DISTANCE_BINS",
    "DEFAULT_GOAL_SCALE",
    "DEFAULT_WINDOW",
    "DIRECTIONS",
    "FEATURE_VERSION",
    "N_DIRECTIONS",
    "N_GPS_STATES",
    "N_PROXIMITY",
    "N_SENSOR_STATES",
    "LocalObs",
    "SensorReader",
    "decode_gps",
    "decode_sensors",
    "direction",
    "distance_bin",
    "encode_gps",
    "encode_sensors",
    "gps_index",
    "obstacle_mask",
    "proximity",
    "sensor_index",
]

FEATURE_VERSION = 1
"""Version of the feature definitions above; saved in model schemas."""

DEFAULT_DISTANCE_BINS: tuple[int, ...] = (2, 4, 7, 11)
"""Edges of the 5 distance-to-goal bins: bin ``k`` holds ``edges[k-1] <= d < edges[k]``,
so ``d`` in 0-1, 2-3, 4-6, 7-10 and 11+ (Manhattan distance, a radar's reading
without direction). Seed 001 names 5 bins but not their edges; these are ours."""

N_PROXIMITY = 3
"""Values of one proximity sensor: 0 (obstacle adjacent), 1 (one free cell), 2."""

N_SENSOR_STATES = 5 * N_PROXIMITY**4
"""Seed 001's sensor states: 5 distance bins x 3^4 proximity values = 405."""

N_DIRECTIONS = 8
"""Compass directions of the GPS feature."""

N_GPS_STATES = N_SENSOR_STATES * N_DIRECTIONS
"""Sensor states times goal directions: 405 x 8 = 3240."""

DIRECTIONS = ("N", "NE", "E", "SE", "S", "SW", "W", "NW")
"""Names of the direction codes 0..7 (north is up, row index decreasing)."""

DEFAULT_WINDOW = 7
"""Side of the egocentric window of the ``"local"`` observation."""

DEFAULT_GOAL_SCALE = 16.0
"""Squares that map the goal offset to 1.0 in the ``"local"`` observation."""

MOVES = (Action.UP, Action.DOWN, Action.LEFT, Action.RIGHT)
"""The four moves, in the order of the proximity sensors (up, down, left, right)."""

_RADIX = np.array([N_PROXIMITY**4, N_PROXIMITY**3, N_PROXIMITY**2, N_PROXIMITY, 1])
_MOVE_COLS = np.array([int(m) for m in MOVES], dtype=np.int64)
# (sign(dr) + 1, sign(dc) + 1) -> direction code; the centre (goal cell) reads 0.
_DIR_CODE = np.array([[7, 0, 1], [6, 0, 2], [5, 4, 3]], dtype=np.int64)


def obstacle_mask(
    layout: Layout,
    human_at: np.ndarray | None = None,
    occupancy: np.ndarray | None = None,
    capacity: np.ndarray | None = None,
) -> np.ndarray:
    """Per-cell obstacles, padded with a trailing ``True`` for "no cell" (index -1).

    Args:
        layout: The floor.
        human_at: Boolean per cell (a :class:`~whsim.world.WorldView`'s
            ``human_at``, which already has one trailing pad entry, is accepted).
        occupancy: Robots per cell; with ``capacity``, a cell whose count
            reaches its capacity is an obstacle (other robots in a fleet).
        capacity: Robots a cell holds.

    Returns:
        Boolean array of length ``layout.n_cells + 1``; the last entry is True.
    """
    n = layout.n_cells
    mask = np.zeros(n + 1, dtype=bool)
    mask[n] = True
    if human_at is not None:
        mask[:n] |= np.asarray(human_at, dtype=bool)[:n]
    if occupancy is not None and capacity is not None:
        mask[:n] |= np.asarray(occupancy)[:n] >= np.asarray(capacity)[:n]
    return mask


def proximity(layout: Layout, obstacles: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """Proximity readings ``(up, down, left, right)`` of robots on ``cells``.

    Seed 001, section III: 0 when the adjacent square is an obstacle (shelf,
    wall, boundary or a dynamic obstacle in ``obstacles``), 1 when the
    obstacle is one free cell away, 2 when two or more free cells lie ahead.

    Args:
        layout: The floor.
        obstacles: Padded mask from :func:`obstacle_mask`.
        cells: Robot cells, shape ``(B,)`` (or a scalar).

    Returns:
        ``int64`` array of shape ``(B, 4)``.
    """
    cells = np.atleast_1d(np.asarray(cells, dtype=np.int64))
    nb = layout.neighbors
    c1 = nb[cells[:, None], _MOVE_COLS[None, :]]  # (B, 4), -1 = none
    blocked1 = obstacles[c1]
    c2 = np.where(c1 >= 0, nb[np.maximum(c1, 0), _MOVE_COLS[None, :]], -1)
    blocked2 = obstacles[c2]
    return np.where(blocked1, 0, np.where(blocked2, 1, 2)).astype(np.int64)


def manhattan(layout: Layout, cells: np.ndarray, goals: np.ndarray) -> np.ndarray:
    """Manhattan distance between ``cells[i]`` and ``goals[i]`` (the radar's range)."""
    c = layout.coords
    return np.abs(c[np.asarray(cells)] - c[np.asarray(goals)]).sum(axis=-1)


def distance_bin(
    layout: Layout,
    cells: np.ndarray,
    goals: np.ndarray,
    bins: Sequence[int] = DEFAULT_DISTANCE_BINS,
) -> np.ndarray:
    """The radar's distance bin 0..4 of each robot (see :data:`DEFAULT_DISTANCE_BINS`)."""
    d = manhattan(layout, cells, goals)
    return np.searchsorted(np.asarray(bins, dtype=np.int64), d, side="right").astype(np.int64)


def direction(layout: Layout, cells: np.ndarray, goals: np.ndarray) -> np.ndarray:
    """The GPS compass direction 0..7 from each cell to its goal (:data:`DIRECTIONS`)."""
    c = layout.coords
    diff = c[np.atleast_1d(np.asarray(goals))] - c[np.atleast_1d(np.asarray(cells))]
    s = np.sign(diff) + 1
    return _DIR_CODE[s[:, 0], s[:, 1]]


def encode_sensors(sensors: Sequence[int] | np.ndarray) -> int | np.ndarray:
    """Index of sensor tuples ``(distance_bin, up, down, left, right)`` in ``0..404``.

    Mixed radix, distance bin most significant: ``bin * 81 + up * 27 + down * 9
    + left * 3 + right``. A ``(B, 5)`` array gives ``B`` indices.
    """
    arr = np.asarray(sensors, dtype=np.int64)
    if arr.ndim == 1:
        return int(np.dot(arr, _RADIX))
    return arr @ _RADIX


def decode_sensors(index: int) -> tuple[int, int, int, int, int]:
    """The sensor tuple ``(distance_bin, up, down, left, right)`` of an index."""
    if not 0 <= index < N_SENSOR_STATES:
        raise ValueError(f"sensor index must be in 0..{N_SENSOR_STATES - 1}, got {index}")
    bin_, rest = divmod(int(index), N_PROXIMITY**4)
    up, rest = divmod(rest, N_PROXIMITY**3)
    down, rest = divmod(rest, N_PROXIMITY**2)
    left, right = divmod(rest, N_PROXIMITY)
    return bin_, up, down, left, right


def encode_gps(sensors: Sequence[int] | np.ndarray) -> int | np.ndarray:
    """Index of ``(distance_bin, up, down, left, right, direction)`` in ``0..3239``.

    ``encode_sensors(first five) * 8 + direction``; :func:`decode_gps` inverts it.
    """
    arr = np.asarray(sensors, dtype=np.int64)
    if arr.ndim == 1:
        return int(np.dot(arr[:5], _RADIX)) * N_DIRECTIONS + int(arr[5])
    return (arr[:, :5] @ _RADIX) * N_DIRECTIONS + arr[:, 5]


def decode_gps(index: int) -> tuple[int, int, int, int, int, int]:
    """The tuple ``(distance_bin, up, down, left, right, direction)`` of a GPS index."""
    if not 0 <= index < N_GPS_STATES:
        raise ValueError(f"sensor-gps index must be in 0..{N_GPS_STATES - 1}, got {index}")
    sensor, dir_ = divmod(int(index), N_DIRECTIONS)
    return (*decode_sensors(sensor), dir_)


def sensor_tuples(
    layout: Layout,
    obstacles: np.ndarray,
    cells: np.ndarray,
    goals: np.ndarray,
    bins: Sequence[int] = DEFAULT_DISTANCE_BINS,
) -> np.ndarray:
    """Seed 001's sensor tuples, shape ``(B, 5)``: distance bin, then up/down/left/right."""
    cells = np.atleast_1d(np.asarray(cells, dtype=np.int64))
    goals = np.atleast_1d(np.asarray(goals, dtype=np.int64))
    out = np.empty((len(cells), 5), dtype=np.int64)
    out[:, 0] = distance_bin(layout, cells, goals, bins)
    out[:, 1:] = proximity(layout, obstacles, cells)
    return out


def sensor_index(
    layout: Layout,
    obstacles: np.ndarray,
    cells: np.ndarray,
    goals: np.ndarray,
    bins: Sequence[int] = DEFAULT_DISTANCE_BINS,
) -> np.ndarray:
    """Seed 001's 405-state index of each robot, shape ``(B,)``."""
    return sensor_tuples(layout, obstacles, cells, goals, bins) @ _RADIX


def gps_index(
    layout: Layout,
    obstacles: np.ndarray,
    cells: np.ndarray,
    goals: np.ndarray,
    bins: Sequence[int] = DEFAULT_DISTANCE_BINS,
) -> np.ndarray:
    """The 3240-state ``"sensor-gps"`` index of each robot, shape ``(B,)``."""
    s = sensor_index(layout, obstacles, cells, goals, bins)
    return s * N_DIRECTIONS + direction(layout, cells, goals)


class SensorReader:
    """Seed 001's sensors for one robot at a time, on Python lists (the env's hot path).

    :func:`sensor_tuples` is the batch form the fleet navigators use; for a
    single robot numpy's per-call overhead dominates, so GridNav reads its one
    robot's sensors here. Both give the same tuples (tested over every cell).

    Args:
        layout: The floor.
        bins: The four distance-bin edges.
    """

    def __init__(self, layout: Layout, bins: Sequence[int] = DEFAULT_DISTANCE_BINS) -> None:
        self._nb = layout.neighbors[:, [int(m) for m in MOVES]].tolist()
        self._rc = layout.coords.tolist()
        self._bins = [int(b) for b in bins]

    def proximity(self, obstacles: np.ndarray, cell: int) -> tuple[int, int, int, int]:
        """Readings ``(up, down, left, right)`` of a robot on ``cell`` (see :func:`proximity`)."""
        nb = self._nb
        out = []
        for k, first in enumerate(nb[cell]):
            if first < 0 or obstacles[first]:
                out.append(0)
                continue
            second = nb[first][k]
            out.append(1 if second < 0 or obstacles[second] else 2)
        return out[0], out[1], out[2], out[3]

    def distance_bin(self, cell: int, goal: int) -> int:
        """The radar's bin 0..4 (see :func:`distance_bin`)."""
        (r1, c1), (r2, c2) = self._rc[cell], self._rc[goal]
        d = abs(r1 - r2) + abs(c1 - c2)
        return sum(1 for edge in self._bins if d >= edge)

    def sensors(self, obstacles: np.ndarray, cell: int, goal: int) -> tuple[int, ...]:
        """The tuple ``(distance_bin, up, down, left, right)``."""
        return (self.distance_bin(cell, goal), *self.proximity(obstacles, cell))


class LocalObs:
    """The ``"local"`` observation of a floor (module docs): window planes + goal offset.

    The window's cell ids are precomputed once per floor (``(n_cells, k*k)``),
    so a batch of observations is two fancy-indexing lookups.

    Args:
        layout: The floor.
        window: Odd side ``k`` of the egocentric window.
        goal_scale: Squares that map the goal offset to 1.0 (then clipped).
    """

    def __init__(
        self, layout: Layout, window: int = DEFAULT_WINDOW, goal_scale: float = DEFAULT_GOAL_SCALE
    ) -> None:
        if window < 1 or window % 2 == 0:
            raise ValueError(f"window must be an odd number >= 1, got {window}")
        if goal_scale <= 0:
            raise ValueError(f"goal_scale must be > 0, got {goal_scale}")
        self.layout = layout
        self.window = int(window)
        self.goal_scale = float(goal_scale)
        self.dim = 2 * self.window * self.window + 2
        h = self.window // 2
        rows, cols = layout.shape
        off = np.arange(-h, h + 1)
        r, c = np.broadcast_arrays(
            layout.coords[:, 0, None, None] + off[None, :, None],
            layout.coords[:, 1, None, None] + off[None, None, :],
        )
        inside = (r >= 0) & (r < rows) & (c >= 0) & (c < cols)
        ids = np.full(r.shape, -1, dtype=np.int64)
        ids[inside] = layout.cell_grid[r[inside], c[inside]]
        self.ids = ids.reshape(layout.n_cells, -1)  # -1 = shelf, wall or off the grid
        self.static = (self.ids < 0).astype(np.float32)
        self._centre = (self.window * self.window) // 2

    def schema(self) -> dict[str, object]:
        """The observation's description, as model files record it."""
        return {
            "obs": "local",
            "window": self.window,
            "goal_scale": self.goal_scale,
            "obs_dim": self.dim,
            "feature_version": FEATURE_VERSION,
        }

    def __call__(self, obstacles: np.ndarray, cells: np.ndarray, goals: np.ndarray) -> np.ndarray:
        """Observations of robots on ``cells`` heading to ``goals``: ``(B, dim)`` float32.

        Args:
            obstacles: Padded mask from :func:`obstacle_mask` (dynamic obstacles).
            cells: Robot cells, shape ``(B,)``.
            goals: Goal cells, shape ``(B,)``.
        """
        cells = np.atleast_1d(np.asarray(cells, dtype=np.int64))
        goals = np.atleast_1d(np.asarray(goals, dtype=np.int64))
        kk = self.window * self.window
        out = np.empty((len(cells), self.dim), dtype=np.float32)
        ids = self.ids[cells]
        out[:, :kk] = self.static[cells]
        dyn = obstacles[ids] & (ids >= 0)
        dyn[:, self._centre] = False
        out[:, kk : 2 * kk] = dyn
        coords = self.layout.coords
        offset = (coords[goals] - coords[cells]) / self.goal_scale
        out[:, 2 * kk :] = np.clip(offset, -1.0, 1.0)
        return out
