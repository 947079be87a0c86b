"""The coarse timestepper Phi_T(x, p) = restrict(evolve_T(lift(x), p)), averaged over an ensemble.

Realization ``i`` of a call always draws its random numbers from the same child of the call's
:class:`~coarseframe.results.Seed`, so results are bit-identical whichever executor runs the
realizations and however they are batched. Stochastic models spread their realizations over
the CPU cores by default; any :class:`concurrent.futures.Executor` can be supplied instead (a
thread pool for nogil kernels, a Dask ``client.get_executor()`` for a cluster).
"""

from __future__ import annotations

import ctypes
import math
import os
import signal
import sys
from collections.abc import Iterable, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor, ThreadPoolExecutor
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from coarseframe.errors import InputError, SimulatorError, check_range
from coarseframe.observe import Broadcast, Observer
from coarseframe.protocols import Timestepper, Vector
from coarseframe.results import CoarseStep, Seed

ExecutorChoice = Executor | Literal["auto", "serial", "processes", "threads"]


def _die_with_parent() -> None:
    """Worker initializer: on Linux, ask the kernel to end this worker when its parent dies,
    so a killed trace leaves no orphaned simulators behind."""
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL("libc.so.6", use_errno=True)
            libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
        except OSError:
            pass


def _run_block(model: Timestepper, x: Vector, p: float, horizon: float, seed: Seed,
               indices: Sequence[int]) -> NDArray[np.float64]:
    """Run the realizations ``indices`` one after another; module-level so it pickles."""
    dim = len(model.coarse_names)
    out = np.empty((len(indices), dim))
    for row, index in enumerate(indices):
        rng = np.random.default_rng(seed.realization(index))
        try:
            state = model.evolve(model.lift(x.copy(), p, rng), p, horizon, rng)
            coarse = np.asarray(model.restrict(state), dtype=np.float64).reshape(-1)
        except Exception as exc:
            raise SimulatorError(f"{type(model).__name__} failed in realization {index} at "
                                 f"x={x.tolist()}, p={p}: {type(exc).__name__}: {exc}") from exc
        if coarse.shape != (dim,):
            raise SimulatorError(f"{type(model).__name__}.restrict() must return {dim} value(s), "
                                 f"got {coarse.size}")
        out[row] = coarse
    return out


def _is_integer(value: Any) -> bool:
    return isinstance(value, int | np.integer) and not isinstance(value, bool)


def _count(name: str, value: Any) -> int:
    """A positive integer, or an InputError naming ``name``."""
    if not _is_integer(value) or value < 1:
        raise InputError(f"{name} = {value!r} must be an integer of at least 1")
    return int(value)


