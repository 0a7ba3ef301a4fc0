"""Sweeps: the same tables whatever the executor, early input errors, Ctrl-C."""

from __future__ import annotations

import dataclasses
import logging
import os
import pickle
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import whsim.sweep as sweep
from whsim.engine import simulate
from whsim.errors import PolicyNotFound, PolicyParamError, WhsimError
from whsim.metrics import DayResult, RunResult
from whsim.scenario import load_scenario
from whsim.sweep import run_sweep

PAIRS = [("asnas", None), ("asnas-swap", None), ("random", None)]
DAYS = 3
# Wall-clock figures differ between any two runs; everything else must not.
MACHINE_FIELDS = {"decision_seconds", "wall_seconds", "timing_extra"}


@pytest.fixture(scope="module")
def scenario():
    return load_scenario("seed-replica", horizon=900, days=DAYS)


@pytest.fixture(scope="module")
def serial_runs(scenario) -> list[RunResult]:
    return run_sweep(scenario, PAIRS, executor="serial")


@pytest.fixture(scope="module")
def cluster():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        dashboard_address=None,
        silence_logs=logging.ERROR,
    ) as cluster:
        yield cluster


def assert_same_day(a: DayResult, b: DayResult) -> None:
    for f in dataclasses.fields(DayResult):
        if f.name in MACHINE_FIELDS:
            continue
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            np.testing.assert_array_equal(x, y, err_msg=f.name)
            assert x.dtype == y.dtype, f.name
        elif isinstance(x, pd.DataFrame):
            pd.testing.assert_frame_equal(x, y, check_exact=True)
        elif f.name == "traces":
            assert x.keys() == y.keys()
            for name in x:
                pd.testing.assert_frame_equal(x[name], y[name], check_exact=True)
        else:
            assert x == y, f.name


def assert_same_runs(expected: list[RunResult], got: list[RunResult]) -> None:
    assert [r.label for r in got] == [r.label for r in expected]
    for a, b in zip(expected, got, strict=True):
        assert (b.dispatcher, b.navigator, b.complete) == (a.dispatcher, a.navigator, True)
        assert [d.day for d in b.days] == list(range(1, DAYS + 1))
        pd.testing.assert_frame_equal(a.summary(), b.summary(), check_exact=True)
        pd.testing.assert_frame_equal(a.robots_frame(), b.robots_frame(), check_exact=True)
        for da, db in zip(a.days, b.days, strict=True):
            assert_same_day(da, db)


# ------------------------------------------------------------ same results
def test_scenario_pickles_to_an_equal_scenario_with_its_layout(scenario) -> None:
    back = pickle.loads(pickle.dumps(scenario))
    assert back == scenario
    assert (back.source, back.base_dir) == (scenario.source, scenario.base_dir)
    layout = back.build_layout()
    np.testing.assert_array_equal(layout.coords, scenario.build_layout().coords)


@pytest.mark.slow
def test_serial_sweep_matches_simulate(scenario, serial_runs) -> None:
    for (policy, _), run in zip(PAIRS, serial_runs, strict=True):
        alone = simulate(scenario, policy)
        assert run.label == alone.label == policy
        assert_same_runs([alone], [run])


@pytest.mark.slow
def test_process_pool_gives_the_serial_tables(scenario, serial_runs) -> None:
    seen: list[tuple[int, int]] = []
    runs = run_sweep(
        scenario, PAIRS, executor="process", jobs=2, on_result=lambda i, d: seen.append((i, d.day))
    )
    assert_same_runs(serial_runs, runs)
    assert sorted(seen) == [(i, day) for i in range(len(PAIRS)) for day in range(1, DAYS + 1)]


