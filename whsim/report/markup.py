"""Markup of the reports: Markdown and HTML tables, the page shell and its style.

Every string that can come from a user (a scenario name, a policy label, a
description) is escaped here: Markdown cells by :func:`md_escape`, HTML by
:func:`html.escape`. Tables sit in a scrolling box (``.table-wrap``), so a
wide one (the seed tables of a 50-robot fleet) never widens the page.
"""

from __future__ import annotations

import base64
import contextlib
import html
import math
import re
from collections.abc import Iterable, Iterator, Mapping
from typing import Any

import numpy as np
import pandas as pd

__all__ = [
    "HTML_STYLE",
    "cell_text",
    "cells_once",
    "html_figure",
    "html_page",
    "html_paragraphs",
    "html_table",
    "markdown_table",
    "md_escape",
]


def cell_text(value: Any, fmt: str) -> str:
    """One table cell's text: integers as is, floats by ``fmt`` (NaN empty), bools spelt."""
    if value is None:
        return ""
    if isinstance(value, (bool, np.bool_)):
        return str(bool(value))
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        return "" if math.isnan(value) else fmt % value
    return str(value)


_NUMBER_TEXT = re.compile(r"-?\d[\d,]*(\.\d+)?%?")
"""A preformatted number (``12``, ``-3.25``, ``0.4%``): right-aligned like numbers."""


_CELLS: dict[tuple, tuple[pd.DataFrame, tuple]] | None = None
"""``(id(df), formats) -> (df, its cells)`` while :func:`cells_once` is active
(the frame is held, so its id is not reused meanwhile)."""


@contextlib.contextmanager
def cells_once() -> Iterator[None]:
    """Within: each frame's cells are formatted once for every table made of it.

    A report shows each table twice (``report.md`` and ``report.html``), and
    turning the cells into text is most of a table's cost. The frames must
    not change meanwhile, which holds while one report is written. Nested
    uses share the outer one's cells.
    """
    global _CELLS
    if _CELLS is not None:
        yield
        return
    _CELLS = {}
    try:
        yield
    finally:
        _CELLS = None


def _table_cells(
    df: pd.DataFrame, float_format: str, formats: Mapping[str, str] | None
) -> tuple[list[str], list[list[tuple[str, bool]]]]:
    if _CELLS is None:
        return _format_cells(df, float_format, formats)
    key = (id(df), float_format, tuple(sorted((formats or {}).items())))
    hit = _CELLS.get(key)
    if hit is None:
        hit = _CELLS[key] = (df, _format_cells(df, float_format, formats))
    return hit[1]


def _format_cells(
    df: pd.DataFrame, float_format: str, formats: Mapping[str, str] | None
) -> tuple[list[str], list[list[tuple[str, bool]]]]:
    formats = formats or {}
    header = [str(c) for c in df.columns]
    body = []
    # Columns to lists, then rows by zip: itertuples falls back to one slow
    # indexing call per row past 254 columns (the seed tables of 500 robots).
    columns = [df.iloc[:, i].tolist() for i in range(df.shape[1])]
    rows = zip(*columns, strict=True) if columns else ([] for _ in range(len(df)))
    for row in rows:
        cells = []
        for col, v in zip(df.columns, row, strict=True):
            numeric = isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(
                v, (bool, np.bool_)
            )
            numeric = numeric or (isinstance(v, str) and _NUMBER_TEXT.fullmatch(v) is not None)
            cells.append((cell_text(v, formats.get(str(col), float_format)), numeric))
        body.append(cells)
    return header, body


def md_escape(text: str, *, cell: bool = False) -> str:
    """Make a user string inert in Markdown: no raw HTML, no table breaks.

    Backslash-escapes ``\\`` and ``<`` (so no tag can start), and in a table
    cell also ``|`` and newlines.
    """
    text = str(text).replace("\\", "\\\\").replace("<", "\\<")
    if cell:
        text = text.replace("|", "\\|").replace("\r", " ").replace("\n", " ")
    return text


def markdown_table(
    df: pd.DataFrame, *, float_format: str = "%.2f", formats: Mapping[str, str] | None = None
) -> str:
    """A GitHub-flavoured Markdown table of ``df`` (index not shown).

    Args:
        df: The frame.
        float_format: printf format of float cells (NaN prints empty).
        formats: Per-column float formats overriding ``float_format``.
    """
    header, body = _table_cells(df, float_format, formats)
    numeric_col = [bool(body) and all(r[i][1] for r in body) for i in range(len(header))]
    lines = [
        "| " + " | ".join(md_escape(h, cell=True) for h in header) + " |",
        "|" + "|".join("---:" if n else "---" for n in numeric_col) + "|",
    ]
    lines += ["| " + " | ".join(md_escape(t, cell=True) for t, _ in r) + " |" for r in body]
    return "\n".join(lines)


