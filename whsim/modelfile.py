"""Model-file provenance: a JSON sidecar with the file's SHA-256, checked on load.

A model or table file ``MODEL.pt`` (or ``MODEL.npz``) may have a sidecar
``MODEL.pt.json`` next to it::

    {"format": "whsim.provenance", "version": 1, "file": "MODEL.pt",
     "sha256": "...", "bytes": 12345, "scenario": "seed-replica",
     "method": "ddqn", "versions": {"whsim": "0.1.0", "torch": "2.13.0", ...}}

Why a sidecar: torch does not check a zip archive's CRCs, so a file with
flipped bytes can load and run with other weights. The SHA-256 of the whole
file catches any change; the sidecar works for ``.npz`` tables too and needs
no change to the files' own formats.

On load (:func:`verify`):

* a sidecar whose SHA-256 does not match the file raises
  :class:`~whsim.errors.ModelFileError` (corrupt or edited file);
* a file without a sidecar (files saved before provenance) still loads, with
  one warning;
* a model trained for another scenario warns once (:func:`check_scenario`).

Warnings are :class:`ModelFileWarning` (a ``UserWarning``), each distinct
message at most once per process. They are shown as one line,
``warning: MESSAGE``, on stderr (the CLI's style) rather than Python's
``file:line: UserWarning`` form; :func:`drain_warnings` returns the messages
issued so far, for a caller that prints them itself.

Floor 0: this module imports neither ``policies`` nor ``whsim.experiments``.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import platform
import re
import sys
import tempfile
import warnings
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from whsim.errors import ModelFileError

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "ModelFileWarning",
    "Provenance",
    "check_scenario",
    "drain_warnings",
    "first_line",
    "read_npz",
    "read_torch",
    "read_torch_arrays",
    "scenario_of",
    "sha256_file",
    "sidecar_path",
    "verify",
    "warn",
    "write_sidecar",
]

FORMAT = "whsim.provenance"
FORMAT_VERSION = 1


class ModelFileWarning(UserWarning):
    """A model file that loads but deserves a word: no provenance, another scenario."""


@dataclass(frozen=True)
class Provenance:
    """What a model file's sidecar records.

    Attributes:
        sha256: Hex SHA-256 of the model file's bytes.
        scenario: Scenario it was trained on (``""``: none, e.g. the arm).
        method: Training method (``ddqn``, ``dqn``, ``tabular-q``, ...).
        versions: Package versions at save time (``whsim``, ``torch``, ...).
        extra: Any other fields of the sidecar.
    """

    sha256: str
    scenario: str = ""
    method: str = ""
    versions: dict[str, str] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)


# ------------------------------------------------------------------ warnings
_seen: set[str] = set()
_issued: list[str] = []


def warn(message: str) -> None:
    """Issue ``message`` as a :class:`ModelFileWarning`, once per process."""
    if message in _seen:
        return
    _seen.add(message)
    _issued.append(message)
    warnings.warn(ModelFileWarning(message), stacklevel=2)


def drain_warnings() -> list[str]:
    """The model-file warnings issued since the last call (oldest first)."""
    out = list(_issued)
    _issued.clear()
    return out


def _reset_warnings() -> None:
    """Forget which warnings were issued (tests)."""
    _seen.clear()
    _issued.clear()


_default_showwarning = warnings.showwarning


def _showwarning(
    message: Warning | str,
    category: type[Warning],
    filename: str,
    lineno: int,
    file: Any = None,
    line: str | None = None,
) -> None:
    # One line in the CLI's style; the module path of the warn() call is noise.
    if isinstance(category, type) and issubclass(category, ModelFileWarning):
        stream = file if file is not None else sys.stderr
        with contextlib.suppress(OSError, AttributeError):  # no usable stderr
            stream.write(f"warning: {message}\n")
        return
    _default_showwarning(message, category, filename, lineno, file, line)


if getattr(warnings.showwarning, "__module__", "") != __name__:
    warnings.showwarning = _showwarning


_ANSI = re.compile(r"\x1b\[[0-9;]*[A-Za-z]")


def first_line(exc: BaseException) -> str:
    """One line of an exception's text: the first non-empty one, without ANSI codes.

    torch's ``weights_only`` refusal runs to a dozen lines of advice; its one
    informative line (``Unsupported global: GLOBAL x.Y ...``) is kept instead.
    """
    lines = [_ANSI.sub("", ln).strip() for ln in str(exc).splitlines()]
    lines = [ln for ln in lines if ln]
    for ln in lines:
        _, found, reason = ln.partition("WeightsUnpickler error: ")
        if found:
            return reason.split(" Please use", 1)[0].strip()
    return lines[0] if lines else type(exc).__name__


# ------------------------------------------------------------------- sidecar
def sidecar_path(path: str | Path) -> Path:
    """``MODEL.pt`` -> ``MODEL.pt.json``."""
    p = Path(path)
    return p.with_name(p.name + ".json")


def sha256_file(path: str | Path) -> str:
    """Hex SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _versions() -> dict[str, str]:
    from whsim import __version__

    out = {"whsim": __version__, "python": platform.python_version()}
    for name in ("torch", "numpy"):
        mod = sys.modules.get(name)
        if mod is not None:
            out[name] = str(getattr(mod, "__version__", "?"))
    return out


