"""Fold curves: the NO model's two folds continued in gamma meet in the analytic cusp, and the
cusp normal form's fold curve is the known semicubical parabola."""

from __future__ import annotations

import math

import attrs
import numpy as np
import pytest

from coarseframe import CoarseTimestepper
from coarseframe.codim2 import FoldCurve, trace_fold_curve
from coarseframe.continuators import NewtonContinuator
from coarseframe.errors import InputError
from coarseframe.params import bounded
from coarseframe.results import SpecialPoint


def test_no_folds_in_gamma_meet_in_the_analytic_cusp(ode):
    """f = alpha (1 - t) - gamma t - kr (1 - t)^2 t: f = f' = f'' = 0 at t = 2/3,
    kr = 3 (alpha + gamma), gamma = alpha / 8 (alpha = 1: kr = 3.375, gamma = 0.125)."""
    branch = NewtonContinuator(p_range=(2.0, 30.0)).trace(CoarseTimestepper(ode))
    curve = trace_fold_curve(ode, branch.folds[0], "gamma", p_range=(0.0, 0.2))
    cusps = [s for s in curve.special_points if s.kind == "cusp"]
    assert len(cusps) == 1
    np.testing.assert_allclose([cusps[0].x[0], cusps[0].x[1], cusps[0].p],
                               [2 / 3, 3.375, 0.125], rtol=1e-6)
    for point in curve.points:  # every point is a fold of the model at its gamma
        theta, kr, gamma = point.x[0], point.x[1], point.p
        rate = 1 - theta - gamma * theta - kr * (1 - theta) ** 2 * theta
        slope = -1 - gamma - kr * (1 - theta) * (1 - 3 * theta)
        assert abs(rate) < 1e-8 and abs(slope) < 1e-7  # the curve's floor: 1e-10 relative


@attrs.frozen
class CuspNormalForm:
    """dx/dt = p + b x - x^3: folds where b = 3 x^2, p = -2 x^3, a cusp at b = p = 0."""

    b: float = bounded(1.0, -1.0, 2.0, doc="the unfolding parameter")
    coarse_names = ("x",)
    coarse_bounds = ((-3.0, 3.0),)
    parameter = "p"
    parameter_bounds = (-5.0, 5.0)
    parameter_default = 0.0
    horizon = 0.5
    stochastic = False
    realizations = 1

    def lift(self, x, p, rng):
        return np.array(x, dtype=float)

    def evolve(self, state, p, horizon, rng):
        """Fixed-step RK4, smooth in x and the parameters as nested differences need (an
        adaptive integrator's step choices are not); its map has exactly the equilibria and
        folds of the flow (its stability function is 1 only where f'(x) = 0)."""
        rate = lambda x: p + self.b * x - x**3  # noqa: E731
        x, h = np.array(state, dtype=float), horizon / 20
        for _ in range(20):
            k1 = rate(x)
            k2 = rate(x + h / 2 * k1)
            k3 = rate(x + h / 2 * k2)
            k4 = rate(x + h * k3)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return x

    def restrict(self, state):
        return state


def test_the_normal_forms_fold_curve_and_cusp():
    model = CuspNormalForm()
    x = math.sqrt(1 / 3)
    fold = SpecialPoint(kind="fold", x=[x], p=-2 * x**3, p_stderr=0.0)
    curve = trace_fold_curve(model, fold, "b", p_range=(-0.5, 1.0), first_step=-1e-3,
                             max_points=40)
    for point in curve.points:
        assert point.x[1] == pytest.approx(-2 * np.sign(point.x[0]) * (point.p / 3) ** 1.5,
                                           abs=1e-8)
    cusps = [s for s in curve.special_points if s.kind == "cusp"]
    assert len(cusps) == 1
    np.testing.assert_allclose([*cusps[0].x, cusps[0].p], [0.0, 0.0, 0.0], atol=1e-6)


def test_bad_second_parameters_are_refused(ode):
    with pytest.raises(InputError, match="not an option of the model"):
        FoldCurve.at(ode, "beta", [0.5], 4.0)
    with pytest.raises(InputError, match="bifurcation parameter"):
        FoldCurve.at(ode, "kr", [0.5], 4.0)


def test_the_command_line_traces_the_fold_curve(tmp_path, capsys):
    from coarseframe.cli import main

    out = tmp_path / "curve.json"
    assert main(["fold-curve", "no-oxidation-ode", "--second", "gamma", "--p-range", "0",
                 "0.2", "--json", str(out)]) == 0
    err = capsys.readouterr().err
    assert "cusp: gamma = 0.125 " in err and out.stat().st_size > 0
    assert main(["fold-curve", "no-oxidation-ode", "--second", "beta"]) == 2
    assert "not an option of the model (options: alpha, gamma, kr, T)" in capsys.readouterr().err
