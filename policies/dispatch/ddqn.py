"""``ddqn``: a learned assignment-level dispatcher (Double DQN over robot-candidate pairs).

Why this design (issue 5, part 3). Seed 000's super-agent failed on credit
assignment (a reward many moves after the action), the lazy agent (a dense
shaped reward it could farm) and the joint action space (``5**n`` moves). So
this agent does not move robots at all: navigation stays shortest-path, and it
acts only at **decision points** (an order arrives, a robot picks up or drops
off), where each free robot picks one **candidate**:

* serve one of the ``k_orders`` waiting orders nearest to it, or
* **park** at one of the ``n_park`` cells with the most arrivals observed so
  far today (the classes reshuffle daily, so their cells are learned online
  from ``order_cell``), or
* **stay** (the world's default for an idle robot: wait, or return with
  ``fleet.idle: return``).

A small shared MLP scores every (robot, candidate) pair from a fixed feature
vector (:data:`FEATURES`: distances robot->cell and cell->entrance, order age,
the cell's observed arrival rate, whether another robot is nearer, how far the
cell is from the day's hot cells, ...), and a greedy matching over the scores
(highest first) picks the joint assignment, so no order and no park cell gets
two robots and the action space stays ``robots x candidates`` whatever the
fleet size: the same network runs on 2 or 8 robots. Declining a far order to
stay near the hot cells, or parking an idle robot next to them, is an action
like any other, which is where the headroom over ASNAS lies (the orders lost
are arrivals on a cell still holding an order).

Learning (:mod:`policies.learning.assign`): Double DQN on semi-MDP transitions
between one robot's consecutive decisions, discounted ``gamma ** dt``. The
reward is minus the *expected* number of lost arrivals in the interval, the sum
over waiting orders of the observed arrival rate of their cell times the time
they wait (Poisson arrivals: an arrival on a cell with a waiting order is lost).
It is the conditional expectation of the "-1 per lost arrival" reward given the
state, so the objective is the same (orders fulfilled = arrivals - lost -
backlog), with far less variance and no lazy optimum: every waiting second of a
hot order costs.

Parking needs the dispatcher to move idle robots, which a dispatcher cannot
(the world sends an idle robot nowhere). So ``ddqn`` names the navigator
``park`` (:mod:`policies.navigation.park`): shortest-path, except that an idle
robot heads for the park cell its dispatcher chose. Idle robots then move
while no order waits, so ``needs_every_tick`` is True (the engine ticks the
whole day but for frozen stretches, see ``pure``; the network runs only at
decision points).

Model files (``torch.load(weights_only=True)``): a dict with ``format``
(:data:`FORMAT`), ``version`` (:data:`FORMAT_VERSION`), ``features`` (the
feature schema), ``config``, ``scenario``, ``seed``, ``whsim_version`` and the
weights, with a provenance sidecar ``MODEL.pt.json`` (:mod:`whsim.modelfile`:
SHA-256, scenario, method, versions). A wrong format, version or feature
schema, or a corrupt or edited file, raises :class:`~whsim.errors.ModelFileError`
naming the path; a model trained on another scenario warns once.
"""

from __future__ import annotations

import io
import weakref
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from policies.dispatch import ddqn_kernels
from whsim import modelfile
from whsim.errors import ModelFileError
from whsim.layout import UNREACHABLE
from whsim.world import NO_ORDER

if TYPE_CHECKING:
    from policies.base import PolicyContext
    from whsim.layout import Layout
    from whsim.world import WorldView

__all__ = [
    "FEATURES",
    "FORMAT",
    "FORMAT_VERSION",
    "AssignConfig",
    "DDQNDispatcher",
    "Decision",
    "QModel",
    "default_model_path",
    "greedy_match",
    "paired_dispatcher",
    "park_target_of",
]

