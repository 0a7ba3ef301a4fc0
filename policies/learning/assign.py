"""Training of the ``ddqn`` assignment dispatcher (``whsim train SCENARIO --method assign``).

Double DQN over semi-MDP transitions (see :mod:`policies.dispatch.ddqn`): each
time a robot decides, its previous decision's transition is closed with the
features it chose then, the discounted reward since (minus the expected lost
arrivals, :attr:`~policies.dispatch.ddqn.Decision.hazard` per step), the
discount ``gamma ** dt`` and its candidate set now. The target is
``r + gamma**dt * Q_target(s', argmax_a' Q_online(s', a'))`` over the valid
candidates (the online network selects, the target network evaluates; the
target is copied every ``target_every`` updates). Robots share the network and
the reward.

Training days are ``1_000_000 + k`` (k = 1, 2, ...), ``train_horizon`` steps
each, so the evaluation days ``1..K`` are never trained on. With
``eval_every``, the greedy model is scored every that many steps on
**validation** days ``501, 502, ...`` (:data:`VALIDATION_DAY0`; neither
training nor test days) against asnas-swap on the same days, and the best
scoring model is kept as ``best.pt``. A "step" is one robot decision (one
transition).

**Exact resume.** ``checkpoint.pt`` is written atomically at every day
boundary (also before day 1), never mid-day, and holds everything the next
day depends on: both networks, Adam's state, the replay buffer (its rows, size
and write position), the minibatch generator's and torch's random states, the
step, update and day counters, the recent losses (the log's ``td_loss``), the
validation rows and the byte length of ``log.csv`` then. A training day is a
pure function of that state and its day number (the engine seeds the day, and
the dispatcher's exploration, from the day), so ``resume=True`` continues with
the next day and ends with the same weights and the same ``log.csv`` as an
uninterrupted run with the same seed and settings. Ctrl-C writes ``model.pt``
from the current weights and leaves the last day-boundary checkpoint; a resumed
run truncates ``log.csv`` to the checkpoint's length (dropping only rows of
the day it redoes) and appends.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from policies.dispatch.ddqn import (
    FEATURES,
    N_FEATURES,
    AssignConfig,
    DDQNDispatcher,
    Decision,
    QModel,
)
from policies.learning.logger import AppendLog
from whsim.errors import ModelFileError, WhsimError

__all__ = [
    "CHECKPOINT_FORMAT",
    "CHECKPOINT_VERSION",
    "LOG_COLUMNS",
    "TRAIN_DAY_BASE",
    "VALIDATION_DAY0",
    "AssignTrainer",
    "evaluate_days",
    "read_checkpoint",
    "train_assign",
]

CHECKPOINT_FORMAT = "whsim.assign-checkpoint"
"""The ``format`` field of an ``assign`` training checkpoint."""
CHECKPOINT_VERSION = 2
"""Version 2 holds the full training state (version 1 had no replay buffer)."""
LOG_COLUMNS = ("day", "step", "orders", "lost", "epsilon", "td_loss", "steps_per_sec")
"""The columns of ``log.csv`` (one row per training day)."""
_LOSS_WINDOW = 200
"""The log's ``td_loss`` is the mean of the last this many losses (all a resume needs)."""

TRAIN_DAY_BASE = 1_000_000
"""Training day k is day ``TRAIN_DAY_BASE + k`` of the scenario (never an evaluation day)."""
VALIDATION_DAY0 = 501
"""First validation day (model selection); test days are ``1..K``."""


