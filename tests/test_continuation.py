"""Continuation on the shipped models against the analytic branch of equation (7)."""

from __future__ import annotations

import json
import math

import attrs
import numpy as np

from coarseframe import serialize
import pytest
from exact_models import Deterministic
from scipy.optimize import brentq

from coarseframe import CoarseTimestepper, InputError, Registry
from coarseframe.continuation import ContinuationConfig, Stages, describe_point, paper_step
from coarseframe.continuators import FeedbackContinuator, NewtonContinuator, Start
from coarseframe.jacobian import FiniteDifference
from coarseframe.log.replay import ReplayTimestepper
from coarseframe.design import DiscreteLQR, PolePlacement
from coarseframe.feedback import FeedbackCorrector
from coarseframe.observe import Broadcast, Collect
from coarseframe.results import Branch
from coarseframe.steady import relax

FOLDS_KR = (26.020412504, 3.959587496)


def assert_on_the_ode_curve(ode, branch, sigmas=4.0):
    """Every point solves the mean-field steady-state equation within its error bars (the
    joint covariance of (x, p) propagated through the equation's gradient)."""
    for point in branch.points:
        theta, kr = point.x[0], point.p
        residual = float(ode.rate(theta, kr))
        gradient = np.array([float(ode.rate_dtheta(theta, kr)), float(ode.rate_dkr(theta))])
        error = float(np.sqrt(gradient @ point.z_covariance @ gradient))
        assert abs(residual) <= sigmas * error, (theta, kr, residual, error)


@pytest.mark.parametrize("continuator", [FeedbackContinuator, NewtonContinuator])
def test_ode_whole_s_curve_both_folds(ode, continuator):
    branch = continuator(p_range=(2.0, 30.0)).trace(CoarseTimestepper(ode))
    assert branch.stop_reason == "p_range"
    assert branch.points[0].p == pytest.approx(2.0) and branch.points[-1].p > 29.9
    assert [f.p for f in branch.folds] == pytest.approx(FOLDS_KR, rel=1e-6)
    for point in branch.points:
        theta, kr = point.x[0], point.p
        assert abs(ode.time_T_map(theta, kr) - theta) <= 1e-9
        assert point.stable == bool(ode.rate_dtheta(theta, kr) < 0)
    thetas = np.array([pt.x[0] for pt in branch.points])
    middle = (thetas > 0.51) & (thetas < 0.979)
    assert middle.sum() >= 5 and not any(pt.stable for pt, m in zip(branch.points, middle) if m)
    assert all(pt.stable for pt, m in zip(branch.points, thetas) if m > 0.981 or m < 0.5)


def test_ode_traced_the_other_way_round(ode):
    """From the lower branch at kr = 10 downwards: lower fold, middle branch, and into the
    upper fold from the unstable side, where the scales of the middle branch make it sharp."""
    branch = FeedbackContinuator(p_range=(2.0, 30.0)).trace(
        CoarseTimestepper(ode), Start.at_parameter(10.0, direction=-1))
    assert branch.stop_reason == "p_range"
    assert [f.p for f in branch.folds] == pytest.approx(FOLDS_KR[::-1], rel=1e-6)


@pytest.mark.slow
def test_kmc_reduced_size_feedback_traces_the_s_curve(ode, kmc_factory):
    """40,000 sites x 100 realizations: same S-curve, folds covered by 4 sigma with error bars
    under 3% (the upper fold's are 1-2% at this size: B ~ -5e-5 there)."""
    phi = CoarseTimestepper(kmc_factory(sites=40_000), seed=11)
    with phi:
        branch = FeedbackContinuator(p_range=(2.0, 30.0)).trace(phi)
    assert branch.stop_reason == "p_range"
    assert len(branch.folds) == 2
    for fold, exact in zip(branch.folds, FOLDS_KR, strict=True):
        assert fold.p_stderr < 0.03 * exact
        assert abs(fold.p - exact) <= 4 * fold.p_stderr
    assert_on_the_ode_curve(ode, branch)
    assert not all(pt.stable for pt in branch.points)
    # 10 before log format 9; its confirming coarse step at each noisy point (verify_points)
    # costs one more per point, and this trace's retries a little more: 11.06 measured
    assert np.mean([pt.coarse_steps for pt in branch.points[2:]]) <= 12


