"""The default start: a stable steady state found by simulation on models whose transients
defeat a plain iteration from the middle of the box."""

from __future__ import annotations

import math

import numpy as np
import pytest
from exact_models import Deterministic

from coarseframe import CoarseTimestepper, InputError
from coarseframe.continuators import NewtonContinuator, Start, default_start_states
from coarseframe.errors import SimulatorError
from coarseframe.jacobian import FiniteDifference
from coarseframe.observe import Broadcast


class Exact(Deterministic):
    """Evolved exactly (subclasses give ``evolve`` and the coarse variables)."""

    parameter = "p"
    horizon = 1.0
    parameter_bounds = (0.0, 2.0)
    parameter_default = 1.0


class SlowDecay(Exact):
    """x' = -0.01 (x - p): one stable state, x = p, with multiplier e^(-0.01) per coarse
    step. Growing horizons bring it within 5e-5 (their budget is spent), and the iteration
    at the model's horizon would need some 2000 more steps to reach its tolerance."""

    coarse_names = ("x",)
    coarse_bounds = ((-10.0, 10.0),)

    def evolve(self, state, p, horizon, rng):
        return p + (state - p) * math.exp(-0.01 * horizon)


class SaddleInTheMiddle(Exact):
    """x' = p x - x^3, y' = -y: the middle of the box, (0, 0), is a saddle (for p > 0) and
    the stable states are (+-sqrt(p), 0). Simulation from the middle sits on the saddle,
    is nudged off, and moves away: what it leaves is unstable, what it moves to is not."""

    coarse_names = ("x", "y")
    coarse_bounds = ((-2.0, 2.0), (-2.0, 2.0))

    def evolve(self, state, p, horizon, rng):
        x, y = state
        # the exact solution of x' = p x - x^3
        grown = math.exp(2 * p * horizon)
        x_t = 0.0 if x == 0 else math.copysign(
            math.sqrt(p * x * x * grown / (p + x * x * (grown - 1))), x)
        return np.array([x_t, y * math.exp(-horizon)])


class HotMiddle(Exact):
    """x' = p - x, but the simulator fails from any state above 4 (a stiff reaction that
    runs away): the middle of its box [0, 10] is out of reach; its lower corner is not."""

    coarse_names = ("x",)
    coarse_bounds = ((0.0, 10.0),)

    def evolve(self, state, p, horizon, rng):
        if state[0] > 4:
            raise RuntimeError("the integrator blew up")
        return p + (state - p) * math.exp(-horizon)


class ShortHorizons(Exact):
    """x' = -(x - p)/20, but the simulator fails for horizons over 8 (a fixed-step
    integrator that cannot take longer steps): the start's growing horizons stop there."""

    coarse_names = ("x",)
    coarse_bounds = ((-10.0, 10.0),)

    def evolve(self, state, p, horizon, rng):
        if horizon > 8:
            raise RuntimeError("step too long for the integrator")
        return p + (state - p) * math.exp(-horizon / 20)


def first_point(model, p=1.0):
    points, _ = Start.at_parameter(p).build(CoarseTimestepper(model), FiniteDifference(),
                                            Broadcast(), p)
    return points[0]


def test_a_slow_approach_is_finished_by_newton():
    """Before, the iteration ran out of its 200 steps 1e-5 away and the start failed; now
    a few Newton updates follow them."""
    point = first_point(SlowDecay())
    assert point.x[0] == pytest.approx(1.0, abs=1e-10) and point.stable


def test_a_start_that_leaves_a_saddle_goes_on_to_the_stable_state():
    """Newton from where the simulation gave up finds the saddle again, which is unstable:
    the simulation goes on from there and settles at (1, 0)."""
    point = first_point(SaddleInTheMiddle())
    assert abs(point.x[0]) == pytest.approx(1.0, abs=1e-9) and point.x[1] == pytest.approx(0)
    assert point.stable


def test_where_the_middle_of_the_box_fails_a_corner_is_tried():
    assert [s.tolist() for s in default_start_states(HotMiddle())] == [[5.0], [0.0], [10.0]]
    point = first_point(HotMiddle())
    assert point.x[0] == pytest.approx(1.0, abs=1e-10) and point.stable


def test_where_every_default_state_fails_the_error_names_each():
    class Unbounded(HotMiddle):
        coarse_bounds = ((5.0, 10.0),)  # every default state above 4

    with pytest.raises(InputError, match="from any default start state") as failed:
        first_point(Unbounded())
    assert str(failed.value).count("blew up") == 3


def test_a_given_start_state_is_not_replaced():
    """A user's state is what the start simulates from; its failure is reported as such."""
    with pytest.raises(SimulatorError, match="blew up"):
        Start.at_parameter(1.0, [5.0]).build(CoarseTimestepper(HotMiddle()),
                                             FiniteDifference(), Broadcast(), 1.0)


def test_a_simulator_that_refuses_long_horizons_ends_the_growing_ones():
    point = first_point(ShortHorizons())
    assert point.x[0] == pytest.approx(1.0, abs=1e-10) and point.stable


def test_the_default_start_traces_the_slow_model():
    branch = NewtonContinuator(p_range=(0.5, 1.5), max_points=6).trace(
        CoarseTimestepper(SlowDecay()))
    assert branch.points[0].p == 0.5 and branch.points[0].x[0] == pytest.approx(0.5)
