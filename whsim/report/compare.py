"""Write a comparison of several policies on one scenario.

A compare folder holds one run folder per policy (see
:func:`whsim.report.render.write_run`), named by :func:`run_folder_name`,
and beside them:

``compare.md``, ``compare.html``
    Links to each policy's report (and replay, when its folder has one), the
    totals per policy, the paired difference of each policy against the
    baseline with a 95 % t-interval over days (a table and a dot-and-whisker
    chart per measure), and the seed's tables per policy.
``compare_totals.csv``
    One row per policy: means over days of the main summary columns (the
    wall-clock decision time per tick appears only in the Markdown/HTML).
``compare_paired.csv``
    One row per (policy, measure): the paired difference against the baseline.
``compare_orders.svg``
    Mean orders fulfilled per policy with its 95 % interval over days, on an
    axis that hugs the data (it does not start at 0, so 318.5 and 327 look
    apart; the chart says so).
``compare_paired_orders.svg``, ``compare_paired_distance.svg``
    The paired differences against the baseline with their 95 % intervals,
    around a zero line (:mod:`whsim.report.charts`).

Both reports open with each policy's interruption banner and gridlock
warnings (:func:`whsim.report.render.gridlock_warnings`).

Day k of every policy uses seed child k, so the same day number sees the same
arrivals (common random numbers) and the differences are paired by day.

The whole compare folder, run folders included, is written into one staging
folder and committed with one rename under the folder's lock (see
:mod:`whsim.atomic`): a reader never sees run folders of one comparison
beside the ``compare.md`` of another, and a rewrite leaves no run folder of a
policy it no longer holds.
"""

from __future__ import annotations

import hashlib
import html
import math
import os
import re
import shlex
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd
from scipy.special import stdtrit  # the t quantile (scipy.stats.t.ppf, without its import)

from whsim.atomic import (
    FolderLock,
    atomic_write_csv,
    atomic_write_text,
    staged_folder,
)
from whsim.errors import WhsimError
from whsim.report.charts import Interval, dot_whisker
from whsim.report.render import (
    _prepare_dir,
    _write_run_files,
    banner_text,
    gridlock_warnings,
    html_page,
    html_table,
    markdown_table,
    md_escape,
    stage_write,
    sync_files,
)
from whsim.report.tables import (
    SEED_FLOAT_FORMAT,
    SEED_TABLE_TITLES,
    paired_difference,
    seed_table,
    summaries_once,
    summary_frame,
)

if TYPE_CHECKING:
    from whsim.metrics import RunResult

__all__ = [
    "FOLDER_CHARS",
    "PAIRED_MEASURES",
    "day_totals_frame",
    "paired_frame",
    "run_folder_name",
    "scenario_slug",
    "totals_frame",
    "write_compare",
]

FOLDER_CHARS = {":": "_", ";": ",", "=": "-", "/": "_", "\\": "_"}
"""How :func:`run_folder_name` maps the separators of policy specs.

``asnas:swap=true;alpha=0.5`` becomes the folder ``asnas_swap-true,alpha-0.5``.
Any other character that is not a letter, digit, ``.``, ``_``, ``-``, ``+``,
``,`` or ``@`` becomes ``_``; leading dots become ``_`` (no hidden folders,
no ``..``), and an empty label becomes ``run``.
"""

PAIRED_MEASURES = {"orders_fulfilled": "Orders fulfilled", "distance_total": "Distance"}
"""Summary columns compared against the baseline, with their report names."""

_TOTAL_COLUMNS = {
    "orders_arrived": "Orders arrived",
    "orders_fulfilled": "Orders fulfilled",
    "distance_total": "Distance",
    "orders_lost": "Orders lost",
    "wait_mean": "Wait (steps)",
    "utilisation": "Utilisation",
    "blocked_steps": "Blocked steps",
    "stalls": "Stalls",
}

_SAFE_EXTRA = set("._-+,@")

MAX_FOLDER_NAME = 80
"""Characters of a folder name made from a name or label at most (far below the 255 of
common file systems, so the report files beside it fit too)."""

_NOT_SLUG = re.compile(r"[^A-Za-z0-9_-]+")


def _shorten(name: str, original: str) -> str:
    """``name`` cut to :data:`MAX_FOLDER_NAME`, ending in a hash of ``original`` if cut."""
    if len(name) <= MAX_FOLDER_NAME:
        return name
    digest = hashlib.sha256(original.encode("utf-8", "surrogatepass")).hexdigest()[:8]
    return f"{name[: MAX_FOLDER_NAME - 9]}-{digest}"


