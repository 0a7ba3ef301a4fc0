"""Reports of runs and comparisons: CSV tables, plots, Markdown, HTML, terminal.

The table layouts are the seed's ("Distance Travelled", "Orders Fulfilled":
one row per day, one column per robot, ``Total`` and ``Average``); see
:mod:`whsim.report.render` for the files of a run folder and
:mod:`whsim.report.compare` for those of a comparison. Charts are SVG
(:mod:`whsim.report.charts`) and heatmaps direct PNGs
(:mod:`whsim.report.heatmaps`), so writing a report costs little beside
simulating its days; the rendered tables carry human labels
(:func:`whsim.report.tables.column_label`), the CSV files the normative names.
"""

from __future__ import annotations

from whsim.report.compare import run_folder_name, write_compare
from whsim.report.render import gridlock_warnings, write_run
from whsim.report.tables import paired_difference, seed_table, seed_table_csv, summary_frame
from whsim.report.terminal import print_compare, print_run

__all__ = [
    "gridlock_warnings",
    "paired_difference",
    "print_compare",
    "print_run",
    "run_folder_name",
    "seed_table",
    "seed_table_csv",
    "summary_frame",
    "write_compare",
    "write_run",
]
