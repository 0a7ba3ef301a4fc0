"""Shared fixtures: tiny layouts and worlds for rule micro-scenarios."""

from __future__ import annotations

import os
import re
from pathlib import Path

import matplotlib
import pytest

matplotlib.use("Agg")
os.environ.setdefault("MPLBACKEND", "Agg")

from whsim.layout import Layout

_WHOLE_FILE_SLOW = re.compile(r"^pytestmark = pytest\.mark\.slow$", re.MULTILINE)


def pytest_ignore_collect(collection_path: Path, config: pytest.Config) -> bool | None:
    """Under ``-m "not slow"``, do not even import a test file that is slow as a whole.

    Its tests would all be deselected; importing it (torch, a browser, ...)
    costs the fast subset seconds for nothing. None leaves the decision to
    pytest, so every other file is collected as usual.
    """
    if config.getoption("markexpr", "") != "not slow" or collection_path.suffix != ".py":
        return None
    try:
        text = collection_path.read_text(encoding="utf-8")
    except OSError:
        return None
    return True if _WHOLE_FILE_SLOW.search(text) else None


SEED_GRID = """\
####E#####
..........
..........
..........
..........
..........
"""


@pytest.fixture
def seed_layout() -> Layout:
    """The seed-replica floor: 5 x 10 storage cells, entrance above the fifth column."""
    return Layout.from_ascii(SEED_GRID, name="seed-replica")
