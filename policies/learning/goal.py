"""Goal-conditioned DQN training with optional Hindsight Experience Replay.

Seed 000 (Extensions: HER on bit flipping) reproduces the bit-flipping result
of Andrychowicz et al. 2017 (NeurIPS, "Hindsight Experience Replay", section
3.1 and Figure 1): with ``n`` bits and a reward of ``-1`` until the state
equals the goal, plain DQN almost never sees a success and learns nothing,
while DQN trained on episodes relabelled with the goals the agent *did*
achieve (strategy ``"future"``, ``k = 4``) solves the task.

:func:`train_goal_dqn` is the episodic loop that HER needs: an episode is
collected with epsilon-greedy actions on ``observation ++ desired_goal``
vectors (:func:`policies.learning.her.flatten_goal_obs`); when it ends, its
original transitions, and with a :class:`~policies.learning.her.HerRelabeler`
its hindsight copies, go into the agent's replay buffer. Gradient steps and
target updates follow the agent's :class:`~policies.learning.dqn.DQNConfig`
per env step (``train_freq``, ``gradient_steps``, ``learning_starts``,
``tau`` / ``target_update``) through :meth:`DQNAgent.learn_step`; the DQN
update itself is not duplicated here.
During an episode the agent trains on the episodes already stored (the
current one enters the buffer only once its relabels are known).

:func:`evaluate_goal` is the fixed greedy evaluation protocol: episode ``k``
resets with ``seed + k``; the result is the fraction of episodes that end
with ``info["is_success"]``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from policies.learning.dqn import DQNAgent
from policies.learning.her import GoalTransition, HerRelabeler, add_to_buffer, flatten_goal_obs

__all__ = ["evaluate_goal", "train_goal_dqn"]

GoalEpisodeCallback = Callable[[DQNAgent, dict[str, Any]], bool | None]


def _check_env(env: Any, agent: DQNAgent) -> None:
    from gymnasium import spaces

    if not isinstance(env.action_space, spaces.Discrete):
        raise TypeError(f"train_goal_dqn: needs a Discrete action space, got {env.action_space}")
    space = env.observation_space
    if not isinstance(space, spaces.Dict) or not {
        "observation",
        "achieved_goal",
        "desired_goal",
    } <= set(space.spaces):
        raise TypeError(
            "train_goal_dqn: needs a goal Dict observation space with observation, "
            f"achieved_goal and desired_goal; got {space}"
        )
    obs_dim = spaces.flatdim(space["observation"]) + spaces.flatdim(space["desired_goal"])
    if int(env.action_space.n) != agent.n_actions or obs_dim != agent.obs_dim:
        raise ValueError(
            f"train_goal_dqn: env has obs_dim {obs_dim} and {env.action_space.n} actions; "
            f"the agent was built for {agent.obs_dim} and {agent.n_actions}"
        )


def train_goal_dqn(
    env: Any,
    agent: DQNAgent,
    total_steps: int,
    her: HerRelabeler | None,
    *,
    seed: int,
    callback: GoalEpisodeCallback | None = None,
) -> list[dict[str, Any]]:
    """Train ``agent`` on a goal-conditioned env, with HER when ``her`` is given.

    Seed 000 (Extensions: HER on bit flipping); Andrychowicz et al. 2017.
    Per env step ``t`` (1-based, counted in ``agent.num_steps``): the agent
    acts epsilon-greedily (``agent.epsilon_schedule(total_steps)``), then
    runs ``gradient_steps`` minibatch updates when ``t >= learning_starts``,
    ``t % train_freq == 0`` and the buffer holds a batch, then the soft
    target update (or the hard copy every ``target_update`` steps). When an
    episode ends (terminated, truncated, or the budget runs out) its
    transitions, plus ``her.relabel``'s hindsight copies, are added to
    ``agent.buffer``. For envs that end on success, build the relabeler with
    ``terminal_fn=lambda ag, g, info: compute_reward(ag, g, info) == 0`` so
    relabelled successes do not bootstrap.

    Args:
        env: A Gymnasium goal env (``Dict`` obs with ``observation``,
            ``achieved_goal``, ``desired_goal``; ``Discrete`` actions).
        agent: The DQN agent; its ``obs_dim`` must be ``len(observation) +
            len(desired_goal)``.
        total_steps: Env-step budget.
        her: The relabeler, or None for plain DQN on the original goals.
        seed: Seeds the first ``env.reset`` and ``env.action_space``; later
            resets continue the env's own generator.
        callback: Called with ``(agent, episode_dict)`` after each episode;
            returning ``False`` stops training early.

    Returns:
        One dict per finished episode: ``episode``, ``step`` (env steps at
        its end), ``return``, ``length``, ``success``, ``stored`` (transitions
        added to the buffer), ``td_loss``, ``mean_q``, ``epsilon``,
        ``steps_per_sec``.

    Raises:
        TypeError: The env is not a goal env with discrete actions.
        ValueError: The env does not match the agent's sizes.
    """
    _check_env(env, agent)
    eps_at = agent.epsilon_schedule(total_steps)
    env.action_space.seed(seed)
    raw, _ = env.reset(seed=seed)
    episodes: list[dict[str, Any]] = []
    episode: list[GoalTransition] = []
    ep_return = 0.0
    start = time.perf_counter()
    total = int(total_steps)
    for t in range(total):
        epsilon = eps_at(t)
        action = agent.act(flatten_goal_obs(raw), epsilon)
        next_raw, reward, terminated, truncated, info = env.step(action)
        episode.append(
            GoalTransition(
                obs=raw,
                action=action,
                reward=float(reward),
                next_obs=next_raw,
                terminated=bool(terminated),
                truncated=bool(truncated),
                info=info,
            )
        )
        ep_return += float(reward)
        agent.learn_step()
        raw = next_raw
        done = terminated or truncated
        if done or t + 1 == total:
            stored = her.relabel(episode) if her is not None else episode
            add_to_buffer(stored, agent.buffer)
            record = {
                "episode": len(episodes),
                "step": t + 1,
                "return": ep_return,
                "length": len(episode),
                "success": bool(info.get("is_success", terminated)),
                "stored": len(stored),
                "td_loss": agent.last_loss,
                "mean_q": agent.last_mean_q,
                "epsilon": epsilon,
                "steps_per_sec": (t + 1) / max(time.perf_counter() - start, 1e-9),
            }
            episodes.append(record)
            episode, ep_return = [], 0.0
            if done:
                raw, _ = env.reset()
            if callback is not None and callback(agent, record) is False:
                break
    return episodes


def evaluate_goal(agent: DQNAgent, env: Any, n_episodes: int, seed: int) -> float:
    """Greedy success rate over ``n_episodes``; episode ``k`` resets with ``seed + k``.

    Seed 000 (Extensions: HER on bit flipping); the success measure of
    Andrychowicz et al. 2017, Figure 1: an episode succeeds when it ends with
    ``info["is_success"]`` (for BitFlip, the state equals the goal within
    ``n`` flips).

    Args:
        agent: The trained agent (acts with :meth:`DQNAgent.greedy`).
        env: The goal env.
        n_episodes: Number of evaluation episodes (>= 1).
        seed: Seed of episode 0.

    Returns:
        The fraction of successful episodes, in ``[0, 1]``.

    Raises:
        ValueError: If ``n_episodes < 1``.
    """
    if int(n_episodes) < 1:
        raise ValueError(f"evaluate_goal: n_episodes must be >= 1, got {n_episodes}")
    successes = 0
    for k in range(int(n_episodes)):
        raw, info = env.reset(seed=seed + k)
        done = False
        while not done:
            raw, _, terminated, truncated, info = env.step(agent.greedy(flatten_goal_obs(raw)))
            done = terminated or truncated
        successes += int(bool(info.get("is_success", False)))
    return successes / int(n_episodes)
