"""The Hopf detector: on maps whose multipliers are known, and along the branch of the Hopf
normal form, whose pair e^{(p + i omega) T} crosses the unit circle at p = 0."""

from __future__ import annotations

import math

import attrs
import numpy as np
import pytest
from exact_models import BrusselatorChain

from coarseframe import CoarseTimestepper
from coarseframe.continuators import FeedbackContinuator, NewtonContinuator, Start
from coarseframe.detect import complex_outside, crossings, real, real_outside, several
from coarseframe.folds import FoldDetector, crosses_one
from coarseframe.hopf import HopfDetector, crosses_circle, leading_pair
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


def _point(A: np.ndarray, p: float = 0.0) -> BranchPoint:
    mu = np.linalg.eigvals(A)
    m = len(A)
    return BranchPoint(x=np.zeros(m), x_stderr=np.zeros(m), p=p, p_stderr=0.0,
                       eigenvalues=np.column_stack([mu.real, mu.imag]),
                       stable=bool(np.all(np.abs(mu) < 1)), coarse_steps=1, A=A,
                       A_stderr=np.zeros((m, m)), B=np.ones(m), B_stderr=np.zeros(m))


def _focus(modulus: float, angle: float = 0.3) -> np.ndarray:
    """A pair modulus * exp(+-i angle) beside a fast real multiplier 0.01."""
    c, s = math.cos(angle), math.sin(angle)
    A = np.diag([0.0, 0.0, 0.01])
    A[:2, :2] = modulus * np.array([[c, -s], [s, c]])
    return A


def test_a_pair_that_collided_on_the_real_axis_is_continued_by_the_real_pair():
    """A stable focus on one side, a saddle (real 1.3 and 0.9, product > 1) on the other: the
    pair crossed the circle and then collided (one step over a Hopf point and a fold). Two
    real pairs (a neutral saddle between them) are no Hopf crossing."""
    stable_focus, saddle = _point(_focus(0.95)), _point(np.diag([1.3, 0.9, 0.01]))
    assert leading_pair(saddle) is None
    assert crosses_circle(stable_focus, saddle) and crosses_circle(saddle, stable_focus)
    assert not crosses_circle(stable_focus, saddle, real_pairs=False)
    assert not crosses_circle(_point(np.diag([1.3, 0.7, 0.01])), saddle)


@attrs.define
class _Context:
    """What the detector asks of a trace, for points whose pair has modulus exp(g(p)),
    g(p) = (exp(2 (p + 0.5)) - e) / 10: convex, zero at p = 0."""

    points: tuple
    tolerance: float = 1e-12
    phi: object = attrs.field(factory=lambda: type("Phi", (), {"horizon": 1.0})())

    @staticmethod
    def at(p: float) -> BranchPoint:
        g = (math.exp(2 * (p + 0.5)) - math.e) / 10
        return _point(_focus(math.exp(g)), p)

    def solve_between(self, left, right, fraction, rough=False):
        return self.at(left.p + fraction * (right.p - left.p))

    @staticmethod
    def relinearized(point: BranchPoint) -> BranchPoint:
        """As a DetectionContext without a linearizer: the point as it is."""
        return point


@pytest.mark.parametrize("illinois", [True, False])
def test_illinois_refinement_closes_in_where_plain_regula_falsi_stalls(illinois):
    context = _Context((_Context.at(-0.5), _Context.at(0.5)))
    found = HopfDetector(illinois=illinois, precision=0.0).detect(context)
    assert len(found) == 1 and found[0].frequency == pytest.approx(0.3, rel=1e-12)
    if illinois:
        assert abs(found[0].p) < 1e-10 and found[0].p_stderr < 1e-10
    else:  # one end stays put; 12 refinements leave it far off
        assert abs(found[0].p) > 1e-6


def test_the_hopf_refinement_asks_for_rough_points():
    """The Hopf detector locates a crossing to its precision (1e-6), far coarser than an
    exact slow-subspace trace's own points (slow_tolerance, 1e-8): every extra point it
    solves, the crossing's own included, is a rough one (:meth:`DetectionContext.solve`),
    which falls back to the plain solver where the trace gives no rough one."""
    from coarseframe.arc import Arc, Scaling
    from coarseframe.detect import DetectionContext

    asked = []

    @attrs.define
    class Recording(_Context):
        def solve_between(self, left, right, fraction, rough=False):
            asked.append(rough)
            return super().solve_between(left, right, fraction)

    assert HopfDetector().detect(Recording((_Context.at(-0.5), _Context.at(0.5))))
    assert len(asked) > 1 and all(asked)
    calls = []
    context = DetectionContext(None, (), Scaling(np.ones(2)), 1e-12,
                               lambda arc: calls.append("plain"))
    arc = Arc(np.zeros(2), np.array([1.0, 0.0]), 0.1, Scaling(np.ones(2)))
    context.solve(arc, rough=True)
    context.rough_solver = lambda arc: calls.append("rough")
    context.solve(arc, rough=True)
    context.solve(arc)
    assert calls == ["plain", "rough", "plain"]


