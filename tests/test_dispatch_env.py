"""Seed 000's super-agent: the Dispatch env, rewards R1-R4, branching Double DQN, training."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

torch = pytest.importorskip("torch")
gym = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402

from policies.base import make_dispatcher  # noqa: E402
from policies.dispatch.superagent import (  # noqa: E402
    decode_joint,
    encode_joint,
    encode_obs,
    puppet_assignment,
)
from policies.learning.branching import (  # noqa: E402
    BranchingQNetwork,
    SuperAgent,
    double_dqn_targets,
)
from policies.learning.dqn import DQNConfig  # noqa: E402
from whsim.engine import resolve_policies, simulate  # noqa: E402
from whsim.envs.dispatch import DispatchEnv, reward_terms  # noqa: E402
from whsim.errors import ModelFileError, WhsimError  # noqa: E402
from whsim.layout import Action, Layout  # noqa: E402
from whsim.scenario import load_scenario, parse_scenario  # noqa: E402
from whsim.training import TrainSettings, train_superagent  # noqa: E402
from whsim.world import World  # noqa: E402

torch.set_num_threads(1)

TINY = """\
schema_version: 1
name: tiny
seed: 7
horizon: 3600
days: 2
layout:
  grid: |
    {grid}
fleet:
  robots: {robots}
demand:
  orders_per_hour: 720
  classes:
    - {{name: A, cells: 1.0, orders: 1.0}}
dispatch:
  policy: asnas-swap
