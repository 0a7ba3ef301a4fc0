"""Hindsight Experience Replay (Andrychowicz et al. 2017, NeurIPS).

An episode of a goal-conditioned env is replayed with other goals: the goals
the agent did achieve. Observations are Gymnasium goal dicts with keys
``observation``, ``achieved_goal`` and ``desired_goal``, and the env exposes a
vectorised ``compute_reward(achieved_goal, desired_goal, info)`` over a
leading batch axis (Gymnasium-Robotics ``GoalEnv``, SB3 ``HerReplayBuffer``).

Index convention. An episode of length ``T`` is transitions ``t = 0..T-1``,
transition ``t`` being ``(s_t, a_t, r_t, s_{t+1})``; ``ag_{t+1}`` is
``next_obs["achieved_goal"]`` of transition ``t``, the goal achieved by taking
``a_t``. Strategy ``"future"`` relabels transition ``t`` with ``k`` goals
``ag_{t'+1}``, ``t'`` drawn uniformly with replacement from ``{t, ..., T-1}``
(i.e. achieved goals of states ``s_{t+1} .. s_T`` of the same episode; the
state reached by this very transition included, as in the paper's code and
SB3). Strategy ``"final"`` relabels every transition once with ``ag_T``.
The relabelled reward is ``compute_reward(ag_{t+1}, g', info_t)``.

Seed 000 (Extensions) replays the paper's bit-flipping result at n = 11 with
DDQN + HER; :func:`flatten_goal_obs` turns a goal dict into the
``observation ++ desired_goal`` vector such a DQN takes.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from types import MappingProxyType
from typing import Any, Literal, NamedTuple

import numpy as np
from numpy.typing import DTypeLike, NDArray

from policies.learning.replay import ReplayBuffer

__all__ = [
    "ComputeReward",
    "GoalTransition",
    "HerRelabeler",
    "add_to_buffer",
    "flatten_goal_obs",
]

GoalObs = Mapping[str, Any]
"""A goal-env observation: ``observation``, ``achieved_goal``, ``desired_goal``."""

ComputeReward = Callable[[NDArray, NDArray, Any], NDArray]
"""``compute_reward(achieved (B, *g), desired (B, *g), infos (B,)) -> (B,)``."""

TerminalFn = Callable[[NDArray, NDArray, Any], NDArray]
"""Same signature as :data:`ComputeReward`, returning booleans."""

_KEYS = ("observation", "achieved_goal", "desired_goal")


class GoalTransition(NamedTuple):
    """One step of a goal-conditioned episode.

    Attributes:
        obs: Goal dict before the step.
        action: The action taken.
        reward: Reward for ``desired_goal`` of ``obs``.
        next_obs: Goal dict after the step; its ``achieved_goal`` is the goal
            this step achieved.
        terminated: True where the MDP ended.
        truncated: True where a time limit cut the episode.
        info: The step's info dict (passed to ``compute_reward``).
    """

    obs: GoalObs
    action: Any
    reward: float
    next_obs: GoalObs
    terminated: bool
    truncated: bool
    info: Mapping[str, Any] = MappingProxyType({})


def flatten_goal_obs(obs: GoalObs, dtype: DTypeLike = np.float32) -> NDArray:
    """Concatenate ``observation`` and ``desired_goal`` into one flat vector.

    Args:
        obs: A goal dict.
        dtype: Output dtype.

    Returns:
        ``concat(observation.ravel(), desired_goal.ravel())``.

    Raises:
        KeyError: If a key is missing.
    """
    missing = [k for k in ("observation", "desired_goal") if k not in obs]
    if missing:
        raise KeyError(f"flatten_goal_obs: goal dict lacks {missing}; got keys {sorted(obs)}")
    return np.concatenate(
        [
            np.asarray(obs["observation"], dtype=dtype).reshape(-1),
            np.asarray(obs["desired_goal"], dtype=dtype).reshape(-1),
        ]
    )


def _with_goal(obs: GoalObs, goal: NDArray) -> dict[str, Any]:
    out = {k: np.array(v, copy=True) for k, v in obs.items()}
    out["desired_goal"] = np.array(goal, copy=True)
    return out


class HerRelabeler:
    """Turns one finished episode into original plus hindsight transitions.

    Relabelled transitions copy ``obs``, ``action``, ``truncated`` and
    ``info`` from the original, swap ``desired_goal`` in both ``obs`` and
    ``next_obs`` for the new goal and recompute the reward with
    ``compute_reward`` (one vectorised call per episode). ``terminated`` is
    the original flag unless ``terminal_fn`` is given, in which case it is
    ``terminal_fn(ag_{t+1}, g', info)`` (for envs that end on success).

    Output order: for each ``t``, the original transition, then its relabels.
    So ``"future"`` yields ``T * (1 + k)`` transitions and ``"final"``
    ``2 * T`` (one relabel each: copies of the one final goal add nothing).

    Args:
        compute_reward: The env's vectorised reward function.
        strategy: ``"future"`` or ``"final"``.
        k: Relabels per transition for ``"future"`` (paper: 4); must be >= 0.
        rng: The generator future goals are drawn from.
        terminal_fn: Optional vectorised termination for relabelled goals.
    """

    def __init__(
        self,
        compute_reward: ComputeReward,
        strategy: Literal["future", "final"] = "future",
        k: int = 4,
        *,
        rng: np.random.Generator,
        terminal_fn: TerminalFn | None = None,
    ) -> None:
        if strategy not in ("future", "final"):
            raise ValueError(f"HER strategy: must be 'future' or 'final', got {strategy!r}")
        if int(k) < 0:
            raise ValueError(f"HER k: must be >= 0, got {k}")
        if not isinstance(rng, np.random.Generator):
            raise TypeError(
                f"rng: expected a numpy.random.Generator, got {type(rng).__name__}; "
                "use numpy.random.default_rng(seed)"
            )
        self._compute_reward = compute_reward
        self._strategy = strategy
        self._k = int(k)
        self._rng = rng
        self._terminal_fn = terminal_fn

    @property
    def strategy(self) -> str:
        """``"future"`` or ``"final"``."""
        return self._strategy

    @property
    def k(self) -> int:
        """Relabels per transition under ``"future"``."""
        return self._k

    def goal_sources(self, episode_length: int) -> NDArray[np.int64]:
        """Transition indices ``t'`` whose ``ag_{t'+1}`` relabels each step.

        Returns:
            Shape ``(T, k)`` for ``"future"`` with row ``t`` drawn uniformly
            from ``[t, T)``; shape ``(T, 1)`` filled with ``T - 1`` for
            ``"final"``. Draws from the relabeler's generator.
        """
        n = int(episode_length)
        if self._strategy == "final":
            return np.full((n, 1), n - 1, dtype=np.int64)
        t = np.arange(n, dtype=np.int64)[:, None]
        return self._rng.integers(t, n, size=(n, self._k), dtype=np.int64)

    def relabel(self, episode: Sequence[GoalTransition]) -> list[GoalTransition]:
        """Original transitions followed, per step, by their hindsight copies.

        Args:
            episode: The episode's transitions in order, ``len >= 1``.

        Returns:
            The list described in the class docstring.

        Raises:
            ValueError: If the episode is empty or a goal dict lacks a key.
        """
        steps = list(episode)
        if not steps:
            raise ValueError("HER relabel: the episode is empty")
        for i, tr in enumerate(steps):
            for key in _KEYS:
                if key not in tr.obs or key not in tr.next_obs:
                    raise ValueError(f"HER relabel: transition {i} obs lacks key {key!r}")
        achieved = np.stack([np.asarray(tr.next_obs["achieved_goal"]) for tr in steps])
        sources = self.goal_sources(len(steps))
        n, per = sources.shape
        rows = np.repeat(np.arange(n), per)  # the transition each relabel copies
        goals = achieved[sources.reshape(-1)]
        ach = achieved[rows]
        infos = np.empty(rows.size, dtype=object)
        for j, r in enumerate(rows):
            infos[j] = steps[r].info
        rewards = np.asarray(self._compute_reward(ach, goals, infos), dtype=np.float64)
        rewards = np.broadcast_to(rewards.reshape(-1), (rows.size,))
        if self._terminal_fn is not None:
            terms = np.broadcast_to(
                np.asarray(self._terminal_fn(ach, goals, infos), dtype=bool).reshape(-1),
                (rows.size,),
            )
        else:
            terms = np.array([steps[r].terminated for r in rows], dtype=bool)
        out: list[GoalTransition] = []
        j = 0
        for tr in steps:
            out.append(tr)
            for _ in range(per):
                out.append(
                    GoalTransition(
                        obs=_with_goal(tr.obs, goals[j]),
                        action=tr.action,
                        reward=float(rewards[j]),
                        next_obs=_with_goal(tr.next_obs, goals[j]),
                        terminated=bool(terms[j]),
                        truncated=tr.truncated,
                        info=tr.info,
                    )
                )
                j += 1
        return out


def add_to_buffer(transitions: Sequence[GoalTransition], buffer: ReplayBuffer) -> None:
    """Add goal transitions to a flat-vector replay buffer via :func:`flatten_goal_obs`.

    Args:
        transitions: E.g. the output of :meth:`HerRelabeler.relabel`.
        buffer: A buffer whose ``obs_shape`` is the flattened length.
    """
    for tr in transitions:
        buffer.add(
            flatten_goal_obs(tr.obs),
            tr.action,
            tr.reward,
            flatten_goal_obs(tr.next_obs),
            tr.terminated,
            tr.truncated,
        )
