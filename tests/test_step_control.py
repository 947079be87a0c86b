"""Step control and the linearization flow on exact models the defaults were not developed on.

``MixedScales`` is this file's own test model: the cubic normal form dy/dt = p + y - y^3
(folds at y = +-1/sqrt(3), p = -+2/(3 sqrt(3))) seen through two coarse variables of very
different size, X = 1000 y and Y = 1e-4 w with w relaxing fast towards y^2, and a parameter
``drive`` = 100 p. A norm or a floor that is not per coordinate collapses on Y or on X.
"""

from __future__ import annotations

import math

import attrs
import numpy as np
import pytest

from coarseframe import CoarseTimestepper, Registry
from coarseframe.arc import Arc, Scaling
from coarseframe.correct import CorrectorRun, linear_model
from coarseframe.jacobian import FiniteDifference
from coarseframe.observe import Broadcast
from coarseframe.results import BranchPoint
from coarseframe.settle import Iterate, SettleRule

X_SCALE, Y_SCALE, DRIVE_SCALE = 1e3, 1e-4, 100.0
RK4_STEP = 0.0025


@attrs.frozen
class MixedScales:
    """X = 1000 y, Y = 1e-4 w for dy/dt = p + y - y^3, dw/dt = -4 (w - y^2), drive = 100 p
    (classical RK4, steps of a fixed size whatever the state: the time-T map is smooth)."""

    T: float = 0.5
    drive: float = 0.0

    coarse_names = ("X", "Y")
    coarse_bounds = ((-2500.0, 2500.0), (-1e-4, 7e-4))
    parameter = "drive"
    parameter_bounds = (-500.0, 500.0)
    stochastic = False
    realizations = 1

    @property
    def parameter_default(self) -> float:
        return self.drive

    @property
    def horizon(self) -> float:
        return self.T

    def lift(self, x: np.ndarray, p: float, rng: np.random.Generator) -> np.ndarray:
        return np.array([x[0] / X_SCALE, x[1] / Y_SCALE])

    def evolve(self, state: np.ndarray, drive: float, horizon: float,
               rng: np.random.Generator) -> np.ndarray:
        p = drive / DRIVE_SCALE

        def rate(s: np.ndarray) -> np.ndarray:
            return np.array([p + s[0] - s[0] ** 3, -4.0 * (s[1] - s[0] ** 2)])

        steps = math.ceil(horizon / RK4_STEP)
        h = horizon / steps
        s = np.array(state, dtype=np.float64)
        for _ in range(steps):
            k1 = rate(s)
            k2 = rate(s + 0.5 * h * k1)
            k3 = rate(s + 0.5 * h * k2)
            k4 = rate(s + h * k3)
            s = s + h * (k1 + 2 * k2 + 2 * k3 + k4) / 6
        return s

    def restrict(self, state: np.ndarray) -> np.ndarray:
        return np.array([state[0] * X_SCALE, state[1] * Y_SCALE])

    @staticmethod
    def folds() -> list[float]:
        """The drives of the two folds (closed form), ascending."""
        p = 2 / (3 * math.sqrt(3))
        return [-DRIVE_SCALE * p, DRIVE_SCALE * p]


@pytest.mark.parametrize("continuator", ["feedback", "newton"])
def test_mixed_scales_s_curve_is_traced_through_both_folds_with_defaults(continuator):
    """Default start (simulated at the low end, from the middle of the bounds), default
    options: the whole range, both folds within 1e-6, every point a steady state."""
    model = MixedScales()
    branch = Registry().create("continuator", continuator, p_range=(-100.0, 100.0)).trace(
        CoarseTimestepper(model))
    assert branch.stop_reason == "p_range"
    assert sorted(f.p for f in branch.folds) == pytest.approx(model.folds(), rel=1e-6)
    phi = CoarseTimestepper(model)
    for point in branch.points:
        step = phi(point.x, point.p).mean
        assert np.all(np.abs(step - point.x) <= 1e-9 * (1 + np.abs(point.x)))
        y = point.x[0] / X_SCALE
        assert point.stable == bool(1 - 3 * y * y < 0)
        assert point.x[1] == pytest.approx(Y_SCALE * y * y, rel=1e-6)


