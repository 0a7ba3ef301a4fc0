"""Many days of one scenario under several policies: serially, on a process pool, or on Dask.

The unit of work is one (policy pair, day). A day is independent of every
other given the scenario, its day number and the policy specs: day k's seed
is ``SeedSequence(scenario.seed, spawn_key=(k,))`` whoever runs it (see
:mod:`whsim.engine`), so the tables are identical whatever the executor,
the number of workers or the order in which days finish.

Executors:

* ``serial``: in this process, one day after another.
* ``process``: a :class:`concurrent.futures.ProcessPoolExecutor` of ``jobs``
  workers started with ``spawn`` (safe whatever threads this process runs).
  The default when there is more than one day to run and more than one core
  to run them on; otherwise ``serial``, which costs no pool start-up.
* ``dask``: a ``distributed.LocalCluster`` of ``jobs`` single-threaded worker
  processes, started and closed here; or, with ``scheduler``, the Dask
  cluster at that address (its workers need whsim, and any plugin policies,
  installed). Dask is the optional extra ``whsim[dask]``.

The scenario travels once to each worker, with its built layout, so remote
workers need no map files; so does each pair's pair of policies, built once
here and pickled as built: a task unpickles a fresh copy, so no worker
re-reads a model file or imports what only loading one needs (torch), and
every executor starts each day from the same bytes. Tasks are sent day by
day (day 1 of every pair, then day 2, ...), so an interrupted sweep keeps
paired days.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import os
import pickle
import signal
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal

from policies.base import make_dispatcher, make_navigator
from whsim.errors import WhsimError

# The engine (numba, scipy) is imported where a day is prepared or run, not
# here: ``whsim compare`` starts its WarmPool first thing, and the workers
# boot while this process imports the engine (see WarmPool).
if TYPE_CHECKING:
    from whsim.metrics import DayResult, RunResult
    from whsim.scenario import Scenario

__all__ = [
    "EXECUTORS",
    "Executor",
    "Pair",
    "WarmPool",
    "check_pairs",
    "default_jobs",
    "run_sweep",
]

Executor = Literal["serial", "process", "dask"]
"""How a sweep runs its days."""

Pair = tuple[str | None, str | None]
"""A (dispatcher spec, navigator spec); None keeps the scenario's policy."""

EXECUTORS: tuple[Executor, ...] = ("serial", "process", "dask")

OnResult = Callable[[int, "DayResult"], None]


@dataclass(frozen=True)
class _Task:
    """One day of one pair; the pair's policies are in the :class:`_Work`."""

    pair: int
    day: int


@dataclass(frozen=True)
class _Work:
    """What every task of a sweep shares; sent once to each worker.

    Attributes:
        scenario: The scenario, its layout built.
        policies: Per pair, ``pickle.dumps((dispatcher, navigator))`` of the
            policies just built from their specs (before any ``reset``):
            unpickling gives a fresh copy for each day, as building anew
            would, without re-reading model files. One blob per pair keeps
            any reference between the two policies.
    """

    scenario: Scenario
    policies: tuple[bytes, ...]


