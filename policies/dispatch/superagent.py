"""The seed's Double-DQN super-agent (methods 1-5) as a dispatcher + navigator pair.

Seed 000 (sections RL methods, Architecture, Methods 1-5): one centralised
"super-agent" moves the whole fleet; it never assigns orders. Orders are picked
up when an empty robot ends its move on a waiting order's cell, and fulfilled
when a loaded robot reaches an entrance. The SimPy engine separates
dispatching from navigation, so a trained super-agent runs there as a pair:

* the dispatcher ``ddqn-m1`` ... ``ddqn-m5`` (:class:`SuperAgentDispatcher`)
  reads the world, computes the network's greedy moves, and assigns orders the
  way the learning env does (:func:`puppet_assignment`);
* the navigator ``superagent`` (:class:`SuperAgentNavigator`) plays the moves
  its paired dispatcher computed this tick. The dispatcher names it
  (``navigator = "superagent"``), so ``whsim run seed-replica --policy
  ddqn-m1:model=PATH`` needs no ``--navigator``.

The pure-numpy pieces here (observation encoding, the puppet assignment, the
joint-action code) are shared with :class:`whsim.envs.dispatch.DispatchEnv`, so
a model sees the same features in training and in the engine.

**Assignment rule** (:func:`puppet_assignment`): before the world applies the
moves, each empty robot (lowest id first) is assigned the waiting order on the
cell its move leads to (its own cell for STAY or a move into a wall), if any
and if no lower-id robot took it; everything else is unassigned. The world
then picks the order up when the robot really stands there after the move
(:meth:`whsim.world.World.step`); a move that a collision refuses picks
nothing up this tick. A loaded robot gets no assignment (no chaining).
"""

from __future__ import annotations

import weakref
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from whsim import modelfile
from whsim.errors import ModelFileError, PolicyParamError
from whsim.layout import Action
from whsim.world import NO_ORDER

if TYPE_CHECKING:
    from policies.base import PolicyContext
    from whsim.layout import Layout
    from whsim.world import WorldView

__all__ = [
    "METHODS",
    "N_MOVES",
    "SuperAgentDispatcher",
    "SuperAgentNavigator",
    "decode_joint",
    "encode_joint",
    "encode_obs",
    "obs_shape",
    "puppet_assignment",
]

N_MOVES = len(Action)
"""Moves per robot: 0 stay, 1 up, 2 down, 3 left, 4 right (:class:`~whsim.layout.Action`)."""

METHODS = ("m1", "m2", "m3", "m4", "m5")
"""The seed's five methods."""

JOINT_METHODS = ("m4",)
"""Methods with the joint ``5**n`` output layer; the others split it per robot."""


# ----------------------------------------------------------------- actions
def encode_joint(moves: np.ndarray) -> int:
    """Joint action index of per-robot moves: robot 0 is the most significant digit.

    ``(0, 0) -> 0`` (both stay), ``(4, 4) -> 24`` (both right), as the seed's
    Method 4 slide numbers its 25 nodes.
    """
    a = 0
    for m in np.asarray(moves, dtype=np.int64).tolist():
        a = a * N_MOVES + int(m)
    return a


def decode_joint(action: int, n_robots: int) -> np.ndarray:
    """Per-robot moves of a joint action index (inverse of :func:`encode_joint`)."""
    out = np.zeros(n_robots, dtype=np.int64)
    a = int(action)
    for i in range(n_robots - 1, -1, -1):
        out[i] = a % N_MOVES
        a //= N_MOVES
    return out


# ----------------------------------------------------------- observations
def obs_shape(layout: Layout, n_robots: int, obs: str) -> tuple[int, ...]:
    """Shape of the ``"flat"`` or ``"grid"`` observation (see :func:`encode_obs`)."""
    if obs == "flat":
        return ((n_robots + 1) * layout.n_cells + n_robots,)
    if obs == "grid":
        rows, cols = layout.shape
        return (2 * n_robots + 3, rows, cols)
    raise ValueError(f"obs must be 'flat' or 'grid', got {obs!r}")