def scenario_slug(name: str) -> str:
    """The folder name of a scenario in ``reports/runs``: a slug of its name.

    ASCII letters, digits, ``-`` and ``_`` only (every other run of
    characters becomes one ``-``; leading and trailing ``-`` are dropped),
    at most :data:`MAX_FOLDER_NAME` characters (a cut name ends in a hash of
    the whole name, so two long names stay apart), never empty (the
    fallback is ``scenario``). So it is never absolute, never ``..`` and never
    hidden, whatever the scenario file says.

    Args:
        name: The scenario's name.

    Returns:
        The slug; shipped names (``seed-replica``) are their own slug.
    """
    slug = _NOT_SLUG.sub("-", str(name)).strip("-")
    return _shorten(slug, str(name)) if slug else "scenario"


def run_folder_name(label: str) -> str:
    """A file-system-safe folder name for a policy label (see :data:`FOLDER_CHARS`).

    At most :data:`MAX_FOLDER_NAME` characters (see :func:`scenario_slug`).
    """
    out = []
    for ch in str(label):
        if ch in FOLDER_CHARS:
            out.append(FOLDER_CHARS[ch])
        elif ch.isalnum() or ch in _SAFE_EXTRA:
            out.append(ch)
        else:
            out.append("_")
    name = "".join(out)
    stripped = name.lstrip(".")
    name = "_" * (len(name) - len(stripped)) + stripped
    return _shorten(name, str(label)) if name else "run"


def _unique_folders(runs: Sequence[RunResult]) -> list[str]:
    """Folder names of the runs; a name already taken gets ``-2``, ``-3``, ..."""
    seen: set[str] = set()
    names = []
    for run in runs:
        base = name = run_folder_name(run.label)
        k = 2
        while name in seen:
            name = f"{base}-{k}"
            k += 1
        seen.add(name)
        names.append(name)
    return names


def totals_frame(runs: Sequence[RunResult], folders: Sequence[str] | None = None) -> pd.DataFrame:
    """One row per policy: days finished and the mean per day of the main figures.

    Columns: ``Policy``, (``Folder``), ``Days``, then the means of orders
    arrived, fulfilled, distance, lost, wait, utilisation, blocked steps and
    stalls (what tells navigators apart); ``Bound`` and
    ``Fraction of bound`` where the summary carries ``orders_bound``; and
    ``Decision ms/tick`` (wall time in the policies, this machine).
    """
    rows = []
    for i, run in enumerate(runs):
        s = summary_frame(run)
        row: dict[str, Any] = {"Policy": run.label}
        if folders is not None:
            row["Folder"] = folders[i]
        row["Days"] = len(s)
        for col, title in _TOTAL_COLUMNS.items():
            row[title] = float(s[col].astype(float).mean()) if len(s) else float("nan")
        if "orders_bound" in s and len(s):
            # The day's bound is shared by every policy (it depends on the arrivals only).
            row["Bound"] = float(s["orders_bound"].astype(float).mean())
            row["Fraction of bound"] = float(
                (s["orders_fulfilled"].astype(float) / s["orders_bound"].astype(float)).mean()
            )
        t = run.timings()
        if len(t):
            row["Decision ms/tick"] = float(
                1000.0 * t["decision_seconds"].sum() / max(int(t["ticks"].sum()), 1)
            )
        rows.append(row)
    return pd.DataFrame(rows)


def paired_frame(runs: Sequence[RunResult], baseline: int = 0) -> pd.DataFrame:
    """Paired differences ``policy - baseline`` for each of :data:`PAIRED_MEASURES`.

    Columns: ``Policy``, ``Measure``, ``Baseline mean``, ``Policy mean``,
    ``Mean difference``, ``Std``, ``Days``, ``95% low``, ``95% high``.
    """
    base = runs[baseline]
    rows = []
    for i, run in enumerate(runs):
        if i == baseline:
            continue
        for col, title in PAIRED_MEASURES.items():
            d = paired_difference(base, run, col)
            rows.append(
                {
                    "Policy": run.label,
                    "Measure": title,
                    "Baseline mean": d["mean_a"],
                    "Policy mean": d["mean_b"],
                    "Mean difference": d["mean"],
                    "Std": d["std"],
                    "Days": d["n"],
                    "95% low": d["ci_low"],
                    "95% high": d["ci_high"],
                }
            )
    columns = [
        "Policy",
        "Measure",
        "Baseline mean",
        "Policy mean",
        "Mean difference",
        "Std",
        "Days",
        "95% low",
        "95% high",
    ]
    return pd.DataFrame(rows, columns=columns)


