"""Orders from data (``demand.source``), ``fit-demand`` and ``size``.

The order file's errors are matched whole; the shipped ``orders-from-csv``
scenario conserves its orders and replays identically; a file generated from
a known drawn scenario gives back its rate within the fitted interval.
"""

from __future__ import annotations

import csv
import os
import subprocess
import sys
from pathlib import Path

import pytest

from whsim.demand import day_demand
from whsim.demand_fit import fit_demand
from whsim.engine import simulate
from whsim.errors import ScenarioError, WhsimError
from whsim.orders import read_order_rows
from whsim.scenario import load_scenario, parse_scenario

# Line numbers below refer to this text (line 1 is `name: csv`).
SCENARIO = """\
name: csv
horizon: 3600
days: 1
layout:
  grid: |
    ##E###
    ......
    .#..#.
    ......
  locations: {A1: [1, 0], B2: [2, 2], C3: [3, 5]}
fleet:
  robots: 2
demand:
  source: orders.csv
"""

GOOD = "time,row,col,class\n10,1,0,a\n5.5,2,2,b\n"


def write(tmp_path: Path, orders: str, scenario: str = SCENARIO) -> Path:
    (tmp_path / "orders.csv").write_text(orders)
    path = tmp_path / "x.yaml"
    path.write_text(scenario)
    return path


def problems(tmp_path: Path, orders: str, scenario: str = SCENARIO) -> list[str]:
    path = write(tmp_path, orders, scenario)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    where = str(tmp_path / "orders.csv")
    return [p.replace(where, "orders.csv") for p in info.value.problems]


@pytest.mark.parametrize(
    ("orders", "want"),
    [
        pytest.param(
            "time,row,col\nx,1,0\n",
            [
                "orders.csv:2: time: must be seconds from the start of the day (a number >= 0) "
                "or an ISO timestamp (YYYY-MM-DDTHH:MM:SS), got 'x'"
            ],
            id="time-not-a-number",
        ),
        pytest.param(
            "time,row,col\n-1,1,0\n",
            [
                "orders.csv:2: time: must be seconds from the start of the day (a number >= 0), "
                "got '-1'"
            ],
            id="time-negative",
        ),
        pytest.param(
            "time,row,col\n1,1,0\n2026-03-02T06:00:00,1,0\n",
            [
                "orders.csv:3: time: must be seconds from the start of the day (a number >= 0); "
                "earlier rows give seconds, not timestamps, got '2026-03-02T06:00:00'"
            ],
            id="time-kinds-mixed",
        ),
        pytest.param(
            "time,row,col\n2026-03-02T06:00:00,1,0\n7,1,0\n",
            [
                "orders.csv:3: time: must be an ISO timestamp (YYYY-MM-DDTHH:MM:SS), as in the "
                "first row, got '7'"
            ],
            id="timestamp-then-seconds",
        ),
        pytest.param(
            "time,row,col\n1,0,2\n2,0,0\n3,9,9\n4,1,z\n5,1\n",
            [
                "orders.csv:2: row, col: is an entrance; orders arrive at storage cells, "
                "got [0, 2]",
                "orders.csv:3: row, col: is a blocked cell (shelf or wall), got [0, 0]",
                "orders.csv:4: row, col: is outside the 4 x 6 grid (rows 0-3, columns 0-5), "
                "got [9, 9]",
                "orders.csv:5: col: must be an integer, got 'z'",
                "orders.csv:6: col: is missing (the row has 2 of 3 columns)",
            ],
            id="cells",
        ),
        pytest.param(
            "time,location\n1,B2\n2,A01\n3,\n",
            [
                "orders.csv:3: location: is not a name in layout.locations "
                "(did you mean 'A1'?), got 'A01'",
                "orders.csv:4: location: must not be empty",
            ],
            id="locations",
        ),
        pytest.param(
            "time,row,col,class\n1,1,0,\n",
            ["orders.csv:2: class: must not be empty (or leave out the column)"],
            id="class-empty",
        ),
        pytest.param(
            "day,time,row,col\n1,1,1,0\n2026-03-02,2,1,0\n",
            ["orders.csv:3: day: must be an integer, as in the first row, got '2026-03-02'"],
            id="day-kinds-mixed",
        ),
        pytest.param(
            "when,row,col\n1,1,0\n",
            ["orders.csv:1: (header): missing column 'time'. The columns are 'when', 'row', 'col'"],
            id="header-no-time",
        ),
        pytest.param(
            "time,row\n1,1\n",
            ["orders.csv:1: (header): missing column 'col'; 'row' and 'col' go together"],
            id="header-row-without-col",
        ),
        pytest.param(
            "time,row,col,location\n1,1,0,A1\n",
            ["orders.csv:1: (header): give either 'location' or 'row' and 'col', not both"],
            id="header-both-places",
        ),
        pytest.param(
            "time,class\n1,a\n",
            [
                "orders.csv:1: (header): missing the order's place: columns 'row' and 'col', or "
                "'location'. The columns are 'time', 'class'"
            ],
            id="header-no-place",
        ),
        pytest.param(
            "day,time,row,col\n1,2026-03-02T01:00:00,1,0\n",
            [
                "orders.csv:1: (header): a 'day' column goes with times in seconds; timestamps "
                "carry their day (their date)"
            ],
            id="header-day-with-timestamps",
        ),
        pytest.param(
            "time,row,col\n",
            ["orders.csv: has no orders (only its header); add one order a row"],
            id="no-orders",
        ),
        pytest.param(
            "",
            ["orders.csv:1: (header): the file is empty; the first line names the columns"],
            id="empty",
        ),
    ],
)
def test_order_file_errors(tmp_path: Path, orders: str, want: list[str]) -> None:
    assert problems(tmp_path, orders) == want


