"""Model-file provenance (issue 13, item 6): SHA-256 sidecars, one-line errors and warnings."""

from __future__ import annotations

import json
import random
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from whsim import modelfile
from whsim.errors import ModelFileError

torch = pytest.importorskip("torch")

ROOT = Path(__file__).resolve().parents[1]
DDQN = ROOT / "policies/dispatch/models/ddqn-seed-replica.pt"
SHIPPED = [
    DDQN,
    ROOT / "policies/dispatch/models/ddqn-seed-replica-congested.pt",
    ROOT / "policies/navigation/models/dqn-aisles.pt",
    ROOT / "policies/navigation/models/sensor-q-aisles.npz",
    ROOT / "whsim/data/arm/arm_p4_dqn.pt",
]


@pytest.fixture(autouse=True)
def _fresh_warnings():
    modelfile._reset_warnings()
    yield
    modelfile._reset_warnings()


def _flip(src: Path, dst: Path, n: int = 200) -> None:
    """Copy ``src`` with ``n`` bytes flipped in its second half (the tensors), sidecar too."""
    data = bytearray(src.read_bytes())
    rng = random.Random(0)
    for i in rng.sample(range(len(data) // 2, len(data) - 2000), n):
        data[i] ^= 0xFF
    dst.write_bytes(bytes(data))
    shutil.copy(modelfile.sidecar_path(src), modelfile.sidecar_path(dst))


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "whsim.cli", *args],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=300,
    )


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.name)
def test_shipped_models_have_matching_sidecars(path: Path) -> None:
    side = json.loads(modelfile.sidecar_path(path).read_text())
    assert side["format"] == modelfile.FORMAT
    assert side["sha256"] == modelfile.sha256_file(path)
    assert side["method"] and "whsim" in side["versions"]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no "no provenance" warning
        prov = modelfile.verify(path)
    assert prov is not None and prov.sha256 == side["sha256"]


def test_shipped_ddqn_sidecars_name_their_scenario() -> None:
    for scenario in ("seed-replica", "seed-replica-congested"):
        path = ROOT / f"policies/dispatch/models/ddqn-{scenario}.pt"
        assert modelfile.verify(path).scenario == scenario


def test_flipped_bytes_are_refused_in_one_line(tmp_path: Path) -> None:
    from policies.dispatch.ddqn import QModel

    bad = tmp_path / "flip.pt"
    _flip(DDQN, bad)
    with pytest.raises(ModelFileError, match=r"SHA-256 .* does not match flip\.pt\.json") as info:
        QModel.load(bad)
    assert "\n" not in str(info.value)


def test_flipped_navigator_table_is_refused(tmp_path: Path) -> None:
    from policies.learning.tabular import QLearner

    src = ROOT / "policies/navigation/models/sensor-q-aisles.npz"
    bad = tmp_path / "t.npz"
    _flip(src, bad, n=20)
    with pytest.raises(ModelFileError, match="corrupt or was edited"):
        QLearner.load(bad)


@pytest.mark.slow
def test_flipped_bytes_exit_2_with_one_error_line(tmp_path: Path) -> None:
    bad = tmp_path / "flip.pt"
    _flip(DDQN, bad)
    r = _cli("run", "seed-replica", "--policy", f"ddqn:model={bad}", "--horizon", "50",
             "--out", str(tmp_path / "out"))  # fmt: skip
    assert r.returncode == 2
    errors = [ln for ln in r.stderr.splitlines() if ln.startswith("error:")]
    assert len(errors) == 1 and "does not match" in errors[0]
    assert "Traceback" not in r.stderr


def test_crafted_pickle_gets_one_line_torch_summary(tmp_path: Path) -> None:
    from policies.dispatch.ddqn import QModel

    crafted = tmp_path / "crafted.pt"
    # A zip archive that names a global weights_only refuses (torch's text is 8 lines).
    torch.save({"format": "whsim.assign", "x": np.random.default_rng(0)}, crafted)
    with pytest.raises(ModelFileError) as info:
        QModel.load(crafted)
    msg = str(info.value)
    assert msg.startswith(f"{crafted}: not a readable whsim model file (torch: ")
    assert "\n" not in msg and "\x1b" not in msg


