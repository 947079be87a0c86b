"""The CO-oxidation mean field against known answers: steady states from a root solve, the
analytic Jacobian against differences of the right-hand side, the time-T map and its
linearization against independent integrators and the matrix exponential, folds and Hopf
points against their defining conditions, and a default trace that finds a Hopf point."""

from __future__ import annotations

from importlib.metadata import entry_points

import numpy as np
import pytest
from coarseframe_co_oxidation_ode import CoOxidationODE
from scipy.integrate import solve_ivp
from scipy.linalg import expm
from scipy.optimize import fsolve

from coarseframe import CoarseTimestepper, Registry
from coarseframe.continuators import Start
from coarseframe.jacobian import linearize
from coarseframe.testing import assert_timestepper_conforms

MODEL = CoOxidationODE()

PUBLISHED = {"fold": (1.04205, 1.05220), "hopf": (1.04099, 1.05156)}
"""The special points of Kuznetsov's MatCont Tutorial IV branch in q2 (to the digits shown)."""


def test_found_through_its_entry_point():
    registry = Registry()
    assert registry.get("timestepper", "co-oxidation-ode").distribution == \
        "coarseframe-co-oxidation-ode"
    assert {ep.name: ep.value for ep in entry_points(group="coarseframe")}[
        "co-oxidation-ode"] == "coarseframe_co_oxidation_ode.plugin"
    assert isinstance(registry.create("timestepper", "co-oxidation-ode", q2=1.05),
                      CoOxidationODE)
    assert_timestepper_conforms(MODEL, [0.1, 0.2, 0.5], 1.0)


def test_a_state_with_coverages_summing_past_one_is_refused():
    with pytest.raises(ValueError, match="theta_O \\+ theta_CO \\+ theta_B = 1.1 exceed 1"):
        MODEL.lift(np.array([0.5, 0.3, 0.3]), 1.0, np.random.default_rng(0))


@pytest.mark.parametrize("q2", [0.9, 1.045, 1.1])
def test_steady_states_match_a_root_solve(q2):
    """Every steady state is a root of the right-hand side (scipy's fsolve from a nearby
    guess converges back to it), a fixed point of Phi_T, and at 1.045 there are three."""
    states = MODEL.steady_states(q2)
    assert len(states) == (3 if q2 == 1.045 else 1)
    for u in states:
        root = fsolve(lambda v: MODEL.rate(v, q2), u + 1e-3, xtol=1e-13)
        np.testing.assert_allclose(root, u, atol=1e-12)
        np.testing.assert_allclose(MODEL.time_T_map(u, q2), u, atol=1e-12)


@pytest.mark.parametrize("u, q2", [([0.1, 0.2, 0.5], 1.0), ([0.3, 0.05, 0.4], 0.5),
                                   ([0.01, 0.7, 0.2], 2.0)])
def test_analytic_jacobian_matches_central_differences(u, q2):
    u = np.array(u)
    h = 1e-6
    numeric = np.column_stack([(MODEL.rate(u + h * e, q2) - MODEL.rate(u - h * e, q2)) / (2 * h)
                               for e in np.eye(3)])
    np.testing.assert_allclose(MODEL.jacobian(u, q2), numeric, atol=1e-8)
    dq2 = (MODEL.rate(u, q2 + h) - MODEL.rate(u, q2 - h)) / (2 * h)
    np.testing.assert_allclose(MODEL.rate_dq2(u), dq2, atol=1e-8)


@pytest.mark.parametrize("u, q2", [([0.1, 0.2, 0.5], 1.0), ([0.02, 0.6, 0.3], 1.2),
                                   ([0.0, 0.0, 0.0], 1.0)])
def test_time_T_map_agrees_with_dop853(u, q2):
    exact = solve_ivp(lambda _t, v: MODEL.rate(v, q2), (0.0, MODEL.T), np.array(u, float),
                      method="DOP853", rtol=1e-13, atol=1e-15).y[:, -1]
    np.testing.assert_allclose(MODEL.time_T_map(u, q2), exact, atol=1e-11)


def test_linearization_at_a_steady_state_is_the_matrix_exponential():
    """At a steady state A = exp(J T) and B = J^-1 (exp(J T) - I) df/dq2; the framework's
    finite differences of Phi_T give both to 1e-6."""
    u, q2 = MODEL.hopf_points()[0][:2]
    jac = MODEL.jacobian(u, q2)
    exact_A = expm(jac * MODEL.T)
    exact_B = np.linalg.solve(jac, (exact_A - np.eye(3)) @ MODEL.rate_dq2(u))
    A, B = MODEL.linearization(u, q2)
    np.testing.assert_allclose(A, exact_A, atol=1e-11)
    np.testing.assert_allclose(B, exact_B, atol=1e-11)
    lin = linearize(CoarseTimestepper(MODEL), u, q2)
    np.testing.assert_allclose(lin.A, exact_A, atol=1e-6)
    np.testing.assert_allclose(lin.B, exact_B, atol=1e-6)


def test_folds_and_hopf_points_satisfy_their_conditions():
    """Folds: a zero eigenvalue of J, and q2 turns along the branch there; Hopf points: a
    pair +-i omega; all four as published, to their digits."""
    folds, hopf = MODEL.folds(), MODEL.hopf_points()
    assert len(folds) == 2 and len(hopf) == 2
    for u, q2 in folds:
        np.testing.assert_allclose(MODEL.rate(u, q2), 0.0, atol=1e-14)
        assert np.abs(np.linalg.eigvals(MODEL.jacobian(u, q2))).min() < 1e-12
        x, h = u[0], 1e-5
        left, right = MODEL.branch_state(x - h)[1], MODEL.branch_state(x + h)[1]
        assert (left - q2) * (right - q2) > 0  # an extremum of q2(theta_O)
    for u, q2, omega in hopf:
        mu = np.linalg.eigvals(MODEL.jacobian(u, q2))
        pair = mu[np.argmax(mu.imag)]
        assert abs(pair.real) < 1e-12 and pair.imag == pytest.approx(omega, rel=1e-10)
    assert sorted(np.round([q2 for _, q2 in folds], 5)) == list(PUBLISHED["fold"])
    assert sorted(np.round([q2 for _, q2, _ in hopf], 5)) == list(PUBLISHED["hopf"])


def test_a_short_default_trace_finds_the_upper_hopf_point_with_its_frequency():
    """From two points between the lower fold and the upper Hopf point (an unstable node,
    then focus) up the branch: default feedback continuator and detectors."""
    registry = Registry()
    starts = [MODEL.branch_state(x) for x in (0.019, 0.0185)]
    start = Start.from_points(*starts[0], *starts[1])
    branch = registry.create("continuator", "feedback", p_range=(1.045, 1.055)).trace(
        CoarseTimestepper(MODEL), start)
    assert branch.stop_reason == "p_range"
    found = [s for s in branch.special_points if s.kind == "hopf"]
    u, q2, omega = MODEL.hopf_points()[0]
    assert len(found) == 1 and not branch.folds
    # the hopf detector refines to a relative precision of 1e-6 by default
    assert found[0].p == pytest.approx(q2, rel=1e-6)
    np.testing.assert_allclose(found[0].x, u, rtol=1e-6)
    assert found[0].frequency == pytest.approx(omega, rel=1e-6)
    unstable = [not pt.stable for pt in branch.points]
    assert unstable[0] and not unstable[-1]  # settled on the unstable states before it
