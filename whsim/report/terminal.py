"""The seed's tables in the terminal, with rich.

Colours follow the console (none when the output is not a terminal), and so
does box drawing: a pipe, a file or CI gets plain ASCII rules.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import pandas as pd
from rich import box
from rich.table import Table
from rich.text import Text

from whsim.report.compare import paired_frame, totals_frame
from whsim.report.render import banner_text, gridlock_warnings
from whsim.report.tables import SEED_TABLE_TITLES, seed_table

if TYPE_CHECKING:
    from rich.console import Console

    from whsim.metrics import RunResult

__all__ = ["print_compare", "print_run", "seed_rich_table"]


def _num(value: object, fmt: str = "{:.1f}") -> str:
    if isinstance(value, float) and math.isnan(value):
        return ""
    if isinstance(value, (int, float)):
        return fmt.format(value)
    return str(value)


def _frame_table(
    df: pd.DataFrame,
    title: str,
    formats: dict[str, str] | None = None,
    *,
    rule_before_last: bool = False,
) -> Table:
    # Text objects, not str: a label such as "asnas[swap]" must not be read as markup.
    formats = formats or {}
    table = Table(title=Text(title), title_justify="left")
    for i, col in enumerate(df.columns):
        table.add_column(Text(str(col)), justify="left" if i == 0 else "right")
    n = len(df)
    for k, row in enumerate(df.itertuples(index=False, name=None)):
        cells = []
        for col, v in zip(df.columns, row, strict=True):
            if hasattr(v, "item"):  # numpy scalar
                v = v.item()
            text = str(v) if isinstance(v, bool) else _num(v, formats.get(str(col), "{:.1f}"))
            cells.append(Text(text))
        table.add_row(*cells, end_section=rule_before_last and k == n - 2)
    return table


def _width(df: pd.DataFrame) -> int:
    """Columns a rich table of ``df`` needs (cell text plus padding and rules)."""
    total = 1
    for col in df.columns:
        cells = [_num(v.item() if hasattr(v, "item") else v) for v in df[col]]
        total += max([len(str(col)), *map(len, cells)]) + 3
    return total


def seed_rich_table(run: RunResult, what: str, width: int | None = None) -> Table:
    """The seed table of ``what`` (``"distance"`` or ``"fulfilled"``), one decimal.

    Args:
        run: The run.
        what: Which counter.
        width: The console width. A table too wide for it is printed
            transposed (one row per robot, one column per day); if that is
            too wide as well, only the ``Total`` column is kept.
    """
    df = seed_table(run, what)  # type: ignore[arg-type]
    title = f"{SEED_TABLE_TITLES[what]}, {run.label}"
    if width is None or _width(df) <= width:
        return _frame_table(df, title, rule_before_last=True)
    flipped = df.set_index("Day").T.rename_axis("Robot").reset_index()
    if _width(flipped) <= width:
        return _frame_table(flipped, title + " (by robot)", rule_before_last=True)
    file = "distance.csv" if what == "distance" else "orders.csv"
    return _frame_table(
        df[["Day", "Total"]], title + f" (totals; per robot in {file})", rule_before_last=True
    )


def _show(console: Console, table: Table) -> None:
    if not console.is_terminal:
        table.box = box.ASCII
    console.print(table)


def print_run(run: RunResult, console: Console, *, warnings: bool = True) -> None:
    """Print a run's two seed tables (and its interruption banner, if any).

    Args:
        run: The run.
        console: Where to print.
        warnings: Also print the gridlock warnings
            (:func:`~whsim.report.render.gridlock_warnings`) above the tables;
            the CLI passes False and prints them on stderr in its own style.
    """
    banner = banner_text(run)
    if banner:
        console.print(Text(banner, style="bold yellow"))
    if warnings:
        for line in gridlock_warnings(run):
            console.print(Text(f"Warning: {line}", style="bold red"))
    _show(console, seed_rich_table(run, "distance", console.width))
    _show(console, seed_rich_table(run, "fulfilled", console.width))


def print_compare(
    runs: Sequence[RunResult], console: Console, *, baseline: int = 0, warnings: bool = True
) -> None:
    """Print each policy's seed tables, the totals and the paired differences.

    The totals and differences use short column names so that they fit an
    80-column terminal; the reports carry the full tables. ``warnings`` as in
    :func:`print_run`.
    """
    runs = list(runs)
    for run in runs:
        print_run(run, console, warnings=warnings)
    if not runs:
        return
    totals = totals_frame(runs).rename(columns=_SHORT)
    totals = totals[
        ["Policy", "Days", "Fulfilled", "Distance", "Lost", "Wait", "Util.", "Blocked", "Stalls"]
    ]
    _show(
        console,
        _frame_table(
            totals,
            "Totals per policy (mean per day)",
            {
                "Days": "{:d}",
                "Util.": "{:.3f}",
                "Wait": "{:.2f}",
                "Blocked": "{:.0f}",
                "Stalls": "{:.0f}",
            },
        ),
    )
    paired = paired_frame(runs, baseline)
    if len(paired):
        short = pd.DataFrame(
            {
                "Policy": paired["Policy"],
                "Measure": paired["Measure"],
                "Difference": paired["Mean difference"],
                "95% interval": [
                    "" if math.isnan(lo) else f"[{lo:.1f}, {hi:.1f}]"
                    for lo, hi in zip(paired["95% low"], paired["95% high"], strict=True)
                ],
                "Days": paired["Days"],
            }
        )
        _show(
            console,
            _frame_table(
                short,
                f"Paired difference versus {runs[baseline].label} (policy - baseline, per day)",
                {"Days": "{:d}"},
            ),
        )


_SHORT = {
    "Orders fulfilled": "Fulfilled",
    "Orders lost": "Lost",
    "Wait (steps)": "Wait",
    "Utilisation": "Util.",
    "Blocked steps": "Blocked",
}
