"""Period doublings: a real multiplier crossing -1, on the logistic map's fixed point."""

from __future__ import annotations

import numpy as np
import pytest

from coarseframe import CoarseTimestepper
from coarseframe.continuators import FeedbackContinuator, NewtonContinuator, Start
from coarseframe.flip import FlipDetector, crosses_minus_one, side_of_minus_one
from coarseframe.results import BranchPoint


class Logistic:
    """x -> r x (1 - x), once per coarse step (a map, not a flow): the fixed point
    1 - 1/r, multiplier 2 - r, doubles its period at r = 3; with ``noise``, each of
    ``realizations`` runs adds N(0, noise^2) to its image, so that the mean map is the
    exact one."""

    coarse_names = ("x",)
    coarse_bounds = ((-1.0, 2.0),)
    parameter = "r"
    parameter_bounds = (1.0, 4.0)
    parameter_default = 1.5
    horizon = 1.0

    def __init__(self, noise: float = 0.0, realizations: int = 1) -> None:
        self.noise, self.realizations = noise, realizations
        self.stochastic = noise > 0

    def lift(self, x, p, rng):
        return np.array(x, dtype=float)

    def evolve(self, state, p, horizon, rng):
        image = p * state * (1 - state)
        return image + self.noise * rng.standard_normal(image.shape) if self.noise else image

    def restrict(self, state):
        return state


def _start() -> Start:
    return Start.from_points([1 - 1 / 1.5], 1.5, [1 - 1 / 1.6], 1.6)


def _with_mu(mu: complex, stderr: float = 0.0) -> BranchPoint:
    return BranchPoint(x=[0.0], x_stderr=[0.0], p=0.0, p_stderr=0.0,
                       eigenvalues=[[mu.real, mu.imag]], stable=abs(mu) < 1, coarse_steps=1,
                       eigenvalues_stderr=[[stderr, stderr]])


def test_a_real_multiplier_crossing_minus_one_is_seen_beyond_the_noise() -> None:
    """prod(1 + mu) over the real multipliers changes sign across -1; a multiplier within
    3 standard errors of -1 decides no side, and a complex pair none at all."""
    assert crosses_minus_one(_with_mu(-0.9), _with_mu(-1.1))
    assert not crosses_minus_one(_with_mu(-0.9), _with_mu(-0.8))
    assert not crosses_minus_one(_with_mu(-0.9, 0.05), _with_mu(-1.1, 0.05))
    assert side_of_minus_one(_with_mu(complex(-1.1, 0.3))) == 0


@pytest.mark.parametrize("continuator", [FeedbackContinuator, NewtonContinuator])
def test_the_logistic_maps_period_doubling_is_located(continuator) -> None:
    """Default options: the stability change between two points at r = 3 is a flip, located
    to 1e-8 (its error bar the refinement's last change; the state, interpolated across the
    last bracket, to 1e-7), and nothing else is reported;
    before log format 13 it went unreported."""
    branch = continuator(p_range=(1.5, 3.5)).trace(CoarseTimestepper(Logistic()), _start())
    assert branch.stop_reason == "p_range"
    (flip,) = branch.special_points
    assert flip.kind == "flip" and flip.p == pytest.approx(3.0, abs=1e-8)
    assert flip.x == pytest.approx([2 / 3], abs=1e-7) and 0 < flip.p_stderr < 1e-6


@pytest.mark.parametrize("continuator", [FeedbackContinuator, NewtonContinuator])
def test_a_noisy_period_doubling_is_located_within_its_errors(continuator) -> None:
    """40 realizations with N(0, 0.01^2) noise each (the mean map exact): the flip's interval
    covers r = 3 within 4 of its standard errors, which come from the bracket's position
    errors through the interpolation (over 20 seeds per continuator their z-scores have sd
    0.96-0.97, 95 % within 2: benchmarks/flip_coverage.py)."""
    model = Logistic(noise=0.01, realizations=40)
    branch = continuator(p_range=(1.5, 3.5)).trace(
        CoarseTimestepper(model, seed=3, executor="serial"), _start())
    flips = [s for s in branch.special_points if s.kind == "flip"]
    assert len(flips) == 1 and flips[0].p_stderr > 0
    assert abs(flips[0].p - 3.0) <= 4 * flips[0].p_stderr


class TwoLogistic(Logistic):
    """Two uncoupled logistic maps, x -> r x (1 - x) and y -> s r y (1 - y): flips at r =
    3 / s and 3, close enough for one step to take both."""

    coarse_names = ("x", "y")
    coarse_bounds = ((-1.0, 2.0),) * 2
    s = 1.05

    def evolve(self, state, p, horizon, rng):
        r = np.array([p, self.s * p])
        return r * state * (1 - state)

    def fixed_point(self, r: float) -> list[float]:
        return [1 - 1 / r, 1 - 1 / (self.s * r)]


@pytest.mark.parametrize("continuator", [FeedbackContinuator, NewtonContinuator])
def test_two_period_doublings_in_one_step_are_both_located(continuator) -> None:
    """The step from r = 2.76 to 3.21 takes both flips: the sign of prod(1 + mu) does not
    change, and before log format 15 neither was reported (``separate`` = false). Separated,
    each is located by the multiplier that crossed in its piece (the one nearest -1 at the
    piece's far end is the other map's: the first flip was put at 2.979)."""
    model = TwoLogistic()
    start = Start.from_points(model.fixed_point(1.5), 1.5, model.fixed_point(1.6), 1.6)
    for separate in (True, False):
        tracer = continuator(p_range=(1.5, 3.2), detectors=[FlipDetector(separate=separate)])
        branch = tracer.trace(CoarseTimestepper(model), start)
        assert any(a.p < 3 / model.s and b.p > 3 for a, b in zip(branch.points,
                                                                 branch.points[1:]))
        flips = sorted(branch.special_points, key=lambda s: s.p)
        if separate:
            assert [f.p for f in flips] == pytest.approx([3 / model.s, 3.0], abs=1e-8)
            assert all(0 < f.p_stderr < 1e-6 for f in flips)
        else:
            assert not flips
