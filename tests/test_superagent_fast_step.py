"""The super-agent's MLP gradient step without autograd equals the autograd one, bit for bit.

:meth:`~policies.learning.branching.SuperAgent.train_step` writes the MLP
body's backward pass out by hand (for speed); these tests run it beside
:meth:`~policies.learning.branching.SuperAgent.train_step_autograd` on the
same batches and check every weight, every optimizer moment, the loss and the
mean Q with ``torch.equal`` / ``==``.
"""

from __future__ import annotations

import copy
from dataclasses import replace

import numpy as np
import pytest
import torch

from policies.learning.branching import SUPERAGENT_CONFIG, SuperAgent

torch.set_num_threads(1)  # as the CLI trains


def _filled_agent(
    heads: list[int], obs_shape: tuple[int, ...], density: float = 0.1, **config
) -> SuperAgent:
    """An agent whose replay buffer is full of random 0/1 transitions (``density`` ones)."""
    config = {"hidden": (32, 16), "batch_size": 16, **config}
    cfg = replace(SUPERAGENT_CONFIG, buffer_size=500, **config)
    agent = SuperAgent(obs_shape, heads, cfg)
    rng = np.random.default_rng(3)
    for _ in range(cfg.buffer_size):
        obs = (rng.random(obs_shape) < density).astype(np.float32)
        nxt = (rng.random(obs_shape) < density).astype(np.float32)
        action = rng.integers(0, heads[0], size=len(heads))
        agent.buffer.add(obs, action, float(rng.normal()), nxt, bool(rng.random() < 0.1), False)
    return agent


FULL = {"hidden": SUPERAGENT_CONFIG.hidden, "batch_size": SUPERAGENT_CONFIG.batch_size}
"""``whsim train``'s network and batch (seed-replica's observation has 155 entries)."""


@pytest.mark.parametrize(
    ("heads", "loss", "obs_shape", "size"),
    [
        ([5, 5], "huber", (23,), {}),
        ([25], "huber", (23,), {}),
        ([5, 5, 5], "mse", (23,), {}),
        ([3, 4], "huber", (23,), {}),  # unequal heads: the per-head targets
        ([5, 5], "huber", (2, 3, 4), {}),  # an MLP over a shaped observation (its Flatten)
        ([5, 5], "huber", (155,), FULL),  # the training run's matrix sizes
        ([5, 5], "huber", (23,), {"max_grad_norm": 1e-3}),  # every step clipped
        ([5, 5], "mse", (23,), {"max_grad_norm": None}),  # no clipping
        ([5, 5], "huber", (155,), {**FULL, "density": 0.5}),  # dense: no sparse first layer
    ],
)
def test_mlp_step_equals_autograd(
    heads: list[int], loss: str, obs_shape: tuple, size: dict
) -> None:
    fast = _filled_agent(heads, obs_shape, loss=loss, **size)
    ref = copy.deepcopy(fast)
    for step in range(40):
        batch = fast.buffer.sample(fast.config.batch_size)
        ref.buffer.sample(ref.config.batch_size)  # keep both samplers in step
        assert fast.train_step(batch) == ref.train_step_autograd(batch), step
        assert fast.last_mean_q == ref.last_mean_q, step
        if step == 20:  # a target copy in between: the targets change too
            for agent in (fast, ref):
                agent.target.load_state_dict(agent.online.state_dict())
    for a, b in zip(fast.online.parameters(), ref.online.parameters(), strict=True):
        assert torch.equal(a, b)
    ours, theirs = fast.optimizer.state_dict()["state"], ref.optimizer.state_dict()["state"]
    assert ours.keys() == theirs.keys()
    for k in ours:
        for name in ("exp_avg", "exp_avg_sq", "step"):
            assert torch.equal(ours[k][name], theirs[k][name]), (k, name)
    assert fast.num_updates == ref.num_updates == 40


