# no classes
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
  classes: []
