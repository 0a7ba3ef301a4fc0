"""The seed's tables in the terminal, with rich.

Colours follow the console (none when the output is not a terminal), and so
does box drawing: a pipe, a file or CI gets plain ASCII rules.

Policy labels are never cut: a table of policies too wide for the console
names them by short keys (``P1``, ``P2``, ...) and prints the legend of full
labels above it, and a cell that still does not fit folds onto the next line
instead of ending in an ellipsis (``asnas-…`` cannot be told from another
``asnas-…``).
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
from whsim.report.tables import SEED_TABLE_TITLES, seed_table, summaries_once

if TYPE_CHECKING:
    from rich.console import Console

    from whsim.metrics import RunResult

__all__ = ["keyed_labels", "print_compare", "print_run", "seed_rich_table"]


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
        # Fold, never ellipsize: a cut label or header reads as another one.
        table.add_column(Text(str(col)), justify="left" if i == 0 else "right", overflow="fold")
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


def keyed_labels(
    tables: Sequence[pd.DataFrame], width: int | None, column: str = "Policy"
) -> tuple[list[pd.DataFrame], list[str]]:
    """The tables with their labels replaced by ``P1``, ``P2``, ... if one is too wide.

    One key per label across all the tables (``P2`` names the same policy
    in each), numbered in order of first appearance.

    Args:
        tables: Tables with one label column each.
        width: The console width (None: never replace).
        column: The label column.

    Returns:
        The tables to print and the legend lines (``P1  full label``; empty
        when every table fits as it is).
    """
    tables = list(tables)
    if width is None or all(_width(df) <= width for df in tables):
        return tables, []
    labels = list(dict.fromkeys(str(v) for df in tables for v in df[column]))
    keys = {label: f"P{i + 1}" for i, label in enumerate(labels)}
    out = []
    for df in tables:
        df = df.copy()
        df[column] = [keys[str(v)] for v in df[column]]
        out.append(df)
    return out, [f"{keys[label]}  {label}" for label in labels]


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
    with summaries_once():
        _print_compare(runs, console, baseline, warnings)


def _print_compare(runs: list[RunResult], console: Console, baseline: int, warnings: bool) -> None:
    for run in runs:
        print_run(run, console, warnings=warnings)
    if not runs:
        return
    totals = totals_frame(runs).rename(columns=_SHORT)
    columns = ["Policy", "Days", "Fulfilled", "Distance", "Lost", "Wait", "Util.", "Blocked"]
    title = "Totals per policy (mean per day)"
    if totals["Days"].nunique() == 1:
        # One day count for all: say it once in the title, and the table fits 80 columns.
        title = f"Totals per policy (mean per day over {int(totals['Days'].iloc[0])} days)"
        columns.remove("Days")
    totals = totals[[*columns, "Stalls"]]
    paired = paired_frame(runs, baseline)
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
    (totals, short), legend = keyed_labels([totals, short], console.width)
    if legend:
        console.print(Text("Policies (the tables below name them by key):"))
        for line in legend:
            console.print(Text(f"  {line}"))
    formats = {"Days": "{:d}", "Util.": "{:.3f}", "Wait": "{:.2f}"}
    formats |= {"Blocked": "{:.0f}", "Stalls": "{:.0f}"}
    _show(console, _frame_table(totals, title, formats))
    if len(short):
        title = f"Paired difference versus {runs[baseline].label} (policy - baseline, per day)"
        _show(console, _frame_table(short, title, {"Days": "{:d}"}))


_SHORT = {
    "Orders fulfilled": "Fulfilled",
    "Orders lost": "Lost",
    "Wait (steps)": "Wait",
    "Utilisation": "Util.",
    "Blocked steps": "Blocked",
}