def run_sweep(
    scenario: Scenario,
    pairs: list[Pair],
    days: int | None = None,
    *,
    executor: Executor | None = None,
    jobs: int | None = None,
    scheduler: str | None = None,
    on_result: OnResult | None = None,
    pool: WarmPool | None = None,
) -> list[RunResult]:
    """Simulate ``days`` days of ``scenario`` under each (dispatcher, navigator) pair.

    Args:
        scenario: The resolved scenario (e.g. from :func:`~whsim.scenario.load_scenario`).
        pairs: ``(dispatcher, navigator)`` specs (``NAME`` or ``NAME:k=v;...``);
            None keeps the scenario's ``dispatch`` / ``navigation``.
        days: Days per pair (default: ``scenario.days``); day k uses seed child k.
        executor: ``"serial"``, ``"process"`` or ``"dask"``. Default: ``"dask"``
            when ``scheduler`` is given, else ``"process"`` when there is more
            than one (pair, day) to run and ``jobs`` is more than one, else
            ``"serial"`` (a pool of one worker only adds its start-up).
        jobs: Worker processes for ``process`` and a local Dask cluster
            (default: :func:`default_jobs`, the usable cores); ignored by
            ``serial`` and by a remote cluster, which has its own workers.
        scheduler: A Dask scheduler address (``tcp://HOST:PORT``); implies ``dask``.
        on_result: Called in this process as ``on_result(pair_index, day_result)``
            as each day arrives (in completion order), e.g. to advance a progress bar.
        pool: A :class:`WarmPool` started earlier: the process executor runs
            on its workers (booted while the caller was busy) instead of
            starting its own; its ``jobs`` replace ``jobs``.

    Returns:
        One :class:`~whsim.metrics.RunResult` per pair, in the order of ``pairs``,
        labelled as :func:`~whsim.engine.simulate` labels them, days in day
        order, ``complete`` True. The tables do not depend on the executor.

    Raises:
        WhsimError: An unknown policy or parameter (raised before any work is
            sent), a bad executor or ``jobs``, ``scheduler`` with a non-Dask
            executor, Dask not installed, or an unreachable scheduler.
        KeyboardInterrupt: On Ctrl-C pending days are cancelled and the workers
            shut down; ``exc.result`` holds one RunResult per pair with the
            finished days only (in day order, ``complete`` False).
    """
    chosen = _check_executor(executor, scheduler)
    n_days = scenario.days if days is None else int(days)
    if n_days < 1:
        raise WhsimError(f"days: must be >= 1, got {n_days}")
    if jobs is not None and int(jobs) < 1:
        raise WhsimError(f"jobs: must be >= 1, got {jobs}")
    if not pairs:
        raise WhsimError("pairs: give at least one (dispatcher, navigator) pair")
    n_jobs = int(jobs) if jobs is not None else default_jobs()

    runs, built = _prepare_runs(scenario, pairs)
    work = _Work(
        scenario, tuple(_pickle_policies(run, b) for run, b in zip(runs, built, strict=True))
    )
    tasks = [_Task(i, day) for day in range(1, n_days + 1) for i in range(len(pairs))]
    executor = chosen or ("process" if len(tasks) > 1 and n_jobs > 1 else "serial")
    finished: dict[tuple[int, int], DayResult] = {}

    def record(task: _Task, result: DayResult) -> None:
        finished[task.pair, task.day] = result
        if on_result is not None:
            on_result(task.pair, result)

    try:
        if executor == "serial":
            _run_serial(work, tasks, record)
        elif executor == "process" and pool is not None:
            pool.run(work, tasks, record)
        elif executor == "process":
            _run_processes(work, tasks, record, min(n_jobs, len(tasks)))
        else:
            _run_dask(work, tasks, record, min(n_jobs, len(tasks)), scheduler)
    except KeyboardInterrupt as exc:
        exc.result = _collect(runs, finished, complete=False)  # type: ignore[attr-defined]
        raise
    return _collect(runs, finished, complete=True)


def check_pairs(scenario: Scenario, pairs: list[Pair]) -> list[str]:
    """Resolve and build each pair's policies once; return the run labels.

    Raises:
        WhsimError: An unknown policy name or parameter (``PolicyNotFound``,
            ``PolicyParamError``), with a did-you-mean suggestion.
    """
    return [run.label for run in _prepare_runs(scenario, pairs)[0]]


def default_jobs() -> int:
    """The CPU cores this process may use (its affinity mask where the OS has one)."""
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return os.cpu_count() or 1


# ------------------------------------------------------------------ set-up
def _check_executor(executor: str | None, scheduler: str | None) -> Executor | None:
    """The executor asked for, checked; None: choose by the work (see :func:`run_sweep`)."""
    if executor is None:
        return "dask" if scheduler is not None else None
    if executor not in EXECUTORS:
        raise WhsimError(f"executor: must be one of {', '.join(EXECUTORS)}, got {executor!r}")
    if scheduler is not None and executor != "dask":
        raise WhsimError(
            f"scheduler {scheduler!r} needs the dask executor, got executor {executor!r}; "
            "drop the executor or use dask"
        )
    return executor  # type: ignore[return-value]


def _prepare_runs(
    scenario: Scenario, pairs: list[Pair]
) -> tuple[list[RunResult], list[tuple[Any, Any]]]:
    """Resolve each pair and build its policies once, so bad input fails before any work.

    Returns:
        The empty run of each pair and its (dispatcher, navigator) as built.
    """
    from whsim.engine import policy_label, resolve_policies, scenario_navigator
    from whsim.metrics import RunResult

    runs, built = [], []
    default_navigator = scenario_navigator(scenario)
    for dispatcher, navigator in pairs:
        d_spec, n_spec = resolve_policies(scenario, dispatcher, navigator)
        built.append((make_dispatcher(d_spec), make_navigator(n_spec)))
        runs.append(
            RunResult(
                scenario=scenario,
                label=policy_label(d_spec, n_spec, default_navigator),
                dispatcher=str(d_spec),
                navigator=str(n_spec),
                complete=False,
            )
        )
    return runs, built


