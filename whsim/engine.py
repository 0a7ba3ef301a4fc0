"""The SimPy day: arrivals, humans and the fleet tick driving one World.

Time unit: one step (``scenario.step_seconds`` seconds, 1 s by default); a
day is ``scenario.horizon`` steps (64,800 = 18 h in seed 000).

Processes, in the order SimPy runs them at equal times:

* **humans** move one cell per step at each integer time (random walk);
* **fleet** ticks at integer times: the dispatcher assigns, the navigator
  picks moves, the world resolves and applies them (pickups and drop-offs
  are stamped at the end of the tick, ``t + 1``);
* **arrivals** add orders at their (continuous) arrival times; an order
  arriving in ``(t - 1, t)`` is seen by the tick at ``t``.

When no robot has anything to do and no order waits, the fleet process
sleeps until the next arrival instead of ticking through the quiet stretch.
Nothing changes in such ticks (robots idle, no policy draws randomness), so
the tables are identical to ticking every step (tested), and a seed-replica
day costs a fraction of its 64,800 ticks. Likewise, a tick that no other event
precedes (no arrival, human move or end of ``run_until`` due by then) runs
straight after the previous one, without a trip through the event queue;
with ASNAS (with or without swap) or Hungarian and the shortest-path
navigator, such a chain of ticks is one compiled call
(:mod:`policies.fleet_loop`), the same kernels in the same order, so the
tables are again those of ticking every step (tested).

Randomness: ``SeedSequence(scenario.seed, spawn_key=(k,))`` is day k's seed
(k = 1..N), i.e. the k-th child of the scenario seed; its children are the
streams for arrivals, class assignment, humans, the dispatcher and the
navigator, in that order. Arrivals are drawn before the day starts, from
their own stream, so every policy sees the same orders on day k. With a
``pick_station``, each order's handling time is drawn before the day too, from
child 5 of the day's seed (:func:`pick_station_stream`), so every policy sees
the same handling times as well. Batteries, breakdowns, delays and handling
times (:mod:`whsim.operations`) draw from children 6 to 9; a day that uses
any of them runs the reference tick of every step (no idle skipping, no
frozen-tick repetition), so their clocks run through quiet stretches too.
"""

from __future__ import annotations

import math
import time as _time
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd
import simpy

from policies import fleet_loop
from policies.base import (
    DEFAULT_NAVIGATOR,
    Dispatcher,
    Navigator,
    PolicyContext,
    PolicySpec,
    make_dispatcher,
    make_navigator,
    parse_policy_spec,
    policy_params,
)
from policies.base import _load as _load_policy
from whsim.bounds import orders_upper_bound
from whsim.demand import (
    Arrivals,
    DayStreams,
    cells_of,
    day_demand,
    day_streams,
    default_start_cells,
    pick_station_stream,
    start_cells,
)
from whsim.errors import WhsimError
from whsim.metrics import (
    ORDER_LOG_COLUMNS,
    DayResult,
    RunResult,
    frozen_robots,
    gridlock_window,
    hourly_fulfilled,
)
from whsim.operations import day_operations
from whsim.world import OrderStatus, StepOutcome, World

if TYPE_CHECKING:
    from whsim.scenario import Scenario

__all__ = [
    "DayEngine",
    "DayStreams",
    "day_demand",
    "day_streams",
    "default_start_cells",
    "pick_station_stream",
    "policy_label",
    "resolve_policies",
    "simulate",
    "simulate_day",
    "start_cells",
]


def _interrupt_behind(exc: BaseException) -> KeyboardInterrupt | None:
    """The ``KeyboardInterrupt`` among ``exc``'s causes and contexts, or None."""
    seen: set[int] = set()
    stack: list[BaseException | None] = [exc.__cause__, exc.__context__]
    while stack:
        e = stack.pop()
        if e is None or id(e) in seen:
            continue
        if isinstance(e, KeyboardInterrupt):
            return e
        seen.add(id(e))
        stack += [e.__cause__, e.__context__]
    return None