@pytest.mark.slow
def test_crafted_file_cli_prints_one_error_line(tmp_path: Path) -> None:
    crafted = tmp_path / "crafted.pt"
    torch.save({"format": "whsim.assign", "x": np.random.default_rng(0)}, crafted)
    r = _cli("run", "seed-replica", "--policy", f"ddqn:model={crafted}", "--horizon", "50",
             "--out", str(tmp_path / "out"))  # fmt: skip
    assert r.returncode == 2
    assert len([ln for ln in r.stderr.splitlines() if ln.startswith("error:")]) == 1


@pytest.mark.parametrize("content", [b"root:x:0:0:root:/root:/bin/bash\n", b"", b"PK\x03\x04junk"])
def test_not_a_model_file(tmp_path: Path, content: bytes) -> None:
    from policies.learning.dqn import DQNAgent

    path = tmp_path / "passwd"
    path.write_bytes(content)
    with pytest.raises(ModelFileError, match=r"not a readable (torch|whsim) model file \(") as info:
        DQNAgent.load(path)
    assert "\n" not in str(info.value)


def test_pick_station_model_not_a_model_is_one_clear_line(tmp_path: Path) -> None:
    from whsim.pickstation import build_table

    text = tmp_path / "passwd"
    text.write_text("root:x:0:0:root:/root:/bin/bash\n")
    with pytest.raises(ModelFileError) as info:
        build_table(text, 5)
    msg = str(info.value)
    want = "not a readable torch model file (not a zip archive)"
    assert msg == f"pick_station.model: {text}: {want}"


@pytest.mark.slow
def test_other_scenario_warns_once_in_cli_style(tmp_path: Path) -> None:
    other = ROOT / "policies/dispatch/models/ddqn-seed-replica-congested.pt"
    r = _cli("run", "seed-replica", "--policy", f"ddqn:model={other}", "--horizon", "50",
             "--days", "2", "--out", str(tmp_path / "out"))  # fmt: skip
    assert r.returncode == 0, r.stderr
    warns = [ln for ln in r.stderr.splitlines() if "warning" in ln.lower()]
    assert warns == [
        f"warning: {other}: ddqn model trained on scenario 'seed-replica-congested', "
        "running on 'seed-replica'"
    ]


def test_other_scenario_warning_is_one_model_file_warning(tmp_path: Path) -> None:
    from policies.base import PolicyContext
    from policies.dispatch.ddqn import AssignConfig, QModel
    from whsim.layout import Layout
    from whsim.world import World

    cfg = AssignConfig(k_orders=3, n_park=2, hidden=8)
    model = QModel(QModel.init(cfg, np.random.default_rng(0)), cfg, {"scenario": "aisles"})
    path = model.save(tmp_path / "m.pt")
    assert modelfile.verify(path).scenario == "aisles"
    layout = Layout.from_ascii("##E##\n.....\n.....\n")
    world = World(layout, [layout.cell_at(0, 2), layout.cell_at(1, 0)])
    ctx = PolicyContext(idle_return=False, horizon=100, day=1, scenario_name="seed-replica")
    from policies.base import make_dispatcher

    d = make_dispatcher(f"ddqn:model={path}")
    with pytest.warns(modelfile.ModelFileWarning) as rec:
        for _day in range(3):  # a dispatcher resets every day: still one warning
            d.reset(world.view, np.random.default_rng(0), ctx)
    assert [str(w.message) for w in rec] == [
        f"{path}: ddqn model trained on scenario 'aisles', running on 'seed-replica'"
    ]


def test_old_file_without_sidecar_loads_with_one_warning(tmp_path: Path) -> None:
    from policies.dispatch.ddqn import QModel

    old = tmp_path / "old.pt"
    shutil.copy(DDQN, old)  # no sidecar: a file saved before provenance
    with pytest.warns(modelfile.ModelFileWarning, match="no provenance file old.pt.json") as rec:
        model = QModel.load(old)
        QModel.load(old)
    assert len(rec) == 1
    assert model.meta["scenario"] == "seed-replica"


