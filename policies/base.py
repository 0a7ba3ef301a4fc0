"""Dispatcher and Navigator protocols and the policy registry.

A **dispatcher** decides which robot serves which order; a **navigator**
decides which move each robot makes toward its goal. Both get a read-only
:class:`~whsim.world.WorldView` and return decisions; the engine applies them.

Policies are found by name. The built-in ones are listed below; any
installed package can add more through the entry-point groups
``whsim.dispatchers`` and ``whsim.navigators`` (``name = "module:Class"``).
On the command line a policy is ``NAME`` or ``NAME:key=value;key=value``,
e.g. ``asnas-swap:chaining=true``; values are converted to the type of the
parameter's default, and a key given twice is an error.

Numeric parameters have ranges, checked when the policy is built (before its
constructor runs): a class declares them as ``param_ranges: ClassVar[dict[str,
tuple[lo, hi]]]`` (``None`` for an open end, both ends inclusive), e.g.
``{"epsilon": (0, 1)}``; :data:`PARAM_RANGES` holds the built-in policies'
ranges by name, and a class attribute overrides its entry there. A value out
of range is a :class:`~whsim.errors.PolicyParamError` such as ``navigator
'sensor-q': epsilon must be in [0, 1], got 2``.
"""

from __future__ import annotations

import importlib
import inspect
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cache
from importlib.metadata import entry_points
from typing import TYPE_CHECKING, Any, ClassVar, Protocol, runtime_checkable

import numpy as np

from whsim.errors import MissingExtraError, PolicyNotFound, PolicyParamError, did_you_mean

if TYPE_CHECKING:
    from whsim.world import WorldView

__all__ = [
    "PARAM_RANGES",
    "Dispatcher",
    "Navigator",
    "PolicyContext",
    "PolicySpec",
    "available_dispatchers",
    "available_navigators",
    "check_policy_params",
    "make_dispatcher",
    "make_navigator",
    "param_ranges",
    "parse_policy_spec",
    "policy_params",
]

DEFAULT_NAVIGATOR = "shortest-path"

# Built-in policies: name -> "module:attribute", imported only when used.
_BUILTIN: dict[str, dict[str, str]] = {
    "dispatcher": {
        "asnas": "policies.dispatch.asnas:Asnas",
        "asnas-swap": "policies.dispatch.asnas:AsnasSwap",
        "ddqn": "policies.dispatch.ddqn:DDQNDispatcher",
        "ddqn-m1": "policies.dispatch.superagent:SuperAgentM1",
        "ddqn-m2": "policies.dispatch.superagent:SuperAgentM2",
        "ddqn-m3": "policies.dispatch.superagent:SuperAgentM3",
        "ddqn-m4": "policies.dispatch.superagent:SuperAgentM4",
        "ddqn-m5": "policies.dispatch.superagent:SuperAgentM5",
        "hungarian": "policies.dispatch.hungarian:Hungarian",
        "milp": "policies.dispatch.milp:MilpDispatcher",
        "random": "policies.dispatch.random:RandomDispatcher",
    },
    "navigator": {
        "dqn": "policies.navigation.dqn:DQNNavigator",
        "park": "policies.navigation.park:ParkNavigator",
        "pibt": "policies.navigation.pibt:PIBT",
        "sensor-q": "policies.navigation.sensor_q:SensorQ",
        "shortest-path": "policies.navigation.shortest_path:ShortestPath",
        "superagent": "policies.dispatch.superagent:SuperAgentNavigator",
    },
}
_GROUPS = {"dispatcher": "whsim.dispatchers", "navigator": "whsim.navigators"}

Range = tuple[float | None, float | None]
"""``(lo, hi)``, both inclusive; ``None`` leaves that end open."""

