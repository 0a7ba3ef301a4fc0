"""GridNav: one robot navigating a warehouse floor to a goal cell.

The robot, the humans, the walls and the collision rules are those of
:class:`whsim.world.World`; this module only turns a world into a Gymnasium
environment (observation, reward, episode end). It holds no grid rules of its
own: a move is applied by :meth:`World.step` and humans walk by
:meth:`World.move_humans`.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from typing import Any, ClassVar, Literal

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from whsim.envs import features
from whsim.envs.features import (
    DEFAULT_DISTANCE_BINS,
    DEFAULT_GOAL_SCALE,
    DEFAULT_WINDOW,
    N_GPS_STATES,
    N_PROXIMITY,
    N_SENSOR_STATES,
    decode_gps,
    decode_sensors,
    encode_gps,
    encode_sensors,
)
from whsim.layout import UNREACHABLE, Action, Cell, Layout
from whsim.world import World

__all__ = [
    "DEFAULT_DISTANCE_BINS",
    "DEFAULT_GRID",
    "FAULT_SENSOR",
    "N_GPS_STATES",
    "N_SENSOR_STATES",
    "SENSOR_NAMES",
    "GridNavEnv",
    "decode_gps",
    "decode_sensors",
    "encode_gps",
    "encode_sensors",
]

DEFAULT_GRID = """\
E.....#...
.##.#.#.#.
.#..#...#.
.#.##.###.
...#......
.#...##.#.
.###.#..#.
...#...##.
.#.#.#....
...#...#..
"""
"""The default floor: a 10 x 10 maze of corridors, 67 free cells, all connected;
entrance (the default start) top-left."""

SENSOR_NAMES = ("up", "down", "left", "right")
"""The four proximity sensors, in the order of the sensor tuple."""

FAULT_SENSOR = 0
"""The proximity sensor that fails by default (index into :data:`SENSOR_NAMES`: up)."""

_MOVES = features.MOVES

ObsMode = Literal["sensor", "sensor-gps", "grid", "local"]
RewardPreset = Literal["sensor-q", "hospital"]
CellSpec = Cell | tuple[int, int]
GridNavObs = int | np.ndarray
"""A state index (``obs="sensor"`` / ``"sensor-gps"``) or a float32 vector
(``obs="grid"`` / ``"local"``)."""

_OBS_MODES = ("sensor", "sensor-gps", "grid", "local")


class GridNavEnv(gym.Env[GridNavObs, int]):
    """One robot drives from a start cell to a goal cell on a warehouse floor.

    Seeds 001 (sensor-state Q-learning) and 003 (DQN on a hospital grid).

    **Dynamics.** The robot lives in a :class:`~whsim.world.World` (attribute
    ``world``, rebuilt at every reset) and moves through :meth:`World.step`:
    a move into a wall, off the grid or into a human's cell is refused and
    the robot keeps its cell. After the robot's move each human takes one
    step in a uniformly random direction (up/down/left/right) through
    :meth:`World.move_humans`, staying put when that cell is a wall, an
    entrance, the robot or another human.

    **Action space.** ``Discrete(4)``: 0 up, 1 down, 2 left, 3 right. With
    ``stay=True``, ``Discrete(5)`` in :class:`~whsim.layout.Action` order:
    0 stay, 1 up, 2 down, 3 left, 4 right (seed 001's 405 x 5 = 2025 table).

    **Observation.**

    * ``obs="sensor"``: ``Discrete(405)``, the index (:func:`encode_sensors`)
      of the tuple ``(distance_bin, up, down, left, right)``, also in
      ``info["sensors"]``. ``distance_bin`` is the Manhattan distance to the
      goal cut at ``distance_bins`` (default :data:`DEFAULT_DISTANCE_BINS`:
      0-1, 2-3, 4-6, 7-10, 11+). Each proximity sensor reads 0 when the
      adjacent cell in its direction is an obstacle (wall, grid boundary or
      human), 1 when the obstacle is one free cell away, 2 when it is two or
      more cells away. Sensor fault: with probability ``sensor_fault`` per
      observation, sensor ``fault_sensor`` (default 0, the *up* sensor)
      reads a uniformly random value in {0, 1, 2}; the others are exact.
    * ``obs="sensor-gps"``: ``Discrete(3240)``, the index
      (:func:`~whsim.envs.features.encode_gps`) of the sensor tuple plus the
      goal's compass direction 0..7 (N, NE, E, SE, S, SW, W, NW; seed 001's
      GPS), ``(distance_bin, up, down, left, right, direction)``, also in
      ``info["sensors"]``; the sensor fault works as in ``"sensor"``.
    * ``obs="grid"``: ``Box(0, 1, (4 * rows * cols,), float32)``, four
      ``rows x cols`` planes flattened in C order: obstacles (blocked
      cells), robot, goal, humans (all zero without humans).
    * ``obs="local"``: ``Box(-1, 1, (2 * window**2 + 2,), float32)``, the
      egocentric window of static blocked squares and of humans around the
      robot plus the clipped, scaled goal offset
      (:class:`~whsim.envs.features.LocalObs`).

    All observations come from :mod:`whsim.envs.features`, the functions the
    learned fleet navigators call, so a model trained here reads the same
    features in the SimPy engine. Humans are this env's only dynamic
    obstacles.

    **Reward.**

    * ``reward="sensor-q"`` (seed 001): +100 on reaching the goal, -10 for a
      collision (a move refused by a wall, the boundary or a human), -1
      otherwise (staying included).
    * ``reward="hospital"`` (seed 003), the terms add up: -1 per step; -2
      for a move that is refused (wall, boundary or human; no move); +2 when
      the move shortens the Manhattan distance to the goal, -0.5 when it
      lengthens it; +0.3 on entering a cell not yet visited this episode, for
      the first 60 such cells (the start cell counts as visited); +100 on
      reaching the goal.

    **Start and goal.** ``start=None`` puts the robot on the layout's first
    entrance every episode; ``start="random"`` draws a free cell per reset.
    ``goal=None`` draws a free cell per reset, distinct from the start and
    reachable from it. A cell is given as a cell id or ``(row, col)``.
    Humans start on distinct random free cells that are not an entrance,
    the start or the goal (or on ``human_start``). All draws use
    ``self.np_random`` (``reset(seed=)``).

    **Episode end.** Terminated when the robot stands on the goal; truncated
    after ``max_steps`` steps.

    **Info.** ``is_success`` (on the goal), ``collision`` (this step's move
    was refused), ``shortest_path`` (BFS distance from the episode's start
    to the goal over the static floor), ``distance`` (current Manhattan
    distance), ``sensors`` (true, pre-fault tuple in sensor mode: see
    ``sensors_observed`` for what the agent saw), ``robot_cell``, ``goal_cell``.

    Args:
        layout: A :class:`~whsim.layout.Layout` or an ASCII grid for
            :meth:`Layout.from_ascii` (it needs an entrance ``E``).
        obs: ``"sensor"``, ``"sensor-gps"``, ``"grid"`` or ``"local"``.
        reward: ``"sensor-q"`` or ``"hospital"``.
        humans: Number of humans walking at random.
        sensor_fault: Probability that the faulty sensor reads at random.
        max_steps: Step limit (truncation).
        stay: Add the STAY action.
        start: ``None`` (first entrance), ``"random"``, a cell id or ``(row, col)``.
        goal: ``None`` (random per reset), a cell id or ``(row, col)``.
        distance_bins: Four increasing bin edges for the distance sensor.
        fault_sensor: Which proximity sensor fails (0 up, 1 down, 2 left, 3 right).
        render_mode: ``None`` or ``"ansi"``.
        human_start: Fixed start cells of the humans (one per human) instead
            of random ones (seed 001 puts its human in the maze's centre).
        window: Side of the ``"local"`` window (odd).
        goal_scale: Squares that map the ``"local"`` goal offset to 1.0.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["ansi"], "render_fps": 4}

    def __init__(
        self,
        layout: Layout | str = DEFAULT_GRID,
        obs: ObsMode = "sensor",
        reward: RewardPreset = "sensor-q",
        humans: int = 0,
        sensor_fault: float = 0.0,
        max_steps: int = 200,
        stay: bool = False,
        start: CellSpec | Literal["random"] | None = None,
        goal: CellSpec | None = None,
        distance_bins: Sequence[int] = DEFAULT_DISTANCE_BINS,
        fault_sensor: int = FAULT_SENSOR,
        render_mode: str | None = None,
        human_start: Sequence[CellSpec] | None = None,
        window: int = DEFAULT_WINDOW,
        goal_scale: float = DEFAULT_GOAL_SCALE,
    ) -> None:
        if isinstance(layout, str):
            layout = Layout.from_ascii(layout, name="gridnav")
        self.layout = layout
        if obs not in _OBS_MODES:
            raise ValueError(f"obs must be one of {', '.join(_OBS_MODES)}, got {obs!r}")
        if reward not in ("sensor-q", "hospital"):
            raise ValueError(f"reward must be 'sensor-q' or 'hospital', got {reward!r}")
        if not 0.0 <= sensor_fault <= 1.0:
            raise ValueError(f"sensor_fault must be a probability in [0, 1], got {sensor_fault}")
        if max_steps < 1:
            raise ValueError(f"max_steps must be >= 1, got {max_steps}")
        if humans < 0:
            raise ValueError(f"humans must be >= 0, got {humans}")
        bins = tuple(int(b) for b in distance_bins)
        if len(bins) != 4 or any(b >= a for b, a in itertools.pairwise(bins)):
            raise ValueError(f"distance_bins must be 4 increasing edges, got {distance_bins}")
        if fault_sensor not in range(4):
            raise ValueError(
                f"fault_sensor must be 0..3 (up, down, left, right), got {fault_sensor}"
            )
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or 'ansi', got {render_mode!r}")
        self.obs_mode: ObsMode = obs
        self.reward_preset: RewardPreset = reward
        self.n_humans = int(humans)
        self.sensor_fault = float(sensor_fault)
        self.max_steps = int(max_steps)
        self.stay = bool(stay)
        self.distance_bins = np.array(bins, dtype=np.int64)
        self.fault_sensor = int(fault_sensor)
        self.render_mode = render_mode
        self._start_spec = start if start in (None, "random") else self._cell(start, "start")
        self._goal_spec = None if goal is None else self._cell(goal, "goal")
        self._human_start: list[Cell] | None = None
        if human_start is not None:
            self._human_start = [self._cell(c, "human_start") for c in human_start]
            if len(self._human_start) != self.n_humans:
                raise ValueError(
                    f"human_start names {len(self._human_start)} cells for {self.n_humans} humans"
                )
            if len(set(self._human_start)) != len(self._human_start):
                raise ValueError("human_start cells must be distinct")
            if set(self._human_start) & set(int(e) for e in layout.entrances):
                raise ValueError("human_start cells must not be entrances")
        if isinstance(self._start_spec, int) and self._goal_spec is not None:
            if self._start_spec == self._goal_spec:
                raise ValueError("start and goal must be different cells")
            if layout.distance(self._start_spec, self._goal_spec) >= UNREACHABLE:
                raise ValueError("the goal cannot be reached from the start")

        # Action index -> world Action.
        self._actions = np.array(list(Action) if self.stay else list(_MOVES), dtype=np.int64)
        self.action_space = spaces.Discrete(len(self._actions))
        rows, cols = layout.shape
        self.local_obs: features.LocalObs | None = None
        self._reader = features.SensorReader(layout, bins)
        self._no_obstacles = features.obstacle_mask(layout)
        if obs == "sensor":
            self.observation_space = spaces.Discrete(N_SENSOR_STATES)
        elif obs == "sensor-gps":
            self.observation_space = spaces.Discrete(N_GPS_STATES)
        elif obs == "local":
            self.local_obs = features.LocalObs(layout, window, goal_scale)
            self.observation_space = spaces.Box(-1.0, 1.0, (self.local_obs.dim,), dtype=np.float32)
        else:
            self.observation_space = spaces.Box(0.0, 1.0, (4 * rows * cols,), dtype=np.float32)
        self._manhattan_rc = layout.coords  # (n_cells, 2)
        self._blocked_plane = (~layout.free).astype(np.float32)

        self.world: World | None = None
        self.goal_cell: Cell = -1
        self.start_cell: Cell = -1
        self.shortest_path = 0
        self._steps = 0
        self._visited = np.zeros(layout.n_cells, dtype=bool)
        self._new_cells = 0
        self.sensors_observed: tuple[int, ...] = ()

    # ------------------------------------------------------------- helpers
    def _cell(self, spec: CellSpec, what: str) -> Cell:
        if isinstance(spec, (tuple, list)):
            cell = self.layout.cell_at(int(spec[0]), int(spec[1]))
            if cell < 0:
                raise ValueError(f"{what} {tuple(spec)} is not a free cell of {self.layout!r}")
            return cell
        cell = int(spec)
        if not 0 <= cell < self.layout.n_cells:
            raise ValueError(f"{what} cell id must be in 0..{self.layout.n_cells - 1}, got {cell}")
        return cell

    def _world(self) -> World:
        if self.world is None:
            raise RuntimeError("call reset() before using the environment")
        return self.world

    @property
    def robot_cell(self) -> Cell:
        """The robot's current cell."""
        return int(self._world().view.robot_cell[0])

    def _manhattan(self, a: Cell, b: Cell) -> int:
        return int(np.abs(self._manhattan_rc[a] - self._manhattan_rc[b]).sum())

    def obstacles(self) -> np.ndarray:
        """The padded obstacle mask of :mod:`whsim.envs.features` (humans)."""
        if not self.n_humans:
            return self._no_obstacles
        return features.obstacle_mask(self.layout, self._world().view.human_at)

    def proximity(self) -> tuple[int, int, int, int]:
        """True proximity readings (up, down, left, right): 0, 1 or 2 (see class docs)."""
        return self._reader.proximity(self.obstacles(), self.robot_cell)

    def sensors(self) -> tuple[int, int, int, int, int]:
        """True sensor tuple ``(distance_bin, up, down, left, right)``."""
        return self._reader.sensors(self.obstacles(), self.robot_cell, self.goal_cell)

    def direction(self) -> int:
        """The goal's compass direction 0..7 (GPS; see :mod:`whsim.envs.features`)."""
        return int(features.direction(self.layout, self.robot_cell, self.goal_cell)[0])

    def _observe(self) -> tuple[GridNavObs, dict[str, Any]]:
        cell = self.robot_cell
        info: dict[str, Any] = {
            "robot_cell": cell,
            "goal_cell": self.goal_cell,
            "distance": self._manhattan(cell, self.goal_cell),
            "shortest_path": self.shortest_path,
        }
        if self.obs_mode in ("sensor", "sensor-gps"):
            true: tuple[int, ...] = self.sensors()
            if self.obs_mode == "sensor-gps":
                true = (*true, self.direction())
            seen = list(true)
            if self.sensor_fault > 0.0 and self.np_random.random() < self.sensor_fault:
                seen[1 + self.fault_sensor] = int(self.np_random.integers(N_PROXIMITY))
            self.sensors_observed = tuple(seen)
            info["sensors"] = true
            info["sensors_observed"] = self.sensors_observed
            if self.obs_mode == "sensor-gps":
                return int(encode_gps(seen)), info
            return int(encode_sensors(seen)), info
        if self.local_obs is not None:
            obs = self.local_obs(self.obstacles(), [cell], [self.goal_cell])[0]
            return obs, info
        return self._grid_obs(), info

    def _grid_obs(self) -> np.ndarray:
        world = self._world()
        rows, cols = self.layout.shape
        planes = np.zeros((4, rows, cols), dtype=np.float32)
        planes[0] = self._blocked_plane
        coords = self.layout.coords
        r, c = coords[self.robot_cell]
        planes[1, r, c] = 1.0
        r, c = coords[self.goal_cell]
        planes[2, r, c] = 1.0
        hc = world.view.human_cell
        if len(hc):
            planes[3, coords[hc, 0], coords[hc, 1]] = 1.0
        return planes.reshape(-1)

    # ------------------------------------------------------------- Env API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[GridNavObs, dict[str, Any]]:
        """Start an episode: place robot, goal and humans (see class docs)."""
        super().reset(seed=seed)
        layout, rng = self.layout, self.np_random
        n = layout.n_cells
        if self._start_spec is None:
            start = int(layout.entrances[0])
        elif self._start_spec == "random":
            start = self._draw_start()
        else:
            start = int(self._start_spec)
        if self._goal_spec is None:
            field = layout.distance_field(start)
            options_ = np.flatnonzero((field < UNREACHABLE) & (np.arange(n) != start))
            if len(options_) == 0:
                raise ValueError(f"no goal cell is reachable from the start cell {start}")
            goal = int(rng.choice(options_))
        else:
            goal = int(self._goal_spec)
        free_for_humans = np.ones(n, dtype=bool)
        free_for_humans[layout.entrances] = False
        free_for_humans[[start, goal]] = False
        pool = np.flatnonzero(free_for_humans)
        if self.n_humans > len(pool):
            raise ValueError(
                f"{self.n_humans} humans do not fit: only {len(pool)} cells are neither "
                "an entrance, the start nor the goal"
            )
        if self._human_start is not None:
            if {start, goal} & set(self._human_start):
                raise ValueError("a human_start cell is the episode's start or goal")
            humans = np.array(self._human_start, dtype=np.int64)
        elif self.n_humans:
            humans = rng.choice(pool, size=self.n_humans, replace=False)
        else:
            humans = []
        self.world = World(layout, [start], human_cells=humans)
        self.start_cell, self.goal_cell = start, goal
        self.shortest_path = layout.distance(start, goal)
        self._steps = 0
        self._visited[:] = False
        self._visited[start] = True
        self._new_cells = 0
        obs, info = self._observe()
        info.update(is_success=False, collision=False)
        return obs, info

    def _draw_start(self) -> Cell:
        layout = self.layout
        if self._goal_spec is None:
            return int(self.np_random.integers(layout.n_cells))
        field = layout.distance_field(int(self._goal_spec))
        ok = np.flatnonzero((field < UNREACHABLE) & (np.arange(layout.n_cells) != self._goal_spec))
        return int(self.np_random.choice(ok))

    def step(self, action: int) -> tuple[GridNavObs, float, bool, bool, dict[str, Any]]:
        """Apply one move, then let the humans walk (see class docs)."""
        if self.world is None:
            raise RuntimeError("call reset() before step()")
        if not self.action_space.contains(action):
            raise ValueError(f"invalid action {action!r} for {self.action_space}")
        before = self.robot_cell
        d_before = self._manhattan(before, self.goal_cell)
        self._steps += 1
        move = self._actions[int(action)]
        outcome = self.world.step(np.array([move]), float(self._steps))
        collision = bool(outcome.blocked[0])
        cell = self.robot_cell
        if self.n_humans:
            self.world.move_humans(self.np_random.integers(1, 5, size=self.n_humans))
        at_goal = cell == self.goal_cell

        if self.reward_preset == "sensor-q":
            reward = 100.0 if at_goal else (-10.0 if collision else -1.0)
        else:
            reward = -1.0
            if collision:
                reward -= 2.0
            d_after = self._manhattan(cell, self.goal_cell)
            if d_after < d_before:
                reward += 2.0
            elif d_after > d_before:
                reward -= 0.5
            if not self._visited[cell]:
                self._visited[cell] = True
                if self._new_cells < 60:
                    self._new_cells += 1
                    reward += 0.3
            if at_goal:
                reward += 100.0

        obs, info = self._observe()
        truncated = not at_goal and self._steps >= self.max_steps
        info.update(is_success=at_goal, collision=collision)
        return obs, reward, at_goal, truncated, info

    def render(self) -> str | None:
        """ASCII picture: ``#`` wall, ``R`` robot, ``G`` goal, ``H`` human, ``E`` entrance."""
        if self.render_mode is None or self.world is None:
            return None
        chars = [list(row) for row in self.layout.to_ascii().splitlines()]
        coords = self.layout.coords
        marks = [(self.goal_cell, "G")]
        marks += [(int(h), "H") for h in self.world.view.human_cell]
        marks.append((self.robot_cell, "R"))
        for cell, ch in marks:
            r, c = coords[cell]
            chars[r][c] = ch
        return "\n".join("".join(row) for row in chars)
