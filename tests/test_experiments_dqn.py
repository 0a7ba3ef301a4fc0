"""Tests of the DQN experiments ``hospital-dqn`` (seed 003) and ``cartpole-sensitivity`` (seed 000).

Every run here uses a config far smaller than ``--quick``; the figures the
experiments report at full size are not asserted (they are measurements),
only the report's structure, its bookkeeping and determinism.
"""

from __future__ import annotations

import json
from collections import deque
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

torch = pytest.importorskip("torch")
gym = pytest.importorskip("gymnasium")

from whsim.experiments import get_experiment, write_experiment  # noqa: E402
from whsim.experiments.base import no_progress  # noqa: E402
from whsim.experiments.cartpole_sensitivity import CartpoleSensitivityConfig  # noqa: E402
from whsim.experiments.hospital_dqn import (  # noqa: E402
    GOAL,
    HOSPITAL_GRID,
    SHORTEST_RANGE,
    START,
    HospitalDQNConfig,
    _counting_env,
    _first_at_or_above,
    _stays_above_from,
    _zero_from,
    make_env,
)

torch.set_num_threads(1)

TINY_HOSPITAL = HospitalDQNConfig(
    variants=("dqn", "double+dueling"),
    episodes=12,
    max_steps=30,
    hidden=(32,),
    learning_starts=64,
    eps_decay_steps=100,
    max_env_steps=2_000,
    eval_runs=2,
    window=5,
)
TINY_CARTPOLE = CartpoleSensitivityConfig(
    lrs=(1e-3,),
    eps_fractions=(0.1, 0.5),
    total_steps=1_200,
    eval_every=600,
    eval_episodes=2,
)


@pytest.fixture(scope="module")
def hospital_report():
    return get_experiment("hospital-dqn").run(TINY_HOSPITAL, no_progress)


@pytest.fixture(scope="module")
def cartpole_report():
    return get_experiment("cartpole-sensitivity").run(TINY_CARTPOLE, no_progress)


def _tables(report) -> dict[str, pd.DataFrame]:
    return {stem: df for s in report.sections for stem, df, _ in s.tables}


def _figures(report) -> dict[str, bytes]:
    return {stem: png for s in report.sections for stem, png, _ in s.figures}


def _bfs(grid: str, start: tuple[int, int], goal: tuple[int, int]) -> int:
    rows = grid.splitlines()
    dist = {start: 0}
    queue = deque([start])
    while queue:
        r, c = queue.popleft()
        for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            nr, nc = r + dr, c + dc
            if (
                0 <= nr < len(rows)
                and 0 <= nc < len(rows[0])
                and rows[nr][nc] != "#"
                and (nr, nc) not in dist
            ):
                dist[(nr, nc)] = dist[(r, c)] + 1
                queue.append((nr, nc))
    return dist[goal]


# -- the hospital floor ------------------------------------------------------
def test_hospital_floor_is_10x10_with_start_and_goal_free():
    rows = HOSPITAL_GRID.splitlines()
    assert len(rows) == 10 and all(len(r) == 10 for r in rows)
    assert rows[START[0]][START[1]] == "E"
    assert rows[GOAL[0]][GOAL[1]] == "."
    assert HOSPITAL_GRID.count("E") == 1
    assert 10 <= HOSPITAL_GRID.count("#") <= 50


def test_hospital_shortest_path_is_in_seed_003s_range():
    env = make_env()
    _, info = env.reset(seed=0)
    lo, hi = SHORTEST_RANGE
    assert (lo, hi) == (14, 18)
    assert lo <= env.shortest_path <= hi
    assert info["shortest_path"] == env.shortest_path == _bfs(HOSPITAL_GRID, START, GOAL) == 16
    manhattan = abs(GOAL[0] - START[0]) + abs(GOAL[1] - START[1])
    assert env.shortest_path > manhattan  # the obstacles force a detour


def test_hospital_env_passes_gymnasium_env_checker():
    from gymnasium.utils.env_checker import check_env

    env = make_env(max_steps=50)
    check_env(env, skip_render_check=True)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (400,)
    assert env.action_space.n == 4


def test_helpers_first_above_and_collision_free_window():
    assert _first_at_or_above(np.array([0.2, 0.85, 0.9, 0.5]), 0.85) == 3
    assert _first_at_or_above(np.array([0.2, 0.3]), 0.85) is None
    assert _stays_above_from(np.array([0.9, 0.5, 0.9, 0.95]), 0.85) == 3
    assert _stays_above_from(np.array([0.9, 0.95]), 0.85) == 1
    assert _stays_above_from(np.array([0.9, 0.5]), 0.85) is None
    assert _zero_from(np.array([1, 0, 0, 2, 0, 0, 0, 1]), 3) == 7
    assert _zero_from(np.array([1, 0, 1, 0]), 2) is None
    assert _zero_from(np.array([0]), 3) is None


