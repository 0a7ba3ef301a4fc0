"""Shared fixtures: tiny layouts and worlds for rule micro-scenarios."""

from __future__ import annotations

import os

import matplotlib
import pytest

matplotlib.use("Agg")
os.environ.setdefault("MPLBACKEND", "Agg")

from whsim.layout import Layout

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
