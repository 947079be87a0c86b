"""Coarse steady states x = Phi_T(x, p), found the two ways the paper names.

:func:`relax` does what one would do in an experiment: iterate x <- Phi_T(x, p) until nothing
visibly changes. What "visibly" means depends on the noise:

* deterministic: the contraction q of successive differences (measured only on differences
  above ``tol``, where they are not rounding) bounds the distance to the fixed point by
  q / (1 - q) |x(k+1) - x(k)|; converged when that bound is below ``tol``. A start so close to
  a fixed point that no difference exceeds ``tol`` is nudged once by sqrt(tol) so that the
  contraction can be measured at all; where the next difference is within ``tol`` again (a
  map that contracts by more than sqrt(tol) per step, the time-T map of a long horizon, say),
  that one ratio is the contraction (before, it waited for a second and ran to
  ``max_steps``).
* stochastic: over the last ``window`` iterates, the least-squares drift per step must be within
  ``z`` standard errors of zero, computed from each step's own standard error as if the iterates
  were independent (strict: their positive autocorrelation would make the true error larger).
  The estimate is the window average; its covariance accounts for the autocorrelation of the
  iterates through the coarse Jacobian A estimated there: (I - A)^-1 S (I - A)^-T / window, S
  the mean per-step covariance (the long-run variance of a linear AR(1) process).

Either way, iterates that move away (``patience`` successive differences, each clearly above the
noise, growing, to the largest difference so far) and a stationary-looking window with |mu| >= 1 are failures, not convergence:
simulation cannot converge to an unstable steady state, and must not say it did.

:func:`coarse_newton` solves F(x) = x - Phi_T(x, p) = 0 and finds unstable states as well. For a
deterministic model each step solves (I - A) dx = -F by GMRES on directional differences of
Phi_T (matrix-free; m = 1 is plain Newton with a finite-difference derivative). For a stochastic
model A is estimated in full with common random numbers (:func:`coarseframe.jacobian.linearize`,
2m coarse steps), so that each realization's own update -(I - A)^-1 F_r gives the update's
covariance; it stops when the update is within ``z`` standard errors of zero and reports
x + dx with that covariance.
"""

from __future__ import annotations

import functools
import logging
import math
from collections import deque

import attrs
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.sparse.linalg import LinearOperator, gmres

from coarseframe.coarse import CoarseTimestepper
from coarseframe.errors import SimulatorError
from coarseframe.jacobian import SQRT_EPS, linearize, moves_inside, require_spread, spectrum
from coarseframe.observe import Broadcast, announce
from coarseframe.params import bounded
from coarseframe.protocols import Vector
from coarseframe.results import CoarseStep, Linearization, SteadyState

log = logging.getLogger(__name__)

ABOVE_NOISE = 3.0
"""A stochastic difference counts as signal when it exceeds this many standard errors."""

_GMRES_RTOL = 1e-10


def drift(values: ArrayLike, stderr: ArrayLike) -> tuple[Vector, Vector]:
    """Least-squares slope per step of each column of ``values`` (rows: successive iterates),
    and its standard error if the rows were independent with standard errors ``stderr``."""
    values = np.asarray(values, dtype=np.float64)
    stderr = np.asarray(stderr, dtype=np.float64)
    steps = np.arange(values.shape[0]) - (values.shape[0] - 1) / 2
    weights = steps / np.sum(steps**2)
    return weights @ values, np.sqrt(weights**2 @ stderr**2)