def test_cnn_body_keeps_autograd() -> None:
    agent = SuperAgent((3, 4, 5), [5, 5], replace(SUPERAGENT_CONFIG, hidden=(8,)), body="cnn")
    for _ in range(20):
        agent.buffer.add(np.zeros((3, 4, 5)), [1, 2], 1.0, np.ones((3, 4, 5)), False, False)
    ref = copy.deepcopy(agent)
    batch = agent.buffer.sample(8)
    assert agent.train_step(batch) == ref.train_step_autograd(batch)


@pytest.mark.parametrize("heads", [[5, 5], [5, 5, 5], [3, 4], [25]])
def test_double_dqn_targets_one_call_equals_per_head(heads: list[int]) -> None:
    from policies.learning.branching import double_dqn_targets

    gen = torch.Generator().manual_seed(0)
    online = torch.randint(0, 3, (32, sum(heads)), generator=gen).float()  # many ties
    target = torch.randn(32, sum(heads), generator=gen)
    rewards, done = torch.randn(32, generator=gen), torch.rand(32, generator=gen) < 0.2
    split = [list(torch.split(q, heads, dim=1)) for q in (online, target)]
    apart = [[h.clone() for h in qs] for qs in split]  # not views of one tensor: per head
    got = double_dqn_targets(split[0], split[1], rewards, done, 0.99)
    want = double_dqn_targets(apart[0], apart[1], rewards, done, 0.99)
    assert got.shape == (32, len(heads)) and torch.equal(got, want)


@pytest.mark.parametrize("heads", [[5, 5], [5, 5, 5], [25], [3, 4]])
def test_greedy_equals_the_per_head_argmax(heads: list[int]) -> None:
    agent = SuperAgent((12,), heads, replace(SUPERAGENT_CONFIG, hidden=(16,)))
    with torch.no_grad():  # head 0's actions 1 and 3 tie: the first wins
        agent.online.out.weight[3] = agent.online.out.weight[1]
        agent.online.out.bias[3] = agent.online.out.bias[1]
    rng = np.random.default_rng(0)
    weights = agent.numpy_policy()
    for _ in range(50):
        obs = (rng.random(12) < 0.3).astype(np.float32)
        want = np.array([int(np.argmax(q)) for q in agent.q_values(obs)])
        np.testing.assert_array_equal(agent.greedy(obs), want)
        got = agent.greedy_numpy(obs, weights)
        assert got.dtype == np.int64 and got.shape == (len(heads),)
        np.testing.assert_array_equal(got, want)


def test_compiled_greedy_equals_the_numpy_reference() -> None:
    from policies.learning import branching

    if branching._greedy_kernel is None:
        pytest.skip("numba is not installed: greedy takes the numpy path")
    agent = SuperAgent((155,), [5, 5], SUPERAGENT_CONFIG)
    rng = np.random.default_rng(1)
    for _ in range(200):
        obs = (rng.random(155) < 0.05).astype(np.float32)
        want = agent._greedy_mlp(obs, agent._weight_views())
        np.testing.assert_array_equal(agent.greedy(obs), want)
    with torch.no_grad():  # the views follow in-place updates of the weights
        agent.online.out.bias[7] = 1e6
        agent.online.out.bias[2] = float("nan")
    assert agent.greedy(obs).tolist() == [2, 2]  # NaN first, as np.argmax; then the 1e6


@pytest.mark.parametrize(("heads", "size"), [([5, 5], FULL), ([25], FULL), ([5, 5, 5], {})])
def test_mlp_step_is_the_same_at_any_thread_count(heads: list[int], size: dict) -> None:
    # The CLI trains on one thread, the Python API on torch's default; the
    # weights must not depend on which.
    one = _filled_agent(heads, (155,), **size)
    two = copy.deepcopy(one)
    try:
        for _ in range(30):
            batch = one.buffer.sample(one.config.batch_size)
            two.buffer.sample(two.config.batch_size)
            torch.set_num_threads(1)
            one.train_step(batch)
            torch.set_num_threads(2)
            two.train_step(batch)
    finally:
        torch.set_num_threads(1)
    for a, b in zip(one.online.parameters(), two.online.parameters(), strict=True):
        assert torch.equal(a, b)


