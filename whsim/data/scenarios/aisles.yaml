# aisles: a small warehouse with shelf rows, several entrances and people.
#
# Three bands of shelf blocks (`#`, 8 cells wide and 2 deep) with two-lane
# aisles between them and two-lane cross aisles, so robots can pass each
# other; orders arrive only at the free cells beside a shelf. Three entrances
# sit on the bottom lane. Two humans walk at random: moving obstacles the
# robots must wait for or side-step (fleet.patience).
#
# Why two lanes: with one-lane aisles the shortest-path navigator gridlocks
# under load (robots meeting head-on in a corridor with queues behind them
# have no cell to step into). warehouse-10-20.yaml keeps the Moving AI map's
# one-lane aisles at a load it still clears.
#
# A day: orders arrive at shelf-side cells; a robot is dispatched to an order,
# picks it up, carries it to an entrance and drops it off. Reports count, per
# robot and day, the distance travelled and the orders fulfilled.

schema_version: 1
name: aisles
description: >-
  A 14 x 32 floor with nine shelf blocks between two-lane aisles, three
  entrances, eight robots and two people; 600 orders an hour.
seed: 7
horizon: 64800             # steps per day: 18 h at one step per second
days: 3
step_seconds: 1.0

layout:
  # '.' free (aisle), '#' shelf, 'E' entrance. Row 0 is the top row.
  grid: |
    ................................
    ................................
    ..########..########..########..
    ..########..########..########..
    ................................
    ................................
    ..########..########..########..
    ..########..########..########..
    ................................
    ................................
    ..########..########..########..
    ..########..########..########..
    ................................
    .....E..........E..........E....

fleet:
  robots: 8
  capacity: 1
  # start: omitted         # robots start on the entrances, round-robin
  idle: return             # an idle robot heads back to its nearest entrance
  entrance_capacity: null  # no limit
  patience: 10             # steps blocked in a row before a robot side-steps (a stall)

demand:
  orders_per_hour: 900
  cells_from: shelf-adjacent   # only free cells beside a shelf receive orders
  reshuffle: daily
  classes:                 # shares of the shelf-side cells (largest-remainder rounding)
    - {name: A, cells: 0.10, orders: 0.50}
    - {name: B, cells: 0.30, orders: 0.30}
    - {name: C, cells: 0.60, orders: 0.20}

humans:
  count: 2
  motion: random-walk      # the only motion model so far
  # start: omitted         # drawn at random among free, non-entrance cells

dispatch:
  policy: asnas-swap
navigation:
  policy: shortest-path
