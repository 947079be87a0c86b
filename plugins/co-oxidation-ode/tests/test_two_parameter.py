"""The CO-oxidation model's Hopf and fold curves in (q2, k) and (q2, q4) against an independent
computation with the analytic Jacobian and scipy's root finding: every point of the Hopf
curve through the branch's first Hopf point (k = 0.4) is a Hopf point of the ODE (f = 0,
c1 c2 = c3, c2 = omega^2 > 0) with omega = arg(mu)/T, or past a Bogdanov-Takens point a
neutral saddle (c2 < 0), and its BT points are the ODE's (f = 0, det J = 0, c2 = 0), which the
fold curve through the cusp meets too."""

from __future__ import annotations

import json
import math

import attrs
import numpy as np
import pytest
from coarseframe_co_oxidation_ode import CoOxidationODE

from coarseframe import CoarseTimestepper
from coarseframe.codim2 import pair_frequencies, trace_fold_curve, trace_hopf_curve
from coarseframe.continuators import NewtonContinuator

MODEL = CoOxidationODE()
WINDOW = (0.1, 1.0)
"""Of k: both BT points (k = 0.722, 0.971) and the Hopf curve's turn (k = 0.164) inside."""


@pytest.fixture(scope="module")
def branch():
    with CoarseTimestepper(MODEL, executor="serial") as phi:
        return NewtonContinuator(p_range=MODEL.trace_range).trace(phi)


@pytest.fixture(scope="module")
def hopf_curves(branch):
    hopf = next(s for s in branch.special_points if s.kind == "hopf")
    return [trace_hopf_curve(MODEL, hopf, "k", p_range=WINDOW, first_step=sign * 1e-3)
            for sign in (1, -1)]


@pytest.fixture(scope="module")
def analytic_bt():
    return MODEL.bogdanov_takens(np.linspace(0.4, 1.2, 9))


def check_against_the_ode(curve, second):
    """Every point of a Hopf curve in ``second`` is a Hopf point of the ODE (to 1e-6
    relative, solved for on the plane through it normal to the curve's chord between its
    neighbours), with omega = arg(mu)/T, or a neutral saddle (c2 <= 0) with frequency NaN;
    the counts of each."""
    z = np.array([[*pt.x, pt.p] for pt in curve.points])
    counts = [0, 0]
    frequencies = pair_frequencies(MODEL, second, curve)
    for k, frequency in enumerate(frequencies):
        chord = z[min(k + 1, len(z) - 1)] - z[max(k - 1, 0)]
        solved, omega = MODEL.hopf_point_on(second, z[k], chord)
        np.testing.assert_allclose(z[k], solved, rtol=1e-6)
        if math.isnan(omega):
            assert math.isnan(frequency)  # past a BT point: a neutral saddle
        else:
            assert frequency == pytest.approx(omega, rel=1e-6)
        counts[math.isnan(omega)] += 1
    return counts


def test_every_point_of_the_hopf_curve_is_a_hopf_point_of_the_ode(hopf_curves):
    """Both curves across the window; at least 30 of their points Hopf points (37 with log
    format 14's step control, 40 and more before, whose steps shrank physically after the
    turn in k), at least one a neutral saddle."""
    counts = np.sum([check_against_the_ode(curve, "k") for curve in hopf_curves], axis=0)
    assert all(curve.stop_reason == "p_range" for curve in hopf_curves)
    assert counts[0] >= 30 and counts[1] >= 1


def test_the_hopf_curve_turns_in_k_and_ends_in_the_odes_bt_points(hopf_curves, analytic_bt):
    kinds = [[s.kind for s in curve.special_points] for curve in hopf_curves]
    assert kinds == [["bogdanov-takens"], ["fold", "bogdanov-takens"]]  # fold: a turn in k
    turn = hopf_curves[1].special_points[0]
    assert turn.p == pytest.approx(0.16446, abs=1e-5)
    assert len(analytic_bt) == 2
    found = sorted((s for c in hopf_curves for s in c.special_points
                    if s.kind == "bogdanov-takens"), key=lambda s: s.p)
    for special, (u, q2, k) in zip(found, analytic_bt, strict=True):
        np.testing.assert_allclose([*special.x, special.p], [*u, q2, k], rtol=1e-6)


def test_the_fold_curve_through_the_cusp_meets_both_bt_points(branch, analytic_bt):
    fold = branch.folds[1]  # the lower one, q2 = 1.04205
    curves = [trace_fold_curve(MODEL, fold, "k", p_range=WINDOW, first_step=sign * 1e-3)
              for sign in (1, -1)]
    assert [[s.kind for s in c.special_points] for c in curves] == [
        ["bogdanov-takens"], ["cusp", "bogdanov-takens"]]
    found = sorted((s for c in curves for s in c.special_points
                    if s.kind == "bogdanov-takens"), key=lambda s: s.p)
    for special, (u, q2, k) in zip(found, analytic_bt, strict=True):
        np.testing.assert_allclose([*special.x, special.p], [*u, q2, k], rtol=1e-6)
    for curve in curves:  # every point one of the ODE's folds at its k (det J = 0, brentq)
        for point in curve.points:
            folds = attrs.evolve(MODEL, k=point.p).folds()
            u, q2 = min(folds, key=lambda f: np.linalg.norm(f[0] - point.x[:3]))
            np.testing.assert_allclose(point.x, [*u, q2], rtol=1e-6)