"""

# Small, fast learner settings for the tiny floor (the CLI uses SUPERAGENT_CONFIG).
FAST = {
    "hidden": (64, 64),
    "learning_starts": 500,
    "target_update": 500,
    "train_freq": 2,
    "eps_fraction": 0.4,
    "lr": 1e-3,
    "buffer_size": 20_000,
}


def tiny_file(tmp: Path, grid: str = "E..\n    ...", robots: int = 1) -> Path:
    path = tmp / "tiny.yaml"
    path.write_text(TINY.format(grid=grid, robots=robots))
    return path


def tiny_scenario(grid: str = "E..\n    ...", robots: int = 1):
    return parse_scenario(TINY.format(grid=grid, robots=robots))


@pytest.fixture(scope="module")
def tiny_trained(tmp_path_factory) -> tuple[Path, object]:
    """A super-agent trained 4,000 steps on the one-robot, six-cell floor."""
    tmp = tmp_path_factory.mktemp("tiny")
    s = TrainSettings(
        str(tiny_file(tmp)),
        "m1",
        steps=4_000,
        out=tmp / "out",
        seed=0,
        episode_steps=200,
        eval_days=2,
        eval_horizon=200,
        checkpoint_every=100_000,
        overrides=FAST,
    )
    return tmp, train_superagent(s)


# ------------------------------------------------------------------- env
@pytest.mark.slow
@pytest.mark.parametrize("obs", ["flat", "grid"])
@pytest.mark.parametrize("method", ["m1", "m4", "m5"])
def test_env_passes_the_checker(obs: str, method: str) -> None:
    env = gym.make(
        "whsim/Dispatch-v0", scenario="seed-replica", method=method, episode_steps=40, obs=obs
    )
    check_env(env.unwrapped, skip_render_check=True)
    space = env.unwrapped.action_space
    if method == "m4":
        assert space == gym.spaces.Discrete(25)
    else:
        assert space == gym.spaces.MultiDiscrete([5, 5])
    shape = env.unwrapped.observation_space.shape
    assert shape == ((3 * 51 + 2,) if obs == "flat" else (7, 6, 10))


def test_joint_action_code() -> None:
    assert encode_joint([0, 0]) == 0 and encode_joint([4, 4]) == 24
    assert encode_joint([1, 2]) == 7
    for a in range(125):
        assert encode_joint(decode_joint(a, 3)) == a


def test_env_steps_the_engine_and_pays_r1() -> None:
    # One robot on a 1 x 2 floor: the entrance and one storage cell.
    env = DispatchEnv(tiny_scenario("E."), "m1", episode_steps=500, day=1)
    obs, _ = env.reset(seed=0)
    assert obs[0] == 1.0 and obs[2] == 0.0  # robot on the entrance, empty
    t = 0
    while env.world.n_waiting == 0:
        _, r, *_ = env.step([Action.STAY])
        assert r == pytest.approx(-0.01)
        t += 1
    assert env.engine.now == t  # one tick per env step
    obs, r, _, _, info = env.step([Action.RIGHT])  # onto the order: picked up
    assert info["picked"] == 1 and r == pytest.approx(1.0 - 0.01)
    assert obs[2] == 1.0  # loaded
    _, r, _, _, info = env.step([Action.LEFT])  # back to the entrance: fulfilled
    assert info["fulfilled"] == 1 and r == pytest.approx(1.0 - 0.01)
    env.world.check_invariants()


def test_env_r3_and_r4_on_the_same_path() -> None:
    for method, pickup_reward in (("m3", 1 - 0.01 + 10.5 - 1.0), ("m5", 20 - 0.1)):
        env = DispatchEnv(tiny_scenario("E."), method, episode_steps=500, day=1)
        env.reset(seed=0)
        while env.world.n_waiting == 0:
            _, r, *_ = env.step([Action.STAY])
        _, r, term, _, info = env.step([Action.RIGHT])
        assert info["picked"] == 1 and r == pytest.approx(pickup_reward)
        assert term == (method == "m5")  # the pickup subtask ends at a pickup


def test_rewards_on_hand_built_states(seed_layout: Layout) -> None:
    lay = seed_layout
    ent = int(lay.entrances[0])  # (0, 4)
    a, b = lay.cell_at(1, 4), lay.cell_at(2, 7)  # 1 and sqrt(4 + 9) from the entrance
    cells = np.array([a, b])
    none = np.empty(0, dtype=np.int64)
    fulfilled = np.array([3, 1])
    empty = np.array([False, False])
    # R1: +1 fulfilled, +1 picked up, -0.01 per step.
    assert reward_terms("m1", lay, cells, empty, 1, 1, fulfilled, none) == pytest.approx(1.99)
    assert reward_terms("m4", lay, cells, empty, 0, 0, fulfilled, none) == pytest.approx(-0.01)
    # R2: R1 - 0.01 |O1 - O2|.
    r2 = reward_terms("m2", lay, cells, empty, 1, 0, fulfilled, none)
    assert r2 == pytest.approx(1 - 0.01 - 0.01 * 2)
    r2 = reward_terms("m2", lay, cells, empty, 0, 0, np.array([5, 9, 2]), none)
    assert r2 == pytest.approx(-0.01 - 0.01 * 7)  # max - min for three robots
    # R3: +0.05 per robot at the entrance, 10.5 - ||entrance - robot||_2 per loaded robot.
    loaded = np.array([False, True])
    r3 = reward_terms("m3", lay, np.array([ent, b]), loaded, 0, 0, fulfilled, none)
    assert r3 == pytest.approx(-0.01 + 0.05 + 10.5 - np.sqrt(13))
    r3 = reward_terms("m3", lay, cells, loaded, 0, 0, fulfilled, none, "manhattan")
    assert r3 == pytest.approx(-0.01 + 10.5 - 5)
    # R4: +20 pickup, -0.1, +0.25 at the entrance, 1 / ||order - robot|| per empty robot.
    order = np.array([lay.cell_at(1, 6)])  # 2 from a, sqrt(1 + 1) from b
    r4 = reward_terms("m5", lay, cells, empty, 0, 0, fulfilled, order)
    assert r4 == pytest.approx(-0.1 + 1 / 2 + 1 / np.sqrt(2))
    r4 = reward_terms("m5", lay, np.array([ent, b]), loaded, 1, 0, fulfilled, order)
    assert r4 == pytest.approx(20 - 0.1 + 0.25 + 1 / np.sqrt(1 + 4))  # robot 1 loaded
    r4 = reward_terms("m5", lay, cells, empty, 0, 0, fulfilled, none)
    assert r4 == pytest.approx(-0.1)


def test_puppet_assignment_and_obs(seed_layout: Layout) -> None:
    lay = seed_layout
    a, b = lay.cell_at(1, 4), lay.cell_at(1, 5)
    w = World(lay, [a, b])
    o1, _ = w.add_order(lay.cell_at(2, 4), 0, 0.0)  # below robot 0
    w.add_order(b, 0, 0.0)  # under robot 1
    moves = np.array([Action.DOWN, Action.STAY])
    got = puppet_assignment(w.view, moves)
    assert got.tolist() == [o1, o1 + 1]
    # Robot 1 leaves its order's cell for an empty one: no order for it.
    got = puppet_assignment(w.view, np.array([Action.DOWN, Action.LEFT]))
    assert got.tolist()[1] == -1
    x = encode_obs(w.view, "flat")
    n = lay.n_cells
    assert x[a] == 1 and x[n + b] == 1 and x.sum() == 4
    g = encode_obs(w.view, "grid")
    assert g.shape == (7, 6, 10) and g[0, 1, 4] == 1 and g[4, 2, 4] == 1 and g[5, 0, 4] == 1


def test_compiled_flat_obs_equals_the_numpy_encoding() -> None:
    """The compiled flat encoder writes what the numpy code writes, step after step
    (robots loaded and empty, orders waiting and taken), also into a reused buffer."""
    env = DispatchEnv(load_scenario("seed-replica"), "m1", episode_steps=400)
    env.reset(seed=3)
    rng = np.random.default_rng(3)
    buf = np.full(env.observation_space.shape, 7.0, dtype=np.float32)
    loaded = waiting = 0
    for _ in range(400):
        env.step(rng.integers(0, len(Action), env.n_robots))
        view = env.world.view
        want = encode_obs(view, "flat", compiled=False)
        assert np.array_equal(encode_obs(view, "flat"), want)
        assert np.array_equal(encode_obs(view, "flat", out=buf), want)
        loaded += int(np.any(view.robot_load != -1))
        waiting += int(np.any(view.cell_order != -1))
    assert loaded > 0 and waiting > 0  # both parts of the vector were exercised


# --------------------------------------------------------------- networks
def test_split_and_joint_network_shapes() -> None:
    x = torch.zeros(3, 155)
    split = BranchingQNetwork((155,), [5, 5], (32,))
    q = split(x)
    assert q.shape == (3, 10)
    assert [h.shape for h in split.split(q)] == [(3, 5), (3, 5)]
    joint = BranchingQNetwork((155,), [25], (32,))
    assert joint(x).shape == (3, 25)
    cnn = BranchingQNetwork((7, 6, 10), [5, 5], (32,), body="cnn")
    assert cnn(torch.zeros(2, 7, 6, 10)).shape == (2, 10)


def test_numpy_inference_matches_torch() -> None:
    cfg = DQNConfig(hidden=(32, 16), buffer_size=10, double=True)
    agent = SuperAgent((20,), [5, 5], cfg, obs_schema={"n_robots": 2})
    weights = agent.numpy_policy()
    rng = np.random.default_rng(1)
    for _ in range(200):
        x = rng.random(20).astype(np.float32)
        assert agent.greedy(x).tolist() == agent.greedy_numpy(x, weights).tolist()


def test_double_dqn_target_uses_the_online_argmax_per_head() -> None:
    online = [torch.tensor([[0.0, 5.0, 1.0], [3.0, 0.0, 0.0]]), torch.tensor([[1.0, 0.0]] * 2)]
    target = [torch.tensor([[9.0, 2.0, 7.0], [1.0, 8.0, 8.0]]), torch.tensor([[4.0, 6.0]] * 2)]
    y = double_dqn_targets(
        online, target, torch.tensor([1.0, -1.0]), torch.tensor([False, True]), 0.5
    )
    # Head 0: online picks 1 and 0 -> target values 2 and (terminated) 0.
    # Head 1: online picks 0 -> target value 4 (not max 6).
    assert torch.allclose(y, torch.tensor([[1 + 0.5 * 2, 1 + 0.5 * 4], [-1.0, -1.0]]))


def test_agent_td_targets_match_the_formula() -> None:
    cfg = DQNConfig(hidden=(16,), buffer_size=100, double=True)
    agent = SuperAgent((4,), [3, 3], cfg, obs_schema={"n_robots": 2})
    with torch.no_grad():
        for p in agent.target.parameters():
            p.add_(torch.randn_like(p))  # make target differ from online
    rng = np.random.default_rng(0)
    for _ in range(80):
        agent.buffer.add(rng.random(4), rng.integers(3, size=2), 1.0, rng.random(4), False, False)
    batch = agent.buffer.sample(8)
    nxt = torch.as_tensor(batch.next_obs)
    qo = agent.online.split(agent.online(nxt))
    qt = agent.target.split(agent.target(nxt))
    want = torch.stack(
        [
            1.0 + 0.99 * t.gather(1, o.argmax(1, keepdim=True)).squeeze(1)
            for o, t in zip(qo, qt, strict=True)
        ],
        dim=1,
    )
    assert torch.allclose(agent.td_targets(batch), want)


# --------------------------------------------------------------- training
def _short(tmp: Path, name: str, steps: int = 800) -> TrainSettings:
    return TrainSettings(
        str(tiny_file(tmp)),
        "m1",
        steps=steps,
        out=tmp / name,
        seed=3,
        episode_steps=100,
        eval_days=0,
        checkpoint_every=400,
        overrides={**FAST, "learning_starts": 200},
    )


@pytest.mark.slow
@pytest.mark.parametrize(("method", "obs"), [("m4", "flat"), ("m3", "grid"), ("m5", "flat")])
def test_joint_cnn_and_pickup_variants_train(tmp_path: Path, method: str, obs: str) -> None:
    s = _short(tmp_path, method, steps=300)
    s.method, s.obs, s.eval_days, s.eval_horizon = method, obs, 1, 50
    s.scenario = str(tiny_file(tmp_path, robots=2))
    s.overrides = {**FAST, "learning_starts": 100, "hidden": (16,)}
    result = train_superagent(s)
    agent = SuperAgent.load(result.out / "model.pt")
    assert agent.heads == ([25] if method == "m4" else [5, 5])
    assert agent.body == ("cnn" if obs == "grid" else "mlp")
    assert result.evals and (result.out / "report.md").is_file()


@pytest.mark.slow
def test_short_training_is_deterministic(tmp_path: Path) -> None:
    a = train_superagent(_short(tmp_path, "a"))
    b = train_superagent(_short(tmp_path, "b"))
    assert [e["return"] for e in a.episodes] == [e["return"] for e in b.episodes]
    assert [e["td_loss"] for e in a.episodes] == [e["td_loss"] for e in b.episodes]
    sa, sb = SuperAgent.load(a.out / "model.pt"), SuperAgent.load(b.out / "model.pt")
    for k, v in sa.online.state_dict().items():
        assert torch.equal(v, sb.online.state_dict()[k])


@pytest.mark.slow
def test_tiny_floor_is_learned(tiny_trained) -> None:
    tmp, result = tiny_trained
    env = DispatchEnv(load_scenario(tmp / "tiny.yaml"), "m1", episode_steps=200)
    random_orders = []
    for k in (1, 2):
        env.reset(options={"day": k})
        env.action_space.seed(k)
        done = False
        while not done:
            _, _, term, trunc, info = env.step(env.action_space.sample())
            done = term or trunc
        random_orders.append(info["orders"])
    greedy = result.evals[-1]["eval_orders"]  # the engine, days 1-2, 200 steps each
    assert np.mean(random_orders) < 16
    assert greedy >= 18, (greedy, random_orders)


@pytest.mark.slow
def test_trained_model_runs_in_the_engine(tiny_trained) -> None:
    tmp, result = tiny_trained
    model = result.out / "model.pt"
    scn = load_scenario(tmp / "tiny.yaml", horizon=300, days=1)
    _, n = resolve_policies(scn, f"ddqn-m1:model={model}")
    assert n.name == "superagent"  # the dispatcher names its navigator
    run = simulate(scn, f"ddqn-m1:model={model}")
    assert run.complete and run.days[0].fulfilled.sum() >= 10


@pytest.mark.slow
def test_cli_train_writes_and_resumes(tmp_path: Path) -> None:
    from whsim.cli import main

    scn = tiny_file(tmp_path)
    out = tmp_path / "cli"
    args = ["--quiet", "train", str(scn), "--method", "m2", "--episode-steps", "100"]
    args += ["--out", str(out), "--eval-horizon", "100", "--checkpoint-every", "200"]
    main([*args, "--steps", "400", "--eval-every", "200"])
    for name in ("model.pt", "checkpoint.pt", "log.csv", "report.md", "learning_curve.png"):
        assert (out / name).is_file(), name
    assert SuperAgent.load(out / "checkpoint.pt").num_steps == 400
    with pytest.raises(SystemExit) as exc:  # a model is there: --resume or --force
        main([*args, "--steps", "600"])
    assert exc.value.code == 2
    main([*args, "--steps", "600", "--resume"])
    assert SuperAgent.load(out / "checkpoint.pt").num_steps == 600
    log = (out / "log.csv").read_text().splitlines()
    steps = [int(r.split(",")[1]) for r in log[1:] if r.startswith("episode")]
    assert steps == [100, 200, 300, 400, 500, 600]
    assert SuperAgent.load(out / "model.pt").method == "m2"
    report = (out / "report.md").read_text()
    assert "asnas-swap orders" in report and "learning_curve.png" in report


@pytest.mark.slow
def test_interrupt_leaves_a_usable_checkpoint(tmp_path: Path) -> None:
    def stop(t, total, sps, ret):
        if t == 500:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train_superagent(_short(tmp_path, "int", steps=2_000), stop)
    agent = SuperAgent.load(tmp_path / "int" / "checkpoint.pt")
    assert agent.num_steps == 500
    s = _short(tmp_path, "int", steps=700)
    s.resume = True
    assert train_superagent(s).steps == 700


def test_bad_model_files(tmp_path: Path) -> None:
    with pytest.raises(WhsimError, match="needs a trained model"):
        make_dispatcher("ddqn-m1")
    with pytest.raises(ModelFileError, match="not found"):
        make_dispatcher(f"ddqn-m1:model={tmp_path / 'none.pt'}")
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a model")
    with pytest.raises(ModelFileError, match=str(junk)):
        SuperAgent.load(junk)
    foreign = tmp_path / "foreign.pt"
    torch.save({"format": "whsim.dqn", "version": 1}, foreign)
    with pytest.raises(ModelFileError, match="format"):
        make_dispatcher(f"ddqn-m3:model={foreign}")
    old = tmp_path / "old.pt"
    agent = SuperAgent((4,), [5], None, method="m4")
    data = agent.state()
    data["version"] = 99
    torch.save(data, old)
    with pytest.raises(ModelFileError, match="version"):
        SuperAgent.load(old)
    data["version"] = 1
    data["heads"] = [7]
    torch.save(data, old)
    with pytest.raises(ModelFileError, match="incompatible"):
        SuperAgent.load(old)


@pytest.mark.slow
def test_loaded_behaviour_table(tiny_trained) -> None:
    from whsim.training import loaded_behaviour

    tmp, result = tiny_trained
    agent = SuperAgent.load(result.out / "model.pt")
    scn = load_scenario(tmp / "tiny.yaml")
    table = loaded_behaviour(agent, scn, day=1, horizon=200)
    assert list(table["robot"]) == [1]
    share = float(table["share_of_ticks_loaded"].iloc[0])
    assert 0.0 <= share <= 1.0
    run = simulate(
        load_scenario(tmp / "tiny.yaml", horizon=200, days=1),
        f"ddqn-m1:model={result.out / 'model.pt'}",
    )
    # The same greedy day in the engine: the deliveries agree.
    assert int(table["delivered"].sum()) == int(run.days[0].fulfilled.sum())
    # Training wrote its table from the final evaluation's day 1: the same figures.
    written = pd.read_csv(result.out / "behaviour.csv")
    assert list(written.columns) == list(table.columns)
    np.testing.assert_allclose(written.to_numpy(float), table.to_numpy(float), rtol=1e-12)
    assert "Where loaded robots are" in (result.out / "report.md").read_text()


def test_greedy_in_numpy_follows_the_trained_weights() -> None:
    """The numpy greedy path reads live weight views: after gradient steps and a
    target copy it still equals the torch network's argmax, and a pickled copy
    keeps its own weights."""
    import pickle

    from policies.learning.dqn import DQNConfig as Config

    config = Config(hidden=(32, 32), batch_size=8, learning_starts=8, train_freq=1, seed=3)
    agent = SuperAgent((12,), [5, 5], config)
    rng = np.random.default_rng(0)
    observations = rng.random((20, 12), dtype=np.float32)
    frozen = pickle.loads(pickle.dumps(agent))
    before = [frozen.greedy(o).tolist() for o in observations]
    for i in range(200):
        o, n = rng.random(12, dtype=np.float32), rng.random(12, dtype=np.float32)
        agent.observe(o, rng.integers(5, size=2), float(rng.normal()), n, False, i % 50 == 49)
    assert agent.num_updates > 100
    for o in observations:
        torch_argmax = [int(np.argmax(q)) for q in agent.q_values(o)]
        assert agent.greedy(o).tolist() == torch_argmax
    assert [frozen.greedy(o).tolist() for o in observations] == before
    assert [agent.greedy(o).tolist() for o in observations] != before


def test_eval_every_without_eval_days_trains_without_evaluating(tmp_path: Path) -> None:
    # `whsim train --eval-every N --eval-days 0` crashed at step N (a mean over no days).
    s = _short(tmp_path, "noeval", steps=300)
    s.eval_every = 100
    s.overrides = {**FAST, "learning_starts": 100, "hidden": (16,)}
    result = train_superagent(s)
    assert result.evals == []
    assert "eval" not in (result.out / "log.csv").read_text().split("\n", 1)[1]
    assert (result.out / "report.md").is_file()
