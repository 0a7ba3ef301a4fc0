"""Gridlock is measured and shown: frozen robots, the worst hour, the banner, the heatmap."""

from __future__ import annotations

import io
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from rich.console import Console

from whsim.cli import common
from whsim.demand import Arrivals
from whsim.engine import DayEngine, simulate
from whsim.errors import ScenarioError
from whsim.layout import Action, Layout
from whsim.metrics import (
    DEFAULT_GRIDLOCK_WINDOW,
    GRIDLOCK_COLUMNS,
    ORDER_LOG_COLUMNS,
    DayResult,
    RunResult,
    frozen_robots,
    gridlock_window,
    hourly_fulfilled,
)
from whsim.report import print_compare, print_run, write_compare, write_run
from whsim.report.render import MAX_FROZEN_LISTED, gridlock_warnings
from whsim.report.tables import summary_frame
from whsim.scenario import Scenario, load_scenario, parse_scenario, scenario_json_schema
from whsim.world import NO_ORDER, World

S, L, R = int(Action.STAY), int(Action.LEFT), int(Action.RIGHT)

CORRIDOR = """\
name: corridor
horizon: {horizon}
{extra}
layout:
  grid: |
    E...E
fleet:
  robots: 2
demand:
  orders_per_hour: 1
  classes:
    - name: A
      cells: 1.0
      orders: 1.0
"""
"""A one-lane corridor, one entrance at each end; robot 1 starts on (0, 0), robot 2 on (0, 4)."""


class Crossing:
    """Each robot serves the waiting order farthest along the corridor from its own end.

    With orders on (0, 3) and (0, 1), robot 1 (from the left) heads right and
    robot 2 (from the right) heads left: they meet head-on in the lane.
    """

    def reset(self, view, rng, context) -> None:
        pass

    def assign(self, view) -> np.ndarray:
        out = np.full(view.n_robots, NO_ORDER, dtype=np.int64)
        waiting = view.waiting_orders()
        if len(waiting) >= 2:
            cells = view.order_cell[waiting]
            out[0], out[1] = waiting[np.argmax(cells)], waiting[np.argmin(cells)]
        return out


class Pushy:
    """Always the first shortest-path move, never waiting or stepping aside."""

    def reset(self, view, rng, context) -> None:
        pass

    def moves(self, view, goals: np.ndarray) -> np.ndarray:
        return view.layout.next_action(goals, view.robot_cell)


def corridor(horizon: int = 600, extra: str = "") -> Scenario:
    return parse_scenario(CORRIDOR.format(horizon=horizon, extra=extra))


def gridlocked_day(sc: Scenario) -> DayResult:
    # Both orders at t = 0.5: the tick at 1 assigns them, and the robots walk into each
    # other: tick 1 both move (stamp 2), tick 2 robot 1 wins cell (0, 2) (stamp 3) and
    # robot 2 is refused; from tick 3 on the two ask to swap head-on, which never moves.
    cells = [sc.build_layout().cell_at(0, c) for c in (3, 1)]
    arrivals = Arrivals(np.array([0.5, 0.5]), np.array(cells), np.array([0, 0]))
    return DayEngine(sc, 1, Crossing(), Pushy(), arrivals=arrivals).run()


def one_run(sc, day: DayResult, label: str = "crossing") -> RunResult:
    return RunResult(scenario=sc, label=label, dispatcher=label, navigator="pushy", days=[day])


# ---------------------------------------------------------------- the engine
def test_head_on_corridor_freezes_both_robots() -> None:
    day = gridlocked_day(corridor())
    assert day.last_moved.tolist() == [3, 2]
    assert day.frozen_robots.tolist() == [1, 2]  # 1-based, as in the tables
    assert day.frozen_cells.tolist() == [[0, 2], [0, 3]]
    lay = corridor().build_layout()
    # Each robot is refused every tick from its last move to the end of the day.
    assert day.blocked_by_cell[lay.cell_at(0, 2)] == 600 - 3
    assert day.blocked_by_cell[lay.cell_at(0, 3)] == 600 - 2
    assert day.blocked_by_cell.sum() == day.blocked_steps.sum()
    row = day.summary()
    assert row["frozen_end"] == 2
    assert list(row)[-2:] == GRIDLOCK_COLUMNS
    # A day shorter than an hour: its worst "hour" is the whole day (nothing delivered).
    assert day.hourly_fulfilled.tolist() == [0] and row["throughput_min_hour"] == 0