class _Net:
    """The torch twin of :class:`QModel` (same layer layout)."""

    def __init__(self, config: AssignConfig, weights: list[np.ndarray]) -> None:
        import torch

        h = config.hidden
        self.module = torch.nn.Sequential(
            torch.nn.Linear(N_FEATURES, h),
            torch.nn.ReLU(),
            torch.nn.Linear(h, h),
            torch.nn.ReLU(),
            torch.nn.Linear(h, 1),
        )
        self.set_weights(weights)

    def set_weights(self, weights: list[np.ndarray]) -> None:
        import torch

        with torch.no_grad():
            for layer, (w, b) in zip(
                [m for m in self.module if isinstance(m, torch.nn.Linear)],
                zip(weights[0::2], weights[1::2], strict=True),
                strict=True,
            ):
                layer.weight.copy_(torch.from_numpy(np.ascontiguousarray(w.T)))
                layer.bias.copy_(torch.from_numpy(np.ascontiguousarray(b)))

    def weights(self) -> list[np.ndarray]:
        import torch

        out: list[np.ndarray] = []
        for m in self.module:
            if isinstance(m, torch.nn.Linear):
                out.append(m.weight.detach().numpy().T.copy())
                out.append(m.bias.detach().numpy().copy())
        return out


@dataclass
class _Pending:
    phi: np.ndarray
    t0: float
    ret: float = 0.0


