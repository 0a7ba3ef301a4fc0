"""whsim.replay without a browser: delta encoding, decoding, unchanged tables, run-folder checks."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from replays import fleet_day, reference_states, seed_day

from whsim.engine import simulate, simulate_day
from whsim.errors import ReplayError
from whsim.metrics import RunResult
from whsim.replay import DayRecording, DeltaStream, record_day, render_html, write_replay
from whsim.report.render import write_run
from whsim.scenario import load_scenario


def test_delta_stream_keeps_only_changes_and_merges_a_step() -> None:
    stream = DeltaStream(np.array([5, 6, 7]))
    stream.observe(1, np.array([5, 6, 7]))  # nothing changed: nothing kept
    stream.observe(2, np.array([5, 9, 7]))
    stream.observe(2, np.array([4, 6, 7]))  # same step again: the later view wins
    stream.observe(4, np.array([4, 6, 8]))
    steps, offsets, ids, values = stream.arrays()
    assert steps.tolist() == [2, 4]
    assert offsets.tolist() == [0, 1, 2]
    assert ids.tolist() == [0, 2]
    assert values.tolist() == [4, 8]
    assert [stream.at(s).tolist() for s in (0, 1, 2, 3, 4, 9)] == [
        [5, 6, 7],
        [5, 6, 7],
        [4, 6, 7],
        [4, 6, 7],
        [4, 6, 8],
        [4, 6, 8],
    ]


@pytest.mark.slow
@pytest.mark.parametrize(
    "make",
    [
        pytest.param(lambda: seed_day(1_200), id="seed-replica"),
        pytest.param(lambda: fleet_day(150, robots=20, humans=3), id="robots-and-humans"),
        pytest.param(lambda: load_scenario("aisles", horizon=400), id="aisles"),
    ],
)
def test_decode_of_encode_is_the_simulations_log(make) -> None:
    """Every step, decoded from the page's JSON, is the world's own state at that step."""
    scenario = make()
    _, recording = record_day(scenario, 1)
    text = json.dumps(recording.payload(), separators=(",", ":"))
    decoded = DayRecording.from_payload(json.loads(text))
    horizon = scenario.horizon
    reference = reference_states(scenario, 1, range(horizon + 1))
    for step, want in reference.items():
        assert decoded.state(step) == want, f"step {step}"
    assert decoded.state(horizon) == recording.state(horizon)


def test_recording_leaves_the_days_tables_byte_identical() -> None:
    scenario = fleet_day(200, robots=20, humans=2)
    plain = simulate_day(scenario, 1)
    recorded, _ = record_day(scenario, 1)

    def tables(day) -> list[str]:
        run = RunResult(scenario=scenario, label="x", dispatcher="d", navigator="n", days=[day])
        frames = (run.summary(), run.robots_frame(), run.orders_log(), run.throughput_frame())
        return [f.to_csv(index=False) for f in frames]

    assert tables(recorded) == tables(plain)


def test_page_is_self_contained_and_escapes_scenario_strings() -> None:
    hostile = "</script><script>alert(1)</script><!--"
    scenario = seed_day(300)
    scenario = scenario.model_copy(update={"description": hostile})
    _, recording = record_day(scenario, 1)
    page = render_html(recording)
    assert "alert(1)</script>" not in page
    start = page.index('id="whsim-data">') + len('id="whsim-data">')
    block = page[start : page.index("</script>", start)]
    assert "<" not in block
    assert json.loads(block)["meta"]["description"] == hostile
    for remote in ("http://", "https://", "//cdn", "src="):
        assert remote not in page


def _run_folder(tmp_path: Path, days: int = 2) -> Path:
    scenario = seed_day(900).model_copy(update={"days": days})
    run = simulate(scenario)
    return write_run(run, tmp_path / "run", plots=False)


def test_write_replay_checks_the_folder(tmp_path: Path) -> None:
    folder = _run_folder(tmp_path)
    page, recording = write_replay(folder, day=2)
    assert page == folder / "replay_day2.html"
    assert recording.meta["day"] == 2
    assert page.read_text(encoding="utf-8").startswith("<!DOCTYPE html>")

    with pytest.raises(ReplayError, match=r"^--day 3: .* holds days 1, 2; choose one"):
        write_replay(folder, day=3)
    with pytest.raises(ReplayError, match=r"no run\.json"):
        write_replay(tmp_path, day=1)

    robots = folder / "robots.csv"
    lines = robots.read_text().splitlines()
    fields = lines[1].split(",")
    fields[2] = str(int(fields[2]) + 1)  # day 1, robot 1: one more move than it made
    robots.write_text("\n".join([lines[0], ",".join(fields), *lines[2:]]) + "\n")
    with pytest.raises(ReplayError, match=r"differs from the folder's tables(.|\n)*robots\.csv"):
        write_replay(folder, day=1)
    write_replay(folder, day=2)  # day 2's rows are untouched


@pytest.mark.slow
def test_run_replay_end_to_end(tmp_path: Path) -> None:
    """``whsim run --replay`` in a subprocess writes the page beside the report."""
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    args = ["--json", "run", "seed-replica", "--horizon", "600", "--days", "1", "--out", "r"]
    ran = subprocess.run(
        [sys.executable, "-m", "whsim.cli", *args, "--replay"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert ran.returncode == 0, ran.stderr
    assert json.loads(ran.stdout)["replay"] == str(Path("r") / "replay.html")
    assert (tmp_path / "r" / "replay.html").is_file()


def test_cli_replay_and_its_errors(tmp_path: Path, capsys, monkeypatch) -> None:
    from whsim.cli import main

    def whsim(*args: str) -> tuple[int, str, str]:
        with pytest.raises(SystemExit) as exit_:
            main([*args])
            raise SystemExit(0)
        captured = capsys.readouterr()
        return exit_.value.code or 0, captured.out, captured.err

    monkeypatch.chdir(tmp_path)
    _run_folder(tmp_path, days=1)
    code, out, err = whsim("replay", "run")
    assert code == 0, err
    assert "Replay of day 1" in out and (tmp_path / "run" / "replay.html").is_file()

    log = tmp_path / "run" / "orders_log.csv"
    log.write_text(log.read_text().replace(",False\n", ",True\n", 1))
    for args, message in (
        (("replay", "run"), "error: run: day 1 re-simulated differs"),
        (("replay", "run", "--day", "4"), "error: --day 4: run holds days 1; choose one of them"),
        (("replay", "nowhere"), "error: nowhere: not a folder"),
    ):
        code, _, err = whsim(*args)
        assert code == 2, (args, err)
        assert err.startswith(message), err
        assert "Traceback" not in err
