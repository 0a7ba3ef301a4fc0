"""Random warehouse floors for the traffic tests: one-lane aisles, dead-end entrances, humans.

A floor is a block of shelf rows with one-lane aisles between them, a frame
of free cells around it, and 1-3 entrances: on the frame, or in a notch cut
into the outer wall (a dead-end entrance: one neighbour). Shelf rows may be
joined to the wall on one side, which turns their aisles into dead-end
pockets (one-lane corridors open at one end only).
"""

from __future__ import annotations

import numpy as np

from whsim.scenario import Scenario, parse_scenario


def random_floor(rng: np.random.Generator) -> tuple[str, int]:
    """An ASCII floor (``.``, ``#``, ``E``) and its entrance count."""
    shelf_rows = int(rng.integers(1, 4))
    shelf_len = int(rng.integers(2, 7))
    blocks = int(rng.integers(1, 4))
    width = 2 + blocks * (shelf_len + 1) + 1
    height = 2 + shelf_rows * 2 + 1
    g = np.full((height + 2, width + 2), "#")  # outer wall
    g[1:-1, 1:-1] = "."
    for r in range(shelf_rows):
        row = 3 + 2 * r
        for b in range(blocks):
            c0 = 3 + b * (shelf_len + 1)
            g[row, c0 : c0 + shelf_len] = "#"
    if rng.random() < 0.5:
        # Pockets: a wall across the frame column on the right turns the
        # aisles next to it into dead ends.
        g[3 : 3 + 2 * shelf_rows, width] = "#"
    n_ent = int(rng.integers(1, 4))
    placed = 0
    spots = [(1, c) for c in range(2, width)] + [(height, c) for c in range(2, width)]
    for k in rng.permutation(len(spots))[: 3 * n_ent]:
        r, c = spots[int(k)]
        if placed == n_ent:
            break
        if rng.random() < 0.5:
            # A dead-end entrance in a notch of the outer wall.
            rr = 0 if r == 1 else height + 1
            if g[rr, c] == "#" and g[rr, c - 1] == "#" and g[rr, c + 1] == "#":
                g[rr, c] = "E"
                placed += 1
                continue
        if g[r, c] == ".":
            g[r, c] = "E"
            placed += 1
    if placed == 0:
        g[1, 2] = "E"
        placed = 1
    # Trim all-wall rows at the top and bottom (keep notches).
    rows = ["".join(row) for row in g]
    while rows and set(rows[0]) == {"#"}:
        rows.pop(0)
    while rows and set(rows[-1]) == {"#"}:
        rows.pop()
    return "\n".join(rows), placed


def random_scenario(seed: int, *, navigator: str = "pibt", horizon: int = 2000) -> Scenario:
    """A random floor with a random fleet, entrance capacity, humans and demand."""
    rng = np.random.default_rng(seed)
    grid, n_ent = random_floor(rng)
    free = sum(row.count(".") + row.count("E") for row in grid.splitlines())
    cap = int(rng.integers(1, 4))
    robots = int(rng.integers(1, max(2, free // 3) + 1))
    robots = min(robots, free - n_ent - 3)
    humans = int(rng.integers(0, 4))
    idle = "return" if rng.random() < 0.5 else "stay"
    rate = float(rng.choice([60, 300, 1200, 3600]))
    text = f"""
schema_version: 1
name: random-floor
seed: {seed}
horizon: {horizon}
layout:
  grid: |
{chr(10).join("    " + row for row in grid.splitlines())}
fleet:
  robots: {max(robots, 1)}
  idle: {idle}
  entrance_capacity: {cap}
demand:
  orders_per_hour: {rate}
  classes:
    - {{name: A, cells: 0.2, orders: 0.6}}
    - {{name: B, cells: 0.8, orders: 0.4}}
humans:
  count: {humans}
dispatch:
  policy: asnas-swap
navigation:
  policy: {navigator}
"""
    return parse_scenario(text, source=f"<random floor {seed}>")
