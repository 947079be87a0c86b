"""Turning points: detected where dp/ds changes sign, located by Hermite interpolation, and
refined by solving for points between (the ``fold`` detector).

A real multiplier crossing 1 between two points (det(A - I) changes sign beyond the noise) is
a fold too, even when the step went over it so that p seems not to turn: the bracket is then
halved until p turns inside it. Where it never does, the crossing is reported as a
``multiplier-crossing`` (a branch point) rather than skipped. Where an exact step went over
several crossings, the number of real multipliers above 1 at its ends says so (a sign test
sees one, or none where two cancel), and it is first separated into pieces with one each
(``separate``); where the points next to a
noisy crossing cannot tell their side of 1, it is bracketed by the nearest points either
side that their noise decides (``across_undecided``). On a noisy branch, p turning at the
middle of three points beyond their noise, with neither test seeing it (a step over a
fold, or over a whole branch between two, between points whose tangents lie near a fold and
have dp/ds signs that noise decides), is a fold as well (``missed_turns``). The converse
noise, several changes of the tangents' dp/ds sign around one noisy fold, gives one fold
(``one_per_crossing``).

Each branch point carries its coarse linearization, whose null vector [A - I, B] t = 0 is the
branch tangent t. Between two successive points whose tangents' p components have opposite
signs, the branch is interpolated by the cubic Hermite curve through both points with those
tangents, and the fold is where its dp/ds vanishes. Where tangents are unknown, a quadratic
through the three points around the turn of p stands in.

The fold's standard error comes from the noise: the location is recomputed for draws of the
points (from their standard errors) and of their Jacobians and control matrices (from theirs),
with a fixed generator so that results are reproducible. Refinement solves for the branch
point on the hyperplane through the interpolated fold, keeps the half of the bracket where p
still turns and interpolates again; the interpolation's last change, less the noise it
carries, joins the noise in the reported standard error.
"""

from __future__ import annotations

import functools
import math
import statistics
from collections.abc import Callable, Sequence

import attrs
import numpy as np
from numpy.typing import NDArray

from coarseframe.arc import Arc, Scaling, point_tangent, stacked
from coarseframe.detect import (
    DetectionContext,
    complex_outside,
    crossings,
    noisy,
    real,
    separated,
    several,
)
from coarseframe.params import bounded, switch
from coarseframe.results import BranchPoint, SpecialPoint

DRAWS = 400
KIND = "fold"
Z_SIDE = 3.0
"""Standard errors det(A - I) must be from 0 for a point's side of a multiplier crossing to
count, and each change of p for three noisy points to show a turn of p (``missed_turns``)."""
Vector = NDArray[np.float64]


def turns_between(points: Sequence[BranchPoint], scaling: Scaling) -> bool:
    """Whether p turns between the last two points (tangents) or at the middle of the last
    three (when tangents are unknown)."""
    if len(points) < 2:
        return False
    first, last = points[-2], points[-1]
    chord = scaling.to_scaled(stacked(last)) - scaling.to_scaled(stacked(first))
    t0, t1 = point_tangent(first, scaling, chord), point_tangent(last, scaling, chord)
    if t0 is not None and t1 is not None:
        return bool(t0[-1] * t1[-1] < 0)
    if len(points) < 3:
        return False
    p = [pt.p for pt in points[-3:]]
    return (p[1] - p[0]) * (p[2] - p[1]) < 0


def _p_turns(points: Sequence[BranchPoint]) -> bool:
    """Whether p turns at the middle of the last three points, each change of p more than
    :data:`Z_SIDE` standard errors of the two points' difference (a turn no noise explains)."""
    a, b, c = points[-3:]
    first, second = b.p - a.p, c.p - b.p
    return (first * second < 0 and abs(first) > Z_SIDE * math.hypot(a.p_stderr, b.p_stderr)
            and abs(second) > Z_SIDE * math.hypot(b.p_stderr, c.p_stderr))


def jumped(points: Sequence[BranchPoint], margin: float = 0.0, counted: bool = False) -> bool:
    """Whether the newest of ``points`` lies on another branch: p turned at the point before
    it beyond the noise, as at a fold, yet its neighbours lie on one side of a real
    multiplier at 1, both sides decided beyond their noise (an exact point's, where its
    real multipliers lie farther than ``margin`` from 1); across a fold one multiplier
    crosses 1. (A long step from a fold can land on the next branch over, whose chord the
    fold's tangent does not tell from the branch's own.) With ``counted``, exact neighbours
    between which the real multipliers above 1 changed in number (less what collisions
    explain) did not jump: a fold and a branch point beside it cross two, and the sign of
    prod(1 - mu) stays."""
    if len(points) < 3:
        return False
    if counted and not noisy([points[-3], points[-1]]) and crossings(
            points[-3], points[-1], _above_one, 1, complex_outside):
        return False
    sides = [side_of_one(pt) if _clear_of_one(pt, margin) else 0
             for pt in (points[-3], points[-1])]
    return _p_turns(points) and 0 not in sides and sides[0] == sides[1]


