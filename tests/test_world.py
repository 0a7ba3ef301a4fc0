"""World rules as micro-scenarios on tiny floors (rware's test_head_collision_* style)."""

from __future__ import annotations

import numpy as np
import pytest

from whsim.layout import Action, Layout
from whsim.world import NO_ORDER, OrderStatus, World

S, U, D, L, R = Action.STAY, Action.UP, Action.DOWN, Action.LEFT, Action.RIGHT

ROW = "E...."  # cells 0..4, entrance at cell 0
BLOCK = """\
..
..
E.
"""  # cells 0 1 / 2 3 / 4(E) 5


def world(grid: str, starts: list[tuple[int, int]], **kw) -> World:
    lay = Layout.from_ascii(grid)
    return World(lay, [lay.cell_at(r, c) for r, c in starts], **kw)


def step(w: World, *moves: Action, time: float = 1.0):
    return w.step(np.array([int(m) for m in moves]), time)


def cells(w: World) -> list[int]:
    return w.view.robot_cell.tolist()


def test_single_robot_moves_and_counts():
    w = world(ROW, [(0, 1)])
    out = step(w, R)
    assert cells(w) == [2]
    assert out.moved.tolist() == [True] and out.blocked.tolist() == [False]
    assert w.distance.tolist() == [1]
    assert w.visits[0].tolist() == [0, 0, 1, 0, 0]
    assert w.idle_steps.tolist() == [1]  # no order: idle while moving
    w.check_invariants()


def test_head_on_swap_is_blocked():
    w = world(ROW, [(0, 1), (0, 2)])
    out = step(w, R, L)
    assert cells(w) == [1, 2]
    assert out.moved.tolist() == [False, False]
    assert out.blocked.tolist() == [True, True]
    assert w.blocked_steps.tolist() == [1, 1]
    assert w.distance.tolist() == [0, 0]


def test_head_on_through_an_entrance_is_blocked():
    # Robot 0 leaves the entrance while robot 1 comes in: still a swap.
    w = world(ROW, [(0, 0), (0, 1)])
    out = step(w, R, L)
    assert cells(w) == [0, 1]
    assert out.blocked.tolist() == [True, True]


def test_chain_follower_enters_cell_leader_leaves():
    w = world(ROW, [(0, 1), (0, 2), (0, 3)])
    out = step(w, R, R, R)
    assert cells(w) == [2, 3, 4]
    assert out.moved.all() and not out.blocked.any()
    w.check_invariants()


def test_chain_with_blocked_leader_blocks_everyone_behind():
    # The leader runs into the wall at the end of the row: nobody moves.
    w = world(ROW, [(0, 2), (0, 3), (0, 4)])
    out = step(w, R, R, R)
    assert cells(w) == [2, 3, 4]
    assert out.blocked.tolist() == [True, True, True]


def test_chain_behind_a_standing_robot_is_blocked():
    w = world(ROW, [(0, 1), (0, 2), (0, 3)])
    out = step(w, R, R, S)
    assert cells(w) == [1, 2, 3]
    assert out.blocked.tolist() == [True, True, False]


def test_rotating_cycle_of_four_moves():
    # 0 at (0,0) right, 1 at (0,1) down, 2 at (1,1) left, 3 at (1,0) up.
    w = world(BLOCK, [(0, 0), (0, 1), (1, 1), (1, 0)])
    out = step(w, R, D, L, U)
    assert cells(w) == [1, 3, 2, 0]
    assert out.moved.all()
    w.check_invariants()


def test_cycle_with_one_robot_standing_does_not_move():
    w = world(BLOCK, [(0, 0), (0, 1), (1, 1), (1, 0)])
    out = step(w, R, D, L, S)
    assert cells(w) == [0, 1, 3, 2]
    assert out.blocked.tolist() == [True, True, True, False]


