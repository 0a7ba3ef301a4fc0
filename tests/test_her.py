"""Hindsight Experience Replay: "future" and "final" relabelling."""

from __future__ import annotations

import numpy as np
import pytest

from policies.learning.her import (
    GoalTransition,
    HerRelabeler,
    add_to_buffer,
    flatten_goal_obs,
)
from policies.learning.replay import ReplayBuffer

T = 6
GOAL = np.array([-1.0, -1.0])


def compute_reward(achieved: np.ndarray, desired: np.ndarray, info: object) -> np.ndarray:
    """Vectorised sparse reward of the HER paper: 0 on the goal, -1 elsewhere."""
    assert np.asarray(achieved).ndim == 2  # always called on a batch
    return -np.any(achieved != desired, axis=-1).astype(np.float64)


def _achieved(t: int) -> np.ndarray:
    """A distinct achieved goal per state index, so a goal names its source."""
    return np.array([float(t), 10.0 * t])


def _episode(length: int = T) -> list[GoalTransition]:
    steps = []
    for t in range(length):
        obs = {"observation": _achieved(t), "achieved_goal": _achieved(t), "desired_goal": GOAL}
        nxt = {
            "observation": _achieved(t + 1),
            "achieved_goal": _achieved(t + 1),
            "desired_goal": GOAL,
        }
        steps.append(GoalTransition(obs, t % 2, -1.0, nxt, False, t == length - 1, {"step": t}))
    return steps


def _state_index(goal: np.ndarray) -> int:
    return int(goal[0])


def test_future_gives_k_relabels_per_transition_after_the_original() -> None:
    episode = _episode()
    out = HerRelabeler(compute_reward, "future", k=4, rng=np.random.default_rng(0)).relabel(episode)
    assert len(out) == T * (1 + 4)
    for t in range(T):
        assert out[t * 5] is episode[t]
        for tr in out[t * 5 + 1 : t * 5 + 5]:
            assert tr.action == episode[t].action
            assert tr.info is episode[t].info
            np.testing.assert_array_equal(tr.obs["observation"], episode[t].obs["observation"])
            np.testing.assert_array_equal(tr.obs["desired_goal"], tr.next_obs["desired_goal"])


def test_future_goals_come_only_from_later_achieved_goals() -> None:
    episode = _episode()
    relabeler = HerRelabeler(compute_reward, "future", k=50, rng=np.random.default_rng(1))
    out = relabeler.relabel(episode)
    for t in range(T):
        sources = {_state_index(tr.obs["desired_goal"]) for tr in out[t * 51 + 1 : t * 51 + 51]}
        # Transition t may take ag_{t+1} .. ag_T (states after its own start);
        # with 50 draws every one of them shows up.
        assert sources == set(range(t + 1, T + 1))


def test_goal_sources_index_convention() -> None:
    relabeler = HerRelabeler(compute_reward, "future", k=4, rng=np.random.default_rng(2))
    src = relabeler.goal_sources(T)
    assert src.shape == (T, 4)
    t = np.arange(T)[:, None]
    assert (src >= t).all() and (src < T).all()
    np.testing.assert_array_equal(src[-1], T - 1)  # the last step can only use ag_T


def test_rewards_are_recomputed_for_the_new_goal() -> None:
    out = HerRelabeler(compute_reward, "future", k=4, rng=np.random.default_rng(3)).relabel(
        _episode()
    )
    relabelled = [tr for i, tr in enumerate(out) if i % 5]
    assert any(tr.reward == 0.0 for tr in relabelled)
    assert any(tr.reward == -1.0 for tr in relabelled)
    for tr in relabelled:
        ag, g = tr.next_obs["achieved_goal"], tr.obs["desired_goal"]
        assert tr.reward == (0.0 if np.array_equal(ag, g) else -1.0)
    # Originals keep the env's reward for the original goal.
    assert all(tr.reward == -1.0 for i, tr in enumerate(out) if i % 5 == 0)


def test_final_uses_the_last_achieved_goal() -> None:
    episode = _episode()
    out = HerRelabeler(compute_reward, "final", rng=np.random.default_rng(0)).relabel(episode)
    assert len(out) == 2 * T
    for t in range(T):
        assert out[2 * t] is episode[t]
        tr = out[2 * t + 1]
        np.testing.assert_array_equal(tr.obs["desired_goal"], _achieved(T))
        np.testing.assert_array_equal(tr.next_obs["desired_goal"], _achieved(T))
        assert tr.reward == (0.0 if t == T - 1 else -1.0)


def test_relabelling_is_deterministic_with_a_seed() -> None:
    def goals(seed: int) -> list[int]:
        relabeler = HerRelabeler(compute_reward, "future", k=4, rng=np.random.default_rng(seed))
        return [_state_index(tr.obs["desired_goal"]) for tr in relabeler.relabel(_episode(20))]

    assert goals(11) == goals(11)
    assert goals(11) != goals(12)


def test_originals_are_not_mutated_and_flags_are_kept() -> None:
    episode = _episode()
    out = HerRelabeler(compute_reward, "future", k=2, rng=np.random.default_rng(0)).relabel(episode)
    for tr in episode:
        np.testing.assert_array_equal(tr.obs["desired_goal"], GOAL)
    for i, tr in enumerate(out):
        src = episode[i // 3]
        assert tr.truncated == src.truncated and tr.terminated == src.terminated


def test_terminal_fn_recomputes_termination() -> None:
    def reached(achieved: np.ndarray, desired: np.ndarray, info: object) -> np.ndarray:
        return np.all(achieved == desired, axis=-1)

    out = HerRelabeler(
        compute_reward, "final", rng=np.random.default_rng(0), terminal_fn=reached
    ).relabel(_episode())
    assert [tr.terminated for tr in out[1::2]] == [False] * (T - 1) + [True]


def test_compute_reward_gets_one_info_per_relabel() -> None:
    calls = []

    def spy(achieved: np.ndarray, desired: np.ndarray, info: np.ndarray) -> np.ndarray:
        calls.append(info)
        return compute_reward(achieved, desired, info)

    HerRelabeler(spy, "future", k=3, rng=np.random.default_rng(0)).relabel(_episode())
    assert len(calls) == 1  # one vectorised call per episode
    assert [d["step"] for d in calls[0]] == [t for t in range(T) for _ in range(3)]


def test_flatten_and_add_to_buffer() -> None:
    obs = {
        "observation": np.array([1, 0, 1]),
        "achieved_goal": np.zeros(3),
        "desired_goal": [0, 1, 1],
    }
    flat = flatten_goal_obs(obs)
    np.testing.assert_array_equal(flat, [1, 0, 1, 0, 1, 1])
    assert flat.dtype == np.float32
    with pytest.raises(KeyError, match="desired_goal"):
        flatten_goal_obs({"observation": np.zeros(2)})
    out = HerRelabeler(compute_reward, "final", rng=np.random.default_rng(0)).relabel(_episode())
    buf = ReplayBuffer(64, 4, rng=np.random.default_rng(0))
    add_to_buffer(out, buf)
    assert len(buf) == 2 * T
    np.testing.assert_array_equal(buf._obs[1, 2:], _achieved(T))
    assert buf._rewards[2 * T - 1] == 0.0


def test_bad_arguments() -> None:
    with pytest.raises(ValueError, match="strategy"):
        HerRelabeler(compute_reward, "episode", rng=np.random.default_rng(0))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="k: must be >= 0"):
        HerRelabeler(compute_reward, k=-1, rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match="empty"):
        HerRelabeler(compute_reward, rng=np.random.default_rng(0)).relabel([])