@pytest.mark.slow
def test_a_warm_pool_gives_the_serial_tables_sweep_after_sweep(scenario, serial_runs) -> None:
    import multiprocessing

    before = set(multiprocessing.active_children())  # a module's Dask cluster may run
    with sweep.WarmPool(2) as pool:
        first = run_sweep(scenario, PAIRS, pool=pool)
        workers = set(multiprocessing.active_children()) - before
        again = run_sweep(scenario, PAIRS[1:], pool=pool)  # new work, the same workers
        assert set(multiprocessing.active_children()) - before == workers and len(workers) == 2
    assert_same_runs(serial_runs, first)
    assert_same_runs(serial_runs[1:], again)
    _assert_ended(set(multiprocessing.active_children()) - before)  # ended on leaving


@pytest.mark.slow
def test_a_warm_pool_keeps_finished_days_on_ctrl_c_and_ends_its_workers(
    scenario, serial_runs
) -> None:
    import multiprocessing

    before = set(multiprocessing.active_children())
    with pytest.raises(KeyboardInterrupt) as exc, sweep.WarmPool(2) as pool:
        run_sweep(scenario, PAIRS, pool=pool, on_result=_interrupt_after(4))
    partial = exc.value.result  # type: ignore[attr-defined]
    assert sum(len(r.days) for r in partial) == 4
    for run, full in zip(partial, serial_runs, strict=True):
        for d in run.days:
            assert_same_day(d, full.days[d.day - 1])
    _assert_ended(set(multiprocessing.active_children()) - before)


@pytest.mark.slow
def test_a_released_warm_pool_ends_its_workers_and_keeps_the_tables(scenario, serial_runs) -> None:
    import multiprocessing

    before = set(multiprocessing.active_children())
    with sweep.WarmPool(2, [d for d, _ in PAIRS]) as pool:
        runs = run_sweep(scenario, PAIRS, pool=pool)
        workers = set(multiprocessing.active_children()) - before
        assert len(workers) == 2
        pool.release()  # as `whsim compare` does before its report
        _assert_ended(workers)
    assert_same_runs(serial_runs, runs)


@pytest.mark.slow
def test_dask_cluster_gives_the_serial_tables(scenario, serial_runs, cluster) -> None:
    runs = run_sweep(scenario, PAIRS, scheduler=cluster.scheduler_address)
    assert_same_runs(serial_runs, runs)
    # Explicitly dask, fewer days than the scenario's: a prefix of the same days.
    short = run_sweep(scenario, PAIRS[:1], 2, executor="dask", scheduler=cluster.scheduler_address)
    assert [d.day for d in short[0].days] == [1, 2]
    assert_same_day(short[0].days[1], serial_runs[0].days[1])


# ----------------------------------------------------------- input errors
@pytest.fixture
def no_work(monkeypatch):
    def forbidden(*args, **kwargs):
        raise AssertionError("work was sent before the input was checked")

    for name in ("_run_serial", "_run_processes", "_run_dask"):
        monkeypatch.setattr(sweep, name, forbidden)


def test_unknown_policy_fails_before_any_work(scenario, no_work) -> None:
    with pytest.raises(PolicyNotFound, match="Did you mean 'asnas-swap'"):
        run_sweep(scenario, [("asnas", None), ("asnas_swap", None)], executor="process")
    with pytest.raises(PolicyNotFound, match="unknown navigator"):
        run_sweep(scenario, [("asnas", "shortest_path")], executor="dask")
    with pytest.raises(PolicyParamError):
        run_sweep(scenario, [("asnas:chainin=true", None)], executor="serial")


def test_bad_executor_arguments(scenario, no_work) -> None:
    with pytest.raises(WhsimError, match="needs the dask executor"):
        run_sweep(scenario, PAIRS, executor="process", scheduler="tcp://127.0.0.1:8786")
    with pytest.raises(WhsimError, match="executor: must be one of serial, process, dask"):
        run_sweep(scenario, PAIRS, executor="threads")  # type: ignore[arg-type]
    with pytest.raises(WhsimError, match="jobs: must be >= 1"):
        run_sweep(scenario, PAIRS, jobs=0)
    with pytest.raises(WhsimError, match="at least one"):
        run_sweep(scenario, [])