@pytest.mark.parametrize(
    ("starts", "moves", "winner"),
    [
        ([(0, 0), (1, 1)], (R, U), 0),  # both want (0, 1): robot 0 wins
        ([(1, 1), (0, 0)], (U, R), 0),  # same cells, ids swapped: still robot 0
    ],
)
def test_two_robots_want_one_cell_lower_id_wins(starts, moves, winner):
    w = world(BLOCK, starts)
    start = cells(w)
    out = step(w, *moves)
    target = w.layout.cell_at(0, 1)
    loser = 1 - winner
    assert cells(w)[winner] == target
    assert cells(w)[loser] == start[loser]
    assert out.blocked.tolist() == [winner == 1, winner == 0]


def test_lost_contest_propagates_to_the_loser_follower():
    # 0 and 1 both want cell 1 of the row; 2 follows 1 and must wait too.
    lay = Layout.from_ascii("E..\n.#.\n")  # cells 0 1 2 / 3 4
    w = World(lay, [0, 2, 4])
    out = step(w, R, L, U)
    assert cells(w) == [1, 2, 4]
    assert out.blocked.tolist() == [False, True, True]


def test_robot_cannot_enter_a_human_cell_and_human_cannot_enter_a_robot_cell():
    w = world(ROW, [(0, 1)], human_cells=[2])
    out = step(w, R)
    assert cells(w) == [1]
    assert out.blocked.tolist() == [True]
    w.move_humans(np.array([int(L)]))  # into the robot: stays
    assert w.view.human_cell.tolist() == [2]
    w.move_humans(np.array([int(R)]))  # free cell: moves
    assert w.view.human_cell.tolist() == [3]
    assert w.view.human_at.tolist() == [False, False, False, True, False]
    out = step(w, R)  # the cell is free again
    assert cells(w) == [2]
    assert out.moved.tolist() == [True]
    w.check_invariants()


def test_humans_keep_off_walls_entrances_and_each_other():
    w = world(ROW, [(0, 4)], human_cells=[1, 2])
    w.move_humans(np.array([int(L), int(L)]))  # 0 -> entrance (refused), 1 -> human (refused)
    assert w.view.human_cell.tolist() == [1, 2]
    w.move_humans(np.array([int(U), int(R)]))  # wall (refused), free (moves)
    assert w.view.human_cell.tolist() == [1, 3]
    w.move_humans(np.array([int(R), int(R)]))  # 0 -> free (moves), 1 -> the robot (refused)
    assert w.view.human_cell.tolist() == [2, 3]


def test_humans_move_in_id_order():
    w = world(ROW, [(0, 0)], human_cells=[2, 3])
    # Human 0 wants 3, which human 1 leaves only after human 0's turn.
    w.move_humans(np.array([int(R), int(R)]))
    assert w.view.human_cell.tolist() == [2, 4]


def test_world_rejects_bad_humans():
    lay = Layout.from_ascii(ROW)
    with pytest.raises(ValueError, match="entrance or a robot"):
        World(lay, [1], human_cells=[0])
    with pytest.raises(ValueError, match="entrance or a robot"):
        World(lay, [1], human_cells=[1])
    with pytest.raises(ValueError, match="two humans"):
        World(lay, [1], human_cells=[2, 2])


def test_arrival_on_a_cell_with_a_waiting_order_is_lost():
    w = world(ROW, [(0, 0)])
    assert w.add_order(3, 0, 0.5) == (0, False)
    assert w.add_order(3, 1, 0.7) == (1, True)
    assert w.add_order(2, 0, 0.9) == (2, False)
    assert w.lost == 1
    assert w.n_orders == 3 and w.n_waiting == 2
    assert w.arrivals_by_cell.tolist() == [0, 0, 1, 2, 0]
    t = w.order_table()
    assert t["status"].tolist() == [OrderStatus.WAITING, OrderStatus.LOST, OrderStatus.WAITING]
    assert t["class"].tolist() == [0, 1, 0]
    assert t["arrival"].tolist() == [0.5, 0.7, 0.9]
    assert w.waiting_orders().tolist() == [0, 2]
    assert w.view.cell_order.tolist() == [NO_ORDER, NO_ORDER, 2, 0, NO_ORDER]
    w.check_invariants()


