"""DQN with Double, Dueling, soft-target and prioritized-replay options, in one class.

One :class:`DQNAgent` covers every variant of seed 003 (DQN, Double DQN,
Dueling DQN) and seed 000 (Double DQN of the Objective/Update slides) through
:class:`DQNConfig` flags, never a file per variant:

- **DQN** (Mnih et al. 2015; seed 003 section III.B): minimise
  ``L(theta) = E[(y - Q(s, a; theta))^2]`` (Huber or MSE) on minibatches from
  a replay buffer, with ``y = r + gamma * max_a' Q(s', a'; theta^-)``.
- **Double DQN** (van Hasselt et al. 2016; seed 003 "main theta grabs
  ``a* = argmax_a Q(s', a; theta)``, target theta^- values ``y = r + gamma
  Q(s', a*; theta^-)``"; seed 000 ``Y = R + gamma Q_target(S', argmax_a
  Q_current(S', a))``).
- **Dueling** (Wang et al. 2016; seed 003): ``Q(s, a) = V(s) + A(s, a) -
  mean_a' A(s, a')``.
- **Target network**: a hard copy every ``target_update`` env steps (seed 000:
  "set Q_target <- Q_current every m steps") or a soft update ``theta^- <- tau
  theta + (1 - tau) theta^-`` every step (seed 003's soft target updates).

Termination versus truncation (Gymnasium's split) is an invariant here: the
target is ``y = r + gamma * (1 - terminated) * Q_target(s', a*)``; a time
limit (truncation) still bootstraps, a real end (termination) never does.

Seeding: one ``seed`` gives ``torch.manual_seed`` (network initialisation) and
a ``numpy.random.SeedSequence`` whose children drive exploration and replay
sampling; :meth:`DQNAgent.train` also seeds ``env.reset`` and
``env.action_space``. Same seed, same env => identical learning curves and
parameters (single-threaded torch).

Needs the ``learn`` extra (torch, gymnasium).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any, Literal

import numpy as np

try:
    import torch
    from torch import nn
    from torch.nn import functional as F
except ImportError as exc:  # pragma: no cover - exercised only without torch
    raise ImportError(
        "policies.learning.dqn needs PyTorch; install whsim[learn] (pip install 'whsim[learn]')"
    ) from exc

from policies.learning.her import flatten_goal_obs
from policies.learning.logger import TrainLogger
from policies.learning.replay import Batch, PrioritizedReplayBuffer, ReplayBuffer
from policies.learning.schedules import Linear
from whsim import modelfile
from whsim.errors import ModelFileError

__all__ = [
    "CARTPOLE_CONFIG",
    "FORMAT",
    "FORMAT_VERSION",
    "DQNAgent",
    "DQNConfig",
    "QNetwork",
    "evaluate",
    "flatten_obs",
    "train_round",
]

FORMAT = "whsim.dqn"
"""The ``format`` field of a saved agent."""
FORMAT_VERSION = 1
"""The newest file format :meth:`DQNAgent.load` reads."""

LossName = Literal["huber", "mse"]
EpisodeCallback = Callable[["DQNAgent", dict[str, Any]], bool | None]


@dataclass(frozen=True)
class DQNConfig:
    """Hyperparameters of :class:`DQNAgent`; every variant is a flag here.

    Attributes:
        hidden: Widths of the hidden layers (ReLU MLP).
        lr: Adam learning rate.
        gamma: Discount factor.
        batch_size: Minibatch size (seed 003: 64).
        buffer_size: Replay capacity (seed 003: 20k).
        learning_starts: Env steps stored before the first gradient step.
        train_freq: Env steps between training rounds.
        gradient_steps: Gradient steps per training round.
        target_update: Env steps between hard copies online -> target; used
            when ``tau`` is None.
        tau: Soft-update rate ``theta^- <- tau theta + (1 - tau) theta^-``
            applied every env step; None selects hard copies.
        double: Double DQN target (online argmax, target evaluation).
        dueling: Dueling head ``V + A - mean(A)``.
        loss: ``"huber"`` (smooth L1, delta 1) or ``"mse"``.
        max_grad_norm: Global gradient-norm clip; None disables it.
        eps_start: Exploration epsilon at step 0.
        eps_end: Epsilon after the decay.
        eps_fraction: Fraction of :meth:`DQNAgent.train`'s ``total_steps``
            over which epsilon decays linearly.
        prioritized: Use proportional prioritized replay.
        alpha: Prioritization exponent (Schaul et al.: 0.6).
        beta_start: Initial importance-sampling exponent (0.4, annealed to 1).
        seed: The one seed every random stream derives from.
    """

    hidden: tuple[int, ...] = (64, 64)
    lr: float = 1e-3
    gamma: float = 0.99
    batch_size: int = 64
    buffer_size: int = 50_000
    learning_starts: int = 1_000
    train_freq: int = 1
    gradient_steps: int = 1
    target_update: int = 500
    tau: float | None = None
    double: bool = False
    dueling: bool = False
    loss: LossName = "huber"
    max_grad_norm: float | None = 10.0
    eps_start: float = 1.0
    eps_end: float = 0.05
    eps_fraction: float = 0.1
    prioritized: bool = False
    alpha: float = 0.6
    beta_start: float = 0.4
    seed: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "hidden", tuple(int(h) for h in self.hidden))
        problems = []
        if not self.hidden or any(h < 1 for h in self.hidden):
            problems.append(f"hidden: every width must be >= 1, got {self.hidden}")
        for name in ("batch_size", "buffer_size", "train_freq", "gradient_steps", "target_update"):
            if int(getattr(self, name)) < 1:
                problems.append(f"{name}: must be >= 1, got {getattr(self, name)}")
        if self.learning_starts < 0:
            problems.append(f"learning_starts: must be >= 0, got {self.learning_starts}")
        if not 0.0 <= self.gamma <= 1.0:
            problems.append(f"gamma: must be in [0, 1], got {self.gamma}")
        if self.tau is not None and not 0.0 < self.tau <= 1.0:
            problems.append(f"tau: must be in (0, 1] or None for hard copies, got {self.tau}")
        if self.loss not in ("huber", "mse"):
            problems.append(f"loss: must be 'huber' or 'mse', got {self.loss!r}")
        if not 0.0 < self.eps_fraction <= 1.0:
            problems.append(f"eps_fraction: must be in (0, 1], got {self.eps_fraction}")
        if problems:
            raise ValueError("DQNConfig: " + "; ".join(problems))

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form (saved in model files)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> DQNConfig:
        """The config a :meth:`to_dict` dict describes; unknown keys are an error.

        Raises:
            ValueError: Unknown fields or bad values.
        """
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"DQNConfig: unknown fields {unknown}")
        return cls(**dict(data))


CARTPOLE_CONFIG = DQNConfig(
    hidden=(64, 64),
    lr=1e-3,
    gamma=0.99,
    batch_size=64,
    buffer_size=50_000,
    learning_starts=1_000,
    train_freq=1,
    gradient_steps=1,
    target_update=500,
    loss="huber",
    max_grad_norm=10.0,
    eps_start=1.0,
    eps_end=0.05,
    eps_fraction=0.1,
    seed=0,
)
"""The CartPole-v1 settings the CI learning test and ``bench_learning`` share
(greedy mean >= 195 within 30k steps with seed 0); ``replace(..., seed=k)``."""


class QNetwork(nn.Module):
    """ReLU MLP from an ``obs_dim`` vector to ``n_actions`` Q-values.

    With ``dueling`` the last hidden layer feeds two heads, a scalar ``V(s)``
    and an advantage vector ``A(s, .)``, combined as ``Q = V + A - mean(A)``
    (Wang et al. 2016, eq. 9; seed 003) so that ``mean_a Q(s, a) = V(s)``.

    Args:
        obs_dim: Input size.
        n_actions: Output size.
        hidden: Hidden-layer widths.
        dueling: Use the dueling head.
    """

    def __init__(
        self, obs_dim: int, n_actions: int, hidden: tuple[int, ...], *, dueling: bool
    ) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        width = int(obs_dim)
        for h in hidden:
            layers += [nn.Linear(width, h), nn.ReLU()]
            width = h
        self.body = nn.Sequential(*layers)
        self.dueling = bool(dueling)
        if self.dueling:
            self.value = nn.Linear(width, 1)
            self.advantage = nn.Linear(width, n_actions)
        else:
            self.head = nn.Linear(width, n_actions)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Q-values, shape ``(B, n_actions)``."""
        z = self.body(obs)
        if not self.dueling:
            return self.head(z)
        adv = self.advantage(z)
        return self.value(z) + adv - adv.mean(dim=-1, keepdim=True)


