"""The hungarian dispatcher: brute-force optimality, ties, the seed's example, a day."""

from __future__ import annotations

import itertools
from functools import cache

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from policies.base import available_dispatchers, make_dispatcher
from policies.dispatch.asnas import AsnasSwap, asnas_columns
from policies.dispatch.hungarian import Hungarian, optimal_columns
from whsim.engine import simulate_day
from whsim.layout import UNREACHABLE, Layout
from whsim.metrics import DayResult
from whsim.scenario import load_scenario
from whsim.world import NO_ORDER, World

A, B = 0, 1
NONE = -1
U = UNREACHABLE


def score(cost: np.ndarray, cols: np.ndarray | tuple[int, ...]) -> tuple[int, int]:
    """(-pairs, total cost) of an assignment: smaller is better under the objective."""
    pairs = [(i, j) for i, j in enumerate(cols) if j >= 0]
    return -len(pairs), int(sum(cost[i, j] for i, j in pairs))


def assignments(cost: np.ndarray):
    """Every assignment of robots to distinct reachable orders (or none)."""
    r, n = cost.shape
    for k in range(min(r, n) + 1):
        for robots in itertools.combinations(range(r), k):
            for orders in itertools.permutations(range(n), k):
                if all(cost[i, j] < U for i, j in zip(robots, orders, strict=True)):
                    cols = [NONE] * r
                    for i, j in zip(robots, orders, strict=True):
                        cols[i] = j
                    yield tuple(cols)


def perturbation(cost: np.ndarray, cols: tuple[int, ...]) -> int:
    """The documented tie-break's sum, in the indices of the reachable sub-matrix."""
    ok = cost < U
    rows = np.flatnonzero(ok.any(axis=1)).tolist()
    keep = np.flatnonzero(ok.any(axis=0)).tolist()
    r, m = len(rows), len(keep)
    total = 0
    for i, j in enumerate(cols):
        if j >= 0:
            a, b = rows.index(i), keep.index(j)
            total += m * a + (r - a) * b
    return total


def random_costs(rng: np.random.Generator, max_side: int = 5) -> np.ndarray:
    r, n = (int(x) for x in rng.integers(1, max_side + 1, size=2))
    cost = rng.integers(0, rng.choice([3, 6, 20]), size=(r, n)).astype(np.int64)
    cost[rng.random((r, n)) < rng.choice([0.0, 0.2, 0.5])] = U
    return cost


# --------------------------------------------------------- brute force
@pytest.mark.slow
def test_matches_brute_force_on_random_instances():
    rng = np.random.default_rng(3)
    for _ in range(600):
        cost = random_costs(rng)
        cols = optimal_columns(cost)
        best = min(score(cost, a) for a in assignments(cost))
        assert score(cost, cols) == best, cost
        assigned = cols >= 0
        assert np.all(cost[assigned, cols[assigned]] < U)
        assert len(set(cols[assigned].tolist())) == int(assigned.sum())


def test_ties_follow_the_documented_perturbation():
    rng = np.random.default_rng(4)
    for _ in range(400):
        cost = rng.integers(0, 3, size=tuple(rng.integers(1, 5, size=2))).astype(np.int64)
        cost[rng.random(cost.shape) < 0.2] = U
        cols = tuple(optimal_columns(cost).tolist())
        best = min(score(cost, a) for a in assignments(cost))
        optimal = [a for a in assignments(cost) if score(cost, a) == best]
        assert perturbation(cost, cols) == min(perturbation(cost, a) for a in optimal), cost


def test_never_worse_than_asnas_swap():
    rng = np.random.default_rng(5)
    for _ in range(600):
        cost = random_costs(rng, max_side=8)
        hung = score(cost, optimal_columns(cost))
        swap = score(cost, asnas_columns(cost, swap=True))
        # At least as many pairs and, with as many, no more distance.
        assert hung <= swap, cost
        if (cost < U).all():
            assert hung[0] == swap[0] == -min(cost.shape)


# ------------------------------------------------------- ties and masks
def test_seed_t2_example():
    # R1: (A, 1), (B, 2); R2: (A, 2), (B, 5): R1 -> B, R2 -> A, cost 2 + 2.
    cost = np.array([[1, 2], [2, 5]])
    cols = optimal_columns(cost)
    assert cols.tolist() == [B, A]
    assert score(cost, cols) == (-2, 4)


def test_seed_t1_example_goes_to_the_lower_robot():
    assert optimal_columns(np.array([[2], [2]])).tolist() == [A, NONE]
    assert optimal_columns(np.array([[5], [1]])).tolist() == [NONE, A]


@pytest.mark.parametrize(
    ("cost", "expected"),
    [
        ([[3, 3, 3], [3, 3, 3]], [0, 1]),  # lower robots, earlier orders
        ([[2, 4], [2, 4]], [0, 1]),  # robots on one cell (both start at the entrance)
        ([[3], [3], [3]], [0, NONE, NONE]),
        ([[4, 4, 1]], [2]),
        ([[4, 4, 4]], [0]),
        ([[1, 1], [1, 1], [1, 1]], [0, 1, NONE]),
    ],
)
def test_ties_prefer_lower_robots_and_earlier_orders(cost, expected):
    assert optimal_columns(np.array(cost, dtype=np.int64)).tolist() == expected


