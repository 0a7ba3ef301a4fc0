"""Limits, locations and messages of scenario problems (``file:line: field: message``).

Every check of a scenario, schema or floor, reports :data:`Problem` tuples
(where in the tree, what is wrong); :func:`_format` places them at their
lines in the file. The ``MAX_*`` ceilings are listed in :mod:`whsim.scenario`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from pydantic_core import PydanticCustomError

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
MAX_ORDER_FILE_BYTES = 256 << 20
"""Bytes of a ``demand.source`` order file (CSV or Parquet)."""
MAX_ORDER_ROWS = 2_000_000
"""Orders in a ``demand.source`` file, all days together."""
MAX_LOCATIONS = 100_000
"""Names in ``layout.locations``."""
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
