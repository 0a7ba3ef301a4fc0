"""The maze lab: a two-IR-sensor differential-drive robot in three wall mazes (seed 004).

Seed 004 (Q-Learning for Autonomous Mobile Robot Obstacle Avoidance), sections
III (the three RoboParty mazes), IV.C (state space: two binary IR sensors,
cone 20 degrees, range 20 cm, four states), IV.D/E (14 actions), IV.F (Eq. 4
rewards), IV.G (random initial orientation up to theta degrees), IV.H
(methods A and B) and Tables I-II (per-level, per-method values).

The seed ran a simplified Bot'n Roll ONE A in V-REP through ROS; here the
physics is a small numpy kinematic model:

* **Robot.** A disc of radius :data:`BODY_RADIUS` with two wheels
  :data:`WHEEL_BASE` apart (Bot'n Roll ONE A-like: about 16 cm across, wheels
  of radius :data:`WHEEL_RADIUS`). Each control period :data:`DT` the wheel
  ground speeds ``(v_l, v_r)`` of the chosen action are integrated exactly as
  a unicycle (``v = (v_l + v_r) / 2``, ``w = (v_r - v_l) / WHEEL_BASE``, an
  arc of the circle, or a straight line when ``w == 0``).
* **Mazes.** Walls are segments, made by offsetting a centreline polyline by
  half the corridor width :data:`CORRIDOR` (0.5 m, the seed's average), with
  a cap behind the start and an open end crossed by the end line: level 1 a
  1.2 m straight corridor, level 2 5.0 m with a left then a right curve,
  level 3 8.3 m with four sharp (90 degree) turns, two each way.
* **Sensors.** Two binary IR sensors on the front of the body, at
  +-:data:`SENSOR_MOUNT_DEG` from the heading, pointing +-:data:`SENSOR_AIM_DEG`
  outwards; each sees a wall when any of :data:`SENSOR_RAYS` rays spread over
  its 20 degree cone hits a segment within 20 cm (vectorised ray casting).
  State = ``2 * left + right``: 0 no obstacle, 1 right obstacle, 2 left
  obstacle, 3 both (seed Fig. 5).
* **Actions.** 14 (seed Fig. 5): forward, backward, right turn and left turn
  at three strengths each, and a right and a left spin (:data:`ACTIONS`).
* **Episode.** Start on the centreline with a uniform random heading error
  in ``[-theta, theta]`` degrees; success when the centre crosses the end
  line, collision when the body disc touches a wall, timeout after the
  level's timeout counter (Tables I-II) of control periods.
* **Rewards.** Eq. 4's shape (-1 per step; the terminal tick gets the
  timeout, collision or success value instead) with the per-level,
  per-method numbers of Tables I (method A) and II (method B), which win
  where they differ from Eq. 4 (method A levels 2-3).

Method B (a new action only when the sensor state changes) is an option of
the learner loop :func:`run_episode`, with the SMDP target
``R + gamma^k max Q(s', .)`` over the ``k`` ticks the action lasted.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

__all__ = [
    "ACTIONS",
    "ACTION_NAMES",
    "BODY_RADIUS",
    "CORRIDOR",
    "DT",
    "GAMMA",
    "LEVEL_PARAMS",
    "MAZE_CENTRELINES",
    "N_ACTIONS",
    "N_STATES",
    "Q_INIT",
    "SENSOR_RANGE",
    "STATE_NAMES",
    "THETA_DEG",
    "UPDATE_INCREMENT",
    "EpisodeResult",
    "LevelParams",
    "Maze",
    "MazeEnv",
    "cone_sees",
    "draw_maze",
    "integrate",
    "make_maze",
    "run_episode",
]

# ------------------------------------------------------------------ robot
BODY_RADIUS = 0.08
"""Robot disc radius, m (Bot'n Roll ONE A: about 16 cm across; chosen)."""
WHEEL_BASE = 0.16
"""Distance between the wheels, m (chosen)."""
WHEEL_RADIUS = 0.032
"""Wheel radius, m (documentation only: the actions are given as ground speeds)."""
DT = 0.1
"""Control period, s (seed: a fixed Delta t, value not given; chosen)."""

SENSOR_RANGE = 0.20
"""IR range, m (seed IV.C: 20 cm)."""
SENSOR_CONE_DEG = 20.0
"""Full IR cone angle, degrees (seed IV.C: 20 degrees)."""
SENSOR_RAYS = 5
"""Rays cast per cone, spread evenly over it (chosen)."""
SENSOR_MOUNT_DEG = 30.0
"""Where the sensors sit on the body rim, +-degrees from the heading (chosen)."""
SENSOR_AIM_DEG = 30.0
"""Where the cones point, +-degrees from the heading, outwards (chosen)."""

# --------------------------------------------------------------- actions
_FWD = (0.05, 0.10, 0.15)  # slow / medium / strong straight speeds, m/s
_TURN_OUTER = 0.12  # outer wheel of a turn, m/s
_TURN_INNER = (0.08, 0.04, 0.0)  # inner wheel: slow / medium / strong (sharper) turn
_SPIN = 0.06  # each wheel of a spin, m/s

ACTIONS: tuple[tuple[str, float, float], ...] = (
    *((f"front {s}", v, v) for s, v in zip(("slow", "medium", "strong"), _FWD, strict=True)),
    *((f"back {s}", -v, -v) for s, v in zip(("slow", "medium", "strong"), _FWD, strict=True)),
    *(
        (f"right {s}", _TURN_OUTER, vi)
        for s, vi in zip(("slow", "medium", "strong"), _TURN_INNER, strict=True)
    ),
    *(
        (f"left {s}", vi, _TURN_OUTER)
        for s, vi in zip(("slow", "medium", "strong"), _TURN_INNER, strict=True)
    ),
    ("spin right", _SPIN, -_SPIN),
    ("spin left", -_SPIN, _SPIN),
)
"""The 14 actions as ``(name, v_left, v_right)`` wheel ground speeds in m/s (chosen;
the seed names them but gives no speeds)."""
ACTION_NAMES = tuple(a[0] for a in ACTIONS)
N_ACTIONS = len(ACTIONS)
_WHEELS = np.array([(a[1], a[2]) for a in ACTIONS], dtype=np.float64)

N_STATES = 4
STATE_NAMES = ("no obstacle", "right obstacle", "left obstacle", "both obstacles")
"""State index ``2 * left + right`` -> name (seed Fig. 5)."""
RIGHT_OBSTACLE = 1

# --------------------------------------------------------------- learning
GAMMA = 0.99
"""Discount per control period (seed: not given; chosen)."""
UPDATE_INCREMENT = 1e-4
"""Eq. 7's update_count increment per visit ("a tenth of a thousand[th]"; read as 1e-4)."""
Q_INIT = 300.0
"""Optimistic initial value of every Q entry (seed: OIV, value not given; chosen)."""
THETA_DEG = 15.0
"""Max random initial heading error, degrees (seed: theta, value not given; chosen)."""


@dataclass(frozen=True)
class LevelParams:
    """One column of seed 004 Table I (method A) or Table II (method B).

    Attributes:
        alpha_ini: Eq. 7's initial learning rate.
        collision: ``r_c``.
        success: ``r_s``.
        timeout_ticks: The timeout counter (control periods).
        timeout: ``r_t``.
        epsilon_ini: Eq. 8's initial epsilon.
    """

    alpha_ini: float
    collision: float
    success: float
    timeout_ticks: int
    timeout: float
    epsilon_ini: float


LEVEL_PARAMS: dict[tuple[str, int], LevelParams] = {
    ("A", 1): LevelParams(0.1, -1000.0, 1000.0, 1000, -1000.0, 0.05),
    ("A", 2): LevelParams(0.01, -4000.0, 5000.0, 4000, 0.0, 0.01),
    ("A", 3): LevelParams(0.0001, -1600000.0, 2500000.0, 6000, 0.0, 0.01),
    ("B", 1): LevelParams(0.008, -1000.0, 1000.0, 1000, -1000.0, 0.05),
    ("B", 2): LevelParams(0.001, -40000.0, 50000.0, 4000, 0.0, 0.01),
    ("B", 3): LevelParams(0.0001, -1600000.0, 2500000.0, 6000, 0.0, 0.01),
}
"""``(method, level)`` -> seed 004 Table I / II values."""
STEP_REWARD = -1.0
"""Eq. 4's reward of an ordinary control period."""

# ------------------------------------------------------------------ mazes
CORRIDOR = 0.5
"""Distance between the walls, m (seed III: 0.5 m on average)."""

MAZE_CENTRELINES: dict[int, tuple[tuple[float, float], ...]] = {
    1: ((0.0, 0.0), (1.2, 0.0)),
    2: ((0.0, 0.0), (1.5, 0.0), (1.5, 2.0), (3.0, 2.0)),
    3: ((0.0, 0.0), (1.5, 0.0), (1.5, 1.2), (0.5, 1.2), (0.5, 2.4), (2.5, 2.4), (2.5, 1.0)),
}
"""Centreline polylines, m (lengths 1.2, 5.0 and 8.3 m as in seed III)."""
START_OFFSET = 0.15
"""Start point: this far along the centreline from its first vertex (the cap)."""


@dataclass(frozen=True)
class Maze:
    """A maze: wall segments, the end line and the start.

    Attributes:
        level: 1-3.
        walls: ``(n, 2, 2)`` segment end points.
        end_line: ``(2, 2)`` the finish segment across the last corridor.
        start: ``(x, y, heading)`` with zero heading error.
        length: Centreline length, m.
    """

    level: int
    walls: np.ndarray
    end_line: np.ndarray
    start: tuple[float, float, float]
    length: float
    centreline: np.ndarray = field(repr=False, default_factory=lambda: np.zeros((0, 2)))


def _offset(points: np.ndarray, d: float) -> np.ndarray:
    """The polyline shifted ``d`` to its left, with mitred corners."""
    seg = np.diff(points, axis=0)
    seg /= np.linalg.norm(seg, axis=1, keepdims=True)
    normals = np.stack([-seg[:, 1], seg[:, 0]], axis=1)
    out = [points[0] + d * normals[0]]
    for i in range(1, len(points) - 1):
        n = normals[i - 1] + normals[i]
        n /= np.linalg.norm(n)
        out.append(points[i] + n * d / float(n @ normals[i]))
    out.append(points[-1] + d * normals[-1])
    return np.array(out)


def make_maze(level: int) -> Maze:
    """The wall segments of maze ``level`` (1-3).

    Raises:
        ValueError: unknown level.
    """
    if level not in MAZE_CENTRELINES:
        raise ValueError(f"level must be 1, 2 or 3, got {level!r}")
    pts = np.array(MAZE_CENTRELINES[level], dtype=np.float64)
    left = _offset(pts, CORRIDOR / 2)
    right = _offset(pts, -CORRIDOR / 2)
    walls = [
        np.stack([side[i], side[i + 1]]) for side in (left, right) for i in range(len(pts) - 1)
    ]
    walls.append(np.stack([left[0], right[0]]))  # cap behind the start
    d0 = (pts[1] - pts[0]) / np.linalg.norm(pts[1] - pts[0])
    start = pts[0] + START_OFFSET * d0
    length = float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())
    return Maze(
        level=level,
        walls=np.array(walls),
        end_line=np.stack([left[-1], right[-1]]),
        start=(float(start[0]), float(start[1]), math.atan2(d0[1], d0[0])),
        length=length,
        centreline=pts,
    )


