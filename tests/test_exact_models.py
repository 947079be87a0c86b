"""Models the defaults were not developed on (tests/exact_models.py), traced with default
options and checked against their closed-form special points."""

from __future__ import annotations

import math

import numpy as np
import pytest
from exact_models import (
    CSTR,
    Bratu,
    BranchPointBesideFold,
    ChafeeInfante,
    ChainBinomialSIS,
    Conserved,
    DelayedLogistic,
    DimensionalCSTR,
    Henon,
    Lorenz,
    NodeFocusNode,
    NoisyConserved,
    NoisyCubic,
    PredatorPrey,
    Quintic,
    ScaledCubic,
    Selkov,
    SIRVital,
    TinyCubic,
    Transcritical,
    TwoScaleNoisyCubic,
)

from coarseframe import CoarseTimestepper, Registry
from coarseframe.continuation import ContinuationConfig
from coarseframe.continuators import Start

CONTINUATORS = ["feedback", "newton"]


def trace(model, continuator, start=None, seed=None, **options):
    tracer = Registry().create("continuator", continuator, p_range=model.trace_range,
                               **options)
    with CoarseTimestepper(model, seed=seed) as phi:
        return tracer.trace(phi, start) if start else tracer.trace(phi)


def of_kind(branch, kind):
    return [s for s in branch.special_points if s.kind == kind]


def sole_hopf_point(branch):
    """The one special point of a branch traced to the end of its range, a Hopf point."""
    assert branch.stop_reason == "p_range"
    (hopf,) = branch.special_points
    assert hopf.kind == "hopf"
    return hopf


@pytest.mark.parametrize("continuator", CONTINUATORS)
def test_lorenz_from_the_middle_of_its_box(continuator):
    """The default start's simulation from (0, 0, 50) runs down the z axis to the saddle at
    the origin, is nudged off and leaves it: it goes on to C+ (before log format 14 it gave
    up there). Then the one Hopf point of C+, to 1e-6 with its frequency."""
    model = Lorenz()
    branch = trace(model, continuator)
    assert branch.stop_reason == "p_range"
    assert abs(branch.points[0].x[0]) == pytest.approx(math.sqrt(model.beta), rel=1e-9)
    r, omega = model.hopf()
    (hopf,) = of_kind(branch, "hopf")
    assert hopf.p == pytest.approx(r, rel=1e-6)
    assert hopf.frequency == pytest.approx(omega, rel=1e-6)
    assert not of_kind(branch, "fold")


@pytest.mark.parametrize("continuator", CONTINUATORS)
def test_a_stirred_tank_reactor_s_curve_with_a_hopf_point(continuator):
    """The simulator blows up from the middle of the box, so the default start simulates
    from its lower corner; both folds to 1e-9, the Hopf point and its frequency to 1e-6."""
    model = CSTR()
    branch = trace(model, continuator)
    assert branch.stop_reason == "p_range"
    assert sorted(f.p for f in of_kind(branch, "fold")) == pytest.approx(
        sorted(model.folds()), rel=1e-9)
    da, omega = model.hopf()
    (hopf,) = of_kind(branch, "hopf")
    assert hopf.p == pytest.approx(da, rel=1e-6)
    assert hopf.frequency == pytest.approx(omega, rel=1e-6)


@pytest.mark.parametrize("continuator", CONTINUATORS)
def test_selkov_glycolysis_two_hopf_points(continuator):
    """A slow approach at the start (finished by Newton), then both Hopf points."""
    model = Selkov()
    branch = trace(model, continuator)
    assert branch.stop_reason == "p_range"
    found = sorted((h.p, h.frequency) for h in of_kind(branch, "hopf"))
    assert len(found) == 2
    for (b, omega), (p, frequency) in zip(model.hopf(), found, strict=True):
        assert p == pytest.approx(b, rel=1e-6) and frequency == pytest.approx(omega, rel=1e-6)


