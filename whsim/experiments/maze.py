"""``maze``: seed 004's maze lab, Q-learning with two IR sensors, method A or B.

Seed 004, sections IV.C-H and V (Tables I-II, Eqs. 4, 7, 8; Figs. 6-13): a
Bot'n Roll ONE A-like robot (:mod:`whsim.envs.maze`) learns, over a
curriculum of the three mazes with one Q table carried from level to level,
to reach the end line. Method A picks a new epsilon-greedy action every
control period; method B only when the sensor state changes (an option with
the SMDP discount ``gamma^k``). The learning rate is Eq. 7
(``alpha_ini / update_count(s, a)``, :class:`~policies.learning.schedules.InverseCount`),
epsilon Eq. 8 (``epsilon_ini * 0.99^episode``,
:class:`~policies.learning.schedules.ExponentialEpisode`), with ``alpha_ini``,
``epsilon_ini`` and the rewards per level from Table I (A) or II (B), and
optimistic initial Q values.

Seed result: method B solves all three mazes; method A only the first. Here
(100 episodes per level, root seeds 0-3) the reverse: A solves all three, B
the first (see the README's maze-lab section for what was checked).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from whsim.experiments.base import Experiment, ExperimentReport, Progress, Section
from whsim.experiments.navlab import option

__all__ = ["EXPERIMENT", "MazeConfig", "run", "train_curriculum"]

BAND_COLOURS = ("red", "orange", "gold", "green")
OUTCOMES = ("collision", "timeout", "success")


@dataclass(frozen=True)
class MazeConfig:
    """Config of ``maze`` (seed 004 sections IV-V; unspecified values chosen)."""

    method: str = option("B", "A: a new action every dt; B: a new action on a state change.")
    levels: tuple[int, ...] = option((1, 2, 3), "Curriculum of maze levels (Q carries over).")
    episodes: int = option(100, "Training episodes per level (seed: 100).")
    eval_episodes: int = option(10, "Greedy evaluation episodes after each level.")
    theta_deg: float = option(15.0, "Max random initial heading error, degrees (seed: theta).")
    gamma: float = option(0.99, "Discount per control period (seed: not given).")
    q_init: float = option(300.0, "Optimistic initial Q value (seed: OIV, value not given).")
    update_increment: float = option(
        1e-4, "Eq. 7 update_count increment per visit ('a tenth of a thousand[th]')."
    )
    b_update: str = option(
        "smdp",
        "Method B's update: 'smdp' (one gamma^k update per held action) or 'tick' "
        "(a one-step update every tick while holding, the seed's literal reading).",
    )
    alpha_table: str = option(
        "own",
        "Whose alpha_ini per level: 'own' (the method's table, the seed's setting), or 'A' / "
        "'B' to use Table I's / II's (a sensitivity check of the learning rate alone).",
    )
    bands: int = option(4, "Episode bands per level for the occurrence and path pictures.")
    tail: int = option(20, "Last training episodes of a level used for its success rate.")
    solved_rate: float = option(0.5, "Greedy success rate from which a level counts as solved.")
    seed: int = option(0, "Root seed: SeedSequence(seed) -> learner rng, env seed per level.")
    replicates: int = option(
        4, "Root seeds seed, seed+1, ... trained for the robustness table (plots use the first)."
    )

    def __post_init__(self) -> None:
        _check(self)


def _check(cfg: MazeConfig) -> None:
    if cfg.method not in ("A", "B"):
        raise ValueError(f"method must be 'A' or 'B', got {cfg.method!r}")
    if not cfg.levels or any(lv not in (1, 2, 3) for lv in cfg.levels):
        raise ValueError(f"levels must be a non-empty tuple of 1, 2, 3; got {cfg.levels!r}")
    if cfg.alpha_table not in ("own", "A", "B"):
        raise ValueError(f"alpha_table must be 'own', 'A' or 'B', got {cfg.alpha_table!r}")
    if cfg.b_update not in ("smdp", "tick"):
        raise ValueError(f"b_update must be 'smdp' or 'tick', got {cfg.b_update!r}")
    if cfg.episodes < 1 or cfg.bands < 1 or cfg.eval_episodes < 0 or cfg.replicates < 1:
        raise ValueError("episodes, bands and replicates must be >= 1, eval_episodes >= 0")


def _band_ends(episodes: int, bands: int) -> list[int]:
    """0-based episode index (within a level) that ends each band."""
    bands = min(bands, episodes)
    return [round(episodes * (b + 1) / bands) - 1 for b in range(bands)]


def train_curriculum(cfg: MazeConfig, progress: Progress | None = None) -> dict[str, Any]:
    """Train one Q table over ``cfg.levels`` and evaluate it greedily after each level.

    Returns:
        ``episodes`` (DataFrame, one row per training episode), ``evals``
        (DataFrame), ``q_right`` (``(n_episodes, 14)`` right-obstacle Q rows
        after each episode), ``paths`` (``{(level, band): path}``), ``q``
        (the final table), ``q_levels`` (the table after each level's
        training) and ``learner``.
    """
    from policies.learning.schedules import ExponentialEpisode, InverseCount
    from policies.learning.tabular import DenseQTable, QLearner
    from whsim.envs.maze import (
        LEVEL_PARAMS,
        N_ACTIONS,
        N_STATES,
        RIGHT_OBSTACLE,
        MazeEnv,
        run_episode,
    )

    _check(cfg)
    learner_ss, env_ss = np.random.SeedSequence(cfg.seed).spawn(2)
    env_seeds = env_ss.generate_state(2 * len(cfg.levels))
    first = LEVEL_PARAMS[(cfg.method, cfg.levels[0])]
    alpha_of = cfg.method if cfg.alpha_table == "own" else cfg.alpha_table
    learner = QLearner(
        DenseQTable(N_STATES, N_ACTIONS),
        alpha=InverseCount(LEVEL_PARAMS[(alpha_of, cfg.levels[0])].alpha_ini, cfg.update_increment),
        gamma=cfg.gamma,
        epsilon=ExponentialEpisode(first.epsilon_ini),
        rng=np.random.default_rng(learner_ss),
        optimistic_init=cfg.q_init,
    )
    hold = cfg.method == "B"
    rows: list[dict[str, Any]] = []
    evals: list[dict[str, Any]] = []
    q_right: list[np.ndarray] = []
    paths: dict[tuple[int, int], np.ndarray] = {}
    q_levels: dict[int, np.ndarray] = {}
    ends = _band_ends(cfg.episodes, cfg.bands)
    total = len(cfg.levels) * (cfg.episodes + cfg.eval_episodes)
    done = 0
    for li, level in enumerate(cfg.levels):
        p = LEVEL_PARAMS[(cfg.method, level)]
        alpha_ini = LEVEL_PARAMS[(alpha_of, level)].alpha_ini
        learner.alpha = InverseCount(alpha_ini, cfg.update_increment)
        learner.epsilon = ExponentialEpisode(p.epsilon_ini)
        env = MazeEnv(level=level, method=cfg.method, theta_deg=cfg.theta_deg)
        for ep in range(cfg.episodes):
            eps = learner.current_epsilon()
            record = ep in ends
            res = run_episode(
                env,
                learner,
                hold=hold,
                record=record,
                seed=int(env_seeds[2 * li]) if ep == 0 else None,
                smdp=cfg.b_update == "smdp",
            )
            band = int(np.searchsorted(ends, ep))
            if record:
                paths[(level, band)] = res.path
            rows.append(
                {
                    "episode": len(rows) + 1,
                    "level": level,
                    "level_episode": ep + 1,
                    "band": band + 1,
                    "outcome": res.outcome,
                    "reward": res.reward,
                    "ticks": res.ticks,
                    "decisions": res.decisions,
                    "max_dq": res.max_dq,
                    "epsilon": eps,
                }
            )
            q_right.append(np.array(learner.table.values(RIGHT_OBSTACLE)))
            done += 1
            if progress is not None:
                progress(done, total, f"level {level} episode {ep + 1}")
        q_levels[level] = np.array(learner.table.as_array())
        eval_env = MazeEnv(level=level, method=cfg.method, theta_deg=cfg.theta_deg)
        for ep in range(cfg.eval_episodes):
            res = run_episode(
                eval_env,
                learner,
                hold=hold,
                learn=False,
                greedy=True,
                seed=int(env_seeds[2 * li + 1]) if ep == 0 else None,
            )
            evals.append(
                {"level": level, "episode": ep + 1, "outcome": res.outcome, "ticks": res.ticks}
            )
            done += 1
            if progress is not None:
                progress(done, total, f"level {level} greedy eval {ep + 1}")
    return {
        "episodes": pd.DataFrame(rows),
        "evals": pd.DataFrame(evals, columns=["level", "episode", "outcome", "ticks"]),
        "q_right": np.array(q_right),
        "paths": paths,
        "q": np.array(learner.table.as_array()),
        "q_levels": q_levels,
        "learner": learner,
    }


def _level_summary(cfg: MazeConfig, out: dict[str, Any]) -> pd.DataFrame:
    """One row per level: outcomes, greedy success, and two learning diagnostics.

    ``decisions_per_tick`` is how often a new action was chosen (method A:
    1; method B: the sensor state's change rate). ``obstacle_q_moved`` is the
    mean ``|Q(s, a) - q_init|`` over the right- and left-obstacle rows after
    the level's training: how far learning has moved those rows off their
    optimistic start.
    """
    eps, evals = out["episodes"], out["evals"]
    rows = []
    for level in cfg.levels:
        e = eps[eps.level == level]
        tail = e.tail(min(cfg.tail, len(e)))
        ev = evals[evals.level == level]
        greedy = float((ev.outcome == "success").mean()) if len(ev) else float("nan")
        succ = e[e.outcome == "success"]
        rows.append(
            {
                "level": level,
                "episodes": len(e),
                "successes": int((e.outcome == "success").sum()),
                "collisions": int((e.outcome == "collision").sum()),
                "timeouts": int((e.outcome == "timeout").sum()),
                "first_success_episode": int(succ.level_episode.iloc[0]) if len(succ) else None,
                f"success_rate_last_{len(tail)}": float((tail.outcome == "success").mean()),
                "greedy_success_rate": greedy,
                "greedy_mean_ticks_success": float(ev[ev.outcome == "success"].ticks.mean())
                if (ev.outcome == "success").any()
                else None,
                "solved": bool(greedy >= cfg.solved_rate),
                "decisions_per_tick": float(e.decisions.sum() / max(int(e.ticks.sum()), 1)),
                "obstacle_q_moved": float(np.abs(out["q_levels"][level][1:3] - cfg.q_init).mean()),
            }
        )
    return pd.DataFrame(rows)


def _replicates(cfg: MazeConfig, first: pd.DataFrame, progress: Progress | None) -> pd.DataFrame:
    """The per-level summary over root seeds ``seed .. seed + replicates - 1``.

    ``first`` is the summary of ``cfg.seed`` (already trained for the plots).
    """
    frames = [first.assign(seed=cfg.seed)]
    for k in range(1, cfg.replicates):
        rcfg = dataclasses.replace(cfg, seed=cfg.seed + k)

        def seed_progress(done: int, total: int, what: str, s: int = rcfg.seed) -> None:
            if progress is not None:
                progress(done, total, f"seed {s}: {what}")

        frames.append(
            _level_summary(rcfg, train_curriculum(rcfg, seed_progress)).assign(seed=rcfg.seed)
        )
    cols = ["seed", "level", "successes", "collisions", "timeouts", "greedy_success_rate"]
    cols += ["solved", "decisions_per_tick", "obstacle_q_moved"]
    return pd.concat(frames, ignore_index=True)[cols]


def _bands_table(eps: pd.DataFrame) -> pd.DataFrame:
    rows = []
    for (level, band), g in eps.groupby(["level", "band"], sort=True):
        rows.append(
            {
                "level": int(level),
                "band": int(band),
                "episodes": f"{int(g.level_episode.min())}-{int(g.level_episode.max())}",
                **{o: int((g.outcome == o).sum()) for o in OUTCOMES},
                "mean_reward": float(g.reward.mean()),
            }
        )
    return pd.DataFrame(rows)


def _level_lines(ax: Any, eps: pd.DataFrame) -> None:
    for level, g in eps.groupby("level", sort=False):
        start = int(g.episode.min())
        if start > 1:
            ax.axvline(start - 0.5, color="grey", lw=0.8, ls=":")
        ax.text(start, 1.0, f" level {level}", transform=ax.get_xaxis_transform(), va="top")


def _figures(cfg: MazeConfig, out: dict[str, Any]) -> dict[str, bytes]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FixedLocator, NullLocator

    from whsim.envs.maze import ACTION_NAMES, draw_maze
    from whsim.experiments.base import figure_png
    from whsim.experiments.navlab import rolling

    eps = out["episodes"]
    x = eps.episode.to_numpy()
    figs: dict[str, bytes] = {}
    fig_no = {"A": (6, 7, 8), "B": (9, 10, 11)}[cfg.method]

    fig, ax = plt.subplots(figsize=(8, 4))
    ax.plot(x, eps.reward, color="tab:orange", lw=1, label="total reward")
    ax.plot(x, rolling(eps.reward.to_numpy(), 10), "b--", lw=1.3, label="moving average (10)")
    ax.set_yscale("symlog", linthresh=1000)
    # Ticks only at 0 and +-10^k outside the linear band, so the labels never overlap.
    top = max(float(np.abs(eps.reward).max()), 1000.0)
    decades = [10.0**k for k in range(3, int(np.ceil(np.log10(top))) + 1)]
    ax.yaxis.set_major_locator(FixedLocator([-d for d in decades[::-1]] + [0.0] + decades))
    ax.yaxis.set_minor_locator(NullLocator())
    ax.set_xlabel("episode")
    ax.set_ylabel("total reward (symlog)")
    ax.set_title(f"Method {cfg.method} rewards (seed 004 Fig. {fig_no[0]})")
    _level_lines(ax, eps)
    ax.legend(loc="lower right")
    figs["rewards"] = figure_png(fig)

    fig, ax = plt.subplots(figsize=(8, 4))
    ax.plot(x, np.maximum(eps.max_dq.to_numpy(), 1e-12), color="tab:purple", lw=1)
    ax.set_yscale("log")
    ax.set_xlabel("episode")
    ax.set_ylabel("largest |change of Q| in the episode")
    ax.set_title(f"Method {cfg.method} maximum Q value changes (seed 004 Fig. {fig_no[1]})")
    _level_lines(ax, eps)
    figs["max_q_change"] = figure_png(fig)

    fig, ax = plt.subplots(figsize=(8, 4))
    styles = {"collision": ("red", "-"), "timeout": ("blue", ":"), "success": ("green", "--")}
    for o in OUTCOMES:
        c, ls = styles[o]
        label = {"collision": "collisions", "timeout": "timeouts", "success": "successes"}[o]
        ax.plot(x, (eps.outcome == o).cumsum(), color=c, ls=ls, lw=1.5, label=label)
    ax.set_xlabel("episode")
    ax.set_ylabel("cumulative count")
    ax.set_title(f"Method {cfg.method} occurrences (seed 004 Fig. {fig_no[2]})")
    _level_lines(ax, eps)
    ax.legend(loc="upper left", bbox_to_anchor=(0.0, 0.92))
    figs["occurrences"] = figure_png(fig)

    q_right = out["q_right"]
    n = len(cfg.levels)
    fig, axes = plt.subplots(1, n, figsize=(4.2 * n + 2.0, 4.2), squeeze=False)
    cmap = plt.get_cmap("tab20")
    for ax, level in zip(axes[0], cfg.levels, strict=True):
        mask = (eps.level == level).to_numpy()
        xs = eps.level_episode.to_numpy()[mask]
        for a in range(q_right.shape[1]):
            ls = "-" if a < 7 else "--"
            ax.plot(xs, q_right[mask, a], color=cmap(a), ls=ls, lw=1.2, label=ACTION_NAMES[a])
        ax.set_xlabel(f"level {level} episode")
        ax.set_title(f"level {level}")
    axes[0][0].set_ylabel("Q(right obstacle, a)")
    axes[0][-1].legend(fontsize=7, ncol=1, loc="center left", bbox_to_anchor=(1.02, 0.5))
    fig.suptitle(
        f"Method {cfg.method}: action values in state 'right obstacle' (seed 004 Fig. 12)",
        fontsize=11,
    )
    figs["right_obstacle_q"] = figure_png(fig)

    fig, axes = plt.subplots(1, n, figsize=(4.5 * n, 4.5), squeeze=False)
    ends = _band_ends(cfg.episodes, cfg.bands)
    for ax, level in zip(axes[0], cfg.levels, strict=True):
        draw_maze(ax, level)
        lo = 1
        for b, end in enumerate(ends):
            path = out["paths"].get((level, b))
            if path is None:
                continue
            colour = BAND_COLOURS[b] if b < len(BAND_COLOURS) else plt.get_cmap("viridis")(b / 9)
            ax.plot(
                path[:, 0], path[:, 1], color=colour, lw=1.4, label=f"ep {end + 1} ({lo}-{end + 1})"
            )
            lo = end + 2
        ax.set_title(f"level {level}")
        ax.legend(fontsize=7, loc="best")
    fig.suptitle(f"Method {cfg.method}: last episode of each band (seed 004 Fig. 13)", fontsize=11)
    figs["trajectories"] = figure_png(fig)
    return figs


def run(config: MazeConfig, progress: Progress) -> ExperimentReport:
    """Run the experiment (see the module docstring)."""
    from whsim.envs.maze import (
        ACTION_NAMES,
        ACTIONS,
        BODY_RADIUS,
        DT,
        LEVEL_PARAMS,
        SENSOR_AIM_DEG,
        SENSOR_MOUNT_DEG,
        SENSOR_RAYS,
        STATE_NAMES,
        WHEEL_BASE,
        make_maze,
    )

    t0 = time.perf_counter()
    cfg = config
    out = train_curriculum(cfg, progress)
    eps, evals = out["episodes"], out["evals"]
    levels = _level_summary(cfg, out)
    robust = _replicates(cfg, levels, progress)
    bands = _bands_table(eps)
    figs = _figures(cfg, out)
    solved = [int(r.level) for r in levels.itertuples() if r.solved]
    seed_claim = {"A": "solves maze 1 only", "B": "solves all three mazes"}[cfg.method]
    seed_solves = {"A": {1}, "B": {1, 2, 3}}[cfg.method]
    seed_vs = pd.DataFrame(
        [
            {
                "level": int(r.level),
                "seed 004": "solved" if r.level in seed_solves else "not solved",
                "measured": (
                    f"{'solved' if r.solved else 'not solved'}: greedy "
                    f"{100 * r.greedy_success_rate:.0f}% success, "
                    f"{r.successes}/{r.episodes} training successes"
                ),
                "agrees": bool(r.solved == (r.level in seed_solves)),
                f"solved over {cfg.replicates} seeds": (
                    f"{int(robust[robust.level == r.level].solved.sum())}/{cfg.replicates}"
                ),
            }
            for r in levels.itertuples()
        ]
    )
    by_level = robust.groupby("level", sort=False)
    robust_text = "; ".join(
        f"level {lv} solved with {int(g.solved.sum())}/{len(g)} seeds "
        f"(greedy success {100 * g.greedy_success_rate.mean():.0f}% on average)"
        for lv, g in by_level
    )
    params = pd.DataFrame(
        [{"level": lv, **vars(LEVEL_PARAMS[(cfg.method, lv)])} for lv in cfg.levels]
    )
    table_name = f"Table {'I' if cfg.method == 'A' else 'II'} values used"
    if cfg.alpha_table not in ("own", cfg.method):
        params["alpha_ini"] = [LEVEL_PARAMS[(cfg.alpha_table, lv)].alpha_ini for lv in cfg.levels]
        other = "I" if cfg.alpha_table == "A" else "II"
        table_name += f", with alpha_ini from Table {other} (alpha_table={cfg.alpha_table})"
    actions = pd.DataFrame(
        [
            {"action": i, "name": n, "v_left_m_s": vl, "v_right_m_s": vr}
            for i, (n, vl, vr) in enumerate(ACTIONS)
        ]
    )
    qdf = pd.DataFrame(out["q"], columns=list(ACTION_NAMES))
    qdf.insert(0, "state", list(STATE_NAMES))
    wall = time.perf_counter() - t0
    total_ticks = int(eps.ticks.sum())
    summary = (
        f"Method {cfg.method}, curriculum over levels {', '.join(map(str, cfg.levels))}, "
        f"{cfg.episodes} training episodes per level ({total_ticks} control periods), "
        f"then {cfg.eval_episodes} greedy episodes per level. Solved (greedy success >= "
        f"{cfg.solved_rate:.0%}): {', '.join(map(str, solved)) or 'none'}. "
        f"Seed 004: method {cfg.method} {seed_claim}. "
        + " ".join(
            f"Level {r.level}: {r.successes} successes, {r.collisions} collisions, "
            f"{r.timeouts} timeouts in training; greedy {100 * r.greedy_success_rate:.0f}%."
            for r in levels.itertuples()
        )
        + f" Over root seeds {cfg.seed}..{cfg.seed + cfg.replicates - 1}: {robust_text}."
        + f" Wall time {wall:.0f} s."
    )
    mazes = ", ".join(f"level {lv} {make_maze(lv).length:.1f} m" for lv in cfg.levels)
    setup = (
        f"Kinematic model (not V-REP): robot disc radius {BODY_RADIUS} m, wheel base "
        f"{WHEEL_BASE} m, unicycle integration every dt = {DT} s. Mazes ({mazes}) are wall "
        "segments 0.5 m apart. Two binary IR sensors on the rim at +-"
        f"{SENSOR_MOUNT_DEG:g} degrees, aimed +-{SENSOR_AIM_DEG:g} degrees, 20 degree cone "
        f"cast as {SENSOR_RAYS} rays, 20 cm range -> 4 states. 14 actions (table below). "
        f"Random initial heading error up to theta = {cfg.theta_deg:g} degrees. "
        "Rewards: -1 per control period; the terminal period gets the level's success, "
        "collision or timeout value from Table I (method A) or II (method B), which win over "
        "Eq. 4 where they differ. Timeouts truncate (bootstrap); success and collision "
        "terminate.\n\n"
        f"Learning: one dense 4 x 14 Q table (QLearner) initialised optimistically to "
        f"{cfg.q_init:g} and carried over the levels; gamma = {cfg.gamma} per control period "
        "(method B: gamma^k for an action held k periods, return sum gamma^i r_i); "
        f"alpha = alpha_ini / (1 + {cfg.update_increment:g} n(s, a)) (Eq. 7, the count "
        "carried over levels); epsilon = epsilon_ini * 0.99^n_ep (Eq. 8, n_ep counts all "
        "episodes so far); alpha_ini and epsilon_ini switch to the level's table values "
        "when the level starts. Method "
        + (
            "A: a new epsilon-greedy action and update every control period."
            if cfg.method == "A"
            else "B: a new action only when the sensor state changes (or the episode ends); "
            + (
                "one SMDP update per held action."
                if cfg.b_update == "smdp"
                else "a one-step update every tick while the action is held (b_update=tick)."
            )
        )
    )
    sections = [
        Section(
            "Setup",
            setup,
            tables=[
                ("level_params", params, table_name),
                ("actions", actions, "The 14 actions (wheel ground speeds, chosen)"),
            ],
        ),
        Section(
            "Seed 004 against this run",
            "Solved = greedy (epsilon 0, no learning) success rate over the evaluation episodes "
            f"after the level's training >= {cfg.solved_rate:.0%}. The plots below are root "
            f"seed {cfg.seed}; the replicates table trains the same curriculum from "
            f"{cfg.replicates} root seeds.\n\n"
            "Diagnostics per level: decisions_per_tick is how often a new action was chosen "
            "(method A always 1; method B the rate at which the sensor state changed), and "
            "obstacle_q_moved the mean |Q(s, a) - q_init| of the right- and left-obstacle rows "
            "after the level: how far learning has moved the rows that steer away from walls "
            "off their optimistic start. Under method B each decision gets one update at the "
            "Table II learning rate, which is 8-10 times smaller than Table I's.",
            tables=[
                ("seed_vs_measured", seed_vs, "Seed 004's result and ours"),
                ("levels", levels, "Per level"),
                ("replicates", robust, "Per level and root seed (robustness)"),
            ],
        ),
        Section(
            "Learning curves (Figs. 6-11)",
            tables=[("bands", bands, "Occurrences per episode band")],
            figures=[
                ("rewards", figs["rewards"], "Total reward per episode and moving average"),
                ("max_q_change", figs["max_q_change"], "Largest change of Q per episode"),
                ("occurrences", figs["occurrences"], "Cumulative collisions, timeouts, successes"),
            ],
        ),
        Section(
            "Right-obstacle action values (Fig. 12)",
            figures=[
                ("right_obstacle_q", figs["right_obstacle_q"], "Q(right obstacle, a) per episode")
            ],
            tables=[("q_table", qdf, "Final Q table")],
        ),
        Section(
            "Navigation evolution (Fig. 13)",
            "Red, orange, yellow, green: the last episode of the 1st, 2nd, 3rd, 4th band.",
            figures=[("trajectories", figs["trajectories"], "Trajectories per episode band")],
        ),
        Section(
            "Episodes",
            tables=[
                ("episodes", eps, "Per training episode"),
                ("evals", evals, "Greedy evaluation episodes"),
            ],
        ),
    ]
    return ExperimentReport(
        name="maze",
        title=f"Maze lab: two-IR-sensor Q-learning, method {cfg.method} (seed 004)",
        seeds_doc="seed 004 (Q-learning obstacle avoidance), sections IV-V, Tables I-II, "
        "Eqs. 4, 7, 8, Figs. 6-13",
        config=cfg,
        seeds={
            "root": cfg.seed,
            "learner": "SeedSequence(seed).spawn(2)[0]",
            "envs": "SeedSequence(seed).spawn(2)[1].generate_state(2 * levels): "
            "(training, evaluation) reset seed of each level's first episode",
        },
        summary=summary,
        sections=sections,
        wall_seconds=time.perf_counter() - t0,
    )


EXPERIMENT = Experiment(
    name="maze",
    summary="Seed 004's maze lab: 2 IR sensors, 14 actions, Q-learning method A or B (Figs 6-13)",
    config_cls=MazeConfig,
    run=run,
    quick={"levels": (1, 2), "episodes": 12, "eval_episodes": 2},
)
