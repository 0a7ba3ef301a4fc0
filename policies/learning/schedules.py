"""Step-size and exploration schedules for the tabular and deep learners.

A schedule is a small callable: ``schedule(t)`` returns the value at clock
``t``, and ``schedule.clock`` names which clock the learner must feed it:

- ``"step"``: updates made so far (0 for the first update / action);
- ``"episode"``: episodes finished so far (0 during the first episode);
- ``"count"``: earlier updates of the same ``(state, action)`` pair
  (0 for the pair's first update); only step sizes can use it.

Every schedule round-trips through :meth:`to_config` and
:func:`schedule_from_config`, so a saved learner records the schedule it used.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, Literal, Protocol, runtime_checkable

__all__ = [
    "Clock",
    "Constant",
    "ExponentialEpisode",
    "InverseCount",
    "Linear",
    "Schedule",
    "as_schedule",
    "schedule_from_config",
]

Clock = Literal["step", "episode", "count"]


@runtime_checkable
class Schedule(Protocol):
    """What the learners need from a schedule.

    Attributes:
        clock: The clock ``__call__`` expects: ``"step"``, ``"episode"`` or
            ``"count"`` (see the module docstring).
    """

    clock: Clock

    def __call__(self, t: float) -> float:
        """The value at clock ``t`` (``t >= 0``)."""
        ...

    def to_config(self) -> dict[str, Any]:
        """A JSON-able dict that :func:`schedule_from_config` turns back into it."""
        ...


def _check_t(t: float) -> None:
    if t < 0:
        raise ValueError(f"schedule clock must be >= 0, got {t}")


@dataclass(frozen=True)
class Constant:
    """The same value at every clock tick (seed 001: alpha 0.1, epsilon 0.01).

    Args:
        value: The value returned for every ``t``.
    """

    value: float
    clock: Clock = "step"

    def __call__(self, t: float) -> float:
        """``value``, whatever ``t``."""
        return float(self.value)

    def to_config(self) -> dict[str, Any]:
        """``{"kind": "constant", ...}``."""
        return {"kind": "constant", **asdict(self)}


@dataclass(frozen=True)
class InverseCount:
    """Seed 004 eq. 7: ``alpha = alpha_ini / update_count(s, a)``.

    Seed 004 defines ``update_count(s, a)`` as "initially set to one for each
    (s_t, a_t) pair" with "an increase of a tenth of a thousand for each time
    a (s_t, a_t) is visited". We implement

        update_count(s, a) = 1 + increment * n(s, a)

    where ``n(s, a)`` is the number of *earlier* updates of the pair, so the
    pair's first update uses ``alpha_ini`` exactly. The seed's phrase is
    ambiguous: read as "a tenth of a thousandth" the increment is ``1e-4``
    (our default; the seed's robot runs thousands of updates per maze, and
    alpha halves after 10,000 visits); read literally as "a tenth of a
    thousand" it is ``100``. ``increment=1`` gives the classic ``1/n`` step
    size of stochastic approximation.

    Args:
        alpha_ini: The step size of a pair's first update (seed 004 Tables I-II:
            0.1 ... 0.0001).
        increment: How much each visit adds to ``update_count`` (> 0).
    """

    alpha_ini: float
    increment: float = 1e-4
    clock: Clock = "count"

    def __post_init__(self) -> None:
        if self.increment <= 0:
            raise ValueError(f"InverseCount.increment must be > 0, got {self.increment}")

    def update_count(self, n: float) -> float:
        """Seed 004's ``update_count`` after ``n`` earlier updates of the pair."""
        _check_t(n)
        return 1.0 + self.increment * n

    def __call__(self, t: float) -> float:
        """``alpha_ini / update_count`` after ``t`` earlier updates of the pair."""
        return float(self.alpha_ini) / self.update_count(t)

    def to_config(self) -> dict[str, Any]:
        """``{"kind": "inverse-count", ...}``."""
        return {"kind": "inverse-count", **asdict(self)}


@dataclass(frozen=True)
class ExponentialEpisode:
    """Seed 004 eq. 8: ``epsilon = epsilon_ini * 0.99 ** n_ep``.

    ``n_ep`` is the number of episodes the agent has finished, so the first
    episode explores with ``epsilon_ini``.

    Args:
        initial: ``epsilon_ini`` (seed 004 Tables I-II: 0.05, 0.01).
        decay: The per-episode factor; the seed uses 0.99.
    """

    initial: float
    decay: float = 0.99
    clock: Clock = "episode"

    def __post_init__(self) -> None:
        if not 0.0 < self.decay <= 1.0:
            raise ValueError(f"ExponentialEpisode.decay must be in (0, 1], got {self.decay}")

    def __call__(self, t: float) -> float:
        """``initial * decay ** t`` after ``t`` finished episodes."""
        _check_t(t)
        return float(self.initial) * float(self.decay) ** t

    def to_config(self) -> dict[str, Any]:
        """``{"kind": "exponential-episode", ...}``."""
        return {"kind": "exponential-episode", **asdict(self)}


@dataclass(frozen=True)
class Linear:
    """Linear decay from ``start`` to ``end`` over ``duration`` ticks, then flat.

    ``value(t) = start + (end - start) * min(t / duration, 1)``, the usual DQN
    exploration schedule; ``clock`` is ``"step"`` or ``"episode"``.

    Args:
        start: The value at ``t = 0``.
        end: The value from ``t = duration`` on.
        duration: Ticks of the clock the decay takes (>= 1).
        clock: ``"step"`` (default) or ``"episode"``.
    """

    start: float
    end: float
    duration: int
    clock: Clock = "step"

    def __post_init__(self) -> None:
        if self.duration < 1:
            raise ValueError(f"Linear.duration must be >= 1, got {self.duration}")

    def __call__(self, t: float) -> float:
        """The linearly interpolated value at ``t``."""
        _check_t(t)
        frac = min(t / self.duration, 1.0)
        return float(self.start) + (float(self.end) - float(self.start)) * frac

    def to_config(self) -> dict[str, Any]:
        """``{"kind": "linear", ...}``."""
        return {"kind": "linear", **asdict(self)}


_KINDS: dict[str, type] = {
    "constant": Constant,
    "inverse-count": InverseCount,
    "exponential-episode": ExponentialEpisode,
    "linear": Linear,
}


def as_schedule(value: float | Schedule) -> Schedule:
    """A float becomes :class:`Constant`; a schedule is returned unchanged.

    Raises:
        TypeError: ``value`` is neither a number nor a schedule.
    """
    if isinstance(value, Schedule):
        return value
    if isinstance(value, int | float) and not isinstance(value, bool):
        return Constant(float(value))
    raise TypeError(f"expected a float or a Schedule, got {value!r}")


def schedule_from_config(config: dict[str, Any]) -> Schedule:
    """The schedule a :meth:`Schedule.to_config` dict describes.

    Raises:
        ValueError: unknown ``kind`` or bad fields.
    """
    fields = dict(config)
    kind = fields.pop("kind", None)
    if kind not in _KINDS:
        raise ValueError(f"unknown schedule kind {kind!r}; expected one of {sorted(_KINDS)}")
    try:
        return _KINDS[kind](**fields)
    except TypeError as exc:
        raise ValueError(f"bad {kind!r} schedule config {config!r}: {exc}") from None
