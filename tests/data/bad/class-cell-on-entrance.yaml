# an explicit cell on the entrance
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
    - {name: A, cells: [[1, 1]], orders: 0.6}
    - {name: B, cells: [[0, 2]], orders: 0.4}
