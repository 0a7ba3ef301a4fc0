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

Stabilising deviations (documented options, listed per run in the report's
``deviations`` table; :data:`SEED_SETTINGS` restores the seed's values, e.g.
``--reinforce-epochs 50 --reinforce-trajectories 30 --dqn-grad-steps 1
--dqn-loss mse --dqn-reward-scale 1 --dqn-keep-epochs 1 --dqn-max-grad-norm
0``). Defaults chosen from short project-3 runs (seed 0): REINFORCE 200 x 60
(Table 2: 50 x 30; at 50 x 30 the sampled policy reaches the goal about half
the time), DQN Huber loss on rewards x 0.01 with the gradient norm clipped at
10 and a buffer of the last 10 epochs (Algorithm 2: squared TD error on raw
+-400 rewards, buffer cleared each epoch: with 20 minibatch steps per epoch
that greedy policy reached the goal and then lost it).

Evaluation: every ``eval_every`` epochs; DQN greedily, REINFORCE by sampling
its stochastic policy (Algorithm 1's policy; its argmax can repeat one action
into the table). Both the final network and the best checkpoint (the highest
periodic evaluation, kept by deep copy) are evaluated on held-out draws.
"Converged" = the first evaluation after which the policy metric stays >=
``success_level``; the training-time table gives wall seconds to it or "no
convergence within N epochs".

Reported: learning curves, pi(a|s0) over epochs (Fig. 8, REINFORCE), the 3-D
trajectory of each best checkpoint (Figs. 9, 11, 12), training time next to the
seed's Table 4, a seed-vs-measured table, a distance-greedy planner's
reachability (:func:`oracle_steps`: which goals T actions can reach at all) and,
for project 4, success by the goal's distance. Optional: section 6.1.2's wall
(``--wall``); ``--model-dir`` saves the best checkpoints (the pick station's
model, :mod:`whsim.pickstation`).
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from whsim.envs.arm import greedy_rollout, sampler
from whsim.experiments.base import Experiment, ExperimentReport, Progress, Section
from whsim.experiments.navlab import option, rolling