def test_too_large_a_step_is_rejected_not_taken_on_another_branch(ode):
    """A huge step from just before the upper fold: the corrector must not land elsewhere."""
    start = Start.from_points([ode.steady_states(25.0)[1]], 25.0,
                              [ode.steady_states(25.6)[1]], 25.6)
    seen = Collect()
    continuator = NewtonContinuator(step=40.0, step_max=40.0, max_points=6)
    branch = continuator.trace(CoarseTimestepper(ode), start, observers=[seen])
    decisions = seen.of("branch_point")
    assert any(not d.accepted for d in decisions)
    assert decisions[2].accepted is False  # the first attempt overshoots
    thetas = [pt.x[0] for pt in branch.points]
    assert np.all(np.abs(np.diff(thetas)) < 0.02)  # each point a neighbour of the last
    assert branch.rejected_steps == sum(not d.accepted for d in decisions)


def test_stop_reasons(ode):
    phi = CoarseTimestepper(ode)
    assert NewtonContinuator(max_points=5).trace(phi, Start.at_parameter(2.0)).stop_reason \
        == "max_points"
    # three iterations are too few for the windowed rule to settle on the ODE (the exact
    # rule, settle_once, often needs no more)
    stuck = NewtonContinuator(max_iterations=3, step_min=0.3, settle_once=False)
    branch = stuck.trace(phi, Start.at_parameter(2.0))
    assert branch.stop_reason == "step_underflow" and len(branch.points) == 2
    assert branch.rejected_steps >= 1


@attrs.frozen
class Failing:
    """The ODE, failing after ``after`` coarse steps (a crashing simulator)."""

    inner: object
    after: int
    calls: list = attrs.field(factory=list)

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def lift(self, x, p, rng):
        return self.inner.lift(x, p, rng)

    def evolve(self, state, p, horizon, rng):
        self.calls.append(1)
        if len(self.calls) > self.after:
            raise RuntimeError("simulator crashed")
        return self.inner.evolve(state, p, horizon, rng)

    def restrict(self, state):
        return self.inner.restrict(state)


def test_a_failing_simulator_stops_the_trace_and_keeps_the_points(ode):
    phi = CoarseTimestepper(Failing(ode, after=300))
    branch = NewtonContinuator(p_range=(2.0, 30.0)).trace(phi)
    assert branch.stop_reason == "simulator_error"
    assert len(branch.points) > 3
    for point in branch.points:
        assert abs(ode.time_T_map(point.x[0], point.p) - point.x[0]) <= 1e-9


@attrs.frozen
class FailingOnce(Failing):
    """The ODE, failing once, at its coarse step ``after + 1`` (a transient crash)."""

    def evolve(self, state, p, horizon, rng):
        self.calls.append(1)
        if len(self.calls) == self.after + 1:
            raise RuntimeError("simulator crashed")
        return self.inner.evolve(state, p, horizon, rng)


@attrs.frozen
class FailingOnceAbove(Failing):
    """The ODE, failing once, at its first coarse step with p above ``after`` (a transient
    crash where the trace is stepping, not where a detector is solving)."""

    def evolve(self, state, p, horizon, rng):
        if p > self.after and not self.calls:
            self.calls.append(1)
            raise RuntimeError("simulator crashed")
        return self.inner.evolve(state, p, horizon, rng)


@pytest.mark.parametrize("continuator", [FeedbackContinuator, NewtonContinuator])
def test_a_failed_step_is_retried_smaller_and_replays(ode, continuator):
    whole = continuator(p_range=(2.0, 30.0)).trace(CoarseTimestepper(ode))
    collect = Collect()
    phi = CoarseTimestepper(FailingOnceAbove(ode, after=10), observers=[collect])
    branch = continuator(p_range=(2.0, 30.0)).trace(phi, observers=[collect], name="ode")
    assert branch.stop_reason == "p_range"
    failed = collect.of("failed_step")
    assert len(failed) == 1 and "simulator crashed" in failed[0].message
    assert [pt.p for pt in branch.folds] == pytest.approx([pt.p for pt in whole.folds],
                                                          rel=1e-8)
    rejected = [d for d in collect.of("branch_point") if not d.accepted]
    assert any(d.reason.startswith("the simulator failed") for d in rejected)
    replay = ReplayTimestepper(ode, collect.of("coarse_step"), failed, seed=phi.entropy)
    assert continuator(p_range=(2.0, 30.0)).trace(replay, name="ode") == branch
    assert replay.served == len(collect.of("coarse_step"))


def test_failure_retries_zero_stops_at_the_first_failure(ode):
    phi = CoarseTimestepper(FailingOnce(ode, after=200))
    branch = NewtonContinuator(p_range=(2.0, 30.0), failure_retries=0).trace(phi)
    assert branch.stop_reason == "simulator_error"


def test_branch_json_round_trip_and_schema(ode):
    branch = NewtonContinuator(max_points=8).trace(CoarseTimestepper(ode), Start.at_parameter(3.0))
    data = json.loads(json.dumps(serialize.to_plain(branch)))
    assert serialize.from_plain(Branch, data) == branch
    assert {"model", "parameter", "points", "special_points", "stop_reason"} <= set(data)
    point = data["points"][3]
    assert {"x", "x_stderr", "p", "p_stderr", "eigenvalues", "stable", "coarse_steps"} <= set(point)
    assert len(point["eigenvalues"][0]) == 2