@attrs.frozen
class NarrowNoisyCubic:
    """dy = (q + y - y^3) dt + 0.05 dW (Euler-Maruyama, 50 realizations), seen as X = 1e4 y
    with the parameter p = q / 100 accepted in [-0.02, 0.02]: a parameter whose whole range
    is narrower than 1, on a noisy model."""

    coarse_names = ("X",)
    coarse_bounds = ((-3e4, 3e4),)
    parameter = "p"
    parameter_bounds = (-0.02, 0.02)
    parameter_default = -0.01
    stochastic = True
    realizations = 50
    horizon = 0.5

    def lift(self, x, p, rng):
        return float(x[0]) / 1e4

    def evolve(self, y, p, horizon, rng):
        q, dt = 100 * p, horizon / 50
        for kick in 0.05 * math.sqrt(dt) * rng.standard_normal(50):
            y += (q + y - y**3) * dt + kick
        return y

    def restrict(self, y):
        return np.array([1e4 * y])


@pytest.mark.parametrize("continuator", ["feedback", "newton"])
def test_a_parameter_narrower_than_one_is_traced_with_defaults(continuator):
    """The default start's second point and the estimate's parameter step were fractions of
    max(1, |p|), both outside [-0.02, 0.02]; now of the window's width where that is less.
    Default start, default options: both folds (mean field: p = -+0.003849) within 4
    sigma of their error bars."""
    branch = Registry().create("continuator", continuator, p_range=(-0.01, 0.01)).trace(
        CoarseTimestepper(NarrowNoisyCubic(), seed=3))
    assert branch.stop_reason == "p_range" and len(branch.folds) == 2
    exact = 2 / (3 * math.sqrt(3)) / 100
    for fold in branch.folds:
        assert abs(abs(fold.p) - exact) <= 4 * fold.p_stderr


@pytest.mark.parametrize("continuator", ["feedback", "newton"])
def test_old_step_rules_are_recorded_options(continuator):
    """With chord, settle_once, forward_points and rms_distance off, a trace spends what the
    rules before them spent: a fresh central-difference estimate at every predictor and at
    every point; with them on (the defaults) the same branch costs fewer coarse steps."""
    model = Registry().create("timestepper", "cubic")
    old = dict(chord=False, settle_once=False, forward_points=False, rms_distance=False)
    registry = Registry()
    branches = [registry.create("continuator", continuator, p_range=model.trace_range,
                                **options).trace(CoarseTimestepper(model))
                for options in (old, {})]
    for branch in branches:
        assert sorted(f.p for f in branch.folds) == pytest.approx(
            sorted(p for _, p in model.folds()), rel=1e-9)
    then, now = branches
    assert all(pt.coarse_steps >= 2 * (2 * 2 + 1) for pt in then.points[2:])
    assert now.coarse_steps < then.coarse_steps


def _iterate(z, F, floor=1e-12):
    z = np.asarray(z, dtype=float)
    F = np.asarray(F, dtype=float)
    return Iterate(z=z, y=z[:-1] + F[:-1], y_stderr=np.full(z.size - 1, floor), g=F[-1],
                   g_noise=floor, noisy=False)


def test_exact_settling_once_needs_a_contraction_to_inside_the_floor():
    rule = SettleRule(once=True)
    J = np.array([[-0.5, 1.0], [0.6, 0.8]])
    far, near = _iterate([1.0, 2.0], [1e-6, 0.0]), _iterate([1.1, 2.1], [1e-10, 0.0])
    assert rule.settled([far], J) is None  # nothing to measure a contraction against
    settled = rule.settled([far, near], J)  # 1e-10 at rate 1e-4: 1e-14 next, inside
    assert settled is not None
    np.testing.assert_allclose(settled.z, near.z - np.linalg.solve(J, [1e-10, 0.0]))
    assert not settled.covariance.any()
    assert rule.settled([near, far], J) is None  # growing residuals
    slow = _iterate([1.1, 2.1], [3e-7, 0.0])  # rate 0.3: 1e-7 next, far outside
    assert rule.settled([far, slow], J) is None
    assert SettleRule().settled([far, near], J) is None  # the windowed rule wants three


