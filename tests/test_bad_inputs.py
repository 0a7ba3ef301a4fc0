"""Bad scenarios: a corpus of mistakes, the size limits, and fuzzing for tracebacks.

Every input a user can hand ``whsim validate`` either loads or is refused with
a :class:`ScenarioError` (exit 2, ``file:line: field: message``): never a
traceback, never a hang, never gigabytes of memory.

* ``tests/data/bad/NAME.yaml`` is one mistake (its first line says which) and
  ``NAME.expected`` the message line it must produce (or its start), checked through
  :func:`load_scenario` and through the CLI in a subprocess.
* Inputs too large to ship (a file over the size limit, a grid or map over
  the cell limit) are written on the fly.
* Hypothesis feeds random bytes, random YAML token soup and random
  mutations of a valid scenario to a worker subprocess that runs each case
  under a time budget and an address-space limit (``RLIMIT_AS``), and counts
  the inputs tried and refused cleanly.
"""

from __future__ import annotations

import base64
import json
import os
import resource
import select
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

BAD = Path(__file__).parent / "data" / "bad"
CASES = sorted(p.stem for p in BAD.glob("*.yaml"))
ROOT = Path(__file__).resolve().parents[1]

CASE_SECONDS = 10.0
"""Time budget of one fuzz case in the worker (a slow shared CI machine)."""
WORKER_MEMORY = 1 << 30
"""Address space a fuzz worker may add to what it holds after its imports."""

VALID = """\
name: fuzz
layout:
  grid: |
    ##E##
    .....
    .....
fleet:
  robots: 2
demand:
  orders_per_hour: 10
  classes:
    - {name: A, cells: 2, orders: 0.6}
    - {name: B, cells: 0.5, orders: 0.4}
"""


def expected(name: str) -> str:
    return (BAD / f"{name}.expected").read_text().strip()


def produced(name: str, lines: list[str]) -> bool:
    """Whether one of ``lines`` starts with the expected message of ``name``.

    A prefix, so that a message ending in a list of shipped maps or policies
    stays right when one is added.
    """
    return any(line.startswith(expected(name)) for line in lines)


# ------------------------------------------------------------------- corpus
def test_corpus_is_large_and_complete() -> None:
    assert len(CASES) >= 60
    assert sorted(p.stem for p in BAD.glob("*.expected")) == CASES
    notes = [(BAD / f"{name}.yaml").read_text().splitlines()[0] for name in CASES]
    assert all(note.startswith("# ") for note in notes)
    assert len(set(notes)) == len(notes), "each file is a different mistake"