def test_malformed_scheduler_address(scenario) -> None:
    pytest.importorskip("distributed")
    with pytest.raises(WhsimError, match="not a Dask scheduler address"):
        run_sweep(scenario, PAIRS, scheduler="localhost")


def test_missing_dask_says_how_to_install_it(scenario, monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "distributed", None)  # import now raises ImportError
    with pytest.raises(WhsimError, match=r"install whsim\[dask\]"):
        run_sweep(scenario, PAIRS, executor="dask")


# ------------------------------------------------------------------ Ctrl-C
def _interrupt_after(n: int):
    count = 0

    def on_result(pair: int, day: DayResult) -> None:
        nonlocal count
        count += 1
        if count >= n:
            raise KeyboardInterrupt

    return on_result


@pytest.mark.slow
@pytest.mark.parametrize("executor", ["serial", "process", "dask"])
def test_ctrl_c_keeps_finished_days(scenario, serial_runs, executor, request) -> None:
    kwargs: dict = {"executor": executor, "jobs": 2}
    if executor == "dask":
        kwargs["scheduler"] = request.getfixturevalue("cluster").scheduler_address
    with pytest.raises(KeyboardInterrupt) as exc:
        run_sweep(scenario, PAIRS, on_result=_interrupt_after(4), **kwargs)
    partial = exc.value.result  # type: ignore[attr-defined]
    assert [r.label for r in partial] == [r.label for r in serial_runs]
    assert sum(len(r.days) for r in partial) == 4
    for run, full in zip(partial, serial_runs, strict=True):
        assert run.complete is False
        days = [d.day for d in run.days]
        assert days == sorted(days)
        for d in run.days:
            assert_same_day(d, full.days[d.day - 1])
    if executor == "serial":  # day by day: day 1 of every policy, then day 2
        assert [len(r.days) for r in partial] == [2, 1, 1]


# --------------------------------------------------------------------- CLI
@pytest.fixture
def whsim_main(monkeypatch, tmp_path: Path):
    """``whsim`` run in this process, in ``tmp_path``, with fresh global flags: its exit code."""
    from whsim import cli

    monkeypatch.chdir(tmp_path)

    def run(*args: str) -> int:
        try:
            cli.main(list(args))
        except SystemExit as exc:
            return int(exc.code or 0)
        return 0

    return run


