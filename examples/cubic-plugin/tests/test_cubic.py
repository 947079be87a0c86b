"""The cubic-rate timesteppers against closed-form folds, quadrature and an independent
integrator; the Schlögl SSA against its mean field within its own standard error."""

import math

import numpy as np
import pytest
from coarseframe_cubic.model import CubicODE, SchloglODE, SchloglSSA
from scipy.integrate import quad, solve_ivp
from scipy.optimize import brentq

from coarseframe import CoarseTimestepper, Registry, make_plugin_manager
from coarseframe.errors import InputError
from coarseframe.testing import (
    assert_consistent_with,
    assert_stderr_scaling,
    assert_timestepper_conforms,
)


@pytest.mark.parametrize("model, x, p", [(CubicODE(), [0.3], 0.1), (SchloglODE(), [300.0], 200.0),
                                         (SchloglSSA(realizations=2), [300.0], 200.0)])
def test_conforms(model, x, p):
    assert_timestepper_conforms(model, x, p)


@pytest.mark.parametrize("a", [1.0, 0.03, 3.0])
def test_normal_form_folds_are_exact(a):
    root = math.sqrt(a / 3)
    expected = [(-root, 2 * a / 3 * root), (root, -2 * a / 3 * root)]
    np.testing.assert_allclose(CubicODE(a=a).folds(), expected, rtol=1e-14, atol=1e-16)


def test_schlogl_folds_are_exact():
    """For Gillespie's constants x = 300 ± 100 sqrt(2), k3 = 150 ∓ 200 sqrt(2)/3 (by hand:
    x = 300 + t with t^2 = 20000 turns k2 x^3 - k1 x^2 + k4 x into 150 - 2t/3)."""
    t = 100 * math.sqrt(2)
    expected = [(300 - t, 150 + 2 * t / 3), (300 + t, 150 - 2 * t / 3)]
    for model in (SchloglODE(), SchloglSSA()):
        np.testing.assert_allclose(model.folds(), expected, rtol=1e-13)


def test_folds_are_extrema_of_the_branch():
    """The fold formula against a numerical root of dp/dx (brentq, a different route)."""
    model = SchloglODE()
    slope = lambda x: 3 * model.k2 * x * x - 2 * model.k1 * x + model.k4  # noqa: E731
    numeric = [brentq(slope, 100, 300, xtol=1e-13), brentq(slope, 300, 600, xtol=1e-13)]
    np.testing.assert_allclose([x for x, _ in model.folds()], numeric, rtol=1e-13)


@pytest.mark.parametrize("model, p", [(CubicODE(), 0.0), (SchloglODE(), 200.0)])
def test_steady_states_are_fixed_points_with_exact_multipliers(model, p):
    states = model.steady_states(p)
    assert len(states) == 3
    for x in states:
        assert abs(model.time_T_map(x, p) - x) <= 1e-12 * max(1.0, abs(x))
        h = 1e-5 * max(1.0, abs(x))
        slope = (model.time_T_map(x + h, p) - model.time_T_map(x - h, p)) / (2 * h)
        assert slope == pytest.approx(math.exp(float(model.rate_dx(x)) * model.T), rel=1e-7)


@pytest.mark.parametrize("model, x, p", [
    (CubicODE(), 3.5, 0.2), (CubicODE(), 0.1, -0.5), (CubicODE(a=2.0), -0.3, 0.9),
    (SchloglODE(), 10.0, 200.0), (SchloglODE(), 1400.0, 60.0), (SchloglODE(), 240.0, 150.0)])
def test_time_map_matches_quadrature(model, x, p):
    """In 1-D the time to go from x to Phi_T(x) is the integral of dx/f: it must equal T. The
    residual in time, times the speed at the end point, is the error in x."""
    end = model.time_T_map(x, p)
    elapsed, quad_error = quad(lambda y: 1.0 / float(model.rate(y, p)), x, end,
                               epsabs=1e-14, epsrel=1e-13, limit=200)
    error_in_x = abs(elapsed - model.T) * abs(float(model.rate(end, p)))
    assert error_in_x <= 1e-11 * max(1.0, abs(end))


@pytest.mark.parametrize("model, x, p", [(CubicODE(), -3.9, 0.3), (SchloglODE(), 700.0, 100.0),
                                         (SchloglODE(), 0.0, 250.0)])
def test_time_map_matches_fine_solve_ivp(model, x, p):
    reference = solve_ivp(lambda _t, y: model.rate(y, p), (0, model.T), [x], method="DOP853",
                          rtol=1e-13, atol=1e-12).y[0, -1]
    assert model.time_T_map(x, p) == pytest.approx(reference, rel=1e-12, abs=1e-11)


@pytest.mark.slow
def test_ssa_mean_matches_mean_field():
    """At volume 100 the O(1/V) drift corrections (k1 x / V, f'' var / 2) are below 0.1 in x,
    a third of the standard error with 200 realizations: the 4.5-sigma check is meaningful."""
    model = SchloglSSA(volume=100.0, realizations=200)
    assert_consistent_with(model, SchloglODE(), [([80.0], 60.0), ([300.0], 200.0),
                                                 ([560.0], 250.0)], seed=1, executor="serial")


