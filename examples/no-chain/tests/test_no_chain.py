"""The NO chain: mean field against an independent integrator and the extended-system folds,
the exact SSA against the mean field within its own standard errors."""

import numpy as np
import pytest
from coarseframe_no_chain.kinetics import ChainKinetics
from coarseframe_no_chain.model import NoChainODE, NoChainSSA
from coarseframe_no_chain.reference import FOLDS, ChainSteady, branch, folds, steady_state
from scipy.integrate import solve_ivp

from coarseframe import CoarseTimestepper, Registry, make_plugin_manager
from coarseframe.errors import InputError
from coarseframe.testing import (
    assert_consistent_with,
    assert_stderr_scaling,
    assert_timestepper_conforms,
)

PROFILE = np.linspace(0.3, 0.95, 16)


@pytest.mark.parametrize("model", [NoChainODE(), NoChainSSA(realizations=2)])
def test_conforms(model):
    assert len(model.coarse_names) == 16
    assert_timestepper_conforms(model, PROFILE, 4.2)


def test_compiled_rate_matches_the_reference_residual():
    kinetics = ChainKinetics(compartments=16)
    rng = np.random.default_rng(0)
    theta = rng.uniform(0, 1, 16)
    np.testing.assert_allclose(kinetics.rate(theta, 7.0), ChainSteady(kinetics).residual(theta, 7.0),
                               rtol=1e-13, atol=1e-15)


def test_reference_jacobian_matches_finite_differences():
    problem = ChainSteady(ChainKinetics())
    h = 1e-7
    numeric = np.column_stack([(problem.residual(PROFILE + h * e, 5.0)
                                - problem.residual(PROFILE - h * e, 5.0)) / (2 * h)
                               for e in np.eye(16)])
    np.testing.assert_allclose(problem.jacobian(PROFILE, 5.0), numeric, atol=1e-7)


@pytest.mark.parametrize("kr", [2.0, 4.2, 30.0])
def test_mean_field_matches_dop853(kr):
    model = NoChainODE()
    exact = solve_ivp(lambda _t, y: model.rate(y, kr), (0, model.T), PROFILE, method="DOP853",
                      rtol=1e-13, atol=1e-14).y[:, -1]
    np.testing.assert_allclose(model.evolve(PROFILE, kr, model.T, None), exact, atol=1e-12)


def test_folds_recomputed_match_the_table_and_are_singular():
    found = folds()
    np.testing.assert_allclose([kr for kr, _ in found], FOLDS, rtol=1e-11)
    problem = ChainSteady(ChainKinetics())
    for kr, theta in found:
        assert np.max(np.abs(problem.residual(theta, kr))) <= 1e-11
        singular = np.linalg.svd(problem.jacobian(theta, kr), compute_uv=False)
        assert singular[-1] <= 1e-10 * singular[-2]
    lower_fold_profile = found[1][1]
    assert np.ptp(lower_fold_profile) > 0.1  # the boundary makes the profile non-uniform


