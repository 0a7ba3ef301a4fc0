"""``arm-kuka``: REINFORCE vs DQN positioning the KUKA KR16 (seed 002, projects 3-4).

Seed 002, section 6: the KR16's joints A1-A5 move by {-1, 0, +1} degree (243
actions, Eq. 8), state = 5 joint angles + goal xyz + obstacle xyz (Eq. 7),
reward r3 (Eq. 6). Project 3 (section 6.1) has the fixed goal (1.05, 0.45,
0.75) and obstacle (1.05, -0.55, 0.75); project 4 (section 6.2) draws both from
W per episode. Algorithms with the seed's hyper-parameters:

- Episodic REINFORCE (section 4.1, Algorithm 1, Table 2): alpha 0.0005, 50
  epochs x 30 trajectories, gamma 0.3, policy network (11, 100, 300, 243);
  :class:`~policies.learning.reinforce.ReinforceAgent` (Adam, tanh layers,
  returns normalized per batch; the seed does not name its optimizer).
- DQN (section 4.2, Algorithm 2, Table 3): alpha 0.002, 250 epochs x 10
  trajectories, minibatch 200, gamma 0.3, same network;
  :class:`~policies.learning.dqn.DQNAgent` with its buffer replaced by
  :class:`~policies.learning.replay.TerminalReplayBuffer` (terminal
  transitions always sampled). Per Algorithm 2 each epoch fills the buffer
  with the epoch's trajectories (epsilon-greedy), trains, and clears it; the
  target network is the epoch's starting network ``Q_theta_ep``. Algorithm 2
  takes one minibatch step per epoch; ``dqn_grad_steps`` (default 20) takes
  several from the same buffer (a deviation, reported), epsilon decays linearly
  (the seed gives no schedule).

Reported: learning curves, pi(a|s0) over epochs (Fig. 8, REINFORCE), the 3-D
greedy trajectory (Figs. 9, 11, 12), training time next to the seed's Table 4
and a seed-vs-measured table. Optional: section 6.1.2's wall (``--wall``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from whsim.experiments.base import Experiment, ExperimentReport, Progress, Section
from whsim.experiments.navlab import option, rolling

__all__ = [
    "EXPERIMENT",
    "ArmKukaConfig",
    "converged",
    "greedy_rollout",
    "run",
    "train_dqn",
    "train_reinforce",
]

SEED_TABLE_4 = {
    (3, "reinforce"): "30 h",
    (3, "dqn"): "16 h",
    (4, "reinforce"): "no convergence",
    (4, "dqn"): "25 h",
}
"""Seed 002 Table 4, training time until convergence (MATLAB)."""


@dataclass(frozen=True)
class ArmKukaConfig:
    """Config of ``arm-kuka`` (seed 002 section 6, Tables 2-4)."""

    project: int = option(3, "Test project: 3 (fixed configuration) or 4 (generic).")
    algo: str = option("reinforce", "reinforce, dqn or both.")
    reward: str = option("r3", "Reward function r1, r2 or r3 (the seed uses r3 here).")
    wall: bool = option(False, "Add section 6.1.2's wall between the start and the goal.")
    reinforce_epochs: int = option(50, "REINFORCE epochs (Table 2: 50).")
    reinforce_trajectories: int = option(30, "REINFORCE trajectories per epoch (Table 2: 30).")
    reinforce_lr: float = option(0.0005, "REINFORCE learning rate alpha (Table 2).")
    dqn_epochs: int = option(250, "DQN epochs (Table 3: 250).")
    dqn_trajectories: int = option(10, "DQN trajectories per epoch (Table 3: 10).")
    dqn_lr: float = option(0.002, "DQN learning rate alpha (Table 3).")
    dqn_batch: int = option(200, "DQN minibatch size (Table 3: 200).")
    dqn_grad_steps: int = option(20, "DQN minibatch steps per epoch (Algorithm 2: 1; chosen).")
    dqn_eps_start: float = option(1.0, "DQN epsilon at epoch 1 (chosen).")
    dqn_eps_end: float = option(0.05, "DQN final epsilon (chosen).")
    dqn_eps_fraction: float = option(0.6, "Share of the epochs over which epsilon decays.")
    gamma: float = option(0.3, "Discount factor (Tables 2 and 3: 0.3).")
    hidden: tuple[int, ...] = option((100, 300), "Hidden layers (Tables 2-3: 100, 300).")
    max_steps: int = option(70, "T, actions per trajectory (Table 2: 70).")
    eval_every: int = option(5, "Greedy evaluation every this many epochs.")
    eval_configs: int = option(20, "Project 4: goal/obstacle draws per periodic evaluation.")
    final_eval: int = option(100, "Project 4: draws in the final greedy evaluation.")
    success_level: float = option(
        0.9, "Converged from the first evaluation after which greedy success stays >= this."
    )
    dist_epochs: tuple[int, ...] = option((1, 4, 8, 12), "Epochs whose pi(a|s0) is plotted.")
    seed: int = option(0, "Seed of the agents and the env draws.")


def greedy_rollout(env: Any, policy: Any, options: dict[str, Any] | None = None, seed: int = 0):
    """One greedy episode; returns ``(success, steps, effector path (k, 3), final info)``."""
    obs, info = env.reset(seed=seed, options=options)
    path = [info["effector"]]
    steps = 0
    while True:
        obs, _, term, trunc, info = env.step(policy(obs))
        steps += 1
        path.append(info["effector"])
        if term or trunc:
            return bool(info["is_success"]), steps, np.array(path), info


def _eval_set(project: int, n: int, seed: int) -> list[dict[str, Any] | None]:
    if project == 3:
        return [None]
    from whsim.envs.arm import ArmEnv

    env = ArmEnv(project=4)
    out = []
    for i in range(n):
        env.reset(seed=seed * 100_003 + i)
        out.append({"goal": env.goal.copy(), "obstacle": env.obstacle.copy()})
    return out


def _evaluate(env: Any, policy: Any, configs: list[dict[str, Any] | None]) -> float:
    return float(np.mean([greedy_rollout(env, policy, c)[0] for c in configs]))


def converged(evals: list[dict[str, Any]], level: float) -> tuple[int | None, float | None]:
    """First evaluation from which greedy success stays >= ``level`` to the end.

    Returns:
        ``(epoch, training seconds at that epoch)``, or ``(None, None)``.
    """
    start = None
    for i, e in enumerate(evals):
        if e["greedy_success"] < level:
            start = None
        elif start is None:
            start = i
    if start is None:
        return None, None
    return int(evals[start]["epoch"]), float(evals[start]["train_s"])


def _s0(cfg: ArmKukaConfig) -> np.ndarray:
    from whsim.envs.arm import ArmEnv

    return ArmEnv(project=3, reward=cfg.reward).reset(seed=0)[0]


def train_reinforce(cfg: ArmKukaConfig, progress: Progress | None = None) -> dict[str, Any]:
    """Seed 002 Algorithm 1 on the config's project; curves, pi(a|s0), timing."""
    import torch

    from policies.learning.reinforce import ReinforceAgent, ReinforceConfig
    from whsim.envs.arm import ArmEnv

    torch.set_num_threads(1)
    env = ArmEnv(project=cfg.project, reward=cfg.reward, wall=cfg.wall, max_steps=cfg.max_steps)
    eval_env = ArmEnv(project=cfg.project, reward=cfg.reward, wall=cfg.wall)
    agent = ReinforceAgent(
        11,
        243,
        ReinforceConfig(
            hidden_sizes=cfg.hidden,
            lr=cfg.reinforce_lr,
            gamma=cfg.gamma,
            trajectories_per_epoch=cfg.reinforce_trajectories,
            epochs=cfg.reinforce_epochs,
            baseline=None,
            normalize_returns=True,
            max_steps=cfg.max_steps,
            seed=cfg.seed,
        ),
    )
    s0 = _s0(cfg)
    configs = _eval_set(cfg.project, cfg.eval_configs, cfg.seed)
    dists = {1: agent.action_distribution(s0)}
    evals: list[dict[str, Any]] = []
    t0 = time.perf_counter()
    clock = {"eval": 0.0}

    def callback(row: dict[str, Any]) -> None:
        ep = int(row["epoch"])
        dists[ep + 1] = agent.action_distribution(s0)
        if ep % cfg.eval_every == 0 or ep == cfg.reinforce_epochs:
            te = time.perf_counter()
            rate = _evaluate(eval_env, agent.greedy, configs)
            clock["eval"] += time.perf_counter() - te
            train_s = time.perf_counter() - t0 - clock["eval"]
            evals.append({"epoch": ep, "greedy_success": rate, "train_s": train_s})
        if progress is not None:
            progress(ep, cfg.reinforce_epochs, f"REINFORCE epoch {ep}")

    history = agent.train(env, callback=callback)
    seconds = time.perf_counter() - t0 - clock["eval"]
    conv_epoch, conv_s = converged(evals, cfg.success_level)
    curve = pd.DataFrame(
        {
            "epoch": [h["epoch"] for h in history],
            "mean_return": [h["mean_return"] for h in history],
            "success_rate": [h["success_rate"] for h in history],
            "mean_length": [h["mean_length"] for h in history],
            "entropy": [h["entropy"] for h in history],
        }
    )
    return {
        "algo": "reinforce",
        "curve": curve,
        "evals": pd.DataFrame(evals),
        "dists": dists,
        "policy": agent.greedy,
        "seconds": seconds,
        "converged_epoch": conv_epoch,
        "converged_s": conv_s,
        "steps": int(sum(h["steps"] for h in history)),
        "agent": agent,
    }


