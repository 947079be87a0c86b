"""Controller design on the arclength-augmented model: paper figures, properties, refusals."""

from __future__ import annotations

import attrs
import numpy as np
import pytest
import scipy.linalg
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.optimize import linear_sum_assignment

import coarseframe
from coarseframe.design import (
    Design,
    DiscreteLQR,
    PolePlacement,
    augment,
    controllability,
    design_feedback,
)
from coarseframe.errors import ControllabilityError, InputError
from coarseframe.observe import Broadcast, Collect
from coarseframe.results import from_pairs

# GUIDE.md section 1 / paper section III: Euler-step estimates at (theta1, kr1) on the lower fold.
PAPER = {"A": [[1.0405]], "B": [-0.063], "a": [1.0544], "beta": -0.9319}


def paper_model() -> tuple[np.ndarray, np.ndarray]:
    return augment(**PAPER)


def worst_match(achieved: np.ndarray, wanted: np.ndarray) -> float:
    """Largest distance after pairing each achieved eigenvalue with its own wanted one."""
    distance = np.abs(achieved[:, None] - wanted[None, :])
    rows, cols = linear_sum_assignment(distance)
    return float(distance[rows, cols].max())


# --- the paper's design --------------------------------------------------------------------

def test_paper_gains() -> None:
    design = PolePlacement(poles=(0.93, 0.91)).design(*paper_model())
    np.testing.assert_allclose(design.K, [[0.06617, -0.21963]], rtol=1e-4)
    assert (round(float(design.k1[0]), 4), round(design.k2, 4)) == (0.0662, -0.2196)
    assert design.method == "place"
    assert worst_match(from_pairs(design.closed_loop_poles), np.array([0.93, 0.91])) < 1e-12
    assert design.controllability.controllable


def test_design_feedback_augments_designs_and_announces() -> None:
    recorder = Collect()
    design = design_feedback(PolePlacement(), **PAPER, observers=Broadcast([recorder]))
    assert recorder.records == [("design", design)]
    np.testing.assert_allclose(design.K, [[0.06617, -0.21963]], rtol=1e-4)
    np.testing.assert_array_equal(design.A, [[1.0405, 0.0], [1.0544, 1.0]])
    np.testing.assert_array_equal(design.B, [[-0.063], [-0.9319]])


def test_design_is_a_value() -> None:
    first = PolePlacement().design(*paper_model())
    second = PolePlacement().design(*paper_model())
    assert first == second and isinstance(first, Design)
    assert first.closed_loop_poles.shape == (2, 2)  # [real, imag] rows: JSON-safe


# --- properties over random controllable systems -------------------------------------------

GRID = np.linspace(-0.9, 0.95, 13)  # pole candidates 0.15 apart: distinct, well separated