FORMAT = "whsim.assign"
FORMAT_VERSION = 1
FEATURES = (
    "is_order",
    "dist_robot",
    "dist_entrance",
    "order_age",
    "cell_rate",
    "other_gap",
    "cell_hot_dist",
    "robot_hot_dist",
    "n_waiting",
    "idle_share",
    "robot_loaded",
    "is_current",
    "is_stay",
    "rate_x_dist",
)
"""The feature schema: one value per (robot, candidate), in this order."""
N_FEATURES = len(FEATURES)

MODELS = Path(__file__).parent / "models"

DEFAULT_MAX_DECLINE_AGE = 0.0
"""Steps an order may wait while a free robot declines it (the bounded-decline rule).

Chosen on validation days 501-505 (never the reported test days 1-10): the
mean paired gain over asnas-swap was +43.4 orders a day on ``seed-replica`` at
0, -11.8 at 5 and -27.2 at 20; on ``seed-replica-congested`` +73.0 at 0, +18.0
at 5 and -3.2 at 20. Unbounded (``inf``, the dispatcher before this rule),
test day 2 of ``seed-replica`` collapsed to 1,483 orders (asnas-swap 2,930):
the robots kept parking while a backlog they had never seen in training grew.
At 0 a free robot parks only when it is spare: more free robots than waiting
orders.
"""


def default_model_path(scenario: str | None = None) -> Path:
    """The shipped model for ``scenario``: ``policies/dispatch/models/ddqn-<scenario>.pt``.

    Scenarios without a model of their own (``aisles``, user scenarios) get
    the ``seed-replica`` model, which is how ``ddqn`` generalises without
    retraining.
    """
    if scenario:
        own = MODELS / f"ddqn-{scenario}.pt"
        if own.is_file():
            return own
    return MODELS / "ddqn-seed-replica.pt"


@dataclass(frozen=True)
class AssignConfig:
    """Network, candidates and learning settings (recorded in the model file)."""

    k_orders: int = 6
    n_park: int = 4
    hidden: int = 64
    gamma: float = 0.99
    lr: float = 1e-3
    batch: int = 128
    buffer: int = 100_000
    train_every: int = 4
    target_every: int = 500
    warmup: int = 2_000
    eps_start: float = 0.3
    eps_end: float = 0.02
    eps_frac: float = 0.6
    train_horizon: int = 21_600
    seed: int = 0

    @property
    def n_candidates(self) -> int:
        return self.k_orders + self.n_park + 1