def encode_obs(
    view: WorldView, obs: str, out: np.ndarray | None = None, compiled: bool = True
) -> np.ndarray:
    """The super-agent's observation of the world, float32 in [0, 1].

    * ``"flat"`` (the seed's "flattened state vector"): for each robot a
      one-hot of its cell (``n_cells``), then each robot's loaded flag
      (``n_robots``), then the order map (``n_cells``: 1 where an order waits).
      Length ``(n_robots + 1) * n_cells + n_robots``.
    * ``"grid"`` (the seed's Method 6 CNN input): a ``(2 n + 3, rows, cols)``
      image: plane ``i`` marks robot ``i``'s square, plane ``n + i`` marks it
      again when robot ``i`` is loaded, then the waiting orders, the entrances
      and the free squares.

    The flat vector is written by one compiled loop (:func:`_encode_flat`)
    where numba is installed (the Dispatch-v0 env encodes every step);
    ``compiled=False`` runs the numpy code it is tested against.
    """
    layout = view.layout
    n = view.n_robots
    cells = view.robot_cell
    if obs == "flat" and compiled and _COMPILED:
        c = layout.n_cells
        x = np.empty((n + 1) * c + n, dtype=np.float32) if out is None else out
        _encode_flat(cells, view.robot_load, view.cell_order, c, x)
        return x
    loaded = view.robot_load != NO_ORDER
    waiting = view.cell_order != NO_ORDER
    if obs == "flat":
        c = layout.n_cells
        x = np.zeros((n + 1) * c + n, dtype=np.float32) if out is None else out
        if out is not None:
            x[:] = 0.0
        x[np.arange(n) * c + cells] = 1.0
        x[n * c : n * c + n] = loaded
        x[n * c + n :] = waiting
        return x
    rows, cols = layout.shape
    x = np.zeros((2 * n + 3, rows, cols), dtype=np.float32) if out is None else out
    if out is not None:
        x[:] = 0.0
    rc = layout.coords
    r, cc = rc[cells, 0], rc[cells, 1]
    x[np.arange(n), r, cc] = 1.0
    x[n + np.arange(n), r, cc] = loaded
    o = rc[waiting]
    x[2 * n, o[:, 0], o[:, 1]] = 1.0
    e = rc[layout.entrances]
    x[2 * n + 1, e[:, 0], e[:, 1]] = 1.0
    x[2 * n + 2] = layout.free
    return x


# -------------------------------------------------------------- assignment
def puppet_assignment(view: WorldView, moves: np.ndarray) -> np.ndarray:
    """Orders for the robots about to make ``moves`` (the module's assignment rule).

    An empty robot whose move ends on a waiting order's cell (or that stays on
    one, a move off the grid included) is assigned that order, lower robot id
    first. Compiled (:func:`_puppet`) where numba is installed: a training
    step calls it once per env step; :func:`puppet_assignment_arrays` is the
    reference it is tested against.
    """
    if _COMPILED:
        a = np.empty(view.n_robots, dtype=np.int64)
        if _puppet(view.robot_cell, np.asarray(moves, dtype=np.int64), view.layout.neighbors,
                   view.cell_order, view.robot_load, view.n_waiting, a):  # fmt: skip
            return a
    return puppet_assignment_arrays(view, moves)


def puppet_assignment_arrays(view: WorldView, moves: np.ndarray) -> np.ndarray:
    """:func:`puppet_assignment` in numpy."""
    n = view.n_robots
    a = np.full(n, NO_ORDER, dtype=np.int64)
    if view.n_waiting == 0:
        return a
    cells = view.robot_cell
    dest = view.layout.neighbors[cells, np.asarray(moves, dtype=np.int64)]
    dest = np.where(dest < 0, cells, dest)
    orders = view.cell_order[dest]
    free = (view.robot_load == NO_ORDER) & (orders != NO_ORDER)
    taken: set[int] = set()
    for i in np.flatnonzero(free).tolist():
        o = int(orders[i])
        if o not in taken:
            taken.add(o)
            a[i] = o
    return a


def _puppet(cells, moves, neighbors, cell_order, robot_load, n_waiting, out):
    """:func:`puppet_assignment_arrays` as a loop, into ``out``; False (the
    numpy path then fails or indexes as it does) when a move is not an action."""
    r = cells.shape[0]
    for i in range(r):
        out[i] = NO_ORDER
        if moves.shape[0] != r or moves[i] < 0 or moves[i] >= neighbors.shape[1]:
            return False
    if n_waiting == 0:
        return True
    for i in range(r):
        dest = neighbors[cells[i], moves[i]]
        if dest < 0:
            dest = cells[i]
        o = cell_order[dest]
        if robot_load[i] != NO_ORDER or o == NO_ORDER:
            continue
        for k in range(i):
            if out[k] == o:
                o = NO_ORDER  # taken by a lower robot id
                break
        out[i] = o
    return True


def _encode_flat(cells, robot_load, cell_order, n_cells, out):
    """:func:`encode_obs`'s flat vector as one loop, into ``out``."""
    n = cells.shape[0]
    out[:] = 0.0
    for i in range(n):
        out[i * n_cells + cells[i]] = 1.0
        if robot_load[i] != NO_ORDER:
            out[n * n_cells + i] = 1.0
    base = n * n_cells + n
    for k in range(n_cells):
        if cell_order[k] != NO_ORDER:
            out[base + k] = 1.0


_COMPILED = False
try:  # compiled: the Dispatch-v0 env calls them every step
    from numba import njit

    _puppet = njit(cache=True)(_puppet)
    _encode_flat = njit(cache=True)(_encode_flat)
    _COMPILED = True
except ImportError:  # pragma: no cover - numba is a core dependency
    pass


# ---------------------------------------------------------------- policies
_PAIRS: weakref.WeakKeyDictionary[Any, SuperAgentDispatcher] = weakref.WeakKeyDictionary()
"""World view -> the super-agent dispatcher driving it (its navigator looks it up)."""