@pytest.mark.parametrize("continuator", CONTINUATORS)
def test_the_henon_map_period_doubles_and_folds(continuator):
    """From its stable fixed point at a = 0: upwards a multiplier crosses -1 (a flip),
    downwards the branch folds; both to 1e-9."""
    model = Henon()
    up = trace(model, continuator, Start.at_parameter(0.0, model.fixed_point(0.0)))
    assert [s.kind for s in up.special_points] == ["flip"]
    assert up.special_points[0].p == pytest.approx(model.flip(), rel=1e-9)
    down = trace(model, continuator,
                 Start.at_parameter(0.0, model.fixed_point(0.0), direction=-1))
    (fold,) = of_kind(down, "fold")
    assert fold.p == pytest.approx(model.fold(), rel=1e-9)


@pytest.mark.parametrize("continuator", CONTINUATORS)
def test_units_do_not_change_the_diagram(continuator):
    """The cubic in units of 1e4 (state) and 1e-3 (parameter): both folds, and no more
    points or coarse steps than a third above the unit cubic's (before log format 14 the
    scaled trace took 484 coarse steps against 287)."""
    registry = Registry()
    unit = registry.create("timestepper", "cubic")
    plain = registry.create("continuator", continuator, p_range=unit.trace_range).trace(
        CoarseTimestepper(unit))
    model = ScaledCubic()
    scaled = trace(model, continuator)
    assert scaled.stop_reason == "p_range"
    assert sorted(f.p for f in scaled.folds) == pytest.approx(sorted(model.folds()),
                                                              rel=1e-9)
    assert scaled.coarse_steps <= 4 / 3 * plain.coarse_steps
    assert len(scaled.points) <= 4 / 3 * len(plain.points)
    ratio = np.array([pt.x[0] / model.X for pt in scaled.points])
    assert np.all(np.abs(ratio) <= 1.5)


@pytest.mark.parametrize("continuator", CONTINUATORS)
def test_the_bratu_problem_on_40_grid_points(continuator):
    """A PDE timestepper (m = 40, slow-subspace estimates) from the default start: the fold
    to 1e-9 of the extended system's, every point a fixed point of the map to the noise
    floor (4 slow_tolerance relative; before log format 14, up to 1.5e-5 off: the slow
    model's one-step estimate was taken short of the floor), and the upper branch back to
    the range's low end."""
    model = Bratu()
    branch = trace(model, continuator)
    assert branch.stop_reason == "p_range"
    (fold,) = branch.folds
    assert fold.p == pytest.approx(model.fold(), rel=1e-9)
    floor = 4 * ContinuationConfig().slow_tolerance
    for point in branch.points:
        image = model.evolve(point.x, point.p, model.horizon, None)
        assert np.all(np.abs(image - point.x) <= floor * (1 + np.abs(point.x)))
    first, last = branch.points[0], branch.points[-1]
    assert [first.p, last.p] == pytest.approx([0.5, 0.5], abs=1e-3)
    assert first.x.max() < 0.1 and last.x.max() > 5


def test_a_branch_that_leaves_the_box_stops_saying_so():
    """Below its fold the Hénon map's other fixed point runs out of the box (x > 5): the
    simulator's states beyond coarse_bounds end the trace with ``left_bounds`` (before log
    format 14, ``simulator_error``), and a replay of its records, failed steps included,
    redoes it."""
    from coarseframe.log.replay import ReplayTimestepper
    from coarseframe.observe import Collect
    from coarseframe.results import FailedStep
    from coarseframe.serialize import from_plain, to_plain

    model = Henon()
    start = Start.at_parameter(0.0, model.fixed_point(0.0), direction=-1)
    collect = Collect()
    tracer = Registry().create("continuator", "newton", p_range=model.trace_range)
    phi = CoarseTimestepper(model, observers=[collect])
    branch = tracer.trace(phi, start, observers=[collect])
    assert branch.stop_reason == "left_bounds"
    failed = collect.of("failed_step")
    assert failed and all(f.left_bounds for f in failed)
    assert from_plain(FailedStep, to_plain(failed[-1])) == failed[-1]
    older = {k: v for k, v in to_plain(failed[-1]).items() if k != "left_bounds"}
    assert not from_plain(FailedStep, older).left_bounds  # a format-13 record
    replay = ReplayTimestepper(model, collect.of("coarse_step"), failed, seed=phi.entropy)
    assert tracer.trace(replay, start) == branch


