"""The ``whsim`` command line end to end, in subprocesses, on tiny horizons."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

WHSIM = [sys.executable, "-m", "whsim.cli"]


def whsim(*args: str, cwd: Path, check: bool = True) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "COLUMNS": "120", "MPLBACKEND": "Agg"}
    proc = subprocess.run(
        [*WHSIM, *args], cwd=cwd, capture_output=True, text=True, env=env, timeout=300
    )
    if check and proc.returncode != 0:
        raise AssertionError(f"exit {proc.returncode}\n{proc.stdout}\n{proc.stderr}")
    return proc


def test_run_writes_the_run_folder(tmp_path: Path) -> None:
    proc = whsim("run", "--horizon", "900", "--days", "2", cwd=tmp_path)
    out = tmp_path / "reports" / "runs" / "default" / "asnas-swap"
    for name in (
        "distance.csv",
        "orders.csv",
        "summary.csv",
        "orders_log.csv",
        "run.json",
        "report.md",
        "report.html",
        "cumulative_orders.svg",
        "heatmap_arrivals.png",
    ):
        assert (out / name).is_file(), name
    lines = (out / "orders.csv").read_text().splitlines()
    assert lines[0] == "Day,Robot 1,Robot 2,Total"
    assert [ln.split(",")[0] for ln in lines[1:]] == ["Day 1", "Day 2", "Average"]
    # robots.csv carries the same per-robot counters as the seed tables.
    robots = [ln.split(",") for ln in (out / "robots.csv").read_text().splitlines()[1:]]
    dist = [ln.split(",") for ln in (out / "distance.csv").read_text().splitlines()[1:3]]
    for day in (1, 2):
        mine = [int(r[2]) for r in robots if r[0] == str(day)]
        assert [float(v) for v in dist[day - 1][1:]] == [*map(float, mine), float(sum(mine))]
    meta = json.loads((out / "run.json").read_text())
    assert meta["status"] == "complete"
    assert meta["scenario"]["horizon"] == 900
    assert "Orders Fulfilled" in proc.stdout


def test_same_seed_gives_byte_identical_tables(tmp_path: Path) -> None:
    for d in ("a", "b"):
        whsim(
            "run",
            "seed-replica",
            "--horizon",
            "1200",
            "--days",
            "2",
            "--out",
            d,
            "--quiet",
            cwd=tmp_path,
        )
    for name in ("distance.csv", "orders.csv", "summary.csv", "orders_log.csv"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()
    whsim(
        "run",
        "seed-replica",
        "--horizon",
        "1200",
        "--days",
        "2",
        "--seed",
        "7",
        "--out",
        "c",
        "--quiet",
        cwd=tmp_path,
    )
    assert (tmp_path / "a" / "orders_log.csv").read_bytes() != (
        tmp_path / "c" / "orders_log.csv"
    ).read_bytes()


def test_existing_folder_needs_force(tmp_path: Path) -> None:
    whsim("run", "--horizon", "300", "--days", "1", "--out", "r", "--quiet", cwd=tmp_path)
    proc = whsim("run", "--horizon", "300", "--days", "1", "--out", "r", cwd=tmp_path, check=False)
    assert proc.returncode == 2
    assert proc.stderr.strip() == "error: r exists; pass --force to overwrite it"
    whsim(
        "run", "--horizon", "300", "--days", "1", "--out", "r", "--force", "--quiet", cwd=tmp_path
    )


def test_compare_three_policies(tmp_path: Path) -> None:
    whsim(
        "compare",
        "seed-replica",
        "--policies",
        "asnas,asnas-swap,random",
        "--days",
        "2",
        "--horizon",
        "900",
        "--out",
        "cmp",
        "--quiet",
        cwd=tmp_path,
    )
    cmp = tmp_path / "cmp"
    assert (cmp / "compare.md").is_file() and (cmp / "compare.html").is_file()
    for label in ("asnas", "asnas-swap", "random"):
        assert (cmp / label / "orders.csv").is_file()
    # Common random numbers: every policy saw the same arrivals.
    logs = [(cmp / p / "orders_log.csv").read_text().splitlines() for p in ("asnas", "random")]
    cols = logs[0][0].split(",")
    keep = [cols.index(c) for c in ("day", "id", "cell", "class", "arrival")]
    rows = [[[ln.split(",")[i] for i in keep] for ln in log[1:]] for log in logs]
    assert rows[0] == rows[1]


def test_json_summary(tmp_path: Path) -> None:
    proc = whsim(
        "run",
        "seed-replica",
        "--horizon",
        "600",
        "--days",
        "1",
        "--json",
        "--out",
        "j",
        cwd=tmp_path,
    )
    data = json.loads(proc.stdout)
    assert data["scenario"] == "seed-replica" and data["complete"] is True
    day = data["days"][0]
    assert day["orders_arrived"] == (
        day["orders_fulfilled"]
        + day["orders_lost"]
        + day["orders_waiting_end"]
        + day["orders_carried_end"]
    )


def test_bad_input_exits_2_without_traceback(tmp_path: Path) -> None:
    proc = whsim("run", "seed-replica", "--policy", "asnas_swap", cwd=tmp_path, check=False)
    assert proc.returncode == 2
    assert "Did you mean 'asnas-swap'?" in proc.stderr
    assert "Traceback" not in proc.stderr
    proc = whsim(
        "--debug", "run", "seed-replica", "--policy", "asnas_swap", cwd=tmp_path, check=False
    )
    assert proc.returncode != 0 and "Traceback" in proc.stderr
    proc = whsim("run", "no-such-scenario", cwd=tmp_path, check=False)
    assert proc.returncode == 2 and "unknown scenario 'no-such-scenario'" in proc.stderr


def test_usage_errors_exit_2_without_traceback(tmp_path: Path) -> None:
    for args in (["run", "--bogus"], ["run", "--days", "0"], ["frobnicate"]):
        proc = whsim(*args, cwd=tmp_path, check=False)
        assert proc.returncode == 2, args
        assert "Traceback" not in proc.stderr and "Error:" in proc.stderr, args


def test_validate_and_schema(tmp_path: Path) -> None:
    (tmp_path / "bad.yaml").write_text(
        "name: bad\nlayout:\n  grid: |\n    E..\nfleet:\n  robots: 0\n"
        "demand:\n  orders_per_hour: 10\n  classes:\n    - {name: a, cells: 1, orders: 1.0}\n"
    )
    proc = whsim("validate", "bad.yaml", cwd=tmp_path, check=False)
    assert proc.returncode == 2
    assert proc.stderr.strip() == "bad.yaml:6: fleet.robots: must be >= 1, got 0"
    assert whsim("validate", "seed-replica", "aisles", cwd=tmp_path).returncode == 0
    schema = json.loads(whsim("schema", cwd=tmp_path).stdout)
    assert {"layout", "fleet", "demand", "humans", "dispatch"} <= set(schema["properties"])


def test_policies_lists_builtins(tmp_path: Path) -> None:
    out = whsim("policies", cwd=tmp_path).stdout
    for name in ("asnas", "asnas-swap", "random", "shortest-path"):
        assert f"  {name} " in out


@pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")
def test_ctrl_c_keeps_finished_days(tmp_path: Path) -> None:
    env = {**os.environ, "MPLBACKEND": "Agg"}
    proc = subprocess.Popen(
        [*WHSIM, "run", "seed-replica", "--days", "50", "--out", "r"],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        # A test runner started in the background of a non-interactive shell
        # ignores SIGINT, and a child inherits that: give the child the default.
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    meta = tmp_path / "r" / "run.json"
    deadline = time.monotonic() + 120
    while not meta.exists() and time.monotonic() < deadline:
        time.sleep(0.1)
    assert meta.exists(), "no day finished in time"
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    data = json.loads(meta.read_text())
    assert data["status"] == "incomplete"
    done = data["days_finished"]
    assert 1 <= done < 50
    assert f"Interrupted: {done} of 50 days finished" in (tmp_path / "r" / "report.md").read_text()
    rows = (tmp_path / "r" / "orders.csv").read_text().splitlines()
    assert len(rows) == 1 + done + 1  # header, the finished days, Average
