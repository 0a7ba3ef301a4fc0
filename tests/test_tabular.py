"""Tabular Q-learning: seed worked examples, storages, Double Q, schedules, files."""

from __future__ import annotations

import numpy as np
import pytest

from policies.learning import (
    Constant,
    DenseQTable,
    ExponentialEpisode,
    InverseCount,
    Linear,
    QLearner,
    SparseQTable,
    schedule_from_config,
)
from policies.learning.tabular import SPARSE_KEY_BYTES
from whsim.errors import ModelFileError

# Seed 000's one-agent example: states and actions in the slide's table order.
ENTRANCE, ORDERS, DROP_OFF, BLANK = range(4)
UP, DOWN, LEFT, RIGHT = range(4)


def _table(storage: str, n_states: int, n_actions: int, init: float = 0.0):
    if storage == "dense":
        return DenseQTable(n_states, n_actions, init)
    return SparseQTable(n_actions, init)


def _full(table, n_states: int) -> np.ndarray:
    return np.array([table.values(s) for s in range(n_states)])


@pytest.mark.parametrize("storage", ["dense", "sparse"])
@pytest.mark.parametrize("alpha", [0.5, 0.1])
def test_seed000_worked_example_t1_t2(storage: str, alpha: float) -> None:
    learner = QLearner(_table(storage, 4, 4), alpha=alpha, gamma=0.9, epsilon=0.0, rng=0)
    # t=1: entrance --right--> blank, Move = -0.1, all-zero table.
    learner.update(ENTRANCE, RIGHT, -0.1, BLANK, terminated=False)
    expected = np.zeros((4, 4))
    expected[ENTRANCE, RIGHT] = -0.1 * alpha
    np.testing.assert_allclose(_full(learner.table, 4), expected)
    # t=2: blank --down--> orders, Order + Move = +1 - 0.1, max_a Q(S_ord, a) = 0.
    learner.update(BLANK, DOWN, 1.0 - 0.1, ORDERS, terminated=False)
    expected[BLANK, DOWN] = 0.9 * alpha
    np.testing.assert_allclose(_full(learner.table, 4), expected)


def test_sparse_stores_only_visited_states() -> None:
    table = SparseQTable(n_actions=5, init=2.0)
    np.testing.assert_array_equal(table.values(7), np.full(5, 2.0))
    assert table.get((1, 2, 0, 0, 1), 3) == 2.0
    assert len(table) == 0 and table.entries == 0 and table.nbytes == 0
    learner = QLearner(table, alpha=0.5, gamma=0.9, epsilon=0.0, rng=0)
    learner.update(3, 1, -1.0, 9, terminated=False)  # reads s2=9, writes s=3
    learner.update((1, 2, 0, 0, 1), 0, -1.0, 3, terminated=False)
    assert 3 in table and (1, 2, 0, 0, 1) in table and 9 not in table
    assert len(table) == 2
    learner.greedy(42)
    assert 42 not in table
    with pytest.raises(ValueError):
        table.values(3)[0] = 1.0  # rows handed out are read-only


@pytest.mark.slow
@pytest.mark.parametrize("double", [None, "target", "two-table"])
def test_dense_and_sparse_identical_on_same_stream(double: str | None) -> None:
    n_states, n_actions = 12, 4
    learners = [
        QLearner(
            _table(storage, n_states, n_actions),
            alpha=InverseCount(0.5, increment=1.0),
            gamma=0.9,
            epsilon=ExponentialEpisode(0.5),
            rng=123,
            double=double,
            target_every=7,
            optimistic_init=1.0,
        )
        for storage in ("dense", "sparse")
    ]
    stream = np.random.default_rng(7)
    actions: list[list[int]] = [[], []]
    s = 0
    for _ in range(2000):
        r = float(stream.normal())
        s2 = int(stream.integers(n_states))
        terminated = bool(stream.random() < 0.05)
        truncated = bool(stream.random() < 0.05)
        for i, learner in enumerate(learners):
            a = learner.act(s)
            actions[i].append(a)
            learner.update(s, a, r, s2, terminated, truncated)
        s = int(stream.integers(n_states)) if terminated or truncated else s2
    assert actions[0] == actions[1]
    assert len(set(actions[0])) == n_actions
    for t_dense, t_sparse in zip(learners[0].tables, learners[1].tables, strict=True):
        np.testing.assert_array_equal(_full(t_dense, n_states), _full(t_sparse, n_states))


