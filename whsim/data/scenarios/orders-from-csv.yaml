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
#   * 06:00-22:00: a Poisson stream of about 36 orders an hour with a morning
#     peak (about 60/h at 10:00) and an afternoon one (about 54/h at 15:00),
#     times 1.0 / 1.1 / 0.9 on the three days;
#   * 22:00-24:00: a trickle of late orders (3/h); they fall past the
#     22-hour horizon, so they are dropped and counted
#     (summary column orders_dropped_past_horizon);
#   * class A: 3 bins with 60% of the orders, B: 8 bins with 25%, C: the
#     other 21 bins with 15% (seed 000's scheme: few cells get most orders).
#
# A day's timestamps count from midnight, so a horizon of 79,200 steps (22 h
# at one step per second) ends with the shift. `whsim fit-demand` fits the
# rate and class section of a drawn scenario to this file.

schema_version: 1
name: orders-from-csv
description: >-
  Three days of a (generated) site's order history on a 9 x 14 floor with
  twelve shelf blocks, 32 named bins, two entrances and four robots.
seed: 11                   # only the humans and the policies draw: the orders are the file's
horizon: 79200             # steps per day: 22 h from midnight at one step per second
days: 1                    # the file holds 3 days; run them with --days 3
step_seconds: 1.0

layout:
  # '.' free (aisle), '#' shelf, 'E' entrance. Row 0 is the top row.
  grid: |
    ######EE######
    ..............
    .##.##.##.##..
    ..............
    .##.##.##.##..
    ..............
    .##.##.##.##..
    ..............
    ..............
  # The site's bin names: the order file's `location` column names these cells.
  locations: {
    A01: [1, 1], A02: [1, 2], A03: [1, 4], A04: [1, 5],
    A05: [1, 7], A06: [1, 8], A07: [1, 10], A08: [1, 11],
    B01: [3, 1], B02: [3, 2], B03: [3, 4], B04: [3, 5],
    B05: [3, 7], B06: [3, 8], B07: [3, 10], B08: [3, 11],
    C01: [5, 1], C02: [5, 2], C03: [5, 4], C04: [5, 5],
    C05: [5, 7], C06: [5, 8], C07: [5, 10], C08: [5, 11],
    D01: [7, 1], D02: [7, 2], D03: [7, 4], D04: [7, 5],
    D05: [7, 7], D06: [7, 8], D07: [7, 10], D08: [7, 11]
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