def test_a_carried_model_is_updated_to_the_secant_of_each_move():
    """Broyden's rule: after an iteration the [A - I, B] rows reproduce the change of the
    residual over the last move exactly; an estimate at the predictor is left alone."""
    registry = Registry()
    model = registry.create("timestepper", "cubic")
    phi = CoarseTimestepper(model)
    points = []
    for x, p in ((-1.3247, -1.0), (-1.3129, -0.95)):
        x = float(model.steady_states(p)[0])
        points.append(BranchPoint(x=[x], x_stderr=[0.0], p=p, p_stderr=0.0,
                                  eigenvalues=np.zeros((1, 2)), stable=True, coarse_steps=0))
    arc = Arc.through(points, 0.7, Scaling.from_points(points, 4))
    predictor = arc.scaling.to_physical(arc.predictor)
    fresh = linear_model(FiniteDifference(), phi, predictor[:-1], float(predictor[-1]),
                         Broadcast())
    far = linear_model(FiniteDifference(), phi, points[0].x, points[0].p, Broadcast())
    carried = far.carried_to(fresh.base)
    assert carried.update and not fresh.update
    for chosen in (fresh, carried):
        run = CorrectorRun(phi, arc, chosen, SettleRule(once=True), Broadcast())
        first, _ = run.step(arc.predictor)
        moved = arc.predictor + np.array([1e-3, -2e-3])
        second, _ = run.step(moved)
        change = (second.y - second.z[:-1]) - (first.y - first.z[:-1])
        m = 1
        if chosen.update:
            np.testing.assert_allclose(run.J[:m] @ (moved - arc.predictor), change, rtol=1e-9)
        else:
            np.testing.assert_array_equal(run.J, chosen.jacobian(arc))


def test_a_multi_secant_model_reproduces_the_secant_from_its_origin_and_each_move():
    """secant_memory = 2 (the feedback continuator's default): the carried model is fitted at
    the first iterate to the secant from where it was estimated (the last point) to the
    predictor, and after a move to that secant and the move's at once (for m = 1 the whole
    [A - I, B] row). Broyden's rank-one rule (1) keeps only the last move's, and leaves the
    model alone at the first iterate."""
    registry = Registry()
    model = registry.create("timestepper", "cubic")
    phi = CoarseTimestepper(model)
    points = [BranchPoint(x=[float(model.steady_states(p)[0])], x_stderr=[0.0], p=p,
                          p_stderr=0.0, eigenvalues=np.zeros((1, 2)), stable=True,
                          coarse_steps=0) for p in (-1.0, -0.95)]
    arc = Arc.through(points, 0.7, Scaling.from_points(points, 4))
    predictor = arc.scaling.to_physical(arc.predictor)
    last = linear_model(FiniteDifference(), phi, points[1].x, points[1].p, Broadcast())
    carried = last.carried_to(phi(predictor[:-1], float(predictor[-1])))
    origin = arc.scaling.to_scaled(np.append(last.linearization.x, last.linearization.p))
    origin_residual = (last.linearization.base_mean - last.linearization.x) \
        / arc.scaling.scales[:-1]
    moved = arc.predictor + np.array([1e-3, -2e-3])
    for memory in (1, 2):
        run = CorrectorRun(phi, arc, carried, SettleRule(once=True), Broadcast(),
                           secant_memory=memory)
        first, _ = run.step(arc.predictor)
        from_origin = (first.y - first.z[:-1]) - origin_residual
        if memory == 1:
            np.testing.assert_array_equal(run.J, carried.jacobian(arc))
        second, _ = run.step(moved)
        change = (second.y - second.z[:-1]) - (first.y - first.z[:-1])
        np.testing.assert_allclose(run.J[:1] @ (moved - arc.predictor), change, rtol=1e-9)
        fits_origin = np.allclose(run.J[:1] @ (arc.predictor - origin), from_origin, rtol=1e-9)
        assert fits_origin == (memory == 2)


def test_rms_distances_leave_one_variable_alone_and_grow_with_m():
    def point(x, p):
        return BranchPoint(x=x, x_stderr=np.zeros(len(x)), p=p, p_stderr=0.0,
                           eigenvalues=np.zeros((len(x), 2)), stable=True, coarse_steps=0)

    one = [point([0.1 * k], 0.2 * k) for k in range(4)]
    np.testing.assert_array_equal(Scaling.from_points(one, 4, per_coordinate=True).scales,
                                  Scaling.from_points(one, 4).scales)
    many = [point([0.1 * k] * 7, 0.2 * k) for k in range(4)]
    np.testing.assert_allclose(Scaling.from_points(many, 4, per_coordinate=True).scales,
                               2 * Scaling.from_points(many, 4).scales)
