"""Shipped scenarios and maps, and the checks that need the floor plan.

The second pass of loading: the layout is built from ``layout.grid`` or
``layout.map`` and every cell the scenario names is checked against it
(free, reachable, not crowded), as are the policy names and parameters.
The checks take a :class:`~whsim.scenario.schema.Scenario` (typed ``Any``
here: this module sits below the schema, which builds its layout with it).
"""

from __future__ import annotations

import difflib
from collections.abc import Sequence
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from whsim.errors import ScenarioError, WhsimError, did_you_mean
from whsim.layout import UNREACHABLE, Layout, LayoutError, read_moving_ai_map
from whsim.scenario.problems import (
    MAX_FILE_BYTES,
    MAX_GRID_CELLS,
    MAX_SHOWN_CELLS,
    Coord,
    Problem,
    Where,
    _at,
    _got,
    _one_of,
)


# -------------------------------------------------------------- shipped
def _data_dir(kind: str) -> Path:
    """``whsim/data/<kind>``: shipped scenarios and maps are package data."""
    try:
        root = resources.files("whsim")
    except (TypeError, NotADirectoryError):  # whsim imported as a namespace package
        root = Path(__file__).parent.parent
    return Path(str(root / "data" / kind))


def shipped_scenarios() -> list[str]:
    """Names of the scenarios shipped with whsim, sorted."""
    return sorted(p.stem for p in _data_dir("scenarios").glob("*.yaml"))


def _shipped_maps() -> list[str]:
    return sorted(p.name for p in _data_dir("maps").glob("*.map"))


def shipped_map(name: str) -> Path:
    """Path of a shipped Moving AI map, by file name (``.map`` optional).

    Raises:
        ScenarioError: No shipped map has that name.
    """
    file = name if name.endswith(".map") else f"{name}.map"
    maps = _shipped_maps()
    if file not in maps:
        hint = did_you_mean(file, maps)
        raise ScenarioError(f"unknown map {name!r}.{hint} Shipped maps: {', '.join(maps)}")
    return _data_dir("maps") / file


def _resolve_map(name: str, base_dir: Path | None) -> Path | str:
    """The map file for ``layout.map``, or a message saying why there is none."""
    path = Path(name).expanduser()
    if not path.is_absolute():
        path = (base_dir or Path.cwd()) / path
    if path.is_file():
        return path
    maps = _shipped_maps()
    if Path(name).name == name and name in maps:
        return _data_dir("maps") / name
    looked = (base_dir or Path()) / name
    message = f"is neither a file ({looked} does not exist) nor a shipped map ({', '.join(maps)})"
    hint = did_you_mean(Path(name).name, maps)
    return _got(message, name) + (f".{hint}" if hint else "")


# --------------------------------------------------- layout-level checks
def _build_and_check(sc: Any) -> tuple[Layout | None, list[Problem]]:
    """Build the layout and check every cell the scenario names against it."""
    spec = sc.layout
    if spec.grid is not None:
        # LayoutSpec checked the grid's characters and its E's: this builds.
        layout = Layout.from_ascii(spec.grid, name=sc.name)
    else:
        path = _resolve_map(str(spec.map), sc.base_dir)
        if isinstance(path, str):
            return None, [_at(("layout", "map"), path)]
        size = path.stat().st_size
        if size > MAX_FILE_BYTES:
            message = f"the map file must be <= {MAX_FILE_BYTES} bytes, got {size}"
            return None, [_at(("layout", "map"), message)]
        try:
            free = read_moving_ai_map(path)
        except LayoutError as exc:
            return None, [_at(("layout", "map"), str(exc))]
        except ValueError as exc:  # not UTF-8 text, say
            return None, [_at(("layout", "map"), f"{path}: not a Moving AI map ({exc})")]
        if free.size > MAX_GRID_CELLS:
            rows, cols = free.shape
            message = (
                f"must be <= {MAX_GRID_CELLS} squares (rows x columns), "
                f"got {rows} x {cols} = {free.size}"
            )
            return None, [_at(("layout", "map"), message)]
        entrances = spec.entrances or []
        problems = _cell_problems(free, entrances, ("layout", "entrances"), "entrance")
        if problems:
            return None, problems
        try:
            layout = Layout(free, entrances, name=sc.name)
        except LayoutError as exc:
            return None, [_at(("layout", "map"), str(exc))]
    problems = (
        _crowd_problems(sc, layout)
        + _demand_problems(sc, layout)
        + _station_problems(sc, layout)
        + _charger_problems(sc, layout)
        + _location_problems(sc, layout)
    )
    # Reachability needs valid start and demand cells, so it comes last.
    return layout, problems or _reach_problems(sc, layout)