def test_the_command_line_writes_the_curves_and_their_frequency(tmp_path, capsys):
    from coarseframe.cli import main

    out, png = tmp_path / "curves.json", tmp_path / "curves.png"
    assert main(["hopf-curve", "co-oxidation-ode", "--second", "k", "--p-range", "0.39",
                 "0.41", "--json", str(out), "--plot", str(png)]) == 0
    err = capsys.readouterr().err
    assert "the Hopf point at q2 = 1.0409916 continued in k, up" in err
    assert "frequency arg(mu)/T along the Hopf curve: 0.05" in err
    data = json.loads(out.read_text())
    assert len(data["hopf_curves"]) == 2 and data["fold_curves"] == []
    for curve in data["hopf_curves"]:
        assert len(curve["frequency"]) == len(curve["points"])
        assert all(f == pytest.approx(0.0591, abs=2e-4) for f in curve["frequency"])
    assert png.stat().st_size > 0
    assert main(["hopf-curve", "co-oxidation-ode", "--second", "k", "--max-points", "2"]) == 2
    assert "max_points = 2 is outside the accepted range [3, inf)" in capsys.readouterr().err


def test_in_q4_the_hopf_curve_runs_between_two_bt_points_as_neutral_saddles(branch):
    """The steady states and folds do not depend on q4 (ds/dt = 0 gives s = z/k): the BT
    points are where c2 = 0 at the two folds of k = 0.4 (brentq in q4). Up in q4 from the
    first Hopf point the curve meets the upper fold's BT point, goes on as neutral saddles,
    turns, meets the lower fold's and comes back down as the other Hopf points."""
    from scipy.optimize import brentq

    hopf = next(s for s in branch.special_points if s.kind == "hopf")
    curve = trace_hopf_curve(MODEL, hopf, "q4", p_range=(0.02, 0.3))
    assert [s.kind for s in curve.special_points] == ["bogdanov-takens", "fold",
                                                      "bogdanov-takens"]
    expected = []
    for u, q2 in reversed(MODEL.folds()):  # the upper fold (q2 = 1.0522) first
        q4 = brentq(lambda q: attrs.evolve(MODEL, q4=q).invariants(u, q2)[1], 0.01, 1.0,
                    xtol=1e-15)
        expected.append([*u, q2, q4])
    bts = [s for s in curve.special_points if s.kind == "bogdanov-takens"]
    for special, reference in zip(bts, expected, strict=True):
        np.testing.assert_allclose([*special.x, special.p], reference, rtol=1e-6)
    frequency = pair_frequencies(MODEL, "q4", curve)
    between = np.arange(len(curve.points))
    between = (between > bts[0].after) & (between <= bts[1].after)
    assert np.all(np.isnan(frequency[between])) and np.all(np.isfinite(frequency[~between]))
    hopf_points, neutral = check_against_the_ode(curve, "q4")
    assert neutral == np.sum(between) >= 1 and hopf_points >= 15


def test_the_hopf_sweep_agrees_with_the_odes_hopf_points_up_to_the_bt_point(branch,
                                                                            analytic_bt):
    """The sweep of the first Hopf point in k (``HopfSweep``, the stochastic models' way,
    here exact) finds at each k the ODE's Hopf point (analytic, at that k) to 1e-6 relative,
    its frequency to 1e-6 up to k = 0.7 (k = 0.971398 at the BT point: nearer it the pair
    is nearly a Jordan block, its angle sensitive to the estimate of A, off by 9e-6 at 0.75
    and 8e-3 at 0.9706); the sweep ends there, past which the pair collides inside the local trace's bracket
    and no Hopf point is taken, and the BT point fitted to the last frequencies is the ODE's
    to 2e-5 (its own error bars, of an exact model's misfit alone, are smaller)."""
    from coarseframe.sweep import HopfSweep

    hopf = next(s for s in branch.special_points if s.kind == "hopf")
    result = HopfSweep().run(MODEL, branch, "k", p_range=(0.4, 1.0), folds=[hopf], seed=1)
    assert result.curve.stop_reason == "vanished"
    assert 0.97 < result.values[-1] < 0.971398 < max(result.tried)
    for k, point in zip(result.values, result.folds[0], strict=True):
        u, q2, omega = min(attrs.evolve(MODEL, k=k).hopf_points(),
                           key=lambda e: abs(e[1] - point.p))
        assert point.p == pytest.approx(q2, rel=1e-6)
        np.testing.assert_allclose(point.x, u[:len(point.x)], rtol=1e-6, atol=1e-8)
        # measured: 7e-10 up to k = 0.68, 9e-6 at 0.75, growing to 8e-3 at 0.9706
        assert point.frequency == pytest.approx(omega, rel=1e-6 if k < 0.7 else
                                                1e-4 if k < 0.9 else 1e-2)
    (u, q2, k), = [bt for bt in analytic_bt if abs(bt[2] - 0.9714) < 1e-3]
    fit = result.cusp
    assert fit.kind == "bogdanov-takens"
    assert abs(fit.p2 - k) < 2e-5 and abs(fit.p1 - q2) < 2e-5
    np.testing.assert_allclose(fit.x, u[:len(fit.x)], atol=2e-5)