def test_the_papers_fig3_step_on_the_ode(ode):
    """From (0.4657, 3.985) and (0.4920, 3.9617), dS = 0.025, poles 0.93/0.91: the loop
    settles on the branch point of the paper's arclength condition, past the fold."""
    phi = CoarseTimestepper(ode)
    first, second = (describe_point(phi, [x], p, FiniteDifference(), Broadcast())[0]
                     for x, p in ((0.4657, 3.985), (0.4920, 3.9617)))
    corrector = FeedbackCorrector(PolePlacement(poles=(0.93, 0.91)), fast=0.0, noise_budget=None)
    correction, arc, _ = paper_step(phi, first, second, 0.025,
                                    Stages(FiniteDifference(), corrector),
                                    ContinuationConfig(max_iterations=600))
    assert arc.a.tolist() == pytest.approx([1.052]) and arc.beta == pytest.approx(-0.932)
    condition = lambda t: (arc.a[0] * (t - 0.4920) + arc.beta * (ode.steady_kr(t) - 3.9617)
                           - 0.025)
    theta = brentq(condition, 0.505, 0.54)
    assert correction.success
    assert correction.z[0] == pytest.approx(theta, abs=1e-8)
    assert correction.z[1] == pytest.approx(float(ode.steady_kr(theta)), abs=1e-8)
    assert theta == pytest.approx(0.5157, abs=5e-4)  # the paper's theta*
    assert correction.iterations > 20  # poles near 1: a slow loop, as in the paper's Fig. 4


def test_bad_continuation_parameters_are_named(registry):
    with pytest.raises(InputError, match=r"p_range = \(5.0, 1.0\) must have lo < hi"):
        registry.create("continuator", "feedback", p_range=(5, 1))
    with pytest.raises(InputError, match=r"poles = 1.5 is outside the accepted range"):
        registry.create("continuator", "feedback", poles=(1.5, 0.2))
    with pytest.raises(InputError, match="max_turn = 120"):
        registry.create("continuator", "newton", max_turn=120)
    with pytest.raises(InputError, match="no designer named 'magic'; available: .*dlqr, .*"
                                         "pole-placement"):
        registry.create("continuator", "feedback", designer="magic")
    with pytest.raises(InputError, match="designer 'dlqr' is a registry name: build the "
                                         r"continuator with Registry.create"):
        FeedbackContinuator(designer="dlqr")
    with pytest.raises(InputError, match="poles configure the default designer"):
        FeedbackContinuator(designer=DiscreteLQR(), poles=(0.1, 0.05))


def test_weak_authority_design_keeps_stable_modes_in_place():
    """The NO upper branch: A = 0.62 stable, B = -4.5e-5 barely resolved. Placing the state's
    mode there needs gains ~ 1/B that turn noise into wild parameter moves; the designer
    then places only the integrator and leaves the stable mode where it is."""
    from coarseframe.arc import Arc, Scaling

    scaling = Scaling(np.array([4e-4, 0.3]))
    arc = Arc(np.array([0.99 / 4e-4, 2.3 / 0.3]), np.array([-0.2, 0.98]), 1.0, scaling)
    A, B = np.array([[0.62]]), np.array([-4.5e-5 * 0.3 / 4e-4])
    noise = np.array([1e-5 / 4e-4])
    budgeted = FeedbackCorrector(PolePlacement(poles=(0.05, 0.02)))
    design = budgeted._design(A, B, arc, noise, Broadcast())
    assert np.abs(design.k1 * noise).max() <= 0.25
    assert sorted(np.round(design.closed_loop_poles[:, 0], 6)) == [0.05, 0.62]
    unbudgeted = FeedbackCorrector(PolePlacement(poles=(0.05, 0.02)), noise_budget=None)
    forced = unbudgeted._design(A, B, arc, noise, Broadcast())
    assert sorted(np.round(forced.closed_loop_poles[:, 0], 6)) == [0.02, 0.05]
    assert np.abs(forced.k1 * noise).max() > 0.25