__all__ = [
    "EXPERIMENT",
    "ArmKukaConfig",
    "converged",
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

SEED_SETTINGS: dict[str, Any] = {
    "reinforce_epochs": 50,
    "reinforce_trajectories": 30,
    "reinforce_lr": 0.0005,
    "reinforce_max_grad_norm": 0.0,
    "dqn_epochs": 250,
    "dqn_trajectories": 10,
    "dqn_lr": 0.002,
    "dqn_batch": 200,
    "dqn_grad_steps": 1,
    "dqn_loss": "mse",
    "dqn_reward_scale": 1.0,
    "dqn_keep_epochs": 1,
    "dqn_max_grad_norm": 0.0,
    "gamma": 0.3,
    "hidden": (100, 300),
    "max_steps": 70,
}
"""Seed 002 Tables 2-3 and Algorithm 2 (one minibatch step per epoch, buffer cleared,
squared TD error, no clipping): pass these options to run the seed's configuration.
``dqn_grad_steps`` 20 was already this module's choice before the stabilising options."""


def seed_overrides() -> dict[str, Any]:
    """The config overrides that give seed 002's settings (:data:`SEED_SETTINGS`)."""
    return dict(SEED_SETTINGS)


def deviations(cfg: ArmKukaConfig) -> pd.DataFrame:
    """Every option whose value differs from seed 002's (:data:`SEED_SETTINGS`)."""
    rows = [
        {"option": k, "seed 002": str(v), "this run": str(getattr(cfg, k))}
        for k, v in SEED_SETTINGS.items()
        if getattr(cfg, k) != v
    ]
    return pd.DataFrame(rows, columns=["option", "seed 002", "this run"])


@dataclass(frozen=True)
class ArmKukaConfig:
    """Config of ``arm-kuka`` (seed 002 section 6, Tables 2-4)."""

    project: int = option(3, "Test project: 3 (fixed configuration) or 4 (generic).")
    algo: str = option("reinforce", "reinforce, dqn or both.")
    reward: str = option("r3", "Reward function r1, r2 or r3 (the seed uses r3 here).")
    wall: bool = option(False, "Add section 6.1.2's wall between the start and the goal.")
    reinforce_epochs: int = option(200, "REINFORCE epochs (Table 2: 50; default 200, deviation).")
    reinforce_trajectories: int = option(
        60, "REINFORCE trajectories per epoch (Table 2: 30; default 60, deviation)."
    )
    reinforce_lr: float = option(0.0005, "REINFORCE learning rate alpha (Table 2).")
    reinforce_max_grad_norm: float = option(
        0.0, "Clip the REINFORCE gradient norm to this; 0: no clip (the seed's setting)."
    )
    dqn_epochs: int = option(250, "DQN epochs (Table 3: 250).")
    dqn_trajectories: int = option(10, "DQN trajectories per epoch (Table 3: 10).")
    dqn_lr: float = option(0.002, "DQN learning rate alpha (Table 3).")
    dqn_batch: int = option(200, "DQN minibatch size (Table 3: 200).")
    dqn_grad_steps: int = option(20, "DQN minibatch steps per epoch (Algorithm 2: 1; chosen).")
    dqn_loss: str = option(
        "huber", "DQN TD loss: mse (the seed's squared TD error) or huber (deviation, default)."
    )
    dqn_reward_scale: float = option(
        0.01, "Multiply rewards by this before DQN stores them (seed: 1; default 0.01, deviation)."
    )
    dqn_keep_epochs: int = option(
        10,
        "Epochs of transitions the DQN buffer holds (Algorithm 2: 1, cleared each epoch; "
        "default 10, deviation).",
    )
    dqn_max_grad_norm: float = option(
        10.0, "Clip the DQN gradient norm to this; 0: no clip (the seed's setting; default 10)."
    )
    dqn_eps_start: float = option(1.0, "DQN epsilon at epoch 1 (chosen).")
    dqn_eps_end: float = option(0.05, "DQN final epsilon (chosen).")
    dqn_eps_fraction: float = option(0.6, "Share of the epochs over which epsilon decays.")
    gamma: float = option(0.3, "Discount factor (Tables 2 and 3: 0.3).")
    hidden: tuple[int, ...] = option((100, 300), "Hidden layers (Tables 2-3: 100, 300).")
    max_steps: int = option(70, "T, actions per trajectory (Table 2: 70).")
    reinforce_eval: str = option(
        "sampled",
        "REINFORCE policy evaluated as sampled (its stochastic policy, Algorithm 1) or greedy.",
    )
    eval_samples: int = option(20, "Sampled rollouts per evaluation of REINFORCE's policy.")
    eval_every: int = option(5, "Policy evaluation every this many epochs.")
    eval_configs: int = option(20, "Project 4: goal/obstacle draws per periodic evaluation.")
    final_eval: int = option(100, "Project 4: draws in the final greedy evaluation.")
    success_level: float = option(
        0.9, "Converged from the first evaluation after which greedy success stays >= this."
    )
    dist_epochs: tuple[int, ...] = option((1, 4, 8, 12), "Epochs whose pi(a|s0) is plotted.")
    seed: int = option(0, "Seed of the agents and the env draws.")
    model_dir: str = option(
        "", "Also save each best-checkpoint agent here as arm_p<project>_<algo>.pt ('': no)."
    )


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


def _evaluate_sampled(
    env: Any, agent: Any, configs: list[dict[str, Any] | None], n: int, seed: int
) -> float:
    """Success rate of the stochastic policy over ``max(n, len(configs))`` rollouts."""
    policy = sampler(agent, np.random.default_rng([seed, 7]))
    runs = max(n, len(configs))
    return _evaluate(env, policy, [configs[i % len(configs)] for i in range(runs)])


def converged(evals: list[dict[str, Any]], level: float) -> tuple[int | None, float | None]:
    """First evaluation from which greedy success stays >= ``level`` to the end.

    Returns:
        ``(epoch, training seconds at that epoch)``, or ``(None, None)``.
    """
    start = None
    for i, e in enumerate(evals):
        if e["policy_success"] < level:
            start = None
        elif start is None:
            start = i
    if start is None:
        return None, None
    return int(evals[start]["epoch"]), float(evals[start]["train_s"])


def check_config(cfg: ArmKukaConfig) -> None:
    """Raise ``ValueError`` naming the first bad option of ``cfg``."""
    if cfg.reinforce_eval not in ("sampled", "greedy"):
        raise ValueError(
            f"arm-kuka: reinforce_eval must be sampled or greedy, got {cfg.reinforce_eval!r}"
        )
    if cfg.dqn_loss not in ("mse", "huber"):
        raise ValueError(f"arm-kuka: dqn_loss must be mse or huber, got {cfg.dqn_loss!r}")
    for name in ("dqn_reward_scale", "eval_every", "eval_samples", "dqn_keep_epochs"):
        if not getattr(cfg, name) > 0:
            raise ValueError(f"arm-kuka: {name} must be > 0, got {getattr(cfg, name)}")
    for name in ("dqn_max_grad_norm", "reinforce_max_grad_norm"):
        if getattr(cfg, name) < 0:
            raise ValueError(
                f"arm-kuka: {name} must be >= 0 (0: no clip), got {getattr(cfg, name)}"
            )


class _Best:
    """The best greedy checkpoint by the periodic evaluation (earliest among ties)."""

    def __init__(self) -> None:
        self.agent: Any = None
        self.epoch: int | None = None
        self.rate = -1.0

    def offer(self, agent: Any, epoch: int, rate: float) -> None:
        if rate > self.rate:
            self.agent, self.epoch, self.rate = copy.deepcopy(agent), int(epoch), float(rate)

    def result(self, final_agent: Any) -> dict[str, Any]:
        agent = self.agent if self.agent is not None else final_agent
        return {"best_agent": agent, "best_policy": agent.greedy, "best_epoch": self.epoch}


def _s0(cfg: ArmKukaConfig) -> np.ndarray:
    from whsim.envs.arm import ArmEnv

    return ArmEnv(project=3, reward=cfg.reward).reset(seed=0)[0]


def train_reinforce(cfg: ArmKukaConfig, progress: Progress | None = None) -> dict[str, Any]:
    """Seed 002 Algorithm 1 on the config's project; curves, pi(a|s0), timing."""
    import torch

    from policies.learning.reinforce import ReinforceAgent, ReinforceConfig
    from whsim.envs.arm import ArmEnv

    check_config(cfg)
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
            max_grad_norm=cfg.reinforce_max_grad_norm or None,
        ),
    )
    s0 = _s0(cfg)
    configs = _eval_set(cfg.project, cfg.eval_configs, cfg.seed)
    dists = {1: agent.action_distribution(s0)}
    evals: list[dict[str, Any]] = []
    t0 = time.perf_counter()
    clock = {"eval": 0.0}
    best = _Best()

    def callback(row: dict[str, Any]) -> None:
        ep = int(row["epoch"])
        dists[ep + 1] = agent.action_distribution(s0)
        if ep % cfg.eval_every == 0 or ep == cfg.reinforce_epochs:
            te = time.perf_counter()
            rate = _evaluate(eval_env, agent.greedy, configs)
            sampled = _evaluate_sampled(eval_env, agent, configs, cfg.eval_samples, cfg.seed + ep)
            policy_rate = sampled if cfg.reinforce_eval == "sampled" else rate
            best.offer(agent, ep, policy_rate)
            clock["eval"] += time.perf_counter() - te
            train_s = time.perf_counter() - t0 - clock["eval"]
            evals.append(
                {
                    "epoch": ep,
                    "greedy_success": rate,
                    "sampled_success": sampled,
                    "policy_success": policy_rate,
                    "train_s": train_s,
                }
            )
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
        "epochs": cfg.reinforce_epochs,
        "curve": curve,
        "evals": pd.DataFrame(evals),
        "dists": dists,
        "policy": agent.greedy,
        "seconds": seconds,
        "converged_epoch": conv_epoch,
        "converged_s": conv_s,
        "steps": int(sum(h["steps"] for h in history)),
        "agent": agent,
        **best.result(agent),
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
    check_config(cfg)
    capacity = cfg.dqn_trajectories * cfg.max_steps * cfg.dqn_keep_epochs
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
            loss=cfg.dqn_loss,
            max_grad_norm=cfg.dqn_max_grad_norm or None,
            seed=cfg.seed,
        ),
    )
    replay_ss, env_ss = np.random.SeedSequence([cfg.seed, 2]).spawn(2)
    # DQNAgent builds a uniform or prioritized buffer; seed 002 needs its own rule.
    # With several epochs kept, the terminals can outnumber the batch: subsample them then.
    agent.buffer = TerminalReplayBuffer(
        capacity,
        11,
        rng=np.random.default_rng(replay_ss),
        overflow="extend" if cfg.dqn_keep_epochs == 1 else "subsample",
    )
    env_rng = np.random.default_rng(env_ss)
    env.action_space.seed(cfg.seed)
    configs = _eval_set(cfg.project, cfg.eval_configs, cfg.seed)
    decay = max(1, int(cfg.dqn_eps_fraction * cfg.dqn_epochs))
    rows, evals = [], []
    best = _Best()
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
                agent.buffer.add(obs, a, r * cfg.dqn_reward_scale, nxt, term, trunc)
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
        if cfg.dqn_keep_epochs == 1:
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
            best.offer(agent, ep, rate)
            eval_s += time.perf_counter() - te
            train_s = time.perf_counter() - t0 - eval_s
            evals.append(
                {"epoch": ep, "greedy_success": rate, "policy_success": rate, "train_s": train_s}
            )
        if progress is not None:
            progress(ep, cfg.dqn_epochs, f"DQN epoch {ep}")
    conv_epoch, conv_s = converged(evals, cfg.success_level)
    return {
        "algo": "dqn",
        "epochs": cfg.dqn_epochs,
        "curve": pd.DataFrame(rows),
        "evals": pd.DataFrame(evals),
        "dists": {},
        "policy": agent.greedy,
        "seconds": time.perf_counter() - t0 - eval_s,
        "converged_epoch": conv_epoch,
        "converged_s": conv_s,
        "steps": steps_total,
        "agent": agent,
        **best.result(agent),
    }


