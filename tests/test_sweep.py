"""The sweep of fold curves (coarseframe.sweep): on the NO ODE it follows the analytic fold
curve of equation (7) to its cusp; on a noisy cusp normal form its fold points and fitted cusp
lie within their standard errors of the exact ones; the cusp fit alone is honest on synthetic
data; the command line dispatches to it."""

from __future__ import annotations

import json
import math

import attrs
import numpy as np
import pytest
from scipy.optimize import brentq

from coarseframe import CoarseTimestepper
from coarseframe.cli import main
from coarseframe.continuators import NewtonContinuator, Start
from coarseframe.errors import InputError
from coarseframe.folds import FoldDetector
from coarseframe.params import bounded
from coarseframe.results import SpecialPoint
from coarseframe.sweep import FoldSweep, HopfSweep, child_seed, fit_cusp, sweep_fold_curve
from test_codim2 import BogdanovTakensNormalForm, CuspNormalForm, NormalForm, gaussian_draws, rk4


def no_fold_kr(gamma: float, theta: float, alpha: float = 1.0) -> float:
    """The analytic fold of equation (7) nearest ``theta`` at ``gamma``: the extremum of the
    branch kr(theta) = (alpha (1 - t) - gamma t) / ((1 - t)^2 t)."""
    def slope(t: float) -> float:  # d kr / d theta, times (1 - t)^3 t^2 (same zeros)
        return (-(alpha + gamma) * (1 - t) * t
                - (alpha * (1 - t) - gamma * t) * ((1 - t) - 2 * t))

    grid = np.linspace(0.3, 0.9999, 3000)
    values = slope(grid)
    roots = [brentq(slope, grid[k], grid[k + 1])
             for k in np.nonzero(np.diff(np.sign(values)))[0]]
    t = min(roots, key=lambda r: abs(r - theta))
    return (alpha * (1 - t) - gamma * t) / ((1 - t) ** 2 * t)


def test_the_sweep_follows_the_no_odes_exact_fold_curve_through_its_cusp(ode):
    branch = NewtonContinuator(p_range=(2.0, 30.0)).trace(CoarseTimestepper(ode))
    result = FoldSweep(cusp_terms=6).run(ode, branch, "gamma", p_range=(0.0, 0.2))
    assert result.curve.stop_reason == "vanished"
    assert len(result.values) >= 15 and max(result.values) > 0.124
    for gamma, *folds in zip(result.values, *result.folds, strict=True):
        for fold in folds:
            exact = no_fold_kr(gamma, float(fold.x[0]))
            # a located fold's precision: its refinement's last change (floored at 1e-9)
            assert abs(fold.p - exact) <= max(5 * fold.p_stderr, 1e-9 * exact), gamma
    cusp = result.cusp
    assert abs(cusp.p2 - 0.125) <= max(5 * cusp.p2_stderr, 1e-7) and cusp.p2_stderr < 1e-4
    assert abs(cusp.p1 - 3.375) <= max(5 * cusp.p1_stderr, 1e-6) and cusp.p1_stderr < 1e-3
    assert abs(cusp.x[0] - 2 / 3) <= max(5 * cusp.x_stderr[0], 1e-6)
    # the curve runs from the first fold up to the cusp and back down the second
    curve = result.curve
    assert len(curve.points) == 2 * len(result.values)
    (special,) = curve.special_points
    assert special.kind == "cusp" and special.after == len(result.values) - 1
    p2 = [pt.p for pt in curve.points]
    assert p2[:len(result.values)] == sorted(p2[:len(result.values)])


@attrs.frozen
class NoisyCusp(CuspNormalForm):
    """The cusp normal form's RK4 map plus Gaussian noise of ``noise`` per realization: the
    coarse mean is the exact map, so the folds are exactly p = -/+ 2 (b/3)^(3/2) at
    x = +/- sqrt(b/3), meeting in the cusp b = p = 0."""

    noise: float = bounded(0.005, 0.0, math.inf, doc="noise of one realization")
    realizations: int = bounded(8, 1, math.inf, integer=True, doc="ensemble size")
    stochastic = True

    def run_realizations(self, x, p, horizon, seed, indices):
        mean = rk4(lambda v: self.rate(v, p), x, horizon)
        return mean + self.noise * gaussian_draws(seed, indices, len(x))