def test_a_failed_design_is_redone_on_the_modes_that_must_move():
    """Two slow modes at the same multiplier (a symmetric pair of a chain's modes): one input
    cannot place them apart, so the design of every mode with |mu| >= fast fails. With
    ``must_move_fallback`` it is redone on fewer modes, here the integrator alone, and the
    two keep their place; without, the failure stands."""
    from coarseframe.arc import Arc, Scaling
    from coarseframe.errors import ControllabilityError

    arc = Arc(np.zeros(3), np.array([0.3, -0.4, 0.866]), 0.5, Scaling(np.ones(3)))
    A, B = np.diag([0.7, 0.7]), np.array([0.4, -0.9])
    fallback = FeedbackCorrector(PolePlacement(poles=(0.05, 0.02)), must_move_fallback=True)
    design = fallback._design(A, B, arc, np.zeros(2), Broadcast())
    assert sorted(np.round(design.closed_loop_poles[:, 0], 9)) == [0.05, 0.7, 0.7]
    with pytest.raises(ControllabilityError):
        FeedbackCorrector(PolePlacement(poles=(0.05, 0.02)))._design(A, B, arc, np.zeros(2),
                                                                     Broadcast())


def test_the_default_start_runs_through_a_slow_transient(registry):
    """Schlögl's mean field at k3 = 40 from the middle of its bounds (x = 750) creeps past the
    ghost of the vanished upper states and speeds up; with growing horizons the start reaches
    the one stable state. Without them it does too, at the model's horizon: the differences
    grow past the ghost, but stay below the first ones, so that is not moving away."""
    model = registry.create("timestepper", "schlogl-ode")
    phi = CoarseTimestepper(model)
    points, _ = Start.at_parameter(40.0).build(phi, FiniteDifference(), Broadcast(), 40.0)
    exact = model.steady_states(40.0)
    assert len(exact) == 1 and points[0].x[0] == pytest.approx(exact[0], rel=1e-9)
    assert points[0].coarse_steps < 60
    slow = relax(phi, [750.0], 40.0)
    assert slow.success and slow.x[0] == pytest.approx(exact[0], rel=1e-9)


@pytest.mark.parametrize("name", ["schlogl-ode", "cubic"])
@pytest.mark.parametrize("continuator", ["feedback", "newton"])
def test_cubic_s_curves_are_traced_through_both_folds_with_defaults(registry, name, continuator):
    """Models the defaults were not developed on (O(100) states and parameter; O(1)):
    default start, whole range, both folds to 1e-9. After a step across a fold the secant
    cuts across the turn; exact models judge the next step from the tangent at the point."""
    model = registry.create("timestepper", name)
    branch = registry.create("continuator", continuator,
                             p_range=model.trace_range).trace(CoarseTimestepper(model))
    assert branch.stop_reason == "p_range"
    found = sorted(fold.p for fold in branch.folds)
    assert found == pytest.approx(sorted(p for _, p in model.folds()), rel=1e-9)


def test_feedback_on_an_exact_model_finishes_with_verified_newton_steps(registry):
    """The cubic S-curve from the default start through both folds: with the defaults the
    feedback loop steps to its one-step estimate wherever its model has been checked
    (``finish``) and fits that model to several secants (``secant_memory``), at most 10
    coarse steps per point; the closed loop alone (their format-4 values) takes over 15."""
    model = registry.create("timestepper", "cubic")
    per_point = {}
    for options in ({}, {"finish": 0.0, "secant_memory": 1}):
        branch = registry.create("continuator", "feedback", p_range=model.trace_range,
                                 **options).trace(CoarseTimestepper(model))
        assert branch.stop_reason == "p_range"
        assert sorted(f.p for f in branch.folds) == pytest.approx(
            sorted(p for _, p in model.folds()), rel=1e-9)
        per_point[bool(options)] = branch.coarse_steps / len(branch.points)
    assert per_point[False] <= 10 < 15 < per_point[True]


def test_an_iterate_far_from_its_arc_ends_the_correction(ode):
    """A corrector whose iterate strays ``runaway`` (scaled) units from the predictor has left
    the arc: with an unbounded parameter it would run on while the state is clipped."""
    from coarseframe.arc import Arc, Scaling
    from coarseframe.correct import CorrectorRun, linear_model

    phi = CoarseTimestepper(ode)
    model = linear_model(FiniteDifference(), phi, np.array([0.5]), 10.0, Broadcast())
    arc = Arc(np.array([0.5, 10.0]), np.array([0.0, 1.0]), 0.5, Scaling(np.ones(2)))
    rule = ContinuationConfig(runaway=10.0).rule
    track = CorrectorRun(phi, arc, model, rule, Broadcast())
    assert track.out_of_range(arc.predictor + np.array([0.0, 9.0])) is None
    assert "ran away from the arc" in track.out_of_range(arc.predictor + np.array([0.0, 11.0]))
    assert "left its range" in track.out_of_range(np.array([0.5, 2e4]))