def _clear_of_one(point: BranchPoint, margin: float) -> bool:
    """Whether an exact point's real multipliers all lie farther than ``margin`` from 1 (a
    noisy point's side is judged by its noise instead)."""
    if not margin or noisy([point]):
        return True
    mu = point.multipliers
    real = mu[np.abs(mu.imag) <= margin].real
    return bool(np.all(np.abs(real - 1) > margin))


def missed_turn(points: Sequence[BranchPoint], scaling: Scaling) -> bool:
    """Whether p turns at the middle of the last three points beyond their noise although
    neither the tangents nor a multiplier crossing put a fold between either pair: a step
    that jumped a fold (or a whole branch between two) with both tangents' dp/ds of one sign,
    as they are when both lie near a fold, within noise of 0."""
    if len(points) < 3:
        return False
    a, b = points[-3], points[-2]
    if turns_between([a, b], scaling) or crosses_one(a, b):
        return False  # that fold was reported when b came
    return _p_turns(points)


def _last_decided(points: Sequence[BranchPoint], end: int, parity: bool) -> int | None:
    """The index of the last point before ``end`` whose side of a real multiplier at 1 its
    noise decides (:func:`side_of_one`), or None."""
    return next((i for i in range(end - 1, -1, -1) if side_of_one(points[i], parity)), None)


def noise_flip(points: Sequence[BranchPoint], found: Sequence[SpecialPoint],
               parity: bool = True) -> bool:
    """Whether the newest change of sign of the tangents' dp/ds (between the last two points)
    is one no multiplier crossing accounts for: near a noisy fold the tangents' p components
    are within noise of 0 over several points, and their signs flip with the noise. Counted
    from the last point before the newest whose side of a real multiplier at 1 its noise
    decides (:func:`side_of_one`): the flip is noise if a fold was ``found`` since that point
    (one crossing gives one fold), or if the newest point is decided on the same side as that
    one (no crossing between them at all)."""
    newest = len(points) - 1
    start = _last_decided(points, newest, parity)
    first = 0 if start is None else start
    if any(sp.kind == KIND and sp.after >= first for sp in found):
        return True
    return start is not None and side_of_one(points[newest], parity) == side_of_one(
        points[start], parity)


HAIRPIN_DEPTH = 1e-6
"""How far dp/du must turn back between two turns of a step's Hermite curve, relative to its
slopes, for :func:`hairpin` (a linearization's tangent is accurate to about 1e-8)."""


def _hermite_turns(p0: float, p1: float, a0: float, a1: float) -> NDArray[np.float64]:
    """Where in [0, 1] the cubic Hermite polynomial from p0 to p1, with slopes a0 and a1 at
    its ends (per unit of its parameter), turns."""
    # dp/dtau = (6t^2 - 6t)(p0 - p1) + (3t^2 - 4t + 1) a0 + (3t^2 - 2t) a1
    dp = p0 - p1
    coefficients = [6 * dp + 3 * a0 + 3 * a1, -6 * dp - 4 * a0 - 2 * a1, a0]
    roots = np.roots(coefficients) if abs(coefficients[0]) > 1e-300 else np.roots(coefficients[1:])
    return roots[(np.abs(roots.imag) < 1e-12) & (roots.real >= 0) & (roots.real <= 1)].real


def _hermite_turn(z0: Vector, z1: Vector, t0: Vector, t1: Vector) -> Vector | None:
    """Point of the cubic Hermite curve (z0, t0) -> (z1, t1) where its last coordinate turns."""
    length = float(np.linalg.norm(z1 - z0))
    m0, m1 = length * t0, length * t1
    real = _hermite_turns(z0[-1], z1[-1], m0[-1], m1[-1])
    if real.size == 0:
        return None
    tau = float(real[np.argmin(np.abs(real - 0.5))])
    h = np.array([2 * tau**3 - 3 * tau**2 + 1, tau**3 - 2 * tau**2 + tau,
                  -2 * tau**3 + 3 * tau**2, tau**3 - tau**2])
    return h[0] * z0 + h[1] * m0 + h[2] * z1 + h[3] * m1


def hairpin(first: BranchPoint, last: BranchPoint, scaling: Scaling) -> float | None:
    """Where p turns back between two points whose tangents' dp/ds agree in sign: p as a
    cubic Hermite polynomial of the state's position u along the chord's x part (u = 0 to 1,
    slopes dp/du from the tangents) turns twice inside (a pair of folds, a narrow hysteresis
    loop, that a step passed over; on a cubic branch p(u) is the branch itself); the u
    between the two turns, or None (also where a tangent does not move the state forwards
    along the chord). A long step on a curved branch can fit such a cubic too."""
    z0, z1 = scaling.to_scaled(stacked(first)), scaling.to_scaled(stacked(last))
    t0, t1 = point_tangent(first, scaling, z1 - z0), point_tangent(last, scaling, z1 - z0)
    if t0 is None or t1 is None or t0[-1] * t1[-1] <= 0:
        return None
    dx = z1[:-1] - z0[:-1]
    forwards = [float(t[:-1] @ dx) for t in (t0, t1)]
    if min(forwards) <= 0:
        return None
    square = float(dx @ dx)
    a0, a1 = (t[-1] * square / along for t, along in zip((t0, t1), forwards, strict=True))
    inside = _hermite_turns(z0[-1], z1[-1], a0, a1)
    inside = inside[(inside > 0) & (inside < 1)]
    if inside.size != 2:
        return None
    u = float(inside.mean())  # p turns back between the two by more than rounding (and
    dp = z0[-1] - z1[-1]      # the tangents' own error): not a double root, an inflection
    back = (6 * u**2 - 6 * u) * dp + (3 * u**2 - 4 * u + 1) * a0 + (3 * u**2 - 2 * u) * a1
    deep = back * np.sign(a0) < -HAIRPIN_DEPTH * (abs(a0) + abs(a1) + 6 * abs(dp))
    return u if deep else None


