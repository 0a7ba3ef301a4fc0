# warehouse-10-20: the Moving AI benchmark map warehouse-10-20-10-2-1 at scale.
#
# A 63 x 161 map (`T` blocked, `.` free): a block of 10 x 20 shelf rows, each
# shelf 10 cells long and 2 deep, with open work areas 25 columns wide on the
# left and right. Ten entrances (workstations) sit on the free columns just
# inside the frame: five on column 1 and five on column 159. Fifty robots serve
# orders that arrive at the cells beside the shelves. The aisles between
# shelves are one lane wide, so the fleet moves with the pibt navigator
# (Priority Inheritance with Backtracking), which keeps it moving where the
# shortest-path navigator gridlocks: at 1,200 orders an hour (24 per robot)
# pibt fulfils 93% of the order bound over 3 h with no robot frozen, while
# shortest-path freezes 21 robots and fulfils 75% (README, traffic table).
# Lost arrivals (an order on a cell that still holds one) cap the rest.
#
# A day: orders arrive at shelf-side cells; a robot is dispatched to an order,
# picks it up, carries it to an entrance and drops it off. Reports count, per
# robot and day, the distance travelled and the orders fulfilled.

schema_version: 1
name: warehouse-10-20
description: >-
  Moving AI's warehouse-10-20-10-2-1 (63 x 161) with ten side entrances,
  fifty robots on the pibt navigator and 1,200 orders an hour.
seed: 11
horizon: 64800             # steps per day: 18 h at one step per second
days: 1
step_seconds: 1.0

layout:
  map: warehouse-10-20-10-2-1.map   # a shipped map (or a path relative to this file)
  entrances:                        # [row, col]; the map has no entrance symbol
    - [7, 1]
    - [19, 1]
    - [31, 1]
    - [43, 1]
    - [55, 1]
    - [7, 159]
    - [19, 159]
    - [31, 159]
    - [43, 159]
    - [55, 159]

fleet:
  robots: 50
  capacity: 1
  # start: omitted         # robots start on the entrances, round-robin
  idle: stay
  entrance_capacity: null  # no limit
  patience: 10             # waits in a row that count as a stall (pibt never side-steps)

demand:
  orders_per_hour: 1200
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
