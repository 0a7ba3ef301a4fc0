"""Reports: the seed's table layout, atomic writes, run folders, compare, plots."""

from __future__ import annotations

import dataclasses
import io
import json
import math
import os
from pathlib import Path
from types import SimpleNamespace
from xml.etree import ElementTree

import numpy as np
import pandas as pd
import pytest
from rich.console import Console

from whsim.atomic import atomic_write_bytes, atomic_write_csv, atomic_write_text
from whsim.errors import WhsimError
from whsim.layout import Layout
from whsim.metrics import ORDER_LOG_COLUMNS, SUMMARY_COLUMNS, DayResult, RunResult
from whsim.report import (
    paired_difference,
    plots,
    print_compare,
    print_run,
    run_folder_name,
    seed_table,
    seed_table_csv,
    summary_frame,
    tables,
    write_compare,
    write_run,
)

GRID = "####E#####\n..........\n.........."
T_975_DF2 = 4.302652729911275  # Student t quantile 0.975 with 2 degrees of freedom


def fake_scenario(name: str = "tiny", description: str = "A tiny floor.", days: int = 3):
    dump = {
        "name": name,
        "description": description,
        "seed": 7,
        "days": days,
        "horizon": 100,
        "step_seconds": 36.0,
        "fleet": {"robots": 2, "idle": "stay", "entrance_capacity": None},
        "demand": {
            "orders_per_hour": 10.0,
            "classes": [
                {"name": "A", "cells": 2, "orders": 0.6},
                {"name": "B", "cells": 0.5, "orders": 0.4},
            ],
        },
    }
    return SimpleNamespace(
        name=name,
        description=description,
        step_seconds=36.0,
        horizon=100,
        days=days,
        fleet=SimpleNamespace(robots=2),
        build_layout=lambda: Layout.from_ascii(GRID, name="tiny"),
        model_dump=lambda mode="python": json.loads(json.dumps(dump)),
    )


def fake_day(day: int, distance: list[int], fulfilled: list[int], lost: int = 1) -> DayResult:
    """A day whose order log agrees with the per-robot fulfilled counts."""
    layout = Layout.from_ascii(GRID)
    rows = []
    oid = 0
    for robot, count in enumerate(fulfilled, start=1):
        for k in range(count):
            cell = 1 + (oid % (layout.n_cells - 1))
            r, c = layout.coords[cell]
            rows.append([day, oid, cell, r, c, "A", float(k), k + 2.0, k + 5.0, robot, False])
            oid += 1
    for _ in range(lost):
        rows.append([day, oid, 3, 1, 2, "B", 50.0, np.nan, np.nan, 0, True])
        oid += 1
    orders = pd.DataFrame(rows, columns=ORDER_LOG_COLUMNS)
    arrivals = np.bincount(orders["cell"], minlength=layout.n_cells)
    visits = np.arange(2 * layout.n_cells).reshape(2, layout.n_cells) % 5
    n = len(distance)
    return DayResult(
        day=day,
        horizon=100,
        distance=np.array(distance),
        fulfilled=np.array(fulfilled),
        pickups=np.array(fulfilled),
        idle_steps=np.full(n, 20),
        blocked_steps=np.zeros(n, int),
        stalls=np.zeros(n, int),
        orders=orders,
        arrivals_by_cell=arrivals,
        visits=visits,
    )


def fake_run(
    days: list[DayResult], label: str = "asnas", complete: bool = True, scenario=None
) -> RunResult:
    return RunResult(
        scenario=scenario or fake_scenario(),
        label=label,
        dispatcher=label,
        navigator="shortest-path",
        days=days,
        complete=complete,
    )


@pytest.fixture
def two_days() -> RunResult:
    # Day rows of the seed's "No Swap" tables.
    return fake_run([fake_day(1, [21866, 8422], [17, 6]), fake_day(2, [23736, 10144], [20, 7])])


