"""``hospital-dqn``: DQN, Double DQN and Dueling DQN on seed 003's 10 x 10 hospital floor.

Seed 003 (*Autonomous Navigation Using Deep Reinforcement Learning in Robots*),
sections III.E (Reward Design), IV.B and V.B (a 10 x 10 hospital grid, fixed
start, constant goal, static beds and carts), V.E (replay 20k, batch 64),
V.F (soft target updates, 800 episodes, "95% average success"), V.G (greedy
test over 20 runs, rolling success > 85% by episode ~80, collisions zero by
episode ~200) and VI (Figure 6.1 and the test-performance table: 20/20,
~16-18 steps, min ~14, reward ~115-120). Each variant (DQN, Double, Dueling,
Double + Dueling) trains for the same episode budget from the same seed.

The seed gives no layout, learning rate, discount, epsilon schedule, network
widths or step limit; ours are in the config and the report. Epsilon decays
linearly per env step (the toolkit's schedule) over ``eps_decay_steps``;
the observation is GridNav's four 10 x 10 planes (obstacles, robot, goal,
humans), i.e. the robot position, obstacles and goal as the seed describes.

Tuning (documented, not hidden): the first full run used the MSE loss (seed
003 III.B's squared Bellman error); after epsilon reached its floor, success
collapsed for ~50-100 episodes before recovering, so the default is the Huber
loss (squared below |TD error| 1, linear above). ``--loss mse`` reruns it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from whsim.experiments.base import Experiment, ExperimentReport, Progress, Section, figure_png
from whsim.experiments.navlab import option, rolling

__all__ = [
    "EXPERIMENT",
    "GOAL",
    "HOSPITAL_GRID",
    "START",
    "VARIANTS",
    "HospitalDQNConfig",
    "make_env",
    "run",
]

HOSPITAL_GRID = """\
E...#.....
.##.#.##..
.##...##.#
......#...
##.##.#.##
.......#..
.#.##.....
.#.##.###.
.....#....
.##..#.##.
"""
"""Our 10 x 10 hospital floor for seed 003: ``#`` beds, carts and fixtures
(two-cell beds along the wards, single carts in the hallways), ``.`` free
floor, ``E`` the entrance where the robot starts. 65 free cells."""

START = (0, 0)
"""Fixed start cell (row, col): the entrance, top-left."""
GOAL = (5, 9)
"""Fixed goal cell (row, col): the target room on the right wall. BFS shortest
path from :data:`START`: 16 moves (Manhattan distance 14: the beds force a
detour)."""

SHORTEST_RANGE = (14, 18)
"""Seed 003's optimal path length is about 14-18 steps; our start/goal lie in it."""

VARIANTS: dict[str, tuple[bool, bool]] = {
    "dqn": (False, False),
    "double": (True, False),
    "dueling": (False, True),
    "double+dueling": (True, True),
}
"""Variant name -> (double, dueling) flags of :class:`~policies.learning.dqn.DQNConfig`."""

_LABELS = {
    "dqn": "DQN",
    "double": "Double DQN",
    "dueling": "Dueling DQN",
    "double+dueling": "Double + Dueling DQN",
}


