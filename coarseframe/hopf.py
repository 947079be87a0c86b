"""Hopf points: a complex pair of coarse multipliers crossing the unit circle between two
branch points (the ``hopf`` detector).

The test function is |mu| - 1 of the leading complex pair (the complex multiplier of largest
modulus). A pair that collided on the real axis between the two points (an unstable focus
turning into a node, say, when one step took the branch over a Hopf point and a fold at
once) is continued by the two real multipliers nearest the other end's pair, with
sqrt(mu_1 mu_2) - 1 as the test function and angle 0: it is |mu| - 1 of a complex pair, and
continuous through the collision. Where the test function changes sign between neighbouring
points, beyond the noise (a point within the noise of |mu| = 1 is bridged: the next one is
compared with the last point before it whose side was decided), and the number of
multipliers outside the circle changes too (``counted``), the crossing is located by regula
falsi along the branch: the point at the interpolated fraction of the bracket is solved for
(a continuation step from the bracket's left end), the bracket keeps the part the sign change
is in (with the Illinois rule: an end kept twice in a row counts half in the next
interpolation), until the location stops moving. A zero between two real pairs is a
neutral saddle (mu_1 mu_2 = 1), not a Hopf point, and is not reported. The reported
frequency is arg(mu) / T of the pair at the crossing: the angular frequency of the
oscillation that is born there, up to the aliasing of a coarse map (only |omega| T < pi is
seen as such).

Standard errors come from the noise, as for folds: the interpolation is redone for draws of
the bracket's multipliers (propagated from A's standard errors through the eigenvectors) and
of the points themselves, and the last refinement's change joins them.

A noisy model's branch point carries the linearization made at its predictor, which the
corrector may have left by more than the noise of the pair there; a crossing seen by those is
judged and located again by the points' linearizations at themselves (``relinearize``). And a
point's position error (its (x, p) covariance: it lies off the true branch) moves the pair
measured there: on the noisy Bogdanov-Takens normal form |mu| = 1 pins x at the crossing, but
its angle follows y there, and the bracket's y errors moved the frequency 3x further than the
pairs' own noise (``benchmarks/hopf_frequency_z.md``). The slope of the angle along the
bracket does not say how, so the gradients of |mu| - 1 and of the angle with respect to
(x, p) are taken by linearizations either side of the crossing along the principal directions
of the bracket's position errors and along the branch tangent (``position_noise``; 2 (m + 2)
linearizations per Hopf point). A draw of the ends then moves the pair at the crossing by
them, and the crossing moves along the branch (not along the chord, which between two points
closer than their noise points anywhere) until |mu| = 1 again; the refinement's last change
is then not added to p's error (it is that noise once more). Where no refinement closed in,
half the bracket's change of angle joins the frequency's error, as half the bracket joins
p's (``angle_interpolation``). The central difference's truncation bias in A (O(h^2), with h
set by the noise) is in no standard error here, as in none of A's.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable

import attrs
import numpy as np
from numpy.typing import NDArray

from coarseframe.arc import stacked
from coarseframe.detect import (
    DetectionContext,
    complex_outside,
    crossings,
    hidden_pair,
    narrowed,
    outside,
    real,
    real_outside,
    separated,
)
from coarseframe.errors import InputError
from coarseframe.jacobian import eigen_sensitivities
from coarseframe.params import bounded, switch
from coarseframe.results import BranchPoint, SpecialPoint

KIND = "hopf"
Z_SIDE = 3.0
"""Standard errors |mu| - 1 must be from 0 at a point for its side of the circle to count."""

Vector = NDArray[np.float64]


def _noisy(points: tuple[BranchPoint, ...]) -> bool:
    """Whether any of the points carries noise in its p or its linearization."""
    return any(np.any(pt.A_stderr > 0) or pt.p_stderr > 0 for pt in points)


def _complex(mu: NDArray[np.complex128]) -> NDArray[np.bool_]:
    """Which of the multipliers ``mu`` are complex with a positive imaginary part."""
    return ~real(mu) & (mu.imag > 0)


def leading_pair(point: BranchPoint) -> complex | None:
    """The complex multiplier (positive imaginary part) of largest modulus, or None."""
    mu = point.multipliers
    complex_ = mu[_complex(mu)]
    return None if complex_.size == 0 else complex(complex_[np.argmax(np.abs(complex_))])


@attrs.frozen
class Pair:
    """A point's pair of multipliers: complex (``mu`` with positive imaginary part), or the
    real pair mu_1, mu_2 a complex one collided into (``mu`` = sqrt(mu_1 mu_2), angle 0);
    ``stderr`` is the standard error of ``|mu|``."""

    mu: complex
    stderr: float
    complex: bool
    angle_stderr: float = 0.0
    """Standard error of |arg mu| (0 for a real pair, whose angle is 0 by definition)."""

    @property
    def excess(self) -> float:
        """|mu| - 1, the test function."""
        return abs(self.mu) - 1.0

    @property
    def angle(self) -> float:
        return abs(float(np.angle(self.mu)))


def _sensitivities(point: BranchPoint, mu: NDArray[np.complex128]) -> NDArray[np.complex128]:
    """d mu / d vec(A) for the multipliers ``mu`` of the point's A (rows)."""
    values, gradient = eigen_sensitivities(point.A)
    return np.array([gradient[int(np.argmin(np.abs(values - m)))] for m in mu])