def day_totals_frame(runs: Sequence[RunResult], what: str) -> pd.DataFrame:
    """The seed tables' ``Total`` column of each policy side by side.

    Rows ``Day k`` (every day any run finished, in day order) then
    ``Average``; one column per policy label (NaN where a run lacks a day).
    """
    series = {}
    for run in runs:
        s = summary_frame(run)
        col = "orders_fulfilled" if what == "fulfilled" else "distance_total"
        series[run.label] = pd.Series(s[col].to_numpy(dtype=float), index=s["day"].astype(int))
    df = pd.DataFrame(series).sort_index()
    df.index = [f"Day {d}" for d in df.index]
    if len(df):
        df.loc["Average"] = df.mean(axis=0)
    return df.rename_axis("Day").reset_index()


def write_compare(
    runs: Sequence[RunResult],
    out_dir: str | os.PathLike[str],
    *,
    command: Sequence[str] | None = None,
    seeds: Mapping[str, Any] | None = None,
    force: bool = False,
    baseline: int = 0,
    plots: bool = True,
    days_planned: int | None = None,
) -> Path:
    """Write the comparison folder of several runs on one scenario.

    Args:
        runs: The policies' runs, in report order.
        out_dir: The folder to create.
        command: The command line (recorded in each ``run.json`` and the report).
        seeds: Seed information recorded in each ``run.json``.
        force: Overwrite a folder that already has files.
        baseline: Index in ``runs`` of the policy the others are compared with.
        plots: Draw the figures (each run's and the bar chart).
        days_planned: Days each run was asked for, when not the scenario's.

    Returns:
        The folder written.

    Raises:
        WhsimError: No runs, a baseline index out of range, an existing
            non-empty folder without ``force`` (or one that holds no report),
            or another process holds the folder's lock.
    """
    runs = list(runs)
    if not runs:
        raise WhsimError("compare: no runs to compare; give at least one policy")
    if not 0 <= baseline < len(runs):
        raise WhsimError(
            f"compare: baseline must be a policy index 0..{len(runs) - 1}, got {baseline}"
        )
    out_dir = Path(out_dir)
    with FolderLock(out_dir), summaries_once():
        _prepare_dir(out_dir, force)
        with staged_folder(out_dir) as stage:
            _write_compare_files(
                runs, out_dir, stage, command, seeds, baseline, plots, days_planned
            )
    return out_dir


def _write_compare_files(
    runs: list[RunResult],
    final: Path,
    out_dir: Path,
    command: Sequence[str] | None,
    seeds: Mapping[str, Any] | None,
    baseline: int,
    plots: bool,
    days_planned: int | None,
) -> None:
    """Write the comparison into the empty staging folder ``out_dir`` (to become ``final``)."""
    folders = _unique_folders(runs)
    for run, folder in zip(runs, folders, strict=True):
        _write_run_files(
            run,
            out_dir / folder,
            command=command,
            seeds=seeds,
            plots=plots,
            days_planned=days_planned,
            previous=final / folder / "run.json",
        )

    totals = totals_frame(runs, folders)
    paired = paired_frame(runs, baseline)
    # The decision time is wall clock: keep it out of the CSV so that the
    # tables replay byte for byte (it stays in compare.md / compare.html).
    atomic_write_csv(
        out_dir / "compare_totals.csv",
        totals.drop(columns=["Decision ms/tick"], errors="ignore"),
        index=False,
    )
    atomic_write_csv(out_dir / "compare_paired.csv", paired, index=False)
    charts = compare_charts(runs, paired, runs[baseline].label) if plots else {}
    for name, (_, svg) in charts.items():
        stage_write(out_dir / name, svg)
    replays = [(out_dir / f / "replay.html").is_file() for f in folders]

    # The folder column only repeats the policy on the page: the links say where.
    shown = totals.drop(columns=["Folder"], errors="ignore")
    ctx = _Context(runs, folders, baseline, shown, paired, charts, command, days_planned)
    ctx.replays = replays
    atomic_write_text(out_dir / "compare.md", _compare_md(ctx))
    atomic_write_text(out_dir / "compare.html", _compare_html(ctx))
    sync_files(out_dir)  # the charts were staged unsynced