def turns_back(first: BranchPoint, middle: BranchPoint, last: BranchPoint,
               scaling: Scaling) -> bool:
    """Whether p runs backwards at ``middle``, a point solved between ``first`` and
    ``last``: its tangent's dp/ds has the other sign (the chord's orientation), as between
    the two folds of a :func:`hairpin`."""
    chord = scaling.to_scaled(stacked(last)) - scaling.to_scaled(stacked(first))
    t0, tm = point_tangent(first, scaling, chord), point_tangent(middle, scaling, chord)
    return t0 is not None and tm is not None and bool(t0[-1] * tm[-1] < 0)


def _quadratic_turn(values: NDArray[np.float64]) -> Vector | None:
    """Extremum of p of quadratics through three scaled points, parametrized by chord length."""
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(values, axis=0), axis=1))])
    coefficients = [np.polyfit(s, values[:, j], 2) for j in range(values.shape[1])]
    if coefficients[-1][0] == 0:
        return None
    root = -coefficients[-1][1] / (2 * coefficients[-1][0])
    return np.array([np.polyval(c, root) for c in coefficients])


def _fitted_turn(values: NDArray[np.float64]) -> Vector | None:
    """Extremum of p fitted by least squares, as a quadratic in the states' coordinate xi
    along their principal direction (points on both sides of a fold spread along its null
    vector, where p = p* - c (xi - xi*)^2), over any number of scaled points in any order;
    the state there by a least-squares line (or quadratic, from four points) in xi. None
    where p has no extremum within the points' span."""
    states = values[:, :-1] - values[:, :-1].mean(axis=0)
    xi = states @ np.linalg.svd(states, full_matrices=False)[2][0]
    a, b, c = np.polyfit(xi, values[:, -1], 2)
    if a == 0:
        return None
    root = -b / (2 * a)
    if not xi.min() <= root <= xi.max():
        return None
    degree = 2 if len(values) >= 4 else 1
    state = [np.polyval(np.polyfit(xi, values[:, j], degree), root)
             for j in range(values.shape[1] - 1)]
    return np.array([*state, np.polyval([a, b, c], root)])


def _turn(points: Sequence[BranchPoint], scaling: Scaling, by_points: bool = False
          ) -> Vector | None:
    """The scaled fold between the last two points (or around the middle of the last three,
    always with ``by_points``)."""
    first, last = points[-2], points[-1]
    z0, z1 = scaling.to_scaled(stacked(first)), scaling.to_scaled(stacked(last))
    t0, t1 = point_tangent(first, scaling, z1 - z0), point_tangent(last, scaling, z1 - z0)
    if not by_points and t0 is not None and t1 is not None and t0[-1] * t1[-1] < 0:
        return _hermite_turn(z0, z1, t0, t1)
    if len(points) < 3:
        return None
    return _quadratic_turn(np.array([scaling.to_scaled(stacked(pt)) for pt in points[-3:]]))


def _draw(point: BranchPoint, rng: np.random.Generator) -> BranchPoint:
    """A draw of the point from its errors: (x, p) jointly from their covariance, A and B
    from their standard errors."""
    z = rng.multivariate_normal(np.append(point.x, point.p), point.z_covariance,
                                method="eigh")
    drawn = attrs.evolve(point, x=z[:-1], p=z[-1])
    if point.A.size:
        drawn = attrs.evolve(
            drawn, A=point.A + point.A_stderr * rng.standard_normal(point.A.shape),
            B=point.B + point.B_stderr * rng.standard_normal(point.B.shape))
    return drawn


POOLING_ALPHA = 0.01
"""Two estimates of a point's A and B whose difference is beyond the chi-square quantile of
this tail are not pooled (the first was made elsewhere, at a predictor the corrector left)."""


def pooled(point: BranchPoint, again: BranchPoint) -> BranchPoint:
    """``point`` with its linearization and ``again``'s (made at the point itself) pooled by
    their inverse variances where they agree within their errors, else with ``again``'s: a
    noisy point's own comes from its predictor, as good as a second estimate where the
    corrector stayed near it, and biased where it did not."""
    if not (point.A.size and again.A.size) or point is again:
        return again
    from scipy import stats  # here, not at import: scipy.stats costs half a second

    first = np.append(point.A.ravel(), point.B)
    second = np.append(again.A.ravel(), again.B)
    var1 = np.append(point.A_stderr.ravel(), point.B_stderr) ** 2
    var2 = np.append(again.A_stderr.ravel(), again.B_stderr) ** 2
    if not (np.all(var1 > 0) and np.all(var2 > 0)):
        return again
    chi2 = float(np.sum((first - second) ** 2 / (var1 + var2)))
    if chi2 > stats.chi2.ppf(1 - POOLING_ALPHA, first.size):
        return again
    weight = var2 / (var1 + var2)
    mean = weight * first + (1 - weight) * second
    stderr = np.sqrt(var1 * var2 / (var1 + var2))
    m = point.A.shape[0]
    A = mean[:m * m].reshape(m, m)
    return attrs.evolve(again, A=A, A_stderr=stderr[:m * m].reshape(m, m), B=mean[m * m:],
                        B_stderr=stderr[m * m:], eigenvalues=np.linalg.eigvals(A))