class _Differences:
    """Ratios |d(k)| / |d(k-1)| of successive differences whose denominator is signal."""

    def __init__(self, patience: int) -> None:
        self.patience = patience
        self.recent: deque[float | None] = deque(maxlen=patience)  # None: not measurable
        self.measured: deque[float] = deque(maxlen=patience)
        self.logs: list[float] = []  # of every measured ratio
        self.previous: float | None = None
        self.record = 0.0
        self.new_record = False

    def add(self, norm: float, floor: float) -> None:
        if self.previous is not None:
            ratio = norm / self.previous if self.previous > floor else None
            self.recent.append(ratio)
            if ratio is not None:
                self.measured.append(ratio)
                self.logs.append(math.log(ratio) if ratio > 0 else -math.inf)
        self.new_record = norm > self.record
        self.record = max(self.record, norm)
        self.previous = norm

    def growing(self) -> bool:
        """The last ``patience`` ratios are all measured and at least 1, and the last
        difference is the largest so far. A stable focus of a non-normal map has stretches of
        growing differences (the spiral sweeps the long axis of an ellipse) that stay below
        the earlier ones; moving away from a steady state outgrows them all."""
        return (self.new_record and len(self.recent) == self.patience
                and all(r is not None and r >= 1 for r in self.recent))

    def contraction(self) -> float | None:
        """The largest of the last ``patience`` measured ratios (two at least), else ``None``."""
        return max(self.measured) if len(self.measured) >= 2 else None

    def mean_contraction(self) -> float | None:
        """The geometric mean of every measured ratio, where the last ``patience`` differences
        all fell below the floor (too small to measure): a focus's ratios swing about it
        (the spiral sweeps an ellipse), and the largest of the last few measured can stay
        above 1 while the differences fall by the floor's orders of magnitude; None
        otherwise."""
        if len(self.recent) < self.patience or any(r is not None for r in self.recent) \
                or len(self.logs) < 2:
            return None
        return math.exp(sum(self.logs) / len(self.logs))


@attrs.define
class _Trajectory:
    """What an iteration has spent and visited, turned into a :class:`SteadyState` at the end."""

    phi: CoarseTimestepper
    p: float
    method: str
    trajectory: list[Vector]
    steps: int = 0
    iterations: int = 0

    def result(self, x: Vector, *, success: bool, message: str, residual: Vector,
               residual_stderr: Vector, cov: NDArray[np.float64] | None = None,
               spectral_radius: float = math.nan, error_bound: float = math.nan) -> SteadyState:
        dim = self.phi.dim
        cov = np.zeros((dim, dim)) if cov is None else cov
        (log.info if success else log.warning)("%s at %s = %r: %s", self.method,
                                               self.phi.model.parameter, self.p, message)
        return SteadyState(x=x, x_stderr=np.sqrt(np.diag(cov)), covariance=cov, p=self.p,
                           success=success, message=message, method=self.method,
                           iterations=self.iterations, coarse_steps=self.steps, residual=residual,
                           residual_stderr=residual_stderr, spectral_radius=spectral_radius,
                           error_bound=error_bound, trajectory=np.array(self.trajectory))


def _bounds(phi: CoarseTimestepper) -> tuple[Vector, Vector]:
    lo, hi = np.array(phi.model.coarse_bounds, dtype=np.float64).T
    return lo, hi


def _inside(phi: CoarseTimestepper, x: Vector) -> bool:
    lo, hi = _bounds(phi)
    return bool(np.all((x >= lo) & (x <= hi)))


def _kick(phi: CoarseTimestepper, x: Vector, size: float) -> Vector:
    """``x`` moved by ``size`` (times max(1, |x_j|)) along a fixed direction or its opposite,
    inside the bounds; at a corner of the box that both leave (one variable on its upper
    bound, another on its lower), each coordinate whose move would leave them moves the
    other way."""
    direction = 1.0 / np.arange(1, phi.dim + 1)
    step = size * np.maximum(1.0, np.abs(x)) * direction / np.linalg.norm(direction)
    for moved in (x + step, x - step):
        if _inside(phi, moved):
            return moved
    lo, hi = _bounds(phi)
    return np.where((x + step > hi) | (x + step < lo), x - step, x + step)