PARAM_RANGES: dict[str, dict[str, dict[str, Range]]] = {
    "dispatcher": {
        "milp": {
            "epoch": (1, None),
            "k": (1, None),
            "horizon": (1, None),
            "time_limit": (0, None),
            "work_limit": (0, None),
            "threads": (1, None),
            "seed": (0, None),
        },
    },
    "navigator": {},
}
"""Ranges of the built-in policies' numeric parameters: kind -> name -> parameter -> range.

Kept here for built-in policies whose classes declare none (``ddqn``,
``dqn`` and ``sensor-q`` declare theirs as ``param_ranges``, which overrides an
entry here). Parameters not listed (booleans, strings such as ``model`` or
``milp``'s ``latency``) have no range.
"""


@dataclass(frozen=True)
class PolicyContext:
    """What a policy may know about the day besides the world view.

    Attributes:
        idle_return: Idle robots park at the nearest entrance (``fleet.idle``).
        horizon: Steps in the day.
        day: 1-based day number.
        scenario_name: The scenario's name.
        step_seconds: Seconds per step (wall-clock latency to steps).
    """

    idle_return: bool
    horizon: int
    day: int
    scenario_name: str = ""
    step_seconds: float = 1.0


@runtime_checkable
class Dispatcher(Protocol):
    """Decides which robot serves which order.

    ``assign`` is called every fleet tick; it returns, for each robot, the
    order it should serve next or ``-1``. It may reassign a robot on its way.
    Set ``needs_every_tick = True`` for a dispatcher that acts even when no
    order waits (otherwise the engine skips idle stretches of the day).

    Optionally, ``day_report() -> dict`` is called at the end of the day; its
    ``"summary"`` figures (reproducible) join the day's ``summary.csv`` row,
    its ``"timing"`` figures (machine-dependent) join ``timings.csv``, and
    each of its ``"traces"`` (name -> DataFrame) becomes ``<name>.csv`` in the
    run folder.
    """

    name: ClassVar[str]
    needs_every_tick: ClassVar[bool]

    def reset(self, view: WorldView, rng: np.random.Generator, context: PolicyContext) -> None:
        """Start a day: the world is fresh; ``rng`` is this policy's own stream."""
        ...

    def assign(self, view: WorldView) -> np.ndarray:
        """The order (id) each robot serves next, or -1."""
        ...


@runtime_checkable
class Navigator(Protocol):
    """Decides each robot's move for one tick, given its goal cell.

    Optionally, ``needs_tick(view) -> bool`` says that the navigator would
    move robots although none has work (pibt clears dead ends and boxed-in
    humans); the engine then ticks through the quiet stretch instead of
    sleeping, so skipping stays identical to ticking every step. Optionally,
    a ``waiting`` attribute (per robot, after ``moves``) marks robots that the
    plan keeps in place away from their goal; the world counts them blocked.
    """

    name: ClassVar[str]

    def reset(self, view: WorldView, rng: np.random.Generator, context: PolicyContext) -> None:
        """Start a day."""
        ...

    def moves(self, view: WorldView, goals: np.ndarray) -> np.ndarray:
        """One :class:`~whsim.layout.Action` per robot."""
        ...


@dataclass(frozen=True)
class PolicySpec:
    """A policy name with its parameters, as written on the command line."""

    name: str
    params: Mapping[str, Any]

    def __str__(self) -> str:
        if not self.params:
            return self.name
        return self.name + ":" + ";".join(f"{k}={_fmt(v)}" for k, v in self.params.items())


def _fmt(v: Any) -> str:
    return str(v).lower() if isinstance(v, bool) else str(v)