# ------------------------------------------------------------------ tables
def test_seed_table_csv_is_the_seed_layout(two_days: RunResult) -> None:
    assert seed_table_csv(two_days, "distance") == (
        "Day,Robot 1,Robot 2,Total\n"
        "Day 1,21866.0,8422.0,30288.0\n"
        "Day 2,23736.0,10144.0,33880.0\n"
        "Average,22801.0,9283.0,32084.0\n"
    )
    assert seed_table_csv(two_days, "fulfilled") == (
        "Day,Robot 1,Robot 2,Total\n"
        "Day 1,17.0,6.0,23.0\n"
        "Day 2,20.0,7.0,27.0\n"
        "Average,18.5,6.5,25.0\n"
    )


def test_seed_table_rows_and_average() -> None:
    run = fake_run(
        [fake_day(1, [5, 1], [2, 0]), fake_day(2, [7, 2], [3, 1]), fake_day(3, [6, 4], [1, 1])]
    )
    t = seed_table(run, "distance")
    assert list(t.columns) == ["Day", "Robot 1", "Robot 2", "Total"]
    assert list(t["Day"]) == ["Day 1", "Day 2", "Day 3", "Average"]
    days = t.iloc[:3, 1:].to_numpy(float)
    np.testing.assert_allclose(t.iloc[3, 1:].to_numpy(float), days.mean(axis=0))
    np.testing.assert_allclose(days[:, 2], days[:, :2].sum(axis=1))
    assert seed_table_csv(run, "distance").splitlines()[-1] == "Average,6.0,2.3,8.3"
    with pytest.raises(ValueError, match="'distance' or 'fulfilled'"):
        seed_table(run, "speed")  # type: ignore[arg-type]


def test_seed_table_of_a_run_without_days_is_the_header() -> None:
    assert seed_table_csv(fake_run([]), "fulfilled") == "Day,Robot 1,Robot 2,Total\n"


def test_summary_frame_starts_with_the_summary_columns(two_days: RunResult) -> None:
    cols = list(summary_frame(two_days).columns)
    assert cols[: len(SUMMARY_COLUMNS)] == SUMMARY_COLUMNS
    assert "stalls" in cols[len(SUMMARY_COLUMNS) :]


def test_summaries_once_computes_each_run_once_and_hands_out_copies(
    two_days: RunResult, monkeypatch
) -> None:
    from whsim.report.tables import summaries_once

    other = fake_run([fake_day(1, [5, 6], [1, 2])])
    plain = {id(r): summary_frame(r) for r in (two_days, other)}
    for run in (two_days, other):  # the frame is the run's summary, columns in order
        want = run.summary()
        extra = [c for c in want.columns if c not in SUMMARY_COLUMNS]
        pd.testing.assert_frame_equal(
            plain[id(run)], want.reindex(columns=[*SUMMARY_COLUMNS, *extra])
        )
    calls: list[str] = []
    frame = tables._summary_frame

    def counted(run: RunResult) -> pd.DataFrame:
        calls.append(run.label)
        return frame(run)

    monkeypatch.setattr(tables, "_summary_frame", counted)
    with summaries_once():
        with summaries_once():  # nested: the same frames
            first = summary_frame(two_days)
        first.loc[0, "orders_fulfilled"] = -1  # a caller's change stays its own
        for run in (two_days, other, two_days):
            pd.testing.assert_frame_equal(summary_frame(run), plain[id(run)])
    assert len(calls) == 2
    summary_frame(two_days)  # outside: computed afresh, the runs may have changed
    assert len(calls) == 3


def test_a_days_summary_row_is_computed_once_per_day(two_days: RunResult, monkeypatch) -> None:
    calls: list[int] = []
    summary = DayResult.summary

    def counted(day: DayResult) -> dict:
        calls.append(day.day)
        return summary(day)

    monkeypatch.setattr(DayResult, "summary", counted)
    days = [dataclasses.replace(d) for d in two_days.days]  # days no report has seen
    run = dataclasses.replace(two_days, days=days)
    first = summary_frame(run)
    longer = dataclasses.replace(run, days=[*days, dataclasses.replace(days[0], day=3)])
    pd.testing.assert_frame_equal(summary_frame(longer).iloc[:2], first)
    assert calls == [1, 2, 3]  # a finished day's row is kept; the new day's is made


