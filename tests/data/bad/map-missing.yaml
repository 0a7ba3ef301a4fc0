# a map file that is not there
name: bad
layout:
  map: no-such.map
  entrances: [[1, 1]]
fleet:
  robots: 2
demand:
  orders_per_hour: 10
  classes:
    - {name: A, cells: 2, orders: 0.6}
    - {name: B, cells: 0.5, orders: 0.4}
