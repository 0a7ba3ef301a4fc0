"""Scenarios: what a simulated warehouse looks like and what it is asked to do.

A scenario is a YAML file (or a shipped scenario's name) that fixes the floor
plan, the fleet, the demand, the humans, the policies and the horizon. It is
read into a :class:`Scenario`, a tree of pydantic models that rejects unknown
keys, so a typo is an error and never a silently ignored setting.

Loading checks a scenario in two passes and reports every problem of a pass at
once, each at its line in the file::

    scenarios/x.yaml:14: fleet.robots: must be >= 1, got 0
    scenarios/x.yaml:9: fleet.idel: unknown field; did you mean 'idle'?

The first pass is the schema (types, ranges, choices, the rules that tie fields
together); the second needs the floor plan (entrances and start cells on free
cells, explicit demand cells among the cells that can receive orders) and the
policy registry (dispatcher and navigator names).

Limits: a scenario is user input, so every size that costs memory or time
has a ceiling, checked while loading (``file:line: field: must be <= N, got
V``, exit 2 in the CLI) before anything that large is built. Each is at least
ten times what the largest shipped scenario uses:

=========================  ==============  ==========================================
constant                   ceiling         what it bounds
=========================  ==============  ==========================================
``MAX_FILE_BYTES``         1 MiB           a scenario file, and a ``layout.map`` file
``MAX_YAML_DEPTH``         32              nesting of mappings and lists in the YAML
``MAX_YAML_VALUES``        20,000          YAML values, each alias counted in full
``MAX_GRID_CELLS``         250,000         squares of the floor (rows x columns)
``MAX_ENTRANCES``          100             entrances
``MAX_ROBOTS``             10,000          ``fleet.robots`` (and at most the free cells)
``MAX_HUMANS``             10,000          ``humans.count`` (and the free cells left)
``MAX_HORIZON``            10,000,000      ``horizon``, ``gridlock_window``, ``patience``
``MAX_ROBOT_STEPS``        1,000,000,000   ``horizon x fleet.robots`` (robot-steps a day)
``MAX_DAYS``               10,000          ``days``
``MAX_ORDERS_PER_DAY``     2,000,000       expected orders a day: ``orders_per_hour x
                                           horizon x step_seconds / 3600``
``MAX_STEP_SECONDS``       86,400          ``step_seconds``
``MAX_ORDER_FILE_BYTES``   256 MiB         a ``demand.source`` order file
``MAX_ORDER_ROWS``         2,000,000       orders in a ``demand.source`` file
``MAX_LOCATIONS``          100,000         names in ``layout.locations``
``MAX_SEED``               2**64 - 1       ``seed``
=========================  ==============  ==========================================

Every number must be finite (no ``.inf`` or ``.nan``), and ``true``/``false``
are never numbers (``horizon: true`` is an error, not 1). YAML anchors and
aliases are allowed within ``MAX_YAML_VALUES``; an alias inside its own anchor
(a recursive structure) is not.

The floor must also be usable: an entrance that no other free cell reaches
(walled in), or a demand cell that no robot reaches from an entrance, is an
error naming the cells, because every order there would be lost silently.

Example::

    scenario = load_scenario("seed-replica", days=1)
    layout = scenario.build_layout()
    scenario.class_cell_counts(layout)  # [3, 12, 35]
"""

from whsim.scenario.floor import (
    shipped_map,
    shipped_scenarios,
)
from whsim.scenario.loading import (
    load_scenario,
    parse_scenario,
    scenario_json_schema,
)
from whsim.scenario.problems import (
    MAX_DAYS,
    MAX_ENTRANCES,
    MAX_FILE_BYTES,
    MAX_GRID_CELLS,
    MAX_HORIZON,
    MAX_HUMANS,
    MAX_LOCATIONS,
    MAX_ORDER_FILE_BYTES,
    MAX_ORDER_ROWS,
    MAX_ORDERS_PER_DAY,
    MAX_ROBOT_STEPS,
    MAX_ROBOTS,
    MAX_SEED,
    MAX_SHOWN_CELLS,
    MAX_STEP_SECONDS,
    MAX_YAML_DEPTH,
    MAX_YAML_VALUES,
    Coord,
    Problem,
    Where,
)
from whsim.scenario.schema import (
    DemandClass,
    DemandSpec,
    FleetSpec,
    HumansSpec,
    LayoutSpec,
    PolicySpec,
    Scenario,
)

__all__ = [
    "MAX_DAYS",
    "MAX_ENTRANCES",
    "MAX_FILE_BYTES",
    "MAX_GRID_CELLS",
    "MAX_HORIZON",
    "MAX_HUMANS",
    "MAX_LOCATIONS",
    "MAX_ORDERS_PER_DAY",
    "MAX_ORDER_FILE_BYTES",
    "MAX_ORDER_ROWS",
    "MAX_ROBOTS",
    "MAX_ROBOT_STEPS",
    "MAX_SEED",
    "MAX_SHOWN_CELLS",
    "MAX_STEP_SECONDS",
    "MAX_YAML_DEPTH",
    "MAX_YAML_VALUES",
    "Coord",
    "DemandClass",
    "DemandSpec",
    "FleetSpec",
    "HumansSpec",
    "LayoutSpec",
    "PolicySpec",
    "Problem",
    "Scenario",
    "Where",
    "load_scenario",
    "parse_scenario",
    "scenario_json_schema",
    "shipped_map",
    "shipped_scenarios",
]
