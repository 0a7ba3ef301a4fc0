"""Exact resume: an interrupted and resumed training run equals an uninterrupted one.

Both trainers (``--method assign`` and the super-agent methods) are stopped at
several points (between days or episodes, in the middle of one, twice), resumed
from ``checkpoint.pt``, and compared with a run of the same seed that was never
stopped: every tensor of the final checkpoint and model is ``torch.equal``, and
``log.csv`` is the same text (but for the wall-clock ``steps_per_sec`` column).
``--resume`` without a checkpoint, with a corrupt one, or with one of another
scenario or method exits 2 with a one-line message.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from policies.learning import assign as assign_mod
from policies.learning.assign import train_assign
from whsim.errors import WhsimError
from whsim.scenario import load_scenario
from whsim.training import TrainSettings, train_superagent

torch.set_num_threads(1)  # tiny networks: threads only contend (the CLI does the same)

ASSIGN_FAST = {
    "train_horizon": 300,
    "warmup": 50,
    "buffer": 2_000,
    "target_every": 20,
    "hidden": 16,
    "batch": 32,
}
TINY = """\
schema_version: 1
name: tiny
seed: 7
horizon: 3600
days: 1
layout:
  grid: |
    E..
    ...
fleet:
  robots: {robots}
demand:
  orders_per_hour: 720
  classes:
    - {{name: A, cells: 1.0, orders: 1.0}}
dispatch:
  policy: asnas-swap