def save_agent(agent: Any, path: Path, cfg: ArmKukaConfig | None = None) -> Path:
    """Write ``agent`` (its own ``save`` format) to ``path`` atomically.

    With ``cfg``, the file's schema names the env it was trained on (``env``,
    ``project``, ``reward``, ``wall``), which :mod:`whsim.pickstation` checks. A
    DQN file holds the online weights as its target too (a loaded agent acts;
    retraining it restarts the target from the online network anyway).
    """
    import tempfile

    from whsim.atomic import atomic_write_bytes
    from whsim.modelfile import write_sidecar

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        schema = None
        if cfg is not None:
            schema = {
                "env": "whsim/Arm-v0",
                "project": cfg.project,
                "reward": cfg.reward,
                "wall": cfg.wall,
                "obs": "theta A1-A5 (rad), goal xyz, obstacle xyz (m); seed 002 Eq. 7",
            }
        target = getattr(agent, "target", None)
        if target is not None:
            # Acting needs only the online network: save it as the target too, so
            # torch.save stores one copy of the weights (half the file).
            agent.target = agent.online
        try:
            agent.save(Path(tmp) / "model.pt", schema)
        finally:
            if target is not None:
                agent.target = target
        data = (Path(tmp) / "model.pt").read_bytes()
    written = atomic_write_bytes(path, data)
    extra = {"experiment": "arm-kuka"}
    if cfg is not None:
        extra["project"] = cfg.project
    write_sidecar(path, method=type(agent).__name__, **extra)
    return written