def locate_fold(points: Sequence[BranchPoint], scaling: Scaling, seed: int = 0,
                draws: int = DRAWS, by_points: bool = False) -> SpecialPoint | None:
    """The fold between the last two points of ``points`` (``by_points``: around the middle
    of the last three, from their quadratic), with its noise-derived stderr."""
    return _located(list(points[-3:]), lambda pts: _turn(pts, scaling, by_points), scaling,
                    seed, draws, after=len(points) - 2)


OVERTAKEN_ALPHA = 0.05
"""Family-wise level of the test that a point around a fold lies beyond its location in p
(:func:`_overtaken`)."""


def _overtaken(fold: SpecialPoint, points: Sequence[BranchPoint]) -> bool:
    """Whether a point around ``fold`` lies beyond it in p, in the direction p turns there
    (the side the points' median is not on), by more than their noise allows: p is
    extremal at a fold, so the location is wrong. A one-sided test of each point's excess
    in the standard errors of the two, at the Bonferroni level OVERTAKEN_ALPHA / n (a point
    at the tip itself exceeds a right location by noise alone half the time)."""
    ps = np.array([pt.p for pt in points])
    side = 1.0 if fold.p >= np.median(ps) else -1.0
    errors = np.hypot([pt.p_stderr for pt in points], fold.p_stderr)
    limit = statistics.NormalDist().inv_cdf(1 - OVERTAKEN_ALPHA / len(points))
    return bool(np.any(side * (ps - fold.p) > limit * errors))


def fit_fold(points: Sequence[BranchPoint], scaling: Scaling, after: int, seed: int = 0,
             draws: int = DRAWS) -> SpecialPoint | None:
    """The fold fitted to all of ``points`` (around it, in any order), with its
    noise-derived stderr (:func:`_fitted_turn`)."""
    return _located(list(points), lambda pts: _fitted_turn_of(pts, scaling), scaling, seed,
                    draws, after)


def _fitted_turn_of(points: Sequence[BranchPoint], scaling: Scaling) -> Vector | None:
    """The scaled fold fitted to ``points`` (:func:`_fitted_turn`)."""
    return _fitted_turn(np.array([scaling.to_scaled(stacked(pt)) for pt in points]))


def _located(local: list[BranchPoint],
             turn: Callable[[Sequence[BranchPoint]], Vector | None], scaling: Scaling,
             seed: int, draws: int, after: int) -> SpecialPoint | None:
    """The fold ``turn`` finds from ``local``, its stderr the spread of the turns found
    from draws of the points from their errors."""
    centre = turn(local)
    if centre is None:
        return None
    spread = np.zeros_like(centre)
    if noisy(local):
        rng = np.random.default_rng(seed)
        turns = [turn([_draw(pt, rng) for pt in local]) for _ in range(draws)]
        values = np.array([t for t in turns if t is not None])
        if len(values) > 1:
            spread = np.std(values, axis=0, ddof=1) * scaling.scales
    physical = scaling.to_physical(centre)
    return SpecialPoint(kind=KIND, x=physical[:-1], x_stderr=spread[:-1], p=physical[-1],
                        p_stderr=float(spread[-1]), after=after, detector=KIND)


def _difference_noise(before: Sequence[BranchPoint], after: Sequence[BranchPoint],
                      turn_before: Callable[[Sequence[BranchPoint]], Vector | None],
                      turn_after: Callable[[Sequence[BranchPoint]], Vector | None],
                      scaling: Scaling, draws: int, seed: int = 0) -> float:
    """The standard error in p of the difference between two fold locations found from
    overlapping points (``turn_before`` of ``before``, ``turn_after`` of ``after``), from
    joint draws: each point drawn once per draw from its errors, for both locations."""
    shared = {id(pt): pt for pt in (*before, *after)}
    rng = np.random.default_rng(seed)
    differences = []
    for _ in range(draws):
        drawn = {key: _draw(pt, rng) for key, pt in shared.items()}
        first = turn_before([drawn[id(pt)] for pt in before])
        second = turn_after([drawn[id(pt)] for pt in after])
        if first is not None and second is not None:
            differences.append(second[-1] - first[-1])
    if len(differences) < 2:
        return 0.0
    return float(np.std(differences, ddof=1) * scaling.scales[-1])


CHANGE_Z = 2.0
"""Standard errors of its own noise a location's change must exceed to show an interpolation
error (:func:`_bias`)."""


def _bias(change: float, noise: float) -> float:
    """The part of a location's change that its noise does not explain: none within CHANGE_Z
    of the noise, beyond it the change less the noise in quadrature. An estimate of the
    interpolation error that does not count the noise a second time (subtracting alone would
    still add about 0.7 of the noise, rms, where there is none: the positive part of noise)."""
    if abs(change) <= CHANGE_Z * noise:
        return 0.0
    return math.sqrt(change ** 2 - noise ** 2)