def _pair(point: BranchPoint, reference: complex | None) -> Pair | None:
    """The point's leading complex pair; without one, the two real multipliers nearest
    ``reference`` (the other end's complex pair), when their product is positive."""
    mu = leading_pair(point)
    return _real_pair(point, reference) if mu is None else _complex_pair(point, mu)


def _complex_pair(point: BranchPoint, mu: complex) -> Pair:
    """The point's complex pair ``mu`` (positive imaginary part), with its noise."""
    stderr = angle_stderr = 0.0
    if point.A.size and np.any(point.A_stderr > 0):
        # first order: d|mu| = Re(conj(mu) d mu) / |mu|, d arg mu = Im(...) / |mu|^2
        turned = np.conj(mu) * _sensitivities(point, np.array([mu]))[0]
        stderr, angle_stderr = (float(np.sqrt(np.sum((g * point.A_stderr.ravel()) ** 2)))
                                for g in (turned.real / abs(mu), turned.imag / abs(mu) ** 2))
    return Pair(mu, stderr, True, angle_stderr)


def _real_pair(point: BranchPoint, reference: complex | None) -> Pair | None:
    """The two real multipliers nearest ``reference``, when their product is positive."""
    real = point.multipliers.real
    if reference is None or real.size < 2:
        return None
    a, b = real[np.argsort(np.abs(real - reference))[:2]]
    return _collided(point, float(a), float(b))


def _collided(point: BranchPoint, a: float, b: float) -> Pair | None:
    """The real pair a, b as a pair of modulus sqrt(ab) (None for ab <= 0), with its noise."""
    if a * b <= 0:
        return None
    modulus = math.sqrt(a * b)
    stderr = 0.0
    if point.A.size and np.any(point.A_stderr > 0):  # d sqrt(ab) = (b da + a db) / (2 sqrt(ab))
        da, db = _sensitivities(point, np.array([a, b], dtype=np.complex128)).real
        gradient = (b * da + a * db) / (2 * modulus)
        stderr = float(np.sqrt(np.sum((gradient * point.A_stderr.ravel()) ** 2)))
    return Pair(complex(modulus), stderr, False)


def _continuation(point: BranchPoint, reference: complex, real_pairs: bool) -> Pair | None:
    """The point's pair that continues another point's complex pair ``reference``: the
    complex pair nearest to it or, where a real multiplier a is nearer (and with
    ``real_pairs``), the real pair a, b it collided into, b the real multiplier that best
    keeps the pair's sum 2 Re(mu) and product |mu|^2 (the coefficients of its factor of the
    characteristic polynomial, continuous through the collision)."""
    mu = point.multipliers
    index = int(np.argmin(np.abs(mu.real + 1j * np.abs(mu.imag) - reference)))
    nearest = mu[index]
    reals = real(mu)
    if not reals[index]:
        return _complex_pair(point, complex(nearest.real, abs(nearest.imag)))
    if not real_pairs:
        return _pair(point, None)
    reals[index] = False
    if not np.any(reals):
        return None
    a, others = float(nearest.real), mu[reals].real
    b = others[np.argmin(np.abs(a + others - 2 * reference.real)
                         + np.abs(a * others - abs(reference) ** 2))]
    return _collided(point, a, float(b))


