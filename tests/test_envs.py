"""GridNav and BitFlip: peer checkers, the seed rules on hand-built floors, seeding."""

from __future__ import annotations

import itertools

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import whsim.envs
from whsim.envs import BitFlipEnv, GridNavEnv
from whsim.envs.gridnav import N_SENSOR_STATES, decode_sensors, encode_sensors
from whsim.world import World

# Action indices without STAY.
UP, DOWN, LEFT, RIGHT = 0, 1, 2, 3

SMALL = """\
E....
..#..
.....
"""

OPEN = "E" + "." * 9 + "\n" + ("." * 10 + "\n") * 9


# ------------------------------------------------------------------ checkers
@pytest.mark.parametrize(
    "kwargs",
    [
        {"obs": "sensor"},
        {"obs": "grid"},
        {"obs": "sensor", "humans": 2, "sensor_fault": 0.5},
        {"obs": "grid", "humans": 2, "reward": "hospital"},
        {"obs": "sensor", "stay": True, "start": "random"},
    ],
)
def test_gridnav_passes_gymnasium_check_env(kwargs: dict) -> None:
    check_env(GridNavEnv(**kwargs), skip_render_check=True)


def test_bitflip_passes_gymnasium_and_sb3_check_env() -> None:
    check_env(BitFlipEnv(n=5), skip_render_check=True)
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    sb3_checker.check_env(BitFlipEnv(n=8), warn=True)


def test_make_after_import() -> None:
    assert whsim.envs.ENV_IDS.keys() <= gym.registry.keys()
    whsim.envs.register_envs()  # a second registration is a no-op
    env = gym.make("whsim/GridNav-v0", obs="sensor")
    assert env.observation_space == gym.spaces.Discrete(405)
    assert env.action_space == gym.spaces.Discrete(4)
    obs, _ = env.reset(seed=1)
    assert env.observation_space.contains(obs)
    bf = gym.make("whsim/BitFlip-v0", n=5)
    assert bf.action_space.n == 5
    obs, _ = bf.reset(seed=0)
    assert obs["desired_goal"].shape == (5,)
    grid = gym.make("whsim.envs:whsim/GridNav-v0", obs="grid", humans=1)
    assert grid.observation_space.shape == (4 * 10 * 10,)


def test_stay_gives_five_actions_and_2025_entries() -> None:
    env = GridNavEnv(stay=True)
    assert env.action_space.n * env.observation_space.n == 2025
    env.reset(seed=0)
    _, r, *_, info = env.step(0)  # STAY: no move, no collision
    assert r == -1.0 and not info["collision"]


# ------------------------------------------------------------------ dynamics
def test_env_drives_the_world() -> None:
    env = GridNavEnv(humans=2)
    env.reset(seed=3)
    assert isinstance(env.world, World)
    assert env.world.view.robot_cell[0] == env.layout.entrances[0]


def test_wall_blocks_with_collision_reward() -> None:
    env = GridNavEnv(SMALL, start=(1, 1), goal=(2, 4))
    env.reset(seed=0)
    before = env.robot_cell
    _, r, term, trunc, info = env.step(RIGHT)  # (1, 2) is a shelf
    assert env.robot_cell == before and info["collision"] and r == -10.0
    assert not term and not trunc
    _, r, *_, info = env.step(DOWN)
    assert env.robot_cell == env.layout.cell_at(2, 1) and r == -1.0 and not info["collision"]
    _, r, *_, info = env.step(DOWN)  # grid boundary
    assert info["collision"] and r == -10.0


def test_goal_terminates_with_100() -> None:
    env = GridNavEnv(SMALL, start=(2, 3), goal=(2, 4))
    _, info = env.reset(seed=0)
    assert info["shortest_path"] == 1
    _, r, term, trunc, info = env.step(RIGHT)
    assert r == 100.0 and term and not trunc and info["is_success"]


def test_max_steps_truncates() -> None:
    env = GridNavEnv(SMALL, start=(0, 0), goal=(2, 4), max_steps=5)
    env.reset(seed=0)
    for t in range(5):
        _, _, term, trunc, info = env.step(UP)
        assert not term and trunc == (t == 4) and not info["is_success"]


def test_shortest_path_is_bfs_distance_from_start() -> None:
    env = GridNavEnv(SMALL, start=(1, 1), goal=(1, 3))
    _, info = env.reset(seed=0)
    assert info["shortest_path"] == 4  # around the shelf at (1, 2)


# ------------------------------------------------------------------- sensors
def test_proximity_sensors_on_a_hand_built_grid() -> None:
    env = GridNavEnv(SMALL, start=(1, 1), goal=(2, 4))
    _, info = env.reset(seed=0)
    # up: (0,1) free then boundary -> 1; down: (2,1) then boundary -> 1;
    # left: (1,0) then boundary -> 1; right: shelf at (1,2) -> 0.
    assert info["sensors"][1:] == (1, 1, 1, 0)
    env = GridNavEnv(SMALL, start=(0, 0), goal=(2, 4))
    obs, info = env.reset(seed=0)
    assert info["sensors"][1:] == (0, 2, 0, 2)  # boundary up/left; two or more free down/right
    assert info["sensors"][0] == 2  # Manhattan 6 is in the 4-6 bin
    assert obs == encode_sensors(info["sensors"])


