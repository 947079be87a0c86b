"""Hopf points: a complex pair of coarse multipliers crossing the unit circle between two
branch points (the ``hopf`` detector).

The test function is |mu| - 1 of the leading complex pair (the complex multiplier of largest
modulus). Where it changes sign between neighbouring points, beyond the noise, the crossing
is located by regula falsi along the branch: the point at the interpolated fraction of the
bracket is solved for (a continuation step from the bracket's left end), the bracket keeps
the part the sign change is in (with the Illinois rule: an end kept twice in a row counts
half in the next interpolation), until the location stops moving. The reported frequency is
arg(mu) / T of the pair at the crossing: the angular frequency of the oscillation that is
born there, up to the aliasing of a coarse map (only |omega| T < pi is seen as such).

Standard errors come from the noise, as for folds: the interpolation is redone for draws of
the bracket's multipliers (propagated from A's standard errors through the eigenvectors) and
of the points themselves, and the last refinement's change joins them.
"""

from __future__ import annotations

import math

import attrs
import numpy as np
from numpy.typing import NDArray

from coarseframe.arc import stacked
from coarseframe.detect import DetectionContext
from coarseframe.jacobian import eigen_sensitivities
from coarseframe.params import bounded, switch
from coarseframe.results import BranchPoint, SpecialPoint

KIND = "hopf"
Z_SIDE = 3.0
"""Standard errors |mu| - 1 must be from 0 at a point for its side of the circle to count."""

Vector = NDArray[np.float64]


def leading_pair(point: BranchPoint) -> complex | None:
    """The complex multiplier (positive imaginary part) of largest modulus, or None."""
    mu = point.multipliers
    complex_ = mu[mu.imag > 1e-12 * np.maximum(1.0, np.abs(mu))]
    return None if complex_.size == 0 else complex(complex_[np.argmax(np.abs(complex_))])


def _modulus_stderr(point: BranchPoint, mu: complex) -> float:
    """Standard error of |mu| from A's entrywise standard errors (first order:
    d mu = l^H dA r / l^H r for the left and right eigenvectors l, r)."""
    if not (point.A.size and np.any(point.A_stderr > 0)):
        return 0.0
    values, gradient = eigen_sensitivities(point.A)
    sensitivity = gradient[int(np.argmin(np.abs(values - mu)))]
    radial = (np.conj(mu) / abs(mu) * sensitivity).real
    return float(np.sqrt(np.sum((radial * point.A_stderr.ravel()) ** 2)))


def _side(point: BranchPoint) -> tuple[int, float]:
    """(sign of |mu| - 1 of the leading pair, 0 when missing or within the noise; |mu| - 1)."""
    mu = leading_pair(point)
    if mu is None:
        return 0, math.nan
    excess = abs(mu) - 1.0
    if abs(excess) <= Z_SIDE * _modulus_stderr(point, mu):
        return 0, excess
    return int(np.sign(excess)), excess


def _outside(point: BranchPoint) -> int:
    """How many multipliers lie outside the unit circle."""
    return int(np.sum(np.abs(point.multipliers) > 1))


def crosses_circle(first: BranchPoint, second: BranchPoint, counted: bool = True) -> bool:
    """Whether a complex pair crossed the unit circle between two points, beyond the noise.

    With ``counted``, the number of multipliers outside the circle must change too: where a
    complex pair outside it meets on the real axis (near a fold, say) the leading pair's
    |mu| - 1 jumps from + to the next pair's - although nothing crossed the circle."""
    a, b = _side(first)[0], _side(second)[0]
    if not (a != 0 and b != 0 and a != b):
        return False
    return not counted or _outside(first) != _outside(second)


def _fraction(first: BranchPoint, second: BranchPoint,
              weights: tuple[float, float] = (1.0, 1.0)) -> float:
    """Where along the bracket |mu| - 1 vanishes, by linear interpolation (of the ends' values
    times ``weights``: the Illinois rule's halvings)."""
    a, b = _side(first)[1] * weights[0], _side(second)[1] * weights[1]
    return float(np.clip(a / (a - b), 0.0, 1.0))


def _located(first: BranchPoint, second: BranchPoint) -> tuple[Vector, complex]:
    """The interpolated crossing (x, p) and the pair's multiplier there."""
    t = _fraction(first, second)
    z = (1 - t) * stacked(first) + t * stacked(second)
    mu = (1 - t) * leading_pair(first) + t * leading_pair(second)
    return z, mu


