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

from __future__ import annotations

import difflib
import io
import math
import re
import sys
import warnings
from collections.abc import Mapping, Sequence
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Discriminator,
    Field,
    PrivateAttr,
    Tag,
    ValidationError,
    field_validator,
    model_validator,
)
from pydantic_core import PydanticCustomError
from ruamel.yaml import YAML
from ruamel.yaml.comments import CommentedMap, CommentedSeq, TaggedScalar
from ruamel.yaml.composer import ReusedAnchorWarning
from ruamel.yaml.error import YAMLError
from ruamel.yaml.events import (
    AliasEvent,
    MappingEndEvent,
    MappingStartEvent,
    ScalarEvent,
    SequenceEndEvent,
    SequenceStartEvent,
)
from ruamel.yaml.scalarstring import LiteralScalarString

from whsim.errors import ScenarioError, WhsimError, did_you_mean
from whsim.layout import UNREACHABLE, Layout, LayoutError, read_moving_ai_map

__all__ = [
    "DemandClass",
    "DemandSpec",
    "FleetSpec",
    "HumansSpec",
    "LayoutSpec",
    "PolicySpec",
    "Scenario",
    "load_scenario",
    "parse_scenario",
    "scenario_json_schema",
    "shipped_map",
    "shipped_scenarios",
]

Coord = tuple[int, int]
"""A ``[row, col]`` square of the grid (row 0 is the top row)."""

Where = tuple[str | int, ...]
"""Where a value sits in the scenario tree: keys and list indices."""

Problem = tuple[Where, str]
"""One thing wrong with a scenario: where, and the message."""

SHARE_TOLERANCE = 1e-6
"""How far the order shares of the demand classes may sum from 1."""

# ---------------------------------------------------------------- limits
# The ceilings of the table in the module docstring. Shipped scenarios use at
# most: a 2 KB file, depth 5, 200 values, 39,483 squares (123 x 321), 20
# entrances, 500 robots, 2 humans, 64,800 steps, 32.4 M robot-steps a day,
# 5 days and 144,000 orders a day.
MAX_FILE_BYTES = 1 << 20
"""Bytes of a scenario file or a ``layout.map`` file (read at most this plus one)."""
MAX_YAML_DEPTH = 32
"""Nesting of YAML mappings and lists (the YAML composer recurses per level)."""
MAX_YAML_VALUES = 20_000
"""YAML values (scalars, mappings, lists), an alias counting its anchor's values in full."""
MAX_GRID_CELLS = 250_000
"""Squares of the floor, rows x columns (free or not)."""
MAX_ENTRANCES = 100
"""Entrances (the layout keeps a distance field per entrance)."""
MAX_ROBOTS = 10_000
"""Robots; also at most the free cells of the floor."""
MAX_HUMANS = 10_000
"""Humans; also at most the free cells the robots leave."""
MAX_HORIZON = 10_000_000
"""Steps a day (116 days at one step per second); also bounds windows counted in steps."""
MAX_ROBOT_STEPS = 1_000_000_000
"""``horizon x fleet.robots``: robot moves simulated in a day."""
MAX_DAYS = 10_000
"""Days of a run."""
MAX_ORDERS_PER_DAY = 2_000_000
"""Expected orders a day, ``orders_per_hour x horizon x step_seconds / 3600``."""
MAX_STEP_SECONDS = 86_400.0
"""Seconds a step stands for."""
MAX_SEED = 2**64 - 1
"""The largest root seed."""
MAX_SHOWN_CELLS = 10
"""Cells a message lists before ``and N more``."""

_NO_VALUE = object()