def noisy_sweep(**options):
    """A sweep of the noisy cusp down in b from 1, from the exact model's branch (its folds
    are the first values'; a noisy trace would cost seconds), the fold detector's error bars
    from 100 noise draws (from 400: time)."""
    branch = NewtonContinuator(p_range=(-1.0, 1.0)).trace(CoarseTimestepper(CuspNormalForm()))
    assert len(branch.folds) == 2
    sweep = FoldSweep(direction=-1, steps=6, detector=FoldDetector(draws=100), **options)
    return sweep, branch


def test_a_noisy_cusps_fold_points_and_cusp_are_within_their_errors():
    model = NoisyCusp(b=1.0)
    sweep, branch = noisy_sweep()
    result = sweep.run(model, branch, "b", p_range=(0.0, 1.0), seed=5)
    assert len(result.values) >= 6
    exact = lambda b, x: -np.sign(x) * 2 * (b / 3) ** 1.5  # noqa: E731
    for b, *folds in zip(result.values[1:], *[f[1:] for f in result.folds], strict=True):
        for fold in folds:
            assert fold.p_stderr > 0
            assert abs(fold.p - exact(b, fold.x[0])) <= 5 * fold.p_stderr, (b, fold)
    cusp = result.cusp
    assert cusp is not None and 0 < cusp.p2_stderr < 0.2
    assert abs(cusp.p2) <= 5 * cusp.p2_stderr
    assert abs(cusp.p1) <= 5 * cusp.p1_stderr


@attrs.frozen
class FailingCusp(NoisyCusp):
    """The noisy cusp, whose simulator fails on every call of the coarse timestepper seeded
    ``failing_seed`` (one local trace of a sweep, chosen by its seed)."""

    failing_seed: int = bounded(0, 0, math.inf, integer=True, doc="the failing seed")

    def run_realizations(self, x, p, horizon, seed, indices):
        if seed.entropy == self.failing_seed:
            raise RuntimeError("the simulator crashed")
        return super().run_realizations(x, p, horizon, seed, indices)


def test_a_value_whose_trace_fails_by_chance_is_tried_again_with_fresh_seeds():
    """The first local trace at the third value fails (its seed's simulator crashes): with
    retries, the sweep tries the value again and goes on as if nothing failed; without, the
    value counts as a failure and the step is halved."""
    sweep, branch = noisy_sweep(max_values=4)
    run = lambda model, sweep: sweep.run(model, branch, "b", p_range=(0.0, 1.0),  # noqa: E731
                                         seed=5)
    clean = run(NoisyCusp(b=1.0), sweep)
    failing = FailingCusp(b=1.0, failing_seed=child_seed(5, 2, 0))
    retried = run(failing, sweep)
    assert len(clean.values) == 5 and retried.tried[:3] == clean.tried[:3]
    assert retried.values[:4] == clean.values[:4]
    # the retry draws fresh seeds: its value's folds differ from the clean run's, those
    # before it are the same
    for side in range(2):
        assert [f.p for f in retried.folds[side][:3]] == [f.p for f in clean.folds[side][:3]]
        assert retried.folds[side][3].p != clean.folds[side][3].p
    counted = run(failing, attrs.evolve(sweep, retries=0))
    assert counted.tried[:3] == clean.tried[:3] and clean.tried[2] not in counted.values
    # the next value halfway back toward the last value found (the sweep runs down in b)
    assert counted.values[:3] == clean.values[:3]
    assert clean.tried[2] < counted.tried[3] < clean.values[2]