def _why(info: dict[str, Any]) -> str:
    if info["collision"]:
        return f"{info['collision']} collision"
    return "joint limit" if info["joint_limit"] else "goal not reached in T"


def _final_eval(
    env: Any, agent: Any, mode: str, configs: list[dict[str, Any] | None], cfg: ArmKukaConfig
) -> tuple[dict[str, Any], list[tuple[bool, int, np.ndarray, dict[str, Any]]]]:
    """Greedy (one rollout per config) or sampled (``final_eval`` rollouts) evaluation.

    Each outcome's info gains ``goal``, ``obstacle``, ``theta_deg`` (final pose) and ``wall``
    for the trajectory figure.
    """
    if mode == "greedy":
        policy, runs = agent.greedy, list(configs)
    else:
        policy = sampler(agent, np.random.default_rng([cfg.seed, 11]))
        n = max(cfg.final_eval, len(configs))
        runs = [configs[i % len(configs)] for i in range(n)]
    outcomes = []
    for c in runs:
        success, steps, path, info = greedy_rollout(env, policy, c)
        info = dict(info)
        info.update(
            goal=env.goal.copy(),
            obstacle=env.obstacle.copy(),
            theta_deg=env.theta_deg().astype(float),
            wall=cfg.wall,
        )
        outcomes.append((success, steps, path, info))
    ok = [o[0] for o in outcomes]
    row = {
        "rollouts": len(outcomes),
        "success": float(np.mean(ok)),
        "steps_when_success": float(np.mean([o[1] for o in outcomes if o[0]])) if any(ok) else None,
        "collisions": int(sum(o[3]["collision"] is not None for o in outcomes)),
        "joint_limit_ends": int(sum(bool(o[3]["joint_limit"]) for o in outcomes)),
        "timeouts": int(
            sum(
                not o[0] and o[3]["collision"] is None and not o[3]["joint_limit"] for o in outcomes
            )
        ),
        "final_distance_m": float(np.mean([o[3]["distance"] for o in outcomes])),
    }
    return row, outcomes


