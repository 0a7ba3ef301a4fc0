"""Fleet sizing: how many robots a scenario needs (``whsim size``).

The scenario runs once per fleet size (each size's days on the sweep
executor, :func:`whsim.sweep.run_sweep`); every size sees the same days'
arrivals (common random numbers), so the curves differ by the fleet alone.
:func:`write_size_report` writes ``size.csv`` (one row per fleet size: the
means over the days), ``size.png`` (orders fulfilled, wait p95 and
utilisation against the fleet size) and ``size.md`` (the table, the target
and the smallest fleet that meets it), together in one rename
(:mod:`whsim.atomic`).

A target is ``MEASURE OP VALUE`` (``wait_p95<=120``; several joined by
commas must all hold), judged on the measure's mean over the days.
"""

from __future__ import annotations

import math
import operator
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from whsim.errors import ScenarioError, WhsimError, did_you_mean

__all__ = [
    "COLUMNS",
    "MAX_SIZES",
    "MEASURES",
    "Target",
    "fleet_variant",
    "markdown_table",
    "parse_robots",
    "parse_target",
    "size_row",
    "verdict",
    "write_size_report",
]

MAX_SIZES = 200
"""Fleet sizes one ``size`` command may run."""

MEASURES = (
    "orders_fulfilled",
    "orders_lost",
    "orders_waiting_end",
    "wait_mean",
    "wait_p95",
    "lead_time_mean",
    "utilisation",
    "throughput_min_hour",
)
"""Summary columns a target may name (means over the days)."""

_OPS: dict[str, Callable[[float, float], bool]] = {
    "<=": operator.le,
    ">=": operator.ge,
    "<": operator.lt,
    ">": operator.gt,
}
COLUMNS = [
    "robots",
    "days",
    "orders_arrived",
    "orders_fulfilled",
    "orders_lost",
    "orders_waiting_end",
    "wait_mean",
    "wait_p95",
    "lead_time_mean",
    "utilisation",
    "throughput_min_hour",
    "frozen_end",
    "meets_target",
]
"""Columns of ``size.csv``: the fleet size, then means over the days."""


@dataclass(frozen=True)
class Target:
    """One condition on a measure: ``measure op value``."""

    measure: str
    op: str
    value: float

    def holds(self, row: dict[str, Any]) -> bool:
        got = float(row[self.measure])
        return not math.isnan(got) and _OPS[self.op](got, self.value)

    def __str__(self) -> str:
        return f"{self.measure}{self.op}{self.value:g}"


def parse_robots(text: str) -> list[int]:
    """``2..40``, ``2..40:2`` (a step) or ``2,4,8``: sorted, distinct fleet sizes.

    Raises:
        WhsimError: Not one of these forms, a size below 1, or more than
            :data:`MAX_SIZES` sizes.
    """
    text = text.replace(" ", "")
    match = re.fullmatch(r"(\d+)\.\.(\d+)(?::(\d+))?", text)
    if match:
        lo, hi, step = int(match[1]), int(match[2]), int(match[3] or 1)
        if hi < lo or step < 1:
            raise WhsimError(
                f"--robots: need FROM..TO with FROM <= TO and a step >= 1, got {text!r}"
            )
        if (hi - lo) // step + 1 > MAX_SIZES:
            raise WhsimError(
                f"--robots: at most {MAX_SIZES} fleet sizes, got {(hi - lo) // step + 1} "
                f"in {text!r}; give a step (FROM..TO:STEP)"
            )
        sizes = list(range(lo, hi + 1, step))
    elif re.fullmatch(r"\d+(,\d+)*", text):
        sizes = sorted({int(v) for v in text.split(",")})
    else:
        raise WhsimError(
            f"--robots: give FROM..TO (2..40), FROM..TO:STEP (2..40:2) or a list (2,4,8), "
            f"got {text!r}"
        )
    if sizes[0] < 1:
        raise WhsimError(f"--robots: a fleet has at least 1 robot, got {sizes[0]}")
    if len(sizes) > MAX_SIZES:
        raise WhsimError(f"--robots: at most {MAX_SIZES} fleet sizes, got {len(sizes)}")
    return sizes


def parse_target(text: str) -> list[Target]:
    """``wait_p95<=120`` or several joined by commas.

    Raises:
        WhsimError: A measure not in :data:`MEASURES`, an unknown operator or a bad number.
    """
    targets = []
    for part in (p.strip() for p in text.split(",")):
        match = re.fullmatch(r"([a-z_0-9]+)\s*(<=|>=|<|>)\s*(\S+)", part)
        if not match:
            raise WhsimError(
                f"--target: give MEASURE OP VALUE such as wait_p95<=120 (OP one of "
                f"<=, >=, <, >), got {part!r}"
            )
        measure, op, value = match[1], match[2], match[3]
        if measure not in MEASURES:
            hint = did_you_mean(measure, MEASURES) or f" Measures: {', '.join(MEASURES)}."
            raise WhsimError(f"--target: unknown measure {measure!r}.{hint}")
        try:
            number = float(value)
        except ValueError:
            number = math.nan
        if not math.isfinite(number):
            raise WhsimError(f"--target: {measure}{op} needs a finite number, got {value!r}")
        targets.append(Target(measure, op, number))
    return targets