def compare_charts(
    runs: Sequence[RunResult], paired: pd.DataFrame, base_label: str, confidence: float = 0.95
) -> dict[str, tuple[str, str]]:
    """``{file name: (caption, svg)}`` of the comparison's charts.

    ``compare_orders.svg``: each policy's mean orders fulfilled per day with
    its Student-t interval over days, on an axis around the data.
    ``compare_paired_<measure>.svg``: the rows of ``paired``
    (:func:`paired_frame`) of each measure as dots and whiskers around zero.
    """
    rows = []
    for run in runs:
        v = np.array([d.order_counts()["fulfilled"] for d in run.days], dtype=float)
        mean = float(v.mean()) if len(v) else math.nan
        low = high = math.nan
        if len(v) > 1:
            half = float(stdtrit(len(v) - 1, 0.5 + confidence / 2)) * float(v.std(ddof=1))
            low, high = mean - half / math.sqrt(len(v)), mean + half / math.sqrt(len(v))
        rows.append(Interval(run.label, mean, low, high))
    out = {
        "compare_orders.svg": (
            "Orders fulfilled per day by policy",
            dot_whisker(
                rows,
                title=f"Orders fulfilled per day, mean and {confidence:.0%} interval over days",
                xlabel="Orders fulfilled per day",
                zero=False,
                note="The axis does not start at 0: it spans the policies' intervals.",
            ),
        )
    }
    for col, measure in PAIRED_MEASURES.items():
        part = paired[paired["Measure"] == measure]
        if part.empty:
            continue
        key = "orders" if col == "orders_fulfilled" else "distance"
        diffs = [
            Interval(str(r["Policy"]), r["Mean difference"], r["95% low"], r["95% high"])
            for r in part.to_dict("records")
        ]
        out[f"compare_paired_{key}.svg"] = (
            f"Paired difference in {measure.lower()} versus {base_label}",
            dot_whisker(
                diffs,
                title=f"{measure} per day, policy - {base_label} (95% interval)",
                xlabel=f"Difference in {measure.lower()} per day (0: same as the baseline)",
                zero=True,
            ),
        )
    return out


class _Context:
    """What both compare reports show."""

    def __init__(
        self,
        runs: list[RunResult],
        folders: list[str],
        baseline: int,
        totals: pd.DataFrame,
        paired: pd.DataFrame,
        charts: dict[str, tuple[str, str]],
        command: Sequence[str] | None,
        days_planned: int | None,
    ) -> None:
        self.runs = runs
        self.folders = folders
        self.baseline = baseline
        self.totals = totals
        self.paired = paired
        self.charts = charts
        self.replays = [False] * len(runs)
        self.command = command
        first = runs[0].scenario
        self.title = f"Compare on {first.name}"
        self.same_scenario = all(
            r.scenario.model_dump(mode="json") == first.model_dump(mode="json") for r in runs[1:]
        )
        self.banners = [(r.label, b) for r in runs if (b := banner_text(r, days_planned))]
        self.warnings = [(r.label, w) for r in runs for w in gridlock_warnings(r)]
        self.base_label = runs[baseline].label

    def crn_note(self) -> str:
        if self.same_scenario:
            return (
                "Day k of every policy uses seed child k, so paired days share arrivals "
                "(common random numbers): the differences below are taken day by day and "
                "their interval excludes the day-to-day variation of demand."
            )
        return (
            "Warning: the runs do not share one scenario, so their days do not see the same "
            "arrivals; the paired differences below are not paired comparisons."
        )

    def paired_note(self) -> str:
        return (
            f"Difference = policy - baseline ({self.base_label}), per day, matched by day "
            "number; mean over days with a 95% Student-t interval (empty with one day)."
        )


_TOTAL_FORMATS = {"Utilisation": "%.3f", "Wait (steps)": "%.2f", "Fraction of bound": "%.3f"}


