"""The reports' charts as SVG text, drawn without matplotlib.

Why SVG and not matplotlib PNGs: a report is rewritten after every simulated
day, and matplotlib costs about a second per figure (text layout, Agg
rendering), more than the tables and far more than the 10 % of a day's
simulation a report may cost (issue 14). These charts are string building:
milliseconds each. They are vector (sharp at any zoom), open in a browser,
in GitHub's Markdown view as ``![](chart.svg)``, and inline in the HTML
report, where each mark's ``<title>`` gives its exact figures on hover.

Every chart is a standalone ``<svg xmlns=...>`` element; every text that
comes from a user (policy labels) is escaped.
"""

from __future__ import annotations

import html
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = [
    "PALETTE",
    "Interval",
    "bar_chart",
    "dot_whisker",
    "nice_ticks",
    "step_chart",
]

PALETTE = (
    "#1f77b4",
    "#ff7f0e",
    "#2ca02c",
    "#d62728",
    "#9467bd",
    "#8c564b",
    "#e377c2",
    "#7f7f7f",
    "#bcbd22",
    "#17becf",
)
"""Line colours (matplotlib's ``tab10``), cycled."""

_FONT = 'font-family="system-ui, sans-serif" font-size="12"'
_CHAR_W = 6.6
"""Approximate width of one 12 px character, for margins that fit the labels."""


@dataclass(frozen=True)
class Interval:
    """One row of a dot-and-whisker chart: a label, a point and its interval.

    ``low``/``high`` NaN draw the dot without a whisker (an interval of one day).
    """

    label: str
    mean: float
    low: float = math.nan
    high: float = math.nan


def _esc(text: object) -> str:
    return html.escape(str(text), quote=True)


def _fmt(value: float) -> str:
    """A tick or tooltip number: no trailing ``.0``, thousands unseparated."""
    if not math.isfinite(value):
        return ""
    if abs(value) >= 100 or float(value).is_integer():
        return f"{value:.0f}"
    return f"{value:.3g}" if abs(value) < 1 else f"{value:.1f}"


def nice_ticks(lo: float, hi: float, n: int = 5) -> list[float]:
    """About ``n`` round tick values covering ``[lo, hi]`` (steps of 1, 2 or 5 x 10^k)."""
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return [0.0]
    if hi <= lo:
        hi = lo + 1.0
    raw = (hi - lo) / max(n, 1)
    mag = 10.0 ** math.floor(math.log10(raw))
    step = next(m * mag for m in (1, 2, 5, 10) if m * mag >= raw)
    first = math.floor(lo / step) * step
    ticks = []
    k = 0
    while first + k * step <= hi + step * 1e-9:
        ticks.append(round(first + k * step, 12))
        k += 1
    return ticks


def _svg(width: float, height: float, title: str, parts: list[str]) -> str:
    return (
        f'<svg xmlns="http://www.w3.org/2000/svg" class="chart" role="img" '
        f'viewBox="0 0 {width:.0f} {height:.0f}" width="{width:.0f}" height="{height:.0f}" '
        f"{_FONT}><title>{_esc(title)}</title>"
        f'<rect width="100%" height="100%" fill="#fff"/>' + "".join(parts) + "</svg>"
    )


class _Scale:
    """A linear map from data to pixels."""

    def __init__(self, lo: float, hi: float, px_lo: float, px_hi: float) -> None:
        self.lo, self.hi = lo, hi if hi > lo else lo + 1.0
        self.px_lo, self.px_hi = px_lo, px_hi

    def __call__(self, v: float) -> float:
        return self.px_lo + (v - self.lo) / (self.hi - self.lo) * (self.px_hi - self.px_lo)


def _range(values: Sequence[float], *, zero: bool) -> tuple[float, float]:
    """Axis limits around the finite ``values`` (with 0 in them when ``zero``), padded."""
    finite = [v for v in values if math.isfinite(v)]
    lo, hi = (min(finite), max(finite)) if finite else (0.0, 1.0)
    if zero:
        lo, hi = min(lo, 0.0), max(hi, 0.0)
    pad = (hi - lo) * 0.06 or max(abs(hi) * 0.05, 1.0)
    return lo - pad, hi + pad