# ------------------------------------------------------------------ network
class QModel:
    """The scoring MLP as numpy weights (fast inference) plus its model-file I/O."""

    def __init__(self, weights: list[np.ndarray], config: AssignConfig, meta: dict) -> None:
        self.weights = [np.ascontiguousarray(w, dtype=np.float32) for w in weights]
        self.config = config
        self.meta = dict(meta)

    @staticmethod
    def init(config: AssignConfig, rng: np.random.Generator) -> list[np.ndarray]:
        """He-initialised weights ``[W0, b0, W1, b1, W2, b2]``."""
        h = config.hidden
        sizes = [(N_FEATURES, h), (h, h), (h, 1)]
        out: list[np.ndarray] = []
        for fan_in, fan_out in sizes:
            out.append(rng.standard_normal((fan_in, fan_out)) * np.sqrt(2.0 / fan_in))
            out.append(np.zeros(fan_out))
        out[-2] *= 0.1
        return [w.astype(np.float32) for w in out]

    def q(self, x: np.ndarray) -> np.ndarray:
        """Scores of feature rows ``x`` (``(..., F)``) -> ``(...)``."""
        w0, b0, w1, b1, w2, b2 = self.weights
        h = np.maximum(x @ w0 + b0, 0.0)
        h = np.maximum(h @ w1 + b1, 0.0)
        return (h @ w2 + b2)[..., 0]

    def to_bytes(self, extra: dict | None = None) -> bytes:
        """The model file's bytes (a plain dict of tensors and builtins)."""
        import torch

        data = {
            "format": FORMAT,
            "version": FORMAT_VERSION,
            "features": list(FEATURES),
            "config": asdict(self.config),
            "weights": [torch.from_numpy(w.copy()) for w in self.weights],
            **{k: v for k, v in self.meta.items() if k not in ("format", "version")},
        }
        if extra:
            data["extra"] = extra
        buf = io.BytesIO()
        torch.save(data, buf)
        return buf.getvalue()

    def save(self, path: str | Path, extra: dict | None = None, method: str = "ddqn") -> Path:
        """Write :meth:`to_bytes` to ``path`` and its provenance sidecar ``PATH.json``.

        The sidecar (:func:`whsim.modelfile.write_sidecar`) records the file's
        SHA-256, ``meta["scenario"]``, ``method`` and the versions.
        """
        from whsim.atomic import atomic_write_bytes

        p = Path(path)
        atomic_write_bytes(p, self.to_bytes(extra))
        modelfile.write_sidecar(
            p,
            scenario=str(self.meta.get("scenario", "")),
            method=method,
            seed=self.meta.get("seed"),
        )
        return p

    @classmethod
    def load(cls, path: str | Path) -> QModel:
        """Read a model file; :class:`ModelFileError` (naming ``path``) if unusable."""

        p = Path(path)
        if not p.is_file():
            raise ModelFileError(
                f"{p}: ddqn model file not found; train one with "
                "`whsim train SCENARIO --method assign --out DIR`"
            )
        data, prov = modelfile.read_torch_arrays(p)  # no torch import for a plain file
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            got = data.get("format") if isinstance(data, dict) else type(data).__name__
            raise ModelFileError(f"{p}: format must be {FORMAT!r}, got {got!r}")
        if data.get("version") != FORMAT_VERSION:
            raise ModelFileError(
                f"{p}: format version {data.get('version')!r} is not supported (this whsim "
                f"reads version {FORMAT_VERSION}); retrain with `whsim train --method assign`"
            )
        if list(data.get("features", [])) != list(FEATURES):
            raise ModelFileError(
                f"{p}: feature schema {data.get('features')!r} does not match this "
                f"whsim's {list(FEATURES)!r}; retrain with `whsim train --method assign`"
            )
        try:
            config = AssignConfig(**data["config"])
            weights = [np.asarray(w) for w in data["weights"]]
            h = config.hidden
            shapes = [(N_FEATURES, h), (h,), (h, h), (h,), (h, 1), (1,)]
            if [tuple(w.shape) for w in weights] != shapes:
                raise ValueError(f"weight shapes {[tuple(w.shape) for w in weights]}")
        except Exception as exc:
            raise ModelFileError(
                f"{p}: incompatible ddqn model file: {modelfile.first_line(exc)}"
            ) from None
        meta = {k: v for k, v in data.items() if k not in ("weights", "config", "features")}
        meta["path"] = str(p)
        if prov is not None and prov.scenario:
            meta["scenario"] = prov.scenario
        return cls(weights, config, meta)


# ----------------------------------------------------------------- matching
def greedy_match(
    q: np.ndarray,
    mask: np.ndarray,
    keys: np.ndarray,
    exclusive: np.ndarray,
    declines: np.ndarray | None = None,
    budget: int | None = None,
) -> np.ndarray:
    """Candidate chosen per robot: highest score first, each exclusive key once.

    Args:
        q: ``(R, C)`` scores.
        mask: ``(R, C)`` valid candidates (each row has at least one: stay).
        keys: ``(R, C)`` what a candidate takes (an order id or a park cell code).
        exclusive: ``(R, C)`` whether the candidate's key may go to one robot only.
        declines: ``(R, C)`` candidates that decline work (park, stay).
        budget: How many robots may take a declining candidate while another
            candidate of theirs is still free (``None``: any number). A robot
            whose other candidates are all taken may still decline.

    Returns:
        ``(R,)`` the column chosen for each robot.
    """
    if ddqn_kernels.COMPILED:
        out = np.full(q.shape[0], -1, dtype=np.int64)
        limited = declines is not None and budget is not None
        ddqn_kernels.greedy_match_kernel(
            np.ascontiguousarray(q),
            mask,
            np.ascontiguousarray(keys, dtype=np.int64),
            exclusive,
            declines if limited else mask,
            int(budget) if limited else 0,
            limited,
            out,
        )
        return out
    return _greedy_match_python(q, mask, keys, exclusive, declines, budget)