@dataclass
class AssignTrainer:
    """Replay buffer, networks and the per-robot transition bookkeeping."""

    config: AssignConfig
    scenario_name: str = ""
    steps: int = 0
    updates: int = 0
    losses: list[float] = field(default_factory=list)

    def __post_init__(self) -> None:
        import torch

        cfg = self.config
        torch.manual_seed(cfg.seed)
        self.rng = np.random.default_rng(cfg.seed)
        w = QModel.init(cfg, self.rng)
        self.online = _Net(cfg, w)
        self.target = _Net(cfg, w)
        self.opt = torch.optim.Adam(self.online.module.parameters(), lr=cfg.lr)
        c, n = cfg.n_candidates, cfg.buffer
        self.phi = np.zeros((n, N_FEATURES), np.float32)
        self.rew = np.zeros(n, np.float32)
        self.disc = np.zeros(n, np.float32)
        self.nxt = np.zeros((n, c, N_FEATURES), np.float32)
        self.nmask = np.zeros((n, c), bool)
        self.size = 0
        self.pos = 0
        self.model = QModel(w, cfg, {})
        self._pending: dict[int, _Pending] = {}
        self._last_t = 0.0
        self._last_hazard = 0.0

    # ------------------------------------------------------------ recording
    def start_day(self) -> None:
        self._pending = {}
        self._last_t = 0.0
        self._last_hazard = 0.0

    def record(self, d: Decision) -> None:
        """The dispatcher's callback at each decision point."""
        cfg = self.config
        dt = d.time - self._last_t
        if dt > 0 and self._last_hazard > 0:
            for p in self._pending.values():
                p.ret -= (cfg.gamma ** (self._last_t - p.t0)) * self._last_hazard * dt
        self._last_t, self._last_hazard = d.time, d.hazard
        for row, robot in enumerate(d.robots.tolist()):
            p = self._pending.get(robot)
            if p is not None:
                self._store(p.phi, p.ret, cfg.gamma ** (d.time - p.t0), d.feats[row], d.mask[row])
            self._pending[robot] = _Pending(d.feats[row, d.chosen[row]].copy(), d.time)

    def _store(self, phi, ret, disc, nxt, nmask) -> None:
        i = self.pos
        self.phi[i], self.rew[i], self.disc[i] = phi, ret, disc
        self.nxt[i], self.nmask[i] = nxt, nmask
        self.pos = (i + 1) % self.config.buffer
        self.size = min(self.size + 1, self.config.buffer)
        self.steps += 1
        if self.size >= self.config.warmup and self.steps % self.config.train_every == 0:
            self._update()

    def end_day(self) -> None:
        """Close the open transitions at the horizon (terminal: no bootstrap)."""
        cfg = self.config
        for p in self._pending.values():
            nm = np.zeros(cfg.n_candidates, bool)
            self._store(p.phi, p.ret, 0.0, np.zeros((cfg.n_candidates, N_FEATURES)), nm)
        self._pending = {}

    # ------------------------------------------------------------- learning
    def _update(self) -> None:
        import torch

        cfg = self.config
        idx = self.rng.integers(0, self.size, size=cfg.batch)
        phi = torch.from_numpy(self.phi[idx])
        rew = torch.from_numpy(self.rew[idx])
        disc = torch.from_numpy(self.disc[idx])
        nxt = torch.from_numpy(self.nxt[idx])
        nmask = torch.from_numpy(self.nmask[idx])
        with torch.no_grad():
            q_on = self.online.module(nxt)[..., 0].masked_fill(~nmask, -1e9)
            best = q_on.argmax(dim=1, keepdim=True)
            v = self.target.module(nxt)[..., 0].gather(1, best)[:, 0]
            v = torch.where(nmask.any(dim=1), v, torch.zeros_like(v))
            y = rew + disc * v
        q = self.online.module(phi)[:, 0]
        loss = torch.nn.functional.smooth_l1_loss(q, y)
        self.opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.online.module.parameters(), 10.0)
        self.opt.step()
        self.updates += 1
        self.losses.append(float(loss.item()))
        if self.updates % cfg.target_every == 0:
            self.target.module.load_state_dict(self.online.module.state_dict())
        if self.updates % 50 == 0:
            self.model.weights = [w.astype(np.float32) for w in self.online.weights()]

    def sync_model(self) -> QModel:
        self.model.weights = [w.astype(np.float32) for w in self.online.weights()]
        return self.model

    def epsilon(self, step: int, total: int) -> float:
        cfg = self.config
        frac = min(step / max(cfg.eps_frac * total, 1), 1.0)
        return cfg.eps_start + frac * (cfg.eps_end - cfg.eps_start)

    # ------------------------------------------------------------------ I/O
    def model_bytes(self, scenario: str, extra: dict | None = None) -> bytes:
        from whsim import __version__

        m = self.sync_model()
        m.meta = {"scenario": scenario, "seed": self.config.seed, "whsim_version": __version__}
        return m.to_bytes(extra)

    def checkpoint_bytes(self, scenario: str, extra: dict) -> bytes:
        """The full training state (see the module docstring) as ``torch.save`` bytes.

        Take it only at a day boundary (no open transitions). Everything is a
        tensor, a list or a plain value, so ``torch.load(weights_only=True)``
        reads it back.
        """
        import io

        import torch

        n = self.size
        data = {
            "format": CHECKPOINT_FORMAT,
            "version": CHECKPOINT_VERSION,
            "config": asdict(self.config),
            "features": list(FEATURES),
            "scenario": scenario,
            "steps": self.steps,
            "updates": self.updates,
            "online": self.online.module.state_dict(),
            "target": self.target.module.state_dict(),
            "optimizer": self.opt.state_dict(),
            "replay": {
                "size": n,
                "pos": self.pos,
                "phi": torch.from_numpy(self.phi[:n].copy()),
                "rew": torch.from_numpy(self.rew[:n].copy()),
                "disc": torch.from_numpy(self.disc[:n].copy()),
                "nxt": torch.from_numpy(self.nxt[:n].copy()),
                "nmask": torch.from_numpy(self.nmask[:n].copy()),
            },
            "rng": _plain_state(self.rng.bit_generator.state),
            "torch_rng": torch.get_rng_state(),
            "losses": [float(x) for x in self.losses[-_LOSS_WINDOW:]],
            "extra": extra,
        }
        buf = io.BytesIO()
        torch.save(data, buf)
        return buf.getvalue()

    def restore(self, data: Mapping[str, Any]) -> dict:
        """Continue from a :func:`read_checkpoint` dict; returns its ``extra``.

        Raises:
            ModelFileError: A field is missing or does not fit this trainer.
        """
        import torch

        try:
            self.online.module.load_state_dict(data["online"])
            self.target.module.load_state_dict(data["target"])
            self.opt.load_state_dict(data["optimizer"])
            rep = data["replay"]
            n = int(rep["size"])
            for name in ("phi", "rew", "disc", "nxt", "nmask"):
                dst = getattr(self, name)
                src = rep[name].numpy()
                if src.shape != (n, *dst.shape[1:]):
                    raise ValueError(f"replay {name}: shape {tuple(src.shape)}, want {n} rows")
                dst[:n] = src
            self.size, self.pos = n, int(rep["pos"])
            self.rng.bit_generator.state = dict(data["rng"])
            torch.set_rng_state(data["torch_rng"])
            self.steps = int(data["steps"])
            self.updates = int(data["updates"])
            self.losses = [float(x) for x in data["losses"]]
        except (KeyError, TypeError, ValueError, RuntimeError, AttributeError) as exc:
            raise ModelFileError(f"incompatible assign checkpoint: {exc}") from exc
        self.sync_model()
        return dict(data.get("extra", {}))


