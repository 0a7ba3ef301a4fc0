"""Matplotlib versions of the report's figures, each returned as PNG bytes.

The run and compare reports no longer draw these: a matplotlib figure costs
about a second, and a report must cost little beside the days it reports
(issue 14); they draw :mod:`whsim.report.charts` (SVG) and
:mod:`whsim.report.heatmaps` (direct PNG) instead. These stay for notebooks
and scripts that want a matplotlib figure of a run.

Figures are built on :class:`matplotlib.figure.Figure` directly and rendered
by Agg, without :mod:`matplotlib.pyplot`: nothing here selects a global
backend (a notebook importing whsim keeps its inline plots), needs a display,
or leaves a figure open.
"""

from __future__ import annotations

import io
import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import matplotlib as mpl
import numpy as np
from matplotlib.figure import Figure
from scipy.special import stdtrit  # the t quantile (scipy.stats.t.ppf, without its import)

if TYPE_CHECKING:
    from whsim.layout import Layout
    from whsim.metrics import DayResult, RunResult

__all__ = [
    "MAX_ROBOT_PANELS",
    "compare_bars_png",
    "congestion_png",
    "cumulative_orders_png",
    "day_summary_png",
    "has_congestion",
    "per_robot_bars_png",
]

MAX_ROBOT_PANELS = 8
"""Above this fleet size the day summary shows all robots' visits in one panel."""

_DPI = 100
_BLOCKED = "#d9d9d9"


def _mark_entrances(ax, layout: Layout) -> None:
    """Red squares on the entrances of a floor heatmap."""
    rc = layout.coords[layout.entrances]
    ax.scatter(rc[:, 1], rc[:, 0], marker="s", s=36, facecolors="none", edgecolors="red",
               linewidths=1.5)  # fmt: skip


def _png(fig: Figure) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=_DPI)
    return buf.getvalue()


def cumulative_orders_png(run: RunResult) -> bytes:
    """Orders fulfilled so far against the hour of the day, one line per day.

    The x axis is hours since the day started (``step * step_seconds / 3600``).
    """
    step_seconds = float(run.scenario.step_seconds)
    fig = Figure(figsize=(7.5, 4.2), layout="constrained")
    ax = fig.subplots()
    for day in run.days:
        t = np.sort(day.orders["dropoff"].dropna().to_numpy(dtype=float))
        end = day.horizon * step_seconds / 3600.0
        hours = np.concatenate([[0.0], t * step_seconds / 3600.0, [end]])
        counts = np.concatenate([[0], np.arange(1, len(t) + 1), [len(t)]])
        ax.step(hours, counts, where="post", label=f"Day {day.day}")
    ax.set_xlabel("Hour of the day")
    ax.set_ylabel("Orders fulfilled (cumulative)")
    ax.set_title(f"Orders fulfilled over the day: {run.label}")
    ax.set_xlim(left=0)
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    if run.days:
        ax.legend(ncols=max(1, math.ceil(len(run.days) / 10)), fontsize="small")
    return _png(fig)


def day_summary_png(run: RunResult, day: DayResult, layout: Layout | None = None) -> bytes:
    """ "Summary of Day N" as in the seed: where orders arrived and where robots went.

    One heatmap of order arrivals per cell beside one heatmap of each robot's
    moves into each cell (all robots summed into one panel when the fleet has
    more than :data:`MAX_ROBOT_PANELS`). Blocked cells are grey; entrances are
    outlined in red.

    Args:
        run: The run the day belongs to (for the label and the layout).
        day: The day to draw.
        layout: The scenario's layout; built from ``run.scenario`` if omitted.
    """
    if layout is None:
        layout = run.scenario.build_layout()
    panels: list[tuple[str, np.ndarray]] = [("Order arrivals", np.asarray(day.arrivals_by_cell))]
    visits = np.asarray(day.visits)
    if visits.shape[0] <= MAX_ROBOT_PANELS:
        panels += [(f"Robot {i + 1} visits", visits[i]) for i in range(visits.shape[0])]
    else:
        panels.append((f"Visits, all {visits.shape[0]} robots", visits.sum(axis=0)))

    rows, cols = layout.shape
    n = len(panels)
    if n <= 4 and cols <= 2.5 * rows:
        ncols = n  # side by side, as in the seed's figure
    else:
        # Pick the number of panel columns that makes the figure roughly 16:10.
        ncols = int(np.clip(round(math.sqrt(1.6 * n * rows / cols)), 1, n))
    nrows = math.ceil(n / ncols)
    panel_w = float(np.clip(cols * 0.22, 3.0, 9.0))
    panel_h = panel_w * rows / cols + 0.9
    fig = Figure(figsize=(ncols * (panel_w + 1.2), nrows * panel_h + 0.6), layout="constrained")
    axes = np.atleast_1d(fig.subplots(nrows, ncols, squeeze=False)).ravel()
    cmap = mpl.colormaps["viridis"].with_extremes(bad=_BLOCKED)
    for ax, (title, values) in zip(axes, panels, strict=False):
        im = ax.imshow(layout.to_grid(values), cmap=cmap, interpolation="nearest", origin="upper")
        _mark_entrances(ax, layout)
        ax.set_title(title, fontsize="medium")
        ax.set_xticks([])
        ax.set_yticks([])
        fig.colorbar(im, ax=ax, shrink=0.85)
    for ax in axes[n:]:
        ax.set_visible(False)
    fig.suptitle(
        f"Summary of Day {day.day}: {run.label}\n(red squares: entrances; grey: blocked cells)"
    )
    return _png(fig)


