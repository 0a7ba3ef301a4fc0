"""The manipulator lab: positioning an arm among obstacles (seed 002's test projects 1-4).

Seed 002 ("Reinforcement learning control of robot manipulator") trains agents
to move an arm's end effector to a goal while avoiding an obstacle, on four
test projects (section 3, Fig. 2): a 1-DOF and a 2-DOF planar arm (projects 1
and 2), and the KUKA KR16 with a fixed (project 3, section 6.1) or a random
(project 4, section 6.2) goal/obstacle configuration. The seed ran MATLAB's
robotics toolbox; here the kinematics are numpy homogeneous transforms built
from the kinematic chain in ``whsim/data/robots/kuka_kr16_2.yaml``.

**Actions** (seed 002 section 6.1, Eq. 8): every controlled joint moves by
``{-1, 0, +1} x step_deg`` at once, ``3^n`` actions, ordered as Eq. 8 lists
them: row 0 is ``(+1, ..., +1)``, the last joint varies fastest through
``+1, 0, -1`` (:func:`action_increments`, :func:`action_index`). KUKA: joints
A1-A5 (A6 fixed at 0), 1 degree, 243 actions.

**Observation** (Eq. 7): the joint angles (radians, in the seed's joint
convention) + goal xyz + obstacle xyz (metres), float32; dim 11 for the KUKA.

**Rewards** (section 5): ``r1`` (Eq. 4, absolute distances), ``r2`` (Eq. 5,
discrete approach/distancing), ``r3`` (Eq. 6, projection of the displacement)
plus ``B_goal`` (400), ``P_collision`` (-400), ``P_joint`` (-400), ``k_s`` 100,
``k_o`` 70, ``r_infl`` 0.5 m (Table 2). Where the seed gives no value this
module chooses one (the ``*`` constants below, all documented).

**Episode end**: terminated at the goal (effector within :data:`GOAL_TOLERANCE`),
at a collision, or when a joint would leave its limit; truncated after
``max_steps`` = T = 70 actions (Table 2).

Joint convention. Seed 002 Table 1 states the KUKA limits in KUKA's own
convention; the URDF chain's A2/A3 zeros differ by 90 degrees: Table 1's
controller ranges map onto the URDF ranges exactly with ``q_urdf = theta +
(0, -90, +90, 0, 0, 0)`` degrees (A2: [-65, 125] -> [-155, 35]; A3: [-220,
64] -> [-130, 154]). So ``theta = 0`` (the start pose) has the lower arm
vertical and the upper arm horizontal, the effector at (1.088, 0, 1.32) m.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

__all__ = [
    "B_GOAL",
    "CLEARANCE",
    "GOAL_TOLERANCE",
    "K_O",
    "K_S",
    "OBSTACLE_RADIUS",
    "P_COLLISION",
    "P_JOINT",
    "R1_C",
    "R1_K",
    "R1_K1",
    "R1_K2",
    "R_INFL",
    "TABLE_Z",
    "ArmEnv",
    "Chain",
    "action_increments",
    "action_index",
    "action_table",
    "greedy_rollout",
    "kuka_chain",
    "load_kuka_yaml",
    "planar_chain",
    "sampler",
    "segment_point_distance",
]

# -- seed 002 Table 2 --------------------------------------------------------
B_GOAL = 400.0
"""Goal bonus B_goal (seed 002 Table 2)."""
P_COLLISION = -400.0
"""Collision penalty (seed 002 Table 2)."""
P_JOINT = -400.0
"""Joint-limit penalty (seed 002 Table 2)."""
K_S = 100.0
"""Goal multiplicative factor k_s of r2/r3 (seed 002 Table 2)."""
K_O = 70.0
"""Obstacle multiplicative factor k_o of r2/r3 (seed 002 Table 2)."""
R_INFL = 0.5
"""Obstacle influence radius r_infl, metres (seed 002 Table 2)."""
MAX_STEPS = 70
"""T, actions per trajectory (seed 002 Table 2)."""

# -- chosen here (the seed gives no value) -----------------------------------
GOAL_TOLERANCE = 0.05
"""Goal reached when the effector is this close to it, metres (chosen)."""
OBSTACLE_RADIUS = 0.05
"""The obstacle is a sphere of this radius, metres (chosen; the seed draws a cube)."""
CLEARANCE = 0.02
"""Collision when any link comes within this distance of a surface, metres (chosen)."""
TABLE_Z = 0.60
"""KUKA projects: height of the table top, metres (chosen; below the goals' z 0.75)."""
R1_K = 10.0
"""r1's overall factor k (Eq. 4; chosen)."""
R1_K1 = 1.0
"""r1's goal-distance factor k1 (Eq. 4; chosen)."""
R1_K2 = 0.5
"""r1's obstacle-distance factor k2 (Eq. 4; chosen)."""
R1_C = 0.0
"""r1's constant c (Eq. 4; chosen)."""
EQUAL_TOL = 1e-9
"""Distances within this are "equal" in r2's three cases, metres."""
MIN_SEPARATION = 0.15
"""Project 4: goal and obstacle centres are drawn at least this far apart, metres (chosen)."""

# Seed 002 section 6.1: fixed configuration of project 3.
KUKA_GOAL = (1.05, 0.45, 0.75)
KUKA_OBSTACLE = (1.05, -0.55, 0.75)
# Seed 002 section 6.2: the generic configurations' workspace W.
KUKA_W_LOW = (0.80, -0.90, 0.80)
KUKA_W_HIGH = (1.40, 0.90, 1.00)
# Table 1 (KUKA convention) -> URDF angle: theta + offset (see the module docstring).
KUKA_URDF_OFFSET_DEG = (0.0, -90.0, 90.0, 0.0, 0.0)

# 6.1.2's optional wall: a thin vertical slab between the start (y = 0) and the
# goal (y = 0.45); only the end effector is checked against it, as the seed says.
WALL_LOW = (0.85, 0.20, TABLE_Z)
WALL_HIGH = (1.35, 0.24, 1.05)

# Projects 1 and 2 (chosen: the seed gives no geometry). Planar arms in z = 0.
PLANAR = {
    1: {
        "links": (1.0,),
        "limits_deg": ((-90, 90),),
        "goal_deg": (60,),
        "obstacle": (0.8 * np.cos(np.radians(-40)), 0.8 * np.sin(np.radians(-40)), 0.0),
        "step_deg": 5.0,
    },
    2: {
        "links": (0.6, 0.4),
        "limits_deg": ((-90, 90), (-150, 150)),
        "goal_deg": (60, 60),
        "obstacle": (0.55, 0.80, 0.0),
        "step_deg": 5.0,
    },
}
"""Projects 1-2: link lengths (m), joint limits, goal pose (its effector position is
the goal), obstacle centre, joint step. Start: all joints at 0 (arm along +x).
Project 2's obstacle blocks the direct (diagonal) joint path: 15 actions instead of 12."""


def load_kuka_yaml() -> dict[str, Any]:
    """The KR16-2 chain of ``whsim/data/robots/kuka_kr16_2.yaml`` as plain data."""
    from ruamel.yaml import YAML

    text = resources.files("whsim").joinpath("data/robots/kuka_kr16_2.yaml").read_text()
    return YAML(typ="safe").load(text)


def _rot(axis: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Rotation matrices about unit ``axis`` by angles ``q`` (radians), ``(*q.shape, 3, 3)``."""
    x, y, z = axis
    c, s = np.cos(q), np.sin(q)
    v = 1.0 - c
    r = np.empty((*q.shape, 3, 3))
    r[..., 0, 0] = c + x * x * v
    r[..., 0, 1] = x * y * v - z * s
    r[..., 0, 2] = x * z * v + y * s
    r[..., 1, 0] = y * x * v + z * s
    r[..., 1, 1] = c + y * y * v
    r[..., 1, 2] = y * z * v - x * s
    r[..., 2, 0] = z * x * v - y * s
    r[..., 2, 1] = z * y * v + x * s
    r[..., 2, 2] = c + z * z * v
    return r


@dataclass(frozen=True)
class Chain:
    """A serial chain of revolute joints: ``T_i = Trans(xyz_i) Rot(axis_i, q_i)``.

    Attributes:
        origins: ``(n, 3)`` joint origins, each in its parent's frame.
        axes: ``(n, 3)`` unit joint axes, each in its own frame.
        tip: ``(3,)`` the end effector (flange) in the last joint's frame.
        n_controlled: Joints driven by the angles passed to :meth:`points`; the
            rest are held at 0.
    """

    origins: np.ndarray
    axes: np.ndarray
    tip: np.ndarray
    n_controlled: int

    def __post_init__(self) -> None:
        zero = self.points(np.zeros(self.n_controlled))
        lengths = np.linalg.norm(np.diff(zero, axis=0), axis=1)
        keep = [0] + [i + 1 for i in range(len(lengths)) if lengths[i] > 1e-9]
        object.__setattr__(self, "_keep", np.array(keep))

    def points(self, q: np.ndarray) -> np.ndarray:
        """Positions of every joint origin and the tip, vectorised over leading axes.

        Args:
            q: ``(..., n_controlled)`` joint angles, radians (chain convention).

        Returns:
            ``(..., n + 1, 3)``: joint 1 .. n origins, then the tip.
        """
        q = np.asarray(q, dtype=np.float64)
        batch = q.shape[:-1]
        n = len(self.origins)
        rot = np.broadcast_to(np.eye(3), (*batch, 3, 3))
        pos = np.zeros((*batch, 3))
        out = np.empty((*batch, n + 1, 3))
        for i in range(n):
            pos = pos + np.einsum("...ij,j->...i", rot, self.origins[i])
            out[..., i, :] = pos
            qi = q[..., i] if i < self.n_controlled else np.zeros(batch)
            rot = rot @ _rot(self.axes[i], qi)
        out[..., n, :] = pos + np.einsum("...ij,j->...i", rot, self.tip)
        return out

    def segments(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Link segments ``(starts, ends)``, each ``(..., m, 3)``; zero-length links dropped."""
        return self.segments_of(self.points(q))

    def segments_of(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`segments` from :meth:`points`' output."""
        sel = pts[..., self._keep, :]
        return sel[..., :-1, :], sel[..., 1:, :]


def kuka_chain(data: dict[str, Any] | None = None) -> Chain:
    """The KR16-2 chain A1..A6 + flange from the YAML; A1-A5 controlled."""
    data = load_kuka_yaml() if data is None else data
    names = ["base_to_a1", "a1_to_a2", "a2_to_a3", "a3_to_a4", "a4_to_a5", "a5_to_a6"]
    origins = np.array([data[k]["xyz"] for k in names], dtype=np.float64)
    axes = np.array([data[k]["axis"] for k in names], dtype=np.float64)
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    tip = np.array(data["a6_to_flange"]["xyz"], dtype=np.float64)
    return Chain(origins, axes, tip, n_controlled=5)


def planar_chain(links: tuple[float, ...]) -> Chain:
    """A planar arm in z = 0: joints about +z, link lengths ``links`` (m)."""
    n = len(links)
    origins = np.zeros((n, 3))
    for i in range(1, n):
        origins[i, 0] = links[i - 1]
    axes = np.tile([0.0, 0.0, 1.0], (n, 1))
    return Chain(origins, axes, np.array([links[-1], 0.0, 0.0]), n_controlled=n)


def action_table(n_joints: int) -> np.ndarray:
    """Seed 002 Eq. 8: ``(3^n, n)`` int increments; row 0 all +1, last joint fastest."""
    digits = np.indices((3,) * n_joints).reshape(n_joints, -1).T
    return (1 - digits).astype(np.int64)


def action_increments(index: int, n_joints: int) -> np.ndarray:
    """The increments ``(n,)`` in ``{-1, 0, +1}`` of action ``index`` (Eq. 8)."""
    if not 0 <= int(index) < 3**n_joints:
        raise ValueError(f"action index must be in [0, {3**n_joints}), got {index}")
    digits = np.unravel_index(int(index), (3,) * n_joints)
    return 1 - np.array(digits, dtype=np.int64)


def action_index(increments: Any) -> int:
    """The Eq. 8 index of ``increments`` (a sequence of -1/0/+1)."""
    inc = np.asarray(increments, dtype=np.int64).reshape(-1)
    if np.any(np.abs(inc) > 1):
        raise ValueError(f"increments must be -1, 0 or +1, got {inc.tolist()}")
    return int(np.ravel_multi_index(tuple(1 - inc), (3,) * len(inc)))


def segment_point_distance(a: np.ndarray, b: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Distance from point ``p`` to segments ``a -> b`` (``(..., 3)`` arrays)."""
    ab = b - a
    denom = np.maximum(np.sum(ab * ab, axis=-1), 1e-18)
    t = np.clip(np.sum((p - a) * ab, axis=-1) / denom, 0.0, 1.0)
    closest = a + t[..., None] * ab
    return np.linalg.norm(p - closest, axis=-1)


def _unit(v: np.ndarray) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v / n if n > 1e-12 else np.zeros_like(v)


def shaping(
    reward: str, p_ef: np.ndarray, p_next: np.ndarray, goal: np.ndarray, obstacle: np.ndarray
) -> float:
    """The dense part of r1/r2/r3 for a move of the effector ``p_ef -> p_next``.

    r1 (Eq. 4): ``k (-k1 |p_sp - p'| + k2 |p_obs - p'| + c)``.
    r2 (Eq. 5): ``k_s sign(approach to goal) + k_o sign(distancing from the obstacle)``,
    the obstacle term 0 beyond ``r_infl``.
    r3 (Eq. 6): ``k_s n_disp . n_goal - k_o n_disp . n_obs`` (unit vectors from
    ``p_ef``), the obstacle term 0 beyond ``r_infl``; 0 when the effector does not move.
    """
    d_goal = float(np.linalg.norm(goal - p_next))
    d_obs = float(np.linalg.norm(obstacle - p_next))
    if reward == "r1":
        return R1_K * (-R1_K1 * d_goal + R1_K2 * d_obs + R1_C)
    if reward == "r2":
        d_goal0 = float(np.linalg.norm(goal - p_ef))
        d_obs0 = float(np.linalg.norm(obstacle - p_ef))
        r_sp = 0.0 if abs(d_goal - d_goal0) <= EQUAL_TOL else (1.0 if d_goal < d_goal0 else -1.0)
        if d_obs > R_INFL or abs(d_obs - d_obs0) <= EQUAL_TOL:
            r_ob = 0.0
        else:
            r_ob = 1.0 if d_obs > d_obs0 else -1.0
        return K_S * r_sp + K_O * r_ob
    if reward == "r3":
        n_disp = _unit(p_next - p_ef)
        r_sp = float(n_disp @ _unit(goal - p_ef))
        r_ob = 0.0 if d_obs > R_INFL else -float(n_disp @ _unit(obstacle - p_ef))
        return K_S * r_sp + K_O * r_ob
    raise ValueError(f"reward must be 'r1', 'r2' or 'r3', got {reward!r}")


class ArmEnv(gym.Env[np.ndarray, int]):
    """Seed 002's positioning task: move the effector to the goal, avoid the obstacle.

    **Projects.** 1: 1-DOF planar arm (link 1 m, joint range [-90, 90] deg, goal
    at 60 deg, obstacle 0.8 m out at -40 deg). 2: 2-DOF planar arm (links 0.6
    and 0.4 m, ranges [-90, 90] and [-150, 150] deg, goal the effector at (60,
    60) deg, obstacle (0.55, 0.80) next to the direct sweep: the
    shortest collision-free path is 15 actions instead of 12). Both step 5 deg, no
    table. 3: KUKA KR16, A1-A5, 1 deg steps, Table 1's implemented limits, goal
    (1.05, 0.45, 0.75), obstacle (1.05, -0.55, 0.75). 4: as 3 with goal and
    obstacle drawn uniformly per reset from W (section 6.2), at least
    :data:`MIN_SEPARATION` apart.

    **Collision** (terminates, ``P_collision``): a link segment comes within
    :data:`OBSTACLE_RADIUS` + :data:`CLEARANCE` of the obstacle centre (exact
    point-segment distance), a link point below :data:`TABLE_Z` + clearance
    (KUKA; segments from A1 on, the static pedestal excluded), or, with
    ``wall=True`` (section 6.1.2), the effector within clearance of the wall
    slab between the start and the goal.

    **Joint limits** (terminates, ``P_joint``): an action that would take a
    joint past its limit is not applied (the arm stays) and ends the episode.

    **Info.** ``is_success``, ``collision`` (``None``/``"obstacle"``/``"table"``/
    ``"wall"``), ``joint_limit``, ``distance`` (effector to goal), ``effector``.

    Args:
        project: 1, 2, 3 or 4.
        reward: ``"r1"``, ``"r2"`` or ``"r3"``.
        wall: Add section 6.1.2's wall (KUKA projects only).
        max_steps: T (70).
        goal_tolerance: Metres.
        step_deg: Joint increment; ``None``: 5 deg (projects 1-2) or 1 deg (3-4).
        goal: Override the goal position (projects 2-4; xyz).
        obstacle: Override the obstacle centre (xyz).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}

    def __init__(
        self,
        project: int = 3,
        reward: str = "r3",
        wall: bool = False,
        max_steps: int = MAX_STEPS,
        goal_tolerance: float = GOAL_TOLERANCE,
        step_deg: float | None = None,
        goal: tuple[float, float, float] | None = None,
        obstacle: tuple[float, float, float] | None = None,
    ) -> None:
        if project not in (1, 2, 3, 4):
            raise ValueError(f"project must be 1, 2, 3 or 4, got {project}")
        if reward not in ("r1", "r2", "r3"):
            raise ValueError(f"reward must be 'r1', 'r2' or 'r3', got {reward!r}")
        if wall and project < 3:
            raise ValueError("the wall (seed 002 section 6.1.2) exists only in projects 3-4")
        self.project = int(project)
        self.reward_name = reward
        self.wall = bool(wall)
        self.max_steps = int(max_steps)
        self.goal_tolerance = float(goal_tolerance)
        if self.project <= 2:
            spec = PLANAR[self.project]
            self.chain = planar_chain(spec["links"])
            self.limits_deg = np.array(spec["limits_deg"], dtype=np.float64)
            self.offset_deg = np.zeros(len(spec["links"]))
            self.step_deg = float(spec["step_deg"] if step_deg is None else step_deg)
            self.table_z: float | None = None
            g = self.chain.points(np.radians(np.array(spec["goal_deg"], dtype=float)))[-1]
            self._fixed_goal = np.array(goal if goal is not None else g, dtype=np.float64)
            self._fixed_obstacle = np.array(
                obstacle if obstacle is not None else spec["obstacle"], dtype=np.float64
            )
        else:
            data = load_kuka_yaml()
            self.chain = kuka_chain(data)
            lim = data["seed_002_table_1_implemented_limits_deg"]
            self.limits_deg = np.array([lim[f"A{i}"] for i in range(1, 6)], dtype=np.float64)
            self.offset_deg = np.array(KUKA_URDF_OFFSET_DEG)
            self.step_deg = float(1.0 if step_deg is None else step_deg)
            self.table_z = TABLE_Z
            self._fixed_goal = np.array(goal if goal is not None else KUKA_GOAL, dtype=np.float64)
            self._fixed_obstacle = np.array(
                obstacle if obstacle is not None else KUKA_OBSTACLE, dtype=np.float64
            )
        self._random_config = self.project == 4 and goal is None and obstacle is None
        self.n_joints = len(self.limits_deg)
        self.actions = action_table(self.n_joints)
        self.k_low = np.ceil(self.limits_deg[:, 0] / self.step_deg).astype(np.int64)
        self.k_high = np.floor(self.limits_deg[:, 1] / self.step_deg).astype(np.int64)
        self.k_start = np.zeros(self.n_joints, dtype=np.int64)
        self.action_space = spaces.Discrete(len(self.actions))
        lim_rad = np.radians(self.limits_deg)
        low = np.concatenate([lim_rad[:, 0], np.full(6, -5.0)]).astype(np.float32)
        high = np.concatenate([lim_rad[:, 1], np.full(6, 5.0)]).astype(np.float32)
        self.observation_space = spaces.Box(low, high, dtype=np.float32)
        self.goal = self._fixed_goal.copy()
        self.obstacle = self._fixed_obstacle.copy()
        self._k = self.k_start.copy()
        self._steps = 0
        self._p = self.effector()

    # -- geometry ---------------------------------------------------------------

    def theta_deg(self, k: np.ndarray | None = None) -> np.ndarray:
        """Joint angles in degrees (seed convention) of step counts ``k`` (default: now)."""
        return (self._k if k is None else np.asarray(k)) * self.step_deg

    def chain_angles(self, theta_deg: np.ndarray) -> np.ndarray:
        """Seed-convention degrees -> chain (URDF) radians, vectorised."""
        return np.radians(np.asarray(theta_deg, dtype=np.float64) + self.offset_deg)

    def effector(self, theta_deg: np.ndarray | None = None) -> np.ndarray:
        """End-effector (flange) position(s) for ``theta_deg`` (``(..., n)``; default: now)."""
        th = self.theta_deg() if theta_deg is None else theta_deg
        return self.chain.points(self.chain_angles(th))[..., -1, :]

    def collision(self, theta_deg: np.ndarray, pts: np.ndarray | None = None) -> str | None:
        """What the arm at ``theta_deg`` collides with, or ``None`` (``pts``: its points)."""
        if pts is None:
            pts = self.chain.points(self.chain_angles(theta_deg))
        a, b = self.chain.segments_of(pts)
        if np.any(segment_point_distance(a, b, self.obstacle) < OBSTACLE_RADIUS + CLEARANCE):
            return "obstacle"
        if self.table_z is not None and min(a[..., 2].min(), b[..., 2].min()) < (
            self.table_z + CLEARANCE
        ):
            return "table"
        if self.wall:
            tip = b[-1]
            gap = np.maximum(np.maximum(np.array(WALL_LOW) - tip, tip - np.array(WALL_HIGH)), 0.0)
            if float(np.linalg.norm(gap)) < CLEARANCE:
                return "wall"
        return None

    def state_index(self, k: np.ndarray | None = None) -> int:
        """A dense integer index of the joint grid position (for tabular Q)."""
        k = self._k if k is None else np.asarray(k)
        return int(np.ravel_multi_index(tuple(k - self.k_low), tuple(self.k_high - self.k_low + 1)))

    @property
    def n_states(self) -> int:
        """Number of joint grid positions (tabular state count)."""
        return int(np.prod(self.k_high - self.k_low + 1))

    def _obs(self) -> np.ndarray:
        th = np.radians(self.theta_deg())
        return np.concatenate([th, self.goal, self.obstacle]).astype(np.float32)

    def _draw_config(self) -> None:
        low, high = np.array(KUKA_W_LOW), np.array(KUKA_W_HIGH)
        self.goal = self.np_random.uniform(low, high)
        while True:
            self.obstacle = self.np_random.uniform(low, high)
            if np.linalg.norm(self.obstacle - self.goal) >= MIN_SEPARATION:
                break

    # -- gym API ----------------------------------------------------------------

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Back to the start pose; project 4 draws a new goal and obstacle.

        ``options`` may hold ``goal`` and ``obstacle`` (xyz) for this episode.
        """
        super().reset(seed=seed)
        self._k = self.k_start.copy()
        self._steps = 0
        if self._random_config:
            self._draw_config()
        else:
            self.goal, self.obstacle = self._fixed_goal.copy(), self._fixed_obstacle.copy()
        if options:
            if "goal" in options:
                self.goal = np.array(options["goal"], dtype=np.float64)
            if "obstacle" in options:
                self.obstacle = np.array(options["obstacle"], dtype=np.float64)
        p = self._p = self.effector()
        return self._obs(), {"distance": float(np.linalg.norm(self.goal - p)), "effector": p.copy()}

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Apply action ``action`` (Eq. 8 index); returns the Gymnasium 5-tuple."""
        a = int(action)
        if not 0 <= a < len(self.actions):
            raise ValueError(f"action must be in [0, {len(self.actions)}), got {action}")
        p_ef = self._p
        k_new = self._k + self.actions[a]
        joint_limit = bool(np.any(k_new < self.k_low) or np.any(k_new > self.k_high))
        if not joint_limit:
            self._k = k_new
        self._steps += 1
        pts = self.chain.points(self.chain_angles(self.theta_deg()))
        p_next = self._p = pts[-1]
        hit = None if joint_limit else self.collision(self.theta_deg(), pts)
        dist = float(np.linalg.norm(self.goal - p_next))
        success = hit is None and not joint_limit and dist < self.goal_tolerance
        reward = shaping(self.reward_name, p_ef, p_next, self.goal, self.obstacle)
        if success:
            reward += B_GOAL
        if joint_limit:
            reward += P_JOINT
        if hit is not None:
            reward += P_COLLISION
        terminated = bool(success or joint_limit or hit is not None)
        truncated = bool(not terminated and self._steps >= self.max_steps)
        info = {
            "is_success": bool(success),
            "collision": hit,
            "joint_limit": joint_limit,
            "distance": dist,
            "effector": p_next.copy(),
        }
        return self._obs(), float(reward), terminated, truncated, info


# ------------------------------------------------------------ rollouts
# Here, beside the env, because the pick station (core) and the arm lab both
# roll a trained arm policy out.
def greedy_rollout(env: Any, policy: Any, options: dict[str, Any] | None = None, seed: int = 0):
    """One greedy episode; returns ``(success, steps, effector path (k, 3), final info)``."""
    obs, info = env.reset(seed=seed, options=options)
    path = [info["effector"]]
    steps = 0
    while True:
        obs, _, term, trunc, info = env.step(policy(obs))
        steps += 1
        path.append(info["effector"])
        if term or trunc:
            return bool(info["is_success"]), steps, np.array(path), info


def sampler(agent: Any, rng: np.random.Generator) -> Any:
    """``obs -> a ~ pi(.|obs)`` of a REINFORCE agent, drawing from ``rng`` (not the agent's)."""

    def act(obs: Any) -> int:
        p = agent.action_distribution(obs)
        return int(min(np.searchsorted(np.cumsum(p), rng.random() * p.sum()), len(p) - 1))

    return act
