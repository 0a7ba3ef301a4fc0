"""The experiment contract and the report every experiment writes.

An experiment is a frozen config dataclass (its fields are the CLI options,
with their defaults and help) and a function ``run(config, progress)`` that
returns an :class:`ExperimentReport`: sections of text, tables and figures,
plus the exact config and seeds. :func:`write_experiment` turns a report into
a folder (every file written atomically, see :mod:`whsim.atomic`):

``report.md``, ``report.html``
    The readable report; the HTML file is self-contained (plots embedded).
``config.json``
    The experiment's config, every value (defaults included).
``run.json``
    Provenance: whsim and library versions, git commit, command line,
    seeds, status (``complete``), wall time.
``<table>.csv``, ``<figure>.png``
    Each table and figure of the report.

Experiment modules import their heavy dependencies (torch, gymnasium) inside
``run`` so that listing experiments, and the rest of the CLI, stays fast.
"""

from __future__ import annotations

import dataclasses
import html
import json
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import pandas as pd

from whsim.atomic import atomic_write_bytes, atomic_write_csv, atomic_write_text
from whsim.figures import figure_png

__all__ = [
    "Experiment",
    "ExperimentReport",
    "Progress",
    "Section",
    "config_dict",
    "figure_png",
    "no_progress",
    "write_experiment",
]

FLOAT_FORMAT = "%.4g"
"""printf format of float cells in experiment tables (the CSVs keep full precision)."""

MAX_INLINE_ROWS = 60
"""Tables longer than this are linked from the report, not printed in it."""

Progress = Callable[[int, int, str], None]
"""``progress(done, total, what)``: called as an experiment advances."""


def no_progress(done: int, total: int, what: str) -> None:
    """A :data:`Progress` that ignores its calls."""


@dataclass
class Section:
    """One part of a report: a heading, text, tables and figures.

    Attributes:
        heading: The section title.
        text: Paragraphs (blank-line separated); plain text, escaped in HTML.
        tables: ``(file stem, frame, caption)``; each also becomes ``stem.csv``.
        figures: ``(file stem, png bytes, caption)``; each also becomes ``stem.png``.
    """

    heading: str
    text: str = ""
    tables: list[tuple[str, pd.DataFrame, str]] = field(default_factory=list)
    figures: list[tuple[str, bytes, str]] = field(default_factory=list)


@dataclass
class ExperimentReport:
    """What an experiment found, ready to be written by :func:`write_experiment`.

    Attributes:
        name: The experiment's CLI name (``nav-sensor-q``).
        title: A one-line title.
        seeds_doc: Which source documents and sections it reproduces.
        config: The config dataclass instance it ran with.
        seeds: How every random stream was seeded (plain data).
        summary: The headline findings, measured (plain text).
        sections: The body.
        wall_seconds: Wall-clock time of the run.
    """

    name: str
    title: str
    seeds_doc: str
    config: Any
    seeds: dict[str, Any]
    summary: str
    sections: list[Section]
    wall_seconds: float = 0.0


@dataclass(frozen=True)
class Experiment:
    """A registered experiment.

    Attributes:
        name: CLI name.
        summary: One line for ``whsim experiment list``.
        config_cls: The frozen config dataclass; each field is a CLI option
            (``metadata["help"]`` is its help text).
        run: ``run(config, progress) -> ExperimentReport``.
        quick: Field overrides for ``--quick`` (a smoke-sized run).
    """

    name: str
    summary: str
    config_cls: type
    run: Callable[[Any, Progress], ExperimentReport]
    quick: Mapping[str, Any] = field(default_factory=dict)

    def make_config(self, overrides: Mapping[str, Any] | None = None, quick: bool = False) -> Any:
        """The default config, with ``--quick`` values, then ``overrides``, applied."""
        values: dict[str, Any] = dict(self.quick) if quick else {}
        values.update({k: v for k, v in (overrides or {}).items() if v is not None})
        return dataclasses.replace(self.config_cls(), **values)


def config_dict(config: Any) -> dict[str, Any]:
    """A config dataclass as plain JSON-able data (tuples become lists)."""
    return json.loads(json.dumps(dataclasses.asdict(config), default=list))


