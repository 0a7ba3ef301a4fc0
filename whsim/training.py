"""Training seed 000's Double-DQN super-agent (methods m1 ... m5): the work behind ``whsim train``.

``whsim train SCENARIO --method m1 --steps N --out DIR`` trains on
:class:`~whsim.envs.dispatch.DispatchEnv` episodes (slices of training days,
``--episode-steps`` ticks from the start of a day) and writes, in ``DIR``:

* ``model.pt``: the trained model (``--policy ddqn-m1:model=DIR/model.pt``);
* ``checkpoint.pt``: networks, optimiser, replay buffer, counters, every
  random state (exploration, replay, torch, the env's day draws) and the log
  position, written atomically between episodes: at the first episode end
  after every ``--checkpoint-every`` steps, at the end, and on Ctrl-C (exit
  130) when it falls between episodes (else the last one stays). ``--resume``
  continues from it up to ``--steps``, bit for bit: same weights and same
  ``log.csv`` as a run never stopped (see :func:`train_superagent`). The
  replay buffer's rows live beside it in ``checkpoint.replay/``, chunk files
  named by their content, of which a checkpoint rewrites only those with
  slots added since the last one (a few MB instead of the whole ~124 MB
  buffer; :class:`~policies.learning.replay.ReplayChunkFiles`): copy or move
  the two together;
* ``log.csv``: :class:`~policies.learning.logger.TrainLogger`-style rows
  (``kind`` step / episode / eval; TensorBoard under ``DIR/tb`` when
  installed); ``--resume`` appends to it;
* ``eval.csv``: every ``--eval-every`` steps the greedy agent runs the
  held-out days ``1..--eval-days`` in the engine (``--eval-horizon`` steps
  each, default the scenario's whole day): orders fulfilled and distance;
* ``report.md`` with ``learning_curve.png``: returns, evaluation orders and
  the ``asnas-swap`` reference on the same days.

Defaults: :data:`~policies.learning.branching.SUPERAGENT_CONFIG`.
"""

from __future__ import annotations

import json
import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from whsim.errors import WhsimError

__all__ = [
    "TrainResult",
    "TrainSettings",
    "evaluate_agent",
    "loaded_behaviour",
    "train_superagent",
    "write_report",
]

LOG_EXTRA = ("eval_orders", "eval_distance")


@dataclass
class TrainSettings:
    """What ``whsim train`` does (one field per option)."""

    scenario: str
    method: str = "m1"
    steps: int = 100_000
    out: Path = Path("models/train")
    seed: int = 0
    resume: bool = False
    eval_every: int = 0
    episode_steps: int = 1_000
    obs: str = "flat"
    eval_days: int = 1
    eval_horizon: int | None = None
    checkpoint_every: int = 10_000
    log_every: int = 1_000
    overrides: dict[str, Any] = field(default_factory=dict)


@dataclass
class TrainResult:
    """What a training run produced."""

    steps: int
    episodes: list[dict[str, Any]]
    evals: list[dict[str, Any]]
    steps_per_sec: float
    out: Path
    interrupted: bool = False
    resume_step: int | None = None
    """The step ``checkpoint.pt`` holds (where ``--resume`` continues)."""


TRAINING_ROOT = Path("reports") / "training"
"""Where ``whsim train`` writes by default (relative to the working folder)."""

REPLAY_FOLDER = "checkpoint.replay"
"""Beside ``checkpoint.pt``: its replay buffer, as chunk files rewritten only where
they changed (:class:`~policies.learning.replay.ReplayChunkFiles`)."""

SHORT_EVAL_HORIZON = 3_600
"""Steps of an evaluation day for a small budget: one hour at the seed's 1 s per step."""


def default_train_dir(scenario: str, method: str) -> Path:
    """``reports/training/<scenario>/<method>``: ``whsim train``'s folder without ``--out``.

    Beside the run reports (``reports/runs``) rather than in the working
    folder's ``models/``, so a trial run leaves nothing untracked at the top
    of a project. The scenario part is the file stem of a YAML path or the
    shipped name, as a slug (see :func:`whsim.report.compare.scenario_slug`).
    """
    from whsim.report.compare import scenario_slug

    return TRAINING_ROOT / scenario_slug(Path(scenario).stem) / scenario_slug(method)


