"""Fold location on an exact quadratic turning point p = P0 - C (x - X0)^2, whose tangents are
known, with and without noise on the points and their linearizations."""

from __future__ import annotations

import math
from collections.abc import Callable

import attrs
import numpy as np
import pytest

from coarseframe.arc import Arc, Scaling, point_tangent
from coarseframe.folds import crosses_one, locate_fold, turns_between
from coarseframe.results import BranchPoint

X0, P0, C = 0.4, 3.0, 2.0
UNIT = Scaling(np.ones(2))
SKEWED = Scaling(np.array([0.05, 2.0]))
"""x measured in twentieths, p in units of 2: the fold must not depend on the scales."""


def on_parabola(x: float, rng: np.random.Generator | None = None, sx: float = 0.0,
                sp: float = 0.0, rho: float = 0.0, sj: float = 0.0) -> BranchPoint:
    """The branch point at x; with ``rng``, (x, p) drawn around it from the covariance of
    (sx, sp, correlation rho) and A, B from standard errors sj, as an estimate would be.

    The tangent of [A - 1, B] t = 0 is dp/dx = -(A - 1)/B, so B = 1 and
    A = 1 + 2 C (x - X0) give the parabola's slope -2 C (x - X0)."""
    p = P0 - C * (x - X0) ** 2
    A, B = 1 + 2 * C * (x - X0), 1.0
    covariance = np.array([[sx**2, rho * sx * sp], [rho * sx * sp, sp**2]])
    if rng is not None:
        x, p = rng.multivariate_normal([x, p], covariance)
        A, B = A + sj * rng.standard_normal(), B + sj * rng.standard_normal()
    return BranchPoint(x=[x], x_stderr=[sx], p=p, p_stderr=sp, eigenvalues=[[A, 0.0]],
                       stable=abs(A) < 1, coarse_steps=1, A=[[A]], A_stderr=[[sj]], B=[B],
                       B_stderr=[sj], covariance=covariance if sx or sp else np.empty((0, 0)))


def _on_hyperplane(point: Callable[[float], BranchPoint]
                   ) -> Callable[[Arc], BranchPoint | None]:
    """A detector's solver for the parabola's branch (unit scales): ``point`` at the x where
    the arc's hyperplane meets it, the meeting nearest the arc's predictor (a root of
    t_x x + t_p (P0 - C (x - X0)^2) = t . z1 + step)."""

    def solve(arc: Arc) -> BranchPoint | None:
        tx, tp = arc.tangent
        roots = np.roots([-tp * C, tx + 2 * tp * C * X0,
                          tp * (P0 - C * X0 ** 2) - arc.tangent @ arc.z1 - arc.step])
        roots = roots[np.isreal(roots)].real
        aim = arc.z1[0] + arc.step * arc.tangent[0]
        return point(float(min(roots, key=lambda r: abs(r - aim)))) if roots.size else None

    return solve


@pytest.mark.parametrize("scaling", [UNIT, SKEWED], ids=["unit", "skewed"])
@pytest.mark.parametrize("before", [0.5, 0.3, 0.8])
def test_exact_fold_located_to_1e_9(scaling: Scaling, before: float) -> None:
    """Points 5e-4 apart, the fold at ``before`` of the way: Hermite's error is O(h^3) in x
    and O(h^4) in p, about 1e-10 and 1e-13 here."""
    h = 5e-4
    points = [on_parabola(X0 - before * h), on_parabola(X0 + (1 - before) * h)]
    assert turns_between(points, scaling)
    fold = locate_fold(points, scaling)
    assert fold is not None
    assert abs(fold.x[0] - X0) < 1e-9 and abs(fold.p - P0) < 1e-9
    assert fold.p_stderr == 0.0 and fold.after == 0


def test_hermite_error_in_p_is_fourth_order() -> None:
    """Halving the spacing divides the error in p by 2^4 (12 allows the next order)."""
    errors = [abs(locate_fold([on_parabola(X0 - 0.3 * h), on_parabola(X0 + 0.7 * h)],
                              UNIT).p - P0) for h in (0.2, 0.1)]
    assert 12 < errors[0] / errors[1] < 20


