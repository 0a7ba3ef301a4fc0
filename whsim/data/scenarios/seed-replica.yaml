# seed-replica: the setting of seed 000 ("Reinforcement Learning for Automated
# Robotic Fleets in a Warehouse"), replicated.
#
# From the seed: the grid size (50 storage cells and one entrance), two robots
# of capacity one, an 18-hour day of 64,800 one-second steps, and three demand
# classes holding 5% / 25% / 70% of the cells (3 / 12 / 35 of 50).
# This replica's own choices, made to calibrate an independent reference
# prototype: where the entrance sits, the order rate and the classes' order
# shares, and the tie rules of the world and the policies.
#
# A day: orders arrive at storage cells (an order arriving on a cell that
# already holds one is lost); a robot is dispatched to an order, picks it up,
# carries it to an entrance and drops it off. Reports count, per robot and day,
# the distance travelled and the orders fulfilled. The day ends at `horizon`.

schema_version: 1          # version of this file format
name: seed-replica         # a shipped scenario's file name is its name
description: >-
  Seed 000's warehouse: 50 storage cells, one entrance, two robots, three
  demand classes (5% / 25% / 70% of the cells), five 18-hour days.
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