def test_unreachable_pairs_are_never_assigned_and_the_matching_is_maximum():
    # Robot 0 can take either order, robot 1 only order 0: both get one,
    # although the cheapest single pair is robot 0 with order 0.
    cost = np.array([[1, 9], [5, U]])
    assert optimal_columns(cost).tolist() == [1, 0]
    # A robot or an order with no reachable pair is masked out.
    cost = np.array([[U, U, U], [U, 4, U], [U, 2, U]])
    assert optimal_columns(cost).tolist() == [NONE, NONE, 1]
    assert optimal_columns(np.full((3, 2), U)).tolist() == [NONE] * 3
    assert optimal_columns(np.array([[U, U]])).tolist() == [NONE]
    assert optimal_columns(np.array([[U], [U]])).tolist() == [NONE, NONE]


def test_huge_costs_drop_the_perturbation_but_stay_optimal():
    rng = np.random.default_rng(6)
    cost = rng.integers(UNREACHABLE // 2, UNREACHABLE - 1, size=(100, 100)).astype(np.int64)
    cost[rng.random(cost.shape) < 0.05] = U
    cols = optimal_columns(cost)
    finite = np.where(cost < U, cost, 10 * UNREACHABLE).astype(np.float64)
    ri, ci = linear_sum_assignment(finite)
    assert (cols >= 0).all()
    assert score(cost, cols)[1] == int(cost[ri, ci].sum())


# ------------------------------------------------------------- dispatcher
def seed_world(row: str, robots: list[int], orders: list[int]) -> World:
    w = World(Layout.from_ascii(row), robots)
    for cell in orders:
        w.add_order(cell, 0, 0.0)
    return w


def test_seed_t2_on_a_world():
    # E . . . . . .   R2 at 1, A at 3, R1 at 4, B at 6.
    w = seed_world("E......", [4, 1], [3, 6])
    assert Hungarian().assign(w.view).tolist() == [B, A]
    assert AsnasSwap().assign(w.view).tolist() == [B, A]


def test_three_robots_beyond_pairwise_swaps():
    # Greedy gives R1 A, R2 C, R3 B (3 + 1 + 4 = 8) and no exchange of two
    # robots' orders helps; the three-way rotation R1 B, R2 A, R3 C costs 4.
    cost = np.array([[3, 3, 5], [0, 5, 1], [4, 4, 1]])
    assert asnas_columns(cost, swap=True).tolist() == [0, 2, 1]
    assert score(cost, asnas_columns(cost, swap=True)) == (-3, 8)
    assert optimal_columns(cost).tolist() == [1, 0, 2]
    assert score(cost, optimal_columns(cost)) == (-3, 4)


def test_no_waiting_orders_and_loaded_robots():
    w = seed_world("E....", [0, 4], [])
    assert Hungarian().assign(w.view).tolist() == [NO_ORDER, NO_ORDER]
    w = World(Layout.from_ascii("E...."), [3, 0])
    w.add_order(3, 0, 0.0)
    w.assign(np.array([0, NO_ORDER]))
    w.step(np.zeros(2, dtype=np.int64), 1.0)  # R1 picks order 0 up
    w.add_order(4, 0, 1.5)
    assert Hungarian().assign(w.view).tolist() == [NO_ORDER, 1]
    # With chaining R1 pays 3 + 4 through the entrance, R2 only 4.
    assert Hungarian(chaining=True).assign(w.view).tolist() == [NO_ORDER, 1]


def test_registry_and_description():
    d = make_dispatcher("hungarian:chaining=true")
    assert isinstance(d, Hungarian) and d.chaining and not d.needs_every_tick
    assert available_dispatchers()["hungarian"].startswith("Optimal assignment")


@cache
def seed_day(policy: str) -> DayResult:
    return simulate_day(load_scenario("seed-replica", horizon=3600, days=1), 1, policy)


@pytest.mark.slow
def test_seed_replica_day_runs_and_conserves_orders():
    res = seed_day("hungarian")
    o = res.orders
    fulfilled = o["dropoff"].notna()
    carried = o["pickup"].notna() & ~fulfilled
    waiting = o["pickup"].isna() & ~o["lost"]
    assert int(res.fulfilled.sum()) == int(fulfilled.sum()) > 0
    assert len(o) == int(fulfilled.sum() + carried.sum() + waiting.sum() + o["lost"].sum())
    assert int(res.pickups.sum()) == int(o["pickup"].notna().sum())
    assert (o.loc[fulfilled, "dropoff"] > o.loc[fulfilled, "pickup"]).all()
    again = simulate_day(load_scenario("seed-replica", horizon=3600, days=1), 1, "hungarian")
    assert again.orders.equals(res.orders)
