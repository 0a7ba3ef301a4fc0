"""World invariants under random floors, moves and assignments (hypothesis).

A ``RuleBasedStateMachine`` drives one world through random arrivals,
assignments, moves and human steps (and, now and then, a real dispatcher
and navigator tick); after every rule it checks the rules of the world:
never two robots on one non-entrance cell, an order has at most one robot,
orders are conserved.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.stateful import (
    RuleBasedStateMachine,
    initialize,
    invariant,
    precondition,
    rule,
)

from policies.dispatch.asnas import Asnas, AsnasSwap
from policies.navigation.shortest_path import ShortestPath
from whsim.layout import Action, Layout
from whsim.world import NO_ORDER, OrderStatus, World

pytestmark = pytest.mark.slow

N_ACTIONS = len(Action)


@st.composite
def worlds(draw) -> World:
    """A random small floor with 1-4 robots, 0-2 humans and a random entrance capacity."""
    rows = draw(st.integers(1, 4))
    cols = draw(st.integers(2, 5))
    free = np.array(draw(st.lists(st.booleans(), min_size=rows * cols, max_size=rows * cols)))
    free = free.reshape(rows, cols)
    free_rc = [(r, c) for r in range(rows) for c in range(cols)]
    ent_rc = draw(st.lists(st.sampled_from(free_rc), min_size=1, max_size=2, unique=True))
    for r, c in ent_rc:
        free[r, c] = True
    lay = Layout(free, ent_rc)
    capacity = draw(st.sampled_from([None, 1, 2]))
    n_robots = draw(st.integers(1, 4))
    cap = np.ones(lay.n_cells, dtype=int)
    cap[lay.entrances] = capacity or n_robots
    starts = []
    for _ in range(n_robots):
        room = [c for c in range(lay.n_cells) if starts.count(c) < cap[c]]
        if not room:
            break
        starts.append(draw(st.sampled_from(room)))
    pool = [c for c in range(lay.n_cells) if c not in starts and not lay.is_entrance[c]]
    humans = draw(st.lists(st.sampled_from(pool), max_size=2, unique=True)) if pool else []
    patience = draw(st.integers(1, 4))
    return World(
        lay,
        starts,
        entrance_capacity=capacity,
        patience=patience,
        human_cells=humans,
        expected_orders=16,  # small, so the order arrays grow during a run
    )


def check_step(w: World, before: np.ndarray, moves: np.ndarray, out) -> None:
    """The movement rules, checked on one resolved tick.

    Feasible (capacities, no head-on swap), each robot ends on its cell or
    its target, maximal (a blocked robot's target is full, walled, a human's
    or part of a head-on pair) and fair (of two robots wanting one cell, a
    higher id gets in only if the lower one did or was in a head-on pair).
    """
    lay = w.layout
    after = w.view.robot_cell
    want = lay.neighbors[before, moves]
    human = w.view.human_at
    valid = (want >= 0) & ~human[np.maximum(want, 0)] & (moves != Action.STAY)
    tgt = np.where(valid, want, before)
    assert np.all((after == before) | (after == tgt))
    assert np.array_equal(out.moved, after != before)
    assert np.array_equal(out.blocked, (moves != Action.STAY) & (after == before))
    occ = np.bincount(after, minlength=lay.n_cells)
    assert np.all(occ <= w.view.cell_capacity)
    r = w.n_robots
    head_on = np.zeros(r, dtype=bool)
    for i in range(r):
        for j in range(r):
            if i != j and valid[i] and valid[j] and tgt[i] == before[j] and tgt[j] == before[i]:
                head_on[i] = True
                assert not (out.moved[i] and out.moved[j]), "head-on swap happened"
    for i in np.flatnonzero(out.blocked & valid & ~head_on):
        t = tgt[i]
        assert occ[t] >= w.view.cell_capacity[t], f"robot {i} blocked with room at {t}"
    for i in range(r):
        for j in range(i + 1, r):
            if valid[i] and valid[j] and tgt[i] == tgt[j] and out.moved[j]:
                assert out.moved[i] or head_on[i], f"robot {j} beat lower id {i}"


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(worlds(), st.data())
def test_random_moves_follow_the_rules(w, data):
    for _ in range(6):
        moves = np.array(
            data.draw(st.lists(st.integers(0, 4), min_size=w.n_robots, max_size=w.n_robots))
        )
        before = w.view.robot_cell.copy()
        out = w.step(moves, 1.0)
        check_step(w, before, moves, out)
        w.check_invariants()


class WorldMachine(RuleBasedStateMachine):
    """Random arrivals, assignments, moves and human steps on one world."""

    @initialize(w=worlds())
    def start(self, w: World) -> None:
        self.w = w
        self.time = 0.0
        self.arrived = 0
        self.lost = 0
        self.distance = 0
        self.streak = np.zeros(w.n_robots, dtype=np.int64)
        self.stalls = np.zeros(w.n_robots, dtype=np.int64)
        self.idle = np.zeros(w.n_robots, dtype=np.int64)
        # Policies keep the view they were given: it must stay current.
        self.view = w.view
        self.dispatchers = [Asnas(), AsnasSwap(), AsnasSwap(chaining=True)]
        self.navigator = ShortestPath()
        self.navigator.reset(self.view, np.random.default_rng(0), None)  # type: ignore[arg-type]

    # ----------------------------------------------------------------- rules
    @rule(data=st.data())
    def add_order(self, data) -> None:
        cell = data.draw(st.integers(0, self.w.layout.n_cells - 1))
        cls = data.draw(st.integers(0, 2))
        occupied = self.w.view.cell_order[cell] != NO_ORDER
        self.time += 0.25
        oid, lost = self.w.add_order(cell, cls, self.time)
        assert oid == self.arrived
        assert lost == occupied
        self.arrived += 1
        self.lost += lost

    @rule(data=st.data())
    def assign(self, data) -> None:
        pool = self.w.waiting_orders().tolist()
        choice = []
        for _ in range(self.w.n_robots):
            pick = data.draw(st.sampled_from([NO_ORDER, *pool]))
            if pick != NO_ORDER:
                pool.remove(pick)
            choice.append(pick)
        self.w.assign(np.array(choice))
        assert self.w.view.robot_order.tolist() == choice

    @precondition(lambda self: self.w.n_robots > 1 and self.w.n_waiting > 0)
    @rule()
    def assign_one_order_twice(self) -> None:
        oid = int(self.w.waiting_orders()[0])
        old = self.w.view.robot_order.copy()
        bad = np.full(self.w.n_robots, NO_ORDER)
        bad[:2] = oid
        with pytest.raises(ValueError, match="only one robot"):
            self.w.assign(bad)
        assert np.array_equal(self.w.view.robot_order, old)

    @precondition(lambda self: self.w.n_orders > self.w.n_waiting)
    @rule(data=st.data())
    def assign_a_gone_order(self, data) -> None:
        status = self.w.order_table()["status"]
        gone = np.flatnonzero(status != OrderStatus.WAITING).tolist()
        oid = data.draw(st.sampled_from(gone))
        old = self.w.view.robot_order.copy()
        bad = old.copy()
        bad[data.draw(st.integers(0, self.w.n_robots - 1))] = oid
        with pytest.raises(ValueError, match="only waiting orders"):
            self.w.assign(bad)
        assert np.array_equal(self.w.view.robot_order, old)

    @rule(data=st.data())
    def step(self, data) -> None:
        n = self.w.n_robots
        moves = np.array(data.draw(st.lists(st.integers(0, 4), min_size=n, max_size=n)))
        self._step(moves)

    @rule(data=st.data(), which=st.integers(0, 2))
    def policy_tick(self, data, which) -> None:
        """One engine tick with a real dispatcher and navigator."""
        idle_return = data.draw(st.booleans())
        view = self.view
        self.w.assign(self.dispatchers[which].assign(view))
        self._step(self.navigator.moves(view, self.w.goals(idle_return)))

    @rule(data=st.data())
    def move_humans(self, data) -> None:
        h = len(self.w.view.human_cell)
        if h == 0:
            return
        before = self.w.view.human_cell.copy()
        dirs = np.array(data.draw(st.lists(st.integers(1, 4), min_size=h, max_size=h)))
        self.w.move_humans(dirs)
        after = self.w.view.human_cell
        nb = self.w.layout.neighbors
        for k in range(h):
            assert after[k] in (before[k], nb[before[k], dirs[k]])

    def _step(self, moves: np.ndarray) -> None:
        v = self.w.view
        before = v.robot_cell.copy()
        idle = (v.robot_load == NO_ORDER) & (v.robot_order == NO_ORDER)
        self.time = float(np.floor(self.time) + 1)
        out = self.w.step(moves, self.time)
        check_step(self.w, before, moves, out)
        self.distance += int(out.moved.sum())
        self.idle += idle
        self.streak = np.where(out.blocked, self.streak + 1, 0)
        stalled = self.streak == self.w.patience
        assert np.array_equal(out.stalled, stalled)
        self.stalls += stalled

    # ------------------------------------------------------------ invariants
    @invariant()
    def world_checks_itself(self) -> None:
        self.w.check_invariants()

    @invariant()
    def one_robot_per_plain_cell(self) -> None:
        cells = self.w.view.robot_cell
        plain = cells[~self.w.layout.is_entrance[cells]]
        assert len(np.unique(plain)) == len(plain)

    @invariant()
    def an_order_has_at_most_one_robot(self) -> None:
        v = self.w.view
        held = [o for o in (*v.robot_order.tolist(), *v.robot_load.tolist()) if o != NO_ORDER]
        assert len(set(held)) == len(held)
        status = self.w.order_table()["status"]
        assert all(status[o] == OrderStatus.WAITING for o in v.robot_order if o != NO_ORDER)
        assert all(status[o] == OrderStatus.CARRIED for o in v.robot_load if o != NO_ORDER)

    @invariant()
    def orders_are_conserved(self) -> None:
        t = self.w.order_table()
        st_ = t["status"]
        fulfilled = int((st_ == OrderStatus.FULFILLED).sum())
        carried = int((st_ == OrderStatus.CARRIED).sum())
        waiting = int((st_ == OrderStatus.WAITING).sum())
        lost = int((st_ == OrderStatus.LOST).sum())
        assert len(t["id"]) == self.arrived == self.w.n_orders
        assert self.arrived == fulfilled + carried + waiting + lost
        assert lost == self.lost == self.w.lost
        assert fulfilled == int(self.w.fulfilled.sum())
        assert carried == int((self.w.view.robot_load != NO_ORDER).sum())
        assert waiting == self.w.n_waiting
        assert int(self.w.pickups.sum()) == fulfilled + carried
        # Times are stamped exactly when the status says so.
        picked = (st_ == OrderStatus.CARRIED) | (st_ == OrderStatus.FULFILLED)
        assert np.array_equal(~np.isnan(t["pickup"]), picked)
        assert np.array_equal(~np.isnan(t["dropoff"]), st_ == OrderStatus.FULFILLED)
        assert np.array_equal(t["robot"] >= 0, picked)

    @invariant()
    def humans_keep_their_rules(self) -> None:
        v = self.w.view
        hc = v.human_cell
        assert len(np.unique(hc)) == len(hc)
        assert not self.w.layout.is_entrance[hc].any()
        assert not np.isin(hc, v.robot_cell).any()
        assert np.flatnonzero(v.human_at).tolist() == sorted(hc.tolist())

    @invariant()
    def counters_add_up(self) -> None:
        assert int(self.w.distance.sum()) == self.distance
        assert int(self.w.visits.sum()) == self.distance
        assert np.array_equal(self.w.view.blocked_streak, self.streak)
        assert np.array_equal(self.w.stalls, self.stalls)
        assert np.array_equal(self.w.idle_steps, self.idle)

    @invariant()
    def a_kept_view_stays_current(self) -> None:
        assert self.w.view is self.view
        n = self.w.n_orders
        t = self.w.order_table()
        assert np.array_equal(self.view.order_cell[:n], t["cell"])
        assert np.array_equal(self.view.order_class[:n], t["class"])
        assert np.array_equal(self.view.order_arrival[:n], t["arrival"])


WorldMachine.TestCase.settings = settings(
    max_examples=100,
    stateful_step_count=40,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)
TestWorldMachine = WorldMachine.TestCase