def fleet_variant(scenario: Any, robots: int) -> Any:
    """``scenario`` with ``fleet.robots`` set to ``robots``, checked on its floor.

    The layout is rebuilt (and so re-checked: the fleet must fit on the
    floor); the order file, read once, is shared.

    Raises:
        ScenarioError: The fleet lists its start cells (one per robot), or
            ``robots`` robots do not fit.
    """
    from pydantic import ValidationError

    from whsim.scenario import Scenario

    if scenario.fleet.start is not None:
        raise ScenarioError(
            f"{scenario.source}: fleet.start lists one cell per robot, so the fleet size "
            "cannot vary; remove fleet.start (robots then start on the entrances)"
        )
    data = scenario.model_dump()
    data["fleet"] = {**data["fleet"], "robots": robots}
    try:
        variant = Scenario.model_validate(data)
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(p) for p in first["loc"])
        raise ScenarioError(
            f"{scenario.source}: {where} (--robots {robots}): {first['msg']}"
        ) from None
    for attr in ("_source", "_base_dir", "_lines", "_orders"):
        setattr(variant, attr, getattr(scenario, attr))
    try:
        variant.build_layout()
    except ScenarioError as exc:
        raise ScenarioError([f"{line} (--robots {robots})" for line in exc.problems]) from None
    return variant


def size_row(robots: int, run: Any) -> dict[str, Any]:
    """One row of ``size.csv``: the fleet size and the means over its run's days."""
    import pandas as pd

    summary = pd.DataFrame([d.summary() for d in run.days])
    row: dict[str, Any] = {"robots": robots, "days": len(run.days)}
    for col in COLUMNS[2:-1]:
        row[col] = float(summary[col].mean())
    return row


def verdict(targets: list[Target], smallest: int | None, sizes: list[int]) -> str:
    """The sentence that names the smallest fleet meeting the targets, or says none does."""
    if not targets:
        return "No --target given: no smallest fleet chosen."
    want = " and ".join(str(t) for t in targets)
    if smallest is None:
        return f"No fleet of {sizes[0]}-{sizes[-1]} robots meets {want}."
    return f"Smallest fleet that meets {want}: {smallest} robots."


def _fmt(value: Any) -> str:
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return "nan" if math.isnan(value) else f"{value:.4g}" if abs(value) < 1 else f"{value:.1f}"
    return str(value)


def markdown_table(rows: list[dict[str, Any]]) -> str:
    """The main columns of ``size.csv`` as a Markdown table."""
    shown = ["robots", "orders_fulfilled", "orders_lost", "wait_p95", "utilisation", "meets_target"]
    lines = ["| " + " | ".join(shown) + " |", "|" + "---|" * len(shown)]
    lines += ["| " + " | ".join(_fmt(r[c]) for c in shown) + " |" for r in rows]
    return "\n".join(lines)


def write_size_report(
    folder: Path,
    scenario: Any,
    label: str,
    rows: list[dict[str, Any]],
    targets: list[Target],
    smallest: int | None,
    command: str,
) -> None:
    """size.csv, size.png and size.md, committed together (one rename).

    Args:
        folder: The report folder (replaced whole).
        scenario: The scenario that was sized.
        label: The policy label.
        rows: :func:`size_row` of each fleet size, with ``meets_target``.
        targets: The targets the rows were judged on.
        smallest: The smallest fleet meeting them, or None.
        command: The command line, for the Markdown page.
    """
    scn = scenario
    import pandas as pd

    from whsim.atomic import atomic_write_bytes, atomic_write_csv, atomic_write_text, staged_folder

    with staged_folder(folder) as stage:
        atomic_write_csv(stage / "size.csv", pd.DataFrame(rows, columns=COLUMNS), index=False)
        atomic_write_bytes(stage / "size.png", _plot(scn.name, label, rows, smallest))
        days = rows[0]["days"] if rows else 0
        text = [
            f"# Fleet sizing: {scn.name}",
            "",
            f"Policy `{label}`, {days} day(s) per fleet size (the same days for every size), "
            "means over the days.",
            "",
            f"Command: `{command}`",
            "",
            markdown_table(rows),
            "",
            verdict(targets, smallest, [r["robots"] for r in rows]),
            "",
            "![orders fulfilled, wait p95 and utilisation against fleet size](size.png)",
            "",
            "All columns: size.csv.",
            "",
        ]
        atomic_write_text(stage / "size.md", "\n".join(text))


def _plot(name: str, label: str, rows, smallest) -> bytes:
    """Three panels against fleet size, the smallest fleet meeting the target marked."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = [r["robots"] for r in rows]
    panels = [
        ("orders_fulfilled", "orders fulfilled a day"),
        ("wait_p95", "wait p95 (steps)"),
        ("utilisation", "utilisation"),
    ]
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.6), constrained_layout=True)
    for ax, (col, title) in zip(axes, panels, strict=True):
        ax.plot(x, [r[col] for r in rows], marker="o", ms=3)
        ax.set_title(title)
        ax.set_xlabel("robots")
        ax.grid(alpha=0.3)
        if smallest is not None:
            ax.axvline(smallest, color="#d62728", ls="--", lw=1)
    fig.suptitle(
        f"{name}: fleet sizing, {label}" + (f" (target met from {smallest})" if smallest else "")
    )
    buf = io.BytesIO()
    # No timestamp in the file: the same run gives the same bytes.
    fig.savefig(buf, format="png", dpi=100, metadata={"Software": None})
    plt.close(fig)
    return buf.getvalue()
