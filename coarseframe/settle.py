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
up), applied by the caller when it builds the iterates. The settled point is the mean of
the window's estimates (the last one for deterministic models); its covariance is the mean of
J^-1 diag(s_k^2, 0) J^-T divided by the window length, the estimates' errors being
independent (fresh random numbers at every coarse step).
"""

from __future__ import annotations

import attrs
import numpy as np
from numpy.typing import NDArray

from coarseframe.fields import array_field

Vector = NDArray[np.float64]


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

    def settled(self, history: list[Iterate], J: NDArray[np.float64],
                J_stderr: NDArray[np.float64] | None = None) -> Settled | None:
        """The settled fixed point, or None while the last iterations still move.

        :param J_stderr: standard errors of the estimated [A, B] block of J (scaled): as the
            iterates move, an error in the model shows up as scatter of the one-step
            estimates, which the chi-square test then allows for.
        """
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
        m = J.shape[0] - 1
        J_inv = np.linalg.inv(J)
        estimates = []
        covariances = []
        for it in recent:
            F = np.append(it.y - it.z[:-1], it.g)
            estimates.append(it.z - J_inv @ F)
            variance = np.zeros(m + 1)
            variance[:m] = it.y_stderr ** 2
            covariances.append(J_inv @ np.diag(variance) @ J_inv.T)
        noise_space = np.array([(J @ e)[:m] for e in estimates])
        variances = np.array([it.y_stderr ** 2 for it in recent])
        if J_stderr is not None:
            moves = np.array([it.z for it in recent])
            moves -= moves.mean(axis=0)
            variances = variances + (moves ** 2) @ (J_stderr ** 2).T
        weights = 1.0 / variances
        centre = np.sum(noise_space * weights, axis=0) / np.sum(weights, axis=0)
        chi2 = float(np.sum((noise_space - centre) ** 2 * weights))
        from scipy import stats  # here, not at import: scipy.stats costs half a second

        if chi2 > stats.chi2.ppf(1 - self.alpha, m * (self.window - 1)):
            return None
        if not any(it.noisy for it in recent):  # no noise: the tolerance floor is not an error bar
            return Settled(estimates[-1], np.zeros_like(covariances[-1]))
        estimate = np.mean(estimates, axis=0)
        covariance = np.mean(covariances, axis=0) / self.window
        if J_stderr is not None:
            # the model's own error dJ moves every estimate by J^-1 dJ (z_k - z*): the same
            # dJ for the whole window, so it does not average down
            offset = np.mean([it.z for it in recent], axis=0) - estimate
            variance = np.zeros(m + 1)
            variance[:m] = (J_stderr ** 2) @ (offset ** 2)
            covariance = covariance + J_inv @ np.diag(variance) @ J_inv.T
        return Settled(estimate, covariance)
