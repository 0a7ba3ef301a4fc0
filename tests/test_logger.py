"""Training logs: CSV columns and TensorBoard scalars."""

from __future__ import annotations

import csv

import pytest

from policies.learning import logger as logger_mod
from policies.learning.logger import LOG_FIELDS, TrainLogger


def test_csv_rows_have_the_shared_columns(tmp_path) -> None:
    path = tmp_path / "log.csv"
    with TrainLogger(path) as log:
        log.log(
            {"step": 10, "td_loss": 0.5, "mean_q": 1.25, "steps_per_sec": 900.0},
            step=10,
            kind="step",
        )
        log.log(
            {"step": 12, "episode": 0, "return": -3.0, "success": True}, step=12, kind="episode"
        )
    rows = list(csv.DictReader(path.open()))
    assert tuple(rows[0]) == LOG_FIELDS
    assert rows[0]["kind"] == "step" and rows[0]["td_loss"] == "0.5" and rows[0]["return"] == ""
    assert rows[1]["kind"] == "episode" and rows[1]["success"] == "True"


def test_missing_tensorboard_is_skipped_or_a_clear_error(tmp_path, monkeypatch) -> None:
    monkeypatch.setattr(logger_mod, "tensorboard_available", lambda: False)
    log = TrainLogger(None, tmp_path / "tb")
    assert not log.tensorboard
    log.log({"step": 1, "td_loss": 1.0}, step=1)  # no CSV, no TensorBoard: a no-op
    log.close()
    with pytest.raises(ModuleNotFoundError, match=r"pip install 'whsim\[tensorboard\]'"):
        TrainLogger(None, tmp_path / "tb", require_tensorboard=True)


@pytest.mark.slow
def test_dqn_training_writes_csv_and_tensorboard_events(tmp_path) -> None:
    pytest.importorskip("torch")
    if not logger_mod.tensorboard_available():
        pytest.skip("tensorboard is not installed (it is in the dev extra)")
    import gymnasium as gym
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from policies.learning.dqn import DQNAgent, DQNConfig

    env = gym.make("CartPole-v1")
    agent = DQNAgent(4, 2, DQNConfig(learning_starts=50, batch_size=16, seed=3))
    agent.train(
        env, 300, log_path=tmp_path / "log.csv", log_every=100, tensorboard_dir=tmp_path / "tb"
    )
    rows = list(csv.DictReader((tmp_path / "log.csv").open()))
    kinds = {r["kind"] for r in rows}
    assert kinds == {"step", "episode"}
    acc = EventAccumulator(str(tmp_path / "tb"))
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    # CartPole reports no is_success, so no success scalar.
    assert {"step/td_loss", "step/steps_per_sec", "episode/return", "episode/length"} <= tags
    assert "episode/success" not in tags
    assert [e.step for e in acc.Scalars("step/td_loss")] == [100, 200, 300]