def write_sidecar(path: str | Path, *, scenario: str = "", method: str = "", **extra: Any) -> Path:
    """Record ``path``'s provenance in ``path.json`` (after the file is written).

    Args:
        path: The model file, already complete on disk.
        scenario: The scenario it was trained on (``""`` if none).
        method: The training method.
        **extra: Further JSON-serialisable fields (seed, experiment, ...).

    Returns:
        The sidecar's path.
    """
    p = Path(path)
    data = {
        "format": FORMAT,
        "version": FORMAT_VERSION,
        "file": p.name,
        "sha256": sha256_file(p),
        "bytes": p.stat().st_size,
        "scenario": str(scenario or ""),
        "method": str(method or ""),
        "versions": _versions(),
        **extra,
    }
    out = sidecar_path(p)
    text = json.dumps(data, indent=2, sort_keys=True) + "\n"
    # Atomic: a reader never sees half a sidecar (it would refuse the model).
    fd, tmp = tempfile.mkstemp(dir=out.parent, prefix=f".{out.name}.")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        os.replace(tmp, out)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return out


def verify(path: str | Path) -> Provenance | None:
    """Check ``path`` against its sidecar.

    Returns:
        The recorded provenance, or ``None`` for a file without a sidecar
        (which warns once: it loads unchecked).

    Raises:
        ModelFileError: The SHA-256 does not match (corrupt or edited file),
            or the sidecar is unreadable.
    """
    p = Path(path)
    side = sidecar_path(p)
    if not side.is_file():
        warn(
            f"{p}: no provenance file {side.name}, so its integrity is unchecked; "
            "re-save the model, or record it with `python -m whsim.modelfile PATH`"
        )
        return None
    try:
        data = json.loads(side.read_text(encoding="utf-8"))
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            raise ValueError(f"format is not {FORMAT!r}")
        want = str(data["sha256"]).lower()
    except (OSError, ValueError, KeyError, UnicodeDecodeError) as exc:
        raise ModelFileError(
            f"{side}: unreadable provenance file ({first_line(exc)}); "
            f"restore it, or re-save {p.name}"
        ) from None
    got = sha256_file(p)
    if got != want:
        raise ModelFileError(
            f"{p}: SHA-256 {got[:12]}... does not match {side.name} ({want[:12]}...): "
            "the file is corrupt or was edited; restore it or retrain"
        )
    known = {"format", "version", "file", "sha256", "bytes", "scenario", "method", "versions"}
    return Provenance(
        sha256=want,
        scenario=str(data.get("scenario") or ""),
        method=str(data.get("method") or ""),
        versions={str(k): str(v) for k, v in dict(data.get("versions") or {}).items()},
        extra={k: v for k, v in data.items() if k not in known},
    )