def test_gridlock_window_is_read_from_the_scenario() -> None:
    # Robot 1 last moved at 3 and robot 2 at 2: still for 597 and 598 steps of 600.
    assert gridlocked_day(corridor(extra="gridlock_window: 597")).frozen_robots.tolist() == [1, 2]
    assert gridlocked_day(corridor(extra="gridlock_window: 598")).frozen_robots.tolist() == [2]
    assert gridlocked_day(corridor(extra="gridlock_window: 599")).frozen_end == 0


def test_a_day_shorter_than_the_window_uses_the_whole_day() -> None:
    # 200 steps < 300: frozen means "did not move all day", and these robots did move.
    day = gridlocked_day(corridor(horizon=200))
    assert day.frozen_end == 0 and gridlock_window(corridor(horizon=200), 200) == 200


# ------------------------------------------------------------- banner, report
@pytest.mark.slow
def test_banner_names_the_frozen_robots_and_cells(tmp_path: Path) -> None:
    sc = corridor()
    run = one_run(sc, gridlocked_day(sc))
    want = (
        "GRIDLOCK on day 1: 2 robots with work did not move in the last 300 steps: "
        "robot 1 at (0, 2), robot 2 at (0, 3)"
    )
    assert gridlock_warnings(run) == [want]

    out = write_run(run, tmp_path / "r")
    md = (out / "report.md").read_text()
    assert f"> **Warning: {want}**" in md.split("##")[0]  # at the top, before any section
    page = (out / "report.html").read_text()
    assert page.index(f'<div class="banner alert">Warning: {want}</div>') < page.index("<h1>")
    frozen = pd.read_csv(out / "frozen.csv")
    assert frozen.to_dict("records") == [
        {"day": 1, "robot": 1, "row": 0, "col": 2, "last_moved": 3},
        {"day": 1, "robot": 2, "row": 0, "col": 3, "last_moved": 2},
    ]
    summary = pd.read_csv(out / "summary.csv")
    assert list(summary.columns[-2:]) == GRIDLOCK_COLUMNS
    assert summary["frozen_end"].tolist() == [2]
    # The congestion heatmap is drawn, linked and embedded.
    assert (out / "congestion.png").read_bytes().startswith(b"\x89PNG")
    assert "](congestion.png)" in md
    # the floor heatmaps (arrivals, visits, congestion) and the per-robot panels
    assert page.count('src="data:image/png;base64,') == 5

    buf = io.StringIO()
    print_run(run, Console(file=buf, width=120))
    assert f"Warning: {want}" in buf.getvalue()
    buf = io.StringIO()
    print_run(run, Console(file=buf, width=120), warnings=False)
    assert "GRIDLOCK" not in buf.getvalue()

    cmp = write_compare([run, one_run(sc, run.days[0], "other")], tmp_path / "c", plots=False)
    assert f"> **Warning, other: {want}**" in (cmp / "compare.md").read_text()
    assert f"Warning, crossing: {want}" in (cmp / "compare.html").read_text()
    buf = io.StringIO()
    print_compare([run], Console(file=buf, width=120))
    assert "GRIDLOCK on day 1" in buf.getvalue()


def test_cli_prints_the_warning_on_stderr(capsys: pytest.CaptureFixture[str]) -> None:
    sc = corridor()
    run = one_run(sc, gridlocked_day(sc))
    common.warn_gridlock([run], labels=False)
    common.warn_gridlock([run], labels=True)
    err = capsys.readouterr().err.splitlines()
    assert err[0].startswith("warning: GRIDLOCK on day 1: 2 robots with work")
    assert err[1].startswith("warning: crossing: GRIDLOCK on day 1:")
    assert common.run_json(run, Path("x"))["warnings"] == gridlock_warnings(run)


def test_long_lists_are_capped() -> None:
    n = MAX_FROZEN_LISTED + 3
    day = hand_day(2, hourly=[10, 9])
    day.frozen_robots = np.arange(1, n + 1)
    day.frozen_cells = np.stack([np.zeros(n, int), np.arange(n)], axis=1)
    run = one_run(hand_scenario(), day)
    (line,) = gridlock_warnings(run)
    assert line.startswith(f"GRIDLOCK on day 2: {n} robots with work did not move")
    assert f"robot {MAX_FROZEN_LISTED} at (0, {MAX_FROZEN_LISTED - 1})" in line
    assert f"robot {MAX_FROZEN_LISTED + 1} at" not in line
    assert line.endswith(", and 3 more (frozen.csv lists all)")


