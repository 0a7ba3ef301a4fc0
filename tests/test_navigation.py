"""ShortestPath navigator: descent on the distance field, head-on, give-way, patience."""

from __future__ import annotations

import numpy as np
import pytest

from policies.navigation.shortest_path import ShortestPath
from whsim.layout import Action, Layout
from whsim.world import NO_ORDER, World


def navigator(w: World, seed: int = 0, **kw) -> ShortestPath:
    nav = ShortestPath(**kw)
    nav.reset(w.view, np.random.default_rng(seed), None)  # type: ignore[arg-type]
    return nav


def drive(w: World, nav: ShortestPath, goals, ticks: int) -> int:
    """Step toward fixed goals; the number of ticks until all are there (or -1)."""
    goals = np.asarray(goals)
    for t in range(1, ticks + 1):
        w.step(nav.moves(w.view, goals), float(t))
        w.check_invariants()
        if np.array_equal(w.view.robot_cell, goals):
            return t
    return -1


def test_single_robot_descends_the_field_on_an_open_grid():
    lay = Layout(np.ones((4, 5), dtype=bool), [(0, 0)])
    for start in range(lay.n_cells):
        for goal in range(lay.n_cells):
            w = World(lay, [start])
            nav = navigator(w)
            d = lay.distance(start, goal)
            for _ in range(d):
                before = lay.distance(int(w.view.robot_cell[0]), goal)
                w.step(nav.moves(w.view, np.array([goal])), 1.0)
                assert lay.distance(int(w.view.robot_cell[0]), goal) == before - 1
            assert w.view.robot_cell[0] == goal
            assert nav.moves(w.view, np.array([goal])).tolist() == [Action.STAY]


def test_equal_moves_prefer_a_free_cell_then_action_order():
    lay = Layout.from_ascii("E.\n..")  # 0 1 / 2 3
    w = World(lay, [0])
    assert navigator(w).moves(w.view, np.array([3])).tolist() == [Action.DOWN]
    w = World(lay, [0, 2])  # robot 1 stands below: go right instead
    acts = navigator(w).moves(w.view, np.array([3, 2]))
    assert acts.tolist() == [Action.RIGHT, Action.STAY]
    w = World(lay, [0], human_cells=[2])
    assert navigator(w).moves(w.view, np.array([3])).tolist() == [Action.RIGHT]


def test_unreachable_goal_means_stay():
    lay = Layout.from_ascii("E.#.")
    w = World(lay, [1])
    assert navigator(w).moves(w.view, np.array([2])).tolist() == [Action.STAY]


def corridor_with_pocket(pocket: int, vertical: bool) -> Layout:
    """A 5-cell corridor, entrance at one end, one side pocket at ``pocket``."""
    top = ["#"] * 5
    top[pocket] = "."
    rows = ["".join(top), "E...."]
    if vertical:  # the same floor turned on its side: the pocket is LEFT of the corridor
        rows = ["".join(r[c] for r in rows) for c in range(5)]
    return Layout.from_ascii("\n".join(rows))


@pytest.mark.parametrize("pocket", [1, 2, 3])
@pytest.mark.parametrize("flip", [False, True])
@pytest.mark.parametrize("vertical", [False, True])
def test_head_on_in_a_corridor_with_a_side_pocket_resolves(pocket, flip, vertical):
    lay = corridor_with_pocket(pocket, vertical)
    ends = [(1, 0), (1, 4)] if not vertical else [(0, 1), (4, 1)]
    left, right = (lay.cell_at(*rc) for rc in ends)
    starts, goals = [left, right], [right, left]
    if flip:
        starts, goals = starts[::-1], goals[::-1]
    w = World(lay, starts)
    ticks = drive(w, navigator(w), goals, 30)
    # 4 moves each, plus backing up to the pocket when it lies behind the robot.
    assert 0 < ticks <= 12
    assert w.stalls.tolist() == [0, 0]
    if pocket == 2:
        # The robots meet beside the pocket: one ducks in (2 extra moves) and
        # nobody backs up along the corridor, whichever way the corridor runs.
        assert ticks == 6
        assert int(w.distance.sum()) == 4 + 4 + 2