@pytest.mark.slow
def test_ssa_stderr_scaling():
    assert_stderr_scaling(lambda v: SchloglSSA(volume=v, realizations=60), [10, 40], [300.0],
                          150.0, seed=2, executor="serial")


def test_ssa_at_the_default_scale_stays_near_a_stable_state():
    """V = 10 (the default): one coarse step from the upper stable state at k3 = 200 stays
    within 4.5 standard errors of it (stderr ~1.4; the O(1/V) drift corrections move the mean
    by ~0.5 at most, a third of it)."""
    model = SchloglSSA()
    upper = model.steady_states(200.0)[-1]
    with CoarseTimestepper(model, seed=3, executor="serial") as phi:
        step = phi([upper], 200.0)
    assert abs(step.mean[0] - upper) <= 4.5 * step.stderr[0]


def test_bad_parameters_name_the_range():
    with pytest.raises(InputError, match=r"a = 0 is outside the accepted range \(0"):
        CubicODE(a=0)
    with pytest.raises(InputError, match="volume"):
        SchloglSSA(volume=-1)


def test_plugin_registers_its_timesteppers():
    import coarseframe_cubic.plugin as plugin

    registry = Registry(make_plugin_manager(load_entrypoints=False, plugins=[plugin]))
    assert {"cubic", "schlogl-ode", "schlogl-ssa"} <= set(registry.names("timestepper"))
    ssa = registry.create("timestepper", "schlogl-ssa", volume=50)
    assert ssa.volume == 50 and ssa.reference_model == "schlogl-ode"


def test_a_fold_the_step_went_over_is_still_located():
    """With max_turn = 60 the trace steps over the second fold (p seems not to turn between
    the points either side of it, but their stability differs): the detector halves the
    bracket until p turns and locates that fold as exactly as the first one.

    What the trace does after that step is not judged here: the branch turns by about 150
    degrees (scaled) across the fold, the next step's tangent is oriented by the secant, and
    the trace goes on backwards (newton's on main does so, retracing the branch and meeting
    both folds again; feedback's closed loop alone jumped back to the lower branch)."""
    from coarseframe.continuators import FeedbackContinuator

    model = CubicODE()
    branch = FeedbackContinuator(max_turn=60, p_range=model.trace_range).trace(
        CoarseTimestepper(model))
    expected = [p for _, p in model.folds()]
    found = [f.p for f in branch.folds]
    assert all(min(abs(p - e) for e in expected) <= 1e-9 for p in found)
    assert all(min(abs(p - e) for p in found) <= 1e-9 for e in expected)


@pytest.mark.parametrize("continuator", ["feedback", "newton"])
@pytest.mark.parametrize("a", [0.01, 1e-4])
def test_a_narrow_hysteresis_loop_is_traced_with_defaults(continuator, a):
    """a = 0.01 and 1e-4 put both folds within |x| < 0.06 and |p| < 4e-4 of a branch traced
    over p in [-1, 1]: a default step from x = -0.29 lands at x = 0.48, beyond both, with
    both ends stable and dp/ds > 0. The step's cubic Hermite curve turns twice in p, so it
    is refused and retried shorter (``refuse_hairpins``): both folds, each within its
    error bar and the fold detector's precision (1e-10 relative to 1 + |p|). Before log
    format 13 the trace stepped over them and reported none."""
    registry = Registry()
    model = registry.create("timestepper", "cubic", a=a)
    branch = registry.create("continuator", continuator, p_range=model.trace_range).trace(
        CoarseTimestepper(model))
    assert branch.stop_reason == "p_range"
    expected = [p for _, p in model.folds()]
    assert len(branch.folds) == len(expected)
    for fold, p in zip(branch.folds, expected, strict=True):
        assert abs(fold.p - p) <= max(fold.p_stderr, 1e-12) and fold.p_stderr <= 1e-10


@pytest.mark.parametrize("continuator", ["feedback", "newton"])
def test_the_unstable_branch_is_traced_and_steps_do_not_collapse(continuator):
    """The default cubic S-curve: the middle, unstable, branch holds several points, and no
    step between two of them (but the last ones, shortened to end at p_range) is shorter
    than a fiftieth of the longest. Before log format 14 (``turn_between_tangents`` and
    ``keep_step_length`` off) a step went over the lower fold to x = -0.22 and the next
    along the whole middle branch, two points on it; after the short steps at the upper
    fold the scales shrank with them and the steps shrank physically to 1/1000 of the
    longest, for a dozen points."""
    registry = Registry()
    model = registry.create("timestepper", "cubic")
    lo, hi = sorted(x for x, _ in model.folds())

    def trace(**options):
        branch = registry.create("continuator", continuator, p_range=model.trace_range,
                                 **options).trace(CoarseTimestepper(model))
        assert branch.stop_reason == "p_range" and len(branch.folds) == 2
        x = np.array([pt.x[0] for pt in branch.points])
        chords = np.hypot(np.diff(x), np.diff([pt.p for pt in branch.points]))[:-2]
        return int(np.sum((x > lo) & (x < hi))), chords.min() / chords.max()

    middle, shortest = trace()
    assert middle >= 5 and shortest >= 0.02
    assert trace(turn_between_tangents=False)[0] <= 2
    assert trace(keep_step_length=False)[1] < 0.02
