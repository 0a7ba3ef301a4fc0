"""Plain progress lines on stderr when it is not a terminal (a pipe, a log file)."""

from __future__ import annotations

import pytest

from whsim.cli import common
from whsim.cli.common import ProgressLines
from whsim.cli.train import _TrainLines


@pytest.fixture(autouse=True)
def plain_flags(monkeypatch) -> None:
    """No --quiet or --json: an in-process CLI test before this one may have set them."""
    monkeypatch.setattr(common.OPTS, "quiet", False)
    monkeypatch.setattr(common.OPTS, "json", False)


@pytest.fixture
def clock(monkeypatch) -> list[float]:
    """A settable ``time.monotonic`` for the throttle."""
    now = [1000.0]
    monkeypatch.setattr(common.time, "monotonic", lambda: now[0])
    return now


def test_lines_only_off_a_terminal_and_without_quiet_or_json(monkeypatch, capsys) -> None:
    ProgressLines()("shown")  # capsys: stderr is not a terminal
    monkeypatch.setattr(common.OPTS, "quiet", True)
    ProgressLines()("quiet")
    monkeypatch.setattr(common.OPTS, "quiet", False)
    monkeypatch.setattr(common.OPTS, "json", True)
    ProgressLines()("json")
    monkeypatch.setattr(common.OPTS, "json", False)
    monkeypatch.setattr(type(common.err), "is_terminal", property(lambda self: True))
    ProgressLines()("terminal")
    assert capsys.readouterr() == ("", "shown\n")


def test_throttle_keeps_the_first_and_the_forced_lines(clock, capsys) -> None:
    lines = ProgressLines(every=5)
    for t, text, force in [(0, "a", False), (1, "b", False), (2, "c", True), (6, "d", False),
                           (8, "e", False), (11.5, "f", False), (13, "g", False)]:  # fmt: skip
        clock[0] = 1000.0 + t
        lines(text, force=force)
    # A forced line restarts the wait: d comes 4 s after c, f 3.5 s after e.
    assert capsys.readouterr().err.split() == ["a", "c", "e", "g"]


def test_train_lines_every_10_s_after_each_evaluation_and_at_the_end(clock, capsys) -> None:
    lines = _TrainLines("train ddqn-m1", "return", eval_every=1_000)
    for t in (250, 500, 750, 1_000, 1_250, 1_500, 2_000):
        clock[0] += 1.0
        lines(t, 2_000, 1234.4, "0.50")
    assert capsys.readouterr().err.splitlines() == [
        "train ddqn-m1: step 250/2,000 (1,234 steps/s, return 0.50)",
        "train ddqn-m1: step 1,000/2,000 (1,234 steps/s, return 0.50); evaluated at step 1,000",
        "train ddqn-m1: step 2,000/2,000 (1,234 steps/s, return 0.50); evaluated at step 2,000",
    ]
    clock[0] += 10.0
    lines(2_250, 9_000, 10.0, "-")  # ten seconds on: a line without an evaluation
    assert "step 2,250/9,000" in capsys.readouterr().err