def test_a_noisy_trace_ends_at_its_parameters_bound():
    """Where p_range ends at the parameter's bound, a stochastic corrector's iterates near it
    wander past: the trace ends there (p_range) once its last point is within 4 standard
    errors of p of the bound, instead of shrinking its steps to step_underflow (as it did
    before log format 14, and does with bounded_end off, and end_within_noise, which ends it
    there too before it steps, off)."""
    model = NoisyCubic()
    branch = trace(model, "newton", seed=1)
    assert branch.stop_reason == "p_range"
    last = branch.points[-1]
    assert 0 < 1.0 - last.p <= 4 * last.p_stderr
    assert len(branch.folds) == 2
    assert trace(model, "newton", seed=1, bounded_end=False,
                 end_within_noise=False).stop_reason == "step_underflow"


@pytest.mark.parametrize("continuator", CONTINUATORS)
def test_a_noisy_transcritical_point_between_undecided_neighbours(continuator):
    """Along an epidemic's absorbing disease-free state the multiplier crosses 1 at beta = 1
    between two points whose error bars both straddle 1: located in the bracket of the
    nearest points either side that their noise decides, its error bar covering 1 (before
    log format 14, and with across_undecided off, it went unreported)."""
    model = ChainBinomialSIS()
    branch = trace(model, continuator, seed=1)
    assert branch.stop_reason == "p_range"
    assert all(pt.x[0] == 0 for pt in branch.points)
    (crossing,) = branch.special_points
    assert crossing.kind == "multiplier-crossing"
    assert abs(crossing.p - 1.0) <= crossing.p_stderr
    fold = Registry().create("detector", "fold", across_undecided=False)
    hopf, flip = Registry().create("detector", "hopf"), Registry().create("detector", "flip")
    before = trace(model, continuator, seed=1, detectors=[fold, hopf, flip])
    assert not before.special_points


@pytest.mark.parametrize("continuator", CONTINUATORS)
def test_two_branch_points_in_one_step_of_the_chafee_infante_problem(continuator):
    """The trivial branch's steps grow along it until one takes the branch points at lam =
    39.3 and 88.1 at once: the multipliers above 1 go from 1 to 3, the sign test sees
    nothing, and the step is separated into pieces with one crossing each."""
    model = ChafeeInfante()
    branch = trace(model, continuator)
    assert branch.stop_reason == "p_range"
    exact = model.branch_points(model.trace_range[1])
    assert len(exact) == 3
    found = sorted(of_kind(branch, "multiplier-crossing"), key=lambda s: s.p)
    assert [s.p for s in found] == pytest.approx(exact, rel=1e-7)
    assert not of_kind(branch, "fold")
    unseparated = trace(model, continuator,
                        detectors=[Registry().create("detector", "fold", separate=False)])
    assert len(of_kind(unseparated, "multiplier-crossing")) == 1


@pytest.mark.parametrize("continuator", CONTINUATORS)
def test_a_stirred_tank_in_kelvin_and_mol_per_litre(continuator):
    """State variables three decades apart in size (C ~ 0.1 mol/L, T ~ 380 K) and a
    parameter of 300 K, default options: both folds to 1e-9, the Hopf point and its
    frequency to 1e-6, every point of the trace on the branch."""
    model = DimensionalCSTR()
    branch = trace(model, continuator)
    assert branch.stop_reason == "p_range"
    folds = sorted(s.p for s in of_kind(branch, "fold"))
    assert folds == pytest.approx(model.folds(), rel=1e-9)
    (hopf,) = of_kind(branch, "hopf")
    assert (hopf.p, hopf.frequency) == pytest.approx(model.hopf(), rel=1e-6)
    for point in branch.points:
        assert np.abs(model.rate(point.x, point.p)) == pytest.approx([0, 0], abs=1e-6)