def write_experiment(
    report: ExperimentReport,
    out_dir: str | Path,
    *,
    command: Sequence[str] | None = None,
) -> Path:
    """Write ``report`` into ``out_dir`` (created if needed); returns the folder."""
    from whsim.report.render import (
        _dist_version,
        _dumps,
        git_sha,
        html_figure,
        html_page,
        html_paragraphs,
        html_table,
        library_versions,
        markdown_table,
    )

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cfg = config_dict(report.config)
    files: list[str] = []
    md = [f"# {report.title}", "", f"*Reproduces:* {report.seeds_doc}", ""]
    md += [report.summary.strip(), ""]
    body = [
        f"<h1>{_esc(report.title)}</h1>",
        f"<p><em>Reproduces:</em> {_esc(report.seeds_doc)}</p>",
        html_paragraphs(report.summary),
    ]
    for section in report.sections:
        md += [f"## {section.heading}", ""]
        body.append(f"<h2>{_esc(section.heading)}</h2>")
        if section.text:
            md += [section.text.strip(), ""]
            body.append(html_paragraphs(section.text))
        for stem, df, caption in section.tables:
            name = f"{stem}.csv"
            atomic_write_csv(out / name, df, index=False)
            files.append(name)
            link = f"**{caption}** ([{name}]({name}))" if caption else f"[{name}]({name})"
            if len(df) > MAX_INLINE_ROWS:
                # Long per-episode tables live in their CSV only.
                md += [f"{link}: {len(df)} rows, in the CSV.", ""]
                body.append(
                    f"<p>{_esc(caption or name)}: {len(df)} rows, in "
                    f'<a href="{_esc(name)}">{_esc(name)}</a>.</p>'
                )
                continue
            md += [link, "", markdown_table(df, float_format=FLOAT_FORMAT), ""]
            body.append(html_table(df, float_format=FLOAT_FORMAT, caption=caption))
        for stem, png, caption in section.figures:
            name = f"{stem}.png"
            atomic_write_bytes(out / name, png)
            files.append(name)
            md += [f"![{caption}]({name})", "", f"*{caption}*", ""]
            body.append(html_figure(png, caption))
    md += ["## Config", "", "```json", json.dumps(cfg, indent=2), "```", ""]
    md += ["## Seeds", "", "```json", _dumps(report.seeds), "```", ""]
    body.append("<h2>Config</h2><pre>" + _esc(json.dumps(cfg, indent=2)) + "</pre>")
    body.append("<h2>Seeds</h2><pre>" + _esc(_dumps(report.seeds)) + "</pre>")
    atomic_write_text(out / "config.json", json.dumps(cfg, indent=2) + "\n")
    atomic_write_text(out / "report.md", "\n".join(md))
    atomic_write_text(out / "report.html", html_page(report.title, body))
    files += ["config.json", "report.md", "report.html", "run.json"]
    meta = {
        "experiment": report.name,
        "status": "complete",
        "whsim_version": _dist_version("whsim") or "0+unknown",
        "git_sha": git_sha(),
        "written_at": datetime.now(UTC).isoformat(timespec="seconds"),
        "wall_seconds": round(report.wall_seconds, 3),
        "command": list(command) if command is not None else None,
        "config": cfg,
        "seeds": report.seeds,
        "versions": library_versions(),
        "files": sorted(files),
    }
    atomic_write_text(out / "run.json", _dumps(meta) + "\n")
    return out


def write_interrupted(
    name: str, config: Any, out_dir: str | Path, *, command: Sequence[str] | None, started: float
) -> Path:
    """Record in ``out_dir/run.json`` that experiment ``name`` was interrupted."""
    from whsim.report.render import _dumps, git_sha

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    meta = {
        "experiment": name,
        "status": "interrupted",
        "git_sha": git_sha(),
        "written_at": datetime.now(UTC).isoformat(timespec="seconds"),
        "wall_seconds": round(time.perf_counter() - started, 3),
        "command": list(command) if command is not None else None,
        "config": config_dict(config),
        "note": "interrupted before the experiment finished: no results were written",
    }
    atomic_write_text(out / "run.json", _dumps(meta) + "\n")
    return out


def _esc(text: str) -> str:
    return html.escape(str(text))
