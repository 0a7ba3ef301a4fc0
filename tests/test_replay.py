"""Replay buffers: ring order, sum-tree invariants, prioritized and terminal sampling."""

from __future__ import annotations

import numpy as np
import pytest

from policies.learning.replay import (
    Batch,
    PrioritizedReplayBuffer,
    ReplayBuffer,
    SumTree,
    TerminalReplayBuffer,
)


def _fill(buf: ReplayBuffer, n: int, terminal: set[int] | None = None) -> None:
    """Add ``n`` transitions whose obs is ``[i, -i]`` and action ``i``."""
    terminal = terminal or set()
    for i in range(n):
        obs = np.array([i, -i], dtype=np.float32)
        buf.add(obs, i, float(i), obs + 1, i in terminal, False)


def _chi_square(counts: np.ndarray, probs: np.ndarray) -> float:
    expected = counts.sum() * probs
    return float(((counts - expected) ** 2 / expected).sum())


# ---------------------------------------------------------------- ring buffer


def test_ring_buffer_overwrites_oldest_first() -> None:
    buf = ReplayBuffer(3, 2, rng=np.random.default_rng(0))
    _fill(buf, 5)
    assert len(buf) == 3
    # Adds 0..4 into 3 slots: slot i holds the latest t with t % 3 == i.
    batch = buf._gather(np.arange(3), np.ones(3, dtype=np.float32))
    np.testing.assert_array_equal(batch.actions, [3, 4, 2])
    np.testing.assert_array_equal(batch.obs[:, 0], [3, 4, 2])
    np.testing.assert_array_equal(batch.next_obs[:, 0], [4, 5, 3])
    np.testing.assert_array_equal(batch.rewards, [3.0, 4.0, 2.0])


def test_add_returns_slot_and_checks_shape() -> None:
    buf = ReplayBuffer(2, (2,), rng=np.random.default_rng(0))
    assert buf.add(np.zeros(2), 0, 0.0, np.zeros(2), False, False) == 0
    assert buf.add(np.zeros(2), 0, 0.0, np.zeros(2), False, False) == 1
    assert buf.add(np.zeros(2), 0, 0.0, np.zeros(2), False, False) == 0
    with pytest.raises(ValueError, match=r"obs must have shape \(2,\)"):
        buf.add(np.zeros(3), 0, 0.0, np.zeros(2), False, False)


def test_arbitrary_obs_shape_and_dtype() -> None:
    buf = ReplayBuffer(4, (3, 2, 2), np.uint8, rng=np.random.default_rng(0))
    obs = np.arange(12, dtype=np.uint8).reshape(3, 2, 2)
    buf.add(obs, 1, 1.0, obs, True, False)
    batch = buf.sample(5)
    assert isinstance(batch, Batch)
    assert batch.obs.shape == (5, 3, 2, 2) and batch.obs.dtype == np.uint8
    np.testing.assert_array_equal(batch.obs[0], obs)
    assert batch.terminated.all() and not batch.truncated.any()


def test_uniform_sampling_covers_the_buffer() -> None:
    buf = ReplayBuffer(10, 2, rng=np.random.default_rng(1))
    _fill(buf, 10)
    counts = np.zeros(10)
    for _ in range(100):
        batch = buf.sample(50)
        np.testing.assert_array_equal(batch.weights, np.ones(50, dtype=np.float32))
        np.testing.assert_array_equal(batch.actions, batch.indices)
        counts += np.bincount(batch.indices, minlength=10)
    assert (counts > 0).all()
    # 9 degrees of freedom; 30 is far in the tail (p < 0.001).
    assert _chi_square(counts, np.full(10, 0.1)) < 30


def test_sampling_is_deterministic_with_a_seed() -> None:
    a = ReplayBuffer(20, 2, rng=np.random.default_rng(7))
    b = ReplayBuffer(20, 2, rng=np.random.default_rng(7))
    _fill(a, 20)
    _fill(b, 20)
    np.testing.assert_array_equal(a.sample(32).indices, b.sample(32).indices)