@pytest.mark.parametrize("storage", ["dense", "sparse"])
def test_no_bootstrap_on_termination_bootstrap_on_truncation(storage: str) -> None:
    learner = QLearner(_table(storage, 3, 2), alpha=1.0, gamma=0.5, epsilon=0.0, rng=0)
    learner.table.set(2, 1, 10.0)
    learner.update(0, 0, 1.0, 2, terminated=True, truncated=False)
    assert learner.table.get(0, 0) == 1.0
    learner.update(1, 0, 1.0, 2, terminated=False, truncated=True)
    assert learner.table.get(1, 0) == 1.0 + 0.5 * 10.0
    learner.update(1, 1, 1.0, 2, terminated=True, truncated=True)
    assert learner.table.get(1, 1) == 1.0
    assert learner.episodes == 3


@pytest.mark.parametrize("storage", ["dense", "sparse"])
def test_double_target_uses_target_table_until_copied(storage: str) -> None:
    kw = {"alpha": 1.0, "gamma": 1.0, "epsilon": 0.0, "rng": 0}
    double = QLearner(_table(storage, 3, 2), double="target", target_every=3, **kw)
    plain = QLearner(_table(storage, 3, 2), **kw)
    for learner in (double, plain):
        learner.update(1, 0, 5.0, 2, terminated=True)  # Q(1, 0) = 5
        learner.update(0, 1, 0.0, 1, terminated=False)
    # Before any copy the target still holds the initial zeros.
    assert double.target_table.get(1, 0) == 0.0
    assert double.table.get(0, 1) == 0.0
    assert plain.table.get(0, 1) == 5.0
    # The third update triggers the copy (m = 3) after it is applied.
    double.update(2, 0, 1.0, 2, terminated=True)
    np.testing.assert_array_equal(_full(double.target_table, 3), _full(double.table, 3))
    double.update(0, 1, 0.0, 1, terminated=False)
    assert double.table.get(0, 1) == 5.0


@pytest.mark.parametrize("storage", ["dense", "sparse"])
def test_double_target_evaluates_current_argmax_with_target(storage: str) -> None:
    learner = QLearner(
        _table(storage, 3, 2), alpha=1.0, gamma=1.0, epsilon=0.0, rng=0, double="target"
    )
    learner.table.set(1, 0, 1.0)  # current: argmax_a Q_current(1, a) = 0
    learner.target_table.set(1, 1, 2.0)  # target: [0, 2]
    learner.update(0, 0, 0.5, 1, terminated=False)
    # Q_target(1, argmax Q_current) = Q_target(1, 0) = 0; plain Q would give 1,
    # "max of target" would give 2.
    assert learner.table.get(0, 0) == 0.5


@pytest.mark.parametrize("storage", ["dense", "sparse"])
def test_two_table_updates_exactly_one_table_each_step(storage: str) -> None:
    learner = QLearner(
        _table(storage, 3, 2), alpha=1.0, gamma=1.0, epsilon=0.0, rng=3, double="two-table"
    )
    a_tab, b_tab = learner.table, learner.target_table
    a_tab.set(1, 0, 1.0)  # A(1) = [1, 0]: argmax 0, B(1, 0) = 0
    b_tab.set(1, 1, 2.0)  # B(1) = [0, 2]: argmax 1, A(1, 1) = 0
    which = []
    for step in range(40):
        before = (_full(a_tab, 3), _full(b_tab, 3))
        learner.update(0, 0, 1.0 + step, 1, terminated=False)
        changed = [
            not np.array_equal(before[0], _full(a_tab, 3)),
            not np.array_equal(before[1], _full(b_tab, 3)),
        ]
        assert sum(changed) == 1
        which.append(changed.index(True))
        # Each table evaluates the other's argmax: both give 0 here.
        assert [a_tab, b_tab][which[-1]].get(0, 0) == 1.0 + step
    assert 0 < sum(which) < len(which)  # both tables get updates
    assert learner.greedy(1) == 1  # acts on A + B = [1, 2]


