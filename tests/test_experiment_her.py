"""Tests of the ``her-bitflip`` experiment (seed 000, Extensions: HER on bit flipping).

The experiment sweeps n-bit flipping with DQN and DQN + HER (Andrychowicz et
al. 2017, section 3.1). Here: a tiny config yields the expected tables and
columns, the report folder is complete, the same config gives the same
tables twice, and on n = 6 DQN + HER (future, k = 4) really solves the task.
"""

from __future__ import annotations

import dataclasses
import json

import pandas as pd
import pytest

pytest.importorskip("torch")
pytest.importorskip("gymnasium")

from whsim.experiments import get_experiment, write_experiment
from whsim.experiments.base import no_progress
from whsim.experiments.her_bitflip import EXPERIMENT, HerBitflipConfig, run

TINY = HerBitflipConfig(
    n_bits=(3, 4),
    budget_per_bit=40,
    seeds=2,
    eval_points=3,
    eval_episodes=10,
    learning_starts=50,
    batch_size=32,
    hidden=32,
)
"""Seconds-sized: every method and table, no learning asked of it."""

TIMED = {"timing"}
"""Tables holding wall times (machine-dependent, left out of the determinism check)."""


def _tables(report) -> dict[str, pd.DataFrame]:
    return {stem: df for s in report.sections for stem, df, _ in s.tables}


@pytest.fixture(scope="module")
def tiny_report():
    return run(TINY, no_progress)


def test_registered_and_quick_config():
    assert get_experiment("her-bitflip") is EXPERIMENT
    quick = EXPERIMENT.make_config(quick=True)
    assert quick.n_bits == (5, 8) and quick.seeds == 1
    assert EXPERIMENT.make_config({"n_bits": (6, 7)}).n_bits == (6, 7)


@pytest.mark.slow
def test_tiny_run_tables_and_columns(tiny_report):
    tables = _tables(tiny_report)
    assert set(tables) == {
        "seed_vs_measured",
        "success_by_n",
        "results",
        "curves",
        "timing",
    }
    labels = ["DQN", "DQN+HER (future)", "DQN+HER (final)"]
    by_n = tables["success_by_n"]
    assert list(by_n.columns) == ["n", "budget_steps", *labels]
    assert by_n["n"].tolist() == [3, 4]
    assert by_n["budget_steps"].tolist() == [120, 160]
    results = tables["results"]
    assert len(results) == 2 * 3
    for col in (
        "final_success_mean",
        "final_success_min",
        "final_success_max",
        "reached_threshold",
        "steps_to_threshold_mean",
    ):
        assert col in results.columns
    assert results["final_success_mean"].between(0, 1).all()
    assert (results["seeds"] == 2).all()
    curves = tables["curves"]
    assert len(curves) == 2 * 3 * 2 * TINY.eval_points
    last = curves.groupby(["n", "method", "seed"])["step"].max()
    assert sorted(set(last.to_dict().values())) == [120, 160]  # last point at the budget
    seed_vs = tables["seed_vs_measured"]
    assert list(seed_vs.columns) == ["claim", "reference", "measured"]
    assert "n = 11 is not in this grid" in seed_vs["measured"].iloc[0]
    timing = tables["timing"]
    assert (timing["train_seconds"] > 0).all()
    figures = [stem for s in tiny_report.sections for stem, _, _ in s.figures]
    assert figures == ["success_vs_n", "success_curves"]
    assert "seed 000" in tiny_report.seeds_doc
    assert tiny_report.seeds["training"] == [0, 1]


@pytest.mark.slow
def test_write_experiment_files(tiny_report, tmp_path):
    out = write_experiment(tiny_report, tmp_path / "her", command=["whsim", "test"])
    for name in ("report.md", "report.html", "config.json", "run.json", "results.csv"):
        assert (out / name).is_file(), name
    assert (out / "success_curves.png").read_bytes()[:4] == b"\x89PNG"
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["n_bits"] == [3, 4] and cfg["budget_per_bit"] == 40
    meta = json.loads((out / "run.json").read_text())
    assert meta["experiment"] == "her-bitflip" and meta["status"] == "complete"
    assert "Seed 000 and the HER paper" in (out / "report.md").read_text()


@pytest.mark.slow
def test_same_config_same_tables(tiny_report):
    again = run(TINY, no_progress)
    first, second = _tables(tiny_report), _tables(again)
    for stem in set(first) - TIMED:
        pd.testing.assert_frame_equal(first[stem], second[stem], check_exact=True)
    assert tiny_report.summary == again.summary


@pytest.mark.slow
def test_her_solves_six_bits():
    cfg = HerBitflipConfig(
        n_bits=(6,), budget_per_bit=200, seeds=1, eval_points=3, final_strategy=False
    )
    report = run(cfg, no_progress)
    results = _tables(report)["results"].set_index("method")
    her = results.loc["DQN+HER (future)"]
    assert her["final_success_mean"] >= 0.9, her.to_dict()
    assert her["reached_threshold"] == "1/1"
    assert results.loc["DQN", "budget_steps"] == her["budget_steps"] == 1200


@pytest.mark.parametrize(
    "bad",
    [{"n_bits": ()}, {"n_bits": (0, 5)}, {"seeds": 0}, {"threshold": 1.5}, {"her_k": 0}],
)
def test_bad_config_is_refused(bad):
    with pytest.raises(ValueError):
        dataclasses.replace(HerBitflipConfig(), **bad)