def test_collision_counter_counts_refused_moves_per_episode():
    env = _counting_env(max_steps=3)
    env.reset(seed=0)
    for action in (0, 2, 1):  # up: boundary, left: boundary, down: free (1, 0)
        env.step(action)
    env.reset()
    for action in (3, 3, 3):  # right along row 0: (0, 1), (0, 2), (0, 3)
        env.step(action)
    assert env.per_episode == [2, 0]


# -- hospital-dqn ------------------------------------------------------------
@pytest.mark.slow
def test_hospital_report_structure(hospital_report):
    report = hospital_report
    assert report.name == "hospital-dqn"
    assert "seed 003" in report.seeds_doc
    headings = [s.heading for s in report.sections]
    assert headings == [
        "Setup",
        "Seed 003 against this run",
        "Training and test performance",
        "Curves",
    ]
    tables = _tables(report)
    assert set(tables) == {"seed_vs_measured", "performance", "greedy_tests", "curves"}
    perf = tables["performance"]
    assert list(perf["variant"]) == ["DQN", "Double + Dueling DQN"]
    for col in (
        "first_rolling_success_gt_target",
        "rolling_success_stays_above_from",
        "avg_success_all",
        "collisions_per_episode",
        "collision_free_window_from",
        "test_successes",
        "test_steps_mean",
        "test_steps_min",
        "test_reward_mean",
        "shortest_path",
        "test_excess_steps",
        "env_steps",
        "wall_s",
        "steps_per_s",
    ):
        assert col in perf.columns, col
    assert (perf["shortest_path"] == 16).all()
    assert (perf["episodes"] == TINY_HOSPITAL.episodes).all()  # the episode budget holds
    assert list(tables["seed_vs_measured"].columns) == ["figure", "seed 003", "measured"]
    assert len(tables["seed_vs_measured"]) == 7
    assert len(tables["greedy_tests"]) == 2 * TINY_HOSPITAL.eval_runs
    figures = _figures(report)
    assert set(figures) == {"curves_dqn", "curves_double_dueling", "rolling_success"}
    assert all(png.startswith(b"\x89PNG") for png in figures.values())


@pytest.mark.slow
def test_hospital_curves_bookkeeping(hospital_report):
    tables = _tables(hospital_report)
    curves = tables["curves"]
    perf = tables["performance"]
    assert len(curves) == TINY_HOSPITAL.episodes * 2
    for name, label in (("dqn", "DQN"), ("double+dueling", "Double + Dueling DQN")):
        c = curves[curves["variant"] == name]
        row = perf[perf["variant"] == label].iloc[0]
        assert list(c["episode"]) == list(range(1, TINY_HOSPITAL.episodes + 1))
        assert int(c["length"].sum()) == row["env_steps"]
        assert row["avg_success_all"] == pytest.approx(c["success"].mean())
        assert row["collisions_per_episode"] == pytest.approx(c["collisions"].mean())
        assert ((c["collisions"] >= 0) & (c["collisions"] <= c["length"])).all()
        # failures run to the step limit; successes need at least the shortest path
        assert (c.loc[~c["success"], "length"] == TINY_HOSPITAL.max_steps).all()
        assert (c.loc[c["success"], "length"] >= 16).all()
        first = _first_at_or_above(c["rolling_success"].to_numpy(), TINY_HOSPITAL.target_success)
        got = row["first_rolling_success_gt_target"]
        assert (first is None and pd.isna(got)) or got == first
        rolled = c["success"].astype(float).rolling(TINY_HOSPITAL.window, min_periods=1).mean()
        np.testing.assert_allclose(c["rolling_success"], rolled)
    tests = tables["greedy_tests"]
    assert (tests.loc[tests["success"], "steps"] >= 16).all()


@pytest.mark.slow
def test_hospital_variants_differ_and_runs_are_deterministic(hospital_report):
    again = get_experiment("hospital-dqn").run(TINY_HOSPITAL, no_progress)
    first, second = _tables(hospital_report), _tables(again)
    for stem in ("curves", "greedy_tests", "seed_vs_measured"):
        pd.testing.assert_frame_equal(first[stem], second[stem])
    curves = first["curves"]
    a = curves[curves["variant"] == "dqn"]["return"].to_numpy()
    b = curves[curves["variant"] == "double+dueling"]["return"].to_numpy()
    assert not np.array_equal(a, b)  # the variant flags reach the agent


def test_hospital_rejects_unknown_variant():
    with pytest.raises(ValueError, match="variants"):
        get_experiment("hospital-dqn").run(replace(TINY_HOSPITAL, variants=("ddpg",)), no_progress)


@pytest.mark.slow
def test_hospital_write_experiment(hospital_report, tmp_path):
    out = write_experiment(hospital_report, tmp_path / "h", command=["whsim", "experiment"])
    for name in ("report.md", "report.html", "config.json", "run.json", "performance.csv"):
        assert (out / name).is_file(), name
    run = json.loads((out / "run.json").read_text())
    assert run["experiment"] == "hospital-dqn" and run["status"] == "complete"
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["episodes"] == 12 and cfg["variants"] == ["dqn", "double+dueling"]
    assert cfg["buffer_size"] == 20_000 and cfg["batch_size"] == 64
    md = (out / "report.md").read_text()
    assert "Seed 003 against this run" in md and "curves_dqn.png" in md


