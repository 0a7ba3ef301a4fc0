# orders-from-csv: a site's own order history, replayed day by day.
#
# The orders are not drawn: `demand.source` names an order file beside this
# scenario (see whsim/orders.py for its columns), and file day k is simulated
# day k. Every policy run on a day sees exactly the file's orders, so
# comparisons are paired by construction.
#
# The file, orders-from-csv.csv, is GENERATED, not customer data: it was
# written by `python scripts/make_orders_csv.py` (seeded; rerunning it gives
# the same bytes). It holds three days (2026-03-02 to 2026-03-04) of orders
# with ISO timestamps, each at a named bin of `layout.locations` and of a
# class A / B / C:
#   * 06:00-22:00: a Poisson stream of about 100 orders an hour with a
#     morning peak (about 170/h at 10:00) and an afternoon one (about 155/h
#     at 15:00), times 1.0 / 1.1 / 0.9 on the three days;
#   * 22:00-24:00: a trickle of late orders (3/h); they fall past the
#     22-hour horizon, so they are dropped and counted
#     (summary column orders_dropped_past_horizon);
#   * class A: 4 bins with 60% of the orders, B: 12 bins with 25%, C: the
#     other 48 bins with 15% (seed 000's scheme: few cells get most orders).
#
# A step is 2 seconds (a robot crosses a 1 m cell at 0.5 m/s), and a day's
# timestamps count from midnight, so a horizon of 39,600 steps (22 h) ends
# with the shift. `whsim fit-demand` fits the
# rate and class section of a drawn scenario to this file.

schema_version: 1
name: orders-from-csv
description: >-
  Three days of a (generated) site's order history on a 15 x 26 floor with
  48 shelf blocks, 64 named bins, two entrances and four robots.
seed: 11                   # only the humans and the policies draw: the orders are the file's
horizon: 39600             # steps per day: 22 h from midnight at 2 s a step
days: 1                    # the file holds 3 days; run them with --days 3
step_seconds: 2.0          # a robot moves one cell in 2 s

layout:
  # '.' free (aisle), '#' shelf, 'E' entrance. Row 0 is the top row.
  grid: |
    ############EE############
    ..........................
    .##.##.##.##.##.##.##.##..
    ..........................
    .##.##.##.##.##.##.##.##..
    ..........................
    .##.##.##.##.##.##.##.##..
    ..........................
    .##.##.##.##.##.##.##.##..
    ..........................
    .##.##.##.##.##.##.##.##..
    ..........................
    .##.##.##.##.##.##.##.##..
    ..........................
    ..........................
  # The site's bin names: the order file's `location` column names these cells.
  locations: {
    A01: [1, 1], A02: [1, 2], A03: [1, 4], A04: [1, 5],
    A05: [1, 7], A06: [1, 8], A07: [1, 10], A08: [1, 11],
    A09: [1, 13], A10: [1, 14], A11: [1, 16], A12: [1, 17],
    A13: [1, 19], A14: [1, 20], A15: [1, 22], A16: [1, 23],
    B01: [5, 1], B02: [5, 2], B03: [5, 4], B04: [5, 5],
    B05: [5, 7], B06: [5, 8], B07: [5, 10], B08: [5, 11],
    B09: [5, 13], B10: [5, 14], B11: [5, 16], B12: [5, 17],
    B13: [5, 19], B14: [5, 20], B15: [5, 22], B16: [5, 23],
    C01: [9, 1], C02: [9, 2], C03: [9, 4], C04: [9, 5],
    C05: [9, 7], C06: [9, 8], C07: [9, 10], C08: [9, 11],
    C09: [9, 13], C10: [9, 14], C11: [9, 16], C12: [9, 17],
    C13: [9, 19], C14: [9, 20], C15: [9, 22], C16: [9, 23],
    D01: [13, 1], D02: [13, 2], D03: [13, 4], D04: [13, 5],
    D05: [13, 7], D06: [13, 8], D07: [13, 10], D08: [13, 11],
    D09: [13, 13], D10: [13, 14], D11: [13, 16], D12: [13, 17],
    D13: [13, 19], D14: [13, 20], D15: [13, 22], D16: [13, 23]
  }

fleet:
  robots: 4
  capacity: 1
  idle: return             # an idle robot heads back to its nearest entrance
  entrance_capacity: null
  patience: 10

demand:
  source: orders-from-csv.csv   # relative to this file; columns: order_id, time, location, class

humans:
  count: 0

dispatch:
  policy: asnas-swap
navigation:
  policy: pibt             # the default for new floors: one-lane aisles
