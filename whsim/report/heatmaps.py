"""Floor heatmaps of a run: order arrivals, robot visits, congestion.

Each heatmap is a small PNG encoded here from the grid (one coloured square
per cell, no matplotlib: a few milliseconds, see :mod:`whsim.report.charts`
for why). Values are **means per day over every finished day**, so a 3-day
run shows its whole run, not a chosen day, and runs of different lengths read
on the same scale.

Panels:

* fleet level, each on its own colour scale: order arrivals, visits of all
  robots, and (when the days recorded it) congestion, the blocked steps per
  cell;
* per robot, all on **one shared colour scale** (so a brighter cell is a
  busier cell whichever robot it belongs to): every robot up to
  :data:`MAX_ROBOT_PANELS`, else the :data:`TOP_ROBOTS` robots that moved
  most, in a grid of small panels that wraps with the page.

In the HTML report each panel answers a hover with its cell and value (an
inline script reads the grids from embedded JSON); blocked cells are grey,
entrances outlined in red, robots frozen at the end of a day marked with a
cyan cross on the congestion map.
"""

from __future__ import annotations

import html
import json
import struct
import zlib
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from whsim.layout import Layout
    from whsim.metrics import RunResult

__all__ = [
    "COLORMAPS",
    "MAX_ROBOT_PANELS",
    "TOP_ROBOTS",
    "FloorMaps",
    "Heatmap",
    "floor_maps",
    "heatmap_png",
    "heatmaps_html",
]

MAX_ROBOT_PANELS = 24
"""Fleets up to this size get one panel per robot; larger ones the top movers."""

TOP_ROBOTS = 12
"""Robot panels shown for a fleet larger than :data:`MAX_ROBOT_PANELS`."""

MAX_TOOLTIP_CELLS = 200_000
"""Cells of robot panels whose values the HTML embeds for hover (fleet panels always)."""

_VIRIDIS = (
    "#440154 #48186a #472d7b #424086 #3b528b #33638d #2c728e #26828e #21918c "
    "#1fa088 #28ae80 #3fbc73 #5ec962 #84d44b #addc30 #d8e219 #fde725"
)
_INFERNO = (
    "#000004 #0b0724 #210c4a #3d0965 #57106e #71196e #8a226a #a32c61 #bc3754 "
    "#d24644 #e45a31 #f1731d #f98e09 #fcac11 #f9cb35 #f2ea69 #fcffa4"
)
COLORMAPS = {"viridis": _VIRIDIS.split(" "), "inferno": _INFERNO.split(" ")}
"""matplotlib's colormaps sampled at 17 stops (interpolated linearly between them)."""

_BLOCKED = (217, 217, 217)
_ENTRANCE = (230, 0, 0)
_FROZEN = (0, 230, 230)


def _lut(name: str) -> np.ndarray:
    """A 256 x 3 uint8 colour table of ``name``."""
    stops = np.array([[int(h[i : i + 2], 16) for i in (1, 3, 5)] for h in COLORMAPS[name]], float)
    x = np.linspace(0.0, 1.0, len(stops))
    t = np.linspace(0.0, 1.0, 256)
    lut = np.stack([np.interp(t, x, stops[:, k]) for k in range(3)], axis=1)
    return lut.round().astype(np.uint8)


def _png(rgb: np.ndarray) -> bytes:
    """PNG bytes of an ``(h, w, 3)`` uint8 image (8-bit RGB, no filter)."""
    h, w, _ = rgb.shape
    raw = np.concatenate([np.zeros((h, 1), np.uint8), rgb.reshape(h, w * 3)], axis=1)

    def chunk(tag: bytes, data: bytes) -> bytes:
        crc = zlib.crc32(tag + data) & 0xFFFFFFFF
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", crc)

    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
        + chunk(b"IDAT", zlib.compress(raw.tobytes(), 6))
        + chunk(b"IEND", b"")
    )


def cell_pixels(shape: tuple[int, int]) -> int:
    """Pixels per cell side: about 420 px across the wider side, 2 to 28 px per cell."""
    rows, cols = shape
    return int(np.clip(round(420 / max(cols, 1.6 * rows, 1)), 2, 28))