def relax(phi: CoarseTimestepper, x: ArrayLike, p: float, *, max_steps: int = 200,
          window: int = 20, z: float = 2.0, tol: float = 1e-12,
          patience: int = 3) -> SteadyState:
    """Steady state by simulation: iterate x <- Phi_T(x, p) until nothing visibly changes.

    :param max_steps: coarse steps allowed for the iteration (the stochastic check of the
        Jacobian at the end comes on top).
    :param window: stochastic: iterates in the sliding window that must show no drift.
    :param z: stochastic: accepted drift, in standard errors.
    :param tol: deterministic: accepted bound on the distance to the fixed point.
    :param patience: successive growing differences that count as moving away.
    :return: the steady state; ``success`` is False (with the reason) when the iterates move
        away, when the window looks stationary but the Jacobian there has |mu| >= 1, or when
        ``max_steps`` run out.
    """
    x = phi.check_state(x)
    p = phi.check_parameter(p)
    require_spread(phi)
    track = _Trajectory(phi, p, "simulation", [x])
    residual = residual_stderr = np.zeros(phi.dim)
    stderrs: list[Vector] = []
    covs: list[NDArray[np.float64]] = []
    differences = _Differences(patience)
    nudged = False
    while track.steps < max_steps:
        step = phi(x, p)
        track.steps += 1
        track.iterations += 1
        residual, residual_stderr = x - step.mean, step.stderr
        norm = float(np.linalg.norm(residual))
        floor = ABOVE_NOISE * float(np.linalg.norm(step.stderr)) if phi.stochastic else tol
        differences.add(norm, floor)
        x = step.mean
        track.trajectory.append(x)
        stderrs.append(step.stderr)
        covs.append(step.mean_covariance)
        if differences.growing():
            return track.result(x, success=False, residual=residual, residual_stderr=step.stderr,
                                message=f"iterates move away: {patience} successive differences "
                                        f"grew (last |dx| = {norm:.3g}); an unstable steady "
                                        "state or none nearby (try newton)")
        if phi.stochastic:
            if len(stderrs) >= window:
                slope, slope_stderr = drift(track.trajectory[-window:], stderrs[-window:])
                if np.all(np.abs(slope) <= z * slope_stderr):
                    return _settled(track, stderrs[-window:], covs[-window:])
            continue
        q = differences.contraction()
        if q is None and nudged and norm <= tol and differences.measured:
            q = max(differences.measured)  # back within tol of it in a step: that one ratio
        if (q is None or q >= 1) and nudged:
            mean = differences.mean_contraction()
            q = q if mean is None else mean
        if q is not None and q < 1 and q / (1 - q) * norm <= tol:
            bound = q / (1 - q) * norm
            return track.result(x, success=True, residual=residual, residual_stderr=step.stderr,
                                spectral_radius=q, error_bound=bound,
                                message=f"converged: contraction {q:.3g}, distance to the "
                                        f"fixed point <= {bound:.3g}")
        if q is None and norm <= tol and not nudged:
            x = _kick(phi, x, math.sqrt(tol))
            track.trajectory.append(x)
            differences = _Differences(patience)
            nudged = True
    return track.result(x, success=False, residual=residual, residual_stderr=residual_stderr,
                        message=f"not settled after max_steps = {max_steps} coarse steps")


def approach(phi: CoarseTimestepper, x: ArrayLike, p: float, *, budget: float = 1000.0,
             growth: float = 2.0) -> tuple[Vector, int]:
    """Run through a slow transient in few coarse steps: the horizon grows by ``growth`` per
    step while the state keeps moving the same way by more than its noise, as in coarse
    projective integration, within ``budget`` times the model's horizon of simulated time in
    all. The first step that turns back or stays within noise ends it. Returns the state
    reached and the coarse steps spent; :func:`relax` settles from there.

    Far from equilibrium a state may creep past a "ghost" (where a steady state just
    vanished) and then speed up, which successive-difference tests read as moving away from
    an unstable state; here that stretch costs a few doubled horizons instead.
    """
    x = phi.check_state(x)
    horizon, left = phi.horizon, phi.horizon * budget
    previous: Vector | None = None
    spent = 0
    while left >= horizon:
        try:
            step = phi(x, p, horizon=horizon)
        except SimulatorError:
            if horizon == phi.horizon:
                raise
            break  # the simulator cannot take so long a step: relax goes on from x
        spent += 1
        left -= horizon
        move = step.mean - x
        x = phi.clip(step.mean)
        size = float(np.linalg.norm(move))
        if size == 0.0 or size <= ABOVE_NOISE * float(np.linalg.norm(step.stderr)):
            break
        if previous is not None and float(move @ previous) <= 0:
            break
        previous = move
        horizon = min(horizon * growth, max(left, phi.horizon))
    return x, spent


