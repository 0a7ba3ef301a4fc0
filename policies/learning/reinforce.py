"""Episodic REINFORCE (Williams 1992) as seed 002 Algorithm 1 states it.

Seed 002 (section 4.1, Algorithm 1) parameterises the policy as a network
``pi_theta(a|s)`` and alternates two phases per epoch: generate ``N``
trajectories with the current policy, then take one gradient-ascent step on
``J(theta)`` with the Monte-Carlo estimate (seed 002 eq. 2)::

    grad J ~= 1/N sum_n sum_t G_t grad log pi_theta(a_t | s_t),
    G_t = sum_{k=0}^{T-t-1} gamma^k r_{t+k}.

Index convention. Trajectory step ``t`` is ``(s_t, a_t, r_t)``, ``r_t`` being
the reward the env returned for taking ``a_t`` in ``s_t``; so ``G_t`` starts
with the reward of the action it credits (seed 002 writes the same sum as
``r_{t+1} + gamma r_{t+2} + ...`` with rewards indexed by arrival time).

On top of the seed's algorithm, an optional baseline ``b_t`` is subtracted from
``G_t`` (it leaves the gradient unbiased and lowers its variance; Sutton and
Barto 2018, section 13.4): ``"mean"``, the mean return of all steps in the
epoch's batch, or ``"value"``, a learned state-value network ``V(s_t)``
regressed on ``G_t``. ``normalize_returns`` rescales the advantages
``G_t - b_t`` of a batch to mean 0 and standard deviation 1.

The seed's arm lab uses alpha 0.0005, 50 epochs x 30 trajectories, gamma 0.3
and a (11, 100, 300, 243) network (seed 002 Table 2); those belong to that lab.
The defaults of :class:`ReinforceConfig` are generic ones for small discrete
control tasks (CartPole-v1 learns with them).

Needs the ``learn`` extra (torch, gymnasium).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

try:
    import torch
    from torch import nn
except ImportError as exc:  # pragma: no cover - exercised only without torch
    raise ImportError(
        "policies.learning.reinforce needs torch: install whsim[learn] (pip install 'whsim[learn]')"
    ) from exc

from policies.learning.logger import TrainLogger
from whsim import modelfile
from whsim.errors import ModelFileError

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "PolicyNetwork",
    "ReinforceAgent",
    "ReinforceConfig",
    "Trajectory",
    "ValueNetwork",
    "discounted_returns",
]

FORMAT = "whsim.reinforce"
"""The ``format`` tag of a saved REINFORCE model file."""
FORMAT_VERSION = 1
"""The newest model-file version this module writes and reads."""

Baseline = Literal["mean", "value"] | None

_LOG_FIELDS = (
    "epoch",
    "mean_return",
    "min_return",
    "max_return",
    "mean_length",
    "loss",
    "value_loss",
    "entropy",
    "steps",
    "steps_per_sec",
    "success_rate",
)


@dataclass(frozen=True)
class ReinforceConfig:
    """Hyperparameters of :class:`ReinforceAgent` (seed 002 Algorithm 1, Table 2).

    Attributes:
        hidden_sizes: Widths of the hidden layers of the policy (and value)
            MLP; ``()`` makes the policy linear in the observation.
        lr: Learning rate alpha of the policy's Adam optimizer.
        gamma: Discount factor of the returns ``G_t``.
        trajectories_per_epoch: ``N``, trajectories collected before each update.
        epochs: Epochs :meth:`ReinforceAgent.train` runs when not told otherwise.
        baseline: ``None`` (the seed's plain REINFORCE), ``"mean"`` (batch
            mean return) or ``"value"`` (a learned ``V(s)``).
        normalize_returns: Rescale each batch's advantages to mean 0, std 1.
        max_steps: Steps after which a trajectory is cut (seed 002's ``T``);
            ``None`` leaves the end to the env (its own time limit).
        seed: Seeds network init, action sampling and env resets.
        value_lr: Learning rate of the value network; ``None`` uses ``lr``.
        max_grad_norm: Clip the policy gradient's norm to this; ``None``: no clip.
    """

    hidden_sizes: tuple[int, ...] = (64,)
    lr: float = 1e-2
    gamma: float = 0.99
    trajectories_per_epoch: int = 10
    epochs: int = 50
    baseline: Baseline = None
    normalize_returns: bool = True
    max_steps: int | None = 1000
    seed: int = 0
    value_lr: float | None = None
    max_grad_norm: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "hidden_sizes", tuple(int(h) for h in self.hidden_sizes))
        if any(h < 1 for h in self.hidden_sizes):
            raise ValueError(f"hidden_sizes: every width must be >= 1, got {self.hidden_sizes}")
        if not self.lr > 0:
            raise ValueError(f"lr: must be > 0, got {self.lr}")
        if not 0.0 <= self.gamma <= 1.0:
            raise ValueError(f"gamma: must be in [0, 1], got {self.gamma}")
        if self.trajectories_per_epoch < 1:
            raise ValueError(
                f"trajectories_per_epoch: must be >= 1, got {self.trajectories_per_epoch}"
            )
        if self.epochs < 0:
            raise ValueError(f"epochs: must be >= 0, got {self.epochs}")
        if self.baseline not in (None, "mean", "value"):
            raise ValueError(f"baseline: must be None, 'mean' or 'value', got {self.baseline!r}")
        if self.max_steps is not None and self.max_steps < 1:
            raise ValueError(f"max_steps: must be >= 1 or None, got {self.max_steps}")
        if self.value_lr is not None and not self.value_lr > 0:
            raise ValueError(f"value_lr: must be > 0 or None, got {self.value_lr}")
        if self.max_grad_norm is not None and not self.max_grad_norm > 0:
            raise ValueError(f"max_grad_norm: must be > 0 or None, got {self.max_grad_norm}")

    def to_dict(self) -> dict[str, Any]:
        """Plain types only (lists, not tuples), as a model file stores them."""
        out = dataclasses.asdict(self)
        out["hidden_sizes"] = list(self.hidden_sizes)
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ReinforceConfig:
        """The config :meth:`to_dict` wrote; unknown keys raise ``TypeError``."""
        data = dict(data)
        data["hidden_sizes"] = tuple(data.get("hidden_sizes", ()))
        return cls(**data)


@dataclass
class Trajectory:
    """One episode generated by the policy (seed 002's ``tau_n``).

    Attributes:
        observations: ``(T, obs_dim)`` float32, ``s_0 .. s_{T-1}``.
        actions: ``(T,)`` int64, ``a_t`` taken in ``s_t``.
        rewards: ``(T,)`` float64, ``r_t`` returned for ``a_t``.
        terminated: The env ended the episode (not a time limit).
        success: ``info["is_success"]`` of the last step, ``None`` if absent.
        log_probs: ``(T,)`` float64 ``log pi(a_t|s_t)`` at sampling time (for
            diagnostics; :meth:`ReinforceAgent.update` recomputes them with
            gradients).
    """

    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    terminated: bool = False
    success: bool | None = None
    log_probs: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def __len__(self) -> int:
        return len(self.actions)

    @property
    def total_return(self) -> float:
        """Undiscounted sum of rewards, the episode return reported in logs."""
        return float(np.sum(self.rewards))


def discounted_returns(rewards: Sequence[float] | np.ndarray, gamma: float) -> np.ndarray:
    """``G_t = sum_{k=0}^{T-t-1} gamma^k r_{t+k}`` for every ``t`` (seed 002 Alg. 1).

    Computed backwards, ``G_t = r_t + gamma G_{t+1}`` with ``G_T = 0``.

    Args:
        rewards: ``r_0 .. r_{T-1}``.
        gamma: Discount factor in ``[0, 1]``; 0 gives ``G_t = r_t``, 1 the
            undiscounted reward-to-go.

    Returns:
        ``(T,)`` float64 array of returns.
    """
    if not 0.0 <= gamma <= 1.0:
        raise ValueError(f"gamma: must be in [0, 1], got {gamma}")
    r = np.asarray(rewards, dtype=np.float64).reshape(-1)
    out = np.empty_like(r)
    running = 0.0
    for t in range(len(r) - 1, -1, -1):
        running = r[t] + gamma * running
        out[t] = running
    return out


def _mlp(sizes: Sequence[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(nn.Tanh())
    return nn.Sequential(*layers)


class PolicyNetwork(nn.Module):
    """MLP from an observation vector to logits over ``n_actions`` actions.

    ``pi_theta(.|s) = softmax(logits(s))``. Hidden layers use tanh;
    ``hidden_sizes=()`` gives a linear (softmax-regression) policy.
    """

    def __init__(self, obs_dim: int, n_actions: int, hidden_sizes: Sequence[int] = (64,)):
        super().__init__()
        self.net = _mlp([obs_dim, *hidden_sizes, n_actions])

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Logits, shape ``(..., n_actions)``."""
        return self.net(obs)


class ValueNetwork(nn.Module):
    """MLP state-value estimate ``V(s)``, the learned baseline."""

    def __init__(self, obs_dim: int, hidden_sizes: Sequence[int] = (64,)):
        super().__init__()
        self.net = _mlp([obs_dim, *hidden_sizes, 1])

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Values, shape ``(...,)``."""
        return self.net(obs).squeeze(-1)


class ReinforceAgent:
    """Episodic REINFORCE over a ``Discrete`` action space (seed 002 Algorithm 1).

    Each epoch of :meth:`train` generates ``N`` trajectories with the current
    policy, then :meth:`update` takes one gradient-ascent step on
    ``1/N sum_n sum_t (G_t - b_t) log pi(a_t|s_t)`` (implemented as descent on
    its negative, the reported ``loss``).

    Randomness: ``config.seed`` feeds one ``numpy.random.SeedSequence``, whose
    children seed the network init (a forked torch RNG, so the global torch
    RNG is left as it was), the action sampler (a numpy ``Generator``) and
    the env (``env.reset(seed=)`` per episode, ``env.action_space.seed``).
    Same config and env => identical returns and parameters.

    Args:
        obs_dim: Length of the (flattened) observation vector.
        n_actions: Size of the ``Discrete`` action space.
        config: Hyperparameters; defaults to ``ReinforceConfig()``.
    """

    def __init__(self, obs_dim: int, n_actions: int, config: ReinforceConfig | None = None):
        if obs_dim < 1:
            raise ValueError(f"obs_dim: must be >= 1, got {obs_dim}")
        if n_actions < 1:
            raise ValueError(f"n_actions: must be >= 1, got {n_actions}")
        self.obs_dim = int(obs_dim)
        self.n_actions = int(n_actions)
        self.config = config if config is not None else ReinforceConfig()
        self.schema: dict[str, Any] | None = None
        cfg = self.config
        torch_ss, act_ss, env_ss = np.random.SeedSequence(cfg.seed).spawn(3)
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(int(torch_ss.generate_state(1, np.uint64)[0] >> np.uint64(1)))
            self.policy = PolicyNetwork(self.obs_dim, self.n_actions, cfg.hidden_sizes)
            self.value: ValueNetwork | None = (
                ValueNetwork(self.obs_dim, cfg.hidden_sizes) if cfg.baseline == "value" else None
            )
        self.optimizer = torch.optim.Adam(self.policy.parameters(), lr=cfg.lr)
        self.value_optimizer = (
            torch.optim.Adam(
                self.value.parameters(), lr=cfg.value_lr if cfg.value_lr is not None else cfg.lr
            )
            if self.value is not None
            else None
        )
        self.rng = np.random.default_rng(act_ss)
        self._env_rng = np.random.default_rng(env_ss)
        self._seeded_spaces: set[int] = set()
        self.epoch = 0
        self.total_steps = 0

    # -- acting ---------------------------------------------------------------

    def _obs_tensor(self, obs: Any) -> torch.Tensor:
        x = np.asarray(obs, dtype=np.float32).reshape(-1)
        if x.size != self.obs_dim:
            raise ValueError(f"observation has {x.size} values, expected obs_dim={self.obs_dim}")
        return torch.from_numpy(x)

    def action_distribution(self, obs: Any) -> np.ndarray:
        """``pi_theta(.|s)``, the quantity seed 002 Fig. 8 plots over epochs.

        Returns:
            ``(n_actions,)`` float64 probabilities summing to 1.
        """
        with torch.no_grad():
            probs = torch.softmax(self.policy(self._obs_tensor(obs)).double(), dim=-1)
        return probs.numpy()

    def act(self, obs: Any) -> tuple[int, float]:
        """Sample ``a ~ pi_theta(.|s)`` with the agent's generator.

        Returns:
            ``(action, log pi_theta(action|s))``.
        """
        with torch.no_grad():
            logp = torch.log_softmax(self.policy(self._obs_tensor(obs)).double(), dim=-1).numpy()
        cdf = np.cumsum(np.exp(logp))
        # One uniform draw per step; clamp guards cdf[-1] rounding below 1.
        action = min(
            int(np.searchsorted(cdf, self.rng.random() * cdf[-1], side="right")), self.n_actions - 1
        )
        return action, float(logp[action])

    def greedy(self, obs: Any) -> int:
        """The most probable action; ties go to the lowest index."""
        with torch.no_grad():
            return int(torch.argmax(self.policy(self._obs_tensor(obs))).item())

    # -- learning -------------------------------------------------------------

    def advantages(self, trajectories: Sequence[Trajectory]) -> np.ndarray:
        """``G_t - b_t`` of every step of the batch, concatenated (normalized if set).

        Uses the value network as it is now (before the update's value step).
        """
        cfg = self.config
        returns = np.concatenate([discounted_returns(t.rewards, cfg.gamma) for t in trajectories])
        if cfg.baseline == "mean":
            adv = returns - returns.mean()
        elif self.value is not None:
            obs = torch.from_numpy(np.concatenate([t.observations for t in trajectories]))
            with torch.no_grad():
                adv = returns - self.value(obs).double().numpy()
        else:
            adv = returns
        if cfg.normalize_returns and len(adv) > 1:
            # A batch of identical returns carries no preference: all-zero advantages.
            std = adv.std()
            adv = (adv - adv.mean()) / std if std > 1e-8 else np.zeros_like(adv)
        return adv

    def update(self, trajectories: Sequence[Trajectory]) -> dict[str, float]:
        """One gradient-ascent step on ``J(theta)`` from ``N`` trajectories.

        ``loss = -1/N sum_n sum_t (G_t - b_t) log pi_theta(a_t|s_t)``, with
        ``b_t`` the configured baseline (0 without one); minimizing it is
        seed 002's ascent step. With ``baseline="value"`` the value network
        then takes one step on ``mean_t (V(s_t) - G_t)^2``.

        Returns:
            ``loss``, ``value_loss`` (NaN without a value baseline),
            ``entropy`` (mean policy entropy over the batch's states),
            ``mean_return``, ``min_return``, ``max_return`` (undiscounted),
            ``mean_length`` and ``steps``.
        """
        trajectories = [t for t in trajectories if len(t) > 0]
        if not trajectories:
            raise ValueError("update needs at least one non-empty trajectory")
        cfg = self.config
        n = len(trajectories)
        adv = torch.from_numpy(self.advantages(trajectories)).float()
        obs = torch.from_numpy(np.concatenate([t.observations for t in trajectories]))
        actions = torch.from_numpy(np.concatenate([t.actions for t in trajectories]))
        logits = self.policy(obs)
        log_pi = torch.log_softmax(logits, dim=-1)
        chosen = log_pi.gather(1, actions.view(-1, 1)).squeeze(1)
        loss = -(adv * chosen).sum() / n
        self.optimizer.zero_grad()
        loss.backward()
        if cfg.max_grad_norm is not None:
            nn.utils.clip_grad_norm_(self.policy.parameters(), cfg.max_grad_norm)
        self.optimizer.step()
        entropy = float(-(log_pi.exp() * log_pi).sum(-1).mean().item())

        value_loss = math.nan
        if self.value is not None and self.value_optimizer is not None:
            returns = torch.from_numpy(
                np.concatenate([discounted_returns(t.rewards, cfg.gamma) for t in trajectories])
            ).float()
            v_loss = torch.mean((self.value(obs) - returns) ** 2)
            self.value_optimizer.zero_grad()
            v_loss.backward()
            self.value_optimizer.step()
            value_loss = float(v_loss.item())

        totals = np.array([t.total_return for t in trajectories])
        lengths = np.array([len(t) for t in trajectories])
        return {
            "loss": float(loss.item()),
            "value_loss": value_loss,
            "entropy": entropy,
            "mean_return": float(totals.mean()),
            "min_return": float(totals.min()),
            "max_return": float(totals.max()),
            "mean_length": float(lengths.mean()),
            "steps": int(lengths.sum()),
        }

    def collect(self, env: Any) -> Trajectory:
        """Run one episode with the sampling policy (reset seeded from the agent)."""
        if id(env.action_space) not in self._seeded_spaces:
            env.action_space.seed(int(self._env_rng.integers(2**31)))
            self._seeded_spaces.add(id(env.action_space))
        obs, info = env.reset(seed=int(self._env_rng.integers(2**31)))
        observations: list[np.ndarray] = []
        actions: list[int] = []
        rewards: list[float] = []
        log_probs: list[float] = []
        terminated = False
        limit = self.config.max_steps
        while limit is None or len(actions) < limit:
            x = np.asarray(obs, dtype=np.float32).reshape(-1)
            action, logp = self.act(x)
            obs, reward, terminated, truncated, info = env.step(action)
            observations.append(x)
            actions.append(action)
            rewards.append(float(reward))
            log_probs.append(logp)
            if terminated or truncated:
                break
        success = info.get("is_success") if isinstance(info, dict) else None
        return Trajectory(
            observations=np.array(observations, dtype=np.float32).reshape(-1, self.obs_dim),
            actions=np.array(actions, dtype=np.int64),
            rewards=np.array(rewards, dtype=np.float64),
            terminated=bool(terminated),
            success=None if success is None else bool(success),
            log_probs=np.array(log_probs, dtype=np.float64),
        )

    def train(
        self,
        env: Any,
        epochs: int | None = None,
        callback: Callable[[dict[str, Any]], bool | None] | None = None,
        log_path: str | Path | None = None,
        tensorboard_dir: str | Path | None = None,
    ) -> list[dict[str, Any]]:
        """Seed 002 Algorithm 1: per epoch, generate ``N`` trajectories, then update.

        Args:
            env: A Gymnasium env with a ``Discrete`` action space and a
                Box observation of ``obs_dim`` values.
            epochs: Epochs to run; ``None`` uses ``config.epochs``.
            callback: Called with each epoch's stats; returning ``False``
                stops training (the SB3 convention).
            log_path: Write the per-epoch stats to this CSV file.
            tensorboard_dir: Also write them as TensorBoard scalars there when
                TensorBoard is installed.

        Returns:
            One dict per epoch: ``epoch``, ``mean_return``, ``min_return``,
            ``max_return``, ``mean_length``, ``loss``, ``value_loss``,
            ``entropy``, ``steps``, ``steps_per_sec`` (env steps collected per
            second of wall time, update included) and ``success_rate`` (share
            of trajectories whose last ``info["is_success"]`` is true; ``None``
            when the env does not report it). The returns are those of the
            trajectories the epoch's update learned from.
        """
        n_epochs = self.config.epochs if epochs is None else int(epochs)
        history: list[dict[str, Any]] = []
        if log_path is not None:
            Path(log_path).parent.mkdir(parents=True, exist_ok=True)
        logger = TrainLogger(log_path, tensorboard_dir, fields=_LOG_FIELDS)
        try:
            self._train_epochs(env, n_epochs, callback, logger, history)
        finally:
            logger.close()
        return history

    def _train_epochs(
        self,
        env: Any,
        n_epochs: int,
        callback: Callable[[dict[str, Any]], bool | None] | None,
        logger: TrainLogger,
        history: list[dict[str, Any]],
    ) -> None:
        for _ in range(n_epochs):
            start = time.perf_counter()
            batch = [self.collect(env) for _ in range(self.config.trajectories_per_epoch)]
            stats = self.update(batch)
            elapsed = time.perf_counter() - start
            self.epoch += 1
            self.total_steps += stats["steps"]
            flags = [t.success for t in batch if t.success is not None]
            row: dict[str, Any] = {
                "epoch": self.epoch,
                **stats,
                "steps_per_sec": stats["steps"] / elapsed if elapsed > 0 else math.inf,
                "success_rate": float(np.mean(flags)) if flags else None,
            }
            history.append(row)
            logger.log(row, step=self.total_steps)
            if callback is not None and callback(row) is False:
                break

    # -- persistence ----------------------------------------------------------

    def save(
        self,
        path: str | Path,
        schema: dict[str, Any] | None = None,
        *,
        scenario: str = "",
        method: str = "reinforce",
    ) -> Path:
        """Write the networks, config, schema and format version with ``torch.save``.

        The file holds only plain types and tensors, so :meth:`load` reads it
        with ``torch.load(weights_only=True)``. Optimizer and rng states are
        not saved: a loaded agent acts and evaluates; retraining restarts them.
        ``PATH.json`` (:func:`whsim.modelfile.write_sidecar`) records the
        file's SHA-256, the scenario, the method and the versions.

        Args:
            path: Destination file (conventionally ``.pt``).
            schema: The observation schema the model was trained on; defaults
                to :attr:`schema`.
            scenario: Scenario trained on (default: the schema's ``scenario``).
            method: Training method, recorded in the sidecar.

        Returns:
            The path written.
        """
        path = Path(path)
        payload = {
            "format": FORMAT,
            "version": FORMAT_VERSION,
            "obs_dim": self.obs_dim,
            "n_actions": self.n_actions,
            "config": self.config.to_dict(),
            "schema": schema if schema is not None else self.schema,
            "epoch": self.epoch,
            "total_steps": self.total_steps,
            "policy": self.policy.state_dict(),
            "value": self.value.state_dict() if self.value is not None else None,
        }
        torch.save(payload, path)
        scenario = scenario or modelfile.scenario_of(payload["schema"])
        modelfile.write_sidecar(path, scenario=scenario, method=method)
        return path

    @classmethod
    def load(cls, path: str | Path) -> ReinforceAgent:
        """An agent from a file written by :meth:`save`.

        Raises:
            ModelFileError: the file is missing, not a torch file, not a whsim
                REINFORCE model, of an unsupported version, or its weights do
                not match its config.
        """
        path = Path(path)
        if not path.is_file():
            raise ModelFileError(f"{path}: no such REINFORCE model file; train one and save() it")
        data, _ = modelfile.read_torch(path)
        fmt = data.get("format") if isinstance(data, dict) else None
        if fmt != FORMAT:
            raise ModelFileError(
                f"{path}: format is {fmt!r}, expected {FORMAT!r}; "
                "is this a model saved by ReinforceAgent.save()?"
            )
        version = data.get("version")
        if not isinstance(version, int) or not 1 <= version <= FORMAT_VERSION:
            raise ModelFileError(
                f"{path}: format version {version!r} is not supported (this whsim reads 1.."
                f"{FORMAT_VERSION}); upgrade whsim or retrain"
            )
        try:
            config = ReinforceConfig.from_dict(data["config"])
            agent = cls(int(data["obs_dim"]), int(data["n_actions"]), config)
            agent.policy.load_state_dict(data["policy"])
            if agent.value is not None:
                agent.value.load_state_dict(data["value"])
            agent.schema = data.get("schema")
            agent.epoch = int(data.get("epoch", 0))
            agent.total_steps = int(data.get("total_steps", 0))
        except (KeyError, TypeError, ValueError, RuntimeError, AttributeError) as exc:
            msg = f"{path}: corrupt or incompatible REINFORCE model ({modelfile.first_line(exc)})"
            raise ModelFileError(msg) from None
        return agent

    def parameters(self) -> Iterable[torch.Tensor]:
        """Policy then value parameters (for determinism checks and inspection)."""
        yield from self.policy.parameters()
        if self.value is not None:
            yield from self.value.parameters()