def _pickle_policies(run: RunResult, policies: tuple[Any, Any]) -> bytes:
    """The pair's freshly built policies as bytes; a clear error if they cannot travel."""
    try:
        return pickle.dumps(policies, protocol=pickle.HIGHEST_PROTOCOL)
    except (pickle.PicklingError, TypeError, AttributeError) as exc:
        raise WhsimError(
            f"policies {run.dispatcher!r} / {run.navigator!r} cannot be pickled ({exc}); "
            "a sweep sends each day's policies as pickles: make the policy classes "
            "picklable (module-level, no open files or locks held before reset)"
        ) from None


def _collect(
    runs: list[RunResult], finished: dict[tuple[int, int], DayResult], *, complete: bool
) -> list[RunResult]:
    from whsim.metrics import RunResult

    out = []
    for i, shell in enumerate(runs):
        days = [finished[key] for key in sorted(k for k in finished if k[0] == i)]
        out.append(
            RunResult(
                scenario=shell.scenario,
                label=shell.label,
                dispatcher=shell.dispatcher,
                navigator=shell.navigator,
                days=days,
                complete=complete,
            )
        )
    return out


# ------------------------------------------------------------- the worker
def _simulate_task(work: _Work, task: _Task) -> DayResult:
    """Simulate one day of one pair (what every executor runs, wherever it runs).

    A day's policies are a fresh unpickled copy: a day never sees what
    another day left in them, whichever days a worker ran before.
    """
    from whsim.engine import DayEngine

    dispatcher, navigator = pickle.loads(work.policies[task.pair])
    return DayEngine(work.scenario, task.day, dispatcher, navigator).run()


_WORKER_WORK: _Work | None = None


def _init_process(work: _Work) -> None:
    """Process-pool initializer: keep the shared work; leave Ctrl-C and SIGTERM to the parent."""
    global _WORKER_WORK
    # A terminal's Ctrl-C reaches the whole process group, and so does the
    # SIGTERM of a service manager or `timeout`; the parent cancels the work
    # and kills the workers, so they must not die first (the parent would see
    # a broken pool, not an interrupt, and could not keep the finished days).
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    _WORKER_WORK = work