def _settled(track: _Trajectory, stderrs: list[Vector],
             covs: list[NDArray[np.float64]]) -> SteadyState:
    """Average of the last ``len(stderrs)`` stochastic iterates, with the long-run covariance,
    once the coarse Jacobian there confirms the state is stable."""
    phi, window = track.phi, len(stderrs)
    values = np.array(track.trajectory[-window:])
    mean = values.mean(axis=0)
    residual = np.array(track.trajectory[-window - 1:-1]).mean(axis=0) - mean
    residual_stderr = np.sqrt(np.mean(np.array(stderrs) ** 2, axis=0) / window)
    lin = linearize(phi, mean, track.p, parameter=False)
    track.steps += lin.coarse_steps
    stability = spectrum(lin)
    radius, radius_stderr = stability.spectral_radius, stability.spectral_radius_stderr

    def failed(why: str) -> SteadyState:
        return track.result(mean, success=False, residual=residual,
                            residual_stderr=residual_stderr, spectral_radius=radius,
                            message=f"no drift over {window} steps, but {why}")

    if radius >= 1:
        return failed(f"the coarse Jacobian there has |mu| = {radius:.4g} +- "
                      f"{radius_stderr:.2g} >= 1: at or near an unstable steady state or a "
                      "fold (try newton)")
    gain = np.linalg.inv(np.eye(phi.dim) - lin.A)
    cov = gain @ np.mean(covs, axis=0) @ gain.T / window
    if not (np.all(np.isfinite(cov)) and np.all(np.diag(cov) >= 0)):
        return failed(f"I - A is singular there (|mu| = {radius:.4g}, to rounding 1): the "
                      "steady states are not isolated, as where the model conserves a "
                      "quantity that its coarse variables hold whole")
    return track.result(mean, success=True, residual=residual, residual_stderr=residual_stderr,
                        cov=cov, spectral_radius=radius,
                        message=f"settled: no drift over the last {window} steps; "
                                f"|mu| = {radius:.4g} +- {radius_stderr:.2g}")


def _krylov_update(phi: CoarseTimestepper, step: CoarseStep,
                   residual: Vector) -> tuple[Vector, int]:
    """Solve (I - A) dx = -F by GMRES, A v from forward differences of Phi_T along v (or
    backward, or split, where the forward step leaves the coarse bounds:
    :func:`~coarseframe.jacobian.moves_inside`); returns dx and the coarse steps spent."""
    x, base = step.x, step.mean
    scale = max(1.0, float(np.linalg.norm(x)))
    lo, hi = _bounds(phi)
    calls = 0

    def slope(v: Vector, h: float) -> Vector:
        nonlocal calls
        calls += 1
        return (phi(x + h * v, step.p, seed=step.seed,
                    realizations=step.realizations).mean - base) / h

    def matvec(v: NDArray[np.float64]) -> Vector:
        v = np.asarray(v, dtype=np.float64).reshape(-1)
        size = float(np.linalg.norm(v))
        if size == 0:
            return np.zeros_like(v)
        moves = moves_inside(x, v, SQRT_EPS * scale / size, lo, hi)
        return v - functools.reduce(np.add, (slope(direction, h) for direction, h in moves))

    operator = LinearOperator((phi.dim, phi.dim), matvec=matvec, dtype=np.float64)
    update, info = gmres(operator, -residual, rtol=_GMRES_RTOL, atol=0.0, restart=phi.dim)
    if info != 0:
        log.debug("GMRES stopped before its tolerance (info = %d); inexact Newton step", info)
    return np.asarray(update, dtype=np.float64), calls


def _damped(phi: CoarseTimestepper, x: Vector, update: Vector) -> Vector:
    """``x + t update`` with the largest t in 1, 1/2, 1/4, ... that stays inside the bounds."""
    t = 1.0
    while not _inside(phi, x + t * update) and t > 1e-6:
        t /= 2
    return np.clip(x + t * update, *_bounds(phi))


def _noisy_update(phi: CoarseTimestepper,
                  step: CoarseStep) -> tuple[Vector, NDArray[np.float64], Linearization]:
    """Newton update -(I - A)^-1 F for a stochastic model, its covariance from the
    realizations' own updates, and the linearization (common random numbers) it used."""
    lin = linearize(phi, step.x, step.p, parameter=False, base=step)
    gain = np.linalg.inv(np.eye(phi.dim) - lin.A)
    updates = (step.samples - step.x) @ gain.T
    cov = np.atleast_2d(np.cov(updates, rowvar=False)) / step.realizations
    return updates.mean(axis=0), cov, lin