@pytest.mark.parametrize("continuator", CONTINUATORS)
def test_four_folds_of_a_quintic(continuator):
    """A branch that turns four times: every fold to 1e-9, at most 15 coarse steps per
    point, and the trace reaches the end of its range."""
    model = Quintic()
    branch = trace(model, continuator)
    assert branch.stop_reason == "p_range"
    assert sorted(s.p for s in of_kind(branch, "fold")) == pytest.approx(model.folds(),
                                                                        rel=1e-9)
    assert branch.coarse_steps <= 15 * len(branch.points)


class _Stops:
    def __init__(self):
        self.messages = []

    def notify(self, topic, record):
        if topic == "stop":
            self.messages.append(record.message)


@pytest.mark.parametrize("continuator", CONTINUATORS)
def test_a_conserved_sum_is_named_when_the_trace_cannot_step(continuator):
    """A model that conserves x + y, given both: the trace cannot step (no branch direction
    is defined where the steady states are not isolated), and its stop says why, naming the
    conserved combination (before, only that the step fell below step_min)."""
    model = Conserved()
    stops = _Stops()
    tracer = Registry().create("continuator", continuator, p_range=model.trace_range)
    with CoarseTimestepper(model) as phi:
        branch = tracer.trace(phi, observers=[stops])
    assert branch.stop_reason == "step_underflow"
    (message,) = stops.messages
    assert "steady states are not isolated" in message
    assert message.endswith("(the combination that multiplier keeps: x 1, y 1)")
    # a model without one says nothing of it
    cubic = _Stops()
    model = Registry().create("timestepper", "cubic")
    with CoarseTimestepper(model) as phi:
        Registry().create("continuator", continuator, p_range=(-1.0, 1.0)).trace(
            phi, observers=[cubic])
    assert "not isolated" not in cubic.messages[0]


class LongHorizonCubic(ScaledCubic):
    """The unit cubic u' = q + u - u^3 with the horizon T = 50: the unstable branch's
    multiplier e^(lambda T) reaches e^50."""

    X, P = 1.0, 1.0
    coarse_bounds = ((-3.0, 3.0),)
    parameter_bounds = (-1.0, 1.0)
    parameter_default = -1.0
    trace_range = (-1.0, 1.0)
    horizon = 50.0


def test_a_map_that_contracts_at_once_settles_at_once():
    """T = 50 on the cubic: each step contracts the stable state's error by 1e-10, so after
    the nudge that measures the contraction the next difference is rounding: that one ratio
    is the contraction (before, the simulation waited for a second one and ran to
    max_steps = 200 without settling)."""
    from coarseframe.steady import relax

    model = LongHorizonCubic()
    with CoarseTimestepper(model) as phi:
        steady = relax(phi, [0.0], -1.0)
    assert steady.success and steady.coarse_steps <= 5
    assert steady.x[0] ** 3 - steady.x[0] == pytest.approx(-1.0, abs=1e-9)


def test_a_stop_for_want_of_a_step_names_a_large_multiplier():
    """Where the last point's |mu| is above 100 (the cubic's unstable branch at T = 50 grew
    to 2000 before its steps underflowed), the stop says the horizon makes it that large;
    below, nothing is said."""
    from coarseframe.continuation import _expanding
    from coarseframe.results import BranchPoint

    def point(mu: float) -> BranchPoint:
        return BranchPoint(x=[0.0], x_stderr=[0.0], p=0.0, p_stderr=0.0,
                           eigenvalues=[[mu, 0.0]], stable=False, coarse_steps=1)

    hint = _expanding([point(2020.0)], 50.0)
    assert "|mu| = 2.02e+03: over the horizon T = 50" in hint and "lambda = 0.152" in hint
    assert _expanding([point(2020.0), point(50.0)], 50.0) == ""