def step_chart(
    series: Sequence[tuple[str, np.ndarray, np.ndarray]],
    *,
    title: str,
    xlabel: str,
    ylabel: str,
    width: int = 760,
    height: int = 320,
) -> str:
    """Step lines (``where="post"``), one per series, with a legend on the right.

    Args:
        series: ``(label, x, y)``; ``x`` ascending.
        title: Shown above the plot.
        xlabel: Axis label.
        ylabel: Axis label.
        width: Pixels.
        height: Pixels.
    """
    xs = [float(v) for _, x, _ in series for v in (x[:1].tolist() + x[-1:].tolist())]
    ys = [float(v) for _, _, y in series for v in (y.min(initial=0), y.max(initial=0))]
    x_lo, x_hi = (min(xs), max(xs)) if xs else (0.0, 1.0)
    legend_w = 90 if len(series) <= 12 else 0
    left, right, top, bottom = 64, width - 16 - legend_w, 30, height - 42
    sx = _Scale(x_lo, x_hi, left, right)
    y_hi = max(ys) if ys else 1.0
    sy = _Scale(0.0, y_hi * 1.04 or 1.0, bottom, top)
    parts = [_axes(sx, sy, nice_ticks(x_lo, x_hi, 8), nice_ticks(0.0, y_hi, 5))]
    for k, (label, x, y) in enumerate(series):
        colour = PALETTE[k % len(PALETTE)]
        if not len(x):
            continue
        px, py = _pixel_steps(sx, sy, np.asarray(x, float), np.asarray(y, float))
        d = [f"M{px[0]:.1f},{py[0]:.1f}"]
        d += [f"H{a:.1f}V{b:.1f}" for a, b in zip(px[1:], py[1:], strict=True)]
        parts.append(
            f'<path d="{"".join(d)}" fill="none" stroke="{colour}" stroke-width="1.6">'
            f"<title>{_esc(label)}: {_fmt(float(y[-1]))} at the end</title></path>"
        )
        if legend_w:
            ly = top + 8 + 16 * k
            parts.append(
                f'<line x1="{right + 10}" x2="{right + 26}" y1="{ly}" y2="{ly}" '
                f'stroke="{colour}" stroke-width="2"/>'
                f'<text x="{right + 30}" y="{ly + 4}">{_esc(label)}</text>'
            )
    parts.append(_labels(width, height, title, xlabel, ylabel, (left + right) / 2))
    return _svg(width, height, title, parts)


def _pixel_steps(
    sx: _Scale, sy: _Scale, x: np.ndarray, y: np.ndarray
) -> tuple[list[float], list[float]]:
    """The step line's corners, at most one per pixel column.

    A day has thousands of drop-offs and the plot a few hundred pixels: the
    value each pixel column ends at draws the same picture at a fraction of
    the text.
    """
    px = sx.px_lo + (x - sx.lo) / (sx.hi - sx.lo) * (sx.px_hi - sx.px_lo)
    col = np.floor(px).astype(np.int64)
    last = np.flatnonzero(np.r_[col[1:] != col[:-1], True])  # last point of each column
    keep = np.unique(np.r_[0, last])
    py = sy.px_lo + (y[keep] - sy.lo) / (sy.hi - sy.lo) * (sy.px_hi - sy.px_lo)
    return px[keep].tolist(), py.tolist()


def _axes(sx: _Scale, sy: _Scale, xticks: list[float], yticks: list[float]) -> str:
    """Frame, grid lines and tick labels of an x/y plot."""
    out = [
        f'<rect x="{sx.px_lo:.1f}" y="{sy.px_hi:.1f}" width="{sx.px_hi - sx.px_lo:.1f}" '
        f'height="{sy.px_lo - sy.px_hi:.1f}" fill="none" stroke="#999"/>'
    ]
    for t in yticks:
        y = sy(t)
        if sy.px_hi - 0.5 <= y <= sy.px_lo + 0.5:
            out.append(
                f'<line x1="{sx.px_lo:.1f}" x2="{sx.px_hi:.1f}" y1="{y:.1f}" y2="{y:.1f}" '
                f'stroke="#e5e5e5"/><text x="{sx.px_lo - 6:.1f}" y="{y + 4:.1f}" '
                f'text-anchor="end">{_fmt(t)}</text>'
            )
    for t in xticks:
        x = sx(t)
        if sx.px_lo - 0.5 <= x <= sx.px_hi + 0.5:
            out.append(
                f'<line x1="{x:.1f}" x2="{x:.1f}" y1="{sy.px_lo:.1f}" y2="{sy.px_lo + 4:.1f}" '
                f'stroke="#999"/><text x="{x:.1f}" y="{sy.px_lo + 17:.1f}" '
                f'text-anchor="middle">{_fmt(t)}</text>'
            )
    return "".join(out)


def _labels(width: float, height: float, title: str, xlabel: str, ylabel: str, mid: float) -> str:
    return (
        f'<text x="{width / 2:.0f}" y="18" text-anchor="middle" font-weight="600">'
        f"{_esc(title)}</text>"
        f'<text x="{mid:.0f}" y="{height - 6:.0f}" text-anchor="middle">{_esc(xlabel)}</text>'
        f'<text transform="translate(14 {height / 2:.0f}) rotate(-90)" text-anchor="middle">'
        f"{_esc(ylabel)}</text>"
    )