def test_schedules_values() -> None:
    # Seed 004 eq. 7 with update_count = 1 + increment * earlier updates.
    inv = InverseCount(0.1, increment=1.0)
    assert [inv(n) for n in range(3)] == pytest.approx([0.1, 0.05, 0.1 / 3])
    paper = InverseCount(0.1)  # increment 1e-4
    assert paper(0) == 0.1 and paper(10_000) == pytest.approx(0.05)
    # Seed 004 eq. 8.
    eps = ExponentialEpisode(0.05)
    assert [eps(k) for k in (0, 1, 100)] == pytest.approx([0.05, 0.0495, 0.05 * 0.99**100])
    lin = Linear(1.0, 0.1, 10)
    assert [lin(t) for t in (0, 5, 10, 20)] == pytest.approx([1.0, 0.55, 0.1, 0.1])
    assert Constant(0.3)(99) == 0.3
    for sched in (inv, eps, lin, Constant(0.3), Linear(1.0, 0.0, 4, clock="episode")):
        assert schedule_from_config(sched.to_config()) == sched


def test_learner_feeds_schedule_clocks() -> None:
    # alpha per pair: first update of (0, 0) uses 1/1, the second 1/2, the third 1/3.
    learner = QLearner(
        DenseQTable(2, 2), alpha=InverseCount(1.0, increment=1.0), gamma=0.0, epsilon=0.0
    )
    for _ in range(3):
        learner.update(0, 0, 3.0, 1, terminated=True)
    assert learner.update_count(0, 0) == 3 and learner.update_count(0, 1) == 0
    assert learner.table.get(0, 0) == pytest.approx(3.0)  # running mean of 3s
    learner.update(0, 1, 6.0, 1, terminated=True)  # a fresh pair starts at alpha_ini
    assert learner.table.get(0, 1) == 6.0
    # epsilon per finished episode.
    learner = QLearner(DenseQTable(2, 2), epsilon=ExponentialEpisode(0.5), rng=0)
    assert learner.current_epsilon() == 0.5
    learner.update(0, 0, 0.0, 1, terminated=False)
    assert learner.current_epsilon() == 0.5
    learner.update(0, 0, 0.0, 1, terminated=False, truncated=True)
    learner.end_episode()
    assert learner.current_epsilon() == pytest.approx(0.5 * 0.99**2)
    with pytest.raises(ValueError, match="count"):
        QLearner(DenseQTable(2, 2), epsilon=InverseCount(0.1))


def test_memory_accounting() -> None:
    dense = DenseQTable(405, 5)  # seed 001's sensor states x 5 actions
    assert dense.entries == 2025 and dense.nbytes == 2025 * 8
    sparse = SparseQTable(5)
    for s in range(0, 220, 2):
        sparse.set(s, 0, -1.0)
        sparse.set(s, 4, -1.0)  # a second write to a stored row adds nothing
    assert len(sparse) == 110
    assert sparse.entries == 110 * 5 == 550
    assert sparse.nbytes == 110 * (5 * 8 + SPARSE_KEY_BYTES)
    assert sparse.python_nbytes > sparse.nbytes


def test_optimistic_init_resets_tables() -> None:
    table = SparseQTable(3)
    table.set(0, 0, -4.0)
    learner = QLearner(table, optimistic_init=10.0, double="two-table", rng=0)
    assert len(table) == 0
    np.testing.assert_array_equal(learner.target_table.values(5), [10.0] * 3)
    np.testing.assert_array_equal(learner.q_values(5), [20.0] * 3)


def _corridor_episode(learner: QLearner, n: int, max_steps: int, explore: bool) -> int:
    """One episode of a 1-D corridor; returns steps taken (max_steps if not reached)."""
    s = 0
    for t in range(1, max_steps + 1):
        a = learner.act(s) if explore else learner.greedy(s)
        s2 = min(s + 1, n - 1) if a == 1 else max(s - 1, 0)  # 0: left, 1: right
        terminated = s2 == n - 1
        if explore:
            learner.update(s, a, -1.0, s2, terminated, truncated=t == max_steps)
        if terminated:
            return t
        s = s2
    return max_steps