def train_dqn(cfg: ArmKukaConfig, progress: Progress | None = None) -> dict[str, Any]:
    """Seed 002 Algorithm 2 (epoch buffer, terminals always sampled); curves and timing."""
    import torch

    from policies.learning.dqn import DQNAgent, DQNConfig
    from policies.learning.replay import TerminalReplayBuffer
    from whsim.envs.arm import ArmEnv

    torch.set_num_threads(1)
    env = ArmEnv(project=cfg.project, reward=cfg.reward, wall=cfg.wall, max_steps=cfg.max_steps)
    eval_env = ArmEnv(project=cfg.project, reward=cfg.reward, wall=cfg.wall)
    capacity = cfg.dqn_trajectories * cfg.max_steps
    agent = DQNAgent(
        11,
        243,
        DQNConfig(
            hidden=cfg.hidden,
            lr=cfg.dqn_lr,
            gamma=cfg.gamma,
            batch_size=cfg.dqn_batch,
            buffer_size=capacity,
            learning_starts=0,
            loss="mse",
            seed=cfg.seed,
        ),
    )
    replay_ss, env_ss = np.random.SeedSequence([cfg.seed, 2]).spawn(2)
    # DQNAgent builds a uniform or prioritized buffer; seed 002 needs its own rule.
    agent.buffer = TerminalReplayBuffer(capacity, 11, rng=np.random.default_rng(replay_ss))
    env_rng = np.random.default_rng(env_ss)
    env.action_space.seed(cfg.seed)
    configs = _eval_set(cfg.project, cfg.eval_configs, cfg.seed)
    decay = max(1, int(cfg.dqn_eps_fraction * cfg.dqn_epochs))
    rows, evals = [], []
    t0 = time.perf_counter()
    eval_s = 0.0
    steps_total = 0
    for ep in range(1, cfg.dqn_epochs + 1):
        eps = cfg.dqn_eps_start + (cfg.dqn_eps_end - cfg.dqn_eps_start) * min(1.0, (ep - 1) / decay)
        agent.update_target()  # the target of epoch ep is Q_theta_ep
        returns, succ, lengths = [], [], []
        for _ in range(cfg.dqn_trajectories):
            obs, _ = env.reset(seed=int(env_rng.integers(2**31)))
            total, n = 0.0, 0
            while True:
                a = agent.act(obs, eps)
                nxt, r, term, trunc, info = env.step(a)
                agent.buffer.add(obs, a, r, nxt, term, trunc)
                total += r
                n += 1
                obs = nxt
                if term or trunc:
                    break
            returns.append(total)
            succ.append(bool(info["is_success"]))
            lengths.append(n)
        steps_total += int(sum(lengths))
        losses = [
            agent.train_step(agent.buffer.sample(cfg.dqn_batch)) for _ in range(cfg.dqn_grad_steps)
        ]
        agent.buffer.clear()
        rows.append(
            {
                "epoch": ep,
                "mean_return": float(np.mean(returns)),
                "success_rate": float(np.mean(succ)),
                "mean_length": float(np.mean(lengths)),
                "epsilon": eps,
                "td_loss": float(np.mean(losses)) if losses else float("nan"),
            }
        )
        if ep % cfg.eval_every == 0 or ep == cfg.dqn_epochs:
            te = time.perf_counter()
            rate = _evaluate(eval_env, agent.greedy, configs)
            eval_s += time.perf_counter() - te
            train_s = time.perf_counter() - t0 - eval_s
            evals.append({"epoch": ep, "greedy_success": rate, "train_s": train_s})
        if progress is not None:
            progress(ep, cfg.dqn_epochs, f"DQN epoch {ep}")
    conv_epoch, conv_s = converged(evals, cfg.success_level)
    return {
        "algo": "dqn",
        "curve": pd.DataFrame(rows),
        "evals": pd.DataFrame(evals),
        "dists": {},
        "policy": agent.greedy,
        "seconds": time.perf_counter() - t0 - eval_s,
        "converged_epoch": conv_epoch,
        "converged_s": conv_s,
        "steps": steps_total,
        "agent": agent,
    }


