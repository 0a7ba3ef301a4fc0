"""Experience replay: uniform, prioritized (sum tree) and terminal-always buffers.

Three ring buffers share one storage layout, fixed at construction: ``obs`` and
``next_obs`` of shape ``obs_shape`` and dtype ``obs_dtype``, ``action`` of shape
``action_shape`` (a scalar by default) and dtype ``action_dtype``, a float32
``reward`` and boolean ``terminated`` / ``truncated`` flags (Gymnasium's split:
a learner bootstraps on truncation, never on termination).

- :class:`ReplayBuffer` samples uniformly with replacement.
- :class:`PrioritizedReplayBuffer` is the proportional variant of Schaul et al.
  (2016), "Prioritized Experience Replay", ICLR: ``P(i) = p_i^alpha / sum_k
  p_k^alpha`` with ``p_i = |delta_i| + eps``, sampled by stratified segments of
  a :class:`SumTree`; new transitions get the largest priority seen so far; the
  importance weights ``(N * P(i))^-beta`` are divided by their largest possible
  value over the buffer, so every weight is in ``(0, 1]`` and the
  least-probable item has weight 1; beta is annealed linearly.
- :class:`TerminalReplayBuffer` is the DQN replay of seed 002, section 4.2:
  "state transitions are stored in a experience buffer and sampled randomly,
  while terminal transitions are always sampled".

All randomness comes from the explicit ``numpy.random.Generator`` given to each
buffer; the same generator state and the same calls give the same batches.
"""

from __future__ import annotations

import hashlib
import io
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, DTypeLike, NDArray

__all__ = [
    "Batch",
    "PrioritizedReplayBuffer",
    "ReplayBuffer",
    "ReplayChunkFiles",
    "SumTree",
    "TerminalReplayBuffer",
    "read_replay_chunks",
]

Shape = tuple[int, ...]


class Batch(NamedTuple):
    """A sampled minibatch; row ``j`` of every array is one transition.

    Attributes:
        obs: Observations, shape ``(B, *obs_shape)``.
        actions: Actions, shape ``(B, *action_shape)``.
        rewards: Rewards, float32, shape ``(B,)``.
        next_obs: Next observations, shape ``(B, *obs_shape)``.
        terminated: True where the MDP ended (no bootstrap), shape ``(B,)``.
        truncated: True where a time limit cut the episode, shape ``(B,)``.
        indices: Buffer slots the rows came from (for ``update_priorities``).
        weights: Importance-sampling weights, float32 in ``(0, 1]``; all ones
            except for :class:`PrioritizedReplayBuffer`.
    """

    obs: NDArray
    actions: NDArray
    rewards: NDArray[np.float32]
    next_obs: NDArray
    terminated: NDArray[np.bool_]
    truncated: NDArray[np.bool_]
    indices: NDArray[np.int64]
    weights: NDArray[np.float32]


def _as_shape(shape: int | Shape) -> Shape:
    return (int(shape),) if isinstance(shape, int | np.integer) else tuple(int(s) for s in shape)