def test_a_loop_settled_outside_the_state_bounds_finds_no_point(ode):
    """Iterates are simulated clipped into the coarse bounds, so a noisy loop's average may
    settle outside them: beyond 3 standard errors that is no branch point (a detector's
    solve linearized there, and the estimator refused the state), within them it is moved
    inside."""
    from coarseframe.arc import Arc, Scaling
    from coarseframe.correct import CorrectorRun, linear_model
    from coarseframe.settle import Settled

    phi = CoarseTimestepper(ode)
    model = linear_model(FiniteDifference(), phi, np.array([0.5]), 10.0, Broadcast())
    arc = Arc(np.array([0.5, 10.0]), np.array([0.0, 1.0]), 0.5, Scaling(np.ones(2)))
    track = CorrectorRun(phi, arc, model, ContinuationConfig().rule, Broadcast())
    covariance = np.diag([0.01**2, 0.0])
    outside = track.success(Settled(np.array([-0.05, 10.5]), covariance))
    assert not outside.success and "theta = -0.05, outside its range [0, 1]" in outside.message
    near = track.success(Settled(np.array([1.02, 10.5]), covariance))
    assert near.success and near.z == pytest.approx([1.0, 10.5])


def test_a_loop_settled_outside_the_parameter_bounds_finds_no_point(ode):
    """A noisy loop's estimate can extrapolate p beyond its bounds while every iterate stays
    inside: that is no branch point, and the failure asks for no fresh model (a fold
    detector's solve passed such a point on to be linearized, and the trace ended with the
    parameter's range error)."""
    from coarseframe.arc import Arc, Scaling
    from coarseframe.correct import CorrectorRun, linear_model
    from coarseframe.settle import Settled

    phi = CoarseTimestepper(ode)
    lo, hi = ode.parameter_bounds
    model = linear_model(FiniteDifference(), phi, np.array([0.5]), 10.0, Broadcast())
    arc = Arc(np.array([0.5, 10.0]), np.array([0.0, 1.0]), 0.5, Scaling(np.ones(2)))
    track = CorrectorRun(phi, arc, model, ContinuationConfig().rule, Broadcast())
    covariance = np.diag([0.01**2, 0.1**2])
    outside = track.success(Settled(np.array([0.5, lo - 25.0]), covariance))
    assert not outside.success and not outside.refresh
    assert "lies outside the parameter's bounds" in outside.message
    assert track.success(Settled(np.array([0.5, 10.5]), covariance)).success


def saturating(p):
    """min(p, 2.95), smoothed over 0.05: from the diagonal to flat."""
    return 2.95 - np.logaddexp(0.0, -20.0 * (p - 2.95)) / 20.0


@attrs.frozen
class Relaxing:
    """x relaxes towards ``steady(p)`` (rate 0.5), each of ``realizations`` with Gaussian
    noise ``noise`` per coarse step (none: an exact model)."""

    steady: object
    noise: float = 0.0
    realizations: int = 1
    coarse_names = ("x",)
    coarse_bounds = ((-10.0, 10.0),)
    parameter = "p"
    parameter_bounds = (-10.0, 10.0)
    parameter_default = 0.0
    horizon = 1.0

    @property
    def stochastic(self):
        return self.noise > 0

    def lift(self, x, p, rng):
        return np.array(x, dtype=float)

    def evolve(self, state, p, horizon, rng):
        steady = self.steady(p)
        relaxed = steady + (state - steady) * np.exp(-0.5 * horizon)
        return relaxed + self.noise * rng.standard_normal(1) if self.noise else relaxed

    def restrict(self, state):
        return np.array(state, dtype=float)


@pytest.mark.parametrize("continuator", [FeedbackContinuator, NewtonContinuator])
def test_a_point_settled_beyond_the_end_of_p_range_ends_the_trace(continuator):
    """A branch bending from the diagonal to flat just before the window's end: the
    hyperplane of a predictor that stops at p = 3 meets it beyond 3. The point is a branch
    point and is kept, but the trace stays in its window: no arc is taken from beyond it (a
    noisy secant there could point back, and the trace retraced the branch it came along)."""
    seen = Collect()
    branch = continuator(p_range=(0.0, 3.0)).trace(CoarseTimestepper(Relaxing(saturating)),
                                                   observers=[seen])
    assert branch.stop_reason == "p_range"
    assert branch.points[-1].p > 3.0 and all(pt.p <= 3.0 for pt in branch.points[:-1])
    assert "settled beyond the end of p_range" in seen.of("stop")[0].message