def _trajectory_figure(env: Any, runs: list[tuple[str, np.ndarray, dict[str, Any]]]) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from whsim.envs.arm import OBSTACLE_RADIUS, TABLE_Z, WALL_HIGH, WALL_LOW
    from whsim.experiments.base import figure_png

    fig = plt.figure(figsize=(6.5 * len(runs), 5.5))
    for i, (label, path, final) in enumerate(runs):
        ax = fig.add_subplot(1, len(runs), i + 1, projection="3d")
        ax.plot(path[:, 0], path[:, 1], path[:, 2], "b.-", ms=2, lw=1, label="effector path")
        goal, obstacle = final["goal"], final["obstacle"]
        ax.scatter(*goal, color="green", s=80, marker="s", label="goal")
        u, v = np.mgrid[0 : 2 * np.pi : 16j, 0 : np.pi : 8j]
        ax.plot_wireframe(
            obstacle[0] + OBSTACLE_RADIUS * np.cos(u) * np.sin(v),
            obstacle[1] + OBSTACLE_RADIUS * np.sin(u) * np.sin(v),
            obstacle[2] + OBSTACLE_RADIUS * np.cos(v),
            color="red",
            lw=0.6,
        )
        ax.scatter(*obstacle, color="red", s=20, label="obstacle")
        pts = env.chain.points(env.chain_angles(final["theta_deg"]))
        ax.plot(pts[:, 0], pts[:, 1], pts[:, 2], "k-o", ms=3, lw=2.5, label="arm (final)")
        xx, yy = np.meshgrid([0.0, 1.6], [-1.0, 1.0])
        ax.plot_surface(xx, yy, np.full_like(xx, TABLE_Z), color="0.7", alpha=0.25)
        if final.get("wall"):
            x0, y0, _ = WALL_LOW
            x1, _, z1 = WALL_HIGH
            wx, wz = np.meshgrid([x0, x1], [TABLE_Z, z1])
            ax.plot_surface(wx, np.full_like(wx, y0), wz, color="orange", alpha=0.4)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_zlabel("z (m)")
        ax.set_xlim(0, 1.6)
        ax.set_ylim(-1.0, 1.0)
        ax.set_zlim(0, 1.6)
        ax.set_title(label, fontsize=9)
        ax.legend(fontsize=7, loc="upper left")
    return figure_png(fig)