@pytest.mark.slow
def test_cli_dask_writes_the_serial_tables(tmp_path: Path, whsim_main) -> None:
    pytest.importorskip("distributed")
    base = ["compare", "seed-replica", "--policies", "asnas,asnas-swap"]
    base += ["--days", "2", "--horizon", "600", "--quiet"]
    env = {**os.environ, "COLUMNS": "120", "MPLBACKEND": "Agg"}
    # The dask run in a subprocess, as a user runs it; the serial one here meanwhile.
    dask_args = [*base, "--executor", "dask", "--jobs", "2", "--out", "d"]
    dask_run = subprocess.Popen(
        [sys.executable, "-m", "whsim.cli", *dask_args],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        assert whsim_main(*base, "--executor", "serial", "--out", "s") == 0
        _, err = dask_run.communicate(timeout=300)
    finally:
        if dask_run.poll() is None:
            dask_run.kill()
    assert dask_run.returncode == 0, err
    for policy in ("asnas", "asnas-swap"):
        for name in ("distance.csv", "orders.csv", "summary.csv", "orders_log.csv"):
            dask_file, serial_file = (tmp_path / f / policy / name for f in ("d", "s"))
            assert dask_file.read_bytes() == serial_file.read_bytes(), f"{policy}/{name}"


@pytest.mark.slow
def test_cli_scheduler_needs_dask(tmp_path: Path, whsim_main, capsys) -> None:
    code = whsim_main(
        "compare", "seed-replica", "--executor", "serial", "--scheduler", "tcp://127.0.0.1:8786"
    )
    err = capsys.readouterr().err
    assert code == 2
    assert "--scheduler" in err and "--executor dask" in err and "Traceback" not in err
    assert not (tmp_path / "reports").exists()
    assert whsim_main("compare", "seed-replica", "--executor", "threads") == 2
    assert "must be one of serial, process, dask" in capsys.readouterr().err


# ------------------------------------------------------ the default executor
@pytest.fixture
def executor_used(monkeypatch) -> list[tuple[str, int | None]]:
    """Which executor ``run_sweep`` sends the work to (and its jobs); no work is done."""
    used: list[tuple[str, int | None]] = []

    def fake(name: str):
        def run(work, tasks, record, jobs=None, *rest) -> None:
            used.append((name, jobs))
            for task in tasks:  # a day result is not needed: the runs are discarded
                record(task, None)

        return run

    for name in ("serial", "processes", "dask"):
        monkeypatch.setattr(sweep, f"_run_{name}", fake(name))
    monkeypatch.setattr(sweep, "_collect", lambda runs, finished, complete: runs)
    return used


def test_default_is_a_pool_only_for_several_days_on_several_cores(
    scenario, executor_used, monkeypatch
) -> None:
    monkeypatch.setattr(sweep, "default_jobs", lambda: 2)
    run_sweep(scenario, PAIRS, 2)  # 6 days, 2 cores
    run_sweep(scenario, PAIRS[:1], 1)  # one day: a pool only adds its start-up
    run_sweep(scenario, PAIRS, 2, jobs=1)  # one job asked for
    run_sweep(scenario, PAIRS, 1, jobs=8)  # no more workers than days
    monkeypatch.setattr(sweep, "default_jobs", lambda: 1)
    run_sweep(scenario, PAIRS, 2)  # one core
    run_sweep(scenario, PAIRS[:1], 1, executor="process")  # asked for: kept
    assert executor_used == [
        ("processes", 2),
        ("serial", None),
        ("serial", None),
        ("processes", 3),
        ("serial", None),
        ("processes", 1),
    ]


def test_policies_travel_pickled_and_each_day_gets_a_fresh_copy(scenario) -> None:
    runs, built = sweep._prepare_runs(scenario, [("ddqn", None)])
    work = sweep._Work(scenario, (sweep._pickle_policies(runs[0], built[0]),))
    first, second = (pickle.loads(work.policies[0]) for _ in range(2))
    assert type(first[0]) is type(built[0][0]) and first[0] is not second[0]
    assert first[0].model is not second[0].model  # nothing shared between two days
    # A worker that unpickles ddqn does not import torch (it only reads model files).
    code = (
        "import pickle, sys; pickle.loads(sys.stdin.buffer.read()); print('torch' in sys.modules)"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], input=work.policies[0], capture_output=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr.decode()
    assert proc.stdout.decode().strip() == "False"


def test_the_pool_starts_before_the_engine_is_imported() -> None:
    # `whsim compare` starts its WarmPool first thing: importing the sweep must
    # not import the engine (numba, scipy), or the workers boot a second late.
    code = "import sys, whsim.sweep; print('whsim.engine' in sys.modules)"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, timeout=120)
    assert proc.returncode == 0, proc.stderr.decode()
    assert proc.stdout.decode().strip() == "False"


def test_a_warm_pool_worker_warms_up_and_skips_names_that_do_not_resolve() -> None:
    names = ("asnas", "no-such-policy", "asnas:chainin=true", "ddqn")
    assert sweep._warm_worker(names) == os.getpid()


def test_the_pool_takes_days_in_order_and_the_slowest_pair_first() -> None:
    queue = sweep._LongestFirst([sweep._Task(i, day) for day in (1, 2, 3) for i in range(3)])
    first = [queue.pop() for _ in range(3)]
    assert [(t.day, t.pair) for t in first] == [(1, 0), (1, 1), (1, 2)]  # nothing known yet
    for task, seconds in zip(first, (1.0, 30.0, 2.0), strict=True):
        queue.took(task, seconds)
    order = []
    while queue:
        task = queue.pop()
        order.append((task.day, task.pair))
    assert order == [(2, 1), (2, 2), (2, 0), (3, 1), (3, 2), (3, 0)]


