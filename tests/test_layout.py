"""Layout: ASCII and Moving AI parsing, neighbour table, BFS distance fields."""

from __future__ import annotations

from collections import deque

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from whsim.layout import (
    ALL_PAIRS_MAX_CELLS,
    MOVE_TABLE_MAX_CELLS,
    UNREACHABLE,
    Action,
    Layout,
    LayoutError,
)
from whsim.scenario import shipped_map

# E . .      cells 0 1 2
# . # .            3   4
# . . .            5 6 7
RING = """\
E..
.#.
...
"""

WAREHOUSE_MAP = "warehouse-10-20-10-2-1.map"


def bfs(layout: Layout, target: int) -> np.ndarray:
    """Plain-Python BFS over the neighbour table: the reference for the fields."""
    dist = np.full(layout.n_cells, UNREACHABLE, dtype=np.int64)
    dist[target] = 0
    queue = deque([target])
    while queue:
        c = queue.popleft()
        for n in layout.neighbors[c, 1:]:
            if n >= 0 and dist[n] == UNREACHABLE:
                dist[n] = dist[c] + 1
                queue.append(int(n))
    return dist


@pytest.fixture(scope="module")
def big_map() -> Layout:
    return Layout.from_map_file(shipped_map(WAREHOUSE_MAP), [(7, 1), (55, 159)])


# ------------------------------------------------------------------ ASCII
def test_ascii_cells_are_row_major():
    lay = Layout.from_ascii(RING)
    assert lay.shape == (3, 3)
    assert lay.n_cells == 8
    assert lay.coords.tolist() == [[0, 0], [0, 1], [0, 2], [1, 0], [1, 2], [2, 0], [2, 1], [2, 2]]
    assert lay.cell_at(1, 2) == 4
    assert lay.cell_at(1, 1) == -1  # shelf
    assert lay.cell_at(3, 0) == -1  # outside
    assert lay.cell_at(0, -1) == -1
    assert lay.cell_grid.tolist() == [[0, 1, 2], [3, -1, 4], [5, 6, 7]]
    assert lay.to_ascii() == RING.strip()


def test_ascii_entrances():
    lay = Layout.from_ascii("E.#\n..E\n")
    assert lay.entrances.tolist() == [0, 4]
    assert lay.is_entrance.tolist() == [True, False, False, False, True]


def test_neighbour_table_has_minus_one_at_walls():
    lay = Layout.from_ascii(RING)
    #                    STAY UP DOWN LEFT RIGHT
    expected = [
        [0, -1, 3, -1, 1],
        [1, -1, -1, 0, 2],
        [2, -1, 4, 1, -1],
        [3, 0, 5, -1, -1],
        [4, 2, 7, -1, -1],
        [5, 3, -1, -1, 6],
        [6, -1, -1, 5, 7],
        [7, 4, -1, 6, -1],
    ]
    assert lay.neighbors.tolist() == expected
    assert lay.neighbors[6, Action.RIGHT] == 7


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("E..\n..", "row 2 has 2 characters"),
        ("E.x", "unknown character 'x'"),
        ("...\n...", "no entrance"),
        ("\n\n", "empty"),
    ],
)
def test_ascii_errors(text, fragment):
    with pytest.raises(LayoutError, match=fragment):
        Layout.from_ascii(text)


def test_constructor_rejects_bad_entrances():
    free = np.array([[True, False, True]])
    with pytest.raises(LayoutError, match="not a free cell"):
        Layout(free, [(0, 1)])
    with pytest.raises(LayoutError, match="listed twice"):
        Layout(free, [(0, 0), (0, 0)])
    with pytest.raises(LayoutError, match="at least one entrance"):
        Layout(free, [])


# -------------------------------------------------------------- distances
def test_bfs_distances_by_hand():
    lay = Layout.from_ascii(RING)
    assert lay.distance_field(0).tolist() == [0, 1, 2, 1, 3, 2, 3, 4]
    assert lay.distance_field(7).tolist() == [4, 3, 2, 3, 1, 2, 1, 0]
    assert lay.distance(4, 5) == 3
    assert lay.entrance_distance.tolist() == [0, 1, 2, 1, 3, 2, 3, 4]
    assert lay.nearest_entrance.tolist() == [0] * 8


def test_unreachable_cells():
    lay = Layout.from_ascii("E.#.")
    assert lay.distance_field(0).tolist() == [0, 1, UNREACHABLE]
    assert lay.entrance_distance[2] == UNREACHABLE
    assert lay.next_action(np.array([2, 1]), np.array([0, 0])).tolist() == [
        Action.STAY,
        Action.RIGHT,
    ]
    # Still addable: two unreachable legs do not overflow int32.
    assert np.iinfo(np.int32).max > 2 * UNREACHABLE


def test_nearest_entrance_ties_go_to_lowest_id_whatever_the_listing_order():
    free = np.ones((1, 5), dtype=bool)
    lay = Layout(free, [(0, 4), (0, 0)])  # listed highest id first
    assert lay.entrances.tolist() == [4, 0]
    # Cell 2 is 2 from both entrances: the lowest id (0) wins.
    assert lay.nearest_entrance.tolist() == [0, 0, 0, 4, 4]
    assert lay.entrance_distance.tolist() == [0, 1, 2, 1, 0]


def test_distance_field_is_read_only_and_cached(big_map):
    f = big_map.distance_field(10)
    assert big_map.distance_field(10) is f
    with pytest.raises(ValueError):
        f[0] = 1