def oracle_steps(env: Any, options: dict[str, Any] | None = None) -> int | None:
    """Actions a distance-greedy planner needs to reach the goal, or ``None`` within T.

    Not a learner: at each step it applies, of the 243 Eq. 8 actions, the one that
    brings the effector closest to the goal without a collision or a joint limit
    (using the known kinematics). It bounds what a policy can do in T actions and
    shows which project-4 draws are reachable at all.
    """
    env.reset(seed=0, options=options)
    for t in range(1, env.max_steps + 1):
        k_new = env._k[None, :] + env.actions
        legal = np.all((k_new >= env.k_low) & (k_new <= env.k_high), axis=1)
        eff = env.effector(k_new * env.step_deg)
        dist = np.linalg.norm(eff - env.goal, axis=1)
        dist[~legal] = np.inf
        for a in np.argsort(dist, kind="stable"):
            if not np.isfinite(dist[a]):
                return None
            if env.collision(k_new[a] * env.step_deg) is None:
                break
        else:
            return None
        _, _, term, trunc, info = env.step(int(a))
        if info["is_success"]:
            return t
        if term or trunc:
            return None
    return None


DISTANCE_BINS = (0.0, 0.4, 0.55, 0.7, 10.0)
"""Project 4: bins (metres) of the goal's distance from the start effector."""


def success_by_distance(env: Any, results: list[dict[str, Any]]) -> pd.DataFrame:
    """Best-checkpoint success per :data:`DISTANCE_BINS` bin, with the planner's steps.

    Shows where project 4's policies fail: near goals, far goals, or everywhere.
    """
    start = env.effector(np.zeros(env.n_joints))
    rows = []
    for res in results:
        outs = res["best_outcomes"]
        dist = np.array([np.linalg.norm(o[3]["goal"] - start) for o in outs])
        ok = np.array([o[0] for o in outs])
        bins = np.digitize(dist, DISTANCE_BINS[1:-1])
        for b in range(len(DISTANCE_BINS) - 1):
            sel = bins == b
            rows.append(
                {
                    "algo": res["algo"],
                    "goal_distance_m": f"{DISTANCE_BINS[b]:.2f}-{DISTANCE_BINS[b + 1]:.2f}"
                    if b < len(DISTANCE_BINS) - 2
                    else f">= {DISTANCE_BINS[b]:.2f}",
                    "rollouts": int(sel.sum()),
                    "success": float(ok[sel].mean()) if sel.any() else None,
                    "collisions": int(
                        sum(outs[i][3]["collision"] is not None for i in np.flatnonzero(sel))
                    ),
                }
            )
    return pd.DataFrame(rows)


