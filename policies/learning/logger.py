"""Training logs: one CSV file, and TensorBoard scalars when TensorBoard is installed.

Every learner writes the same columns (:data:`LOG_FIELDS`): steps per second,
TD loss, mean Q, episode return and success, epsilon. A row is ``kind=step``
(every ``log_every`` env steps) or ``kind=episode`` (each finished episode);
columns a row does not have stay empty. With ``tensorboard_dir`` the numeric
fields also go to ``torch.utils.tensorboard`` as ``<kind>/<field>`` scalars
against the global env step, so ``tensorboard --logdir DIR`` plots them.
"""

from __future__ import annotations

import csv
import importlib.util
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any

from whsim.errors import ModelFileError

__all__ = ["LOG_FIELDS", "AppendLog", "TrainLogger", "tensorboard_available"]

LOG_FIELDS = (
    "kind",
    "step",
    "episode",
    "return",
    "length",
    "success",
    "td_loss",
    "mean_q",
    "epsilon",
    "steps_per_sec",
)
"""The columns of every training log CSV."""


def tensorboard_available() -> bool:
    """Whether ``torch.utils.tensorboard`` can write (the ``tensorboard`` package is there)."""
    return importlib.util.find_spec("tensorboard") is not None


class TrainLogger:
    """Write training rows to a CSV file and, optionally, to TensorBoard.

    Use as a context manager, or call :meth:`close`.

    Args:
        csv_path: The CSV file (its folder must exist); None for no CSV.
        fields: The CSV columns (default :data:`LOG_FIELDS`; REINFORCE logs
            one row per epoch with its own columns).
        tensorboard_dir: A TensorBoard log folder; None for none.
        require_tensorboard: With ``tensorboard_dir`` set but TensorBoard
            missing, raise (True) or skip TensorBoard silently (False: "when
            installed").

    Raises:
        ModuleNotFoundError: ``require_tensorboard`` and TensorBoard is missing;
            the message says how to install it.
    """

    def __init__(
        self,
        csv_path: str | Path | None = None,
        tensorboard_dir: str | Path | None = None,
        *,
        fields: Sequence[str] = LOG_FIELDS,
        require_tensorboard: bool = False,
    ) -> None:
        self.fields = tuple(fields)
        self._file = None
        self._csv = None
        self._tb = None
        if csv_path is not None:
            self._file = Path(csv_path).open("w", newline="")  # noqa: SIM115 - closed in close()
            self._csv = csv.DictWriter(self._file, fieldnames=self.fields, extrasaction="ignore")
            self._csv.writeheader()
        if tensorboard_dir is not None:
            if tensorboard_available():
                from torch.utils.tensorboard import SummaryWriter

                self._tb = SummaryWriter(log_dir=str(tensorboard_dir))
            elif require_tensorboard:
                raise ModuleNotFoundError(
                    "TensorBoard logging needs the 'tensorboard' package: "
                    "pip install 'whsim[tensorboard]'"
                )

    @property
    def tensorboard(self) -> bool:
        """Whether rows also go to TensorBoard."""
        return self._tb is not None

    def log(self, row: Mapping[str, Any], *, step: int, kind: str = "") -> None:
        """Write one row.

        Args:
            row: Field values (missing fields and None stay empty in the CSV).
            step: The global env step (TensorBoard's x axis).
            kind: ``"step"`` or ``"episode"`` (the ``kind`` column and the
                TensorBoard tag prefix); empty for none.
        """
        if self._csv is not None:
            data = {k: ("" if v is None else v) for k, v in row.items()}
            if kind:
                data["kind"] = kind
            self._csv.writerow(data)
        if self._tb is not None:
            prefix = f"{kind}/" if kind else ""
            for key, value in row.items():
                if key in ("step", "kind") or value is None or isinstance(value, str):
                    continue
                v = float(value)
                if math.isfinite(v):
                    self._tb.add_scalar(f"{prefix}{key}", v, int(step))

    def flush(self) -> None:
        """Push buffered rows to disk."""
        if self._file is not None:
            self._file.flush()
        if self._tb is not None:
            self._tb.flush()

    def close(self) -> None:
        """Flush and close the CSV file and the TensorBoard writer."""
        if self._file is not None:
            self._file.close()
            self._file = None
            self._csv = None
        if self._tb is not None:
            self._tb.close()
            self._tb = None

    def __enter__(self) -> TrainLogger:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


class AppendLog:
    """A training log CSV that a resumed run continues instead of rewriting.

    Rows are written as :class:`TrainLogger` writes
    them (``csv.DictWriter``, unknown keys ignored, None empty). A new log
    writes the header; a resumed one (``resume_at`` set) first cuts the file
    back to ``resume_at`` bytes, the length its checkpoint recorded, so the
    rows before it stay untouched and rows of redone work are not doubled.

    Args:
        path: The CSV file (its folder must exist).
        fields: The columns.
        resume_at: Byte length to continue from, or None for a new log.

    Raises:
        ModelFileError: ``resume_at`` is set but the file is missing or shorter.
    """

    def __init__(self, path: Path, fields: Sequence[str], resume_at: int | None = None) -> None:
        self.path = Path(path)
        self.fields = tuple(fields)
        if resume_at is None:
            self._file = self.path.open("w", newline="", encoding="utf-8")
            self._csv = csv.DictWriter(self._file, fieldnames=self.fields, extrasaction="ignore")
            self._csv.writeheader()
        else:
            size = self.path.stat().st_size if self.path.is_file() else -1
            if size < int(resume_at):
                have = "missing" if size < 0 else f"{size} bytes"
                raise ModelFileError(
                    f"{self.path}: the checkpoint continues a log of {resume_at} bytes, but "
                    f"the file is {have}; restore it or train without --resume"
                )
            with self.path.open("r+b") as fh:
                fh.truncate(int(resume_at))
            self._file = self.path.open("a", newline="", encoding="utf-8")
            self._csv = csv.DictWriter(self._file, fieldnames=self.fields, extrasaction="ignore")
        self._file.flush()

    def log(self, row: Mapping[str, Any], kind: str = "") -> None:
        """Write one row (``kind`` fills a ``kind`` column when there is one)."""
        data = {k: ("" if v is None else v) for k, v in row.items()}
        if kind:
            data["kind"] = kind
        self._csv.writerow(data)

    def tell(self) -> int:
        """The file's length in bytes once every row so far is on disk."""
        self._file.flush()
        return os.fstat(self._file.fileno()).st_size

    def close(self) -> None:
        """Flush and close the file (idempotent)."""
        if not self._file.closed:
            self._file.close()
