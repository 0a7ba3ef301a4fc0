"""Gymnasium environments built on the whsim world (and the goal-conditioned BitFlip).

Importing this package registers the ids:

* ``whsim/GridNav-v0``: :class:`~whsim.envs.gridnav.GridNavEnv` (kwargs
  ``layout``, ``obs``, ``reward``, ``humans``, ``sensor_fault``,
  ``max_steps``, ``stay``, ``start``, ``goal``, ...).
* ``whsim/BitFlip-v0``: :class:`~whsim.envs.bitflip.BitFlipEnv` (kwarg ``n``).
* ``whsim/Dispatch-v0``: :class:`~whsim.envs.dispatch.DispatchEnv` (kwargs
  ``scenario``, ``method``, ``episode_steps``, ``obs``, ``day``, ``seed``):
  seed 000's super-agent moving the whole fleet through the SimPy day.
* ``whsim/Arm-v0``: :class:`~whsim.envs.arm.ArmEnv` (kwargs ``project`` 1-4,
  ``reward`` r1/r2/r3, ``wall``, ...): seed 002's manipulator positioning lab.
* ``whsim/Maze-v0``: :class:`~whsim.envs.maze.MazeEnv` (kwargs ``level``,
  ``method``, ``theta_deg``, ``timeout_ticks``): seed 004's two-IR-sensor
  robot in three wall mazes.

Without the import, ``gymnasium.make("whsim.envs:whsim/GridNav-v0")`` imports
it first. Without Gymnasium (the core install) the package still imports, so
the learned navigators can use :mod:`whsim.envs.features`; the envs need the
``learn`` extra.
"""

from __future__ import annotations

try:
    import gymnasium
except ImportError:  # core install: features only
    gymnasium = None

__all__ = [
    "ENV_IDS",
    "ArmEnv",
    "BitFlipEnv",
    "DispatchEnv",
    "GridNavEnv",
    "MazeEnv",
    "register_envs",
]

ENV_IDS = {
    "whsim/GridNav-v0": "whsim.envs.gridnav:GridNavEnv",
    "whsim/BitFlip-v0": "whsim.envs.bitflip:BitFlipEnv",
    "whsim/Dispatch-v0": "whsim.envs.dispatch:DispatchEnv",
    "whsim/Arm-v0": "whsim.envs.arm:ArmEnv",
    "whsim/Maze-v0": "whsim.envs.maze:MazeEnv",
}


def register_envs() -> None:
    """Register the whsim env ids with Gymnasium; a no-op for ids already there.

    Raises:
        ModuleNotFoundError: Gymnasium is not installed (``pip install 'whsim[learn]'``).
    """
    if gymnasium is None:
        raise ModuleNotFoundError("the whsim envs need gymnasium: pip install 'whsim[learn]'")
    for env_id, entry_point in ENV_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(env_id, entry_point=entry_point)


if gymnasium is not None:
    from whsim.envs.arm import ArmEnv
    from whsim.envs.bitflip import BitFlipEnv
    from whsim.envs.dispatch import DispatchEnv
    from whsim.envs.gridnav import GridNavEnv
    from whsim.envs.maze import MazeEnv

    register_envs()
