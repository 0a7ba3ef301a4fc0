"""whsim: a discrete-event simulator of warehouse robot fleets.

The Python API mirrors the CLI::

    import whsim
    scenario = whsim.load_scenario("seed-replica")
    run = whsim.simulate(scenario, "asnas-swap", days=5)
    run.summary()                        # pandas DataFrame, one row per day
    whsim.seed_table(run, "fulfilled")   # the seed's "Orders Fulfilled" table

Names are imported on first use, so ``import policies`` and ``import whsim``
work in either order and the CLI starts fast.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

_EXPORTS = {
    "Action": "whsim.layout",
    "Layout": "whsim.layout",
    "DayEngine": "whsim.engine",
    "simulate": "whsim.engine",
    "simulate_day": "whsim.engine",
    "DayResult": "whsim.metrics",
    "RunResult": "whsim.metrics",
    "ModelFileError": "whsim.errors",
    "PolicyNotFound": "whsim.errors",
    "ScenarioError": "whsim.errors",
    "WhsimError": "whsim.errors",
    "Scenario": "whsim.scenario",
    "load_scenario": "whsim.scenario",
    "shipped_scenarios": "whsim.scenario",
    "World": "whsim.world",
    "WorldView": "whsim.world",
    "seed_table": "whsim.report.tables",
    "run_sweep": "whsim.sweep",
}

__all__ = [
    "Action",
    "DayEngine",
    "DayResult",
    "Layout",
    "ModelFileError",
    "PolicyNotFound",
    "RunResult",
    "Scenario",
    "ScenarioError",
    "WhsimError",
    "World",
    "WorldView",
    "__version__",
    "load_scenario",
    "run_sweep",
    "seed_table",
    "shipped_scenarios",
    "simulate",
    "simulate_day",
]

if TYPE_CHECKING:
    from whsim.engine import DayEngine, simulate, simulate_day
    from whsim.errors import ModelFileError, PolicyNotFound, ScenarioError, WhsimError
    from whsim.layout import Action, Layout
    from whsim.metrics import DayResult, RunResult
    from whsim.report.tables import seed_table
    from whsim.scenario import Scenario, load_scenario, shipped_scenarios
    from whsim.sweep import run_sweep
    from whsim.world import World, WorldView


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'whsim' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return __all__
