"""The order log's own CSV writer (``staging.csv_rows``) gives pandas' bytes, or declines."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from whsim.engine import simulate
from whsim.report.staging import csv_rows, orders_log_csv
from whsim.scenario import load_scenario


def pandas_rows(frame: pd.DataFrame) -> str:
    return frame.to_csv(index=False, header=False, lineterminator="\n")


@pytest.fixture(scope="module")
def run():
    return simulate(load_scenario("seed-replica", horizon=3_600, days=2), "asnas")


def test_a_simulated_order_log_is_written_as_pandas_writes_it(run) -> None:
    for day in run.days:
        assert day.orders["pickup"].isna().any()  # orders still waiting: missing floats
        assert csv_rows(day.orders) == pandas_rows(day.orders)
    assert orders_log_csv(run) == run.orders_log().to_csv(index=False, lineterminator="\n")


FRAMES = {
    "quoting": pd.DataFrame(
        {
            "i": [1, -2, 3],
            "s": ["x,y", 'he said "hi"', "line\nbreak"],
            "f": [np.nan, 1e16, -0.0],
            "b": [True, False, True],
            "u": np.array([1, 2, 255], dtype=np.uint8),
        }
    ),
    "plain": pd.DataFrame({"i": [1, 2], "s": ["A", " b "], "f": [np.inf, 5e-324]}),
    "empty string": pd.DataFrame({"i": [1, 2], "s": ["", "x"]}),
    "one column": pd.DataFrame({"s": ["", "a"]}),
    "carriage return": pd.DataFrame({"i": [1], "s": ["a\rb"]}),
    "object strings": pd.DataFrame({"i": [1], "s": pd.Series(["x"], dtype=object)}),
    "no rows": pd.DataFrame({"i": pd.Series([], dtype=np.int64), "f": pd.Series([], dtype=float)}),
    "unicode": pd.DataFrame({"i": [1], "s": ["é ü"]}),
}


@pytest.mark.parametrize("name", FRAMES)
def test_edge_cases_are_written_as_pandas_writes_them(name: str) -> None:
    assert csv_rows(FRAMES[name]) == pandas_rows(FRAMES[name])


def test_floats_are_written_with_the_digits_numpy_gives_pandas() -> None:
    rng = np.random.default_rng(0)
    bits = rng.integers(0, 2**64, size=200_000, dtype=np.uint64).view(np.float64)
    special = [0.0, -0.0, 1e16, 9999999999999998.0, 1e-4, 9.999999999999999e-05, 5e-324]
    values = np.concatenate([bits[np.isfinite(bits)], rng.random(1_000) * 1e5, special])
    frame = pd.DataFrame({"f": values})
    assert csv_rows(frame) == pandas_rows(frame)


@pytest.mark.parametrize(
    "frame",
    [
        pd.DataFrame({"s": ["a", None]}),
        pd.DataFrame({"f": np.array([1.5], dtype=np.float32)}),
        pd.DataFrame({"c": pd.Categorical(["a"])}),
        pd.DataFrame({"n": pd.array([1, None], dtype="Int64")}),
        pd.DataFrame([[1, 2]], columns=["a", "a"]),
        pd.DataFrame({"o": pd.Series([1, "a"], dtype=object)}),
    ],
    ids=["missing string", "float32", "categorical", "nullable int", "duplicate", "mixed"],
)
def test_other_columns_are_left_to_pandas(frame: pd.DataFrame) -> None:
    assert csv_rows(frame) is None


def test_compare_turns_days_into_csv_rows_as_they_arrive(run, monkeypatch) -> None:
    from whsim.cli.compare import _ReportPrep
    from whsim.report import staging

    prep = _ReportPrep()
    for day in run.days:
        prep.add(day)
    prep.close()
    assert all(staging._DAY_CSV[id(day)][0]() is day for day in run.days)
    assert orders_log_csv(run) == run.orders_log().to_csv(index=False, lineterminator="\n")

    def broken(day) -> None:
        raise RuntimeError("no rows")

    monkeypatch.setattr(staging, "cache_orders_csv", broken)
    prep = _ReportPrep()
    for day in run.days:
        prep.add(day)
    prep.close()  # returns: the report makes the rows itself
