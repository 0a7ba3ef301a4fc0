"""Report folders are safe: slugged names, checked paths, one writer, consistent after any kill.

Unit tests of :mod:`whsim.atomic` and the folder names, then the CLI in
subprocesses on short horizons: ``kill -9`` at random moments, two writers,
SIGTERM, Ctrl-C before the first day and during a CP-SAT solve.
"""

from __future__ import annotations

import itertools
import json
import os
import random
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

import whsim.atomic as atomic
from whsim.atomic import FolderBusy, FolderLock, check_folder_target, lock_path, staged_folder
from whsim.errors import WhsimError
from whsim.report.compare import MAX_FOLDER_NAME, run_folder_name, scenario_slug
from whsim.report.render import check_run_folder

WHSIM = [sys.executable, "-m", "whsim.cli"]
SEED_REPLICA = Path(__file__).parents[1] / "whsim" / "data" / "scenarios" / "seed-replica.yaml"
posix_only = pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")


def _env() -> dict[str, str]:
    return {**os.environ, "COLUMNS": "120", "MPLBACKEND": "Agg"}


def whsim(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [*WHSIM, *args], cwd=cwd, capture_output=True, text=True, env=_env(), timeout=300
    )


def start(*args: str, cwd: Path) -> subprocess.Popen[str]:
    """A whsim child with the default SIGINT handler (a background runner ignores it)."""
    return subprocess.Popen(
        [*WHSIM, *args],
        cwd=cwd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=_env(),
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )


def wait_for(path: Path, proc: subprocess.Popen[str], timeout: float = 120) -> None:
    deadline = time.monotonic() + timeout
    while not path.exists():
        if proc.poll() is not None:
            raise AssertionError(f"whsim ended (exit {proc.returncode}): {proc.stderr.read()}")
        if time.monotonic() > deadline:
            proc.kill()
            raise AssertionError(f"{path} did not appear in {timeout} s")
        time.sleep(0.02)


def scenario_named(folder: Path, name: str) -> Path:
    """seed-replica under another ``name``, written to ``folder``."""
    lines = [
        f"name: {json.dumps(name)}" if ln.startswith("name:") else ln
        for ln in SEED_REPLICA.read_text().splitlines()
    ]
    path = folder / "named.yaml"
    path.write_text("\n".join(lines) + "\n")
    return path


# ------------------------------------------------------------ folder names
@pytest.mark.parametrize(
    ("name", "slug"),
    [
        ("../../x", "x"),
        ("../../../x", "x"),
        ("/some/abs/path", "some-abs-path"),
        ("", "scenario"),
        ("..", "scenario"),
        ("bad\0nul", "bad-nul"),
        ("héllo wörld", "h-llo-w-rld"),
        ("seed-replica", "seed-replica"),
        ("warehouse_10-20", "warehouse_10-20"),
    ],
)
def test_scenario_slug(name: str, slug: str) -> None:
    assert scenario_slug(name) == slug


def test_long_names_are_cut_and_stay_apart() -> None:
    a, b = "a" * 4000, "a" * 3999 + "b"
    assert len(scenario_slug(a)) == MAX_FOLDER_NAME
    assert scenario_slug(a) != scenario_slug(b)
    assert len(run_folder_name("asnas:" + "x=1;" * 1000)) == MAX_FOLDER_NAME
    assert run_folder_name("asnas-swap") == "asnas-swap"


def test_default_folder_stays_under_the_root(tmp_path: Path, monkeypatch) -> None:
    from whsim.cli.common import default_target

    monkeypatch.chdir(tmp_path)
    assert default_target("../../x", "asnas") == Path("reports/runs/x/asnas")
    assert default_target("/etc/passwd", "asnas") == Path("reports/runs/etc-passwd/asnas")
    (tmp_path / "elsewhere").mkdir()
    (tmp_path / "reports" / "runs").mkdir(parents=True)
    (tmp_path / "reports" / "runs" / "evil").symlink_to(tmp_path / "elsewhere")
    with pytest.raises(WhsimError, match="outside reports/runs"):
        default_target("evil", "asnas")


def test_out_is_checked(tmp_path: Path) -> None:
    (tmp_path / "file").write_text("x")
    with pytest.raises(WhsimError, match="is a file, not a folder"):
        check_folder_target(tmp_path / "file")
    with pytest.raises(WhsimError, match="is a file, so no folder can be made under it"):
        check_folder_target(tmp_path / "file" / "sub" / "r")
    with pytest.raises(WhsimError, match="NUL byte"):
        check_folder_target(str(tmp_path / "a\0b"))
    with pytest.raises(WhsimError, match="cannot write there"):
        check_folder_target(tmp_path / ("n" * 4000))
    assert check_folder_target(tmp_path / "new" / "r") == tmp_path / "new" / "r"
    assert not list((tmp_path / "new").iterdir())  # the probe leaves nothing behind


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs /proc")
def test_unwritable_out_fails_at_once(tmp_path: Path) -> None:
    with pytest.raises(WhsimError, match=r"cannot write there.*choose a folder you can write to"):
        check_folder_target(Path("/proc/whsim-report"))