@pytest.mark.parametrize("heads", [[5, 5], [3, 4], [25], [5, 5, 5]])
@pytest.mark.parametrize("huber", [True, False])
def test_compiled_td_loss_grad_equals_the_numpy_reference(heads: list[int], huber: bool) -> None:
    from policies.learning import branching
    from policies.learning.replay import Batch

    if branching._td_kernel is None:
        pytest.skip("numba is not installed: the numpy path runs")
    rng = np.random.default_rng(7)
    b, width = 32, sum(heads)
    offsets = np.concatenate([[0], np.cumsum(heads)[:-1]]).astype(np.int64)
    for trial in range(20):
        # Small integers: many argmax ties; wide values: both Huber branches.
        out = rng.integers(-3, 4, size=(2 * b, width)).astype(np.float32)
        if trial % 2:
            out = (out * rng.random((2 * b, width)) * 2).astype(np.float32)
        target_next = rng.normal(size=(b, width)).astype(np.float32)
        actions = np.stack([rng.integers(0, h, size=b) for h in heads], axis=1)
        batch = Batch(
            obs=np.zeros((b, 1), np.float32),
            actions=actions,
            rewards=rng.normal(size=b).astype(np.float32),
            next_obs=np.zeros((b, 1), np.float32),
            terminated=rng.random(b) < 0.2,
            truncated=np.zeros(b, bool),
            indices=np.arange(b),
            weights=np.ones(b, np.float32),
        )
        got = branching._td_loss_grad(out, target_next, heads, offsets, batch, 0.99, huber)
        want = branching._td_loss_grad(
            out, target_next, heads, offsets, batch, 0.99, huber, compiled=False
        )
        for g, w in zip(got, want, strict=True):
            assert g.dtype == w.dtype == np.float32
            np.testing.assert_array_equal(g, w)


