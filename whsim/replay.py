"""Animated replays of a simulated day: record, encode, check and write ``replay.html``.

A replay is one self-contained HTML page (no network: its script and data are
inline) that plays a day back: the floor, the robots coloured by state, the
humans, the waiting orders by class, the clock and the live counters.

**Steps.** The state *at step s* is the world after every event before time
``s``: fleet ticks ``0 .. s-1``, human moves at ``0 .. s-1`` and arrivals at
times ``< s``. It is exactly what :meth:`~whsim.engine.DayEngine.run_until`
leaves at ``s`` (tested), so step 0 is the morning and step ``horizon`` the
end of the day.

**Encoding.** A :class:`Recorder` is the engine's ``observer``; after each
change it diffs the robots' cells, the robots' state codes (:data:`IDLE`,
:data:`TO_ORDER`, :data:`LOADED`, :data:`BLOCKED`) and the humans' cells
against what it saw last, and keeps only what changed: per step, the ids
that changed and their new values (a compressed sparse row stream: the steps
with a change, offsets into the id and value arrays). The engine sleeps
through idle stretches, so quiet steps cost nothing. Orders need no stream:
the day's order log already says when each arrived, was picked up, dropped
off or lost. The page rebuilds keyframes on load, so a seek is one copy and
a few hundred steps of deltas.

Sizes (``benchmarks/bench_replay.py``): an 18-h seed-replica day (two robots,
35,062 cell changes) makes a 0.72 MB page, a one-hour warehouse-20-40 day
(500 robots, 1.44 million cell changes) an 8.4 MB page: about four bytes per
change (two for the robot id and two for the cell, base64 adds a third).

:func:`write_replay` re-simulates a day of an existing run folder from its
``run.json`` (runs are deterministic) and refuses to write a page when the
day's tables differ from the folder's.
"""

from __future__ import annotations

import base64
import csv
import io
import json
import math
import os
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from whsim.errors import ReplayError, WhsimError
from whsim.world import NO_ORDER

if TYPE_CHECKING:
    from whsim.metrics import DayResult, RunResult
    from whsim.scenario import Scenario
    from whsim.world import World

__all__ = [
    "BLOCKED",
    "IDLE",
    "LOADED",
    "TO_ORDER",
    "DayRecording",
    "Recorder",
    "check_day_tables",
    "record_day",
    "render_html",
    "run_from_folder",
    "write_replay",
]

IDLE, TO_ORDER, LOADED, BLOCKED, FAILED = 0, 1, 2, 3, 4
"""Robot state codes: no work; assigned, empty; carrying; blocked in its last tick;
broken down or run empty (:mod:`whsim.operations`; stands where it is).

A blocked robot shows as blocked whatever it carries (congestion is what a
viewer looks for); ``loads`` still says what it carries.
"""

STATE_NAMES = ("idle", "to order", "loaded", "blocked", "failed")

TEMPLATE = "report/assets/replay.html"
"""The page, inside the ``whsim`` package (package data)."""

FORMAT = "whsim-replay/1"
"""Version of the page's data block (bumped when the decoder must change)."""

DAY_TABLES = ("summary.csv", "robots.csv", "orders_log.csv", "throughput.csv", "frozen.csv")
"""Run-folder tables with a ``day`` column that a replay's day must reproduce."""

SEED_TABLES = {"distance.csv": "distance", "orders.csv": "fulfilled"}
"""The seed tables (rows ``Day N``) checked the same way."""


def robot_codes(world: World) -> np.ndarray:
    """Each robot's state code (:data:`IDLE` .. :data:`BLOCKED`) in ``world`` now."""
    view = world.view
    codes = np.where(view.robot_order != NO_ORDER, TO_ORDER, IDLE)
    codes[view.robot_load != NO_ORDER] = LOADED
    codes[view.blocked_streak > 0] = BLOCKED
    ops = world.operations
    if ops is not None:
        codes[(ops.fail_left > 0) | (ops.empty_left > 0)] = FAILED
    return codes.astype(np.int64)


