# 10^15 orders an hour
name: bad
layout:
  grid: |
    ##E##
    .....
    .....
fleet:
  robots: 2
demand:
  orders_per_hour: 1e15
  classes:
    - {name: A, cells: 2, orders: 0.6}
    - {name: B, cells: 0.5, orders: 0.4}