def _plain_state(obj: Any) -> Any:
    """A numpy bit-generator state as dicts and ints (``weights_only`` reads them)."""
    if isinstance(obj, Mapping):
        return {str(k): _plain_state(v) for k, v in obj.items()}
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


def read_checkpoint(path: Path) -> dict:
    """The dict of an ``assign`` checkpoint, checked for format and version.

    Raises:
        ModelFileError: Missing, unreadable (corrupt, truncated, not a torch
            file), another method's checkpoint, or an older version.
    """
    import torch

    p = Path(path)
    if not p.is_file():
        raise ModelFileError(
            f"{p}: no checkpoint to resume; train without --resume first (or check --out)"
        )
    try:
        data = torch.load(p, map_location="cpu", weights_only=True)
    except Exception as exc:
        raise ModelFileError(
            f"{p}: not a readable checkpoint ({type(exc).__name__}); train again without --resume"
        ) from exc
    fmt = data.get("format") if isinstance(data, dict) else type(data).__name__
    if fmt != CHECKPOINT_FORMAT:
        what = "a super-agent (m1..m5) checkpoint" if fmt == "whsim.superagent" else repr(fmt)
        raise ModelFileError(
            f"{p}: is {what}, not a --method assign checkpoint; resume it with its own "
            "--method or pick another --out"
        )
    if data.get("version") != CHECKPOINT_VERSION:
        raise ModelFileError(
            f"{p}: checkpoint version {data.get('version')!r} cannot be resumed exactly "
            f"(this whsim needs version {CHECKPOINT_VERSION}); train again without --resume"
        )
    return data


def _check_resumable(path: Path, data: Mapping[str, Any], scenario: str, cfg: AssignConfig) -> None:
    """Refuse a checkpoint of another scenario or with other settings (an inexact resume).

    Raises:
        WhsimError: The scenario or a config field (the seed included) differs.
    """
    if data.get("scenario") != scenario:
        raise WhsimError(
            f"--resume: {path} was trained on scenario {data.get('scenario')!r}, not "
            f"{scenario!r}; resume it on its own scenario or pick another --out"
        )
    mine = asdict(cfg)
    theirs = dict(data.get("config", {}))
    diff = [
        f"{k}={theirs.get(k)!r} (this run {v!r})" for k, v in mine.items() if theirs.get(k) != v
    ]
    if diff:
        raise WhsimError(
            f"--resume: {path} was trained with {', '.join(diff)}; pass the same options "
            "(e.g. --seed) to resume it exactly, or train without --resume"
        )


def evaluate_days(
    model: QModel, scenario: Any, days: list[int], chaining: bool | None = None
) -> list[int]:
    """Orders fulfilled by the greedy ``ddqn`` on each of ``days`` (engine, CRN)."""
    from policies.base import parse_policy_spec
    from policies.navigation.park import ParkNavigator
    from whsim.engine import DayEngine

    params = dict(scenario.dispatch.params)
    if chaining is None:
        chaining = str(params.get("chaining", "false")).lower() in ("true", "1", "yes", "on")
    nav = parse_policy_spec(scenario.navigation.policy, scenario.navigation.params).params
    give_way = str(nav.get("give_way", "true")).lower() in ("true", "1", "yes", "on")
    out = []
    for day in days:
        d = DDQNDispatcher.from_model(model, chaining=chaining)
        r = DayEngine(scenario, day, d, ParkNavigator(give_way=give_way)).run()
        out.append(int(r.fulfilled.sum()))
    return out