@pytest.mark.slow
def test_cli_path_errors_exit_2_before_simulating(tmp_path: Path) -> None:
    (tmp_path / "file").write_text("x")
    started = time.monotonic()
    proc = whsim("run", "seed-replica", "--days", "50", "--out", "file/r", cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert "--out file/r: file is a file" in proc.stderr and "Traceback" not in proc.stderr
    assert time.monotonic() - started < 60  # 50 full days would take minutes


@pytest.mark.slow
def test_cli_scenario_name_cannot_escape(tmp_path: Path) -> None:
    work = tmp_path / "a" / "b" / "c"
    work.mkdir(parents=True)
    scn = scenario_named(work, "../../../x")
    proc = whsim("run", str(scn), "--horizon", "200", "--quiet", cwd=work)
    assert proc.returncode == 0, proc.stderr
    assert check_run_folder(work / "reports" / "runs" / "x" / "asnas-swap") == []
    assert not (tmp_path / "x").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a"]


# ------------------------------------------------------- staging and commits
def _fill(folder: Path, tag: str) -> None:
    (folder / "a.txt").write_text(tag)
    (folder / "b.txt").write_text(tag)


def test_commit_replaces_the_whole_folder(tmp_path: Path) -> None:
    target = tmp_path / "r"
    with staged_folder(target) as stage:
        _fill(stage, "one")
        (stage / "stale.txt").write_text("one")
    with staged_folder(target) as stage:
        _fill(stage, "two")
    assert sorted(p.name for p in target.iterdir()) == ["a.txt", "b.txt"]
    assert (target / "a.txt").read_text() == "two"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]  # no staging left


def test_a_failed_write_keeps_the_previous_commit(tmp_path: Path) -> None:
    target = tmp_path / "r"
    with staged_folder(target) as stage:
        _fill(stage, "one")
    with pytest.raises(KeyboardInterrupt), staged_folder(target) as stage:
        (stage / "a.txt").write_text("two")
        raise KeyboardInterrupt
    assert {p.name: p.read_text() for p in target.iterdir()} == {"a.txt": "one", "b.txt": "one"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]


def test_fallback_commit_and_recovery(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setattr(atomic, "_exchange", lambda a, b: False)
    target = tmp_path / "r"
    for tag in ("one", "two"):
        with staged_folder(target) as stage:
            _fill(stage, tag)
    assert (target / "a.txt").read_text() == "two"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]
    # A kill between the fallback's two renames: no target, a complete .old one.
    os.rename(target, tmp_path / f".r.old-{os.getpid()}")
    (tmp_path / ".r.staging-1-x").mkdir()
    with FolderLock(target):  # the next writer repairs the folder under the lock
        assert (target / "a.txt").read_text() == "two"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]


def test_force_never_replaces_a_folder_that_is_not_a_report(tmp_path: Path) -> None:
    from whsim.report.render import _prepare_dir

    (tmp_path / "notes.txt").write_text("mine")
    for force in (False, True):
        with pytest.raises(WhsimError, match="no whsim report"):
            _prepare_dir(tmp_path, force=force)
    (tmp_path / "run.json").write_text("{}")
    _prepare_dir(tmp_path, force=True)


def test_a_symlinked_folder_is_written_where_it_points(tmp_path: Path) -> None:
    real = tmp_path / "real"
    real.mkdir()
    link = tmp_path / "link"
    link.symlink_to(real)
    for tag in ("one", "two"):
        with FolderLock(link), staged_folder(link) as stage:
            _fill(stage, tag)
    assert link.is_symlink() and (link / "a.txt").read_text() == "two"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link", "real"]


# --------------------------------------------------------------------- locks
HOLD = textwrap.dedent(
    """
    import sys, time
    from whsim.atomic import FolderLock
    with FolderLock(sys.argv[1]):
        print("ready", flush=True)
        time.sleep(120)
    """
)


