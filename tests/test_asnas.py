"""ASNAS (seed 000): the worked examples, both code paths, the swap's guarantees."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from policies.dispatch.asnas import (
    SMALL,
    Asnas,
    AsnasSwap,
    _asnas_small,
    asnas_columns,
    assignment_costs,
    greedy_assign,
    pairwise_swap,
)
from whsim.layout import UNREACHABLE, Action, Layout
from whsim.world import NO_ORDER, World

A, B = 0, 1  # the seed's orders, as columns / order ids
NONE = -1


def total(cost: np.ndarray, cols: np.ndarray) -> int:
    return int(sum(cost[i, j] for i, j in enumerate(cols.tolist()) if j >= 0))


def both_paths(cost: np.ndarray, swap: bool) -> tuple[list[int], list[int]]:
    """(pure-Python path, numpy path) on one cost matrix."""
    small = _asnas_small(cost.tolist(), swap)
    cols = greedy_assign(cost)
    if swap:
        cols = pairwise_swap(cost, cols)
    return small, cols.tolist()


# ------------------------------------------------------ the seed's examples
def test_seed_t1_one_order_two_robots_no_swap():
    # R1: (A, 2); R2: (A, 2). Current 2 + 0 = 2, swap 0 + 2 = 2: no swap.
    cost = np.array([[2], [2]])
    assert asnas_columns(cost, swap=False).tolist() == [A, NONE]
    assert asnas_columns(cost, swap=True).tolist() == [A, NONE]
    assert greedy_assign(cost).tolist() == [A, NONE]
    assert pairwise_swap(cost, greedy_assign(cost)).tolist() == [A, NONE]


def test_seed_t2_greedy_then_swap():
    # R1: (A, 1), (B, 2); R2: (A, 2), (B, 5).
    cost = np.array([[1, 2], [2, 5]])
    greedy = asnas_columns(cost, swap=False)
    assert greedy.tolist() == [A, B]
    assert total(cost, greedy) == 6  # current: 1 + 5
    swapped = asnas_columns(cost, swap=True)
    assert swapped.tolist() == [B, A]
    assert total(cost, swapped) == 4  # swap: 2 + 2
    assert greedy_assign(cost).tolist() == [A, B]
    assert pairwise_swap(cost, greedy_assign(cost)).tolist() == [B, A]


def test_swap_hands_a_single_order_to_the_nearer_robot():
    # Greedy gives R1 its only order at 5; R2 is at 1: 5 + 0 > 0 + 1.
    cost = np.array([[5], [1]])
    assert asnas_columns(cost, swap=False).tolist() == [A, NONE]
    assert asnas_columns(cost, swap=True).tolist() == [NONE, A]


def test_ties_go_to_the_lowest_order():
    cost = np.array([[3, 3, 3], [3, 3, 3]])
    assert asnas_columns(cost, swap=True).tolist() == [0, 1]
    assert greedy_assign(cost).tolist() == [0, 1]


def test_unreachable_orders_are_never_assigned():
    u = UNREACHABLE
    cost = np.array([[u, 4], [u, u]])
    assert asnas_columns(cost, swap=True).tolist() == [1, NONE]
    assert greedy_assign(np.array([[u, u]])).tolist() == [NONE]
    # A robot that can take nothing never gains an order through a swap.
    assert pairwise_swap(np.array([[4], [u]]), np.array([0, NONE])).tolist() == [0, NONE]


# ----------------------------------------------- the examples on a real floor
def seed_world(row: str, robots: list[int], orders: list[int]) -> World:
    w = World(Layout.from_ascii(row), robots)
    for cell in orders:
        w.add_order(cell, 0, 0.0)
    return w


def test_seed_t1_on_a_world():
    # E . . . .   R1 at 0, A at 2, R2 at 4: both 2 from A.
    w = seed_world("E....", [0, 4], [2])
    v = w.view
    assert assignment_costs(v, v.waiting_orders(), chaining=False).tolist() == [[2], [2]]
    assert Asnas().assign(v).tolist() == [A, NO_ORDER]
    assert AsnasSwap().assign(v).tolist() == [A, NO_ORDER]


@pytest.mark.slow
def test_seed_t2_on_a_world():
    # E . . . . . .   R2 at 1, A at 3, R1 at 4, B at 6.
    w = seed_world("E......", [4, 1], [3, 6])
    v = w.view
    assert assignment_costs(v, v.waiting_orders(), chaining=False).tolist() == [[1, 2], [2, 5]]
    assert Asnas().assign(v).tolist() == [A, B]
    assert AsnasSwap().assign(v).tolist() == [B, A]
    # Through the world: both robots head for their swapped orders.
    w.assign(AsnasSwap().assign(v))
    assert w.goals().tolist() == [6, 3]


def test_dispatch_without_waiting_orders_assigns_nothing():
    w = seed_world("E....", [0, 4], [])
    assert Asnas().assign(w.view).tolist() == [NO_ORDER, NO_ORDER]


@pytest.mark.slow
def test_waiting_orders_only_and_order_ids_not_columns():
    # Order 0 is carried away, order 1 is lost (same cell), order 2 waits.
    w = seed_world("E....", [1, 4], [1, 1, 3])
    w.assign(np.array([0, NO_ORDER]))
    w.step(np.array([Action.STAY, Action.STAY]), 1.0)  # R1 picks order 0 up
    assert w.waiting_orders().tolist() == [2]
    assert AsnasSwap().assign(w.view).tolist() == [NO_ORDER, 2]


def loaded_world() -> World:
    """E . . . .  R1 loaded at cell 3, R2 empty at the entrance, one order at 4."""
    w = World(Layout.from_ascii("E...."), [3, 0])
    w.add_order(3, 0, 0.0)
    w.assign(np.array([0, NO_ORDER]))
    w.step(np.array([Action.STAY, Action.STAY]), 1.0)
    assert w.view.robot_load.tolist() == [0, NO_ORDER]
    w.add_order(4, 0, 1.5)
    return w


def test_loaded_robot_is_barred_without_chaining():
    w = loaded_world()
    v = w.view
    cost = assignment_costs(v, v.waiting_orders(), chaining=False)
    assert cost.tolist() == [[UNREACHABLE], [4]]
    assert Asnas().assign(v).tolist() == [NO_ORDER, 1]


def test_chaining_costs_a_loaded_robot_via_the_entrance():
    w = loaded_world()
    v = w.view
    cost = assignment_costs(v, v.waiting_orders(), chaining=True)
    # R1 is 1 from the order directly but must drop off first: 3 + 4.
    assert cost.tolist() == [[3 + 4], [4]]
    assert Asnas(chaining=True).assign(v).tolist() == [1, NO_ORDER]  # R1 first, 7 < inf
    assert AsnasSwap(chaining=True).assign(v).tolist() == [NO_ORDER, 1]  # 7 + 0 > 0 + 4
    # The chained order is R1's next task; the world accepts it while R1 is loaded.
    w.assign(Asnas(chaining=True).assign(v))
    assert v.robot_order.tolist() == [1, NO_ORDER]
    assert w.goals().tolist() == [0, 0]  # R1 still heads for the entrance first


def test_chaining_uses_the_nearest_entrance():
    # E . . . E . .  R1 loaded at cell 3 (nearest entrance: 4), order at cell 0.
    lay = Layout.from_ascii("E...E..")
    w = World(lay, [3, 6])
    w.add_order(3, 0, 0.0)
    w.assign(np.array([0, NO_ORDER]))
    w.step(np.array([Action.STAY, Action.STAY]), 1.0)
    w.add_order(0, 0, 1.0)
    cost = assignment_costs(w.view, w.view.waiting_orders(), chaining=True)
    assert cost.tolist() == [[1 + 4], [6]]


# ----------------------------------------- the two code paths and the swap
costs = st.integers(1, 9).flatmap(
    lambda r: st.integers(1, 9).flatmap(
        lambda n: arrays(
            np.int64,
            (r, n),
            elements=st.one_of(st.integers(0, 20), st.just(UNREACHABLE)),
        )
    )
)


@pytest.mark.slow
@settings(max_examples=400, deadline=None)
@given(costs, st.booleans())
def test_small_and_numpy_paths_agree(cost, swap):
    small, numpy_path = both_paths(cost, swap)
    assert small == numpy_path
    assert asnas_columns(cost, swap).tolist() == small


@settings(max_examples=60, deadline=None)
@given(
    st.integers(9, 14).flatmap(
        lambda r: arrays(
            np.int64,
            (r, 80 // r + 1),
            elements=st.one_of(st.integers(0, 30), st.just(UNREACHABLE)),
        )
    ),
    st.booleans(),
)
def test_large_instances_take_the_numpy_path_with_the_same_answer(cost, swap):
    assert cost.size > SMALL
    assert asnas_columns(cost, swap).tolist() == _asnas_small(cost.tolist(), swap)


def test_paths_agree_on_many_random_instances():
    rng = np.random.default_rng(0)
    for _ in range(300):
        r, n = rng.integers(1, 12, size=2)
        cost = rng.integers(0, 12, size=(r, n))
        cost[rng.random((r, n)) < 0.15] = UNREACHABLE
        for swap in (False, True):
            small, numpy_path = both_paths(cost, swap)
            assert small == numpy_path


@pytest.mark.slow
@settings(max_examples=300, deadline=None)
@given(costs)
def test_swap_result_has_no_improving_pair_and_never_costs_more(cost):
    greedy = greedy_assign(cost)
    cols = pairwise_swap(cost, greedy)
    ext = np.concatenate([cost, np.zeros((len(cost), 1), dtype=cost.dtype)], axis=1)
    a = np.where(cols < 0, cost.shape[1], cols)
    for i, k in itertools.combinations(range(len(cost)), 2):
        gain = ext[i, a[i]] + ext[k, a[k]] - ext[i, a[k]] - ext[k, a[i]]
        assert gain <= 0, f"robots {i} and {k} would still gain {gain}"
    assert total(cost, cols) <= total(cost, greedy)
    # Swaps only exchange orders: the same orders stay assigned, none twice,
    # and nobody is handed an unreachable one.
    assert sorted(cols[cols >= 0].tolist()) == sorted(greedy[greedy >= 0].tolist())
    assigned = cols >= 0
    assert np.all(cost[assigned, cols[assigned]] < UNREACHABLE)


@pytest.mark.slow
@settings(max_examples=300, deadline=None)
@given(costs)
def test_greedy_gives_each_robot_its_closest_free_order(cost):
    cols = greedy_assign(cost)
    free = np.ones(cost.shape[1], dtype=bool)
    for i, j in enumerate(cols.tolist()):
        reachable = free & (cost[i] < UNREACHABLE)
        if j < 0:
            assert not reachable.any()
            continue
        assert free[j] and cost[i, j] == cost[i][reachable].min()
        assert j == int(np.flatnonzero(reachable & (cost[i] == cost[i, j]))[0])  # lowest on ties
        free[j] = False


@pytest.mark.parametrize("swap", [False, True])
def test_more_robots_than_orders_and_vice_versa(swap):
    wide = np.array([[5, 1, 7, 2]])
    assert asnas_columns(wide, swap).tolist() == [1]
    tall = np.array([[4], [2], [9]])
    assert asnas_columns(tall, swap).tolist() == ([NONE, 0, NONE] if swap else [0, NONE, NONE])