def train_assign(
    scenario: Any,
    steps: int,
    out: Path,
    *,
    seed: int = 0,
    eval_days: int = 0,
    eval_horizon: int | None = None,
    eval_every: int = 0,
    val_days: int = 3,
    overrides: dict | None = None,
    resume: bool = False,
    progress: Callable[[int, int, float, float], None] | None = None,
    log: Callable[[dict], None] | None = None,
    command: str = "",
) -> dict:
    """Train ``ddqn`` on ``scenario`` for ``steps`` transitions; write ``out/model.pt``.

    Args:
        scenario: The resolved scenario.
        steps: Transitions (robot decisions) to train for.
        out: Output folder (``model.pt``, ``checkpoint.pt``, ``log.csv``,
            ``report.md``, ``learning_curve.png``; ``best.pt`` and ``validation.csv`` with
            ``eval_every``).
        seed: Training seed.
        eval_days: Test days ``1..eval_days`` scored at the end (0: none).
        eval_horizon: Steps per evaluation day (default: the scenario's).
        eval_every: Score the greedy model every this many steps on
            ``val_days`` validation days (0: never).
        val_days: Validation days per periodic evaluation.
        overrides: :class:`AssignConfig` fields to change.
        resume: Continue ``out/checkpoint.pt``.
        progress: ``progress(step, total, steps_per_sec, recent_return)``.
        log: Called with each training day's row (``out/log.csv`` gets it anyway).
        command: The command line, for the report.

    Returns:
        A summary dict (steps, days, seconds, evaluation vs asnas-swap).

    Raises:
        ModelFileError: ``resume`` without a readable ``out/checkpoint.pt`` of
            this method, or a ``log.csv`` shorter than the checkpoint says.
        WhsimError: ``resume`` with a checkpoint of another scenario or with
            other settings (seed, overrides).
        KeyboardInterrupt: Re-raised after writing ``model.pt``; its
            ``resume_day`` attribute is the day ``resume=True`` starts with.
    """
    import torch

    from whsim.atomic import atomic_write_bytes, atomic_write_text
    from whsim.engine import DayEngine, simulate_day
    from whsim.modelfile import write_sidecar

    torch.set_num_threads(1)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    try:
        cfg = replace(AssignConfig(), seed=int(seed), **(overrides or {}))
    except TypeError as exc:
        raise WhsimError(f"train config: {exc}") from exc
    trainer = AssignTrainer(cfg, scenario.name)
    history: list[dict] = []
    validation: list[dict] = []
    k = 0
    log_at: int | None = None
    ckpt = out / "checkpoint.pt"
    if resume:
        data = read_checkpoint(ckpt)
        _check_resumable(ckpt, data, scenario.name, cfg)
        extra = trainer.restore(data)
        history = list(extra.get("history", []))
        validation = list(extra.get("validation", []))
        k = int(extra.get("days", 0))
        log_at = int(extra.get("log_bytes", 0))
    train_scn = scenario.model_copy(update={"horizon": int(cfg.train_horizon)})
    chaining = str(scenario.dispatch.params.get("chaining", "false")).lower() == "true"
    nav = scenario.navigation.params
    give_way = str(nav.get("give_way", "true")).lower() != "false"
    from policies.navigation.park import ParkNavigator

    started = time.perf_counter()
    step0 = trainer.steps
    val_scn = scenario
    if eval_horizon is not None:
        val_scn = scenario.model_copy(update={"horizon": int(eval_horizon)})
    val = list(range(VALIDATION_DAY0, VALIDATION_DAY0 + int(val_days)))
    val_base: list[int] = []
    best = max((v["mean_diff"] for v in validation), default=-math.inf)
    next_eval = (trainer.steps // eval_every + 1) * eval_every if eval_every else math.inf
    csv_log = AppendLog(out / "log.csv", LOG_COLUMNS, resume_at=log_at)

    def extra_now() -> dict:
        return {
            "history": history,
            "days": k,
            "validation": validation,
            "log_bytes": csv_log.tell(),
        }

    saved_days = k

    def save(final: bool) -> None:
        # Called only between days: the checkpoint must be a day boundary.
        nonlocal saved_days
        extra = extra_now()
        atomic_write_bytes(ckpt, trainer.checkpoint_bytes(scenario.name, extra))
        saved_days = k
        if final:
            atomic_write_bytes(out / "model.pt", trainer.model_bytes(scenario.name, extra))
            write_sidecar(out / "model.pt", scenario=scenario.name, method="assign")

    def validate() -> None:
        nonlocal best
        if not val_base:
            for d in val:
                val_base.append(int(simulate_day(val_scn, d, "asnas-swap").fulfilled.sum()))
        mine = evaluate_days(trainer.sync_model(), val_scn, val, chaining)
        diff = float(np.mean(np.array(mine) - np.array(val_base)))
        row = {"step": trainer.steps, "day": k, "ddqn": float(np.mean(mine))}
        row |= {"asnas-swap": float(np.mean(val_base)), "mean_diff": diff}
        validation.append(row)
        if diff > best:
            best = diff
            extra = {"history": history, "days": k, "validation": validation}
            atomic_write_bytes(out / "best.pt", trainer.model_bytes(scenario.name, extra))
            write_sidecar(out / "best.pt", scenario=scenario.name, method="assign")

    try:
        if not resume:
            save(final=False)  # day 0: a Ctrl-C during day 1 leaves something to resume
        while trainer.steps < steps:
            trainer.start_day()
            d = DDQNDispatcher.from_model(trainer.sync_model(), chaining=chaining)
            d.epsilon = trainer.epsilon(trainer.steps, steps)
            d.recorder = trainer.record
            day = TRAIN_DAY_BASE + k + 1
            eng = DayEngine(train_scn, day, d, ParkNavigator(give_way=give_way))
            res = eng.run()
            trainer.end_day()
            k += 1
            sps = (trainer.steps - step0) / max(time.perf_counter() - started, 1e-9)
            losses = trainer.losses[-_LOSS_WINDOW:]
            loss = float(np.mean(losses)) if losses else math.nan
            row = {
                "day": k,
                "step": trainer.steps,
                "orders": int(res.fulfilled.sum()),
                "lost": int(res.orders["lost"].sum()),
                "epsilon": d.epsilon,
                "td_loss": loss,
                "steps_per_sec": sps,
            }
            history.append(row)
            csv_log.log(row)
            if log is not None:
                log(row)
            if progress is not None:
                progress(min(trainer.steps, steps), steps, sps, -row["lost"])
            if trainer.steps >= next_eval or (eval_every and trainer.steps >= steps):
                validate()
                next_eval = (trainer.steps // eval_every + 1) * eval_every
            save(final=False)
    except KeyboardInterrupt as exc:
        # The checkpoint stays at the last day boundary (a half day cannot be
        # resumed exactly); model.pt gets the weights as they are now.
        atomic_write_bytes(out / "model.pt", trainer.model_bytes(scenario.name, extra_now()))
        write_sidecar(out / "model.pt", scenario=scenario.name, method="assign")
        csv_log.close()
        exc.resume_day = saved_days + 1  # type: ignore[attr-defined]
        raise
    save(final=True)
    csv_log.close()
    summary: dict = {
        "steps": trainer.steps,
        "days": k,
        "seconds": time.perf_counter() - started,
        "history": history,
        "validation": validation,
    }
    if validation:
        import pandas as pd

        from whsim.atomic import atomic_write_csv

        atomic_write_csv(out / "validation.csv", pd.DataFrame(validation))
    _learning_curve(out, history, validation)
    if eval_days:
        scn = scenario
        if eval_horizon is not None:
            scn = scenario.model_copy(update={"horizon": int(eval_horizon)})
        days = list(range(1, int(eval_days) + 1))
        mine = evaluate_days(trainer.sync_model(), scn, days, chaining)
        base = [int(simulate_day(scn, day, "asnas-swap").fulfilled.sum()) for day in days]
        diff = np.array(mine) - np.array(base)
        summary["eval"] = {"days": days, "ddqn": mine, "asnas-swap": base}
        summary["eval_mean_diff"] = float(diff.mean())
    lines = [
        f"# Training report: ddqn (assign) on {scenario.name}",
        "",
        *([f"Command: `{command}`", ""] if command else []),
        f"{trainer.steps:,} transitions over {k} training days "
        f"(days {TRAIN_DAY_BASE + 1}..{TRAIN_DAY_BASE + k}, {cfg.train_horizon} steps each), "
        f"{summary['seconds']:.0f} s. Config: `{asdict(cfg)}`.",
        "",
        "![learning curve](learning_curve.png)",
        "",
        "| day | step | orders | lost | epsilon | td_loss |",
        "|---|---|---|---|---|---|",
        *(
            f"| {h['day']} | {h['step']} | {h['orders']} | {h['lost']} | "
            f"{h['epsilon']:.3f} | {h['td_loss']:.4f} |"
            for h in history
        ),
    ]
    if validation:
        top = max(validation, key=lambda v: v["mean_diff"])
        lines += [
            "",
            f"## Validation days {val[0]}..{val[-1]} vs asnas-swap (model selection)",
            "",
            "| step | ddqn | asnas-swap | mean diff |",
            "|---|---|---|---|",
            *(
                f"| {v['step']} | {v['ddqn']:.1f} | {v['asnas-swap']:.1f} | {v['mean_diff']:+.1f} |"
                for v in validation
            ),
            "",
            f"Best: step {top['step']} ({top['mean_diff']:+.1f}/day), saved as `best.pt`.",
        ]
    if "eval" in summary:
        ev = summary["eval"]
        lines += [
            "",
            "## Held-out days vs asnas-swap (common random numbers)",
            "",
            "| day | ddqn | asnas-swap | diff |",
            "|---|---|---|---|",
            *(
                f"| {d} | {a} | {b} | {a - b:+d} |"
                for d, a, b in zip(ev["days"], ev["ddqn"], ev["asnas-swap"], strict=True)
            ),
            "",
            f"Mean paired difference: {summary['eval_mean_diff']:+.1f} orders/day.",
        ]
    atomic_write_text(out / "report.md", "\n".join(lines) + "\n")
    return summary


def _learning_curve(out: Path, history: list[dict], validation: list[dict]) -> None:
    """``learning_curve.png``: orders and lost per training day, validation gain per eval."""
    if not history:
        return
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from whsim.atomic import atomic_write_bytes
    from whsim.figures import figure_png

    steps = [h["step"] for h in history]
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.plot(steps, [h["orders"] for h in history], color="tab:green", lw=1, label="orders")
    ax.plot(steps, [h["lost"] for h in history], color="tab:red", lw=1, label="lost")
    ax.set_xlabel("transitions (robot decisions)")
    ax.set_ylabel("per training day (epsilon-greedy)")
    ax.set_title("ddqn (assign) training")
    handles, labels = ax.get_legend_handles_labels()
    if validation:
        ax2 = ax.twinx()
        ax2.plot(
            [v["step"] for v in validation],
            [v["mean_diff"] for v in validation],
            "bo--",
            ms=4,
            label="validation: ddqn - asnas-swap",
        )
        ax2.axhline(0.0, color="blue", lw=0.6, ls=":")
        ax2.set_ylabel("validation orders/day over asnas-swap")
        h2, l2 = ax2.get_legend_handles_labels()
        handles, labels = handles + h2, labels + l2
    ax.legend(handles, labels, loc="center right", fontsize=8)
    atomic_write_bytes(out / "learning_curve.png", figure_png(fig))