def _same_place(a: BranchPoint, b: BranchPoint) -> bool:
    """Whether two points are one (a bracket's end may be a copy, linearized again)."""
    return a.p == b.p and np.array_equal(a.x, b.x)


def refine_fold(context: DetectionContext, fold: SpecialPoint, refinements: int,
                draws: int = DRAWS, two_sided: bool = False,
                bracket: tuple[BranchPoint, BranchPoint] | None = None,
                by_points: bool = False, precision: float = 0.0,
                tangent_retry: bool = False, denoised_change: bool = False,
                unrefined_reach: bool = False
                ) -> tuple[SpecialPoint, tuple[BranchPoint, BranchPoint]]:
    """Shrink the ``bracket`` around ``fold`` (default: the last two points): solve for the
    branch point on the hyperplane through the interpolated fold (across the bracket's
    chord), keep the half where p still turns, and interpolate again, up to ``refinements``
    times or until the location moves by less than ``precision`` (relative; never below the
    continuation's tolerance); with ``tangent_retry``, where that solve fails, the point is
    solved by a continuation step from the left end along its tangent, as far. The stderr
    combines the noise with the last change of the location (the interpolation error); with
    ``denoised_change``, with the part of that change its own noise does not explain
    (:func:`_bias`): on a noisy branch the change is mostly noise, already in the stderr.
    Where no extra point was found, with ``unrefined_reach``, the stderr holds the fold's
    distance in p from the nearer end of the bracket: how far the interpolation reached
    beyond the points, unchecked.

    With ``two_sided``, after the same end of the bracket has been replaced twice in a row
    (the far end stays, and the interpolation converges only linearly towards it), the next
    hyperplane is put as far beyond the fold as the moving end lies before it, so that the
    new point lands on the far side and the bracket closes from both.

    With ``by_points``, where a point around the fold (the bracket, the trace's last three,
    the extra ones) lies beyond the location in p (:func:`_overtaken`: noisy tangents, a
    bracket far from the tip), the fold is fitted to all of them (:func:`fit_fold`), its
    error bar including the distance between the two locations.

    Returns the fold and the bracket it was last located from."""
    scaling = context.scaling
    left, right = bracket or context.points[-2:]
    after = fold.after
    change = math.inf
    moved: list[bool] = []  # per refinement: whether the right end was replaced
    around = [*(pt for pt in context.points[-3:]
                if not any(_same_place(pt, end) for end in (left, right))), left, right]
    """The points near the fold: the bracket and the trace's last three."""
    previous = (left, right)
    """The bracket the location before the last change came from."""
    for _ in range(refinements):
        z_left = scaling.to_scaled(stacked(left))
        chord = scaling.to_scaled(stacked(right)) - z_left
        length = float(np.linalg.norm(chord))
        direction = chord / length
        offset = float(direction @ (scaling.to_scaled(np.append(fold.x, fold.p)) - z_left))
        if two_sided and len(moved) >= 2 and moved[-1] == moved[-2]:
            offset = 2 * offset - length if moved[-1] else 2 * offset
            offset = min(max(offset, 0.0), length)
        middle = context.solve(Arc(z_left, direction, offset, scaling))
        if middle is None and tangent_retry:
            middle = context.solve_between(left, right, offset / length)
        if middle is None:
            break
        around.append(middle)
        moved.append(turns_between([left, middle], scaling))
        previous = (left, right)
        left, right = (left, middle) if moved[-1] else (middle, right)
        refined = locate_fold([left, right], scaling, draws=draws)
        if refined is None:
            break
        change = abs(refined.p - fold.p)
        fold = refined
        if change <= max(context.tolerance, precision) * (1.0 + abs(fold.p)):
            break
    bracketed = functools.partial(_turn, scaling=scaling)
    denoise = denoised_change and noisy(around)
    interpolation = 0.0 if change == math.inf else change
    if change == math.inf and unrefined_reach:
        interpolation = min(abs(fold.p - left.p), abs(fold.p - right.p))
    if denoise and change != math.inf:
        interpolation = _bias(change, _difference_noise(
            previous, (left, right), bracketed, bracketed, scaling, draws))
    fitted = fit_fold(around, scaling, after, draws=draws) \
        if by_points and _overtaken(fold, around) else None
    if fitted is not None:
        distance = abs(fitted.p - fold.p)
        if denoise:
            distance = _bias(distance, _difference_noise(
                (left, right), around, bracketed,
                functools.partial(_fitted_turn_of, scaling=scaling), scaling, draws))
        interpolation = max(interpolation, distance)
        fold = fitted
    return (attrs.evolve(fold, p_stderr=math.hypot(fold.p_stderr, interpolation), after=after),
            (left, right))


def _crossing_value(point: BranchPoint, parity: bool) -> float:
    """prod(1 - mu) (``parity``) or det(A - I) = prod(mu - 1): the value whose sign change
    between points marks a real multiplier crossing 1 (see :func:`side_of_one`)."""
    mu = point.multipliers
    return float(np.prod(1 - mu if parity else mu - 1).real)