@pytest.mark.slow
@pytest.mark.parametrize("storage", ["dense", "sparse"])
@pytest.mark.parametrize("double", [None, "target", "two-table"])
def test_learns_shortest_path_on_corridor(storage: str, double: str | None) -> None:
    n = 8  # cells 0..7, start 0, goal 7: the shortest path is 7 moves right
    learner = QLearner(
        _table(storage, n, 2),
        alpha=0.5,
        gamma=0.95,
        epsilon=ExponentialEpisode(0.3, decay=0.98),
        rng=2024,
        double=double,
        target_every=20,
    )
    for _ in range(300):
        _corridor_episode(learner, n, max_steps=60, explore=True)
    assert _corridor_episode(learner, n, max_steps=60, explore=False) == n - 1
    assert all(learner.greedy(s) == 1 for s in range(n - 1))


@pytest.mark.parametrize("storage", ["dense", "sparse"])
@pytest.mark.parametrize("double", [None, "target", "two-table"])
def test_save_load_round_trip(tmp_path, storage: str, double: str | None) -> None:
    learner = QLearner(
        _table(storage, 6, 3, init=0.5),
        alpha=InverseCount(0.2, increment=0.5),
        gamma=0.8,
        epsilon=Linear(0.5, 0.05, 100),
        rng=1,
        double=double,
        target_every=5,
    )
    stream = np.random.default_rng(0)
    for _ in range(50):
        s, s2 = int(stream.integers(6)), int(stream.integers(6))
        learner.update(s, learner.act(s), float(stream.normal()), s2, bool(stream.random() < 0.1))
    path = learner.save(tmp_path / "q", schema={"obs": "sensor", "n_states": 6})
    assert path.name == "q.npz"
    loaded = QLearner.load(path, rng=1)
    assert loaded.config() == learner.config()
    assert loaded.schema == {"obs": "sensor", "n_states": 6}
    for a, b in zip(learner.tables, loaded.tables, strict=True):
        assert type(a) is type(b) and a.entries == b.entries
        np.testing.assert_array_equal(_full(a, 6), _full(b, 6))
    assert all(
        loaded.update_count(s, a) == learner.update_count(s, a) for s in range(6) for a in range(3)
    )


def test_save_load_tuple_states(tmp_path) -> None:
    learner = QLearner(SparseQTable(5), rng=0)
    learner.update((1, 2, 0, 0, 1), 4, -1.0, (0, 2, 2, 2, 2), terminated=False)
    loaded = QLearner.load(learner.save(tmp_path / "sensor.npz"))
    assert list(loaded.table.states()) == [(1, 2, 0, 0, 1)]
    assert loaded.table.get((1, 2, 0, 0, 1), 4) == learner.table.get((1, 2, 0, 0, 1), 4)


def test_load_errors(tmp_path) -> None:
    with pytest.raises(ModelFileError, match="no such"):
        QLearner.load(tmp_path / "missing.npz")
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip file at all")
    with pytest.raises(ModelFileError, match="not a readable"):
        QLearner.load(junk)
    other = tmp_path / "other.npz"
    np.savez(other, weights=np.zeros(3))
    with pytest.raises(ModelFileError, match="format"):
        QLearner.load(other)
    good = QLearner(DenseQTable(4, 2), rng=0).save(tmp_path / "good.npz")
    data = dict(np.load(good))
    np.savez(tmp_path / "future.npz", **{**data, "version": np.array(99)})
    with pytest.raises(ModelFileError, match="version 99"):
        QLearner.load(tmp_path / "future.npz")
    np.savez(tmp_path / "shape.npz", **{**data, "q_values": np.zeros((3, 2))})
    with pytest.raises(ModelFileError, match="shape"):
        QLearner.load(tmp_path / "shape.npz")
    np.savez(tmp_path / "noconf.npz", **{k: v for k, v in data.items() if k != "config"})
    with pytest.raises(ModelFileError, match="corrupt or incompatible"):
        QLearner.load(tmp_path / "noconf.npz")


def test_input_errors() -> None:
    table = DenseQTable(3, 2)
    with pytest.raises(IndexError):
        table.get(-1, 0)
    with pytest.raises(IndexError):
        table.set(0, 2, 1.0)
    with pytest.raises(ValueError, match="n_actions"):
        QLearner(table, n_actions=3)
    with pytest.raises(ValueError, match="double"):
        QLearner(table, double="triple")  # type: ignore[arg-type]
    with pytest.raises(TypeError):
        QLearner(table, alpha="fast")  # type: ignore[arg-type]
