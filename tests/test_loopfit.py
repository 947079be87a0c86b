"""The loop's coarse steps update a stochastic model's linearization (``loop_fit``)."""

from __future__ import annotations

import attrs
import numpy as np
import pytest

from coarseframe import CoarseTimestepper
from coarseframe.continuators import FeedbackContinuator, NewtonContinuator
from coarseframe.loopfit import LoopFit, absorb, change_rate, innovation_limit
from coarseframe.observe import Collect
from coarseframe.results import CoarseStep, Linearization, Seed

A_TRUE = np.array([[0.6, 0.2], [-0.1, 0.9]])
B_TRUE = np.array([0.3, -0.5])
C_TRUE = np.array([1.0, 2.0])  # Phi at the reference (0, 0) of the prior below


def prior(A: np.ndarray, B: np.ndarray, spread: float) -> Linearization:
    """An estimate at (0, 0) of the linear map, entries with standard error ``spread``."""
    n = A.size + B.size
    return Linearization(
        x=np.zeros(2), p=0.0, horizon=1.0, base_mean=C_TRUE.copy(),
        base_stderr=np.full(2, 0.01), A=A, A_stderr=np.full((2, 2), spread), B=B,
        B_stderr=np.full(2, spread), covariance=np.eye(n) * spread ** 2,
        h_x=np.full(2, 0.01), h_p=0.01, points=1, realizations=10, coarse_steps=4,
        method="finite-difference", seed=Seed(0, (0,)))


def measured(x: np.ndarray, p: float, noise: float, rng: np.random.Generator) -> CoarseStep:
    """A coarse step of the linear map with Gaussian noise of standard error ``noise``."""
    mean = C_TRUE + A_TRUE @ x + B_TRUE * p + rng.normal(0, noise, 2)
    return CoarseStep(x=x, p=p, horizon=1.0, mean=mean, stderr=np.full(2, noise),
                      samples=mean[None, :], seed=Seed(0, (1,)))


def test_the_update_is_the_weighted_least_squares_fit_with_the_prior():
    """Kalman updates, step by step, equal the batch weighted least squares of the prior (as
    pseudo-observations) and the steps: the same mean and covariance, per row."""
    rng = np.random.default_rng(1)
    lin = prior(A_TRUE + 0.3, B_TRUE - 0.2, 0.5)
    steps = [measured(rng.normal(0, 1, 2), float(rng.normal()), 0.05, rng) for _ in range(6)]
    fit = LoopFit.start(lin)
    for step in steps:
        fit = fit.updated(step)
    H = np.array([[1.0, *s.x, s.p] for s in steps])
    for i in range(2):
        prior_mean = np.array([lin.base_mean[i], *lin.A[i], lin.B[i]])
        prior_info = np.diag(1 / np.array([0.01, 0.5, 0.5, 0.5]) ** 2)
        info = prior_info + H.T @ H / 0.05 ** 2
        mean = np.linalg.solve(info, prior_info @ prior_mean
                               + H.T @ np.array([s.mean[i] for s in steps]) / 0.05 ** 2)
        assert fit.theta[i] == pytest.approx(mean, abs=1e-10)
        assert fit.covariance[i] == pytest.approx(np.linalg.inv(info), abs=1e-12)


def test_a_wrong_prior_converges_to_the_true_map_within_its_errors():
    rng = np.random.default_rng(2)
    fit = LoopFit.start(prior(A_TRUE + 0.5, B_TRUE + 0.5, 1.0))
    for _ in range(400):
        fit = fit.updated(measured(rng.normal(0, 1, 2), float(rng.normal()), 0.1, rng))
    lin = fit.linearization()
    assert np.all(np.abs(lin.A - A_TRUE) < 4 * lin.A_stderr)
    assert np.all(np.abs(lin.B - B_TRUE) < 4 * lin.B_stderr)
    assert np.all(lin.A_stderr < 0.01) and np.all(lin.B_stderr < 0.01)
    assert lin.coarse_steps == 0


def test_recentring_moves_the_reference_not_the_model():
    rng = np.random.default_rng(3)
    fit = LoopFit.start(prior(A_TRUE, B_TRUE, 0.2)).updated(
        measured(np.array([0.5, -0.2]), 0.3, 0.05, rng))
    moved = fit.recentred(np.array([1.0, 1.0]), -0.5)
    step = measured(np.array([0.2, 0.7]), 0.1, 0.05, rng)
    assert moved.surprise(step) == pytest.approx(fit.surprise(step))
    assert moved.theta[:, 0] == pytest.approx(C_TRUE + A_TRUE @ [1.0, 1.0] - 0.5 * B_TRUE,
                                              abs=0.2)
    assert moved.linearization().x == pytest.approx([1.0, 1.0])