class DayEngine:
    """One simulated day of a scenario under a dispatcher and a navigator.

    Args:
        scenario: The resolved scenario.
        day: 1-based day number (selects the day's seed).
        dispatcher: Decides assignments.
        navigator: Decides moves.
        skip_idle: Sleep through stretches with nothing to do (identical
            results; False ticks every step, for tests and learning envs).
        arrivals: Replace the day's drawn arrival stream (tests, replays).
        observer: Called as ``observer(now, world)`` after each change the
            engine makes to robots or humans: each fleet tick, each human
            move and the end of each idle stretch (:mod:`whsim.replay`
            records a day with it). It must not change the world.

    Use :meth:`run` for a whole day, or :meth:`run_until` to advance it
    step by step (the Gymnasium envs do), then :meth:`result`.
    """

    def __init__(
        self,
        scenario: Scenario,
        day: int,
        dispatcher: Dispatcher,
        navigator: Navigator,
        *,
        skip_idle: bool = True,
        arrivals: Arrivals | None = None,
        observer: Callable[[float, World], None] | None = None,
    ) -> None:
        self.scenario = scenario
        self.day = day
        self.dispatcher = dispatcher
        self.navigator = navigator
        self.skip_idle = skip_idle and not getattr(dispatcher, "needs_every_tick", False)
        # Operations features run on the clock (failures, charging): every tick is computed.
        self.skip_idle = self.skip_idle and not scenario.operations
        self.observer = observer
        self.horizon = int(scenario.horizon)
        self.layout = layout = scenario.build_layout()
        self.streams = streams = day_streams(scenario.seed, day)
        fleet = scenario.fleet
        self.idle_return = fleet.idle == "return"

        self.class_cells, self.arrivals = day_demand(scenario, day, streams)
        if arrivals is not None:
            self.arrivals = arrivals  # a hand-made stream (tests, replays)

        # Pick station: one handling time per arrival, drawn before the day (CRN).
        self.station_cells: np.ndarray | None = None
        self.handling: np.ndarray | None = None
        if scenario.pick_station is not None:
            from whsim.pickstation import day_handling

            self.station_cells, self.handling = day_handling(
                scenario, layout, len(self.arrivals), pick_station_stream(scenario.seed, day)
            )

        self.start = start = start_cells(scenario)
        humans = scenario.humans
        if humans.count and humans.start is not None:
            human_cells = cells_of(layout, humans.start)
        elif humans.count:
            pool = np.flatnonzero(~layout.is_entrance)
            pool = pool[~np.isin(pool, start)]
            human_cells = np.sort(streams.humans.choice(pool, size=humans.count, replace=False))
        else:
            human_cells = np.empty(0, dtype=np.int64)

        self.operations = day_operations(scenario, layout, day, len(self.arrivals), len(start))
        self.world = World(
            layout,
            start,
            entrance_capacity=fleet.entrance_capacity,
            patience=fleet.patience,
            human_cells=human_cells,
            expected_orders=len(self.arrivals) + 16,
            station_cells=self.station_cells,
            operations=self.operations,
        )
        context = PolicyContext(
            idle_return=self.idle_return,
            horizon=self.horizon,
            day=day,
            scenario_name=scenario.name,
            step_seconds=float(scenario.step_seconds),
        )
        dispatcher.reset(self.world.view, streams.dispatcher, context)
        navigator.reset(self.world.view, streams.navigator, context)

        self.ticks = 0
        self.ticks_compiled = 0  # of them, those computed by the compiled fleet loop
        self.decision_seconds = 0.0
        self._next_tick = 0  # the next fleet tick to compute
        self._wake: simpy.Event | None = None
        self._wall = 0.0
        self.env = simpy.Environment()
        if len(human_cells):
            self.env.process(self._humans())
        self.env.process(self._fleet())
        self.env.process(self._arrivals())

    # -------------------------------------------------------------- processes
    def _humans(self):
        rng = self.streams.humans
        n = len(self.world.view.human_cell)
        for _ in range(self.horizon):
            self.world.move_humans(rng.integers(1, 5, size=n))
            self._observe()
            if self._wake is not None and not self._wake.triggered and self._nav_busy():
                self._wake.succeed()  # a human got boxed in while the fleet slept
            yield self.env.timeout(1)

    def _arrivals(self):
        env, world = self.env, self.world
        arr = self.arrivals
        handling = self.handling.tolist() if self.handling is not None else [0] * len(arr)
        for t, cell, cls, h in zip(
            arr.times.tolist(), arr.cells.tolist(), arr.classes.tolist(), handling, strict=True
        ):
            yield env.timeout(t - env.now)
            world.add_order(cell, cls, t, handling=h)
            if self._wake is not None and not self._wake.triggered:
                self._wake.succeed()

    def _fleet(self):
        env, world = self.env, self.world
        horizon = self.horizon
        # An observer is told env.now, so it needs each tick at its own time.
        chain = self.observer is None
        # Frozen ticks (see _repeat_frozen) need a dispatcher whose answer is
        # a function of the state and a navigator that says how long its own is.
        steady = getattr(self.navigator, "steady_ticks", None)
        if not (chain and getattr(self.dispatcher, "pure", False)) or self.operations is not None:
            steady = None
        # ASNAS or Hungarian with shortest-path: chained ticks in one compiled
        # call (policies.fleet_loop); an observer needs each tick on its own.
        fleet = (
            fleet_loop.build(world, self.dispatcher, self.navigator, self.idle_return)
            if chain
            else None
        )
        while self._next_tick < horizon:
            t = self._next_tick
            if self.skip_idle and not world.has_work(self.idle_return) and not self._nav_busy():
                self._wake = env.event()
                yield self._wake
                self._wake = None
                resume = min(math.ceil(env.now), horizon)
                world.skip_idle(resume - t)
                self._observe()  # blocked streaks end here
                self._next_tick = resume
                if resume >= horizon:
                    return
                yield env.timeout(resume - env.now)
                continue
            if fleet is not None:
                t, outcome = self._compiled_ticks(fleet, t)
            else:
                outcome = self._tick(t)
            self._next_tick = t + 1
            if steady is not None:
                self._next_tick += self._repeat_frozen(t + 1, outcome, steady)
                t = self._next_tick - 1
            if chain and t + 1 < horizon and env.peek() > t + 1:
                # No event comes before the next tick (no arrival, human move
                # or end of run_until is due by then, and only another process
                # could add one): computing it now, without a trip through the
                # event queue, changes nothing but the cost.
                continue
            # t + 1 - now is exact (Sterbenz), so ticks stay on integer times.
            yield env.timeout(t + 1 - env.now)

    def _compiled_ticks(self, fleet, t: int) -> tuple[int, StepOutcome]:
        """Tick ``t`` and the ticks chained after it in one compiled call.

        The chain is what :meth:`_fleet` would compute without a trip
        through the event queue: the ticks before the next event. Where the
        loop leaves a tick to Python (see :mod:`policies.fleet_loop`), it is
        computed here by :meth:`_tick`. Returns the last tick computed and its
        outcome. The loop's whole time counts as decision time: its dispatch,
        navigation and moves cannot be timed apart.
        """
        due = self.env.peek()  # inf when nothing is scheduled
        end = min(math.ceil(due), self.horizon) if due < self.horizon else self.horizon
        start = _time.perf_counter()
        run = fleet.run(t, max(end, t + 1), self.skip_idle)
        self.decision_seconds += _time.perf_counter() - start
        self.ticks += run.ticks
        self.ticks_compiled += run.ticks
        if run.before:
            return run.next_tick, self._tick(run.next_tick)
        return run.next_tick - 1, run.outcome

    def _repeat_frozen(self, t: int, outcome, steady) -> int:
        """Skip the ticks from ``t`` on that repeat the last one; how many.

        A tick in which no robot moved, picked up or dropped off leaves the
        state as it was but for counters, so the next one sees it again: the
        same assignment (a pure dispatcher), the same goals, the same moves
        (for as many ticks as ``steady`` says) and the same refusals, unless an
        event comes first. The world accounts such ticks at once
        (:meth:`~whsim.world.World.repeat_frozen`); the tables are those of
        ticking them (tested).
        """
        if not self.world.frozen or getattr(self.navigator, "waiting", None) is not None:
            return 0
        # Ticks before the next event (an arrival at tick time comes first).
        due = self.env.peek()  # inf when nothing is scheduled
        room = (min(math.ceil(due), self.horizon) if due < self.horizon else self.horizon) - t
        k = min(steady(self.world.view), room)
        if k <= 0 or not self.world.repeat_frozen(k, outcome.blocked):
            return 0
        self.ticks += k  # ticks the fleet was awake for, as when each is computed
        return k

    def _nav_busy(self) -> bool:
        # A navigator may move robots that have no work (pibt: out of dead ends,
        # away from a boxed-in human); then the quiet stretch is ticked through.
        needs_tick = getattr(self.navigator, "needs_tick", None)
        return bool(needs_tick(self.world.view)) if needs_tick is not None else False

    def _tick(self, t: int) -> StepOutcome:
        world = self.world
        view = world.view
        world.now = float(t)
        start = _time.perf_counter()
        if self.operations is not None:
            world.begin_tick(t)
            plan = getattr(self.dispatcher, "plan_charging", None)
            if callable(plan):  # a dispatcher may send robots to charge itself
                self.operations.request_charging(plan(view))
        world.assign(self.dispatcher.assign(view))
        moves = self.navigator.moves(view, world.goals(self.idle_return))
        self.decision_seconds += _time.perf_counter() - start
        outcome = world.step(moves, t + 1, waiting=getattr(self.navigator, "waiting", None))
        self.ticks += 1
        self._observe()
        return outcome

    def _observe(self) -> None:
        if self.observer is not None:
            self.observer(self.env.now, self.world)

    # ---------------------------------------------------------------- driving
    @property
    def now(self) -> float:
        """Simulation time in steps."""
        return self.env.now

    def run_until(self, t: float) -> None:
        """Advance the day to time ``t`` (at most the horizon).

        Raises:
            KeyboardInterrupt: On Ctrl-C (or SIGTERM's
                :class:`~whsim.cli.common.Terminated`), also when it lands
                while a compiled kernel calls back into Python: numba reports
                that as a ``SystemError`` caused by the interrupt, which is
                raised here as the interrupt itself, so the run stops as an
                interrupted one.
        """
        start = _time.perf_counter()
        try:
            self.env.run(until=min(t, self.horizon))
        except SystemError as exc:
            interrupt = _interrupt_behind(exc)
            if interrupt is None:
                raise
            raise interrupt.with_traceback(interrupt.__traceback__) from None
        self._wall += _time.perf_counter() - start

    def run(self) -> DayResult:
        """Simulate the rest of the day and return its result."""
        self.run_until(self.horizon)
        return self.result()

    def result(self) -> DayResult:
        """The day's :class:`~whsim.metrics.DayResult` (call at the horizon)."""
        world = self.world
        if self._next_tick < self.horizon and self.env.now >= self.horizon:
            # The fleet slept past the last arrival: the rest of the day is idle.
            world.skip_idle(self.horizon - self._next_tick)
            self._next_tick = self.horizon
        # The day's bound depends on the arrivals only, so every policy shares it.
        extra: dict = {
            "orders_bound": orders_upper_bound(
                self.layout, self.arrivals, len(self.start), self.horizon, self.start
            )
        }
        if self.handling is not None:
            extra["pick_station_dwell_steps"] = int(world.dwell_steps.sum())
            extra["pick_station_mean_handling_steps"] = (
                float(self.handling.mean()) if len(self.handling) else 0.0
            )
        if self.scenario.demand.source is not None:
            # An order file's orders past the horizon never arrive: say how many.
            extra["orders_dropped_past_horizon"] = int(self.arrivals.dropped)
        timing_extra: dict = {"ticks_compiled": self.ticks_compiled}
        traces: dict = {}
        counters = {}
        if self.operations is not None:
            extra.update(self.operations.summary())
            counters = self.operations.per_robot()
            traces["availability"] = self.operations.availability_table()
        # A dispatcher may report figures of its own (see policies.base.Dispatcher).
        day_report = getattr(self.dispatcher, "day_report", None)
        if callable(day_report):
            report = day_report() or {}
            extra.update(report.get("summary", {}))
            timing_extra.update(report.get("timing", {}))
            traces.update(report.get("traces", {}))
        orders = self.order_log()
        # Gridlock: measured up to the last tick computed (the horizon once the
        # day is over), so a result taken mid-day does not see a false freeze.
        end = self._next_tick
        frozen = frozen_robots(world, end, gridlock_window(self.scenario, end))
        hourly = hourly_fulfilled(
            orders["dropoff"].to_numpy(dtype=float), end, float(self.scenario.step_seconds)
        )
        return DayResult(
            day=self.day,
            horizon=self.horizon,
            distance=world.distance.copy(),
            fulfilled=world.fulfilled.copy(),
            pickups=world.pickups.copy(),
            idle_steps=world.idle_steps.copy(),
            blocked_steps=world.blocked_steps.copy(),
            stalls=world.stalls.copy(),
            orders=orders,
            arrivals_by_cell=world.arrivals_by_cell.copy(),
            visits=world.visits.copy(),
            ticks=self.ticks,
            decision_seconds=self.decision_seconds,
            wall_seconds=self._wall,
            extra=extra,
            timing_extra=timing_extra,
            traces=traces,
            blocked_by_cell=world.blocked_by_cell.copy(),
            last_moved=world.last_moved.copy(),
            frozen_robots=frozen + 1,
            frozen_cells=self.layout.coords[world.view.robot_cell[frozen]].reshape(-1, 2).copy(),
            hourly_fulfilled=hourly,
            robot_counters=np.array(list(counters.values()), dtype=np.int64).reshape(
                len(counters), len(self.start)
            ),
            robot_counter_names=np.array(list(counters), dtype="<U32"),
        )

    def order_log(self) -> pd.DataFrame:
        """One row per arrival so far (columns :data:`~whsim.metrics.ORDER_LOG_COLUMNS`)."""
        t = self.world.order_table()
        coords = self.layout.coords[t["cell"]]
        names = np.array(self.scenario.class_names(), dtype=object)
        df = pd.DataFrame(
            {
                "day": self.day,
                "id": t["id"],
                "cell": t["cell"],
                "row": coords[:, 0],
                "col": coords[:, 1],
                "class": names[t["class"]],
                "arrival": t["arrival"],
                "pickup": t["pickup"],
                "dropoff": t["dropoff"],
                "robot": t["robot"] + 1,
                "lost": t["status"] == OrderStatus.LOST,
            }
        )
        return df[ORDER_LOG_COLUMNS]


