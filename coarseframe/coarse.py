"""The coarse timestepper Phi_T(x, p) = restrict(evolve_T(lift(x), p)), averaged over an ensemble.

Realization ``i`` of a call always draws its random numbers from the same child of the call's
:class:`~coarseframe.results.Seed`, so results are bit-identical whichever executor runs the
realizations and however they are batched. Stochastic models spread their realizations over
the CPU cores by default; a Dask cluster (``executor="dask"``: a LocalCluster on this machine;
``scheduler=``: a running one, see :mod:`coarseframe.cluster`) or any
:class:`concurrent.futures.Executor` can run them instead.

Each call is split into blocks of realizations, one task each (:func:`block_count`): as many as
the executor has worker threads (a Dask cluster's are counted again at every call, so one that
grows or shrinks is re-split), fewer when the tasks would be shorter than
:data:`SHORTEST_TASK`, and a multiple of them when longer than :data:`LONGEST_TASK`, judged
from the simulation time the previous call measured.

A coarse step may have a timeout (the model's optional ``step_timeout``, the CLI's
``--timeout``; none by default). How each executor enforces it, and Ctrl-C:

- ``"serial"``: without a timeout the model runs in this thread. With one it runs in a
  single worker process, because only a process can be stopped inside a hung compiled loop
  (numba, C); on timeout the worker is terminated and a fresh one started for the next call.
- ``"processes"``: on timeout or Ctrl-C the pool's workers are terminated and the pool is
  recreated for the next call. Workers ignore SIGINT (a terminal's Ctrl-C reaches the whole
  process group): the parent alone reacts, and stops them.
- ``"threads"``: a running thread cannot be stopped. On timeout or Ctrl-C the call raises at
  once and the thread is abandoned (it runs on until the simulator returns); the pool's
  threads are daemons, so an abandoned one never keeps the program from exiting.
- ``"dask"``: a LocalCluster this object started is closed (its worker processes with it)
  and a new one started for the next call; on a cluster it connected to (``scheduler=``) the
  tasks are cancelled, but a task already running finishes on its worker (Dask cannot stop
  one), and the next call connects again.
- any other ``Executor``: ``future.result(timeout)``, then the unfinished futures are
  cancelled; what a running task does then is up to the executor.

Realizations are checked as they come back: ``restrict()`` must return ``m`` finite numbers
inside the model's declared ``coarse_bounds`` (within 1e-9 of the bound's span, for rounding;
such values are moved onto the bound), or the call raises :class:`SimulatorError` naming the
model.

A model with the optional ``run_realizations(x, p, horizon, seed, indices)`` runs each block
in that one call (a compiled loop over the ensemble, with no Python per realization) instead
of lift, evolve and restrict per realization; its rows are checked the same way.
"""

from __future__ import annotations

import contextlib
import contextvars
import ctypes
import math
import os
import queue
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import (FIRST_EXCEPTION, BrokenExecutor, Executor, Future,
                                ProcessPoolExecutor, wait)
from typing import TYPE_CHECKING, Any, Literal

import attrs
import numpy as np
from numpy.typing import ArrayLike, NDArray

from coarseframe.cluster import DaskCluster, WorkerLost, check_installed
from coarseframe.errors import (
    InputError,
    LeftBounds,
    SimulatorError,
    check_range,
    describe_failure,
)
from coarseframe.observe import Broadcast, Observer
from coarseframe.protocols import Timestepper, Vector
from coarseframe.results import CoarseStep, FailedStep, Seed

if TYPE_CHECKING:
    import distributed

ExecutorChoice = Executor | Literal["auto", "serial", "processes", "threads", "dask"]
TimeoutChoice = float | None | Literal["auto"]

BOUNDS_TOLERANCE = 1e-9
"""restrict() may overshoot a declared coarse bound by this fraction of the bound's span
(rounding); the value is then moved onto the bound."""

SHORTEST_TASK = 0.05
"""Seconds of simulation below which a task is not worth sending: a pool or a Dask cluster
spends about a millisecond per task, so cheap ensembles go in fewer tasks than there are
threads."""