def test_a_step_the_model_misses_grows_its_drift_just_enough_or_refuses_it():
    """A step within noise leaves the drift rate as it is; one the model misses grows it to
    the least that explains the step (its surprise at the limit); one too far for
    MAX_DRIFT_GROWTH leaves no fit."""
    rng = np.random.default_rng(4)
    fit = LoopFit.start(prior(A_TRUE, B_TRUE, 0.01))
    near = measured(np.array([1.0, 0.0]), 0.0, 0.01, rng)
    carried = fit.carried(near, 1.0)
    assert carried.drift == pytest.approx(fit.drift)
    assert carried.covariance[:, 1:, 1:] == pytest.approx(fit.covariance[:, 1:, 1:]
                                                          + fit.drift)
    off = attrs.evolve(near, mean=near.mean + np.array([0.1, 0.0]))
    grown = fit.carried(off, 1.0)
    assert np.all(grown.drift >= fit.drift) and np.any(grown.drift > fit.drift)
    assert grown.surprise(off) == pytest.approx(innovation_limit(2), rel=1e-6)
    assert fit.carried(attrs.evolve(near, mean=near.mean + 100.0), 1.0) is None
    assert fit.carried(attrs.evolve(near, mean=near.mean + 0.2), 0.0) is None
    assert fit.carried(attrs.evolve(near, horizon=2.0), 1.0) is None


def test_the_drift_includes_the_change_between_estimates():
    first = prior(A_TRUE, B_TRUE, 0.01)
    second = attrs.evolve(first, A=A_TRUE + 0.2, B=B_TRUE - 0.4)
    rate = change_rate(first, second, 2.0)
    assert rate == pytest.approx(np.array([[0.1, 0.1, 0.2], [0.1, 0.1, 0.2]]))
    assert change_rate(first, second, 0.0) is None
    fit = LoopFit.start(second, rate=rate)
    assert fit.drift[0] == pytest.approx(np.diag([0.01 ** 2 + 0.01, 0.01 ** 2 + 0.01,
                                                  0.01 ** 2 + 0.04]))


def test_absorb_flags_steps_the_model_does_not_explain():
    rng = np.random.default_rng(5)
    fit = LoopFit.start(prior(A_TRUE, B_TRUE, 0.01))
    steps = [measured(rng.normal(0, 0.1, 2), 0.0, 0.01, rng) for _ in range(3)]
    assert absorb(fit, steps)[1]
    wrong = LoopFit.start(prior(A_TRUE + 1.0, B_TRUE, 0.01))
    assert not absorb(wrong, steps)[1]
    assert absorb(fit, []) == (fit, True)


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason=(
    "known, open (issue 12): under log format 10's defaults a trace of seed 2 here accepts a "
    "point beyond the upper fold with loop_fit and without (feedback off: kr = 26.30 at "
    "theta = 0.975, 12 sigma off the mean-field curve; on: 4.9 sigma; newton on: 5.6): the "
    "loop settles on one-step estimates extrapolated 0.7-3.3 in kr from its iterates by a model "
    "made elsewhere, and the ghost's flow there, 1.5-1.7 noise units per coarse step, passes "
    "the one confirming step (verify_points); chained confirming steps (confirm_horizon) pass "
    "all four traces but are off by default, see benchmarks/loop_reuse.md"))
@pytest.mark.parametrize("continuator", [FeedbackContinuator, NewtonContinuator])
def test_a_kmc_trace_with_loop_fit_estimates_less_and_stays_on_the_curve(
        ode, kmc_factory, continuator):
    """At 10,000 sites x 50 realizations: with ``loop_fit`` fewer fresh estimates per point
    and fewer coarse steps, and every point within 4 of its standard errors of the
    mean-field curve, as without. (At 2,500 x 20 the error bars fail without it too.)"""
    estimates, steps = {}, {}
    for on in (False, True):
        collect = Collect()
        with CoarseTimestepper(kmc_factory(sites=10_000, realizations=50), seed=2) as phi:
            branch = continuator(p_range=(2.0, 30.0), max_points=16, loop_fit=on).trace(
                phi, observers=[collect])
        estimates[on] = sum(isinstance(e, Linearization) for e in collect.of("estimate")) \
            / len(branch.points)
        steps[on] = branch.coarse_steps
        assert len(branch.points) == 16
        for point in branch.points:
            theta, kr = point.x[0], point.p
            gradient = np.array([float(ode.rate_dtheta(theta, kr)),
                                 float(ode.rate_dkr(theta))])
            error = float(np.sqrt(gradient @ point.z_covariance @ gradient))
            assert abs(float(ode.rate(theta, kr))) <= 4 * error
    assert estimates[True] < 0.8 * estimates[False]
    assert steps[True] < steps[False]


def test_a_short_kmc_trace_carries_fitted_models_with_their_errors(kmc_factory):
    """8 points at 10,000 sites x 50: some arcs are steered by the carried, fitted model (no
    estimate there), and a point steered so carries that model, A and B updated by its loop
    (matching none of the estimates made) with finite, positive errors."""
    collect = Collect()
    with CoarseTimestepper(kmc_factory(sites=10_000, realizations=50), seed=2) as phi:
        branch = FeedbackContinuator(p_range=(2.0, 30.0), max_points=8, loop_fit=True).trace(
            phi, observers=[collect])
    estimated = [e.A for e in collect.of("estimate") if isinstance(e, Linearization)]
    fitted = [pt for pt in branch.points[2:]
              if not any(np.array_equal(pt.A, A) for A in estimated)]
    assert len(fitted) >= 2
    for point in fitted:
        assert np.all(np.isfinite(point.A_stderr)) and np.all(point.A_stderr > 0)
        assert np.all(np.isfinite(point.B_stderr)) and np.all(point.B_stderr > 0)