def coarse_newton(phi: CoarseTimestepper, x: ArrayLike, p: float, *, max_iter: int = 30,
                  ftol: float = 1e-12, xtol: float = 1e-12, z: float = 2.0) -> SteadyState:
    """Steady state, stable or not, by Newton's method on F(x) = x - Phi_T(x, p).

    :param max_iter: Newton updates allowed.
    :param ftol, xtol: deterministic: converged when |F| <= ftol, or when the last update was
        at most xtol * max(1, |x|).
    :param z: stochastic: converged when every component of the update is within ``z`` of its
        standard errors; the result is then x + dx with the update's covariance.
    """
    x = phi.check_state(x)
    p = phi.check_parameter(p)
    require_spread(phi)
    track = _Trajectory(phi, p, "newton", [x])
    update: Vector | None = None
    while True:
        step = phi(x, p)
        track.steps += 1
        residual = x - step.mean
        norm = float(np.linalg.norm(residual))
        if phi.stochastic:
            update, cov, lin = _noisy_update(phi, step)
            track.steps += lin.coarse_steps
            if np.all(np.abs(update) <= z * np.sqrt(np.diag(cov))):
                return track.result(np.clip(x + update, *_bounds(phi)), success=True,
                                    residual=residual, residual_stderr=step.stderr, cov=cov,
                                    spectral_radius=spectrum(lin).spectral_radius,
                                    message=f"converged: the Newton update {update.tolist()} "
                                            f"is within {z} standard errors")
        else:
            if norm <= ftol or (update is not None and float(np.linalg.norm(update))
                                <= xtol * max(1.0, float(np.linalg.norm(x)))):
                return track.result(x, success=True, residual=residual,
                                    residual_stderr=step.stderr,
                                    message=f"converged: |x - Phi_T(x)| = {norm:.3g}")
            update, calls = _krylov_update(phi, step, residual)
            track.steps += calls
        if track.iterations == max_iter:
            return track.result(x, success=False, residual=residual,
                                residual_stderr=step.stderr,
                                message=f"no convergence in max_iter = {max_iter} Newton "
                                        f"updates (|x - Phi_T(x)| = {norm:.3g})")
        x = _damped(phi, x, update)
        track.trajectory.append(x)
        track.iterations += 1


@attrs.frozen
class Simulation:
    """Steady state by running the coarse timestepper until nothing visibly changes."""

    max_steps: int = bounded(200, 1, math.inf, integer=True, doc="coarse steps allowed")
    window: int = bounded(20, 3, math.inf, integer=True,
                          doc="stochastic: iterates that must show no drift")
    z: float = bounded(2.0, 0.0, math.inf, lo_open=True,
                       doc="stochastic: accepted drift in standard errors")
    tol: float = bounded(1e-12, 0.0, math.inf, lo_open=True,
                         doc="deterministic: bound on the distance to the fixed point")
    patience: int = bounded(3, 2, math.inf, integer=True,
                            doc="growing successive differences that mean moving away")

    def estimate(self, phi: CoarseTimestepper, x: ArrayLike, p: float,
                 observers: Broadcast | None = None) -> SteadyState:
        return announce(observers, relax(phi, x, p, **attrs.asdict(self)))


@attrs.frozen
class Newton:
    """Steady state, stable or unstable, by coarse Newton on x - Phi_T(x, p) = 0."""

    max_iter: int = bounded(30, 1, math.inf, integer=True, doc="Newton updates allowed")
    ftol: float = bounded(1e-12, 0.0, math.inf, lo_open=True,
                          doc="deterministic: accepted |x - Phi_T(x)|")
    xtol: float = bounded(1e-12, 0.0, math.inf, lo_open=True,
                          doc="deterministic: accepted last update, relative to max(1, |x|)")
    z: float = bounded(2.0, 0.0, math.inf, lo_open=True,
                       doc="stochastic: accepted update in standard errors")

    def estimate(self, phi: CoarseTimestepper, x: ArrayLike, p: float,
                 observers: Broadcast | None = None) -> SteadyState:
        return announce(observers, coarse_newton(phi, x, p, **attrs.asdict(self)))