def test_no_turn_on_one_side_of_the_fold() -> None:
    points = [on_parabola(X0 - 0.3), on_parabola(X0 - 0.1)]
    assert not turns_between(points, UNIT)
    assert not turns_between(points[:1], UNIT)


def test_without_tangents_three_points_around_the_turn_are_used() -> None:
    """No linearization: the turn of p at the middle of three points, located by a quadratic
    in chord length (exact for the parabola's symmetric samples)."""
    bare = [BranchPoint(x=[x], x_stderr=[0.0], p=P0 - C * (x - X0) ** 2, p_stderr=0.0,
                        eigenvalues=np.empty((0, 2)), stable=True, coarse_steps=1)
            for x in (X0 - 0.1, X0, X0 + 0.1)]
    assert not turns_between(bare[:2], UNIT) and turns_between(bare, UNIT)
    fold = locate_fold(bare, UNIT)
    assert fold is not None
    assert fold.x[0] == pytest.approx(X0, abs=1e-12) and fold.p == pytest.approx(P0, abs=1e-12)


def test_noisy_fold_stderr_covers_the_true_fold() -> None:
    """Over 150 noisy observations of the two points around the fold, (p - P0) / p_stderr and
    (x - X0) / x_stderr have mean 0 and standard deviation 1, and their 2-sigma intervals
    cover the true fold 95.4 % of the time.

    The noise (p_stderr 0.005) is small beside the drop of p from the fold to the points (0.045
    and 0.08), where propagating errors by redraws is valid. (When the noise is comparable to
    the drop, the located p is biased upwards, the maximum of a noisy curve: 0.4 sigma at
    noise 0.01, drops 0.003 and 0.007.) Each stderr comes from 100 redraws here (400 by
    default), for speed: a relative error of 7 %, which moves the coverage by less than 0.01."""
    seeds = 150
    z = []
    for seed in range(seeds):
        rng = np.random.default_rng([2026, seed])
        noisy = dict(rng=rng, sx=0.004, sp=0.005, rho=0.6, sj=0.02)
        points = [on_parabola(X0 - 0.15, **noisy), on_parabola(X0 + 0.2, **noisy)]
        fold = locate_fold(points, SKEWED, seed=seed, draws=100)
        assert fold is not None and fold.p_stderr > 0 and fold.x_stderr[0] > 0
        z.append([(fold.x[0] - X0) / fold.x_stderr[0], (fold.p - P0) / fold.p_stderr])
    z = np.array(z)
    assert np.all(np.abs(np.std(z, axis=0, ddof=1) - 1) < 4.5 / math.sqrt(2 * (seeds - 1)))
    assert np.all(np.abs(np.mean(z, axis=0)) < 4.5 / math.sqrt(seeds))
    covered = np.mean(np.abs(z) < 2, axis=0)
    expected = 0.9545
    assert np.all(np.abs(covered - expected)
                  < 4.5 * math.sqrt(expected * (1 - expected) / seeds))


def test_a_refined_noisy_folds_error_bar_counts_its_noise_once() -> None:
    """A noisy fold refined by three extra points (each solved point drawn from its errors),
    60 seeds: the mean square of (p - P0) / p_stderr lies within the two-sided 0.2 %
    chi-square band of 60 standard normal draws. (With the whole last change of the location
    added to the noise, as before log format 11, it was 0.63 over 100 seeds: the noise
    counted twice.)"""
    from scipy import stats

    from coarseframe.detect import DetectionContext
    from coarseframe.folds import FoldDetector

    seeds = 60
    z = []
    for seed in range(seeds):
        rng = np.random.default_rng([7, seed])
        noisy = dict(rng=rng, sx=0.004, sp=0.005, rho=0.6, sj=0.02)
        points = tuple(on_parabola(x, **noisy) for x in (X0 - 0.35, X0 - 0.15, X0 + 0.2))
        detector = FoldDetector(refinements=3, relinearize=False, draws=50,
                                refine_by_points=False)
        (fold,) = detector.detect(DetectionContext(
            None, points, UNIT, 1e-12, _on_hyperplane(lambda x: on_parabola(x, **noisy))))
        z.append((fold.p - P0) / fold.p_stderr)
    low, high = (stats.chi2.ppf(q, seeds) / seeds for q in (0.001, 0.999))
    assert low < float(np.mean(np.square(z))) < high