def _pairs(first: BranchPoint, second: BranchPoint, *, real_pairs: bool = True,
           continued: bool = False) -> tuple[Pair | None, Pair | None]:
    """The two points' pairs: a real pair only opposite a complex one (and with
    ``real_pairs``), continued from it; with ``continued``, the second point's pair is the
    one continuing the first's leading pair (:func:`_continuation`), not its own leading
    one, where the first has a complex pair."""
    mu = [leading_pair(first), leading_pair(second)]
    if continued and mu[0] is not None:
        return _pair(first, None), _continuation(second, mu[0], real_pairs)
    if not real_pairs or None not in mu:
        return _pair(first, None), _pair(second, None)
    return _pair(first, mu[1]), _pair(second, mu[0])


def _nearest_circle(point: BranchPoint, side: int = 0) -> complex | None:
    """The point's complex multiplier (positive imaginary part) nearest the unit circle,
    outside it (``side`` 1), inside (-1) or either (0); None where there is none."""
    mu = point.multipliers
    chosen = _complex(mu) & ((side == 0) | ((np.abs(mu) > 1) == (side > 0)))
    if not np.any(chosen):
        return None
    candidates = mu[chosen]
    return complex(candidates[np.argmin(np.abs(np.abs(candidates) - 1))])


def _crossing_pairs(first: BranchPoint, second: BranchPoint) -> tuple[Pair | None, Pair | None]:
    """The pairs of a bracket that one complex pair crossed the circle in: at the end it
    left from, the pair nearest the circle on that side; at the other, the one nearest it
    on the side it went to (the leading pair, which another pair may be, need not cross)."""
    leaving = 1 if complex_outside(second) > complex_outside(first) else -1
    mu = _nearest_circle(first, -leaving), _nearest_circle(second, leaving)
    return tuple(None if m is None else _complex_pair(pt, m)  # type: ignore[return-value]
                 for pt, m in zip((first, second), mu, strict=True))


def _changes_complex_outside(first: BranchPoint, second: BranchPoint) -> bool:
    return complex_outside(first) != complex_outside(second)


def _side(pair: Pair | None) -> int:
    """Sign of |mu| - 1, 0 when missing or within the noise."""
    if pair is None or abs(pair.excess) <= Z_SIDE * pair.stderr:
        return 0
    return int(np.sign(pair.excess))


def crosses_circle(first: BranchPoint, second: BranchPoint, counted: bool = True, *,
                   real_pairs: bool = True, continued: bool = False) -> bool:
    """Whether a complex pair crossed the unit circle between two points, beyond the noise.

    With ``counted``, the number of multipliers outside the circle must change too: where a
    complex pair outside it meets on the real axis (near a fold, say) the leading pair's
    |mu| - 1 jumps from + to the next pair's - although nothing crossed the circle."""
    a, b = (_side(pair) for pair in _pairs(first, second, real_pairs=real_pairs,
                                           continued=continued))
    if not (a != 0 and b != 0 and a != b):
        return False
    return not counted or outside(first) != outside(second)


def _fraction(pairs: tuple[Pair, Pair], weights: tuple[float, float] = (1.0, 1.0)) -> float:
    """Where along the bracket |mu| - 1 vanishes, by linear interpolation (of the ends' values
    times ``weights``: the Illinois variant of regula falsi halves the weight of an end kept
    twice, so that both ends close in)."""
    a, b = (pair.excess * w for pair, w in zip(pairs, weights, strict=True))
    return float(np.clip(a / (a - b), 0.0, 1.0))


def _located(first: BranchPoint, second: BranchPoint,
             pairs: tuple[Pair, Pair]) -> tuple[Vector, float]:
    """The interpolated crossing (x, p) and the pair's |arg mu| there."""
    t = _fraction(pairs)
    z = (1 - t) * stacked(first) + t * stacked(second)
    return z, abs(float(np.angle((1 - t) * pairs[0].mu + t * pairs[1].mu)))


@attrs.frozen
class Sensitivity:
    """How the leading pair at a located crossing changes with (x, p): gradients of
    |mu| - 1 and of |arg mu| within the span of the bracket's position errors, and their
    derivatives along the branch's unit ``tangent`` (physical units)."""

    excess: Vector
    angle: Vector
    tangent: Vector
    excess_along: float
    angle_along: float