@pytest.mark.parametrize("retry", [True, False])
def test_a_rejected_step_is_retried_along_the_last_points_tangent(ode, retry):
    """With ``retry_along_tangent`` the tries after a rejection leave the last point along its
    branch tangent (the null vector of [A - I, B] there), unbent; without it they follow the
    secant, bent by the curvature."""
    from coarseframe.arc import tangent

    collect = Collect()
    FeedbackContinuator(p_range=(2.0, 30.0), retry_along_tangent=retry).trace(CoarseTimestepper(ode),
                                                         observers=[collect])
    decisions = collect.of("branch_point")
    points = {d.index: d.point for d in decisions if d.accepted}
    retries = [now for before, now in zip(decisions, decisions[1:])
               if not before.accepted and now.index == before.index]
    assert retries
    for retry_decision in retries:
        last = points[retry_decision.index - 1]
        move = retry_decision.predictor - np.append(last.x, last.p)
        direction = tangent(last.A, last.B)
        cosine = abs(move @ direction) / np.linalg.norm(move)
        assert bool(cosine == pytest.approx(1.0, abs=1e-9)) is retry


@attrs.frozen
class FailingWhenArmed(Failing):
    """The ODE, failing at its next coarse step once ``armed`` (then never again)."""

    armed: list = attrs.field(factory=list)

    def evolve(self, state, p, horizon, rng):
        if self.armed == [True]:
            self.armed.append(False)
            raise RuntimeError("simulator crashed")
        return self.inner.evolve(state, p, horizon, rng)


@pytest.mark.parametrize("retries", [True, False])
def test_a_failure_in_a_detectors_solve_is_retried_like_a_step(ode, retries, monkeypatch):
    """A simulator failure while the fold detector solves for its extra points counts as one
    of the failure_retries (``detector_retries``), and the trace goes on through both folds;
    without the option it ends the trace."""
    from coarseframe import continuation

    model = FailingWhenArmed(ode, after=0)
    solve = continuation._Driver.solve

    def armed_solve(self, arc):
        if not model.armed:  # the first solve a detector asks for meets the failure
            model.armed.append(True)
        return solve(self, arc)

    monkeypatch.setattr(continuation._Driver, "solve", armed_solve)
    collect = Collect()
    branch = NewtonContinuator(p_range=(2.0, 30.0), detector_retries=retries).trace(
        CoarseTimestepper(model, observers=[collect]), observers=[collect])
    assert len(collect.of("failed_step")) == 1
    if retries:
        assert branch.stop_reason == "p_range" and len(branch.folds) == 2
    else:
        assert branch.stop_reason == "simulator_error"


def test_a_point_its_noise_leaves_unresolved_is_refused():
    """A settled point whose standard error is more than ``max_point_noise`` of the scales
    (the norm over its coordinates) is refused: its secant would steer the next step."""
    from coarseframe.arc import Arc, Scaling
    from coarseframe.continuation import _judge
    from coarseframe.correct import Correction
    from coarseframe.results import BranchPoint

    arc = Arc(np.array([0.5, 10.0]), np.array([0.0, 1.0]), 1.0, Scaling(np.ones(2)))
    last = BranchPoint(x=[0.5], x_stderr=[0.01], p=10.0, p_stderr=0.0, eigenvalues=[[0.5, 0]],
                       stable=True, coarse_steps=1)

    def judged(stderr, **options):
        correction = Correction(True, "settled", 3, 3, np.array([0.5, 11.0]),
                                np.diag([stderr**2, stderr**2]))
        return _judge(correction, arc, last, ContinuationConfig(**options), tangent=False,
                      bounds=(0.0, 100.0))[0]

    assert judged(0.1) is None
    assert "not resolved: its standard error is 0.28" in judged(0.2)
    assert judged(0.2, max_point_noise=0.0) is None


def test_a_turn_is_allowed_the_noise_of_its_chord_not_of_its_step():
    """A loop that settled far along the arc's hyperplane has a long chord, which the same
    noise tilts less: its 79-degree turn is no longer put down to noise."""
    from coarseframe.arc import Arc, Scaling
    from coarseframe.continuation import _judge
    from coarseframe.correct import Correction
    from coarseframe.results import BranchPoint

    arc = Arc(np.array([0.5, 10.0]), np.array([0.0, 1.0]), 0.5, Scaling(np.ones(2)))
    last = BranchPoint(x=[0.5], x_stderr=[0.01], p=10.0, p_stderr=0.0, eigenvalues=[[0.5, 0]],
                       stable=True, coarse_steps=1)
    far = Correction(True, "settled", 3, 3, np.array([3.0, 10.5]), np.diag([0.1**2, 0.1**2]))
    verdict, _ = _judge(far, arc, last, ContinuationConfig(), tangent=False, bounds=(0, 100))
    assert verdict.startswith("branch turned by 79 degrees (max_turn 35 + 10 for noise)")
    before = ContinuationConfig(turn_noise_chord=False)
    assert _judge(far, arc, last, before, tangent=False, bounds=(0, 100))[0] is None


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_noisy_trace_over_a_hump_does_not_skip_along_its_hyperplane(seed):
    """Past the hump of sin(p) a long predictor's hyperplane meets the branch again far away
    (seed 1 settled at p = 4.64 from p = 2.04, skipping the rest of the window [0, 3]): the
    trace follows the branch to the window's end, every point on it within 4 sigma."""
    model = Relaxing(np.sin, noise=0.05, realizations=20)
    branch = FeedbackContinuator(p_range=(0.0, 3.0)).trace(CoarseTimestepper(model, seed=seed))
    assert branch.stop_reason == "p_range" and branch.points[-1].p < 3.2
    for point in branch.points:
        gradient = np.array([1.0, -np.cos(point.p)])
        error = float(np.sqrt(gradient @ point.z_covariance @ gradient))
        assert abs(point.x[0] - np.sin(point.p)) <= 4 * error


