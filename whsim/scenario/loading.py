"""Reading scenario YAML: size limits, line numbers, pydantic errors in plain words.

The public entry points :func:`parse_scenario`, :func:`load_scenario` and
:func:`scenario_json_schema`.
"""

from __future__ import annotations

import difflib
import re
import sys
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ValidationError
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

from whsim.errors import ScenarioError, did_you_mean
from whsim.scenario.floor import _data_dir, _policy_problems, shipped_scenarios
from whsim.scenario.problems import (
    MAX_FILE_BYTES,
    MAX_YAML_DEPTH,
    MAX_YAML_VALUES,
    Problem,
    Where,
    _at,
    _dotted,
    _format,
    _one_of,
    _Raw,
    _show,
)
from whsim.scenario.schema import Scenario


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
    if scenario.demand.source is not None:
        scenario.order_book()  # its rows' problems, at their lines in the file
        _check_file_days(scenario, "")
    return scenario


def _check_file_days(scenario: Scenario, override: str) -> None:
    """``days`` must not pass the order file's days: a day without orders is no day of the file."""
    have = len(scenario.order_book().days)
    if scenario.days <= have:
        return
    message = (
        f"must be <= {have}, the days of orders in {scenario.demand.source}, got {scenario.days}"
    )
    if override:
        raise ScenarioError(f"{scenario.source}: days{override}: {message}")
    raise ScenarioError(_format([(("days",), message)], scenario.source, scenario._lines))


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
    for attr in ("_source", "_base_dir", "_lines", "_layout", "_orders"):
        setattr(changed, attr, getattr(scenario, attr))
    if changed.demand.source is not None:
        _check_file_days(changed, " (override)")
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
