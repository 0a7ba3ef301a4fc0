"""The pick station: seed 002's learned arm sets an order's handling time at an entrance.

Seed 002 (section 6.2, project 4) trains the KUKA KR16 to move its effector to
a goal drawn from the workspace W. Here that goal is the item of an order in
the tote at the station: a loaded robot reaching a station entrance waits while
the arm reaches the item, and the order is fulfilled after

    handling seconds = arm actions to the goal x ``seconds_per_action``

(one action moves A1-A5 by one degree each, Eq. 8; ``seconds_per_action``
is the scenario's, 0.5 s by default, a chosen figure: seed 002 gives no
actuation time). The actions come from a trained arm policy, never from a
formula: :func:`build_table` rolls the policy out on ``samples`` goal draws
(project 4: draws of W, ``reset(seed=TABLE_SEED * 1_000_003 + i)``; project
3: its one fixed goal) and records each rollout's actions. A rollout that
does not reach the goal in T = 70 actions (a timeout, a collision or a joint
limit) counts as :data:`FAIL_ACTIONS` actions (chosen: the arm gives up after
T actions and a person picks the item, taken as no extra time); the table
keeps the failure share so reports can show it.

Each order of a day then draws one table entry, uniformly, from the day's
pick-station stream (:func:`whsim.demand.pick_station_stream`) before the day
starts, so policies compared on one day see the same handling times (common
random numbers). The ticks are ``ceil(seconds / step_seconds)``.

Models: a REINFORCE or DQN agent file of :mod:`policies.learning` (as written
by ``whsim experiment arm-kuka --model-dir DIR``), read with
``torch.load(weights_only=True)``; REINFORCE's policy is stochastic (seed 002
Algorithm 1) and is sampled with the table's own generator, DQN acts greedily.
``model: default`` is the shipped project-4 DQN model
(``whsim/data/arm/arm_p4_dqn.pt``, 420 KB: the best checkpoint of ``whsim
experiment arm-kuka --project 4 --algo dqn --dqn-epochs 800 --model-dir DIR``,
report reports/experiments/arm-kuka-p4-dqn-800). It reaches the goal on 0.31
of that report's 100 held-out draws and on 0.38 of the 200 table draws
(measured): project 4 does not converge here (nor for REINFORCE in the seed),
so most handling times are the :data:`FAIL_ACTIONS` cap; a project-3 model
(fixed goal, reached reliably) can be given instead with ``model:``.
torch is needed only when a scenario sets ``pick_station``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from whsim.errors import ModelFileError, ScenarioError, WhsimError

if TYPE_CHECKING:
    from whsim.layout import Layout
    from whsim.scenario import Scenario

__all__ = [
    "DEFAULT_MODEL",
    "FAIL_ACTIONS",
    "TABLE_SEED",
    "HandlingTable",
    "build_table",
    "day_handling",
    "load_arm_policy",
    "resolve_model",
    "station_cells",
]

DEFAULT_MODEL = "data/arm/arm_p4_dqn.pt"
"""The shipped arm policy, relative to the whsim package."""
FAIL_ACTIONS = 70
"""Actions a rollout that misses the goal costs: T of seed 002 Table 2 (chosen)."""
TABLE_SEED = 0
"""Seed of the table's goal draws and of a stochastic policy's sampling."""


@dataclass(frozen=True)
class HandlingTable:
    """Arm actions per goal draw, from rolling a learned policy out.

    Attributes:
        actions: ``(samples,)`` actions of each rollout (:data:`FAIL_ACTIONS` when missed).
        success: ``(samples,)`` whether the rollout reached the goal.
        project: Seed 002 test project the model was trained on (3 or 4).
        algo: ``"reinforce"`` or ``"dqn"``.
        model: The model file.
    """

    actions: np.ndarray
    success: np.ndarray
    project: int
    algo: str
    model: str

    def seconds(self, seconds_per_action: float) -> np.ndarray:
        """Handling seconds of each table entry."""
        return self.actions * float(seconds_per_action)

    def ticks(self, seconds_per_action: float, step_seconds: float) -> np.ndarray:
        """Handling ticks of each entry: ``ceil(seconds / step_seconds)``."""
        raw = self.seconds(seconds_per_action) / float(step_seconds)
        return np.ceil(raw - 1e-9).astype(np.int64)

    def summary(self, seconds_per_action: float) -> dict[str, Any]:
        """Plain figures for reports."""
        sec = self.seconds(seconds_per_action)
        return {
            "model": self.model,
            "project": self.project,
            "algo": self.algo,
            "samples": len(self.actions),
            "success_share": float(self.success.mean()),
            "mean_actions": float(self.actions.mean()),
            "mean_seconds": float(sec.mean()),
            "p90_seconds": float(np.quantile(sec, 0.9)),
        }


def _need_torch() -> None:
    try:
        import torch  # noqa: F401
    except ImportError:
        raise WhsimError(
            "scenario field 'pick_station' needs torch for the learned arm policy; "
            "install it with `pip install whsim[learn]` (or remove pick_station)"
        ) from None


def resolve_model(model: str, base_dir: Path | None = None) -> Path:
    """The model file of ``pick_station.model`` (``default``: the shipped one)."""
    if model == "default":
        return Path(str(resources.files("whsim").joinpath(DEFAULT_MODEL)))
    path = Path(model).expanduser()
    if not path.is_absolute() and base_dir is not None:
        path = base_dir / path
    if not path.is_file():
        raise ScenarioError(
            f"pick_station.model: no such file {str(path)!r}; give a .pt file written by "
            "`whsim experiment arm-kuka --model-dir DIR`, or 'default'"
        )
    return path


def load_arm_policy(path: str | Path) -> tuple[Any, dict[str, Any]]:
    """An arm agent from a REINFORCE or DQN file, and what it was trained on.

    Returns:
        ``(agent, info)``; ``info`` has ``algo``, ``project``, ``reward``, ``wall``.

    Raises:
        WhsimError: torch is missing. ModelFileError: not an arm model file.
    """
    _need_torch()
    from whsim import modelfile

    path = Path(path)
    # SHA check and a one-line error for anything torch cannot read (a text
    # file, a truncated or edited archive).
    data, _ = modelfile.read_torch(path)
    fmt = data.get("format") if isinstance(data, dict) else None
    if fmt == "whsim.reinforce":
        from policies.learning.reinforce import ReinforceAgent

        agent, algo = ReinforceAgent.load(path), "reinforce"
        schema = agent.schema or {}
    elif fmt == "whsim.dqn":
        from policies.learning.dqn import DQNAgent

        agent, algo = DQNAgent.load(path, obs_dim=11, n_actions=243), "dqn"
        schema = agent.obs_schema
    else:
        raise ModelFileError(f"{path}: format {fmt!r} is not a whsim REINFORCE or DQN model")
    if schema.get("env") != "whsim/Arm-v0" or int(schema.get("project", 0)) not in (3, 4):
        raise ModelFileError(
            f"{path}: not a KUKA arm policy (schema {schema!r}); train one with "
            "`whsim experiment arm-kuka --model-dir DIR`"
        )
    info = {
        "algo": algo,
        "project": int(schema["project"]),
        "reward": str(schema.get("reward", "r3")),
        "wall": bool(schema.get("wall", False)),
    }
    return agent, info


@lru_cache(maxsize=8)
def _cached_table(path: str, mtime: float, samples: int) -> HandlingTable:
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # tiny forward passes: threads only contend (10x slower)
    try:
        return _rollouts(path, samples)
    finally:
        torch.set_num_threads(threads)


def _rollouts(path: str, samples: int) -> HandlingTable:
    from whsim.envs.arm import ArmEnv, greedy_rollout, sampler

    agent, info = load_arm_policy(path)
    if info["algo"] == "reinforce":
        policy = sampler(agent, np.random.default_rng([TABLE_SEED, 5]))
    else:
        policy = agent.greedy
    env = ArmEnv(project=info["project"], reward=info["reward"], wall=info["wall"])
    actions = np.empty(samples, dtype=np.int64)
    success = np.empty(samples, dtype=bool)
    for i in range(samples):
        ok, steps, _, _ = greedy_rollout(env, policy, None, seed=TABLE_SEED * 1_000_003 + i)
        success[i] = ok
        actions[i] = steps if ok else FAIL_ACTIONS
    actions.flags.writeable = False
    success.flags.writeable = False
    return HandlingTable(actions, success, info["project"], info["algo"], path)


def build_table(model: str | Path, samples: int) -> HandlingTable:
    """Roll the arm policy in ``model`` out on ``samples`` goal draws (cached per file).

    Raises:
        WhsimError: torch is missing. ModelFileError: the file is not an arm model.
        ValueError: ``samples`` < 1.
    """
    if int(samples) < 1:
        raise ValueError(f"samples must be >= 1, got {samples}")
    _need_torch()
    p = Path(model)
    if not p.is_file():
        raise ScenarioError(f"pick_station.model: no such file {str(p)!r}")
    try:
        return _cached_table(str(p.resolve()), p.stat().st_mtime, int(samples))
    except ModelFileError as exc:
        # Name the scenario field, in one line: the message already names the file.
        raise ModelFileError(f"pick_station.model: {exc}") from None


def station_cells(scenario: Scenario, layout: Layout) -> np.ndarray:
    """Cell ids of the scenario's pick-station entrances."""
    spec = scenario.pick_station
    if spec is None:
        return np.empty(0, dtype=np.int64)
    if spec.entrances == "all":
        return np.asarray(layout.entrances, dtype=np.int64).copy()
    return np.array([layout.cell_at(int(r), int(c)) for r, c in spec.entrances], dtype=np.int64)


def day_handling(
    scenario: Scenario, layout: Layout, n_orders: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """A day's station cells and one handling time (ticks) per arrival.

    Each arrival draws one entry of the learned table uniformly from ``rng``
    (the day's pick-station stream), before the day starts.
    """
    spec = scenario.pick_station
    if spec is None:
        raise ValueError("the scenario has no pick_station")
    _need_torch()
    table = build_table(resolve_model(spec.model, scenario.base_dir), spec.samples)
    ticks = table.ticks(spec.seconds_per_action, scenario.step_seconds)
    picks = rng.integers(0, len(ticks), size=int(n_orders))
    return station_cells(scenario, layout), ticks[picks]
