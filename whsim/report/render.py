"""Write one run's report folder: CSV tables, ``run.json``, plots, Markdown and HTML.

A run folder holds (every file written atomically, see :mod:`whsim.atomic`):

``distance.csv``, ``orders.csv``
    The seed's tables (:func:`whsim.report.tables.seed_table`), one decimal.
``summary.csv``
    One row per day (:func:`whsim.report.tables.summary_frame`).
``orders_log.csv``
    One row per order (:data:`whsim.metrics.ORDER_LOG_COLUMNS`).
``robots.csv``
    One row per robot per day: distance, orders fulfilled, pickups, idle,
    blocked steps and stalls.
``timings.csv``
    Wall-clock figures per day (the one machine-dependent file).
``throughput.csv``
    Orders fulfilled per whole hour of each day (``day, hour, fulfilled``;
    :meth:`whsim.metrics.RunResult.throughput_frame`).
``frozen.csv``
    The robots frozen at the end of each day and their cells (``day, robot,
    row, col, last_moved``; :meth:`whsim.metrics.RunResult.frozen_frame`).
``run.json``
    Provenance: whsim and library versions, git commit, scenario, seeds,
    policy specs, command line, ``status`` (``complete``/``incomplete``),
    days finished, timestamps.
``cumulative_orders.svg``, ``per_robot.svg``
    The charts (:mod:`whsim.report.charts`), unless ``plots=False``.
``heatmap_arrivals.png``, ``heatmap_visits.png``, ``congestion.png``
    Floor heatmaps, means per day over every finished day
    (:mod:`whsim.report.heatmaps`); the per-robot panels are in the HTML only.
``report.md``, ``report.html``
    The readable report, with human column labels (the CSV files keep the
    normative names); the HTML file is self-contained (charts inline,
    heatmaps embedded as data URIs, every user-provided string escaped, wide
    tables scroll inside their box) and links ``replay.html`` when the folder
    has one. Both open with a warning when a day ended in gridlock or its
    throughput collapsed (:func:`gridlock_warnings`).

Writing is cheap by design (issue 14: a report costs at most 10 % of
simulating its days): the figures are drawn once per write without
matplotlib, and the CLI writes them only once per run, after the last day.
``benchmarks/bench_report.py`` prints the split.

A folder is consistent after any kill: :func:`write_run` fills a staging
folder beside the target and commits it with one rename (see
:mod:`whsim.atomic`), under the folder's lock, so a reader sees the whole
previous write or the whole new one, never ``summary.csv`` of one day count
beside ``run.json`` of another. :func:`check_run_folder` is the reader's
check: the days of ``summary.csv`` and the seed tables are the days
``run.json`` lists, and every file it lists exists.
"""

from __future__ import annotations

import base64
import functools
import html
import importlib.metadata
import json
import os
import platform
import shlex
import subprocess
from collections.abc import Iterable, Mapping, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from whsim.atomic import (
    FolderLock,
    staged_folder,
)
from whsim.errors import WhsimError
from whsim.metrics import gridlock_window
from whsim.report.heatmaps import heatmaps_html
from whsim.report.markup import (
    HTML_STYLE,
    cell_text,
    cells_once,
    html_figure,
    html_page,
    html_paragraphs,
    html_table,
    markdown_table,
    md_escape,
)
from whsim.report.run_figures import Figures, draw_figures
from whsim.report.staging import (
    carry_replay,
    orders_log_csv,
    stage_write,
    stage_write_csv,
    sync_files,
)
from whsim.report.tables import (
    SEED_FLOAT_FORMAT,
    SEED_TABLE_TITLES,
    column_label,
    labelled,
    seed_table,
    summary_frame,
)

if TYPE_CHECKING:
    from whsim.layout import Layout
    from whsim.metrics import RunResult