def default_eval_horizon(steps: int, horizon: int) -> int:
    """Steps per evaluation day suited to a training budget of ``steps``.

    An evaluation day costs about as many agent decisions as it has steps,
    so a full 64,800-step day after a 2,000-step run takes many times the
    training itself (49 s for a 2,000-step ``train``). The day is as long as
    the budget, at least :data:`SHORT_EVAL_HORIZON` (an hour, enough orders
    to score) and at most the scenario's ``horizon``: 100,000 steps (the
    default) evaluate on a whole day.

    Args:
        steps: The training budget (env steps or transitions).
        horizon: The scenario's steps per day.
    """
    return int(min(horizon, max(SHORT_EVAL_HORIZON, steps)))


def eval_plan(eval_days: int, eval_horizon: int, horizon: int, step_seconds: float) -> str:
    """One line that says what the evaluation will cost, for the CLI's output."""
    if not eval_days:
        return "no held-out evaluation (--eval-days 0)"
    hours = eval_horizon * step_seconds / 3600.0
    whole = " (a whole day)" if eval_horizon >= horizon else f" of the day's {horizon:,}"
    days = "1 held-out day" if eval_days == 1 else f"{eval_days} held-out days"
    return f"evaluating on {days} of {eval_horizon:,} steps ({hours:g} h){whole}"


def _eval_scenario(scn: Any, horizon: int | None) -> Any:
    return scn if horizon is None else scn.model_copy(update={"horizon": int(horizon)})


def evaluate_agent(agent: Any, scenario: Any, days: int, horizon: int | None = None) -> dict:
    """Greedy super-agent days ``1..days`` in the engine: mean orders and distance per day."""
    return _evaluate(agent, scenario, days, horizon)[0]


def _evaluate(
    agent: Any, scenario: Any, days: int, horizon: int | None, behaviour: bool = False
) -> tuple[dict, Any]:
    """:func:`evaluate_agent`, and with ``behaviour`` day 1's :func:`loaded_behaviour` table.

    The table comes from the same engine day as the scores (its navigator
    records where loaded robots are and moves them as the plain one does),
    so the end of a training run simulates day 1 once, not twice.
    """
    from policies.dispatch.superagent import _method_class as method_class
    from whsim.engine import DayEngine

    scn = _eval_scenario(scenario, horizon)
    days_run, table = [], None
    for day in range(1, int(days) + 1):
        d = method_class(agent.method).from_agent(agent)
        nav = _tracing_navigator(int(scn.fleet.robots))
        days_run.append(DayEngine(scn, day, d, nav, skip_idle=False).run())
        if behaviour and day == 1:
            table = _behaviour_table(nav, days_run[0])
    return _day_means(days_run, "eval_"), table


def loaded_behaviour(agent: Any, scenario: Any, day: int = 1, horizon: int | None = None) -> Any:
    """Where the greedy super-agent's robots are while they carry an order (one engine day).

    Seed 000 reports that method 3's robots "learned to hold an order near the
    entrance and never deliver"; this table shows it (or not) for any method.
    Per robot: share of ticks loaded, mean BFS distance to the nearest entrance
    while loaded, share of loaded ticks within 2 cells of an entrance, and
    orders delivered.

    Returns:
        A pandas frame, one row per robot.
    """
    from policies.dispatch.superagent import _method_class as method_class
    from whsim.engine import DayEngine

    scn = _eval_scenario(scenario, horizon)
    nav = _tracing_navigator(int(scn.fleet.robots))
    dispatcher = method_class(agent.method).from_agent(agent)
    return _behaviour_table(nav, DayEngine(scn, day, dispatcher, nav, skip_idle=False).run())