# --------------------------------------------------------------- geometry
def integrate(
    pose: tuple[float, float, float], v_left: float, v_right: float, dt: float = DT
) -> tuple[float, float, float]:
    """Unicycle pose after driving the wheels at ``(v_left, v_right)`` m/s for ``dt`` s."""
    x, y, th = pose
    v = 0.5 * (v_left + v_right)
    w = (v_right - v_left) / WHEEL_BASE
    if abs(w) < 1e-12:
        return x + v * dt * math.cos(th), y + v * dt * math.sin(th), th
    th2 = th + w * dt
    r = v / w
    x2 = x + r * (math.sin(th2) - math.sin(th))
    y2 = y - r * (math.cos(th2) - math.cos(th))
    return x2, y2, math.atan2(math.sin(th2), math.cos(th2))


def _ray_hits(origins: np.ndarray, dirs: np.ndarray, walls: np.ndarray, reach: float) -> np.ndarray:
    """Per ray: does it hit any segment within ``reach``? ``(R, 2)`` x ``(S, 2, 2)`` -> ``(R,)``."""
    a = walls[:, 0, :]
    d = walls[:, 1, :] - a
    po = a[None, :, :] - origins[:, None, :]
    ux, uy = dirs[:, 0:1], dirs[:, 1:2]
    denom = ux * d[None, :, 1] - uy * d[None, :, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (po[..., 0] * d[None, :, 1] - po[..., 1] * d[None, :, 0]) / denom
        s = (po[..., 0] * uy - po[..., 1] * ux) / denom
    hit = (np.abs(denom) > 1e-12) & (t >= 0.0) & (t <= reach) & (s >= 0.0) & (s <= 1.0)
    return hit.any(axis=1)


_CONE_OFFSETS = np.radians(np.linspace(-SENSOR_CONE_DEG / 2, SENSOR_CONE_DEG / 2, SENSOR_RAYS))


def cone_sees(
    origin: tuple[float, float],
    direction: float,
    walls: np.ndarray,
    reach: float = SENSOR_RANGE,
    cone_deg: float = SENSOR_CONE_DEG,
    rays: int = SENSOR_RAYS,
) -> bool:
    """Whether an IR cone at ``origin`` pointing ``direction`` (rad) sees a wall segment."""
    ang = direction + np.radians(np.linspace(-cone_deg / 2, cone_deg / 2, rays))
    dirs = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    origins = np.broadcast_to(np.asarray(origin, dtype=np.float64), dirs.shape)
    return bool(_ray_hits(origins, dirs, np.asarray(walls, dtype=np.float64), reach).any())


def sensor_state(pose: tuple[float, float, float], walls: np.ndarray) -> int:
    """The 4-valued state ``2 * left + right`` of the two IR sensors at ``pose``."""
    x, y, th = pose
    mount = math.radians(SENSOR_MOUNT_DEG)
    aim = math.radians(SENSOR_AIM_DEG)
    # rows 0..rays-1: left sensor, then the right one
    sides = np.array([1.0, -1.0])
    ox = x + BODY_RADIUS * np.cos(th + sides * mount)
    oy = y + BODY_RADIUS * np.sin(th + sides * mount)
    ang = (th + sides * aim)[:, None] + _CONE_OFFSETS[None, :]
    dirs = np.stack([np.cos(ang).ravel(), np.sin(ang).ravel()], axis=1)
    origins = np.stack([np.repeat(ox, SENSOR_RAYS), np.repeat(oy, SENSOR_RAYS)], axis=1)
    hits = _ray_hits(origins, dirs, walls, SENSOR_RANGE).reshape(2, SENSOR_RAYS).any(axis=1)
    return 2 * int(hits[0]) + int(hits[1])


def _min_wall_distance(x: float, y: float, walls: np.ndarray) -> float:
    a = walls[:, 0, :]
    d = walls[:, 1, :] - a
    w = np.array([x, y]) - a
    s = np.clip((w * d).sum(axis=1) / (d * d).sum(axis=1), 0.0, 1.0)
    return float(np.sqrt(((w - s[:, None] * d) ** 2).sum(axis=1)).min())


def _crosses(p: tuple[float, float], q: tuple[float, float], seg: np.ndarray) -> bool:
    """Whether the move ``p -> q`` crosses the segment ``seg``."""

    def orient(a, b, c) -> float:
        return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])

    a, b = seg[0], seg[1]
    d1, d2 = orient(a, b, p), orient(a, b, q)
    d3, d4 = orient(p, q, a), orient(p, q, b)
    return d1 * d2 <= 0.0 and d3 * d4 <= 0.0 and (d1 != 0.0 or d2 != 0.0)