def test_paired_difference_matches_a_hand_computation() -> None:
    a = fake_run([fake_day(d, [10, 10], f) for d, f in ((1, [10, 0]), (2, [6, 6]), (3, [14, 0]))])
    # b's days come in another order and it has a day a lacks: matched by number.
    b = fake_run(
        [
            fake_day(d, [10, 10], f)
            for d, f in ((3, [9, 8]), (1, [13, 0]), (2, [12, 0]), (4, [99, 0]))
        ],
        label="b",
    )
    d = paired_difference(a, b, "orders_fulfilled")
    # Differences b - a on days 1, 2, 3: 13-10, 12-12, 17-14.
    assert d["days"] == [1, 2, 3]
    assert d["differences"] == [3.0, 0.0, 3.0]
    assert d["n"] == 3
    assert d["mean"] == pytest.approx(2.0)
    std = math.sqrt(((3 - 2) ** 2 + (0 - 2) ** 2 + (3 - 2) ** 2) / 2)
    assert d["std"] == pytest.approx(std)
    half = T_975_DF2 * std / math.sqrt(3)
    assert d["ci_low"] == pytest.approx(2.0 - half)
    assert d["ci_high"] == pytest.approx(2.0 + half)
    assert d["mean_a"] == pytest.approx(12.0)
    assert d["mean_b"] == pytest.approx(14.0)

    one = paired_difference(fake_run(a.days[:1]), fake_run(b.days[1:2]), "orders_fulfilled")
    assert one["n"] == 1 and one["mean"] == 3.0
    assert math.isnan(one["std"]) and math.isnan(one["ci_low"]) and math.isnan(one["ci_high"])
    with pytest.raises(KeyError, match="not a summary column"):
        paired_difference(a, b, "speed")


# ------------------------------------------------------------------ atomic
def test_atomic_writes_replace_content_and_leave_no_temp_files(tmp_path: Path) -> None:
    target = tmp_path / "x.txt"
    target.write_text("old content that is longer")
    os.chmod(target, 0o640)
    atomic_write_text(target, "new\n")
    assert target.read_text() == "new\n"
    assert target.stat().st_mode & 0o777 == 0o640
    atomic_write_bytes(tmp_path / "b.bin", b"\x00\x01")
    assert (tmp_path / "b.bin").read_bytes() == b"\x00\x01"
    atomic_write_csv(
        tmp_path / "t.csv", pd.DataFrame({"a": [1.25]}), index=False, float_format="%.1f"
    )
    assert (tmp_path / "t.csv").read_text() == "a\n1.2\n"
    with pytest.raises(TypeError):
        atomic_write_bytes(target, "not bytes")  # type: ignore[arg-type]
    assert target.read_text() == "new\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b.bin", "t.csv", "x.txt"]


# --------------------------------------------------------------- write_run
@pytest.mark.slow
def test_write_run_files_and_refusal(tmp_path: Path, two_days: RunResult) -> None:
    out = tmp_path / "run"
    assert (
        write_run(two_days, out, plots=False, command=["whsim", "run", "tiny"], seeds={"seed": 7})
        == out
    )
    names = {p.name for p in out.iterdir()}
    assert {
        "distance.csv",
        "orders.csv",
        "summary.csv",
        "orders_log.csv",
        "run.json",
        "report.md",
        "report.html",
    } <= names
    assert not any(n.endswith(".tmp") for n in names)
    assert (out / "distance.csv").read_text() == seed_table_csv(two_days, "distance")
    assert (out / "orders.csv").read_text() == seed_table_csv(two_days, "fulfilled")
    log = pd.read_csv(out / "orders_log.csv")
    assert list(log.columns) == ORDER_LOG_COLUMNS and len(log) == 23 + 27 + 2
    meta = json.loads((out / "run.json").read_text())
    assert meta["status"] == "complete" and meta["days_finished"] == 2
    assert meta["seeds"] == {"seed": 7} and meta["command"] == ["whsim", "run", "tiny"]
    assert meta["scenario"]["name"] == "tiny" and meta["versions"]["numpy"] == np.__version__
    assert meta["whsim_version"]
    md = (out / "report.md").read_text()
    assert "Interrupted" not in md and "| Average | 22801.0 | 9283.0 | 32084.0 |" in md

    with pytest.raises(WhsimError, match="exists; pass --force to overwrite it"):
        write_run(two_days, out, plots=False)
    write_run(two_days, out, plots=False, force=True)
    empty = tmp_path / "empty"
    empty.mkdir()
    write_run(two_days, empty, plots=False)  # an empty folder is not in the way