@st.composite
def small_layouts(draw) -> Layout:
    rows = draw(st.integers(1, 6))
    cols = draw(st.integers(1, 6))
    free = np.array(draw(st.lists(st.booleans(), min_size=rows * cols, max_size=rows * cols)))
    free = free.reshape(rows, cols)
    free[0, 0] = True
    return Layout(free, [(0, 0)])


@settings(max_examples=60, deadline=None)
@given(small_layouts())
def test_fields_match_reference_bfs(lay):
    for t in range(lay.n_cells):
        assert lay.distance_field(t).tolist() == bfs(lay, t).tolist()


# ------------------------------------------------------- Moving AI maps
def test_moving_ai_map_read(big_map):
    path = shipped_map(WAREHOUSE_MAP)
    lines = path.read_text().splitlines()
    assert lines[1:4] == ["height 63", "width 161", "map"]
    rows = lines[4:]
    assert big_map.shape == (63, 161)
    assert big_map.n_cells == sum(r.count(".") for r in rows)
    assert big_map.free.tolist() == [[ch == "." for ch in r] for r in rows]
    assert not big_map.free[0].any()  # a border of trees
    assert big_map.cell_at(7, 1) == big_map.entrances[0]
    assert big_map.name == "warehouse-10-20-10-2-1"


def test_moving_ai_symbols(tmp_path):
    path = tmp_path / "tiny.map"
    path.write_text("type octile\nheight 2\nwidth 4\nmap\n.GST\n@OW.\n")
    free = Layout.from_map_file(path, [(0, 0)]).free
    assert free.tolist() == [[True, True, True, False], [False, False, False, True]]


def test_moving_ai_errors(tmp_path):
    bad = tmp_path / "bad.map"
    bad.write_text("type octile\nmap\n...\n")
    with pytest.raises(LayoutError, match="no height/width header"):
        Layout.from_map_file(bad, [(0, 0)])
    short = tmp_path / "short.map"
    short.write_text("type octile\nheight 3\nwidth 3\nmap\n...\n...\n")
    with pytest.raises(LayoutError, match="expected 3 rows of 3 characters"):
        Layout.from_map_file(short, [(0, 0)])
    with pytest.raises(LayoutError, match="cannot read"):
        Layout.from_map_file(tmp_path / "missing.map", [(0, 0)])


# --------------------------------------- query paths agree with the fields
def check_queries_agree(lay: Layout, rng: np.random.Generator, n: int) -> None:
    """pairwise, distances_to, move_distances and next_action against distance_field."""
    src = rng.integers(0, lay.n_cells, size=n)
    dst = rng.integers(0, lay.n_cells, size=n // 2 + 1)
    pw = lay.pairwise(src, dst)
    assert pw.shape == (len(src), len(dst))
    for j, t in enumerate(dst):
        assert np.array_equal(pw[:, j], lay.distance_field(int(t))[src])

    cells = lay.neighbors[src]  # includes -1 where a move leaves the floor
    targets = np.resize(dst, n)
    got = lay.distances_to(targets, cells)
    for i in range(n):
        field = lay.distance_field(int(targets[i]))
        want = [UNREACHABLE if c < 0 else field[c] for c in cells[i]]
        assert got[i].tolist() == want

    md = lay.move_distances(targets, src)
    assert md.shape == (n, 4)
    for i in range(n):
        field = lay.distance_field(int(targets[i]))
        want = [UNREACHABLE if c < 0 else int(field[c]) for c in lay.neighbors[src[i], 1:]]
        assert md[i].tolist() == want

    # The first move down the field: lowest action on ties, STAY at the goal
    # or where no path leads there.
    targets[0] = src[0]  # one query at its goal
    na = lay.next_action(targets, src)
    for i in range(n):
        field = lay.distance_field(int(targets[i]))
        d = field[src[i]]
        down = [
            a
            for a in (Action.UP, Action.DOWN, Action.LEFT, Action.RIGHT)
            if lay.neighbors[src[i], a] >= 0 and field[lay.neighbors[src[i], a]] == d - 1
        ]
        want = down[0] if 0 < d < UNREACHABLE else Action.STAY
        assert na[i] == want


def test_queries_small_layout_all_pairs_and_move_table(seed_layout):
    assert seed_layout.n_cells <= MOVE_TABLE_MAX_CELLS
    assert seed_layout._all_pairs is not None and seed_layout._move_table is not None
    check_queries_agree(seed_layout, np.random.default_rng(1), 40)
    # Hand values on the seed floor: entrance (0, 4) is cell 0, storage starts at 1.
    assert seed_layout.distance(0, seed_layout.cell_at(5, 0)) == 5 + 4
    assert seed_layout.move_distances(np.array([0]), np.array([5])).tolist() == [
        [0, 2, 2, 2]  # UP from (1, 4) is the entrance; DOWN/LEFT/RIGHT are 2 away
    ]


def test_queries_medium_layout_all_pairs_without_move_table():
    lay = Layout(np.ones((30, 30), dtype=bool), [(0, 0)])
    assert MOVE_TABLE_MAX_CELLS < lay.n_cells <= ALL_PAIRS_MAX_CELLS
    assert lay._all_pairs is not None and lay._move_table is None
    check_queries_agree(lay, np.random.default_rng(2), 40)
    assert lay.distance(0, lay.cell_at(29, 29)) == 58


def test_queries_big_map_per_field(big_map):
    assert big_map.n_cells > ALL_PAIRS_MAX_CELLS
    assert big_map._all_pairs is None
    check_queries_agree(big_map, np.random.default_rng(3), 30)
    # Fields are symmetric: a to b equals b to a.
    a, b = 100, 4000
    assert big_map.distance(a, b) == big_map.distance(b, a) == bfs(big_map, b)[a]