def _cells_text(cells: Sequence[Coord]) -> str:
    """``(1, 2), (3, 4) and 5 more``: at most :data:`MAX_SHOWN_CELLS` cells."""
    shown = ", ".join(f"({r}, {c})" for r, c in cells[:MAX_SHOWN_CELLS])
    more = len(cells) - MAX_SHOWN_CELLS
    return shown + (f" and {more} more" if more > 0 else "")


def _reach_problems(sc: Any, layout: Layout) -> list[Problem]:
    """Entrances walled in, and demand cells no robot reaches from an entrance.

    Either loses orders silently: an order on a cell no robot reaches waits
    all day, and a robot on a walled-in entrance never leaves it. Robots move
    in the static layout's 4-neighbourhood, so reachability is its connected
    components (humans only ever block a cell for a while).
    """
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import connected_components

    n = layout.n_cells
    moves = layout.neighbors
    src = np.repeat(np.arange(n), moves.shape[1])
    dst = moves.ravel()
    ok = dst >= 0
    graph = csr_matrix((np.ones(int(ok.sum()), dtype=np.int8), (src[ok], dst[ok])), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    coords = [(int(r), int(c)) for r, c in layout.coords.tolist()]
    floor: Where = ("layout", "grid") if sc.layout.grid is not None else ("layout", "map")
    problems: list[Problem] = []

    with_floor = np.zeros(int(label.max()) + 1, dtype=bool)
    with_floor[label[~layout.is_entrance]] = True
    walled = [int(e) for e in layout.entrances if not with_floor[label[e]]]
    if walled:
        cells = _cells_text([coords[e] for e in walled])
        message = (
            f"entrances walled in (no other free cell reaches them): {cells}; "
            "open a neighbouring cell or remove the entrance"
        )
        if sc.layout.grid is not None:
            problems.append(_at(floor, message))
        else:
            listed = [int(e) for e in layout.entrances]
            for e in walled[:MAX_SHOWN_CELLS]:
                message = "is walled in (no other free cell reaches it); open a neighbouring cell"
                problems.append(_at(("layout", "entrances", listed.index(e)), message, coords[e]))

    # A robot serves the cells of its component, and only where it holds an entrance.
    if sc.fleet.start is not None:
        starts = np.array([layout.cell_at(r, c) for r, c in sc.fleet.start], dtype=np.int64)
    else:  # round-robin over the listed entrances, as the engine places them
        starts = layout.entrances[: sc.fleet.robots]
    with_entrance = np.zeros_like(with_floor)
    with_entrance[label[layout.entrances]] = True
    for i, cell in enumerate(starts.tolist() if sc.fleet.start is not None else []):
        if not with_entrance[label[cell]]:
            message = "is a cell from which no entrance is reachable; the robot could never deliver"
            problems.append(_at(("fleet", "start", i), message, list(coords[cell])))
    served = np.zeros_like(with_floor)
    served[label[starts]] = True
    served &= with_entrance
    explicit = sc.explicit_class_cells(layout)
    demand = np.concatenate(explicit) if explicit is not None else sc.demand_cells(layout)
    lost = demand[~served[label[demand]]]
    unreachable = lost[layout.entrance_distance[lost] >= UNREACHABLE]
    if len(unreachable):
        block = "with '#'" if sc.layout.grid is not None else "in the map"
        cells = _cells_text([coords[c] for c in unreachable.tolist()])
        message = (
            f"demand cells no entrance reaches (every order there is lost): {cells}; "
            f"open a path to them or block them {block}"
        )
        problems.append(_at(floor, message))
    unstaffed = lost[layout.entrance_distance[lost] < UNREACHABLE]
    if len(unstaffed):
        cells = _cells_text([coords[c] for c in unstaffed.tolist()])
        message = (
            f"demand cells no robot reaches from an entrance (every order there is lost): "
            f"{cells}; start a robot in their part of the floor"
        )
        where: Where = ("fleet", "start" if sc.fleet.start is not None else "robots")
        problems.append(_at(where, message))
    return problems


def _station_problems(sc: Any, layout: Layout) -> list[Problem]:
    """``pick_station.entrances`` that are not entrances of the layout."""
    station = sc.pick_station
    if station is None or station.entrances == "all":
        return []
    entrances = {tuple(int(v) for v in layout.coords[e]) for e in layout.entrances}
    problems = []
    for i, cell in enumerate(station.entrances):
        if (int(cell[0]), int(cell[1])) not in entrances:
            message = (
                f"is not an entrance; the entrances are {[list(e) for e in sorted(entrances)]}"
            )
            problems.append(_at(("pick_station", "entrances", i), message, list(cell)))
    return problems


def _charger_problems(sc: Any, layout: Layout) -> list[Problem]:
    """Chargers on blocked squares or entrances, and batteries with no charger."""
    coords = sc.layout.charger_coords()
    problems: list[Problem] = []
    if sc.layout.grid is None and coords:
        problems = _cell_problems(layout.free, coords, ("layout", "chargers"), "charger")
        entrances = {tuple(int(v) for v in layout.coords[e]) for e in layout.entrances}
        for i, cell in enumerate(coords):
            if cell in entrances:
                problems.append(_at(("layout", "chargers", i), "is an entrance", list(cell)))
    if sc.fleet.battery is not None and not coords:
        where: Where = ("layout", "grid") if sc.layout.grid is not None else ("layout", "chargers")
        message = "fleet.battery needs chargers: mark them 'C' in the grid or list layout.chargers"
        problems.append(_at(where, message))
    return problems


def _cell_problems(
    free: np.ndarray, cells: Sequence[Coord], where: Where, what: str, shareable: Sequence = ()
) -> list[Problem]:
    """Cells outside the grid, on blocked squares, or given twice.

    Robots may share a start cell only on an entrance (``shareable``); two
    entrances, or two humans, are never the same cell.
    """
    rows, cols = free.shape
    problems: list[Problem] = []
    seen: dict[Coord, int] = {}
    for i, (r, c) in enumerate(cells):
        if not (0 <= r < rows and 0 <= c < cols):
            message = (
                f"is outside the {rows} x {cols} grid (rows 0-{rows - 1}, columns 0-{cols - 1})"
            )
        elif not free[r, c]:
            message = "is a blocked cell (shelf or wall)"
        elif (r, c) in seen and (r, c) not in shareable:
            message = f"is already the cell of {what} {seen[(r, c)]}"
        else:
            seen.setdefault((r, c), i)
            continue
        problems.append(_at((*where, i), message, [r, c]))
    return problems


def _crowd_problems(sc: Any, layout: Layout) -> list[Problem]:
    """Robots' and humans' start cells, and whether they all fit on the floor.

    Humans never start on an entrance or on a robot: they are obstacles, and
    a robot must be able to leave its start.
    """
    fleet, humans = sc.fleet, sc.humans
    entrances = [(int(r), int(c)) for r, c in layout.coords[layout.entrances]]
    room = layout.n_cells - len(entrances)  # free cells that are not entrances
    problems: list[Problem] = []
    if fleet.robots > layout.n_cells:
        # Also what keeps the engine's default start list (and the fleet) small.
        message = f"must be <= {layout.n_cells}, the free cells of the floor"
        return [_at(("fleet", "robots"), message, fleet.robots)]
    if fleet.start is not None:
        problems += _cell_problems(layout.free, fleet.start, ("fleet", "start"), "robot", entrances)
        robot_cells = set(fleet.start)
        off_entrance = len(robot_cells - set(entrances))
    else:
        robot_cells = set(entrances)
        # Robots the entrances cannot hold start beside them (as the engine does).
        held = (fleet.entrance_capacity or fleet.robots) * len(entrances)
        off_entrance = max(fleet.robots - held, 0)
        if off_entrance > room:
            message = (
                f"must fit on the floor: the {len(entrances)} entrance(s) hold {held} "
                f"and {room} other cells are free"
            )
            problems.append(_at(("fleet", "robots"), message, fleet.robots))
    if humans.start is not None:
        problems += _cell_problems(layout.free, humans.start, ("humans", "start"), "human")
        for i, cell in enumerate(humans.start):
            if cell in entrances or cell in robot_cells:
                what = "an entrance" if cell in entrances else "a robot's start cell"
                message = f"is {what}; humans start on other free cells"
                problems.append(_at(("humans", "start", i), message, list(cell)))
    elif off_entrance <= room < humans.count + off_entrance:
        message = f"must be <= {room - off_entrance}, the free cells left for humans"
        problems.append(_at(("humans", "count"), message, humans.count))
    return problems


def _location_problems(sc: Any, layout: Layout) -> list[Problem]:
    """``layout.locations`` that are not storage cells (free, not an entrance)."""
    names = sc.layout.locations or {}
    rows, cols = layout.free.shape
    problems: list[Problem] = []
    for name, (r, c) in names.items():
        where: Where = ("layout", "locations", name)
        if not (0 <= r < rows and 0 <= c < cols):
            message = (
                f"is outside the {rows} x {cols} grid (rows 0-{rows - 1}, columns 0-{cols - 1})"
            )
        elif not layout.free[r, c]:
            message = "is a blocked cell (shelf or wall)"
        elif layout.is_entrance[layout.cell_at(r, c)]:
            message = "is an entrance; a location is a storage cell that receives orders"
        else:
            continue
        problems.append(_at(where, message, [r, c]))
    return problems


def _source_problems(sc: Any) -> list[Problem]:
    """A ``demand.source`` that is not a file (its rows are checked when it is read)."""
    path = sc.source_path()
    if path is None or path.is_file():
        return []
    message = (
        f"is not a file ({path} does not exist); the path is relative to the scenario's folder"
    )
    return [_at(("demand", "source"), message, sc.demand.source)]


def _demand_problems(sc: Any, layout: Layout) -> list[Problem]:
    """Explicit class cells that cannot receive orders; counts that do not fit."""
    if sc.demand.source is not None:
        return _source_problems(sc)
    demand = sc.demand_cells(layout)
    n = len(demand)
    if n == 0:
        message = "no free, non-entrance cell can receive orders"
        return [_at(("demand", "cells_from"), message, sc.demand.cells_from)]
    problems: list[Problem] = []
    if sc.explicit_cells:
        eligible = set(demand.tolist())
        kind = f"a free, non-entrance cell, cells_from: {sc.demand.cells_from}"
        for i, cls in enumerate(sc.demand.classes):
            for j, (r, c) in enumerate(cls.cells):  # type: ignore[misc, arg-type]
                if layout.cell_at(r, c) not in eligible:
                    message = f"is not a demand cell ({kind})"
                    problems.append(_at(("demand", "classes", i, "cells", j), message, [r, c]))
        return problems
    counts = sc.class_cell_counts(layout) or []
    if sum(counts) > n:
        message = f"the classes' cells must fit in the {n} demand cells, got {sum(counts)}"
        problems.append(_at(("demand", "classes"), message))
    for i, (cls, count) in enumerate(zip(sc.demand.classes, counts, strict=True)):
        if count == 0:
            message = f"gives this class none of the {n} demand cells; use at least {1 / n:.2g}"
            problems.append(_at(("demand", "classes", i, "cells"), message, cls.cells))
    return problems


def _policy_problems(sc: Any) -> list[Problem]:
    """Dispatcher and navigator names the policy registry does not know."""
    try:
        # Names only: listing descriptions would import every policy module
        # (torch, scipy.stats: seconds) to check one name.
        from policies.base import dispatcher_names, navigator_names
    except ImportError:  # the registry is optional for reading scenarios
        return []
    problems: list[Problem] = []
    for field, kind, registry in (
        ("dispatch", "dispatcher", dispatcher_names),
        ("navigation", "navigator", navigator_names),
    ):
        name, known = getattr(sc, field).name, registry()
        if name not in known:
            hint = did_you_mean(name, known) or f" Available: {_one_of(sorted(known))}."
            problems.append(_at((field, "policy"), f"unknown {kind} {name!r}.{hint}"))
        else:
            problems += _param_problems(getattr(sc, field), field, kind)
    return problems


def _param_problems(spec: Any, field: str, kind: str) -> list[Problem]:
    """``params`` keys (and ``policy: NAME:key=value`` keys) the policy does not accept.

    Caught here, at the key's line, instead of when the run builds the policy.
    """
    try:
        from policies.base import policy_params

        accepted = list(policy_params(kind, spec.name))
    except (ImportError, WhsimError):  # no registry, or a policy needing an extra
        return []
    listed = ", ".join(accepted) or "none"
    inline = [item.partition("=")[0].strip() for item in spec.policy.partition(":")[2].split(";")]
    problems: list[Problem] = []
    for key, where in [
        *((k, (field, "params", k)) for k in spec.params),
        *((k, (field, "policy")) for k in inline if k),
    ]:
        if key not in accepted:
            match = difflib.get_close_matches(key, accepted, n=1, cutoff=0.5)
            hint = f"did you mean {match[0]!r}?" if match else f"its parameters: {listed}"
            message = f"{kind} {spec.name!r} has no parameter {key!r}; {hint}"
            problems.append(_at(where, message))
    if problems:
        return problems
    try:  # values: types and ranges (epsilon in [0, 1], ...), at the policy's line
        from policies.base import check_policy_params, parse_policy_spec

        check_policy_params(kind, parse_policy_spec(spec.policy, spec.params))
    except ImportError:
        pass
    except WhsimError as exc:
        problems.append(_at((field, "policy"), str(exc)))
    return problems