@pytest.mark.slow
def test_incomplete_run_is_marked(tmp_path: Path) -> None:
    run = fake_run([fake_day(1, [3, 4], [1, 1]), fake_day(2, [5, 6], [2, 1])], complete=False)
    out = write_run(run, tmp_path / "r", plots=False)
    meta = json.loads((out / "run.json").read_text())
    assert meta["status"] == "incomplete"
    assert meta["days_finished"] == 2 and meta["days_planned"] == 3
    banner = "Interrupted: 2 of 3 days finished"
    md = (out / "report.md").read_text()
    assert banner in md.split("##")[0]  # at the top, before the first section
    html_text = (out / "report.html").read_text()
    assert html_text.index(banner) < html_text.index("<h1>")

    # The CLI's --days overrides the scenario's count.
    write_run(run, out, plots=False, force=True, days_planned=5)
    assert "Interrupted: 2 of 5 days finished" in (out / "report.md").read_text()
    assert json.loads((out / "run.json").read_text())["days_planned"] == 5

    # A run interrupted before its first day still gets a folder.
    out0 = write_run(fake_run([], complete=False), tmp_path / "r0")
    assert "Interrupted: 0 of 3 days finished" in (out0 / "report.md").read_text()


def test_html_escapes_user_strings(tmp_path: Path) -> None:
    sc = fake_scenario(name="<script>alert(1)</script>", description='<img src=x onerror="y">')
    run = fake_run([fake_day(1, [3, 4], [1, 1])], label="a<b>&c", scenario=sc)
    out = write_run(run, tmp_path / "r", plots=False)
    text = (out / "report.html").read_text()
    assert "<script>" not in text and "<img src=x" not in text and "<b>&c" not in text
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in text
    assert "a&lt;b&gt;&amp;c" in text
    assert "\\<script>" in (out / "report.md").read_text()


@pytest.mark.slow
def test_figures_are_files_and_inline(tmp_path: Path, two_days: RunResult) -> None:
    layout = two_days.scenario.build_layout()
    for png in (
        plots.cumulative_orders_png(two_days),
        plots.day_summary_png(two_days, two_days.days[0], layout),
        plots.per_robot_bars_png(two_days),
        plots.compare_bars_png([two_days, two_days]),
    ):
        assert png.startswith(b"\x89PNG")
    out = write_run(two_days, tmp_path / "r")
    figures = sorted(p.name for p in out.iterdir() if p.suffix in (".png", ".svg"))
    assert figures == [
        "cumulative_orders.svg",
        "heatmap_arrivals.png",
        "heatmap_visits.png",
        "per_robot.svg",
    ]
    for name in ("cumulative_orders.svg", "per_robot.svg"):
        root = ElementTree.fromstring((out / name).read_text())
        assert root.tag == "{http://www.w3.org/2000/svg}svg"
    assert (out / "heatmap_visits.png").read_bytes().startswith(b"\x89PNG")
    md = (out / "report.md").read_text()
    assert "](cumulative_orders.svg)" in md and "](heatmap_arrivals.png)" in md
    page = (out / "report.html").read_text()
    # Two fleet heatmaps and one panel per robot, all embedded; the charts inline.
    assert page.count('src="data:image/png;base64,') == 2 + two_days.robots
    assert page.count("<svg ") >= 2
    # A rewrite without plots removes the old figures and their links.
    write_run(two_days, out, plots=False, force=True)
    assert not [p for p in out.iterdir() if p.suffix in (".png", ".svg")]
    assert ".png" not in (out / "report.md").read_text()
    assert ".svg" not in (out / "report.md").read_text()