LONGEST_TASK = 10.0
"""Seconds of simulation above which a thread's share is split in several tasks: what a lost
worker costs again, and the grain at which Dask can move queued work to an idle or a new
worker."""

_TIMEOUT_OVERRIDE: contextvars.ContextVar[tuple[float | None] | None] = contextvars.ContextVar(
    "coarseframe_step_timeout", default=None)


@contextlib.contextmanager
def step_timeout(seconds: float | None) -> Iterator[None]:
    """Within the block, coarse timesteppers created with ``timeout="auto"`` use ``seconds``
    (None: no timeout) instead of their model's ``step_timeout``: how the CLI's ``--timeout``
    reaches every simulation a command starts (the trace, a resumed run, a reference curve)."""
    token = _TIMEOUT_OVERRIDE.set((check_timeout("timeout", seconds),))
    try:
        yield
    finally:
        _TIMEOUT_OVERRIDE.reset(token)


def check_timeout(name: str, value: Any) -> float | None:
    """None, or a positive finite number of seconds (an InputError naming ``name``)."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise InputError(f"{name} must be a number of seconds or None, got {value!r}")
    check_range(name, value, 0.0, math.inf, lo_open=True)
    return float(value)


def _worker_init() -> None:
    """Worker initializer. SIGINT is ignored: a terminal's Ctrl-C goes to the whole process
    group, and the parent, which stops the workers itself, should be the only one to react
    (no worker tracebacks). On Linux the kernel ends the worker when its parent dies, so a
    killed trace leaves no orphaned simulators behind."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL("libc.so.6", use_errno=True)
            libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
        except OSError:
            pass


def _terminate_workers(pool: ProcessPoolExecutor) -> None:
    """Stop a process pool now, busy workers included (shutdown alone waits for them)."""
    # CPython keeps the worker processes in ``_processes``; Python 3.14's terminate_workers()
    # does the same from the public side.
    processes = list((getattr(pool, "_processes", None) or {}).values())
    for process in processes:
        process.terminate()
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        process.join(1.0)
        if process.is_alive():
            process.kill()
            process.join()


class DaemonThreadPool(Executor):
    """A thread pool whose threads are daemons.

    A thread stuck in a simulator cannot be stopped; this pool lets the caller abandon it (on
    a timeout or Ctrl-C) without it keeping the interpreter from exiting, which
    :class:`concurrent.futures.ThreadPoolExecutor` (it joins its threads at exit) would.
    """

    def __init__(self, workers: int) -> None:
        self._tasks: queue.SimpleQueue[tuple[Future, Callable[..., Any], tuple, dict] | None]
        self._tasks = queue.SimpleQueue()
        self._closed = False
        self._threads = [threading.Thread(target=self._work, name=f"coarseframe-worker-{i}",
                                          daemon=True) for i in range(workers)]
        for thread in self._threads:
            thread.start()

    def _work(self) -> None:
        while (task := self._tasks.get()) is not None:
            future, fn, args, kwargs = task
            if not future.set_running_or_notify_cancel():
                continue
            try:
                result = fn(*args, **kwargs)
            except BaseException as exc:  # handed to the caller, as ThreadPoolExecutor does
                future.set_exception(exc)
            else:
                future.set_result(result)

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future:
        if self._closed:
            raise RuntimeError("cannot submit to a thread pool after shutdown")
        future: Future = Future()
        self._tasks.put((future, fn, args, kwargs))
        return future

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        self._closed = True
        if cancel_futures:
            with contextlib.suppress(queue.Empty):
                while (task := self._tasks.get_nowait()) is not None:
                    task[0].cancel()
        for _ in self._threads:
            self._tasks.put(None)
        if wait:
            for thread in self._threads:
                thread.join()


