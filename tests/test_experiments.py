"""The experiment framework, the ``whsim experiment`` CLI and the seed-001 nav experiments."""

from __future__ import annotations

import importlib
import json

import numpy as np
import pandas as pd
import pytest

pytest.importorskip("gymnasium")

from whsim.cli import main
from whsim.experiments import EXPERIMENTS, get_experiment, write_experiment
from whsim.experiments.base import no_progress
from whsim.experiments.navlab import (
    ALT_GRID,
    SEED001_GRID,
    make_env,
    make_learner,
    rolling,
    run_tabular,
    settle_episode,
)

NAV = ("nav-sensor-q", "nav-hyperparams", "nav-generalize", "nav-dynamic", "nav-sensor-fault")

TINY = {
    "nav-sensor-q": {"runs": 2, "episodes": 12, "max_steps": 300},
    "nav-hyperparams": {
        "runs": 1,
        "episodes": 10,
        "alphas": (0.1, 0.5),
        "gammas": (0.9,),
        "epsilons": (0.01,),
        "tail": 5,
        "max_steps": 300,
    },
    "nav-generalize": {
        "runs": 2,
        "pretrain_episodes": 10,
        "episodes": 8,
        "zero_shot_episodes": 2,
        "early": 4,
        "max_steps": 300,
    },
    "nav-dynamic": {"runs": 2, "episodes": 10, "tail": 5, "max_steps": 300},
    "nav-sensor-fault": {
        "runs": 2,
        "episodes": 10,
        "after": 5,
        "faults": (0.0, 0.95),
        "max_steps": 300,
    },
}


def _cli(args: list[str]) -> int:
    try:
        main(args)
    except SystemExit as exc:
        return int(exc.code or 0)
    return 0


def test_every_registry_entry_imports_an_experiment() -> None:
    for name, module in EXPERIMENTS.items():
        exp = importlib.import_module(module).EXPERIMENT
        assert exp.name == name
        exp.make_config()  # the defaults are a valid config
        exp.make_config(quick=True)


def test_unknown_experiment_suggests_a_name() -> None:
    from whsim.errors import WhsimError

    with pytest.raises(WhsimError, match="Did you mean 'nav-dynamic'"):
        get_experiment("nav-dynamik")


def test_seed001_floors_are_connected_with_an_18_move_path() -> None:
    for grid in (SEED001_GRID, ALT_GRID):
        env = make_env(grid)
        env.reset(seed=0)
        assert env.shortest_path == 18
        field = env.layout.distance_field(env.start_cell)
        assert (field < 10**6).all()  # every free cell reachable


def test_run_tabular_is_deterministic_and_storage_independent() -> None:
    def go(sparse: bool):
        return run_tabular(
            lambda: make_env(max_steps=300),
            lambda rng: make_learner(
                sparse=sparse, n_actions=4, alpha=0.1, gamma=0.9, epsilon=0.01, rng=rng
            ),
            runs=2,
            episodes=8,
            seed=11,
        )

    a, b, dense = go(True), go(True), go(False)
    assert np.array_equal(a.steps, b.steps) and np.array_equal(a.returns, b.returns)
    assert np.array_equal(a.steps, dense.steps)
    assert (dense.states == 405).all()
    assert (a.states < 405).all() and (np.diff(a.states, axis=1) >= 0).all()
    # The sparse table holds exactly the states it has written.
    assert a.states[0, -1] == len(a.learners[0].table)


def test_sparse_q_learns_the_shortest_path_on_a_small_gridnav() -> None:
    """A real learning threshold: greedy path equals the BFS shortest path."""
    from whsim.envs.gridnav import GridNavEnv

    grid = "E....\n.##..\n.#...\n.#.#.\n.....\n"
    env_factory = lambda: GridNavEnv(grid, start=(0, 0), goal=(4, 4), max_steps=200)  # noqa: E731
    curves = run_tabular(
        env_factory,
        lambda rng: make_learner(
            sparse=True, n_actions=4, alpha=0.5, gamma=0.9, epsilon=0.05, rng=rng
        ),
        runs=1,
        episodes=150,
        seed=0,
    )
    learner = curves.learners[0]
    env = env_factory()
    obs, _ = env.reset(seed=0)
    steps, done = 0, False
    while not done:
        obs, _, terminated, truncated, info = env.step(learner.greedy(obs))
        steps += 1
        done = terminated or truncated
    assert info["is_success"]
    assert steps == env.shortest_path == 8


def test_rolling_and_settle() -> None:
    assert np.allclose(rolling(np.array([2.0, 4.0, 6.0]), 2), [2.0, 3.0, 5.0])
    curve = np.array([100.0] * 10 + [20.0] * 30)
    # Episode 19 still averages one 100 (28 > 27); episode 20 is all 20s.
    assert settle_episode(curve, 18, 0.5) == 20
    assert settle_episode(np.array([100.0] * 20), 18) is None