def _init_warm_process() -> None:
    """A :class:`WarmPool` worker's initializer: signals as :func:`_init_process`."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)


def _warm_worker(dispatchers: tuple[str, ...]) -> int:
    """A :class:`WarmPool` worker's first job: what every day needs, done before the work exists.

    Imports the engine, the scenario models and the named dispatchers'
    modules and sets numba up (its first call to any compiled kernel costs
    half a second), so that the first day here only loads its kernels from
    numba's cache (a fifth of a second per policy). Nothing here
    changes a result: a day starts from its unpickled policies whatever was
    imported before. A name that does not resolve is skipped (the caller
    reports it when it builds the policies).
    """
    import numpy as np

    from policies.base import parse_policy_spec, policy_params
    from whsim import engine, scenario, world_kernel  # noqa: F401 - for the first day here

    # The signature the world's own calls use (an int64 block of robot rows),
    # so that this loads the cached machine code and compiles nothing.
    world_kernel.busy(np.full((world_kernel.N_ROWS, 1), -1, dtype=np.int64))
    for spec in dispatchers:
        with contextlib.suppress(Exception):
            policy_params("dispatcher", parse_policy_spec(spec).name)
    return os.getpid()


_FILE_WORK: tuple[str, _Work] | None = None
"""(path, work) of the sweep a :class:`WarmPool` worker is running."""


def _file_task(path: str, task: _Task) -> DayResult:
    global _FILE_WORK
    if _FILE_WORK is None or _FILE_WORK[0] != path:
        with open(path, "rb") as fh:
            _FILE_WORK = (path, pickle.load(fh))
    return _simulate_task(_FILE_WORK[1], task)


def _process_task(task: _Task) -> DayResult:
    if _WORKER_WORK is None:  # pragma: no cover - the initializer always runs first
        raise RuntimeError("whsim.sweep worker started without its scenario")
    return _simulate_task(_WORKER_WORK, task)


# -------------------------------------------------------------- executors
def _run_serial(work: _Work, tasks: list[_Task], record) -> None:
    for task in tasks:
        record(task, _simulate_task(work, task))


def _run_processes(work: _Work, tasks: list[_Task], record, jobs: int) -> None:
    pool = ProcessPoolExecutor(
        max_workers=jobs,
        mp_context=multiprocessing.get_context("spawn"),
        initializer=_init_process,
        initargs=(work,),
    )
    ok = False
    try:
        _feed(pool, jobs, tasks, record, lambda task: pool.submit(_process_task, task))
        ok = True
    finally:
        if ok:
            pool.shutdown(wait=True)
        else:
            _abort_pool(pool)


def _feed(pool: ProcessPoolExecutor, jobs: int, tasks: list[_Task], record, submit) -> None:
    """Keep ``jobs`` workers busy with ``tasks`` (longest first within a day); record each."""
    queue = _LongestFirst(tasks)
    pending: dict[Future, _Task] = {}
    while pending or queue:
        # One day queued beyond the busy workers, so none waits on this loop.
        while queue and len(pending) <= jobs:
            task = queue.pop()
            pending[submit(task)] = task
        done, _ = wait(pending, return_when=FIRST_COMPLETED)
        for future in sorted(done, key=lambda f: (pending[f].day, pending[f].pair)):
            task, result = pending.pop(future), future.result()
            queue.took(task, result.wall_seconds)
            record(task, result)


class WarmPool:
    """A process pool started before its sweep's work exists, so that its
    workers boot (a second or two of imports each) while the caller loads the
    scenario and builds the policies.

    ``whsim compare`` starts one as soon as its arguments say a pool will be
    used, then hands it to :func:`run_sweep`. The work, known only then, goes
    to the workers through a file in a private temporary folder (read once per
    worker and sweep) instead of the pool's initializer. Results are those of
    any executor (tested). Use it as a context manager: leaving it ends the
    workers, at once if the sweep failed or was interrupted.

    Args:
        jobs: Worker processes.
        dispatchers: Dispatcher specs the sweep will run: each worker imports
            their modules as it boots (see :func:`_warm_worker`).
    """

    def __init__(self, jobs: int, dispatchers: Sequence[str] = ()) -> None:
        self.jobs = int(jobs)
        self._pool = ProcessPoolExecutor(
            max_workers=self.jobs,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=_init_warm_process,
        )
        # The executor starts a worker per submission while none is idle:
        # one job each boots them all now. A warm-up job imports what the
        # days need while the caller loads the scenario, but only on as many
        # workers as there are cores beside the caller's: a warm-up sharing
        # its core delays the work it waits for (measured: with two cores,
        # both workers warming sent the work later, and their first days
        # started later, than none warming).
        warm = min(self.jobs, max(default_jobs() - 1, 1))
        names = tuple(dispatchers)
        self._boot = [self._pool.submit(_warm_worker, names) for _ in range(warm)]
        self._boot += [self._pool.submit(os.getpid) for _ in range(self.jobs - warm)]
        self._ok = False

    def run(self, work: _Work, tasks: list[_Task], record) -> None:
        """Run ``tasks`` of ``work`` on the pool (see :func:`run_sweep`)."""
        import tempfile
        from pathlib import Path

        with tempfile.TemporaryDirectory(prefix="whsim-sweep-") as tmp:
            path = str(Path(tmp) / "work.pickle")
            Path(path).write_bytes(pickle.dumps(work, protocol=pickle.HIGHEST_PROTOCOL))
            pool = self._pool
            _feed(pool, self.jobs, tasks, record, lambda t: pool.submit(_file_task, path, t))
        self._ok = True

    def release(self) -> None:
        """End the workers now: the caller's sweeps are done (call before its report).

        They are killed, not asked to exit: they hold nothing to flush (a
        day counts as done once its result is back here), and an orderly
        exit takes a worker's interpreter half a second of teardown, which
        the caller would wait for or share the cores with.
        """
        self._ok = True
        _abort_pool(self._pool)

    def __enter__(self) -> WarmPool:
        return self

    def __exit__(self, *exc: object) -> None:
        if self._ok and exc[0] is None:
            self._pool.shutdown(wait=True)  # at once after release()
        else:
            _abort_pool(self._pool)


class _LongestFirst:
    """The next day for the pool: the lowest day number, and within it the slowest pair.

    Day-major order keeps an interrupted sweep's days paired; within a day
    the pair whose days took longest so far goes first, so that the last
    days do not end with one worker on a long day (a MILP's) while the
    others idle. The order changes only which worker runs a day and when,
    never its result.
    """

    def __init__(self, tasks: list[_Task]) -> None:
        self._left = list(tasks)
        self._seconds: dict[int, list[float]] = {}

    def __bool__(self) -> bool:
        return bool(self._left)

    def took(self, task: _Task, seconds: float) -> None:
        self._seconds.setdefault(task.pair, []).append(seconds)

    def pop(self) -> _Task:
        def key(t: _Task) -> tuple[int, float, int]:
            seen = self._seconds.get(t.pair)
            return t.day, -(sum(seen) / len(seen)) if seen else 0.0, t.pair

        best = min(self._left, key=key)
        self._left.remove(best)
        return best


def _abort_pool(pool: ProcessPoolExecutor) -> None:
    """Cancel queued days and end the workers now (a running day cannot be cancelled).

    The workers ignore SIGTERM (see :func:`_init_process`) and hold nothing
    to flush, so they are killed. The pool's manager thread replaces a worker
    that dies while it runs, so the workers are killed until that thread has
    ended and no new one appears.
    """
    import time

    # shutdown() drops the pool's references: keep the live dict of workers
    # (the manager thread still adds replacements to it) and the thread.
    workers = getattr(pool, "_processes", None) or {}
    manager = getattr(pool, "_executor_manager_thread", None)
    pool.shutdown(wait=False, cancel_futures=True)
    killed: dict[int, Any] = {}
    deadline = time.monotonic() + 10.0
    while True:
        try:
            current = dict(workers)
        except RuntimeError:  # the manager thread changed it meanwhile: look again
            if time.monotonic() > deadline:
                break
            time.sleep(0.005)
            continue
        fresh = {pid: proc for pid, proc in current.items() if pid not in killed}
        for proc in fresh.values():
            with contextlib.suppress(Exception):
                proc.kill()
        killed.update(fresh)
        done = manager is None or not manager.is_alive()
        if (done and not fresh) or time.monotonic() > deadline:
            break
        time.sleep(0.02)
    for proc in killed.values():
        with contextlib.suppress(Exception):
            proc.join(timeout=5)


def _run_dask(work: _Work, tasks: list[_Task], record, jobs: int, scheduler: str | None) -> None:
    distributed = _import_distributed()
    with _dask_client(distributed, jobs, scheduler) as client:
        remote_work = client.scatter(work, broadcast=True, hash=False)
        futures = [
            client.submit(_simulate_task, remote_work, task, pure=False, key=_task_key(task))
            for task in tasks
        ]
        by_key = {f.key: t for f, t in zip(futures, tasks, strict=True)}
        try:
            for future, result in distributed.as_completed(
                futures, loop=client.loop, with_results=True
            ):
                record(by_key[future.key], result)
        except BaseException:
            client.cancel(futures, force=True)
            raise


def _task_key(task: _Task) -> str:
    return f"whsim-day-{task.day}-pair-{task.pair}-{os.urandom(4).hex()}"


def _import_distributed():
    try:
        import distributed
    except ImportError:
        raise WhsimError(
            "the dask executor needs Dask: install whsim[dask] "
            "(pip install 'whsim[dask]'), or use --executor process"
        ) from None
    return distributed


def _ignore_sigint() -> None:
    """Run on each worker of a local cluster: Ctrl-C is the client's to handle.

    The cluster's workers share this terminal's process group; without this
    each would print its own KeyboardInterrupt while the client shuts down.
    """
    with contextlib.suppress(ValueError):  # not the main thread: nothing to do
        signal.signal(signal.SIGINT, signal.SIG_IGN)


def _check_address(address: str) -> None:
    """Reject a malformed address before a Client is made (a failed one hangs at exit)."""
    from distributed.comm.addressing import parse_address, parse_host_port
    from distributed.comm.registry import backends

    try:
        scheme, location = parse_address(address)
        if scheme not in backends:
            raise ValueError(f"unknown scheme {scheme!r}; known: {', '.join(sorted(backends))}")
        if scheme in ("tcp", "tls"):
            parse_host_port(location)
    except ValueError as exc:
        raise WhsimError(
            f"scheduler: {address!r} is not a Dask scheduler address ({exc}); "
            "give it as tcp://HOST:PORT"
        ) from None


@contextlib.contextmanager
def _dask_client(distributed, jobs: int, scheduler: str | None) -> Iterator[Any]:
    if scheduler is not None:
        _check_address(scheduler)
        try:
            client = distributed.Client(scheduler, set_as_default=False)
        except (OSError, TimeoutError, ValueError) as exc:
            raise WhsimError(
                f"cannot reach the Dask scheduler at {scheduler!r} ({exc}); "
                "give its address as tcp://HOST:PORT"
            ) from None
        with client:
            yield client
        return
    import dask

    # No dashboard, so nobody reads the workers' statistical profiler; it
    # wakes every 10 ms and takes the GIL from the simulation thread. Shutdown
    # races (a heartbeat to a closing scheduler) log errors nobody can act on;
    # a failed day still raises here.
    with dask.config.set({"distributed.worker.profile.enabled": False}):
        cluster = distributed.LocalCluster(
            n_workers=jobs,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            silence_logs=logging.CRITICAL,
        )
    with cluster, distributed.Client(cluster, set_as_default=False) as client:
        client.run(_ignore_sigint)
        yield client
