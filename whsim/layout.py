"""The static warehouse floor: free cells, entrances, moves and distance fields.

A :class:`Layout` is immutable. Free cells are indexed ``0..N-1`` in row-major
order; everything else in whsim (robots, orders, humans, policies) speaks in
those cell ids. Blocked cells (shelves, walls, ``#`` in an ASCII grid, ``T``
and ``@`` in a Moving AI map) have no id.

Distances are breadth-first-search distances over the static layout (robots
and humans are dynamic and ignored), computed once per target cell and
cached, so the hot path never recomputes a path.
"""

from __future__ import annotations

import enum
from collections import OrderedDict
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import shortest_path

__all__ = ["UNREACHABLE", "Action", "Cell", "Layout", "LayoutError"]

Cell = int
"""A free cell's index in its layout (``0..N-1``)."""

UNREACHABLE = np.iinfo(np.int32).max // 4
"""Distance reported between cells that no path joins (large, still addable)."""

ALL_PAIRS_MAX_CELLS = 2048
"""Layouts up to this many cells precompute all pairwise distances (16 MiB)."""

FIELD_CACHE_BYTES = 256 * 2**20
"""Memory the per-target distance fields of a large floor may hold (least
recently used fields are dropped past it; 2,900 fields on a 22,600-cell map)."""

MOVE_TABLE_MAX_CELLS = 768
"""Layouts up to this many cells also precompute, for every goal and cell,
the distance after each of the four moves (9 MiB at the limit)."""


class Action(enum.IntEnum):
    """A robot's (or human's) move for one tick.

    The order is the seed's (000, Method 4): index 0 means "do nothing", so the
    joint action ``(0, 0)`` is both robots staying put.
    """

    STAY = 0
    UP = 1
    DOWN = 2
    LEFT = 3
    RIGHT = 4


# (row, col) offset of each action, indexed by Action.
MOVE_OFFSETS = np.array([(0, 0), (-1, 0), (1, 0), (0, -1), (0, 1)], dtype=np.int64)


class LayoutError(ValueError):
    """A grid or map that cannot be turned into a layout."""