def side_of_one(point: BranchPoint, parity: bool = True) -> int:
    """The sign of prod(1 - mu) at the point, (-1)^(real multipliers above 1), which flips
    where one real multiplier crosses 1; 0 when the point's noise cannot tell it (within
    :data:`Z_SIDE` standard errors, propagated from A's through d det = det tr((A - I)^-1
    dA)). Without ``parity``, the sign of det(A - I) = prod(mu - 1): the same test for a
    dense A (m fixed), but it flips with the number of Ritz values a slow-subspace point
    carries."""
    value = _crossing_value(point, parity)
    if point.A.size and np.any(point.A_stderr > 0):
        try:
            sensitivity = value * np.linalg.inv(point.A - np.eye(point.A.shape[0])).T
        except np.linalg.LinAlgError:
            return 0
        if abs(value) <= Z_SIDE * float(np.linalg.norm(sensitivity * point.A_stderr)):
            return 0
    return int(np.sign(value))


def _above_one(point: BranchPoint) -> int:
    """How many real multipliers lie above 1."""
    mu = point.multipliers
    return int(np.sum(real(mu) & (mu.real > 1)))


def crosses_one(first: BranchPoint, second: BranchPoint, parity: bool = True) -> bool:
    """Whether a real multiplier crossed 1 between two points, beyond their noise: a fold (or
    a branch point) lies between them even where the step went over it so that p seems not
    to turn (``parity``: see :func:`side_of_one`)."""
    sides = side_of_one(first, parity), side_of_one(second, parity)
    return 0 not in sides and sides[0] != sides[1]


def crossed_since(points: Sequence[BranchPoint], found: Sequence[SpecialPoint],
                  parity: bool = True) -> int | None:
    """The index of the last point before the newest whose side of a real multiplier at 1 is
    decided (:func:`side_of_one`), where the points between are all undecided, the newest is
    decided on the other side, and the fold detector found nothing since: a noisy crossing
    whose neighbours' error bars straddle 1 (None where there is no such point)."""
    newest = len(points) - 1
    side = side_of_one(points[newest], parity)
    if not side or newest < 2 or side_of_one(points[newest - 1], parity):
        return None
    start = _last_decided(points, newest - 1, parity)
    if start is None or side_of_one(points[start], parity) == side:
        return None
    if any(sp.detector == KIND and sp.after >= start for sp in found):
        return None
    return start


def _close_in(context: DetectionContext, bracket: tuple[BranchPoint, BranchPoint],
              budget: int, parity: bool) -> tuple[tuple[BranchPoint, BranchPoint], int]:
    """Halve a bracket a multiplier crosses 1 in (a half step on from its left end, keeping the
    part the crossing is in) until p turns inside it; the bracket and the budget left."""
    for used in range(budget):
        left, right = bracket
        if turns_between([left, right], context.scaling):
            return bracket, budget - used
        middle = context.solve_between(left, right, 0.5)
        if middle is None:
            break
        if crosses_one(left, middle, parity):
            bracket = (left, middle)
        elif crosses_one(middle, right, parity):
            bracket = (middle, right)
        else:
            break
    return bracket, 0


def _crossing(bracket: tuple[BranchPoint, BranchPoint], after: int,
              parity: bool) -> SpecialPoint:
    """Where det(A - I) vanishes on the chord of a bracket p does not turn in (a branch point,
    not a fold), known to within the bracket: its stderr is half the bracket (``parity``:
    interpolated as prod(1 - mu), see :func:`side_of_one`)."""
    left, right = bracket
    values = [_crossing_value(pt, parity) for pt in bracket]
    # an even number crossed where the sign did not change (at one place: a symmetric model)
    weight = values[0] / (values[0] - values[1]) if values[0] * values[1] < 0 else 0.5
    z = (1 - weight) * stacked(left) + weight * stacked(right)
    half = np.abs(stacked(right) - stacked(left)) / 2
    return SpecialPoint(kind="multiplier-crossing", x=z[:-1], x_stderr=half[:-1], p=z[-1],
                        p_stderr=float(half[-1]), after=after, detector=KIND)