def test_the_noise_of_a_locations_change_comes_from_joint_draws() -> None:
    """Two locations from one bracket differ by nothing, whatever the noise; from disjoint
    brackets by the two locations' noise in quadrature (400 draws: each standard deviation's
    relative standard error is 3.5 %, and 4.5 of the two sides' combined are allowed). A
    change within CHANGE_Z of its noise shows no interpolation error; beyond, the change less
    the noise in quadrature."""
    from coarseframe.folds import CHANGE_Z, _bias, _difference_noise, _turn

    rng = np.random.default_rng(11)
    noisy = dict(rng=rng, sx=0.004, sp=0.005, rho=0.6, sj=0.02)
    first = (on_parabola(X0 - 0.15, **noisy), on_parabola(X0 + 0.2, **noisy))
    second = (on_parabola(X0 - 0.1, **noisy), on_parabola(X0 + 0.15, **noisy))

    def turn(points):
        return _turn(points, UNIT)

    assert _difference_noise(first, first, turn, turn, UNIT, draws=400) == 0.0
    alone = [locate_fold(list(bracket), UNIT, draws=400, seed=3).p_stderr
             for bracket in (first, second)]
    apart = _difference_noise(first, second, turn, turn, UNIT, draws=400)
    assert apart == pytest.approx(math.hypot(*alone), rel=4.5 * 0.035 * math.sqrt(2))
    assert _bias(CHANGE_Z * 0.01, 0.01) == 0.0
    assert _bias(0.13, 0.05) == pytest.approx(0.12)


def test_a_multiplier_crossing_one_is_seen_across_a_fold_and_not_through_noise() -> None:
    """Points on either side of the fold's x (A - 1 changes sign) cross 1; points on one side
    do not; noise that leaves det(A - I) within 3 standard errors of 0 says nothing."""
    assert crosses_one(on_parabola(X0 - 0.1), on_parabola(X0 + 0.3))
    assert not crosses_one(on_parabola(X0 + 0.1), on_parabola(X0 + 0.3))
    near = on_parabola(X0 - 0.01, np.random.default_rng(0), sj=0.1)
    assert not crosses_one(near, on_parabola(X0 + 0.3))


def near_a_fold(x: float, p: float, p_stderr: float, A: float) -> BranchPoint:
    """A noisy point whose multiplier A is within noise of 1 (stderr 0.1): its tangent's
    dp/ds, -(A - 1)/B, has a sign noise decides."""
    return BranchPoint(x=[x], x_stderr=[0.02], p=p, p_stderr=p_stderr,
                       eigenvalues=[[A, 0.0]], stable=A < 1, coarse_steps=1, A=[[A]],
                       A_stderr=[[0.1]], B=[1.0], B_stderr=[0.1],
                       covariance=np.diag([0.02**2, p_stderr**2]))


def test_a_turn_of_p_the_tangents_missed_is_a_fold_beyond_the_noise() -> None:
    """A step jumped a whole branch: p went 4.8 -> 5.7 -> 3.2, the two later points both near
    a fold with tangents of one sign (no turn by tangents, no multiplier crossing). With
    missed_turns the fold detector reports the turn at the middle point, without solving
    for extra points; within noise (p's stderr 1.0), or without missed_turns, nothing."""
    from coarseframe.detect import DetectionContext
    from coarseframe.folds import FoldDetector, missed_turn

    def no_solve(arc):
        raise AssertionError("a turn found from the points is not refined")

    points = (near_a_fold(0.0, 4.8, 0.05, 0.98), near_a_fold(1.0, 5.7, 0.2, 0.99),
              near_a_fold(2.0, 3.2, 0.04, 0.99))
    assert not turns_between(points, UNIT) and not crosses_one(*points[1:])
    assert missed_turn(points, UNIT)
    context = DetectionContext(None, points, UNIT, 1e-12, no_solve)
    [fold] = FoldDetector().detect(context)
    assert fold.kind == "fold" and fold.after == 1
    assert 5.7 <= fold.p <= 6.5 and 0 < fold.p_stderr < 1
    assert FoldDetector(missed_turns=False).detect(context) == []
    vague = tuple(attrs.evolve(pt, p_stderr=1.0, covariance=np.diag([4e-4, 1.0]))
                  for pt in points)
    assert not missed_turn(vague, UNIT)