"""
SUPER_FAST = {
    "hidden": (16,),
    "learning_starts": 100,
    "target_update": 150,
    "train_freq": 2,
    "batch_size": 16,
    "buffer_size": 300,
}


# ------------------------------------------------------------------ helpers
def _assert_same_tensors(a: Any, b: Any, where: str = "") -> None:
    """``a`` and ``b`` (nested dicts / lists of tensors and plain values) are equal."""
    if isinstance(a, torch.Tensor):
        assert isinstance(b, torch.Tensor) and torch.equal(a, b), where
    elif isinstance(a, dict):
        assert isinstance(b, dict) and set(a) == set(b), (where, set(a) ^ set(b))
        for k in a:
            _assert_same_tensors(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, list | tuple):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _assert_same_tensors(x, y, f"{where}[{i}]")
    elif isinstance(a, float) and np.isnan(a):
        assert isinstance(b, float) and np.isnan(b), where
    else:
        assert a == b, (where, a, b)


WALL_CLOCK = ("steps_per_sec", "log_bytes", "out")
"""Entries that may differ: the wall clock (the log's length holds its sps digits)
and the output folder recorded in the settings."""


def _drop_wall_clock(data: Any) -> Any:
    """``data`` without its :data:`WALL_CLOCK` entries."""
    if isinstance(data, dict):
        return {k: _drop_wall_clock(v) for k, v in data.items() if k not in WALL_CLOCK}
    if isinstance(data, list):
        return [_drop_wall_clock(v) for v in data]
    return data


def _log_text(path: Path) -> str:
    """``log.csv`` as text, with the wall-clock ``steps_per_sec`` cells emptied."""
    rows = list(csv.reader(path.read_text(encoding="utf-8").splitlines()))
    col = rows[0].index("steps_per_sec")
    buf = io.StringIO()
    for row in rows:
        if len(row) > col and row is not rows[0]:
            row[col] = ""
        buf.write(",".join(row) + "\n")
    return buf.getvalue()


def _load(path: Path) -> dict:
    """A model or checkpoint file's dict; a super-agent checkpoint with its replay rows.

    The super-agent keeps its replay buffer in chunk files beside
    ``checkpoint.pt``; :meth:`~policies.learning.branching.SuperAgent.read`
    joins them back, so the rows are compared as well as the file names.
    """
    from policies.learning.branching import FORMAT, SuperAgent

    data = torch.load(path, map_location="cpu", weights_only=True)
    if data.get("format") == FORMAT and "replay_chunks" in data.get("replay", {}):
        data = SuperAgent.read(path)
        assert len(data["replay"]["obs"]) == data["replay"]["size"]
    return data


def _assert_same_run(a: Path, b: Path, files: tuple[str, ...] = ()) -> None:
    ca, cb = _load(a / "checkpoint.pt"), _load(b / "checkpoint.pt")
    _assert_same_tensors(_drop_wall_clock(ca), _drop_wall_clock(cb), "checkpoint")
    ma, mb = _load(a / "model.pt"), _load(b / "model.pt")
    _assert_same_tensors(_drop_wall_clock(ma), _drop_wall_clock(mb), "model")
    assert _log_text(a / "log.csv") == _log_text(b / "log.csv")
    for name in files:
        assert (a / name).read_text() == (b / name).read_text(), name


# ------------------------------------------------------------ --method assign
def _assign(out: Path, resume: bool = False, progress: Callable | None = None) -> dict:
    scn = load_scenario("seed-replica")
    return train_assign(
        scn,
        300,
        out,
        seed=4,
        overrides=ASSIGN_FAST,
        eval_every=150,
        eval_horizon=300,
        val_days=1,
        resume=resume,
        progress=progress,
    )


@pytest.fixture(scope="module")
def assign_reference(tmp_path_factory) -> Path:
    """The uninterrupted ``assign`` run."""
    out = tmp_path_factory.mktemp("assign") / "ref"
    _assign(out)
    return out


def _stop_after_days(days: int) -> Callable:
    seen = []

    def progress(t: int, total: int, sps: float, ret: float) -> None:
        seen.append(t)
        if len(seen) == days:  # after the day's log row, before its checkpoint
            raise KeyboardInterrupt

    return progress


@pytest.mark.slow
def test_assign_resume_between_days_is_exact(assign_reference: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    with pytest.raises(KeyboardInterrupt) as exc:
        _assign(out, progress=_stop_after_days(2))
    assert exc.value.resume_day == 2  # day 2 ran but was not checkpointed: it is redone
    _assign(out, resume=True)
    _assert_same_run(assign_reference, out, ("validation.csv",))
    days = [r["day"] for r in csv.DictReader((out / "log.csv").open())]
    assert days == [str(d) for d in range(1, len(days) + 1)]  # no day skipped or repeated


@pytest.mark.slow
def test_assign_resume_mid_day_and_twice_is_exact(
    assign_reference: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "run"
    real = assign_mod.AssignTrainer.record
    calls = {"n": 0, "stop": {5, 60}}

    def record(self, d) -> None:  # a Ctrl-C at a robot decision, inside a day
        calls["n"] += 1
        if calls["n"] in calls["stop"]:
            raise KeyboardInterrupt
        real(self, d)

    monkeypatch.setattr(assign_mod.AssignTrainer, "record", record)
    with pytest.raises(KeyboardInterrupt):  # in day 1: resumes from the day-0 checkpoint
        _assign(out)
    with pytest.raises(KeyboardInterrupt):
        _assign(out, resume=True)
    monkeypatch.setattr(assign_mod.AssignTrainer, "record", real)
    with pytest.raises(KeyboardInterrupt):
        _assign(out, resume=True, progress=_stop_after_days(1))
    _assign(out, resume=True)
    _assert_same_run(assign_reference, out, ("validation.csv",))


@pytest.mark.slow
def test_assign_resume_refuses_what_it_cannot_continue(
    assign_reference: Path, tmp_path: Path
) -> None:
    scn = load_scenario("seed-replica")
    with pytest.raises(WhsimError, match="no checkpoint to resume"):
        train_assign(scn, 10, tmp_path / "none", resume=True)
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "checkpoint.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(WhsimError, match="not a readable checkpoint"):
        train_assign(scn, 10, bad, resume=True)
    other = load_scenario("seed-replica-congested")
    with pytest.raises(WhsimError, match="trained on scenario 'seed-replica'"):
        train_assign(other, 10, assign_reference, resume=True, overrides=ASSIGN_FAST, seed=4)
    with pytest.raises(WhsimError, match="seed=4 \\(this run 5\\)"):
        train_assign(scn, 10, assign_reference, resume=True, overrides=ASSIGN_FAST, seed=5)


# -------------------------------------------------------- super-agent (m1..m5)
def _tiny(tmp: Path, robots: int = 1) -> Path:
    path = tmp / f"tiny{robots}.yaml"
    path.write_text(TINY.format(robots=robots))
    return path


def _settings(tmp: Path, name: str, method: str = "m1", **kw: Any) -> TrainSettings:
    s = TrainSettings(
        str(_tiny(tmp, 2 if method in ("m2", "m4") else 1)),
        method,
        steps=600,
        out=tmp / name,
        seed=2,
        episode_steps=50,
        eval_every=300,
        eval_days=1,
        eval_horizon=40,
        checkpoint_every=100,
        log_every=50,
        overrides=dict(SUPER_FAST),
    )
    for k, v in kw.items():
        setattr(s, k, v)
    return s


def _stop_at(step: int) -> Callable:
    def progress(t: int, total: int, sps: float, ret: float) -> None:
        if t == step:  # called every 250 steps
            raise KeyboardInterrupt

    return progress


@pytest.mark.slow
@pytest.mark.parametrize("method", ["m1", "m4"])
def test_superagent_resume_is_exact(
    tmp_path: Path, method: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    from whsim.envs.dispatch import DispatchEnv

    ref = train_superagent(_settings(tmp_path, "ref", method))
    real = DispatchEnv.step
    calls = {"n": 0}

    def step(self, action):  # a Ctrl-C inside an episode (steps 201-250)
        calls["n"] += 1
        if calls["n"] == 230:
            raise KeyboardInterrupt
        return real(self, action)

    monkeypatch.setattr(DispatchEnv, "step", step)
    with pytest.raises(KeyboardInterrupt) as exc:
        train_superagent(_settings(tmp_path, "run", method))
    assert exc.value.result.resume_step == 200  # the last episode boundary checkpointed
    monkeypatch.setattr(DispatchEnv, "step", real)
    with pytest.raises(KeyboardInterrupt) as exc:  # at an episode end: saved right there
        train_superagent(_settings(tmp_path, "run", method, resume=True), _stop_at(500))
    assert exc.value.result.resume_step == 500
    got = train_superagent(_settings(tmp_path, "run", method, resume=True))
    assert got.steps == ref.steps == 600
    _assert_same_run(ref.out, got.out, ("eval.csv",))
    _assert_same_tensors(_drop_wall_clock(got.episodes), _drop_wall_clock(ref.episodes))
    kinds = [r["kind"] for r in csv.DictReader((got.out / "log.csv").open())]
    assert kinds.count("episode") == 12 and kinds.count("eval") == 2  # none lost or doubled


def test_superagent_resume_refuses_what_it_cannot_continue(tmp_path: Path) -> None:
    with pytest.raises(WhsimError, match="no checkpoint to resume"):
        train_superagent(_settings(tmp_path, "none", resume=True))
    bad = _settings(tmp_path, "bad", resume=True)
    Path(bad.out).mkdir()
    (Path(bad.out) / "checkpoint.pt").write_bytes(b"PK\x03\x04 truncated")
    with pytest.raises(WhsimError, match="not a readable"):
        train_superagent(bad)
    s = _settings(tmp_path, "m1", steps=60, eval_days=0, eval_every=0)
    train_superagent(s)
    with pytest.raises(WhsimError, match="method 'm1'"):
        train_superagent(_settings(tmp_path, "m1", "m5", resume=True))
    with pytest.raises(WhsimError, match="seed=2 \\(this run 3\\)"):
        train_superagent(_settings(tmp_path, "m1", resume=True, seed=3))
    other = _settings(tmp_path, "m1", resume=True)
    other.scenario = "seed-replica"
    with pytest.raises(WhsimError, match="scenario 'tiny'"):
        train_superagent(other)


# -------------------------------------------------------------------- the CLI
@pytest.mark.slow
@pytest.mark.parametrize("method", ["assign", "m1"])
def test_cli_resume_errors_exit_2_in_one_line(
    tmp_path: Path, method: str, capsys: pytest.CaptureFixture
) -> None:
    from whsim.cli import main

    def run(*args: str) -> str:
        with pytest.raises(SystemExit) as exc:
            main(["train", *args, "--method", method, "--steps", "10", "--resume"])
        assert exc.value.code == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "Traceback" not in err, err
        return err

    scn = str(_tiny(tmp_path)) if method != "assign" else "seed-replica"
    assert "no checkpoint to resume" in run(scn, "--out", str(tmp_path / "none"))
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "checkpoint.pt").write_bytes(b"garbage")
    assert "not a readable" in run(scn, "--out", str(bad))
    theirs = tmp_path / "theirs"
    theirs.mkdir()
    other = "m1" if method == "assign" else "assign"
    if other == "assign":
        train_assign(load_scenario("seed-replica"), 1, theirs, overrides=ASSIGN_FAST)
    else:
        train_superagent(_settings(tmp_path, "theirs", steps=60, eval_days=0, eval_every=0))
    assert "assign" in run(scn, "--out", str(theirs))  # the other method, named


# ------------------------------------------------------------------ replay
@pytest.mark.parametrize("kind", ["uniform", "prioritized"])
def test_replay_state_round_trip_samples_the_same(kind: str) -> None:
    from policies.learning.replay import PrioritizedReplayBuffer, ReplayBuffer

    cls = PrioritizedReplayBuffer if kind == "prioritized" else ReplayBuffer

    def make() -> ReplayBuffer:
        return cls(8, (3,), rng=np.random.default_rng(1), action_shape=(2,))

    a = make()
    for i in range(11):  # wraps around: position 3 of 8
        a.add(np.full(3, i), [i, -i], float(i), np.full(3, i + 1), i % 4 == 0, False)
    if kind == "prioritized":
        a.update_priorities([1, 5], [0.5, 3.0])
    a.sample(4)
    b = make()
    b.load_state(a.state())
    for _ in range(3):
        x, y = a.sample(5), b.sample(5)
        for u, v in zip(x, y, strict=True):
            np.testing.assert_array_equal(u, v)
    a.add(np.zeros(3), [0, 0], 0.0, np.zeros(3), False, True)
    b.add(np.zeros(3), [0, 0], 0.0, np.zeros(3), False, True)
    np.testing.assert_array_equal(a.sample(6).indices, b.sample(6).indices)
    with pytest.raises(ValueError, match="capacity"):
        cls(9, (3,), rng=np.random.default_rng(0), action_shape=(2,)).load_state(a.state())