# ----------------------------------------------------------------- compare
def test_run_folder_name() -> None:
    assert run_folder_name("asnas:swap=true;alpha=0.5") == "asnas_swap-true,alpha-0.5"
    assert run_folder_name("a/b\\c") == "a_b_c"
    assert run_folder_name("..x y") == "__x_y"
    assert run_folder_name("asnas-swap+shortest-path") == "asnas-swap+shortest-path"
    assert run_folder_name("") == "run"


@pytest.mark.slow
def test_write_compare(tmp_path: Path) -> None:
    a = fake_run(
        [fake_day(d, [10, 10], f) for d, f in ((1, [10, 0]), (2, [6, 6]), (3, [14, 0]))],
        label="asnas",
    )
    b = fake_run(
        [fake_day(d, [12, 9], f) for d, f in ((1, [13, 0]), (2, [12, 0]), (3, [9, 8]))],
        label="asnas:swap=true",
    )
    c = fake_run(b.days, label="asnas;swap=true")
    out = write_compare([a, b, c], tmp_path / "cmp", plots=False)
    assert {p.name for p in out.iterdir() if p.is_dir()} == {
        "asnas",
        "asnas_swap-true",
        "asnas,swap-true",
    }
    assert (out / "asnas_swap-true" / "orders.csv").read_text() == seed_table_csv(b, "fulfilled")
    paired = pd.read_csv(out / "compare_paired.csv")
    row = paired[
        (paired["Policy"] == "asnas:swap=true") & (paired["Measure"] == "Orders fulfilled")
    ]
    half = T_975_DF2 * math.sqrt(3) / math.sqrt(3)  # differences 3, 0, 3: std sqrt(3)
    assert row["Mean difference"].item() == pytest.approx(2.0)
    assert row["95% low"].item() == pytest.approx(2.0 - half)
    assert row["95% high"].item() == pytest.approx(2.0 + half)
    dist = paired[(paired["Policy"] == "asnas:swap=true") & (paired["Measure"] == "Distance")]
    assert dist["Mean difference"].item() == pytest.approx(1.0) and dist["Std"].item() == 0
    totals = pd.read_csv(out / "compare_totals.csv")
    assert list(totals["Orders fulfilled"]) == pytest.approx([12.0, 14.0, 14.0])
    md = (out / "compare.md").read_text()
    assert "common random numbers" in md
    assert (
        f"| asnas:swap=true | Orders fulfilled | 12.0 | 14.0 | 2.0 | 1.7 | 3 | "
        f"{2 - half:.1f} | {2 + half:.1f} |" in md
    )
    assert "### Orders Fulfilled, asnas;swap=true" in md
    assert "common random numbers" in (out / "compare.html").read_text()

    with pytest.raises(WhsimError, match="exists; pass --force"):
        write_compare([a, b], out)
    write_compare([a, a], out, force=True, baseline=1, plots=False)
    assert {"asnas", "asnas-2"} <= {p.name for p in out.iterdir()}
    with pytest.raises(WhsimError, match="baseline"):
        write_compare([a], tmp_path / "bad", baseline=1)


def test_compare_of_one_policy(tmp_path: Path, two_days: RunResult) -> None:
    out = write_compare([two_days], tmp_path / "one", plots=False)
    assert not list(out.glob("compare_*.svg"))  # no charts without plots
    assert "nothing to compare" in (out / "compare.md").read_text()
    # With plots, one policy gets its totals chart and no paired chart.
    out = write_compare([two_days], tmp_path / "one", plots=True, force=True)
    assert sorted(p.name for p in out.glob("compare_*.svg")) == ["compare_orders.svg"]


# ---------------------------------------------------------------- terminal
def test_terminal_tables(two_days: RunResult) -> None:
    buf = io.StringIO()
    console = Console(file=buf, width=100)
    print_run(two_days, console)
    text = buf.getvalue()
    assert "\x1b[" not in text  # not a terminal: no colour codes
    assert "Distance Travelled, asnas" in text and "Orders Fulfilled, asnas" in text
    assert "21866.0" in text and "32084.0" in text and "Average" in text
    other = fake_run(two_days.days, label="asnas-swap[x]")
    buf.seek(0)
    buf.truncate()
    print_compare([two_days, other], console)
    text = buf.getvalue()
    assert "asnas-swap[x]" in text and "Paired difference versus asnas" in text