def test_tangents_flipping_with_the_noise_around_one_fold_give_one_fold() -> None:
    """After a point whose multiplier is decided below 1, three points near a fold whose
    multipliers the noise leaves near 1 (0.97, 1.03, 0.97, standard errors 0.1), with p
    within its noise of one value: the tangents' dp/ds flips sign twice. The first flip is
    the fold; with ``one_per_crossing`` the second, after that fold was reported, is its
    noise (false: a second fold),
    unless p turns beyond its noise at the middle of the last three points. A flip to a
    point decided on the first one's side is noise too; one decided across 1 is not."""
    from coarseframe.detect import DetectionContext
    from coarseframe.folds import FoldDetector, noise_flip

    decided = attrs.evolve(near_a_fold(0.0, 4.0, 0.05, 0.5), A_stderr=[[0.01]],
                           B_stderr=[0.01])
    noisy = [near_a_fold(0.1, 4.40, 0.05, 0.97), near_a_fold(0.2, 4.41, 0.05, 1.03),
             near_a_fold(0.3, 4.40, 0.05, 0.97)]
    first, second = (decided, *noisy[:2]), (decided, *noisy)
    assert turns_between(first, UNIT) and turns_between(second, UNIT)

    def detect(points, found=(), **options):
        context = DetectionContext(None, tuple(points), UNIT, 1e-12, lambda arc: None,
                                   found=tuple(found))
        return FoldDetector(refinements=0, relinearize=False, **options).detect(context)

    [fold] = detect(first)
    assert not noise_flip(first, ()) and noise_flip(second, [fold])
    assert detect(second, [fold]) == []
    assert len(detect(second, [fold], one_per_crossing=False)) == 1
    # decided below 1 again, its tangent flipped by its B (noise in a many-variable estimate)
    back = (decided, noisy[0], attrs.evolve(near_a_fold(0.2, 4.41, 0.05, 0.5), B=[-1.0],
                                            A_stderr=[[0.01]]))
    assert turns_between(back, UNIT) and noise_flip(back, ()) and detect(back) == []
    across = (decided, noisy[0], attrs.evolve(near_a_fold(0.2, 4.41, 0.05, 1.5),
                                              A_stderr=[[0.01]]))
    assert turns_between(across, UNIT) and not noise_flip(across, ())
    sharp = [attrs.evolve(pt, p_stderr=1e-3, covariance=np.diag([4e-4, 1e-6])) for pt in noisy]
    turned = (decided, sharp[0], attrs.evolve(sharp[1], p=4.5), sharp[2])
    assert noise_flip(turned, [fold]) and len(detect(turned, [fold])) == 1


def test_a_turn_the_tangents_reported_is_not_counted_again() -> None:
    """The tangents put a fold between the first two of three points (reported when the
    second came); p then turns at the second point too, but that is the same fold."""
    from coarseframe.folds import missed_turn

    points = [on_parabola(X0 - 0.2, sp=0.01, sj=1e-3), on_parabola(X0 + 0.05, sp=0.01,
                                                                   sj=1e-3)]
    assert turns_between(points, UNIT)
    after = near_a_fold(X0 + 0.3, P0 - 1.0, 0.01, 0.99)
    assert not missed_turn([*points, after], UNIT)