def test_arrival_under_a_standing_robot_is_picked_up_next_step_without_moving():
    w = world(ROW, [(0, 2)])
    oid, lost = w.add_order(2, 0, 3.2)
    assert not lost
    out = step(w, S, time=4.0)
    assert not out.picked.any()  # not assigned: it stays
    w.assign(np.array([oid]))
    out = step(w, S, time=5.0)
    assert out.picked.tolist() == [True] and out.moved.tolist() == [False]
    assert w.view.robot_load.tolist() == [oid]
    assert w.view.robot_order.tolist() == [NO_ORDER]
    assert w.view.cell_order[2] == NO_ORDER
    assert w.n_waiting == 0 and w.pickups.tolist() == [1]
    t = w.order_table()
    assert t["status"].tolist() == [OrderStatus.CARRIED]
    assert t["pickup"].tolist() == [5.0]
    assert t["robot"].tolist() == [0]
    w.check_invariants()


def test_an_order_can_arrive_again_once_its_cell_is_cleared():
    w = world(ROW, [(0, 2)])
    w.add_order(2, 0, 0.0)
    w.assign(np.array([0]))
    step(w, S)
    assert w.add_order(2, 0, 1.5) == (1, False)


def test_loaded_robot_passes_over_a_waiting_order_and_drops_off():
    w = world(ROW, [(0, 3)])
    a, _ = w.add_order(4, 0, 0.0)
    b, _ = w.add_order(2, 0, 0.0)
    w.assign(np.array([a]))
    out = step(w, R, time=1.0)
    assert out.picked.tolist() == [True]
    assert w.view.robot_load.tolist() == [a]
    step(w, L, time=2.0)
    out = step(w, L, time=3.0)  # onto b's cell while loaded
    assert cells(w) == [2] and not out.picked.any()
    # Assigning b as the next task (chaining) does not pick it up while loaded.
    w.assign(np.array([b]))
    out = step(w, S, time=4.0)
    assert not out.picked.any()
    assert w.view.robot_load.tolist() == [a] and w.n_waiting == 1
    step(w, L, time=5.0)
    out = step(w, L, time=6.0)  # entrance: drop-off
    assert out.dropped.tolist() == [True]
    assert w.fulfilled.tolist() == [1]
    assert w.view.robot_load.tolist() == [NO_ORDER]
    assert w.view.robot_order.tolist() == [b]  # the chained task survives the drop-off
    t = w.order_table()
    assert t["status"].tolist() == [OrderStatus.FULFILLED, OrderStatus.WAITING]
    assert t["dropoff"][0] == 6.0
    step(w, R, time=7.0)
    out = step(w, R, time=8.0)
    assert out.picked.tolist() == [True]
    assert w.view.robot_load.tolist() == [b]
    assert w.distance.tolist() == [7]
    w.check_invariants()


def test_idle_steps_count_only_robots_without_load_or_order():
    w = world(ROW, [(0, 0), (0, 4)])
    w.add_order(2, 0, 0.0)
    w.assign(np.array([NO_ORDER, 0]))
    step(w, S, L)  # robot 1 reaches cell 3
    step(w, S, L)  # robot 1 picks up at cell 2
    step(w, S, L)  # loaded
    assert w.idle_steps.tolist() == [3, 0]


def test_entrance_capacity_one_admits_one_robot():
    w = world(ROW, [(0, 0), (0, 1)], entrance_capacity=1)
    out = step(w, S, L)
    assert cells(w) == [0, 1] and out.blocked.tolist() == [False, True]
    # Two robots heading into an empty capacity-1 entrance: the lower id goes.
    w = world("E.\n..", [(0, 1), (1, 0)], entrance_capacity=1)
    step(w, L, U)
    assert cells(w) == [0, 2]


