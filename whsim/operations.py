"""Operations on the floor: batteries and chargers, breakdowns, move delays, handling times.

Every feature is optional (scenario fields ``fleet.battery`` with chargers,
``failures``, ``delays``, ``handling``); a day without them never builds an
:class:`Operations` and runs exactly as before. A day with any of them runs
the reference (numpy) tick of :class:`~whsim.world.World`, which calls the
hooks here; the compiled tick, idle skipping and frozen-tick repetition are
off for it (operations features run the reference tick).

Rules, per robot:

* **Handling.** After picking an order up a robot stands on the cell for the
  order's ``pick_steps``; on reaching an entrance loaded it stands there for
  ``drop_steps`` before the order counts as fulfilled (then a pick station's
  arm time, if any).
* **Breakdowns.** Failures follow an alternating renewal process in calendar
  steps: up for Exp(``mtbf_steps``), down for Exp(``mttr_steps``) (each
  rounded up to whole steps). A failed robot stands where it is, blocks its
  cell and keeps its load; its assignment goes back to the pool.
* **Delays.** Each step, each robot's move fails with ``probability`` (it
  stays; not a blocked step: nothing was in its way).
* **Batteries.** A robot draws ``per_step`` each step (not while charging)
  and ``per_move`` per move. Below ``recharge_below`` x capacity it takes no
  new work, delivers what it carries, then heads for the nearest free
  charger (one robot each, lower robot id first; with none free it waits
  where it is) and charges ``charge_per_step`` a step until it holds
  ``resume_above`` x capacity. A robot that runs empty stops where it is
  (an obstacle) until rescued ``rescue_steps`` later with a full battery.

A robot that is failed, empty, or due to charge is *unavailable*: the
dispatcher sees ``view.available`` False and :meth:`World.assign` refuses to
give it an order. A dispatcher may plan charging itself (``plan_charging``,
see :meth:`request_charging`); the default is the threshold rule above.

Randomness (common random numbers): each feature draws from its own child of
the day's seed (``len(STREAMS) + 1`` failures, ``+ 2`` delays, ``+ 3``
handling, ``+ 4`` battery start charges), all before the day except delays,
which are drawn in blocks of steps in step order, so step ``t`` robot ``i``
reads the same draw under every policy. The other streams are untouched.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from whsim.demand import STREAMS
from whsim.layout import Action

if TYPE_CHECKING:
    from whsim.layout import Layout
    from whsim.scenario import Scenario

__all__ = [
    "BATTERY",
    "DELAYS",
    "FAILURES",
    "HANDLING",
    "STATES",
    "Operations",
    "day_operations",
    "draw_dwell",
    "operations_stream",
]

FAILURES, DELAYS, HANDLING, BATTERY = 1, 2, 3, 4
"""Offsets past ``len(STREAMS)`` of each feature's child of the day seed."""

STATES = ("working", "idle", "charging", "failed", "handling")
"""Robot states of the availability table, in its column order. ``failed``
counts breakdowns and robots that ran empty; ``charging`` counts robots due
to charge (heading to, waiting for, or on a charger)."""

_WORKING, _IDLE, _CHARGING, _FAILED, _HANDLING = range(5)
_STAY = int(Action.STAY)
_NO_ORDER = -1
_DELAY_BLOCK = 2048  # steps of delay draws made at once


def operations_stream(seed: int, day: int, which: int) -> np.random.Generator:
    """Day ``day``'s stream of one feature: child ``len(STREAMS) + which`` of the day seed."""
    ss = np.random.SeedSequence(seed, spawn_key=(day, len(STREAMS) + int(which)))
    return np.random.default_rng(ss)