@pytest.mark.parametrize("width", [60, 80, 200])
def test_compare_in_the_terminal_never_cuts_a_policy_label(two_days: RunResult, width) -> None:
    labels = ["asnas", "asnas-swap", "asnas-swap:chaining=true", "asnas-swap:chaining=false"]
    runs = [fake_run(two_days.days, label=label) for label in labels]
    buf = io.StringIO()
    print_compare(runs, Console(file=buf, width=width))
    text = buf.getvalue()
    assert "\u2026" not in text  # no ellipsis anywhere
    lines = text.splitlines()
    assert max(len(line.rstrip()) for line in lines) <= width
    tail = text[text.index("Totals per policy") - 400 :]
    for label in labels:
        # Each label whole on one line: in the table, or in the legend of keys.
        assert any(label in line for line in tail.splitlines()), label
    if width < 200:
        assert "P3  asnas-swap:chaining=true" in text  # keyed, with the legend above


def test_order_log_csv_from_day_chunks_matches_pandas(two_days: RunResult) -> None:
    from whsim.report.render import orders_log_csv

    want = two_days.orders_log().to_csv(index=False, lineterminator="\n")
    assert orders_log_csv(two_days) == want
    assert orders_log_csv(two_days) == want  # from the cache
    # A day whose columns have other types: the whole log goes through pandas.
    odd = fake_day(3, [5, 6], [1, 1])
    odd.orders["robot"] = odd.orders["robot"].astype(float)
    mixed = fake_run([*two_days.days, odd])
    assert orders_log_csv(mixed) == mixed.orders_log().to_csv(index=False, lineterminator="\n")
    assert orders_log_csv(fake_run([])) == ",".join(ORDER_LOG_COLUMNS) + "\n"


def test_summary_is_turned_and_labelled_in_the_reports(tmp_path: Path, two_days: RunResult) -> None:
    out = write_run(two_days, tmp_path / "r", plots=False)
    md = (out / "report.md").read_text()
    section = md.split("## Summary per day", 1)[1].split("##", 1)[0]
    assert "| Measure | Day 1 | Day 2 | Mean |" in section
    assert "| Orders fulfilled |" in section and "orders_fulfilled" not in section
    # The CSV keeps the normative names.
    assert (out / "summary.csv").read_text().startswith(",".join(SUMMARY_COLUMNS))


# ------------------------------------------------------------ train defaults
def test_train_writes_under_reports_training_and_evaluates_within_its_budget() -> None:
    from whsim.training import default_eval_horizon, default_train_dir, eval_plan

    assert default_train_dir("seed-replica", "m1") == Path("reports/training/seed-replica/m1")
    assert default_train_dir("scenarios/my floor.yaml", "assign") == Path(
        "reports/training/my-floor/assign"
    )
    # A small budget evaluates on an hour, a large one on the whole day, never more.
    assert default_eval_horizon(2_000, 64_800) == 3_600
    assert default_eval_horizon(20_000, 64_800) == 20_000
    assert default_eval_horizon(100_000, 64_800) == 64_800
    assert default_eval_horizon(2_000, 900) == 900
    assert "3,600 steps (1 h) of the day's 64,800" in eval_plan(1, 3_600, 64_800, 1.0)
    assert "(a whole day)" in eval_plan(2, 64_800, 64_800, 1.0)