def test_entrance_capacity_two_admits_two_robots():
    w = world(ROW, [(0, 0), (0, 1)], entrance_capacity=2)
    out = step(w, S, L)
    assert cells(w) == [0, 0] and out.moved.tolist() == [False, True]
    w.check_invariants()
    # A third one does not fit.
    w = world("E.\n..", [(0, 0), (0, 1), (1, 0)], entrance_capacity=2)
    out = step(w, S, L, U)
    assert cells(w) == [0, 0, 2]
    assert out.blocked.tolist() == [False, False, True]


def test_unlimited_entrance_holds_the_whole_fleet():
    w = world("E.\n..", [(0, 1), (1, 0), (1, 1)])
    step(w, L, U, U)
    step(w, S, S, L)
    assert cells(w) == [0, 0, 0]
    w.check_invariants()


def test_chain_into_a_full_entrance_while_its_robot_leaves():
    # Capacity 1: robot 0 leaves the entrance as robot 1 comes in from below.
    w = world("E.\n..", [(0, 0), (1, 0)], entrance_capacity=1)
    out = step(w, R, U)
    assert cells(w) == [1, 0] and out.moved.all()
    w.check_invariants()


def test_start_cells_respect_capacity():
    lay = Layout.from_ascii(ROW)
    with pytest.raises(ValueError, match="holds 1"):
        World(lay, [0, 0], entrance_capacity=1)
    with pytest.raises(ValueError, match="holds 1"):
        World(lay, [2, 2])
    with pytest.raises(ValueError, match="at least one robot"):
        World(lay, [])
    with pytest.raises(ValueError, match="cell ids"):
        World(lay, [5])
    assert World(lay, [0, 0]).view.occupancy.tolist() == [2, 0, 0, 0, 0]


def test_wall_moves_count_as_blocked():
    w = world(ROW, [(0, 0), (0, 4)])
    out = step(w, U, R)
    assert cells(w) == [0, 4]
    assert out.blocked.tolist() == [True, True] and not out.moved.any()
    assert w.blocked_steps.tolist() == [1, 1]
    out = step(w, D, S)
    assert out.blocked.tolist() == [True, False]
    assert w.blocked_steps.tolist() == [2, 1]


def test_stall_counted_when_blocked_streak_reaches_patience():
    w = world(ROW, [(0, 4)], patience=3)
    stalled = [bool(step(w, R).stalled[0]) for _ in range(5)]
    assert stalled == [False, False, True, False, False]
    assert w.stalls.tolist() == [1]
    assert w.view.blocked_streak.tolist() == [5]
    step(w, S)  # waiting on purpose is not being blocked
    assert w.view.blocked_streak.tolist() == [0]
    stalled = [bool(step(w, R).stalled[0]) for _ in range(3)]
    assert stalled == [False, False, True]
    assert w.stalls.tolist() == [2] and w.blocked_steps.tolist() == [8]
    w.skip_idle(4)
    assert w.view.blocked_streak.tolist() == [0]
    assert w.idle_steps.tolist() == [9 + 4]


def test_assign_rejects_an_order_given_to_two_robots():
    w = world(ROW, [(0, 0), (0, 1)])
    w.add_order(3, 0, 0.0)
    with pytest.raises(ValueError, match="only one robot"):
        w.assign(np.array([0, 0]))
    assert w.view.robot_order.tolist() == [NO_ORDER, NO_ORDER]


def test_assign_rejects_non_waiting_and_unknown_orders():
    w = world(ROW, [(0, 3), (0, 1)])
    w.add_order(3, 0, 0.0)
    w.add_order(3, 0, 0.1)  # lost
    with pytest.raises(ValueError, match="only waiting"):
        w.assign(np.array([1, NO_ORDER]))
    w.assign(np.array([0, NO_ORDER]))
    step(w, S, S)  # robot 0 carries order 0 now
    with pytest.raises(ValueError, match="only waiting"):
        w.assign(np.array([NO_ORDER, 0]))
    with pytest.raises(ValueError, match="unknown orders"):
        w.assign(np.array([NO_ORDER, 7]))
    with pytest.raises(ValueError, match="one entry per robot"):
        w.assign(np.array([NO_ORDER]))


