"""The Hopf detector: on maps whose multipliers are known, and along the branch of the Hopf
normal form, whose pair e^{(p + i omega) T} crosses the unit circle at p = 0."""

from __future__ import annotations

import math

import attrs
import numpy as np
import pytest

from coarseframe import CoarseTimestepper
from coarseframe.continuators import FeedbackContinuator, NewtonContinuator, Start
from coarseframe.hopf import crosses_circle, leading_pair
from coarseframe.results import BranchPoint

OMEGA, T = 1.3, 1.0


def _map_point(p: float, stderr: float = 0.0) -> BranchPoint:
    """A point whose A is e^p R(omega T): a pair of modulus e^p at angles +-omega T."""
    c, s = math.cos(OMEGA * T), math.sin(OMEGA * T)
    A = math.exp(p) * np.array([[c, -s], [s, c]])
    mu = np.linalg.eigvals(A)
    return BranchPoint(x=[0.0, 0.0], x_stderr=[0.0, 0.0], p=p, p_stderr=0.0,
                       eigenvalues=np.column_stack([mu.real, mu.imag]),
                       stable=bool(np.all(np.abs(mu) < 1)), coarse_steps=1, A=A,
                       A_stderr=np.full((2, 2), stderr), B=[1.0, 0.0], B_stderr=[0.0, 0.0])


def test_a_pair_crossing_the_circle_is_seen_and_noise_is_not_taken_for_one():
    assert leading_pair(_map_point(0.1)) == pytest.approx(
        math.exp(0.1) * complex(math.cos(OMEGA), math.sin(OMEGA)))
    assert crosses_circle(_map_point(-0.1), _map_point(0.2))
    assert not crosses_circle(_map_point(0.1), _map_point(0.2))
    assert not crosses_circle(_map_point(-0.01, stderr=0.05), _map_point(0.2))


@attrs.frozen
class HopfNormalForm:
    """dz/dt = (p + i omega) u - |u|^2 u for u = z - (p, 0): a focus at (p, 0) that loses its
    stability to a limit cycle at p = 0; flown exactly (polar coordinates)."""

    coarse_names = ("x", "y")
    coarse_bounds = ((-2.0, 2.0), (-2.0, 2.0))
    parameter = "p"
    parameter_bounds = (-1.0, 1.0)
    parameter_default = -0.5
    horizon = T
    stochastic = False
    realizations = 1

    def lift(self, x, p, rng):
        return np.array(x, dtype=float)

    def evolve(self, state, p, horizon, rng):
        u = complex(state[0] - p, state[1])
        r0 = abs(u)
        growth = math.expm1(2 * p * horizon) / p if p != 0 else 2 * horizon
        r = r0 * math.exp(p * horizon) / math.sqrt(1 + r0 * r0 * growth)
        u = r * np.exp(1j * (np.angle(u) + OMEGA * horizon)) if r0 > 0 else 0j
        return np.array([u.real + p, u.imag])

    def restrict(self, state):
        return state


@pytest.mark.parametrize("continuator", [FeedbackContinuator, NewtonContinuator])
def test_the_normal_forms_hopf_point_is_located_with_its_frequency(continuator):
    branch = continuator(p_range=(-0.5, 0.5)).trace(CoarseTimestepper(HopfNormalForm()),
                                                   Start.at_parameter(-0.5))
    assert branch.stop_reason == "p_range"
    hopf = [s for s in branch.special_points if s.kind == "hopf"]
    assert len(hopf) == 1 and not branch.folds
    assert hopf[0].p == pytest.approx(0.0, abs=1e-8)
    np.testing.assert_allclose(hopf[0].x, [0.0, 0.0], atol=1e-8)
    assert hopf[0].frequency == pytest.approx(OMEGA, rel=1e-8)
    stable = [pt.stable for pt in branch.points]
    assert stable == sorted(stable, reverse=True) and not stable[-1]  # settled beyond it too


def test_a_complex_pair_turning_real_outside_the_circle_is_not_a_crossing():
    """Near a fold a complex pair outside the circle meets on the real axis: the leading pair
    is then the next one, inside, so |mu| - 1 of the leading pair changes sign; the number
    of multipliers outside does not, and no Hopf point is reported (``counted``)."""
    def point(multipliers: list[complex]) -> BranchPoint:
        mu = np.array(multipliers, dtype=np.complex128)
        return BranchPoint(x=[0.0], x_stderr=[0.0], p=0.0, p_stderr=0.0,
                           eigenvalues=np.column_stack([mu.real, mu.imag]),
                           stable=False, coarse_steps=1)

    before = point([1.4 + 0.1j, 1.4 - 0.1j, 0.2 + 0.1j, 0.2 - 0.1j, 0.05])
    after = point([1.5, 1.3, 0.2 + 0.1j, 0.2 - 0.1j, 0.05])
    assert not crosses_circle(before, after)
    assert crosses_circle(before, after, counted=False)
    inside = point([0.9 + 0.1j, 0.9 - 0.1j, 0.05])
    outside = point([1.1 + 0.1j, 1.1 - 0.1j, 0.05])
    assert crosses_circle(inside, outside) and crosses_circle(inside, outside, counted=False)
