"""Double DQN with branching (one head per robot) or joint outputs: seed 000's super-agent.

Seed 000, Architecture and Methods 1-5: a feed-forward network reads the
flattened warehouse state; its output layer is either **split** (10 nodes for
2 robots: one 5-way head per robot, Methods 1, 2, 3 and 5) or **joint** (25 =
5**2 nodes, one per combination of moves, Method 4). Learning is the seed's
Double DQN::

    Y = R + gamma * Q_target(S', argmax_a Q_current(S', a))

with the target network a hard copy of the current one every ``m`` env steps
(``DQNConfig.target_update``).

**Split output, one TD target per head.** Head ``h`` (robot ``h``) has its own
target ``y_h = r + gamma (1 - terminated) Q_target_h(s', argmax_a
Q_online_h(s', a))``: the shared team reward bootstraps from that robot's own
branch (the "independent branches" choice of Tavakoli et al. 2018, Action
Branching Architectures). The loss is the **mean** over heads of the per-head
Huber (or MSE) losses, so its scale does not grow with the fleet. The greedy
action is the per-head argmax. With a single head (the joint output) all of
this is exactly plain Double DQN over ``5**n`` actions.

**Bodies.** ``"mlp"``: the :class:`~policies.learning.dqn.QNetwork`-style
ReLU MLP over the flat vector. ``"cnn"``: two 3x3 convolutions (32 channels,
padding 1) over a ``(C, rows, cols)`` image, flattened into the MLP
(the seed's Method 6 extension).

Hyperparameters come from :class:`~policies.learning.dqn.DQNConfig`
(``double`` is always on); replay is :class:`~policies.learning.replay.ReplayBuffer`
with one action entry per head.

**Model files.** A plain dict written with ``torch.save`` and read with
``torch.load(weights_only=True)``: ``format`` (``"whsim.superagent"``),
``version``, ``method``, ``whsim_version``, ``scenario``, ``seed``, ``config``, ``heads``,
``obs`` (``"flat"`` / ``"grid"``), ``obs_schema``, ``body``, and the state
dicts. A checkpoint adds what resuming needs to continue bit for bit: the
optimiser, the step and update counters, the last loss and mean Q (logged), the
exploration, replay and torch random states and the replay buffer itself
(``replay``: its stored rows as tensors, size and write position; see
:meth:`~policies.learning.replay.ReplayBuffer.state`), or, for ``whsim
train``'s checkpoints, in place of the rows a ``replay_chunks`` reference to
chunk files beside the checkpoint
(:class:`~policies.learning.replay.ReplayChunkFiles`), which :meth:`SuperAgent.read`
joins back. A missing, corrupt or
incompatible file raises :class:`~whsim.errors.ModelFileError` naming the path.
"""

from __future__ import annotations

import io
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from policies.learning.dqn import DQNConfig, train_round
from policies.learning.replay import Batch, ReplayBuffer, ReplayChunkFiles, read_replay_chunks
from policies.learning.schedules import Linear
from whsim.errors import ModelFileError
from whsim.layout import Action

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "SUPERAGENT_CONFIG",
    "BranchingQNetwork",
    "SuperAgent",
    "double_dqn_targets",
]

FORMAT = "whsim.superagent"
"""The ``format`` field of a super-agent model file."""
FORMAT_VERSION = 1
"""The model-file version this code reads and writes."""

SUPERAGENT_CONFIG = DQNConfig(
    hidden=(256, 256),
    lr=5e-4,
    gamma=0.99,
    batch_size=64,
    buffer_size=100_000,
    learning_starts=1_000,
    train_freq=4,
    gradient_steps=1,
    target_update=2_000,
    double=True,
    loss="huber",
    max_grad_norm=10.0,
    eps_start=1.0,
    eps_end=0.05,
    eps_fraction=0.2,
    seed=0,
)
"""Defaults of ``whsim train`` (the seed gives no numbers beyond Double DQN,
the hard target copy and ~1M steps)."""