@dataclass(frozen=True)
class HospitalDQNConfig:
    """Config of ``hospital-dqn`` (seed 003's settings where it gives them)."""

    variants: tuple[str, ...] = option(
        ("dqn", "double", "dueling", "double+dueling"),
        "Variants to train: dqn, double, dueling, double+dueling.",
    )
    episodes: int = option(800, "Training episodes per variant (seed 003: 800).")
    max_steps: int = option(100, "Step limit of an episode (not given by the seed).")
    hidden: tuple[int, ...] = option((128, 128), "Hidden-layer widths of the Q network.")
    lr: float = option(1e-3, "Adam learning rate (not given by the seed).")
    gamma: float = option(0.99, "Discount factor (not given by the seed).")
    batch_size: int = option(64, "Minibatch size (seed 003: 64).")
    buffer_size: int = option(20_000, "Replay capacity (seed 003: 20k).")
    learning_starts: int = option(500, "Env steps stored before the first gradient step.")
    tau: float = option(0.01, "Soft target-update rate per env step (seed 003: soft updates).")
    loss: str = option(
        "huber",
        "TD loss: huber (squared Bellman error below |TD| 1, linear above) or mse "
        "(seed 003 III.B's squared Bellman error).",
    )
    eps_start: float = option(1.0, "Epsilon at the first step.")
    eps_end: float = option(0.01, "Epsilon after the decay.")
    eps_decay_steps: int = option(3_000, "Env steps of the linear epsilon decay.")
    max_env_steps: int = option(
        200_000, "Safety cap on env steps per variant (the episode budget ends training first)."
    )
    eval_runs: int = option(20, "Greedy test episodes after training (seed 003: 20).")
    window: int = option(30, "Rolling window (episodes) of the success and collision curves.")
    target_success: float = option(0.85, "Rolling success threshold (seed 003: 85%).")
    seed: int = option(0, "Seed of every variant's agent and env (same for all variants).")


def make_env(max_steps: int = 100) -> Any:
    """GridNav on :data:`HOSPITAL_GRID`, grid observation, seed 003's reward."""
    from whsim.envs.gridnav import GridNavEnv

    return GridNavEnv(
        HOSPITAL_GRID,
        obs="grid",
        reward="hospital",
        start=START,
        goal=GOAL,
        max_steps=max_steps,
    )


def _counting_env(max_steps: int) -> Any:
    """:func:`make_env` wrapped to record collisions per finished episode."""
    import gymnasium as gym

    class CollisionCounter(gym.Wrapper):
        def __init__(self, env: Any) -> None:
            super().__init__(env)
            self.current = 0
            self.per_episode: list[int] = []

        def reset(self, **kwargs: Any) -> Any:
            self.current = 0
            return self.env.reset(**kwargs)

        def step(self, action: int) -> Any:
            obs, reward, terminated, truncated, info = self.env.step(action)
            self.current += int(bool(info.get("collision")))
            if terminated or truncated:
                self.per_episode.append(self.current)
            return obs, reward, terminated, truncated, info

    return CollisionCounter(make_env(max_steps))


def _first_at_or_above(curve: np.ndarray, level: float) -> int | None:
    """First 1-based episode where ``curve`` exceeds ``level``; None if never."""
    hit = np.flatnonzero(np.asarray(curve) > level)
    return int(hit[0]) + 1 if len(hit) else None


def _stays_above_from(curve: np.ndarray, level: float) -> int | None:
    """First 1-based episode from which ``curve`` stays above ``level`` to the end."""
    below = np.flatnonzero(np.asarray(curve) <= level)
    if len(below) == 0:
        return 1 if len(curve) else None
    return int(below[-1]) + 2 if below[-1] + 1 < len(curve) else None


def _first_full(frame: pd.DataFrame, cfg: HospitalDQNConfig) -> int | None:
    """First episode whose full-window rolling success exceeds the target."""
    full = frame["rolling_success"].to_numpy()[cfg.window - 1 :]
    first = _first_at_or_above(full, cfg.target_success)
    return None if first is None else first + cfg.window - 1


def _sustained(frame: pd.DataFrame, cfg: HospitalDQNConfig) -> int | None:
    """First episode from which the full-window rolling success stays above the target."""
    full = frame["rolling_success"].to_numpy()[cfg.window - 1 :]
    first = _stays_above_from(full, cfg.target_success)
    return None if first is None else first + cfg.window - 1


def _zero_from(collisions: np.ndarray, window: int) -> int | None:
    """First 1-based episode at which the trailing ``window`` average of collisions is 0
    (``window`` collision-free episodes in a row, the episode itself included)."""
    c = np.asarray(collisions, dtype=float)
    if len(c) < window:
        return None
    ma = np.convolve(c, np.ones(window), "valid")
    hit = np.flatnonzero(ma == 0)
    return int(hit[0]) + window if len(hit) else None