def heatmap_png(
    grid: np.ndarray,
    *,
    vmax: float,
    cmap: str = "viridis",
    entrances: np.ndarray | None = None,
    crosses: np.ndarray | None = None,
    scale: int | None = None,
) -> bytes:
    """A heatmap of a ``(rows, cols)`` grid (NaN = blocked cell) as PNG bytes.

    Args:
        grid: Values per cell; NaN cells are drawn grey.
        vmax: The value drawn in the colormap's top colour (0 the bottom one),
            so panels given the same ``vmax`` share one colour scale.
        cmap: A key of :data:`COLORMAPS`.
        entrances: ``(k, 2)`` ``(row, col)`` cells outlined in red.
        crosses: ``(k, 2)`` ``(row, col)`` cells marked with a cyan cross.
        scale: Pixels per cell (default :func:`cell_pixels`).
    """
    s = scale or cell_pixels(grid.shape)
    lut = _lut(cmap)
    blocked = ~np.isfinite(grid)
    level = np.where(blocked, 0.0, grid) / (vmax if vmax > 0 else 1.0)
    idx = np.clip((level * 255).round(), 0, 255).astype(np.int64)
    cells = lut[idx]
    cells[blocked] = _BLOCKED
    img = np.repeat(np.repeat(cells, s, axis=0), s, axis=1)
    line = max(1, s // 7) if s < 8 else max(2, s // 6)
    for r, c in entrances if entrances is not None else ():
        y, x = int(r) * s, int(c) * s
        block = img[y : y + s, x : x + s]
        block[:line, :] = block[-line:, :] = _ENTRANCE
        block[:, :line] = block[:, -line:] = _ENTRANCE
    if crosses is not None and s >= 4:
        k = np.arange(s)
        for r, c in crosses:
            block = img[int(r) * s : (int(r) + 1) * s, int(c) * s : (int(c) + 1) * s]
            block[k, k] = block[k, s - 1 - k] = _FROZEN
    return _png(img)


@dataclass(frozen=True)
class Heatmap:
    """One panel: a file stem, a title, the grid of means and its colour scale top."""

    key: str
    title: str
    grid: np.ndarray
    vmax: float
    cmap: str
    png: bytes


@dataclass(frozen=True)
class FloorMaps:
    """The run's heatmaps and what the report says about them.

    Attributes:
        days: The day numbers the means are over.
        fleet: Arrivals, all robots' visits and congestion (if recorded).
        robots: The robot panels (shared colour scale ``robot_vmax``).
        robot_note: Which robots the panels show, and why.
        robot_vmax: The top of the robots' shared colour scale.
        frozen: Whether the congestion map marks robots frozen at a day's end.
    """

    days: list[int]
    fleet: list[Heatmap]
    robots: list[Heatmap]
    robot_note: str
    robot_vmax: float
    frozen: bool = False

    def days_text(self) -> str:
        """``"mean per day over the 3 finished days (days 1-3)"`` and the like."""
        n = len(self.days)
        if n == 1:
            return f"day {self.days[0]} (the only finished day)"
        span = (
            f"days {self.days[0]}\u2013{self.days[-1]}"
            if self.days == list(range(self.days[0], self.days[-1] + 1))
            else "days " + ", ".join(map(str, self.days))
        )
        return f"mean per day over all {n} finished days ({span})"


def _mean(arrays: Sequence[np.ndarray]) -> np.ndarray:
    """Element-wise mean of the days' arrays (summed in place: no stack of all days)."""
    total = np.array(arrays[0], dtype=float)
    for a in arrays[1:]:
        total += a
    return total / len(arrays)


def floor_maps(run: RunResult, layout: Layout) -> FloorMaps | None:
    """The heatmaps of ``run`` (None for a run with no finished day)."""
    if not run.days:
        return None
    ent = layout.coords[layout.entrances]
    s = cell_pixels(layout.shape)

    def panel(
        key: str,
        title: str,
        values: np.ndarray,
        cmap: str = "viridis",
        vmax: float | None = None,
        crosses: np.ndarray | None = None,
    ) -> Heatmap:
        grid = layout.to_grid(values)
        top = float(np.nanmax(grid)) if vmax is None and np.isfinite(grid).any() else vmax or 0.0
        png = heatmap_png(grid, vmax=top, cmap=cmap, entrances=ent, crosses=crosses, scale=s)
        return Heatmap(key, title, grid, top, cmap, png)

    days = run.days
    visits = _mean([d.visits for d in days])  # (robots, cells)
    arrivals = _mean([d.arrivals_by_cell for d in days])
    fleet = [
        panel("heatmap_arrivals", "Order arrivals per cell", arrivals),
        panel("heatmap_visits", f"Visits, all {visits.shape[0]} robots", visits.sum(axis=0)),
    ]
    recorded = [d for d in days if len(d.blocked_by_cell) == layout.n_cells]
    crosses = None
    if recorded:
        frozen = [d.frozen_cells for d in recorded if len(d.frozen_cells)]
        crosses = np.unique(np.concatenate(frozen), axis=0) if frozen else None
        title = "Congestion: blocked steps per cell"
        if len(recorded) < len(days):
            title += f" ({len(recorded)} of {len(days)} days recorded it)"
        blocked = _mean([d.blocked_by_cell for d in recorded])
        fleet.append(panel("congestion", title, blocked, "inferno", crosses=crosses))
    n = visits.shape[0]
    moves = visits.sum(axis=1)
    if n <= MAX_ROBOT_PANELS:
        chosen = list(range(n))
        note = f"every robot ({n}), one colour scale for all"
    else:
        # Most moves first, ties to the lower id (deterministic order).
        chosen = sorted(np.lexsort((np.arange(n), -moves))[:TOP_ROBOTS].tolist())
        note = (
            f"the {TOP_ROBOTS} robots of {n} that moved most (a panel per robot stops being "
            f"readable past {MAX_ROBOT_PANELS}; every robot is in the all-robots panel above "
            "and in robots.csv), one colour scale for all"
        )
    vmax = float(visits[chosen].max()) if chosen else 0.0
    robots = [
        panel(f"robot_{i + 1}", f"Robot {i + 1} ({moves[i]:.0f} moves/day)", visits[i], vmax=vmax)
        for i in chosen
    ]
    return FloorMaps([d.day for d in days], fleet, robots, note, vmax, crosses is not None)


def _number(v: float) -> str:
    """``5,717`` or ``0.42``: the top of a colour bar."""
    return f"{v:,.0f}" if abs(v) >= 100 else f"{v:.3g}"


def _colour_bar(cmap: str, vmax: float, unit: str) -> str:
    stops = ", ".join(COLORMAPS[cmap])
    return (
        f'<div class="cbar"><span>0</span><span class="ramp" style="background: '
        f'linear-gradient(to right, {stops})"></span>'
        f"<span>{_number(vmax)} {html.escape(unit)}</span></div>"
    )


def _figure(h: Heatmap, data_uri: str, unit: str | None) -> str:
    rows, cols = h.grid.shape
    cbar = _colour_bar(h.cmap, h.vmax, unit) if unit is not None else ""
    cap = html.escape(h.title)
    return (
        f'<figure class="heat"><img class="heat" src="{data_uri}" alt="{cap}" '
        f'data-heat="{h.key}" data-rows="{rows}" data-cols="{cols}">'
        f"<figcaption>{cap}</figcaption>{cbar}</figure>"
    )


_UNITS = {
    "heatmap_arrivals": "orders/day",
    "heatmap_visits": "moves/day",
    "congestion": "blocked steps/day",
}

TOOLTIP_JS = """
(function () {
  var data = JSON.parse(document.getElementById('heat-data').textContent);
  var tip = document.createElement('div');
  tip.className = 'heat-tip';
  document.body.appendChild(tip);
  document.querySelectorAll('img[data-heat]').forEach(function (img) {
    var values = data[img.dataset.heat];
    if (!values) return;
    var rows = +img.dataset.rows, cols = +img.dataset.cols;
    img.addEventListener('mousemove', function (e) {
      var c = Math.min(cols - 1, Math.floor(e.offsetX / img.clientWidth * cols));
      var r = Math.min(rows - 1, Math.floor(e.offsetY / img.clientHeight * rows));
      var v = values[r * cols + c];
      tip.textContent = 'row ' + r + ', col ' + c + ': ' + (v === null ? 'blocked' : v);
      tip.style.left = (e.clientX + 12) + 'px';
      tip.style.top = (e.clientY + 12) + 'px';
      tip.style.display = 'block';
    });
    img.addEventListener('mouseleave', function () { tip.style.display = 'none'; });
  });
})();
"""
"""Hover read-out of a heatmap cell: its (row, col) and mean value."""


def _grid_json(grid: np.ndarray) -> list[float | None]:
    """The grid's cells row by row, two decimals, None for blocked cells (JSON null)."""
    flat = grid.ravel()
    finite = np.isfinite(flat)
    out: list[float | None] = np.round(np.where(finite, flat, 0.0), 2).tolist()
    for i in np.flatnonzero(~finite).tolist():
        out[i] = None
    return out


def heatmaps_html(maps: FloorMaps, data_uri) -> str:
    """The HTML section of the heatmaps (``data_uri(png) -> str`` embeds each PNG)."""
    data = {h.key: _grid_json(h.grid) for h in maps.fleet}
    cells = sum(h.grid.size for h in maps.robots)
    if cells <= MAX_TOOLTIP_CELLS:
        data.update({h.key: _grid_json(h.grid) for h in maps.robots})
    marks = "; cyan cross: a robot frozen at the end of a day" if maps.frozen else ""
    out = [
        f'<p class="note">Values are the {html.escape(maps.days_text())}. Hover a cell for '
        f"its value. Grey: blocked cells; red outline: entrances{marks}.</p>",
        '<div class="heat-grid fleet">',
        *(_figure(h, data_uri(h.png), _UNITS.get(h.key, "")) for h in maps.fleet),
        "</div>",
        "<h3>Per robot: visits per cell</h3>",
        f'<p class="note">Panels of {html.escape(maps.robot_note)}:</p>',
        _colour_bar("viridis", maps.robot_vmax, "moves/day"),
        '<div class="heat-grid robots">',
        *(_figure(h, data_uri(h.png), None) for h in maps.robots),
        "</div>",
        # "</" cannot occur in the JSON of numbers and null, so the script stays closed.
        f'<script type="application/json" id="heat-data">{json.dumps(data)}</script>',
        f"<script>{TOOLTIP_JS}</script>",
    ]
    return "\n".join(out)
