"""Shared by the replay tests: the days they replay and the simulation's own state log."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np

from policies.base import make_dispatcher, make_navigator
from whsim.engine import DayEngine, resolve_policies
from whsim.replay import robot_codes
from whsim.scenario import Scenario, load_scenario


def seed_day(horizon: int = 21_600) -> Scenario:
    """The seed-replica scenario, on a shorter day (six hours by default) to keep tests quick."""
    return load_scenario("seed-replica", horizon=horizon, days=1)


def fleet_day(horizon: int = 600, robots: int = 50, humans: int = 4) -> Scenario:
    """warehouse-10-20 with ``robots`` robots on pibt and a few humans walking about."""
    sc = load_scenario("warehouse-10-20", horizon=horizon, days=1)
    return sc.model_copy(
        update={
            "fleet": sc.fleet.model_copy(update={"robots": robots}),
            "humans": sc.humans.model_copy(update={"count": humans}),
        }
    )


def reference_states(scenario: Scenario, day: int, steps: Iterable[int]) -> dict[int, dict]:
    """The world itself at each step, read from a plain engine run (no recorder).

    ``DayEngine.run_until(s)`` stops before anything at time ``s`` happens,
    which is the replay's definition of the state at step ``s``.
    """
    d_spec, n_spec = resolve_policies(scenario)
    engine = DayEngine(scenario, day, make_dispatcher(d_spec), make_navigator(n_spec))
    out = {}
    for s in sorted(set(steps)):
        if s > 0:
            engine.run_until(s)
        out[s] = world_state(engine, s)
    return out


def world_state(engine: DayEngine, step: int) -> dict[str, Any]:
    """What ``window.whsimReplay.state()`` must return, read straight off the world."""
    world = engine.world
    view = world.view
    return {
        "step": step,
        "robots": view.robot_cell.tolist(),
        "codes": robot_codes(world).tolist(),
        "loads": view.robot_load.tolist(),
        "orders": np.flatnonzero(view.cell_order != -1).tolist(),
        "humans": view.human_cell.tolist(),
        "fulfilled": int(world.fulfilled.sum()),
        "waiting": int(world.n_waiting),
        "lost": int(world.lost),
    }
