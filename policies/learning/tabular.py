"""Tabular Q-learning with dense or sparse tables, and two Double Q variants.

Storages (both follow :class:`QTable`):

- :class:`DenseQTable`: a ``(n_states, n_actions)`` numpy array; states are
  the integers ``0 .. n_states - 1``.
- :class:`SparseQTable`: seed 001's sparse Q-learning, a dict that stores a
  row only for states that were written; states are ints or tuples of ints
  (e.g. seed 001's sensor tuple). Reading an unseen state returns the shared
  ``init`` row *without* storing it, so only visited states cost memory.

:class:`QLearner` runs epsilon-greedy Q-learning on either storage (seed 001
eq. for ``Q_{k+1}``, seed 000's Q-learning slides, seed 004 eq. 3)::

    Q(s, a) <- Q(s, a) + alpha * (y - Q(s, a))
    y = r                                    if terminated
    y = r + gamma * max_a' Q(s2, a')         otherwise (truncation bootstraps)

with ``double="target"`` or ``double="two-table"`` changing ``y`` (see
:class:`QLearner`). Same seed and same transitions give the same values and
actions on either storage.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Hashable, Iterator
from pathlib import Path
from typing import Any, Literal, Protocol, runtime_checkable

import numpy as np

from policies.learning.schedules import Schedule, as_schedule, schedule_from_config
from whsim import modelfile
from whsim.errors import ModelFileError

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "SPARSE_KEY_BYTES",
    "DenseQTable",
    "DoubleMode",
    "QLearner",
    "QTable",
    "SparseQTable",
    "State",
]

State = int | tuple[int, ...]
"""A tabular state: an index (dense or sparse) or a tuple of ints (sparse)."""

DoubleMode = Literal["target", "two-table"] | None

FORMAT = "whsim.tabular-q"
"""The ``format`` field of a saved learner."""
FORMAT_VERSION = 1
"""The newest file format :meth:`QLearner.load` reads."""

SPARSE_KEY_BYTES = 8
"""Per-state overhead counted by :attr:`SparseQTable.nbytes`: one 64-bit
state id, what a compact hash map on the robot (or the saved file) keeps
beside each row. Python's own dict costs far more; see
:attr:`SparseQTable.python_nbytes`."""


@runtime_checkable
class QTable(Protocol):
    """A table of action values ``Q(state, action)``, all ``float64``.

    Attributes:
        n_actions: Actions per state (columns).
        init: The value of every entry never written (optimistic if high).
    """

    n_actions: int
    init: float

    def values(self, state: State) -> np.ndarray:
        """The read-only row ``Q(state, .)`` (the init row if never written)."""
        ...

    def get(self, state: State, action: int) -> float:
        """``Q(state, action)``."""
        ...

    def set(self, state: State, action: int, value: float) -> None:
        """Write ``Q(state, action)``."""
        ...

    def fill(self, init: float) -> None:
        """Forget every value: all entries read ``init`` again."""
        ...

    def copy(self) -> QTable:
        """An independent table with the same values."""
        ...

    def states(self) -> Iterator[State]:
        """The stored states (dense: all of them)."""
        ...

    @property
    def entries(self) -> int:
        """How many Q values are stored."""
        ...

    @property
    def nbytes(self) -> int:
        """Bytes the stored values (and keys, for sparse) take."""
        ...


def _check_action(action: int, n_actions: int) -> int:
    a = int(action)
    if not 0 <= a < n_actions:
        raise IndexError(f"action must be in [0, {n_actions}), got {action!r}")
    return a


def _readonly(row: np.ndarray) -> np.ndarray:
    view = row.view()
    view.flags.writeable = False
    return view


class DenseQTable:
    """A full ``(n_states, n_actions)`` array: every state is stored.

    ``entries == n_states * n_actions`` always (seed 001: 405 x 5 = 2025).

    Args:
        n_states: Number of states; states are ``0 .. n_states - 1``.
        n_actions: Number of actions.
        init: Initial value of every entry.
    """

    def __init__(self, n_states: int, n_actions: int, init: float = 0.0) -> None:
        if n_states < 1 or n_actions < 1:
            raise ValueError(
                f"DenseQTable needs n_states >= 1 and n_actions >= 1, got {n_states}, {n_actions}"
            )
        self.n_states = int(n_states)
        self.n_actions = int(n_actions)
        self.init = float(init)
        self._q = np.full((self.n_states, self.n_actions), self.init, dtype=np.float64)

    def _index(self, state: State) -> int:
        # numpy would wrap negative indices silently: check the range here.
        if not isinstance(state, int | np.integer) or not 0 <= state < self.n_states:
            raise IndexError(f"dense state must be an int in [0, {self.n_states}), got {state!r}")
        return int(state)

    def values(self, state: State) -> np.ndarray:
        """The read-only row ``Q(state, .)``."""
        return _readonly(self._q[self._index(state)])

    def get(self, state: State, action: int) -> float:
        """``Q(state, action)``."""
        return float(self._q[self._index(state), _check_action(action, self.n_actions)])

    def set(self, state: State, action: int, value: float) -> None:
        """Write ``Q(state, action)``."""
        self._q[self._index(state), _check_action(action, self.n_actions)] = value

    def fill(self, init: float) -> None:
        """Set every entry (and :attr:`init`) to ``init``."""
        self.init = float(init)
        self._q.fill(self.init)

    def copy(self) -> DenseQTable:
        """An independent copy."""
        out = DenseQTable(self.n_states, self.n_actions, self.init)
        out._q[...] = self._q
        return out

    def states(self) -> Iterator[State]:
        """``0 .. n_states - 1``."""
        return iter(range(self.n_states))

    def as_array(self) -> np.ndarray:
        """A read-only view of the whole table."""
        return _readonly(self._q)

    @property
    def entries(self) -> int:
        """``n_states * n_actions``."""
        return int(self._q.size)

    @property
    def nbytes(self) -> int:
        """``n_states * n_actions * 8``."""
        return int(self._q.nbytes)

    def __repr__(self) -> str:
        return f"DenseQTable({self.n_states}, {self.n_actions}, init={self.init})"


class SparseQTable:
    """Seed 001's sparse Q table: rows exist only for written states.

    A row is created, filled with ``init``, the first time one of its entries
    is written (:meth:`set`, so the first update of the state). Reads of an
    unseen state (:meth:`values`, :meth:`get`) return the shared ``init`` row
    and store nothing, so greedy look-ups of ``s2`` never grow the table.
    Invariant: ``entries == len(stored states) * n_actions``.

    Seed 001 stores "only values that are non-zero"; storing the whole row of
    a visited state is the same idea at row granularity (a visited state's
    row is what a greedy look-up needs) and keeps ``init != 0`` correct.

    Args:
        n_actions: Number of actions.
        init: Value of every entry never written.
    """

    def __init__(self, n_actions: int, init: float = 0.0) -> None:
        if n_actions < 1:
            raise ValueError(f"SparseQTable needs n_actions >= 1, got {n_actions}")
        self.n_actions = int(n_actions)
        self.init = float(init)
        self._rows: dict[Hashable, np.ndarray] = {}
        self._init_row = _readonly(np.full(self.n_actions, self.init, dtype=np.float64))

    @staticmethod
    def _key(state: State) -> Hashable:
        # np.int64(3) and 3 must be the same state, as must (1, 2) and [1, 2].
        if isinstance(state, int | np.integer) and not isinstance(state, bool):
            return int(state)
        if isinstance(state, tuple | list | np.ndarray):
            return tuple(int(v) for v in state)
        raise TypeError(f"sparse state must be an int or a tuple of ints, got {state!r}")

    def values(self, state: State) -> np.ndarray:
        """The read-only row; the shared init row (not stored) if unseen."""
        row = self._rows.get(self._key(state))
        return self._init_row if row is None else _readonly(row)

    def get(self, state: State, action: int) -> float:
        """``Q(state, action)``; ``init`` for an unseen state (not stored)."""
        return float(self.values(state)[_check_action(action, self.n_actions)])

    def set(self, state: State, action: int, value: float) -> None:
        """Write ``Q(state, action)``, creating the state's row if needed."""
        a = _check_action(action, self.n_actions)
        key = self._key(state)
        row = self._rows.get(key)
        if row is None:
            row = self._rows[key] = np.full(self.n_actions, self.init, dtype=np.float64)
        row[a] = value

    def fill(self, init: float) -> None:
        """Drop every stored row; unseen states read ``init``."""
        self.init = float(init)
        self._rows.clear()
        self._init_row = _readonly(np.full(self.n_actions, self.init, dtype=np.float64))

    def copy(self) -> SparseQTable:
        """An independent copy (same stored states)."""
        out = SparseQTable(self.n_actions, self.init)
        out._rows = {k: row.copy() for k, row in self._rows.items()}
        return out

    def states(self) -> Iterator[State]:
        """The stored states, in first-write order."""
        return iter(list(self._rows))  # type: ignore[arg-type]

    def __contains__(self, state: object) -> bool:
        try:
            return self._key(state) in self._rows  # type: ignore[arg-type]
        except TypeError:
            return False

    def __len__(self) -> int:
        return len(self._rows)

    @property
    def entries(self) -> int:
        """``stored states * n_actions``."""
        return len(self._rows) * self.n_actions

    @property
    def nbytes(self) -> int:
        """Stored values (8 bytes each) plus :data:`SPARSE_KEY_BYTES` per state."""
        return len(self._rows) * (self.n_actions * 8 + SPARSE_KEY_BYTES)

    @property
    def python_nbytes(self) -> int:
        """What this process really spends (``sys.getsizeof`` of dict, keys, rows)."""
        total = sys.getsizeof(self._rows)
        for key, row in self._rows.items():
            total += sys.getsizeof(key) + sys.getsizeof(row)
            if isinstance(key, tuple):
                total += sum(sys.getsizeof(v) for v in key)
        return total

    def __repr__(self) -> str:
        return f"SparseQTable(n_actions={self.n_actions}, init={self.init}, states={len(self)})"


