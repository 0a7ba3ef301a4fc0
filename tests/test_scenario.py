"""Scenario files: shipped scenarios, located error messages, overrides, round-trip."""

from __future__ import annotations

import sys
import textwrap
import types
from pathlib import Path

import numpy as np
import pytest

from whsim.errors import ScenarioError
from whsim.scenario import (
    Scenario,
    load_scenario,
    parse_scenario,
    scenario_json_schema,
    shipped_map,
    shipped_scenarios,
)

SHIPPED = [
    "aisles",
    "aisles-one-lane",
    "breakdowns",
    "charging",
    "default",
    "orders-from-csv",
    "pick-station",
    "seed-replica",
    "seed-replica-congested",
    "warehouse-10-20",
    "warehouse-20-40",
]

# Line numbers below refer to this text (line 1 is `name: tiny`).
TINY = """\
name: tiny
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


def write(tmp_path: Path, text: str, name: str = "x.yaml") -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def problems_of(tmp_path: Path, text: str, monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """The problems of ``text`` saved as x.yaml, loaded by a relative path."""
    write(tmp_path, text)
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ScenarioError) as info:
        load_scenario("x.yaml")
    return info.value.problems


@pytest.fixture
def registry(monkeypatch: pytest.MonkeyPatch) -> None:
    """A stand-in policy registry, so name checks do not depend on the policies."""
    fake = types.ModuleType("policies.base")
    fake.dispatcher_names = lambda: ["asnas", "asnas-swap", "random"]
    fake.navigator_names = lambda: ["shortest-path"]
    monkeypatch.setitem(sys.modules, "policies.base", fake)


# ------------------------------------------------------------------ shipped
def test_shipped_names() -> None:
    assert shipped_scenarios() == SHIPPED


@pytest.mark.parametrize("name", SHIPPED)
def test_every_shipped_scenario_loads_and_builds(name: str) -> None:
    scenario = load_scenario(name)
    assert scenario.name == name  # a shipped scenario's file name is its name
    layout = scenario.build_layout()
    assert layout is scenario.build_layout()  # cached
    if scenario.demand.source is not None:  # orders from a file: no drawn classes
        assert scenario.class_cell_counts(layout) is None
        assert len(scenario.order_book().days) >= scenario.days
    else:
        counts = scenario.class_cell_counts(layout)
        assert counts is not None and 0 < sum(counts) <= len(scenario.demand_cells(layout))
        assert all(count > 0 for count in counts)
    assert scenario.to_yaml_dict()["name"] == name


def test_seed_replica_matches_the_seed() -> None:
    scenario = load_scenario("seed-replica")
    layout = scenario.build_layout()
    assert layout.n_cells == 51
    assert len(layout.entrances) == 1
    assert len(scenario.demand_cells(layout)) == 50
    assert scenario.class_cell_counts(layout) == [3, 12, 35]
    assert [c.orders for c in scenario.demand.classes] == [0.70, 0.18, 0.12]
    assert (scenario.fleet.robots, scenario.horizon, scenario.days) == (2, 64_800, 5)
    assert scenario.fleet.entrance_capacity is None
    assert scenario.dispatch.policy == "asnas-swap" and scenario.dispatch.params == {}
    assert scenario.explicit_class_cells(layout) is None


def test_default_is_seed_replica_for_one_day() -> None:
    default, replica = load_scenario("default"), load_scenario("seed-replica")
    assert default.days == 1
    assert default.model_copy(update={"name": "seed-replica", "days": 5, "description": ""}) == (
        replica.model_copy(update={"description": ""})
    )


def test_congested_and_large_scenarios() -> None:
    congested = load_scenario("seed-replica-congested")
    assert congested.fleet.entrance_capacity == 1 and congested.fleet.idle == "return"
    assert congested.dispatch.params == {"chaining": True}
    assert congested.class_cell_counts() == [3, 12, 35]

    aisles = load_scenario("aisles")
    layout = aisles.build_layout()
    assert len(layout.entrances) == 3 and aisles.humans.count == 2
    # Shares of the shelf-side cells, rounded so that they use every one.
    assert sum(aisles.class_cell_counts(layout)) == len(aisles.demand_cells(layout))

    big = load_scenario("warehouse-10-20")
    layout = big.build_layout()
    assert layout.shape == (63, 161) and len(layout.entrances) == 10
    assert big.fleet.robots == 50

    huge = load_scenario("warehouse-20-40")
    layout = huge.build_layout()
    assert layout.shape == (123, 321) and len(layout.entrances) == 20
    assert huge.fleet.robots == 500 and huge.navigation.policy == "pibt"
    # Entrances on the border columns, orders beside the shelves.
    assert set(layout.coords[layout.entrances][:, 1].tolist()) == {1, 319}
    assert huge.demand.cells_from == "shelf-adjacent"


def test_shipped_map() -> None:
    path = shipped_map("warehouse-10-20-10-2-1")
    assert path == shipped_map("warehouse-10-20-10-2-1.map") and path.is_file()
    with pytest.raises(ScenarioError, match=r"Did you mean 'warehouse-10-20-10-2-1\.map'"):
        shipped_map("warehouse-10-20")


# ---------------------------------------------------------- demand cells
def test_shelf_adjacent_cells_and_largest_remainder() -> None:
    text = TINY.replace("orders_per_hour: 10", "orders_per_hour: 10\n  cells_from: shelf-adjacent")
    scenario = parse_scenario(text)
    layout = scenario.build_layout()
    # Row 1 lies under the wall (except below the entrance); the grid's edge is no shelf.
    cells = scenario.demand_cells(layout)
    assert [tuple(layout.coords[c]) for c in cells] == [(1, 0), (1, 1), (1, 3), (1, 4)]
    assert scenario.class_cell_counts(layout) == [2, 2]
    assert np.all(np.diff(cells) > 0)


def test_explicit_class_cells() -> None:
    text = TINY.replace("cells: 2,", "cells: [[1, 0], [2, 4]],").replace(
        "cells: 0.5,", "cells: [[2, 2]],"
    )
    scenario = parse_scenario(text)
    layout = scenario.build_layout()
    assert scenario.class_cell_counts(layout) is None
    explicit = scenario.explicit_class_cells(layout)
    assert [list(cells) for cells in explicit] == [
        [layout.cell_at(1, 0), layout.cell_at(2, 4)],
        [layout.cell_at(2, 2)],
    ]


# --------------------------------------------------------------- messages
@pytest.mark.parametrize(
    ("old", "new", "expected"),
    [
        pytest.param(
            "robots: 2", "robots: 0", ["x.yaml:8: fleet.robots: must be >= 1, got 0"], id="min"
        ),
        pytest.param(
            "robots: 2",
            "robots: 2\n  idel: stay",
            ["x.yaml:9: fleet.idel: unknown field; did you mean 'idle'?"],
            id="unknown-key",
        ),
        pytest.param(
            "robots: 2",
            "robots: 2\n  idle: stai",
            ["x.yaml:9: fleet.idle: must be one of 'stay', 'return', got 'stai'"],
            id="enum",
        ),
        pytest.param(
            "robots: 2",
            "robots: two",
            ["x.yaml:8: fleet.robots: must be an integer, got 'two'"],
            id="type",
        ),
        pytest.param(
            "  orders_per_hour: 10\n",
            "",
            ["x.yaml:9: demand.orders_per_hour: is required"],
            id="missing",
        ),
        pytest.param(
            "fleet:\n  robots: 2\n",
            "",
            ["x.yaml:1: fleet: is required"],
            id="missing-section",
        ),
        pytest.param(
            "orders: 0.4}",
            "orders: 0.3}",
            [
                "x.yaml:11: demand.classes: the classes' orders must sum to 1 "
                "(e.g. 0.6667, 0.3333), got 0.9"
            ],
            id="shares",
        ),
        pytest.param(
            "robots: 2",
            "robots: 2\n  start: [[1, 1]]",
            ["x.yaml:9: fleet.start: must list one cell per robot (2), got 1"],
            id="start-count",
        ),
        pytest.param(
            "robots: 2",
            "robots: 2\n  start: [[0, 0], [1, 1]]",
            ["x.yaml:9: fleet.start[0]: is a blocked cell (shelf or wall), got [0, 0]"],
            id="start-on-wall",
        ),
        pytest.param(
            "robots: 2",
            "robots: 2\n  start: [[1, 1], [1, 1]]",
            ["x.yaml:9: fleet.start[1]: is already the cell of robot 0, got [1, 1]"],
            id="start-twice",
        ),
        pytest.param(
            "    .....\n    .....",
            "    .....\n    ..x..",
            [
                "x.yaml:3: layout.grid: row 3, column 3: unknown character 'x'; "
                "use '.' (free), '#' (shelf or wall), 'E' (entrance) or 'C' (charger)"
            ],
            id="grid-character",
        ),
        pytest.param(
            "  grid: |",
            "  map: floor.map\n  grid: |",
            ["x.yaml:2: layout: give either 'grid' or 'map', not both"],
            id="grid-and-map",
        ),
        pytest.param(
            "robots: 2",
            "robots: 2\n  capacity: 2",
            ["x.yaml:9: fleet.capacity: only capacity 1 is supported, as in the seed, got 2"],
            id="capacity",
        ),
        pytest.param(
            "cells: 2,",
            "cells: many,",
            [
                "x.yaml:12: demand.classes[0].cells: must be a cell count (an integer >= 1), "
                "a share in (0, 1] or a list of [row, col] cells, got 'many'"
            ],
            id="cells-type",
        ),
        pytest.param(
            "cells: 2,",
            "cells: 20,",
            [
                "x.yaml:11: demand.classes: the classes' cells must fit in the 10 demand cells, "
                "got 25"
            ],
            id="too-many-cells",
        ),
        pytest.param(
            "name: B",
            "name: A",
            ["x.yaml:13: demand.classes[1].name: must be unique (class 0 has it too), got 'A'"],
            id="duplicate-class",
        ),
        pytest.param(
            "cells: 2,",
            "cells: [[1, 1]],",
            [
                "x.yaml:11: demand.classes: either every class lists its cells or none does; "
                "'A' lists cells, 'B' does not"
            ],
            id="explicit-or-not",
        ),
        pytest.param(
            "cells: 2,",
            "cells: [[0, 2]],",
            [
                "x.yaml:11: demand.classes: either every class lists its cells or none does; "
                "'A' lists cells, 'B' does not"
            ],
            id="explicit-mixed-first",
        ),
        pytest.param(
            "robots: 2",
            "robots: [2",
            ["x.yaml:9: YAML syntax error: expected ',' or ']', but got ':'"],
            id="yaml-syntax",
        ),
    ],
)
def test_one_mistake_one_message(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, old: str, new: str, expected: list[str]
) -> None:
    assert old in TINY
    assert problems_of(tmp_path, TINY.replace(old, new, 1), monkeypatch) == expected


def test_every_problem_is_reported_in_file_order(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    text = TINY.replace("robots: 2", "robots: 0\n  idle: stai").replace("horizon", "")
    text = "seed: -1\nhorzon: 5\n" + text
    assert problems_of(tmp_path, text, monkeypatch) == [
        "x.yaml:1: seed: must be >= 0, got -1",
        "x.yaml:2: horzon: unknown field; did you mean 'horizon'?",
        "x.yaml:10: fleet.robots: must be >= 1, got 0",
        "x.yaml:11: fleet.idle: must be one of 'stay', 'return', got 'stai'",
    ]


def test_explicit_cells_must_be_demand_cells(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    text = TINY.replace("cells: 2,", "cells: [[0, 2], [1, 1]],").replace(
        "cells: 0.5,", "cells: [[1, 1]],"
    )
    assert problems_of(tmp_path, text, monkeypatch) == [
        "x.yaml:13: demand.classes[1].cells[0]: is already a cell of class 'A', got [1, 1]",
    ]
    text = text.replace("cells: [[1, 1]],", "cells: [[2, 2]],")
    assert problems_of(tmp_path, text, monkeypatch) == [
        "x.yaml:12: demand.classes[0].cells[0]: is not a demand cell (a free, non-entrance "
        "cell, cells_from: all), got [0, 2]",
    ]


def test_humans_start(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    assert problems_of(tmp_path, TINY + "humans: {count: 2, start: [[0, 2]]}\n", monkeypatch) == [
        "x.yaml:14: humans.start: must list one cell per human (2), got 1",
    ]
    assert problems_of(tmp_path, TINY + "humans: {count: 1, start: [[0, 2]]}\n", monkeypatch) == [
        "x.yaml:14: humans.start[0]: is an entrance; humans start on other free cells, got [0, 2]",
    ]


def test_too_many_humans(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    assert problems_of(tmp_path, TINY + "humans:\n  count: 11\n", monkeypatch) == [
        "x.yaml:15: humans.count: must be <= 10, the free cells left for humans, got 11",
    ]


MAP = """\
type octile
height 3
width 4
map
TTTT
T..T
TTTT
"""

ON_MAP = """\
name: on-map
layout:
  map: floor.map
  entrances:
    - [1, 1]
    - [0, 0]