class BranchingQNetwork(nn.Module):
    """A shared body with one linear Q head per action branch.

    Args:
        obs_shape: ``(D,)`` for the MLP body, ``(C, rows, cols)`` for the CNN body.
        heads: Actions of each head (``[5, 5]`` split, ``[25]`` joint).
        hidden: Hidden widths of the MLP (after the convolutions for ``"cnn"``).
        body: ``"mlp"`` or ``"cnn"``.

    ``forward`` returns ``(B, sum(heads))``; :meth:`split` cuts it per head.
    """

    def __init__(
        self,
        obs_shape: Sequence[int],
        heads: Sequence[int],
        hidden: Sequence[int],
        body: str = "mlp",
    ) -> None:
        super().__init__()
        self.heads = [int(h) for h in heads]
        self.body_kind = body
        layers: list[nn.Module] = []
        if body == "cnn":
            if len(obs_shape) != 3:
                raise ValueError(f"the cnn body needs a (C, rows, cols) input, got {obs_shape}")
            c, r, k = (int(s) for s in obs_shape)
            layers += [
                nn.Conv2d(c, 32, 3, padding=1),
                nn.ReLU(),
                nn.Conv2d(32, 32, 3, padding=1),
                nn.ReLU(),
                nn.Flatten(),
            ]
            width = 32 * r * k
        elif body == "mlp":
            layers.append(nn.Flatten())
            width = int(np.prod(obs_shape))
        else:
            raise ValueError(f"body must be 'mlp' or 'cnn', got {body!r}")
        for h in hidden:
            layers += [nn.Linear(width, int(h)), nn.ReLU()]
            width = int(h)
        self.body = nn.Sequential(*layers)
        self.out = nn.Linear(width, sum(self.heads))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Q-values of every head, concatenated: ``(B, sum(heads))``."""
        return self.out(self.body(obs))

    def split(self, q: torch.Tensor) -> list[torch.Tensor]:
        """Per-head views ``(B, heads[h])`` of a :meth:`forward` output."""
        return list(torch.split(q, self.heads, dim=-1))


def double_dqn_targets(
    online_next: Sequence[torch.Tensor],
    target_next: Sequence[torch.Tensor],
    rewards: torch.Tensor,
    terminated: torch.Tensor,
    gamma: float,
) -> torch.Tensor:
    """Per-head Double DQN targets, shape ``(B, heads)``.

    ``y[:, h] = r + gamma * (1 - terminated) * target_next[h][a*_h]`` with
    ``a*_h = argmax online_next[h]`` (the current network selects, the target
    network evaluates; ties to the lowest index).
    """
    not_done = 1.0 - terminated.float()
    widths = {q.shape[1] for q in online_next}
    if len(online_next) > 1 and len(widths) == 1 and _adjacent(online_next, target_next):
        # Heads of one width side by side in one output (the split methods):
        # every head's argmax and gather in one call each, the same values.
        b, n = online_next[0].shape[0], len(online_next)
        qo = online_next[0].as_strided((b, n, widths.pop()), _head_strides(online_next[0]))
        qt = target_next[0].as_strided(qo.shape, _head_strides(target_next[0]))
        q_next = qt.gather(2, qo.argmax(dim=2, keepdim=True)).squeeze(2)
    else:
        cols = []
        for qo, qt in zip(online_next, target_next, strict=True):
            a_star = qo.argmax(dim=1, keepdim=True)
            cols.append(qt.gather(1, a_star).squeeze(1))
        q_next = torch.stack(cols, dim=1)
    return rewards.unsqueeze(1) + gamma * not_done.unsqueeze(1) * q_next


def _double_dqn_targets_np(
    online_next: np.ndarray,
    target_next: np.ndarray,
    heads: Sequence[int],
    rewards: np.ndarray,
    terminated: np.ndarray,
    gamma: float,
) -> np.ndarray:
    """:func:`double_dqn_targets` on the concatenated ``(B, sum(heads))`` outputs, in numpy.

    The same float32 operations in the same order (``r + (gamma (1 - done))
    q_next``); argmax ties go to the lowest index in both.
    """
    b = online_next.shape[0]
    if len(heads) > 1 and min(heads) == max(heads):
        qo = online_next.reshape(b, len(heads), heads[0])
        qt = target_next.reshape(qo.shape)
        q_next = np.take_along_axis(qt, qo.argmax(axis=2)[:, :, None], axis=2)[:, :, 0]
    else:
        q_next = np.empty((b, len(heads)), dtype=np.float32)
        start = 0
        for h, width in enumerate(heads):
            cut = slice(start, start + width)
            a_star = online_next[:, cut].argmax(axis=1)
            q_next[:, h] = target_next[:, cut][np.arange(b), a_star]
            start += width
    not_done = np.float32(1.0) - np.asarray(terminated).astype(np.float32)
    scale = np.float32(gamma) * not_done
    return np.asarray(rewards, dtype=np.float32)[:, None] + scale[:, None] * q_next


def _td_loss_grad(
    out: np.ndarray,
    target_next: np.ndarray,
    heads: Sequence[int],
    offsets: np.ndarray,
    batch: Batch,
    gamma: float,
    huber: bool,
    compiled: bool = True,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The taken actions' Q, the per-entry loss and its gradient on the online output.

    ``out`` is the online network's output on ``obs`` (rows ``:B``) then
    ``next_obs`` (rows ``B:``), ``target_next`` the target network's on
    ``next_obs``. Returns ``q`` and ``loss`` ``(B, heads)`` and the gradient
    of the mean loss with respect to ``out[:B]`` (zero outside the taken
    columns). Compiled (:func:`_td_kernel`) where numba is installed; the
    numpy code below (``compiled=False``: ATen's formulas, op for op, in
    float32) is the reference it is tested against.
    """
    b = len(batch.rewards)
    if compiled and _td_kernel is not None:
        q = np.empty((b, len(heads)), dtype=np.float32)
        loss = np.empty_like(q)
        grad = np.zeros((b, out.shape[1]), dtype=np.float32)
        _td_kernel(
            out, target_next, np.asarray(heads, dtype=np.int64), offsets,
            np.asarray(batch.actions, dtype=np.int64).reshape(b, -1),
            np.asarray(batch.rewards, dtype=np.float32), np.asarray(batch.terminated, dtype=bool),
            np.float32(gamma), huber, q, loss, grad,
        )  # fmt: skip
        return q, loss, grad
    q_all, online_next = out[:b], out[b:]
    y = _double_dqn_targets_np(
        online_next, target_next, heads, batch.rewards, batch.terminated, gamma
    )
    rows = np.arange(b)[:, None]
    cols = np.asarray(batch.actions, dtype=np.int64).reshape(b, -1) + offsets
    q = q_all[rows, cols]
    diff = q - y
    n = diff.size
    if huber:
        # smooth_l1_loss (beta 1, mean) and smooth_l1_loss_backward.
        loss = np.where(np.abs(diff) < 1.0, 0.5 * diff * diff, np.abs(diff) - 0.5)
        norm = np.float32(1.0 / n)
        grad_q = np.where(diff <= -1.0, -norm, np.where(diff >= 1.0, norm, norm * diff))
    else:  # mse_loss and mse_loss_backward
        loss = diff * diff
        grad_q = diff * np.float32(2.0 / n)
    grad = np.zeros_like(q_all)
    grad[rows, cols] = grad_q
    return q, loss, grad


def _td_kernel_py(
    out: np.ndarray,
    target_next: np.ndarray,
    heads: np.ndarray,
    offsets: np.ndarray,
    actions: np.ndarray,
    rewards: np.ndarray,
    terminated: np.ndarray,
    gamma: np.float32,
    huber: bool,
    q: np.ndarray,
    loss: np.ndarray,
    grad: np.ndarray,
) -> None:
    """:func:`_td_loss_grad`'s numpy reference as one loop (compiled to :func:`_td_kernel`).

    Every operation is a float32 one in the reference's order (no fast-math:
    the same roundings); argmax ties and NaNs go to the lowest index.
    """
    b, n_heads = q.shape
    n = b * n_heads
    norm = np.float32(1.0 / n) if huber else np.float32(2.0 / n)
    half = np.float32(0.5)
    for r in range(b):
        scale = gamma * (np.float32(1.0) - np.float32(terminated[r]))
        for k in range(n_heads):
            start = offsets[k]
            best = start
            for c in range(start + 1, start + heads[k]):
                if out[b + r, best] != out[b + r, best]:
                    break
                if out[b + r, c] > out[b + r, best] or out[b + r, c] != out[b + r, c]:
                    best = c
            y = rewards[r] + scale * target_next[r, best]
            col = start + actions[r, k]
            value = out[r, col]
            d = value - y
            q[r, k] = value
            if huber:
                ad = abs(d)
                loss[r, k] = half * d * d if ad < 1.0 else ad - half
                if d <= -1.0:
                    grad[r, col] = -norm
                elif d >= 1.0:
                    grad[r, col] = norm
                else:
                    grad[r, col] = norm * d
            else:
                loss[r, k] = d * d
                grad[r, col] = d * norm


def _head_strides(q: torch.Tensor) -> tuple[int, int, int]:
    """Strides ``(row, head, action)`` of equal heads cut from one row-major output."""
    return (q.stride(0), q.shape[1] * q.stride(1), q.stride(1))