@pytest.mark.parametrize("reuse", [True, False])
def test_a_noisy_point_is_linearized_at_itself_once(kmc_factory, reuse):
    """The fold detector linearizes the points around a noisy fold at themselves, and a
    rejected step's retries ask for the last point's own linearization again: with
    ``reuse_point_linearizations`` the second ask takes the first's (2m + 3 coarse steps
    saved), without it this seed estimates at one point twice."""
    from collections import Counter

    from coarseframe.results import Linearization

    collect = Collect()
    kmc = kmc_factory(sites=40_000, realizations=50)
    FeedbackContinuator(p_range=(2.0, 30.0), max_points=24,
                        reuse_point_linearizations=reuse).trace(
        CoarseTimestepper(kmc, seed=1), observers=[collect])
    at = Counter((tuple(e.x), e.p) for e in collect.of("estimate")
                 if isinstance(e, Linearization))
    points = [d.point for d in collect.of("branch_point") if d.accepted]
    repeats = sum(at[(tuple(pt.x), pt.p)] > 1 for pt in points)
    assert (repeats == 0) is reuse and repeats <= 1


def test_lqr_designs_stochastic_loops_and_exact_ones_are_unchanged(registry):
    """``noisy_lqr`` (the default): a KMC trace's loops are designed by LQR, an exact model's
    by pole placement, its branch identical to the one traced with the option off."""
    cubic = registry.create("timestepper", "cubic")
    seen = Collect()
    lo, hi = cubic.trace_range
    branch = FeedbackContinuator(p_range=(lo, hi)).trace(CoarseTimestepper(cubic),
                                                         observers=[seen])
    assert seen.of("design") and {d.method for d in seen.of("design")} <= {"place", "acker",
                                                                             "place-slow"}
    off = FeedbackContinuator(p_range=(lo, hi), noisy_lqr=False).trace(CoarseTimestepper(cubic))
    assert off == branch and len(branch.folds) == 2
    kmc = registry.create("timestepper", "no-oxidation-kmc", sites=2500, realizations=20)
    noisy = Collect()
    with CoarseTimestepper(kmc, seed=3) as phi:
        FeedbackContinuator(max_points=4, p_range=(2.0, 30.0)).trace(phi, observers=[noisy])
    assert noisy.of("design") and {d.method for d in noisy.of("design")} == {"dlqr"}
    chosen = FeedbackContinuator(poles=(0.5, 0.4)).corrector()
    assert chosen.noisy_designer is None and chosen.for_noisy() is chosen


@attrs.define
class RefutingAbove:
    """A detector that refutes the newest point where p is above ``p`` (``times`` times at
    most), and otherwise reports a fake special point at every point it sees."""

    p: float
    times: int = 1
    refuted: list[float] = attrs.field(factory=list)

    def detect(self, context):
        from coarseframe.results import SpecialPoint

        newest = context.points[-1]
        if newest.p > self.p and len(self.refuted) < self.times:
            self.refuted.append(newest.p)
            context.refute(f"refuted at {newest.p}")
        return [SpecialPoint(kind="seen", x=newest.x, x_stderr=np.zeros_like(newest.x),
                             p=newest.p, p_stderr=0.0, after=len(context.points) - 2,
                             detector="seen")]


@pytest.mark.parametrize("continuator", [FeedbackContinuator, NewtonContinuator])
def test_a_refuted_point_is_rejected_and_the_step_retried_shorter(ode, continuator):
    """A detector that refutes the newest point (``DetectionContext.refute``) makes the
    continuation reject it before it is accepted: the branch never holds it, nor what the
    detectors found after it, the rejection gives the detector's reason, and the retry is a
    shorter step from the same point."""
    detector = RefutingAbove(10.0)
    seen = Collect()
    branch = continuator(p_range=(2.0, 30.0), detectors=(detector,)).trace(
        CoarseTimestepper(ode), observers=[seen])
    assert branch.stop_reason == "p_range" and len(detector.refuted) == 1
    assert detector.refuted[0] not in [pt.p for pt in branch.points]
    assert detector.refuted[0] not in [s.p for s in branch.special_points]
    assert len(branch.special_points) == len(branch.points) - 2  # one per accepted point
    decisions = seen.of("branch_point")
    refused = [i for i, d in enumerate(decisions) if d.reason.startswith("refuted at")]
    assert len(refused) == 1 and not decisions[refused[0]].accepted
    retry = decisions[refused[0] + 1]
    assert retry.index == decisions[refused[0]].index
    assert retry.step == pytest.approx(decisions[refused[0]].step * 0.5)


