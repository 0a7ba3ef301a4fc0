# a navigator parameter out of its range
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
    - {name: A, cells: 2, orders: 0.6}
    - {name: B, cells: 0.5, orders: 0.4}
navigation:
  policy: sensor-q
  params: {epsilon: 2}
