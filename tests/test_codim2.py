"""Fold and Hopf curves: the NO model's two folds continued in gamma meet in the analytic
cusp, the cusp normal form's fold curve is the known semicubical parabola, and the
Bogdanov-Takens normal form's Hopf and fold curves are the known line and parabola, meeting in
its BT point at the origin."""

from __future__ import annotations

import math

import attrs
import numpy as np
import pytest

from coarseframe import CoarseTimestepper
from coarseframe.codim2 import (
    FoldCurve,
    HopfCurve,
    compound,
    pair_frequencies,
    trace_fold_curve,
    trace_hopf_curve,
)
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


def gaussian_draws(seed, indices, m):
    """(len(indices), m) standard normal draws, realization i's from its own stream (a noisy
    normal form's noise: the same at every perturbation, as common random numbers need)."""
    return np.array([np.random.default_rng(seed.realization(i)).standard_normal(m)
                     for i in indices])


def rk4(rate, state, horizon, steps=20):
    """Fixed-step RK4, smooth in x and the parameters as nested differences need (an adaptive
    integrator's step choices are not); its map has exactly the equilibria and folds of the
    flow (its stability function is 1 only where f'(x) = 0), and double multipliers 1 exactly
    where the flow's Jacobian has a double zero eigenvalue."""
    x, h = np.array(state, dtype=float), horizon / steps
    for _ in range(steps):
        k1 = rate(x)
        k2 = rate(x + h / 2 * k1)
        k3 = rate(x + h / 2 * k2)
        k4 = rate(x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


class NormalForm:
    """A flow dx/dt = rate(x, p) as a deterministic timestepper (its RK4 map over T = 0.5)."""

    parameter_bounds = (-5.0, 5.0)
    parameter_default = 0.0
    horizon = 0.5
    stochastic = False
    realizations = 1

    def rate(self, x, p):
        raise NotImplementedError

    def lift(self, x, p, rng):
        return np.array(x, dtype=float)

    def evolve(self, state, p, horizon, rng):
        return rk4(lambda x: self.rate(x, p), state, horizon)

    def restrict(self, state):
        return state


@attrs.frozen
class CuspNormalForm(NormalForm):
    """dx/dt = p + b x - x^3: folds where b = 3 x^2, p = -2 x^3, a cusp at b = p = 0."""

    b: float = bounded(1.0, -1.0, 2.0, doc="the unfolding parameter")
    coarse_names = ("x",)
    coarse_bounds = ((-3.0, 3.0),)
    parameter = "p"

    def rate(self, x, p):
        return p + self.b * x - x**3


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


@attrs.frozen
class BogdanovTakensNormalForm(NormalForm):
    """dx/dt = y, dy/dt = b1 + b2 x + x^2 + s x y. Equilibria y = 0, x^2 + b2 x + b1 = 0;
    J = [[0, 1], [b2 + 2 x, s x]]: folds on b1 = b2^2 / 4 (x = -b2 / 2, where the other
    eigenvalue is -s b2 / 2), Hopf points on b1 = 0, b2 < 0 (x = 0, trace 0, omega =
    sqrt(-b2)), neutral saddles on b1 = 0, b2 > 0; the BT point at b1 = b2 = 0."""

    b2: float = bounded(-1.0, -2.0, 2.0, doc="the second unfolding parameter")
    s: float = bounded(-1.0, -1.0, 1.0, doc="the sign of the x y term")
    coarse_names = ("x", "y")
    coarse_bounds = ((-3.0, 3.0), (-3.0, 3.0))
    parameter = "b1"

    def rate(self, u, p):
        return np.array([u[1], p + self.b2 * u[0] + u[0] ** 2 + self.s * u[0] * u[1]])


def test_the_compound_matrix_has_the_products_of_eigenvalues():
    A = np.random.default_rng(3).standard_normal((4, 4))
    mu = np.linalg.eigvals(A)
    products = [mu[i] * mu[j] for i in range(4) for j in range(i + 1, 4)]
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(compound(A))),
                               np.sort_complex(np.array(products)), rtol=1e-10)
    assert compound(np.array([[2.0, 1.0], [3.0, 4.0]])).tolist() == [[5.0]]  # det


def bt_special(curve):
    return [s for s in curve.special_points if s.kind == "bogdanov-takens"]


def test_the_bt_normal_forms_hopf_curve_ends_in_its_bt_point():
    """From the Hopf point at b2 = -1 up in b2: the Hopf line b1 = 0 at x = y = 0, frequency
    sqrt(-b2), through the BT point at the origin on into the neutral saddles of b2 > 0."""
    model = BogdanovTakensNormalForm()
    hopf = SpecialPoint(kind="hopf", x=[0.0, 0.0], p=0.0, p_stderr=0.0)
    curve = trace_hopf_curve(model, hopf, "b2", p_range=(-1.5, 0.5), max_points=40)
    assert curve.stop_reason == "p_range" and curve.points[-1].p > 0.4
    assert [s.kind for s in curve.special_points] == ["bogdanov-takens"]
    bt = bt_special(curve)[0]
    np.testing.assert_allclose([*bt.x, bt.p], 0.0, atol=1e-8)
    frequencies = pair_frequencies(model, "b2", curve)
    for point, frequency in zip(curve.points, frequencies, strict=True):
        np.testing.assert_allclose(point.x, 0.0, atol=1e-8)  # (x, y, b1)
        if point.p < 0:
            assert frequency == pytest.approx(math.sqrt(-point.p), rel=1e-6)
        else:
            assert math.isnan(frequency)  # a neutral saddle, not a Hopf point
    assert np.sum(np.isnan(frequencies)) >= 1 and np.sum(np.isfinite(frequencies)) >= 5