def _adjacent(*groups: Sequence[torch.Tensor]) -> bool:
    """Each group's heads are consecutive column blocks of one tensor (``split``'s views)."""
    for heads in groups:
        first = heads[0]
        for k, q in enumerate(heads):
            if (
                q.untyped_storage().data_ptr() != first.untyped_storage().data_ptr()
                or q.stride() != first.stride()
                or q.storage_offset() != first.storage_offset() + k * q.shape[1] * q.stride(1)
            ):
                return False
    return True


def _fused_adam_step(opt: torch.optim.Optimizer) -> None:
    """``opt.step()`` for the fused Adam of :func:`_adam`, without the wrapper's bookkeeping.

    ``Optimizer.step`` (hooks, grouping the tensors by device, the
    per-call checks) costs more than the fused kernel itself on these small
    networks. This runs what ``torch.optim.adam._fused_adam`` runs for one
    CPU float32 group (count the step, one ``_fused_adam_`` call), bit for
    bit, with the tensor lists of :func:`_fused_adam_plan`; anything else (no
    state yet, another group layout or option, a parameter without a
    gradient) goes through ``opt.step()``.
    """
    plan = _fused_adam_plan(opt)
    if plan is None:
        opt.step()
        return
    group, steps_base, params, grads, exp_avgs, exp_avg_sqs, steps = plan
    steps_base.add_(1)  # every parameter's step count: one add (torch adds 1 to each)
    beta1, beta2 = group["betas"]
    torch._fused_adam_(
        params,
        grads,
        exp_avgs,
        exp_avg_sqs,
        [],
        steps,
        amsgrad=False,
        lr=group["lr"],
        beta1=float(beta1),
        beta2=float(beta2),
        weight_decay=group["weight_decay"],
        eps=group["eps"],
        maximize=False,
        grad_scale=None,
        found_inf=None,
    )


def _fused_adam_plan(opt: torch.optim.Optimizer) -> tuple | None:
    """The tensor lists :func:`_fused_adam_step` passes to ``_fused_adam_``, or None.

    None unless the optimizer is one plain fused Adam group whose every
    parameter has a gradient and a state. The lists are kept on the
    optimizer while its state, its parameter list, the step tensors and the
    gradients stay the same objects (``load_state_dict`` replaces the state;
    ``zero_grad(set_to_none=True)`` drops the gradients).

    The step counts become 0-dim views of one tensor (``steps_base``), so one
    ``add_`` counts the step of every parameter. Each parameter keeps its own
    count (an ``opt.step()`` in between adds 1 to each view, as it would to
    separate tensors), and a saved state holds the same values.
    """
    groups = opt.param_groups
    if len(groups) != 1 or not isinstance(opt, torch.optim.Adam):
        return None
    group = groups[0]
    if not (
        group.get("fused")
        and not group.get("amsgrad")
        and not group.get("maximize")
        and not group.get("decoupled_weight_decay", False)
        and not group.get("capturable")
        and not group.get("differentiable")
        and isinstance(group["lr"], float)
    ):
        return None
    params = group["params"]
    state = opt.state
    cached = opt.__dict__.get("_whsim_fused_plan")
    if cached is not None and cached[0] is state and cached[1] is params:
        dicts, plan = cached[2], cached[3]
        grads, steps = plan[3], plan[6]
        if (
            len(params) == len(grads)
            and all(p.grad is g for p, g in zip(params, grads, strict=True))
            and all(d.get("step") is s for d, s in zip(dicts, steps, strict=True))
        ):
            return plan
    if not all(p.grad is not None and p in state for p in params):
        return None
    dicts = [state[p] for p in params]
    old = [d["step"] for d in dicts]
    if not all(
        isinstance(s, torch.Tensor) and s.dim() == 0 and s.dtype == old[0].dtype for s in old
    ):
        return None
    steps_base = torch.stack(old)
    steps = [steps_base[i] for i in range(len(old))]
    for d, s in zip(dicts, steps, strict=True):
        d["step"] = s
    plan = (
        group,
        steps_base,
        params,
        [p.grad for p in params],
        [d["exp_avg"] for d in dicts],
        [d["exp_avg_sq"] for d in dicts],
        steps,
    )
    opt.__dict__["_whsim_fused_plan"] = (state, params, dicts, plan)
    return plan


def _clip_grad_norm(grads: list[torch.Tensor], flat: tuple, max_norm: float) -> None:
    """``nn.utils.clip_grad_norm_(params, max_norm)`` on the gradients ``grads``, bit for bit.

    ``flat`` holds 1-D numpy views of ``grads``. A compiled float64 sum of
    squares (:func:`_sum_squares_kernel`) bounds the norm first: at most half
    of ``max_norm`` (the super-agent's norms stay far below its 10), no
    float32 rounding brings ``clip_grad_norm_``'s norm up to ``max_norm``,
    so its coefficient is above 1 and clamped to 1: the gradients stay as
    they are, as here. Otherwise (a NaN or inf included) this runs
    ``clip_grad_norm_``'s arithmetic: ``_foreach_norm``, the norm of the
    norms, ``max / (norm + 1e-6)`` in float32, clamped at 1, and a multiply
    unless that is 1.
    """
    if _sum_squares is not None and _sum_squares(flat) <= 0.25 * max_norm * max_norm:
        return
    total = torch.linalg.vector_norm(torch.stack(torch._foreach_norm(grads, 2.0)), 2.0)
    # clip_grad_norm_'s coefficient in float32: max * (1 / (norm + 1e-6)).
    coef = np.float32(max_norm) * (np.float32(1.0) / (total.numpy() + np.float32(1e-6)))
    # clamp(max=1): a factor of 1 leaves the gradients as they are; a NaN factor
    # (a NaN gradient) makes them all NaN, as clip_grad_norm_'s multiply does.
    if not coef >= 1.0:
        torch._foreach_mul_(grads, float(coef))


def _sum_squares_kernel(arrays: tuple) -> float:
    """The sum of the squares of every entry of ``arrays`` (1-D float32), in float64."""
    total = 0.0
    for a in arrays:
        for i in range(a.shape[0]):  # an index loop: compiled to vector lanes
            v = np.float64(a[i])
            total += v * v
    return total