def html_table(
    df: pd.DataFrame,
    *,
    float_format: str = "%.2f",
    formats: Mapping[str, str] | None = None,
    caption: str | None = None,
) -> str:
    """An HTML table of ``df`` with every header and cell escaped.

    Args:
        df: The frame (index not shown).
        float_format: printf format of float cells (NaN prints empty).
        formats: Per-column float formats overriding ``float_format``.
        caption: Optional caption (escaped).
    """
    header, body = _table_cells(df, float_format, formats)
    # The box scrolls, not the page: a table wider than the page stays inside it.
    out = ['<div class="table-wrap"><table>']
    if caption:
        out.append(f"<caption>{html.escape(caption)}</caption>")
    out.append(
        "<thead><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in header) + "</tr></thead>"
    )
    out.append("<tbody>")
    for r in body:
        out.append(
            "<tr>"
            + "".join(
                f'<td class="num">{html.escape(t)}</td>' if num else f"<td>{html.escape(t)}</td>"
                for t, num in r
            )
            + "</tr>"
        )
    out.append("</tbody></table></div>")
    return "\n".join(out)


HTML_STYLE = """
body { font-family: system-ui, -apple-system, "Segoe UI", sans-serif; margin: 2rem auto;
       max-width: 1200px; padding: 0 1rem; color: #222; line-height: 1.45; }
.table-wrap { max-width: 100%; overflow-x: auto; }
.table-wrap table { margin: 0.4rem 0 0.8rem; }
svg.chart { max-width: 100%; height: auto; display: block; }
figure.chart { margin: 1rem 0; }
.heat-grid { display: grid; gap: 0.8rem; margin: 0.6rem 0 1rem; }
.heat-grid.fleet { grid-template-columns: repeat(auto-fill, minmax(320px, 1fr)); }
.heat-grid.robots { grid-template-columns: repeat(auto-fill, minmax(170px, 1fr)); }
.heat-grid figure { margin: 0; }
img.heat { width: 100%; height: auto; image-rendering: pixelated; border: 1px solid #ccc;
           cursor: crosshair; }
.cbar { display: flex; align-items: center; gap: 0.4rem; font-size: 0.8rem; color: #444;
        max-width: 360px; }
.cbar .ramp { flex: 1; height: 0.7rem; border: 1px solid #bbb; }
.heat-tip { position: fixed; display: none; background: #222; color: #fff; font-size: 0.8rem;
            padding: 0.15rem 0.4rem; border-radius: 3px; pointer-events: none; z-index: 10; }
.links a { font-weight: 600; }
h1 { font-size: 1.6rem; } h2 { margin-top: 2rem; border-bottom: 1px solid #ddd; }
table { border-collapse: collapse; margin: 0.8rem 0; font-size: 0.92rem; }
th, td { border: 1px solid #ccc; padding: 0.25rem 0.6rem; text-align: left; }
th { background: #f2f2f2; } td.num { text-align: right; font-variant-numeric: tabular-nums; }
caption { text-align: left; font-weight: 600; padding-bottom: 0.3rem; }
.banner { background: #fff3cd; border: 1px solid #e0b400; padding: 0.7rem 1rem;
          font-weight: 600; margin-bottom: 1rem; }
.banner.alert { background: #f8d7da; border-color: #b02a37; color: #58151c; }
figure { margin: 1rem 0; } figure img { max-width: 100%; height: auto; }
figcaption { color: #555; font-size: 0.9rem; } code { background: #f5f5f5; padding: 0 0.2rem; }
.note { color: #444; }
"""


def html_page(title: str, body: Iterable[str]) -> str:
    """A complete HTML document; ``title`` is escaped, ``body`` parts are raw HTML."""
    return (
        '<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        '<meta name="viewport" content="width=device-width, initial-scale=1">\n'
        f"<title>{html.escape(title)}</title>\n<style>{HTML_STYLE}</style>\n</head>\n<body>\n"
        + "\n".join(body)
        + "\n</body>\n</html>\n"
    )


def html_figure(png: bytes, caption: str) -> str:
    """An ``<img>`` with the PNG embedded as a base64 data URI."""
    data = base64.b64encode(png).decode("ascii")
    cap = html.escape(caption)
    return (
        f'<figure><img src="data:image/png;base64,{data}" alt="{cap}">'
        f"<figcaption>{cap}</figcaption></figure>"
    )


def html_paragraphs(text: str | None, css: str | None = None) -> str:
    """User text as escaped ``<p>`` paragraphs (split on blank lines)."""
    if not text:
        return ""
    cls = f' class="{css}"' if css else ""
    parts = [p.strip() for p in re.split(r"\n\s*\n", str(text)) if p.strip()]
    return "\n".join(f"<p{cls}>" + html.escape(p).replace("\n", "<br>\n") + "</p>" for p in parts)