def test_reassignment_moves_an_order_to_another_robot():
    w = world(ROW, [(0, 0), (0, 4)])
    w.add_order(2, 0, 0.0)
    w.assign(np.array([0, NO_ORDER]))
    w.assign(np.array([NO_ORDER, 0]))
    assert w.view.robot_order.tolist() == [NO_ORDER, 0]
    w.check_invariants()


def test_goals_and_has_work():
    w = world(ROW, [(0, 2), (0, 3)], entrance_capacity=1)
    assert w.goals().tolist() == [2, 3]
    assert w.goals(idle_return=True).tolist() == [0, 0]  # the entrance has room
    assert not w.has_work() and w.has_work(idle_return=True)
    w.add_order(4, 0, 0.0)
    assert w.has_work()
    w.assign(np.array([NO_ORDER, 0]))
    assert w.goals().tolist() == [2, 4]
    step(w, L, R)
    assert w.view.robot_load.tolist() == [NO_ORDER, 0]
    assert w.goals().tolist() == [1, 0]  # idle stays; loaded heads for the entrance
    # Parking never takes the drop-off slot a loaded robot is heading for.
    assert w.goals(idle_return=True).tolist() == [1, 0]
    w2 = world(ROW, [(0, 0), (0, 3)], entrance_capacity=1)
    assert w2.goals(idle_return=True).tolist() == [0, 3]  # full entrance: stay put
    assert not w2.has_work(idle_return=True)


def test_idle_robot_on_a_needed_entrance_is_sent_off_it():
    # E . / . .  : robot 0 idles on the capacity-1 entrance, robot 1 brings an order.
    w = world("E.\n..", [(0, 0), (1, 1)], entrance_capacity=1)
    w.add_order(3, 0, 0.0)
    w.assign(np.array([NO_ORDER, 0]))
    step(w, S, S)
    assert w.view.robot_load.tolist() == [NO_ORDER, 0]
    assert w.goals().tolist() == [2, 0]  # first free neighbour in action order (DOWN)
    assert w.goals(idle_return=True).tolist() == [2, 0]


def test_world_view_is_read_only_and_live():
    w = world(ROW, [(0, 1)], human_cells=[3])
    v = w.view
    names = [
        "robot_cell",
        "robot_load",
        "robot_order",
        "blocked_streak",
        "human_cell",
        "human_at",
        "occupancy",
        "cell_capacity",
        "cell_order",
        "order_cell",
        "order_class",
        "order_arrival",
    ]
    for name in names:
        arr = getattr(v, name)
        with pytest.raises(ValueError, match="read-only"):
            arr[0] = arr[0]
    step(w, R)
    assert v.robot_cell.tolist() == [2]
    assert v.occupancy.tolist() == [0, 0, 1, 0, 0]
    w.add_order(4, 0, 0.0)
    assert v.n_waiting == 1 and v.n_orders == 1
    assert v.waiting_orders().tolist() == [0]
    assert v.cell_order[4] == 0 and v.order_cell[0] == 4


def test_world_view_stays_current_when_the_order_arrays_grow():
    lay = Layout.from_ascii("E" + "." * 39)
    w = World(lay, [0], expected_orders=16)
    v = w.view
    for i in range(20):
        w.add_order(i + 1, i % 3, float(i))
    assert w.view is v
    assert v.n_orders == 20
    assert v.order_cell[:20].tolist() == list(range(1, 21))
    assert v.order_class[19] == 19 % 3 and v.order_arrival[19] == 19.0
    with pytest.raises(ValueError, match="read-only"):
        v.order_cell[0] = 0
    w.assign(np.array([19]))
    assert w.goals().tolist() == [20]