@pytest.mark.slow
@pytest.mark.parametrize("name", CASES)
def test_corpus_message(name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    from whsim.errors import ScenarioError
    from whsim.scenario import load_scenario

    monkeypatch.chdir(BAD)
    with pytest.raises(ScenarioError) as info:
        load_scenario(f"{name}.yaml")
    assert produced(name, info.value.problems), info.value.problems
    for line in info.value.problems:
        assert line.startswith(f"{name}.yaml"), line


def whsim_validate(*files: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "COLUMNS": "120"}
    return subprocess.run(
        [sys.executable, "-m", "whsim.cli", "validate", *files],
        cwd=cwd,
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )


@pytest.mark.slow
def test_corpus_through_the_cli() -> None:
    # One process for the whole corpus: validate reports every file's problems.
    proc = whsim_validate(*(f"{name}.yaml" for name in CASES), cwd=BAD)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.splitlines()
    missing = [name for name in CASES if not produced(name, lines)]
    assert not missing


@pytest.mark.slow
@pytest.mark.parametrize("name", ["robots-billion", "yaml-billion-laughs", "grid-walled-entrance"])
def test_one_file_through_the_cli(name: str) -> None:
    proc = whsim_validate(f"{name}.yaml", cwd=BAD)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert produced(name, proc.stderr.splitlines())


# ------------------------------------------------------------ large inputs
def _grid_scenario(rows: int, cols: int) -> str:
    grid = "".join("    " + ("E" if r == 0 else ".") + "." * (cols - 1) + "\n" for r in range(rows))
    return VALID.replace("    ##E##\n    .....\n    .....\n", grid)


def _map_scenario(tmp_path: Path, rows: int, cols: int, pad: int = 0) -> str:
    body = "".join("." * cols + " " * pad + "\n" for _ in range(rows))
    (tmp_path / "big.map").write_text(f"type octile\nheight {rows}\nwidth {cols}\nmap\n{body}")
    layout = "  map: big.map\n  entrances: [[0, 0]]\n"
    return VALID.replace("  grid: |\n    ##E##\n    .....\n    .....\n", layout)


@pytest.mark.slow
@pytest.mark.parametrize(
    ("make", "message"),
    [
        (
            lambda tmp: VALID + "description: " + "x" * (1 << 20) + "\n",
            "x.yaml:1: (file): size must be <= 1048576 bytes, got more",
        ),
        (
            lambda tmp: _grid_scenario(600, 600),
            "x.yaml:3: layout.grid: must be <= 250000 squares (rows x columns), "
            "got 600 x 600 = 360000",
        ),
        (
            lambda tmp: _map_scenario(tmp, 600, 600),
            "x.yaml:3: layout.map: must be <= 250000 squares (rows x columns), "
            "got 600 x 600 = 360000",
        ),
        (
            lambda tmp: _map_scenario(tmp, 100, 100, pad=11_000),
            "x.yaml:3: layout.map: the map file must be <= 1048576 bytes, got 1110137",
        ),
    ],
    ids=["file-size", "grid-cells", "map-cells", "map-file-size"],
)
def test_size_limits(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, make, message: str) -> None:
    from whsim.errors import ScenarioError
    from whsim.scenario import load_scenario

    (tmp_path / "x.yaml").write_text(make(tmp_path))
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ScenarioError) as info:
        load_scenario("x.yaml")
    assert info.value.problems == [message]


def test_parse_scenario_refuses_long_text() -> None:
    from whsim.errors import ScenarioError
    from whsim.scenario import MAX_FILE_BYTES, parse_scenario

    with pytest.raises(ScenarioError, match=r"<string>:1: \(file\): size must be <="):
        parse_scenario(VALID + "#" * MAX_FILE_BYTES)


def test_shipped_scenarios_within_limits() -> None:
    from whsim.scenario import (
        MAX_GRID_CELLS,
        MAX_ORDER_ROWS,
        MAX_ORDERS_PER_DAY,
        MAX_ROBOT_STEPS,
        MAX_ROBOTS,
        load_scenario,
        shipped_scenarios,
    )

    for name in shipped_scenarios():
        sc = load_scenario(name)
        rows, cols = sc.build_layout().shape
        assert rows * cols * 5 <= MAX_GRID_CELLS
        assert sc.fleet.robots * 20 <= MAX_ROBOTS
        assert sc.horizon * sc.fleet.robots * 30 <= MAX_ROBOT_STEPS
        if sc.demand.source is not None:  # an order file: its days' real counts
            per_day = max(len(day.seconds) for day in sc.order_book().days)
            assert per_day * 10 <= MAX_ORDER_ROWS
        else:
            per_day = sc.demand.orders_per_hour * sc.horizon * sc.step_seconds / 3600
        assert per_day * 13 <= MAX_ORDERS_PER_DAY


def test_benign_aliases_load() -> None:
    from whsim.scenario import parse_scenario

    text = VALID.replace("robots: 2", "robots: &two 2\n  patience: *two")
    assert parse_scenario(text).fleet.patience == 2


def test_unknown_param_is_located() -> None:
    from whsim.errors import ScenarioError
    from whsim.scenario import parse_scenario

    text = VALID + "dispatch: {policy: asnas-swap, params: {chaning: true}}\n"
    with pytest.raises(ScenarioError) as info:
        parse_scenario(text, source="s.yaml")
    assert info.value.problems == [
        "s.yaml:14: dispatch.params.chaning: dispatcher 'asnas-swap' has no parameter "
        "'chaning'; did you mean 'chaining'?"
    ]
    assert parse_scenario(VALID + "dispatch: {policy: asnas, params: {chaining: true}}\n")