def draw_dwell(spec: Any, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` handling times in whole steps (>= 0) from an int or a ``DwellDist``."""
    if isinstance(spec, int):
        return np.full(n, int(spec), dtype=np.int64)
    if spec.dist == "constant":
        return np.full(n, round(spec.steps), dtype=np.int64)
    if spec.dist == "uniform":
        lo, hi = math.ceil(spec.low - 1e-9), math.floor(spec.high + 1e-9)
        return rng.integers(lo, max(hi, lo) + 1, size=n).astype(np.int64)
    # Lognormal with the given mean: mu = ln(mean) - sigma^2 / 2.
    mu = math.log(spec.mean) - spec.sigma**2 / 2
    return np.rint(rng.lognormal(mu, spec.sigma, size=n)).astype(np.int64)


def _per_order(steps: np.ndarray, oids: np.ndarray) -> np.ndarray:
    """``steps[oids]``, 0 for orders past the drawn ones (a driver's own, e.g. a test's)."""
    n = len(steps)
    if n == 0:
        return np.zeros(len(oids), dtype=np.int64)
    return np.where(oids < n, steps[np.minimum(oids, n - 1)], 0)


def _failure_schedule(
    n_robots: int, horizon: int, mtbf: float, mttr: float, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Per robot, the steps failures start and their lengths, ``(r, K)`` each.

    Drawn in blocks of up/down pairs until every robot's schedule passes the
    horizon; the draws of robot ``i`` depend on the horizon only, never on a
    policy. A sentinel start past the horizon ends each row.
    """
    k = max(int(2 * horizon / (mtbf + mttr)) + 8, 8)
    ups, downs = [], []
    total = np.zeros(n_robots)
    while True:
        up = np.ceil(rng.exponential(mtbf, size=(n_robots, k)))
        down = np.ceil(rng.exponential(mttr, size=(n_robots, k)))
        ups.append(np.maximum(up, 1))
        downs.append(np.maximum(down, 1))
        total = total + ups[-1].sum(axis=1) + downs[-1].sum(axis=1)
        if np.all(total > horizon):
            break
    up = np.concatenate(ups, axis=1)
    down = np.concatenate(downs, axis=1)
    # Failure j starts after ups 0..j and downs 0..j-1.
    starts = np.cumsum(up, axis=1) + np.concatenate(
        [np.zeros((n_robots, 1)), np.cumsum(down, axis=1)[:, :-1]], axis=1
    )
    sentinel = np.full((n_robots, 1), np.iinfo(np.int64).max // 2, dtype=np.int64)
    return (
        np.concatenate([starts.astype(np.int64), sentinel], axis=1),
        np.concatenate([down.astype(np.int64), np.ones((n_robots, 1), dtype=np.int64)], axis=1),
    )


class Operations:
    """The operations state of one day's fleet, driven by :class:`~whsim.world.World`.

    Args:
        n_robots: Fleet size.
        horizon: Steps in the day (sizes the failure schedule and the hours).
        steps_per_hour: Steps in one hour (the availability table's rows).
        chargers: Cell id of each charger (may be empty without a battery).
        battery: A ``BatterySpec`` (or anything with its fields), or None.
        start_charge: Charge of each robot at the start (with a battery).
        failures: ``(starts, lengths)`` of :func:`_failure_schedule`, or None.
        delay_probability: Chance a move fails; 0 for none.
        delay_rng: The delays stream (with a probability > 0).
        pick_steps: Per order id, steps to stand after its pickup, or None.
        drop_steps: Per order id, steps to stand before its drop-off, or None.

    Per-robot counters (int64 arrays): ``charging_steps``, ``battery_empty``,
    ``empty_steps``, ``failures``, ``failed_steps``, ``delayed_moves``,
    ``handling_steps``; :attr:`availability` counts robot-steps per hour and
    :data:`STATES` state.
    """

    def __init__(
        self,
        n_robots: int,
        horizon: int,
        *,
        steps_per_hour: int = 3600,
        chargers: np.ndarray | None = None,
        battery: Any = None,
        start_charge: np.ndarray | None = None,
        failures: tuple[np.ndarray, np.ndarray] | None = None,
        delay_probability: float = 0.0,
        delay_rng: np.random.Generator | None = None,
        pick_steps: np.ndarray | None = None,
        drop_steps: np.ndarray | None = None,
    ) -> None:
        r = self.n_robots = int(n_robots)
        self.horizon = int(horizon)
        self.steps_per_hour = max(int(steps_per_hour), 1)
        self.chargers = np.asarray([] if chargers is None else chargers, dtype=np.int64)
        self.battery = battery
        self.pick_steps = pick_steps
        self.drop_steps = drop_steps
        self.delay_probability = float(delay_probability)
        self._delay_rng = delay_rng
        self._delay_block = np.zeros((0, r), dtype=bool)
        self._delay_first = 0  # step of the block's first row
        self._fail_start, self._fail_len = failures if failures is not None else (None, None)
        self._fail_ptr = np.zeros(r, dtype=np.int64)

        self.handle_left = np.zeros(r, dtype=np.int64)
        self._drop_started = np.zeros(r, dtype=bool)
        self.fail_left = np.zeros(r, dtype=np.int64)
        self.empty_left = np.zeros(r, dtype=np.int64)
        self.due = np.zeros(r, dtype=bool)  # due to charge: heading to, waiting or charging
        self.charger_of = np.full(r, -1, dtype=np.int64)  # index into chargers
        self._charger_taken = np.zeros(len(self.chargers), dtype=bool)
        self._is_charger = None  # per cell, set in bind
        if battery is not None:
            cap = float(battery.capacity)
            self.charge = (
                np.full(r, cap) if start_charge is None else np.asarray(start_charge, dtype=float)
            )
        else:
            self.charge = np.full(r, np.inf)
        self.available = np.ones(r, dtype=bool)

        self.charging_steps = np.zeros(r, dtype=np.int64)
        self.battery_empty = np.zeros(r, dtype=np.int64)
        self.empty_steps = np.zeros(r, dtype=np.int64)
        self.failures = np.zeros(r, dtype=np.int64)
        self.failed_steps = np.zeros(r, dtype=np.int64)
        self.delayed_moves = np.zeros(r, dtype=np.int64)
        self.handling_steps = np.zeros(r, dtype=np.int64)
        hours = max(math.ceil(self.horizon / self.steps_per_hour), 1)
        self.availability = np.zeros((hours, len(STATES)), dtype=np.int64)
        # Tick-start masks (set in begin_tick, read through the tick).
        self._stay = np.zeros(r, dtype=bool)
        self._handling = np.zeros(r, dtype=bool)
        self._failed = np.zeros(r, dtype=bool)
        self._empty = np.zeros(r, dtype=bool)
        self._charging = np.zeros(r, dtype=bool)
        self._world: Any = None  # the World (typed loosely: world.py imports this module)

    # ------------------------------------------------------------ features
    @property
    def uses_battery(self) -> bool:
        """Robots have batteries."""
        return self.battery is not None

    @property
    def uses_failures(self) -> bool:
        """Robots break down."""
        return self._fail_start is not None

    @property
    def uses_delays(self) -> bool:
        """Moves may fail."""
        return self.delay_probability > 0

    @property
    def uses_handling(self) -> bool:
        """Picks or drops take time."""
        return self.pick_steps is not None or self.drop_steps is not None

    def bind(self, world: Any) -> None:
        """Attach to the world whose tick calls the hooks."""
        self._world = world
        self._is_charger = np.zeros(world.layout.n_cells, dtype=bool)
        self._is_charger[self.chargers] = True
        self._update_available()

    # ----------------------------------------------------------- tick start
    def begin_tick(self, t: int) -> None:
        """State changes due at the start of tick ``t``, before the dispatcher decides.

        Failures start; robots under the threshold become due to charge;
        due robots that carry nothing reserve a free charger; newly
        unavailable robots lose their assignment (not their load).
        """
        w = self._world
        assert w is not None, "bind the operations to a world first"
        if self._fail_start is not None:
            idx = np.arange(self.n_robots)
            nxt = self._fail_start[idx, self._fail_ptr]
            start = (self.fail_left == 0) & (nxt <= t)
            if np.count_nonzero(start):
                self.fail_left[start] = self._fail_len[idx[start], self._fail_ptr[start]]
                self._fail_ptr[start] += 1
                self.failures += start
        if self.battery is not None:
            low = self.charge < float(self.battery.recharge_below) * float(self.battery.capacity)
            self.due |= low & (self.empty_left == 0)
            self._reserve_chargers(w)
        self._update_available()
        unavailable = ~self.available
        if np.count_nonzero(unavailable):
            w._robot_order[unavailable] = _NO_ORDER  # the order goes back to the pool

    def request_charging(self, robots: np.ndarray) -> None:
        """A dispatcher's charging plan: send these robots (a bool mask) to charge.

        Robots already full enough (at ``resume_above``), failed or empty are
        left alone. Call before the dispatcher assigns (the engine does, with
        a dispatcher's ``plan_charging(view)``).
        """
        if self.battery is None:
            return
        mask = np.asarray(robots, dtype=bool)
        full = self.charge >= float(self.battery.resume_above) * float(self.battery.capacity)
        self.due |= mask & ~full & (self.empty_left == 0)
        if self._world is not None:
            self._reserve_chargers(self._world)
            self._update_available()
            self._world._robot_order[~self.available] = _NO_ORDER

    def _reserve_chargers(self, w: Any) -> None:
        want = np.flatnonzero(
            self.due & (self.charger_of < 0) & (w._robot_load == _NO_ORDER) & (self.empty_left == 0)
        )
        if not len(want) or self._charger_taken.all():
            return
        dist = w.layout.pairwise(w._robot_cell[want], self.chargers)
        for row, robot in enumerate(want.tolist()):  # lower robot id first
            free = ~self._charger_taken
            if not free.any():
                break
            d = np.where(free, dist[row], np.iinfo(np.int32).max)
            j = int(np.argmin(d))  # nearest; the lowest charger index on ties
            self.charger_of[robot] = j
            self._charger_taken[j] = True

    def _update_available(self) -> None:
        self.available[:] = ~(self.due | (self.fail_left > 0) | (self.empty_left > 0))

    # ------------------------------------------------------------ the tick
    def forced_moves(self, moves: np.ndarray, t: int, loaded: np.ndarray, order: np.ndarray):
        """Moves after the rules: dwelling, failed, empty and charging robots stay;
        delayed moves fail. Also records the tick's state counts."""
        w = self._world
        cell = w._robot_cell
        self._failed = self.fail_left > 0
        self._empty = self.empty_left > 0
        self._handling = (self.handle_left > 0) & ~self._failed
        on_charger = self.charger_of >= 0
        self._charging = on_charger & self.due & ~self._empty
        if np.count_nonzero(self._charging):
            self._charging &= cell == self.chargers[np.maximum(self.charger_of, 0)]
        stay = self._failed | self._empty | self._handling | self._charging
        if np.count_nonzero(stay):
            moves = np.where(stay, _STAY, moves)
        if self.delay_probability > 0:
            row = t - self._delay_first
            if row >= len(self._delay_block) or row < 0:
                self._draw_delays(t)
                row = t - self._delay_first
            delayed = self._delay_block[row] & (moves != _STAY)
            if np.count_nonzero(delayed):
                moves = np.where(delayed, _STAY, moves)
                self.delayed_moves += delayed
        # The tick's state per robot (first match): failed, charging, handling, working, idle.
        state = np.where(loaded | (order != _NO_ORDER), _WORKING, _IDLE)
        if w._has_station:
            state[w._dwell_left > 0] = _HANDLING
        state[self._handling] = _HANDLING
        state[self.due] = _CHARGING
        state[self._failed | self._empty] = _FAILED
        hour = min(t // self.steps_per_hour, len(self.availability) - 1)
        self.availability[hour] += np.bincount(state, minlength=len(STATES))
        self.charging_steps += self.due
        self.failed_steps += self._failed
        self.empty_steps += self._empty
        self.handling_steps += self._handling
        return moves

    def _draw_delays(self, t: int) -> None:
        # Blocks are drawn in step order from step 0, so row t is the same
        # whichever steps a policy computes (skipped blocks are drawn too).
        while self._delay_first + len(self._delay_block) <= t:
            self._delay_first += len(self._delay_block)
            p = self.delay_probability
            self._delay_block = self._delay_rng.random((_DELAY_BLOCK, self.n_robots)) < p

    def after_moves(self, moved: np.ndarray) -> None:
        """Battery use and charging for the tick; countdowns of failures and handling."""
        if self.battery is not None:
            b = self.battery
            cap = float(b.capacity)
            use = np.where(self._charging, 0.0, float(b.per_step)) + float(b.per_move) * moved
            use[self._empty] = 0.0
            self.charge -= use
            if np.count_nonzero(self._charging):
                self.charge[self._charging] = np.minimum(
                    self.charge[self._charging] + float(b.charge_per_step), cap
                )
                done = self._charging & (self.charge >= float(b.resume_above) * cap)
                if np.count_nonzero(done):
                    self._release(done)
            # Rescue: the battery is swapped in place after rescue_steps.
            if np.count_nonzero(self._empty):
                self.empty_left[self._empty] -= 1
                back = self._empty & (self.empty_left == 0)
                self.charge[back] = cap
            ran_out = (self.charge <= 0) & (self.empty_left == 0) & ~self._empty
            if np.count_nonzero(ran_out):
                self.charge[ran_out] = 0.0
                self.empty_left[ran_out] = int(b.rescue_steps)
                self.battery_empty += ran_out
                self._release(ran_out)
        if np.count_nonzero(self._failed):
            self.fail_left[self._failed] -= 1
        if np.count_nonzero(self._handling):
            self.handle_left[self._handling] -= 1

    def _release(self, robots: np.ndarray) -> None:
        held = robots & (self.charger_of >= 0)
        self._charger_taken[self.charger_of[held]] = False
        self.charger_of[robots] = -1
        self.due[robots] = False

    def gate_drops(self, dropped: np.ndarray, load: np.ndarray) -> np.ndarray:
        """Loaded robots on an entrance that may drop off now (their drop dwell is over)."""
        if self.drop_steps is None or not np.count_nonzero(dropped):
            return dropped
        new = dropped & ~self._drop_started & (self.handle_left == 0)
        if np.count_nonzero(new):
            steps = _per_order(self.drop_steps, load[new])
            self._drop_started[new] = steps > 0
            self.handle_left[new] = steps
        out = dropped & (self.handle_left == 0) & ~self._failed
        self._drop_started[out] = False
        return out

    def on_pickups(self, picked: np.ndarray, oids: np.ndarray) -> None:
        """Robots that just picked ``oids`` up stand for the orders' pick steps."""
        if self.pick_steps is not None:
            self.handle_left[picked] = _per_order(self.pick_steps, oids)

    def end_tick(self) -> None:
        """Availability after the tick (a robot repaired, rescued or charged works again)."""
        self._update_available()

    # ---------------------------------------------------------------- goals
    def goals(self, goal: np.ndarray) -> None:
        """Adjust the rule goals in place: due robots that carry nothing head for
        their charger (or wait without one), stopped robots stay, and an idle
        robot standing on a charger steps off it to its nearest entrance."""
        w = self._world
        cell = w._robot_cell
        empty_hand = w._robot_load == _NO_ORDER
        heading = self.due & empty_hand
        if np.count_nonzero(heading):
            has = heading & (self.charger_of >= 0)
            goal[has] = self.chargers[self.charger_of[has]]
            wait = heading & (self.charger_of < 0)
            goal[wait] = cell[wait]
        stopped = (self.fail_left > 0) | (self.empty_left > 0) | (self.handle_left > 0)
        goal[stopped] = cell[stopped]
        if len(self.chargers):
            idle = ~self.due & empty_hand & (w._robot_order == _NO_ORDER) & ~stopped
            squatting = idle & self._is_charger[cell]
            if np.count_nonzero(squatting):
                goal[squatting] = w.layout.nearest_entrance[cell[squatting]]

    # -------------------------------------------------------------- results
    def summary(self) -> dict[str, int]:
        """Day totals for ``summary.csv``: only the columns of the features in use."""
        out: dict[str, int] = {}
        for name in self.columns():
            out[name] = int(getattr(self, name).sum())
        return out

    def columns(self) -> list[str]:
        """Names of the per-robot counters of the features in use, in column order."""
        cols: list[str] = []
        if self.uses_battery:
            cols += ["charging_steps", "battery_empty", "empty_steps"]
        if self.uses_failures:
            cols += ["failures", "failed_steps"]
        if self.uses_delays:
            cols += ["delayed_moves"]
        if self.uses_handling:
            cols += ["handling_steps"]
        return cols

    def per_robot(self) -> dict[str, np.ndarray]:
        """Per-robot counters of the features in use (copies)."""
        return {name: getattr(self, name).copy() for name in self.columns()}

    def availability_table(self) -> Any:
        """Robot-steps per hour and state (a DataFrame: ``hour`` then :data:`STATES`)."""
        import pandas as pd

        df = pd.DataFrame(self.availability, columns=list(STATES))
        df.insert(0, "hour", np.arange(1, len(df) + 1))
        return df


def day_operations(
    scenario: Scenario, layout: Layout, day: int, n_orders: int, n_robots: int
) -> Operations | None:
    """The day's :class:`Operations` (None when the scenario uses no feature).

    Every draw is made here, before the day, except the delays (see the module).
    """
    if not scenario.operations:
        return None
    seed, horizon = scenario.seed, int(scenario.horizon)
    kw: dict[str, Any] = {}
    battery = scenario.fleet.battery
    if battery is not None:
        kw["chargers"] = np.array(
            [layout.cell_at(r, c) for r, c in scenario.layout.charger_coords()], dtype=np.int64
        )
        kw["battery"] = battery
        cap = float(battery.capacity)
        if battery.start == "spread":
            rng = operations_stream(seed, day, BATTERY)
            kw["start_charge"] = rng.uniform(float(battery.recharge_below), 1.0, n_robots) * cap
        else:
            kw["start_charge"] = np.full(n_robots, cap)
    if scenario.failures is not None:
        f = scenario.failures
        kw["failures"] = _failure_schedule(
            n_robots, horizon, float(f.mtbf_steps), float(f.mttr_steps),
            operations_stream(seed, day, FAILURES),
        )  # fmt: skip
    if scenario.delays is not None and scenario.delays.probability > 0:
        kw["delay_probability"] = float(scenario.delays.probability)
        kw["delay_rng"] = operations_stream(seed, day, DELAYS)
    if scenario.handling is not None:
        rng = operations_stream(seed, day, HANDLING)
        kw["pick_steps"] = draw_dwell(scenario.handling.pick_steps, n_orders, rng)
        kw["drop_steps"] = draw_dwell(scenario.handling.drop_steps, n_orders, rng)
    steps_per_hour = round(3600 / float(scenario.step_seconds))
    return Operations(n_robots, horizon, steps_per_hour=steps_per_hour, **kw)