@st.composite
def placement_problems(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    m = draw(st.integers(1, 5))
    n = m + 1
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    A = 0.3 * np.eye(m) + rng.normal(size=(m, m)) / np.sqrt(m)
    A_aug, B_aug = augment(A, rng.normal(size=m), rng.normal(size=m), float(rng.normal()))
    indices = draw(st.lists(st.integers(0, GRID.size - 1), min_size=n, max_size=n, unique=True))
    poles = GRID[indices].astype(complex)
    if n >= 2 and draw(st.booleans()):  # swap two real poles for a conjugate pair
        radius, angle = draw(st.floats(0.1, 0.95)), draw(st.floats(0.2, 2.9))
        poles[:2] = radius * np.exp(1j * angle), radius * np.exp(-1j * angle)
    return A_aug, B_aug, poles


def eigenvector_condition(A: np.ndarray, B: np.ndarray, poles: np.ndarray) -> float:
    """Condition number of the closed-loop eigenvectors, known before any design.

    With one input, ``(A - B K) v = lambda v`` gives ``v ~ (lambda I - A)^-1 B`` whatever K is.
    Computed eigenvalues of ``A - B K`` carry errors of about eps * cond * |A - B K|, so only a
    well-conditioned problem can show whether K places the poles to 1e-8.
    """
    n = A.shape[0]
    V = np.column_stack([np.linalg.solve(pole * np.eye(n) - A, B[:, 0]) for pole in poles])
    return float(np.linalg.cond(V / np.linalg.norm(V, axis=0)))


@settings(max_examples=60, deadline=None)
@given(placement_problems())
def test_closed_loop_poles_are_the_requested_ones(problem) -> None:
    A_aug, B_aug, poles = problem
    assume(eigenvector_condition(A_aug, B_aug, poles) < 1e4)  # also excludes uncontrollable
    design = PolePlacement(poles=tuple(poles)).design(A_aug, B_aug)
    achieved = scipy.linalg.eigvals(A_aug - B_aug @ design.K)
    assert worst_match(achieved, poles) < 1e-8
    assert worst_match(from_pairs(design.closed_loop_poles), poles) < 1e-8
    assert design.K.shape == (1, A_aug.shape[0]) and design.k1.shape == (A_aug.shape[0] - 1,)


@settings(max_examples=30, deadline=None)
@given(st.floats(-0.9, 0.95), st.integers(0, 2**32 - 1))
def test_repeated_pole_uses_ackermann(pole: float, seed: int) -> None:
    rng = np.random.default_rng(seed)
    A_aug, B_aug = augment([[rng.uniform(0.5, 1.5)]], [rng.normal()], [rng.normal()],
                           float(rng.normal()))
    assume(controllability(A_aug, B_aug).margin > 1e-3)
    design = PolePlacement(poles=(pole, pole)).design(A_aug, B_aug)
    assert design.method == "acker"
    # A double pole is a Jordan block whose computed eigenvalues split by ~sqrt(eps); its
    # characteristic polynomial and the eigenvalues' mean are exact to rounding.
    closed = A_aug - B_aug @ design.K
    np.testing.assert_allclose(np.poly(closed), [1.0, -2 * pole, pole**2], atol=1e-8)
    assert abs(np.trace(closed) / 2 - pole) < 1e-8


def test_fewer_poles_move_the_slow_modes_and_keep_the_fast_ones() -> None:
    rng = np.random.default_rng(7)
    S = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    A = S @ np.diag([1.05, 0.2, 0.1]) @ S.T  # one slow mode, two fast ones
    A_aug, B_aug = augment(A, rng.normal(size=3), rng.normal(size=3), -0.9)
    design = PolePlacement(poles=(0.93, 0.91)).design(A_aug, B_aug)
    wanted = np.array([0.93, 0.91, 0.2, 0.1])
    assert worst_match(from_pairs(design.closed_loop_poles), wanted) < 1e-8
    np.testing.assert_allclose(from_pairs(design.requested_poles), wanted, atol=1e-12)


# --- refusals: uncontrollable models --------------------------------------------------------

def test_zero_control_matrix_is_refused_naming_the_mode() -> None:
    A_aug, B_aug = augment([[1.0405]], [0.0], [1.0544], -0.9319)
    with pytest.raises(ControllabilityError, match=r"mu = 1\.0405 .*control matrix B") as info:
        PolePlacement().design(A_aug, B_aug)
    assert "\n" not in str(info.value)
    with pytest.raises(ControllabilityError, match=r"mu = 1\.0405"):
        DiscreteLQR().design(A_aug, B_aug)  # unstable as well: not even stabilizable


def test_mode_invisible_to_b_and_a_is_refused() -> None:
    A_aug, B_aug = augment(np.diag([0.5, 1.04]), [0.0, -0.06], [0.0, 1.0], -0.9)
    report = controllability(A_aug, B_aug)
    assert not report.controllable and report.stabilizable
    [mode] = report.uncontrollable
    assert mode.value == 0.5 and mode.cause == "parameter"
    with pytest.raises(ControllabilityError, match=r"mu = 0\.5 "):
        PolePlacement(poles=(0.3, 0.2, 0.1)).design(A_aug, B_aug)  # asked to move it
    # two poles go to the two slow modes; the unreachable fast one keeps its place
    slow = PolePlacement().design(A_aug, B_aug)
    assert slow.method == "place-slow"
    np.testing.assert_allclose(np.sort(from_pairs(slow.closed_loop_poles).real),
                               [0.5, 0.91, 0.93], atol=1e-9)
    # LQR needs only stabilizability: the stable mode stays where it is.
    design = DiscreteLQR().design(A_aug, B_aug)
    assert design.spectral_radius < 1
    assert worst_match(from_pairs(design.closed_loop_poles)[[1]], np.array([0.5])) < 1e-12


def test_secant_blind_to_the_branch_is_refused() -> None:
    # beta = a (A - 1)^-1 B: the arclength condition does not change along the branch tangent.
    A, B, a = 1.0405, -0.063, 1.0544
    A_aug, B_aug = augment([[A]], [B], [a], a * B / (A - 1))
    with pytest.raises(ControllabilityError, match=r"mu = 1 .*\(a, beta\)"):
        PolePlacement().design(A_aug, B_aug)


def test_tolerance_is_relative_to_scale_and_blind_to_parameter_units() -> None:
    weak = augment([[1.0405]], [1e-9], [1.0544], -0.9319)
    assert not controllability(*weak).controllable
    assert controllability(*augment([[1.0405]], [1e-4], [1.0544], -0.9319)).controllable
    A_aug, B_aug = paper_model()
    np.testing.assert_allclose(controllability(A_aug, 1e6 * B_aug).margins,
                               controllability(A_aug, B_aug).margins, rtol=1e-12)
    with pytest.raises(InputError, match="rtol"):
        controllability(A_aug, B_aug, rtol=0.0)


# --- refusals: bad input --------------------------------------------------------------------

@pytest.mark.parametrize("poles", [(1.0, 0.9), (0.9, -1.2), (0.6j + 0.9, 0.9 - 0.6j), (),
                                   (0.9 + 0.1j, 0.8), "abc", (float("nan"), 0.5)])
def test_bad_poles_are_refused(poles) -> None:
    with pytest.raises(InputError, match="poles"):
        PolePlacement(poles=poles)


def test_too_many_poles_are_refused() -> None:
    with pytest.raises(InputError, match=r"poles: 3 given.*n = m \+ 1 = 2"):
        PolePlacement(poles=(0.9, 0.8, 0.7)).design(*paper_model())


def test_too_few_poles_to_stabilize_are_refused() -> None:
    with pytest.raises(InputError, match=r"poles: 1 given, but 2 open-loop modes have \|mu\| >= 1"):
        PolePlacement(poles=(0.93,)).design(*paper_model())


def test_poles_splitting_a_complex_open_loop_pair_are_refused() -> None:
    rotation = 0.5 * np.array([[np.cos(1.0), -np.sin(1.0)], [np.sin(1.0), np.cos(1.0)]])
    A = scipy.linalg.block_diag([[1.05]], rotation)  # slow 1.05, then the integrator's 1
    A_aug, B_aug = augment(A, [1.0, 1.0, 0.5], [1.0, 0.3, 0.2], -0.5)
    with pytest.raises(InputError, match="poles: 3 given, which splits"):
        PolePlacement(poles=(0.9, 0.8, 0.7)).design(A_aug, B_aug)
    design = PolePlacement(poles=(0.9, 0.8)).design(A_aug, B_aug)
    assert design.spectral_radius < 1


@pytest.mark.parametrize("args, name", [
    (([[1.0, 0.0]], [1.0], [1.0], 0.5), "A"),
    (([[1.0]], [1.0, 2.0], [1.0], 0.5), "B"),
    ((np.eye(2), [1.0, 2.0], [1.0], 0.5), "a"),
    (([[1.0]], [1.0], [1.0], float("inf")), "beta"),
    (([[np.nan]], [1.0], [1.0], 0.5), "A"),
])
def test_augment_checks_shapes(args, name) -> None:
    with pytest.raises(InputError, match=rf"^{name} "):
        augment(*args)


def test_augment_builds_the_arclength_model() -> None:
    A_aug, B_aug = augment([[0.9, 0.1], [0.0, 0.8]], [[0.5], [0.2]], [[0.3, 0.4]], -0.7)
    np.testing.assert_array_equal(A_aug, [[0.9, 0.1, 0], [0.0, 0.8, 0], [0.3, 0.4, 1]])
    np.testing.assert_array_equal(B_aug, [[0.5], [0.2], [-0.7]])


# --- LQR ------------------------------------------------------------------------------------

def test_dlqr_is_stable_and_solves_the_riccati_equation() -> None:
    A_aug, B_aug = paper_model()
    Q, r = np.diag([2.0, 0.5]), 3.0
    design = DiscreteLQR(r_weight=r, Q=Q).design(A_aug, B_aug)
    assert design.method == "dlqr" and design.spectral_radius < 1
    S = scipy.linalg.solve_discrete_are(A_aug, B_aug, Q, [[r]])
    K = np.linalg.solve(r + B_aug.T @ S @ B_aug, B_aug.T @ S @ A_aug)
    np.testing.assert_allclose(design.K, K, rtol=1e-8)


@pytest.mark.parametrize("kwargs, name", [({"r_weight": 0.0}, "r_weight"),
                                          ({"q_weight": -1.0}, "q_weight"),
                                          ({"Q": np.eye(3)}, "Q"),
                                          ({"Q": [[1.0, 2.0], [0.0, 1.0]]}, "Q")])
def test_dlqr_bad_weights_are_refused(kwargs, name) -> None:
    with pytest.raises(InputError, match=name):
        DiscreteLQR(**kwargs).design(*paper_model())


# --- registry -------------------------------------------------------------------------------

def test_designers_come_from_the_registry() -> None:
    registry = coarseframe.Registry()
    designer = registry.create("designer", "pole-placement", poles=(0.9, 0.8))
    assert isinstance(designer, coarseframe.Designer)
    design = designer.design(*paper_model())
    assert worst_match(from_pairs(design.closed_loop_poles), np.array([0.9, 0.8])) < 1e-12
    assert registry.create("designer", "dlqr").design(*paper_model()).spectral_radius < 1
    with pytest.raises(InputError, match="designer 'pole-placement'.*poles"):
        registry.create("designer", "pole-placement", poles=(1.5,))


def test_slow_poles_are_placed_when_a_fast_mode_is_out_of_reach():
    """m = 2 with a fast mode (0.02) the parameter does not reach: placing the two slow modes
    of the augmented model must not fail on it, and must leave it where it is."""
    A = np.diag([0.98, 0.02])
    A_aug, B_aug = augment(A, np.array([0.5, 0.0]), np.array([1.0, 0.0]), 0.3)
    design = PolePlacement(poles=(0.05, 0.03)).design(A_aug, B_aug)
    closed = np.sort(np.abs(from_pairs(design.closed_loop_poles)))
    assert design.method == "place-slow"
    np.testing.assert_allclose(closed, [0.02, 0.03, 0.05], atol=1e-10)
    closed_loop = np.asarray(A_aug) - np.reshape(B_aug, (-1, 1)) @ design.K
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(closed_loop).real),
                               [0.02, 0.03, 0.05], atol=1e-10)
    with pytest.raises(ControllabilityError, match="mu = 0.02 is uncontrollable"):
        PolePlacement(poles=(0.05, 0.03, 0.01)).design(A_aug, B_aug)


