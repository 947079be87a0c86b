"""A stochastic model's linearization kept up to date by the coarse steps its loops measure.

A finite-difference estimate costs 2m + 2 coarse steps beyond its base; a corrector takes
several more at nearby points, and each of those is a measurement of Phi_T too. Near a
reference (x0, p0) each coordinate of Phi_T is modelled as

    Phi_i(x, p) = c_i + A_i (x - x0) + B_i (p - p0) + eps_i,

eps_i the step's own noise: its standard error, the loop's steps drawing fresh random numbers,
so independent of each other and of the estimate's common random numbers. The prior on
theta_i = (c_i, A_i, B_i) is the estimate (c from its base run, (A_i, B_i) with their
covariance); every measured step updates it by the Kalman rule (recursive least squares on
constant parameters), so the posterior covariance is the error of the estimate actually used.
Rows are fitted independently: the estimate's covariance between rows, and its base run's
correlation with its slopes (the same random numbers), are left out.

Before a step updates the fit, its normalized innovation (the step's distance from the fit's
prediction, over the prediction's and the step's errors; chi-square with m degrees of freedom
where the model is right) says whether the model still describes Phi_T there: where Phi_T is
curved, the prediction drifts off as the branch moves on, and a fresh estimate is due.

Along a branch the steps probe mostly the branch's own direction, so the data sharpen the
combination of A and B that the tangent depends on, and leave the rest at the prior's errors.
Where Phi_T is curved, A and B change along the branch, which a fit of constant parameters
would average into an error bar that shrinks with every step however far the data lie: so the
fit is carried from point to point as a random walk (:meth:`LoopFit.drifted`), A and B
drifting per scaled unit of distance by their own estimate's errors and by the fastest they
have changed between successive fresh estimates (:func:`change_rate`), and the data's
information about them fades as the branch moves on, while the innovation tests say when
even that is not enough.
"""

from __future__ import annotations

import math

import attrs
import numpy as np
from numpy.typing import NDArray

from coarseframe.results import CoarseStep, Linearization, LoopIteration

Vector = NDArray[np.float64]
Measured = CoarseStep | LoopIteration
"""A measured step: where (x, p; the state as simulated, inside its bounds), its mean and
standard error."""

MAX_DRIFT_GROWTH = 100.0
"""Most that one step may grow a fit's drift rate (variance per squared scaled unit) by
before a fresh estimate is due instead."""

ALPHA = 0.01
"""False-alarm rate of the innovation tests (a model refused though right)."""


def innovation_limit(degrees: int) -> float:
    """The 1 - :data:`ALPHA` quantile of chi-square with ``degrees`` degrees of freedom."""
    from scipy import stats  # here, not at import: scipy.stats costs half a second

    return float(stats.chi2.ppf(1 - ALPHA, degrees))