def test_distance_bins() -> None:
    env = GridNavEnv(OPEN, start=(0, 0), goal=(0, 1))
    env.reset(seed=0)
    expected = {0: 0, 1: 0, 2: 1, 3: 1, 4: 2, 6: 2, 7: 3, 10: 3, 11: 4, 18: 4}
    for d, b in expected.items():
        env.goal_cell = env.layout.cell_at(min(d, 9), max(d - 9, 0))
        assert env.sensors()[0] == b, d


def test_sensor_index_is_a_bijection() -> None:
    tuples = list(itertools.product(range(5), range(3), range(3), range(3), range(3)))
    idx = [encode_sensors(t) for t in tuples]
    assert sorted(idx) == list(range(N_SENSOR_STATES))
    assert all(decode_sensors(i) == t for i, t in zip(idx, tuples, strict=True))
    with pytest.raises(ValueError):
        decode_sensors(405)


@pytest.mark.slow
def test_sensor_fault_changes_only_the_chosen_sensor_at_the_rate() -> None:
    p, n = 0.6, 3000
    env = GridNavEnv(sensor_fault=p, fault_sensor=2, start="random")
    changed = 0
    seen_values = set()
    env.reset(seed=123)
    for _ in range(n):
        obs, info = env.reset()
        true, seen = info["sensors"], info["sensors_observed"]
        assert obs == encode_sensors(seen)
        assert [a == b for a, b in zip(true, seen, strict=True)] in (
            [True] * 5,
            [True, True, True, False, True],
        )
        changed += true != seen
        seen_values.add(seen[3])
    # A faulty reading is uniform on {0, 1, 2}: it differs from the truth 2/3 of the time.
    assert abs(changed / n - p * 2 / 3) < 0.04
    assert seen_values == {0, 1, 2}


def test_no_fault_by_default() -> None:
    env = GridNavEnv(start="random")
    env.reset(seed=0)
    for _ in range(200):
        _, info = env.reset()
        assert info["sensors"] == info["sensors_observed"]


# -------------------------------------------------------------------- humans
def _with_human(env: GridNavEnv, cell: tuple[int, int]) -> None:
    """Replace the episode's world by one with a human at ``cell``."""
    start = env.robot_cell
    env.world = World(env.layout, [start], human_cells=[env.layout.cell_at(*cell)])


def test_human_blocks_and_is_sensed() -> None:
    env = GridNavEnv(SMALL, humans=1, start=(0, 1), goal=(2, 4))
    env.reset(seed=0)
    _with_human(env, (0, 2))
    assert env.sensors()[1:][RIGHT] == 0  # the human is an obstacle
    before = env.robot_cell
    # The robot's move is resolved before the human walks: it is refused.
    _, r, *_, info = env.step(RIGHT)
    assert env.robot_cell == before and info["collision"] and r == -10.0


def test_human_walks_one_cell_and_never_shares_the_robots_cell() -> None:
    env = GridNavEnv(OPEN, humans=3, max_steps=400)
    env.reset(seed=5)
    rng = np.random.default_rng(0)
    coords = env.layout.coords
    moves = 0
    for _ in range(300):
        before = env.world.view.human_cell.copy()
        _, _, term, trunc, _ = env.step(int(rng.integers(4)))
        after = env.world.view.human_cell
        steps = np.abs(coords[after] - coords[before]).sum(axis=1)
        assert np.all(steps <= 1)
        moves += int(steps.sum())
        assert env.robot_cell not in set(after.tolist())
        env.world.check_invariants()
        if term or trunc:
            env.reset()
    assert moves > 100


# ------------------------------------------------------------------ hospital
def test_hospital_reward_terms() -> None:
    env = GridNavEnv(SMALL, reward="hospital", start=(0, 0), goal=(0, 4))
    env.reset(seed=0)
    _, r, *_ = env.step(UP)  # boundary: step -1, wall -2, distance unchanged
    assert r == pytest.approx(-3.0)
    _, r, *_ = env.step(RIGHT)  # closer, new cell
    assert r == pytest.approx(-1.0 + 2.0 + 0.3)
    _, r, *_ = env.step(LEFT)  # farther, back on the (visited) start
    assert r == pytest.approx(-1.0 - 0.5)
    _, r, *_ = env.step(DOWN)  # farther, new cell
    assert r == pytest.approx(-1.0 - 0.5 + 0.3)
    _, r, *_ = env.step(DOWN)  # farther, new cell (2, 0)
    assert r == pytest.approx(-1.2)
    env = GridNavEnv(SMALL, reward="hospital", start=(0, 2), goal=(0, 4))
    env.reset(seed=0)
    env.step(RIGHT)
    _, r, term, *_ = env.step(RIGHT)
    assert term and r == pytest.approx(-1.0 + 2.0 + 0.3 + 100.0)


