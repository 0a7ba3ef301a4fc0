"""Policy parameter ranges and repeated keys (issue 13, item 7)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from policies.base import (
    PARAM_RANGES,
    check_policy_params,
    make_dispatcher,
    make_navigator,
    param_ranges,
    parse_policy_spec,
)
from whsim.errors import PolicyParamError

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize(
    ("kind", "spec", "message"),
    [
        ("navigator", "sensor-q:epsilon=2", "epsilon must be in [0, 1], got 2"),
        ("navigator", "dqn:epsilon=-1", "epsilon must be in [0, 1], got -1"),
        ("navigator", "dqn:epsilon=nan", "epsilon must be in [0, 1], got nan"),
        ("dispatcher", "milp:k=0", "k must be >= 1, got 0"),
        ("dispatcher", "milp:epoch=0", "epoch must be >= 1, got 0"),
        ("dispatcher", "milp:time_limit=-0.5", "time_limit must be >= 0, got -0.5"),
        ("dispatcher", "milp:threads=0", "threads must be >= 1, got 0"),
        ("dispatcher", "ddqn:max_decline_age=-1", "max_decline_age must be >= 0, got -1"),
    ],
)
def test_out_of_range_is_refused_at_parse_time(kind: str, spec: str, message: str) -> None:
    name = spec.partition(":")[0]
    with pytest.raises(PolicyParamError) as info:
        check_policy_params(kind, spec)
    assert str(info.value) == f"{kind} {name!r}: {message}"


def test_make_checks_ranges_before_building() -> None:
    with pytest.raises(PolicyParamError, match=r"epsilon must be in \[0, 1\], got 2"):
        make_navigator("sensor-q:epsilon=2")
    with pytest.raises(PolicyParamError, match="k must be >= 1"):
        make_dispatcher("milp:k=0")


def test_scenario_params_are_range_checked_too() -> None:
    spec = parse_policy_spec("sensor-q", {"epsilon": 1.5})
    with pytest.raises(PolicyParamError, match=r"got 1\.5"):
        check_policy_params("navigator", spec)


def test_in_range_values_pass_and_convert() -> None:
    assert check_policy_params("navigator", "sensor-q:epsilon=0") == {"epsilon": 0.0}
    assert check_policy_params("navigator", "dqn:epsilon=1") == {"epsilon": 1.0}
    assert check_policy_params("dispatcher", "milp:k=1;time_limit=0") == {"k": 1, "time_limit": 0.0}
    assert check_policy_params("dispatcher", "ddqn:max_decline_age=inf") == {
        "max_decline_age": float("inf")
    }


def test_direct_construction_still_checks_epsilon() -> None:
    from policies.navigation.sensor_q import SensorQ

    with pytest.raises(PolicyParamError, match="epsilon must be in"):
        SensorQ(epsilon=2.0)


def test_repeated_key_is_an_error() -> None:
    with pytest.raises(PolicyParamError) as info:
        parse_policy_spec("asnas-swap:chaining=true;chaining=false")
    msg = str(info.value)
    assert "'chaining' is given twice" in msg
    assert "chaining=true, then chaining=false" in msg


def test_spec_overriding_scenario_params_is_not_a_repeat() -> None:
    spec = parse_policy_spec("asnas-swap:chaining=false", {"chaining": True})
    assert spec.params == {"chaining": "false"}


def test_unknown_key_suggests_the_close_one() -> None:
    with pytest.raises(PolicyParamError, match="Did you mean 'epsilon'"):
        check_policy_params("navigator", "sensor-q:epsilom=0.2")


def test_ranges_come_from_the_class_or_the_table() -> None:
    from policies.navigation.sensor_q import SensorQ

    assert SensorQ.param_ranges["epsilon"] == (0, 1)
    assert param_ranges("navigator", "sensor-q") == {"epsilon": (0, 1)}
    assert param_ranges("dispatcher", "milp") == PARAM_RANGES["dispatcher"]["milp"]
    assert param_ranges("navigator", "shortest-path") == {}


def test_every_range_names_a_real_numeric_parameter() -> None:
    from policies.base import dispatcher_names, navigator_names, policy_params

    for kind, names in (("dispatcher", dispatcher_names()), ("navigator", navigator_names())):
        for name in names:
            params = policy_params(kind, name)
            for key in param_ranges(kind, name):
                assert key in params, (kind, name, key)
                default = params[key]
                assert isinstance(default, int | float) and not isinstance(default, bool)
                lo, hi = param_ranges(kind, name)[key]
                assert (lo is None or default >= lo) and (hi is None or default <= hi)


@pytest.mark.slow
@pytest.mark.parametrize(
    "args",
    [
        ["--navigator", "sensor-q:epsilon=2"],
        ["--navigator", "dqn:epsilon=-1"],
        ["--policy", "asnas-swap:chaining=true;chaining=false"],
    ],
)
def test_cli_prints_one_error_line_and_exits_2(tmp_path: Path, args: list[str]) -> None:
    r = subprocess.run(
        [sys.executable, "-m", "whsim.cli", "run", "seed-replica", *args, "--horizon", "50",
         "--out", str(tmp_path / "out")],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=300,
    )  # fmt: skip
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    assert "Traceback" not in r.stderr