@attrs.frozen
class FoldDetector:
    """Turning points in p: where the tangent's dp/ds changes sign between two points,
    located by Hermite interpolation and refined by extra points.

    Noisy points are refined ``refinements`` times (each extra point costs coarse steps that
    do little against the noise); exact ones until the location stops moving, at most
    ``exact_refinements`` times, however wide the bracket the trace left around the fold.
    """

    refinements: int = bounded(3, 0, 50, integer=True,
                               doc="extra points solved near each fold to locate it")
    exact_refinements: int = bounded(12, 0, 50, integer=True,
                                     doc="deterministic models: most extra points per fold")
    draws: int = bounded(DRAWS, 2, 100_000, integer=True,
                         doc="noise draws behind a fold's standard error")
    two_sided: bool = switch(True, doc=(
        "deterministic models: after the same end of the bracket was replaced twice, "
        "aim the next extra point beyond the fold, so that the bracket closes from "
        "both sides (false: always at the interpolated fold)"))
    missed_turns: bool = switch(True, doc=(
        "noisy models: p turning at the middle of the last three points by more than 3 "
        "standard errors each way, where neither the tangents nor a multiplier crossing "
        "showed a fold (a step that jumped one, or a whole branch between two, with "
        "tangents near a fold whose dp/ds signs are noise), is a fold too, at their "
        "quadratic's turn, unrefined (false: such turns go unreported)"))
    precision: float = bounded(1e-10, 0.0, 1.0, doc=(
        "deterministic models: refinement stops once the location moves by less than this "
        "(relative; never below the continuation's tolerance): the refinements that move "
        "it less, a solve each, chase the points' own floor (0: to the continuation's "
        "tolerance, as before log format 10)"))
    tangent_retry: bool = switch(True, doc=(
        "deterministic models: where the extra point on the hyperplane across the "
        "bracket's chord is not found (at a hairpin the chord lies off the branch, and the "
        "corrector from it may run away), it is solved by a continuation step from the "
        "bracket's left end along its tangent, as far (false: the fold stays as located so "
        "far, as before log format 10)"))
    parity: bool = switch(True, doc=(
        "a real multiplier crossing 1 is seen by the sign of prod(1 - mu), the parity "
        "of the real multipliers above 1, which the number of Ritz values of a "
        "slow-subspace point does not change (false: det(A - I) = prod(mu - 1), the same "
        "for dense models, but flipping with that number)"))

    one_per_crossing: bool = switch(True, doc=(
        "noisy models: a change of sign of the tangents' dp/ds is the noise around a fold, "
        "not another one, where a fold was reported since the last point whose side "
        "of a real multiplier at 1 the noise decides, or where the newest point is decided "
        "on that point's side (no crossing between them), unless p turns at the middle of "
        "the last three points by more than 3 standard errors each way (false: every "
        "change of sign is a fold)"))
    refine_by_points: bool = switch(True, doc=(
        "noisy models: where a point around a refined fold (its bracket, the trace's last "
        "three, the extra points) lies beyond it in p by more than the noise allows "
        "(one-sided, 5% family-wise), the fold is fitted by least squares to all of them, "
        "its error bar including the distance between the two locations (a noisy Newton "
        "step can cut the corner of a fold, leaving a bracket far from its tip; false: "
        "the refined location stands)"))
    denoised_change: bool = switch(True, doc=(
        "noisy models: the interpolation error a refined fold's error bar adds to its noise "
        "is the last change of its location (or the distance to the fold fitted by "
        "refine_by_points) less, in quadrature, the noise of that change (from joint draws "
        "of the points), and none where it is within twice that noise: on a noisy branch "
        "the change is mostly noise, which the error bar already holds (false: the whole "
        "change, counting the noise twice, as before log format 11)"))
    relinearize: bool = switch(True, doc=(
        "noisy models: the two points either side of a fold are linearized again at "
        "themselves before it is located, pooled with the linearization they carry where "
        "the two agree (a noisy point's is made at its predictor, which its corrector may "
        "have left far behind; false: located with those)"))
    unrefined_reach: bool = switch(True, doc=(
        "a fold that no extra point refined (the simulator failed, or the corrector found "
        "none) has in its error bar its distance in p from the nearer end of its bracket, "
        "how far the interpolation reached unchecked (false: the noise alone, none for an "
        "exact model, as before log format 13)"))
    across_undecided: bool = switch(True, doc=(
        "noisy models: a real multiplier that crossed 1 between two points whose sides the "
        "noise decides, with only undecided points between them, is located in that bracket "
        "too (false: only between neighbours, as before log format 14: a chain-binomial "
        "epidemic's transcritical point went unreported, its neighbours' multipliers "
        "0.86 +- 0.10 and 1.14 +- 0.12, though the points either side were 8 standard errors "
        "from 1)"))
    refute_unlocated: bool = switch(True, doc=(
        "deterministic models: where a fold (or a multiplier crossing) between the last two "
        "points is not located to precision, or no extra point was found, and none landed "
        "on the newest point's side, that point is refuted, and the continuation retries a "
        "shorter step: the step jumped to another branch that the hyperplanes between the "
        "two do not reach (false: such a fold is reported where the jump left it, as "
        "before log format 13)"))

    separate: bool = switch(True, doc=(
        "deterministic models: a step across which more than one real multiplier crossed "
        "1 (the number above 1 changed by 2 or more, beyond what collisions off the "
        "circle explain) is halved by extra points until each piece holds one crossing, and each "
        "is located (false: a sign test sees one crossing, or none where two cancel, as "
        "before log format 15: of a Chafee-Infante PDE's branch points at lam = 39.3 and "
        "88.1, crossed in one step, neither was reported)"))
    single_events: bool = switch(True, doc=(
        "deterministic models, with separate: a separated step is halved until each piece "
        "holds one event of any kind (a real multiplier or a complex pair crossing the "
        "circle, or two real ones outside it meeting as a pair), and the pieces are kept by "
        "their crossings of 1 less what collisions explain; so is a step p turns in where "
        "more than one real multiplier crossed 1 (a fold and a branch point beside it); the "
        "detectors share those extra points (false: halved by its own count alone, and a "
        "turn located as a fold only, as before log format 16: x' = J(p) x - |x|^2 x, a node "
        "either side of a Hopf point taken in one step, reported a multiplier crossing at "
        "the collision, p = 0.1, and no Hopf point; a branch point 0.0025 before a fold went "
        "unreported)"))

    def _crossing_start(self, context: DetectionContext, exact: bool) -> int | None:
        """The left end's index of a bracket a real multiplier crossed 1 in, ending at the
        newest point: the last point but one, also where (``separate``, exact) several
        crossed so that the sign test sees none, or (``across_undecided``) the last point
        whose side the noise decides (:func:`crossed_since`); None where none crossed."""
        points = context.points
        if len(points) >= 2 and (crosses_one(points[-2], points[-1], self.parity) or (
                self.separate and exact and several(*points[-2:], _above_one, 1,
                                                    complex_outside))):
            return len(points) - 2
        if self.across_undecided:
            return crossed_since(points, context.found, self.parity)
        return None

    def _around(self, context: DetectionContext, exact: bool) -> tuple[BranchPoint, ...]:
        """The points, the last two linearized at themselves with ``relinearize`` (noisy)."""
        points = context.points
        if exact or not self.relinearize:
            return points
        return (*points[:-2], *(pooled(pt, context.relinearized(pt)) for pt in points[-2:]))

    def detect(self, context: DetectionContext) -> list[SpecialPoint]:
        points, scaling = context.points, context.scaling
        exact = not noisy(points[-3:])
        budget = self.exact_refinements if exact and self.refinements else self.refinements
        if turns_between(points, scaling):
            if self.single_events and self.separate and exact and several(
                    *points[-2:], _above_one, 1, complex_outside):  # a fold and more
                pieces = separated(context, (points[-2], points[-1]), _above_one, 1, budget,
                                   partner=complex_outside)
                return [found for piece in pieces for found in self._in_crossing(
                    context, piece, len(points) - 2, budget, exact)]
            if (self.one_per_crossing and not exact
                    and noise_flip(points, context.found, self.parity)
                    and not (len(points) >= 3 and _p_turns(points))):
                return []
            points = self._around(context, exact)
            bracket = (points[-2], points[-1])
            fold = locate_fold(points, scaling, draws=self.draws)
        elif (left := self._crossing_start(context, exact)) is not None:
            points = self._around(context, exact)
            bracket = (points[left], points[-1])
            pieces = (separated(context, bracket, _above_one, 1, budget,
                                partner=complex_outside if self.single_events else None)
                      if self.separate and exact
                      and several(*bracket, _above_one, 1, complex_outside) else [bracket])
            return [found for piece in pieces
                    for found in self._in_crossing(context, piece, left, budget, exact)]
        elif self.missed_turns and not exact and missed_turn(points, scaling):
            fold = locate_fold(points, scaling, draws=self.draws, by_points=True)
            return [] if fold is None else [fold]
        else:
            return []
        return self._refined(context, fold, bracket, budget, exact)

    def _in_crossing(self, context: DetectionContext, bracket: tuple[BranchPoint, BranchPoint],
                     after: int, budget: int, exact: bool) -> list[SpecialPoint]:
        """The fold, or the branch point where p does not turn, in a bracket a real
        multiplier crossed 1 in (halved until p turns inside it)."""
        bracket, budget = _close_in(context, bracket, max(budget, 1), self.parity)
        if not turns_between(list(bracket), context.scaling):
            crossing = _crossing(bracket, after, self.parity)
            self._judge(context, crossing, bracket, exact)
            return [crossing]
        fold = locate_fold(list(bracket), context.scaling, draws=self.draws)
        return self._refined(context, fold and attrs.evolve(fold, after=after), bracket,
                             budget, exact)

    def _refined(self, context: DetectionContext, fold: SpecialPoint | None,
                 bracket: tuple[BranchPoint, BranchPoint], budget: int,
                 exact: bool) -> list[SpecialPoint]:
        """The located ``fold`` refined by extra points in its ``bracket`` (with a budget)."""
        if fold is None:
            return []
        if not budget:
            return [fold]
        fold, bracket = refine_fold(context, fold, budget, self.draws, self.two_sided and exact,
                                    bracket, self.refine_by_points and not exact,
                                    self.precision if exact else 0.0,
                                    self.tangent_retry and exact,
                                    self.denoised_change and not exact, self.unrefined_reach)
        self._judge(context, fold, bracket, exact)
        return [fold]

    def _judge(self, context: DetectionContext, special: SpecialPoint,
               bracket: tuple[BranchPoint, BranchPoint], exact: bool) -> None:
        """Refute the newest point (``refute_unlocated``) where an exact model's ``special``
        point is known only to within an error bar, or not refined at all, from a bracket
        whose far end is still that point: no extra point reached the far side of a turn
        between the two (unless the simulator failed: then no extra point could)."""
        precision = max(context.tolerance, self.precision) * (1.0 + abs(special.p))
        unrefined = bracket[0] is context.points[-2]
        if (self.refute_unlocated and exact and context.failure is None
                and bracket[1] is context.points[-1]
                and (unrefined or special.p_stderr > precision)):
            context.refute(f"the {special.kind} between the last point and this one could "
                           f"not be located (at {special.p:.6g} +- "
                           f"{special.p_stderr:.2g}): no extra point "
                           f"reached this one's side, so the step jumped to another branch")