def dot_whisker(
    rows: Sequence[Interval],
    *,
    title: str,
    xlabel: str,
    zero: bool = True,
    width: int = 760,
    note: str | None = None,
) -> str:
    """One row per label: a dot at ``mean`` and a whisker from ``low`` to ``high``.

    Horizontal, so that labels of any length are read in full (the left margin
    grows with the longest label, and the chart with it).

    Args:
        rows: The points, top to bottom.
        title: Shown above the plot.
        xlabel: Axis label.
        zero: Draw and include the zero line (for differences); False lets
            the axis hug the data, so that close means stay apart.
        width: Pixels of the plot area and margins (grown for long labels).
        note: A line under the axis label (e.g. "the axis does not start at 0").
    """
    label_w = min(max((len(r.label) for r in rows), default=4) * _CHAR_W + 16, 520)
    width = int(max(width, label_w + 360))
    row_h = 26
    top, left, right = 30, label_w, width - 24
    bottom = top + row_h * max(len(rows), 1)
    height = bottom + (58 if note else 42)
    values = [v for r in rows for v in (r.mean, r.low, r.high)]
    lo, hi = _range(values, zero=zero)
    sx = _Scale(lo, hi, left, right)
    sy = _Scale(0.0, 1.0, bottom, top)  # only the frame uses it
    parts = [_axes(sx, sy, nice_ticks(lo, hi, 6), [])]
    if zero and lo < 0 < hi:
        x0 = sx(0.0)
        parts.append(
            f'<line x1="{x0:.1f}" x2="{x0:.1f}" y1="{top}" y2="{bottom}" stroke="#444" '
            f'stroke-dasharray="4 3"/>'
        )
    for k, r in enumerate(rows):
        y = top + row_h * (k + 0.5)
        tip = f"{r.label}: {_fmt(r.mean)}"
        if math.isfinite(r.low) and math.isfinite(r.high):
            tip += f" [{_fmt(r.low)}, {_fmt(r.high)}]"
            parts.append(
                f'<line x1="{sx(r.low):.1f}" x2="{sx(r.high):.1f}" y1="{y:.1f}" y2="{y:.1f}" '
                f'stroke="#1f77b4" stroke-width="2"/>'
            )
            for end in (r.low, r.high):
                parts.append(
                    f'<line x1="{sx(end):.1f}" x2="{sx(end):.1f}" y1="{y - 5:.1f}" '
                    f'y2="{y + 5:.1f}" stroke="#1f77b4" stroke-width="2"/>'
                )
        if math.isfinite(r.mean):
            parts.append(
                f'<circle cx="{sx(r.mean):.1f}" cy="{y:.1f}" r="4.5" fill="#1f77b4">'
                f"<title>{_esc(tip)}</title></circle>"
            )
        parts.append(
            f'<text x="{left - 8:.1f}" y="{y + 4:.1f}" text-anchor="end">{_esc(r.label)}</text>'
        )
    parts.append(
        f'<text x="{width / 2:.0f}" y="18" text-anchor="middle" font-weight="600">'
        f"{_esc(title)}</text>"
        f'<text x="{(left + right) / 2:.0f}" y="{bottom + 34}" text-anchor="middle">'
        f"{_esc(xlabel)}</text>"
    )
    if note:
        parts.append(
            f'<text x="{(left + right) / 2:.0f}" y="{bottom + 50}" text-anchor="middle" '
            f'fill="#555">{_esc(note)}</text>'
        )
    return _svg(width, height, title, parts)


def bar_chart(
    labels: Sequence[str],
    values: Sequence[float],
    errors: Sequence[float] | None = None,
    *,
    title: str,
    xlabel: str,
    ylabel: str,
    colour: str = PALETTE[0],
    width: int = 560,
    height: int = 280,
    ticks: Sequence[str] | None = None,
) -> str:
    """Vertical bars from zero with optional error bars (e.g. one per robot).

    ``labels`` name the bars in their hover text; ``ticks`` (default: the
    labels) under the axis, thinned to about 20 so that a fleet of hundreds
    stays legible.
    """
    ticks = labels if ticks is None else ticks
    n = len(values)
    left, right, top, bottom = 60, width - 14, 30, height - 42
    y_hi = max([v + (errors[i] if errors else 0.0) for i, v in enumerate(values)], default=1.0)
    sy = _Scale(0.0, (y_hi or 1.0) * 1.05, bottom, top)
    sx = _Scale(0.0, float(max(n, 1)), left, right)
    parts = [_axes(sx, sy, [], nice_ticks(0.0, y_hi, 5))]
    slot = (right - left) / max(n, 1)
    every = max(1, math.ceil(n / 20))
    for i, v in enumerate(values):
        x = sx(i) + slot * 0.15
        tip = f"{labels[i]}: {_fmt(v)}"
        if errors:
            tip += f" \u00b1 {_fmt(errors[i])}"
        parts.append(
            f'<rect x="{x:.1f}" y="{sy(v):.1f}" width="{slot * 0.7:.1f}" '
            f'height="{max(bottom - sy(v), 0):.1f}" fill="{colour}"><title>{_esc(tip)}</title>'
            "</rect>"
        )
        if errors and errors[i] > 0:
            cx = x + slot * 0.35
            parts.append(
                f'<line x1="{cx:.1f}" x2="{cx:.1f}" y1="{sy(v - errors[i]):.1f}" '
                f'y2="{sy(v + errors[i]):.1f}" stroke="#333"/>'
            )
        if i % every == 0:
            parts.append(
                f'<text x="{x + slot * 0.35:.1f}" y="{bottom + 15}" text-anchor="middle" '
                f'font-size="10">{_esc(ticks[i])}</text>'
            )
    parts.append(_labels(width, height, title, xlabel, ylabel, (left + right) / 2))
    return _svg(width, height, title, parts)