def _noise(first: BranchPoint, second: BranchPoint, pairs: tuple[Pair, Pair],
           rng: np.random.Generator, draws: int, angle_noise: bool = True,
           sensitivity: Sensitivity | None = None) -> tuple[Vector, float]:
    """Spread of the interpolated (x, p) and of |arg mu| over draws of the bracket's ends
    (with ``angle_noise``, of their angles too, not only of where between them).

    With ``sensitivity`` the ends' position errors move their pairs too, and the crossing
    moves along the branch, not along the chord (which between two points closer than their
    noise points anywhere): a draw moves the ends by d0, d1 and the ends' |mu| - 1 by their
    noise n0, n1; at the located fraction t, d = (1 - t) d0 + t d1 and n likewise, the pair
    there changes by grad(|mu| - 1) . d + n, which the crossing makes up for by moving
    -(grad(|mu| - 1) . d + n) / (d(|mu| - 1)/ds) along the tangent; the angle follows both
    moves, plus its own noise (first order, no draw discarded)."""
    spreads = [pair.stderr for pair in pairs]
    if not any(spreads) and not any(np.any(pt.z_covariance) for pt in (first, second)):
        return np.zeros(len(first.x) + 1), 0.0
    a, b = (pair.excess for pair in pairs)
    z0, z1 = stacked(first), stacked(second)
    angle = [pair.angle for pair in pairs]
    located, angles = [], []
    if sensitivity is not None:
        t = _fraction(pairs)
        z = (1 - t) * z0 + t * z1
        at = (1 - t) * angle[0] + t * angle[1]
        for _ in range(draws):
            moved = (1 - t) * (rng.multivariate_normal(z0, first.z_covariance, method="eigh")
                               - z0) \
                + t * (rng.multivariate_normal(z1, second.z_covariance, method="eigh") - z1)
            noise = (1 - t) * spreads[0] * rng.standard_normal() \
                + t * spreads[1] * rng.standard_normal()
            along = -(float(sensitivity.excess @ moved) + noise) / sensitivity.excess_along
            located.append(z + moved + along * sensitivity.tangent)
            turned = ((1 - t) * pairs[0].angle_stderr * rng.standard_normal()
                      + t * pairs[1].angle_stderr * rng.standard_normal()) if angle_noise else 0.0
            angles.append(at + turned + float(sensitivity.angle @ moved)
                          + along * sensitivity.angle_along)
        return np.std(located, axis=0, ddof=1), float(np.std(angles, ddof=1))
    for _ in range(draws):
        da, db = a + spreads[0] * rng.standard_normal(), b + spreads[1] * rng.standard_normal()
        if da * db >= 0:
            continue
        t = da / (da - db)
        ends = [rng.multivariate_normal(z, pt.z_covariance, method="eigh")
                for z, pt in ((z0, first), (z1, second))]
        located.append((1 - t) * ends[0] + t * ends[1])
        ends_angle = ([value + pair.angle_stderr * rng.standard_normal()
                       for value, pair in zip(angle, pairs, strict=True)]
                      if angle_noise else angle)
        angles.append((1 - t) * ends_angle[0] + t * ends_angle[1])
    if len(located) < 2:
        return np.full(len(z0), math.nan), math.nan
    return np.std(located, axis=0, ddof=1), float(np.std(angles, ddof=1))


PROBE_SIGMAS = 2.0
"""How far (in standard deviations of the bracket's position errors, along each principal
direction; along the branch, of the largest) the linearizations behind :func:`_sensitivity`
are made either side of the crossing: far enough that their own noise, over the difference,
counts for little against the slope, near enough that the pair is linear in between."""


def _tangent(point: BranchPoint) -> Vector | None:
    """The unit null vector of [A - I, B] (physical units), or None without A and B."""
    m = point.A.shape[0] if point.A.size else 0
    if not m or point.B.size != m or not np.all(np.isfinite(point.B)):
        return None
    _, _, rows = np.linalg.svd(np.hstack([point.A - np.eye(m), point.B[:, None]]))
    return rows[-1]