def resolve_policies(
    scenario: Scenario, dispatcher: str | None = None, navigator: str | None = None
) -> tuple[PolicySpec, PolicySpec]:
    """The dispatcher and navigator specs for a run.

    A spec given here (``NAME`` or ``NAME:k=v;...``) replaces the scenario's
    policy. The scenario's ``params`` still apply where the given policy
    accepts them (so ``chaining: true`` in a scenario holds for ``asnas`` and
    ``asnas-swap`` alike, keeping comparisons fair); the spec's own pairs
    override them.

    A dispatcher class may name the navigator it drives (a ``navigator``
    class attribute, e.g. the super-agents' ``superagent``): with a dispatcher
    given and no navigator, that navigator is used instead of the scenario's.
    """
    if dispatcher is not None and navigator is None:
        implied = getattr(
            _load_policy("dispatcher", dispatcher.partition(":")[0].strip()), "navigator", None
        )
        if isinstance(implied, str):
            navigator = implied
    out = []
    for kind, given, section in (
        ("dispatcher", dispatcher, scenario.dispatch),
        ("navigator", navigator, scenario.navigation),
    ):
        if given is None:
            out.append(parse_policy_spec(section.policy, section.params))
            continue
        name = given.partition(":")[0].strip()
        if name == section.policy:
            base = dict(section.params)
        else:
            accepted = policy_params(kind, name)
            base = {k: v for k, v in section.params.items() if k in accepted}
        out.append(parse_policy_spec(given, base))
    return out[0], out[1]