def flatten_obs(space: Any, obs: Any) -> np.ndarray:
    """A float32 vector for an observation of ``space``.

    Goal dicts (``observation`` + ``desired_goal``) use
    :func:`policies.learning.her.flatten_goal_obs`; other spaces use
    :func:`gymnasium.spaces.flatten` (a Box is raveled).
    """
    if isinstance(obs, Mapping) and "desired_goal" in obs:
        return flatten_goal_obs(obs, np.float32)
    from gymnasium import spaces

    return np.asarray(spaces.flatten(space, obs), dtype=np.float32).reshape(-1)


def _obs_dim(space: Any) -> int:
    from gymnasium import spaces

    if isinstance(space, spaces.Dict) and "desired_goal" in space.spaces:
        return int(spaces.flatdim(space["observation"]) + spaces.flatdim(space["desired_goal"]))
    return int(spaces.flatdim(space))


class DQNAgent:
    """Epsilon-greedy Q-learning with a neural Q function, replay and a target net.

    Inputs are flat float observations of size ``obs_dim``; outputs are
    actions in ``0 .. n_actions - 1``. Invariants: the target network is only
    changed by the hard copy or the soft update, never by the optimiser; the
    TD target never bootstraps past a terminated transition.

    Args:
        obs_dim: Size of a (flattened) observation.
        n_actions: Number of discrete actions.
        config: Hyperparameters; defaults to ``DQNConfig()``.
    """

    def __init__(self, obs_dim: int, n_actions: int, config: DQNConfig | None = None) -> None:
        if int(obs_dim) < 1 or int(n_actions) < 1:
            raise ValueError(
                f"DQNAgent: obs_dim and n_actions must be >= 1, got {obs_dim}, {n_actions}"
            )
        self.config = config if config is not None else DQNConfig()
        self.obs_dim = int(obs_dim)
        self.n_actions = int(n_actions)
        cfg = self.config
        torch.manual_seed(cfg.seed)
        self.online = QNetwork(self.obs_dim, self.n_actions, cfg.hidden, dueling=cfg.dueling)
        self.target = QNetwork(self.obs_dim, self.n_actions, cfg.hidden, dueling=cfg.dueling)
        self.target.load_state_dict(self.online.state_dict())
        self.target.requires_grad_(False)
        self.optimizer = torch.optim.Adam(self.online.parameters(), lr=cfg.lr)
        explore_seq, replay_seq = np.random.SeedSequence(cfg.seed).spawn(2)
        self._explore_rng = np.random.default_rng(explore_seq)
        replay_rng = np.random.default_rng(replay_seq)
        if cfg.prioritized:
            self.buffer: ReplayBuffer = PrioritizedReplayBuffer(
                cfg.buffer_size,
                self.obs_dim,
                rng=replay_rng,
                alpha=cfg.alpha,
                beta_start=cfg.beta_start,
            )
        else:
            self.buffer = ReplayBuffer(cfg.buffer_size, self.obs_dim, rng=replay_rng)
        self.num_steps = 0
        self.num_updates = 0
        self.last_loss = math.nan
        self.last_mean_q = math.nan
        self.obs_schema: dict[str, Any] = {}

    # -- acting -------------------------------------------------------------
    def q_values(self, obs: np.ndarray) -> np.ndarray:
        """Online Q-values of one observation, shape ``(n_actions,)``."""
        with torch.no_grad():
            x = torch.as_tensor(np.asarray(obs, dtype=np.float32).reshape(1, -1))
            return self.online(x)[0].numpy()

    def greedy(self, obs: np.ndarray) -> int:
        """``argmax_a Q(obs, a)``; ties go to the lowest action index."""
        return int(np.argmax(self.q_values(obs)))

    def act(self, obs: np.ndarray, epsilon: float) -> int:
        """A uniform random action with probability ``epsilon``, else greedy."""
        if self._explore_rng.random() < epsilon:
            return int(self._explore_rng.integers(self.n_actions))
        return self.greedy(obs)

    # -- learning -----------------------------------------------------------
    def td_target(self, batch: Batch) -> torch.Tensor:
        """``y = r + gamma * (1 - terminated) * Q_target(s', a*)``, shape ``(B,)``.

        ``a* = argmax_a Q_online(s', a)`` when ``double`` (seed 000, seed 003)
        else ``argmax_a Q_target(s', a)`` (so the plain target is ``max_a
        Q_target``). Truncated transitions bootstrap; terminated ones do not.
        """
        next_obs = torch.as_tensor(np.asarray(batch.next_obs, dtype=np.float32))
        rewards = torch.as_tensor(np.asarray(batch.rewards, dtype=np.float32))
        not_done = 1.0 - torch.as_tensor(np.asarray(batch.terminated, dtype=np.float32))
        with torch.no_grad():
            q_next_target = self.target(next_obs)
            if self.config.double:
                a_star = self.online(next_obs).argmax(dim=1, keepdim=True)
            else:
                a_star = q_next_target.argmax(dim=1, keepdim=True)
            q_next = q_next_target.gather(1, a_star).squeeze(1)
            return rewards + self.config.gamma * not_done * q_next

    def train_step(self, batch: Batch) -> float:
        """One gradient step on ``batch``; returns the (weighted) TD loss."""
        cfg = self.config
        obs = torch.as_tensor(np.asarray(batch.obs, dtype=np.float32))
        actions = torch.as_tensor(np.asarray(batch.actions, dtype=np.int64)).reshape(-1, 1)
        weights = torch.as_tensor(np.asarray(batch.weights, dtype=np.float32))
        y = self.td_target(batch)
        q = self.online(obs).gather(1, actions).squeeze(1)
        if cfg.loss == "huber":
            per_item = F.smooth_l1_loss(q, y, reduction="none")
        else:
            per_item = F.mse_loss(q, y, reduction="none")
        loss = (weights * per_item).mean()
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if cfg.max_grad_norm is not None:
            nn.utils.clip_grad_norm_(self.online.parameters(), cfg.max_grad_norm)
        self.optimizer.step()
        if isinstance(self.buffer, PrioritizedReplayBuffer):
            self.buffer.update_priorities(batch.indices, (y - q).detach().numpy())
        self.num_updates += 1
        self.last_loss = float(loss.item())
        self.last_mean_q = float(q.detach().mean().item())
        return self.last_loss

    def update_target(self) -> None:
        """Hard copy (``tau`` None) or soft update of the target network."""
        tau = self.config.tau
        if tau is None:
            self.target.load_state_dict(self.online.state_dict())
            return
        with torch.no_grad():
            for p_t, p in zip(self.target.parameters(), self.online.parameters(), strict=True):
                p_t.mul_(1.0 - tau).add_(p, alpha=tau)

    def observe(
        self,
        obs: np.ndarray,
        action: int,
        reward: float,
        next_obs: np.ndarray,
        terminated: bool,
        truncated: bool,
    ) -> float | None:
        """Store one transition, then train and update the target per the config.

        Order per env step ``t`` (1-based after the store): gradient steps when
        ``t >= learning_starts`` and ``t % train_freq == 0``; then the soft
        update every step, or the hard copy when ``t % target_update == 0``.

        Returns:
            The mean TD loss of this step's gradient steps, or None if none ran.
        """
        self.buffer.add(obs, action, reward, next_obs, terminated, truncated)
        return self.learn_step()

    def learn_step(self) -> float | None:
        """Count one env step, then train and update the target per the config.

        :meth:`observe` is ``buffer.add`` followed by this; learners that fill
        the buffer themselves (HER stores whole relabelled episodes) call it
        once per env step. Gradient steps wait until the buffer holds a batch.

        Returns:
            The mean TD loss of this step's gradient steps, or None if none ran.
        """
        cfg = self.config
        self.num_steps += 1
        loss = train_round(cfg, self.num_steps, self.buffer, self.train_step)
        if cfg.tau is not None or self.num_steps % cfg.target_update == 0:
            self.update_target()
        return loss

    def epsilon_schedule(self, total_steps: int) -> Linear:
        """Linear ``eps_start -> eps_end`` over ``eps_fraction * total_steps``."""
        cfg = self.config
        duration = max(1, int(cfg.eps_fraction * total_steps))
        return Linear(cfg.eps_start, cfg.eps_end, duration)

    def train(
        self,
        env: Any,
        total_steps: int,
        callback: EpisodeCallback | None = None,
        log_path: str | Path | None = None,
        log_every: int = 1_000,
        tensorboard_dir: str | Path | None = None,
    ) -> list[dict[str, Any]]:
        """Run epsilon-greedy DQN on a Gymnasium env for ``total_steps`` env steps.

        The env must have a ``Discrete`` action space and a Box (or
        flattenable, or goal-dict) observation space. The first reset uses
        ``seed=config.seed``; later resets continue the env's own generator.

        Args:
            env: The Gymnasium environment.
            total_steps: Env-step budget.
            callback: Called with ``(agent, episode_dict)`` after each episode;
                returning ``False`` stops training early.
            log_path: If given, a CSV with one ``kind=episode`` row per episode
                and one ``kind=step`` row every ``log_every`` steps.
            log_every: Steps between ``kind=step`` rows.
            tensorboard_dir: Also write the rows as TensorBoard scalars there
                when TensorBoard is installed (:class:`~policies.learning.logger.TrainLogger`).

        Returns:
            One dict per finished episode: ``episode``, ``step`` (global env
            steps at its end), ``return``, ``length``, ``success`` (from
            ``info["is_success"]``, else None), ``td_loss`` and ``mean_q`` (of
            the last gradient step), ``epsilon``, ``steps_per_sec``.
        """
        from gymnasium import spaces

        if not isinstance(env.action_space, spaces.Discrete):
            raise TypeError(
                f"DQNAgent.train: needs a Discrete action space, got {env.action_space}"
            )
        if int(env.action_space.n) != self.n_actions or _obs_dim(env.observation_space) != (
            self.obs_dim
        ):
            raise ValueError(
                "DQNAgent.train: env has obs_dim "
                f"{_obs_dim(env.observation_space)} and {env.action_space.n} actions; "
                f"the agent was built for {self.obs_dim} and {self.n_actions}"
            )
        eps_at = self.epsilon_schedule(total_steps)
        env.action_space.seed(self.config.seed)
        raw, _ = env.reset(seed=self.config.seed)
        obs = flatten_obs(env.observation_space, raw)
        episodes: list[dict[str, Any]] = []
        logger = TrainLogger(log_path, tensorboard_dir)
        logging = log_path is not None or logger.tensorboard
        start = time.perf_counter()
        ep_return, ep_len = 0.0, 0
        try:
            for t in range(int(total_steps)):
                epsilon = eps_at(t)
                action = self.act(obs, epsilon)
                raw, reward, terminated, truncated, info = env.step(action)
                next_obs = flatten_obs(env.observation_space, raw)
                self.observe(obs, action, float(reward), next_obs, terminated, truncated)
                ep_return += float(reward)
                ep_len += 1
                obs = next_obs
                sps = (t + 1) / max(time.perf_counter() - start, 1e-9)
                if logging and (t + 1) % log_every == 0:
                    logger.log(
                        self._log_row(t + 1, len(episodes), epsilon, sps), step=t + 1, kind="step"
                    )
                if terminated or truncated:
                    success = info.get("is_success")
                    record = {
                        "episode": len(episodes),
                        "step": t + 1,
                        "return": ep_return,
                        "length": ep_len,
                        "success": None if success is None else bool(success),
                        "td_loss": self.last_loss,
                        "mean_q": self.last_mean_q,
                        "epsilon": epsilon,
                        "steps_per_sec": sps,
                    }
                    episodes.append(record)
                    if logging:
                        logger.log(record, step=t + 1, kind="episode")
                    raw, _ = env.reset()
                    obs = flatten_obs(env.observation_space, raw)
                    ep_return, ep_len = 0.0, 0
                    if callback is not None and callback(self, record) is False:
                        break
        finally:
            logger.close()
        return episodes

    def _log_row(self, step: int, episode: int, epsilon: float, sps: float) -> dict[str, Any]:
        return {
            "step": step,
            "episode": episode,
            "td_loss": self.last_loss,
            "mean_q": self.last_mean_q,
            "epsilon": epsilon,
            "steps_per_sec": sps,
        }

    # -- persistence --------------------------------------------------------
    def save(
        self,
        path: str | Path,
        obs_schema: Mapping[str, Any] | None = None,
        *,
        scenario: str = "",
        method: str = "dqn",
    ) -> None:
        """Write the agent to ``path`` with ``torch.save``, and its provenance sidecar.

        The file is a plain dict (format, version, config, obs/action schema,
        both state dicts) so :meth:`load` can read it with
        ``torch.load(weights_only=True)``: no code runs from a model file.
        ``PATH.json`` (:func:`whsim.modelfile.write_sidecar`) records its
        SHA-256, the scenario, the method and the versions.

        Args:
            path: Destination file.
            obs_schema: Optional description of the observation features
                (e.g. ``{"env": "CartPole-v1"}``), checked by nobody but kept.
            scenario: Scenario trained on (default: ``obs_schema["scenario"]``).
            method: Training method, recorded in the sidecar.
        """
        payload = {
            "format": FORMAT,
            "version": FORMAT_VERSION,
            "config": self.config.to_dict(),
            "obs_dim": self.obs_dim,
            "n_actions": self.n_actions,
            "obs_schema": dict(obs_schema or {}),
            "online": self.online.state_dict(),
            "target": self.target.state_dict(),
        }
        torch.save(payload, Path(path))
        scenario = scenario or modelfile.scenario_of(dict(obs_schema or {}))
        modelfile.write_sidecar(path, scenario=scenario, method=method)

    @classmethod
    def load(
        cls,
        path: str | Path,
        *,
        obs_dim: int | None = None,
        n_actions: int | None = None,
    ) -> DQNAgent:
        """Read an agent written by :meth:`save`.

        Args:
            path: The model file.
            obs_dim: If given, the observation size the caller will feed.
            n_actions: If given, the number of actions the caller expects.

        Raises:
            ModelFileError: The file is missing, not a whsim DQN file, of an
                unknown version, or does not match ``obs_dim`` / ``n_actions``.
        """
        p = Path(path)
        if not p.is_file():
            raise ModelFileError(f"{p}: DQN model file not found; train and save one first")
        data, _ = modelfile.read_torch(p)
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            got = data.get("format") if isinstance(data, dict) else type(data).__name__
            raise ModelFileError(f"{p}: format must be {FORMAT!r}, got {got!r}")
        version = data.get("version")
        if version != FORMAT_VERSION:
            raise ModelFileError(
                f"{p}: format version {version!r} is not supported (this whsim reads "
                f"version {FORMAT_VERSION}); retrain or upgrade whsim"
            )
        for key, want in (("obs_dim", obs_dim), ("n_actions", n_actions)):
            if want is not None and data.get(key) != want:
                raise ModelFileError(
                    f"{p}: {key} is {data.get(key)!r} in the file but the caller needs {want}"
                )
        try:
            config = DQNConfig.from_dict(data["config"])
            agent = cls(int(data["obs_dim"]), int(data["n_actions"]), config)
            agent.online.load_state_dict(data["online"])
            agent.target.load_state_dict(data["target"])
        except (KeyError, TypeError, ValueError, RuntimeError, AttributeError) as exc:
            raise ModelFileError(
                f"{p}: incompatible DQN model file: {modelfile.first_line(exc)}"
            ) from None
        agent.obs_schema = dict(data.get("obs_schema", {}))
        return agent