# --------------------------------------------------------------- helpers
def _show(value: Any) -> str:
    """A value as the user would have written it in YAML, kept short."""
    if isinstance(value, bool):
        text = "true" if value else "false"
    elif isinstance(value, float) and not math.isfinite(value):
        text = ".nan" if math.isnan(value) else (".inf" if value > 0 else "-.inf")
    elif value is None:
        text = "null"
    elif isinstance(value, str):
        text = repr(value)
    elif isinstance(value, (list, tuple)):
        text = "[" + ", ".join(_show(v) for v in value) + "]"
    elif isinstance(value, Mapping):
        text = "{" + ", ".join(f"{k}: {_show(v)}" for k, v in value.items()) + "}"
    else:
        text = str(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _got(message: str, value: Any) -> str:
    return f"{message}, got {_show(value)}"


def _at(where: Where, message: str, value: Any = _NO_VALUE) -> Problem:
    """A problem at ``where``; with a value, the message ends ``, got <value>``."""
    return where, message if value is _NO_VALUE else _got(message, value)


def _dotted(where: Sequence[str | int]) -> str:
    """``('demand', 'classes', 0, 'cells')`` -> ``demand.classes[0].cells``."""
    text = ""
    for part in where:
        text += f"[{part}]" if isinstance(part, int) else (f".{part}" if text else str(part))
    return text or "(top)"


def _one_of(choices: Sequence[Any]) -> str:
    return ", ".join(_show(c) for c in choices)


def _invalid(problems: list[Problem]) -> PydanticCustomError:
    """One pydantic error that carries several located problems.

    A model's cross-field checks all run, so the user sees every problem at
    once; the loader unpacks ``problems`` and places each at its own line.
    """
    text = "; ".join(f"{_dotted(where)}: {message}" for where, message in problems)
    return PydanticCustomError("whsim", "{text}", {"text": text, "problems": problems})


def _largest_remainder(quotas: Sequence[float], seats: int) -> list[int]:
    """Round ``quotas`` to integers that sum to ``seats`` (Hamilton's method).

    Every quota gets its floor; the seats left over go to the largest
    remainders, the earlier quota first on a tie, so the rounding is
    deterministic (0.05/0.25/0.70 of 50 cells gives 3/12/35, as in the seed).
    """
    floors = [math.floor(q + 1e-9) for q in quotas]
    order = sorted(range(len(quotas)), key=lambda i: (-round(quotas[i] - floors[i], 9), i))
    for i in order[: max(seats - sum(floors), 0)]:
        floors[i] += 1
    return floors


def _check_param(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        raise PydanticCustomError("param_type", "must be a finite number")
    if isinstance(value, (str, int, float, bool)):
        return value
    raise PydanticCustomError("param_type", "must be a string, a number or true/false")


def _cells_kind(value: Any) -> str | None:
    # bool is an int in Python, but `cells: true` is a mistake, not one cell.
    if isinstance(value, bool):
        return None
    if isinstance(value, int):
        return "count"
    if isinstance(value, float):
        return "share"
    return "list" if isinstance(value, (list, tuple)) else None


def _any_of(schema: dict[str, Any]) -> None:
    # A JSON integer is also a JSON number, so `cells: 1` would match two
    # branches of pydantic's oneOf; the Python-side discriminator tells them apart.
    schema["anyOf"] = schema.pop("oneOf")


def _no_bool_int(value: Any) -> Any:
    # bool is an int in Python, but `horizon: true` is a mistake, not 1 step.
    if isinstance(value, bool):
        raise PydanticCustomError("int_type", "must be an integer")
    return value


def _no_bool_float(value: Any) -> Any:
    if isinstance(value, bool):
        raise PydanticCustomError("float_type", "must be a number")
    return value


Int = Annotated[int, BeforeValidator(_no_bool_int)]
"""An integer field: ``true`` and ``false`` are refused, never read as 1 and 0."""

Float = Annotated[float, BeforeValidator(_no_bool_float)]
"""A number field: ``true`` and ``false`` are refused (finiteness is the models' config)."""

Cell = tuple[Int, Int]
"""A ``[row, col]`` field (:data:`Coord`, with integers that are not booleans)."""

ParamValue = Annotated[str | int | float | bool, BeforeValidator(_check_param)]
"""A policy parameter: a string, a number or a boolean."""

CellsSpec = Annotated[
    Annotated[int, Field(ge=1, le=MAX_GRID_CELLS), Tag("count")]
    | Annotated[float, Field(gt=0, le=1), Tag("share")]
    | Annotated[list[Cell], Field(min_length=1), Tag("list")],
    Discriminator(
        _cells_kind,
        custom_error_type="cells_type",
        custom_error_message="must be a cell count (an integer >= 1), a share in (0, 1] "
        "or a list of [row, col] cells",
    ),
]
"""A demand class's cells: an exact count, a share of the demand cells, or a list."""


class _Spec(BaseModel):
    # allow_inf_nan=False: every float is finite (`.inf` steps or rates are mistakes).
    model_config = ConfigDict(
        extra="forbid",
        validate_assignment=True,
        use_attribute_docstrings=True,
        allow_inf_nan=False,
    )


# ---------------------------------------------------------------- models
class LayoutSpec(_Spec):
    """The floor plan: an inline ASCII grid or a Moving AI map with entrances.

    Exactly one of ``grid`` and ``map`` is given. A grid marks its entrances
    with ``E``; a map has no entrance symbol, so ``entrances`` lists them.
    """

    grid: str | None = None
    """ASCII rows: '.' free, '#' shelf or wall, 'E' entrance (several allowed)."""
    map: str | None = None
    """A Moving AI .map file, relative to the scenario's folder, or a shipped map's name."""
    entrances: list[Cell] | None = Field(default=None, max_length=MAX_ENTRANCES)
    """[row, col] of each entrance; required with 'map', not allowed with 'grid'."""

    @field_validator("grid")
    @classmethod
    def _grid_characters(cls, grid: str | None) -> str | None:
        if grid is None:
            return None
        # The same reading as Layout.from_ascii, so a grid that passes here builds.
        rows = [row.rstrip() for row in grid.strip("\n").splitlines()]
        while rows and not rows[-1]:
            rows.pop()
        if not rows:
            raise PydanticCustomError("grid", "the grid is empty")
        # Sizes first: the character checks below walk every square.
        width = max(len(row) for row in rows)
        if len(rows) * width > MAX_GRID_CELLS:
            raise PydanticCustomError(
                "grid",
                "must be <= {n} squares (rows x columns), got {r} x {c} = {rc}",
                {"n": MAX_GRID_CELLS, "r": len(rows), "c": width, "rc": len(rows) * width},
            )
        entrances = sum(row.count("E") for row in rows)
        if entrances > MAX_ENTRANCES:
            raise PydanticCustomError(
                "grid",
                "must have <= {n} entrances ('E'), got {e}",
                {"n": MAX_ENTRANCES, "e": entrances},
            )
        for r, row in enumerate(rows, start=1):
            bad = next((c for c, ch in enumerate(row, start=1) if ch not in ".#E"), None)
            if bad is not None:
                raise PydanticCustomError(
                    "grid",
                    "row {r}, column {c}: unknown character {ch}; "
                    "use '.' (free), '#' (shelf or wall) or 'E' (entrance)",
                    {"r": r, "c": bad, "ch": repr(row[bad - 1])},
                )
            if len(row) != len(rows[0]):
                raise PydanticCustomError(
                    "grid",
                    "row {r} has {n} characters but row 1 has {w}; "
                    "every row must have the same width",
                    {"r": r, "n": len(row), "w": len(rows[0])},
                )
        if not any("E" in row for row in rows):
            raise PydanticCustomError("grid", "the grid has no entrance; mark one with 'E'")
        # Canonical form (no blank edges, no trailing spaces), so that a dumped
        # and re-read scenario compares equal whatever block style wrote it.
        return "\n".join(rows)

    @model_validator(mode="after")
    def _grid_or_map(self) -> LayoutSpec:
        if self.grid is not None and self.map is not None:
            raise _invalid([_at((), "give either 'grid' or 'map', not both")])
        if self.grid is None and self.map is None:
            message = "give 'grid' (an ASCII floor plan) or 'map' (a Moving AI .map file)"
            raise _invalid([_at((), message)])
        if self.grid is not None and self.entrances is not None:
            message = "not allowed with 'grid'; mark the entrances with 'E' in it"
            raise _invalid([_at(("entrances",), message)])
        if self.map is not None and not self.entrances:
            raise _invalid([_at(("entrances",), "is required with 'map' (a [row, col] list)")])
        return self


class FleetSpec(_Spec):
    """The robots: how many, where they start, what they do when idle."""

    robots: Int = Field(ge=1, le=MAX_ROBOTS)
    """Number of robots."""
    capacity: Literal[1] = 1
    """Orders a robot carries at once."""
    start: list[Cell] | None = Field(default=None, max_length=MAX_ROBOTS)
    """[row, col] of each robot's start; default: the entrances, round-robin."""
    idle: Literal["stay", "return"] = "stay"
    """What an idle robot does: stay where it is, or return to its nearest entrance."""
    entrance_capacity: Int | None = Field(default=None, ge=1, le=MAX_ROBOTS)
    """Robots one entrance holds at a time; null means no limit."""
    patience: Int = Field(default=10, ge=1, le=MAX_HORIZON)
    """Steps blocked in a row before a robot side-steps (and a stall is counted)."""

    @field_validator("capacity", mode="before")
    @classmethod
    def _capacity_one(cls, value: Any) -> Any:
        if value != 1 or isinstance(value, bool):
            raise PydanticCustomError("capacity", "only capacity 1 is supported, as in the seed")
        return value

    @model_validator(mode="after")
    def _one_start_per_robot(self) -> FleetSpec:
        if self.start is not None and len(self.start) != self.robots:
            message = f"must list one cell per robot ({self.robots}), got {len(self.start)}"
            raise _invalid([_at(("start",), message)])
        return self


class DemandClass(_Spec):
    """A class of storage cells that shares one part of the orders.

    Orders of a class arrive at its cells; which cells belong to a class is
    drawn at random (``demand.reshuffle``) unless the class lists them.
    """

    name: str
    """Label used in reports."""
    cells: CellsSpec = Field(json_schema_extra=_any_of)
    """An exact count (int >= 1), a share of the demand cells (float in (0, 1]), or a list."""
    orders: Float = Field(ge=0)
    """This class's share of the orders; the shares of all classes sum to 1."""


class DemandSpec(_Spec):
    """Where and how often orders arrive."""

    orders_per_hour: Float = Field(ge=0)
    """Mean order arrival rate over the whole warehouse (per simulated hour)."""
    cells_from: Literal["all", "shelf-adjacent"] = "all"
    """Cells that receive orders: all free non-entrance cells, or those beside a blocked cell."""
    reshuffle: Literal["daily", "never"] = "daily"
    """Draw the classes' cells anew at the start of each day, or once for the run."""
    classes: list[DemandClass] = Field(min_length=1)
    """The demand classes."""

    @model_validator(mode="after")
    def _classes_agree(self) -> DemandSpec:
        problems: list[Problem] = []
        first: dict[str, int] = {}
        for i, cls in enumerate(self.classes):
            if cls.name in first:
                message = f"must be unique (class {first[cls.name]} has it too)"
                problems.append(_at(("classes", i, "name"), message, cls.name))
            first.setdefault(cls.name, i)

        total = sum(c.orders for c in self.classes)
        if abs(total - 1) > SHARE_TOLERANCE:
            n = len(self.classes)
            units = [c.orders / total * 1e4 if total > 0 else 1e4 / n for c in self.classes]
            hint = ", ".join(f"{u / 1e4:g}" for u in _largest_remainder(units, 10_000))
            message = f"the classes' orders must sum to 1 (e.g. {hint})"
            problems.append(_at(("classes",), message, float(f"{total:.6g}")))

        explicit = [isinstance(c.cells, list) for c in self.classes]
        if any(explicit) and not all(explicit):
            listed = self.classes[explicit.index(True)].name
            counted = self.classes[explicit.index(False)].name
            message = (
                "either every class lists its cells or none does; "
                f"{listed!r} lists cells, {counted!r} does not"
            )
            problems.append(_at(("classes",), message))
        elif all(explicit):
            owner: dict[Coord, str] = {}
            for i, cls in enumerate(self.classes):
                for j, cell in enumerate(cls.cells):  # type: ignore[arg-type]
                    if cell in owner:
                        message = f"is already a cell of class {owner[cell]!r}"
                        problems.append(_at(("classes", i, "cells", j), message, cell))
                    owner.setdefault(cell, cls.name)
        if problems:
            raise _invalid(problems)
        return self


class HumansSpec(_Spec):
    """People walking the floor: moving obstacles for the robots."""

    count: Int = Field(default=0, ge=0, le=MAX_HUMANS)
    """Number of humans."""
    motion: Literal["random-walk"] = "random-walk"
    """How they move."""
    start: list[Cell] | None = Field(default=None, max_length=MAX_HUMANS)
    """[row, col] of each human's start; default: drawn at random each day."""

    @model_validator(mode="after")
    def _one_start_per_human(self) -> HumansSpec:
        if self.start is not None and len(self.start) != self.count:
            message = f"must list one cell per human ({self.count}), got {len(self.start)}"
            raise _invalid([_at(("start",), message)])
        return self


class PolicySpec(_Spec):
    """A registered dispatcher or navigator, by name, with its parameters."""

    policy: str
    """Registry name (see `whsim policies`), optionally `NAME:key=value;...`."""
    params: dict[str, ParamValue] = {}
    """Keyword parameters passed to the policy."""

    @property
    def name(self) -> str:
        """The registry name: ``policy`` up to any ``:key=value`` part."""
        return self.policy.split(":", 1)[0]


class PickStationSpec(_Spec):
    """A robot-arm pick station at entrances (seed 002's KUKA, see :mod:`whsim.pickstation`).

    A loaded robot reaching one of these entrances dwells there for its order's
    handling time (the learned arm policy's actions to the item times
    ``seconds_per_action``) before the order counts as fulfilled. Needs torch
    (``pip install whsim[learn]``).
    """

    entrances: Literal["all"] | list[Cell] = "all"
    """The entrances with a station: all, or a [[row, col], ...] list of entrances."""
    seconds_per_action: Float = Field(default=0.5, gt=0, le=3600)
    """Simulated seconds per arm action (one 1-degree step of A1-A5)."""
    model: str = "default"
    """The arm policy file (REINFORCE or DQN .pt); default: the shipped project-4 model."""
    samples: Int = Field(default=200, ge=1, le=100_000)
    """Goal draws the policy is rolled out on to build the handling-time table."""


class Scenario(_Spec):
    """A complete, validated scenario.

    Two scenarios are equal when their fields are; where they were read from
    and the cached layout do not count. ``model_dump(mode="json")`` (or
    :meth:`to_yaml_dict`) parses back to an equal scenario.

    Invariants (once read by :func:`load_scenario` or :func:`parse_scenario`,
    or once :meth:`build_layout` has returned): the entrances, start cells and
    explicit demand cells are free cells of the layout, and the classes' cell
    counts fit in the demand cells.
    """

    schema_version: Literal[1] = 1
    """Version of this file format."""
    name: str
    """Scenario name; a shipped scenario's file name is its name."""
    description: str = ""
    """One or two lines for reports."""
    seed: Int = Field(default=0, ge=0, le=MAX_SEED)
    """Root of every random stream (arrivals, classes, humans, policies)."""
    horizon: Int = Field(default=64_800, ge=1, le=MAX_HORIZON)
    """Steps per day (64,800 = 18 hours at one step per second)."""
    days: Int = Field(default=1, ge=1, le=MAX_DAYS)
    """Days to simulate; day k uses child k of the seed."""
    step_seconds: Float = Field(default=1.0, gt=0, le=MAX_STEP_SECONDS)
    """Simulated seconds per step."""
    layout: LayoutSpec
    """The floor plan."""
    fleet: FleetSpec
    """The robots."""
    demand: DemandSpec
    """The orders."""
    humans: HumansSpec = HumansSpec()
    """People on the floor."""
    dispatch: PolicySpec = PolicySpec(policy="asnas-swap")
    """Who serves which order."""
    navigation: PolicySpec = PolicySpec(policy="shortest-path")
    """Which move each robot makes."""
    pick_station: PickStationSpec | None = None
    """Optional arm pick station at entrances (handling time per order); null: none."""
    gridlock_window: Int = Field(default=300, ge=1, le=MAX_HORIZON)
    """Steps a robot with work must stand still at the end of a day to count as frozen."""

    @model_validator(mode="after")
    def _within_budget(self) -> Scenario:
        # Products of fields that are each in range: what a day costs.
        problems: list[Problem] = []
        steps = self.horizon * self.fleet.robots
        if steps > MAX_ROBOT_STEPS:
            message = (
                f"horizon x fleet.robots (robot-steps a day) must be <= {MAX_ROBOT_STEPS}, "
                f"got {self.horizon} x {self.fleet.robots} = {steps}"
            )
            problems.append(_at(("horizon",), message))
        orders = self.demand.orders_per_hour * self.horizon * self.step_seconds / 3600
        if orders > MAX_ORDERS_PER_DAY:
            message = (
                "expected orders a day (orders_per_hour x horizon x step_seconds / 3600) "
                f"must be <= {MAX_ORDERS_PER_DAY}, got {orders:.6g}"
            )
            problems.append(_at(("demand", "orders_per_hour"), message))
        if problems:
            raise _invalid(problems)
        return self

    _source: str = PrivateAttr(default="<scenario>")
    _base_dir: Path | None = PrivateAttr(default=None)
    _lines: dict[Where, int] | None = PrivateAttr(default=None)
    _layout: tuple[Any, Layout] | None = PrivateAttr(default=None)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Scenario):
            return NotImplemented
        return self.__dict__ == other.__dict__

    __hash__ = None  # type: ignore[assignment]  # mutable, like any BaseModel

    @property
    def source(self) -> str:
        """The file (as the user named it) or label the scenario was read from."""
        return self._source

    @property
    def base_dir(self) -> Path | None:
        """The folder a relative ``layout.map`` is looked up in (None: the cwd)."""
        return self._base_dir

    # ------------------------------------------------------------- layout
    def build_layout(self) -> Layout:
        """The :class:`Layout` of ``layout``, built and checked once, then cached.

        Raises:
            ScenarioError: The map is missing or unreadable, or a cell named by
                the scenario (entrance, start, demand cell) is not usable.
        """
        key = (self.layout.model_dump_json(), self._base_dir)
        if self._layout is not None and self._layout[0] == key:
            return self._layout[1]
        layout, problems = _build_and_check(self)
        if problems or layout is None:
            raise ScenarioError(_format(problems, self._source, self._lines))
        self._layout = (key, layout)
        return layout

    @property
    def layout_obj(self) -> Layout:
        """Same as :meth:`build_layout`."""
        return self.build_layout()

    def demand_cells(self, layout: Layout | None = None) -> np.ndarray:
        """Sorted ids of the cells that can receive orders.

        Free, non-entrance cells; with ``cells_from: shelf-adjacent`` only those
        with a blocked 4-neighbour inside the grid (the grid's edge is no shelf).
        """
        layout = layout if layout is not None else self.build_layout()
        eligible = ~layout.is_entrance
        if self.demand.cells_from == "shelf-adjacent":
            blocked = np.pad(~layout.free, 1, constant_values=False)
            beside = blocked[:-2, 1:-1] | blocked[2:, 1:-1] | blocked[1:-1, :-2] | blocked[1:-1, 2:]
            eligible &= beside[layout.coords[:, 0], layout.coords[:, 1]]
        return np.flatnonzero(eligible).astype(np.int64)

    @property
    def explicit_cells(self) -> bool:
        """True when every demand class lists its cells (they are never drawn)."""
        return isinstance(self.demand.classes[0].cells, list)

    def class_cell_counts(self, layout: Layout | None = None) -> list[int] | None:
        """Number of demand cells of each class; None when the classes list their cells.

        Shares become counts over ``len(demand_cells)`` by largest-remainder
        rounding, so shares summing to 1 use every demand cell.
        """
        if self.explicit_cells:
            return None
        n = len(self.demand_cells(layout))
        shares = [c.cells for c in self.demand.classes if isinstance(c.cells, float)]
        rounded = iter(_largest_remainder([s * n for s in shares], round(sum(shares) * n)))
        return [c.cells if isinstance(c.cells, int) else next(rounded) for c in self.demand.classes]

    def explicit_class_cells(self, layout: Layout | None = None) -> list[np.ndarray] | None:
        """Cell ids of each class, in the listed order; None when they are drawn."""
        if not self.explicit_cells:
            return None
        layout = layout if layout is not None else self.build_layout()
        return [
            np.array([layout.cell_at(r, c) for r, c in cls.cells], dtype=np.int64)  # type: ignore[union-attr]
            for cls in self.demand.classes
        ]

    # ------------------------------------------------------------- output
    def to_yaml_dict(self) -> dict[str, Any]:
        """Plain data (lists, not tuples) that parses back to an equal scenario.

        An unset optional ``pick_station`` is left out (files without one stay unchanged).
        """
        data = self.model_dump(mode="json")
        if data.get("pick_station") is None:
            data.pop("pick_station", None)
        return data

    def to_yaml(self) -> str:
        """The scenario as YAML text, the grid as a literal block."""
        data = self.to_yaml_dict()
        data["layout"] = {k: v for k, v in data["layout"].items() if v is not None}
        if "grid" in data["layout"]:
            data["layout"]["grid"] = LiteralScalarString(data["layout"]["grid"] + "\n")
        yaml = YAML(typ="rt")
        yaml.width = 4096  # never wrap inside a [row, col] pair
        out = io.StringIO()
        yaml.dump(_flow_lists(data), out)
        return out.getvalue()


def _flow_lists(node: Any) -> Any:
    """Lists of scalars or of [row, col] pairs on one line, the rest in blocks."""
    if isinstance(node, dict):
        return {k: _flow_lists(v) for k, v in node.items()}
    if not isinstance(node, list):
        return node
    seq = CommentedSeq(_flow_lists(v) for v in node)
    if all(not isinstance(v, dict) for v in node):
        seq.fa.set_flow_style()
    return seq


# -------------------------------------------------------------- shipped
def _data_dir(kind: str) -> Path:
    """``whsim/data/<kind>``: shipped scenarios and maps are package data."""
    try:
        root = resources.files("whsim")
    except (TypeError, NotADirectoryError):  # whsim imported as a namespace package
        root = Path(__file__).parent
    return Path(str(root / "data" / kind))


def shipped_scenarios() -> list[str]:
    """Names of the scenarios shipped with whsim, sorted."""
    return sorted(p.stem for p in _data_dir("scenarios").glob("*.yaml"))


def _shipped_maps() -> list[str]:
    return sorted(p.name for p in _data_dir("maps").glob("*.map"))


def shipped_map(name: str) -> Path:
    """Path of a shipped Moving AI map, by file name (``.map`` optional).

    Raises:
        ScenarioError: No shipped map has that name.
    """
    file = name if name.endswith(".map") else f"{name}.map"
    maps = _shipped_maps()
    if file not in maps:
        hint = did_you_mean(file, maps)
        raise ScenarioError(f"unknown map {name!r}.{hint} Shipped maps: {', '.join(maps)}")
    return _data_dir("maps") / file


def _resolve_map(name: str, base_dir: Path | None) -> Path | str:
    """The map file for ``layout.map``, or a message saying why there is none."""
    path = Path(name).expanduser()
    if not path.is_absolute():
        path = (base_dir or Path.cwd()) / path
    if path.is_file():
        return path
    maps = _shipped_maps()
    if Path(name).name == name and name in maps:
        return _data_dir("maps") / name
    looked = (base_dir or Path()) / name
    message = f"is neither a file ({looked} does not exist) nor a shipped map ({', '.join(maps)})"
    hint = did_you_mean(Path(name).name, maps)
    return _got(message, name) + (f".{hint}" if hint else "")


# --------------------------------------------------- layout-level checks
def _build_and_check(sc: Scenario) -> tuple[Layout | None, list[Problem]]:
    """Build the layout and check every cell the scenario names against it."""
    spec = sc.layout
    if spec.grid is not None:
        # LayoutSpec checked the grid's characters and its E's: this builds.
        layout = Layout.from_ascii(spec.grid, name=sc.name)
    else:
        path = _resolve_map(str(spec.map), sc.base_dir)
        if isinstance(path, str):
            return None, [_at(("layout", "map"), path)]
        size = path.stat().st_size
        if size > MAX_FILE_BYTES:
            message = f"the map file must be <= {MAX_FILE_BYTES} bytes, got {size}"
            return None, [_at(("layout", "map"), message)]
        try:
            free = read_moving_ai_map(path)
        except LayoutError as exc:
            return None, [_at(("layout", "map"), str(exc))]
        except ValueError as exc:  # not UTF-8 text, say
            return None, [_at(("layout", "map"), f"{path}: not a Moving AI map ({exc})")]
        if free.size > MAX_GRID_CELLS:
            rows, cols = free.shape
            message = (
                f"must be <= {MAX_GRID_CELLS} squares (rows x columns), "
                f"got {rows} x {cols} = {free.size}"
            )
            return None, [_at(("layout", "map"), message)]
        entrances = spec.entrances or []
        problems = _cell_problems(free, entrances, ("layout", "entrances"), "entrance")
        if problems:
            return None, problems
        try:
            layout = Layout(free, entrances, name=sc.name)
        except LayoutError as exc:
            return None, [_at(("layout", "map"), str(exc))]
    problems = (
        _crowd_problems(sc, layout) + _demand_problems(sc, layout) + _station_problems(sc, layout)
    )
    # Reachability needs valid start and demand cells, so it comes last.
    return layout, problems or _reach_problems(sc, layout)


def _cells_text(cells: Sequence[Coord]) -> str:
    """``(1, 2), (3, 4) and 5 more``: at most :data:`MAX_SHOWN_CELLS` cells."""
    shown = ", ".join(f"({r}, {c})" for r, c in cells[:MAX_SHOWN_CELLS])
    more = len(cells) - MAX_SHOWN_CELLS
    return shown + (f" and {more} more" if more > 0 else "")


def _reach_problems(sc: Scenario, layout: Layout) -> list[Problem]:
    """Entrances walled in, and demand cells no robot reaches from an entrance.

    Either loses orders silently: an order on a cell no robot reaches waits
    all day, and a robot on a walled-in entrance never leaves it. Robots move
    in the static layout's 4-neighbourhood, so reachability is its connected
    components (humans only ever block a cell for a while).
    """
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import connected_components

    n = layout.n_cells
    moves = layout.neighbors
    src = np.repeat(np.arange(n), moves.shape[1])
    dst = moves.ravel()
    ok = dst >= 0
    graph = csr_matrix((np.ones(int(ok.sum()), dtype=np.int8), (src[ok], dst[ok])), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    coords = [(int(r), int(c)) for r, c in layout.coords.tolist()]
    floor: Where = ("layout", "grid") if sc.layout.grid is not None else ("layout", "map")
    problems: list[Problem] = []

    with_floor = np.zeros(int(label.max()) + 1, dtype=bool)
    with_floor[label[~layout.is_entrance]] = True
    walled = [int(e) for e in layout.entrances if not with_floor[label[e]]]
    if walled:
        cells = _cells_text([coords[e] for e in walled])
        message = (
            f"entrances walled in (no other free cell reaches them): {cells}; "
            "open a neighbouring cell or remove the entrance"
        )
        if sc.layout.grid is not None:
            problems.append(_at(floor, message))
        else:
            listed = [int(e) for e in layout.entrances]
            for e in walled[:MAX_SHOWN_CELLS]:
                message = "is walled in (no other free cell reaches it); open a neighbouring cell"
                problems.append(_at(("layout", "entrances", listed.index(e)), message, coords[e]))

    # A robot serves the cells of its component, and only where it holds an entrance.
    if sc.fleet.start is not None:
        starts = np.array([layout.cell_at(r, c) for r, c in sc.fleet.start], dtype=np.int64)
    else:  # round-robin over the listed entrances, as the engine places them
        starts = layout.entrances[: sc.fleet.robots]
    with_entrance = np.zeros_like(with_floor)
    with_entrance[label[layout.entrances]] = True
    for i, cell in enumerate(starts.tolist() if sc.fleet.start is not None else []):
        if not with_entrance[label[cell]]:
            message = "is a cell from which no entrance is reachable; the robot could never deliver"
            problems.append(_at(("fleet", "start", i), message, list(coords[cell])))
    served = np.zeros_like(with_floor)
    served[label[starts]] = True
    served &= with_entrance
    explicit = sc.explicit_class_cells(layout)
    demand = np.concatenate(explicit) if explicit is not None else sc.demand_cells(layout)
    lost = demand[~served[label[demand]]]
    unreachable = lost[layout.entrance_distance[lost] >= UNREACHABLE]
    if len(unreachable):
        block = "with '#'" if sc.layout.grid is not None else "in the map"
        cells = _cells_text([coords[c] for c in unreachable.tolist()])
        message = (
            f"demand cells no entrance reaches (every order there is lost): {cells}; "
            f"open a path to them or block them {block}"
        )
        problems.append(_at(floor, message))
    unstaffed = lost[layout.entrance_distance[lost] < UNREACHABLE]
    if len(unstaffed):
        cells = _cells_text([coords[c] for c in unstaffed.tolist()])
        message = (
            f"demand cells no robot reaches from an entrance (every order there is lost): "
            f"{cells}; start a robot in their part of the floor"
        )
        where: Where = ("fleet", "start" if sc.fleet.start is not None else "robots")
        problems.append(_at(where, message))
    return problems


def _station_problems(sc: Scenario, layout: Layout) -> list[Problem]:
    """``pick_station.entrances`` that are not entrances of the layout."""
    station = sc.pick_station
    if station is None or station.entrances == "all":
        return []
    entrances = {tuple(int(v) for v in layout.coords[e]) for e in layout.entrances}
    problems = []
    for i, cell in enumerate(station.entrances):
        if (int(cell[0]), int(cell[1])) not in entrances:
            message = (
                f"is not an entrance; the entrances are {[list(e) for e in sorted(entrances)]}"
            )
            problems.append(_at(("pick_station", "entrances", i), message, list(cell)))
    return problems


def _cell_problems(
    free: np.ndarray, cells: Sequence[Coord], where: Where, what: str, shareable: Sequence = ()
) -> list[Problem]:
    """Cells outside the grid, on blocked squares, or given twice.

    Robots may share a start cell only on an entrance (``shareable``); two
    entrances, or two humans, are never the same cell.
    """
    rows, cols = free.shape
    problems: list[Problem] = []
    seen: dict[Coord, int] = {}
    for i, (r, c) in enumerate(cells):
        if not (0 <= r < rows and 0 <= c < cols):
            message = (
                f"is outside the {rows} x {cols} grid (rows 0-{rows - 1}, columns 0-{cols - 1})"
            )
        elif not free[r, c]:
            message = "is a blocked cell (shelf or wall)"
        elif (r, c) in seen and (r, c) not in shareable:
            message = f"is already the cell of {what} {seen[(r, c)]}"
        else:
            seen.setdefault((r, c), i)
            continue
        problems.append(_at((*where, i), message, [r, c]))
    return problems


def _crowd_problems(sc: Scenario, layout: Layout) -> list[Problem]:
    """Robots' and humans' start cells, and whether they all fit on the floor.

    Humans never start on an entrance or on a robot: they are obstacles, and
    a robot must be able to leave its start.
    """
    fleet, humans = sc.fleet, sc.humans
    entrances = [(int(r), int(c)) for r, c in layout.coords[layout.entrances]]
    room = layout.n_cells - len(entrances)  # free cells that are not entrances
    problems: list[Problem] = []
    if fleet.robots > layout.n_cells:
        # Also what keeps the engine's default start list (and the fleet) small.
        message = f"must be <= {layout.n_cells}, the free cells of the floor"
        return [_at(("fleet", "robots"), message, fleet.robots)]
    if fleet.start is not None:
        problems += _cell_problems(layout.free, fleet.start, ("fleet", "start"), "robot", entrances)
        robot_cells = set(fleet.start)
        off_entrance = len(robot_cells - set(entrances))
    else:
        robot_cells = set(entrances)
        # Robots the entrances cannot hold start beside them (as the engine does).
        held = (fleet.entrance_capacity or fleet.robots) * len(entrances)
        off_entrance = max(fleet.robots - held, 0)
        if off_entrance > room:
            message = (
                f"must fit on the floor: the {len(entrances)} entrance(s) hold {held} "
                f"and {room} other cells are free"
            )
            problems.append(_at(("fleet", "robots"), message, fleet.robots))
    if humans.start is not None:
        problems += _cell_problems(layout.free, humans.start, ("humans", "start"), "human")
        for i, cell in enumerate(humans.start):
            if cell in entrances or cell in robot_cells:
                what = "an entrance" if cell in entrances else "a robot's start cell"
                message = f"is {what}; humans start on other free cells"
                problems.append(_at(("humans", "start", i), message, list(cell)))
    elif off_entrance <= room < humans.count + off_entrance:
        message = f"must be <= {room - off_entrance}, the free cells left for humans"
        problems.append(_at(("humans", "count"), message, humans.count))
    return problems


def _demand_problems(sc: Scenario, layout: Layout) -> list[Problem]:
    """Explicit class cells that cannot receive orders; counts that do not fit."""
    demand = sc.demand_cells(layout)
    n = len(demand)
    if n == 0:
        message = "no free, non-entrance cell can receive orders"
        return [_at(("demand", "cells_from"), message, sc.demand.cells_from)]
    problems: list[Problem] = []
    if sc.explicit_cells:
        eligible = set(demand.tolist())
        kind = f"a free, non-entrance cell, cells_from: {sc.demand.cells_from}"
        for i, cls in enumerate(sc.demand.classes):
            for j, (r, c) in enumerate(cls.cells):  # type: ignore[misc, arg-type]
                if layout.cell_at(r, c) not in eligible:
                    message = f"is not a demand cell ({kind})"
                    problems.append(_at(("demand", "classes", i, "cells", j), message, [r, c]))
        return problems
    counts = sc.class_cell_counts(layout) or []
    if sum(counts) > n:
        message = f"the classes' cells must fit in the {n} demand cells, got {sum(counts)}"
        problems.append(_at(("demand", "classes"), message))
    for i, (cls, count) in enumerate(zip(sc.demand.classes, counts, strict=True)):
        if count == 0:
            message = f"gives this class none of the {n} demand cells; use at least {1 / n:.2g}"
            problems.append(_at(("demand", "classes", i, "cells"), message, cls.cells))
    return problems


def _policy_problems(sc: Scenario) -> list[Problem]:
    """Dispatcher and navigator names the policy registry does not know."""
    try:
        from policies.base import available_dispatchers, available_navigators
    except ImportError:  # the registry is optional for reading scenarios
        return []
    problems: list[Problem] = []
    for field, kind, registry in (
        ("dispatch", "dispatcher", available_dispatchers),
        ("navigation", "navigator", available_navigators),
    ):
        name, known = getattr(sc, field).name, registry()
        if name not in known:
            hint = did_you_mean(name, known) or f" Available: {_one_of(sorted(known))}."
            problems.append(_at((field, "policy"), f"unknown {kind} {name!r}.{hint}"))
        else:
            problems += _param_problems(getattr(sc, field), field, kind)
    return problems


def _param_problems(spec: PolicySpec, field: str, kind: str) -> list[Problem]:
    """``params`` keys (and ``policy: NAME:key=value`` keys) the policy does not accept.

    Caught here, at the key's line, instead of when the run builds the policy.
    """
    try:
        from policies.base import policy_params

        accepted = list(policy_params(kind, spec.name))
    except (ImportError, WhsimError):  # no registry, or a policy needing an extra
        return []
    listed = ", ".join(accepted) or "none"
    inline = [item.partition("=")[0].strip() for item in spec.policy.partition(":")[2].split(";")]
    problems: list[Problem] = []
    for key, where in [
        *((k, (field, "params", k)) for k in spec.params),
        *((k, (field, "policy")) for k in inline if k),
    ]:
        if key not in accepted:
            match = difflib.get_close_matches(key, accepted, n=1, cutoff=0.5)
            hint = f"did you mean {match[0]!r}?" if match else f"its parameters: {listed}"
            message = f"{kind} {spec.name!r} has no parameter {key!r}; {hint}"
            problems.append(_at(where, message))
    if problems:
        return problems
    try:  # values: types and ranges (epsilon in [0, 1], ...), at the policy's line
        from policies.base import check_policy_params, parse_policy_spec

        check_policy_params(kind, parse_policy_spec(spec.policy, spec.params))
    except ImportError:
        pass
    except WhsimError as exc:
        problems.append(_at((field, "policy"), str(exc)))
    return problems


# ------------------------------------------------------ YAML and errors
def _read_yaml(text: str, source: str) -> tuple[Any, dict[Where, int]]:
    """Parse YAML as plain data and index each value's line (1-based).

    Plain data only: mappings, lists, strings, numbers, booleans and null. A
    tag (``!!python/object``, ``!foo``) is refused, never constructed.

    Returns:
        The data and each value's line: a scalar's own line, a mapping's or
        list's key line, a list item's line.
    """
    _check_size(text, source)
    try:
        with warnings.catch_warnings():
            # A redefined anchor is valid YAML; ruamel's warning would only be noise on stderr.
            warnings.simplefilter("ignore", ReusedAnchorWarning)
            doc = YAML(typ="rt").load(text)
    except (RecursionError, ValueError) as exc:
        # Python refuses to read integers of more than sys.get_int_max_str_digits().
        digits = sys.get_int_max_str_digits()
        huge = re.search(rf"\d{{{digits + 1},}}", text) if digits else None
        if huge is not None:
            line = text.count("\n", 0, huge.start()) + 1
            message = f"numbers must have <= {digits} digits, got {huge.end() - huge.start()}"
        else:
            line, message = 1, f"cannot be read: {str(exc).splitlines()[0] if str(exc) else exc!r}"
        raise ScenarioError(f"{source}:{line}: (yaml): {message}") from None
    except YAMLError as exc:
        mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
        line = mark.line + 1 if mark is not None else 1
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ScenarioError(f"{source}:{line}: YAML syntax error: {problem}") from None
    lines: dict[Where, int] = {(): doc.lc.line + 1 if isinstance(doc, CommentedMap) else 1}
    tagged: list[Problem] = []
    data = _plain(doc, (), lines, tagged)
    if tagged:
        raise ScenarioError(_format(tagged, source, lines))
    return data, lines


def _check_size(text: str, source: str) -> None:
    """Refuse YAML nested or expanding past the limits, before it is composed.

    One pass over the parser's events, which keeps no tree and stops at the
    first limit passed: the composer recurses per nesting level, and an
    alias is a reference that the plain copy expands, so a file of a few
    lines of aliases (a billion laughs) would otherwise grow without bound.
    A syntax error is left to the real load, which reports it.

    Raises:
        ScenarioError: At the line where a limit was passed.
    """
    if len(text) > MAX_FILE_BYTES:
        message = f"(file): size must be <= {MAX_FILE_BYTES} bytes, got {len(text)}"
        raise ScenarioError(f"{source}:1: {message}")
    depth = values = 0
    sizes: dict[Any, int] = {}  # anchor -> values it expands to
    open_: list[tuple[Any, int]] = []  # collections being read: (anchor, values before)
    line = 1
    try:
        for event in YAML(typ="safe", pure=True).parse(text):
            line = event.start_mark.line + 1 if event.start_mark is not None else line
            if isinstance(event, (MappingStartEvent, SequenceStartEvent)):
                depth, values = depth + 1, values + 1
                open_.append((event.anchor, values - 1))
                if depth > MAX_YAML_DEPTH:
                    message = f"nesting must be <= {MAX_YAML_DEPTH} levels deep, got {depth}"
                    raise ScenarioError(f"{source}:{line}: (yaml): {message}")
            elif isinstance(event, (MappingEndEvent, SequenceEndEvent)):
                depth -= 1
                anchor, before = open_.pop()
                if anchor is not None:
                    sizes[anchor] = values - before
            elif isinstance(event, ScalarEvent):
                values += 1
                if event.anchor is not None:
                    sizes[event.anchor] = 1
            elif isinstance(event, AliasEvent):
                if any(anchor == event.anchor for anchor, _ in open_):
                    message = (
                        f"alias *{event.anchor} is inside its own anchor; "
                        "recursive structures are not supported"
                    )
                    raise ScenarioError(f"{source}:{line}: (yaml): {message}")
                values += sizes.get(event.anchor, 1)
            if values > MAX_YAML_VALUES:
                message = (
                    f"values must be <= {MAX_YAML_VALUES} (an alias counts its anchor's "
                    f"values each time), got {values} by this line"
                )
                raise ScenarioError(f"{source}:{line}: (yaml): {message}")
    except (YAMLError, ValueError):
        return


def _plain(node: Any, where: Where, lines: dict[Where, int], tagged: list[Problem]) -> Any:
    """ruamel's round-trip nodes as builtins, recording lines and tags on the way."""
    tag = getattr(node, "tag", None)
    if isinstance(node, TaggedScalar) or getattr(tag, "value", None) is not None:
        shown = str(tag.value).replace("tag:yaml.org,2002:", "!!")
        tagged.append(_at(where, "YAML tags are not supported", _Raw(shown)))
        return None
    if isinstance(node, CommentedMap):
        out = {}
        for key in node:
            child, at = node[key], (*where, str(key))
            nested = isinstance(child, (CommentedMap, CommentedSeq))
            mark = node.lc.key(key) if nested else node.lc.value(key)
            lines[at] = mark[0] + 1 if mark else lines[where]
            out[str(key)] = _plain(child, at, lines, tagged)
        return out
    if isinstance(node, CommentedSeq):
        items = []
        for i, child in enumerate(node):
            mark = node.lc.item(i)
            lines[(*where, i)] = mark[0] + 1 if mark else lines[where]
            items.append(_plain(child, (*where, i), lines, tagged))
        return items
    for kind in (bool, int, float, str):  # ruamel's Scalar* subclasses -> builtins
        if isinstance(node, kind):
            return kind(node)
    return node


class _Raw(str):
    """A value shown as is in a message (no quotes)."""

    def __repr__(self) -> str:
        return str(self)


def _format(problems: list[Problem], source: str, lines: dict[Where, int] | None) -> list[str]:
    """``source:line: dotted.path: message`` for each problem, in file order.

    A missing key has no line of its own; it is placed at its parent's.
    """
    located = []
    for where, message in problems:
        line = None
        if lines is not None:
            line = next(
                lines[where[:end]] for end in range(len(where), -1, -1) if where[:end] in lines
            )
        prefix = source if line is None else f"{source}:{line}"
        located.append((line or 0, f"{prefix}: {_dotted(where)}: {message}"))
    return [text for _, text in sorted(located, key=lambda item: item[0])]


_TYPE_WORDS = {
    "int": "an integer",
    "float": "a number",
    "str": "a string",
    "string": "a string",
    "bool": "true or false",
    "list": "a list",
    "dict": "a mapping",
    "tuple": "a [row, col] pair",
    "model": "a mapping of fields",
}
_BOUNDS = {
    "greater_than_equal": ">=",
    "greater_than": ">",
    "less_than_equal": "<=",
    "less_than": "<",
}


def _translate(error: Mapping[str, Any], data: Any) -> list[Problem]:
    """A pydantic error as located problems in plain words."""
    kind, ctx, value = error["type"], error.get("ctx") or {}, error["input"]
    where = _data_path(error["loc"], data)
    if kind == "whsim":
        return [((*where, *inner), message) for inner, message in ctx["problems"]]
    if kind == "missing":
        return [_at(where, "is required")]
    if kind == "extra_forbidden":
        fields = _fields_at(where[:-1])
        match = difflib.get_close_matches(str(where[-1]), fields, n=1, cutoff=0.5)
        hint = f"did you mean {match[0]!r}?" if match else f"expected one of {_one_of(fields)}"
        return [_at(where, f"unknown field; {hint}")]
    if kind in _BOUNDS:
        bound = next(iter(ctx.values()))
        if isinstance(bound, float) and bound.is_integer():
            bound = int(bound)  # `must be > 0`, as the user would write it
        return [_at(where, f"must be {_BOUNDS[kind]} {bound}", value)]
    if kind == "literal_error":
        expected = ctx["expected"].replace(" or ", ", ")
        return [_at(where, f"must be {'one of ' if ',' in expected else ''}{expected}", value)]
    if kind == "finite_number":
        return [_at(where, "must be a finite number", value)]
    pair = bool(where) and isinstance(where[-1], int)  # a [row, col] item of a list
    if kind == "too_long" and not pair:
        message = f"must have <= {ctx['max_length']} items"
        return [_at(where, message, _Raw(str(ctx.get("actual_length", "more"))))]
    if kind in ("too_short", "too_long"):
        # A list field (`classes: []`), or a cell with the wrong count of numbers.
        empty = isinstance(where[-1], str) if where else True
        return [_at(where, "must not be empty" if empty else "must be a [row, col] pair", value)]
    base = kind.split("_")[0]
    if base in _TYPE_WORDS and kind.endswith(("_type", "_parsing", "_from_float")):
        word = "an integer" if kind == "int_from_float" else _TYPE_WORDS[base]
        return [_at(where, f"must be {word}", value)]
    if kind in ("cells_type", "param_type", "capacity"):
        return [_at(where, error["msg"], value)]
    return [_at(where, error["msg"][0].lower() + error["msg"][1:])]


def _data_path(loc: Sequence[str | int], data: Any) -> Where:
    """Follow pydantic's ``loc`` through the data, dropping union tags.

    Keys of mappings (present or missing) and indices of lists are kept; a
    string that meets a scalar or a list is a union member's tag.
    """
    path: list[str | int] = []
    node = data
    for part in loc:
        if isinstance(node, dict):
            path.append(part)
            node = node.get(part)
        elif isinstance(node, list) and isinstance(part, int):
            path.append(part)
            node = node[part] if 0 <= part < len(node) else None
    return tuple(path)


def _fields_at(where: Where) -> list[str]:
    """Field names of the model at ``where`` in a scenario (for did-you-mean)."""
    model: type[BaseModel] = Scenario
    for part in where:
        if isinstance(part, int):
            continue
        field = model.model_fields.get(str(part))
        annotation = field.annotation if field is not None else None
        inner = [annotation, *getattr(annotation, "__args__", ())]
        models = [t for t in inner if isinstance(t, type) and issubclass(t, BaseModel)]
        if not models:
            return []
        model = models[0]
    return list(model.model_fields)


def _validate(data: Any, source: str, lines: dict[Where, int]) -> Scenario:
    if not isinstance(data, dict):
        what = "an empty file" if data is None else _show(data)
        raise ScenarioError(
            f"{source}:1: (top): must be a mapping of scenario fields "
            f"(name, layout, fleet, demand, ...), got {what}"
        )
    try:
        return Scenario.model_validate(data)
    except ValidationError as exc:
        problems = [p for err in exc.errors() for p in _translate(err, data)]
        unique = list(dict.fromkeys(problems))  # a union can repeat one problem
        raise ScenarioError(_format(unique, source, lines)) from None


# ------------------------------------------------------------ public API
def parse_scenario(
    text: str, source: str = "<string>", base_dir: str | Path | None = None
) -> Scenario:
    """Read and fully check a scenario from YAML text.

    Args:
        text: The YAML document.
        source: How to name the text in messages (the path as the user gave it).
        base_dir: Folder a relative ``layout.map`` is relative to (default: cwd).

    Raises:
        ScenarioError: With one ``source:line: field: message`` per problem.
    """
    data, lines = _read_yaml(text, source)
    scenario = _validate(data, source, lines)
    scenario._source = source
    scenario._base_dir = Path(base_dir) if base_dir is not None else None
    scenario._lines = lines
    try:
        scenario.build_layout()
        problems: list[str] = []
    except ScenarioError as exc:
        problems = exc.problems
    problems += _format(_policy_problems(scenario), source, lines)
    if problems:
        raise ScenarioError(problems)
    return scenario


def load_scenario(
    source: str | Path,
    *,
    seed: int | None = None,
    horizon: int | None = None,
    days: int | None = None,
) -> Scenario:
    """Load a scenario file or a shipped scenario by name, with optional overrides.

    Args:
        source: A YAML file, or a shipped scenario's name (``seed-replica``).
        seed: Replaces ``seed`` when given.
        horizon: Replaces ``horizon`` (steps per day) when given.
        days: Replaces ``days`` when given.

    Raises:
        ScenarioError: The file is missing or invalid, or an override is out of range.
    """
    path = _find_scenario(source)
    try:
        with path.open("rb") as file:
            raw = file.read(MAX_FILE_BYTES + 1)  # never more: the file may be huge
        if len(raw) > MAX_FILE_BYTES:
            message = f"(file): size must be <= {MAX_FILE_BYTES} bytes, got more"
            raise ScenarioError(f"{source}:1: {message}")
        text = raw.decode("utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"{source}: cannot read the scenario ({exc})") from None
    shown = str(source) if Path(source).is_file() else str(path)
    scenario = parse_scenario(text, source=shown, base_dir=path.parent)

    given = {"seed": seed, "horizon": horizon, "days": days}
    overrides = {key: value for key, value in given.items() if value is not None}
    if not overrides:
        return scenario
    try:
        changed = Scenario.model_validate({**scenario.model_dump(), **overrides})
    except ValidationError as exc:
        problems = [p for err in exc.errors() for p in _translate(err, overrides)]
        raise ScenarioError(
            [f"{shown}: {_dotted(w)} (override): {m}" for w, m in problems]
        ) from None
    # Only seed, horizon and days changed: the checked layout and lines still hold.
    for attr in ("_source", "_base_dir", "_lines", "_layout"):
        setattr(changed, attr, getattr(scenario, attr))
    return changed


def _find_scenario(source: str | Path) -> Path:
    """The file ``source`` names: a path, else a shipped scenario's name."""
    path = Path(source).expanduser()
    if path.is_file():
        return path
    shipped = shipped_scenarios()
    # A bare name, or a bare file name not in the cwd, means a shipped scenario.
    bare = path.name == str(source)
    name = path.stem if bare and path.suffix in (".yaml", ".yml") else str(source)
    if name in shipped:
        return _data_dir("scenarios") / f"{name}.yaml"
    listing = f"Shipped scenarios: {', '.join(shipped)}; or give the path of a YAML file."
    if path.is_dir():
        raise ScenarioError(f"{source}: is a folder, not a scenario file. {listing}")
    if bare and not path.suffix:
        raise ScenarioError(f"unknown scenario {name!r}.{did_you_mean(name, shipped)} {listing}")
    raise ScenarioError(f"{source}: no such file.{did_you_mean(path.stem, shipped)} {listing}")


def scenario_json_schema() -> dict[str, Any]:
    """JSON Schema of the scenario format (for editors and ``whsim schema``)."""
    schema = Scenario.model_json_schema()
    schema.pop("title", None)
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "whsim scenario",
        **schema,
    }
