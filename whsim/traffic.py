"""Floors on which the pibt navigator's no-gridlock rules cannot hold.

The pibt navigator (``policies.navigation.pibt``) keeps a fleet moving on
floors whose cells lie on cycles (the 2-core) and on dead ends hanging off
them, by sending robots out of dead ends first. Two kinds of floor defeat
that, and ``whsim validate`` warns about them (the scenario still runs):

* a floor with no cycle at all (every cell a dead end: one corridor, a tree),
  where two robots meeting head-on can never pass;
* a fleet that, with the humans, does not fit on the cells of the 2-core, so
  idle robots cannot all leave the dead ends.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from whsim.scenario import Scenario

__all__ = ["traffic_warnings"]


def traffic_warnings(scenario: Scenario) -> list[str]:
    """``field: message`` for each reason pibt may gridlock on this scenario (none: [])."""
    if scenario.navigation.policy != "pibt":
        return []
    layout = scenario.build_layout()
    core = layout.two_core()
    if not core.any():
        return [
            "layout: the floor has no cycle (every cell is on a dead end), so robots "
            "meeting head-on cannot pass; pibt may gridlock. Join two aisles to make a loop"
        ]
    crowd = scenario.fleet.robots + scenario.humans.count
    if crowd >= int(core.sum()):
        return [
            f"fleet.robots: {scenario.fleet.robots} robots and {scenario.humans.count} humans "
            f"do not fit on the floor's {int(core.sum())} cells that lie on a cycle, so idle "
            "robots cannot all leave the dead ends; pibt may gridlock. Use fewer robots"
        ]
    return []