@pytest.mark.parametrize("density", [0.0, 0.05, 0.3, 1.0])
def test_sparse_first_layer_equals_the_dense_product(density: float) -> None:
    from policies.learning import branching

    if branching._sparse_kernel is None:
        pytest.skip("numba is not installed: the dense product runs")
    rng = np.random.default_rng(int(density * 100))
    layer = torch.nn.Linear(40, 24)
    x = np.where(rng.random((12, 40)) < density, rng.normal(size=(12, 40)), 0.0)
    x = x.astype(np.float32)  # any values, not only 0/1
    weight_t = np.ascontiguousarray(layer.weight.detach().numpy().T)
    got = branching._sparse_relu(x, weight_t, layer.bias.detach().numpy())
    with torch.no_grad():
        want = torch.relu(layer(torch.from_numpy(x)))
    torch.testing.assert_close(got, want, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("ratio", [0.1, 0.5, 0.6, 0.99, 1.0, 1.01, 2.0, 10.0])
def test_clip_grad_norm_equals_torch(ratio: float) -> None:
    """The fast clipping leaves or scales the gradients as ``clip_grad_norm_`` does,
    with ``max_norm`` below, at and above the gradients' norm (the compiled bound
    skips torch's norm only at ``max_norm`` twice the norm or more)."""
    from policies.learning import branching

    gen = torch.Generator().manual_seed(int(ratio * 100))
    shapes = [(32, 23), (32,), (16, 32), (16,), (10, 16), (10,)]
    grads = [torch.randn(s, generator=gen) for s in shapes]
    norm = float(torch.linalg.vector_norm(torch.stack([g.norm() for g in grads])))
    max_norm = norm / ratio
    params = [torch.nn.Parameter(torch.zeros(s)) for s in shapes]
    for p, g in zip(params, grads, strict=True):
        p.grad = g.clone()
    torch.nn.utils.clip_grad_norm_(params, max_norm)
    flat = tuple(g.numpy().reshape(-1) for g in grads)
    branching._clip_grad_norm(grads, flat, max_norm)
    for p, g in zip(params, grads, strict=True):
        assert torch.equal(p.grad, g)


def test_clip_grad_norm_with_a_nan_gradient_takes_torchs_path() -> None:
    from policies.learning import branching

    grads = [torch.ones(4), torch.tensor([1.0, float("nan")])]
    params = [torch.nn.Parameter(torch.zeros(4)), torch.nn.Parameter(torch.zeros(2))]
    for p, g in zip(params, grads, strict=True):
        p.grad = g.clone()
    torch.nn.utils.clip_grad_norm_(params, 10.0)
    branching._clip_grad_norm(grads, tuple(g.numpy() for g in grads), 10.0)
    for p, g in zip(params, grads, strict=True):
        torch.testing.assert_close(p.grad, g, equal_nan=True, rtol=0, atol=0)


def test_adam_step_counts_stay_right_between_fast_and_torch_steps() -> None:
    """The fast Adam step counts every parameter's step with one add on shared
    storage; ``opt.step()`` (the autograd path) in between and a save/load round
    trip keep every count and weight as with torch's optimizer alone."""
    fast = _filled_agent([5, 5], (23,))
    ref = copy.deepcopy(fast)
    plan = ((fast.train_step, 5), (fast.train_step_autograd, 3), (fast.train_step, 4))
    for step, n in plan:
        for _ in range(n):
            batch = fast.buffer.sample(fast.config.batch_size)
            ref.buffer.sample(ref.config.batch_size)
            assert step(batch) == ref.train_step_autograd(batch)
    counts = [float(s["step"]) for s in fast.optimizer.state_dict()["state"].values()]
    assert counts == [12.0] * 6
    # A reloaded optimizer state continues as the one it was saved from.
    copy_ = _filled_agent([5, 5], (23,))
    copy_.online.load_state_dict(fast.online.state_dict())
    copy_.optimizer.load_state_dict(fast.optimizer.state_dict())
    for _ in range(3):
        batch = fast.buffer.sample(fast.config.batch_size)
        assert copy_.train_step(batch) == ref.train_step_autograd(batch)
    for a, b in zip(copy_.online.parameters(), ref.online.parameters(), strict=True):
        assert torch.equal(a, b)
    counts = [float(s["step"]) for s in copy_.optimizer.state_dict()["state"].values()]
    assert counts == [15.0] * 6


@pytest.mark.parametrize("density", [0.0, 0.1, 0.5, 1.0])
@pytest.mark.parametrize("values", ["binary", "real"])
def test_sparse_weight_gradient_equals_the_product(density: float, values: str) -> None:
    from policies.learning import branching

    if branching._wgrad_kernel is None:
        pytest.skip("numba is not installed: the dense product runs")
    rng = np.random.default_rng(int(density * 10))
    for _ in range(10):
        g = rng.normal(size=(64, 40)).astype(np.float32)
        x = (rng.random((64, 23)) < density).astype(np.float32)
        if values == "real":
            x *= rng.normal(size=x.shape).astype(np.float32)
        out = np.full((40, 23), np.nan, dtype=np.float32)
        branching._sparse_weight_grad(g, x, np.empty((23, 40), np.float32), out)
        want = torch.mm(torch.from_numpy(g).t(), torch.from_numpy(x)).numpy()
        np.testing.assert_array_equal(out, want)


def test_mlp_step_follows_parameters_given_new_storage() -> None:
    """Parameters whose data is replaced (``.data =``, as ``Module.to`` does) are read
    anew: the kept weight views must not train the old storage."""
    fast = _filled_agent([5, 5], (23,))
    ref = copy.deepcopy(fast)
    for step in range(6):
        if step == 3:
            for agent in (fast, ref):
                for net in (agent.online, agent.target):
                    for p in net.parameters():
                        p.data = p.data.clone()
        batch = fast.buffer.sample(fast.config.batch_size)
        ref.buffer.sample(ref.config.batch_size)
        assert fast.train_step(batch) == ref.train_step_autograd(batch), step
    for a, b in zip(fast.online.parameters(), ref.online.parameters(), strict=True):
        assert torch.equal(a, b)