def test_order_file_errors_stop_after_ten(tmp_path: Path) -> None:
    got = problems(tmp_path, "time,row,col\n" + "1,0,0\n" * 30)
    assert len(got) == 11
    assert got[-1] == "orders.csv: stopped after 10 problems"


def test_location_column_needs_layout_locations(tmp_path: Path) -> None:
    scenario = SCENARIO.replace("  locations: {A1: [1, 0], B2: [2, 2], C3: [3, 5]}\n", "")
    assert problems(tmp_path, "time,location\n1,A1\n", scenario) == [
        "orders.csv:1: (header): the 'location' column needs layout.locations in the "
        "scenario (NAME: [row, col]), or give columns 'row' and 'col'"
    ]


@pytest.mark.parametrize(
    ("old", "new", "want"),
    [
        pytest.param(
            "source: orders.csv",
            "source: nope.csv",
            "x.yaml:14: demand.source: is not a file (DIR/nope.csv does not exist); the path "
            "is relative to the scenario's folder, got 'nope.csv'",
            id="missing-file",
        ),
        pytest.param(
            "source: orders.csv",
            "source: orders.csv\n  orders_per_hour: 10",
            "x.yaml:15: demand.orders_per_hour: not allowed with 'source' (the orders come from "
            "the file); remove it, or remove 'source' to draw the orders",
            id="source-and-rate",
        ),
        pytest.param(
            "days: 1",
            "days: 2",
            "x.yaml:3: days: must be <= 1, the days of orders in orders.csv, got 2",
            id="more-days-than-the-file",
        ),
        pytest.param(
            "B2: [2, 2]",
            "B2: [2, 1]",
            "x.yaml:10: layout.locations.B2: is a blocked cell (shelf or wall), got [2, 1]",
            id="location-blocked",
        ),
        pytest.param(
            "C3: [3, 5]",
            "C3: [0, 2]",
            "x.yaml:10: layout.locations.C3: is an entrance; a location is a storage cell "
            "that receives orders, got [0, 2]",
            id="location-entrance",
        ),
    ],
)
def test_scenario_errors_of_the_new_fields(tmp_path: Path, old: str, new: str, want: str) -> None:
    path = write(tmp_path, GOOD, SCENARIO.replace(old, new))
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    got = [
        p.replace(str(tmp_path), "DIR").replace("DIR/x.yaml", "x.yaml") for p in info.value.problems
    ]
    assert got == [want]


def test_days_override_past_the_file(tmp_path: Path) -> None:
    path = write(tmp_path, GOOD)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path, days=3)
    assert str(info.value) == (
        f"{path}: days (override): must be <= 1, the days of orders in orders.csv, got 3"
    )