def test_slow_modes_are_placed_where_the_whole_spectrum_placement_misses():
    """m = 16 with the spectrum of the 16-compartment NO chain near its upper fold: four
    slow modes and the integrator go near 0 and eleven fast modes keep their place (one of
    them at 0.020, a target pole too). The degree-17 placement misses (YT refuses the
    repeated pole or lands off by tenths; acker's controllability matrix is numerically
    singular); placed on the five slow modes alone, the loop has the requested polynomial and
    the fast modes' eigenvectors are not acted on at all."""
    kept = [0.30, 0.29, 0.19, 0.13, 0.09, 0.0625, 0.044, 0.031, 0.025, 0.020, 0.016, 0.0127]
    rng = np.random.default_rng(1)
    S = np.linalg.qr(rng.normal(size=(16, 16)))[0]
    A = S @ np.diag([0.96, 0.68, 0.54, 0.53, *kept]) @ S.T
    A_aug, B_aug = augment(A, rng.normal(size=16), rng.normal(size=16) / 4, 0.3)
    poles = (0.05, 0.02, 0.01, 0.005, 0.0025)
    with pytest.raises(ControllabilityError, match="missed the requested poles"):
        PolePlacement(poles=poles, slow_fallback=False).design(A_aug, B_aug)
    design = PolePlacement(poles=poles).design(A_aug, B_aug)
    assert design.method == "place-slow"
    closed = A_aug - B_aug @ design.K
    want = np.poly(np.array([*poles, *kept]))
    assert np.max(np.abs(np.poly(closed) - want)) < 1e-8
    values, vectors = np.linalg.eig(A_aug)
    fast = np.abs(values) < 0.5
    acted = np.abs(design.K @ vectors[:, fast]) / np.linalg.norm(design.K)
    assert fast.sum() == len(kept) and acted.max() < 1e-10
    assert design.spectral_radius == pytest.approx(0.30, abs=1e-8)