def _greedy_match_python(
    q: np.ndarray,
    mask: np.ndarray,
    keys: np.ndarray,
    exclusive: np.ndarray,
    declines: np.ndarray | None = None,
    budget: int | None = None,
) -> np.ndarray:
    """:func:`greedy_match` in Python: the reference its compiled loop is tested against."""
    r, c = q.shape
    out = np.full(r, -1, dtype=np.int64)
    flat = np.where(mask, q, -np.inf).ravel()
    order = np.argsort(-flat, kind="stable").tolist()
    taken: set[int] = set()
    left = r
    limited = declines is not None and budget is not None
    spent = 0
    skipped: list[int] = []
    for idx in order:
        if flat[idx] == -np.inf:
            break
        i, j = divmod(idx, c)
        if out[i] >= 0:
            continue
        if exclusive[i, j]:
            k = int(keys[i, j])
            if k in taken:
                continue
        if limited and declines[i, j] and spent >= budget:
            skipped.append(idx)  # over budget: look for work first
            continue
        if exclusive[i, j]:
            taken.add(int(keys[i, j]))
        if limited and declines[i, j]:
            spent += 1
        out[i] = j
        left -= 1
        if left == 0:
            return out
    # Robots left with no free work candidate decline after all (best first).
    for idx in skipped:
        i, j = divmod(idx, c)
        if out[i] >= 0 or (exclusive[i, j] and int(keys[i, j]) in taken):
            continue
        if exclusive[i, j]:
            taken.add(int(keys[i, j]))
        out[i] = j
    return out


# ---------------------------------------------------------------- decisions
@dataclass
class Decision:
    """One decision point (for the trainer): who chose what among which candidates."""

    time: float
    robots: np.ndarray  # (R,) robot ids that decided
    feats: np.ndarray  # (R, C, F)
    mask: np.ndarray  # (R, C)
    chosen: np.ndarray  # (R,) column per robot
    hazard: float  # expected losses per step while this decision stands


_PAIRS: weakref.WeakKeyDictionary[Any, DDQNDispatcher] = weakref.WeakKeyDictionary()
"""World view -> the ddqn dispatcher driving it (the ``park`` navigator looks it up)."""


def paired_dispatcher(view: WorldView) -> DDQNDispatcher | None:
    """The ``ddqn`` dispatcher driving ``view`` (set at its reset), or None."""
    return _PAIRS.get(view)


def park_target_of(view: WorldView) -> np.ndarray | None:
    """Park cell per robot chosen by the paired ``ddqn`` dispatcher (-1: none), or None."""
    d = _PAIRS.get(view)
    return None if d is None else d.park_target


def _all_pairs(layout: Layout) -> np.ndarray:
    table = getattr(layout, "_all_pairs", None)
    if table is None:
        table = layout.distances_from(range(layout.n_cells))
    return np.asarray(table)