@attrs.frozen
class HopfCurveNormalForm(NormalForm):
    """du/dt = (p - b + i (1 + b)) u - |u|^2 u, u = z - (p, 0): the focus at (p, 0) loses its
    stability at p = b, with angular frequency 1 + b (the Hopf curve p = b, no fold)."""

    b: float = bounded(0.0, -1.0, 1.0, doc="the second parameter")
    coarse_names = ("x", "y")
    coarse_bounds = ((-3.0, 3.0), (-3.0, 3.0))
    parameter = "p"
    parameter_bounds = (-1.0, 1.0)
    trace_range = (-0.5, 0.5)

    def rate(self, x, p):
        u = complex(x[0] - p, x[1])
        du = (p - self.b + 1j * (1 + self.b)) * u - abs(u) ** 2 * u
        return np.array([du.real, du.imag])


@attrs.frozen
class NoisyHopfCurve(HopfCurveNormalForm):
    """The Hopf curve's normal form plus Gaussian noise per realization (its mean the exact
    map)."""

    noise: float = bounded(0.005, 0.0, math.inf, doc="noise of one realization")
    realizations: int = bounded(8, 1, math.inf, integer=True, doc="ensemble size")
    stochastic = True
    run_realizations = NoisyCusp.run_realizations


@pytest.mark.parametrize("noisy", [False, True])
def test_the_hopf_sweep_follows_the_normal_forms_hopf_curve_with_its_frequency(noisy):
    """The Hopf points at each b lie on p = b with frequency 1 + b: to 1e-6 exactly, within
    5 of their standard errors with noise (plus the RK4 map's own 1e-6: the noise is
    additive, so common random numbers cancel it from A, and the frequency's error is tiny;
    and for p the central difference's truncation bias, which no standard error carries: at
    the noise rule's step, h = 0.025, the exact map's A has |mu| = 1 at p - b = 6.2e-4, and h
    follows the spread of 8 realizations (+-27%), so up to 1.4e-3 at 1.5 h. A's standard
    error, 1e-17, misses it; the Hopf detector's p errors before log format 8 counted the
    points' p noise along the chord, which does not move this crossing, and covered it)."""
    model = NoisyHopfCurve() if noisy else HopfCurveNormalForm()
    sweep = HopfSweep(step=0.1, detector=attrs.evolve(HopfSweep().detector, draws=100))
    branch, result = sweep_fold_curve(model, "b", p_range=(0.0, 0.35), seed=3,
                                      executor="serial", sweep=sweep)
    assert [s.kind for s in branch.special_points] == ["hopf"]
    assert result.curve.stop_reason == "p_range" and result.values[-1] == 0.35
    assert len(result.values) == 5 and result.cusp is None
    (track,) = result.folds
    for b, hopf in zip(result.values, track, strict=True):
        if noisy:
            assert 0 < hopf.p_stderr and 0 < hopf.frequency_stderr
            assert abs(hopf.p - b) <= 5 * hopf.p_stderr + 1.4e-3, (b, hopf)
            assert abs(hopf.frequency - (1 + b)) <= 5 * hopf.frequency_stderr + 1e-6, (b, hopf)
        else:
            assert hopf.p == pytest.approx(b, abs=1e-6)
            assert hopf.frequency == pytest.approx(1 + b, rel=1e-6)


def test_the_hopf_sweep_ends_in_the_bt_normal_forms_bogdanov_takens_point():
    """The BT normal form's Hopf points (b1 = 0, frequency sqrt(-b2)) swept up in b2 from -1
    to where they end, on the fold b1 = b2^2 / 4 at the BT point b1 = b2 = 0: the sweep
    closes in on it (its local traces' starts halved where they would cross the fold,
    ``retries``), and the BT point fitted to the last frequencies is the origin within 5 of
    its standard errors (plus 1e-6)."""
    model = BogdanovTakensNormalForm(b2=-1.0)

    def state(b1):  # the stable equilibrium below the fold, x^2 - x + b1 = 0
        return np.array([(1 - math.sqrt(1 - 4 * b1)) / 2, 0.0])

    with CoarseTimestepper(model, executor="serial") as phi:
        branch = NewtonContinuator(p_range=(-0.3, 0.2)).trace(
            phi, Start.from_points(state(0.2), 0.2, state(0.19), 0.19))
    result = HopfSweep().run(model, branch, "b2", p_range=(-1.0, 0.5), seed=2)
    assert result.curve.stop_reason == "vanished" and -0.01 < result.values[-1] < 0
    for b2, hopf in zip(result.values, result.folds[0], strict=True):
        # near the BT point the pair is nearly a Jordan block: its angle is sensitive to A
        assert abs(hopf.p) < 1e-6 and hopf.frequency == pytest.approx(
            math.sqrt(-b2), rel=1e-6 if b2 < -0.5 else 1e-3)
    bt = result.cusp
    assert bt is not None and bt.kind == "bogdanov-takens" and bt.p2_stderr > 0
    for value, error in [(bt.p2, bt.p2_stderr), (bt.p1, bt.p1_stderr),
                         *zip(bt.x, bt.x_stderr, strict=True)]:
        assert abs(value) <= 5 * error + 1e-6
    assert [s.kind for s in result.curve.special_points] == ["bogdanov-takens"]