@dataclass(frozen=True, slots=True)
class _MLPPlan:
    """The tensors a fast MLP gradient step reads (see ``SuperAgent._mlp_plan``).

    ``weights`` / ``biases`` are detached views of the online layers'
    parameters, ``weights_t`` their transposes (``F.linear``'s operand), the
    ``_np`` lists numpy views of the biases; ``target_*`` the same for the
    target network; ``grads`` the online parameters' ``.grad`` tensors
    (weight, bias per layer), ``grads_np`` their 1-D numpy views and
    ``scratch`` the transposed first-layer weight gradient of
    :func:`_sparse_weight_grad`.
    """

    layers: list[nn.Linear]
    target: list[nn.Linear]
    weights: list[torch.Tensor]
    weights_t: list[torch.Tensor]
    biases: list[torch.Tensor]
    biases_np: list[np.ndarray]
    target_weights_t: list[torch.Tensor]
    target_biases: list[torch.Tensor]
    target_biases_np: list[np.ndarray]
    offsets: np.ndarray
    grads: list[torch.Tensor]
    grads_np: tuple
    scratch: np.ndarray


def _adam(params: Any, lr: float) -> torch.optim.Optimizer:
    """Adam with the fused CPU kernel where this torch has one.

    One fused kernel updates every parameter at once: on this project's small
    networks it takes a third of the time of the per-tensor update (measured
    by ``benchmarks/bench_train.py``), and a gradient step is most of a
    training step. Same algorithm and state either way.
    """
    params = list(params)  # read twice when the fused kernel is refused
    try:
        return torch.optim.Adam(params, lr=lr, fused=True)
    except (RuntimeError, TypeError, ValueError):  # an older torch: no fused CPU Adam
        return torch.optim.Adam(params, lr=lr)