def test_hospital_defaults_follow_seed_003_and_quick_is_smaller():
    exp = get_experiment("hospital-dqn")
    full, quick = exp.make_config(), exp.make_config(quick=True)
    assert (full.episodes, full.buffer_size, full.batch_size, full.eval_runs) == (
        800,
        20_000,
        64,
        20,
    )
    assert set(full.variants) == {"dqn", "double", "dueling", "double+dueling"}
    assert 0.0 < full.tau < 1.0 and full.window == 30 and full.target_success == 0.85
    assert quick.episodes < full.episodes and len(quick.variants) <= 2


# -- cartpole-sensitivity ----------------------------------------------------
@pytest.mark.slow
def test_cartpole_report_structure(cartpole_report):
    report = cartpole_report
    assert report.name == "cartpole-sensitivity"
    assert "seed 000" in report.seeds_doc
    tables = _tables(report)
    assert set(tables) == {
        "seed_vs_measured",
        "grid",
        "first_step_solved",
        "best_eval",
        "eval_curves",
        "train_curves",
    }
    grid = tables["grid"]
    assert len(grid) == 2
    assert list(grid["eps_fraction"]) == [0.1, 0.5]
    assert list(grid["eps_decay_steps"]) == [120, 600]
    for col in (
        "first_step_eval_ge_solved",
        "first_step_eval_ge_target",
        "best_eval_mean",
        "final_eval_mean",
        "env_steps",
        "wall_s",
    ):
        assert col in grid.columns, col
    assert (grid["env_steps"] >= TINY_CARTPOLE.total_steps).all() or (
        grid["first_step_eval_ge_target"].notna().all()
    )
    assert list(tables["seed_vs_measured"].columns) == ["claim", "seed 000", "measured"]
    assert list(tables["best_eval"].columns) == ["lr", "eps decay 0.1", "eps decay 0.5"]
    assert set(_figures(report)) == {"eval_curves", "train_curves"}


@pytest.mark.slow
def test_cartpole_evaluation_schedule(cartpole_report):
    tables = _tables(cartpole_report)
    evals, train = tables["eval_curves"], tables["train_curves"]
    for frac in (0.1, 0.5):
        e = evals[evals["eps_fraction"] == frac]
        t = train[train["eps_fraction"] == frac]
        steps = list(e["step"])
        # one evaluation at the first episode end after each multiple of eval_every, one at the end
        assert steps == sorted(steps) and steps[-1] == TINY_CARTPOLE.total_steps
        assert steps[0] >= TINY_CARTPOLE.eval_every
        assert set(steps[:-1]) <= set(t["step"])
        assert ((e["eval_mean"] >= 8) & (e["eval_mean"] <= 500)).all()
        assert (e["eval_min"] <= e["eval_mean"]).all()
        grid = tables["grid"]
        row = grid[grid["eps_fraction"] == frac].iloc[0]
        assert row["best_eval_mean"] == pytest.approx(e["eval_mean"].max())
        assert row["episodes"] == len(t)
    # epsilon reaches its floor after eps_fraction x total_steps steps, not before
    t01 = train[train["eps_fraction"] == 0.1]
    assert t01["epsilon"].iloc[-1] == pytest.approx(0.05)
    t05 = train[(train["eps_fraction"] == 0.5) & (train["step"] < 500)]
    assert (t05["epsilon"] > 0.05).all()


@pytest.mark.slow
def test_cartpole_runs_are_deterministic(cartpole_report):
    again = get_experiment("cartpole-sensitivity").run(TINY_CARTPOLE, no_progress)
    first, second = _tables(cartpole_report), _tables(again)
    for stem in ("eval_curves", "train_curves", "first_step_solved", "best_eval"):
        pd.testing.assert_frame_equal(first[stem], second[stem])


@pytest.mark.slow
def test_cartpole_write_experiment(cartpole_report, tmp_path):
    out = write_experiment(cartpole_report, tmp_path / "c")
    for name in ("report.md", "report.html", "config.json", "run.json", "grid.csv"):
        assert (out / name).is_file(), name
    run = json.loads((out / "run.json").read_text())
    assert run["experiment"] == "cartpole-sensitivity" and run["status"] == "complete"
    assert json.loads((out / "config.json").read_text())["lrs"] == [1e-3]


def test_cartpole_quick_is_smaller_than_default():
    exp = get_experiment("cartpole-sensitivity")
    full, quick = exp.make_config(), exp.make_config(quick=True)
    assert len(full.lrs) >= 3 and len(full.eps_fractions) >= 2
    assert full.target == 475.0 and full.solved == 195.0 and full.eval_episodes == 10
    assert quick.total_steps * len(quick.lrs) * len(quick.eps_fractions) < (
        full.total_steps * len(full.lrs) * len(full.eps_fractions)
    )
