"""The replay buffer as chunk files beside a checkpoint: incremental, content-named, crash-safe.

:class:`~policies.learning.replay.ReplayChunkFiles` rewrites only the chunks
with slots added since the last checkpoint, never changes or deletes a file
the current or the previous checkpoint names, and reads back exactly the rows
written; :class:`~policies.learning.branching.SuperAgent` checkpoints that use
it read back into the same agent as an inline one.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from policies.learning import replay as replay_mod
from policies.learning.branching import SUPERAGENT_CONFIG, SuperAgent
from policies.learning.replay import ReplayBuffer, ReplayChunkFiles, read_replay_chunks
from whsim.atomic import atomic_write_bytes
from whsim.errors import ModelFileError


def _buffer(capacity: int = 10) -> ReplayBuffer:
    return ReplayBuffer(capacity, (3,), rng=np.random.default_rng(0), action_shape=(2,))


def _add(buf: ReplayBuffer, start: int, n: int) -> None:
    for i in range(start, start + n):
        buf.add(np.full(3, i), [i, -i], float(i), np.full(3, i + 1), i % 3 == 0, i % 5 == 0)


def _assert_rows(buf: ReplayBuffer, rows: dict) -> None:
    want = buf.state()
    for key in ReplayBuffer.ROW_ARRAYS:
        np.testing.assert_array_equal(rows[key], want[key], err_msg=key)
        assert rows[key].dtype == want[key].dtype, key


def _written(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """Names of the chunk files written from now on."""
    names: list[str] = []

    def spy(path, data):
        names.append(Path(path).name)
        return atomic_write_bytes(path, data)

    monkeypatch.setattr("whsim.atomic.atomic_write_bytes", spy)
    return names


def test_chunks_round_trip_and_rewrite_only_what_changed(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    buf, files = _buffer(), ReplayChunkFiles(tmp_path / "rep", chunk_slots=4)
    written = _written(monkeypatch)
    _add(buf, 0, 6)  # slots 0..5: chunks 0 and 1 (two rows)
    ref = files.write(buf)
    files.commit()
    assert [c[0] for c in ref["chunks"]] == [0, 1] and [c[3] for c in ref["chunks"]] == [4, 2]
    assert len(written) == 2
    _assert_rows(buf, read_replay_chunks(tmp_path / "rep", ref))
    _add(buf, 6, 1)  # slot 6: only chunk 1 changes
    ref2 = files.write(buf)
    files.commit()
    assert len(written) == 3 and written[-1].startswith("chunk00001-")
    assert ref2["chunks"][0] == ref["chunks"][0]  # chunk 0 untouched, same file
    _assert_rows(buf, read_replay_chunks(tmp_path / "rep", ref2))
    _add(buf, 7, 6)  # slots 7, 8, 9 then wraps to 0, 1, 2: every chunk changes
    ref3 = files.write(buf)
    files.commit()
    assert [c[0] for c in ref3["chunks"]] == [0, 1, 2] and len(written) == 6
    _assert_rows(buf, read_replay_chunks(tmp_path / "rep", ref3))
    ref4 = files.write(buf)  # nothing added: nothing written
    files.commit()
    assert len(written) == 6 and ref4 == ref3


def test_files_of_the_last_two_checkpoints_are_kept(tmp_path: Path) -> None:
    buf, files = _buffer(), ReplayChunkFiles(tmp_path / "rep", chunk_slots=4)
    refs = []
    for start in (0, 4, 8, 12):  # from the third round on, chunk 0 changes every time
        _add(buf, start, 4)
        refs.append(files.write(buf))
        files.commit()
    names = {p.name for p in (tmp_path / "rep").iterdir()}
    for ref in refs[-2:]:  # the previous checkpoint stays readable too
        assert {c[1] for c in ref["chunks"]} <= names
        read_replay_chunks(tmp_path / "rep", ref)
    assert refs[0]["chunks"][0][1] not in names  # named by neither: dropped


def test_a_write_never_committed_leaves_the_last_checkpoint_whole(tmp_path: Path) -> None:
    """A kill between the chunk files and the checkpoint: the old checkpoint still reads."""
    buf, files = _buffer(), ReplayChunkFiles(tmp_path / "rep", chunk_slots=4)
    _add(buf, 0, 6)
    ref = files.write(buf)
    files.commit()
    kept = buf.state()
    _add(buf, 6, 8)  # overwrites slots 6..9 and 0..3
    files.write(buf)  # ... and the checkpoint naming these is never written
    rows = read_replay_chunks(tmp_path / "rep", ref)
    for key in ReplayBuffer.ROW_ARRAYS:
        np.testing.assert_array_equal(rows[key], kept[key])
    again = ReplayChunkFiles(tmp_path / "rep", chunk_slots=4)  # a resumed process
    old = _buffer()
    old.load_state({**kept, **rows})
    again.adopt(ref, old)
    _add(old, 6, 8)
    ref2 = again.write(old)
    again.commit()
    _assert_rows(old, read_replay_chunks(tmp_path / "rep", ref2))


def test_changed_or_missing_chunk_is_refused(tmp_path: Path) -> None:
    buf, files = _buffer(), ReplayChunkFiles(tmp_path / "rep", chunk_slots=4)
    _add(buf, 0, 6)
    ref = files.write(buf)
    files.commit()
    path = tmp_path / "rep" / ref["chunks"][1][1]
    path.write_bytes(path.read_bytes()[:-3] + b"xyz")
    with pytest.raises(ValueError, match="does not match"):
        read_replay_chunks(tmp_path / "rep", ref)
    path.unlink()
    with pytest.raises(ValueError, match="cannot read"):
        read_replay_chunks(tmp_path / "rep", ref)


def test_superagent_checkpoint_with_chunks_reads_as_inline(tmp_path: Path) -> None:
    cfg = replace(SUPERAGENT_CONFIG, hidden=(8,), buffer_size=50, batch_size=4, learning_starts=5)
    agent = SuperAgent((6,), [5, 5], cfg)
    rng = np.random.default_rng(1)
    for _ in range(70):  # wraps the 50 slots
        o, n = rng.random(6).astype(np.float32), rng.random(6).astype(np.float32)
        agent.observe(o, rng.integers(0, 5, 2), float(rng.random()), n, False, False)
    files = ReplayChunkFiles(tmp_path / "checkpoint.replay", chunk_slots=16)
    atomic_write_bytes(tmp_path / "checkpoint.pt", agent.to_bytes(True, replay_files=files))
    files.commit()
    atomic_write_bytes(tmp_path / "inline.pt", agent.to_bytes(True))
    chunked = torch.load(tmp_path / "checkpoint.pt", weights_only=True)
    assert "obs" not in chunked["replay"]  # the rows live in the chunk files
    a = SuperAgent.load(tmp_path / "checkpoint.pt")
    b = SuperAgent.load(tmp_path / "inline.pt")
    for x, y in zip(a.buffer.state().values(), b.buffer.state().values(), strict=True):
        np.testing.assert_array_equal(x, y) if isinstance(x, np.ndarray) else None
    np.testing.assert_array_equal(a.buffer.sample(8).obs, b.buffer.sample(8).obs)
    (tmp_path / "checkpoint.replay" / chunked["replay"]["replay_chunks"]["chunks"][0][1]).unlink()
    with pytest.raises(ModelFileError, match="replay buffer cannot be read"):
        SuperAgent.load(tmp_path / "checkpoint.pt")


def test_empty_buffer_checkpoint(tmp_path: Path) -> None:
    agent = SuperAgent((6,), [5], replace(SUPERAGENT_CONFIG, hidden=(8,), buffer_size=20))
    files = ReplayChunkFiles(tmp_path / "checkpoint.replay")
    atomic_write_bytes(tmp_path / "checkpoint.pt", agent.to_bytes(True, replay_files=files))
    files.commit()
    assert len(SuperAgent.load(tmp_path / "checkpoint.pt").buffer) == 0
    assert replay_mod.ReplayChunkFiles  # the name the training loop imports