def _dist_figure(dists: dict[int, np.ndarray], epochs: tuple[int, ...]) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from whsim.experiments.base import figure_png

    shown = [e for e in epochs if e in dists] or sorted(dists)[:1]
    last = max(dists)
    if last not in shown:
        shown.append(last)
    fig, axes = plt.subplots(len(shown), 1, figsize=(9, 1.6 * len(shown)), sharex=True)
    axes = np.atleast_1d(axes)
    for ax, e in zip(axes, shown, strict=True):
        ax.bar(np.arange(243), dists[e], width=1.0, color="tab:blue")
        ax.set_ylabel(f"epoch {e}", fontsize=8)
        ax.axhline(1 / 243, color="0.5", lw=0.7, ls="--")
    axes[-1].set_xlabel("action index (Eq. 8 order)")
    fig.suptitle("pi(a | s0) over training (seed 002 Fig. 8); dashed: uniform 1/243")
    return figure_png(fig)


def _curve_figure(results: list[dict[str, Any]], window: int = 5) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from whsim.experiments.base import figure_png

    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8))
    for res in results:
        c = res["curve"]
        ret = c["mean_return"].to_numpy(dtype=float)
        lo, hi = ret.min(), ret.max()
        norm = (ret - lo) / (hi - lo) if hi > lo else np.zeros_like(ret)
        axes[0].plot(c["epoch"], rolling(norm, window), label=res["algo"], lw=1.3)
        succ = c["success_rate"].to_numpy(dtype=float)
        axes[1].plot(c["epoch"], rolling(succ, window), label=f"{res['algo']} (training)")
        ev = res["evals"]
        if len(ev):
            axes[1].plot(
                ev["epoch"], ev["greedy_success"], "o--", ms=3, label=f"{res['algo']} greedy"
            )
    axes[0].set_ylabel(f"normalized average reward (rolling {window})")
    axes[1].set_ylabel("success rate")
    for ax in axes:
        ax.set_xlabel("epoch")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("Learning curves (seed 002 Figs. 7, 9b, 11c, 12c)")
    return figure_png(fig)