@attrs.frozen
class LoopFit:
    """The per-row Kalman state of the linear model about (x, p) at ``horizon``.

    ``theta[i]`` = (c_i, A_i, B_i), ``covariance[i]`` its (m + 2, m + 2) covariance;
    ``source`` is the estimate the fit started from (its method and steps, for the
    linearization it hands out)."""

    x: Vector
    p: float
    horizon: float
    theta: NDArray[np.float64]
    covariance: NDArray[np.float64]
    source: Linearization
    drift: NDArray[np.float64]
    """The (m, m + 1, m + 1) covariance of each row's (A_i, B_i) in the estimate the fit
    started from: the variance its parameters gain per squared scaled unit moved."""
    floor: float = 1e-12
    """Relative noise floor of a step's standard error (a coordinate without spread)."""

    @classmethod
    def start(cls, lin: Linearization, floor: float = 1e-12,
              rate: NDArray[np.float64] | None = None) -> LoopFit | None:
        """The fit whose prior is the estimate ``lin``; None if its errors are not all known.
        ``rate`` (m, m + 1): how fast each row's (A_i, B_i) may change per scaled unit (the
        fastest seen between estimates); its square joins the drift (the estimate's own errors alone
        would let A and B drift unseen: the steps hardly probe them across the branch)."""
        m = lin.x.size
        cov = np.asarray(lin.covariance, dtype=np.float64)
        if cov.shape != (m * m + m, m * m + m) or not np.all(np.isfinite(cov)) \
                or not np.all(np.isfinite(lin.base_stderr)):
            return None
        theta = np.column_stack([lin.base_mean, lin.A, lin.B])
        covariance = np.zeros((m, m + 2, m + 2))
        for i in range(m):
            rows = [*range(i * m, i * m + m), m * m + i]
            covariance[i, 0, 0] = lin.base_stderr[i] ** 2
            covariance[i, 1:, 1:] = cov[np.ix_(rows, rows)]
        drift = covariance[:, 1:, 1:].copy()
        if rate is not None:
            drift += np.einsum("ij,jk->ijk", np.asarray(rate) ** 2, np.eye(m + 1))
        return cls(np.array(lin.x, dtype=np.float64), float(lin.p), float(lin.horizon), theta,
                   covariance, lin, drift, floor)

    def drifted(self, distance: float) -> LoopFit:
        """The fit carried ``distance`` scaled units along the branch: (A, B) drift there by
        their starting estimate's errors per unit (a random walk, its variance growing with
        the square of the distance, each arc's on its own)."""
        covariance = self.covariance.copy()
        covariance[:, 1:, 1:] += distance ** 2 * self.drift
        return attrs.evolve(self, covariance=covariance)

    def carried(self, step: CoarseStep, distance: float) -> LoopFit | None:
        """The fit carried ``distance`` scaled units to ``step`` (:meth:`drifted`), its drift
        rate grown, where the step lies beyond what that drift and the noise explain, to the
        least that explains it (the innovation's 1 - :data:`ALPHA` quantile): the model learns
        how fast A and B change along the branch. None where that takes more than
        :data:`MAX_DRIFT_GROWTH` times the rate (the model is no longer good enough), or the
        horizon changed."""
        if step.horizon != self.horizon:
            return None
        limit = innovation_limit(self.x.size)
        fit = self.drifted(distance)
        if fit.surprise(step) <= limit:
            return fit
        if distance == 0.0 or self.scaled_drift(MAX_DRIFT_GROWTH).drifted(
                distance).surprise(step) > limit:
            return None
        low, high = 1.0, MAX_DRIFT_GROWTH
        for _ in range(50):  # bisection in log scale: the surprise falls as the drift grows
            middle = math.sqrt(low * high)
            low, high = (low, middle) if self.scaled_drift(middle).drifted(
                distance).surprise(step) <= limit else (middle, high)
        return self.scaled_drift(high).drifted(distance)

    def scaled_drift(self, factor: float) -> LoopFit:
        """The fit with its drift rate (variance per squared unit) times ``factor``."""
        return attrs.evolve(self, drift=self.drift * factor)

    def _regressor(self, x: Vector, p: float) -> Vector:
        return np.concatenate([[1.0], np.asarray(x, dtype=np.float64) - self.x, [p - self.p]])

    def _noise(self, mean: Vector, stderr: Vector) -> Vector:
        return np.maximum(stderr, self.floor * (1.0 + np.abs(mean))) ** 2

    def surprise(self, step: Measured) -> float:
        """The normalized innovation of ``step`` (chi-square, m degrees of freedom, where
        the model is right): its mean's squared distances from the prediction over their
        variances, the fit's and the step's."""
        h = self._regressor(step.x, step.p)
        predicted = self.theta @ h
        variance = np.einsum("j,ijk,k->i", h, self.covariance, h) + \
            self._noise(step.mean, step.stderr)
        return float(np.sum((step.mean - predicted) ** 2 / variance))

    def updated(self, step: Measured) -> LoopFit:
        """The fit after the measurement ``step`` (Kalman update, Joseph form: the
        covariance stays symmetric and positive)."""
        h = self._regressor(step.x, step.p)
        noise = self._noise(step.mean, step.stderr)
        theta, covariance = self.theta.copy(), self.covariance.copy()
        for i in range(theta.shape[0]):
            P = covariance[i]
            gain = P @ h / (h @ P @ h + noise[i])
            theta[i] += gain * (step.mean[i] - theta[i] @ h)
            keep = np.eye(h.size) - np.outer(gain, h)
            covariance[i] = keep @ P @ keep.T + noise[i] * np.outer(gain, gain)
        return attrs.evolve(self, theta=theta, covariance=covariance)

    def recentred(self, x: Vector, p: float) -> LoopFit:
        """The same model about (x, p): c becomes the prediction there."""
        h = self._regressor(x, p)
        move = np.eye(h.size)
        move[0] = h
        covariance = np.einsum("jk,ikl,ml->ijm", move, self.covariance, move)
        return attrs.evolve(self, x=np.array(x, dtype=np.float64), p=float(p),
                            theta=self.theta @ move.T, covariance=covariance)

    def linearization(self) -> Linearization:
        """The fit as a linearization about its reference: A, B and their covariance (rows
        independent), the prediction there as the base; no coarse step spent on it."""
        m = self.x.size
        cov = np.zeros((m * m + m, m * m + m))
        for i in range(m):
            rows = [*range(i * m, i * m + m), m * m + i]
            cov[np.ix_(rows, rows)] = self.covariance[i, 1:, 1:]
        stderr = np.sqrt(np.clip(np.diag(cov), 0, None))
        return attrs.evolve(
            self.source, x=self.x, p=self.p, base_mean=self.theta[:, 0],
            base_stderr=np.sqrt(np.clip(self.covariance[:, 0, 0], 0, None)),
            A=self.theta[:, 1:m + 1], A_stderr=stderr[:m * m].reshape(m, m),
            B=self.theta[:, m + 1], B_stderr=stderr[m * m:], covariance=cov, coarse_steps=0)


def change_rate(first: Linearization, second: Linearization, distance: float
                ) -> NDArray[np.float64] | None:
    """(m, m + 1): each row's (A_i, B_i) change from ``first`` to ``second`` per scaled unit
    of the ``distance`` between them; None for estimates at one place."""
    if distance <= 0.0:
        return None
    return np.abs(np.column_stack([second.A - first.A, second.B - first.B])) / distance


def absorb(fit: LoopFit, steps: list[Measured]) -> tuple[LoopFit, bool]:
    """``fit`` updated by ``steps`` in order, and whether their sequential innovations,
    together, were within what noise explains (chi-square, m per step)."""
    total = 0.0
    for step in steps:
        total += fit.surprise(step)
        fit = fit.updated(step)
    degrees = fit.x.size * len(steps)
    return fit, not steps or total <= innovation_limit(degrees)