__all__ = [
    "HOW_TO_READ",
    "HTML_STYLE",
    "LIBRARIES",
    "banner_text",
    "check_run_folder",
    "git_sha",
    "gridlock_warnings",
    "html_figure",
    "html_page",
    "html_paragraphs",
    "html_table",
    "library_versions",
    "markdown_table",
    "md_escape",
    "planned_days",
    "run_metadata",
    "run_title",
    "scenario_facts",
    "summary_by_measure",
    "trace_stats",
    "write_run",
]

LIBRARIES = (
    "numpy",
    "pandas",
    "simpy",
    "scipy",
    "matplotlib",
    "ortools",
    "torch",
    "gymnasium",
)
"""Distributions whose versions ``run.json`` records when they are installed."""

SUMMARY_FORMATS = {
    "utilisation": "%.3f",
    "decision_ms_per_tick": "%.3f",
    "wall_seconds": "%.3f",
    "decision_seconds": "%.3f",
}
"""Float formats of summary columns in the reports (others use ``%.2f``)."""

LABELLED_FORMATS = {column_label(k): v for k, v in SUMMARY_FORMATS.items()}
""":data:`SUMMARY_FORMATS` keyed by the columns' report labels."""

MAX_FROZEN_LISTED = 8
"""Frozen robots a gridlock warning names before it says how many more there are."""


# ---------------------------------------------------------------- write_run
def write_run(
    run: RunResult,
    out_dir: str | os.PathLike[str],
    *,
    command: Sequence[str] | None = None,
    seeds: Mapping[str, Any] | None = None,
    force: bool = False,
    plots: bool = True,
    days_planned: int | None = None,
) -> Path:
    """Write the report folder of one run.

    Cheap enough to call after every finished day (pass ``plots=False`` to
    skip the figures, and ``force=True`` from the second call on, since the
    folder then holds the previous call's files). Each call replaces the
    whole folder in one commit (staging folder and rename, under the
    folder's lock), so no file of an earlier write survives (no stale
    figure) and a kill at any moment leaves the previous write or this one.

    Args:
        run: The run to report; ``run.complete`` False marks it interrupted.
        out_dir: The folder to create (parents included).
        command: The command line that produced the run (recorded in
            ``run.json`` and the reports).
        seeds: Seed information to record (e.g. the scenario seed and the
            day seeds).
        force: Overwrite a folder that already has files.
        plots: Draw the PNG figures.
        days_planned: Days the run was asked for, when not the scenario's
            ``days`` (e.g. ``whsim run --days 2``); the banner's ``M``.

    Returns:
        The folder written.

    Raises:
        WhsimError: ``out_dir`` exists, is not empty, and ``force`` is False;
            it holds files but no report (``force`` replaces only reports);
            it exists and is not a folder; or another process holds its lock
            (:class:`whsim.atomic.FolderBusy`).
    """
    out_dir = Path(out_dir)
    with FolderLock(out_dir):
        _prepare_dir(out_dir, force)
        with staged_folder(out_dir) as stage:
            _write_run_files(
                run,
                stage,
                command=command,
                seeds=seeds,
                plots=plots,
                days_planned=days_planned,
                previous=out_dir / "run.json",
            )
    return out_dir