def has_congestion(run: RunResult, layout: Layout) -> bool:
    """Whether a day of ``run`` recorded blocked steps per cell (:func:`congestion_png`)."""
    return any(len(d.blocked_by_cell) == layout.n_cells for d in run.days)


def congestion_png(run: RunResult, layout: Layout | None = None) -> bytes:
    """Where robots got stuck: blocked steps per cell, summed over the days.

    One heatmap of the floor (one figure whatever the number of days: the
    report stays cheap to redraw). A cell's value counts the steps robots
    standing on it asked to move and could not. Blocked cells are grey,
    entrances outlined in red, and the cells of robots frozen at the end of a
    day (:func:`whsim.metrics.frozen_robots`) are marked with a cyan cross.
    Days that did not record their blocked steps per cell are left out.

    Args:
        run: The run.
        layout: The scenario's layout; built from ``run.scenario`` if omitted.
    """
    if layout is None:
        layout = run.scenario.build_layout()
    days = [d for d in run.days if len(d.blocked_by_cell) == layout.n_cells]
    total = np.zeros(layout.n_cells, dtype=np.int64)
    for d in days:
        total += np.asarray(d.blocked_by_cell, dtype=np.int64)
    rows, cols = layout.shape
    # Wide enough for the two-line title even on the seed's 6 x 10 floor.
    panel_w = float(np.clip(cols * 0.3, 6.0, 11.0))
    fig = Figure(figsize=(panel_w + 1.6, panel_w * rows / cols + 1.4), layout="constrained")
    ax = fig.subplots()
    cmap = mpl.colormaps["inferno"].with_extremes(bad=_BLOCKED)
    im = ax.imshow(layout.to_grid(total), cmap=cmap, interpolation="nearest", origin="upper")
    _mark_entrances(ax, layout)
    frozen = [d.frozen_cells for d in days if len(d.frozen_cells)]
    if frozen:
        rc = np.unique(np.concatenate(frozen), axis=0)
        ax.scatter(rc[:, 1], rc[:, 0], marker="x", s=40, color="cyan", linewidths=1.5)
    ax.set_xticks([])
    ax.set_yticks([])
    fig.colorbar(im, ax=ax, shrink=0.85, label="Blocked steps")
    note = "cyan crosses: robots frozen at the end of a day; " if frozen else ""
    fig.suptitle(
        f"Congestion, blocked steps per cell over {len(days)} day(s): {run.label}\n"
        f"({note}red squares: entrances; grey: blocked cells)",
        fontsize="medium",
    )
    return _png(fig)


def per_robot_bars_png(run: RunResult) -> bytes:
    """Orders fulfilled and distance per robot, averaged over the days.

    Error bars are the standard deviation over days (none with one day).
    """
    fig = Figure(figsize=(max(7.0, 0.6 * run.robots + 4.0), 4.0), layout="constrained")
    axes = fig.subplots(1, 2)
    x = np.arange(run.robots)
    names = [str(i + 1) for i in range(run.robots)]
    for ax, what, ylabel in zip(
        axes,
        ("fulfilled", "distance"),
        ("Orders fulfilled per day", "Distance per day (moves)"),
        strict=True,
    ):
        if run.days:
            data = np.array([getattr(d, what) for d in run.days], dtype=float)
            mean = data.mean(axis=0)
            err = data.std(axis=0, ddof=1) if len(data) > 1 else None
        else:
            mean, err = np.zeros(run.robots), None
        color = "tab:blue" if what == "fulfilled" else "tab:orange"
        ax.bar(x, mean, yerr=err, capsize=3, color=color)
        ax.set_xticks(x, names)
        ax.set_xlabel("Robot")
        ax.set_ylabel(ylabel)
        ax.grid(axis="y", alpha=0.3)
    fig.suptitle(f"Per robot, mean over {len(run.days)} day(s): {run.label}")
    return _png(fig)


def compare_bars_png(runs: Sequence[RunResult], confidence: float = 0.95) -> bytes:
    """Mean orders fulfilled per day for each policy, with t-interval error bars.

    Error bars are the half-width of the ``confidence`` Student-t interval of
    the mean over days (none for a run with fewer than two days).
    """
    means, errs = [], []
    for run in runs:
        v = np.array([d.order_counts()["fulfilled"] for d in run.days], dtype=float)
        means.append(float(v.mean()) if len(v) else 0.0)
        if len(v) > 1:
            q = float(stdtrit(len(v) - 1, 0.5 + confidence / 2))
            errs.append(q * float(v.std(ddof=1)) / math.sqrt(len(v)))
        else:
            errs.append(0.0)
    fig = Figure(figsize=(max(6.0, 1.1 * len(runs) + 3.0), 4.5), layout="constrained")
    ax = fig.subplots()
    x = np.arange(len(runs))
    ax.bar(x, means, yerr=errs, capsize=4, color="tab:blue")
    ax.set_xticks(x, [r.label for r in runs], rotation=20, ha="right")
    ax.set_ylabel("Orders fulfilled per day (mean)")
    ax.set_title(f"Orders fulfilled by policy ({confidence:.0%} interval over days)")
    ax.grid(axis="y", alpha=0.3)
    return _png(fig)