@pytest.mark.slow
def test_old_file_cli_prints_one_warning(tmp_path: Path) -> None:
    old = tmp_path / "old.pt"
    shutil.copy(DDQN, old)
    r = _cli("run", "seed-replica", "--policy", f"ddqn:model={old}", "--horizon", "50",
             "--out", str(tmp_path / "out"))  # fmt: skip
    assert r.returncode == 0, r.stderr
    warns = [ln for ln in r.stderr.splitlines() if "warning" in ln.lower()]
    assert len(warns) == 1 and warns[0].startswith(f"warning: {old}: no provenance file")


def test_save_writes_sidecar_and_load_verifies(tmp_path: Path) -> None:
    from policies.learning.dqn import DQNAgent

    agent = DQNAgent(4, 2)
    path = tmp_path / "a.pt"
    agent.save(path, obs_schema={"scenario": "aisles"})
    side = json.loads(modelfile.sidecar_path(path).read_text())
    assert side["scenario"] == "aisles" and side["method"] == "dqn"
    assert side["versions"]["torch"] == torch.__version__
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        DQNAgent.load(path)
    path.write_bytes(path.read_bytes() + b"\0")  # edited after saving
    with pytest.raises(ModelFileError, match="corrupt or was edited"):
        DQNAgent.load(path)


def test_tabular_and_reinforce_save_sidecars(tmp_path: Path) -> None:
    from policies.learning.reinforce import ReinforceAgent
    from policies.learning.tabular import DenseQTable, QLearner

    learner = QLearner(DenseQTable(3, 2))
    p = learner.save(tmp_path / "q", schema={"training": {"scenario": "aisles"}})
    assert modelfile.verify(p).scenario == "aisles"
    assert modelfile.verify(p).method == "tabular-q"
    QLearner.load(p)
    agent = ReinforceAgent(3, 2)
    p = agent.save(tmp_path / "r.pt", scenario="arm")
    assert modelfile.verify(p).method == "reinforce"
    ReinforceAgent.load(p)


def test_unreadable_sidecar_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "m.pt"
    shutil.copy(DDQN, path)
    modelfile.sidecar_path(path).write_text("{not json")
    with pytest.raises(ModelFileError, match="unreadable provenance file"):
        modelfile.verify(path)


def test_first_line_of_multiline_torch_text() -> None:
    exc = RuntimeError("Weights only load failed. \x1b[1mbold\x1b[0m.\n\t(1) advice\n")
    assert modelfile.first_line(exc) == "Weights only load failed. bold."
    exc = RuntimeError("x\n\tWeightsUnpickler error: Unsupported global: GLOBAL a.B was "
                       "not allowed. Please use add_safe_globals")  # fmt: skip
    assert modelfile.first_line(exc) == "Unsupported global: GLOBAL a.B was not allowed."


def test_modelfile_is_floor_zero() -> None:
    code = (
        "import sys, whsim.modelfile; "
        "bad = [m for m in sys.modules if m.startswith(('policies', 'whsim.experiments'))]; "
        "print(bad); sys.exit(bool(bad))"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stdout + r.stderr


@pytest.mark.slow
def test_stamp_an_old_file_from_the_command_line(tmp_path: Path) -> None:
    old = tmp_path / "old.pt"
    shutil.copy(DDQN, old)
    r = subprocess.run(
        [sys.executable, "-m", "whsim.modelfile", str(old), "--scenario", "seed-replica",
         "--method", "ddqn"],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    prov = modelfile.verify(old)
    assert (prov.scenario, prov.method, prov.extra) == ("seed-replica", "ddqn", {})


@pytest.mark.slow
def test_shipped_model_on_another_scenario_warns_once_without_internal_paths(
    tmp_path: Path,
) -> None:
    r = _cli("run", "aisles", "--policy", "ddqn", "--horizon", "50", "--days", "2",
             "--out", str(tmp_path / "out"))  # fmt: skip
    assert r.returncode == 0, r.stderr
    warns = [ln for ln in r.stderr.splitlines() if "warning" in ln.lower()]
    assert warns == [
        "warning: ddqn has no model trained on 'aisles'; it runs the shipped "
        "ddqn-seed-replica.pt, trained on 'seed-replica' (train one with "
        "`whsim train aisles --method assign`, then pass --model)"
    ]
    assert "UserWarning" not in r.stderr and "policies/dispatch" not in r.stderr