def _compare_md(ctx: _Context) -> str:
    out = [f"# {md_escape(ctx.title)}", ""]
    for label, banner in ctx.banners:
        out += [f"> **{md_escape(label)}: {banner}**", ""]
    for label, line in ctx.warnings:
        out += [f"> **Warning, {md_escape(label)}: {md_escape(line)}**", ""]
    out += [md_escape(ctx.crn_note()), ""]
    if ctx.command:
        out += [f"Command: `{shlex.join(ctx.command)}`", ""]
    out += ["## Reports per policy", ""]
    for run, folder, replay in zip(ctx.runs, ctx.folders, ctx.replays, strict=True):
        line = f"- {md_escape(run.label)}: [report]({folder}/report.md)"
        if replay:
            line += f", [replay]({folder}/replay.html)"
        out.append(line)
    out += [
        "",
        "## Totals per policy (mean per day)",
        "",
        markdown_table(ctx.totals, float_format="%.1f", formats=_TOTAL_FORMATS),
        "",
    ]
    if "compare_orders.svg" in ctx.charts:
        out += ["![Orders fulfilled per day by policy](compare_orders.svg)", ""]
    out += [
        f"## Paired difference versus {md_escape(ctx.base_label)}",
        "",
        md_escape(ctx.paired_note()),
        "",
    ]
    if len(ctx.paired):
        out += [markdown_table(ctx.paired, float_format="%.1f"), ""]
    else:
        out += ["(Only one policy: nothing to compare.)", ""]
    for name, (caption, _) in ctx.charts.items():
        if name.startswith("compare_paired_"):
            out += [f"![{md_escape(caption)}]({name})", ""]
    for what in ("fulfilled", "distance"):
        out += [
            f"## {SEED_TABLE_TITLES[what]}, all policies (Total per day)",
            "",
            markdown_table(day_totals_frame(ctx.runs, what), float_format=SEED_FLOAT_FORMAT),
            "",
        ]
    out += ["## Per policy", ""]
    for run in ctx.runs:
        for what in ("fulfilled", "distance"):
            out += [
                f"### {SEED_TABLE_TITLES[what]}, {md_escape(run.label)}",
                "",
                markdown_table(seed_table(run, what), float_format=SEED_FLOAT_FORMAT),
                "",
            ]
    return "\n".join(out)


def _compare_html(ctx: _Context) -> str:
    body = [
        f'<div class="banner">{html.escape(label)}: {html.escape(b)}</div>'
        for label, b in ctx.banners
    ]
    body += [
        f'<div class="banner alert">Warning, {html.escape(label)}: {html.escape(line)}</div>'
        for label, line in ctx.warnings
    ]
    body.append(f"<h1>{html.escape(ctx.title)}</h1>")
    body.append(f'<p class="note">{html.escape(ctx.crn_note())}</p>')
    if ctx.command:
        body.append(f"<p>Command: <code>{html.escape(shlex.join(ctx.command))}</code></p>")
    body += ["<h2>Reports per policy</h2>", '<ul class="links">']
    for run, folder, replay in zip(ctx.runs, ctx.folders, ctx.replays, strict=True):
        href = html.escape(folder, quote=True)
        item = f'<li>{html.escape(run.label)}: <a href="{href}/report.html">report</a>'
        if replay:
            item += f', <a href="{href}/replay.html">replay</a>'
        body.append(item + "</li>")
    body += [
        "</ul>",
        "<h2>Totals per policy (mean per day)</h2>",
        html_table(ctx.totals, float_format="%.1f", formats=_TOTAL_FORMATS),
    ]
    if "compare_orders.svg" in ctx.charts:
        body.append(f'<figure class="chart">{ctx.charts["compare_orders.svg"][1]}</figure>')
    body += [
        f"<h2>Paired difference versus {html.escape(ctx.base_label)}</h2>",
        f'<p class="note">{html.escape(ctx.paired_note())}</p>',
    ]
    if len(ctx.paired):
        body.append(html_table(ctx.paired, float_format="%.1f"))
    else:
        body.append("<p>(Only one policy: nothing to compare.)</p>")
    for name, (_, svg) in ctx.charts.items():
        if name.startswith("compare_paired_"):
            body.append(f'<figure class="chart">{svg}</figure>')
    for what in ("fulfilled", "distance"):
        body += [
            f"<h2>{SEED_TABLE_TITLES[what]}, all policies (Total per day)</h2>",
            html_table(day_totals_frame(ctx.runs, what), float_format=SEED_FLOAT_FORMAT),
        ]
    body.append("<h2>Per policy</h2>")
    for run in ctx.runs:
        for what in ("fulfilled", "distance"):
            body += [
                f"<h3>{SEED_TABLE_TITLES[what]}, {html.escape(run.label)}</h3>",
                html_table(seed_table(run, what), float_format=SEED_FLOAT_FORMAT),
            ]
    return html_page(ctx.title, body)
