"""Golden tables: a short seed-replica run must reproduce the stored CSVs byte for byte.

A deliberate change of the rules or of a policy changes these tables; then
regenerate them with ``WHSIM_REGEN_GOLDEN=1 python -m pytest tests/test_golden.py``
and explain the change in the commit.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from whsim.engine import simulate
from whsim.report.render import write_run
from whsim.scenario import load_scenario

pytestmark = pytest.mark.slow

GOLDEN = Path(__file__).parent / "golden"
CASES = {
    "seed-replica-asnas-swap": ("seed-replica", "asnas-swap"),
    "seed-replica-asnas": ("seed-replica", "asnas"),
    "congested-asnas-swap": ("seed-replica-congested", "asnas-swap"),
    "aisles-asnas-swap": ("aisles", "asnas-swap"),
}
FILES = ("distance.csv", "orders.csv", "summary.csv")


@pytest.mark.parametrize("case", sorted(CASES))
def test_tables_match_the_stored_files(case: str, tmp_path: Path) -> None:
    scenario_name, policy = CASES[case]
    run = simulate(load_scenario(scenario_name, horizon=3600, days=2), policy)
    write_run(run, tmp_path, plots=False)
    want_dir = GOLDEN / case
    if os.environ.get("WHSIM_REGEN_GOLDEN"):
        want_dir.mkdir(parents=True, exist_ok=True)
        for name in FILES:
            (want_dir / name).write_bytes((tmp_path / name).read_bytes())
    for name in FILES:
        assert (tmp_path / name).read_text() == (want_dir / name).read_text(), name
