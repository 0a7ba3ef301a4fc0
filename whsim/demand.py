"""Class-based stochastic order arrivals (seed 000, section Results).

Each demand cell belongs to one class; a class has a share of the cells and
a share of the orders (seed 000: class 1 is 5% of the grid and receives most
orders, class 3 is 70% and receives the fewest). Orders arrive as a Poisson
process over the day; each arrival picks its class by the order shares and
its cell uniformly within the class.

A day's whole arrival stream is drawn up front from the day's own random
stream, so it cannot depend on what a policy does: every policy run on day
k sees the same arrivals (common random numbers).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["Arrivals", "assign_class_cells", "draw_arrivals"]


@dataclass(frozen=True)
class Arrivals:
    """One day's arrival stream, sorted by time.

    Attributes:
        times: Arrival times in steps (floats in ``[0, horizon)``).
        cells: The cell each order arrives at.
        classes: The demand class index of each order.
    """

    times: np.ndarray
    cells: np.ndarray
    classes: np.ndarray

    def __len__(self) -> int:
        return len(self.times)


def assign_class_cells(
    demand_cells: np.ndarray, counts: Sequence[int], rng: np.random.Generator
) -> list[np.ndarray]:
    """Draw which demand cells belong to each class.

    Args:
        demand_cells: The cells that can receive orders.
        counts: Cells in each class; they sum to at most ``len(demand_cells)``.
        rng: The class-assignment stream.

    Returns:
        One sorted array of cell ids per class, disjoint.
    """
    if sum(counts) > len(demand_cells):
        raise ValueError(f"classes need {sum(counts)} cells, only {len(demand_cells)} exist")
    perm = rng.permutation(np.asarray(demand_cells, dtype=np.int64))
    out, at = [], 0
    for k in counts:
        out.append(np.sort(perm[at : at + k]))
        at += k
    return out


def draw_arrivals(
    rate_per_step: float,
    horizon: int,
    order_shares: Sequence[float],
    class_cells: Sequence[np.ndarray],
    rng: np.random.Generator,
) -> Arrivals:
    """Draw a day of Poisson arrivals.

    The number of arrivals is Poisson(``rate_per_step * horizon``) and their
    times are uniform order statistics, which is a homogeneous Poisson
    process; classes follow ``order_shares`` and cells are uniform within the
    class.

    Args:
        rate_per_step: Mean orders per step.
        horizon: Steps in the day.
        order_shares: Share of the orders of each class (sums to 1).
        class_cells: Cells of each class (from :func:`assign_class_cells`).
        rng: The arrivals stream.
    """
    shares = np.asarray(order_shares, dtype=float)
    n = int(rng.poisson(rate_per_step * horizon))
    times = np.sort(rng.uniform(0.0, float(horizon), size=n))
    classes = rng.choice(len(shares), size=n, p=shares / shares.sum())
    cells = np.empty(n, dtype=np.int64)
    for k, cells_k in enumerate(class_cells):
        mine = classes == k
        if mine.any():
            if len(cells_k) == 0:
                raise ValueError(f"class {k} receives orders but has no cells")
            cells[mine] = cells_k[rng.integers(0, len(cells_k), size=int(mine.sum()))]
    return Arrivals(times, cells, classes.astype(np.int64))