# -------------------------------------------------------------------- env
class MazeEnv(gym.Env[int, int]):
    """Seed 004's maze task: a two-IR-sensor robot must reach the end line.

    **Observation.** ``Discrete(4)``: ``2 * left + right`` (:data:`STATE_NAMES`).

    **Action.** ``Discrete(14)`` (:data:`ACTIONS`), held for one control period
    :data:`DT` (method B's holding is done by :func:`run_episode`).

    **Reward.** -1 per period; the terminal period gets the level's success,
    collision or timeout value of Table I (``method="A"``) or II (``"B"``).

    **Episode end.** Terminated on success or collision; truncated when the
    timeout counter runs out.

    **Info.** ``outcome`` (``"success"``, ``"collision"``, ``"timeout"`` or
    ``None``), ``is_success``, ``ticks``, ``pose``.

    Args:
        level: Maze 1-3.
        method: ``"A"`` or ``"B"``: which table's rewards and timeout are used.
        theta_deg: Max random initial heading error, degrees.
        timeout_ticks: Override of the table's timeout counter.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}

    def __init__(
        self,
        level: int = 1,
        method: str = "B",
        theta_deg: float = THETA_DEG,
        timeout_ticks: int | None = None,
    ) -> None:
        if method not in ("A", "B"):
            raise ValueError(f"method must be 'A' or 'B', got {method!r}")
        self.maze = make_maze(int(level))
        self.level = int(level)
        self.method = method
        self.params = LEVEL_PARAMS[(method, self.level)]
        self.theta_deg = float(theta_deg)
        self.timeout_ticks = int(timeout_ticks or self.params.timeout_ticks)
        self.observation_space = spaces.Discrete(N_STATES)
        self.action_space = spaces.Discrete(N_ACTIONS)
        self.pose = self.maze.start
        self.ticks = 0
        self.state = 0

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[int, dict[str, Any]]:
        """Place the robot at the start with a random heading error."""
        super().reset(seed=seed)
        x, y, th = self.maze.start
        err = math.radians(self.theta_deg) * float(self.np_random.uniform(-1.0, 1.0))
        self.pose = (x, y, th + err)
        self.ticks = 0
        self.state = sensor_state(self.pose, self.maze.walls)
        return self.state, {"outcome": None, "is_success": False, "ticks": 0, "pose": self.pose}

    def step(self, action: int) -> tuple[int, float, bool, bool, dict[str, Any]]:
        """Drive one control period with action ``action``."""
        v_l, v_r = _WHEELS[int(action)]
        old = self.pose
        self.pose = integrate(old, float(v_l), float(v_r), DT)
        self.ticks += 1
        x, y, _ = self.pose
        p = self.params
        outcome = None
        reward = STEP_REWARD
        if _crosses(old[:2], (x, y), self.maze.end_line):
            outcome, reward = "success", p.success
        elif _min_wall_distance(x, y, self.maze.walls) <= BODY_RADIUS:
            outcome, reward = "collision", p.collision
        elif self.ticks >= self.timeout_ticks:
            outcome, reward = "timeout", p.timeout
        self.state = sensor_state(self.pose, self.maze.walls)
        terminated = outcome in ("success", "collision")
        truncated = outcome == "timeout"
        info = {
            "outcome": outcome,
            "is_success": outcome == "success",
            "ticks": self.ticks,
            "pose": self.pose,
        }
        return self.state, float(reward), terminated, truncated, info


# ------------------------------------------------------------ learner loop
@dataclass
class EpisodeResult:
    """One episode of :func:`run_episode`.

    Attributes:
        outcome: ``"success"``, ``"collision"`` or ``"timeout"``.
        reward: Undiscounted sum of the rewards.
        ticks: Control periods driven.
        decisions: Actions chosen (method A: ``ticks``; B: state changes + 1).
        max_dq: Largest ``|alpha * td|`` change made to Q in the episode.
        actions: Per tick, the action driven (only when ``record``).
        states: Per tick, the state the action was driven from (``record``).
        path: ``(ticks + 1, 2)`` positions (``record``).
    """

    outcome: str
    reward: float
    ticks: int
    decisions: int
    max_dq: float
    actions: list[int] = field(default_factory=list)
    states: list[int] = field(default_factory=list)
    path: np.ndarray | None = None


def run_episode(
    env: MazeEnv,
    learner: Any,
    *,
    hold: bool,
    learn: bool = True,
    greedy: bool = False,
    record: bool = False,
    seed: int | None = None,
    smdp: bool = True,
) -> EpisodeResult:
    """Run one episode of epsilon-greedy Q-learning (method A or B) on ``env``.

    Method A (``hold=False``): a new action and a one-step update every tick.
    Method B (``hold=True``): the action is kept until the sensor state
    changes (or the episode ends); then one SMDP update
    ``Q(s, a) += alpha * (R + gamma^k max Q(s', .) - Q(s, a))`` with
    ``R = sum_i gamma^i r_i`` over the ``k`` ticks it lasted. The learner's
    ``gamma`` is the per-tick discount; ``gamma^k`` is passed by setting it
    for the one update (``QLearner.update`` has no per-update gamma).

    Args:
        env: The maze env.
        learner: A :class:`~policies.learning.tabular.QLearner`.
        hold: Method B's option holding.
        learn: Update Q (off for greedy evaluation).
        greedy: Act greedily instead of epsilon-greedily.
        record: Keep per-tick actions, states and positions.
        seed: Passed to ``env.reset``.
        smdp: Method B's update. ``True``: one SMDP update per held action.
            ``False``: the seed's literal reading ("keep doing the received
            action and calculating Q until a state transition occurs"): a
            one-step update ``(s, a, r, s')`` every tick while the action is held.
    """
    state, _ = env.reset(seed=seed)
    gamma = learner.gamma
    total = 0.0
    max_dq = 0.0
    decisions = 0
    actions: list[int] = []
    states: list[int] = []
    path = [env.pose[:2]] if record else []
    outcome = "timeout"
    done = False
    while not done:
        action = learner.greedy(state) if greedy else learner.act(state)
        decisions += 1
        s0 = state
        ret, disc, k = 0.0, 1.0, 0
        per_tick = learn and hold and not smdp
        while True:
            state, r, term, trunc, info = env.step(action)
            total += r
            ret += disc * r
            disc *= gamma
            k += 1
            if record:
                actions.append(action)
                states.append(s0)
                path.append(env.pose[:2])
            done = term or trunc
            if per_tick:
                old = learner.table.get(s0, action)
                learner.update(s0, action, r, state, term, trunc)
                max_dq = max(max_dq, abs(learner.table.get(s0, action) - old))
            if done or not hold or state != s0:
                break
        if done:
            outcome = info["outcome"]
        if learn and not per_tick:
            old = learner.table.get(s0, action)
            learner.gamma = gamma**k
            try:
                learner.update(s0, action, ret, state, term, trunc)
            finally:
                learner.gamma = gamma
            max_dq = max(max_dq, abs(learner.table.get(s0, action) - old))
    return EpisodeResult(
        outcome=outcome,
        reward=total,
        ticks=env.ticks,
        decisions=decisions,
        max_dq=max_dq,
        actions=actions,
        states=states,
        path=np.array(path) if record else None,
    )


# ---------------------------------------------------------------- drawing
def draw_maze(ax: Any, level: int) -> None:
    """Draw maze ``level``'s walls (black), end line (magenta) and start on ``ax``."""
    maze = make_maze(level)
    for seg in maze.walls:
        ax.plot(seg[:, 0], seg[:, 1], color="black", lw=2)
    ax.plot(maze.end_line[:, 0], maze.end_line[:, 1], color="magenta", lw=3, label="end line")
    ax.plot([maze.start[0]], [maze.start[1]], "ko", ms=5)
    ax.set_aspect("equal")