def test_lock_is_exclusive_reentrant_and_taken_over(tmp_path: Path) -> None:
    target = tmp_path / "r"
    holder = subprocess.Popen(
        [sys.executable, "-c", HOLD, str(target)], stdout=subprocess.PIPE, text=True
    )
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "ready"
        with pytest.raises(FolderBusy, match=f"pid {holder.pid}"):
            FolderLock(target).acquire()
    finally:
        holder.kill()
        holder.wait()
    # The holder was killed: its lock file stays, and is taken over.
    assert lock_path(target).read_text().strip() == str(holder.pid)
    with FolderLock(target), FolderLock(target):  # re-entrant in one process
        assert lock_path(target).read_text().strip() == str(os.getpid())
    assert not lock_path(target).exists()


@pytest.mark.slow
def test_compare_refuses_a_held_folder(tmp_path: Path) -> None:
    holder = subprocess.Popen(
        [sys.executable, "-c", HOLD, str(tmp_path / "cmp")], stdout=subprocess.PIPE, text=True
    )
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "ready"
        proc = whsim("compare", "seed-replica", "--horizon", "200", "--out", "cmp", cwd=tmp_path)
    finally:
        holder.kill()
        holder.wait()
    assert proc.returncode == 2, proc.stderr
    assert f"pid {holder.pid}" in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "cmp").exists()


@pytest.mark.slow
@posix_only
def test_two_runs_on_one_folder(tmp_path: Path) -> None:
    first = start("run", "seed-replica", "--horizon", "600", "--days", "500", "--out", "r",
                  cwd=tmp_path)  # fmt: skip
    try:
        wait_for(lock_path(tmp_path / "r"), first)
        second = whsim("run", "seed-replica", "--horizon", "200", "--out", "r", "--force",
                       cwd=tmp_path)  # fmt: skip
    finally:
        first.kill()
        first.communicate()
    assert second.returncode == 2, second.stderr
    assert f"being written by another whsim run (pid {first.pid}" in second.stderr
    if (tmp_path / "r").exists():
        assert check_run_folder(tmp_path / "r") == []
    # The killed run's lock is stale: a new run takes it over.
    proc = whsim("run", "seed-replica", "--horizon", "200", "--out", "r", "--force", "--quiet",
                 cwd=tmp_path)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert check_run_folder(tmp_path / "r") == []
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]


# ----------------------------------------------------------- partial writes
def test_partial_writes_cost_at_most_their_share_of_simulating(monkeypatch) -> None:
    import whsim.cli.run as cli_run

    clock = [100.0]
    monkeypatch.setattr(cli_run.time, "perf_counter", lambda: clock[0])
    writes = cli_run.PartialWrites(days=400, every=1.0, share=0.1)

    def write(seconds: float):
        return lambda: clock.__setitem__(0, clock[0] + seconds)

    written = []
    for day in range(1, 401):
        clock[0] += 0.12  # the day's simulating
        if writes.due(day):
            writes.write(write(0.3 if day < 200 else 0.05))
            written.append(day)
    simulating = 400 * 0.12
    assert written[0] == 9  # the first second of simulating
    assert 400 not in written  # the final write covers the last day
    assert writes.writing <= 0.1 * simulating + 0.3
    # After a 0.3 s write, 3 s of simulating (25 days) before the next; after
    # 0.05 s ones, the one-second floor (9 days).
    gaps = {b - a for a, b in itertools.pairwise(written)}
    assert gaps == {25, 9}, gaps
    # A day longer than the floor is written as soon as it is done.
    slow = cli_run.PartialWrites(days=3)
    clock[0] += 5.0
    assert slow.due(1) and not slow.due(3)


# ------------------------------------------------------------------- kills
@pytest.mark.slow
@posix_only
def test_kill_9_at_random_moments_leaves_a_consistent_folder(tmp_path: Path) -> None:
    """Each round replaces the folder the last killed round left (``--force``)."""
    rng = random.Random(13)
    folder, kept = tmp_path / "r", 0
    for _ in range(5):
        args = ("run", "seed-replica", "--horizon", "1500", "--days", "5", "--out", "r")
        proc = start(*args, "--force", "--quiet", cwd=tmp_path)
        # From the moment the run holds its folder: before day 1, between days,
        # in the middle of a day's write, or after the end.
        wait_for(lock_path(folder), proc)
        time.sleep(rng.uniform(0, 5))
        os.kill(proc.pid, signal.SIGKILL)
        proc.communicate()
        if folder.exists():  # a run killed before its first day leaves nothing new
            assert check_run_folder(folder) == []
            kept += 1
    assert kept >= 2
    # The next writer takes the stale lock over and cleans what the killed ones left.
    proc = whsim("run", "seed-replica", "--horizon", "200", "--out", "r", "--force", "--quiet",
                 cwd=tmp_path)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert check_run_folder(folder) == []
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]


