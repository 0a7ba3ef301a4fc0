"""The exceptions whsim raises for bad input.

Every message names the item, the bad value and the fix, so the CLI can print
it in one or two lines and exit with code 2 (tracebacks only with ``--debug``).
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable

__all__ = [
    "ModelFileError",
    "PolicyNotFound",
    "PolicyParamError",
    "ReplayError",
    "ScenarioError",
    "WhsimError",
    "did_you_mean",
]


class WhsimError(Exception):
    """Base class of whsim's user-facing errors (CLI exit code 2)."""


class ScenarioError(WhsimError):
    """A scenario file or value that cannot be used.

    Attributes:
        problems: One line per problem, ``file:line: field: message``.
    """

    def __init__(self, problems: str | Iterable[str]) -> None:
        self.problems = [problems] if isinstance(problems, str) else list(problems)
        super().__init__("\n".join(self.problems))


class PolicyNotFound(WhsimError, KeyError):
    """A dispatcher or navigator name that no registry entry matches."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class PolicyParamError(WhsimError, ValueError):
    """A policy parameter that the policy does not accept."""


class MissingExtraError(WhsimError):
    """A feature that needs an optional dependency (an extra) that is not installed."""


class ReplayError(WhsimError):
    """A run folder that cannot be replayed: no ``run.json``, a day it does not
    hold, or tables that the re-simulated day does not reproduce."""


class ModelFileError(WhsimError):
    """A missing, corrupt or incompatible model or table file."""


def did_you_mean(word: str, choices: Iterable[str]) -> str:
    """`` Did you mean 'x'?`` for the closest choice, or an empty string."""
    match = difflib.get_close_matches(word, list(choices), n=1, cutoff=0.5)
    return f" Did you mean {match[0]!r}?" if match else ""