def _tracing_navigator(n: int) -> Any:
    """The ``superagent`` navigator, also counting where loaded robots are (per robot)."""
    from policies.dispatch.superagent import SuperAgentNavigator
    from whsim.world import NO_ORDER

    class _Tracing(SuperAgentNavigator):
        def moves(self, view: Any, goals: np.ndarray) -> np.ndarray:
            loaded = view.robot_load != NO_ORDER
            self.ticks += 1
            self.loaded_ticks += loaded
            d = view.layout.entrance_distance[view.robot_cell]
            self.loaded_dist += np.where(loaded, d, 0)
            self.near += loaded & (d <= 2)
            return super().moves(view, goals)

    nav = _Tracing()
    nav.ticks, nav.loaded_ticks = 0, np.zeros(n, dtype=np.int64)
    nav.loaded_dist, nav.near = np.zeros(n), np.zeros(n, dtype=np.int64)
    return nav


def _behaviour_table(nav: Any, result: Any) -> Any:
    """:func:`loaded_behaviour`'s frame from a day driven by :func:`_tracing_navigator`."""
    import pandas as pd

    loaded = np.maximum(nav.loaded_ticks, 1)
    return pd.DataFrame(
        {
            "robot": np.arange(1, len(nav.loaded_ticks) + 1),
            "share_of_ticks_loaded": nav.loaded_ticks / max(nav.ticks, 1),
            "mean_entrance_distance_loaded": np.where(
                nav.loaded_ticks > 0, nav.loaded_dist / loaded, np.nan
            ),
            "share_loaded_within_2_cells": np.where(
                nav.loaded_ticks > 0, nav.near / loaded, np.nan
            ),
            "pickups": result.pickups,
            "delivered": result.fulfilled,
        }
    )


def _day_means(days: list, prefix: str) -> dict[str, float]:
    """Mean orders and distance per day, in total and per robot (``robot_1`` ...)."""
    fulfilled = np.mean([d.fulfilled for d in days], axis=0)
    distance = np.mean([d.distance for d in days], axis=0)
    out = {f"{prefix}orders": float(fulfilled.sum()), f"{prefix}distance": float(distance.sum())}
    out[f"{prefix}pickups"] = float(np.mean([d.pickups.sum() for d in days]))
    for i, (f, dist) in enumerate(zip(fulfilled, distance, strict=True)):
        out[f"orders_robot_{i + 1}"] = float(f)
        out[f"distance_robot_{i + 1}"] = float(dist)
    return out


def _baseline(scenario: Any, days: int, horizon: int | None) -> dict[str, float]:
    from whsim.engine import simulate_day

    scn = _eval_scenario(scenario, horizon)
    return _day_means([simulate_day(scn, k, "asnas-swap") for k in range(1, days + 1)], "")