def run(config: ArmKukaConfig, progress: Progress) -> ExperimentReport:
    """Run the experiment (see the module docstring)."""
    from whsim.envs import arm as arm_mod
    from whsim.envs.arm import ArmEnv

    t0 = time.perf_counter()
    cfg = config
    if cfg.project not in (3, 4):
        raise ValueError(f"arm-kuka: project must be 3 or 4, got {cfg.project}")
    if cfg.algo not in ("reinforce", "dqn", "both"):
        raise ValueError(f"arm-kuka: algo must be reinforce, dqn or both, got {cfg.algo!r}")
    algos = ["reinforce", "dqn"] if cfg.algo == "both" else [cfg.algo]
    results = []
    for algo in algos:
        res = train_reinforce(cfg, progress) if algo == "reinforce" else train_dqn(cfg, progress)
        results.append(res)

    env = ArmEnv(project=cfg.project, reward=cfg.reward, wall=cfg.wall)
    final_configs = _eval_set(cfg.project, cfg.final_eval, cfg.seed + 1)
    rows, time_rows, traj_runs = [], [], []
    for res in results:
        outcomes = [greedy_rollout(env, res["policy"], c) for c in final_configs]
        ok = [o[0] for o in outcomes]
        collisions = [o[3]["collision"] for o in outcomes]
        rows.append(
            {
                "algo": res["algo"],
                "greedy_success": float(np.mean(ok)),
                "greedy_steps_when_success": float(np.mean([o[1] for o in outcomes if o[0]]))
                if any(ok)
                else None,
                "collisions": int(sum(c is not None for c in collisions)),
                "joint_limit_ends": int(sum(bool(o[3]["joint_limit"]) for o in outcomes)),
                "final_distance_m": float(np.mean([o[3]["distance"] for o in outcomes])),
                "training_success_last_epoch": float(res["curve"]["success_rate"].iloc[-1]),
                "converged_epoch": res["converged_epoch"],
                "best_greedy_success": float(res["evals"]["greedy_success"].max()),
                "env_steps": res["steps"],
            }
        )
        time_rows.append(
            {
                "project": f"{cfg.project}: KUKA KR16, "
                + ("fixed configuration" if cfg.project == 3 else "random configurations"),
                "algo": res["algo"],
                "seed_002_table_4": SEED_TABLE_4[(cfg.project, res["algo"])],
                "measured_training_s": res["seconds"],
                "measured_to_convergence_s": res["converged_s"],
                "converged": res["converged_epoch"] is not None,
            }
        )
        picks = [0] if cfg.project == 3 else [0, 1]
        for j in picks[: len(outcomes)]:
            success, steps, path, info = outcomes[j]
            info = dict(info)
            info["goal"], info["obstacle"] = env.goal.copy(), env.obstacle.copy()
            if cfg.project == 4:
                c = final_configs[j]
                info["goal"], info["obstacle"] = c["goal"], c["obstacle"]
            greedy_rollout(env, res["policy"], final_configs[j])  # re-run to read the pose
            info["theta_deg"] = env.theta_deg().astype(float)
            info["wall"] = cfg.wall
            verdict = "reaches the goal" if success else f"fails ({info['collision'] or 'no goal'})"
            traj_runs.append((f"{res['algo']}: greedy, {steps} actions, {verdict}", path, info))
    perf = pd.DataFrame(rows)
    times = pd.DataFrame(time_rows)
    curves = pd.concat([r["curve"].assign(algo=r["algo"]) for r in results], ignore_index=True)
    evals = pd.concat([r["evals"].assign(algo=r["algo"]) for r in results], ignore_index=True)

    seed_rows = [
        {
            "item": "Tables 2-3 hyper-parameters",
            "seed 002": "REINFORCE 0.0005, 50x30; DQN 0.002, 250x10, batch 200; gamma 0.3",
            "measured": f"REINFORCE {cfg.reinforce_lr}, {cfg.reinforce_epochs}x"
            f"{cfg.reinforce_trajectories}; DQN {cfg.dqn_lr}, {cfg.dqn_epochs}x"
            f"{cfg.dqn_trajectories}, batch {cfg.dqn_batch} ({cfg.dqn_grad_steps} steps/epoch); "
            f"gamma {cfg.gamma}",
        }
    ]
    for r, t in zip(rows, time_rows, strict=True):
        seed_rows.append(
            {
                "item": f"Table 4, project {cfg.project}, {r['algo']}",
                "seed 002": t["seed_002_table_4"],
                "measured": f"{t['measured_training_s']:.0f} s of training; "
                + (
                    f"greedy success >= {cfg.success_level} at epoch {r['converged_epoch']} "
                    f"({t['measured_to_convergence_s']:.0f} s)"
                    if r["converged_epoch"] is not None
                    else "no convergence (greedy success does not stay >= "
                    f"{cfg.success_level} to the end)"
                ),
            }
        )
        seed_rows.append(
            {
                "item": f"final greedy behaviour, {r['algo']}",
                "seed 002": {
                    (3, "reinforce"): "reaches the goal (Fig. 7 converges)",
                    (3, "dqn"): "reaches the goal avoiding the obstacle (Fig. 9a)",
                    (4, "reinforce"): "config-dependent, no convergence (Fig. 11)",
                    (4, "dqn"): "positions correctly after training (Fig. 12b)",
                }[(cfg.project, r["algo"])],
                "measured": f"greedy success {r['greedy_success']:.2f} over "
                f"{len(final_configs)} configuration(s), {r['collisions']} collisions",
            }
        )
    seed_vs = pd.DataFrame(seed_rows)

    sections = [
        Section(
            "Setup",
            f"Project {cfg.project}, reward {cfg.reward}, wall {'on' if cfg.wall else 'off'}. "
            "KUKA KR16-2 chain from whsim/data/robots/kuka_kr16_2.yaml (ros-industrial URDF), "
            "A1-A5 controlled in Table 1's implemented limits (KUKA convention; URDF angle = "
            "theta + (0, -90, +90, 0, 0) deg), A6 = 0, 1 deg steps, 243 actions (Eq. 8). "
            "Start pose theta = 0 (effector at (1.088, 0, 1.32) m). Chosen values: goal "
            f"tolerance {arm_mod.GOAL_TOLERANCE} m, obstacle sphere radius "
            f"{arm_mod.OBSTACLE_RADIUS} m, clearance {arm_mod.CLEARANCE} m, table top z "
            f"{arm_mod.TABLE_Z} m, project 4 goal-obstacle separation >= "
            f"{arm_mod.MIN_SEPARATION} m; r_infl 0.5 m, B_goal 400, P -400, k_s 100, k_o 70 "
            "(Table 2). Greedy evaluation: argmax action from the start pose (project 3) or "
            f"over {cfg.eval_configs} fixed draws of W (project 4; {cfg.final_eval} other draws "
            "for the final table). Training times exclude evaluation; CPU, one torch thread.",
        ),
        Section(
            "Seed 002 against this run",
            tables=[("seed_vs_measured", seed_vs, "Seed 002's figures and ours")],
        ),
        Section(
            "Training time (Table 4)",
            tables=[("training_time", times, "Measured here vs seed 002 Table 4")],
        ),
        Section(
            "Result",
            tables=[
                ("performance", perf, "Greedy policy after training"),
                ("greedy_evals", evals, "Greedy success during training"),
            ],
            figures=[
                ("learning_curves", _curve_figure(results), "Learning curves"),
                ("trajectory", _trajectory_figure(env, traj_runs), "Greedy trajectories (3-D)"),
            ],
        ),
    ]
    for res in results:
        if res["dists"]:
            d = res["dists"]
            peak = {e: float(p.max()) for e, p in d.items()}
            text = "Peak probability of pi(a|s0) by epoch: " + ", ".join(
                f"epoch {e}: {peak[e]:.3f}" for e in sorted(peak) if e in cfg.dist_epochs
            )
            last = max(d)
            text += f"; after the last update ({last - 1} epochs): {peak[last]:.3f}"
            text += f", most probable action {int(np.argmax(d[last]))} (uniform: {1 / 243:.4f})."
            dist_df = pd.DataFrame(
                {"action": np.arange(243), **{f"epoch_{e}": d[e] for e in sorted(d)}}
            )
            sections.append(
                Section(
                    "Action distribution pi(a|s0) (Fig. 8)",
                    text,
                    tables=[("pi_s0", dist_df, "pi(a|s0) per epoch (start of the epoch)")],
                    figures=[("pi_s0", _dist_figure(d, cfg.dist_epochs), "pi(a|s0)")],
                )
            )
    sections.append(Section("Curves", tables=[("curves", curves, "Per-epoch training curves")]))
    summary = f"KUKA KR16, project {cfg.project}, reward {cfg.reward}: " + "; ".join(
        f"{r['algo']} trains in {t['measured_training_s']:.0f} s "
        f"(seed 002 Table 4: {t['seed_002_table_4']}), greedy success "
        f"{r['greedy_success']:.2f}"
        + (
            f", converged (greedy success >= {cfg.success_level}) at epoch {r['converged_epoch']}"
            if r["converged_epoch"] is not None
            else ", not converged"
        )
        for r, t in zip(rows, time_rows, strict=True)
    )
    return ExperimentReport(
        name="arm-kuka",
        title=f"REINFORCE vs DQN on the KUKA KR16, project {cfg.project} (seed 002)",
        seeds_doc="seed 002 (RL control of a robot manipulator), sections 4 and 6, Tables 1-4, "
        "Figs. 7-12",
        config=cfg,
        seeds={
            "agents": f"ReinforceConfig.seed / DQNConfig.seed = {cfg.seed}",
            "dqn_env_and_replay": f"SeedSequence([{cfg.seed}, 2]).spawn(2)",
            "eval_draws": f"reset(seed=seed*100003 + i) for i < eval_configs (seed {cfg.seed}); "
            f"final evaluation seed {cfg.seed + 1}",
        },
        summary=summary + ".",
        sections=sections,
        wall_seconds=time.perf_counter() - t0,
    )


EXPERIMENT = Experiment(
    name="arm-kuka",
    summary="REINFORCE vs DQN positioning the KUKA KR16 (seed 002 projects 3-4, Table 4)",
    config_cls=ArmKukaConfig,
    run=run,
    quick={
        "reinforce_epochs": 3,
        "reinforce_trajectories": 4,
        "dqn_epochs": 4,
        "dqn_trajectories": 3,
        "dqn_grad_steps": 2,
        "eval_every": 2,
        "eval_configs": 3,
        "final_eval": 4,
    },
)