def test_a_noisy_conserved_sum_is_refused_at_the_start():
    """With noise that keeps x + y, a stationary window's I - A is singular to rounding: its
    covariance had negative variances (x_stderr nan at the first point), the scaled arc was
    nan, and the trace stopped at once with "p reached the end of p_range". Now the
    simulation fails there, saying why, and the default start says no steady state was
    found."""
    from coarseframe.errors import InputError

    model = NoisyConserved()
    tracer = Registry().create("continuator", "newton", p_range=model.trace_range)
    with CoarseTimestepper(model, seed=1) as phi, pytest.raises(
            InputError, match="I - A is singular there .*the steady states are not isolated"):
        tracer.trace(phi)


@pytest.mark.parametrize("continuator", CONTINUATORS)
def test_a_branch_on_its_bound_past_a_transcritical_point(continuator):
    """The predator-free branch (K, 0) of a predator-prey model lies on the predator's bound
    0; past the transcritical point K = 1 its multiplier exceeds 1 and the trace goes on to
    the end of its range, the crossing to 1e-8. Before log format 16 each iterate just
    below 0 (rounding) was evaluated clipped and moved 20 times further out per iteration
    (project_bounds), every step past K = 1 was refused ('the loop settled at predator =
    -1.5e-10, outside its range'), and with the stencil moved inward at the bound
    (at_bounds) the multipliers were 1e-6 off and the crossing 1.3e-6."""
    from coarseframe.subspace import SlowSubspace

    model = PredatorPrey()
    branch = trace(model, continuator)
    assert branch.stop_reason == "p_range" and branch.rejected_steps == 0
    assert branch.points[-1].p == pytest.approx(model.trace_range[1], rel=1e-3)
    assert all(pt.x[1] == pytest.approx(0.0, abs=1e-9) for pt in branch.points)
    (crossing,) = of_kind(branch, "multiplier-crossing")
    assert crossing.p == pytest.approx(model.transcritical(), rel=1e-8)
    refused = trace(model, continuator, project_bounds=False)
    assert refused.rejected_steps >= 3
    moved = trace(model, continuator, estimator=SlowSubspace(at_bounds=False))
    (inward,) = of_kind(moved, "multiplier-crossing")
    assert abs(inward.p - model.transcritical()) > 1e-7


@pytest.mark.parametrize("continuator", CONTINUATORS)
def test_a_hopf_point_between_two_nodes(continuator):
    """The step from p = -0.45 to 0.40 takes the node-focus collision at -0.1, the Hopf
    point at 0 and the focus-node collision at 0.1: the ends' real multipliers outside go
    from 0 to 2, their complex ones stay 0. Halved into single events (single_events),
    the Hopf point is found to 1e-9 with its frequency D; before log format 16 the fold
    detector halved by its own count onto the second collision and reported a multiplier
    crossing there (p = 0.1), and no Hopf point."""
    model = NodeFocusNode()
    hopf = sole_hopf_point(trace(model, continuator))
    assert hopf.p == pytest.approx(0.0, abs=1e-9)
    assert hopf.frequency == pytest.approx(model.D, rel=1e-7)
    registry = Registry()
    old = trace(model, continuator, detectors=[
        registry.create("detector", name, single_events=False) for name in ("fold", "hopf")])
    assert [s.kind for s in old.special_points] == ["multiplier-crossing"]
    assert old.special_points[0].p == pytest.approx(model.D, abs=1e-3)