def test_a_hopf_sweep_needs_a_hopf_point():
    sweep, branch = noisy_sweep()
    with pytest.raises(InputError, match="HopfSweep follows one hopf point; the branch has 0"):
        HopfSweep().run(NoisyCusp(b=1.0), branch, "b")


def test_the_cusp_fit_is_within_its_errors_on_synthetic_folds():
    """Exact normal-form folds p1 = m(t) +/- a t^(3/2) / 2 (t = p2c - p2, mid-point linear)
    plus Gaussian noise of their stated errors: over 200 data sets the fitted cusp's
    z-scores have mean 0 and standard deviation 1 (within 4 of their standard errors)."""
    rng = np.random.default_rng(11)
    p2 = np.array([0.05, 0.07, 0.085, 0.093, 0.097, 0.099])
    p2c, p1c, slope, a = 0.1, 3.0, 2.0, 40.0
    t = p2c - p2
    sigma = 0.002
    z = []
    for _ in range(200):
        folds = [[SpecialPoint(kind="fold", x=[sign * math.sqrt(ti)], p=p1c + slope * ti
                               + sign * a * ti**1.5 / 2 + sigma * rng.standard_normal(),
                               p_stderr=sigma, x_stderr=[1e-3]) for ti in t]
                 for sign in (1.0, -1.0)]
        fit = fit_cusp(list(p2), folds)
        z.append([(fit.p2 - p2c) / fit.p2_stderr, (fit.p1 - p1c) / fit.p1_stderr])
    assert fit_cusp(list(p2[-2:]), [f[-2:] for f in folds]) is None  # no error estimate
    z = np.array(z)
    assert np.all(np.abs(z.mean(axis=0)) < 4 / math.sqrt(len(z)))
    # the sd of n normal draws has standard error about 1/sqrt(2n)
    assert np.all(np.abs(z.std(axis=0) - 1) < 4 / math.sqrt(2 * len(z)) + 0.1)


def test_same_seed_same_sweep():
    model = NoisyCusp(b=1.0)
    sweep, branch = noisy_sweep(max_values=2)
    first, second = (sweep.run(model, branch, "b", p_range=(0.0, 1.0), seed=8)
                     for _ in range(2))
    assert first.curve == second.curve and len(first.values) >= 2


def test_bad_sweep_options_are_refused(ode):
    with pytest.raises(InputError, match="direction"):
        FoldSweep(direction=0)
    with pytest.raises(InputError, match="step"):
        FoldSweep(step=0.0)
    with pytest.raises(InputError, match="spread"):
        FoldSweep(spread=0.9)
    with pytest.raises(InputError, match="not a sweep option"):
        FoldSweep.from_options(bogus=1)


def test_a_trace_stops_at_the_first_fold_with_stop_on(ode):
    branch = NewtonContinuator(p_range=(2.0, 30.0), stop_on="fold").trace(
        CoarseTimestepper(ode))
    assert branch.stop_reason == "special_point"
    assert [s.kind for s in branch.special_points] == ["fold"]
    assert branch.special_points[0].p == pytest.approx(26.020412504, rel=1e-8)


