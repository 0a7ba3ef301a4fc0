"""whsim: a discrete-event simulator of warehouse robot fleets.

The Python API mirrors the CLI::

    import whsim
    scenario = whsim.load_scenario("seed-replica")
    run = whsim.simulate(scenario, "asnas-swap", days=5)
    run.summary()            # pandas DataFrame, one row per day
    whsim.seed_table(run, "fulfilled")   # the seed's "Orders Fulfilled" table
"""

from __future__ import annotations

from whsim.engine import DayEngine, simulate, simulate_day
from whsim.errors import ModelFileError, PolicyNotFound, ScenarioError, WhsimError
from whsim.layout import Action, Layout
from whsim.metrics import DayResult, RunResult
from whsim.scenario import Scenario, load_scenario, shipped_scenarios
from whsim.world import World, WorldView

__version__ = "0.1.0"


def seed_table(run: RunResult, what: str = "fulfilled"):
    """The seed-layout table (``Day, Robot 1..R, Total`` + ``Average``) of a run."""
    from whsim.report.tables import seed_table as _seed_table

    return _seed_table(run, what)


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
    "seed_table",
    "shipped_scenarios",
    "simulate",
    "simulate_day",
]