def train_superagent(
    s: TrainSettings, progress: Callable[[int, int, float, float], None] | None = None
) -> TrainResult:
    """Train (or resume) a super-agent per ``s``; see the module docstring.

    ``progress(step, total, steps_per_sec, recent_return)`` is called every
    250 steps and at the end.

    **Exact resume.** ``checkpoint.pt`` is written only between episodes (at
    the first episode end at or after every ``checkpoint_every`` steps, at the
    start, at the end and on Ctrl-C when it falls there), where the env holds
    no state but its day generator: the checkpoint keeps that generator's
    state with the agent's (networks, optimiser, replay buffer, random states,
    counters), the episodes and evaluations so far and the byte length of
    ``log.csv``. ``s.resume`` cuts ``log.csv`` back to that length, appends,
    and ends with the same weights and log as an uninterrupted run.

    Raises:
        WhsimError: Bad settings; with ``s.resume``, a checkpoint that is
            missing or unreadable (:class:`~whsim.errors.ModelFileError`), of
            another method, scenario or observation, or trained with another
            seed, episode length or config.
        KeyboardInterrupt: Re-raised after writing ``model.pt`` and the report,
            with ``exc.result`` attached (its ``resume_step`` is where
            ``--resume`` continues).
    """
    from policies.learning.branching import SUPERAGENT_CONFIG, SuperAgent
    from policies.learning.logger import LOG_FIELDS, AppendLog, TrainLogger
    from policies.learning.replay import ReplayChunkFiles
    from whsim.atomic import atomic_write_bytes
    from whsim.envs.dispatch import DispatchEnv
    from whsim.modelfile import write_sidecar
    from whsim.scenario import load_scenario

    if s.method not in ("m1", "m2", "m3", "m4", "m5"):
        raise WhsimError(f"--method: must be one of m1, m2, m3, m4, m5, got {s.method!r}")
    if s.obs not in ("flat", "grid"):
        raise WhsimError(f"--obs: must be flat or grid, got {s.obs!r}")
    scn = load_scenario(s.scenario)
    out = Path(s.out)
    out.mkdir(parents=True, exist_ok=True)
    ckpt_path = out / "checkpoint.pt"
    env = DispatchEnv(scn, s.method, episode_steps=s.episode_steps, obs=s.obs)
    space = env.action_space
    heads = [int(n) for n in (space.nvec if hasattr(space, "nvec") else [space.n])]
    try:
        config = replace(SUPERAGENT_CONFIG, seed=int(s.seed), **s.overrides)
    except (TypeError, ValueError) as exc:
        raise WhsimError(f"train config: {exc}") from exc
    episodes: list[dict[str, Any]] = []
    evals: list[dict[str, Any]] = []
    log_at: int | None = None
    replay_files = ReplayChunkFiles(out / REPLAY_FOLDER)
    if s.resume:
        data = _read_superagent_checkpoint(ckpt_path, s, scn.name, heads, config)
        agent = SuperAgent.from_state(data, ckpt_path)
        # The chunk files this checkpoint names hold the buffer as loaded.
        replay_files.adopt(data["replay"].get("replay_chunks", {}), agent.buffer)
        extra = data["extra"]
        episodes = list(extra.get("episodes", []))
        evals = list(extra.get("evals", []))
        log_at = int(extra["log_bytes"])
        env.np_random = np.random.Generator(np.random.PCG64())
        env.np_random.bit_generator.state = dict(extra["env_rng"])
    else:
        body = "cnn" if s.obs == "grid" else "mlp"
        agent = SuperAgent(
            env.observation_space.shape,
            heads,
            config,
            body=body,
            method=s.method,
            obs=s.obs,
            obs_schema=env.obs_schema,
        )
        # What env.reset(seed=cfg.seed) seeds; the first reset draws the first day.
        from gymnasium.utils import seeding

        env.np_random, _ = seeding.np_random(int(agent.config.seed))
    eps_at = agent.epsilon_schedule(s.steps)
    split = s.method != "m4"
    fields = (*LOG_FIELDS, *LOG_EXTRA)
    csv_log = AppendLog(out / "log.csv", fields, resume_at=log_at)
    tb = TrainLogger(None, out / "tb")

    def log(row: dict[str, Any], step: int, kind: str) -> None:
        csv_log.log(row, kind=kind)
        tb.log(row, step=step, kind=kind)

    t = agent.num_steps
    saved_at = t if s.resume else -1

    def save_checkpoint() -> None:
        # Only between episodes: the env is then just its day generator.
        nonlocal saved_at
        extra = {
            "episodes": episodes,
            "evals": evals,
            "settings": _settings_json(s),
            "env_rng": env.np_random.bit_generator.state,
            "log_bytes": csv_log.tell(),
        }
        data = agent.to_bytes(checkpoint=True, extra=extra, replay_files=replay_files)
        atomic_write_bytes(ckpt_path, data)
        replay_files.commit()
        saved_at = t

    def save_model() -> None:
        extra = {"settings": _settings_json(s)}
        atomic_write_bytes(out / "model.pt", agent.to_bytes(extra=extra))
        write_sidecar(out / "model.pt", scenario=scn.name, method=s.method)

    every = max(int(s.checkpoint_every), 1)
    next_ckpt = (t // every + 1) * every if s.resume else 0
    recent: deque[float] = deque(maxlen=20)
    recent.extend(e["return"] for e in episodes[-20:])
    start_step = t
    started = time.perf_counter()
    sps = 0.0
    between = True  # no episode running: the next step starts one with env.reset()
    ep_return, ep_len = 0.0, 0
    obs = None
    behaviour = None  # the final model's day-1 behaviour table, from its last evaluation
    try:
        while t < s.steps:
            if between:
                if t >= next_ckpt:
                    save_checkpoint()
                    next_ckpt = (t // every + 1) * every
                obs, _ = env.reset()
                between = False
            epsilon = eps_at(t)
            action = agent.act(obs, epsilon)
            raw, reward, terminated, truncated, info = env.step(action if split else action[0])
            agent.observe(obs, action, float(reward), raw, terminated, truncated)
            obs = raw
            ep_return += float(reward)
            ep_len += 1
            t += 1
            # The clock is read only for a row or a progress call that shows it.
            if t % s.log_every == 0 or terminated or truncated or t % 250 == 0 or t == s.steps:
                sps = (t - start_step) / max(time.perf_counter() - started, 1e-9)
            if t % s.log_every == 0:
                row = {
                    "step": t,
                    "episode": len(episodes),
                    "td_loss": agent.last_loss,
                    "mean_q": agent.last_mean_q,
                    "epsilon": epsilon,
                    "steps_per_sec": sps,
                }
                log(row, step=t, kind="step")
            if terminated or truncated:
                record = {
                    "episode": len(episodes),
                    "step": t,
                    "return": ep_return,
                    "length": ep_len,
                    "orders": int(info["orders"]),
                    "td_loss": agent.last_loss,
                    "mean_q": agent.last_mean_q,
                    "epsilon": epsilon,
                    "steps_per_sec": sps,
                }
                episodes.append(record)
                recent.append(ep_return)
                log(record, step=t, kind="episode")
                between = True
                ep_return, ep_len = 0.0, 0
            if s.eval_every and s.eval_days and t % s.eval_every == 0:
                scores, table = _evaluate(agent, scn, s.eval_days, s.eval_horizon, t == s.steps)
                behaviour = table if table is not None else behaviour
                ev = {"step": t, **scores}
                evals.append(ev)
                log(ev, step=t, kind="eval")
            if progress is not None and (t % 250 == 0 or t == s.steps):
                progress(t, s.steps, sps, float(np.mean(recent)) if recent else math.nan)
    except KeyboardInterrupt as exc:
        if t > start_step:
            sps = (t - start_step) / max(time.perf_counter() - started, 1e-9)
        if between and saved_at != t:
            save_checkpoint()  # stopped between episodes: resumable right here
        save_model()
        csv_log.close()
        tb.close()
        result = TrainResult(agent.num_steps, episodes, evals, sps, out, interrupted=True)
        result.resume_step = saved_at
        write_report(result, s, scn, agent)
        exc.result = result  # type: ignore[attr-defined]
        raise
    if s.eval_days and (not evals or evals[-1]["step"] != t):
        scores, behaviour = _evaluate(agent, scn, s.eval_days, s.eval_horizon, behaviour=True)
        evals.append({"step": t, **scores})
    if between:
        save_checkpoint()  # else the last checkpoint stays, at the last episode boundary
    save_model()
    csv_log.close()
    tb.close()
    result = TrainResult(t, episodes, evals, sps, out, resume_step=saved_at)
    write_report(result, s, scn, agent, behaviour)
    return result


def _read_superagent_checkpoint(
    path: Path, s: TrainSettings, scenario: str, heads: list[int], config: Any
) -> dict[str, Any]:
    """The checkpoint dict ``s.resume`` continues, checked to be this run's.

    Raises:
        ModelFileError: Missing, unreadable, or written before exact resume.
        WhsimError: Another scenario, method, observation, seed, episode
            length or config.
    """
    from policies.learning.branching import SuperAgent
    from policies.learning.dqn import DQNConfig
    from whsim.errors import ModelFileError

    if not path.is_file():
        raise ModelFileError(
            f"{path}: no checkpoint to resume; train without --resume first (or check --out)"
        )
    data = SuperAgent.read(path)
    extra = data.get("extra", {})
    if "replay" not in data or "env_rng" not in extra or "log_bytes" not in extra:
        raise ModelFileError(
            f"{path}: not a checkpoint this whsim can resume exactly (a model file, or "
            "written by an older version); train again without --resume"
        )
    if data.get("scenario") != scenario:
        raise WhsimError(
            f"--resume: {path} was trained on scenario {data.get('scenario')!r}, not "
            f"{scenario!r}; resume it on its own scenario or pick another --out"
        )
    if data.get("method") != s.method or list(data.get("heads", [])) != heads:
        raise WhsimError(
            f"--resume: {path} is method {data.get('method')!r} with heads "
            f"{data.get('heads')}; this run is {s.method!r} with {heads}"
        )
    settings = extra.get("settings", {})
    theirs = {"obs": data.get("obs"), "episode_steps": settings.get("episode_steps")}
    diff = [
        f"--{k.replace('_', '-')} {theirs[k]} (this run {v})"
        for k, v in (("obs", s.obs), ("episode_steps", s.episode_steps))
        if theirs[k] != v
    ]
    try:
        trained = replace(DQNConfig.from_dict(data["config"]), double=True)
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelFileError(f"{path}: incompatible super-agent checkpoint: {exc}") from exc
    mine = replace(config, double=True)
    diff += [
        f"{k}={getattr(trained, k)!r} (this run {getattr(mine, k)!r})"
        for k in trained.to_dict()
        if getattr(trained, k) != getattr(mine, k)
    ]
    if diff:
        raise WhsimError(
            f"--resume: {path} was trained with {', '.join(diff)}; pass the same options "
            "(e.g. --seed) to resume it exactly, or train without --resume"
        )
    return data


def _settings_json(s: TrainSettings) -> dict[str, Any]:
    # Not "resume": a resumed run's files must equal an uninterrupted run's.
    d = {k: v for k, v in vars(s).items() if k not in ("overrides", "resume")}
    d["out"] = str(d["out"])
    d["overrides"] = dict(s.overrides)
    return json.loads(json.dumps(d, default=str))


def _command(s: TrainSettings) -> str:
    parts = [f"whsim train {s.scenario} --method {s.method} --steps {s.steps}"]
    parts.append(f"--out {s.out} --seed {s.seed} --episode-steps {s.episode_steps}")
    parts.append(f"--obs {s.obs} --eval-every {s.eval_every} --eval-days {s.eval_days}")
    if s.eval_horizon is not None:
        parts.append(f"--eval-horizon {s.eval_horizon}")
    if s.overrides:
        parts.append(f"(config overrides {s.overrides})")
    return " ".join(parts)


def write_report(
    result: TrainResult, s: TrainSettings, scn: Any, agent: Any, behaviour: Any = None
) -> Path:
    """``report.md``, ``learning_curve.png``, ``eval.csv`` and ``behaviour.csv`` in the run folder.

    ``behaviour``: day 1's :func:`loaded_behaviour` table for this model when
    the caller already has it (from the final evaluation); else it is run here.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import pandas as pd

    from whsim.atomic import atomic_write_bytes, atomic_write_csv, atomic_write_text
    from whsim.figures import figure_png

    out = result.out
    eps = pd.DataFrame(result.episodes)
    evs = pd.DataFrame(result.evals)
    base = _baseline(scn, max(1, s.eval_days), s.eval_horizon) if s.eval_days else {}
    baseline = base.get("orders", math.nan)
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    if len(eps):
        axes[0].plot(eps["step"], eps["return"], ".", alpha=0.4, label="episode")
        roll = eps["return"].rolling(10, min_periods=1).mean()
        axes[0].plot(eps["step"], roll, "-", label="mean of 10")
    axes[0].set_xlabel("env step")
    axes[0].set_ylabel("episode return")
    axes[0].set_title(f"{scn.name} {s.method}: training return")
    if len(eps):
        axes[0].legend(loc="best")
    if len(evs):
        axes[1].plot(evs["step"], evs["eval_orders"], "o-", label=f"ddqn-{s.method} (greedy)")
    if not math.isnan(baseline):
        axes[1].axhline(baseline, color="k", ls="--", label="asnas-swap")
    axes[1].set_xlabel("env step")
    axes[1].set_ylabel("orders fulfilled per day")
    axes[1].set_title("held-out days in the engine")
    if axes[1].get_legend_handles_labels()[0]:
        axes[1].legend(loc="best")
    atomic_write_bytes(out / "learning_curve.png", figure_png(fig))
    if len(evs):
        atomic_write_csv(out / "eval.csv", evs, index=False)
    horizon = s.eval_horizon or scn.horizon
    last = evs.iloc[-1] if len(evs) else None
    lines = [
        f"# Training report: ddqn-{s.method} on {scn.name}",
        "",
        f"Command: `{_command(s)}`",
        "",
        "Seed 000's Double-DQN super-agent (current network selects, target network "
        f"evaluates; hard target copy every {agent.config.target_update} steps), "
        f"{'joint 5^n output' if s.method == 'm4' else 'split output (one 5-way head per robot)'}"
        f", observation `{s.obs}`.",
        "",
        "| item | value |",
        "| --- | --- |",
        f"| env steps | {result.steps:,} of {s.steps:,}{' (interrupted)' if result.interrupted else ''} |",  # noqa: E501
        f"| episodes | {len(eps)} ({s.episode_steps} ticks each) |",
        f"| steps per second (this session) | {result.steps_per_sec:,.0f} |",
        f"| seed | {agent.config.seed} |",
        f"| config | `{json.dumps(agent.config.to_dict())}` |",
    ]
    if len(eps):
        tail = eps.tail(10)
        lines.append(f"| mean return, last 10 episodes | {tail['return'].mean():.3f} |")
        lines.append(f"| mean orders, last 10 episodes | {tail['orders'].mean():.2f} |")
    if last is not None:
        lines.append(
            f"| greedy orders per day (days 1..{s.eval_days}, {horizon} steps) | "
            f"{last['eval_orders']:.1f} |"
        )
        lines.append(f"| greedy distance per day | {last['eval_distance']:.0f} |")
        lines.append(
            f"| greedy pickups per day (picked up, not all delivered) | "
            f"{last.get('eval_pickups', math.nan):.1f} |"
        )
    if not math.isnan(baseline):
        lines.append(f"| asnas-swap orders per day, same days | {baseline:.1f} |")
    if last is not None and base:
        lines += [
            "",
            f"Per robot, mean of held-out days 1..{s.eval_days} ({horizon} steps each), "
            "last evaluation:",
            "",
            "| robot | orders | distance | asnas-swap orders | asnas-swap distance |",
            "| --- | --- | --- | --- | --- |",
        ]
        for i in range(1, len([k for k in base if k.startswith("orders_robot_")]) + 1):
            lines.append(
                f"| {i} | {last.get(f'orders_robot_{i}', math.nan):.1f} "
                f"| {last.get(f'distance_robot_{i}', math.nan):.0f} "
                f"| {base[f'orders_robot_{i}']:.1f} | {base[f'distance_robot_{i}']:.0f} |"
            )
    if s.eval_days:
        from whsim.report.render import markdown_table

        if behaviour is None:
            behaviour = loaded_behaviour(agent, scn, 1, s.eval_horizon)
        atomic_write_csv(out / "behaviour.csv", behaviour, index=False)
        lines += [
            "",
            f"Where loaded robots are, greedy agent, held-out day 1 ({horizon} steps; seed 000's "
            "method 3 robots held orders near the entrance and never delivered):",
            "",
            markdown_table(behaviour, float_format="%.3f"),
        ]
    lines += [
        "",
        "Seed 000 reports 34 (method 1) and 205 (method 2) orders a day against 3,119 "
        "for ASNAS with swap, after ~1M training steps.",
        "",
        "![learning curve](learning_curve.png)",
        "",
        "Files: `model.pt` (use `--policy ddqn-"
        + s.method
        + ":model="
        + str(out / "model.pt")
        + "`), `checkpoint.pt` (`--resume`), `log.csv`, `eval.csv`, `behaviour.csv`.",
        "",
    ]
    return atomic_write_text(out / "report.md", "\n".join(lines))