class QLearner:
    """Epsilon-greedy tabular Q-learning, optionally Double Q-learning.

    Acting: with probability ``epsilon`` a uniform random action, else the
    greedy one. Each :meth:`act` call draws exactly one uniform number from
    the learner's ``rng`` (plus one integer when it explores), so a seed fixes
    the whole action sequence on any storage. Greedy ties go to the **lowest
    action index** (``numpy.argmax``), deterministic as STYLE.md asks; use
    optimistic ``init`` values (seed 004's OIV) rather than random ties to
    drive exploration.

    Targets (``gamma`` discounts; ``y = r`` whenever ``terminated``; a
    ``truncated``-only transition still bootstraps):

    - ``double=None``: ``y = r + gamma * max_a Q(s2, a)``.
    - ``double="target"`` (seed 000, Background - Double Q-Learning): a
      current table updated every step and a target table set to a copy of it
      at the start and after every ``target_every`` updates. We implement the
      objective seed 000 writes on its Methods slides,
      ``Y = r + gamma * Q_target(s2, argmax_a Q_current(s2, a))``: the current
      table picks the action, the target table evaluates it. (The Background
      slide's line reads ``Q_current(S_{t+1}, max_a Q_target)``, the roles
      swapped; we follow the Methods slides, i.e. Double DQN's target of van
      Hasselt et al. 2016.) Only ``Q_current`` is updated; acting uses it.
    - ``double="two-table"`` (van Hasselt 2010): tables A and B; each update
      flips a fair coin with ``rng``: with heads A is updated with
      ``y = r + gamma * Q_B(s2, argmax_a Q_A(s2, a))``, with tails B with
      ``y = r + gamma * Q_A(s2, argmax_a Q_B(s2, a))``. Exactly one table
      changes per update; acting is greedy on ``Q_A + Q_B``.

    Clocks for schedules: ``steps`` counts updates, ``episodes`` counts
    updates with ``terminated or truncated`` (call :meth:`end_episode` if an
    episode ends without one), and ``update_count(s, a)`` counts earlier
    updates of the pair (for :class:`~policies.learning.schedules.InverseCount`).

    Args:
        table: The (current / A) table; the learner owns and updates it.
        n_actions: Must equal ``table.n_actions`` (checked); ``None`` takes it.
        alpha: Step size, a float or a schedule (clock step/episode/count).
        gamma: Discount factor in ``[0, 1]``.
        epsilon: Exploration rate, a float or a schedule (clock step/episode).
        rng: A seed or ``numpy.random.Generator`` (the learner's own stream).
        double: ``None``, ``"target"`` or ``"two-table"``.
        target_every: ``m``, updates between target copies (``"target"`` only).
        optimistic_init: If given, the table is reset so every entry reads this
            value (seed 004's optimistic initial values); the second table is
            made from it.
    """

    def __init__(
        self,
        table: QTable,
        n_actions: int | None = None,
        alpha: float | Schedule = 0.1,
        gamma: float = 0.9,
        epsilon: float | Schedule = 0.01,
        rng: int | np.random.Generator | None = None,
        double: DoubleMode = None,
        target_every: int = 100,
        optimistic_init: float | None = None,
    ) -> None:
        if n_actions is not None and n_actions != table.n_actions:
            raise ValueError(f"n_actions={n_actions} but the table has {table.n_actions} actions")
        if not 0.0 <= gamma <= 1.0:
            raise ValueError(f"gamma must be in [0, 1], got {gamma}")
        if double not in (None, "target", "two-table"):
            raise ValueError(f"double must be None, 'target' or 'two-table', got {double!r}")
        if target_every < 1:
            raise ValueError(f"target_every must be >= 1, got {target_every}")
        self.alpha = as_schedule(alpha)
        self.epsilon = as_schedule(epsilon)
        if self.epsilon.clock == "count":
            raise ValueError("epsilon cannot use the 'count' clock; use 'step' or 'episode'")
        self.gamma = float(gamma)
        self.double: DoubleMode = double
        self.target_every = int(target_every)
        self.n_actions = table.n_actions
        self.rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        if optimistic_init is not None:
            table.fill(optimistic_init)
        self.table = table
        # "target": the frozen copy; "two-table": table B. None for plain Q.
        self.other: QTable | None = None if double is None else table.copy()
        self.steps = 0
        self.episodes = 0
        self._counts: dict[tuple[Hashable, int], int] = {}
        self.schema: dict[str, Any] | None = None

    @property
    def tables(self) -> tuple[QTable, ...]:
        """The tables the learner holds: ``(table,)`` or ``(table, other)``."""
        return (self.table,) if self.other is None else (self.table, self.other)

    @property
    def target_table(self) -> QTable:
        """The target table (``double="target"``) or table B (``"two-table"``)."""
        if self.other is None:
            raise AttributeError("plain Q-learning has no second table")
        return self.other

    def q_values(self, state: State) -> np.ndarray:
        """The values acting is greedy on (``Q_A + Q_B`` for two-table)."""
        if self.double == "two-table":
            return self.table.values(state) + self.target_table.values(state)
        return self.table.values(state)

    def greedy(self, state: State) -> int:
        """The greedy action; ties go to the lowest action index."""
        return int(np.argmax(self.q_values(state)))

    def current_epsilon(self) -> float:
        """Epsilon at the learner's current step / episode."""
        return self.epsilon(self.steps if self.epsilon.clock == "step" else self.episodes)

    def act(self, state: State) -> int:
        """Epsilon-greedy action for ``state`` (one uniform draw per call)."""
        if self.rng.random() < self.current_epsilon():
            return int(self.rng.integers(self.n_actions))
        return self.greedy(state)

    def update_count(self, state: State, action: int) -> int:
        """Updates of ``(state, action)`` made so far."""
        return self._counts.get((_count_key(state), int(action)), 0)

    def _alpha(self, key: tuple[Hashable, int]) -> float:
        clock = self.alpha.clock
        if clock == "count":
            return self.alpha(self._counts.get(key, 0))
        return self.alpha(self.steps if clock == "step" else self.episodes)

    def target(
        self, reward: float, next_state: State, terminated: bool, learn: QTable, judge: QTable
    ) -> float:
        """``y`` with ``learn`` choosing the action at ``next_state`` and ``judge`` scoring it."""
        if terminated:
            return float(reward)
        a_star = int(np.argmax(learn.values(next_state)))
        return float(reward) + self.gamma * float(judge.values(next_state)[a_star])

    def update(
        self,
        state: State,
        action: int,
        reward: float,
        next_state: State,
        terminated: bool,
        truncated: bool = False,
    ) -> float:
        """One Q-learning update from a transition; returns the TD error ``y - Q(s, a)``.

        Args:
            state: ``s``.
            action: ``a``, the action taken in ``s``.
            reward: ``r``.
            next_state: ``s2``; ignored when ``terminated``.
            terminated: The episode ended in a terminal state: no bootstrap.
            truncated: The episode was cut off (time limit): still bootstraps.
        """
        action = _check_action(action, self.n_actions)
        key = (_count_key(state), action)
        alpha = self._alpha(key)
        if self.double is None:
            learn = judge = self.table
        # "target" always learns the current table; "two-table" flips a coin
        # (one draw per update) between A (judged by B) and B (judged by A).
        elif self.double == "target" or self.rng.random() < 0.5:
            learn, judge = self.table, self.target_table
        else:
            learn, judge = self.target_table, self.table
        y = self.target(reward, next_state, terminated, learn, judge)
        old = learn.get(state, action)
        td = y - old
        learn.set(state, action, old + alpha * td)
        self._counts[key] = self._counts.get(key, 0) + 1
        self.steps += 1
        if self.double == "target" and self.steps % self.target_every == 0:
            self.other = self.table.copy()
        if terminated or truncated:
            self.episodes += 1
        return td

    def end_episode(self) -> None:
        """Count an episode that ended without a terminated/truncated update."""
        self.episodes += 1

    # ----------------------------------------------------------------- files

    def config(self) -> dict[str, Any]:
        """The learner's hyper-parameters and clocks, JSON-able."""
        table = self.table
        return {
            "storage": "dense" if isinstance(table, DenseQTable) else "sparse",
            "n_states": table.n_states if isinstance(table, DenseQTable) else None,
            "n_actions": self.n_actions,
            "init": table.init,
            "alpha": self.alpha.to_config(),
            "epsilon": self.epsilon.to_config(),
            "gamma": self.gamma,
            "double": self.double,
            "target_every": self.target_every,
            "steps": self.steps,
            "episodes": self.episodes,
        }

    def save(
        self,
        path: str | Path,
        schema: dict[str, Any] | None = None,
        *,
        scenario: str = "",
        method: str = "tabular-q",
    ) -> Path:
        """Write the tables, visit counts and config to an ``.npz`` file.

        The file holds ``format``, ``version``, ``config`` (JSON) and
        ``schema`` (JSON: the observation / feature schema the states come
        from, or the learner's own :attr:`schema`), and plain arrays; it
        loads with ``allow_pickle=False``. The rng state is not saved.
        ``PATH.json`` (:func:`whsim.modelfile.write_sidecar`) records the
        file's SHA-256, the scenario, the method and the versions.

        Args:
            path: Destination file (``.npz`` is appended if missing).
            schema: The state schema; defaults to :attr:`schema`.
            scenario: Scenario trained on (default: the schema's ``scenario``).
            method: Training method, recorded in the sidecar.

        Returns:
            The path written (numpy appends ``.npz`` if missing).
        """
        path = Path(path)
        if path.suffix != ".npz":
            path = path.with_name(path.name + ".npz")
        arrays: dict[str, np.ndarray] = {}
        for name, table in zip(("q", "other"), self.tables, strict=False):
            if isinstance(table, DenseQTable):
                arrays[f"{name}_values"] = np.array(table.as_array())
            elif isinstance(table, SparseQTable):
                keys = list(table.states())
                arrays[f"{name}_states"] = _encode_states(keys)
                arrays[f"{name}_values"] = np.array(
                    [table.values(k) for k in keys], dtype=np.float64
                ).reshape(len(keys), self.n_actions)
            else:
                raise TypeError(f"cannot save a {type(table).__name__}")
        count_keys = list(self._counts)
        arrays["count_states"] = _encode_states([k[0] for k in count_keys])
        arrays["count_actions"] = np.array([k[1] for k in count_keys], dtype=np.int64)
        arrays["count_values"] = np.array(list(self._counts.values()), dtype=np.int64)
        meta = schema if schema is not None else self.schema
        np.savez(
            path,
            format=np.array(FORMAT),
            version=np.array(FORMAT_VERSION),
            config=np.array(json.dumps(self.config())),
            schema=np.array(json.dumps(meta)),
            **arrays,
        )
        scenario = scenario or modelfile.scenario_of(meta)
        modelfile.write_sidecar(path, scenario=scenario, method=method)
        return path

    @classmethod
    def load(cls, path: str | Path, rng: int | np.random.Generator | None = None) -> QLearner:
        """A learner from a file written by :meth:`save`.

        Args:
            path: The ``.npz`` file.
            rng: Seed or generator for the loaded learner (rng state is not saved).

        Raises:
            ModelFileError: the file is missing, not a readable ``.npz``, not a
                whsim tabular-Q file, of a newer format version, or its arrays
                do not match its config.
        """
        path = Path(path)
        if not path.is_file():
            raise ModelFileError(f"{path}: no such Q-table file; train one and save() it first")
        data, _ = modelfile.read_npz(path)
        fmt = str(data["format"]) if "format" in data else None
        if fmt != FORMAT:
            raise ModelFileError(
                f"{path}: format is {fmt!r}, expected {FORMAT!r}; "
                "is this a Q-table saved by QLearner.save()?"
            )
        version = int(data["version"]) if "version" in data else -1
        if not 1 <= version <= FORMAT_VERSION:
            raise ModelFileError(
                f"{path}: format version {version} is not supported (this whsim reads 1.."
                f"{FORMAT_VERSION}); upgrade whsim or retrain"
            )
        try:
            config = json.loads(str(data["config"]))
            learner = cls._from_config(config, data, rng)
            learner.schema = json.loads(str(data["schema"])) if "schema" in data else None
        except ModelFileError:
            raise
        except (KeyError, ValueError, TypeError, IndexError) as exc:
            raise ModelFileError(
                f"{path}: corrupt or incompatible Q-table file ({modelfile.first_line(exc)})"
            ) from None
        return learner

    @classmethod
    def _from_config(
        cls,
        config: dict[str, Any],
        data: dict[str, np.ndarray],
        rng: int | np.random.Generator | None,
    ) -> QLearner:
        n_actions = int(config["n_actions"])
        storage = config["storage"]
        double = config["double"]
        names = ("q",) if double is None else ("q", "other")
        tables: list[QTable] = []
        for name in names:
            values = np.asarray(data[f"{name}_values"], dtype=np.float64)
            if storage == "dense":
                dense = DenseQTable(int(config["n_states"]), n_actions, float(config["init"]))
                if values.shape != (dense.n_states, n_actions):
                    raise ValueError(
                        f"{name}_values has shape {values.shape}, config says "
                        f"{(dense.n_states, n_actions)}"
                    )
                dense._q[...] = values
                tables.append(dense)
            elif storage == "sparse":
                sparse = SparseQTable(n_actions, float(config["init"]))
                keys = _decode_states(data[f"{name}_states"])
                if values.shape != (len(keys), n_actions):
                    raise ValueError(
                        f"{name}_values has shape {values.shape}, expected {(len(keys), n_actions)}"
                    )
                for key, row in zip(keys, values, strict=True):
                    for a in range(n_actions):
                        sparse.set(key, a, float(row[a]))
                tables.append(sparse)
            else:
                raise ValueError(f"unknown storage {storage!r}")
        learner = cls(
            tables[0],
            alpha=schedule_from_config(config["alpha"]),
            gamma=float(config["gamma"]),
            epsilon=schedule_from_config(config["epsilon"]),
            rng=rng,
            double=double,
            target_every=int(config["target_every"]),
        )
        if double is not None:
            learner.other = tables[1]
        learner.steps = int(config["steps"])
        learner.episodes = int(config["episodes"])
        states = _decode_states(data["count_states"])
        actions = data["count_actions"].tolist()
        counts = data["count_values"].tolist()
        if not len(states) == len(actions) == len(counts):
            raise ValueError("visit-count arrays differ in length")
        learner._counts = {
            (_count_key(s), int(a)): int(n) for s, a, n in zip(states, actions, counts, strict=True)
        }
        return learner


def _count_key(state: State) -> Hashable:
    if isinstance(state, int | np.integer):
        return int(state)
    return tuple(int(v) for v in state)


def _encode_states(states: list[Hashable]) -> np.ndarray:
    """Ints -> 1-D int64 array; equal-length int tuples -> 2-D int64 array."""
    if not states:
        return np.zeros(0, dtype=np.int64)
    if all(isinstance(s, int) for s in states):
        return np.array(states, dtype=np.int64)
    if all(isinstance(s, tuple) for s in states) and len({len(s) for s in states}) == 1:  # type: ignore[arg-type]
        return np.array(states, dtype=np.int64)
    raise TypeError("cannot save states that mix ints and tuples, or tuples of unequal length")


def _decode_states(arr: np.ndarray) -> list[State]:
    arr = np.asarray(arr)
    if arr.dtype.kind not in "iu":
        raise ValueError(f"state arrays must be integers, got dtype {arr.dtype}")
    if arr.ndim == 1:
        return [int(v) for v in arr]
    if arr.ndim == 2:
        return [tuple(int(v) for v in row) for row in arr]
    raise ValueError(f"state array must be 1-D or 2-D, got shape {arr.shape}")
