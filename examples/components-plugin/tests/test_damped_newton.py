"""damped-newton: the ODE's S-curve through both folds, and a line search that keeps the
corrector where the chord model holds."""

import attrs
import pytest

from coarseframe import CoarseTimestepper, Registry
from coarseframe.continuators import ArclengthContinuator
from coarseframe.observe import Collect
from coarseframe_example_components import DampedNewtonContinuator
from coarseframe_no_oxidation_ode import NoOxidationODE

ODE_FOLDS = (26.020412504, 3.959587496)


def test_traces_the_ode_s_curve_through_both_folds():
    ode = NoOxidationODE()
    continuator = Registry().create("continuator", "damped-newton", p_range=(2.0, 30.0))
    assert isinstance(continuator, ArclengthContinuator)
    branch = continuator.trace(CoarseTimestepper(ode))
    assert branch.continuator == "damped-newton" and branch.stop_reason == "p_range"
    assert [f.p for f in branch.folds] == pytest.approx(ODE_FOLDS, rel=1e-9)
    for pt in branch.points:
        assert abs(ode.time_T_map(pt.x[0], pt.p) - pt.x[0]) <= 1e-9
        assert pt.stable == bool(ode.rate_dtheta(pt.x[0], pt.p) < 0)
    assert {pt.stable for pt in branch.points} == {True, False}  # the unstable middle too


@attrs.frozen
class BoundedODE(NoOxidationODE):
    """The ODE with kr capped at 100 (a plain Newton iterate may shoot far beyond the
    window; at large kr each RK4 coarse step gets expensive)."""

    parameter_bounds = (0.0, 100.0)


def test_line_search_keeps_iterates_near_the_branch_with_large_steps():
    """Steps four times the default: chord-Newton iterates overshoot far outside the traced
    window (kr up to ~76, and beyond 100); the damped corrector never leaves it, and the trace
    still ends at the end of the window."""
    visited = {}
    for name in ("newton", "damped-newton"):
        collect = Collect()
        # turn_from_tangent, turn_between_tangents and retry_along_tangent off: every step
        # judged and controlled from the secant and retried along it, and keep_step_length
        # off, so that both correctors meet the same overshooting arcs this comparison is
        # about
        continuator = Registry().create("continuator", name, p_range=(2.0, 30.0), step=4.0,
                                        step_max=8.0, max_turn=80, turn_from_tangent=False,
                                        turn_between_tangents=False, keep_step_length=False,
                                        retry_along_tangent=False)
        branch = continuator.trace(CoarseTimestepper(BoundedODE()), observers=[collect])
        assert branch.stop_reason == "p_range"
        visited[name] = max(it.p for it in collect.of("closed_loop"))
    assert visited["newton"] > 50
    assert visited["damped-newton"] < 31


def test_options_are_checked():
    from coarseframe.errors import InputError

    with pytest.raises(InputError, match="backtrack = 1"):
        DampedNewtonContinuator(backtrack=1.0)