class Layout:
    """The static floor plan of a warehouse.

    Args:
        free: Boolean array of shape ``(rows, cols)``; True where a robot may stand.
        entrances: ``(row, col)`` of each entrance (start and drop-off cell);
            each must be a free cell.
        name: A label for messages and reports.

    Invariants:
        * ``coords[cell]`` is the ``(row, col)`` of a free cell and
          ``cell_at(row, col)`` inverts it.
        * ``neighbors[cell, action]`` is the cell reached by ``action`` or
          ``-1`` where that move leaves the free cells; ``neighbors[:, STAY]``
          is the cell itself.
        * ``entrance_distance[cell]`` is the BFS distance to the nearest
          entrance, ``nearest_entrance[cell]`` that entrance's cell id (lowest
          id on ties).
    """

    def __init__(
        self,
        free: np.ndarray,
        entrances: Sequence[tuple[int, int]],
        name: str = "layout",
    ) -> None:
        free = np.asarray(free, dtype=bool)
        if free.ndim != 2 or free.size == 0:
            raise LayoutError(f"{name}: the grid must be a non-empty 2-D array")
        self.name = name
        self._free = free
        self._free.flags.writeable = False
        rows, cols = free.shape
        self.shape: tuple[int, int] = (rows, cols)

        rr, cc = np.nonzero(free)
        self.coords = np.stack([rr, cc], axis=1).astype(np.int64)
        self.coords.flags.writeable = False
        self.n_cells = len(self.coords)
        self._cell_at = np.full(free.shape, -1, dtype=np.int64)
        self._cell_at[rr, cc] = np.arange(self.n_cells)
        self._cell_at.flags.writeable = False

        # Neighbour table: one column per Action, -1 where the move is blocked.
        nb = np.full((self.n_cells, len(Action)), -1, dtype=np.int64)
        for action in Action:
            r = rr + MOVE_OFFSETS[action, 0]
            c = cc + MOVE_OFFSETS[action, 1]
            inside = (r >= 0) & (r < rows) & (c >= 0) & (c < cols)
            target = np.full(self.n_cells, -1, dtype=np.int64)
            target[inside] = self._cell_at[r[inside], c[inside]]
            nb[:, action] = target
        self.neighbors = nb
        self.neighbors.flags.writeable = False

        if not entrances:
            raise LayoutError(f"{name}: at least one entrance is needed")
        ent = []
        for r, c in entrances:
            cell = self.cell_at(int(r), int(c))
            if cell < 0:
                raise LayoutError(
                    f"{name}: entrance ({r}, {c}) is not a free cell of the {rows} x {cols} grid"
                )
            if cell in ent:
                raise LayoutError(f"{name}: entrance ({r}, {c}) is listed twice")
            ent.append(cell)
        self.entrances = np.array(ent, dtype=np.int64)
        self.entrances.flags.writeable = False
        self.is_entrance = np.zeros(self.n_cells, dtype=bool)
        self.is_entrance[self.entrances] = True
        self.is_entrance.flags.writeable = False

        src, dst = [], []
        for action in (Action.UP, Action.DOWN, Action.LEFT, Action.RIGHT):
            ok = nb[:, action] >= 0
            src.append(np.flatnonzero(ok))
            dst.append(nb[ok, action])
        src_a, dst_a = np.concatenate(src), np.concatenate(dst)
        self._graph = csr_matrix(
            (np.ones(len(src_a)), (src_a, dst_a)), shape=(self.n_cells, self.n_cells)
        )
        self._fields: OrderedDict[int, np.ndarray] = OrderedDict()
        self._max_fields = max(64, FIELD_CACHE_BYTES // (4 * max(self.n_cells, 1)))
        # Small floors keep the whole distance matrix: one fancy index per query.
        self._all_pairs: np.ndarray | None = None
        if self.n_cells <= ALL_PAIRS_MAX_CELLS:
            self._all_pairs = self.distances_from(range(self.n_cells))
            self._all_pairs.flags.writeable = False
        self._move_table: np.ndarray | None = None
        if self._all_pairs is not None and self.n_cells <= MOVE_TABLE_MAX_CELLS:
            moves = nb[:, 1:]
            table = self._all_pairs[:, np.maximum(moves, 0)]
            table[:, moves < 0] = UNREACHABLE
            self._move_table = table
            self._move_table.flags.writeable = False
        self._next_action: np.ndarray | None = None
        self._dead_ends: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        if self._all_pairs is not None:
            # First move (action order) down the distance field, STAY at the
            # goal or where the goal cannot be reached.
            na = np.zeros((self.n_cells, self.n_cells), dtype=np.int8)
            for goal in range(self.n_cells):
                na[goal] = self._first_moves(np.full(self.n_cells, goal), np.arange(self.n_cells))
            self._next_action = na
            self._next_action.flags.writeable = False

        # Rows in ascending cell id, so argmin's first-minimum rule picks the
        # lowest entrance id on ties whatever order the entrances were listed in.
        by_id = np.sort(self.entrances)
        ent_d = self.distances_from(by_id)
        self.entrance_distance = ent_d.min(axis=0)
        self.entrance_distance.flags.writeable = False
        self.nearest_entrance = by_id[np.argmin(ent_d, axis=0)]
        self.nearest_entrance.flags.writeable = False

    # ------------------------------------------------------------------ build
    @classmethod
    def from_ascii(cls, text: str, name: str = "grid") -> Layout:
        """Build a layout from an ASCII grid.

        ``.`` is a free cell, ``#`` a shelf or wall, ``E`` an entrance (a free
        cell where robots start and drop orders off). Rows are lines; leading
        and trailing blank lines are ignored, and every row must have the same
        width.
        """
        lines = [ln.rstrip() for ln in text.strip("\n").splitlines()]
        while lines and not lines[-1]:
            lines.pop()
        if not lines:
            raise LayoutError(f"{name}: the grid is empty")
        width = len(lines[0])
        entrances: list[tuple[int, int]] = []
        free = np.zeros((len(lines), width), dtype=bool)
        for r, line in enumerate(lines):
            if len(line) != width:
                raise LayoutError(
                    f"{name}: grid row {r + 1} has {len(line)} characters, "
                    f"row 1 has {width}; every row must have the same width"
                )
            for c, ch in enumerate(line):
                if ch in ".C":  # a charger ('C') is a free cell (see whsim.operations)
                    free[r, c] = True
                elif ch == "E":
                    free[r, c] = True
                    entrances.append((r, c))
                elif ch != "#":
                    raise LayoutError(
                        f"{name}: grid row {r + 1}, column {c + 1}: unknown "
                        f"character {ch!r}; use '.' (free), '#' (blocked) or 'E' (entrance)"
                    )
        if not entrances:
            raise LayoutError(f"{name}: the grid has no entrance; mark one with 'E'")
        return cls(free, entrances, name=name)

    @classmethod
    def from_map_file(
        cls, path: str | Path, entrances: Iterable[Sequence[int]], name: str | None = None
    ) -> Layout:
        """Read a Moving AI ``.map`` file (octile format; ``T`` and ``@`` are blocked).

        Args:
            path: The ``.map`` file.
            entrances: ``[row, col]`` of each entrance; each must be free.
            name: Label; defaults to the file's stem.
        """
        path = Path(path)
        return cls(read_moving_ai_map(path), [tuple(e) for e in entrances], name or path.stem)

    # ---------------------------------------------------------------- queries
    @property
    def free(self) -> np.ndarray:
        """Read-only boolean grid, True on free cells."""
        return self._free

    def cell_at(self, row: int, col: int) -> Cell:
        """The id of the free cell at ``(row, col)``, or -1 if blocked or outside."""
        rows, cols = self.shape
        if 0 <= row < rows and 0 <= col < cols:
            return int(self._cell_at[row, col])
        return -1

    @property
    def all_pairs(self) -> np.ndarray | None:
        """``D[target, cell]`` for every pair on floors of up to
        :data:`ALL_PAIRS_MAX_CELLS` cells (read-only int32), else None."""
        return self._all_pairs

    @property
    def cell_grid(self) -> np.ndarray:
        """``(rows, cols)`` array of cell ids, -1 on blocked squares."""
        return self._cell_at

    def distance_field(self, target: Cell) -> np.ndarray:
        """BFS distance from every cell to ``target`` (cached, read-only, int32).

        Large floors keep the most recently used fields up to
        :data:`FIELD_CACHE_BYTES`; a dropped field is computed again on demand
        (an array already handed out stays valid: it is never overwritten).
        """
        if self._all_pairs is not None:
            return self._all_pairs[target]
        fields = self._fields
        field = fields.get(target)
        if field is None:
            field = bfs_field(self.neighbors, int(target))
            field.flags.writeable = False
            fields[target] = field
            if len(fields) > self._max_fields:
                fields.popitem(last=False)
        else:
            fields.move_to_end(target)
        return field

    def distances_from(self, sources: Iterable[Cell]) -> np.ndarray:
        """Uncached BFS distances, one row per source cell (int32)."""
        idx = np.asarray(list(sources), dtype=np.int64)
        d = shortest_path(self._graph, method="D", unweighted=True, indices=idx)
        d = np.where(np.isinf(d), UNREACHABLE, d)
        return d.astype(np.int32)

    def pairwise(self, sources: np.ndarray, targets: np.ndarray) -> np.ndarray:
        """``D[i, j]`` = distance from ``sources[i]`` to ``targets[j]`` (int32).

        Distances are symmetric (moves are reversible), so column ``j`` is
        the cached field of ``targets[j]`` read at the sources.
        """
        sources = np.asarray(sources, dtype=np.int64)
        targets = np.asarray(targets, dtype=np.int64)
        if self._all_pairs is not None:
            return self._all_pairs[sources[:, None], targets]
        out = np.empty((len(sources), len(targets)), dtype=np.int32)
        for j, t in enumerate(targets.tolist()):
            out[:, j] = self.distance_field(t)[sources]
        return out

    def distances_to(self, targets: np.ndarray, cells: np.ndarray) -> np.ndarray:
        """Row-wise lookup: ``out[i, k]`` = distance from ``cells[i, k]`` to ``targets[i]``.

        ``cells`` is ``(len(targets), K)``; entries ``< 0`` (no cell) give
        ``UNREACHABLE``. Used by navigators to score each robot's moves.
        """
        targets = np.asarray(targets, dtype=np.int64)
        cells = np.asarray(cells, dtype=np.int64)
        safe = np.maximum(cells, 0)
        if self._all_pairs is not None:
            out = self._all_pairs[targets[:, None], safe]
        else:
            out = np.empty(cells.shape, dtype=np.int32)
            for i, t in enumerate(targets.tolist()):
                out[i] = self.distance_field(t)[safe[i]]
        return np.where(cells < 0, UNREACHABLE, out)

    def move_distances(self, goals: np.ndarray, cells: np.ndarray) -> np.ndarray:
        """``out[i, k]``: distance to ``goals[i]`` after move ``k+1`` from ``cells[i]``.

        Columns are the moves UP, DOWN, LEFT, RIGHT; a move off the free cells
        gives ``UNREACHABLE``. One table lookup on small floors.
        """
        if self._move_table is not None:
            return self._move_table[goals, cells]
        return self.distances_to(goals, self.neighbors[cells, 1:])

    def _first_moves(self, goals: np.ndarray, cells: np.ndarray) -> np.ndarray:
        dist = self.move_distances(goals, cells)
        best = np.argmin(dist, axis=1)
        here = self.distances_to(goals, cells[:, None])[:, 0]
        ok = dist[np.arange(len(cells)), best] < np.minimum(here, UNREACHABLE)
        return np.where(ok, best + 1, 0)

    def next_action(self, goals: np.ndarray, cells: np.ndarray) -> np.ndarray:
        """The first shortest-path move from ``cells[i]`` toward ``goals[i]``.

        Ties go to the first action in the order UP, DOWN, LEFT, RIGHT; STAY
        at the goal or when no path exists. A table lookup on floors of up
        to :data:`ALL_PAIRS_MAX_CELLS` cells.
        """
        if self._next_action is not None:
            return self._next_action[goals, cells]
        return self._first_moves(np.asarray(goals), np.asarray(cells))

    def distance(self, a: Cell, b: Cell) -> int:
        """BFS distance between two cells over the static layout."""
        return int(self.distance_field(b)[a])

    def two_core(self) -> np.ndarray:
        """Per cell: it lies in the floor's 2-core (peel cells of degree <= 1 until none is left).

        Cells off the 2-core form the dead ends: trees hanging off the core by
        one cell. Every 2-core cell has two neighbours in the core.
        """
        nb = self.neighbors[:, 1:]
        degree = (nb >= 0).sum(axis=1)
        inside = np.ones(self.n_cells, dtype=bool)
        stack = np.flatnonzero(degree <= 1).tolist()
        while stack:
            c = stack.pop()
            if not inside[c]:
                continue
            inside[c] = False
            for d in nb[c].tolist():
                if d >= 0 and inside[d]:
                    degree[d] -= 1
                    if degree[d] <= 1:
                        stack.append(d)
        return inside

    def dead_ends(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The floor's dead ends: ``(core, depth, attach)`` per cell.

        ``core`` marks 2-core cells (:meth:`two_core`); ``depth`` is a cell's
        distance to the core (0 in it); ``attach`` is the core cell its branch
        hangs from (itself in the core). With no core at all (a floor without a
        cycle), every depth is 0 and every cell its own attach cell.
        """
        if self._dead_ends is not None:
            return self._dead_ends
        core = self.two_core()
        n = self.n_cells
        depth = np.zeros(n, dtype=np.int64)
        attach = np.arange(n, dtype=np.int64)
        if core.any() and not core.all():
            self._peel_branches(core, depth, attach)
        for a in (core, depth, attach):
            a.flags.writeable = False
        self._dead_ends = (core, depth, attach)
        return self._dead_ends

    def _peel_branches(self, core: np.ndarray, depth: np.ndarray, attach: np.ndarray) -> None:
        # Breadth-first out of the core: depth and attach cell of each dead-end cell.
        nb = self.neighbors[:, 1:]
        seen = core.copy()
        off = np.concatenate([~core, [False]])  # index -1 (no neighbour) reads False
        frontier = np.flatnonzero(core & off[nb].any(axis=1)).tolist()
        d = 0
        while frontier:
            d += 1
            nxt = []
            for c in frontier:
                for e in nb[c].tolist():
                    if e >= 0 and not seen[e]:
                        seen[e] = True
                        depth[e] = d
                        attach[e] = attach[c]
                        nxt.append(e)
            frontier = nxt

    def to_grid(self, values: np.ndarray, fill: float = np.nan) -> np.ndarray:
        """Scatter a per-cell vector onto the ``(rows, cols)`` grid (for heatmaps)."""
        grid = np.full(self.shape, fill, dtype=float)
        grid[self.coords[:, 0], self.coords[:, 1]] = values
        return grid

    def to_ascii(self) -> str:
        """The layout as an ASCII grid (``.``, ``#``, ``E``)."""
        chars = np.where(self._free, ".", "#").astype("<U1")
        for cell in self.entrances:
            r, c = self.coords[cell]
            chars[r, c] = "E"
        return "\n".join("".join(row) for row in chars)

    def __repr__(self) -> str:
        rows, cols = self.shape
        return (
            f"Layout({self.name!r}, {rows}x{cols}, cells={self.n_cells}, "
            f"entrances={len(self.entrances)})"
        )


def _bfs_field(neighbors: np.ndarray, target: int) -> np.ndarray:
    """BFS distance of every cell to ``target`` over the neighbour table (int32)."""
    n = neighbors.shape[0]
    dist = np.full(n, UNREACHABLE, dtype=np.int32)
    queue = np.empty(n, dtype=np.int64)
    dist[target] = 0
    queue[0] = target
    head, tail = 0, 1
    while head < tail:
        c = queue[head]
        head += 1
        d = dist[c] + 1
        for a in range(1, 5):
            nb = neighbors[c, a]
            if nb >= 0 and dist[nb] == UNREACHABLE:
                dist[nb] = d
                queue[tail] = nb
                tail += 1
    return dist


try:  # compiled: 0.22 ms a field on the 22,600-cell warehouse-20-40 map, 10x scipy
    from numba import njit

    bfs_field = njit(cache=True, nogil=True)(_bfs_field)
except ImportError:  # pragma: no cover - numba is a core dependency; the loop is the reference
    bfs_field = _bfs_field


def read_moving_ai_map(path: Path) -> np.ndarray:
    """Parse a Moving AI benchmark map into a boolean free-cell grid.

    The format is a header (``type``, ``height``, ``width``, ``map``) followed by
    ``height`` rows; ``.``, ``G`` and ``S`` are passable, everything else
    (``T`` trees, ``@`` out of bounds, ``O``, ``W``) is blocked for robots.
    """
    try:
        text = path.read_text()
    except OSError as exc:
        raise LayoutError(f"{path}: cannot read the map file ({exc.strerror})") from exc
    lines = text.splitlines()
    header: dict[str, str] = {}
    i = 0
    while i < len(lines) and lines[i].strip().lower() != "map":
        parts = lines[i].split()
        if len(parts) == 2:
            header[parts[0].lower()] = parts[1]
        i += 1
    try:
        height, width = int(header["height"]), int(header["width"])
    except (KeyError, ValueError) as exc:
        raise LayoutError(f"{path}: not a Moving AI map (no height/width header)") from exc
    rows = lines[i + 1 : i + 1 + height]
    if len(rows) != height or any(len(r) < width for r in rows):
        raise LayoutError(f"{path}: expected {height} rows of {width} characters")
    return np.array([[ch in ".GS" for ch in r[:width]] for r in rows], dtype=bool)