def _weak_unstable_focus():
    """A scaled 3-state model like the CO-oxidation KMC past its first Hopf point: an
    unstable focus 1.02 e^{+-0.127i} the parameter reaches with PBH margins ~0.05, a fast
    mode 0.3, and its arc (unit scales, unit step)."""
    from coarseframe.arc import Arc, Scaling

    r, w = 1.02, 0.127
    A = np.array([[r * np.cos(w), -r * np.sin(w), 0.0], [r * np.sin(w), r * np.cos(w), 0.0],
                  [0.0, 0.0, 0.3]])
    B = np.array([0.3, 0.15, 0.5])
    tangent = np.array([0.3, 0.2, 0.1, 0.9])
    arc = Arc(np.zeros(4), tangent / np.linalg.norm(tangent), 1.0, Scaling(np.ones(4)))
    return A, B, arc


def test_default_feedback_designs_a_noisy_loop_by_lqr_that_tolerates_model_error() -> None:
    """The default continuator's corrector on a stochastic model (``for_noisy``) designs by
    LQR; pole placement at the default poles (format 6's default) needs gains ~130 to move
    a weakly reachable unstable focus to 0.05, 0.02: the loop on the exact model then spreads
    each residual over 200 times its noise, and with A and B estimated to 0.003 (multipliers
    off by about as much, as the CO KMC's) most true loops are unstable. LQR's gains (~0.6)
    keep every one of the same 200 draws stable and the residuals at their noise."""
    from coarseframe.continuators import FeedbackContinuator
    from coarseframe.design import noise_amplification

    A, B, arc = _weak_unstable_focus()
    noise = np.full(3, 0.01)
    default = FeedbackContinuator().corrector()
    assert isinstance(default.designer, PolePlacement)
    placed, lqr = default, default.for_noisy()
    assert isinstance(lqr.designer, DiscreteLQR)
    true_A, true_B = augment(A, B, arc.a, arc.beta)
    rng = np.random.default_rng(7)
    draws = [(A + rng.normal(0, 0.003, A.shape), B + rng.normal(0, 0.003, 3))
             for _ in range(200)]
    outcome = {}
    for name, corrector in (("place", placed), ("dlqr", lqr)):
        exact = corrector._design(A, B, arc, noise, Broadcast())
        assert exact.method == name
        radii = []
        for A_hat, B_hat in draws:
            K = corrector._design(A_hat, B_hat, arc, noise, Broadcast()).K
            radii.append(np.max(np.abs(np.linalg.eigvals(true_A - true_B @ K))))
        outcome[name] = (np.abs(exact.K).max(), np.nanmax(noise_amplification(exact, noise)),
                         np.mean(np.array(radii) >= 1), max(radii))
    gain, spread, unstable, _ = outcome["place"]
    assert gain > 100 and spread > 100 and unstable > 0.5
    gain, spread, unstable, radius = outcome["dlqr"]
    assert gain < 1 and spread < 1.1 and unstable == 0 and radius < 0.97