def policy_label(
    dispatcher: PolicySpec, navigator: PolicySpec, default_navigator: str = DEFAULT_NAVIGATOR
) -> str:
    """The run's label: the dispatcher spec, plus ``+navigator`` when not the default.

    ``default_navigator`` is the scenario's own navigation spec: a run that
    keeps it is labelled by its dispatcher alone.
    """
    label = str(dispatcher)
    try:  # a navigator the dispatcher names itself (resolve_policies) is not shown
        implied = getattr(_load_policy("dispatcher", dispatcher.name), "navigator", None)
    except WhsimError:
        implied = None
    if str(navigator) not in (default_navigator, implied):
        label += f"+{navigator}"
    return label


def scenario_navigator(scenario: Scenario) -> str:
    """The scenario's own navigator spec (``navigation`` with its params)."""
    return str(parse_policy_spec(scenario.navigation.policy, scenario.navigation.params))


def simulate_day(
    scenario: Scenario,
    day: int,
    dispatcher: str | PolicySpec | None = None,
    navigator: str | PolicySpec | None = None,
    *,
    skip_idle: bool = True,
) -> DayResult:
    """Simulate day ``day`` (1-based) of ``scenario`` and return its result."""
    d_spec, n_spec = resolve_policies(
        scenario,
        None if dispatcher is None else str(dispatcher),
        None if navigator is None else str(navigator),
    )
    engine = DayEngine(
        scenario, day, make_dispatcher(d_spec), make_navigator(n_spec), skip_idle=skip_idle
    )
    return engine.run()


