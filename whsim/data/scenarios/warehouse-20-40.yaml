# warehouse-20-40: the Moving AI benchmark map warehouse-20-40-10-2-1 with 500 robots.
#
# A 123 x 321 map (`T` blocked, `.` free; from Kei18/lacam3, see
# whsim/data/maps/README.md): a block of 20 x 40 shelf rows, each shelf 10
# cells long and 2 deep, with one-lane aisles between them and open work areas
# 50 columns wide on the left and right. Twenty entrances (workstations) sit on
# the border: ten on column 1 and ten on column 319, every 12 rows. Orders
# arrive at the free cells beside a shelf.
#
# Traffic: 500 robots in one-lane aisles need a planner with a guarantee; the
# pibt navigator (Priority Inheritance with Backtracking) plans the whole fleet
# every tick. The rate is what pibt sustains here with asnas-swap: at 8,000
# orders an hour (16 per robot) the backlog stays under the fleet size (2 h:
# 12,440 fulfilled of 15,880 arrivals, 80% of the order bound, no robot
# frozen); most of the rest are lost on class-A cells that still hold an order
# when the next one arrives. At 12,000 an hour the fleet fulfils about 7,900 an
# hour and the backlog grows.
#
# A day: orders arrive at shelf-side cells; a robot is dispatched to an order,
# picks it up, carries it to an entrance and drops it off. Reports count, per
# robot and day, the distance travelled and the orders fulfilled.

schema_version: 1
name: warehouse-20-40
description: >-
  Moving AI's warehouse-20-40-10-2-1 (123 x 321) with twenty border entrances,
  500 robots on the pibt navigator and 8,000 orders an hour.
seed: 13
horizon: 64800             # steps per day: 18 h at one step per second
days: 1
step_seconds: 1.0

layout:
  map: warehouse-20-40-10-2-1.map   # a shipped map (or a path relative to this file)
  entrances:                        # [row, col] on the border columns 1 and 319
    - [7, 1]
    - [19, 1]
    - [31, 1]
    - [43, 1]
    - [55, 1]
    - [67, 1]
    - [79, 1]
    - [91, 1]
    - [103, 1]
    - [115, 1]
    - [7, 319]
    - [19, 319]
    - [31, 319]
    - [43, 319]
    - [55, 319]
    - [67, 319]
    - [79, 319]
    - [91, 319]
    - [103, 319]
    - [115, 319]

fleet:
  robots: 500
  capacity: 1
  # start: omitted         # robots start on the entrances, round-robin
  idle: stay
  entrance_capacity: null  # no limit
  patience: 10             # waits in a row that count as a stall (pibt never side-steps)

demand:
  orders_per_hour: 8000
  cells_from: shelf-adjacent   # only free cells beside a shelf receive orders
  reshuffle: daily
  classes:                 # the seed's class shares, over the shelf-side cells
    - {name: A, cells: 0.05, orders: 0.70}
    - {name: B, cells: 0.25, orders: 0.18}
    - {name: C, cells: 0.70, orders: 0.12}

humans:
  count: 0

dispatch:
  policy: asnas-swap
navigation:
  policy: pibt