def test_a_turn_of_p_without_a_multiplier_crossing_is_a_jump() -> None:
    """p turning at the middle point is a fold only if a multiplier crosses 1 between its
    neighbours: on one side of 1 both (decided beyond the noise), the newest point lies on
    another branch; sides that noise cannot decide, or a turn within the noise, are not."""
    from coarseframe.folds import jumped

    below, at, beyond = on_parabola(X0 - 0.3), on_parabola(X0), on_parabola(X0 + 0.3)
    assert not jumped([below, at, beyond])  # a fold: A goes from below 1 to above
    other = attrs.evolve(beyond, eigenvalues=below.eigenvalues, A=below.A)
    assert jumped([below, at, other])
    undecided = near_a_fold(float(other.x[0]), other.p, 0.0, 1.05)
    assert not jumped([below, at, undecided])
    noisy = [attrs.evolve(pt, p_stderr=1.0) for pt in (below, at, other)]
    assert not jumped(noisy)


def test_an_exact_points_side_of_one_counts_for_a_jump_only_clear_of_one() -> None:
    """With a ``margin``, an exact point whose real multiplier lies within it of 1 (a Ritz
    value known to the estimator's tolerance, along a flat fold) decides no side: the turn
    of p at the middle point is then no jump; multipliers clear of 1 still make one."""
    from coarseframe.folds import jumped

    def with_mu(point: BranchPoint, mu: float) -> BranchPoint:
        return attrs.evolve(point, eigenvalues=[[mu, 0.0]], A=[[mu]])

    below, at, beyond = on_parabola(X0 - 0.3), on_parabola(X0), on_parabola(X0 + 0.3)
    flat = [with_mu(below, 1 - 4e-6), at, with_mu(beyond, 1 - 3e-6)]
    assert jumped(flat) and not jumped(flat, margin=1e-5)
    clear = [with_mu(below, 0.9), at, with_mu(beyond, 0.95)]
    assert jumped(clear) and jumped(clear, margin=1e-5)


@pytest.mark.parametrize("relinearize", [True, False])
def test_a_noisy_fold_is_located_with_its_points_linearized_at_themselves(relinearize):
    """A noisy point carries the linearization made at its predictor; with ``relinearize``
    the fold detector asks the context for one at the point itself for the two points around
    the fold, and locates the fold with those (here: exact, against predictors' biased by
    0.3 in A, which move the located fold off the parabola's top)."""
    from coarseframe.detect import DetectionContext
    from coarseframe.folds import FoldDetector

    def noisy(x, bias):
        point = on_parabola(x, sx=1e-3, sp=1e-3, sj=1e-3)
        return attrs.evolve(point, A=point.A + bias, eigenvalues=point.eigenvalues + [bias, 0])

    points = tuple(noisy(x, 0.3) for x in (X0 - 0.4, X0 - 0.1, X0 + 0.2))
    asked = []

    def at_itself(point):
        asked.append(point)
        return noisy(float(point.x[0]), 0.0)

    detector = FoldDetector(refinements=0, relinearize=relinearize)
    folds = detector.detect(DetectionContext(None, points, UNIT, 1e-12, lambda arc: None,
                                             linearizer=at_itself))
    assert len(folds) == 1 and len(asked) == (2 if relinearize else 0)
    unbiased = (points[0], *(noisy(x, 0.0) for x in (X0 - 0.1, X0 + 0.2)))
    reference = detector.detect(DetectionContext(None, unbiased, UNIT, 1e-12,
                                                 lambda arc: None))[0]
    assert abs(reference.p - P0) < abs(folds[0].p - P0) or relinearize
    assert (folds[0].p == pytest.approx(reference.p, abs=1e-12)) is relinearize