def test_a_crossing_onto_a_point_within_the_noise_is_bridged():
    """Stable, then a point with |mu| - 1 within 3 standard errors of 0, then unstable: the
    crossing is found between the outer two (and not again at the next point)."""
    inside, noisy, outside = _map_point(-0.05), _map_point(0.001, stderr=0.01), _map_point(0.05)
    context = attrs.evolve(_Context((inside, noisy, outside)), tolerance=1e-12)
    bridged = HopfDetector(exact_refinements=0).detect(context)
    assert len(bridged) == 1 and bridged[0].after == 0
    a, b = math.expm1(-0.05), math.expm1(0.05)  # |mu| - 1 at the ends, interpolated
    assert bridged[0].p == pytest.approx(-0.05 + 0.1 * a / (a - b), abs=1e-15)
    assert HopfDetector(bridge=False).detect(context) == []
    later = attrs.evolve(context, points=(inside, noisy, outside, _map_point(0.1)))
    assert HopfDetector().detect(later) == []


@pytest.mark.parametrize("angle_noise", [True, False])
def test_the_frequency_error_includes_the_noise_of_the_angles(angle_noise):
    """Pairs of modulus e^-0.1 and e^0.1 at angle OMEGA T, A's entries with standard error
    0.01: the frequency's standard error against a brute-force one (A drawn at both ends, the
    interpolation redone), within 15 %; without the ends' angle noise it is far too small."""
    stderr = 0.01
    left, right = _map_point(-0.1, stderr), _map_point(0.1, stderr)
    found = HopfDetector(refinements=0, angle_noise=angle_noise, draws=4000).detect(
        _Context((left, right)))
    rng = np.random.default_rng(1)
    frequencies = []
    for _ in range(4000):
        mu = [leading_pair(_point(pt.A + stderr * rng.standard_normal((2, 2)))) for pt in
              (left, right)]
        if None in mu or (abs(mu[0]) - 1) * (abs(mu[1]) - 1) >= 0:
            continue
        t = (abs(mu[0]) - 1) / (abs(mu[0]) - abs(mu[1]))
        frequencies.append(abs(np.angle((1 - t) * mu[0] + t * mu[1])) / T)
    brute = float(np.std(frequencies, ddof=1))
    if angle_noise:
        assert found[0].frequency_stderr == pytest.approx(brute, rel=0.15)
    else:
        assert found[0].frequency_stderr < 0.3 * brute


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
    # across a fold too (a real multiplier crosses 1, so the count changes by one): the
    # tubular reactor's ignition fold, m = 100; the pair 1.25 +- 0.57i collided into 2.59
    # and 0.99, which continue it (``continued``), and the leading pair is another, inside
    before = point([1.248 + 0.567j, 1.248 - 0.567j, 0.081 + 0.176j, 0.081 - 0.176j, 0.005])
    after = point([2.585, 0.988, 0.047 + 0.164j, 0.047 - 0.164j, 2.3e-5])
    assert crosses_circle(before, after) and not crosses_circle(before, after, continued=True)
    assert not crosses_circle(after, before, continued=True)
    assert crosses_circle(inside, outside, continued=True)
    assert crosses_circle(outside, inside, continued=True)