def test_empty_buffer_and_bad_arguments() -> None:
    buf = ReplayBuffer(4, 2, rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match="empty"):
        buf.sample(1)
    with pytest.raises(ValueError, match="capacity"):
        ReplayBuffer(0, 2, rng=np.random.default_rng(0))
    with pytest.raises(TypeError, match="default_rng"):
        ReplayBuffer(4, 2, rng=0)  # type: ignore[arg-type]


# ---------------------------------------------------------------- sum tree


def _check_tree(tree: SumTree, values: np.ndarray) -> None:
    assert tree.total == pytest.approx(values.sum())
    np.testing.assert_array_equal(tree.leaves(), values)
    nodes = tree._sum
    internal = np.arange(1, tree._leaves)
    np.testing.assert_allclose(nodes[internal], nodes[2 * internal] + nodes[2 * internal + 1])
    assert tree.max == values.max()


@pytest.mark.slow
@pytest.mark.parametrize("capacity", [1, 2, 7, 13, 64])
def test_sum_tree_invariants_under_random_updates(capacity: int) -> None:
    rng = np.random.default_rng(capacity)
    tree = SumTree(capacity)
    values = np.zeros(capacity)
    for _ in range(200):
        k = int(rng.integers(1, 5))
        idx = rng.integers(0, capacity, size=k)
        # Integer values keep every prefix sum exact, so boundaries are exact.
        val = rng.integers(0, 6, size=k).astype(float)
        tree.update(idx, val)
        for i, v in zip(idx, val, strict=True):
            values[i] = v  # last write wins, as SumTree.update documents
        _check_tree(tree, values)
        if values.sum() == 0:
            continue
        cumsum = np.cumsum(values)
        prefixes = np.concatenate(
            [rng.uniform(0, cumsum[-1], size=20), cumsum[cumsum < cumsum[-1]], [0.0]]
        )
        expected = np.searchsorted(cumsum, prefixes, side="right")
        np.testing.assert_array_equal(tree.find(prefixes), expected)
        positive = values[values > 0]
        assert tree.min == positive.min() or (values == 0).any()


def test_sum_tree_find_boundaries_and_zero_leaves() -> None:
    tree = SumTree(5)
    tree.update([0, 1, 2, 3, 4], [1.0, 0.0, 2.0, 0.0, 3.0])
    # cumsum = 1, 1, 3, 3, 6: [0,1) -> 0, [1,3) -> 2, [3,6) -> 4.
    assert tree.find(0.0) == 0
    assert tree.find(0.999) == 0
    assert tree.find(1.0) == 2
    assert tree.find(2.999) == 2
    assert tree.find(3.0) == 4
    assert tree.find(5.999) == 4
    # At or past the total the last positive leaf is returned, never leaf 3.
    assert tree.find(6.0) == 4
    assert tree.find(100.0) == 4
    assert isinstance(tree.find(0.5), int)
    np.testing.assert_array_equal(tree.find(np.array([0.5, 1.5, 4.0])), [0, 2, 4])


def test_sum_tree_trailing_zeros_are_never_found() -> None:
    tree = SumTree(6)
    tree.update([0, 1], [0.1, 0.2])
    assert tree.find(np.nextafter(tree.total, 0.0)) == 1
    assert tree.find(tree.total) == 1


def test_sum_tree_min_max_and_errors() -> None:
    tree = SumTree(4)
    assert tree.min == np.inf and tree.max == 0.0
    with pytest.raises(ValueError, match="empty"):
        tree.find(0.0)
    tree.update([0, 1, 2], [4.0, 0.5, 2.0])
    assert tree.min == 0.5 and tree.max == 4.0 and tree[1] == 0.5
    tree.clear_leaves(1)
    assert tree.min == 2.0 and tree.total == 6.0
    with pytest.raises(IndexError, match=r"\[0, 4\)"):
        tree.update(4, 1.0)
    with pytest.raises(ValueError, match=">= 0"):
        tree.update(0, -1.0)
    with pytest.raises(ValueError, match=">= 0"):
        tree.find(-0.1)