# -------------------------------------------------------------- fuzz worker
def _worker() -> None:  # pragma: no cover - runs in the subprocess
    """Read base64 cases from stdin; answer one JSON line per case."""
    import traceback

    from whsim.errors import ScenarioError
    from whsim.scenario import load_scenario, parse_scenario

    class Timeout(BaseException):
        pass

    def alarm(signum: int, frame: Any) -> None:
        raise Timeout

    signal.signal(signal.SIGALRM, alarm)
    parse_scenario(VALID)  # warm: imports the policy registry and numba's cache
    with open("/proc/self/status") as status:
        held = next(int(ln.split()[1]) * 1024 for ln in status if ln.startswith("VmSize"))
    resource.setrlimit(resource.RLIMIT_AS, (held + WORKER_MEMORY, resource.RLIM_INFINITY))
    folder = Path(tempfile.mkdtemp())
    print(json.dumps({"ready": held}), flush=True)
    for line in sys.stdin:
        path = folder / "case.yaml"
        path.write_bytes(base64.b64decode(line))
        start = time.perf_counter()
        signal.setitimer(signal.ITIMER_REAL, CASE_SECONDS)
        try:
            load_scenario(str(path))
            kind, detail = "ok", ""
        except ScenarioError as exc:
            kind, detail = "refused", str(exc)
        except Timeout:
            kind, detail = "hang", f"over {CASE_SECONDS} s"
        except MemoryError:
            kind, detail = "memory", f"over {WORKER_MEMORY} bytes"
        except BaseException:  # any other exception is the bug we hunt
            kind, detail = "crash", traceback.format_exc()
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
        seconds = time.perf_counter() - start
        print(json.dumps({"kind": kind, "detail": detail, "s": seconds}), flush=True)


class Worker:
    """A fuzz worker subprocess: one case in, one verdict out."""

    def __init__(self) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, __file__, "--worker"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            cwd=ROOT,
            env={**os.environ, "PYTHONPATH": str(ROOT)},
        )
        self.counts = {"tried": 0, "refused": 0, "ok": 0}
        json.loads(self._read(120))

    def _read(self, timeout: float) -> str:
        ready, _, _ = select.select([self.proc.stdout], [], [], timeout)
        line = self.proc.stdout.readline() if ready else ""  # type: ignore[union-attr]
        if not line:
            self.close()
            raise AssertionError(f"fuzz worker died or hung (exit {self.proc.poll()})")
        return line

    def check(self, data: bytes) -> str:
        """The verdict on ``data`` ('ok' or 'refused'); fails on anything else."""
        self.proc.stdin.write(base64.b64encode(data).decode() + "\n")  # type: ignore[union-attr]
        self.proc.stdin.flush()  # type: ignore[union-attr]
        verdict = json.loads(self._read(CASE_SECONDS * 3))
        self.counts["tried"] += 1
        assert verdict["kind"] in ("ok", "refused"), (data[:500], verdict)
        if verdict["kind"] == "refused":
            assert "Traceback" not in verdict["detail"]
        self.counts[verdict["kind"]] += 1
        return verdict["kind"]

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait()


@pytest.fixture(scope="module")
def worker():
    w = Worker()
    yield w
    w.close()


# ---------------------------------------------------------------- fuzzing

FUZZ = settings(
    max_examples=150,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)