def test_noise_amplification_of_a_loop_that_relays_its_noise() -> None:
    """m = 1, A = 0 (no memory) and no gain on x: the residual y_k - x_k = eps_k - eps_{k-1}
    plus the integrator's slow part, about the settling rule's own allowance sqrt(2) s;
    gains on x add B k times the last noise. Each figure is checked against a simulation of
    the same loop (50,000 iterations); an unstable loop is infinite, zero noise NaN."""
    from coarseframe.design import noise_amplification

    def design(A, B, poles):
        A_aug, B_aug = augment(np.array([[A]]), np.array([B]), np.array([0.5]), 1.0)
        return PolePlacement(poles=poles).design(A_aug, B_aug)

    rng = np.random.default_rng(3)
    figures = []
    for A, B, poles in ((0.0, 1.0, (0.5, 0.2)), (0.5, 0.8, (0.05, 0.02)),
                        (0.9, 0.2, (0.05, 0.02))):
        d = design(A, B, poles)
        A_cl = d.A - d.B @ d.K
        z, residuals = np.zeros(2), []
        for _ in range(50_000):
            eps = rng.normal(0, 0.1)
            y = A * z[0] - B * float(d.K[0] @ z) + eps
            residuals.append(y - z[0])
            z = A_cl @ z + np.array([eps, 0.0])
        simulated = np.std(residuals[100:]) / (np.sqrt(2) * 0.1)
        figures.append(noise_amplification(d, [0.1])[0])
        assert figures[-1] == pytest.approx(simulated, rel=0.02)
    assert figures[0] < 1.2 < figures[2]
    d = design(0.0, 1.0, (0.5, 0.2))
    unstable = attrs.evolve(d, K=np.zeros((1, 2)))  # the integrator's 1 left in place
    assert np.isinf(noise_amplification(unstable, [0.1])).all()
    assert np.isnan(noise_amplification(d, [0.0])).all()