def check_scenario(
    path: str | Path, trained_on: str | None, running_on: str | None, what: str = "model"
) -> bool:
    """Warn once if a model trained on ``trained_on`` runs on another scenario.

    Returns:
        True if it warned (or had warned before for the same pair).
    """
    if not trained_on or not running_on or trained_on == running_on:
        return False
    warn(f"{path}: {what} trained on scenario {trained_on!r}, running on {running_on!r}")
    return True


def scenario_of(meta: Any) -> str:
    """The scenario a model's own schema names (``scenario`` or ``training.scenario``)."""
    if not isinstance(meta, dict):
        return ""
    training = meta.get("training")
    nested = training.get("scenario") if isinstance(training, dict) else None
    return str(meta.get("scenario") or nested or "")


# ------------------------------------------------------------------- reading
def read_torch(path: str | Path) -> tuple[Any, Provenance | None]:
    """Verify ``path``, then ``torch.load(weights_only=True)`` it on the CPU.

    Returns:
        ``(data, provenance)``.

    Raises:
        ModelFileError: Corrupt (SHA mismatch), or not a torch file: one line,
            ``PATH: not a readable whsim model file (torch: <first line>)``.
    """
    import torch

    p = Path(path)
    # torch >= 1.6 always writes a zip archive; anything else (a text file, a
    # legacy pickle) is refused before any provenance warning about it.
    if not zipfile.is_zipfile(p):
        raise ModelFileError(f"{p}: not a readable torch model file (not a zip archive)")
    prov = verify(p)
    try:
        data = torch.load(p, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types, with many lines, on bad input
        raise ModelFileError(
            f"{p}: not a readable whsim model file (torch: {first_line(exc)})"
        ) from None
    return data, prov


def read_torch_arrays(path: str | Path) -> tuple[Any, Provenance | None]:
    """:func:`read_torch`, with every tensor as a numpy array, and without torch
    when the file holds only plain data and CPU tensors.

    A torch model file is a zip archive of a pickle and raw storages. For a
    file of builtins, dicts and dense tensors (what ``torch.save`` writes for
    a ddqn model) :func:`_load_plain` reads it with a restricted unpickler
    that admits only those classes (as ``weights_only=True`` does), so that a
    dispatcher running a trained model needs neither torch's 1.5-4 s import
    nor torch installed (the core installs without it). Anything else in the
    pickle falls back to :func:`read_torch` (torch raises the one-line error).

    Raises:
        ModelFileError: As :func:`read_torch`; and when torch is needed but
            not installed.
    """
    p = Path(path)
    if not zipfile.is_zipfile(p):
        raise ModelFileError(f"{p}: not a readable torch model file (not a zip archive)")
    prov = verify(p)
    try:
        return _load_plain(p), prov
    except _NotPlain as exc:
        try:
            import torch  # noqa: F401 - only to say plainly that it is missing
        except ImportError:
            raise ModelFileError(
                f"{p}: reading this file needs PyTorch ({exc}); install the learn "
                "extra: pip install 'whsim[learn]'"
            ) from None
    data, _ = read_torch(p)
    return _tensors_to_numpy(data), prov


class _NotPlain(Exception):
    """The archive holds something :func:`_load_plain` does not read."""


# torch.save's storage classes (by name in the pickle) and their numpy types.
_STORAGE_DTYPES = {
    "FloatStorage": "f4",
    "DoubleStorage": "f8",
    "HalfStorage": "f2",
    "LongStorage": "i8",
    "IntStorage": "i4",
    "ShortStorage": "i2",
    "CharStorage": "i1",
    "ByteStorage": "u1",
    "BoolStorage": "?",
}


@dataclass(frozen=True)
class _StorageType:
    dtype: str


def _rebuild_tensor(storage, offset, size, stride, requires_grad, hooks, metadata=None):
    """``torch._utils._rebuild_tensor_v2`` for a dense tensor: a numpy copy."""
    import numpy as np

    if hooks or metadata:
        raise _NotPlain("tensor hooks or metadata")
    itemsize = storage.dtype.itemsize
    view = np.lib.stride_tricks.as_strided(
        storage[offset:], shape=tuple(size), strides=tuple(s * itemsize for s in stride)
    )
    return np.array(view)


def _load_plain(path: Path) -> Any:
    """Unpickle a torch zip archive into builtins and numpy arrays, or raise _NotPlain."""
    import collections
    import pickle

    import numpy as np

    with zipfile.ZipFile(path) as zf:
        names = zf.namelist()
        pkl = [n for n in names if n.endswith("/data.pkl")]
        if len(pkl) != 1:
            raise _NotPlain("no single data.pkl")
        prefix = pkl[0][: -len("data.pkl")]
        order = prefix + "byteorder"
        if order in names and zf.read(order).strip() not in (b"little", b""):
            raise _NotPlain("big-endian storages")
        storages: dict[str, np.ndarray] = {}

        class Plain(pickle.Unpickler):
            def find_class(self, module: str, name: str) -> Any:
                if (module, name) == ("torch._utils", "_rebuild_tensor_v2"):
                    return _rebuild_tensor
                if module == "torch" and name in _STORAGE_DTYPES:
                    return _StorageType(_STORAGE_DTYPES[name])
                if (module, name) == ("collections", "OrderedDict"):
                    return collections.OrderedDict
                raise _NotPlain(f"{module}.{name}")

            def persistent_load(self, pid: Any) -> Any:
                if not (isinstance(pid, tuple) and len(pid) == 5 and pid[0] == "storage"):
                    raise _NotPlain(f"persistent id {pid!r}")
                _, kind, key, location, _numel = pid
                if not isinstance(kind, _StorageType) or not str(location).startswith("cpu"):
                    raise _NotPlain(f"storage {kind!r} on {location!r}")
                if key not in storages:
                    raw = zf.read(f"{prefix}data/{key}")
                    storages[key] = np.frombuffer(raw, dtype=np.dtype(kind.dtype).newbyteorder("<"))
                return storages[key]

        try:
            return Plain(zf.open(pkl[0])).load()
        except _NotPlain:
            raise
        except Exception as exc:  # a corrupt pickle: let torch say what it is
            raise _NotPlain(first_line(exc)) from None


def _tensors_to_numpy(data: Any) -> Any:
    """``data`` with every torch tensor replaced by a numpy copy."""
    if isinstance(data, dict):
        return {k: _tensors_to_numpy(v) for k, v in data.items()}
    if isinstance(data, (list, tuple)):
        return type(data)(_tensors_to_numpy(v) for v in data)
    if hasattr(data, "detach") and hasattr(data, "numpy"):
        return data.detach().cpu().numpy()
    return data


def read_npz(path: str | Path) -> tuple[dict[str, Any], Provenance | None]:
    """Verify ``path``, then read every array of the ``.npz`` (no pickles).

    Raises:
        ModelFileError: Corrupt (SHA mismatch), or not a readable ``.npz``.
    """
    import numpy as np

    p = Path(path)
    if not zipfile.is_zipfile(p):
        raise ModelFileError(f"{p}: not a readable .npz table file (not a zip archive)")
    prov = verify(p)
    try:
        with np.load(p, allow_pickle=False) as npz:
            data = {k: npz[k] for k in npz.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, AttributeError) as exc:
        raise ModelFileError(
            f"{p}: not a readable .npz table file (numpy: {first_line(exc)})"
        ) from None
    return data, prov


def _main(argv: list[str] | None = None) -> int:
    """``python -m whsim.modelfile PATH [--scenario S] [--method M]``: write a sidecar."""
    import argparse

    ap = argparse.ArgumentParser(prog="python -m whsim.modelfile", description=_main.__doc__)
    ap.add_argument("paths", nargs="+", type=Path)
    ap.add_argument("--scenario", default="")
    ap.add_argument("--method", default="")
    args = ap.parse_args(argv)
    for p in args.paths:
        if not p.is_file():
            print(f"error: {p}: no such file", file=sys.stderr)
            return 2
        if args.method and args.method in ("dqn", "ddqn", "reinforce", "superagent"):
            import torch  # noqa: F401  (records its version)
        print(write_sidecar(p, scenario=args.scenario, method=args.method))
    return 0


if __name__ == "__main__":
    sys.exit(_main())