class CoarseTimestepper:
    """Phi_T over an ensemble of ``realizations`` runs of a plugin timestepper.

    :param model: the plugin timestepper (lift, evolve, restrict).
    :param realizations: ensemble size N_run; default ``model.realizations``.
    :param horizon: reporting horizon T; default ``model.horizon``.
    :param seed: root seed; ``None`` draws fresh entropy (recorded in :attr:`entropy`).
    :param executor: ``"auto"`` (processes for stochastic models, inline otherwise),
        ``"serial"``, ``"processes"``, ``"threads"`` or any ``concurrent.futures.Executor``.
    :param workers: pool size for ``"processes"``/``"threads"``; default: all CPU cores.
    :param observers: notified of every call on topic ``"coarse_step"``.
    :param name: the model's registry name, for messages and logs.
    """

    def __init__(self, model: Timestepper, *, realizations: int | None = None,
                 horizon: float | None = None, seed: int | None = None,
                 executor: ExecutorChoice = "auto", workers: int | None = None,
                 observers: Iterable[Observer] = (), name: str | None = None) -> None:
        self.model = model
        self.name = name or type(model).__name__
        self.realizations = _count("realizations",
                                   model.realizations if realizations is None else realizations)
        self.horizon = float(model.horizon if horizon is None else horizon)
        check_range("horizon T", self.horizon, 0.0, math.inf, lo_open=True, hi_open=True)
        if seed is not None and (not _is_integer(seed) or seed < 0):
            raise InputError(f"seed = {seed!r} must be a non-negative integer")
        self.entropy = int(np.random.SeedSequence(seed).entropy)
        self.seeds_drawn = 0
        self.calls = 0
        self.observers = Broadcast(observers)
        self.workers = (os.cpu_count() or 1) if workers is None else _count("workers", workers)
        self._executor, self._owns_executor = self._make_executor(executor)

    # -- executor management -------------------------------------------------------------
    def _make_executor(self, choice: ExecutorChoice) -> tuple[Executor | None, bool]:
        if isinstance(choice, Executor):
            return choice, False
        if choice == "auto":
            parallel = self.model.stochastic and self.realizations > 1 and self.workers > 1
            choice = "processes" if parallel else "serial"
        if choice == "serial":
            return None, False
        if choice == "processes":
            return ProcessPoolExecutor(max_workers=self.workers,
                                       initializer=_die_with_parent), True
        if choice == "threads":
            return ThreadPoolExecutor(max_workers=self.workers), True
        raise InputError(f"executor = {choice!r}; accepted: 'auto', 'serial', 'processes', "
                         "'threads' or a concurrent.futures.Executor")

    def close(self) -> None:
        """Shut down the executor if this object created it."""
        if self._owns_executor and self._executor is not None:
            self._executor.shutdown()
        self._executor = None
        self._owns_executor = False

    def __enter__(self) -> CoarseTimestepper:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    # -- the map ---------------------------------------------------------------------------
    @property
    def dim(self) -> int:
        """Number m of coarse variables."""
        return len(self.model.coarse_names)

    @property
    def stochastic(self) -> bool:
        return bool(self.model.stochastic)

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
                 horizon: float | None = None) -> CoarseStep:
        """Evaluate Phi_T(x, p): mean, standard error and samples over the ensemble."""
        x = self.check_state(x)
        p = self.check_parameter(p)
        horizon = self.horizon if horizon is None else float(horizon)
        check_range("horizon T", horizon, 0.0, math.inf, lo_open=True, hi_open=True)
        seed = self.next_seed() if seed is None else seed
        self.calls += 1
        samples = self._run(x, p, horizon, seed)
        if not np.all(np.isfinite(samples)):
            bad = int(np.argwhere(~np.isfinite(samples))[0, 0])
            raise SimulatorError(f"timestepper {self.name!r} returned a non-finite coarse state "
                                 f"{samples[bad].tolist()} in realization {bad} at "
                                 f"x={x.tolist()}, {self.model.parameter}={p}")
        step = CoarseStep(x=x, p=p, horizon=horizon, mean=samples.mean(axis=0),
                          stderr=self._stderr(samples), samples=samples, seed=seed)
        self.observers.notify("coarse_step", step)
        return step

    def _stderr(self, samples: NDArray[np.float64]) -> NDArray[np.float64]:
        n = samples.shape[0]
        if not self.stochastic:
            return np.zeros(samples.shape[1])
        if n < 2:
            return np.full(samples.shape[1], np.nan)
        return samples.std(axis=0, ddof=1) / math.sqrt(n)

    def _run(self, x: Vector, p: float, horizon: float, seed: Seed) -> NDArray[np.float64]:
        indices = range(self.realizations)
        if self._executor is None:
            samples = _run_block(self.model, x, p, horizon, seed, indices)
        else:
            blocks = [indices[i::self.workers] for i in range(min(self.workers, len(indices)))]
            futures = [self._executor.submit(_run_block, self.model, x, p, horizon, seed, block)
                       for block in blocks]
            samples = np.empty((self.realizations, self.dim))
            for block, future in zip(blocks, futures, strict=True):
                samples[list(block)] = future.result()
        return samples
