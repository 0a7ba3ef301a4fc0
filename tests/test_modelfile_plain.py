"""Reading a torch model file without torch (``whsim.modelfile.read_torch_arrays``)."""

from __future__ import annotations

import subprocess
import sys
import zipfile

import numpy as np
import pytest

from whsim import modelfile
from whsim.errors import ModelFileError

torch = pytest.importorskip("torch")

SHIPPED = [
    "policies/dispatch/models/ddqn-seed-replica.pt",
    "policies/dispatch/models/ddqn-seed-replica-congested.pt",
]


def _same(a, b) -> None:
    """``a`` (numpy arrays) equals ``b`` (torch tensors), recursively, dtypes included."""
    if isinstance(b, dict):
        assert isinstance(a, dict) and a.keys() == b.keys()
        for k in b:
            _same(a[k], b[k])
    elif isinstance(b, (list, tuple)):
        assert type(a) is type(b) and len(a) == len(b)
        for x, y in zip(a, b, strict=True):
            _same(x, y)
    elif isinstance(b, torch.Tensor):
        want = b.numpy()
        assert isinstance(a, np.ndarray) and a.dtype == want.dtype and np.array_equal(a, want)
    else:
        assert a == b and type(a) is type(b)


@pytest.mark.parametrize("path", SHIPPED)
def test_the_shipped_models_read_as_torch_reads_them(path):
    got, prov = modelfile.read_torch_arrays(path)
    _same(got, torch.load(path, map_location="cpu", weights_only=True))
    assert prov is not None  # the sidecar was checked


def test_a_shipped_model_loads_without_importing_torch():
    code = (
        "import sys\n"
        "from policies.dispatch.ddqn import QModel, default_model_path\n"
        "m = QModel.load(default_model_path('seed-replica'))\n"
        "assert len(m.weights) == 6\n"
        "assert 'torch' not in sys.modules, 'torch was imported'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_every_dtype_and_strided_tensors_read_exactly(tmp_path):
    data = {
        "f4": torch.arange(12, dtype=torch.float32).reshape(3, 4).t(),  # non-contiguous
        "f8": torch.tensor([1.5, -2.25], dtype=torch.float64),
        "i8": torch.tensor([[1, 2], [3, 4]], dtype=torch.int64)[1:],  # storage offset
        "i4": torch.tensor([7], dtype=torch.int32),
        "b": torch.tensor([True, False]),
        "u1": torch.tensor([255], dtype=torch.uint8),
        "shared": [torch.ones(3)] * 2,
        "meta": {"name": "x", "n": 3, "ok": True, "none": None, "t": (1, 2.0)},
    }
    path = tmp_path / "m.pt"
    torch.save(data, path)
    got, _ = modelfile.read_torch_arrays(path)
    _same(got, torch.load(path, weights_only=True))


def test_other_contents_fall_back_to_torch(tmp_path):
    path = tmp_path / "m.pt"
    torch.save({"size": torch.Size([2, 3]), "w": torch.ones(2)}, path)  # torch.Size: not plain
    got, _ = modelfile.read_torch_arrays(path)
    assert tuple(got["size"]) == (2, 3) and np.array_equal(got["w"], np.ones(2, np.float32))


def test_a_damaged_archive_is_a_clear_error(tmp_path):
    path = tmp_path / "m.pt"
    torch.save({"w": torch.ones(2)}, path)
    with zipfile.ZipFile(path) as zf:
        entries = {n: zf.read(n) for n in zf.namelist()}
    pkl = next(n for n in entries if n.endswith("data.pkl"))
    entries[pkl] = entries[pkl][:10]  # a truncated pickle
    with zipfile.ZipFile(path, "w") as zf:
        for n, b in entries.items():
            zf.writestr(n, b)
    with pytest.raises(ModelFileError, match=r"m\.pt"):
        modelfile.read_torch_arrays(path)
    (tmp_path / "t.pt").write_text("not a zip")
    with pytest.raises(ModelFileError, match="not a zip archive"):
        modelfile.read_torch_arrays(tmp_path / "t.pt")