class SuperAgent:
    """Epsilon-greedy Double DQN over branching (split) or joint Q outputs.

    Args:
        obs_shape: Observation shape (``env.observation_space.shape``).
        heads: Actions per head: ``[5] * n_robots`` (split) or ``[5**n_robots]`` (joint).
        config: Hyperparameters (``double`` is forced on).
        body: ``"mlp"`` or ``"cnn"``.
        method: ``"m1"`` ... ``"m5"`` (recorded, and used to decode actions).
        obs: ``"flat"`` or ``"grid"`` (recorded).
        obs_schema: What the observation encodes (scenario, cells, robots, shape).

    Actions are arrays of one index per head (a one-entry array for joint).
    """

    def __init__(
        self,
        obs_shape: Sequence[int],
        heads: Sequence[int],
        config: DQNConfig | None = None,
        *,
        body: str = "mlp",
        method: str = "m1",
        obs: str = "flat",
        obs_schema: Mapping[str, Any] | None = None,
    ) -> None:
        cfg = replace(config or SUPERAGENT_CONFIG, double=True)
        self.config = cfg
        self.obs_shape = tuple(int(s) for s in obs_shape)
        self.heads = [int(h) for h in heads]
        self.body = body
        self.method = method
        self.obs = obs
        self.obs_schema: dict[str, Any] = dict(obs_schema or {})
        torch.manual_seed(cfg.seed)
        self.online = BranchingQNetwork(self.obs_shape, self.heads, cfg.hidden, body)
        self.target = BranchingQNetwork(self.obs_shape, self.heads, cfg.hidden, body)
        self.target.load_state_dict(self.online.state_dict())
        self.target.requires_grad_(False)
        self.optimizer = _adam(self.online.parameters(), cfg.lr)
        explore_seq, replay_seq = np.random.SeedSequence(cfg.seed).spawn(2)
        self._explore_rng = np.random.default_rng(explore_seq)
        self.buffer = ReplayBuffer(
            cfg.buffer_size,
            self.obs_shape,
            rng=np.random.default_rng(replay_seq),
            action_shape=(len(self.heads),),
        )
        self.num_steps = 0
        self.num_updates = 0
        self.last_loss = math.nan
        self.last_mean_q = math.nan

    # ---------------------------------------------------------------- acting
    def numpy_policy(self) -> Any:
        """A copy of the online MLP as numpy matrices (None for the CNN body).

        For acting in the engine: one tiny forward pass per tick runs faster in
        numpy than through torch, and never touches torch's thread pool.
        """
        if self.body != "mlp":
            return None
        return [
            (m.weight.detach().numpy().T.astype(np.float64), m.bias.detach().numpy().copy())
            for m in self._linear_layers()
        ]

    def greedy_numpy(self, obs: np.ndarray, weights: Any) -> np.ndarray:
        """:meth:`greedy` computed with :meth:`numpy_policy`'s matrices."""
        return self._greedy_mlp(np.asarray(obs, dtype=np.float64).reshape(-1), weights)

    def _greedy_mlp(self, z: np.ndarray, weights: Any) -> np.ndarray:
        """Per-head argmax of the MLP ``weights`` (``(W.T, b)`` pairs) at input ``z``."""
        last = len(weights) - 1
        for k, (w, b) in enumerate(weights):
            z = z @ w
            z += b  # in place: the same sum as ``z @ w + b``, one temporary fewer
            if k < last:
                np.maximum(z, 0.0, out=z)
        heads = self.heads
        if len(heads) > 1 and min(heads) == max(heads):
            # Equal heads (the split methods): one argmax call over a (heads, width)
            # view; both take the first maximum, so the same actions.
            return z.reshape(len(heads), heads[0]).argmax(axis=1).astype(np.int64, copy=False)
        out, start = [], 0
        for h in heads:
            out.append(int(np.argmax(z[start : start + h])))
            start += h
        return np.array(out, dtype=np.int64)

    def q_values(self, obs: np.ndarray) -> list[np.ndarray]:
        """Online Q-values of one observation, one array per head."""
        with torch.no_grad():
            x = torch.from_numpy(np.asarray(obs, dtype=np.float32)[None])
            return [q[0].numpy() for q in self.online.split(self.online(x))]

    def greedy(self, obs: np.ndarray) -> np.ndarray:
        """Per-head argmax (ties to the lowest index), shape ``(heads,)``.

        The MLP body runs in numpy on live views of the online weights: one
        observation is a few matrix-vector products, which cost less in numpy
        than the overhead of a torch forward pass (training acts every step).
        The views share memory with the parameters, which the optimizer and
        ``load_state_dict`` update in place, so they always hold the current
        weights.
        """
        if self.body != "mlp":
            return np.array([int(np.argmax(q)) for q in self.q_values(obs)], dtype=np.int64)
        x = np.asarray(obs, dtype=np.float32).reshape(-1)
        if _greedy_kernel is not None:
            weights, biases, heads = self._kernel_views()
            out = np.empty(len(heads), dtype=np.int64)
            _greedy_kernel(x, weights, biases, heads, out)
            return out
        return self._greedy_mlp(x, self._weight_views())

    def __getstate__(self) -> dict[str, Any]:
        # The weight views are numpy views of this process's tensors: a copy of
        # the agent takes its own (see _weight_views).
        state = dict(self.__dict__)
        for views in ("_views", "_kviews", "_plan", "_wt"):
            state.pop(views, None)
        return state

    def _weight_views(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """numpy views ``(W.T, b)`` of the online linear layers, kept between calls.

        Taken again when the network object or its storage changes (a copy,
        an unpickled agent); the optimizer and ``load_state_dict`` write in
        place, so between those the views follow every update.
        """
        key = (id(self.online), self.online.out.weight.data_ptr())
        cached = getattr(self, "_views", None)
        if cached is None or cached[0] != key:
            views = [
                (m.weight.detach().numpy().T, m.bias.detach().numpy())
                for m in self._linear_layers()
            ]
            cached = self._views = (key, views)
        return cached[1]

    def _kernel_views(self) -> tuple[tuple, tuple, np.ndarray]:
        """numpy views ``W`` (``(out, in)``) and ``b`` of the online layers, and the heads.

        For :func:`_greedy_kernel`; kept like :meth:`_weight_views` (live
        views of the parameters).
        """
        key = (id(self.online), self.online.out.weight.data_ptr())
        cached = getattr(self, "_kviews", None)
        if cached is None or cached[0] != key:
            layers = self._linear_layers()
            views = (
                tuple(m.weight.detach().numpy() for m in layers),
                tuple(m.bias.detach().numpy() for m in layers),
                np.asarray(self.heads, dtype=np.int64),
            )
            cached = self._kviews = (key, views)
        return cached[1]

    def _linear_layers(self) -> list[nn.Linear]:
        """The online MLP's linear layers in order (body, then the heads' output)."""
        return [m for m in self.online.body if isinstance(m, nn.Linear)] + [self.online.out]

    def act(self, obs: np.ndarray, epsilon: float) -> np.ndarray:
        """Uniform random per-head actions with probability ``epsilon``, else greedy."""
        if self._explore_rng.random() < epsilon:
            return np.array([self._explore_rng.integers(h) for h in self.heads], dtype=np.int64)
        return self.greedy(obs)

    def greedy_moves(self, obs: np.ndarray, weights: Any = None) -> np.ndarray:
        """Per-robot moves of the greedy action (decodes the joint index).

        ``weights`` from :meth:`numpy_policy` computes it in numpy.
        """
        a = self.greedy(obs) if weights is None else self.greedy_numpy(obs, weights)
        n = int(self.obs_schema.get("n_robots", len(a)))
        if len(self.heads) == 1 and n > 1:
            # The joint index, robot 0 the most significant digit (as
            # policies.dispatch.superagent.encode_joint writes it): C order.
            return np.array(np.unravel_index(int(a[0]), (len(Action),) * n), dtype=np.int64)
        return a

    def epsilon_schedule(self, total_steps: int) -> Linear:
        """Linear ``eps_start -> eps_end`` over ``eps_fraction * total_steps`` steps."""
        cfg = self.config
        return Linear(cfg.eps_start, cfg.eps_end, max(1, int(cfg.eps_fraction * total_steps)))

    # -------------------------------------------------------------- learning
    def td_targets(self, batch: Batch) -> torch.Tensor:
        """The per-head Double DQN targets of a batch, ``(B, heads)``."""
        next_obs = torch.as_tensor(np.asarray(batch.next_obs, dtype=np.float32))
        with torch.no_grad():
            online = self.online.split(self.online(next_obs))
            target = self.target.split(self.target(next_obs))
            return double_dqn_targets(
                online,
                target,
                torch.as_tensor(np.asarray(batch.rewards, dtype=np.float32)),
                torch.as_tensor(np.asarray(batch.terminated)),
                self.config.gamma,
            )

    def train_step(self, batch: Batch) -> float:
        """One gradient step: mean over heads of the per-head TD losses.

        The MLP body takes :meth:`_train_step_mlp` (the same arithmetic
        without autograd); the CNN body takes :meth:`train_step_autograd`.
        """
        if self.body == "mlp":
            return self._train_step_mlp(batch)
        return self.train_step_autograd(batch)

    def train_step_autograd(self, batch: Batch) -> float:
        """:meth:`train_step` through autograd (any body; the MLP path's reference)."""
        cfg = self.config
        obs = torch.as_tensor(np.asarray(batch.obs, dtype=np.float32))
        actions = torch.as_tensor(np.asarray(batch.actions, dtype=np.int64))
        y = self.td_targets(batch)
        qs = self.online.split(self.online(obs))
        q = torch.stack(
            [qh.gather(1, actions[:, h : h + 1]).squeeze(1) for h, qh in enumerate(qs)], dim=1
        )
        loss = F.smooth_l1_loss(q, y) if cfg.loss == "huber" else F.mse_loss(q, y)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if cfg.max_grad_norm is not None:
            nn.utils.clip_grad_norm_(self.online.parameters(), cfg.max_grad_norm)
        self.optimizer.step()
        self.num_updates += 1
        self.last_loss = float(loss.item())
        self.last_mean_q = float(q.detach().mean().item())
        return self.last_loss

    def _train_step_mlp(self, batch: Batch) -> float:
        """:meth:`train_step_autograd` for the MLP body, with the backward pass written out.

        A training step is mostly this gradient step, and on a 256x256 MLP
        with batch 64 autograd's bookkeeping and the dozens of small torch
        calls around the matrix products (graph nodes, module calls, the
        per-head gather and stack, the loss, the clipping) cost about as
        much as the products themselves. Here:

        * the products are the same ATen ``addmm``/``mm`` calls (``F.linear``
          is ``addmm``); the online network reads ``obs`` and ``next_obs`` in
          one pass of ``2B`` rows (each row's product is computed on its own,
          so the rows come out as in two passes);
        * a mostly-zero input (the env's one-hot observations) enters the
          first hidden layer through its nonzero entries only
          (:func:`_sparse_relu`), a third of the products' work, and so does
          that layer's weight gradient (:func:`_sparse_weight_grad`);
        * the work on the ``(B, heads)`` outputs (Double-DQN targets, Huber or
          MSE gradient, the scatter into the taken columns) is one compiled
          loop with ATen's float32 formulas (:func:`_td_loss_grad`);
        * clipping (:func:`_clip_grad_norm`) keeps ``clip_grad_norm_``'s
          arithmetic where it can change a gradient and skips it where a
          compiled bound on the norm shows it cannot;
        * the fused Adam update is one kernel call on kept tensor lists
          (:func:`_fused_adam_step`).

        The weights, the optimizer moments, the loss and the mean Q equal
        autograd's bit for bit on this machine's MKL, at the training sizes
        too, and do not depend on torch's thread count
        (``tests/test_superagent_fast_step.py``).
        """
        cfg = self.config
        plan = self._mlp_plan()
        layers, grads = plan.layers, plan.grads
        b = len(batch.rewards)
        obs = np.asarray(batch.obs, dtype=np.float32).reshape(b, -1)
        nxt = np.asarray(batch.next_obs, dtype=np.float32).reshape(b, -1)
        last = len(layers) - 1
        both = np.concatenate((obs, nxt))
        # A sparse input (the flat and grid observations are mostly zeros) enters
        # the first hidden layer through its nonzero entries only (_sparse_relu),
        # and so does its weight gradient (_sparse_weight_grad).
        sparse = _sparse_kernel is not None and last > 0 and 4 * np.count_nonzero(both) <= both.size
        # The plan's weights are detached views of the parameters: the products
        # below record no graph (no torch.no_grad() needed).
        # Each layer's input, obs rows first: the backward pass reads rows [:b].
        inputs = [torch.from_numpy(both)]
        h_t = torch.from_numpy(nxt)
        if sparse:
            w0 = self._transposed(layers[0], fresh=True)
            inputs.append(_sparse_relu(both, w0, plan.biases_np[0]))
            h_t = _sparse_relu(nxt, self._transposed(plan.target[0]), plan.target_biases_np[0])
        for k in range(len(inputs) - 1, len(layers)):
            h = torch.addmm(plan.biases[k], inputs[-1], plan.weights_t[k])
            if k < last:
                inputs.append(h.relu_())
        for k in range(1 if sparse else 0, len(layers)):
            h_t = torch.addmm(plan.target_biases[k], h_t, plan.target_weights_t[k])
            if k < last:
                h_t.relu_()
        q, loss, grad = _td_loss_grad(
            h.numpy(), h_t.numpy(), self.heads, plan.offsets, batch, cfg.gamma, cfg.loss == "huber"
        )
        threads = torch.get_num_threads()
        g = torch.from_numpy(grad)
        for k in range(last, -1, -1):
            x = inputs[k][:b]
            w_grad, b_grad = grads[2 * k], grads[2 * k + 1]
            if k == 0 and sparse:
                _sparse_weight_grad(g.numpy(), obs, plan.scratch, w_grad.numpy())
            elif k == last and threads > 1:
                # MKL splits this small product's sum over the batch when it
                # has a second thread: one thread keeps the weights the same
                # at any thread count (tests/test_superagent_fast_step.py).
                torch.set_num_threads(1)
                torch.mm(g.t(), x, out=w_grad)
                torch.set_num_threads(threads)
            else:
                torch.mm(g.t(), x, out=w_grad)
            torch.sum(g, 0, out=b_grad)
            if k:
                g = torch.ops.aten.threshold_backward(torch.mm(g, plan.weights[k]), x, 0)
        if cfg.max_grad_norm is not None:
            _clip_grad_norm(grads, plan.grads_np, float(cfg.max_grad_norm))
        _fused_adam_step(self.optimizer)
        self.num_updates += 1
        # The mean as torch reduces it (the logged figures match autograd's).
        self.last_loss = float(torch.from_numpy(loss).mean())
        self.last_mean_q = float(torch.from_numpy(q).mean())
        return self.last_loss

    def _transposed(self, layer: nn.Linear, fresh: bool = False) -> np.ndarray:
        """``layer.weight.T`` as a C-contiguous copy; ``fresh`` copies it again.

        The online layer changes every step (``fresh``); the target's copy is
        kept until the weight's version counter moves (``load_state_dict``
        copies in place and bumps it).
        """
        cache = self.__dict__.setdefault("_wt", {})
        w = layer.weight
        key = (w.data_ptr(), w._version)
        entry = cache.get(id(layer))
        if fresh or entry is None or entry[0] != key:
            out = entry[1] if entry is not None and entry[1].shape == w.shape[::-1] else None
            if out is None:
                out = np.empty(w.shape[::-1], dtype=np.float32)
            np.copyto(out, w.detach().numpy().T)
            entry = cache[id(layer)] = (key, out)
        return entry[1]

    def _mlp_plan(self) -> _MLPPlan:
        """What :meth:`_train_step_mlp` reads besides the batch (an :class:`_MLPPlan`).

        Kept between steps (taken again when a network object or its output
        weights' storage changes, or autograd or ``zero_grad`` replaced a
        gradient): the gradients are the parameters' ``.grad`` tensors, which
        each step overwrites in place, and the weights are detached views that
        follow the optimizer's and ``load_state_dict``'s in-place writes.
        """
        # The output weights' storage too: a replaced parameter (``.to()``,
        # ``.data =``) leaves the views on the old one, as in _weight_views.
        key = (
            id(self.online),
            id(self.target),
            self.online.out.weight.data_ptr(),
            self.target.out.weight.data_ptr(),
        )
        plan = getattr(self, "_plan", None)
        if plan is not None and plan[0] == key:
            params, grads = plan[2], plan[1].grads
            # Still the parameters' own gradients (autograd or zero_grad may replace them).
            if all(p.grad is g for p, g in zip(params, grads, strict=True)):
                return plan[1]
        layers = self._linear_layers()
        target = [m for m in self.target.body if isinstance(m, nn.Linear)] + [self.target.out]
        params = [p for layer in layers for p in (layer.weight, layer.bias)]
        for p in params:
            p.grad = torch.zeros_like(p)
        grads = [p.grad for p in params]
        w = [m.weight.detach() for m in layers]
        tw = [m.weight.detach() for m in target]
        self._plan = (
            key,
            _MLPPlan(
                layers=layers,
                target=target,
                weights=w,
                weights_t=[v.t() for v in w],
                biases=[m.bias.detach() for m in layers],
                biases_np=[m.bias.detach().numpy() for m in layers],
                target_weights_t=[v.t() for v in tw],
                target_biases=[m.bias.detach() for m in target],
                target_biases_np=[m.bias.detach().numpy() for m in target],
                offsets=self._head_offsets().numpy(),
                grads=grads,
                grads_np=tuple(g.numpy().reshape(-1) for g in grads),
                scratch=np.empty(w[0].shape[::-1], dtype=np.float32),
            ),
            params,
        )
        return self._plan[1]

    def _head_offsets(self) -> torch.Tensor:
        """Each head's first column in the concatenated Q output, shape ``(heads,)``."""
        offsets = getattr(self, "_offsets", None)
        if offsets is None:
            starts = np.concatenate([[0], np.cumsum(self.heads)[:-1]]).astype(np.int64)
            offsets = self._offsets = torch.from_numpy(starts)
        return offsets

    def observe(
        self,
        obs: np.ndarray,
        action: np.ndarray,
        reward: float,
        next_obs: np.ndarray,
        terminated: bool,
        truncated: bool,
    ) -> float | None:
        """Store a transition; train every ``train_freq`` steps; copy every ``target_update``."""
        cfg = self.config
        self.buffer.add(obs, action, reward, next_obs, terminated, truncated)
        self.num_steps += 1
        loss = train_round(cfg, self.num_steps, self.buffer, self.train_step)
        if self.num_steps % cfg.target_update == 0:
            self.target.load_state_dict(self.online.state_dict())
        return loss

    # ------------------------------------------------------------ persistence
    def state(
        self,
        checkpoint: bool = False,
        extra: Mapping[str, Any] | None = None,
        replay_files: ReplayChunkFiles | None = None,
    ) -> dict:
        """The model-file dict (with ``checkpoint``, also what resuming needs).

        With ``replay_files`` (a checkpoint beside its chunk folder), the
        replay rows go to chunk files (only the changed ones are written) and
        ``replay`` holds a reference to them instead (``replay_chunks``);
        :meth:`read` joins them back. The caller commits ``replay_files``
        once the checkpoint is written.
        """
        data: dict[str, Any] = {
            "format": FORMAT,
            "version": FORMAT_VERSION,
            "method": self.method,
            "whsim_version": _version(),
            "scenario": str(self.obs_schema.get("scenario", "")),
            "seed": int(self.config.seed),
            "config": self.config.to_dict(),
            "heads": list(self.heads),
            "obs": self.obs,
            "obs_shape": list(self.obs_shape),
            "obs_schema": _plain(self.obs_schema),
            "body": self.body,
            "online": self.online.state_dict(),
            "target": self.target.state_dict(),
        }
        if checkpoint:
            data["optimizer"] = self.optimizer.state_dict()
            data["num_steps"] = self.num_steps
            data["num_updates"] = self.num_updates
            data["explore_rng"] = _plain(self._explore_rng.bit_generator.state)
            data["replay_rng"] = _plain(self.buffer._rng.bit_generator.state)
            data["torch_rng"] = torch.get_rng_state()
            data["last_loss"] = float(self.last_loss)
            data["last_mean_q"] = float(self.last_mean_q)
            if replay_files is None:
                rows = self.buffer.state()
            else:
                rows = self.buffer.state(rows=False)
                rows["replay_chunks"] = replay_files.write(self.buffer)
            data["replay"] = {
                k: torch.from_numpy(v) if isinstance(v, np.ndarray) else _plain(v)
                for k, v in rows.items()
            }
        if extra:
            data["extra"] = _plain(dict(extra))
        return data

    def to_bytes(
        self,
        checkpoint: bool = False,
        extra: Mapping[str, Any] | None = None,
        replay_files: ReplayChunkFiles | None = None,
    ) -> bytes:
        """:meth:`state` serialised with ``torch.save`` (for atomic writes)."""
        buf = io.BytesIO()
        torch.save(self.state(checkpoint, extra, replay_files), buf)
        return buf.getvalue()

    def save(self, path: str | Path, checkpoint: bool = False) -> None:
        """Write the model (or a checkpoint) to ``path`` atomically."""
        from whsim.atomic import atomic_write_bytes

        atomic_write_bytes(path, self.to_bytes(checkpoint))

    @classmethod
    def read(cls, path: str | Path) -> dict[str, Any]:
        """The checked dict of a model file.

        Raises:
            ModelFileError: Missing, unreadable, foreign format or version.
        """
        p = Path(path)
        if not p.is_file():
            raise ModelFileError(
                f"{p}: super-agent model file not found; train one with `whsim train`"
            )
        try:
            data = torch.load(p, map_location="cpu", weights_only=True)
        except Exception as exc:
            # One line: torch's own message runs to several paragraphs.
            raise ModelFileError(
                f"{p}: not a readable super-agent model file ({type(exc).__name__}; "
                "corrupt, truncated or not written by whsim)"
            ) from exc
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            got = data.get("format") if isinstance(data, dict) else type(data).__name__
            raise ModelFileError(f"{p}: format must be {FORMAT!r}, got {got!r}")
        if data.get("version") != FORMAT_VERSION:
            raise ModelFileError(
                f"{p}: format version {data.get('version')!r} is not supported (this whsim "
                f"reads version {FORMAT_VERSION}); retrain with `whsim train`"
            )
        rep = data.get("replay")
        if isinstance(rep, dict) and "replay_chunks" in rep:
            ref = rep["replay_chunks"]
            try:
                rows = read_replay_chunks(p.parent / str(ref["folder"]), ref)
            except (KeyError, TypeError, ValueError) as exc:
                raise ModelFileError(
                    f"{p}: its replay buffer cannot be read ({exc}); train again without --resume"
                ) from exc
            rep.update({k: torch.from_numpy(v) for k, v in rows.items()})
        return data

    @classmethod
    def from_state(
        cls, data: Mapping[str, Any], path: str | Path = "model", *, training: bool = True
    ) -> SuperAgent:
        """Rebuild an agent (and, for a checkpoint, its training state) from :meth:`state`.

        ``training=False`` (acting only) allocates a one-slot replay buffer
        and skips a checkpoint's replay rows.
        """
        try:
            config = DQNConfig.from_dict(data["config"])
            if not training:
                config = replace(config, buffer_size=1, batch_size=1, learning_starts=1)
            agent = cls(
                data["obs_shape"],
                data["heads"],
                config,
                body=str(data["body"]),
                method=str(data["method"]),
                obs=str(data["obs"]),
                obs_schema=data.get("obs_schema", {}),
            )
            agent.online.load_state_dict(data["online"])
            agent.target.load_state_dict(data["target"])
            if "optimizer" in data:
                agent.optimizer.load_state_dict(data["optimizer"])
                agent.num_steps = int(data["num_steps"])
                agent.num_updates = int(data["num_updates"])
                agent._explore_rng.bit_generator.state = dict(data["explore_rng"])
                agent.buffer._rng.bit_generator.state = dict(data["replay_rng"])
                torch.set_rng_state(data["torch_rng"])
                agent.last_loss = float(data.get("last_loss", math.nan))
                agent.last_mean_q = float(data.get("last_mean_q", math.nan))
                if training and "replay" in data:
                    rep = data["replay"]
                    agent.buffer.load_state(
                        {k: v.numpy() if isinstance(v, torch.Tensor) else v for k, v in rep.items()}
                    )
        except (KeyError, TypeError, ValueError, RuntimeError) as exc:
            raise ModelFileError(f"{path}: incompatible super-agent model file: {exc}") from exc
        return agent

    @classmethod
    def load(cls, path: str | Path, *, training: bool = True) -> SuperAgent:
        """Read a model (or checkpoint) file written by :meth:`save`."""
        return cls.from_state(cls.read(path), path, training=training)


def _greedy_mlp_kernel(
    x: np.ndarray, weights: tuple, biases: tuple, heads: np.ndarray, out: np.ndarray
) -> None:
    """Per-head argmax of the ReLU MLP ``(W, b)`` at ``x``, written to ``out``.

    A training step acts once: three matrix-vector products of a 256x256 MLP
    cost less as one compiled loop than as numpy calls. Each output is a dot
    product over a row of ``W`` (as ``nn.Linear`` stores it), summed in
    vector lanes (``reassoc``), so the Q-values can differ from numpy's in the
    last bits; ties (and NaNs) go to the lowest index, as ``np.argmax``'s do.
    """
    h = x
    last = len(weights) - 1
    for k in range(len(weights)):
        w = weights[k]
        b = biases[k]
        n_out, n_in = w.shape
        z = np.empty(n_out, dtype=np.float32)
        for j in range(n_out):
            s = np.float32(0.0)
            for i in range(n_in):
                s += w[j, i] * h[i]
            v = s + b[j]
            if k < last and v < 0.0:
                v = np.float32(0.0)
            z[j] = v
        h = z
    start = 0
    for a in range(len(heads)):
        best = start
        for c in range(start + 1, start + heads[a]):
            if h[best] != h[best]:  # a NaN is the maximum, as for np.argmax
                break
            if h[c] > h[best] or h[c] != h[c]:
                best = c
        out[a] = best - start
        start += heads[a]


def _sparse_relu(x: np.ndarray, weight_t: np.ndarray, bias: np.ndarray) -> torch.Tensor:
    """``relu(x @ weight_t + bias)`` for a mostly-zero ``x`` (``weight_t``: a layer's ``weight.T``).

    Each output is the bias plus the weights of the row's nonzero inputs,
    summed in input order (fused multiply-adds), which is how MKL's kernel
    sums a product this narrow: the values equal ``addmm``'s on this
    machine (the gradient-step tests compare with autograd bit for bit).
    """
    out = np.empty((x.shape[0], weight_t.shape[1]), dtype=np.float32)
    _sparse_kernel(x, weight_t, bias, out)
    return torch.from_numpy(out)


def _sparse_relu_kernel(x: np.ndarray, weight_t: np.ndarray, bias: np.ndarray, out: np.ndarray):
    """:func:`_sparse_relu`'s loop: one row at a time over its nonzero inputs.

    Four inputs per pass over the output row (one load and store of each
    sum for four multiply-adds), still added one after another in input
    order.
    """
    n_in, n_out = weight_t.shape
    nonzero = np.empty(n_in, dtype=np.int64)
    acc = np.empty(n_out, dtype=np.float32)
    for r in range(x.shape[0]):
        m = 0
        for k in range(n_in):
            if x[r, k] != 0.0:
                nonzero[m] = k
                m += 1
        acc[:] = 0.0
        t = 0
        while t + 4 <= m:
            k0, k1, k2, k3 = nonzero[t], nonzero[t + 1], nonzero[t + 2], nonzero[t + 3]
            v0, v1, v2, v3 = x[r, k0], x[r, k1], x[r, k2], x[r, k3]
            w0, w1, w2, w3 = weight_t[k0], weight_t[k1], weight_t[k2], weight_t[k3]
            for j in range(n_out):
                a = acc[j] + w0[j] * v0
                a = a + w1[j] * v1
                a = a + w2[j] * v2
                acc[j] = a + w3[j] * v3
            t += 4
        while t < m:
            k = nonzero[t]
            v = x[r, k]
            w = weight_t[k]
            for j in range(n_out):
                acc[j] += w[j] * v
            t += 1
        for j in range(n_out):
            z = bias[j] + acc[j]
            out[r, j] = z if z > 0.0 else np.float32(0.0)


def _sparse_weight_grad(g: np.ndarray, x: np.ndarray, scratch: np.ndarray, out: np.ndarray) -> None:
    """``out = g.T @ x`` (a first layer's weight gradient) for a mostly-zero ``x``.

    Each entry sums the batch rows in order (fused multiply-adds), which is
    how MKL sums this product on this machine, so ``out`` equals
    ``torch.mm(g.t(), x)`` (tested bit for bit, and by the gradient-step
    tests). ``scratch`` (``out``'s transpose) takes the row updates, one
    contiguous vector per nonzero input.
    """
    _wgrad_kernel(g, x, scratch, out)


def _sparse_weight_grad_kernel(g: np.ndarray, x: np.ndarray, acc: np.ndarray, out: np.ndarray):
    """:func:`_sparse_weight_grad`'s loop: accumulate ``out.T`` in ``acc``, then transpose."""
    b, n_out = g.shape
    n_in = x.shape[1]
    for k in range(n_in):
        for j in range(n_out):
            acc[k, j] = 0.0
    for r in range(b):
        for k in range(n_in):
            v = x[r, k]
            if v != 0.0:
                for j in range(n_out):
                    acc[k, j] += g[r, j] * v
    for j0 in range(0, n_out, 16):  # in 16x16 tiles: both sides stay in cache
        for k0 in range(0, n_in, 16):
            for j in range(j0, min(j0 + 16, n_out)):
                for k in range(k0, min(k0 + 16, n_in)):
                    out[j, k] = acc[k, j]


_greedy_kernel: Any = None
_td_kernel: Any = None
_sparse_kernel: Any = None
_sum_squares: Any = None
_wgrad_kernel: Any = None
try:  # compiled; the numpy paths (SuperAgent._greedy_mlp, _td_loss_grad) are the fallback
    from numba import njit

    _greedy_kernel = njit(cache=True, fastmath={"reassoc", "contract"})(_greedy_mlp_kernel)
    _td_kernel = njit(cache=True)(_td_kernel_py)
    _sparse_kernel = njit(cache=True, fastmath={"contract"})(_sparse_relu_kernel)
    _wgrad_kernel = njit(cache=True, fastmath={"contract"})(_sparse_weight_grad_kernel)
    # reassoc: the sum in vector lanes (any order is far inside _clip_grad_norm's margin).
    _sum_squares = njit(cache=True, fastmath={"reassoc"})(_sum_squares_kernel)
except ImportError:  # pragma: no cover - numba is a core dependency
    pass


def _version() -> str:
    from whsim import __version__

    return str(__version__)


def _plain(obj: Any) -> Any:
    """Dicts / lists / tuples of plain values (what ``weights_only`` loading accepts)."""
    if isinstance(obj, Mapping):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return float(obj)
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    return obj