def test_at_the_smallest_step_a_refuted_point_is_kept(ode):
    """Where no shorter step is left (step * shrink < step_min), the refuted point is kept
    with what the detectors found: refutation alone never ends a trace."""
    detector = RefutingAbove(2.0, times=1_000)
    branch = NewtonContinuator(p_range=(2.0, 30.0), max_points=5, step=0.1, step_min=0.1,
                               detectors=(detector,)).trace(CoarseTimestepper(ode))
    assert branch.stop_reason == "max_points" and branch.rejected_steps == 0
    assert len(branch.special_points) == 3


class ExactMap(Deterministic):
    """Subclasses give the map, ``evolve``, and the coarse variables."""

    parameter = "p"
    horizon = 0.5


class UnreachableUnstableMode(ExactMap):
    """x' = p - x beside y' = y / 2, exactly: the branch (p, 0) at every p, its y mode
    unstable (multiplier e^(T/2)) and out of p's reach (dPhi/dp has no y part), as a
    uniformly actuated PDE's spatial modes are."""

    coarse_names = ("x", "y")
    coarse_bounds = ((-10.0, 10.0), (-10.0, 10.0))
    parameter_bounds = (-5.0, 5.0)
    parameter_default = -1.0

    def evolve(self, state, p, horizon, rng):
        x, y = state
        return np.array([p + (x - p) * np.exp(-horizon), y * np.exp(horizon / 2)])


@pytest.mark.parametrize("fallback", [True, False])
def test_a_point_the_parameter_cannot_stabilize_is_found_by_newton(fallback):
    """Where the parameter has no authority over an unstable mode, no feedback design
    exists: with ``newton_fallback`` (exact models) the arc's point is found by Newton steps
    on the same model and the trace runs through the window; without, every step's design
    fails and the trace ends at its start."""
    start = Start.from_points([-1.0, 0.0], -1.0, [-0.9, 0.0], -0.9)
    branch = FeedbackContinuator(p_range=(-1.0, 1.0), newton_fallback=fallback).trace(
        CoarseTimestepper(UnreachableUnstableMode()), start)
    if fallback:
        assert branch.stop_reason == "p_range" and branch.points[-1].p > 0.99
        for point in branch.points:
            assert point.x == pytest.approx([point.p, 0.0], abs=1e-9) and not point.stable
    else:
        assert branch.stop_reason == "step_underflow" and len(branch.points) == 2


class Isola(ExactMap):
    """The map x -> x + (1 - x^2 - p^2) / (5 (1 + x^2)): its fixed points are the circle
    x^2 + p^2 = 1, a closed branch with folds at p = +-1, stable where x > 0 (multiplier
    1 - 2x / (5 (1 + x^2))); kept within its coarse bounds far from the circle."""

    coarse_names = ("x",)
    coarse_bounds = ((-4.0, 4.0),)
    parameter_bounds = (-3.0, 3.0)
    parameter_default = 0.0

    def evolve(self, state, p, horizon, rng):
        return np.clip(state + (1 - state**2 - p**2) / (5 * (1 + state**2)), -4.0, 4.0)


@pytest.mark.parametrize("continuator", [FeedbackContinuator, NewtonContinuator])
def test_a_closed_branch_is_traced_once_round(continuator):
    """From (1, 0) on the isola: once round, both folds once each (exact), and the trace
    stops, reason closed, when a step passes back over its first point (``stop_closed``);
    without it the trace goes round again and reports each fold anew."""
    start = Start.from_points([1.0], 0.0, [math.sqrt(0.99)], 0.1)
    for closing in (True, False):
        branch = continuator(p_range=(-2.0, 2.0), stop_closed=closing, max_points=60).trace(
            CoarseTimestepper(Isola()), start)
        for point in branch.points:
            assert point.x[0] ** 2 + point.p**2 == pytest.approx(1.0, abs=1e-9)
        if closing:
            assert branch.stop_reason == "closed"
            assert sorted(f.p for f in branch.folds) == pytest.approx([-1.0, 1.0], abs=1e-9)
        else:
            assert branch.stop_reason == "max_points" and len(branch.folds) > 2
