# cells: true
name: bad
layout:
  grid: |
    ##E##
    .....
    .....
fleet:
  robots: 2
demand:
  orders_per_hour: 10
  classes:
    - {name: A, cells: true, orders: 0.6}
    - {name: B, cells: 0.5, orders: 0.4}
