# breakdowns: aisles with robots that fail, moves that are delayed, and
# handling times at the shelf and the entrance (issue 16).
#
# The floor, fleet and demand are those of aisles.yaml. A failed robot stands
# where it is (blocking its cell), keeps what it carries and is unavailable to
# the dispatcher until repaired; a delayed move fails silently for one step;
# a robot stands on the order's cell for its pick steps after picking it up
# and on the entrance for its drop steps before the order counts as fulfilled.
# Failures, delays and handling times are drawn from their own streams of the
# day seed (common random numbers), so a comparison of dispatchers is paired.
#
schema_version: 1
name: breakdowns
description: >-
  aisles with robot breakdowns (mean 4 h between failures, 10 min to repair),
  1% of moves delayed, and pick and drop handling times.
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

# Operations (whsim.operations): each feature draws from its own stream of the
# day seed, so every policy sees the same breakdowns, delays and handling times.
failures:
  mtbf_steps: 14400          # mean steps between two failures of one robot (4 h)
  mttr_steps: 600            # mean steps a repair takes (10 min)
delays:
  probability: 0.01          # a move silently fails this step (League of Robot Runners)
handling:
  pick_steps: {dist: lognormal, mean: 4, sigma: 0.5}   # steps on the order's cell
  drop_steps: {dist: uniform, low: 1, high: 3}         # steps on the entrance
