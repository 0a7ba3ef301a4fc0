"""Write the generated order file of the shipped scenario ``orders-from-csv``.

No real customer data: the orders are drawn from a seeded model (see the
scenario's header comment): an hourly Poisson profile with two peaks from
06:00 to 22:00, a trickle of late orders to midnight, and three classes of
bins (4 bins with 60% of the orders, 12 with 25%, 48 with 15%). The bins are
the scenario's ``layout.locations``. Rerunning the script writes the same
bytes::

    python scripts/make_orders_csv.py            # whsim/data/scenarios/orders-from-csv.csv
    python scripts/make_orders_csv.py --out x.csv
"""

from __future__ import annotations

import argparse
import csv
import io
import math
from datetime import date, datetime, timedelta
from pathlib import Path

import numpy as np
from ruamel.yaml import YAML

HERE = Path(__file__).resolve().parent.parent / "whsim" / "data" / "scenarios"
SCENARIO = HERE / "orders-from-csv.yaml"
OUT = HERE / "orders-from-csv.csv"

SEED = 2026
DAYS = [date(2026, 3, 2) + timedelta(days=k) for k in range(3)]
DAY_FACTOR = [1.0, 1.1, 0.9]
CLASSES = [("A", 4, 0.60), ("B", 12, 0.25), ("C", 48, 0.15)]
"""(name, bins, share of the orders); the bins add up to the 64 locations."""


def hourly_rate(hour: int) -> float:
    """Orders an hour in ``[hour, hour + 1)``: two peaks in the shift, a trickle after it."""
    if 6 <= hour < 22:
        mid = hour + 0.5
        peaks = 70 * math.exp(-(((mid - 10) / 1.5) ** 2)) + 55 * math.exp(
            -(((mid - 15) / 1.5) ** 2)
        )
        return 100 + peaks
    return 3.0 if hour >= 22 else 0.0


def make_orders(locations: list[str], seed: int = SEED) -> str:
    """The order file's text: ``order_id,time,location,class``, one order a row."""
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    bins = rng.permutation(sorted(locations)).tolist()  # which bins are fast movers
    class_bins, at = [], 0
    for _, count, _ in CLASSES:
        class_bins.append(bins[at : at + count])
        at += count
    shares = np.array([share for _, _, share in CLASSES])
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(["order_id", "time", "location", "class"])
    for day, factor in zip(DAYS, DAY_FACTOR, strict=True):
        midnight = datetime(day.year, day.month, day.day)
        seconds: list[float] = []
        for hour in range(24):
            n = int(rng.poisson(hourly_rate(hour) * factor))
            seconds += sorted(rng.uniform(hour * 3600, (hour + 1) * 3600, size=n).tolist())
        classes = rng.choice(len(CLASSES), size=len(seconds), p=shares)
        for k, (t, cls) in enumerate(zip(seconds, classes.tolist(), strict=True), start=1):
            where = class_bins[cls][int(rng.integers(len(class_bins[cls])))]
            stamp = midnight + timedelta(seconds=int(t))
            order_id = f"SO-{day:%m%d}-{k:04d}"
            writer.writerow([order_id, stamp.isoformat(), where, CLASSES[cls][0]])
    return out.getvalue()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=OUT, help="where to write the CSV")
    args = parser.parse_args()
    data = YAML(typ="safe").load(SCENARIO.read_text())
    text = make_orders(list(data["layout"]["locations"]))
    args.out.write_text(text)
    print(f"{args.out}: {text.count(chr(10)) - 1} orders")


if __name__ == "__main__":
    main()