def test_a_replay_survives_a_rewrite_of_its_run_and_is_linked(
    tmp_path: Path, two_days: RunResult
) -> None:
    out = write_run(two_days, tmp_path / "r", plots=False)
    page = (out / "report.html").read_text()
    assert '<a href="replay.html">' not in page and "whsim replay THIS_FOLDER" in page
    (out / "replay.html").write_text("<!DOCTYPE html><title>replay</title>")
    write_run(two_days, out, force=True)  # the CLI's final write, after `whsim replay`
    assert (out / "replay.html").read_text().endswith("<title>replay</title>")
    assert '<a href="replay.html">' in (out / "report.html").read_text()
    assert "](replay.html)" in (out / "report.md").read_text()
    # Another policy in the same folder: the old replay is not its replay.
    write_run(fake_run(two_days.days, label="random"), out, force=True)
    assert not (out / "replay.html").exists()
    assert '<a href="replay.html">' not in (out / "report.html").read_text()


def test_compare_links_each_report_and_a_replay_where_there_is_one(
    tmp_path: Path, two_days: RunResult
) -> None:
    runs = [two_days, fake_run(two_days.days, label="asnas-swap")]
    out = write_compare(runs, tmp_path / "c", plots=False)
    (out / "asnas" / "replay.html").write_text("<!DOCTYPE html><title>replay</title>")
    write_compare(runs, out, force=True)
    page = (out / "compare.html").read_text()
    assert '<a href="asnas/report.html">report</a>' in page
    assert '<a href="asnas/replay.html">replay</a>' in page
    assert '<a href="asnas-swap/report.html">report</a>' in page
    assert "asnas-swap/replay.html" not in page
    md = (out / "compare.md").read_text()
    assert "[report](asnas/report.md), [replay](asnas/replay.html)" in md
    # The Folder column only repeated the policy: the page leaves it to the CSV.
    assert "<th>Folder</th>" not in page
    assert "Folder" in (out / "compare_totals.csv").read_text().splitlines()[0]


def test_compare_charts_are_standalone_svg_files(tmp_path: Path, two_days: RunResult) -> None:
    runs = [two_days, fake_run(two_days.days, label="a<b")]
    out = write_compare(runs, tmp_path / "c")
    svg = "{http://www.w3.org/2000/svg}"
    for name in ("compare_orders.svg", "compare_paired_orders.svg", "compare_paired_distance.svg"):
        root = ElementTree.fromstring((out / name).read_text())  # well-formed, labels escaped
        assert root.tag == f"{svg}svg"
        assert f"]({name})" in (out / "compare.md").read_text()
    # One dot per policy in the totals chart, one per other policy in each paired chart.
    totals = ElementTree.fromstring((out / "compare_orders.svg").read_text())
    assert len(totals.findall(f".//{svg}circle")) == 2
    paired = ElementTree.fromstring((out / "compare_paired_orders.svg").read_text())
    assert [t.text for t in paired.iter(f"{svg}text") if t.text == "a<b"] == ["a<b"]


def test_order_log_cache_lets_go_of_finished_runs(two_days: RunResult) -> None:
    import gc

    from whsim.report import staging
    from whsim.report.render import orders_log_csv

    run = fake_run([fake_day(7, [1, 2], [1, 1])])
    orders_log_csv(run)
    key = id(run.days[0])
    assert key in staging._DAY_CSV
    del run
    gc.collect()
    assert key not in staging._DAY_CSV  # the cache holds days weakly


def test_cells_once_formats_a_frames_cells_once_for_both_pages(monkeypatch) -> None:
    from whsim.report import markup

    df = pd.DataFrame({"a": [1.25, float("nan")], "b": ["x|y", "<z>"], "c": [True, False]})
    want = (markup.markdown_table(df, formats={"a": "%.1f"}), markup.html_table(df))
    calls: list[int] = []
    fmt = markup._format_cells

    def counted(frame, float_format, formats):
        calls.append(id(frame))
        return fmt(frame, float_format, formats)

    monkeypatch.setattr(markup, "_format_cells", counted)
    with markup.cells_once():
        got = (markup.markdown_table(df, formats={"a": "%.1f"}), markup.html_table(df))
        again = markup.markdown_table(df, formats={"a": "%.1f"})
    assert got == want and again == want[0]
    assert len(calls) == 2  # one per (frame, formats): the repeat was kept
    markup.markdown_table(df)  # outside: formatted afresh (the frame may have changed)
    assert len(calls) == 3
