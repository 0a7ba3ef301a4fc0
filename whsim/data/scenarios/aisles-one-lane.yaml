# aisles-one-lane: the aisles floor with one-lane aisles everywhere.
#
# Three bands of shelf blocks (`#`, 8 cells wide and 2 deep) with one-lane
# aisles between them and one-lane cross aisles: two robots cannot pass each
# other anywhere except where aisles cross. Orders arrive only at the free
# cells beside a shelf. Three entrances sit on the bottom lane. Two humans
# walk at random: moving obstacles the robots must wait for.
#
# Why this floor: it is where the shortest-path navigator gridlocks (robots
# meeting head-on in an aisle with queues behind them have no cell to step
# into) and where the pibt navigator, which plans the whole fleet each tick
# and pushes robots out of each other's way, keeps moving. The rate is what
# pibt sustains here (see the README's traffic table).
#
# A day: orders arrive at shelf-side cells; a robot is dispatched to an order,
# picks it up, carries it to an entrance and drops it off. Reports count, per
# robot and day, the distance travelled and the orders fulfilled.

schema_version: 1
name: aisles-one-lane
description: >-
  An 11 x 28 floor with nine shelf blocks between one-lane aisles, three
  entrances, twenty robots and two people; 1,200 orders an hour.
seed: 17
horizon: 64800             # steps per day: 18 h at one step per second
days: 1
step_seconds: 1.0

layout:
  # '.' free (aisle), '#' shelf, 'E' entrance. Row 0 is the top row.
  grid: |
    ............................
    .########.########.########.
    .########.########.########.
    ............................
    .########.########.########.
    .########.########.########.
    ............................
    .########.########.########.
    .########.########.########.
    ............................
    ....E.........E.........E...

fleet:
  robots: 20
  capacity: 1
  # start: omitted         # robots start on the entrances, round-robin
  idle: return             # an idle robot heads back to its nearest entrance
  entrance_capacity: 3     # an entrance holds three robots
  patience: 10             # waits in a row that count as a stall

demand:
  orders_per_hour: 1200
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
  policy: pibt
