"""The scenario schema: pydantic models of the YAML tree, with their field rules.

:class:`Scenario` is the root; it builds its :class:`~whsim.layout.Layout`
through :mod:`whsim.scenario.floor` and caches it.
"""

from __future__ import annotations

import io
import math
from collections.abc import Sequence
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
    SerializerFunctionWrapHandler,
    Tag,
    field_validator,
    model_serializer,
    model_validator,
)
from pydantic_core import PydanticCustomError
from ruamel.yaml import YAML
from ruamel.yaml.comments import CommentedSeq
from ruamel.yaml.scalarstring import LiteralScalarString

from whsim.errors import ScenarioError
from whsim.layout import Layout
from whsim.scenario.floor import _build_and_check, _data_dir
from whsim.scenario.problems import (
    MAX_DAYS,
    MAX_ENTRANCES,
    MAX_GRID_CELLS,
    MAX_HORIZON,
    MAX_HUMANS,
    MAX_LOCATIONS,
    MAX_ORDERS_PER_DAY,
    MAX_ROBOT_STEPS,
    MAX_ROBOTS,
    MAX_SEED,
    MAX_STEP_SECONDS,
    SHARE_TOLERANCE,
    Coord,
    Problem,
    Where,
    _at,
    _format,
    _invalid,
)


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


