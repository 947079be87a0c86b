"""Pseudo-arclength geometry: scalings, the arc through known points, turn angles."""

from __future__ import annotations

import math

import attrs
import numpy as np
import pytest

from coarseframe.arc import Arc, Scaling, point_tangent, tangent
from coarseframe.results import BranchPoint


UNIT = Scaling(np.ones(2))


def point(x: float, p: float, stderr: float = 0.0) -> BranchPoint:
    return BranchPoint(x=[x], x_stderr=[stderr], p=p, p_stderr=stderr,
                       eigenvalues=np.empty((0, 2)), stable=True, coarse_steps=1)


SCALING = Scaling(np.array([0.01, 4.0]))


def test_scaled_and_physical_round_trip() -> None:
    z = np.array([0.4657, 3.985])
    np.testing.assert_array_equal(SCALING.to_scaled(z), [46.57, 3.985 / 4.0])
    np.testing.assert_allclose(SCALING.to_physical(SCALING.to_scaled(z)), z, rtol=1e-15)
    np.testing.assert_allclose(SCALING.to_scaled(SCALING.to_physical(z)), z, rtol=1e-15)


def test_scales_are_the_recent_spread_floored_by_noise() -> None:
    """Spread of the last three points; a coordinate that barely moves is measured in units of
    30 of its standard errors instead."""
    points = [point(0.90, 10.0, 1e-4), point(0.95, 12.0, 1e-4), point(0.951, 14.0, 1e-4),
              point(0.9511, 16.0, 1e-4)]
    np.testing.assert_allclose(Scaling.from_points(points, window=3).scales, [30e-4, 4.0])
    np.testing.assert_allclose(Scaling.from_points(points, window=3, noise=np.array([1e-3]))
                               .scales, [30e-3, 4.0])


def test_arc_on_a_line_predicts_along_it() -> None:
    """Two points on the line p = 3 + 2 x (physical): the secant is its direction, the
    predictor ``step`` ahead on it, and g measures distance along the secant."""
    scaling = Scaling(np.array([0.5, 2.0]))
    arc = Arc.through([point(0.1, 3.2), point(0.3, 3.6)], step=0.25, scaling=scaling)
    direction = np.array([0.2 / 0.5, 0.4 / 2.0]) / math.hypot(0.2 / 0.5, 0.4 / 2.0)
    np.testing.assert_allclose(arc.tangent, direction, rtol=1e-15)
    assert (arc.a[0], arc.beta) == (arc.tangent[0], arc.tangent[1])
    predicted = scaling.to_physical(arc.predictor)
    assert predicted[1] == pytest.approx(3 + 2 * predicted[0], abs=1e-14)
    assert arc.residual(arc.predictor) == pytest.approx(0.0, abs=1e-15)
    assert arc.residual(arc.z1) == pytest.approx(-0.25, abs=1e-15)
    off = arc.z1 + 0.7 * direction + 0.3 * np.array([-direction[1], direction[0]])
    assert arc.residual(off) == pytest.approx(0.7 - 0.25, abs=1e-15)  # the normal part is free


def test_three_collinear_points_predict_the_same_as_two() -> None:
    points = [point(0.1, 3.2), point(0.2, 3.4), point(0.3, 3.6)]
    bent = Arc.through(points, 0.25, SCALING).predictor
    straight = Arc.through(points[1:], 0.25, SCALING).predictor
    np.testing.assert_allclose(bent, straight, rtol=1e-12)


def test_curvature_bends_the_predictor_towards_a_circle() -> None:
    """Three points 0.1 rad apart on the unit circle: the bent predictor, a step of 0.1 on,
    lies on g = 0, and misses the circle by at most 0.5 h step / R (h the chord): half the
    secant's miss. The secant is the tangent at the last chord's midpoint, not at z1, and
    bending by the curvature does not undo that lag (it would take z1's tangent, t + h/2 k)."""
    unit = Scaling(np.ones(2))
    points = [point(math.cos(a), math.sin(a)) for a in (0.0, 0.1, 0.2)]
    arc = Arc.through(points, 0.1, unit)
    secant = arc.z1 + arc.step * arc.tangent
    assert arc.residual(arc.predictor) == pytest.approx(0.0, abs=1e-15)
    miss = abs(np.linalg.norm(arc.predictor) - 1)
    h = 2 * math.sin(0.05)
    assert miss < 1.05 * 0.5 * h * arc.step
    assert miss < 0.6 * abs(np.linalg.norm(secant) - 1)