def _greedy_tests(agent: Any, max_steps: int, runs: int, seed: int) -> pd.DataFrame:
    """``runs`` greedy episodes from the fixed start: steps, return, success, collisions."""
    from policies.learning.dqn import flatten_obs

    env = make_env(max_steps)
    rows = []
    for k in range(runs):
        raw, _ = env.reset(seed=seed + k)
        total, steps, hits, done, info = 0.0, 0, 0, False, {}
        while not done:
            raw, reward, terminated, truncated, info = env.step(
                agent.greedy(flatten_obs(env.observation_space, raw))
            )
            total += float(reward)
            steps += 1
            hits += int(bool(info["collision"]))
            done = terminated or truncated
        rows.append(
            {"run": k, "steps": steps, "return": total, "success": bool(info["is_success"])}
            | {"collisions": hits}
        )
    return pd.DataFrame(rows)


def _train_variant(cfg: HospitalDQNConfig, name: str, progress: Progress, done0: int, total: int):
    from policies.learning.dqn import DQNAgent, DQNConfig

    double, dueling = VARIANTS[name]
    dqn_cfg = DQNConfig(
        hidden=cfg.hidden,
        lr=cfg.lr,
        gamma=cfg.gamma,
        batch_size=cfg.batch_size,
        buffer_size=cfg.buffer_size,
        learning_starts=cfg.learning_starts,
        train_freq=1,
        gradient_steps=1,
        tau=cfg.tau,
        double=double,
        dueling=dueling,
        loss=cfg.loss,
        max_grad_norm=10.0,
        eps_start=cfg.eps_start,
        eps_end=cfg.eps_end,
        eps_fraction=min(1.0, cfg.eps_decay_steps / cfg.max_env_steps),
        seed=cfg.seed,
    )
    env = _counting_env(cfg.max_steps)
    agent = DQNAgent(int(np.prod(env.observation_space.shape)), int(env.action_space.n), dqn_cfg)
    every = max(1, cfg.episodes // 20)

    def callback(_agent: Any, record: dict[str, Any]) -> bool:
        n = record["episode"] + 1
        if n % every == 0:
            progress(done0 + n, total, f"{_LABELS[name]}: episode {n}/{cfg.episodes}")
        return n < cfg.episodes

    t0 = time.perf_counter()
    records = agent.train(env, cfg.max_env_steps, callback=callback)
    seconds = time.perf_counter() - t0
    frame = pd.DataFrame(
        {
            "variant": name,
            "episode": np.arange(1, len(records) + 1),
            "return": [r["return"] for r in records],
            "length": [r["length"] for r in records],
            "success": [bool(r["success"]) for r in records],
            "collisions": env.per_episode[: len(records)],
            "epsilon": [r["epsilon"] for r in records],
        }
    )
    frame["rolling_success"] = rolling(frame["success"].to_numpy(float), cfg.window)
    frame["collisions_ma"] = rolling(frame["collisions"].to_numpy(float), cfg.window)
    return agent, frame, seconds, int(frame["length"].sum())


def run(config: HospitalDQNConfig, progress: Progress) -> ExperimentReport:
    """Run the experiment (see the module docstring)."""
    import torch

    t_start = time.perf_counter()
    cfg = config
    unknown = [v for v in cfg.variants if v not in VARIANTS]
    if unknown or not cfg.variants:
        raise ValueError(f"variants must be among {list(VARIANTS)}, got {list(cfg.variants)}")
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # single-threaded torch: identical curves for identical seeds
    try:
        env0 = make_env(cfg.max_steps)
        env0.reset(seed=0)
        shortest = int(env0.shortest_path)
        manhattan = abs(GOAL[0] - START[0]) + abs(GOAL[1] - START[1])
        total = cfg.episodes * len(cfg.variants)
        results = {}
        for i, name in enumerate(cfg.variants):
            agent, frame, seconds, steps = _train_variant(
                cfg, name, progress, i * cfg.episodes, total
            )
            tests = _greedy_tests(agent, cfg.max_steps, cfg.eval_runs, seed=10_000 + cfg.seed)
            results[name] = (frame, seconds, steps, tests)
    finally:
        torch.set_num_threads(threads)

    rows = []
    for name, (frame, seconds, steps, tests) in results.items():
        succ = frame["success"].to_numpy(float)
        ok = tests[tests["success"]]
        rows.append(
            {
                "variant": _LABELS[name],
                "episodes": len(frame),
                "first_rolling_success_gt_target": _first_full(frame, cfg),
                "rolling_success_stays_above_from": _sustained(frame, cfg),
                "avg_success_all": float(succ.mean()),
                "collisions_per_episode": float(frame["collisions"].mean()),
                "collisions_last_100": float(frame["collisions"].tail(100).mean()),
                "collision_free_window_from": _zero_from(frame["collisions"], cfg.window),
                "test_successes": f"{int(tests['success'].sum())}/{len(tests)}",
                "test_steps_mean": float(ok["steps"].mean()) if len(ok) else float("nan"),
                "test_steps_min": int(ok["steps"].min()) if len(ok) else None,
                "test_steps_max": int(ok["steps"].max()) if len(ok) else None,
                "test_reward_mean": float(tests["return"].mean()),
                "shortest_path": shortest,
                "test_excess_steps": float(ok["steps"].mean()) - shortest
                if len(ok)
                else float("nan"),
                "env_steps": steps,
                "wall_s": seconds,
                "steps_per_s": steps / max(seconds, 1e-9),
            }
        )
    perf = pd.DataFrame(rows)
    seed_vs = _seed_vs_measured(perf, shortest, cfg)
    curves = pd.concat([r[0] for r in results.values()], ignore_index=True)
    tests_all = pd.concat(
        [r[3].assign(variant=name) for name, r in results.items()], ignore_index=True
    )[["variant", "run", "steps", "return", "success", "collisions"]]

    best = perf.loc[perf["avg_success_all"].idxmax()]
    summary = (
        f"On our 10 x 10 hospital floor (start {START}, goal {GOAL}, BFS shortest path "
        f"{shortest} moves), {len(perf)} DQN variant(s) trained for {cfg.episodes} episodes "
        "each. "
        + " ".join(
            f"{r['variant']}: rolling-{cfg.window} success > {cfg.target_success:.0%} first at "
            f"episode {_text(r['first_rolling_success_gt_target'])}, average success "
            f"{r['avg_success_all']:.1%}, greedy test {r['test_successes']} in "
            f"{r['test_steps_mean']:.1f} steps (reward {r['test_reward_mean']:.1f})."
            for r in rows
        )
        + f" Best average success: {best['variant']} ({best['avg_success_all']:.1%}; "
        "seed 003: 95%). One training seed per variant: small differences between the "
        "variants are not evidence that one is better."
    )
    sections = [
        Section(
            "Setup",
            "Floor (ours; the seed shows none): '#' beds, carts and fixtures, '.' free, "
            f"'E' the entrance = start {START}; goal {GOAL}; BFS shortest path {shortest} "
            f"moves (Manhattan {manhattan}), inside seed 003's optimal ~14-18.\n\n"
            + "\n".join("    " + line for line in HOSPITAL_GRID.splitlines())
            + "\n\n"
            "Reward (seed 003 III.E, GridNav preset 'hospital'): -1 per step, -2 for a "
            "refused move (wall, obstacle, boundary; no move), +2 closer / -0.5 farther "
            "(Manhattan), +0.3 per new cell (first 60), +100 at the goal. Observation: "
            "obstacle, robot, goal and human planes (400 floats). Actions: up, down, left, "
            "right.\n\n"
            f"Agent (policies.learning.dqn): MLP {list(cfg.hidden)} ReLU, Adam lr {cfg.lr}, "
            f"gamma {cfg.gamma}, {cfg.loss} loss, gradient-norm clip 10, replay "
            f"{cfg.buffer_size}, batch {cfg.batch_size}, learning starts after "
            f"{cfg.learning_starts} steps, one gradient step per env step, soft target "
            f"update tau {cfg.tau} per step; epsilon {cfg.eps_start} -> {cfg.eps_end} "
            f"linearly over {cfg.eps_decay_steps} env steps; step limit {cfg.max_steps}; "
            f"seed {cfg.seed} for every variant. Greedy test: {cfg.eval_runs} episodes "
            "from the fixed start (the floor and the greedy policy are deterministic, so "
            "the test runs of one agent are identical).",
        ),
        Section(
            "Seed 003 against this run",
            tables=[("seed_vs_measured", seed_vs, "Seed 003's figures and ours")],
        ),
        Section(
            "Training and test performance",
            f"'first rolling success > target': first episode whose rolling-{cfg.window} "
            f"success rate exceeds {cfg.target_success:.0%} (full windows; early episodes "
            "count too: with epsilon near 1 a random walk also reaches the goal within the "
            "step limit); "
            "'stays above from': the first episode from which it stays above the target to "
            "the end (full windows only). 'collision free window from': "
            f"the episode ending the first run of {cfg.window} collision-free episodes (the "
            f"{cfg.window}-episode moving average of collisions reaches 0). Test columns: "
            "greedy policy after training; excess steps = test steps - BFS shortest path. "
            "Wall time and steps/s are per variant, training only (this machine).",
            tables=[
                ("performance", perf, "Per-variant training and greedy-test figures"),
                ("greedy_tests", tests_all, "Every greedy test episode"),
            ],
            figures=[
                (f"curves_{_stem(name)}", _fig61(r[0], _LABELS[name], cfg), _fig_caption(name))
                for name, r in results.items()
            ]
            + [("rolling_success", _compare_fig(results, cfg), "Rolling success, all variants")],
        ),
        Section(
            "Curves",
            tables=[("curves", curves, "Per-episode training record of every variant")],
        ),
    ]
    return ExperimentReport(
        name="hospital-dqn",
        title="DQN, Double DQN and Dueling DQN on a hospital floor (seed 003)",
        seeds_doc=(
            "seed 003 (Autonomous Navigation Using Deep RL in Robots), sections III.E, IV.B, "
            "V.B, V.E-V.G, VI (Figure 6.1, test-performance table)"
        ),
        config=cfg,
        seeds={
            "agent": cfg.seed,
            "env_first_reset": cfg.seed,
            "greedy_test_resets": f"{10_000 + cfg.seed} + k",
            "note": "every variant uses the same seed; torch single-threaded",
        },
        summary=summary,
        sections=sections,
        wall_seconds=time.perf_counter() - t_start,
    )


def _text(value: Any, none: str = "never") -> str:
    if value is None or (isinstance(value, float) and np.isnan(value)):
        return none
    return str(int(value))


def _stem(name: str) -> str:
    return name.replace("+", "_")


def _fig_caption(name: str) -> str:
    return (
        f"{_LABELS[name]}: reward per episode, rolling success vs the 85% target, "
        "collisions per episode (seed 003 Figure 6.1)"
    )


def _seed_vs_measured(perf: pd.DataFrame, shortest: int, cfg: HospitalDQNConfig) -> pd.DataFrame:
    def each(fmt: Any) -> str:
        return "; ".join(f"{r['variant']}: {fmt(r)}" for _, r in perf.iterrows())

    return pd.DataFrame(
        [
            {
                "figure": "optimal path",
                "seed 003": "~14-18 steps",
                "measured": f"BFS shortest path {shortest} moves (our floor)",
            },
            {
                "figure": f"rolling-{cfg.window} success > {cfg.target_success:.0%}",
                "seed 003": "by ~episode 80",
                "measured": each(
                    lambda r: (
                        f"first at episode {_text(r['first_rolling_success_gt_target'])}, "
                        f"stays above from episode {_text(r['rolling_success_stays_above_from'])}"
                    )
                ),
            },
            {
                "figure": f"average success over {cfg.episodes} episodes",
                "seed 003": "95% (800 episodes)",
                "measured": each(lambda r: f"{r['avg_success_all']:.1%}"),
            },
            {
                "figure": "collisions per episode",
                "seed 003": "zero by ~episode 200",
                "measured": each(
                    lambda r: (
                        f"0 over {cfg.window} episodes from episode "
                        f"{_text(r['collision_free_window_from'])}, "
                        f"{r['collisions_last_100']:.2f}/episode over the last 100"
                    )
                ),
            },
            {
                "figure": "greedy test successes",
                "seed 003": "20/20 (100%)",
                "measured": each(lambda r: r["test_successes"]),
            },
            {
                "figure": "greedy test steps (mean, min, max)",
                "seed 003": "~16-18, min ~14, max ~20",
                "measured": each(
                    lambda r: (
                        f"{r['test_steps_mean']:.1f}, {_text(r['test_steps_min'], 'n/a')}, "
                        f"{_text(r['test_steps_max'], 'n/a')} (shortest {shortest})"
                    )
                ),
            },
            {
                "figure": "greedy test reward",
                "seed 003": "~115-120",
                "measured": each(lambda r: f"{r['test_reward_mean']:.1f}"),
            },
        ]
    )


def _fig61(frame: pd.DataFrame, label: str, cfg: HospitalDQNConfig) -> bytes:
    """Seed 003 Figure 6.1 for one variant: reward, rolling success, collisions."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = frame["episode"].to_numpy()
    fig, axes = plt.subplots(1, 3, figsize=(14, 3.6))
    ax = axes[0]
    ax.plot(x, frame["return"], lw=0.6, alpha=0.5, label="reward per episode")
    ax.plot(
        x,
        rolling(frame["return"].to_numpy(float), cfg.window),
        lw=1.5,
        label=f"{cfg.window}-episode mean",
    )
    ax.set_xlabel("episode")
    ax.set_ylabel("reward")
    ax.set_title("Reward per episode")
    ax.legend(fontsize=8)
    ax = axes[1]
    ax.plot(x, frame["rolling_success"], color="green", lw=1.5, label=f"rolling-{cfg.window}")
    ax.axhline(cfg.target_success, color="red", ls="--", lw=1, label=f"{cfg.target_success:.0%}")
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel("episode")
    ax.set_ylabel("success rate")
    ax.set_title(f"Rolling {cfg.window}-episode success")
    ax.legend(fontsize=8)
    ax = axes[2]
    ax.plot(x, frame["collisions"], lw=0.6, alpha=0.5, label="collisions")
    ax.plot(x, frame["collisions_ma"], lw=1.5, label=f"{cfg.window}-episode moving average")
    ax.set_xlabel("episode")
    ax.set_ylabel("collisions")
    ax.set_title("Collisions per episode")
    ax.legend(fontsize=8)
    for a in axes:
        a.grid(alpha=0.3)
    fig.suptitle(label, y=1.03)
    return figure_png(fig)


def _compare_fig(results: dict[str, Any], cfg: HospitalDQNConfig) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 4.0))
    for name, (frame, *_rest) in results.items():
        ax.plot(frame["episode"], frame["rolling_success"], lw=1.3, label=_LABELS[name])
    ax.axhline(cfg.target_success, color="red", ls="--", lw=1, label=f"{cfg.target_success:.0%}")
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel("episode")
    ax.set_ylabel(f"rolling-{cfg.window} success")
    ax.set_title("Rolling success of the variants (seed 003 Figure 6.1, centre)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return figure_png(fig)


EXPERIMENT = Experiment(
    name="hospital-dqn",
    summary="DQN / Double / Dueling on a 10x10 hospital floor: success, collisions (seed 003)",
    config_cls=HospitalDQNConfig,
    run=run,
    quick={"episodes": 60, "variants": ("dqn", "double+dueling"), "eval_runs": 5},
)