def test_the_bt_normal_forms_fold_curve_meets_the_bt_point():
    """The fold at b2 = -1 (x = 1/2, b1 = 1/4) continued in b2: the parabola b1 = b2^2 / 4,
    through the BT point at the origin, where the second multiplier crosses 1; nothing else
    (the curve's own map has complex pairs that are no Hopf point of the model)."""
    model = BogdanovTakensNormalForm()
    fold = SpecialPoint(kind="fold", x=[0.5, 0.0], p=0.25, p_stderr=0.0)
    curve = trace_fold_curve(model, fold, "b2", p_range=(-1.5, 1.0), max_points=40)
    assert curve.stop_reason == "p_range"
    for point in curve.points:
        np.testing.assert_allclose(point.x, [-point.p / 2, 0.0, point.p**2 / 4], atol=1e-8)
    assert [s.kind for s in curve.special_points] == ["bogdanov-takens"]
    bt = bt_special(curve)[0]
    np.testing.assert_allclose([*bt.x, bt.p], 0.0, atol=1e-8)


def test_the_two_parameter_figure_turns_the_hopf_curve_at_the_bt_point(tmp_path):
    from coarseframe import plot

    model = BogdanovTakensNormalForm()
    hopf = trace_hopf_curve(model, SpecialPoint(kind="hopf", x=[0, 0], p=0.0, p_stderr=0.0),
                            "b2", p_range=(-1.5, 0.5), max_points=40)
    fold = trace_fold_curve(model, SpecialPoint(kind="fold", x=[0.5, 0], p=0.25, p_stderr=0.0),
                            "b2", p_range=(-1.5, 0.5), max_points=40)
    frequencies = [pair_frequencies(model, "b2", hopf)]
    runs = plot._curve_line(hopf, frequencies[0])
    assert [oscillating for oscillating, _ in runs] == [True, False]
    np.testing.assert_allclose(runs[0][1][-1], 0.0, atol=1e-8)  # Hopf up to the BT point
    np.testing.assert_allclose(runs[1][1][0], 0.0, atol=1e-8)
    fig = plot.plot_two_parameter([hopf], [fold], hopf_frequencies=frequencies, first="b1")
    texts = [t.get_text() for t in fig.axes[0].texts]
    assert len(texts) == 1 and texts[0].startswith("BT (b1 = ")  # found on both: one mark
    assert {h.get_label() for h in fig.legends[0].legend_handles} == {
        "Hopf", "neutral saddle", "fold", "Bogdanov-Takens"}
    assert plot.save(fig, tmp_path / "two.png").stat().st_size > 0
    with pytest.raises(InputError, match="one per curve"):
        plot.plot_two_parameter([hopf], hopf_frequencies=frequencies * 2, first="b1")


def test_hopf_curves_need_two_variables_and_a_deterministic_model():
    with pytest.raises(InputError, match="1 coarse variable; accepted: 2 to 40"):
        HopfCurve.at(CuspNormalForm(), "b", [0.5], 0.0)

    @attrs.frozen
    class Noisy(BogdanovTakensNormalForm):
        stochastic = True

    with pytest.raises(InputError, match="deterministic models only"):
        HopfCurve.at(Noisy(), "b2", [0.0, 0.0], 0.0)
    with pytest.raises(InputError, match="not an option of the model"):
        HopfCurve.at(BogdanovTakensNormalForm(), "b3", [0.0, 0.0], 0.0)

    @attrs.frozen
    class Wide(BogdanovTakensNormalForm):
        coarse_names = tuple(f"x{i}" for i in range(100))

    with pytest.raises(InputError, match=r"m = 100 coarse variables: Hopf curves are traced "
                                         r"for 2 to 40 \(the test matrix A \(\.\) A is "
                                         r"m\(m-1\)/2 = 4950 square"):
        HopfCurve.check(Wide(), "b2")


def test_a_window_without_the_start_is_refused():
    hopf = SpecialPoint(kind="hopf", x=[0.0, 0.0], p=0.0, p_stderr=0.0)
    with pytest.raises(InputError, match=r"p_range = \[0, 0.5\] does not contain b2 = -1"):
        trace_hopf_curve(BogdanovTakensNormalForm(), hopf, "b2", p_range=(0.0, 0.5))


def test_the_command_line_refuses_before_tracing(capsys):
    from coarseframe.cli import main

    assert main(["hopf-curve", "no-oxidation-ode", "--second", "gamma"]) == 2
    assert "the model has 1 coarse variable; accepted: 2 to 40" in capsys.readouterr().err



def test_a_start_newton_cannot_solve_is_an_input_error():
    far = SpecialPoint(kind="hopf", x=[2.5, -2.5], p=4.5, p_stderr=0.1)
    with pytest.raises(InputError, match=r"the Hopf point at b1 = 4.5 ± 0.1 could not be "
                                         r"followed to b2 = -1: Newton on the curve's map"):
        trace_hopf_curve(BogdanovTakensNormalForm(), far, "b2", p_range=(-1.5, 0.5))