@pytest.mark.parametrize("bias", [0.6, 0.0])
@pytest.mark.parametrize("by_points", [True, False])
def test_a_noisy_fold_overtaken_by_its_points_is_fitted_to_them(bias, by_points):
    """Points on the parabola whose A is off by ``bias`` (a noisy point's linearization, made
    at its predictor): Hermite interpolation between the wide bracket's ends puts the fold
    below the top, 6 of its standard errors, and an extra point lies above it, beyond its
    noise; with ``refine_by_points`` the fold is then fitted to all the points around it
    (exact here, their (x, p) lying on the parabola) and covers the top. Unbiased, no point
    overtakes the location, which stays as refined."""
    from coarseframe.detect import DetectionContext
    from coarseframe.folds import FoldDetector

    def noisy(x):
        point = on_parabola(x, sx=1e-3, sp=1e-3, sj=1e-3)
        return attrs.evolve(point, A=point.A + bias, eigenvalues=point.eigenvalues + [bias, 0])

    on_hyperplane = _on_hyperplane(noisy)
    points = tuple(noisy(x) for x in (X0 - 0.6, X0 - 0.2, X0 + 0.5))
    detector = FoldDetector(refinements=3, relinearize=False, refine_by_points=by_points)
    (fold,) = detector.detect(DetectionContext(None, points, UNIT, 1e-12, on_hyperplane))
    z = (fold.p - P0) / fold.p_stderr
    if bias:
        assert (abs(z) < 1.0) is by_points and (abs(z) > 4.0) is not by_points
    else:
        other = FoldDetector(refinements=3, relinearize=False, refine_by_points=not by_points)
        (same,) = other.detect(DetectionContext(None, points, UNIT, 1e-12, on_hyperplane))
        assert (fold.p, fold.p_stderr) == (same.p, same.p_stderr) and abs(z) < 4.0


def test_an_exact_fold_is_refined_to_the_precision() -> None:
    """The fold detector stops refining an exact fold once its location moves by less than
    ``precision`` (relative, 1e-10), not the continuation's tolerance: on the cubic, the
    newton trace's two folds to 1e-14 of +-2/(3 sqrt 3) either way, in fewer coarse steps
    (328 against 334 measured)."""
    from coarseframe.run import Choice, TraceConfig, run_trace

    branches = [run_trace(TraceConfig(
        model="cubic", continuator="newton", seed=1, continuator_params={"p_range": (-1, 1)},
        detectors=[Choice("fold", {"precision": value})])) for value in (1e-10, 0.0)]
    for branch in branches:
        np.testing.assert_allclose(sorted(f.p for f in branch.folds),
                                   [-2 / (3 * math.sqrt(3)), 2 / (3 * math.sqrt(3))],
                                   atol=1e-14)
    assert branches[0].coarse_steps < branches[1].coarse_steps


@pytest.mark.parametrize("retry", [True, False])
def test_an_extra_point_the_chord_misses_is_solved_along_the_tangent(retry: bool) -> None:
    """Where the solve on the hyperplane across the bracket's chord fails (at a hairpin the
    corrector from the chord may run away: the m = 200 tubular reactor's feedback trace),
    ``tangent_retry`` solves the point by a continuation step from the bracket's left end
    along its tangent, and the refinement goes on: the fold to 1e-12; without it, the fold
    stays where the bracket's interpolation put it."""
    from coarseframe.detect import DetectionContext
    from coarseframe.folds import FoldDetector

    exact, arcs = _on_hyperplane(on_parabola), []

    def solve(arc: Arc) -> BranchPoint | None:
        arcs.append(arc)
        return None if len(arcs) == 1 else exact(arc)

    points = tuple(on_parabola(x) for x in (X0 - 0.6, X0 - 0.2, X0 + 0.5))
    (fold,) = FoldDetector(tangent_retry=retry).detect(
        DetectionContext(None, points, UNIT, 1e-12, solve))
    if retry:
        assert np.allclose(arcs[1].tangent, point_tangent(points[-2], UNIT, arcs[0].tangent))
        assert fold.p == pytest.approx(P0, abs=1e-12)
    else:
        assert len(arcs) == 1 and abs(fold.p - P0) > 1e-6