def train_round(
    config: DQNConfig, num_steps: int, buffer: Any, train_step: Callable[[Batch], float]
) -> float | None:
    """The gradient steps due at env step ``num_steps`` (1-based) under ``config``.

    ``config.gradient_steps`` minibatch steps when ``num_steps >= learning_starts``,
    ``num_steps % train_freq == 0`` and the buffer holds a batch; the one
    schedule every DQN-style learner here shares (:class:`DQNAgent`, the
    super-agent of :mod:`policies.learning.branching`).

    Returns:
        The mean TD loss of those steps, or None if none ran.
    """
    if (
        num_steps < config.learning_starts
        or num_steps % config.train_freq != 0
        or len(buffer) < config.batch_size
    ):
        return None
    if config.gradient_steps == 1:
        return float(train_step(buffer.sample(config.batch_size)))
    losses = [train_step(buffer.sample(config.batch_size)) for _ in range(config.gradient_steps)]
    return float(np.mean(losses))


def evaluate(agent: DQNAgent, env: Any, n_episodes: int, seed: int) -> list[float]:
    """Greedy returns of ``n_episodes`` episodes; episode ``k`` resets with ``seed + k``.

    This is the fixed evaluation protocol the learning tests use.
    """
    returns = []
    for k in range(int(n_episodes)):
        raw, _ = env.reset(seed=seed + k)
        total, done = 0.0, False
        while not done:
            obs = flatten_obs(env.observation_space, raw)
            raw, reward, terminated, truncated, _ = env.step(agent.greedy(obs))
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
    return returns
