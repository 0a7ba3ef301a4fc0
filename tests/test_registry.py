"""The policy registry: spec parsing, parameters, errors, plug-ins by entry point."""

from __future__ import annotations

from importlib.metadata import EntryPoint

import pytest

import policies.base as base
from policies.base import (
    available_dispatchers,
    make_dispatcher,
    make_navigator,
    parse_policy_spec,
)
from policies.dispatch.asnas import Asnas, AsnasSwap
from whsim.errors import PolicyNotFound, PolicyParamError
from whsim.scenario import load_scenario


def test_spec_parsing_and_round_trip():
    spec = parse_policy_spec("asnas-swap:chaining=true; k = 3")
    assert spec.name == "asnas-swap"
    assert dict(spec.params) == {"chaining": "true", "k": "3"}
    assert str(parse_policy_spec("asnas", {"chaining": True})) == "asnas:chaining=true"
    # The spec's own pairs override the scenario's params.
    assert dict(parse_policy_spec("asnas:chaining=false", {"chaining": True}).params) == {
        "chaining": "false"
    }


def test_values_are_converted_to_the_default_type():
    d = make_dispatcher("asnas-swap:chaining=yes")
    assert isinstance(d, AsnasSwap) and d.chaining is True
    assert make_dispatcher("asnas:chaining=0").chaining is False
    assert make_navigator("shortest-path:give_way=false").give_way is False


def test_errors_name_the_item_and_suggest_the_fix():
    with pytest.raises(PolicyNotFound) as exc:
        make_dispatcher("asnas_swap")
    assert str(exc.value) == (
        "unknown dispatcher 'asnas_swap'. Did you mean 'asnas-swap'? "
        "Known dispatchers: asnas, asnas-swap, ddqn, ddqn-m1, ddqn-m2, ddqn-m3, ddqn-m4, "
        "ddqn-m5, "
        "hungarian, milp, random (see `whsim policies`)"
    )
    with pytest.raises(PolicyParamError) as exc:
        make_dispatcher("asnas:chainin=true")
    assert str(exc.value) == (
        "dispatcher 'asnas' has no parameter 'chainin'. Did you mean 'chaining'? "
        "Its parameters: chaining"
    )
    with pytest.raises(PolicyParamError) as exc:
        make_dispatcher("asnas:chaining=maybe")
    assert str(exc.value) == (
        "policy 'asnas': chaining='maybe' is not a valid bool (default false)"
    )
    with pytest.raises(PolicyParamError, match="must be written key=value"):
        parse_policy_spec("asnas:chaining")


def test_a_plugin_registers_through_an_entry_point(monkeypatch):
    ep = EntryPoint(
        name="my-asnas", value="policies.dispatch.asnas:Asnas", group="whsim.dispatchers"
    )

    def fake_entry_points(group=None):
        return [ep] if group == "whsim.dispatchers" else []

    monkeypatch.setattr(base, "entry_points", fake_entry_points)
    base._registry.cache_clear()
    try:
        assert "my-asnas" in available_dispatchers()
        assert isinstance(make_dispatcher("my-asnas"), Asnas)
    finally:
        monkeypatch.undo()
        base._registry.cache_clear()
    assert "my-asnas" not in available_dispatchers()


def test_scenario_params_follow_a_dispatcher_that_accepts_them():
    from whsim.engine import policy_label, resolve_policies, scenario_navigator

    scn = load_scenario("seed-replica-congested")
    d, n = resolve_policies(scn, "asnas", None)
    assert str(d) == "asnas:chaining=true"
    assert str(n) == "shortest-path:give_way=false"
    assert policy_label(d, n, scenario_navigator(scn)) == "asnas:chaining=true"
    # Naming the scenario's own navigator keeps its params.
    d, n = resolve_policies(scn, "random", "shortest-path")
    assert str(d) == "random" and str(n) == "shortest-path:give_way=false"
    assert policy_label(d, n, scenario_navigator(scn)) == "random"
    d, n = resolve_policies(scn, None, "shortest-path:give_way=true")
    assert policy_label(d, n, scenario_navigator(scn)) == (
        "asnas-swap:chaining=true+shortest-path:give_way=true"
    )


@pytest.mark.slow
@pytest.mark.parametrize(
    ("kind", "spec"),
    [("dispatcher", "ddqn-m1:model=MODEL"), ("navigator", "dqn")],
)
def test_learned_policy_without_torch_is_a_clear_error(tmp_path, kind, spec) -> None:
    """On the core install (no torch), a learned policy names the extra to install.

    A fresh interpreter in which ``import torch`` fails stands in for the core install.
    """
    import subprocess
    import sys

    model = tmp_path / "model.pt"
    model.write_bytes(b"a model file")
    code = (
        "import sys; sys.modules['torch'] = None\n"
        "from policies.base import make_dispatcher, make_navigator\n"
        "from whsim.errors import MissingExtraError\n"
        "try:\n"
        f"    make_{kind}({spec.replace('MODEL', str(model))!r})\n"
        "except MissingExtraError as exc:\n"
        "    print(exc)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "needs torch" in done.stdout and "pip install whsim[learn]" in done.stdout


@pytest.mark.slow
def test_ddqn_runs_a_day_on_the_core_install() -> None:
    """The ddqn dispatcher reads its model without torch, so it runs on the core install.

    A fresh interpreter in which ``import torch`` fails stands in for the core install.
    """
    import subprocess
    import sys

    code = (
        "import sys; sys.modules['torch'] = None\n"
        "from whsim.engine import simulate_day\n"
        "from whsim.scenario import load_scenario\n"
        "day = simulate_day(load_scenario('seed-replica', horizon=600), 1, 'ddqn')\n"
        "print(int(day.fulfilled.sum()))\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert int(done.stdout.split()[-1]) > 0