FIELDS = [
    "name", "layout", "grid", "map", "entrances", "fleet", "robots", "start", "idle",
    "entrance_capacity", "patience", "demand", "orders_per_hour", "classes", "cells",
    "orders", "humans", "count", "horizon", "days", "seed", "step_seconds", "dispatch",
    "navigation", "policy", "params", "pick_station", "gridlock_window",
]  # fmt: skip
REAL_PATHS = [
    "name", "seed", "horizon", "days", "step_seconds", "gridlock_window", "layout.grid",
    "fleet.robots", "fleet.idle", "fleet.patience", "fleet.start", "fleet.entrance_capacity",
    "demand.orders_per_hour", "demand.cells_from", "demand.classes", "humans", "dispatch",
    "navigation",
]  # fmt: skip
SCALARS = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(2**70), max_value=2**70),
    st.sampled_from([0, 1, 2, -1, 10**9, 10**15]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=20),
    st.sampled_from(["E..\n...", "##E##\n.....", "#E#\n###", "asnas-swap", "pibt", "all"]),
)
VALUES = st.recursive(
    SCALARS,
    lambda inner: st.one_of(
        st.lists(inner, max_size=5),
        st.dictionaries(st.one_of(st.sampled_from(FIELDS), st.text(max_size=8)), inner, max_size=5),
    ),
    max_leaves=25,
)
TOKENS = st.sampled_from(
    [
        "\n", "  ", "- ", ": ", "[", "]", "{", "}", ", ", "&a ", "*a", "&b ", "*b", "<<: ",
        "!!python/object ", "!x ", "|\n", ">\n", "'", '"', "#", "? ", "---\n", "...\n",
        "name", "fleet", "robots", "layout", "grid", "demand", "horizon", ".inf", ".nan",
        "true", "1e400", "9" * 5000, "E", ".", "%YAML 1.2\n", "\t", "\\", "\x00", "\ufeff",
    ]
)  # fmt: skip


def _mutate(base: dict[str, Any], path: list[str], value: Any) -> dict[str, Any]:
    """``base`` with the value at ``path`` (as far as it exists) replaced."""
    node: Any = base
    for key in path[:-1]:
        if not isinstance(node.get(key), dict):
            break
        node = node[key]
    node[path[-1] if path else "extra"] = value
    return base


def _dump(data: Any) -> bytes:
    import io

    from ruamel.yaml import YAML

    out = io.StringIO()
    yaml = YAML(typ="safe", pure=True)
    yaml.dump(data, out)
    return out.getvalue().encode()


def _report(capsys: pytest.CaptureFixture[str], what: str, worker: Worker, before: dict) -> None:
    counts = {k: worker.counts[k] - before.get(k, 0) for k in worker.counts}
    with capsys.disabled():
        print(
            f"\n{what}: {counts['tried']} inputs tried, {counts['refused']} refused cleanly, "
            f"{counts['ok']} valid, 0 tracebacks, hangs or memory blow-ups"
        )


@pytest.mark.slow
def test_random_bytes_never_crash(worker: Worker, capsys: pytest.CaptureFixture[str]) -> None:
    before = dict(worker.counts)

    @FUZZ
    @given(st.one_of(st.binary(max_size=300), st.binary(max_size=100).map(VALID.encode().__add__)))
    def run(data: bytes) -> None:
        worker.check(data)

    run()
    _report(capsys, "random bytes", worker, before)


@pytest.mark.slow
def test_random_yaml_tokens_never_crash(worker: Worker, capsys: pytest.CaptureFixture[str]) -> None:
    before = dict(worker.counts)

    @FUZZ
    @given(st.lists(TOKENS, max_size=40), st.booleans())
    def run(tokens: list[str], prefixed: bool) -> None:
        text = (VALID if prefixed else "") + "".join(tokens)
        worker.check(text.encode("utf-8", "surrogatepass"))

    run()
    _report(capsys, "random YAML tokens", worker, before)


@pytest.mark.slow
def test_random_yaml_documents_never_crash(
    worker: Worker, capsys: pytest.CaptureFixture[str]
) -> None:
    from ruamel.yaml import YAML

    base = YAML(typ="safe", pure=True).load(VALID)
    before = dict(worker.counts)

    # Plausible values too, so that some mutants are valid and reach the floor checks.
    plausible = st.sampled_from([1, 2, 3, 100, 3600, 0.5, "stay", "E.E\n...", [[1, 1], [1, 2]]])

    paths = st.one_of(
        st.sampled_from([p.split(".") for p in REAL_PATHS]),
        st.lists(st.sampled_from(FIELDS), max_size=3),
    )

    @FUZZ
    @given(paths, st.one_of(VALUES, plausible), VALUES)
    def run(path: list[str], value: Any, document: Any) -> None:
        worker.check(_dump(_mutate(json.loads(json.dumps(base)), path, value)))
        worker.check(_dump(document))

    run()
    _report(capsys, "random YAML documents", worker, before)


if __name__ == "__main__":
    if sys.argv[1:] == ["--worker"]:
        _worker()