def test_steady_states_are_fixed_points_of_the_mean_field():
    model = NoChainODE()
    krs, states = branch(ChainKinetics(), ds=0.05)
    for k in (10, len(krs) // 2, len(krs) - 10):
        step = model.evolve(states[k], krs[k], model.T, None)
        assert np.max(np.abs(step - states[k])) <= 1e-12


@pytest.mark.slow
def test_ssa_mean_matches_mean_field():
    """20,000 sites per compartment, 40 realizations: stderr ~5e-4 per compartment; the
    O(1/S) corrections of the reaction term (kr f'' var / 2 over T) are ~1e-4 at most."""
    model = NoChainSSA(sites=20_000, realizations=40)
    ode = NoChainODE()
    states = [(steady_state(ode, 4.2), 4.2), (PROFILE, 3.0), (np.full(16, 0.5), 6.0)]
    assert_consistent_with(model, ode, states, seed=1, executor="serial")


@pytest.mark.slow
def test_ssa_stderr_scaling():
    assert_stderr_scaling(lambda s: NoChainSSA(sites=s, realizations=40), [1_000, 4_000],
                          PROFILE, 4.2, seed=2, executor="serial")


def test_ssa_occupancies_stay_in_range():
    """Occupancies stay in [0, S] at extreme rates (hopping into full compartments is
    excluded by the vacancy factors)."""
    model = NoChainSSA(sites=50, hop=50.0, boundary=1.0)
    rng = np.random.default_rng(4)
    state = model.lift(np.full(16, 0.98), 0.5, rng)
    out = model.evolve(state, 0.5, 2.0, rng)
    assert out.min() >= 0 and out.max() <= 50


def test_bad_parameters_name_the_range():
    with pytest.raises(InputError, match=r"boundary = 1.5 is outside the accepted range \[0"):
        NoChainSSA(boundary=1.5)


def test_plugin_registers_its_timesteppers():
    import coarseframe_no_chain.plugin as plugin

    registry = Registry(make_plugin_manager(load_entrypoints=False, plugins=[plugin]))
    ssa = registry.create("timestepper", "no-chain-ssa", sites=100)
    assert ssa.sites == 100 and ssa.reference_model == "no-chain-ode"
    assert registry.create("timestepper", "no-chain-ode", compartments=32).compartments == 32


@pytest.mark.parametrize("continuator", ["feedback", "newton"])
def test_mean_field_s_curve_is_traced_through_both_folds_with_defaults(continuator):
    """``coarseframe trace no-chain-ode`` with default options, both continuators. Near the
    upper fold the feedback designer places five slow modes near 0 and keeps eleven fast
    ones; the degree-17 placement misses there, the one on the slow modes alone does not
    (``slow_fallback``)."""
    registry = Registry()
    model = registry.create("timestepper", "no-chain-ode")
    branch = registry.create("continuator", continuator, p_range=model.trace_range).trace(
        CoarseTimestepper(model))
    assert branch.stop_reason == "p_range"
    assert [f.p for f in branch.folds] == pytest.approx(FOLDS, rel=1e-6)


@pytest.mark.parametrize("compartments", [24, 32])
def test_longer_chains_are_traced_by_feedback_on_the_slow_subspace(compartments):
    """Chains longer than the one the plugin was developed on (16 compartments, whose default
    estimate is dense) are linearized on the slow subspace, with no clear gap between slow
    and fast multipliers: ``feedback`` with default options runs through both folds, which
    agree with the extended-system ones to 1e-6. Before log format 12 its designs found the
    parameter without authority at the first arc (slow coordinates in physical units), and
    then, from unchecked models at the predictor, its first closed-loop moves ran away near
    the upper fold (``slow_first_step``)."""
    registry = Registry()
    model = registry.create("timestepper", "no-chain-ode", compartments=compartments)
    branch = registry.create("continuator", "feedback", p_range=model.trace_range).trace(
        CoarseTimestepper(model))
    assert branch.stop_reason == "p_range"
    assert [f.p for f in branch.folds] == pytest.approx(
        [kr for kr, _ in folds(compartments)], rel=1e-6)


@pytest.mark.parametrize("continuator", ["feedback", "newton"])
def test_a_step_that_jumps_to_another_branch_at_the_lower_fold_is_retried(continuator):
    """20 compartments with boundary coverage 0.5: past the lower fold's sharp corner a
    default step lands on another unstable branch (a closed one, whose folds are 4.66246 and
    4.00815). The fold detector's extra points between the two never reach the far point,
    which refutes it (``refute_unlocated``), and the shorter retry rounds the corner: both
    folds of the branch from the poisoned end, to 1e-6, and nothing else. Before log format
    13 the lower fold came out at 3.97001 +- 0.00062 (newton; feedback a multiplier crossing
    at 3.983 +- 0.031) and the trace went round the other branch to ``max_points``."""
    registry = Registry()
    model = registry.create("timestepper", "no-chain-ode", compartments=20, boundary=0.5)
    branch = registry.create("continuator", continuator, p_range=model.trace_range).trace(
        CoarseTimestepper(model))
    assert branch.stop_reason == "p_range"
    assert not [s for s in branch.special_points if s.kind != "fold"]
    assert [f.p for f in branch.folds] == pytest.approx(
        [kr for kr, _ in folds(20, boundary=0.5)], rel=1e-6)


def test_newton_runs_along_the_flat_upper_fold_of_a_long_chain():
    """At 32 compartments the branch before the upper fold is so flat (|1 - mu| below 1e-5
    over a fifth of the coverage range) that newton's points, settled to ``slow_tolerance``,
    are off it by up to 5e-6 in kr, and their tiny turns of p read as jumps to another
    branch, both sides of 1 decided by Ritz values known only to 1e-5. The jump test counts
    only sides clear of 1 (``jump_margin``): both folds, within issue 9's 1e-6. Before log
    format 13, ``step_underflow`` after the upper fold.

    Known limitation: at this flat fold the tangents' dp/ds near the tip are below the Ritz
    values' accuracy, and the refinement, bracketed by a point settled to slow_tolerance
    (1e-5 above the fold's p), stops 3.7e-7 (8e-8 relative) short of it with an error bar
    of 7e-11 (log format 14; format 13's steps happened to bracket it to 1.6e-9)."""
    registry = Registry()
    model = registry.create("timestepper", "no-chain-ode", compartments=32)
    branch = registry.create("continuator", "newton", p_range=model.trace_range).trace(
        CoarseTimestepper(model))
    assert branch.stop_reason == "p_range"
    assert [f.p for f in branch.folds] == pytest.approx([kr for kr, _ in folds(32)], rel=1e-6)
