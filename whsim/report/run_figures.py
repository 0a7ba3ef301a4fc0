"""The figures of a run report: charts (SVG) and floor heatmaps (PNG), drawn once per write.

:func:`draw_figures` returns a :class:`Figures`: the files written beside
the report (``cumulative_orders.svg``, ``per_robot.svg``, with operations
features ``availability.svg``, and the fleet heatmaps), the SVG the HTML
page inlines, and the heatmaps with their per-robot panels
(:mod:`whsim.report.heatmaps`). Nothing here uses matplotlib: see
:mod:`whsim.report.charts` for why.
"""

from __future__ import annotations

import re
from typing import TYPE_CHECKING

import numpy as np

from whsim.report import charts as _charts
from whsim.report.heatmaps import FloorMaps, floor_maps

if TYPE_CHECKING:
    from whsim.layout import Layout
    from whsim.metrics import RunResult

__all__ = ["Figures", "draw_figures"]


class Figures:
    """What a run report draws: files beside it, inline charts, heatmaps.

    Attributes:
        files: ``(file name, caption, bytes)`` of each figure file.
        charts: Inline SVG of each chart, by file name.
        maps: The floor heatmaps (None without a finished day or plots).
        replay: Whether the folder holds a ``replay.html`` to link.
    """

    def __init__(
        self,
        files: list[tuple[str, str, bytes]],
        charts: dict[str, str],
        maps: FloorMaps | None,
    ) -> None:
        self.files = files
        self.charts = charts
        self.maps = maps
        self.replay = False


def draw_figures(run: RunResult, layout: Layout) -> Figures:
    """The charts and heatmaps of ``run``; none for a run with no day."""
    if not run.days:
        return Figures([], {}, None)
    step_h = float(run.scenario.step_seconds) / 3600.0
    series = []
    for day in run.days:
        t = np.sort(day.orders["dropoff"].dropna().to_numpy(dtype=float)) * step_h
        end = day.horizon * step_h
        x = np.concatenate([[0.0], t, [end]])
        y = np.concatenate([[0], np.arange(1, len(t) + 1), [len(t)]]).astype(float)
        series.append((f"Day {day.day}", x, y))
    cumulative = _charts.step_chart(
        series,
        title=f"Orders fulfilled over the day: {run.label}",
        xlabel="Hour of the day",
        ylabel="Orders fulfilled (cumulative)",
    )
    names = [f"Robot {i + 1}" for i in range(run.robots)]
    per_robot = []
    for what, ylabel, colour in (
        ("fulfilled", "Orders fulfilled per day", _charts.PALETTE[0]),
        ("distance", "Distance per day (moves)", _charts.PALETTE[1]),
    ):
        data = np.array([getattr(d, what) for d in run.days], dtype=float)
        err = data.std(axis=0, ddof=1).tolist() if len(data) > 1 else None
        per_robot.append(
            _charts.bar_chart(
                names,
                data.mean(axis=0).tolist(),
                err,
                title=f"{ylabel}, mean over {len(data)} day(s)",
                xlabel="Robot",
                ylabel=ylabel,
                colour=colour,
                width=480,
                ticks=[str(i + 1) for i in range(run.robots)],
            )
        )
    per_robot_svg = _side_by_side(per_robot)
    charts = {"cumulative_orders.svg": cumulative, "per_robot.svg": per_robot_svg}
    files = [
        ("cumulative_orders.svg", "Orders fulfilled over the day", cumulative.encode()),
        ("per_robot.svg", "Per robot, mean over days", per_robot_svg.encode()),
    ]
    availability = _availability_chart(run)
    if availability is not None:
        charts["availability.svg"] = availability
        files.append(("availability.svg", "Fleet availability over the day", availability.encode()))
    maps = floor_maps(run, layout)
    if maps is not None:
        files += [(f"{h.key}.png", h.title, h.png) for h in maps.fleet]
    return Figures(files, charts, maps)


def _availability_chart(run: RunResult) -> str | None:
    """Share of the fleet working, idle, charging, failed and handling, hour by hour.

    From each day's ``availability`` trace (:mod:`whsim.operations`), the mean
    over the days; None when the scenario uses no operations feature.
    """
    tables = [d.traces["availability"] for d in run.days if "availability" in d.traces]
    if not tables:
        return None
    hours = min(len(t) for t in tables)
    states = [c for c in tables[0].columns if c != "hour"]
    counts = np.mean([t[states].to_numpy(dtype=float)[:hours] for t in tables], axis=0)
    share = counts / np.maximum(counts.sum(axis=1, keepdims=True), 1.0)
    x = np.arange(hours + 1, dtype=float)
    series = [
        (name, x, np.concatenate([share[:, k], share[-1:, k]])) for k, name in enumerate(states)
    ]
    return _charts.step_chart(
        series,
        title=f"Fleet availability over the day, mean over {len(tables)} day(s): {run.label}",
        xlabel="Hour of the day",
        ylabel="Share of robot time",
    )


def _side_by_side(svgs: list[str]) -> str:
    """Standalone SVG charts placed left to right in one SVG (one file for Markdown)."""
    sizes = [tuple(map(float, _VIEWBOX.search(x).groups())) for x in svgs]  # type: ignore[union-attr]
    parts, x = [], 0.0
    for svg, (w, _) in zip(svgs, sizes, strict=True):
        parts.append(svg.replace(_SVG_OPEN, f'<svg x="{x:.0f}"', 1))
        x += w
    height = max(h for _, h in sizes)
    return (
        f'{_SVG_OPEN} viewBox="0 0 {x:.0f} {height:.0f}" width="{x:.0f}" height="{height:.0f}">'
        + "".join(parts)
        + "</svg>"
    )


_SVG_OPEN = '<svg xmlns="http://www.w3.org/2000/svg" class="chart"'
_VIEWBOX = re.compile(r'viewBox="0 0 (\S+) (\S+)"')
