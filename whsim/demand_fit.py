"""Fit a drawn demand section (rate and classes) to an order file.

A site's order history (:mod:`whsim.orders`) replays only the days it holds;
a fitted ``demand`` section (``orders_per_hour`` and ``classes``, see
:mod:`whsim.demand`) simulates days the site has not seen. ``whsim
fit-demand FILE`` prints it.

The fit, per piece:

* ``orders_per_hour``: the Poisson rate ``N / (D x H)`` of the file's ``N``
  orders on ``D`` days of ``H`` hours (the window from the hour of the
  earliest order to the hour after the latest, or as given), with the exact
  (Garwood) 95% confidence interval of a Poisson count.
* classes, with a ``class`` column: each class's share of the orders (with a
  95% Wilson interval) and its cells, the mean over the days of the distinct
  cells its orders arrived at that day (a cell with no order that day is not
  seen, so this is a lower estimate for a slow class).
* classes, without one: each day, the cells are split into ``k`` classes by
  optimal 1-D k-means on the logarithm of their order counts (seed 000's scheme: a
  few cells get most orders, so the counts span orders of magnitude), class
  ``A`` the busiest; shares and cells are then means over the days.
* ``reshuffle``: ``never`` when no cell changes class from one day to
  another, else ``daily``.
"""

from __future__ import annotations

import math
from collections import Counter, defaultdict
from dataclasses import dataclass

import numpy as np

from whsim.orders import DEFAULT_CLASS, RawOrders

__all__ = ["ClassFit", "DemandFit", "fit_demand"]

Z95 = 1.959963984540054
"""The standard normal's 97.5% quantile (two-sided 95% intervals)."""


@dataclass(frozen=True)
class ClassFit:
    """One fitted demand class.

    Attributes:
        name: Its label.
        cells: Cells a day (rounded mean over the days, at least 1).
        share: Its share of the orders.
        share_ci: 95% interval of the share (Wilson).
        orders: Its orders in the file.
    """

    name: str
    cells: int
    share: float
    share_ci: tuple[float, float]
    orders: int


@dataclass(frozen=True)
class DemandFit:
    """A demand section fitted to an order file.

    Attributes:
        source: The file as messages name it.
        days: Days in the file.
        orders: Orders in the file.
        hours: Hours a day the rate is spread over.
        start_hour: The hour of day the window starts at.
        rate: Orders per hour.
        rate_ci: 95% interval of the rate (exact Poisson).
        classes: The classes, busiest first when clustered.
        reshuffle: ``never`` or ``daily`` (see the module docstring).
        clustered: True when the classes came from clustering (no ``class`` column).
    """

    source: str
    days: int
    orders: int
    hours: float
    start_hour: float
    rate: float
    rate_ci: tuple[float, float]
    classes: tuple[ClassFit, ...]
    reshuffle: str
    clustered: bool

    def to_yaml(self, command: str = "whsim fit-demand") -> str:
        """The ``demand:`` section as YAML text, with the fit's figures as comments."""
        start = int(self.start_hour)
        end = start + self.hours
        lines = [
            f"# Fitted by `{command}`: {self.orders:,} orders on {self.days} day(s),",
            f"# spread over {self.hours:g} h a day ({start:02d}:00-{int(end):02d}:00; the "
            "scenario's horizon should cover it).",
            "# 95% confidence intervals: the rate's exact Poisson, the shares' Wilson.",
        ]
        if self.clustered:
            lines.append(
                "# No 'class' column: classes by k-means of the cells' log order counts, per day."
            )
        lo, hi = self.rate_ci
        lines += [
            "demand:",
            f"  orders_per_hour: {self.rate:.6g}   # 95% CI {lo:.6g} to {hi:.6g}",
            "  cells_from: all",
            f"  reshuffle: {self.reshuffle}",
            "  classes:",
        ]
        units = _largest_remainder([c.share * 10_000 for c in self.classes], 10_000)
        for cls, unit in zip(self.classes, units, strict=True):
            a, b = cls.share_ci
            item = (
                f"{{name: {_yaml_name(cls.name)}, cells: {cls.cells}, orders: {unit / 10_000:g}}}"
            )
            lines.append(f"    - {item}   # 95% CI {a:.3f} to {b:.3f}, {cls.orders:,} orders")
        return "\n".join(lines) + "\n"


def _yaml_name(name: str) -> str:
    """A class name as a YAML flow scalar (quoted unless plainly safe)."""
    plain = name.replace("-", "").replace("_", "").isalnum() and not name[0].isdigit()
    if plain and name.lower() not in ("true", "false", "null", "yes", "no", "on", "off"):
        return name
    return '"' + name.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _largest_remainder(quotas: list[float], seats: int) -> list[int]:
    """Integers summing to ``seats``, each the floor of its quota or one more."""
    floors = [math.floor(q) for q in quotas]
    order = sorted(range(len(quotas)), key=lambda i: (-(quotas[i] - floors[i]), i))
    for i in order[: seats - sum(floors)]:
        floors[i] += 1
    return floors


def poisson_ci(count: int, exposure: float) -> tuple[float, float]:
    """Exact (Garwood) 95% interval of a Poisson rate: ``count`` events in ``exposure``."""
    from scipy.stats import chi2

    lo = chi2.ppf(0.025, 2 * count) / 2 if count > 0 else 0.0
    hi = chi2.ppf(0.975, 2 * count + 2) / 2
    return float(lo) / exposure, float(hi) / exposure