def test_the_command_line_sweeps_the_fold_curve(tmp_path, capsys):
    out = tmp_path / "folds.json"
    code = main(["fold-curve", "no-oxidation-ode", "--second", "gamma", "--p-range", "0",
                 "0.2", "--sweep", "--option", "cusp_terms=6", "--json", str(out),
                 "--plot", str(tmp_path / "folds.png")])
    assert code == 0
    err = capsys.readouterr().err
    assert "swept in gamma" in err and "cusp: gamma = 0.125" in err
    data = json.loads(out.read_text())
    assert data["stop_reason"] == "vanished" and data["continuator"] == "sweep"
    (cusp,) = data["special_points"]
    assert cusp["kind"] == "cusp" and cusp["p"] == pytest.approx(0.125, abs=1e-5)
    assert (tmp_path / "folds.png").stat().st_size > 0


def test_the_command_line_sweeps_a_hopf_curve_to_its_bogdanov_takens_point(tmp_path, capsys):
    """``hopf-curve --sweep`` (a stochastic model's default) on the CO-oxidation ODE in k:
    the Hopf points from k = 0.55 up to the BT point (k = 0.971398), which it fits, in a log
    that replays."""
    out, log = tmp_path / "hopf.json", tmp_path / "hopf.mcap"
    assert main(["hopf-curve", "co-oxidation-ode", "--set", "k=0.55", "--second", "k",
                 "--p-range", "0.55", "1.0", "--sweep", "--seed", "1", "--out", str(log),
                 "--json", str(out),
                 "--plot", str(tmp_path / "hopf.png")]) == 0
    err = capsys.readouterr().err
    assert "hopf point(s) at q2 = 1.18239 swept in k" in err
    data = json.loads(out.read_text())
    assert data["model"] == "Hopf points of CoOxidationODE" and data["stop_reason"] == "vanished"
    (bt,) = data["special_points"]
    assert bt["kind"] == "bogdanov-takens" and bt["p"] == pytest.approx(0.971398, abs=2e-5)
    assert (tmp_path / "hopf.png").stat().st_size > 0
    assert main(["replay", str(log)]) == 0
    assert "every sweep record identical" in capsys.readouterr().out


def test_the_hopf_sweep_refuses_the_continuations_options(capsys):
    for extra in (["--folds"], ["--max-points", "10"]):
        assert main(["hopf-curve", "co-oxidation-ode", "--second", "k", "--sweep",
                     *extra]) == 2
        assert f"{extra[0]}: not with a sweep" in capsys.readouterr().err


def test_the_command_line_refuses_bad_sweep_options(capsys):
    assert main(["fold-curve", "no-oxidation-ode", "--second", "gamma", "--option",
                 "bogus=1"]) == 2
    assert "not a sweep option" in capsys.readouterr().err
    assert main(["fold-curve", "no-oxidation-ode", "--second", "gamma", "--step", "0"]) == 2
    assert "nonzero" in capsys.readouterr().err


@pytest.mark.slow
def test_the_kmcs_fold_band_covers_the_mean_field_fold_curve(kmc_factory):
    """The paper-scale KMC from gamma = 0.1 (25 minutes on the 2-core machine, loaded;
    benchmarks/fold_curve_kmc.md): every swept fold within 5 of its standard errors of the
    mean-field fold at its gamma, the fitted cusp within 5 of its own of the analytic one.
    (At 40,000 sites the lower fold's local trace at gamma = 0.103 runs past it unseen, on to
    the upper fold, and the sweep stops there.)"""
    from coarseframe.sweep import sweep_fold_curve

    kmc = kmc_factory(gamma=0.1)
    _, result = sweep_fold_curve(kmc, "gamma", p_range=(0.1, 0.15), seed=1)
    assert len(result.values) >= 6
    for gamma, *folds in zip(result.values[1:], *[f[1:] for f in result.folds], strict=True):
        for fold in folds:
            assert abs(fold.p - no_fold_kr(gamma, float(fold.x[0]))) <= 5 * fold.p_stderr
    cusp = result.cusp
    assert abs(cusp.p2 - 0.125) <= 5 * cusp.p2_stderr and cusp.p2_stderr < 0.005
    assert abs(cusp.p1 - 3.375) <= 5 * cusp.p1_stderr and cusp.p1_stderr < 0.05