def _tolerances(bounds: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rounding allowance per coarse variable: BOUNDS_TOLERANCE of the span (of the finite
    bound's magnitude, at least 1, for a half-open range)."""
    span = bounds[:, 1] - bounds[:, 0]
    finite = np.where(np.isfinite(bounds), np.abs(bounds), 0.0).max(axis=1)
    return BOUNDS_TOLERANCE * np.where(np.isfinite(span), span, np.maximum(finite, 1.0))


def _where(model: Timestepper, index: int, x: Vector, p: float) -> str:
    return f"in realization {index} at x={x.tolist()}, {model.parameter}={p}"


def _coarse_vector(name: str, model: Timestepper, measured: Any, index: int, x: Vector,
                   p: float) -> Vector:
    """restrict()'s answer as m numbers (the message's context is built only on error)."""
    names = model.coarse_names
    try:
        coarse = np.asarray(measured, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        text = repr(measured)
        raise SimulatorError(f"timestepper {name!r}: restrict() returned {text[:80]} "
                             f"({type(measured).__name__}), not {len(names)} number(s), "
                             f"{_where(model, index, x, p)}") from None
    if coarse.shape != (len(names),):
        raise SimulatorError(f"timestepper {name!r}: restrict() must return {len(names)} "
                             f"value(s) ({', '.join(names)}), got {coarse.size}, "
                             f"{_where(model, index, x, p)}")
    return coarse


def _inside_bounds(name: str, model: Timestepper, out: NDArray[np.float64],
                   indices: Sequence[int], x: Vector, p: float) -> NDArray[np.float64]:
    """The block's coarse states, each finite and inside the declared coarse bounds."""
    bounds = np.array(model.coarse_bounds, dtype=np.float64).reshape(out.shape[1], 2)
    tolerance = _tolerances(bounds)
    lo, hi = bounds[:, 0], bounds[:, 1]
    inside = (out >= lo - tolerance) & (out <= hi + tolerance)
    if not inside.all():
        row, i = np.argwhere(~inside)[0]
        value = float(out[row, i])
        finite = math.isfinite(value)
        problem = (f"outside its declared coarse_bounds [{lo[i]}, {hi[i]}]" if finite
                   else "not a finite number")
        raise (LeftBounds if finite else SimulatorError)(
            f"timestepper {name!r}: restrict() returned {model.coarse_names[i]} = "
            f"{value!r}, {problem}, {_where(model, indices[row], x, p)}")
    return np.clip(out, lo, hi)


def _run_together(model: Timestepper, name: str, x: Vector, p: float, horizon: float,
                  seed: Seed, indices: Sequence[int]) -> NDArray[np.float64]:
    """The block's coarse states from the model's own ``run_realizations`` (one call)."""
    where = (f"in realizations {indices[0]}..{indices[-1]} at x={x.tolist()}, "
             f"{model.parameter}={p}")
    try:
        measured = model.run_realizations(x.copy(), p, horizon, seed, list(indices))
        out = np.asarray(measured, dtype=np.float64)
    except KeyboardInterrupt:
        raise
    except BaseException as exc:
        raise SimulatorError(f"timestepper {name!r}: run_realizations() failed {where}: "
                             f"{describe_failure(exc)}") from None
    shape = (len(indices), len(model.coarse_names))
    if out.shape != shape:
        raise SimulatorError(f"timestepper {name!r}: run_realizations() must return an array "
                             f"of shape {shape} (realizations, coarse variables), got "
                             f"{out.shape}, {where}")
    return out


@attrs.frozen
class Work:
    """What a stretch of a run cost: coarse steps, realization-runs and simulated events (the
    fields of the same names on branch points and branches; :attr:`CoarseTimestepper.work`
    is the running total, and one total less an earlier one is a stretch's)."""

    coarse_steps: int = 0
    realization_runs: int = 0
    events: int = 0

    def __sub__(self, earlier: Work) -> Work:
        return Work(self.coarse_steps - earlier.coarse_steps,
                    self.realization_runs - earlier.realization_runs,
                    self.events - earlier.events)


def _run_block(model: Timestepper, name: str, x: Vector, p: float, horizon: float, seed: Seed,
               indices: Sequence[int]) -> tuple[NDArray[np.float64], float, int]:
    """Run the realizations ``indices`` one after another (or in one call of the model's
    optional ``run_realizations``); module-level so it pickles. Returns their coarse states,
    the seconds it took (what the next call's split is judged from) and the events they
    simulated (0: the model does not count them).

    Any failure of the plugin's code (an exception, ``sys.exit``) becomes a SimulatorError
    naming the stage (lift, evolve, restrict); only KeyboardInterrupt passes through."""
    started = time.perf_counter()
    if hasattr(model, "run_realizations"):
        out = _run_together(model, name, x, p, horizon, seed, indices)
        return (_inside_bounds(name, model, out, indices, x, p), time.perf_counter() - started,
                0)
    out = np.empty((len(indices), len(model.coarse_names)))
    counted = hasattr(model, "evolve_counted")  # evolve that also counts its events
    events = 0
    for row, index in enumerate(indices):
        rng = np.random.default_rng(seed.realization(index))
        stage, state = "lift", None
        try:
            state = model.lift(x.copy(), p, rng)
            stage = "evolve"
            if counted:
                state, simulated = model.evolve_counted(state, p, horizon, rng)
                if not _is_integer(simulated) or simulated < 0:
                    raise ValueError(f"evolve_counted() must return (state, events), events "
                                     f"a non-negative integer; got events = {simulated!r}")
                events += int(simulated)
            else:
                state = model.evolve(state, p, horizon, rng)
            stage = "restrict"
            measured = model.restrict(state)
        except KeyboardInterrupt:
            raise
        except BaseException as exc:
            given = "" if stage == "lift" else f" (given a {type(state).__name__})"
            raise SimulatorError(f"timestepper {name!r}: {stage}(){given} failed "
                                 f"{_where(model, index, x, p)}: "
                                 f"{describe_failure(exc)}") from None
        out[row] = _coarse_vector(name, model, measured, index, x, p)
    return _inside_bounds(name, model, out, indices, x, p), time.perf_counter() - started, events


def block_count(realizations: int, threads: int, seconds: float | None) -> int:
    """Into how many tasks a call's ``realizations`` go, given the executor's worker
    ``threads`` and the call's expected simulation ``seconds`` (None: not yet known).

    One task per thread, unless that makes tasks shorter than :data:`SHORTEST_TASK` (then
    fewer, each about that long) or longer than :data:`LONGEST_TASK` (then a whole number of
    tasks per thread, each at most that long); never more tasks than realizations."""
    if seconds is None:
        count = threads
    elif seconds < SHORTEST_TASK * threads:
        count = max(1, math.floor(seconds / SHORTEST_TASK))
    else:
        count = threads * math.ceil(seconds / threads / LONGEST_TASK)
    return max(1, min(count, realizations))


def _is_integer(value: Any) -> bool:
    return isinstance(value, int | np.integer) and not isinstance(value, bool)


def _count(name: str, value: Any) -> int:
    """A positive integer, or an InputError naming ``name``."""
    if not _is_integer(value) or value < 1:
        raise InputError(f"{name} = {value!r} must be an integer of at least 1")
    return int(value)


def _check_model(model: Any, name: str) -> None:
    """The plugin's declared metadata, checked once: a malformed declaration would otherwise
    surface as a confusing error deep inside a trace."""
    names = getattr(model, "coarse_names", None)
    if (not isinstance(names, tuple | list) or not names
            or not all(isinstance(n, str) for n in names)):
        raise SimulatorError(f"timestepper {name!r} declares coarse_names = {names!r}; "
                             "expected a non-empty tuple of names")
    for attribute, shape in (("coarse_bounds", (len(names), 2)), ("parameter_bounds", (2,))):
        declared = getattr(model, attribute, None)
        try:
            bounds = np.asarray(declared, dtype=np.float64)
        except (TypeError, ValueError):
            bounds = np.empty(0)
        if (bounds.shape != shape or np.isnan(bounds).any()
                or not np.all(bounds[..., 0] < bounds[..., 1])):
            raise SimulatorError(f"timestepper {name!r} declares {attribute} = {declared!r}; "
                                 f"expected (lo, hi) with lo < hi "
                                 f"{'per coarse variable' if len(shape) == 2 else ''}".rstrip())
    if not isinstance(getattr(model, "parameter", None), str):
        raise SimulatorError(f"timestepper {name!r} declares no parameter name (a str)")


class CoarseTimestepper:
    """Phi_T over an ensemble of ``realizations`` runs of a plugin timestepper.

    :param model: the plugin timestepper (lift, evolve, restrict).
    :param realizations: ensemble size N_run; default ``model.realizations``.
    :param horizon: reporting horizon T; default ``model.horizon``.
    :param seed: root seed; ``None`` draws fresh entropy (recorded in :attr:`entropy`).
    :param executor: ``"auto"`` (processes for stochastic models, inline otherwise),
        ``"serial"``, ``"processes"``, ``"threads"``, ``"dask"`` (a LocalCluster of
        ``workers`` processes, started at the first call, closed with this object) or any
        ``concurrent.futures.Executor``.
    :param scheduler: run on a Dask cluster that is already running: its scheduler's address
        (``"tcp://host:8786"``; connected at the first call, within Dask's
        ``distributed.comm.timeouts.connect``) or a ``distributed.Client`` (left open).
        ``executor`` must then be ``"auto"`` or ``"dask"``.
    :param workers: pool size for ``"processes"``/``"threads"``/``"dask"``; default: all CPU
        cores. A cluster given by ``scheduler`` has the workers it has.
    :param observers: notified of every call on topic ``"coarse_step"``, and of every call
        that fails on ``"failed_step"`` (:class:`~coarseframe.results.FailedStep`).
    :param name: the model's registry name, for messages and logs.
    :param timeout: seconds one call (the whole ensemble) may take before it raises
        :class:`SimulatorError`; None: no limit; ``"auto"``: the CLI's ``--timeout`` where
        given (:func:`step_timeout`), else the model's optional ``step_timeout``, else none.
        See the module docstring for how each executor enforces it.
    """

    def __init__(self, model: Timestepper, *, realizations: int | None = None,
                 horizon: float | None = None, seed: int | None = None,
                 executor: ExecutorChoice = "auto",
                 scheduler: str | distributed.Client | None = None,
                 workers: int | None = None, observers: Iterable[Observer] = (),
                 name: str | None = None, timeout: TimeoutChoice = "auto") -> None:
        self.model = model
        self.name = name or type(model).__name__
        _check_model(model, self.name)
        self.realizations = _count("realizations",
                                   model.realizations if realizations is None else realizations)
        self.horizon = float(model.horizon if horizon is None else horizon)
        check_range("horizon T", self.horizon, 0.0, math.inf, lo_open=True, hi_open=True)
        if seed is not None and (not _is_integer(seed) or seed < 0):
            raise InputError(f"seed = {seed!r} must be a non-negative integer")
        self.entropy = int(np.random.SeedSequence(seed).entropy)
        self.seeds_drawn = 0
        self.calls = 0
        self.runs = 0
        """Realization-runs spent so far (the calls' ensemble sizes summed): the work
        measure of an adaptive ensemble, whose calls differ in size."""
        self.events = 0
        """Microscopic events simulated so far, where the model counts them."""
        self._ensemble = self.realizations
        self.observers = Broadcast(observers)
        self.workers = (os.cpu_count() or 1) if workers is None else _count("workers", workers)
        self.timeout = self._resolve_timeout(timeout)
        self._scheduler: str | None = None
        """The address of the Dask scheduler to connect to (executor ``"dask"``)."""
        self._kind, self._custom = self._choose_executor(executor, scheduler)
        self._pool: Executor | None = None
        """The executor this object owns (created when first needed, recreated after it had
        to be stopped)."""
        self._pace: float | None = None
        """Seconds of simulation per realization, as last measured (how the next call is
        split)."""
        self.blocks = 0
        """Tasks the last call was split into (0: it ran inline)."""

    # -- executor management -------------------------------------------------------------
    def _resolve_timeout(self, timeout: TimeoutChoice) -> float | None:
        if timeout != "auto":
            return check_timeout("timeout", timeout)
        override = _TIMEOUT_OVERRIDE.get()
        if override is not None:
            return override[0]
        declared = getattr(self.model, "step_timeout", None)
        try:
            return check_timeout("step_timeout", declared)
        except InputError as exc:
            raise SimulatorError(f"timestepper {self.name!r} declares {exc}") from None

    def _choose_executor(self, choice: ExecutorChoice,
                         scheduler: str | distributed.Client | None
                         ) -> tuple[str, Executor | None]:
        if scheduler is not None:
            if isinstance(choice, Executor) or choice not in ("auto", "dask"):
                raise InputError(f"scheduler = {scheduler!r} runs the realizations on a Dask "
                                 f"cluster; it contradicts executor = {choice!r} (give one)")
            if not isinstance(scheduler, str):
                return "custom", DaskCluster.attach(scheduler)
            check_installed(f"scheduler = {scheduler!r}")
            self._scheduler = scheduler
            return "dask", None
        if isinstance(choice, Executor):
            return "custom", choice
        if choice == "auto":
            parallel = self.model.stochastic and self.realizations > 1 and self.workers > 1
            choice = "processes" if parallel else "serial"
        if choice == "dask":
            check_installed("executor = 'dask'")
        if choice in ("serial", "processes", "threads", "dask"):
            return choice, None
        raise InputError(f"executor = {choice!r}; accepted: 'auto', 'serial', 'processes', "
                         "'threads', 'dask' or a concurrent.futures.Executor")

    def _executor(self) -> Executor | None:
        """Where this call's blocks run (None: inline, in this thread)."""
        if self._custom is not None:
            return self._custom
        if self._pool is None:
            if self._kind == "processes":
                self._pool = ProcessPoolExecutor(max_workers=self.workers,
                                                 initializer=_worker_init)
            elif self._kind == "threads":
                self._pool = DaemonThreadPool(self.workers)
            elif self._kind == "dask":
                self._pool = (DaskCluster.start(self.workers) if self._scheduler is None
                              else DaskCluster.connect(self._scheduler))
            elif self.timeout is not None:  # serial, isolated so that it can be stopped
                self._pool = ProcessPoolExecutor(max_workers=1, initializer=_worker_init)
        return self._pool

    def _stop(self, futures: Sequence[Future]) -> str:
        """Stop this call's unfinished work (timeout, Ctrl-C); says what became of it."""
        for future in futures:
            future.cancel()
        pool, self._pool = self._pool, None
        if isinstance(pool, ProcessPoolExecutor):
            _terminate_workers(pool)
            return "its worker process(es) were terminated"
        if isinstance(pool, DaskCluster):
            pool.shutdown()
            if self._scheduler is None:
                return f"{pool.description} was closed; a new one takes the next call"
            return (f"its tasks on {pool.description} were cancelled (one already running "
                    "finishes on its worker: Dask cannot stop it)")
        if pool is not None:
            pool.shutdown(wait=False, cancel_futures=True)
            return "its threads were abandoned (they run on until the simulator returns)"
        return "unfinished tasks were cancelled; running ones are up to the executor"

    def _failure(self, exc: BaseException, x: Vector, p: float, fate: str) -> BaseException:
        """What a failed block raises: its SimulatorError, or one saying a worker died (a
        crash, ``os._exit`` or a kill inside the simulator breaks the whole pool)."""
        if not isinstance(exc, BrokenExecutor):
            return exc
        detail = f"; {exc}" if isinstance(exc, WorkerLost) else ""
        return SimulatorError(f"timestepper {self.name!r}: a worker died during a coarse step "
                              f"at x={x.tolist()}, {self.model.parameter}={p} (the simulator "
                              f"crashed, exited or was killed{detail}; {fate})")

    def close(self) -> None:
        """Shut down the executor if this object created it (a closed timestepper still
        answers, inline in this thread and without a timeout)."""
        pool, self._pool = self._pool, None
        if pool is not None:
            pool.shutdown()
        self._custom = None
        self._kind = "serial"
        self.timeout = None

    def __enter__(self) -> CoarseTimestepper:
        return self

    def __exit__(self, kind: type[BaseException] | None, *exc: Any) -> None:
        if kind is not None and issubclass(kind, KeyboardInterrupt) and self._pool is not None:
            self._stop(())  # do not wait for workers on the way out of Ctrl-C
        self.close()

    # -- the map ---------------------------------------------------------------------------
    @property
    def work(self) -> Work:
        """The calls, realization-runs and events so far."""
        return Work(self.calls, self.runs, self.events)

    @property
    def dim(self) -> int:
        """Number m of coarse variables."""
        return len(self.model.coarse_names)

    @property
    def stochastic(self) -> bool:
        return bool(self.model.stochastic)

    @property
    def ensemble(self) -> int:
        """Realizations a call runs unless it says otherwise: the first ``ensemble`` of its
        seed, so that a call with fewer is a prefix of the full one (1 <= ensemble <=
        ``realizations``, the model's budget per coarse step)."""
        return self._ensemble

    @ensemble.setter
    def ensemble(self, count: int) -> None:
        self._ensemble = self._ensemble_size(count)

    def _ensemble_size(self, count: Any) -> int:
        """``count`` as an ensemble size within 1..realizations (an InputError otherwise)."""
        if not _is_integer(count) or not 1 <= count <= self.realizations:
            raise InputError(f"ensemble size = {count!r} must be an integer in 1.."
                             f"{self.realizations} (the timestepper's realizations)")
        return int(count)

    def next_seed(self) -> Seed:
        """A fresh seed for the next call; reuse it to get common random numbers."""
        seed = Seed(self.entropy, (self.seeds_drawn,))
        self.seeds_drawn += 1
        return seed

    def check_state(self, x: ArrayLike) -> Vector:
        """``x`` as a float vector of the model's dimension, inside the model's bounds."""
        try:
            vector = np.asarray(x, dtype=np.float64)
        except (TypeError, ValueError):
            raise InputError(f"x must be {self.dim} number(s) "
                             f"({', '.join(self.model.coarse_names)}), got {x!r}") from None
        if vector.ndim == 0:
            vector = vector.reshape(1)
        if vector.shape != (self.dim,):
            raise InputError(f"x must have {self.dim} component(s) "
                             f"({', '.join(self.model.coarse_names)}), got shape {vector.shape}")
        for name, value, (lo, hi) in zip(self.model.coarse_names, vector,
                                         self.model.coarse_bounds, strict=True):
            check_range(name, float(value), lo, hi)
        return vector

    def clip(self, x: ArrayLike) -> Vector:
        """``x`` moved into the model's coarse bounds (an extrapolated predictor may leave
        them, e.g. a coverage just above 1 near the NO model's upper branch)."""
        lo, hi = np.array(self.model.coarse_bounds, dtype=np.float64).T
        return np.clip(np.asarray(x, dtype=np.float64), lo, hi)

    def check_parameter(self, p: float) -> float:
        """``p`` as a float inside the model's parameter range."""
        lo, hi = self.model.parameter_bounds
        try:
            value = float(p)
        except (TypeError, ValueError):
            raise InputError(f"{self.model.parameter} must be a real number, got {p!r}") from None
        check_range(self.model.parameter, value, lo, hi)
        return value

    def __call__(self, x: ArrayLike, p: float, *, seed: Seed | None = None,
                 horizon: float | None = None, realizations: int | None = None) -> CoarseStep:
        """Evaluate Phi_T(x, p): mean, standard error and samples over the ensemble (its
        first ``realizations``; default :attr:`ensemble`). A call reusing another's seed
        for common random numbers gives that call's count."""
        x = self.check_state(x)
        p = self.check_parameter(p)
        horizon = self.horizon if horizon is None else float(horizon)
        check_range("horizon T", horizon, 0.0, math.inf, lo_open=True, hi_open=True)
        count = self.ensemble if realizations is None else self._ensemble_size(realizations)
        seed = self.next_seed() if seed is None else seed
        self.calls += 1
        self.runs += count
        try:
            samples, events = self._run(x, p, horizon, seed, count)
            if not np.all(np.isfinite(samples)):
                bad = int(np.argwhere(~np.isfinite(samples))[0, 0])
                raise SimulatorError(f"timestepper {self.name!r} returned a non-finite coarse "
                                     f"state {samples[bad].tolist()} in realization {bad} at "
                                     f"x={x.tolist()}, {self.model.parameter}={p}")
        except SimulatorError as exc:
            self.observers.notify("failed_step", FailedStep(
                self.calls, x, p, horizon, seed, str(exc),
                left_bounds=isinstance(exc, LeftBounds)))
            raise
        step = CoarseStep(x=x, p=p, horizon=horizon, mean=samples.mean(axis=0),
                          stderr=self._stderr(samples), samples=samples, seed=seed,
                          events=events)
        self.events += events
        self.observers.notify("coarse_step", step)
        return step

    def _stderr(self, samples: NDArray[np.float64]) -> NDArray[np.float64]:
        n = samples.shape[0]
        if not self.stochastic:
            return np.zeros(samples.shape[1])
        if n < 2:
            return np.full(samples.shape[1], np.nan)
        return samples.std(axis=0, ddof=1) / math.sqrt(n)

    def _threads(self, executor: Executor) -> int:
        """Worker threads of ``executor`` now (a Dask cluster is asked at every call)."""
        if isinstance(executor, DaskCluster):
            return executor.threads(self.timeout)
        return 1 if self._kind == "serial" else self.workers

    def _run(self, x: Vector, p: float, horizon: float, seed: Seed, count: int
             ) -> tuple[NDArray[np.float64], int]:
        """The call's samples and the events they simulated (0: not counted)."""
        indices = range(count)
        executor = self._executor()
        if executor is None:
            self.blocks = 0
            samples, _, events = _run_block(self.model, self.name, x, p, horizon, seed, indices)
            return samples, events
        expected = None if self._pace is None else self._pace * len(indices)
        tasks = block_count(len(indices), self._threads(executor), expected)
        blocks = [indices[i::tasks] for i in range(tasks)]
        self.blocks = tasks
        futures: list[Future] = []
        try:
            for block in blocks:
                futures.append(executor.submit(_run_block, self.model, self.name, x, p,
                                               horizon, seed, block))
        except BrokenExecutor as exc:  # a worker of this call died before all were submitted
            raise self._failure(exc, x, p, self._stop(futures)) from None
        deadline = None if self.timeout is None else time.monotonic() + self.timeout
        try:
            pending = set(futures)
            while pending:
                left = None if deadline is None else max(deadline - time.monotonic(), 0.0)
                done, pending = wait(pending, timeout=left, return_when=FIRST_EXCEPTION)
                failed = [f for f in futures if f in done and f.exception() is not None]
                if failed:  # the call has failed: its other blocks are not waited for
                    exc = failed[0].exception()
                    broken = isinstance(exc, BrokenExecutor)
                    fate = self._stop(futures) if pending or broken else ""
                    raise self._failure(exc, x, p, fate)
                if pending and deadline is not None and time.monotonic() >= deadline:
                    fate = self._stop(futures)
                    raise SimulatorError(
                        f"timestepper {self.name!r} did not finish a coarse step within the "
                        f"timeout of {self.timeout:g} s at x={x.tolist()}, "
                        f"{self.model.parameter}={p} ({self._kind} executor: {fate}); "
                        "allow more with --timeout SECONDS or the model's step_timeout")
        except KeyboardInterrupt:
            self._stop(futures)
            raise
        samples = np.empty((count, self.dim))
        seconds = 0.0
        events = 0
        for block, future in zip(blocks, futures, strict=True):
            samples[list(block)], spent, simulated = future.result()
            seconds += spent
            events += simulated
        self._pace = seconds / len(indices)
        return samples, events