class DDQNDispatcher:
    """Learned assignment dispatcher: an MLP scores robot-order/park pairs, a matching picks.

    Args:
        model: Model file (default: the shipped model of the scenario being
            run, see :func:`default_model_path`).
        chaining: Let a loaded robot take its next order, costed through the
            entrance where it drops off.
        max_decline_age: The bounded-decline rule: a free robot may park or
            stay instead of serving only while no waiting order is older than
            this many steps (one fewer decliner per overdue order); ``inf``
            lets the network decline freely.
    """

    name: ClassVar[str] = "ddqn"
    needs_every_tick: ClassVar[bool] = True
    pure: ClassVar[bool] = True
    """Asking again in a state that repeats (no arrival, move, pickup or
    drop-off since) returns the standing decision and changes nothing: the
    network runs only when the decision signature changes. So the engine may
    account the ticks of a frozen stretch at once (``DayEngine``: a parked
    fleet waiting for the next order is most of a ddqn day); tested equal to
    ticking them."""
    navigator: ClassVar[str] = "park"
    param_ranges: ClassVar[dict[str, tuple[float | None, float | None]]] = {
        "max_decline_age": (0, None)
    }

    def __init__(
        self,
        model: str = "",
        chaining: bool = False,
        max_decline_age: float = DEFAULT_MAX_DECLINE_AGE,
    ) -> None:
        self.chaining = chaining
        self.max_decline_age = float(max_decline_age)
        # Without ``model`` the shipped model is chosen at reset, by scenario.
        self._model_given = bool(model)
        self.model = QModel.load(model) if model else QModel.load(default_model_path())
        self.epsilon = 0.0
        self.recorder: Any = None  # the trainer's callback (decision(Decision))
        self.park_target = np.empty(0, dtype=np.int64)

    @classmethod
    def from_model(
        cls,
        model: QModel,
        chaining: bool = False,
        max_decline_age: float = DEFAULT_MAX_DECLINE_AGE,
    ) -> DDQNDispatcher:
        """A dispatcher around an in-memory model (training and evaluation)."""
        self = cls.__new__(cls)
        self.chaining = chaining
        self.max_decline_age = float(max_decline_age)
        self._model_given = True
        self.model = model
        self.epsilon = 0.0
        self.recorder = None
        self.park_target = np.empty(0, dtype=np.int64)
        return self

    # ------------------------------------------------------------- day start
    def reset(self, view: WorldView, rng: np.random.Generator, context: PolicyContext) -> None:
        if not self._model_given:
            path = default_model_path(context.scenario_name)
            if self.model.meta.get("path") != str(path):
                self.model = QModel.load(path)
        meta = self.model.meta
        path = meta.get("path", "model")
        trained_on = meta.get("scenario")
        # One warning, not an error: the shipped seed-replica model is how ddqn
        # runs on scenarios without a model of their own. The whsim version is
        # in the provenance sidecar; a different one is no reason to warn.
        if self._model_given:
            modelfile.check_scenario(path, trained_on, context.scenario_name, "ddqn model")
        else:
            # The shipped file's path inside the installed package means nothing to
            # a user; which model runs, and how to get one of their own, does.
            name = context.scenario_name
            if trained_on and name and trained_on != name:
                modelfile.warn(
                    f"ddqn has no model trained on {name!r}; it runs the shipped "
                    f"{Path(path).name}, trained on {trained_on!r} (train one with "
                    f"`whsim train {name} --method assign`, then pass --model)"
                )
        layout = view.layout
        self._rng = rng
        self._dist = _all_pairs(layout).astype(np.float32)
        finite = self._dist[self._dist < UNREACHABLE]
        self._dmax = float(max(finite.max(), 1.0)) if finite.size else 1.0
        self._ent_d = layout.entrance_distance.astype(np.float32) / self._dmax
        self._counts = np.zeros(layout.n_cells, dtype=np.float64)
        self._demand = np.zeros(layout.n_cells, dtype=bool)
        self._demand[~layout.is_entrance] = True
        # Park cells never sit on an entrance or next to one: a robot parked
        # there would block the way in (the navigator's give-way would move it
        # out and its park target back in, over and over).
        nb = layout.neighbors[layout.entrances].ravel()
        self._parkable = self._demand.copy()
        self._parkable[nb[nb >= 0]] = False
        self._seen = 0
        self._n_dem = max(int(self._demand.sum()), 1)
        self._park: np.ndarray | None = None  # the park cells, until the next arrival
        self._sig: tuple | None = None
        n = view.n_robots
        self._assignment = np.full(n, NO_ORDER, dtype=np.int64)
        self.park_target = np.full(n, -1, dtype=np.int64)
        self.decisions = 0
        self.hazard = 0.0  # at the last decision; computed while a recorder listens
        _PAIRS[view] = self

    # ------------------------------------------------------------- features
    def _rates(self, now: float) -> np.ndarray:
        """Observed arrivals per step of each cell (a weak flat prior early in the day)."""
        prior = 1.0 / self._n_dem
        return np.where(self._demand, (self._counts + prior) / (now + 60.0), 0.0)

    def features(self, view: WorldView) -> tuple[np.ndarray, ...]:
        """Candidates of every deciding robot at this tick.

        One compiled call (:func:`~policies.dispatch.ddqn_kernels.fill_features`)
        around the numpy reductions; :meth:`_features_arrays` is the numpy
        reference it equals bit for bit (tested).

        Returns:
            ``robots (R,)``, ``feats (R, C, F)`` float32, ``mask (R, C)``,
            ``keys (R, C)`` (order id, or ``-2 - cell`` for a park / stay
            cell), ``exclusive (R, C)`` and the rates per cell.
        """
        if not ddqn_kernels.COMPILED:
            return self._features_arrays(view)
        cfg = self.model.config
        now = float(view.now)
        m = view.n_orders
        if m > self._seen:
            np.add.at(self._counts, view.order_cell[self._seen : m], 1.0)
            self._seen = m
            self._park = None
        rates = self._rates(now)
        total = rates.sum()
        share = rates / total if total > 0 else rates
        hot = (self._dist @ share.astype(np.float32)) / self._dmax
        layout = view.layout
        robots, feats, mask, keys, excl = ddqn_kernels.fill_features(
            view.cell_order, view.order_cell, view.order_arrival, view.robot_order,
            view.robot_cell, view.robot_load, view.available, layout.nearest_entrance,
            layout.entrance_distance, self._dist, self._ent_d, hot, rates,
            self._park_cells(rates, cfg.n_park), self.park_target, now, self._dmax,
            float(self._n_dem), max(float(total), 1e-12), cfg.k_orders, cfg.n_candidates,
            N_FEATURES, bool(self.chaining),
        )  # fmt: skip
        return robots, feats, mask, keys, excl, rates

    def _park_cells(self, rates: np.ndarray, n_park: int) -> np.ndarray:
        """The park candidates: the ``n_park`` hottest parkable cells (ties: lowest id).

        Every cell's rate has the same denominator, so their order is that of
        the arrival counts: it changes only with an arrival, and is kept until then.
        """
        if self._park is None:
            self._park = np.argsort(-np.where(self._parkable, rates, -1.0), kind="stable")[:n_park]
        return self._park

    def _features_arrays(self, view: WorldView) -> tuple[np.ndarray, ...]:
        """:meth:`features` in numpy: the reference the compiled path is tested against."""
        cfg = self.model.config
        k_ord, n_park = cfg.k_orders, cfg.n_park
        c_all = cfg.n_candidates
        now = float(view.now)
        m = view.n_orders
        if m > self._seen:
            np.add.at(self._counts, view.order_cell[self._seen : m], 1.0)
            self._seen = m
        rates = self._rates(now)
        total = rates.sum()
        n_dem = max(int(self._demand.sum()), 1)
        share = rates / total if total > 0 else rates
        dist = self._dist
        dmax = self._dmax
        hot = (dist @ share.astype(np.float32)) / dmax  # expected distance to the next arrival

        loaded = view.robot_load != NO_ORDER
        # Unavailable robots (failed, run empty, due to charge) decide nothing.
        deciding = (~loaded | self.chaining) & view.available
        robots = np.flatnonzero(deciding)
        cells = view.robot_cell
        pos = np.where(loaded, view.layout.nearest_entrance[cells], cells)
        base = np.where(loaded, view.layout.entrance_distance[cells], 0).astype(np.float32)

        orders = view.waiting_orders()
        r = len(robots)
        feats = np.zeros((r, c_all, N_FEATURES), dtype=np.float32)
        mask = np.zeros((r, c_all), dtype=bool)
        keys = np.full((r, c_all), -1, dtype=np.int64)
        excl = np.zeros((r, c_all), dtype=bool)
        cand_cell = np.zeros((r, c_all), dtype=np.int64)
        if r == 0:
            return robots, feats, mask, keys, excl, rates
        # Distances of every robot (effective position) to a cell, for "other nearer".
        empty = ~loaded
        n_idle = int(np.count_nonzero(empty & (view.robot_order == NO_ORDER)))

        if len(orders):
            oc = view.order_cell[orders]
            d_ro = base[robots, None] + dist[pos[robots][:, None], oc[None, :]]
            k = min(k_ord, len(orders))
            near = np.argsort(d_ro, axis=1, kind="stable")[:, :k]
            sel = orders[near]
            keys[:, :k] = sel
            excl[:, :k] = True
            mask[:, :k] = True
            cand_cell[:, :k] = oc[near]
            age = (now - view.order_arrival[sel]) / dmax
            feats[:, :k, 0] = 1.0
            feats[:, :k, 3] = np.clip(age, 0.0, 4.0)
            cur = view.robot_order[robots]
            feats[:, :k, 11] = sel == cur[:, None]
        # Park cells: the hottest cells so far (ties: lowest id), shared by all robots.
        if n_park:
            park = np.argsort(-np.where(self._parkable, rates, -1.0), kind="stable")[:n_park]
            cols = slice(k_ord, k_ord + n_park)
            keys[:, cols] = -2 - park[None, :]
            excl[:, cols] = True
            mask[:, cols] = ~loaded[robots][:, None]
            cand_cell[:, cols] = park[None, :]
            feats[:, cols, 11] = park[None, :] == self.park_target[robots][:, None]
        # Stay: the world's default for the robot (wait / return / drop off).
        keys[:, -1] = -2 - pos[robots]
        mask[:, -1] = True
        cand_cell[:, -1] = pos[robots]
        feats[:, -1, 12] = 1.0
        feats[:, -1, 11] = (self.park_target[robots] < 0) & (view.robot_order[robots] == NO_ORDER)

        rows = robots[:, None]
        d_me = base[rows] + dist[pos[rows], cand_cell]
        feats[..., 1] = np.minimum(d_me / dmax, 4.0)
        feats[..., 2] = self._ent_d[cand_cell]
        rate_rel = rates[cand_cell] * n_dem / max(total, 1e-12)
        feats[..., 4] = np.minimum(rate_rel / 10.0, 2.0)
        if view.n_robots > 1:
            d_all = base[:, None, None] + dist[pos[:, None, None], cand_cell[None, :, :]]
            d_all = np.where(empty[:, None, None] | self.chaining, d_all, np.inf)
            d_all[robots, np.arange(r)] = np.inf  # not myself
            gap = (d_all.min(axis=0) - d_me) / dmax
            feats[..., 5] = np.clip(gap, -1.0, 1.0)
        else:
            feats[..., 5] = 1.0
        feats[..., 6] = hot[cand_cell]
        feats[..., 7] = hot[cells[robots]][:, None]
        feats[..., 8] = min(len(orders) / (2.0 * view.n_robots), 2.0)
        feats[..., 9] = n_idle / view.n_robots
        feats[..., 10] = loaded[robots][:, None]
        feats[..., 13] = feats[..., 4] * feats[..., 1]
        feats[~mask] = 0.0
        return robots, feats, mask, keys, excl, rates

    # ------------------------------------------------------------- decisions
    def _signature(self, view: WorldView) -> tuple:
        return (view.n_orders, view.robot_load.tobytes(), view.available.tobytes())

    def assign(self, view: WorldView) -> np.ndarray:
        """Re-plan at a decision point; otherwise keep the standing decision."""
        sig = self._signature(view)
        if sig == self._sig:
            return self._assignment
        self._sig = sig
        robots, feats, mask, keys, excl, rates = self.features(view)
        a = self._assignment
        a[:] = NO_ORDER
        self.park_target[:] = -1
        recording = self.recorder is not None
        if len(robots) == 0:
            if recording:
                self.hazard = self._hazard(view, rates)
            return a
        q = self.model.q(feats)
        if self.epsilon > 0.0:
            explore = self._rng.random(len(robots)) < self.epsilon
            if explore.any():
                q[explore] = self._rng.random((int(explore.sum()), q.shape[1]))
        if ddqn_kernels.COMPILED:
            chosen = np.full(len(robots), -1, dtype=np.int64)
            ddqn_kernels.finish_decision(
                q, mask, keys, excl, robots, view.cell_order, view.robot_cell, view.robot_load,
                view.order_arrival, float(view.now), self.max_decline_age, chosen, a,
                self.park_target,
            )  # fmt: skip
        else:
            chosen = self._finish_arrays(view, q, robots, mask, keys, excl)
        self.decisions += 1
        if recording:
            # The trainer's reward integrates it; without a trainer nothing reads it.
            self.hazard = self._hazard(view, rates)
            self.recorder(Decision(float(view.now), robots, feats, mask, chosen, self.hazard))
        return a

    def _finish_arrays(
        self,
        view: WorldView,
        q: np.ndarray,
        robots: np.ndarray,
        mask: np.ndarray,
        keys: np.ndarray,
        excl: np.ndarray,
    ) -> np.ndarray:
        """The decision after scoring, in numpy (the reference of
        :func:`~policies.dispatch.ddqn_kernels.finish_decision`): forced pickups,
        the decline budget, the matching, then each robot's order or park cell.
        Changes ``q`` and ``mask`` in place; returns the column chosen per robot."""
        a = self._assignment
        # An empty robot standing on a waiting order takes it: the pickup costs
        # nothing, and no other robot can reach the order while it stands there.
        under = view.cell_order[view.robot_cell[robots]]
        forced = (under != NO_ORDER) & (view.robot_load[robots] == NO_ORDER)
        if forced.any():
            rows = np.flatnonzero(forced)
            hit = keys[rows] == under[rows, None]
            mask[rows] &= hit
            q[rows] = np.where(hit, np.inf, q[rows])
        declines, budget = self._decline_budget(view, robots, keys, mask)
        chosen = _greedy_match_python(q, mask, keys, excl, declines, budget)
        for row, (i, j) in enumerate(zip(robots.tolist(), chosen.tolist(), strict=True)):
            key = int(keys[row, j])
            if key >= 0:
                a[i] = key
            elif j < mask.shape[1] - 1:
                self.park_target[i] = -2 - key
        return chosen

    def _decline_budget(
        self, view: WorldView, robots: np.ndarray, keys: np.ndarray, mask: np.ndarray
    ) -> tuple[np.ndarray | None, int | None]:
        """Which candidates decline work, and how many empty robots may decline.

        The bounded-decline rule: an empty robot may park or stay while orders
        wait (anticipation), but never while an order older than
        ``max_decline_age`` seconds waits for it: the budget is the number of
        empty deciding robots less the number of such overdue orders. Without
        it a learned scorer that prefers parking in states it never saw in
        training (a backlog) feeds its own backlog, and the day collapses.
        """
        limit = self.max_decline_age
        if not np.isfinite(limit):
            return None, None
        orders = view.waiting_orders()
        if len(orders) == 0:
            return None, None
        overdue = int(np.count_nonzero(float(view.now) - view.order_arrival[orders] > limit))
        empty = int(np.count_nonzero(view.robot_load[robots] == NO_ORDER))
        # Park cells and stay; a loaded (chaining) robot's stay is its drop-off.
        declines = (keys < -1) & mask & (view.robot_load[robots] == NO_ORDER)[:, None]
        return declines, max(empty - overdue, 0)

    def _hazard(self, view: WorldView, rates: np.ndarray) -> float:
        """Expected lost arrivals per step while the waiting orders wait."""
        waiting = view.cell_order != NO_ORDER
        return float(rates[waiting].sum())