@pytest.mark.slow
@posix_only
def test_sigterm_is_handled_like_ctrl_c(tmp_path: Path) -> None:
    proc = start("run", "seed-replica", "--horizon", "3000", "--days", "1000", "--out", "r",
                 cwd=tmp_path)  # fmt: skip
    wait_for(tmp_path / "r" / "run.json", proc)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    assert err.strip().splitlines()[-1].startswith("terminated: ") and "marked incomplete" in err
    assert "Traceback" not in err
    meta = json.loads((tmp_path / "r" / "run.json").read_text())
    assert meta["status"] == "incomplete" and 1 <= meta["days_finished"] < 1000
    assert check_run_folder(tmp_path / "r") == []


@pytest.mark.slow
@posix_only
def test_ctrl_c_before_the_first_day_says_nothing_was_written(tmp_path: Path) -> None:
    proc = start("run", "aisles", "--horizon", "30000", "--out", "r", cwd=tmp_path)
    wait_for(lock_path(tmp_path / "r"), proc)  # taken just before the simulation starts
    time.sleep(0.5)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "nothing was written to r" in err and "marked incomplete" not in err
    assert not (tmp_path / "r").exists() and not lock_path(tmp_path / "r").exists()


HARD_SOLVE = textwrap.dedent(
    """
    import numpy as np
    from policies.dispatch.milp import Instance, solve_instance
    rng = np.random.default_rng(0)
    succ = rng.integers(5, 80, (48, 48))
    np.fill_diagonal(succ, 10**6)
    first = rng.integers(5, 80, (12, 48))
    inst = Instance(first, first.copy(), succ, rng.integers(5, 40, 48), 4, 150)
    print("solving", flush=True)
    solve_instance(inst)  # CP-SAT does not close this one for minutes
    print("solved", flush=True)
    """
)


@pytest.mark.slow
@posix_only
def test_ctrl_c_stops_a_long_cp_sat_solve(tmp_path: Path) -> None:
    proc = subprocess.Popen(
        [sys.executable, "-c", HARD_SOLVE],
        cwd=Path(__file__).parents[1],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    assert proc.stdout is not None and proc.stdout.readline().strip() == "solving"
    time.sleep(1.5)  # inside the solve: building the model takes milliseconds
    sent = time.monotonic()
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=30)
    assert time.monotonic() - sent < 3
    assert "solved" not in out
    assert "KeyboardInterrupt" in err and "terminate called" not in err
    # Python ends on an uncaught KeyboardInterrupt by SIGINT; a C++ abort would be SIGABRT.
    assert proc.returncode == -signal.SIGINT, err


@pytest.mark.slow
@posix_only
def test_ctrl_c_stops_a_milp_run_at_once(tmp_path: Path) -> None:
    proc = start("run", "seed-replica", "--policy", "milp", "--horizon", "20000", "--days",
                 "20", "--out", "m", cwd=tmp_path)  # fmt: skip
    wait_for(lock_path(tmp_path / "m"), proc)
    time.sleep(1.0)
    sent = time.monotonic()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert time.monotonic() - sent < 3, err
    assert proc.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    if (tmp_path / "m").exists():
        assert check_run_folder(tmp_path / "m") == []


@pytest.mark.slow
@posix_only
def test_sigterm_to_the_whole_group_of_a_compare(tmp_path: Path) -> None:
    """A service manager signals every process: the pool's workers leave it to the parent."""
    proc = subprocess.Popen(
        [*WHSIM, "compare", "seed-replica", "--policies", "asnas,random", "--horizon", "1500",
         "--days", "400", "--jobs", "2", "--out", "cmp"],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=_env(),
        start_new_session=True,
    )  # fmt: skip
    wait_for(lock_path(tmp_path / "cmp"), proc)
    # Signal once the workers have finished some days (stderr is a pipe, so
    # the compare prints a line per finished task): a fixed sleep raced the
    # sweep's end once the tick got fast.
    seen = []
    for line in proc.stderr:  # type: ignore[union-attr]
        seen.append(line)
        if "[4/800]" in line:
            break
    assert proc.poll() is None, "".join(seen)
    os.killpg(proc.pid, signal.SIGTERM)
    _, rest = proc.communicate(timeout=60)
    err = "".join(seen) + rest
    assert proc.returncode == 143, err
    assert "terminated" in err and "Traceback" not in err
    if "marked incomplete" in err:
        for run in (tmp_path / "cmp").iterdir():
            if run.is_dir():
                assert check_run_folder(run) == [], run.name
    else:
        assert "nothing was written" in err and not (tmp_path / "cmp").exists()