def _noise(first: BranchPoint, second: BranchPoint, rng: np.random.Generator,
           draws: int) -> tuple[Vector, float]:
    """Spread of the interpolated (x, p) and of |arg mu| over draws of the bracket's ends."""
    spreads = [_modulus_stderr(pt, leading_pair(pt)) for pt in (first, second)]
    if not any(spreads) and not any(np.any(pt.z_covariance) for pt in (first, second)):
        return np.zeros(len(first.x) + 1), 0.0
    a, b = _side(first)[1], _side(second)[1]
    z0, z1 = stacked(first), stacked(second)
    angle = [abs(np.angle(leading_pair(pt))) for pt in (first, second)]
    located, angles = [], []
    for _ in range(draws):
        da, db = a + spreads[0] * rng.standard_normal(), b + spreads[1] * rng.standard_normal()
        if da * db >= 0:
            continue
        t = da / (da - db)
        ends = [rng.multivariate_normal(z, pt.z_covariance, method="eigh")
                for z, pt in ((z0, first), (z1, second))]
        located.append((1 - t) * ends[0] + t * ends[1])
        angles.append((1 - t) * angle[0] + t * angle[1])
    if len(located) < 2:
        return np.full(len(z0), math.nan), math.nan
    return np.std(located, axis=0, ddof=1), float(np.std(angles, ddof=1))


@attrs.frozen
class HopfDetector:
    """Complex pairs of multipliers crossing the unit circle: located by regula falsi on
    |mu| - 1 with extra points (``refinements`` for noisy models, at most
    ``exact_refinements`` for exact ones), reported with their frequency arg(mu)/T."""

    refinements: int = bounded(3, 0, 50, integer=True,
                               doc="extra points solved near each Hopf point to locate it")
    exact_refinements: int = bounded(12, 0, 50, integer=True,
                                     doc="deterministic models: most extra points per Hopf point")
    draws: int = bounded(400, 2, 100_000, integer=True,
                         doc="noise draws behind a Hopf point's standard error")
    precision: float = bounded(1e-6, 0.0, 1.0, doc=(
        "deterministic models: refinement stops once the location moves by less than this "
        "(relative; never below the continuation's tolerance): multipliers on a slow "
        "subspace, Ritz values to a residual of 1e-5, do not locate it better"))
    counted: bool = switch(True, doc=(
        "a crossing also changes the number of multipliers outside the unit circle "
        "(false: the leading pair's |mu| - 1 changing sign is enough, which a complex pair "
        "that turns into two real multipliers outside the circle mimics)"))
    illinois: bool = switch(True, doc=(
        "an end of the bracket kept twice in a row has its |mu| - 1 halved in the next "
        "interpolation (the Illinois rule: the bracket closes from both sides, "
        "superlinearly; false: plain regula falsi, which may creep towards a fixed end)"))

    def detect(self, context: DetectionContext) -> list[SpecialPoint]:
        points = context.points
        if len(points) < 2 or not crosses_circle(points[-2], points[-1], self.counted):
            return []
        left, right = points[-2], points[-1]
        noisy = any(np.any(pt.A_stderr > 0) or pt.p_stderr > 0 for pt in (left, right))
        budget = self.refinements if noisy else self.exact_refinements
        change = math.inf
        z, _ = _located(left, right)
        weights = [1.0, 1.0]
        kept = None  # the end kept by the last refinement (0 left, 1 right)
        for _ in range(budget):
            inner = context.solve_between(left, right, _fraction(left, right, tuple(weights)))
            if inner is None or leading_pair(inner) is None:
                break
            if crosses_circle(left, inner, self.counted):
                right, keeping = inner, 0
            elif crosses_circle(inner, right, self.counted):
                left, keeping = inner, 1
            else:
                break
            weights[1 - keeping] = 1.0
            if self.illinois and keeping == kept:
                weights[keeping] *= 0.5
            kept = keeping
            moved, _ = _located(left, right)
            change = float(abs(moved[-1] - z[-1]))
            z = moved
            if change <= max(context.tolerance, self.precision) * (1.0 + abs(z[-1])):
                break
        z, mu = _located(left, right)
        spread, angle_spread = _noise(left, right, np.random.default_rng(0), self.draws)
        horizon = context.phi.horizon
        # unrefined, a linear interpolation is known only to within the bracket
        interpolation = abs(right.p - left.p) / 2 if change == math.inf else change
        return [SpecialPoint(kind=KIND, x=z[:-1], x_stderr=spread[:-1], p=z[-1],
                             p_stderr=math.hypot(spread[-1], interpolation),
                             after=len(points) - 2, detector=KIND,
                             frequency=abs(np.angle(mu)) / horizon,
                             frequency_stderr=angle_spread / horizon)]