@pytest.mark.parametrize("angle", [0.0, 0.3, math.pi / 2, 2.5])
def test_turn_angle_of_a_known_rotation(angle: float) -> None:
    arc = Arc.through([point(0.0, 0.0), point(3.0, 4.0)], 1.0, Scaling(np.ones(2)))
    t = arc.tangent
    normal = np.array([-t[1], t[0]])
    z = arc.z1 + 0.8 * (math.cos(angle) * t + math.sin(angle) * normal)
    assert arc.turn_angle(z) == pytest.approx(angle, abs=1e-7)


def test_turn_noise_is_the_combined_error_over_the_step() -> None:
    arc = Arc.through([point(0.0, 0.0), point(1.0, 0.0)], 0.5, Scaling(np.ones(2)))
    assert arc.turn_noise(np.array([0.03, 0.0]), np.array([0.0, 0.04])) == pytest.approx(0.1)


def test_tangent_is_the_null_vector_oriented_along_the_branch() -> None:
    """dp/dx = -(A - 1)/B for m = 1; point_tangent flips it to follow the chord."""
    A, B = np.array([[1.5]]), np.array([0.25])
    t = tangent(A, B)
    assert t[1] / t[0] == pytest.approx(-2.0) and np.linalg.norm(t) == pytest.approx(1.0)
    at = BranchPoint(x=[0.5], x_stderr=[0.0], p=1.0, p_stderr=0.0, eigenvalues=[[1.5, 0.0]],
                     stable=False, coarse_steps=1, A=A, A_stderr=[[0.0]], B=B, B_stderr=[0.0])
    for along in (np.array([1.0, -2.0]), np.array([-1.0, 2.0])):
        oriented = point_tangent(at, Scaling(np.ones(2)), along)
        assert oriented @ along > 0
    assert point_tangent(point(0.5, 1.0), Scaling(np.ones(2)), np.ones(2)) is None


def test_a_branch_that_came_back_over_its_first_point_has_closed() -> None:
    """Points round the unit circle (x, p) = (cos t, sin t): the chord that passes back over
    the first point, heading the way the branch left it, closes the branch; one that ends
    short of it does not, nor one that passes it heading the other way, nor one that passes
    a long way off."""
    from coarseframe.arc import returns_to_start

    def around(*angles: float) -> list[BranchPoint]:
        return [point(math.cos(t), math.sin(t)) for t in angles]

    lap = [0.0, 0.3, *np.linspace(0.8, 5.9, 8)]
    assert returns_to_start(around(*lap, 2 * math.pi + 0.2), UNIT)
    assert not returns_to_start(around(*lap, 6.2), UNIT)
    assert not returns_to_start(around(0.0, 0.3, 0.8, 0.5, 0.1, -0.2), UNIT)  # retraced
    assert not returns_to_start(around(*lap, 2 * math.pi + 0.2)[:3], UNIT)
    far = [*around(*lap), point(1.5, -0.1), point(1.5, 0.2)]
    assert not returns_to_start(far, UNIT)


def test_the_turn_between_tangents_is_the_arc_angle_of_a_circle() -> None:
    """On the circle (x, p) = (cos t, sin t) the tangents at t0 and t1 differ by t1 - t0,
    twice the angle between either and the chord; unknown tangents give None."""
    from coarseframe.arc import tangent_turn

    def on_circle(t: float) -> BranchPoint:
        return attrs.evolve(point(math.cos(t), math.sin(t)),
                            tangent=np.array([-math.sin(t), math.cos(t)]))

    for t0, t1 in ((0.0, 0.5), (1.0, 0.4), (2.0, 2.9)):
        assert tangent_turn(on_circle(t0), on_circle(t1), UNIT) == pytest.approx(
            math.degrees(abs(t1 - t0)))
    assert tangent_turn(point(0.0, 0.0), on_circle(0.3), UNIT) is None


def test_stretch_keeps_a_chord_physical_length_across_scales() -> None:
    from coarseframe.arc import stretch

    points = [point(0.0, 0.0), point(0.3, 0.4)]
    old, new = Scaling(np.array([1.0, 1.0])), Scaling(np.array([0.1, 0.1]))
    assert stretch(points, old, new) == pytest.approx(10.0)
    assert stretch(points, new, old) == pytest.approx(0.1)
    assert stretch([point(1.0, 1.0)] * 2, old, new) == 1.0