def parse_policy_spec(spec: str, params: Mapping[str, Any] | None = None) -> PolicySpec:
    """Split ``NAME:key=value;key=value`` into a :class:`PolicySpec`.

    ``params`` (e.g. from a scenario's ``params:``) come first; the spec's own
    ``key=value`` pairs override them. Values stay strings here; they are
    converted (and range-checked) when the policy is built.

    Raises:
        PolicyParamError: An item is not ``key=value``, or a key is given twice
            in ``spec`` (``chaining=true;chaining=false``: which one was meant?).
    """
    name, _, rest = spec.strip().partition(":")
    merged: dict[str, Any] = dict(params or {})
    given: dict[str, str] = {}
    for item in filter(None, (p.strip() for p in rest.split(";"))):
        key, eq, value = item.partition("=")
        key, value = key.strip(), value.strip()
        if not eq or not key:
            raise PolicyParamError(
                f"policy {spec!r}: parameter {item!r} must be written key=value "
                f"(e.g. {name}:chaining=true)"
            )
        if key in given:
            raise PolicyParamError(
                f"policy {spec!r}: parameter {key!r} is given twice "
                f"({key}={given[key]}, then {key}={value}); give it once"
            )
        given[key] = value
        merged[key] = value
    return PolicySpec(name.strip(), merged)


@cache
def _registry(kind: str) -> dict[str, str]:
    table = dict(_BUILTIN[kind])
    for ep in entry_points(group=_GROUPS[kind]):
        table.setdefault(ep.name, ep.value)
    return table


def _load(kind: str, name: str) -> type:
    table = _registry(kind)
    if name not in table:
        raise PolicyNotFound(
            f"unknown {kind} {name!r}.{did_you_mean(name, table)} "
            f"Known {kind}s: {', '.join(sorted(table))} (see `whsim policies`)"
        )
    module, _, attr = table[name].partition(":")
    with _extras_needed(kind, name):
        return getattr(importlib.import_module(module), attr)


_EXTRAS = {"torch": "learn", "gymnasium": "learn"}
"""Optional top-level modules -> the extra that installs them."""


class _extras_needed:
    """Turn a missing optional module (torch, gymnasium) into a clear :class:`MissingExtraError`."""

    def __init__(self, kind: str, name: str) -> None:
        self.what = f"{kind} {name!r}"

    def __enter__(self) -> None:
        return None

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> bool:
        if exc_type is None or not issubclass(exc_type, ImportError):
            return False
        # The missing module, possibly behind a module's own ImportError message.
        cause = exc
        while cause is not None and not isinstance(cause, ModuleNotFoundError):
            cause = cause.__cause__
        if cause is not None:
            top = (cause.name or "").partition(".")[0]
            if top in _EXTRAS:
                raise MissingExtraError(
                    f"{self.what} needs {top}, which is not installed; install it with "
                    f"`pip install whsim[{_EXTRAS[top]}]`"
                ) from exc
        return False


def _doc_line(target: str) -> str:
    module, _, attr = target.partition(":")
    try:
        obj = getattr(importlib.import_module(module), attr)
    except Exception as exc:  # a broken plug-in must not break the listing
        return f"(cannot load: {exc})"
    doc = inspect.getdoc(obj) or ""
    return doc.splitlines()[0] if doc else ""


def available_dispatchers() -> dict[str, str]:
    """Name -> one-line description of every dispatcher (built-in and plug-in)."""
    return {n: _doc_line(t) for n, t in sorted(_registry("dispatcher").items())}


def available_navigators() -> dict[str, str]:
    """Name -> one-line description of every navigator (built-in and plug-in)."""
    return {n: _doc_line(t) for n, t in sorted(_registry("navigator").items())}


def dispatcher_names() -> list[str]:
    """Names of all dispatchers, without importing them."""
    return sorted(_registry("dispatcher"))


def navigator_names() -> list[str]:
    """Names of all navigators, without importing them."""
    return sorted(_registry("navigator"))


def _coerce(policy: str, key: str, value: Any, default: Any) -> Any:
    if not isinstance(value, str) or default is None or isinstance(default, str):
        return value
    try:
        if isinstance(default, bool):
            low = value.lower()
            if low in ("true", "yes", "1", "on"):
                return True
            if low in ("false", "no", "0", "off"):
                return False
            raise ValueError
        return type(default)(value)
    except ValueError:
        raise PolicyParamError(
            f"policy {policy!r}: {key}={value!r} is not a valid "
            f"{type(default).__name__} (default {_fmt(default)})"
        ) from None