@pytest.mark.parametrize("reach", [True, False])
def test_an_unrefined_exact_folds_error_bar_holds_the_interpolations_reach(reach: bool) -> None:
    """Where the simulator fails at the first extra point, an exact fold stays where the
    Hermite interpolation put it, beyond the bracket's points: its error bar holds that
    distance in p from the nearer end (``unrefined_reach``), not 0 (an exact model's noise);
    the failure refutes nothing (no extra point could be found)."""
    from coarseframe.detect import DetectionContext
    from coarseframe.errors import SimulatorError
    from coarseframe.folds import FoldDetector

    def solve(arc: Arc) -> BranchPoint | None:
        raise SimulatorError("the simulator blew up")

    points = tuple(on_parabola(x) for x in (X0 - 0.6, X0 - 0.2, X0 + 0.5))
    context = DetectionContext(None, points, UNIT, 1e-12, solve)
    (fold,) = FoldDetector(unrefined_reach=reach).detect(context)
    assert context.failure is not None and context.refuted is None
    nearer = min(abs(fold.p - pt.p) for pt in points[-2:])
    assert fold.p_stderr == (pytest.approx(nearer) if reach else 0.0) and nearer > 0


def on_cubic(x: float, a: float) -> BranchPoint:
    """The branch point of p = x^3 - a x at x, with the A and B whose tangent is its slope
    (dp/dx = -(A - 1)/B with B = 1): folds at x = +-sqrt(a / 3) where a > 0."""
    A = 1 - (3 * x**2 - a)
    return BranchPoint(x=[x], x_stderr=[0.0], p=x**3 - a * x, p_stderr=0.0,
                       eigenvalues=[[A, 0.0]], stable=abs(A) < 1, coarse_steps=1, A=[[A]],
                       B=[1.0])


@pytest.mark.parametrize("scaling", [UNIT, SKEWED], ids=["unit", "skewed"])
def test_a_pair_of_folds_inside_a_step_is_seen(scaling: Scaling) -> None:
    """Between x = -0.3 and 0.5 on p = x^3 - a x both ends have dp/dx > 0: with a = 0.01
    p turns twice in between (folds at x = +-0.058), which the cubic Hermite curve in the
    position along the chord holds exactly, p running back around x = 0 (u = 0.375); not
    with a = 0 (an inflection, no fold) or a < 0, nor where the folds lie outside the step,
    nor across a single fold. A point solved there confirms it by its tangent."""
    from coarseframe.folds import hairpin, turns_back

    assert hairpin(on_cubic(-0.3, 0.01), on_cubic(0.5, 0.01), scaling) == pytest.approx(0.375)
    assert hairpin(on_cubic(-0.05, 1e-4), on_cubic(0.02, 1e-4), scaling) == pytest.approx(
        0.05 / 0.07)
    assert hairpin(on_cubic(-0.3, 0.0), on_cubic(0.5, 0.0), scaling) is None
    assert hairpin(on_cubic(-0.3, -0.01), on_cubic(0.5, -0.01), scaling) is None
    assert hairpin(on_cubic(0.1, 0.01), on_cubic(0.5, 0.01), scaling) is None
    assert hairpin(on_cubic(-0.3, 0.01), on_cubic(0.0, 0.01), scaling) is None
    ends = on_cubic(-0.3, 0.01), on_cubic(0.5, 0.01)
    assert turns_back(ends[0], on_cubic(0.0, 0.01), ends[1], scaling)
    assert not turns_back(ends[0], on_cubic(0.1, 0.01), ends[1], scaling)


def test_an_extra_point_beyond_the_bracket_is_solved_again_on_the_chord() -> None:
    """On the parabola p = P0 - C (x - X0)^2, from x = X0 + 0.2 towards X0 + 2 the branch
    curves away from the left end's tangent: a step along it, 0.9 of the chord's length,
    lands beyond the right end. With ``inner_points`` (the continuation's default) the
    point is solved again on the chord's hyperplane, inside."""
    from coarseframe.detect import DetectionContext

    left, right = on_parabola(X0 + 0.2), on_parabola(X0 + 2.0)
    found = {}
    for inner in (False, True):
        context = DetectionContext(None, (), UNIT, 1e-12, _on_hyperplane(on_parabola),
                                   inner_points=inner)
        found[inner] = context.solve_between(left, right, 0.9).x[0] - X0
    assert found[False] > 2.0
    assert 0.2 < found[True] < 2.0