@pytest.mark.slow
@pytest.mark.parametrize("name", NAV)
def test_nav_experiment_tiny_run_writes_a_complete_report(name: str, tmp_path) -> None:
    exp = get_experiment(name)
    report = exp.run(exp.make_config(TINY[name]), no_progress)
    assert report.name == name and report.summary
    tables = {stem: df for s in report.sections for stem, df, _ in s.tables}
    assert "seed_vs_measured" in tables
    assert {"seed 001"} <= set(tables["seed_vs_measured"].columns)
    out = write_experiment(report, tmp_path / name, command=["whsim", "experiment", name])
    for f in ("report.md", "report.html", "config.json", "run.json", "seed_vs_measured.csv"):
        assert (out / f).is_file(), f
    meta = json.loads((out / "run.json").read_text())
    assert meta["status"] == "complete" and meta["experiment"] == name
    assert json.loads((out / "config.json").read_text())["seed"] == report.config.seed
    assert any(p.suffix == ".png" for p in out.iterdir())


@pytest.mark.slow
def test_nav_sensor_q_reports_identical_storages_and_memory() -> None:
    exp = get_experiment("nav-sensor-q")
    report = exp.run(exp.make_config(TINY["nav-sensor-q"]), no_progress)
    tables = {stem: df for s in report.sections for stem, df, _ in s.tables}
    perf, memory = tables["performance"], tables["memory"]
    dense, sparse = perf.iloc[0], perf.iloc[1]
    assert dense["steps_tail"] == sparse["steps_tail"]
    assert list(memory["dense_entries"]) == [1620, 2025]
    assert (memory["sparse_states_mean"] < 405).all()
    assert "identical" in report.summary


@pytest.mark.slow
def test_nav_tables_are_reproducible() -> None:
    exp = get_experiment("nav-sensor-fault")
    cfg = exp.make_config(TINY["nav-sensor-fault"])
    a = exp.run(cfg, no_progress).sections[2].tables[0][1]
    b = exp.run(cfg, no_progress).sections[2].tables[0][1]
    pd.testing.assert_frame_equal(a, b)


@pytest.mark.slow
def test_cli_experiment_list_and_quick_run(tmp_path, capsys) -> None:
    assert _cli(["experiment", "list"]) == 0
    listed = capsys.readouterr().out
    for name in EXPERIMENTS:
        assert name in listed
    out = tmp_path / "q"
    code = _cli(
        [
            *("--quiet", "experiment", "nav-sensor-q", "--runs", "1", "--episodes", "5"),
            *("--no-stay-variant", "--out", str(out)),
        ]
    )
    assert code == 0
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["runs"] == 1 and cfg["episodes"] == 5 and cfg["stay_variant"] is False
    # An existing folder needs --force.
    assert _cli(["experiment", "nav-sensor-q", "--quick", "--out", str(out)]) == 2
    assert "--force" in capsys.readouterr().err


@pytest.mark.slow
def test_cli_tuple_options_and_bad_values(tmp_path, capsys) -> None:
    out = tmp_path / "f"
    code = _cli(
        [
            *("--json", "experiment", "nav-sensor-fault", "--faults", "0,0.5", "--runs", "1"),
            *("--episodes", "4", "--after", "2", "--out", str(out)),
        ]
    )
    assert code == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["experiment"] == "nav-sensor-fault"
    assert json.loads((out / "config.json").read_text())["faults"] == [0.0, 0.5]
    assert _cli(["experiment", "nav-sensor-fault", "--faults", "zero", "--out", str(out)]) == 2
    assert "comma-separated float" in capsys.readouterr().err
    assert _cli(["experiment", "nav-sensor-q", "--runs", "many"]) == 2


def test_interrupted_experiment_says_so(tmp_path, capsys) -> None:
    import dataclasses

    import typer

    from whsim.cli.experiment import _run_experiment

    def interrupted(config, progress):
        progress(1, 3, "first run")
        raise KeyboardInterrupt

    exp = dataclasses.replace(get_experiment("nav-dynamic"), run=interrupted)
    out = tmp_path / "i"
    with pytest.raises(typer.Exit) as info:
        _run_experiment(exp, {"runs": 3}, False, out, False)
    assert info.value.exit_code == 130
    meta = json.loads((out / "run.json").read_text())
    assert meta["status"] == "interrupted" and meta["config"]["runs"] == 3
    assert not (out / "report.md").exists()
    assert "interrupted" in capsys.readouterr().err