def test_a_policy_that_cannot_be_pickled_is_named(scenario, monkeypatch) -> None:
    import threading

    make = sweep.make_dispatcher

    def with_a_lock(spec):
        policy = make(spec)
        policy.lock = threading.Lock()
        return policy

    monkeypatch.setattr(sweep, "make_dispatcher", with_a_lock)
    with pytest.raises(WhsimError, match=r"'asnas'.*cannot be pickled"):
        run_sweep(scenario, PAIRS[:1], 1, executor="serial")


# -------------------------------------------------- the CLI's pool and lines
# Wall clock and the command line differ between two runs; every other file
# (tables, logs, figures) must be the same bytes.
MACHINE_FILES = {"timings.csv", "run.json", "report.md", "report.html"}
MACHINE_FILES |= {"compare.md", "compare.html"}


@pytest.mark.slow
def test_cli_process_pool_writes_the_serial_files(tmp_path: Path, whsim_main, capsys) -> None:
    base = ["compare", "seed-replica", "--policies", "asnas,asnas-swap,random"]
    base += ["--days", "2", "--horizon", "600"]
    assert whsim_main(*base, "--executor", "serial", "--out", "s", "--quiet") == 0
    assert capsys.readouterr().err == ""  # --quiet: no progress lines
    # The default: a pool (2 jobs), since there are 6 days.
    assert whsim_main(*base, "--jobs", "2", "--out", "p") == 0
    err = capsys.readouterr().err.splitlines()
    files = sorted(p.relative_to(tmp_path / "s") for p in (tmp_path / "s").rglob("*"))
    assert files == sorted(p.relative_to(tmp_path / "p") for p in (tmp_path / "p").rglob("*"))
    compared = [f for f in files if (tmp_path / "s" / f).is_file() and f.name not in MACHINE_FILES]
    assert {f.name for f in compared} >= {"distance.csv", "orders.csv", "compare_totals.csv"}
    for f in compared:
        assert (tmp_path / "p" / f).read_bytes() == (tmp_path / "s" / f).read_bytes(), f
    # stderr is not a terminal here: one line per finished (policy, day), then the report.
    assert len(err) == 7, err
    for k, line in enumerate(err[:6], start=1):
        assert re.fullmatch(
            r"seed-replica: (asnas|asnas-swap|random) day [12]/2 done "
            rf"\(\d[\d,]* orders, \d+\.\d s\) \[{k}/6\]",
            line,
        ), line
    assert err[6] == "seed-replica: all 6 days done; drawing the report"


def test_cli_bad_input_ends_the_warm_pool(tmp_path: Path, whsim_main, capsys) -> None:
    """compare boots its pool before loading the scenario; an error still exits 2, cleanly."""
    import multiprocessing

    before = set(multiprocessing.active_children())  # a module's Dask cluster may run
    assert whsim_main("compare", "no-such-floor", "--policies", "asnas,asnas-swap") == 2
    assert "unknown scenario" in capsys.readouterr().err
    _assert_ended(set(multiprocessing.active_children()) - before)


def _assert_ended(workers) -> None:
    """Each worker process has exited (multiprocessing may list a killed worker a
    moment longer when the pool's own thread reaped it first)."""
    for proc in workers:
        proc.join(timeout=5)
        assert proc.exitcode is not None, proc


def test_cli_run_prints_a_line_per_day(tmp_path: Path, whsim_main, capsys) -> None:
    args = ["run", "seed-replica", "--policy", "asnas", "--days", "2", "--horizon", "300"]
    assert whsim_main(*args, "--out", "r") == 0
    err = capsys.readouterr().err.splitlines()
    assert [re.sub(r"\(.*\)", "(...)", line) for line in err] == [
        "seed-replica: asnas day 1/2 done (...)",
        "seed-replica: asnas day 2/2 done (...)",
        "seed-replica: all 2 days done; drawing the report",
    ]
    assert whsim_main(*args, "--out", "j", "--json") == 0
    assert capsys.readouterr().err == ""
