# an entrance inside a walled room of the map
name: bad
layout:
  map: pocket.map
  entrances: [[1, 1], [1, 8]]
fleet:
  robots: 2
demand:
  orders_per_hour: 10
  classes:
    - {name: A, cells: 2, orders: 0.6}
    - {name: B, cells: 0.5, orders: 0.4}
