# charging: aisles with batteries and chargers (issue 16).
#
# The floor, fleet and demand are those of aisles.yaml, with three chargers
# ('C', one robot each): two on the bottom lane beside the entrances and one
# in the top aisle. A robot below 20% charge takes no new order, delivers what
# it carries, heads for the nearest free charger and works again at 90%; the
# dispatcher sees it as unavailable meanwhile. Battery use and charging speed
# are sized so that about 15% of robot time goes to charging (see the README's
# "Operations" section for the measured share). The day-start charges are
# drawn from their own stream of the day seed.
#
schema_version: 1
name: charging
description: >-
  aisles with batteries and three chargers: robots leave work to charge below
  20% and return at 90%, about 15% of robot time.
seed: 7
horizon: 64800             # steps per day: 18 h at one step per second
days: 3
step_seconds: 1.0

layout:
  # '.' free (aisle), '#' shelf, 'E' entrance, 'C' charger. Row 0 is the top row.
  grid: |
    ................................
    ...............C................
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
    C....E..........E..........E...C

fleet:
  robots: 8
  capacity: 1
  # start: omitted         # robots start on the entrances, round-robin
  idle: return             # an idle robot heads back to its nearest entrance
  entrance_capacity: null  # no limit
  patience: 10             # steps blocked in a row before a robot side-steps (a stall)
  battery:                 # units: percent of a full battery
    capacity: 100
    per_step: 0.002        # drawn every step, moving or not (not while charging)
    per_move: 0.004        # drawn per move on top
    charge_per_step: 0.03  # a charger adds this each step: 20% -> 90% in about 39 min
    recharge_below: 0.2    # under 20% a robot delivers what it carries, then charges
    resume_above: 0.9      # and works again at 90%
    rescue_steps: 900      # a robot that runs empty stands 15 min until rescued
    start: spread          # day-start charges drawn between 20% and full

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