# ---------------------------------------------------------------- prioritized


def _prioritized(n: int = 8, **kw: float) -> PrioritizedReplayBuffer:
    buf = PrioritizedReplayBuffer(n, 2, rng=np.random.default_rng(3), **kw)
    _fill(buf, n)
    return buf


def test_new_transitions_get_the_max_priority_so_far() -> None:
    buf = PrioritizedReplayBuffer(4, 2, rng=np.random.default_rng(0), alpha=0.6, eps=1e-6)
    _fill(buf, 2)
    np.testing.assert_allclose(buf.tree.leaves()[:2], [1.0, 1.0])  # before any update
    buf.update_priorities([0, 1], [5.0, 0.1])
    _fill(buf, 1)  # lands in slot 2
    assert buf.max_priority == pytest.approx(5.0 + 1e-6)
    assert buf.tree[2] == pytest.approx((5.0 + 1e-6) ** 0.6)
    # Lowering every priority does not lower the max "so far".
    buf.update_priorities([0, 1, 2], [0.0, 0.0, 0.0])
    _fill(buf, 1)
    assert buf.tree[3] == pytest.approx((5.0 + 1e-6) ** 0.6)
    # An overwritten slot also starts at the max priority.
    _fill(buf, 1)
    assert buf.tree[0] == pytest.approx((5.0 + 1e-6) ** 0.6)


def test_update_priorities_sets_abs_td_plus_eps_to_alpha() -> None:
    buf = _prioritized(4, alpha=0.5, eps=0.01)
    buf.update_priorities([0, 1, 2, 3], [-3.0, 0.0, 1.0, 8.0])
    np.testing.assert_allclose(buf.tree.leaves(), np.array([3.01, 0.01, 1.01, 8.01]) ** 0.5)
    with pytest.raises(ValueError, match="3 indices but 2"):
        buf.update_priorities([0, 1, 2], [1.0, 2.0])
    with pytest.raises(IndexError):
        buf.update_priorities([4], [1.0])


def test_proportional_sampling_frequencies_match_priorities() -> None:
    buf = _prioritized(8, alpha=0.6)
    td = np.array([0.1, 0.5, 1.0, 2.0, 3.0, 0.2, 4.0, 1.5])
    buf.update_priorities(np.arange(8), td)
    p = (td + 1e-6) ** 0.6
    probs = p / p.sum()
    np.testing.assert_allclose(buf.probabilities(), probs)
    counts = np.zeros(8)
    for _ in range(400):
        counts += np.bincount(buf.sample(64).indices, minlength=8)
    # 7 degrees of freedom; 24.3 is the 0.001 tail. Stratification only
    # lowers the statistic.
    assert _chi_square(counts, probs) < 24.3
    np.testing.assert_allclose(counts / counts.sum(), probs, atol=0.01)


def test_alpha_zero_is_uniform() -> None:
    buf = _prioritized(8, alpha=0.0)
    buf.update_priorities(np.arange(8), np.arange(8) * 10.0)
    np.testing.assert_allclose(buf.probabilities(), np.full(8, 1 / 8))
    np.testing.assert_allclose(buf.sample(16).weights, 1.0)


def test_importance_weights_are_normalised_and_at_most_one() -> None:
    buf = _prioritized(8, beta_start=0.4, beta_end=1.0, beta_steps=1000)
    td = np.array([0.05, 0.5, 1.0, 2.0, 3.0, 0.2, 4.0, 1.5])  # slot 0 is least likely
    buf.update_priorities(np.arange(8), td)
    probs = buf.probabilities()
    min_prob_hits = 0
    for _ in range(50):
        beta = buf.beta
        batch = buf.sample(32)
        assert batch.weights.dtype == np.float32
        assert (batch.weights > 0).all() and (batch.weights <= 1.0).all()
        n = len(buf)
        raw = (n * probs[batch.indices]) ** -beta
        max_w = (n * probs.min()) ** -beta
        np.testing.assert_allclose(batch.weights, raw / max_w, rtol=1e-5)
        np.testing.assert_allclose(batch.weights[batch.indices == 0], 1.0)
        min_prob_hits += int((batch.indices == 0).sum())
    assert min_prob_hits > 0  # the least likely slot was drawn, with weight exactly 1