@pytest.mark.slow  # a subprocess
def test_cli_prints_a_bad_row_and_exits_2(tmp_path: Path) -> None:
    path = write(tmp_path, "time,row,col\n1,0,0\n")
    proc = subprocess.run(
        [sys.executable, "-m", "whsim.cli", "run", str(path), "--out", str(tmp_path / "r")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip() == (
        f"error: {tmp_path / 'orders.csv'}:2: row, col: is a blocked cell (shelf or wall), "
        "got [0, 0]"
    )


# ---------------------------------------------------------- reading files
def test_days_classes_and_the_horizon(tmp_path: Path) -> None:
    orders = (
        "day,time,location,class,order_id\n"
        "2,100,C3,fast,o1\n"
        "1,10,A1,fast,o2\n"
        "1,5.5,B2,slow,o3\n"
        "2,4000,C3,fast,o4\n"  # past the 3600-step horizon: dropped, counted
        "2,100,A1,slow,o5\n"  # same time as o1: file order kept
    )
    sc = load_scenario(write(tmp_path, orders, SCENARIO.replace("days: 1", "days: 2")))
    assert sc.class_names() == ["fast", "slow"]
    cells1, day1 = day_demand(sc, 1)
    assert day1.times.tolist() == [5.5, 10.0]
    layout = sc.build_layout()
    assert day1.cells.tolist() == [layout.cell_at(2, 2), layout.cell_at(1, 0)]
    assert day1.classes.tolist() == [1, 0]
    assert day1.dropped == 0
    _, day2 = day_demand(sc, 2)
    assert day2.times.tolist() == [100.0, 100.0]
    assert day2.cells.tolist() == [layout.cell_at(3, 5), layout.cell_at(1, 0)]
    assert day2.dropped == 1
    assert [c.tolist() for c in cells1] == [[layout.cell_at(1, 0)], [layout.cell_at(2, 2)]]
    run = simulate(sc, "asnas-swap")
    assert [d.summary()["orders_dropped_past_horizon"] for d in run.days] == [0, 1]
    assert run.days[0].orders["class"].tolist() == ["slow", "fast"]


def test_timestamps_group_by_date_and_step_seconds_scale(tmp_path: Path) -> None:
    orders = (
        "time,row,col\n2026-03-03T00:10:00,1,0\n2026-03-02T00:00:30,2,2\n2026-03-02T00:01:00,3,5\n"
    )
    text = SCENARIO.replace("days: 1", "days: 2\nstep_seconds: 2.0")
    sc = load_scenario(write(tmp_path, orders, text))
    assert [d.label for d in sc.order_book().days] == ["2026-03-02", "2026-03-03"]
    assert day_demand(sc, 1)[1].times.tolist() == [15.0, 30.0]  # seconds / 2
    assert day_demand(sc, 2)[1].times.tolist() == [300.0]
    assert sc.class_names() == ["all"]


def test_without_the_new_fields_the_dump_is_unchanged() -> None:
    sc = load_scenario("seed-replica")
    dump = sc.model_dump(mode="json")
    assert "source" not in dump["demand"] and "locations" not in dump["layout"]
    assert list(dump["demand"]) == ["orders_per_hour", "cells_from", "reshuffle", "classes"]
    assert parse_scenario(sc.to_yaml()) == sc


def test_parquet_reads_like_csv(tmp_path: Path) -> None:
    pa = pytest.importorskip("pyarrow")
    import pyarrow.parquet as pq

    pq.write_table(
        pa.table({"time": [10.0, 5.5], "row": [1, 2], "col": [0, 2]}), tmp_path / "o.parquet"
    )
    raw = read_order_rows(tmp_path / "o.parquet")
    assert raw.seconds == [10.0, 5.5] and raw.places == [(1, 0), (2, 2)]


def test_parquet_rows_go_through_the_csv_checks(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # pyarrow is optional: a stand-in with its small API checks the glue, timestamps included.
    import types
    from datetime import datetime

    data = {
        "time": [datetime(2026, 3, 2, 6, 0, 30), datetime(2026, 3, 2, 6, 1), None],
        "row": [1, 2, 3],
        "col": [0, 2, 5],
    }

    table = types.SimpleNamespace(column_names=list(data), num_rows=3, to_pydict=lambda: data)
    parquet = types.ModuleType("pyarrow.parquet")
    parquet.ParquetFile = lambda path: types.SimpleNamespace(  # type: ignore[attr-defined]
        metadata=types.SimpleNamespace(num_rows=3)
    )
    parquet.read_table = lambda path: table  # type: ignore[attr-defined]
    pyarrow = types.ModuleType("pyarrow")
    pyarrow.parquet = parquet  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "pyarrow", pyarrow)
    monkeypatch.setitem(sys.modules, "pyarrow.parquet", parquet)
    path = tmp_path / "o.parquet"
    path.write_bytes(b"PAR1")
    with pytest.raises(ScenarioError) as info:
        read_order_rows(path, "o.parquet")
    assert info.value.problems == [
        "o.parquet:4: time: must be an ISO timestamp (YYYY-MM-DDTHH:MM:SS), as in the first "
        "row, got ''"
    ]
    data["time"][2] = datetime(2026, 3, 3, 0, 0, 5)
    raw = read_order_rows(path, "o.parquet")
    assert raw.seconds == [21630.0, 21660.0, 5.0] and raw.timestamps
    assert raw.day_labels == ["2026-03-02", "2026-03-02", "2026-03-03"]


def test_parquet_without_pyarrow_says_so(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "pyarrow", None)
    monkeypatch.setitem(sys.modules, "pyarrow.parquet", None)
    path = tmp_path / "o.parquet"
    path.write_bytes(b"PAR1")
    with pytest.raises(ScenarioError) as info:
        read_order_rows(path, "o.parquet")
    assert str(info.value) == (
        "o.parquet: (file): reading Parquet needs pyarrow (pip install pyarrow), "
        "or export the orders as CSV"
    )


# ------------------------------------------------- the shipped scenario
def test_orders_from_csv_conserves_and_replays() -> None:
    # 00:00-08:00: the first two hours of the shift (orders start at 06:00).
    sc = load_scenario("orders-from-csv", horizon=4 * 3600)
    book = sc.order_book()
    assert len(book.days) == 3 and book.class_names == ("A", "B", "C")
    first = simulate(sc, "asnas-swap")
    again = simulate(load_scenario("orders-from-csv", horizon=4 * 3600), "asnas-swap")
    day, twin = first.days[0], again.days[0]
    c = day.order_counts()
    assert c["arrived"] == c["fulfilled"] + c["lost"] + c["waiting"] + c["carried"]
    row = day.summary()
    # Every order of the file's first day either arrived or was dropped past the horizon.
    assert c["arrived"] + row["orders_dropped_past_horizon"] == len(book.days[0].seconds)
    assert c["arrived"] > 100 and row["orders_dropped_past_horizon"] > 1000
    assert day.summary() == twin.summary()  # same file, same seed: the same day
    assert day.orders.equals(twin.orders)


def test_a_shipped_file_scenario_reads_back_from_its_dump(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # As `whsim replay` reads run.json: no scenario folder, another working folder.
    from whsim.scenario import Scenario

    monkeypatch.chdir(tmp_path)
    sc = Scenario.model_validate(load_scenario("orders-from-csv").model_dump(mode="json"))
    assert len(sc.order_book().days) == 3


def test_shipped_order_file_is_what_the_script_writes() -> None:
    root = Path(__file__).resolve().parent.parent
    sys.path.insert(0, str(root / "scripts"))
    try:
        import make_orders_csv
    finally:
        sys.path.pop(0)
    sc = load_scenario("orders-from-csv")
    text = make_orders_csv.make_orders(list(sc.layout.locations or {}))
    assert text == (root / "whsim" / "data" / "scenarios" / "orders-from-csv.csv").read_text()


# ------------------------------------------------------------ fit-demand
def drawn_file(tmp_path: Path, *, with_class: bool) -> Path:
    """Three days of the default scenario's drawn orders, as an order file."""
    sc = load_scenario("default", days=3)
    coords = sc.build_layout().coords
    names = sc.class_names()
    path = tmp_path / "drawn.csv"
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["day", "time", "row", "col", *(["class"] if with_class else [])])
        for day in (1, 2, 3):
            _, arr = day_demand(sc, day)
            for t, cell, k in zip(arr.times, arr.cells, arr.classes, strict=True):
                r, c = coords[cell]
                w.writerow([day, f"{t:.3f}", r, c, *([names[k]] if with_class else [])])
    return path


def test_fit_demand_recovers_the_rate_and_classes(tmp_path: Path) -> None:
    fit = fit_demand(read_order_rows(drawn_file(tmp_path, with_class=True)))
    assert fit.days == 3 and fit.hours == 18  # the default's 64,800-step day
    lo, hi = fit.rate_ci
    assert lo < 167 < hi  # the default scenario's orders_per_hour
    assert hi - lo < 10  # and the interval is tight: about 9,000 orders
    assert [c.name for c in fit.classes] == ["A", "B", "C"]
    assert [c.cells for c in fit.classes] == [3, 12, 35]
    for cls, share in zip(fit.classes, (0.70, 0.18, 0.12), strict=True):
        assert cls.share_ci[0] < share < cls.share_ci[1]
    assert fit.reshuffle == "daily"  # the default draws its classes' cells each day


def test_fit_demand_clusters_cells_without_a_class_column(tmp_path: Path) -> None:
    fit = fit_demand(read_order_rows(drawn_file(tmp_path, with_class=False)))
    assert fit.clustered
    cells = [c.cells for c in fit.classes]
    assert cells[0] == 3 and abs(cells[1] - 12) <= 2 and abs(cells[2] - 35) <= 2
    for cls, share in zip(fit.classes, (0.70, 0.18, 0.12), strict=True):
        assert abs(cls.share - share) < 0.03


@pytest.mark.slow  # a subprocess
def test_fit_demand_cli_section_parses(tmp_path: Path) -> None:
    path = drawn_file(tmp_path, with_class=True)
    env = {**os.environ, "COLUMNS": "120"}
    proc = subprocess.run(
        [sys.executable, "-m", "whsim.cli", "fit-demand", str(path)],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
        check=True,
    )
    section = proc.stdout
    assert section.startswith("# Fitted by `whsim fit-demand ")
    default = load_scenario("default").to_yaml()
    head = default[: default.index("demand:")]
    tail = default[default.index("humans:") :]
    sc = parse_scenario(head + section + tail)
    assert sc.demand.classes is not None and [c.cells for c in sc.demand.classes] == [3, 12, 35]
    assert sc.demand.orders_per_hour == pytest.approx(167, rel=0.05)


# ------------------------------------------------------------------ size
def test_size_options() -> None:
    from whsim.sizing import parse_robots, parse_target

    assert parse_robots("2..5") == [2, 3, 4, 5]
    assert parse_robots("2..10:4") == [2, 6, 10]
    assert parse_robots("8,2,4,2") == [2, 4, 8]
    assert [str(t) for t in parse_target("wait_p95<=120, utilisation>0.5")] == [
        "wait_p95<=120",
        "utilisation>0.5",
    ]
    for bad, message in [
        ("5..2", "--robots: need FROM..TO with FROM <= TO and a step >= 1, got '5..2'"),
        ("0..3", "--robots: a fleet has at least 1 robot, got 0"),
        (
            "two",
            "--robots: give FROM..TO (2..40), FROM..TO:STEP (2..40:2) or a list (2,4,8), got 'two'",
        ),
    ]:
        with pytest.raises(WhsimError) as info:
            parse_robots(bad)
        assert str(info.value) == message
    with pytest.raises(WhsimError) as info:
        parse_target("wait_p59<=120")
    assert str(info.value) == "--target: unknown measure 'wait_p59'. Did you mean 'wait_p95'?"


@pytest.mark.slow  # a subprocess
def test_size_writes_the_curves_and_the_smallest_fleet(tmp_path: Path) -> None:
    env = {**os.environ, "COLUMNS": "120", "MPLBACKEND": "Agg"}
    out = tmp_path / "size"
    args = [sys.executable, "-m", "whsim.cli", "size", "default", "--robots", "1..3"]
    args += ["--target", "wait_p95<=40", "--horizon", "1800", "--executor", "serial"]
    proc = subprocess.run(
        [*args, "--out", str(out)], capture_output=True, text=True, env=env, timeout=300
    )
    assert proc.returncode == 0, proc.stderr
    for name in ("size.csv", "size.png", "size.md"):
        assert (out / name).is_file(), name
    rows = list(csv.DictReader((out / "size.csv").open()))
    assert [r["robots"] for r in rows] == ["1", "2", "3"]
    meets = [r["meets_target"] == "True" for r in rows]
    want = [float(r["wait_p95"]) <= 40 for r in rows]
    assert meets == want
    smallest = next((int(r["robots"]) for r, m in zip(rows, meets, strict=True) if m), None)
    md = (out / "size.md").read_text()
    verdict = (
        f"Smallest fleet that meets wait_p95<=40: {smallest} robots."
        if smallest
        else "No fleet of 1-3 robots meets wait_p95<=40."
    )
    assert verdict in md
    # The same arrivals for every size: orders arrived do not depend on the fleet.
    assert len({r["orders_arrived"] for r in rows}) == 1
    again = subprocess.run(
        [*args, "--out", str(out), "--force"], capture_output=True, text=True, env=env, timeout=300
    )
    assert again.returncode == 0, again.stderr
    assert list(csv.DictReader((out / "size.csv").open())) == rows  # deterministic


def test_size_refuses_a_fleet_with_start_cells(tmp_path: Path) -> None:
    from whsim.sizing import fleet_variant

    sc = parse_scenario(
        SCENARIO.replace("robots: 2", "robots: 1\n  start: [[1, 1]]")
        .replace(
            "demand:\n  source: orders.csv\n",
            "demand:\n  orders_per_hour: 10\n  classes: [{name: A, cells: 1.0, orders: 1}]\n",
        )
        .replace("  locations: {A1: [1, 0], B2: [2, 2], C3: [3, 5]}\n", "")
    )
    with pytest.raises(ScenarioError, match=r"fleet\.start lists one cell per robot"):
        fleet_variant(sc, 2)