@pytest.mark.parametrize("continuator", CONTINUATORS)
def test_a_neimark_sacker_point_of_a_map_from_its_default_start(continuator):
    """The delayed logistic map from the middle of its box lands on the origin (a saddle
    at the box's corner) in two iterates; the start's coarse Newton there took its
    Jacobian-vector products outside the box both ways and failed with an InputError about
    a state the user never gave (before format 16's start: a product at a corner is split
    into the coordinates that fit each way). Its fixed point's simulation, a stable
    non-normal focus, settled only after 200 coarse steps (the last few difference ratios
    swing above 1 while the differences fall below the floor; now their geometric mean).
    Then the Neimark-Sacker point at a = 2, angle pi/3 per iterate."""
    from coarseframe.steady import relax

    model = DelayedLogistic()
    hopf = sole_hopf_point(trace(model, continuator))
    assert hopf.p == pytest.approx(2.0, rel=1e-9)
    assert hopf.frequency == pytest.approx(math.pi / 3, rel=1e-9)
    with CoarseTimestepper(model) as phi:
        settled = relax(phi, model.fixed_point(1.5), 1.5)
    assert settled.success and settled.coarse_steps <= 60
    assert settled.spectral_radius == pytest.approx(math.sqrt(0.5), rel=0.05)


@pytest.mark.parametrize("continuator", CONTINUATORS)
def test_a_variable_of_size_1e_minus_6_in_its_own_box(continuator):
    """The cubic in units of 1e-6, its box +-3e-6: a central difference of eps^(1/3)
    max(1, |x|) = 6e-6 did not fit in the box, and every trace failed at its first point
    (before log format 16's within_bounds); each step is now relative to the box's width
    where that is less than 1. Both folds to 1e-9."""
    model = TinyCubic()
    branch = trace(model, continuator)
    assert branch.stop_reason == "p_range"
    assert sorted(f.p for f in branch.folds) == pytest.approx(sorted(model.folds()), rel=1e-9)


def test_a_noisy_variable_of_size_1e_minus_3_beside_one_of_1e3():
    """v's relative noise set the one relative step of a stochastic perturbation, and the
    floor max(1, |u|) made it 0.05 for u ~ 1e-3 in a box 6e-3 wide: the default start's
    stability check failed, 'perturbations of +-0.0489 do not fit' (before log format 16).
    Now u's step is relative to its box's width: the stencil fits, and the trace finds
    both folds within 4 standard errors of the mean field's, its points within 4 of the
    mean-field curve."""
    from coarseframe.jacobian import FiniteDifference, perturbation_units

    model = TwoScaleNoisyCubic()
    with CoarseTimestepper(model, seed=1) as phi:
        x, p = np.array([-1.3e-3, 1.7e3]), 1e4
        base = phi(x, p)
        unit_x, _ = perturbation_units(phi, base)
        assert unit_x[0] < 1e-3 < 0.05 < perturbation_units(phi, base,
                                                            within_bounds=False)[0][0]
        with pytest.raises(Exception, match="do not fit"):
            FiniteDifference(within_bounds=False).linearize(phi, x, p, base=base)
    branch = trace(model, "newton", seed=1)
    assert branch.stop_reason == "p_range"
    folds = sorted(branch.folds, key=lambda f: f.p)
    assert len(folds) == 2
    for fold, exact in zip(folds, sorted(model.folds()), strict=True):
        assert abs(fold.p - exact) <= 4 * fold.p_stderr


def test_a_noisy_trace_at_the_end_of_its_range_stops_there():
    """A step cut to end at p_range's end, shorter than the last point's noise, lands
    anywhere around it, behind it too, and the branch's direction turned back (a Schlögl
    trace went round its S-curve again and reported its folds twice, before log format
    16): within 4 standard errors of p of the end, the trace has reached it."""
    from coarseframe.arc import Arc, Scaling
    from coarseframe.continuation import _limit_to_range

    scaling = Scaling(np.array([1.0, 1.0]))
    arc = Arc(np.array([0.0, 0.7495]), np.array([0.0, 1.0]), 0.1, scaling)
    shortened = _limit_to_range(arc, 0.7495, (0.3, 0.75))
    assert shortened is not None and shortened.step < 0.001
    assert _limit_to_range(arc, 0.7495, (0.3, 0.75), p1_stderr=0.0006) is None
    assert _limit_to_range(arc, 0.7495, (0.3, 0.75), p1_stderr=0.0001) is not None