def _sensitivity(context: DetectionContext, first: BranchPoint, second: BranchPoint,
                 z: Vector) -> Sensitivity | None:
    """How the leading pair at the located crossing ``z`` changes with (x, p): central
    differences of linearizations made PROBE_SIGMAS standard deviations either side of ``z``
    along each principal direction of the ends' mean covariance of (x, p), and along the
    branch tangent (of ``first``'s A and B, turned along the chord). The slope along the
    bracket alone does not do: a position error across the branch moves the pair too (on the
    Bogdanov-Takens normal form, |mu| = 1 pins x, and the angle there follows y). None where
    no linearization can be made (no linearizer, the simulator failed, a probe left the
    model's bounds or found no complex pair) or the pair does not change along the branch."""
    covariance = (first.z_covariance + second.z_covariance) / 2
    tangent = _tangent(first)
    if tangent is None or not np.all(np.isfinite(covariance)) or not np.any(covariance):
        return None
    chord = stacked(second) - stacked(first)
    tangent = tangent if tangent @ chord >= 0 else -tangent
    values, vectors = np.linalg.eigh(covariance)

    def slopes(direction: Vector, step: float) -> tuple[float, float] | None:
        probes = []
        for sign in (1.0, -1.0):
            at = z + sign * step * direction
            probe = attrs.evolve(first, x=at[:-1], p=float(at[-1]))
            try:
                linearized = context.relinearized(probe)
            except InputError:  # outside the model's bounds
                return None
            pair = None if linearized is probe else _pair(linearized, None)
            if pair is None:
                return None
            probes.append(pair)
        return ((probes[0].excess - probes[1].excess) / (2 * step),
                (probes[0].angle - probes[1].angle) / (2 * step))

    gradients = np.zeros((2, len(z)))
    for value, direction in zip(values, vectors.T, strict=True):
        if value <= 1e-12 * values[-1]:
            continue
        found = slopes(direction, PROBE_SIGMAS * math.sqrt(value))
        if found is None:
            return None
        gradients += np.outer(found, direction)
    along = slopes(tangent, PROBE_SIGMAS * math.sqrt(values[-1]))
    if along is None or along[0] == 0 or not math.isfinite(along[0]):
        return None
    return Sensitivity(gradients[0], gradients[1], tangent, *along)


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
    real_pairs: bool = switch(True, doc="continue a complex pair at one end of a bracket by "
                                        "the real pair it collided into at the other")
    precision: float = bounded(1e-6, 0.0, 1.0, doc=(
        "deterministic models: refinement stops once the location moves by less than this "
        "(relative; never below the continuation's tolerance): multipliers on a slow "
        "subspace, Ritz values to a residual of 1e-5, do not locate it better"))
    counted: bool = switch(True, doc=(
        "a crossing also changes the number of multipliers outside the unit circle "
        "(false: the leading pair's |mu| - 1 changing sign is enough, which a complex pair "
        "that turns into two real multipliers outside the circle mimics)"))
    continued: bool = switch(True, doc=(
        "a bracket's far end is judged by the pair that continues the near end's leading "
        "one (its complex pair nearest to it or, where a real multiplier is nearer, the "
        "real pair it collided into), not by its own leading pair: where a pair outside the "
        "circle meets on the real axis at a fold, the far end's leading pair is another, "
        "inside, and no pair crossed (false: the far end's leading pair, as before log "
        "format 9)"))
    illinois: bool = switch(True, doc=(
        "an end of the bracket kept twice in a row has its |mu| - 1 halved in the next "
        "interpolation (the Illinois rule: the bracket closes from both sides, "
        "superlinearly; false: plain regula falsi, which may creep towards a fixed end)"))
    angle_noise: bool = switch(True, doc="a frequency's standard error includes the noise of "
                                         "the bracket's angles, not only of where between them")
    bridge: bool = switch(True, doc="compare a point with the last one whose side of the "
                                    "circle the noise decides, over points within the noise of "
                                    "|mu| = 1 (a crossing that lands on one is not missed)")
    solve_crossing: bool = switch(True, doc=(
        "deterministic models: one more point is solved at the located crossing; its pair's "
        "angle is the frequency (an interpolation across the bracket is off where the angle "
        "curves along it: 5.6e-7 on the CO model, solved 6.8e-8), and a crossing where that "
        "pair is real is a neutral saddle, not reported (near a Bogdanov-Takens point the "
        "pair collides inside the bracket)"))
    relinearize: bool = switch(True, doc=(
        "noisy models: a crossing is judged again, and located, with the bracket's branch "
        "points (and the one before it) linearized at themselves: a noisy point carries "
        "the linearization made at its predictor, whose pair may differ from the point's "
        "by many times its noise, so the crossing may lie a point earlier, or nowhere "
        "(false: judged and located with those)"))
    position_noise: bool = switch(True, doc=(
        "noisy models: the standard errors include how the bracket's position errors move "
        "its pairs, by linearizations either side of the crossing along the principal "
        "directions of those errors and along the branch (2 (m + 2) of them), the crossing "
        "moving along the branch as they move |mu| - 1, and a refined location's last "
        "change (noise already counted) is not added; false: the pairs' own noise and "
        "where between the ends only, which left a frequency's error 3x too small)"))

    angle_interpolation: bool = switch(True, doc=(
        "noisy models: where no refinement closed in on a crossing, its frequency's standard "
        "error includes half the bracket's change of angle, as its location's does half "
        "the bracket (false: the noise alone, which a linear interpolation across a wide "
        "bracket overshoots; a refined bracket's last change is mostly noise already "
        "counted, and is not added)"))

    separate: bool = switch(True, doc=(
        "deterministic models: a step across which more than one complex pair crossed the "
        "circle (the complex multipliers outside it changed by 4 or more, beyond what "
        "collisions off it explain) is halved by extra points until each piece holds one "
        "crossing, and each is located by the pair that crossed in it; so is a step where "
        "one pair crossed but not the leading one (false: the leading pair's crossings "
        "only, as before log format 15: a Brusselator PDE's three Hopf points in one step "
        "gave one, at b = 2.47 +- 0.54 for 2.0, and a Brusselator chain's second, crossed "
        "with the first pair outside, went unreported)"))
    single_events: bool = switch(True, doc=(
        "deterministic models, with separate: a separated step is halved until each piece "
        "holds one event of any kind (a real multiplier or a complex pair crossing the "
        "circle, or two real ones outside it meeting as a pair), and the pieces are kept by "
        "the pairs that crossed in them; so is a step whose real multipliers outside changed "
        "by 2 or more while its complex ones did not (a pair born, crossed and parted in "
        "it); the detectors share those extra points (false: halved by the complex count "
        "alone, and only where it changed by 4 or more, as before log format 16: x' = J(p) x "
        "- |x|^2 x, a node either side of a Hopf point taken in one step, reported no Hopf "
        "point)"))

    def _bracket(self, points: tuple[BranchPoint, ...]) -> int | None:
        """Index of the point a crossing ends the branch at, from the newest point back:
        the one before it, or with ``bridge`` the last one decided; None without a crossing."""
        newest = points[-1]
        for index in range(len(points) - 2, -1, -1):
            sides = [_side(pair) for pair in _pairs(points[index], newest,
                                                      real_pairs=self.real_pairs,
                                                      continued=self.continued)]
            if sides[1] == 0:
                return None
            if sides[0] != 0:
                crossed = sides[0] != sides[1] and (
                    not self.counted or outside(points[index]) != outside(newest))
                return index if crossed else None
            if not self.bridge:
                return None
        return None

    def _own_bracket(self, context: DetectionContext, start: int
                     ) -> tuple[int, BranchPoint, BranchPoint] | None:
        """The crossing :meth:`_bracket` found at ``start``, judged again by the points
        linearized at themselves (``relinearize``): from the newest point back to the one
        before ``start``, the last point decided on the other side of the circle and the
        first after it decided on the newest's side (a point's own side may differ from its
        predictor's: the crossing may lie one point earlier, or nowhere); None without one."""
        points = context.points
        nearest = context.relinearized(points[-1])
        for index in range(len(points) - 2, max(start - 1, 0) - 1, -1):
            candidate = context.relinearized(points[index])
            sides = [_side(pair) for pair in _pairs(candidate, nearest,
                                                      real_pairs=self.real_pairs,
                                                      continued=self.continued)]
            if sides[1] == 0:
                return None
            if sides[0] == 0:
                if not self.bridge:
                    return None
                continue
            if sides[0] == sides[1]:
                nearest = candidate
            elif not self.counted or outside(candidate) != outside(nearest):
                return index, candidate, nearest
            else:
                return None
        return None

    def detect(self, context: DetectionContext) -> list[SpecialPoint]:
        points = context.points
        crossed, hidden = 0, False  # pairs that crossed in the last step, by the counts
        if self.separate and len(points) >= 2 and not _noisy(points[-2:]):
            crossed = crossings(points[-2], points[-1], complex_outside, 2, real_outside)
            hidden = self.single_events and not crossed and hidden_pair(*points[-2:])
        if crossed >= 2 or hidden:
            pieces = separated(context, (points[-2], points[-1]), complex_outside, 2,
                               self.exact_refinements, rough=True,
                               partner=real_outside if self.single_events else None)
            return [found for left, right in pieces for found in self._by_counts(
                context, left, right)]
        start = self._bracket(points) if len(points) >= 2 else None
        if start is None:  # the leading pair did not cross; another one may have
            return self._by_counts(context, *points[-2:]) if crossed else []
        left, right = points[start], points[-1]
        noisy = _noisy((left, right))
        if noisy and self.relinearize:
            confirmed = self._own_bracket(context, start)
            if confirmed is None:
                return []
            start, left, right = confirmed
        return self._located_in(
            context, start, left, right, noisy,
            functools.partial(_pairs, real_pairs=self.real_pairs, continued=self.continued),
            functools.partial(crosses_circle, counted=self.counted, real_pairs=self.real_pairs,
                              continued=self.continued), leading_pair)

    def _by_counts(self, context: DetectionContext, left: BranchPoint,
                   right: BranchPoint) -> list[SpecialPoint]:
        """The Hopf point of the one pair that crossed in an exact bracket, located by that
        pair (:func:`_crossing_pairs`), the number outside the circle telling the halves."""
        return self._located_in(context, len(context.points) - 2, left, right, False,
                                _crossing_pairs, _changes_complex_outside, _nearest_circle)

    def _located_in(self, context: DetectionContext, start: int, left: BranchPoint,
                    right: BranchPoint, noisy: bool,
                    pairs_of: Callable[[BranchPoint, BranchPoint],
                                       tuple[Pair | None, Pair | None]],
                    crosses: Callable[[BranchPoint, BranchPoint], bool],
                    pair_at: Callable[[BranchPoint], complex | None]) -> list[SpecialPoint]:
        """The Hopf point in the bracket ``left``, ``right`` (after the point ``start``), by
        regula falsi on the ``pairs_of`` its ends, keeping the half that ``crosses`` says
        the crossing is in; ``pair_at`` a solved point's pair whose angle is the frequency.
        Nothing where the bracket's pairs are real (a neutral saddle) or missing."""
        budget = self.refinements if noisy else self.exact_refinements
        pairs = pairs_of(left, right)
        if pairs[0] is None or pairs[1] is None:
            return []
        change = math.inf
        z, _ = _located(left, right, pairs)
        weights, kept = [1.0, 1.0], -1
        for _ in range(budget):
            inner = context.solve_between(left, right, _fraction(pairs, tuple(weights)),
                                          rough=True)
            if inner is None:
                break
            step = narrowed((left, right), inner, crosses, weights, kept, self.illinois)
            if step is None:
                break
            (left, right), weights, kept = step
            moved_pairs = pairs_of(left, right)
            if moved_pairs[0] is None or moved_pairs[1] is None:
                break
            pairs = moved_pairs
            moved, _ = _located(left, right, pairs)
            change = float(abs(moved[-1] - z[-1]))
            z = moved
            if change <= max(context.tolerance, self.precision) * (1.0 + abs(z[-1])):
                break
        if not any(pair.complex for pair in pairs):
            return []  # mu_1 mu_2 = 1 of a real pair: a neutral saddle
        z, angle = _located(left, right, pairs)
        if self.solve_crossing and not noisy:
            at = context.solve_between(left, right, _fraction(pairs), rough=True)
            mu = None if at is None else pair_at(at)
            if at is not None and mu is None:
                return []
            angle = abs(float(np.angle(mu))) if mu is not None else angle
        sensitivity = (_sensitivity(context, left, right, z)
                       if noisy and self.position_noise and left.A.size else None)
        spread, angle_spread = _noise(left, right, pairs, np.random.default_rng(0), self.draws,
                                      self.angle_noise, sensitivity)
        horizon = context.phi.horizon
        # unrefined, a linear interpolation is known only to within the bracket; refined, its
        # last change is the noise again where the noise's moves are carried (position_noise)
        interpolation = (abs(right.p - left.p) / 2 if change == math.inf else
                         0.0 if sensitivity is not None else change)
        if noisy and self.angle_interpolation and change == math.inf:  # the angle's too
            angle_spread = math.hypot(angle_spread, abs(pairs[1].angle - pairs[0].angle) / 2)
        return [SpecialPoint(kind=KIND, x=z[:-1], x_stderr=spread[:-1], p=z[-1],
                             p_stderr=math.hypot(spread[-1], interpolation),
                             after=start, detector=KIND,
                             frequency=angle / horizon,
                             frequency_stderr=angle_spread / horizon)]