def test_beta_anneals_linearly_then_holds() -> None:
    buf = _prioritized(4, beta_start=0.4, beta_end=1.0, beta_steps=10)
    assert buf.beta == pytest.approx(0.4)
    for _ in range(5):
        buf.sample(2)
    assert buf.beta == pytest.approx(0.7)
    for _ in range(5):
        buf.sample(2)
    assert buf.beta == pytest.approx(1.0)
    for _ in range(5):
        buf.sample(2)
    assert buf.beta == pytest.approx(1.0)


def test_prioritized_is_deterministic_and_clears() -> None:
    a, b = _prioritized(8), _prioritized(8)
    for buf in (a, b):
        buf.update_priorities(np.arange(8), np.arange(8.0))
    np.testing.assert_array_equal(a.sample(16).indices, b.sample(16).indices)
    a.clear()
    assert len(a) == 0 and a.tree.total == 0.0 and a.max_priority == 1.0
    with pytest.raises(ValueError, match="empty"):
        a.sample(1)


# ---------------------------------------------------------------- terminal (seed 002)


def test_terminal_transitions_are_always_in_the_batch() -> None:
    terminal = {3, 17, 42, 77, 99}
    buf = TerminalReplayBuffer(100, 2, rng=np.random.default_rng(5))
    _fill(buf, 100, terminal)
    assert buf.n_terminal == 5
    seen = np.zeros(100, dtype=bool)
    for _ in range(200):
        batch = buf.sample(16)
        assert batch.indices.shape == (16,)
        assert terminal <= set(batch.indices.tolist())
        np.testing.assert_array_equal(batch.indices[:5], sorted(terminal))
        assert not batch.terminated[5:].any()
        np.testing.assert_array_equal(batch.weights, 1.0)
        seen[batch.indices] = True
    assert seen.all()  # the non-terminal fill is uniform over the rest


def test_truncation_is_not_terminal() -> None:
    buf = TerminalReplayBuffer(10, 2, rng=np.random.default_rng(0))
    obs = np.zeros(2, dtype=np.float32)
    buf.add(obs, 0, 0.0, obs, False, True)
    buf.add(obs, 0, 0.0, obs, False, False)
    assert buf.n_terminal == 0


def test_terminal_overflow_policies() -> None:
    terminal = set(range(0, 20, 2))
    ext = TerminalReplayBuffer(20, 2, rng=np.random.default_rng(0))
    sub = TerminalReplayBuffer(20, 2, rng=np.random.default_rng(0), overflow="subsample")
    for buf in (ext, sub):
        _fill(buf, 20, terminal)
    batch = ext.sample(4)
    assert set(batch.indices.tolist()) == terminal  # all 10 terminals, batch grows
    batch = sub.sample(4)
    assert batch.indices.shape == (4,) and batch.terminated.all()
    assert len(set(batch.indices.tolist())) == 4
    with pytest.raises(ValueError, match="overflow"):
        TerminalReplayBuffer(4, 2, rng=np.random.default_rng(0), overflow="drop")  # type: ignore[arg-type]


def test_terminal_only_buffer_and_overwritten_terminals() -> None:
    buf = TerminalReplayBuffer(3, 2, rng=np.random.default_rng(0))
    _fill(buf, 2, {0, 1})
    np.testing.assert_array_equal(buf.sample(5).indices, [0, 1])
    _fill(buf, 3)  # overwrites every slot with non-terminals
    assert buf.n_terminal == 0
    assert buf.sample(5).indices.shape == (5,)