def test_a_branch_that_runs_out_of_its_box_at_a_bound_stops_saying_so():
    """The branch x = r meets the bound x = 0 at the transcritical point r = 0; the closed
    loop fails on every step from its last point near it, the first of which predicted x
    below 0: the trace stops with left_bounds, naming the variable and the bound (before log
    format 16, step_underflow with the loop's last failure, that r = -3.3e5 left its
    range)."""
    from coarseframe.observe import Collect

    model = Transcritical()
    start = Start.at_parameter(0.5, [0.5], direction=-1)
    collect = Collect()
    tracer = Registry().create("continuator", "feedback", p_range=model.trace_range)
    with CoarseTimestepper(model) as phi:
        branch = tracer.trace(phi, start, observers=[collect])
    assert branch.stop_reason == "left_bounds"
    (stop,) = collect.of("stop")
    assert "heads out of them at r = " in stop.message and "below its bound 0" in stop.message
    assert 0 < branch.points[-1].p < 0.01
    old = trace(model, "feedback", start, edge_of_box=False)
    assert old.stop_reason == "step_underflow"


@pytest.mark.parametrize("continuator", CONTINUATORS)
def test_an_epidemic_from_its_disease_free_corner(continuator):
    """The SIR model's disease-free state (1, 0) is a corner of its box: the default
    start's nudge off it (along a fixed direction, or its opposite) left the box both ways,
    and every start failed, 'I = -4.47e-07 is outside the accepted range' (before; now each
    coordinate that would leave moves the other way). Then the transcritical point R0 = 1,
    on the branch that lies on the box's corner."""
    branch = trace(SIRVital(), continuator)
    assert branch.stop_reason == "p_range"
    assert branch.points[0].x == pytest.approx([1.0, 0.0], abs=1e-9)
    (crossing,) = branch.special_points
    assert crossing.kind == "multiplier-crossing"
    assert crossing.p == pytest.approx(1.0, rel=1e-8)


@pytest.mark.parametrize("continuator", CONTINUATORS)
def test_a_branch_point_beside_a_fold(continuator):
    """The step from p = 0.011 over the branch point at 0.0025 and the fold at 0 takes two
    multipliers across 1: the sign of prod(1 - mu) stays, and before log format 16 the turn
    of p read as a jump to another branch (jump_counted): every step past the fold was
    refused, step_underflow, and the branch point went unreported (single_events). Now
    both, to 1e-8 of the branch point and 1e-12 of the fold, and on round the fold to the
    end of the range."""
    model = BranchPointBesideFold()
    start = Start.at_parameter(1.0, [1.0, 0.0], direction=-1)
    branch = trace(model, continuator, start)
    assert branch.stop_reason == "p_range"
    assert [s.kind for s in branch.special_points] == ["multiplier-crossing", "fold"]
    crossing, fold = branch.special_points
    assert crossing.p == pytest.approx(model.c**2, rel=1e-7)
    assert fold.p == pytest.approx(0.0, abs=1e-12)
    assert branch.points[-1].p > 0.9
    old = trace(model, continuator, start, jump_counted=False)
    assert old.stop_reason == "step_underflow"


def test_a_start_that_recovers_by_newton_warns_of_nothing(caplog):
    """The node-focus-node model's start at p = -1 is a node whose slow multiplier is 0.997:
    its simulation runs out of steps and coarse Newton finishes it. That start used to log
    'not settled after max_steps = 200 coarse steps' as a warning, for a start that went on
    to succeed; the simulation's failure is said only where the start fails (in its
    error), and its recovery at info."""
    import logging

    with caplog.at_level(logging.INFO, logger="coarseframe"):
        branch = trace(NodeFocusNode(), "newton", max_points=3)
    assert branch.points[0].x == pytest.approx([0.0, 0.0], abs=1e-9)
    assert not [r for r in caplog.records if r.levelno >= logging.WARNING]
    assert any("coarse Newton from there" in r.getMessage() for r in caplog.records)