def test_hospital_new_cell_bonus_caps_at_60() -> None:
    env = GridNavEnv(OPEN, reward="hospital", start=(0, 0), goal=(9, 9), max_steps=1000)
    env.reset(seed=0)
    bonus = 0.0
    for row in range(9):  # snake over rows 0..8: 89 new cells
        for _ in range(9):
            d0 = env._manhattan(env.robot_cell, env.goal_cell)
            _, r, *_, info = env.step(RIGHT if row % 2 == 0 else LEFT)
            shaping = 2.0 if info["distance"] < d0 else -0.5
            bonus += r - (-1.0 + shaping)
        if row < 8:
            _, r, *_ = env.step(DOWN)
            bonus += r - (-1.0 + 2.0)
    assert bonus == pytest.approx(60 * 0.3)


# ------------------------------------------------------------------- seeding
@pytest.mark.parametrize("obs", ["sensor", "grid"])
def test_seeded_resets_are_reproducible(obs: str) -> None:
    def rollout(seed: int) -> list:
        env = GridNavEnv(obs=obs, humans=2, sensor_fault=0.5, start="random")
        rng = np.random.default_rng(7)
        out = []
        for ep in range(3):
            o, info = env.reset(seed=seed if ep == 0 else None)
            out.append((np.asarray(o).tolist(), info["goal_cell"]))
            for _ in range(30):
                o, r, term, trunc, _ = env.step(int(rng.integers(4)))
                out.append((np.asarray(o).tolist(), r, env.world.view.human_cell.tolist()))
                if term or trunc:
                    break
        return out

    assert rollout(11) == rollout(11)
    assert rollout(11) != rollout(12)


def test_bad_arguments_raise() -> None:
    with pytest.raises(ValueError, match="obs"):
        GridNavEnv(obs="pixels")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="not a free cell"):
        GridNavEnv(SMALL, goal=(1, 2))
    with pytest.raises(ValueError, match="sensor_fault"):
        GridNavEnv(sensor_fault=1.5)


def test_render_ansi() -> None:
    env = GridNavEnv(SMALL, start=(0, 0), goal=(2, 4), humans=1, render_mode="ansi")
    env.reset(seed=0)
    picture = env.render()
    assert picture is not None and picture.count("R") == 1 and picture.count("G") == 1


# ------------------------------------------------------------------- bitflip
def test_bitflip_compute_reward_batch_equals_items() -> None:
    env = BitFlipEnv(n=6)
    rng = np.random.default_rng(0)
    a = rng.integers(0, 2, size=(4, 8, 6))
    d = a.copy()
    d[rng.random((4, 8)) < 0.5, 0] ^= 1
    batch = env.compute_reward(a, d, {})
    assert batch.shape == (4, 8)
    for i, j in np.ndindex(4, 8):
        assert batch[i, j] == env.compute_reward(a[i, j], d[i, j], {})
        assert batch[i, j] == (0.0 if np.array_equal(a[i, j], d[i, j]) else -1.0)


def test_bitflip_success_terminates_with_zero_reward() -> None:
    env = BitFlipEnv(n=7)
    obs, _ = env.reset(seed=4)
    s, g = obs["observation"], obs["desired_goal"]
    assert not np.array_equal(s, g)
    diff = np.flatnonzero(s != g)
    for k, bit in enumerate(diff):
        obs, r, term, trunc, info = env.step(int(bit))
        last = k == len(diff) - 1
        assert term == last and r == (0.0 if last else -1.0) and info["is_success"] == last
        assert not trunc
        assert np.array_equal(obs["achieved_goal"], obs["observation"])
    assert r == env.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)


def test_bitflip_truncates_after_n_steps() -> None:
    env = BitFlipEnv(n=5)
    for seed in range(50):
        obs, _ = env.reset(seed=seed)
        same = np.flatnonzero(obs["observation"] == obs["desired_goal"])
        if len(same):
            break
    for t in range(5):  # flipping a bit that already matches never reaches the goal
        _, r, term, trunc, _ = env.step(int(same[0]))
        assert r == -1.0 and not term and trunc == (t == 4)


def test_bitflip_start_differs_from_goal_and_is_seeded() -> None:
    a, b = BitFlipEnv(n=3), BitFlipEnv(n=3)
    for seed in range(30):
        oa, _ = a.reset(seed=seed)
        ob, _ = b.reset(seed=seed)
        assert not np.array_equal(oa["observation"], oa["desired_goal"])
        assert all(np.array_equal(oa[k], ob[k]) for k in oa)
