"""When has an iteration on a noisy coarse timestepper settled? Decided from the data's noise.

Both correctors (the feedback loop and Newton) produce, at each iteration k, the evaluated point
z_k = (x_k, p_k) in scaled units, the coarse step y_k = Phi(x_k, p_k) with standard error s_k,
and the arclength residual g_k. With the local linear model J = [[A - I, B], [a, beta]] each
iteration also gives a one-step estimate of the fixed point, z_k - J^-1 F_k with
F_k = (y_k - x_k, g_k), whose error is J^-1 (eps_k, 0) for the noise eps_k of y_k.

The iteration has settled when, over the last ``window`` iterations,

1. the steady-state residuals y_k - x_k are within ``z_crit`` of their own noise
   (sqrt(s_k^2 + s_{k-1}^2): x_k is itself the previous noisy mean) and the arclength
   residuals g_k within ``z_crit`` of the noise they inherit from x_k; and
2. the one-step estimates agree with each other: the chi-square of their scatter, measured in
   the noise space (J z has noise eps_k only), is below its 1 - alpha quantile.

For deterministic models the noise is replaced by a floor of ``tolerance`` relative to the
values (physical units: an integrator's rounding does not shrink when a coordinate is scaled
up), applied by the caller when it builds the iterates. There is no scatter to average over
then: with ``once``, an exact iteration has settled at the first iterate whose residuals
contract and either would be inside the floor at the next iterate at that rate, or were
predicted by the model to within the floor over the last move (:meth:`SettleRule.settled`);
its one-step estimate is the point (by a slow model's operator, which does not know what the
iteration's refinements learnt, only once the residuals are inside the floor, with
``approximate_on_floor``). Otherwise the settled point is the mean of
the window's estimates (the last one for deterministic models); its covariance is the mean of
J^-1 diag(s_k^2, 0) J^-T divided by the window length, the estimates' errors being
independent (fresh random numbers at every coarse step).

With ``verify``, a noisy settled point counts only once a coarse step at it leaves a residual
within its noise (:meth:`SettleRule.confirmed`); with ``confirm_horizon``, next to a
multiplier at 1, several steps chained from it, since beyond a fold the flow per step may be
below the noise.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import Any

import attrs
import numpy as np
from numpy.typing import NDArray

from coarseframe.fields import array_field
from coarseframe.jacobian import eigen_sensitivities

Vector = NDArray[np.float64]

GAP_Z = 3.0
"""Standard errors of the multiplier nearest 1 taken off its gap (:meth:`SettleRule.chain_length`),
as the fold detector decides a side of 1: a gap the noise cannot tell from 0 is 0."""


@attrs.frozen
class Iterate:
    """What one iteration tells the settling rule (all in scaled units)."""

    z: Vector = array_field()
    y: Vector = array_field()
    y_stderr: Vector = array_field()
    g: float = attrs.field(converter=float)
    g_noise: float = attrs.field(converter=float)
    noisy: bool = True


@attrs.frozen
class Settled:
    """The fixed point an iteration settled on, in scaled units."""

    z: Vector = array_field()
    covariance: Vector = array_field()


@attrs.frozen
class SettleRule:
    """Noise-based settling test; see the module docstring."""

    window: int = 3
    z_crit: float = 4.0
    alpha: float = 0.01
    tolerance: float = 1e-12
    runaway: float = 0.0
    """How far (scaled units, per unit of max(step, 1)) an iterate may get from its arc's
    predictor before the corrector gives up (a correction that converges moves by about a
    step, noise by about one scaled unit); 0: no limit."""
    once: bool = False
    verify: bool = False
    """Noisy iterations: a settled point counts only once a coarse step at the point itself
    confirms it (:meth:`confirmed`)."""
    confirm_horizon: float = 0.0
    """With ``verify``: the confirming steps are chained from the point, as many as this over
    the gap between 1 and the model's multiplier nearest it (:meth:`chain_length`); 0: one
    step."""
    confirm_max: int = 10
    """Most confirming steps chained (a gap that the noise cannot tell from 0 asks for
    these)."""
    approximate_on_floor: bool = False
    """With ``once``, an exact iteration steered by an approximate operator (a slow model's
    Newton-Picard solve, which lacks what the corrector's Broyden updates and Krylov
    products learnt) has settled only once its residuals are inside the floor: a one-step
    estimate by that operator need not contract as the iteration did."""

    floor_within_bounds: bool = False
    """The deterministic floor is ``tolerance`` relative to min(1, width of the bounds) +
    |x_j| rather than 1 + |x_j|."""
    project_bounds: bool = False
    """Exact iterations: an iterate outside the coarse bounds is moved onto them before it
    is evaluated (the corrector goes on from there), and a settled point outside them by no
    more than its last correction (or the ``tolerance`` floor) lies on them."""

    def settled(self, history: list[Iterate], J: NDArray[np.float64] | Any,
                J_stderr: NDArray[np.float64] | None = None) -> Settled | None:
        """The settled fixed point, or None while the last iterations still move.

        :param J: the augmented Jacobian, a dense (m + 1, m + 1) array or an operator with
            the methods of :class:`DenseJacobian` (a slow-subspace model's
            :class:`~coarseframe.reduced.ReducedJacobian`).
        :param J_stderr: standard errors of the estimated [A, B] block of a dense J (scaled):
            as the iterates move, an error in the model shows up as scatter of the one-step
            estimates, which the chi-square test then allows for.
        """
        if self.once and history and not history[-1].noisy:
            return self._settled_once(history, J)
        if len(history) < self.window:
            return None
        recent = history[-self.window:]
        previous = history[-self.window - 1: -1] if len(history) > self.window else \
            [history[0], *history[-self.window:-1]]
        for now, before in zip(recent, previous, strict=True):
            scale = np.hypot(now.y_stderr, before.y_stderr)
            if np.any(np.abs(now.y - now.z[:-1]) > self.z_crit * scale):
                return None
            if abs(now.g) > self.z_crit * now.g_noise:
                return None
        operator = DenseJacobian(J, J_stderr) if isinstance(J, np.ndarray) else J
        m = len(recent[0].y)
        noisy = any(it.noisy for it in recent)
        estimates = []
        covariances = []
        for it in recent:
            F = np.append(it.y - it.z[:-1], it.g)
            estimates.append(it.z - operator.apply_inverse(F))
            if noisy:
                variance = np.zeros(m + 1)
                variance[:m] = it.y_stderr ** 2
                covariances.append(operator.propagate(variance))
        noise_space = np.array([operator.noise_space(e) for e in estimates])
        variances = np.array([it.y_stderr ** 2 for it in recent])
        moves = np.array([it.z for it in recent])
        moves -= moves.mean(axis=0)
        variances = variances + operator.model_variance(moves)
        weights = 1.0 / variances
        centre = np.sum(noise_space * weights, axis=0) / np.sum(weights, axis=0)
        chi2 = float(np.sum((noise_space - centre) ** 2 * weights))
        from scipy import stats  # here, not at import: scipy.stats costs half a second

        if chi2 > stats.chi2.ppf(1 - self.alpha, m * (self.window - 1)):
            return None
        if not noisy:  # no noise: the tolerance floor is not an error bar
            return Settled(estimates[-1], np.zeros((m + 1, m + 1)))
        estimate = np.mean(estimates, axis=0)
        covariance = np.mean(covariances, axis=0) / self.window
        # the model's own error dJ moves every estimate by J^-1 dJ (z_k - z*): the same
        # dJ for the whole window, so it does not average down
        offset = np.mean([it.z for it in recent], axis=0) - estimate
        variance = np.zeros(m + 1)
        variance[:m] = operator.model_variance(offset)
        return Settled(estimate, covariance + operator.propagate(variance))

    def chain_length(self, J: NDArray[np.float64] | Any,
                     J_stderr: NDArray[np.float64] | None) -> int:
        """How many confirming steps to chain: ``confirm_horizon`` / gap, within 1 and
        ``confirm_max``, the gap being |1 - mu| less :data:`GAP_Z` standard errors for the
        multiplier mu of the dense model's A nearest 1 (its entries' errors taken as
        independent). The critical mode relaxes over about 1/|1 - mu| steps: a steady state's
        chained residual levels off there while a ghost's (the slow flow beyond a fold, below
        the noise in one step) keeps growing with each step, and its noise only as the square
        root. One step for a model without a dense A, or none to chain."""
        if not self.confirm_horizon or not isinstance(J, np.ndarray):
            return 1
        m = J.shape[0] - 1
        mu, gradient = eigen_sensitivities(J[:m, :m] + np.eye(m))
        nearest = int(np.argmin(np.abs(1 - mu)))
        spread = 0.0 if J_stderr is None else float(np.sqrt(np.sum(
            np.abs(gradient[nearest]) ** 2 * J_stderr[:, :m].ravel() ** 2)))
        gap = abs(1 - mu[nearest]) - GAP_Z * spread
        if not gap * self.confirm_max > self.confirm_horizon:  # a NaN gap too
            return self.confirm_max
        return max(1, math.ceil(self.confirm_horizon / gap))

    def confirmed(self, settled: Settled,
                  step: Callable[[Vector], tuple[Vector, NDArray[np.float64]]],
                  J: NDArray[np.float64] | Any,
                  J_stderr: NDArray[np.float64] | None = None) -> bool:
        """Whether coarse steps chained from the settled point (``step(x)``: the mean and
        covariance of a fresh coarse step's mean from x at the point's parameter, scaled
        units; :meth:`chain_length` of them) leave residuals y_j - x within their noise.
        Linearized about a steady state, R_j = A R_{j-1} + c + e_j: c the point's error
        carried by [A - I, B], e_j each step's noise, so R_j has covariance S_j C S_j^T +
        N_j with S_j = A S_{j-1} + I and N_j = A N_{j-1} A^T + cov(e_j); each chi-square
        (m degrees of freedom) must stay below its 1 - alpha/n quantile (n tests). The
        one-step estimates of a loop that lingers beyond a fold, where the flow is slow but
        nothing is steady, agree with each other and land where no coarse step was taken;
        steps taken there show it, one where the flow per step is above the noise, a chain
        where it is not."""
        from scipy import stats

        operator = DenseJacobian(J) if isinstance(J, np.ndarray) else J
        values, vectors = np.linalg.eigh(settled.covariance)
        roots = vectors * np.sqrt(np.clip(values, 0.0, None))
        carried = np.array([operator.noise_space(column) for column in roots.T]).T
        point = carried @ carried.T
        x = settled.z[:-1]
        m = x.size
        n = self.chain_length(J, J_stderr)
        A = J[:m, :m] + np.eye(m) if n > 1 else np.eye(m)
        limit = stats.chi2.ppf(1 - self.alpha / n, m)
        S, N, y = np.zeros((m, m)), np.zeros((m, m)), x
        for _ in range(n):
            y, covariance = step(y)
            S, N = A @ S + np.eye(m), A @ N @ A.T + covariance
            residual = y - x
            spread = S @ point @ S.T + N
            if residual @ np.linalg.pinv(spread, hermitian=True) @ residual > limit:
                return False
        return True

    def _settled_once(self, history: list[Iterate], J: NDArray[np.float64] | Any
                      ) -> Settled | None:
        """An exact iteration whose residuals contract (in floor units, by rho <= 1 from the
        previous iterate), settled at the one-step estimate of its last iterate when either
        its residuals would be inside the floor at the next iterate at that rate (rho r
        within z_crit), or the model J explained the last move's change of the residuals to
        within the floor and the estimate lies no farther than that move (a loop that
        contracts slowly along modes it leaves in place, with a model that is right). ``J``
        is a dense array (as main computes it) or an operator (:class:`DenseJacobian`'s
        methods: a slow-subspace model's Newton-Picard solve)."""
        if len(history) < 2:
            return None
        before, now = history[-2:]
        residuals = [np.append((it.y - it.z[:-1]) / it.y_stderr, it.g / it.g_noise)
                     for it in (before, now)]
        sizes = [float(np.linalg.norm(r)) for r in residuals]
        if sizes[1] > sizes[0]:
            return None
        F = np.append(now.y - now.z[:-1], now.g)
        dense = isinstance(J, np.ndarray)
        if (self.approximate_on_floor and not dense
                and np.any(np.abs(residuals[1]) > self.z_crit)):
            return None
        correction = np.linalg.solve(J, F) if dense else J.solve(F)
        rate = sizes[1] / sizes[0] if sizes[0] > 0 else 0.0
        if np.any(np.abs(residuals[1]) * rate > self.z_crit):
            m = now.y.size
            move = now.z - before.z
            predicted = J[:m] @ move if dense else J.noise_space(move)
            mismatch = F[:m] - (before.y - before.z[:-1]) - predicted
            if (np.any(np.abs(mismatch) > self.z_crit * now.y_stderr)
                    or np.linalg.norm(correction) > np.linalg.norm(move)):
                return None
        return Settled(now.z - correction, np.zeros((now.z.size, now.z.size)))


@attrs.frozen
class DenseJacobian:
    """A dense augmented Jacobian J and the standard errors of its [A, B] block (None: exact),
    as the settling rule uses it."""

    J: NDArray[np.float64]
    J_stderr: NDArray[np.float64] | None = None

    @functools.cached_property
    def inverse(self) -> NDArray[np.float64]:
        return np.linalg.inv(self.J)

    def condition(self) -> float:
        return float(np.linalg.cond(self.J))

    def solve(self, F: NDArray[np.float64]) -> NDArray[np.float64]:
        """J^-1 F (a Newton step)."""
        return np.linalg.solve(self.J, F)

    def apply_inverse(self, F: NDArray[np.float64]) -> NDArray[np.float64]:
        """J^-1 F with the inverse kept for the window's estimates."""
        return self.inverse @ F

    def updated(self, dz: NDArray[np.float64], dF: NDArray[np.float64]) -> DenseJacobian:
        """The same J: a dense model is the whole A (chord Newton keeps it)."""
        return self

    def noise_space(self, z: NDArray[np.float64]) -> NDArray[np.float64]:
        """(J z)[:m]: where the noise of a coarse step alone enters."""
        return (self.J @ z)[:-1]

    def propagate(self, variance: NDArray[np.float64]) -> NDArray[np.float64]:
        """J^-1 diag(variance) J^-T."""
        return self.inverse @ np.diag(variance) @ self.inverse.T

    def model_variance(self, moves: NDArray[np.float64]) -> NDArray[np.float64]:
        """Variance the model's error adds to J applied to ``moves`` ((n, m + 1) or (m + 1,))."""
        if self.J_stderr is None:
            return np.zeros(moves.shape[:-1] + (self.J.shape[0] - 1,))
        if moves.ndim == 1:
            return (self.J_stderr ** 2) @ (moves ** 2)
        return (moves ** 2) @ (self.J_stderr ** 2).T