# ------------------------------------------------------------- a normal day
@pytest.mark.slow
def test_a_normal_seed_replica_day_has_no_gridlock(tmp_path: Path) -> None:
    run = simulate(load_scenario("seed-replica", horizon=7200, days=1), "asnas-swap")
    (day,) = run.days
    assert day.frozen_end == 0 and len(day.frozen_cells) == 0
    assert len(day.hourly_fulfilled) == 2 and day.throughput_collapse() is None
    assert day.hourly_fulfilled.sum() == day.fulfilled.sum()  # no partial hour: 2 h exactly
    assert gridlock_warnings(run) == []
    row = summary_frame(run).iloc[0]
    assert row["frozen_end"] == 0 and row["throughput_min_hour"] == day.hourly_fulfilled.min()
    out = write_run(run, tmp_path / "r")
    assert "Warning" not in (out / "report.md").read_text()
    assert 'class="banner' not in (out / "report.html").read_text()
    assert (out / "congestion.png").is_file()  # drawn for every run that records it
    assert pd.read_csv(out / "throughput.csv").to_dict("list") == {
        "day": [1, 1],
        "hour": [1, 2],
        "fulfilled": day.hourly_fulfilled.tolist(),
    }
    assert pd.read_csv(out / "frozen.csv").empty


@pytest.mark.slow
def test_cli_run_without_gridlock_prints_no_warning(tmp_path: Path) -> None:
    args = ["run", "seed-replica", "--horizon", "900", "--days", "1", "--out", "r", "--json"]
    proc = subprocess.run(
        [sys.executable, "-m", "whsim.cli", *args],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert "warning:" not in proc.stderr
    data = json.loads(proc.stdout)
    assert data["warnings"] == [] and data["days"][0]["frozen_end"] == 0


# -------------------------------------------------------- the hours of a day
def test_hourly_fulfilled_on_a_hand_made_log() -> None:
    # Stamps are t + 1: 3600 is the last tick of hour 1, 3601 the first of hour 2.
    hour1 = [1, 2, 100, 3599, 3600]
    hour2 = [3601]
    hour3 = [7201, 8000, 10800]
    partial = [10801, 10850, 10900, 10900]  # the last 100 steps: not a whole hour
    dropoff = np.array(hour1 + hour2 + hour3 + partial + [np.nan, np.nan], dtype=float)
    counts = hourly_fulfilled(dropoff, 10_900, 1.0)
    assert counts.tolist() == [5, 1, 3] and counts.dtype == np.int64
    # Two-second steps: an hour is 1,800 steps.
    assert hourly_fulfilled(np.array([1.0, 1800, 1801, 3600]), 3600, 2.0).tolist() == [2, 2]
    # 0.1 s steps: 36,000 steps make exactly one hour despite float rounding.
    assert hourly_fulfilled(np.array([36_000.0]), 36_000, 0.1).tolist() == [1]
    # A day shorter than an hour: one entry, the whole day's count.
    assert hourly_fulfilled(np.array([5.0, 900, np.nan]), 1000, 1.0).tolist() == [2]
    assert hourly_fulfilled(np.array([]), 1000, 1.0).tolist() == [0]
    assert hourly_fulfilled(np.array([]), 7200, 1.0).tolist() == [0, 0]


def test_worst_hour_and_collapse_on_a_hand_made_day() -> None:
    day = hand_day(2, hourly=[300, 340, 200, 12])
    assert day.summary()["throughput_min_hour"] == 12
    assert day.throughput_collapse() == (12, 340, 2)
    run = one_run(hand_scenario(), day)
    assert gridlock_warnings(run) == [
        "throughput collapsed on day 2: 12 orders in the last hour against 340 in the best "
        "hour (hour 2)"
    ]
    # Half the best hour exactly is not a collapse; a lone hour is its own best.
    assert hand_day(1, hourly=[340, 170]).throughput_collapse() is None
    assert hand_day(1, hourly=[0]).throughput_collapse() is None
    # A hand-built result without recorded hours: no figure, no warning.
    bare = hand_day(1, hourly=[])
    assert math.isnan(bare.summary()["throughput_min_hour"]) and bare.frozen_end == 0


def hand_scenario():
    return corridor(horizon=4 * 3600)


def hand_day(day: int, hourly: list[int]) -> DayResult:
    orders = pd.DataFrame(
        [[day, 0, 1, 0, 1, "A", 0.0, 1.0, 2.0, 1, False]], columns=ORDER_LOG_COLUMNS
    )
    z = np.zeros(2, dtype=np.int64)
    return DayResult(
        day=day,
        horizon=4 * 3600,
        distance=z,
        fulfilled=z,
        pickups=z,
        idle_steps=z,
        blocked_steps=z,
        stalls=z,
        orders=orders,
        arrivals_by_cell=np.zeros(5, dtype=np.int64),
        visits=np.zeros((2, 5), dtype=np.int64),
        hourly_fulfilled=np.array(hourly, dtype=np.int64),
    )


# ------------------------------------------------------- the world, by hand
def test_a_pick_station_dweller_is_not_frozen() -> None:
    lay = Layout.from_ascii("E...")
    w = World(lay, [1, 3], station_cells=[0])
    w.add_order(1, 0, 0.0, handling=10)  # under robot 1
    w.assign(np.array([0, NO_ORDER]))
    stamp = 0

    def tick(a: int, b: int) -> None:
        nonlocal stamp
        stamp += 1
        w.step(np.array([a, b]), float(stamp))

    tick(S, S)  # robot 1 picks its order up where it stands
    tick(L, L)  # robot 1 reaches the station and the arm holds it; robot 2 follows
    tick(R, L)  # robot 2 takes (0, 1): robot 1 asks to leave, the arm keeps it
    assert w.view.dwell_left[0] > 0 and w.last_moved.tolist() == [2, 3]
    # Loaded and still, but dwelling by rule: never frozen, whatever the window.
    assert frozen_robots(w, stamp, 1).tolist() == []
    while w.view.dwell_left[0] > 0:
        tick(R, S)
    dropped = int(w.order_table()["dropoff"][0])
    # New work behind robot 2, which stays idle in the way: robot 1 is refused each tick.
    w.add_order(2, 0, float(stamp))
    w.assign(np.array([1, NO_ORDER]))
    for _ in range(150):
        tick(R, S)
    w.check_invariants()
    assert w.last_moved.tolist() == [2, 3] and w.blocked_steps[0] > 100
    # A window that reaches back into the dwell (which ends in the drop-off) but not to
    # the last move: robot 1 was held by rule, not stuck.
    inside = stamp - dropped + 1
    assert stamp - inside >= 2
    assert frozen_robots(w, stamp, inside).tolist() == []
    # A window after the drop-off: still, with work, throughout: frozen. Robot 2 is idle.
    assert frozen_robots(w, stamp, inside - 1).tolist() == [0]


def test_frozen_needs_work_and_no_progress() -> None:
    lay = Layout.from_ascii("E..")
    w = World(lay, [2])
    assert frozen_robots(w, 500, 300).tolist() == []  # idle and still: not stuck
    w.add_order(1, 0, 0.0)
    w.assign(np.array([0]))
    # Assigned but never moved: frozen once the window passes (a human could block it).
    assert frozen_robots(w, 500, 300).tolist() == [0]
    assert frozen_robots(w, 0, 300).tolist() == []  # no tick yet
    # An order that arrives under the robot is picked up without a move: progress.
    w2 = World(lay, [1])
    w2.add_order(1, 0, 0.0)
    w2.assign(np.array([0]))
    w2.step(np.array([S]), 450.0)
    assert w2.view.robot_load.tolist() == [0] and w2.last_moved.tolist() == [0]
    assert frozen_robots(w2, 500, 300).tolist() == []
    assert frozen_robots(w2, 800, 300).tolist() == [0]


# ------------------------------------------------------------- the scenario
def test_scenario_field_gridlock_window() -> None:
    assert Scenario.model_fields["gridlock_window"].default == DEFAULT_GRIDLOCK_WINDOW
    assert load_scenario("seed-replica").gridlock_window == 300
    assert corridor(extra="gridlock_window: 60").gridlock_window == 60
    with pytest.raises(ScenarioError, match=r"gridlock_window: must be >= 1"):
        corridor(extra="gridlock_window: 0")
    with pytest.raises(ScenarioError, match="did you mean 'gridlock_window'"):
        corridor(extra="gridlock_windw: 60")
    prop = scenario_json_schema()["properties"]["gridlock_window"]
    assert prop["default"] == 300 and prop["minimum"] == 1 and "frozen" in prop["description"]
    sc = corridor(extra="gridlock_window: 42")
    assert parse_scenario(sc.to_yaml()) == sc