# ----------------------------------------------------------------- streams
@dataclass
class DeltaStream:
    """Changes of one per-id integer array over a day, in step order.

    Attributes:
        initial: The values at step 0.
        steps: The steps at which something changed, ascending and distinct.
        offsets: ``len(steps) + 1`` offsets: step ``steps[g]`` changed
            ``ids[offsets[g]:offsets[g + 1]]`` to ``values[...]``.
        ids: Changed ids, ascending within a step.
        values: Their new values.
    """

    initial: np.ndarray
    steps: list[int] = field(default_factory=list)
    offsets: list[int] = field(default_factory=lambda: [0])
    ids: list[np.ndarray] = field(default_factory=list)
    values: list[np.ndarray] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.initial = np.asarray(self.initial, dtype=np.int64).copy()
        self._last_step = 0  # the step of the last observation
        self._last = self.initial.copy()  # the values from that step on
        self._before = self.initial.copy()  # the values before that step
        self._flat: tuple[np.ndarray, ...] | None = None  # arrays(), kept until a change

    def observe(self, step: int, current: np.ndarray) -> None:
        """Record ``current`` as the values from ``step`` on (steps never go back).

        Two observations at one step (a tick and the end of an idle stretch
        can land on the same one) merge into one change, the later winning.
        """
        if step == self._last_step:
            if self.steps and self.steps[-1] == step:  # redo this step's change
                self.steps.pop()
                self.offsets.pop()
                self.ids.pop()
                self.values.pop()
        else:
            self._before = self._last
            self._last_step = step
        self._flat = None
        changed = np.flatnonzero(current != self._before)
        if len(changed):
            self.steps.append(step)
            self.ids.append(changed)
            self.values.append(current[changed].astype(np.int64))
            self.offsets.append(self.offsets[-1] + len(changed))
        self._last = np.array(current, dtype=np.int64)

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(steps, offsets, ids, values)`` as flat int64 arrays."""
        if self._flat is None or len(self._flat[0]) != len(self.steps):
            empty = np.empty(0, dtype=np.int64)
            self._flat = (
                np.asarray(self.steps, dtype=np.int64),
                np.asarray(self.offsets, dtype=np.int64),
                np.concatenate(self.ids) if self.ids else empty,
                np.concatenate(self.values) if self.values else empty,
            )
        return self._flat

    def at(self, step: int) -> np.ndarray:
        """The values at ``step`` (the reference decoder the page's script mirrors)."""
        steps, offsets, ids, values = self.arrays()
        out = self.initial.copy()
        end = int(offsets[np.searchsorted(steps, step, side="right")])
        out[ids[:end]] = values[:end]  # later changes of one id overwrite earlier ones
        return out


class Recorder:
    """The engine observer that records a day for a replay.

    Pass it as ``DayEngine(..., observer=recorder)``: after each tick, human
    move and idle stretch it records what changed, at step
    ``floor(now) + 1`` (an event at time ``now`` shows from the next step).

    Args:
        world: The engine's world, before the day starts.
    """

    def __init__(self, world: World) -> None:
        view = world.view
        self.cells = DeltaStream(view.robot_cell)
        self.codes = DeltaStream(robot_codes(world))
        self.humans = DeltaStream(view.human_cell)

    def __call__(self, now: float, world: World) -> None:
        step = math.floor(now) + 1
        view = world.view
        self.cells.observe(step, view.robot_cell)
        self.codes.observe(step, robot_codes(world))
        if len(view.human_cell):
            self.humans.observe(step, view.human_cell)


# --------------------------------------------------------------- recording
@dataclass
class DayRecording:
    """One day, recorded: everything a replay page shows.

    Attributes:
        meta: Scenario name, day, policies, horizon, step seconds, the floor
            (``rows``, ``cols``, ``free`` as strings of ``.``/``#``,
            ``entrances`` and ``stations`` as cell ids), class names and the
            demand cells of each class.
        cells, codes, humans: The robots' cells, state codes and the humans'
            cells (:class:`DeltaStream`).
        orders: Per order: ``cell``, ``class``, ``shown`` (first step it is
            on the floor: ``floor(arrival) + 1``), ``pickup`` and ``dropoff``
            (steps, -1 for never), ``robot`` (0-based, -1) and ``lost`` (0/1).
    """

    meta: dict[str, Any]
    cells: DeltaStream
    codes: DeltaStream
    humans: DeltaStream
    orders: dict[str, np.ndarray]

    def state(self, step: int) -> dict[str, Any]:
        """The state at ``step``: what ``window.whsimReplay.state()`` returns there.

        Keys: ``step``, ``robots`` (cell ids), ``codes``, ``loads`` (order id
        each robot carries, -1), ``orders`` (cells of waiting orders,
        ascending), ``humans`` (cells), ``fulfilled``, ``waiting``, ``lost``.
        """
        o = self.orders
        shown = o["shown"] <= step
        picked = (o["pickup"] >= 0) & (o["pickup"] <= step)
        dropped = (o["dropoff"] >= 0) & (o["dropoff"] <= step)
        lost = shown & (o["lost"] == 1)
        waiting = shown & ~lost & ~picked
        loads = np.full(len(self.cells.initial), NO_ORDER, dtype=np.int64)
        carried = np.flatnonzero(picked & ~dropped)
        loads[o["robot"][carried]] = carried
        return {
            "step": int(step),
            "robots": self.cells.at(step).tolist(),
            "codes": self.codes.at(step).tolist(),
            "loads": loads.tolist(),
            "orders": np.sort(o["cell"][waiting]).tolist(),
            "humans": self.humans.at(step).tolist(),
            "fulfilled": int(dropped.sum()),
            "waiting": int(waiting.sum()),
            "lost": int(lost.sum()),
        }

    # ------------------------------------------------------------ encoding
    def payload(self) -> dict[str, Any]:
        """The page's data block: ``meta`` plus typed arrays as base64 (see :func:`decode`)."""
        cell_type = "u2" if self.meta["n_cells"] < 1 << 16 else "i4"
        streams = {}
        for name, stream, id_count, value_type in (
            ("cells", self.cells, len(self.cells.initial), cell_type),
            ("codes", self.codes, len(self.codes.initial), "u1"),
            ("humans", self.humans, len(self.humans.initial), cell_type),
        ):
            steps, offsets, ids, values = stream.arrays()
            id_type = "u2" if id_count < 1 << 16 else "i4"
            streams[name] = {
                "initial": _pack(stream.initial, value_type),
                "steps": _pack(steps, "i4"),
                "offsets": _pack(offsets, "i4"),
                "ids": _pack(ids, id_type),
                "values": _pack(values, value_type),
            }
        order_types = {
            "cell": cell_type,
            "class": "u1",
            "shown": "i4",
            "pickup": "i4",
            "dropoff": "i4",
            "robot": "i4",
            "lost": "u1",
        }
        orders = {k: _pack(self.orders[k], t) for k, t in order_types.items()}
        return {"format": FORMAT, "meta": self.meta, "streams": streams, "orders": orders}

    @classmethod
    def from_payload(cls, data: dict[str, Any]) -> DayRecording:
        """Decode :meth:`payload` (the inverse; what the page's script does too)."""
        if data.get("format") != FORMAT:
            raise ReplayError(f"replay data: format {data.get('format')!r}, expected {FORMAT!r}")
        streams = {}
        for name, packed in data["streams"].items():
            stream = DeltaStream(_unpack(packed["initial"]))
            steps, offsets = _unpack(packed["steps"]), _unpack(packed["offsets"])
            ids, values = _unpack(packed["ids"]), _unpack(packed["values"])
            stream.steps = steps.tolist()
            stream.offsets = offsets.tolist()
            stream.ids = [ids[offsets[g] : offsets[g + 1]] for g in range(len(steps))]
            stream.values = [values[offsets[g] : offsets[g + 1]] for g in range(len(steps))]
            stream._flat = (steps, offsets, ids, values)
            streams[name] = stream
        orders = {k: _unpack(v) for k, v in data["orders"].items()}
        return cls(data["meta"], streams["cells"], streams["codes"], streams["humans"], orders)


def _pack(values: np.ndarray, dtype: str) -> dict[str, str]:
    """A little-endian typed array as ``{"t": dtype, "b": base64}``; refuses overflow."""
    a = np.asarray(values, dtype=np.int64)
    info = np.iinfo(np.dtype("<" + dtype))
    if len(a) and (a.min() < info.min or a.max() > info.max):
        raise ValueError(f"replay data: values {a.min()}..{a.max()} do not fit {dtype}")
    raw = a.astype("<" + dtype).tobytes()
    return {"t": dtype, "b": base64.b64encode(raw).decode("ascii")}


def _unpack(packed: dict[str, str]) -> np.ndarray:
    return np.frombuffer(base64.b64decode(packed["b"]), dtype="<" + packed["t"]).astype(np.int64)


def record_day(
    scenario: Scenario, day: int, dispatcher: str | None = None, navigator: str | None = None
) -> tuple[DayResult, DayRecording]:
    """Simulate day ``day`` of ``scenario`` with a :class:`Recorder` attached.

    The recorder only reads the world, so the day's result (and its tables)
    is the one :func:`whsim.engine.simulate_day` gives (tested).

    Args:
        scenario: The resolved scenario.
        day: 1-based day number.
        dispatcher: Dispatcher spec (default: the scenario's).
        navigator: Navigator spec (default: the scenario's).

    Returns:
        The day's result and its recording.
    """
    from policies.base import make_dispatcher, make_navigator
    from whsim.engine import DayEngine, resolve_policies

    d_spec, n_spec = resolve_policies(scenario, dispatcher, navigator)
    engine = DayEngine(scenario, day, make_dispatcher(d_spec), make_navigator(n_spec))
    recorder = Recorder(engine.world)
    engine.observer = recorder  # read by the engine at each change, from the first tick on
    result = engine.run()
    recording = recording_of(engine, recorder, result)
    recording.meta.update(dispatcher=str(d_spec), navigator=str(n_spec))
    return result, recording


def recording_of(engine: Any, recorder: Recorder, result: DayResult) -> DayRecording:
    """Assemble the :class:`DayRecording` of a finished engine day."""
    scenario, layout = engine.scenario, engine.layout
    log = result.orders
    rows, cols = layout.shape
    grid = ["".join("." if f else "#" for f in line) for line in layout.free]
    stations = engine.station_cells if engine.station_cells is not None else []
    ops = engine.world.operations
    charger_cells = [int(c) for c in ops.chargers] if ops is not None else []
    meta = {
        "scenario": scenario.name,
        "description": scenario.description,
        "day": engine.day,
        "horizon": engine.horizon,
        "step_seconds": float(scenario.step_seconds),
        "rows": rows,
        "cols": cols,
        "free": grid,
        "n_cells": int(layout.n_cells),
        "entrances": [int(c) for c in layout.entrances],
        "stations": [int(c) for c in stations],
        # Only with chargers, so replays of other scenarios keep their data block.
        **({"chargers": charger_cells} if charger_cells else {}),
        **({"operations": True} if ops is not None else {}),  # robots may show as failed
        "classes": scenario.class_names(),
        "class_cells": [np.asarray(c, dtype=np.int64).tolist() for c in engine.class_cells],
        "robots": int(engine.world.n_robots),
        "humans": len(recorder.humans.initial),
    }
    class_index = {name: i for i, name in enumerate(meta["classes"])}
    pickup = log["pickup"].to_numpy(dtype=float)
    dropoff = log["dropoff"].to_numpy(dtype=float)
    orders = {
        "cell": log["cell"].to_numpy(dtype=np.int64),
        "class": np.array([class_index[c] for c in log["class"]], dtype=np.int64),
        "shown": np.floor(log["arrival"].to_numpy(dtype=float)).astype(np.int64) + 1,
        "pickup": np.where(np.isnan(pickup), -1, np.nan_to_num(pickup)).astype(np.int64),
        "dropoff": np.where(np.isnan(dropoff), -1, np.nan_to_num(dropoff)).astype(np.int64),
        "robot": log["robot"].to_numpy(dtype=np.int64) - 1,
        "lost": log["lost"].to_numpy(dtype=bool).astype(np.int64),
    }
    return DayRecording(meta, recorder.cells, recorder.codes, recorder.humans, orders)


# ------------------------------------------------------------------- page
def render_html(recording: DayRecording, *, title: str | None = None) -> str:
    """The self-contained replay page of ``recording`` (script and data inline).

    The data block is JSON inside a ``<script type="application/json">``
    element with every ``<`` escaped, so no string of the scenario (name,
    description, class names) can close the element or inject markup; the
    script writes them with ``textContent`` only.
    """
    template = resources.files("whsim").joinpath(TEMPLATE).read_text("utf-8")
    data = recording.payload()
    if title is not None:
        data["meta"] = {**data["meta"], "title": title}  # the recording keeps its own meta
    blob = json.dumps(data, separators=(",", ":")).replace("<", "\\u003c")
    return template.replace("/*WHSIM_REPLAY_DATA*/", blob, 1)


# ------------------------------------------------------- run folders
def run_from_folder(folder: str | os.PathLike[str]) -> tuple[dict[str, Any], Scenario]:
    """``run.json`` of a run folder and its resolved scenario.

    Raises:
        ReplayError: No readable ``run.json``, or its scenario does not load.
    """
    from pydantic import ValidationError

    from whsim.scenario import Scenario

    folder = Path(folder)
    path = folder / "run.json"
    if not folder.is_dir():
        raise ReplayError(f"{folder}: not a folder; give a run folder written by `whsim run`")
    if not path.is_file():
        raise ReplayError(f"{folder}: no run.json; give a run folder written by `whsim run`")
    try:
        meta = json.loads(path.read_text(encoding="utf-8"))
        scenario = Scenario.model_validate(meta["scenario"])
        scenario.build_layout()
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ReplayError(f"{path}: cannot read the run ({exc})") from None
    except ValidationError as exc:
        raise ReplayError(f"{path}: its scenario no longer validates ({exc})") from None
    except WhsimError as exc:
        raise ReplayError(f"{path}: its scenario's floor cannot be built ({exc})") from None
    return meta, scenario


def check_day_tables(folder: str | os.PathLike[str], run: RunResult) -> list[str]:
    """Compare a re-simulated day's tables with a run folder's; empty when identical.

    For each table of :data:`DAY_TABLES` and :data:`SEED_TABLES`, the rows of
    the day (``day`` column, or the ``Day N`` row) must equal the fresh ones
    field by field as the CSV writer prints them.

    Args:
        folder: The run folder.
        run: A run holding just the re-simulated day.

    Returns:
        One line per table that differs (its first differing row quoted).
    """
    from whsim.report.tables import SEED_FLOAT_FORMAT, seed_table

    folder = Path(folder)
    (day,) = run.days
    fresh = {
        "summary.csv": run.summary(),
        "robots.csv": run.robots_frame(),
        "orders_log.csv": run.orders_log(),
        "throughput.csv": run.throughput_frame(),
        "frozen.csv": run.frozen_frame(),
    }
    problems = []
    for name, frame in fresh.items():
        mine = _csv_rows(frame.to_csv(index=False))
        theirs = _csv_rows(_read(folder / name))
        problems += _compare(name, mine, theirs, key="day", value=str(day.day))
    for name, what in SEED_TABLES.items():
        text = seed_table(run, what).to_csv(index=False, float_format=SEED_FLOAT_FORMAT)
        mine = _csv_rows(text)
        theirs = _csv_rows(_read(folder / name))
        problems += _compare(name, mine, theirs, key="Day", value=f"Day {day.day}")
    return problems


def _read(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ReplayError(f"{path}: cannot read it ({exc}); the run folder is incomplete") from None


def _csv_rows(text: str) -> list[list[str]]:
    return list(csv.reader(io.StringIO(text)))


def _compare(
    name: str, mine: list[list[str]], theirs: list[list[str]], *, key: str, value: str
) -> list[str]:
    """Rows of one day in two CSV texts, compared on the fresh table's columns."""
    if not theirs or key not in theirs[0]:
        return [f"{name}: no {key!r} column in the folder's table"]
    head, their_head = mine[0], theirs[0]
    missing = [c for c in head if c not in their_head]
    if missing:
        return [f"{name}: the folder's table lacks columns {missing}"]
    pick = [their_head.index(c) for c in head]
    k = their_head.index(key)
    theirs_day = [[row[i] for i in pick] for row in theirs[1:] if row and row[k] == value]
    mine_day = [row for row in mine[1:] if row and row[head.index(key)] == value]
    if mine_day == theirs_day:
        return []
    if len(mine_day) != len(theirs_day):
        return [f"{name}: {len(theirs_day)} rows of this day in the folder, {len(mine_day)} now"]
    for a, b in zip(mine_day, theirs_day, strict=True):
        if a != b:
            cols = [c for c, x, y in zip(head, a, b, strict=True) if x != y]
            return [f"{name}: row {','.join(b)} is now {','.join(a)} (columns {cols})"]
    return []


def write_replay(
    folder: str | os.PathLike[str], day: int = 1, out: str | os.PathLike[str] | None = None
) -> tuple[Path, DayRecording]:
    """Re-simulate day ``day`` of a run folder, check its tables, write its replay page.

    Args:
        folder: A run folder written by ``whsim run`` (its ``run.json`` holds
            the resolved scenario, the seeds and the policy specs).
        day: 1-based day; one of the days the folder holds.
        out: The page's path (default ``FOLDER/replay.html``, or
            ``replay_day<N>.html`` for a day other than 1).

    Returns:
        The page written and the recording.

    Raises:
        ReplayError: No run.json, a day the folder does not hold, or tables
            that differ from the re-simulated day's (the folder was written
            by another version of whsim, or edited).
        whsim.atomic.FolderBusy: Another process is writing the folder.
    """
    from whsim.atomic import FolderLock, atomic_write_text
    from whsim.metrics import RunResult

    folder = Path(folder)
    meta, scenario = run_from_folder(folder)
    days = [int(d) for d in meta.get("day_numbers", [])]
    if day not in days:
        held = ", ".join(map(str, days)) if days else "none"
        raise ReplayError(f"--day {day}: {folder} holds days {held}; choose one of them")
    result, recording = record_day(scenario, day, meta.get("dispatcher"), meta.get("navigator"))
    run = RunResult(
        scenario=scenario,
        label=str(meta.get("label", "")),
        dispatcher=str(meta.get("dispatcher")),
        navigator=str(meta.get("navigator")),
        days=[result],
    )
    problems = check_day_tables(folder, run)
    if problems:
        shown = "\n  ".join(problems[:5])
        raise ReplayError(
            f"{folder}: day {day} re-simulated differs from the folder's tables, so a replay "
            f"would not show this run (another whsim version, or edited files):\n  {shown}"
        )
    recording.meta["label"] = meta.get("label")
    target = Path(out) if out is not None else folder / _page_name(day)
    page = render_html(recording)
    # Under the folder's lock: a `whsim run` rewriting the folder replaces it
    # whole, which would drop a page written into it meanwhile.
    with FolderLock(folder):
        atomic_write_text(target, page)
    return target, recording


def _page_name(day: int) -> str:
    return "replay.html" if day == 1 else f"replay_day{day}.html"