fleet: {robots: 1}
demand:
  orders_per_hour: 5
  classes: [{name: A, cells: 1, orders: 1}]
"""


def test_map_relative_to_the_scenario_file(tmp_path: Path) -> None:
    (tmp_path / "maps").mkdir()
    (tmp_path / "maps" / "floor.map").write_text(MAP)
    path = write(
        tmp_path, ON_MAP.replace("floor.map", "maps/floor.map").replace("    - [0, 0]\n", "")
    )
    scenario = load_scenario(path)
    assert scenario.base_dir == tmp_path and scenario.source == str(path)
    assert scenario.build_layout().n_cells == 2


def test_entrance_on_a_wall(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "floor.map").write_text(MAP)
    assert problems_of(tmp_path, ON_MAP, monkeypatch) == [
        "x.yaml:6: layout.entrances[1]: is a blocked cell (shelf or wall), got [0, 0]",
    ]
    text = ON_MAP.replace("[0, 0]", "[3, 9]")
    assert problems_of(tmp_path, text, monkeypatch) == [
        "x.yaml:6: layout.entrances[1]: is outside the 3 x 4 grid (rows 0-2, columns 0-3), "
        "got [3, 9]",
    ]


def test_missing_map_and_entrances(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    assert problems_of(tmp_path, ON_MAP, monkeypatch) == [
        "x.yaml:3: layout.map: is neither a file (floor.map does not exist) nor a shipped map "
        "(warehouse-10-20-10-2-1.map, warehouse-20-40-10-2-1.map), got 'floor.map'",
    ]
    text = ON_MAP.replace("  entrances:\n    - [1, 1]\n    - [0, 0]\n", "")
    assert problems_of(tmp_path, text, monkeypatch) == [
        "x.yaml:2: layout.entrances: is required with 'map' (a [row, col] list)",
    ]


def test_map_name_did_you_mean(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    text = ON_MAP.replace("floor.map", "warehouse-10-20-10-2.map")
    assert problems_of(tmp_path, text, monkeypatch) == [
        "x.yaml:3: layout.map: is neither a file (warehouse-10-20-10-2.map does not exist) "
        "nor a shipped map (warehouse-10-20-10-2-1.map, warehouse-20-40-10-2-1.map), "
        "got 'warehouse-10-20-10-2.map'. "
        "Did you mean 'warehouse-10-20-10-2-1.map'?",
    ]


def test_grid_with_entrances_list(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    text = TINY.replace("  grid: |", "  entrances: [[0, 2]]\n  grid: |")
    assert problems_of(tmp_path, text, monkeypatch) == [
        "x.yaml:3: layout.entrances: not allowed with 'grid'; mark the entrances with 'E' in it",
    ]


def test_yaml_tags_are_refused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    text = TINY + "description: !!python/object/apply:os.system ['echo unsafe']\n"
    assert problems_of(tmp_path, text, monkeypatch) == [
        "x.yaml:14: description: YAML tags are not supported, got !!python/object/apply:os.system",
    ]


def test_not_a_mapping(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    assert problems_of(tmp_path, "", monkeypatch) == [
        "x.yaml:1: (top): must be a mapping of scenario fields (name, layout, fleet, demand, "
        "...), got an empty file",
    ]


def test_unknown_policy_names(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, registry: None
) -> None:
    text = TINY + "dispatch: {policy: asnas_swap}\nnavigation:\n  policy: 'astar:depth=2'\n"
    assert problems_of(tmp_path, text, monkeypatch) == [
        "x.yaml:14: dispatch.policy: unknown dispatcher 'asnas_swap'. Did you mean 'asnas-swap'?",
        "x.yaml:16: navigation.policy: unknown navigator 'astar'. Available: 'shortest-path'.",
    ]
    text = TINY + "dispatch: {policy: 'asnas-swap:chaining=true'}\n"
    assert parse_scenario(text).dispatch.name == "asnas-swap"


def test_policy_names_unchecked_without_registry(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "policies.base", None)  # import raises ImportError
    assert parse_scenario(TINY + "dispatch: {policy: anything}\n").dispatch.policy == "anything"


def test_unknown_scenario_name(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    listing = (
        "Shipped scenarios: aisles, aisles-one-lane, breakdowns, charging, default, "
        "orders-from-csv, pick-station, "
        "seed-replica, "
        "seed-replica-congested, warehouse-10-20, warehouse-20-40; or give the path of a "
        "YAML file."
    )
    with pytest.raises(ScenarioError) as info:
        load_scenario("seed-replika")
    assert (
        str(info.value)
        == f"unknown scenario 'seed-replika'. Did you mean 'seed-replica'? {listing}"
    )
    with pytest.raises(ScenarioError) as info:
        load_scenario("scenarios/mine.yaml")
    assert str(info.value) == f"scenarios/mine.yaml: no such file. {listing}"


def test_shipped_file_name_and_local_file_win(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    assert load_scenario("seed-replica.yaml").name == "seed-replica"
    write(tmp_path, TINY, "seed-replica.yaml")
    local = load_scenario("seed-replica.yaml")
    assert local.name == "tiny" and local.source == "seed-replica.yaml"


# ------------------------------------------------------ overrides, output
def test_overrides() -> None:
    scenario = load_scenario("seed-replica", seed=7, horizon=600, days=2)
    assert (scenario.seed, scenario.horizon, scenario.days) == (7, 600, 2)
    assert scenario.build_layout().n_cells == 51
    assert scenario.source.endswith("seed-replica.yaml")
    assert load_scenario("seed-replica", seed=None).seed == 2019


def test_bad_override() -> None:
    with pytest.raises(ScenarioError) as info:
        load_scenario("seed-replica", days=0)
    (problem,) = info.value.problems
    assert problem.endswith("seed-replica.yaml: days (override): must be >= 1, got 0")


@pytest.mark.slow
@pytest.mark.parametrize("name", SHIPPED)
def test_round_trip(name: str) -> None:
    scenario = load_scenario(name)
    again = Scenario.model_validate(scenario.model_dump(mode="json"))
    assert again == scenario
    assert parse_scenario(scenario.to_yaml(), base_dir=scenario.base_dir) == scenario


def test_round_trip_of_explicit_cells_and_params(registry: None) -> None:
    # The stand-in registry knows no parameters, so any param round-trips.
    text = TINY.replace("cells: 2,", "cells: [[1, 0]],").replace("cells: 0.5,", "cells: [[2, 2]],")
    text += "dispatch:\n  policy: random\n  params: {k: 3, flag: true, rate: 0.5, mode: x}\n"
    scenario = parse_scenario(text)
    assert scenario.dispatch.params == {"k": 3, "flag": True, "rate": 0.5, "mode": "x"}
    assert parse_scenario(scenario.to_yaml()) == scenario
    assert Scenario.model_validate(scenario.to_yaml_dict()) == scenario


def test_json_schema() -> None:
    schema = scenario_json_schema()
    assert schema["$schema"].startswith("https://json-schema.org/")
    assert schema["title"] == "whsim scenario"
    assert set(schema["properties"]) == set(Scenario.model_fields)
    assert set(schema["properties"]) >= {
        "schema_version",
        "name",
        "description",
        "seed",
        "horizon",
        "days",
        "step_seconds",
        "layout",
        "fleet",
        "demand",
        "humans",
        "dispatch",
        "navigation",
    }
    assert schema["additionalProperties"] is False
    cells = schema["$defs"]["DemandClass"]["properties"]["cells"]
    assert len(cells["anyOf"]) == 3  # not oneOf: an integer is also a JSON number