def simulate(
    scenario: Scenario | str,
    policy: str | None = None,
    days: int | None = None,
    *,
    navigator: str | None = None,
    skip_idle: bool = True,
    on_day: Callable[[RunResult], None] | None = None,
) -> RunResult:
    """Simulate days of a scenario under one policy.

    Args:
        scenario: A :class:`~whsim.scenario.Scenario`, a path or a shipped name.
        policy: Dispatcher spec (default: the scenario's ``dispatch``).
        days: Days to run (default: ``scenario.days``); day k uses seed child k.
        navigator: Navigator spec (default: the scenario's ``navigation``).
        skip_idle: Skip idle stretches (identical results, faster).
        on_day: Called with the partial result after each finished day.

    Returns:
        A :class:`~whsim.metrics.RunResult`; ``.summary()``, ``.per_robot()``
        and ``.orders_log()`` give pandas DataFrames. On ``KeyboardInterrupt``
        the finished days are kept, ``complete`` is False, and the interrupt
        is re-raised with the partial result attached as ``exc.result``.
    """
    if isinstance(scenario, str):
        from whsim.scenario import load_scenario

        scenario = load_scenario(scenario)
    d_spec, n_spec = resolve_policies(scenario, policy, navigator)
    # Build once up front so a bad name or parameter fails before day 1.
    make_dispatcher(d_spec)
    make_navigator(n_spec)
    run = RunResult(
        scenario=scenario,
        label=policy_label(d_spec, n_spec, scenario_navigator(scenario)),
        dispatcher=str(d_spec),
        navigator=str(n_spec),
        complete=False,
    )
    n_days = scenario.days if days is None else int(days)
    try:
        for day in range(1, n_days + 1):
            engine = DayEngine(
                scenario,
                day,
                make_dispatcher(d_spec),
                make_navigator(n_spec),
                skip_idle=skip_idle,
            )
            run.days.append(engine.run())
            if on_day is not None:
                on_day(run)
    except KeyboardInterrupt as exc:
        exc.result = run  # type: ignore[attr-defined]
        raise
    run.complete = True
    return run