def oracle_table(env: Any, configs: list[dict[str, Any] | None]) -> pd.DataFrame:
    """:func:`oracle_steps` over ``configs`` as a one-row summary."""
    steps = [oracle_steps(env, c) for c in configs]
    reached = [s for s in steps if s is not None]
    return pd.DataFrame(
        [
            {
                "configurations": len(configs),
                "reachable_in_T": len(reached),
                "share": len(reached) / len(configs),
                "mean_steps": float(np.mean(reached)) if reached else None,
                "max_steps": int(max(reached)) if reached else None,
            }
        ]
    )


def _trajectory_figure(env: Any, runs: list[tuple[str, np.ndarray, dict[str, Any]]]) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from whsim.envs.arm import OBSTACLE_RADIUS, TABLE_Z, WALL_HIGH, WALL_LOW
    from whsim.experiments.base import figure_png

    ncols = min(2, len(runs))
    nrows = -(-len(runs) // ncols)
    fig = plt.figure(figsize=(6.5 * ncols, 5.5 * nrows))
    for i, (label, path, final) in enumerate(runs):
        ax = fig.add_subplot(nrows, ncols, i + 1, projection="3d")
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
                ev["epoch"], ev["greedy_success"], "o--", ms=3, label=f"{res['algo']} greedy eval"
            )
            if "sampled_success" in ev:
                axes[1].plot(
                    ev["epoch"],
                    ev["sampled_success"],
                    "s:",
                    ms=3,
                    label=f"{res['algo']} sampled eval",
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
    check_config(cfg)
    algos = ["reinforce", "dqn"] if cfg.algo == "both" else [cfg.algo]
    results = []
    for algo in algos:
        res = train_reinforce(cfg, progress) if algo == "reinforce" else train_dqn(cfg, progress)
        results.append(res)

    if cfg.model_dir:
        for res in results:
            save_agent(
                res["best_agent"],
                Path(cfg.model_dir) / f"arm_p{cfg.project}_{res['algo']}.pt",
                cfg,
            )
    env = ArmEnv(project=cfg.project, reward=cfg.reward, wall=cfg.wall)
    final_configs = _eval_set(cfg.project, cfg.final_eval, cfg.seed + 1)
    rows, time_rows, traj_runs = [], [], []
    for res in results:
        modes = ["greedy", "sampled"] if res["algo"] == "reinforce" else ["greedy"]
        own = cfg.reinforce_eval if res["algo"] == "reinforce" else "greedy"
        for which in ("final", "best"):
            agent = res["agent"] if which == "final" else res["best_agent"]
            epoch = res["epochs"] if which == "final" else res["best_epoch"]
            for mode in modes:
                row, outcomes = _final_eval(env, agent, mode, final_configs, cfg)
                rows.append(
                    {
                        "algo": res["algo"],
                        "checkpoint": which,
                        "epoch": epoch,
                        "mode": mode + (" (policy metric)" if mode == own else ""),
                        **row,
                    }
                )
                if which == "best" and mode == own:
                    res["best_success"] = row["success"]
                    res["best_outcomes"] = outcomes
                    picks = [0] if cfg.project == 3 else [0, 1]
                    for j in picks:
                        success, steps, path, info = outcomes[j]
                        info = dict(info)
                        verdict = "reaches the goal" if success else f"fails ({_why(info)})"
                        label = (
                            f"{res['algo']}: best checkpoint (epoch {epoch}), {mode}\n"
                            f"{steps} actions, {verdict}"
                        )
                        traj_runs.append((label, path, info))
                if which == "final" and mode == own:
                    res["final_success"] = row["success"]
        n_ep = res["epochs"]
        time_rows.append(
            {
                "project": f"{cfg.project}: KUKA KR16, "
                + ("fixed configuration" if cfg.project == 3 else "random configurations")
                + (", wall" if cfg.wall else ""),
                "algo": res["algo"],
                "seed_002_table_4": SEED_TABLE_4[(cfg.project, res["algo"])],
                "epochs x trajectories": f"{n_ep} x "
                + str(
                    cfg.reinforce_trajectories
                    if res["algo"] == "reinforce"
                    else cfg.dqn_trajectories
                ),
                "measured_training_s": round(res["seconds"], 1),
                "measured_to_convergence": (
                    f"{res['converged_s']:.0f} s (epoch {res['converged_epoch']})"
                    if res["converged_epoch"] is not None
                    else f"no convergence within {n_ep} epochs"
                ),
                "best_checkpoint": f"epoch {res['best_epoch']}, policy success "
                f"{res['best_success']:.2f} (final {res['final_success']:.2f})",
            }
        )
    perf = pd.DataFrame(rows)
    times = pd.DataFrame(time_rows)
    curves = pd.concat([r["curve"].assign(algo=r["algo"]) for r in results], ignore_index=True)
    evals = pd.concat([r["evals"].assign(algo=r["algo"]) for r in results], ignore_index=True)
    oracle = oracle_table(env, final_configs)
    by_distance = success_by_distance(env, results) if cfg.project == 4 else None

    seed_rows = [
        {
            "item": "Tables 2-3 hyper-parameters",
            "seed 002": "REINFORCE 0.0005, 50x30; DQN 0.002, 250x10, batch 200, 1 minibatch "
            "per epoch; gamma 0.3",
            "measured": f"REINFORCE {cfg.reinforce_lr}, {cfg.reinforce_epochs}x"
            f"{cfg.reinforce_trajectories}; DQN {cfg.dqn_lr}, {cfg.dqn_epochs}x"
            f"{cfg.dqn_trajectories}, batch {cfg.dqn_batch} ({cfg.dqn_grad_steps} steps/epoch, "
            f"loss {cfg.dqn_loss}, reward x {cfg.dqn_reward_scale}, buffer "
            f"{cfg.dqn_keep_epochs} epoch(s)); gamma {cfg.gamma}",
        }
    ]
    for res, t in zip(results, time_rows, strict=True):
        seed_rows.append(
            {
                "item": f"Table 4, project {cfg.project}, {res['algo']}",
                "seed 002": t["seed_002_table_4"],
                "measured": f"{t['measured_training_s']:.0f} s of training; "
                + (
                    f"policy success >= {cfg.success_level} from epoch {res['converged_epoch']} "
                    f"on ({res['converged_s']:.0f} s)"
                    if res["converged_epoch"] is not None
                    else f"no convergence within {res['epochs']} epochs (policy success does "
                    f"not stay >= {cfg.success_level} to the end)"
                ),
            }
        )
        seed_rows.append(
            {
                "item": f"final behaviour, {res['algo']}",
                "seed 002": {
                    (3, "reinforce"): "reaches the goal (Fig. 7 converges)",
                    (3, "dqn"): "reaches the goal avoiding the obstacle (Fig. 9a)",
                    (4, "reinforce"): "config-dependent, no convergence (Fig. 11)",
                    (4, "dqn"): "positions correctly after training (Fig. 12b)",
                }[(cfg.project, res["algo"])],
                "measured": f"policy success {res['final_success']:.2f} (final) / "
                f"{res['best_success']:.2f} (best checkpoint, epoch {res['best_epoch']}) over "
                f"{max(len(final_configs), cfg.final_eval if res['algo'] == 'reinforce' else 0)} "
                "rollout(s)",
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
            "(Table 2). Evaluation every "
            f"{cfg.eval_every} epochs on the start pose (project 3) or {cfg.eval_configs} fixed "
            f"draws of W (project 4; {cfg.final_eval} other draws for the final table). The "
            "policy metric is DQN's greedy (argmax Q) success and REINFORCE's "
            f"{cfg.reinforce_eval} success ({cfg.eval_samples} sampled rollouts: Algorithm 1's "
            "policy is stochastic, and its argmax can repeat one action into the table while "
            "sampled rollouts reach the goal). Converged: the first evaluation after which the "
            f"policy metric stays >= {cfg.success_level}. The best checkpoint is the network of "
            "the evaluation with the highest policy metric (earliest among ties). Training "
            "times exclude evaluation; CPU, one torch thread.",
        ),
        Section(
            "Seed 002 against this run",
            "Options that differ from seed 002's settings are listed below; run with "
            "`--reinforce-epochs 50 --reinforce-trajectories 30 --dqn-grad-steps 1 --dqn-loss "
            "mse --dqn-reward-scale 1 --dqn-keep-epochs 1 --dqn-max-grad-norm 0` for the "
            "seed's configuration (an empty deviations table).",
            tables=[
                ("seed_vs_measured", seed_vs, "Seed 002's figures and ours"),
                ("deviations", deviations(cfg), "Options that differ from seed 002"),
            ],
        ),
        Section(
            "Training time (Table 4)",
            tables=[("training_time", times, "Measured here vs seed 002 Table 4")],
        ),
        Section(
            "Result",
            tables=[
                ("performance", perf, "Final and best-checkpoint policies"),
                ("evals", evals, "Periodic evaluation during training"),
            ],
            figures=[
                ("learning_curves", _curve_figure(results), "Learning curves"),
                (
                    "trajectory",
                    _trajectory_figure(env, traj_runs),
                    "Best-checkpoint trajectories (3-D)",
                ),
            ],
        ),
        Section(
            "Reachability (distance-greedy planner)",
            f"A planner that knows the kinematics applies, each step, the legal collision-free "
            f"action that brings the effector closest to the goal (not a learner; "
            f"`oracle_steps`). Over the {len(final_configs)} final-evaluation configuration(s) "
            "it shows how many goals T = 70 one-degree actions can reach at all"
            + (
                ": project 4's goals are drawn over W, so a policy must map 6 extra inputs "
                "(goal, obstacle) to different joint motions, with only "
                f"{cfg.reinforce_trajectories if 'reinforce' in algos else cfg.dqn_trajectories}"
                " configurations per epoch to learn from."
                if cfg.project == 4
                else "."
            ),
            tables=[("reachability", oracle, "Distance-greedy planner over the final configs")]
            + (
                [
                    (
                        "success_by_distance",
                        by_distance,
                        "Best-checkpoint policy success by the goal's distance from the start "
                        "effector (project 4)",
                    )
                ]
                if by_distance is not None
                else []
            ),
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
            # The plotted epochs, every eval_every-th and the last: the CSV stays small.
            kept = sorted(
                e for e in d if e in cfg.dist_epochs or (e - 1) % cfg.eval_every == 0 or e == last
            )
            dist_df = pd.DataFrame(
                {"action": np.arange(243), **{f"epoch_{e}": np.round(d[e], 7) for e in kept}}
            )
            sections.append(
                Section(
                    "Action distribution pi(a|s0) (Fig. 8)",
                    text,
                    tables=[
                        (
                            "pi_s0",
                            dist_df,
                            "pi(a|s0) at the start of epoch e (epoch e - 1 updates done); the "
                            f"plotted epochs, every {cfg.eval_every}th and the last",
                        )
                    ],
                    figures=[("pi_s0", _dist_figure(d, cfg.dist_epochs), "pi(a|s0)")],
                )
            )
    sections.append(Section("Curves", tables=[("curves", curves, "Per-epoch training curves")]))
    summary = f"KUKA KR16, project {cfg.project}, reward {cfg.reward}: " + "; ".join(
        f"{r['algo']} trains in {t['measured_training_s']:.0f} s "
        f"(seed 002 Table 4: {t['seed_002_table_4']}), policy success "
        f"{r['final_success']:.2f} final / {r['best_success']:.2f} best checkpoint "
        f"(epoch {r['best_epoch']}), " + t["measured_to_convergence"].replace("no ", "no ", 1)
        for r, t in zip(results, time_rows, strict=True)
    )
    summary += f"; distance-greedy planner reaches {oracle['share'].iloc[0]:.2f} of the goals"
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
            "sampled_evaluation": f"default_rng([seed + epoch, 7]) per periodic evaluation; "
            f"default_rng([{cfg.seed}, 11]) for the final table",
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
        "eval_samples": 3,
        "final_eval": 4,
    },
)