class ReplayBuffer:
    """Fixed-capacity ring buffer of transitions with uniform sampling.

    Slot ``i`` holds the transition added at time ``t`` with ``t % capacity ==
    i``; once full, each add overwrites the oldest transition. ``len(buffer)``
    is ``min(adds, capacity)``.

    Args:
        capacity: Number of transitions kept; must be >= 1.
        obs_shape: Shape of one observation (an int for a flat vector).
        obs_dtype: Storage dtype of observations.
        rng: The generator every sample draws from.
        action_shape: Shape of one action; ``()`` for a discrete action.
        action_dtype: Storage dtype of actions.
    """

    def __init__(
        self,
        capacity: int,
        obs_shape: int | Shape,
        obs_dtype: DTypeLike = np.float32,
        *,
        rng: np.random.Generator,
        action_shape: int | Shape = (),
        action_dtype: DTypeLike = np.int64,
    ) -> None:
        if int(capacity) < 1:
            raise ValueError(f"replay capacity: must be >= 1, got {capacity}")
        if not isinstance(rng, np.random.Generator):
            raise TypeError(
                f"rng: expected a numpy.random.Generator, got {type(rng).__name__}; "
                "use numpy.random.default_rng(seed)"
            )
        self._capacity = int(capacity)
        self._obs_shape = _as_shape(obs_shape)
        self._action_shape = _as_shape(action_shape)
        self._rng = rng
        n = self._capacity
        self._obs = np.zeros((n, *self._obs_shape), dtype=obs_dtype)
        self._next_obs = np.zeros((n, *self._obs_shape), dtype=obs_dtype)
        self._actions = np.zeros((n, *self._action_shape), dtype=action_dtype)
        self._rewards = np.zeros(n, dtype=np.float32)
        self._terminated = np.zeros(n, dtype=np.bool_)
        self._truncated = np.zeros(n, dtype=np.bool_)
        self._pos = 0
        self._size = 0
        # Adds and clears so far (this process): what ReplayChunkFiles reads to
        # find the slots written since its last checkpoint.
        self._adds = 0
        self._clears = 0

    @property
    def capacity(self) -> int:
        """Maximum number of transitions kept."""
        return self._capacity

    @property
    def obs_shape(self) -> Shape:
        """Shape of one stored observation."""
        return self._obs_shape

    def __len__(self) -> int:
        return self._size

    def add(
        self,
        obs: ArrayLike,
        action: ArrayLike,
        reward: float,
        next_obs: ArrayLike,
        terminated: bool,
        truncated: bool,
    ) -> int:
        """Store one transition, overwriting the oldest when full.

        Returns:
            The slot the transition was written to.

        Raises:
            ValueError: If ``obs`` or ``next_obs`` does not have ``obs_shape``.
        """
        obs_a = np.asarray(obs)
        next_a = np.asarray(next_obs)
        for name, arr in (("obs", obs_a), ("next_obs", next_a)):
            if arr.shape != self._obs_shape:
                raise ValueError(
                    f"replay add: {name} must have shape {self._obs_shape}, got {arr.shape}"
                )
        i = self._pos
        self._obs[i] = obs_a
        self._next_obs[i] = next_a
        self._actions[i] = action
        self._rewards[i] = reward
        self._terminated[i] = bool(terminated)
        self._truncated[i] = bool(truncated)
        self._pos = (i + 1) % self._capacity
        self._size = min(self._size + 1, self._capacity)
        self._adds += 1
        self._on_add(i)
        return i

    def clear(self) -> None:
        """Forget every stored transition (seed 002 clears its buffer each epoch)."""
        self._pos = 0
        self._size = 0
        self._clears += 1
        self._on_clear()

    def state(self, rows: bool = True) -> dict[str, Any]:
        """Everything :meth:`load_state` needs to continue bit for bit.

        The stored rows (``[:len(self)]`` of each array, oldest slot order
        kept), the write position, the size and the sampling generator's
        state, as numpy arrays and plain values (the caller converts the
        arrays for its file format).

        Args:
            rows: False leaves out the per-slot arrays (:data:`ROW_ARRAYS`),
                for a caller that stores them itself (:class:`ReplayChunkFiles`)
                and adds them back before :meth:`load_state`.
        """
        n = self._size
        out: dict[str, Any] = {"capacity": self._capacity, "pos": self._pos, "size": n}
        if rows:
            out.update({k: v.copy() for k, v in self.rows(0, n).items()})
        out["rng"] = self._rng.bit_generator.state
        return out

    def load_state(self, state: Mapping[str, Any]) -> None:
        """Restore a :meth:`state` of a buffer with the same capacity and shapes.

        Raises:
            ValueError: If the capacity, the size or an array's shape does not fit.
        """
        if int(state["capacity"]) != self._capacity:
            raise ValueError(
                f"replay state: capacity {state['capacity']} does not match {self._capacity}"
            )
        n, pos = int(state["size"]), int(state["pos"])
        if not (0 <= n <= self._capacity and 0 <= pos < self._capacity):
            raise ValueError(f"replay state: size {n} / pos {pos} outside [0, {self._capacity}]")
        for name in ("obs", "next_obs", "actions", "rewards", "terminated", "truncated"):
            dst = getattr(self, f"_{name}")
            src = np.asarray(state[name])
            if n == 0 and src.size == 0:
                continue  # an empty buffer: a reader need not know the row shapes
            if src.shape != (n, *dst.shape[1:]):
                raise ValueError(
                    f"replay state: {name} must have shape {(n, *dst.shape[1:])}, got {src.shape}"
                )
            dst[:n] = src
        self._size, self._pos = n, pos
        self._rng.bit_generator.state = dict(state["rng"])

    ROW_ARRAYS = ("obs", "next_obs", "actions", "rewards", "terminated", "truncated")
    """The per-slot arrays of :meth:`state` (each ``_NAME`` on the buffer)."""

    def rows(self, start: int, stop: int) -> dict[str, NDArray]:
        """Views of slots ``[start, stop)`` of every per-slot array (no copy)."""
        return {name: getattr(self, f"_{name}")[start:stop] for name in self.ROW_ARRAYS}

    def sample(self, batch_size: int) -> Batch:
        """Draw ``batch_size`` transitions uniformly, with replacement.

        Raises:
            ValueError: If the buffer is empty or ``batch_size < 1``.
        """
        self._check_sample(batch_size)
        idx = self._rng.integers(0, self._size, size=int(batch_size))
        return self._gather(idx, np.ones(idx.shape[0], dtype=np.float32))

    # Hooks for subclasses that keep per-slot side data (priorities).
    def _on_add(self, index: int) -> None:
        """Called after a transition lands in slot ``index`` (no side data here)."""

    def _on_clear(self) -> None:
        """Called after :meth:`clear` (no side data here)."""

    def _check_sample(self, batch_size: int) -> None:
        if int(batch_size) < 1:
            raise ValueError(f"replay sample: batch_size must be >= 1, got {batch_size}")
        if self._size == 0:
            raise ValueError("replay sample: the buffer is empty; add transitions first")

    def _gather(self, idx: NDArray[np.int64], weights: NDArray[np.float32]) -> Batch:
        idx = np.asarray(idx, dtype=np.int64)
        return Batch(
            obs=self._obs[idx],
            actions=self._actions[idx],
            rewards=self._rewards[idx],
            next_obs=self._next_obs[idx],
            terminated=self._terminated[idx],
            truncated=self._truncated[idx],
            indices=idx,
            weights=weights.astype(np.float32, copy=False),
        )