def test_head_on_in_open_floor_costs_one_side_step():
    lay = Layout(np.ones((3, 6), dtype=bool), [(0, 0)])
    a, b = lay.cell_at(1, 0), lay.cell_at(1, 5)
    w = World(lay, [a, b])
    ticks = drive(w, navigator(w), [b, a], 20)
    assert 0 < ticks <= 7
    assert w.blocked_steps.sum() <= 1


def test_robot_on_an_entrance_with_room_waits_for_the_one_coming_in():
    # E . . .  robot 0 leaves the entrance for cell 3; robot 1 brings an order in.
    lay = Layout.from_ascii("E...")
    w = World(lay, [0, 1])
    w.add_order(1, 0, 0.0)
    w.assign(np.array([NO_ORDER, 0]))
    w.step(np.array([Action.STAY, Action.STAY]), 1.0)  # robot 1 picks up
    nav = navigator(w)
    goals = np.array([3, 0])
    acts = nav.moves(w.view, goals)
    assert acts.tolist() == [Action.STAY, Action.LEFT]
    out = w.step(acts, 2.0)
    assert out.dropped.tolist() == [False, True]
    assert drive(w, nav, [3, 0], 5) == 3


@pytest.mark.parametrize(
    "grid",
    [
        # The seed floor's dead-end entrance: one way in and out.
        "####E#####\n..........\n..........",
        # An entrance with two free neighbours.
        "E...\n....\n....",
    ],
)
def test_give_way_idle_robot_leaves_a_capacity_one_entrance(grid):
    lay = Layout.from_ascii(grid)
    entrance = int(lay.entrances[0])
    order_cell = lay.cell_at(2, 1 if grid.startswith("E") else 4)
    w = World(lay, [entrance, order_cell], entrance_capacity=1)
    w.add_order(order_cell, 0, 0.0)
    w.assign(np.array([NO_ORDER, 0]))
    nav = navigator(w)
    dropped_at = -1
    for t in range(1, 15):
        w.step(nav.moves(w.view, w.goals(idle_return=True)), float(t))
        w.check_invariants()
        assert w.view.occupancy[entrance] <= 1
        if w.fulfilled[1]:
            dropped_at = t
            break
    assert 0 < dropped_at <= 6
    assert w.view.robot_cell[1] == entrance
    assert w.view.robot_cell[0] != entrance
    assert w.fulfilled.tolist() == [0, 1]


def test_patience_side_step_also_for_a_lone_robot():
    # Robot at (1,1) heading for (1,3); a human stands at (1,2).
    lay = Layout(np.ones((3, 5), dtype=bool), [(0, 0)])
    human = lay.cell_at(1, 2)
    w = World(lay, [lay.cell_at(1, 1)], patience=3, human_cells=[human])
    nav = navigator(w)
    goal = np.array([lay.cell_at(1, 3)])
    for t in range(1, 4):  # blocked for `patience` steps straight into the human
        acts = nav.moves(w.view, goal)
        assert acts.tolist() == [Action.RIGHT]
        w.step(acts, float(t))
    assert w.view.blocked_streak.tolist() == [3] and w.stalls.tolist() == [1]
    side = nav.moves(w.view, goal)
    assert side.tolist()[0] in (Action.UP, Action.DOWN, Action.LEFT)
    out = w.step(side, 4.0)
    assert out.moved.tolist() == [True]
    w.move_humans(np.array([int(Action.UP)]))  # the human walks off
    assert w.view.human_cell.tolist() == [lay.cell_at(0, 2)]
    assert 0 < drive(w, nav, goal, 4) <= 3


def test_idle_robot_in_a_corridor_gives_way_into_a_roomy_entrance():
    # "E....": robot 0 idle at cell 2, robot 1 carries an order from cell 4 to
    # the entrance. The idle robot must step into the (unlimited) entrance
    # rather than shuttle back and forth with the loaded robot.
    w = World(Layout.from_ascii("E...."), [2, 4])
    oid, _ = w.add_order(4, 0, 0.0)
    w.assign(np.array([NO_ORDER, oid]))
    w.step(np.array([Action.STAY, Action.STAY]), 1.0)
    assert w.view.robot_load.tolist() == [NO_ORDER, oid]
    nav = navigator(w)
    for t in range(2, 30):
        w.step(nav.moves(w.view, w.goals()), float(t))
        w.check_invariants()
        if w.fulfilled[1]:
            break
    assert w.fulfilled.tolist() == [0, 1]
    assert t <= 8
