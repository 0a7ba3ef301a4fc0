"""A dispatcher's ``day_report`` reaches the summary, the timings and the run folder."""

from __future__ import annotations

import pandas as pd

from policies.base import make_navigator
from policies.dispatch.asnas import AsnasSwap
from whsim.engine import DayEngine
from whsim.metrics import RunResult
from whsim.report.render import write_run
from whsim.scenario import load_scenario


class Reporting(AsnasSwap):
    """ASNAS with swap that also reports how often it was asked."""

    def reset(self, view, rng, context) -> None:
        self.calls = 0

    def assign(self, view):
        self.calls += 1
        return super().assign(view)

    def day_report(self) -> dict:
        return {
            "summary": {"assign_calls": self.calls},
            "timing": {"made_up_seconds": 0.5},
            "traces": {"call_trace": pd.DataFrame({"n": [self.calls], "flag": ["x"]})},
        }


def test_day_report_lands_in_summary_timings_and_a_trace_file(tmp_path):
    scn = load_scenario("seed-replica", horizon=600, days=1)
    day = DayEngine(scn, 1, Reporting(), make_navigator("shortest-path")).run()
    assert day.extra["assign_calls"] == day.ticks
    assert day.extra["orders_bound"] >= day.fulfilled.sum()
    run = RunResult(scn, "reporting", "reporting", "shortest-path", days=[day])
    write_run(run, tmp_path, plots=False)
    summary = pd.read_csv(tmp_path / "summary.csv")
    assert summary["assign_calls"].tolist() == [day.ticks]
    assert pd.read_csv(tmp_path / "timings.csv")["made_up_seconds"].tolist() == [0.5]
    trace = pd.read_csv(tmp_path / "call_trace.csv")
    assert trace.columns.tolist() == ["day", "n", "flag"]
    assert trace["n"].tolist() == [day.ticks]
    assert "call_trace" in (tmp_path / "report.md").read_text()
