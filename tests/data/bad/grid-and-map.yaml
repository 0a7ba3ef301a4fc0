# both grid and map
name: bad
layout:
  map: warehouse-10-20-10-2-1.map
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