class SuperAgentDispatcher:
    """Seed 000's trained Double-DQN super-agent (pass ``model=PATH``); pairs with ``superagent``.

    Each tick it encodes the world, takes the network's greedy moves (one
    5-way head per robot, or the joint ``5**n`` output of Method 4) and
    assigns orders by :func:`puppet_assignment`; the ``superagent`` navigator
    plays those moves. The model file must have been trained for this
    method (``whsim train SCENARIO --method mK``).

    Args:
        model: Path of a model file written by ``whsim train`` (required).
    """

    name: ClassVar[str] = "ddqn"
    method: ClassVar[str] = ""
    needs_every_tick: ClassVar[bool] = True
    navigator: ClassVar[str] = "superagent"

    def __init__(self, model: str = "") -> None:
        if not model:
            raise PolicyParamError(
                f"dispatcher {self.name!r} needs a trained model: "
                f"{self.name}:model=PATH (train one with `whsim train SCENARIO "
                f"--method {self.method} --out DIR`, then use DIR/model.pt)"
            )
        from policies.learning.branching import SuperAgent

        self.model_path = str(model)
        # SHA check first: torch reads a zip with flipped bytes without complaint.
        if Path(model).is_file():
            modelfile.verify(model)
        self.agent = SuperAgent.load(model, training=False)
        if self.method and self.agent.method != self.method:
            raise ModelFileError(
                f"{model}: the model was trained for method {self.agent.method!r}, "
                f"not {self.method!r}; use ddqn-{self.agent.method}:model={model}"
            )
        self._moves: np.ndarray | None = None

    @classmethod
    def from_agent(cls, agent: Any) -> SuperAgentDispatcher:
        """A dispatcher around an in-memory agent (evaluation during training)."""
        self = cls.__new__(cls)
        self.model_path = ""
        self.agent = agent
        self._moves = None
        return self

    def reset(self, view: WorldView, rng: np.random.Generator, context: PolicyContext) -> None:
        schema = self.agent.obs_schema
        n_cells = int(schema.get("n_cells", view.layout.n_cells))
        n_robots = int(schema.get("n_robots", view.n_robots))
        shape = tuple(schema.get("shape", ()))
        if (n_cells, n_robots) != (view.layout.n_cells, view.n_robots) or (
            shape and shape != obs_shape(view.layout, view.n_robots, self.agent.obs)
        ):
            raise ModelFileError(
                f"{self.model_path or 'model'}: trained for {n_robots} robots on "
                f"{n_cells} cells (scenario {schema.get('scenario', '?')!r}); this "
                f"scenario has {view.n_robots} robots on {view.layout.n_cells} cells"
            )
        trained_on = schema.get("scenario")
        if self.model_path:  # an in-memory agent (training) is on its own scenario
            modelfile.check_scenario(self.model_path, trained_on, context.scenario_name)
        self._weights = self.agent.numpy_policy()
        self._moves = np.zeros(view.n_robots, dtype=np.int64)
        self._buf = np.zeros(obs_shape(view.layout, view.n_robots, self.agent.obs), np.float32)
        _PAIRS[view] = self

    def assign(self, view: WorldView) -> np.ndarray:
        x = encode_obs(view, self.agent.obs, self._buf)
        self._moves = self.agent.greedy_moves(x, self._weights)
        return puppet_assignment(view, self._moves)

    @property
    def moves(self) -> np.ndarray:
        """The moves computed this tick (read by the ``superagent`` navigator)."""
        if self._moves is None:
            raise RuntimeError("the super-agent dispatcher has not been reset")
        return self._moves


def _method_class(method: str) -> type[SuperAgentDispatcher]:
    doc = (
        f"Seed 000's Double-DQN super-agent, method {method[1:]} (needs model=PATH; "
        "navigator superagent)."
    )
    return type(
        f"SuperAgent{method.upper()}",
        (SuperAgentDispatcher,),
        {"name": f"ddqn-{method}", "method": method, "__doc__": doc, "__module__": __name__},
    )


SuperAgentM1 = _method_class("m1")
SuperAgentM2 = _method_class("m2")
SuperAgentM3 = _method_class("m3")
SuperAgentM4 = _method_class("m4")
SuperAgentM5 = _method_class("m5")


class SuperAgentNavigator:
    """Plays the moves of the paired ddqn-m1 ... ddqn-m5 super-agent dispatcher."""

    name: ClassVar[str] = "superagent"

    def reset(self, view: WorldView, rng: np.random.Generator, context: PolicyContext) -> None:
        self._view = view

    def moves(self, view: WorldView, goals: np.ndarray) -> np.ndarray:
        dispatcher = _PAIRS.get(view)
        if dispatcher is None:
            raise PolicyParamError(
                "navigator 'superagent' plays a super-agent's moves: pair it with a "
                "ddqn-m1 ... ddqn-m5 dispatcher (--policy ddqn-m1:model=PATH)"
            )
        return dispatcher.moves
