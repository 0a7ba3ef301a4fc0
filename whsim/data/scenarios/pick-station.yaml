# pick-station: seed-replica with a robot-arm pick station at the entrance.
#
# The warehouse tie-in of seed 002 (REINFORCE vs DQN on a KUKA KR16): when a
# loaded robot reaches the entrance, the arm picks its item, and the robot
# dwells there until it is done. Each order's handling time is the number of
# actions the learned arm policy (the shipped project-4 DQN) needs to reach a
# goal drawn from the seed's workspace W (70, the episode cap, when it misses),
# times `seconds_per_action`. Handling times are drawn before the day from
# their own stream, so every policy sees the same ones. Needs torch
# (`pip install whsim[learn]`).
#
# Everything else is seed-replica.yaml.

schema_version: 1          # version of this file format
name: pick-station         # a shipped scenario's file name is its name
description: >-
  Seed 000's warehouse with a robot-arm pick station at the entrance: the
  learned KUKA policy (seed 002) sets each order's handling time.
seed: 2019                 # root of every random stream; day k uses child k
horizon: 64800             # steps per day: 18 h at one step per second
days: 5
step_seconds: 1.0

layout:
  # '.' free (a storage cell or aisle), '#' wall, 'E' entrance (start and drop-off).
  # Rows count from 0 at the top, columns from 0 at the left: the entrance is [0, 4].
  grid: |
    ####E#####
    ..........
    ..........
    ..........
    ..........
    ..........

fleet:
  robots: 2
  capacity: 1              # one order at a time, as in the seed (the only choice)
  # start: omitted         # both robots start on the entrance
  idle: stay               # an idle robot waits where it is ('return': to its entrance)
  entrance_capacity: null  # no limit: the entrance holds both robots
  patience: 10             # steps blocked in a row before a robot side-steps (a stall)

demand:
  orders_per_hour: 167     # about 3,000 orders a day
  cells_from: all          # every free cell but the entrance can receive orders
  reshuffle: daily         # the classes' cells are drawn anew each morning
  classes:                 # cells: exact count (int), share (float) or [[row, col], ...]
    - {name: A, cells: 3, orders: 0.70}    # 5% of the cells, most orders
    - {name: B, cells: 12, orders: 0.18}   # 25% of the cells, medium orders
    - {name: C, cells: 35, orders: 0.12}   # 70% of the cells, fewest orders

humans:
  count: 0                 # no people on this floor

dispatch:
  policy: asnas-swap       # the seed's assignment with swaps; chaining not set
navigation:
  policy: shortest-path    # BFS moves over the static layout

pick_station:
  entrances: all           # every entrance has an arm (here the one at [0, 4])
  seconds_per_action: 0.5  # one 1-degree step of joints A1-A5 (chosen)
  model: default           # the shipped project-4 DQN (whsim/data/arm/arm_p4_dqn.pt)
  samples: 200             # goal draws the policy is rolled out on, once per run