def _num(x: float) -> str:
    """``2`` for 2.0, ``0.5`` for 0.5: a bound or value as a user would write it."""
    return str(int(x)) if float(x).is_integer() else str(x)


def _range_text(lo: float | None, hi: float | None) -> str:
    if lo is not None and hi is not None:
        return f"be in [{_num(lo)}, {_num(hi)}]"
    return f"be >= {_num(lo)}" if lo is not None else f"be <= {_num(hi)}"


def param_ranges(kind: str, name: str) -> dict[str, Range]:
    """The ranges of a policy's numeric parameters (``kind``: dispatcher|navigator).

    :data:`PARAM_RANGES`'s entry for ``name``, updated with the class's own
    ``param_ranges`` attribute if it has one.
    """
    ranges = dict(PARAM_RANGES.get(kind, {}).get(name, {}))
    ranges.update(getattr(_load(kind, name), "param_ranges", None) or {})
    return ranges


def _check_range(kind: str, name: str, key: str, value: Any, given: Any, rng: Range) -> None:
    if isinstance(value, bool) or not isinstance(value, int | float):
        return  # a non-number is the constructor's to judge (e.g. a string parameter)
    lo, hi = rng
    v = float(value)
    if v != v or (lo is not None and v < lo) or (hi is not None and v > hi):  # v != v: NaN
        raise PolicyParamError(
            f"{kind} {name!r}: {key} must {_range_text(lo, hi)}, got {_fmt(given)}"
        )


def check_policy_params(kind: str, spec: str | PolicySpec) -> dict[str, Any]:
    """The constructor keyword arguments of ``spec``, converted and checked.

    Checks that every key is a parameter of the policy ("did you mean"), that
    its value converts to the type of the default, and that a numeric value is
    in its range (:func:`param_ranges`); nothing is built, so ``whsim validate``
    can call it.

    Raises:
        PolicyNotFound: No such policy.
        PolicyParamError: An unknown key, a repeated key, a value of the wrong
            type or out of range.
    """
    if isinstance(spec, str):
        spec = parse_policy_spec(spec)
    accepted = policy_params(kind, spec.name)
    ranges = param_ranges(kind, spec.name)
    kwargs = {}
    for key, value in spec.params.items():
        if key not in accepted:
            hint = did_you_mean(key, accepted)
            known = ", ".join(accepted) or "none"
            raise PolicyParamError(
                f"{kind} {spec.name!r} has no parameter {key!r}.{hint} Its parameters: {known}"
            )
        default = accepted[key]
        coerced = _coerce(spec.name, key, value, None if default is inspect._empty else default)
        if key in ranges:
            _check_range(kind, spec.name, key, coerced, value, ranges[key])
        kwargs[key] = coerced
    return kwargs


def _build(kind: str, spec: str | PolicySpec) -> Any:
    if isinstance(spec, str):
        spec = parse_policy_spec(spec)
    cls = _load(kind, spec.name)
    kwargs = check_policy_params(kind, spec)
    with _extras_needed(kind, spec.name):
        return cls(**kwargs)


def policy_params(kind: str, name: str) -> dict[str, Any]:
    """The parameters a policy accepts, with their defaults (``kind``: dispatcher|navigator)."""
    sig = inspect.signature(_load(kind, name))
    return {
        k: p.default
        for k, p in sig.parameters.items()
        if p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD)
    }


def make_dispatcher(spec: str | PolicySpec) -> Dispatcher:
    """Build a dispatcher from ``NAME`` or ``NAME:key=value;...``."""
    return _build("dispatcher", spec)


def make_navigator(spec: str | PolicySpec) -> Navigator:
    """Build a navigator from ``NAME`` or ``NAME:key=value;...``."""
    return _build("navigator", spec)