class ReplayChunkFiles:
    """A replay buffer's stored rows as chunk files in a folder, rewritten only where they changed.

    A checkpoint that holds the whole buffer rewrites all of it every time
    (124 MB for ``whsim train``'s 100,000 slots of ``seed-replica``), though
    only the slots added since the previous checkpoint changed. Here slots
    ``[k C, (k + 1) C)`` (``C = chunk_slots``) are chunk ``k``, one ``.npz``
    file (uncompressed) named by its content's SHA-256; :meth:`write` writes
    only the chunks with a slot added since the last :meth:`commit` and
    returns a reference (chunk, file name, hash, rows) to store in the
    checkpoint in place of the arrays; :func:`read_replay_chunks` reads it back.

    **Crash safety.** Each chunk file is written atomically (temporary file,
    fsync, rename) before the checkpoint that names it, and no file the
    current or the previous checkpoint names is ever changed or deleted: a
    new chunk content is a new name. So whichever checkpoint a reader (or a
    ``--resume`` after a kill) finds, every file it names is there, complete,
    and holds what the checkpoint was written with (the hash is checked on
    reading). :meth:`commit` (called once the checkpoint itself is in place)
    deletes the files neither of the last two checkpoints names; the previous
    one's are kept so a reader that opened it just before the replace can
    still read its chunks.

    Content names also make a checkpoint's bytes independent of when earlier
    checkpoints were taken: an interrupted and resumed run names the same
    files as one never stopped.

    Args:
        folder: Where the chunk files live (created on the first write).
        chunk_slots: Slots per chunk.
    """

    def __init__(self, folder: str | os.PathLike[str], chunk_slots: int = 4096) -> None:
        if int(chunk_slots) < 1:
            raise ValueError(f"chunk_slots: must be >= 1, got {chunk_slots}")
        self.folder = Path(folder)
        self.chunk_slots = int(chunk_slots)
        self._files: dict[int, list[Any]] = {}  # chunk -> [chunk, name, sha256, rows] committed
        self._mark: tuple[int, int, int] | None = None  # (adds, pos, clears) at that commit
        self._pending: tuple[dict[int, list[Any]], tuple[int, int, int]] | None = None

    def adopt(self, reference: Mapping[str, Any], buffer: ReplayBuffer) -> None:
        """Take the files of ``reference`` (a checkpoint's, just loaded into ``buffer``) as written.

        The next :meth:`write` then writes only what ``buffer`` adds from here.
        """
        self._files = {int(c[0]): list(c) for c in reference.get("chunks", [])}
        self._mark = (buffer._adds, buffer._pos, buffer._clears)
        self._pending = None

    def write(self, buffer: ReplayBuffer) -> dict[str, Any]:
        """Write the chunks of ``buffer`` changed since the last :meth:`commit`.

        Returns:
            The reference to store in the checkpoint: ``folder`` (its name),
            ``chunk_slots`` and ``chunks``, a list of ``[chunk, file name,
            sha256, rows]`` covering slots ``[0, len(buffer))`` in order.
        """
        size, c = len(buffer), self.chunk_slots
        n_chunks = -(-size // c)
        files = {k: v for k, v in self._files.items() if k < n_chunks}
        for k in self._dirty(buffer, n_chunks):
            start, stop = k * c, min((k + 1) * c, size)
            out = io.BytesIO()
            np.savez(out, **buffer.rows(start, stop))
            data = out.getvalue()
            sha = hashlib.sha256(data).hexdigest()
            name = f"chunk{k:05d}-{sha[:24]}.npz"
            if files.get(k, [None, None])[1] != name:
                from whsim.atomic import atomic_write_bytes

                self.folder.mkdir(parents=True, exist_ok=True)
                atomic_write_bytes(self.folder / name, data)
                files[k] = [k, name, sha, stop - start]
        self._pending = (files, (buffer._adds, buffer._pos, buffer._clears))
        return {
            "folder": self.folder.name,
            "chunk_slots": c,
            "chunks": [files[k] for k in range(n_chunks)],
        }

    def commit(self) -> None:
        """The checkpoint of the last :meth:`write` is in place: drop files no longer named."""
        if self._pending is None:
            return
        old = {str(v[1]) for v in self._files.values()}
        self._files, self._mark = self._pending
        self._pending = None
        keep = {str(v[1]) for v in self._files.values()} | old
        if self.folder.is_dir():
            for path in self.folder.glob("chunk*.npz"):
                if path.name not in keep:
                    path.unlink(missing_ok=True)

    def _dirty(self, buffer: ReplayBuffer, n_chunks: int) -> list[int]:
        """Chunks below ``n_chunks`` with a slot added since the last commit (all at first)."""
        if self._mark is None or self._mark[2] != buffer._clears:
            return list(range(n_chunks))
        adds0, pos0, _ = self._mark
        n = buffer._adds - adds0
        if n >= buffer.capacity:
            return list(range(n_chunks))
        slots = (pos0 + np.arange(n)) % buffer.capacity
        chunks = np.unique(slots // self.chunk_slots)
        # A chunk with no new slot but missing from the files (none yet) is written too.
        missing = [k for k in range(n_chunks) if k not in self._files]
        return sorted({int(k) for k in chunks if k < n_chunks} | set(missing))


def read_replay_chunks(folder: str | os.PathLike[str], reference: Mapping[str, Any]) -> dict:
    """The per-slot arrays a :meth:`ReplayChunkFiles.write` reference names, joined in slot order.

    Raises:
        ValueError: A chunk file missing, unreadable, of another content
            (hash) or not covering the slots in order.
    """
    folder = Path(folder)
    parts: dict[str, list[NDArray]] = {name: [] for name in ReplayBuffer.ROW_ARRAYS}
    for i, (k, name, sha, rows) in enumerate(reference["chunks"]):
        if int(k) != i:
            raise ValueError(f"replay chunks: chunk {k} where chunk {i} belongs")
        path = folder / str(name)
        try:
            data = path.read_bytes()
        except OSError as exc:
            raise ValueError(f"replay chunk {path}: cannot read it ({exc.strerror})") from exc
        if hashlib.sha256(data).hexdigest() != sha:
            raise ValueError(f"replay chunk {path}: its content does not match the checkpoint")
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            for key in ReplayBuffer.ROW_ARRAYS:
                arr = z[key]
                if arr.shape[0] != int(rows):
                    raise ValueError(
                        f"replay chunk {path}: {key} has {arr.shape[0]} rows, not {rows}"
                    )
                parts[key].append(arr)
    return {key: np.concatenate(v) if v else np.zeros((0,)) for key, v in parts.items()}


class SumTree:
    """Array-based binary sum tree over ``capacity`` non-negative leaf values.

    The tree has ``L`` leaves, ``L`` the smallest power of two >= capacity,
    stored at ``nodes[L:2L]``; node ``n`` has children ``2n`` and ``2n + 1``
    and the root is ``nodes[1]``. Invariant: every internal node equals the
    sum of its children, so the root is the total. Parallel min and max trees
    give the smallest positive-slot value and the largest value in O(1).
    Leaves beyond ``capacity`` stay 0 and are never returned by :meth:`find`.

    Args:
        capacity: Number of leaves; must be >= 1.
    """

    def __init__(self, capacity: int) -> None:
        if int(capacity) < 1:
            raise ValueError(f"SumTree capacity: must be >= 1, got {capacity}")
        self._capacity = int(capacity)
        leaves = 1
        while leaves < self._capacity:
            leaves *= 2
        self._leaves = leaves
        self._depth = leaves.bit_length() - 1
        self._sum = np.zeros(2 * leaves, dtype=np.float64)
        # An empty leaf is +inf in the min tree and 0 in the max tree, so
        # neither ever reports a slot that holds nothing.
        self._min = np.full(2 * leaves, np.inf, dtype=np.float64)
        self._max = np.zeros(2 * leaves, dtype=np.float64)

    @property
    def capacity(self) -> int:
        """Number of leaves that can hold a value."""
        return self._capacity

    @property
    def total(self) -> float:
        """Sum of all leaves."""
        return float(self._sum[1])

    @property
    def max(self) -> float:
        """Largest leaf value (0 when empty)."""
        return float(self._max[1])

    @property
    def min(self) -> float:
        """Smallest value among leaves set since the last :meth:`clear` (inf if none)."""
        return float(self._min[1])

    def __getitem__(self, index: ArrayLike) -> NDArray[np.float64] | float:
        """Leaf value(s) at ``index`` (an int or an int array)."""
        idx = np.asarray(index, dtype=np.int64)
        self._check_index(idx)
        out = self._sum[idx + self._leaves]
        return float(out) if out.ndim == 0 else out

    def leaves(self) -> NDArray[np.float64]:
        """A copy of the ``capacity`` leaf values."""
        return self._sum[self._leaves : self._leaves + self._capacity].copy()

    def update(self, index: ArrayLike, value: ArrayLike) -> None:
        """Set leaf ``index`` to ``value`` (both may be arrays) in O(k log n).

        Where an index repeats, the last value given for it wins.

        Raises:
            IndexError: If an index is outside ``[0, capacity)``.
            ValueError: If a value is negative or not finite.
        """
        idx = np.atleast_1d(np.asarray(index, dtype=np.int64))
        val = np.broadcast_to(np.asarray(value, dtype=np.float64), idx.shape)
        self._check_index(idx)
        if not np.all(np.isfinite(val)) or np.any(val < 0):
            raise ValueError(f"SumTree update: values must be finite and >= 0, got {val}")
        nodes = idx + self._leaves
        self._sum[nodes] = val
        self._min[nodes] = val
        self._max[nodes] = val
        self._recompute(np.unique(nodes // 2))

    def clear_leaves(self, index: ArrayLike) -> None:
        """Empty leaves ``index``: 0 in the sum, absent from min and max."""
        idx = np.atleast_1d(np.asarray(index, dtype=np.int64))
        self._check_index(idx)
        nodes = idx + self._leaves
        self._sum[nodes] = 0.0
        self._min[nodes] = np.inf
        self._max[nodes] = 0.0
        self._recompute(np.unique(nodes // 2))

    def clear(self) -> None:
        """Empty every leaf."""
        self._sum.fill(0.0)
        self._min.fill(np.inf)
        self._max.fill(0.0)

    def find(self, prefix: ArrayLike) -> NDArray[np.int64] | int:
        """Leaf ``i`` with ``cumsum[i-1] <= prefix < cumsum[i]``, for each prefix.

        ``cumsum[i]`` is the sum of leaves ``0..i``; a prefix equal to a
        boundary belongs to the next leaf with a positive value, so leaves of
        value 0 are never returned. All prefixes descend the tree together,
        one level per step (vectorised over the batch).

        Args:
            prefix: A float or float array in ``[0, total)``; values at or above
                ``total`` are clamped to the last positive leaf.

        Returns:
            An int for a scalar prefix, else an int64 array of leaf indices.

        Raises:
            ValueError: If the tree is empty or a prefix is negative.
        """
        p = np.asarray(prefix, dtype=np.float64)
        scalar = p.ndim == 0
        p = np.atleast_1d(p).copy()
        if self.total <= 0.0:
            raise ValueError("SumTree find: the tree is empty (total is 0)")
        if np.any(p < 0):
            raise ValueError(f"SumTree find: prefixes must be >= 0, got {p[p < 0]}")
        node = np.ones(p.shape, dtype=np.int64)
        for _ in range(self._depth):
            left = 2 * node
            left_sum = self._sum[left]
            right_sum = self._sum[left + 1]
            # Go right when the prefix passes the left subtree, but never into
            # an empty subtree: rounding or a prefix >= total cannot then land
            # on a leaf of value 0.
            go_right = (p >= left_sum) & (right_sum > 0.0)
            p = np.where(go_right, p - left_sum, p)
            node = np.where(go_right, left + 1, left)
        leaf = node - self._leaves
        return int(leaf[0]) if scalar else leaf

    def _recompute(self, parents: NDArray[np.int64]) -> None:
        while parents.size and parents[0] >= 1:
            left = 2 * parents
            self._sum[parents] = self._sum[left] + self._sum[left + 1]
            self._min[parents] = np.minimum(self._min[left], self._min[left + 1])
            self._max[parents] = np.maximum(self._max[left], self._max[left + 1])
            if parents[0] == 1:
                break
            parents = np.unique(parents // 2)

    def _check_index(self, idx: NDArray[np.int64]) -> None:
        if np.any(idx < 0) or np.any(idx >= self._capacity):
            raise IndexError(
                f"SumTree index: must be in [0, {self._capacity}), got {np.asarray(idx)}"
            )


class PrioritizedReplayBuffer(ReplayBuffer):
    """Proportional prioritized replay (Schaul et al. 2016, section 3.3 / Alg. 1).

    The tree stores ``p_i^alpha`` with ``p_i = |delta_i| + eps``. A new
    transition gets the largest ``p`` seen so far (1.0 before any update), so
    it is replayed at least once soon. :meth:`sample` splits ``[0, total)``
    into ``batch_size`` equal segments and draws one uniform prefix in each
    (stratified sampling). Importance weights are ``w_i = (N * P(i))^-beta /
    max_j w_j`` where the max runs over the whole buffer (the least-probable
    stored item), so ``0 < w_i <= 1`` and that item has weight exactly 1.

    Beta is annealed linearly from ``beta_start`` to ``beta_end`` over
    ``beta_steps`` calls to :meth:`sample` and then held at ``beta_end``.

    Args:
        capacity: Number of transitions kept.
        obs_shape: Shape of one observation.
        obs_dtype: Storage dtype of observations.
        rng: The generator every sample draws from.
        action_shape: Shape of one action.
        action_dtype: Storage dtype of actions.
        alpha: Prioritization exponent (0 = uniform); paper value 0.6.
        beta_start: Initial importance-sampling exponent; paper value 0.4.
        beta_end: Final exponent; 1.0 fully corrects the sampling bias.
        beta_steps: Number of :meth:`sample` calls over which beta anneals.
        eps: Added to ``|delta|`` so no transition has priority 0.
    """

    def __init__(
        self,
        capacity: int,
        obs_shape: int | Shape,
        obs_dtype: DTypeLike = np.float32,
        *,
        rng: np.random.Generator,
        action_shape: int | Shape = (),
        action_dtype: DTypeLike = np.int64,
        alpha: float = 0.6,
        beta_start: float = 0.4,
        beta_end: float = 1.0,
        beta_steps: int = 100_000,
        eps: float = 1e-6,
    ) -> None:
        super().__init__(
            capacity,
            obs_shape,
            obs_dtype,
            rng=rng,
            action_shape=action_shape,
            action_dtype=action_dtype,
        )
        if alpha < 0:
            raise ValueError(f"prioritized replay alpha: must be >= 0, got {alpha}")
        if not (0.0 <= beta_start <= 1.0 and 0.0 <= beta_end <= 1.0):
            raise ValueError(
                f"prioritized replay beta: must be in [0, 1], got {beta_start} -> {beta_end}"
            )
        if int(beta_steps) < 1:
            raise ValueError(f"prioritized replay beta_steps: must be >= 1, got {beta_steps}")
        if eps <= 0:
            raise ValueError(f"prioritized replay eps: must be > 0, got {eps}")
        self._alpha = float(alpha)
        self._beta_start = float(beta_start)
        self._beta_end = float(beta_end)
        self._beta_steps = int(beta_steps)
        self._eps = float(eps)
        self._tree = SumTree(self._capacity)
        self._max_priority = 1.0
        self._sample_calls = 0

    @property
    def alpha(self) -> float:
        """Prioritization exponent."""
        return self._alpha

    @property
    def beta(self) -> float:
        """Importance-sampling exponent the next :meth:`sample` will use."""
        frac = min(self._sample_calls / self._beta_steps, 1.0)
        return self._beta_start + frac * (self._beta_end - self._beta_start)

    @property
    def max_priority(self) -> float:
        """Largest ``|delta| + eps`` seen so far; new transitions get it."""
        return self._max_priority

    @property
    def tree(self) -> SumTree:
        """The sum tree of ``p_i^alpha`` (read it, do not update it)."""
        return self._tree

    def probabilities(self) -> NDArray[np.float64]:
        """Sampling probability ``P(i)`` of each of the ``len(self)`` stored slots."""
        leaves = self._tree.leaves()[: self._size]
        return leaves / self._tree.total

    def sample(self, batch_size: int, beta: float | None = None) -> Batch:
        """Draw ``batch_size`` transitions proportionally to their priority.

        Args:
            batch_size: Number of rows.
            beta: Override for the annealed exponent; the anneal counter still
                advances.

        Returns:
            A :class:`Batch` whose ``weights`` are the normalised
            importance-sampling weights.
        """
        self._check_sample(batch_size)
        b = int(batch_size)
        use_beta = self.beta if beta is None else float(beta)
        self._sample_calls += 1
        total = self._tree.total
        segment = total / b
        prefix = (np.arange(b) + self._rng.random(b)) * segment
        # Keep every prefix strictly inside [0, total) despite rounding.
        prefix = np.minimum(prefix, np.nextafter(total, 0.0))
        idx = np.asarray(self._tree.find(prefix), dtype=np.int64)
        probs = self._tree[idx] / total
        min_prob = self._tree.min / total
        # (N P_i)^-b / (N P_min)^-b = (P_i / P_min)^-b: the max weight cancels N.
        weights = np.power(probs / min_prob, -use_beta)
        return self._gather(idx, np.minimum(weights, 1.0).astype(np.float32))

    def update_priorities(self, indices: ArrayLike, td_errors: ArrayLike) -> None:
        """Set ``p_i = |td_error_i| + eps`` for the sampled ``indices``.

        Raises:
            IndexError: If an index is not a stored slot.
            ValueError: If the shapes differ or a TD error is not finite.
        """
        idx = np.asarray(indices, dtype=np.int64).reshape(-1)
        err = np.asarray(td_errors, dtype=np.float64).reshape(-1)
        if idx.shape != err.shape:
            raise ValueError(f"update_priorities: {idx.size} indices but {err.size} td_errors")
        if np.any(idx < 0) or np.any(idx >= self._size):
            raise IndexError(f"update_priorities: indices must be in [0, {self._size}), got {idx}")
        if not np.all(np.isfinite(err)):
            raise ValueError(f"update_priorities: td_errors must be finite, got {err}")
        priority = np.abs(err) + self._eps
        self._max_priority = max(self._max_priority, float(priority.max(initial=0.0)))
        self._tree.update(idx, priority**self._alpha)

    def state(self, rows: bool = True) -> dict[str, Any]:
        """:meth:`ReplayBuffer.state` plus the priorities and the beta anneal counter."""
        out = super().state(rows)
        out["priorities"] = self._tree.leaves()[: self._size]
        out["max_priority"] = self._max_priority
        out["sample_calls"] = self._sample_calls
        return out

    def load_state(self, state: Mapping[str, Any]) -> None:
        """Restore a :meth:`state` (the sum tree is rebuilt from the stored leaves)."""
        super().load_state(state)
        self._tree.clear()
        leaves = np.asarray(state["priorities"], dtype=np.float64)
        if leaves.size:
            self._tree.update(np.arange(leaves.size), leaves)
        self._max_priority = float(state["max_priority"])
        self._sample_calls = int(state["sample_calls"])

    def _on_add(self, index: int) -> None:
        self._tree.update(index, self._max_priority**self._alpha)

    def _on_clear(self) -> None:
        self._tree.clear()
        self._max_priority = 1.0


class TerminalReplayBuffer(ReplayBuffer):
    """Uniform replay in which every terminal transition is always sampled.

    Seed 002 (section 4.2, the paragraph after Algorithm 2) says: "state
    transitions are stored in a experience buffer and sampled randomly, while
    terminal transitions are always sampled", a transition being ``(s, a, r,
    s', bool_term)``. Its Algorithm 2 fills the buffer with N fresh transitions
    each epoch, samples one minibatch of ``N_batch`` and clears the buffer
    (:meth:`clear`), so the few terminal transitions of an epoch all enter the
    update. The seed calls this "Prioritized Experience Replay" and cites
    Schaul et al., but describes no priorities; we implement the rule it
    states.

    Rule implemented: a batch of ``batch_size`` is every stored transition
    with ``terminated`` true, then ``batch_size - n_terminal`` rows drawn
    uniformly with replacement from the non-terminal ones. Truncation is not
    termination (``bool_term`` marks a terminal state). The seed does not say
    what happens when the terminals outnumber the batch: with ``overflow=
    "extend"`` (default, the seed's "always" taken literally) the batch is all
    terminals and is larger than ``batch_size``; with ``"subsample"`` it is
    ``batch_size`` terminals drawn uniformly without replacement. A buffer
    holding only terminals returns just those. Weights are all ones.

    Args:
        capacity: Number of transitions kept.
        obs_shape: Shape of one observation.
        obs_dtype: Storage dtype of observations.
        rng: The generator every sample draws from.
        action_shape: Shape of one action.
        action_dtype: Storage dtype of actions.
        overflow: ``"extend"`` or ``"subsample"``, see above.
    """

    def __init__(
        self,
        capacity: int,
        obs_shape: int | Shape,
        obs_dtype: DTypeLike = np.float32,
        *,
        rng: np.random.Generator,
        action_shape: int | Shape = (),
        action_dtype: DTypeLike = np.int64,
        overflow: Literal["extend", "subsample"] = "extend",
    ) -> None:
        super().__init__(
            capacity,
            obs_shape,
            obs_dtype,
            rng=rng,
            action_shape=action_shape,
            action_dtype=action_dtype,
        )
        if overflow not in ("extend", "subsample"):
            raise ValueError(
                f"TerminalReplayBuffer overflow: must be 'extend' or 'subsample', got {overflow!r}"
            )
        self._overflow = overflow

    @property
    def n_terminal(self) -> int:
        """Number of stored transitions with ``terminated`` true."""
        return int(np.count_nonzero(self._terminated[: self._size]))

    def sample(self, batch_size: int) -> Batch:
        """All terminal transitions plus uniform non-terminal fill, terminals first."""
        self._check_sample(batch_size)
        b = int(batch_size)
        flags = self._terminated[: self._size]
        terminal = np.flatnonzero(flags)
        others = np.flatnonzero(~flags)
        if terminal.size > b and self._overflow == "subsample":
            terminal = np.sort(self._rng.choice(terminal, size=b, replace=False))
        n_fill = b - terminal.size if others.size else 0
        fill = others[self._rng.integers(0, others.size, size=max(n_fill, 0))]
        idx = np.concatenate([terminal, fill]).astype(np.int64)
        return self._gather(idx, np.ones(idx.shape[0], dtype=np.float32))