def _frequency_study():
    """benchmarks/hopf_frequency_z.py, imported by path (benchmarks is no package)."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "hopf_frequency_z.py"
    spec = importlib.util.spec_from_file_location("hopf_frequency_z", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("adaptive", [True, False])
def test_a_noisy_hopf_points_errors_cover_the_exact_one(adaptive):
    """The noisy Bogdanov-Takens normal form at b2 = -0.9, 12 seeds (8 s), with and without
    ``adaptive_ensemble``: the mean square z of p and of the frequency against the exact
    map's Hopf point within the two-sided 0.2% chi-square band of 12 standard normal draws.
    Without ``relinearize`` and ``position_noise`` the frequency's is 11 (rms z 3.3): a
    point's position error moves the pair measured there, and the frequency's error bar did
    not carry it. (When ``adaptive_ensemble`` was added, its arcs of 10 of the 16 realizations
    made a second, spurious Hopf point in 2 of these seeds: benchmarks/adaptive_ensemble.md.)"""
    from scipy import stats

    z, _ = _frequency_study().z_scores(-0.9, range(12), adaptive_ensemble=adaptive)
    low, high = (stats.chi2.ppf(q, len(z)) / len(z) for q in (0.001, 0.999))
    assert len(z) >= 11
    for column in z.T:
        assert low < float(np.mean(column ** 2)) < high


@attrs.define
class _Relinearizing(_Context):
    """A noisy trace's context: its points carry their predictors' linearizations (``own``
    maps a point's p to the one at the point itself)."""

    own: dict = attrs.field(factory=dict)

    def relinearized(self, point: BranchPoint) -> BranchPoint:
        return self.own.get(point.p, point)


def _noisy(point: BranchPoint, p: float | None = None) -> BranchPoint:
    """``point`` (at ``p``, if given) with A's noise 1e-5 and (x, p)'s 1e-4."""
    m = point.A.shape[0]
    return attrs.evolve(point, p=point.p if p is None else p,
                        x_stderr=np.full(len(point.x), 1e-4), p_stderr=1e-4,
                        A_stderr=np.full((m, m), 1e-5))


@pytest.mark.parametrize("relinearize", [True, False])
def test_a_crossing_is_judged_by_the_points_own_linearizations(relinearize):
    """A noisy point carries its predictor's linearization: at p = 0.2, one made at -0.2
    puts its pair inside the circle, so the crossing (at p = 0) seems to lie between 0.2 and
    0.5. Judged by the point's own, it lies one point earlier; and between -0.5 and the
    point at -0.3 that seemed outside, nowhere."""
    at = _Context.at
    inside = _noisy(at(-0.2), p=0.2)
    late = _Relinearizing((_noisy(at(-0.5)), inside, _noisy(at(0.5))),
                          own={0.2: _noisy(at(0.2))})
    found = HopfDetector(relinearize=relinearize).detect(late)
    assert len(found) == 1
    if relinearize:
        assert found[0].after == 0 and abs(found[0].p) < 1e-3
    else:
        assert found[0].after == 1 and found[0].p > 0.2
    outside = _noisy(at(0.3), p=-0.3)
    nowhere = _Relinearizing((_noisy(at(-0.5)), outside), own={-0.3: _noisy(at(-0.3))})
    assert len(HopfDetector(relinearize=relinearize, refinements=0).detect(nowhere)) == (
        0 if relinearize else 1)


@pytest.mark.parametrize("continuator", [FeedbackContinuator, NewtonContinuator])
def test_a_pde_beyond_its_hopf_and_turing_points_is_traced_with_defaults(continuator):
    """64 variables, default options: the Hopf points of the uniform mode at b = 2 with
    frequency 1 and of the first cosine mode, and the Turing crossing, all located, and the
    trace runs on to the end of its window. One step takes all three: the second Hopf point
    is found by separating it from the first (the detector's ``separate``; before log format
    15 it went unreported). Beyond the first Hopf point p has no authority over the modes
    that must move; ``feedback`` then finds each point by Newton steps on its model
    (``newton_fallback``): before log format 13 it stopped with ``step_underflow``, every
    design failing, its Hopf point unrefined at 2.14 +- 0.27."""
    model = BrusselatorChain()
    uniform = np.concatenate([np.full(model.cells, model.a), np.full(model.cells, 1 / model.a)])
    branch = continuator(p_range=(1.0, 3.0)).trace(CoarseTimestepper(model),
                                                   Start.at_parameter(1.0, uniform))
    assert branch.stop_reason == "p_range"
    hopf = sorted((s for s in branch.special_points if s.kind == "hopf"), key=lambda s: s.p)
    exact = model.hopf(3.0)
    assert exact[0] == pytest.approx((1 + model.a**2, model.a)) and len(exact) == 2
    assert [(s.p, s.frequency) for s in hopf] == [pytest.approx(e, rel=1e-5) for e in exact]
    crossing = [s for s in branch.special_points if s.kind == "multiplier-crossing"]
    assert len(crossing) == 1
    assert abs(crossing[0].p - model.turing()) <= max(crossing[0].p_stderr, 1e-6)


def test_several_crossings_are_told_from_collisions_off_the_circle():
    """A step's ends say several crossings happened when a count changed by two crossings
    or more beyond what collisions off the circle explain (``detect.several``)."""
    def point(multipliers: list[complex]) -> BranchPoint:
        mu = np.array(multipliers, dtype=np.complex128)
        return BranchPoint(x=[0.0], x_stderr=[0.0], p=0.0, p_stderr=0.0,
                           eigenvalues=np.column_stack([mu.real, mu.imag]),
                           stable=False, coarse_steps=1)

    def above_one(pt: BranchPoint) -> int:
        mu = pt.multipliers
        return int(np.sum(real(mu) & (mu.real > 1)))

    two_pairs_in = point([0.9 + 0.3j, 0.9 - 0.3j, 0.8 + 0.2j, 0.8 - 0.2j])
    two_pairs_out = point([1.2 + 0.3j, 1.2 - 0.3j, 1.1 + 0.2j, 1.1 - 0.2j])
    four_real_out = point([1.5, 1.4, 1.3, 1.2])
    assert several(two_pairs_in, two_pairs_out, complex_outside, 2, real_outside)
    assert several(two_pairs_out, two_pairs_in, complex_outside, 2, real_outside)
    # both pairs collided on the real axis outside the circle: nothing crossed it
    assert not several(two_pairs_out, four_real_out, complex_outside, 2, real_outside)
    assert not several(four_real_out, two_pairs_out, above_one, 1, complex_outside)
    # one pair crossed, and a real multiplier crossed 1 besides: one crossing of each kind
    one_out = point([1.2 + 0.3j, 1.2 - 0.3j, 1.05, 0.8 + 0.2j, 0.8 - 0.2j])
    assert not several(two_pairs_in, one_out, complex_outside, 2, real_outside)
    # two real multipliers crossed 1 (the sign test sees none), with a pair crossing too
    assert several(point([1.3, 0.9, 0.8, 0.7 + 0.1j, 0.7 - 0.1j]),
                   point([1.3, 1.1, 1.05, 1.2 + 0.1j, 1.2 - 0.1j]), above_one, 1,
                   complex_outside)
    assert not crosses_one(point([1.3, 0.9, 0.8]), point([1.3, 1.1, 1.05]))
    # the tubular reactor's ignition fold: a pair outside collided into 2.59 and 0.99
    before = point([1.248 + 0.567j, 1.248 - 0.567j, 0.081 + 0.176j, 0.081 - 0.176j, 0.005])
    after = point([2.585, 0.988, 0.047 + 0.164j, 0.047 - 0.164j, 2.3e-5])
    assert crossings(before, after, complex_outside, 2, real_outside) == 0
    assert crossings(two_pairs_in, one_out, complex_outside, 2, real_outside) == 1


def test_a_pair_crossing_beside_one_already_outside_is_located():
    """From b = 2.1, where the uniform mode's pair is outside the circle, the first cosine
    mode's pair crosses at 2.296: the leading pair does not cross there, and before log
    format 15 the Hopf point went unreported (``separate`` = false)."""
    model = BrusselatorChain()

    def uniform(b: float) -> np.ndarray:
        return np.concatenate([np.full(model.cells, model.a), np.full(model.cells, b / model.a)])

    start = Start.from_points(uniform(2.1), 2.1, uniform(2.12), 2.12)
    (b, omega) = model.hopf(3.0)[1]
    for separate in (True, False):
        tracer = NewtonContinuator(p_range=(2.1, 2.6),
                                   detectors=[HopfDetector(separate=separate)])
        found = tracer.trace(CoarseTimestepper(model), start).special_points
        if separate:
            (hopf,) = found
            assert (hopf.p, hopf.frequency) == pytest.approx((b, omega), rel=1e-6)
        else:
            assert not found


def test_a_pde_without_separated_crossings_reports_one_hopf_point():
    """The check that the PDE's second Hopf point is the separation's doing: without it,
    the step over both reports only the first."""
    model = BrusselatorChain()
    uniform = np.concatenate([np.full(model.cells, model.a), np.full(model.cells, 1 / model.a)])
    tracer = NewtonContinuator(p_range=(1.0, 3.0),
                               detectors=[FoldDetector(), HopfDetector(separate=False)])
    branch = tracer.trace(CoarseTimestepper(model), Start.at_parameter(1.0, uniform))
    assert [s.kind for s in branch.special_points].count("hopf") == 1