def wilson_ci(k: int, n: int) -> tuple[float, float]:
    """Wilson's 95% interval of a binomial share ``k / n``."""
    p = k / n
    centre = (p + Z95**2 / (2 * n)) / (1 + Z95**2 / n)
    half = Z95 * math.sqrt(p * (1 - p) / n + Z95**2 / (4 * n * n)) / (1 + Z95**2 / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def _kmeans_1d(values: np.ndarray, k: int) -> np.ndarray:
    """Cluster labels of ``values`` (0 = the largest), by optimal 1-D k-means.

    Exact, not Lloyd's local search (whose start decides the result): the
    least-squares split of the sorted distinct values into ``k`` runs, by
    dynamic programming over them (Wang and Song's Ckmeans.1d.dp), each
    distinct value weighted by how often it occurs. Order counts take few
    distinct values, so this is cheap; ties go to the earlier split.
    """
    distinct, inverse, weight = np.unique(values, return_inverse=True, return_counts=True)
    m = len(distinct)
    k = max(1, min(k, m))
    w = np.concatenate([[0.0], np.cumsum(weight)])
    s1 = np.concatenate([[0.0], np.cumsum(weight * distinct)])
    s2 = np.concatenate([[0.0], np.cumsum(weight * distinct**2)])

    def cost(i: np.ndarray, j: int) -> np.ndarray:
        """Weighted squared error of the run ``distinct[i:j]`` for each start ``i``."""
        n = w[j] - w[i]
        total = s1[j] - s1[i]
        return s2[j] - s2[i] - total**2 / np.where(n > 0, n, 1)

    # best[c, j]: least error of distinct[:j] in c + 1 runs; start[c, j]: its last run's start.
    best = np.full((k, m + 1), np.inf)
    start = np.zeros((k, m + 1), dtype=np.int64)
    ends = np.arange(1, m + 1)
    best[0, 1:] = s2[ends] - s1[ends] ** 2 / w[ends]  # one run from the first value
    for c in range(1, k):
        for j in range(c + 1, m + 1):
            i = np.arange(c, j)
            total = best[c - 1, i] + cost(i, j)
            at = int(np.argmin(total))
            best[c, j], start[c, j] = total[at], i[at]
    run = np.zeros(m, dtype=np.int64)  # run index of each distinct value, ascending
    j = m
    for c in range(k - 1, -1, -1):
        i = int(start[c, j]) if c > 0 else 0
        run[i:j] = c
        j = i
    # Label 0 is the run of the largest values, so class A is the busiest.
    return (k - 1 - run)[inverse]


def fit_demand(raw: RawOrders, hours: float | None = None, classes: int = 3) -> DemandFit:
    """Fit ``orders_per_hour`` and ``classes`` to an order file's rows.

    Args:
        raw: The rows (:func:`whsim.orders.read_order_rows`).
        hours: Hours a day the orders are spread over (default: from the
            hour of the earliest order of day to the hour after the latest).
        classes: Classes to cluster the cells into when the file has no
            ``class`` column.

    Raises:
        ValueError: ``hours`` is not positive, or ``classes`` is below 1.
    """
    if classes < 1:
        raise ValueError(f"classes: must be >= 1, got {classes}")
    seconds = np.asarray(raw.seconds, dtype=float)
    start_hour = math.floor(seconds.min() / 3600)
    if hours is None:
        hours = max(math.ceil(seconds.max() / 3600 + 1e-9) - start_hour, 1)
    if not hours > 0:
        raise ValueError(f"hours: must be > 0, got {hours}")
    day_keys = sorted(set(raw.day_keys))
    n_days, n = len(day_keys), len(raw.lines)
    rate = n / (n_days * hours)
    rate_ci = poisson_ci(n, n_days * hours)

    clustered = set(raw.classes) == {DEFAULT_CLASS}
    # Each order's class label, and each (day, class)'s distinct cells.
    if clustered:
        labels = [""] * n
        by_day: dict[int, list[int]] = defaultdict(list)
        for i, key in enumerate(raw.day_keys):
            by_day[key].append(i)
        names = [chr(ord("A") + j) if j < 26 else f"C{j + 1}" for j in range(classes)]
        for rows in by_day.values():
            counts = Counter(raw.places[i] for i in rows)
            places = sorted(counts, key=str)
            logs = np.log([counts[p] for p in places])
            cluster = dict(zip(places, _kmeans_1d(logs, classes).tolist(), strict=True))
            for i in rows:
                labels[i] = names[cluster[raw.places[i]]]
    else:
        labels = list(raw.classes)

    cells: dict[tuple[int, str], set] = defaultdict(set)
    class_of: dict[object, set[str]] = defaultdict(set)
    for key, place, label in zip(raw.day_keys, raw.places, labels, strict=True):
        cells[key, label].add(place)
    for (_, label), places in cells.items():
        for place in places:
            class_of[place].add(label)
    totals = Counter(labels)
    order = sorted(totals) if not clustered else [c for c in names if c in totals]
    fitted = []
    for label in order:
        per_day = [len(cells.get((key, label), ())) for key in day_keys]
        fitted.append(
            ClassFit(
                name=label,
                cells=max(1, round(sum(per_day) / n_days)),
                share=totals[label] / n,
                share_ci=wilson_ci(totals[label], n),
                orders=totals[label],
            )
        )
    reshuffle = "daily" if any(len(v) > 1 for v in class_of.values()) else "never"
    return DemandFit(
        source=raw.source,
        days=n_days,
        orders=n,
        hours=float(hours),
        start_hour=float(start_hour),
        rate=rate,
        rate_ci=rate_ci,
        classes=tuple(fitted),
        reshuffle=reshuffle,
        clustered=clustered,
    )
