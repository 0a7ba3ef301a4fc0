# seed-replica-congested: seed 000's warehouse under pressure.
#
# The grid, fleet size, horizon and class cells of seed-replica.yaml, with a
# tighter setting: the entrance holds one robot at a time, idle robots go back
# to the entrance (so they queue there), orders come faster and almost all of
# them hit the 3 cells of class A. The dispatcher chains orders and the
# navigator does not make idle robots give way. This is the replica's stress
# test, not a setting from the seed.
#
# A day: orders arrive at storage cells; a robot is dispatched to an order,
# picks it up, carries it to an entrance and drops it off. Reports count, per
# robot and day, the distance travelled and the orders fulfilled.

schema_version: 1
name: seed-replica-congested
description: >-
  Seed 000's warehouse with a one-robot entrance, robots returning when idle,
  and 3,200 orders a day, 95% of them on the 3 cells of class A.
seed: 2019
horizon: 64800             # steps per day: 18 h at one step per second
days: 5
step_seconds: 1.0

layout:
  # '.' free, '#' wall, 'E' entrance [0, 4] (start and drop-off).
  grid: |
    ####E#####
    ..........
    ..........
    ..........
    ..........
    ..........

fleet:
  robots: 2
  capacity: 1              # one order at a time (the only choice)
  # start: omitted         # both robots start on the entrance
  idle: return             # an idle robot heads back to its nearest entrance
  entrance_capacity: 1     # the entrance holds one robot at a time
  patience: 10             # steps blocked in a row before a robot side-steps (a stall)

demand:
  orders_per_hour: 177.78  # 3,200 orders a day over 18 hours
  cells_from: all
  reshuffle: daily         # the classes' cells are drawn anew each morning
  classes:
    - {name: A, cells: 3, orders: 0.95}
    - {name: B, cells: 12, orders: 0.03}
    - {name: C, cells: 35, orders: 0.02}

humans:
  count: 0

dispatch:
  policy: asnas-swap
  params:
    chaining: true         # the dispatcher's chaining option (see `whsim policies`)
navigation:
  policy: shortest-path
  params:
    # Robots wait in line instead of idle robots stepping aside: blocked robots
    # stall (and side-step after `patience`), which is where the swap pays off.
    # With give_way: true the stalls, and most of the swap's gain, disappear.
    give_way: false