def _write_run_files(
    run: RunResult,
    out_dir: Path,
    *,
    command: Sequence[str] | None,
    seeds: Mapping[str, Any] | None,
    plots: bool,
    days_planned: int | None,
    previous: Path | None,
) -> None:
    """Write a run's files into the new, empty folder ``out_dir`` (a staging folder)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    layout = run.scenario.build_layout()

    distance = seed_table(run, "distance")
    fulfilled = seed_table(run, "fulfilled")
    summary = summary_frame(run)
    seed_csv = {"index": False, "float_format": SEED_FLOAT_FORMAT}
    stage_write_csv(out_dir / "distance.csv", distance, **seed_csv)
    stage_write_csv(out_dir / "orders.csv", fulfilled, **seed_csv)
    stage_write_csv(out_dir / "summary.csv", summary, index=False)
    stage_write(out_dir / "orders_log.csv", orders_log_csv(run))
    stage_write_csv(out_dir / "robots.csv", run.robots_frame(), index=False)
    # Wall-clock figures stay out of the tables above, which replay byte for byte.
    stage_write_csv(out_dir / "timings.csv", run.timings(), index=False)
    for name, trace in run.traces().items():
        stage_write_csv(out_dir / f"{name}.csv", trace, index=False)
    stage_write_csv(out_dir / "throughput.csv", run.throughput_frame(), index=False)
    stage_write_csv(out_dir / "frozen.csv", run.frozen_frame(), index=False)

    figures = draw_figures(run, layout) if plots else Figures([], {}, None)
    for name, _, data in figures.files:
        stage_write(out_dir / name, data)
    figures.replay = carry_replay(run, previous, out_dir)

    facts = scenario_facts(run, layout)
    banner = banner_text(run, days_planned)
    warnings = gridlock_warnings(run)
    # Turned once for both reports (it is the costliest table to format).
    turned = summary_by_measure(summary)
    parts = (run, banner, warnings, facts, distance, fulfilled, turned, figures, command)
    with cells_once():  # both pages show the same tables: format their cells once
        stage_write(out_dir / "report.md", _report_md(*parts))
        stage_write(out_dir / "report.html", _report_html(*parts))
    meta = run_metadata(
        run, command=command, seeds=seeds, previous=previous, days_planned=days_planned
    )
    meta["files"] = sorted({p.name for p in out_dir.iterdir() if p.is_file()} | {"run.json"})
    stage_write(out_dir / "run.json", _dumps(meta) + "\n")
    sync_files(out_dir)  # every file on disk before the staging folder is committed


REPORT_MARKERS = ("run.json", "compare.md", "size.md")
"""Files that mark a folder as a whsim report (a run, a comparison, a fleet sizing),
which ``force`` may replace whole."""


def _prepare_dir(out_dir: Path, force: bool) -> None:
    """Refuse a target that is a file, or non-empty without ``force``, or not a report.

    A commit replaces the whole folder, so ``force`` only replaces a folder
    that holds a whsim report: ``--out . --force`` must not delete a project.
    """
    if out_dir.exists():
        if not out_dir.is_dir():
            raise WhsimError(f"{out_dir} exists and is not a folder; choose another output path")
        if any(out_dir.iterdir()):
            if not any((out_dir / m).is_file() for m in REPORT_MARKERS):
                raise WhsimError(
                    f"{out_dir} holds files but no whsim report (no run.json or compare.md), "
                    "and a report replaces the whole folder; choose a new or empty folder"
                )
            if not force:
                raise WhsimError(f"{out_dir} exists; pass --force to overwrite it")


def check_run_folder(folder: str | os.PathLike[str]) -> list[str]:
    """The reader's consistency check of a run folder; an empty list means consistent.

    Consistent: ``run.json`` parses; every file it lists exists;
    ``summary.csv``, ``distance.csv``, ``orders.csv`` and ``robots.csv`` hold
    exactly the days ``run.json`` lists (``day_numbers``, ``days_finished``).

    Args:
        folder: A run folder written by :func:`write_run`.

    Returns:
        One line per problem found.
    """
    folder = Path(folder)
    try:
        meta = json.loads((folder / "run.json").read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        return [f"{folder / 'run.json'}: cannot read it ({exc})"]
    problems = []
    days = [int(d) for d in meta.get("day_numbers", [])]
    if meta.get("days_finished") != len(days):
        problems.append(
            f"run.json: days_finished={meta.get('days_finished')} but day_numbers={days}"
        )
    for name in meta.get("files", []):
        if not (folder / name).is_file():
            problems.append(f"{name}: listed in run.json but missing")
    try:
        summary = pd.read_csv(folder / "summary.csv")
        got = [int(d) for d in summary["day"]] if len(summary.columns) else []
        if got != days:
            problems.append(f"summary.csv: days {got}, run.json lists {days}")
        robots = pd.read_csv(folder / "robots.csv")
        got = sorted({int(d) for d in robots["day"]}) if "day" in robots else []
        if got != (sorted(days) if len(robots) else []):
            problems.append(f"robots.csv: days {got}, run.json lists {days}")
        for name in ("distance.csv", "orders.csv"):
            rows = [ln.split(",", 1)[0] for ln in (folder / name).read_text().splitlines()[1:]]
            want = [f"Day {d}" for d in days] + (["Average"] if days else [])
            if rows != want:
                problems.append(f"{name}: rows {rows}, run.json lists days {days}")
    except (OSError, ValueError, KeyError) as exc:
        problems.append(f"{folder}: a table cannot be read ({exc})")
    return problems


# ----------------------------------------------------------------- metadata
def run_metadata(
    run: RunResult,
    *,
    command: Sequence[str] | None = None,
    seeds: Mapping[str, Any] | None = None,
    previous: Path | None = None,
    days_planned: int | None = None,
) -> dict[str, Any]:
    """The content of ``run.json`` (without its ``files`` list).

    Args:
        run: The run.
        command: Its command line.
        seeds: Seed information.
        previous: An earlier ``run.json`` of the same folder; its
            ``created_at`` is kept when it describes the same label and
            scenario (a run rewritten after every day keeps its start time).
        days_planned: Days the run was asked for (default: the scenario's).
    """
    scenario = run.scenario.model_dump(mode="json")
    now = datetime.now(UTC).isoformat(timespec="seconds")
    created = now
    if previous is not None and previous.is_file():
        try:
            old = json.loads(previous.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            old = {}
        if old.get("label") == run.label and old.get("scenario") == scenario:
            created = old.get("created_at", now)
    return {
        "whsim_version": _dist_version("whsim") or "0+unknown",
        "git_sha": git_sha(),
        "label": run.label,
        "dispatcher": run.dispatcher,
        "navigator": run.navigator,
        "status": "complete" if run.complete else "incomplete",
        "days_finished": len(run.days),
        "days_planned": planned_days(run) if days_planned is None else days_planned,
        "day_numbers": [d.day for d in run.days],
        "wall_seconds": float(sum(d.wall_seconds for d in run.days)),
        "created_at": created,
        "written_at": now,
        "command": list(command) if command is not None else None,
        "seeds": dict(seeds) if seeds is not None else None,
        "versions": library_versions(),
        "scenario": scenario,
    }


def git_sha(cwd: str | os.PathLike[str] | None = None) -> str | None:
    """``git rev-parse HEAD`` of the repository holding ``cwd``, or None.

    Asked once per process and folder: the code a process runs does not
    change under it, and the subprocess is the bulk of a table-only write.
    """
    return _git_sha(os.fspath(cwd) if cwd is not None else os.getcwd())


@functools.lru_cache(maxsize=8)
def _git_sha(cwd: str) -> str | None:
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            cwd=cwd,
            capture_output=True,
            text=True,
            timeout=10,
            check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    sha = out.stdout.strip()
    return sha if out.returncode == 0 and sha else None


def library_versions() -> dict[str, str]:
    """Python's version and those of :data:`LIBRARIES` that are installed.

    Read from package metadata, so recording torch's version does not import it;
    read once per process (the metadata scan costs more than the tables).
    """
    return dict(_library_versions())


@functools.lru_cache(maxsize=1)
def _library_versions() -> dict[str, str]:
    versions = {"python": platform.python_version()}
    for name in LIBRARIES:
        v = _dist_version(name)
        if v is not None:
            versions[name] = v
    return versions


@functools.lru_cache(maxsize=32)
def _dist_version(name: str) -> str | None:
    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return None


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return float(obj)
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (Path, os.PathLike)):
        return os.fspath(obj)
    if isinstance(obj, (set, frozenset, tuple)):
        return list(obj)
    if hasattr(obj, "entropy"):  # numpy SeedSequence
        return {"entropy": obj.entropy, "spawn_key": list(getattr(obj, "spawn_key", ()))}
    return repr(obj)


def _dumps(obj: Any) -> str:
    return json.dumps(obj, indent=2, default=_json_default)


# ---------------------------------------------------------- scenario facts
def _find_key(tree: Any, key: str) -> tuple[bool, Any]:
    """The value of the shallowest ``key`` in nested dicts (breadth first)."""
    level = [tree]
    while level:
        nxt = []
        for node in level:
            if isinstance(node, Mapping):
                if key in node:
                    return True, node[key]
                nxt.extend(v for v in node.values() if isinstance(v, Mapping))
        level = nxt
    return False, None


def planned_days(run: RunResult) -> int | None:
    """The number of days the scenario asks for, or None if it does not say."""
    value = getattr(run.scenario, "days", None)
    if value is None:
        _, value = _find_key(run.scenario.model_dump(mode="json"), "days")
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        return int(value)
    return None


def banner_text(run: RunResult, days_planned: int | None = None) -> str | None:
    """``Interrupted: N of M days finished`` for an incomplete run, else None.

    ``M`` is ``days_planned`` if given, else :func:`planned_days`.
    """
    if run.complete:
        return None
    planned = planned_days(run) if days_planned is None else days_planned
    done = len(run.days)
    if planned is None:
        return f"Interrupted: {done} days finished"
    return f"Interrupted: {done} of {planned} days finished"


def _plural(n: int, word: str) -> str:
    return f"{n} {word}" if n == 1 else f"{n} {word}s"


def gridlock_warnings(run: RunResult) -> list[str]:
    """One line per day and problem: robots frozen at the end, throughput collapsed.

    A day gets ``GRIDLOCK on day k: ...`` when robots with work did not move
    in its last ``gridlock_window`` steps (``frozen_end > 0``; the first
    :data:`MAX_FROZEN_LISTED` are named with their cells, 1-based robot ids
    and ``(row, col)``), and ``throughput collapsed on day k: ...`` when its
    last whole hour fulfilled less than half of its best hour. Empty when
    every day ran freely; the reports and the CLI show these lines as a
    warning, and the run still counts as complete.
    """
    out = []
    for d in run.days:
        n = d.frozen_end
        if n:
            window = gridlock_window(run.scenario, d.horizon)
            if window < d.horizon:
                when = f"in the last {window} steps"
            else:  # a day no longer than the window: frozen means still all day
                when = f"all day ({window} steps)"
            shown = zip(
                d.frozen_robots[:MAX_FROZEN_LISTED].tolist(),
                d.frozen_cells[:MAX_FROZEN_LISTED].tolist(),
                strict=True,
            )
            names = ", ".join(f"robot {r} at ({row}, {col})" for r, (row, col) in shown)
            if n > MAX_FROZEN_LISTED:
                names += f", and {n - MAX_FROZEN_LISTED} more (frozen.csv lists all)"
            who = "robot with work" if n == 1 else "robots with work"
            out.append(f"GRIDLOCK on day {d.day}: {n} {who} did not move {when}: {names}")
        collapse = d.throughput_collapse()
        if collapse is not None:
            last, best, hour = collapse
            out.append(
                f"throughput collapsed on day {d.day}: {_plural(last, 'order')} in the last "
                f"hour against {best} in the best hour (hour {hour})"
            )
    return out


_FACT_KEYS = (
    ("days", "Days"),
    ("seed", "Seed"),
    ("demand.orders_per_hour", "Orders per hour"),
    ("demand.classes", "Demand classes"),
    ("fleet.entrance_capacity", "Entrance capacity"),
    ("fleet.idle", "Idle robots"),
    ("fleet.patience", "Patience (steps)"),
    ("humans.count", "Humans"),
    ("gridlock_window", "Gridlock window (steps)"),
)
"""Scenario keys shown in the report: a dotted path, else the last key anywhere."""


def _lookup(dump: Mapping[str, Any], dotted: str) -> tuple[bool, Any]:
    node: Any = dump
    for part in dotted.split("."):
        if not isinstance(node, Mapping) or part not in node:
            # Schema moved the key: fall back to the shallowest key of that name.
            return _find_key(dump, dotted.rsplit(".", 1)[-1])
        node = node[part]
    return True, node


def _compact(value: Any, limit: int = 300) -> str:
    if value is None:
        return "not set"
    text = value if isinstance(value, str) else json.dumps(value, default=_json_default)
    return text if len(text) <= limit else text[: limit - 1] + "\u2026"


def _classes_text(value: Any) -> str:
    """``A: 3 cells, 70% of orders; ...`` for a list of demand classes."""
    if not isinstance(value, list) or not all(isinstance(c, Mapping) for c in value):
        return _compact(value)
    parts = []
    for c in value:
        cells = c.get("cells")
        if isinstance(cells, list):
            where = f"{len(cells)} listed cells"
        elif isinstance(cells, float):
            where = f"{cells:.0%} of the cells"
        else:
            where = f"{cells} cells"
        orders = c.get("orders")
        share = f", {orders:.0%} of orders" if isinstance(orders, (int, float)) else ""
        parts.append(f"{c.get('name', '?')}: {where}{share}")
    return _compact("; ".join(parts))


def scenario_facts(run: RunResult, layout: Layout) -> list[tuple[str, str]]:
    """``(parameter, value)`` rows of the report's scenario table.

    Fixed facts come from the run and layout; the others are looked up by
    key in the scenario's JSON dump (shallowest match), so the table follows
    the scenario schema without depending on its nesting. Keys the scenario
    does not have are left out.
    """
    sc = run.scenario
    rows, cols = layout.shape
    step = float(sc.step_seconds)
    ent = [tuple(int(x) for x in layout.coords[c]) for c in layout.entrances]
    ent_text = ", ".join(f"({r}, {c})" for r, c in ent[:8]) + (" \u2026" if len(ent) > 8 else "")
    facts = [
        ("Scenario", str(sc.name)),
        ("Dispatcher", run.dispatcher),
        ("Navigator", run.navigator),
        ("Robots", str(run.robots)),
        ("Layout", f"{layout.name}: {rows} x {cols} grid, {layout.n_cells} free cells"),
        ("Entrances", f"{len(ent)} at (row, col) {ent_text}"),
        ("Horizon", f"{sc.horizon} steps ({sc.horizon * step / 3600:g} h at {step:g} s per step)"),
    ]
    dump = sc.model_dump(mode="json")
    for key, title in _FACT_KEYS:
        found, value = _lookup(dump, key)
        if found:
            text = _classes_text(value) if key.endswith("classes") else _compact(value)
            facts.append((title, text))
    return facts


def _facts_frame(facts: Iterable[tuple[str, str]]) -> pd.DataFrame:
    return pd.DataFrame(list(facts), columns=["Parameter", "Value"], dtype=object)


def trace_stats(run: RunResult) -> dict[str, pd.DataFrame]:
    """Distribution of each numeric column of each trace (count, mean, p50, p95, max)."""
    out = {}
    for name, trace in run.traces().items():
        numeric = trace.drop(columns=["day"]).select_dtypes("number")
        if numeric.empty:
            continue
        rows = [
            {
                "Column": col,
                "Count": int(numeric[col].count()),
                "Mean": float(numeric[col].mean()),
                "p50": float(numeric[col].quantile(0.5)),
                "p95": float(numeric[col].quantile(0.95)),
                "Max": float(numeric[col].max()),
            }
            for col in numeric.columns
        ]
        out[name] = pd.DataFrame(rows)
    return out


def run_title(run: RunResult) -> str:
    """The report's title: scenario name and policy label."""
    return f"{run.scenario.name}: {run.label}"


HOW_TO_READ = (
    "Distance counts the moves each robot made (both legs of every trip); orders "
    "fulfilled counts drop-offs at an entrance. Each row is one simulated day, and day k "
    "uses seed child k, so day k of another policy on this scenario saw the same arrivals. "
    "Total sums the robots; Average is the mean over the finished days. Waits and lead "
    "times in the summary are in steps of {step:g} s; utilisation is the share of robot "
    "steps with an order assigned or carried. The heatmaps are means per day over every "
    "finished day: brighter cells saw more arrivals or visits, grey cells are blocked and "
    "red outlines are entrances; every robot panel shares one colour scale. The congestion "
    "map counts, per cell, the steps robots standing there asked to move and could not. "
    "Robots frozen at end counts the robots with work that did not move in the last "
    "gridlock_window steps of the day (frozen.csv names them), and Orders in worst hour "
    "the orders fulfilled in the day's worst whole hour (throughput.csv has every hour). "
    "The CSV files beside this report hold the same tables under their normative column "
    "names (summary.csv: orders_fulfilled, distance_total, ...)."
)


def summary_by_measure(summary: pd.DataFrame) -> pd.DataFrame:
    """The summary turned for reading: one row per measure, one column per day.

    Fifteen-odd measures across and a handful of days down make a table far
    wider than a page; turned, it is as wide as the days. Rows carry the
    measures' report labels (:func:`~whsim.report.tables.column_label`) and
    values are preformatted with :data:`SUMMARY_FORMATS`; a ``Mean`` column
    follows the days when there are several.

    Args:
        summary: A :func:`~whsim.report.tables.summary_frame`.
    """
    if summary.empty:
        return labelled(summary)
    days = [f"Day {int(d)}" for d in summary["day"]]
    several = len(days) > 1
    rows = []
    for col in summary.columns:
        if col == "day":
            continue
        fmt = SUMMARY_FORMATS.get(str(col), "%.2f")
        values = summary[col].tolist()
        row = {"Measure": column_label(str(col))}
        row.update({d: cell_text(v, fmt) for d, v in zip(days, values, strict=True)})
        if several:
            numeric = pd.to_numeric(summary[col], errors="coerce")
            row["Mean"] = cell_text(float(numeric.mean()), fmt) if numeric.notna().any() else ""
        rows.append(row)
    return pd.DataFrame(rows, columns=["Measure", *days, *(["Mean"] if several else [])])


REPLAY_HINT = (
    "An animated replay of a day: `whsim replay THIS_FOLDER --day N` writes replay.html here."
)
"""What a run report says when its folder has no ``replay.html`` yet."""


def _links_md(figures: Figures) -> list[str]:
    if figures.replay:
        return ["Replay of the day, animated: [replay.html](replay.html)", ""]
    return [REPLAY_HINT, ""]


def _report_md(
    run: RunResult,
    banner: str | None,
    warnings: list[str],
    facts: list[tuple[str, str]],
    distance: pd.DataFrame,
    fulfilled: pd.DataFrame,
    summary: pd.DataFrame,
    figures: Figures,
    command: Sequence[str] | None,
) -> str:
    out = [f"# {md_escape(run_title(run))}", ""]
    if banner:
        out += [f"> **{banner}**", ""]
    for line in warnings:
        out += [f"> **Warning: {md_escape(line)}**", ""]
    desc = getattr(run.scenario, "description", None)
    if desc:
        out += [md_escape(str(desc).strip()), ""]
    out += _links_md(figures)
    out += ["## Scenario", "", markdown_table(_facts_frame(facts)), ""]
    if command:
        out += [f"Command: `{shlex.join(command)}`", ""]
    for what, table in (("distance", distance), ("fulfilled", fulfilled)):
        out += [
            f"## {SEED_TABLE_TITLES[what]}, {md_escape(run.label)}",
            "",
            markdown_table(table, float_format=SEED_FLOAT_FORMAT),
            "",
        ]
    out += ["## Summary per day", "", markdown_table(summary), ""]
    if run.days:
        out += [
            "## Timing (this machine, not reproducible)",
            "",
            markdown_table(labelled(run.timings()), formats=LABELLED_FORMATS),
            "",
        ]
    for name, stats in trace_stats(run).items():
        out += [
            f"## {md_escape(name)} (`{md_escape(name)}.csv`)",
            "",
            markdown_table(stats),
            "",
        ]
    if figures.files:
        out += ["## Plots", ""]
        if figures.maps is not None:
            out += [
                f"Heatmaps: {md_escape(figures.maps.days_text())}; the per-robot panels "
                "(one colour scale for all robots) are in report.html.",
                "",
            ]
        for name, caption, _ in figures.files:
            out += [f"![{md_escape(caption)}]({name})", ""]
    out += ["## How to read", "", HOW_TO_READ.format(step=float(run.scenario.step_seconds)), ""]
    return "\n".join(out)


def html_links(figures: Figures) -> str:
    """The run page's link to its replay, when the folder has one."""
    if not figures.replay:
        hint = html.escape(REPLAY_HINT).replace("`", "")
        return f'<p class="note">{hint}</p>'
    return '<p class="links">Replay of the day, animated: <a href="replay.html">replay.html</a></p>'


def _report_html(
    run: RunResult,
    banner: str | None,
    warnings: list[str],
    facts: list[tuple[str, str]],
    distance: pd.DataFrame,
    fulfilled: pd.DataFrame,
    summary: pd.DataFrame,
    figures: Figures,
    command: Sequence[str] | None,
) -> str:
    body = []
    if banner:
        body.append(f'<div class="banner">{html.escape(banner)}</div>')
    for line in warnings:
        body.append(f'<div class="banner alert">Warning: {html.escape(line)}</div>')
    body.append(f"<h1>{html.escape(run_title(run))}</h1>")
    body.append(html_paragraphs(getattr(run.scenario, "description", None), "description"))
    body.append(html_links(figures))
    body += ["<h2>Scenario</h2>", html_table(_facts_frame(facts))]
    if command:
        body.append(f"<p>Command: <code>{html.escape(shlex.join(command))}</code></p>")
    for what, table in (("distance", distance), ("fulfilled", fulfilled)):
        body += [
            f"<h2>{html.escape(SEED_TABLE_TITLES[what])}, {html.escape(run.label)}</h2>",
            html_table(table, float_format=SEED_FLOAT_FORMAT),
        ]
    body += ["<h2>Summary per day</h2>", html_table(summary)]
    if run.days:
        body += [
            "<h2>Timing (this machine, not reproducible)</h2>",
            html_table(labelled(run.timings()), formats=LABELLED_FORMATS),
        ]
    for name, stats in trace_stats(run).items():
        body += [
            f"<h2>{html.escape(name)} ({html.escape(name)}.csv)</h2>",
            html_table(stats),
        ]
    if figures.charts:
        body.append("<h2>Plots</h2>")
        body += [f'<figure class="chart">{svg}</figure>' for svg in figures.charts.values()]
    if figures.maps is not None:
        body += ["<h2>Heatmaps</h2>", heatmaps_html(figures.maps, _data_uri)]
    body += [
        "<h2>How to read</h2>",
        html_paragraphs(HOW_TO_READ.format(step=float(run.scenario.step_seconds)), "note"),
    ]
    return html_page(run_title(run), body)


def _data_uri(png: bytes) -> str:
    return "data:image/png;base64," + base64.b64encode(png).decode("ascii")