def _drop_unset(
    model: BaseModel, handler: SerializerFunctionWrapHandler, fields: Sequence[str]
) -> dict[str, Any]:
    # Optional fields added after the first release are left out of a dump
    # while null, so a scenario without them dumps (into run.json, reports)
    # byte for byte as before they existed.
    data = handler(model)
    for name in fields:
        if data.get(name, ...) is None:
            del data[name]
    return data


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
    locations: dict[str, Cell] | None = Field(default=None, max_length=MAX_LOCATIONS)
    """Named storage cells, NAME: [row, col]: an order file's 'location' column names them."""
    chargers: list[Cell] | None = Field(default=None, max_length=MAX_ENTRANCES)
    """[row, col] of each charger (one robot each) with 'map'; a grid marks them 'C'."""

    @model_serializer(mode="wrap")
    def _dump(self, handler: SerializerFunctionWrapHandler) -> dict[str, Any]:
        return _drop_unset(self, handler, ("locations", "chargers"))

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
            bad = next((c for c, ch in enumerate(row, start=1) if ch not in ".#EC"), None)
            if bad is not None:
                raise PydanticCustomError(
                    "grid",
                    "row {r}, column {c}: unknown character {ch}; "
                    "use '.' (free), '#' (shelf or wall), 'E' (entrance) or 'C' (charger)",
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
        if self.grid is not None and self.chargers is not None:
            message = "not allowed with 'grid'; mark the chargers with 'C' in it"
            raise _invalid([_at(("chargers",), message)])
        return self

    def charger_coords(self) -> list[tuple[int, int]]:
        """``(row, col)`` of each charger: the grid's ``C`` squares or ``chargers``."""
        if self.grid is None:
            return [(int(r), int(c)) for r, c in self.chargers or []]
        rows = self.grid.splitlines()
        return [(r, c) for r, row in enumerate(rows) for c, ch in enumerate(row) if ch == "C"]


class BatterySpec(_Spec):
    """A robot battery (see :mod:`whsim.operations`); units are charge.

    A robot draws ``per_step`` each step and ``per_move`` more for each move,
    heads for a charger once its charge is below ``recharge_below`` x
    ``capacity`` (after delivering what it carries) and works again once
    charged above ``resume_above`` x ``capacity``. A robot that runs empty
    stops where it stands until rescued ``rescue_steps`` later (its battery
    swapped, full).
    """

    capacity: Float = Field(gt=0)
    """Charge of a full battery."""
    per_move: Float = Field(default=0.0, ge=0)
    """Charge one move costs."""
    per_step: Float = Field(default=0.0, ge=0)
    """Charge every step costs (moving or not), except while charging."""
    charge_per_step: Float = Field(gt=0)
    """Charge a charger adds each step."""
    recharge_below: Float = Field(default=0.2, gt=0, lt=1)
    """Share of capacity under which a robot goes to charge."""
    resume_above: Float = Field(default=0.9, gt=0, le=1)
    """Share of capacity at which a charging robot returns to work."""
    rescue_steps: Int = Field(default=600, ge=1, le=MAX_HORIZON)
    """Steps a robot that ran empty stands before it is rescued."""
    start: Literal["full", "spread"] = "spread"
    """Charge at the start of a day: full, or drawn uniformly between
    ``recharge_below`` and full for each robot (so the fleet does not charge at once)."""

    @model_validator(mode="after")
    def _thresholds(self) -> BatterySpec:
        if self.resume_above <= self.recharge_below:
            message = f"must be above recharge_below ({self.recharge_below:g})"
            raise _invalid([_at(("resume_above",), message, self.resume_above)])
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
    battery: BatterySpec | None = None
    """Optional batteries (needs chargers in the layout); null: robots never run down."""

    @model_serializer(mode="wrap")
    def _dump(self, handler: SerializerFunctionWrapHandler) -> dict[str, Any]:
        return _drop_unset(self, handler, ("battery",))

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
    """Where and how often orders arrive: drawn (a rate and classes) or from a file.

    Either ``orders_per_hour`` and ``classes`` (orders are drawn, see
    :mod:`whsim.demand`) or ``source`` (a site's order file, replayed day by
    day, see :mod:`whsim.orders`), not both.
    """

    # For editors: one of the two ways is required (the validator below says which is missing).
    model_config = ConfigDict(
        **_Spec.model_config,
        json_schema_extra={
            "anyOf": [{"required": ["orders_per_hour", "classes"]}, {"required": ["source"]}]
        },
    )

    orders_per_hour: Float | None = Field(default=None, ge=0)
    """Mean order arrival rate over the whole warehouse (per simulated hour)."""
    cells_from: Literal["all", "shelf-adjacent"] = "all"
    """Cells that receive orders: all free non-entrance cells, or those beside a blocked cell."""
    reshuffle: Literal["daily", "never"] = "daily"
    """Draw the classes' cells anew at the start of each day, or once for the run."""
    classes: list[DemandClass] | None = Field(default=None, min_length=1)
    """The demand classes."""
    source: str | None = None
    """An order file (CSV, or Parquet with pyarrow), relative to the scenario's folder."""

    @model_serializer(mode="wrap")
    def _dump(self, handler: SerializerFunctionWrapHandler) -> dict[str, Any]:
        return _drop_unset(self, handler, ("orders_per_hour", "classes", "source"))

    @model_validator(mode="after")
    def _classes_agree(self) -> DemandSpec:
        if self.source is not None:
            given = [f for f in ("orders_per_hour", "classes") if getattr(self, f) is not None]
            if given:
                message = (
                    "not allowed with 'source' (the orders come from the file); "
                    "remove it, or remove 'source' to draw the orders"
                )
                raise _invalid([_at((given[0],), message)])
            if not self.source.strip():
                raise _invalid([_at(("source",), "must name an order file", self.source)])
            return self
        missing = [f for f in ("orders_per_hour", "classes") if getattr(self, f) is None]
        if missing:
            raise _invalid([_at((f,), "is required") for f in missing])
        classes: list[DemandClass] = self.classes or []  # not None: checked just above
        problems: list[Problem] = []
        first: dict[str, int] = {}
        for i, cls in enumerate(classes):
            if cls.name in first:
                message = f"must be unique (class {first[cls.name]} has it too)"
                problems.append(_at(("classes", i, "name"), message, cls.name))
            first.setdefault(cls.name, i)

        total = sum(c.orders for c in classes)
        if abs(total - 1) > SHARE_TOLERANCE:
            n = len(classes)
            units = [c.orders / total * 1e4 if total > 0 else 1e4 / n for c in classes]
            hint = ", ".join(f"{u / 1e4:g}" for u in _largest_remainder(units, 10_000))
            message = f"the classes' orders must sum to 1 (e.g. {hint})"
            problems.append(_at(("classes",), message, float(f"{total:.6g}")))

        explicit = [isinstance(c.cells, list) for c in classes]
        if any(explicit) and not all(explicit):
            listed = classes[explicit.index(True)].name
            counted = classes[explicit.index(False)].name
            message = (
                "either every class lists its cells or none does; "
                f"{listed!r} lists cells, {counted!r} does not"
            )
            problems.append(_at(("classes",), message))
        elif all(explicit):
            owner: dict[Coord, str] = {}
            for i, cls in enumerate(classes):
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


class FailuresSpec(_Spec):
    """Robot breakdowns: exponential times between failures and to repair.

    A failed robot stands where it is (blocking its cell), keeps what it
    carries, and is unavailable to the dispatcher until repaired. Times are
    drawn before the day from their own stream (every policy sees the same).
    """

    mtbf_steps: Float = Field(gt=0)
    """Mean steps between failures of one robot (calendar time)."""
    mttr_steps: Float = Field(gt=0)
    """Mean steps a repair takes."""


class DelaysSpec(_Spec):
    """Execution delays: a move silently fails (as in the League of Robot Runners)."""

    probability: Float = Field(ge=0, le=1)
    """Chance that one robot's move fails in one step (it stays; not counted as blocked)."""


class DwellDist(_Spec):
    """A handling time drawn per order, in steps (rounded to whole steps, >= 0).

    ``constant``: ``steps``; ``uniform``: an integer in ``[low, high]``;
    ``lognormal``: mean ``mean`` steps, ``sigma`` the log-space spread.
    """

    dist: Literal["constant", "uniform", "lognormal"]
    """The distribution."""
    steps: Float | None = Field(default=None, ge=0)
    """``constant``: the steps."""
    low: Float | None = Field(default=None, ge=0)
    """``uniform``: the fewest steps."""
    high: Float | None = Field(default=None, ge=0)
    """``uniform``: the most steps."""
    mean: Float | None = Field(default=None, gt=0)
    """``lognormal``: the mean steps."""
    sigma: Float | None = Field(default=None, gt=0, le=10)
    """``lognormal``: the standard deviation of the log."""

    @model_serializer(mode="wrap")
    def _dump(self, handler: SerializerFunctionWrapHandler) -> dict[str, Any]:
        return _drop_unset(self, handler, ("steps", "low", "high", "mean", "sigma"))

    @model_validator(mode="after")
    def _params(self) -> DwellDist:
        need = {"constant": ("steps",), "uniform": ("low", "high"), "lognormal": ("mean", "sigma")}
        wanted = need[self.dist]
        problems = [_at((f,), f"is required with dist: {self.dist}") for f in wanted
                    if getattr(self, f) is None]  # fmt: skip
        for f in ("steps", "low", "high", "mean", "sigma"):
            if f not in wanted and getattr(self, f) is not None:
                problems.append(_at((f,), f"not allowed with dist: {self.dist}"))
        if not problems and self.dist == "uniform" and self.high < self.low:  # type: ignore[operator]
            problems.append(_at(("high",), f"must be >= low ({self.low:g})", self.high))
        if problems:
            raise _invalid(problems)
        return self


DwellSpec = Annotated[Int, Field(ge=0, le=MAX_HORIZON)] | DwellDist
"""A handling time: whole steps, or a distribution."""


class HandlingSpec(_Spec):
    """Handling times: a robot dwells on the cell to pick an order up and to drop it off.

    Composes with ``pick_station``: at a station the arm's time follows the drop-off's.
    """

    pick_steps: DwellSpec = 0
    """Steps a robot stands on the order's cell after picking it up."""
    drop_steps: DwellSpec = 0
    """Steps a robot stands on the entrance before its order counts as fulfilled."""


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
    failures: FailuresSpec | None = None
    """Optional robot breakdowns; null: robots never fail."""
    delays: DelaysSpec | None = None
    """Optional move delays; null: every allowed move happens."""
    handling: HandlingSpec | None = None
    """Optional pick and drop handling times; null: picks and drops take no time."""

    @model_serializer(mode="wrap")
    def _dump(self, handler: SerializerFunctionWrapHandler) -> dict[str, Any]:
        return _drop_unset(self, handler, ("failures", "delays", "handling"))

    @property
    def operations(self) -> bool:
        """Whether the day uses an operations feature (batteries, failures, delays, handling)."""
        return (
            self.fleet.battery is not None
            or self.failures is not None
            or self.delays is not None
            or self.handling is not None
        )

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
        rate = self.demand.orders_per_hour or 0.0  # an order file has its own limit
        orders = rate * self.horizon * self.step_seconds / 3600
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
    _orders: tuple[Any, Any] | None = PrivateAttr(default=None)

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
        chargers = self.layout.charger_coords()
        if chargers:  # a charger is a robot's parking place, never a shelf
            h, w = layout.free.shape
            ok = [(r, c) for r, c in chargers if 0 <= r < h and 0 <= c < w and layout.free[r, c]]
            eligible[[layout.cell_at(r, c) for r, c in ok]] = False
        if self.demand.cells_from == "shelf-adjacent":
            blocked = np.pad(~layout.free, 1, constant_values=False)
            beside = blocked[:-2, 1:-1] | blocked[2:, 1:-1] | blocked[1:-1, :-2] | blocked[1:-1, 2:]
            eligible &= beside[layout.coords[:, 0], layout.coords[:, 1]]
        return np.flatnonzero(eligible).astype(np.int64)

    @property
    def explicit_cells(self) -> bool:
        """True when every demand class lists its cells (they are never drawn)."""
        classes = self.demand.classes
        return classes is not None and isinstance(classes[0].cells, list)

    def class_cell_counts(self, layout: Layout | None = None) -> list[int] | None:
        """Number of demand cells of each class; None when the classes list their cells
        or the orders come from a file (``demand.source``).

        Shares become counts over ``len(demand_cells)`` by largest-remainder
        rounding, so shares summing to 1 use every demand cell.
        """
        if self.explicit_cells or self.demand.classes is None:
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
            for cls in self.demand.classes or []
        ]

    # ------------------------------------------------------- order file
    def source_path(self) -> Path | None:
        """The ``demand.source`` file, relative to the scenario's folder; None without one."""
        if self.demand.source is None:
            return None
        path = Path(self.demand.source).expanduser()
        if path.is_absolute():
            return path
        here = (self._base_dir or Path()) / path
        # Read back from a run folder's run.json, a scenario has no folder: a
        # bare name is then looked up beside the shipped scenarios, as a map is.
        bare = self._base_dir is None and path.name == str(path)
        if bare and not here.exists() and (_data_dir("scenarios") / path).is_file():
            return _data_dir("scenarios") / path
        return here

    def order_book(self) -> Any:
        """The ``demand.source`` file's days (:class:`whsim.orders.OrderBook`), read once.

        Cached with the scenario (it travels with it to sweep workers, as the
        layout does, so they need no file).

        Raises:
            ScenarioError: No ``demand.source``, or the file is missing or has bad rows.
        """
        path = self.source_path()
        if path is None:
            raise ScenarioError(f"{self._source}: demand.source: not set; the orders are drawn")
        key = (str(path), self.layout.model_dump_json())
        if self._orders is not None and self._orders[0] == key:
            return self._orders[1]
        from whsim.orders import read_orders  # above this floor's imports: no circle

        book = read_orders(path, self.build_layout(), self.layout.locations, source=str(path))
        self._orders = (key, book)
        return book

    def class_names(self) -> list[str]:
        """The demand classes' labels: ``demand.classes``, or the order file's ``class`` values."""
        if self.demand.classes is None:
            return list(self.order_book().class_names)
        return [c.name for c in self.demand.classes]

    # ------------------------------------------------------------- output
    def to_yaml_dict(self) -> dict[str, Any]:
        """Plain data (lists, not tuples) that parses back to an equal scenario.

        An unset optional ``pick_station`` is left out (files without one stay unchanged).
        """
        data = self.model_dump(mode="json")  # new optional fields, unset, are left out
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
