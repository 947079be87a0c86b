"""The matrix-free slow subspace (``slow-subspace``), Newton-Picard and reduced design on it,
and logs of many-variable traces."""

from __future__ import annotations

import logging
import math
from pathlib import Path

import attrs
import numpy as np
import pytest

import coarseframe
from coarseframe import CoarseTimestepper, Registry, make_plugin_manager
from coarseframe.arc import Arc, Scaling
from coarseframe.continuators import Start
from coarseframe.design import (
    DEFAULT_RTOL,
    PolePlacement,
    augment,
    controllability,
    design_feedback,
)
from coarseframe.folds import crosses_one
from coarseframe.log import Recorder, read_log
from coarseframe.log.format import FORMAT_VERSION
from coarseframe.log.replay import check_replay
from coarseframe.params import bounded
from coarseframe.reduced import SlowModel, jacobian_action, krylov_step
from coarseframe.results import Branch, BranchPoint, Linearization, SlowLinearization
from coarseframe.run import TraceConfig, run_trace
from coarseframe.subspace import SlowSubspace
from old_logs import FORMAT_13, FORMAT_13_ESTIMATOR, FORMAT_13_FOLD, FORMAT_14_DETECTOR


@attrs.frozen
class LinearMap:
    """x -> A x + p b, with A's multipliers chosen (orthogonal eigenvectors), and, with
    ``noise``, A perturbed per realization by noise * (standard normal matrix) drawn from the
    realization's own stream: common random numbers give every perturbation the same one."""

    A: np.ndarray = attrs.field(eq=False)
    b: np.ndarray = attrs.field(eq=False)
    noise: float = 0.0
    realizations: int = 1

    parameter = "p"
    parameter_bounds = (-10.0, 10.0)
    parameter_default = 0.0
    horizon = 1.0

    @property
    def stochastic(self) -> bool:
        return self.noise > 0

    @property
    def coarse_names(self) -> tuple[str, ...]:
        return tuple(f"x{i}" for i in range(len(self.b)))

    @property
    def coarse_bounds(self) -> tuple[tuple[float, float], ...]:
        return ((-100.0, 100.0),) * len(self.b)

    def lift(self, x: np.ndarray, p: float, rng: np.random.Generator) -> np.ndarray:
        return np.array(x, dtype=np.float64)

    def evolve(self, state: np.ndarray, p: float, horizon: float,
               rng: np.random.Generator) -> np.ndarray:
        A = self.A
        if self.noise:
            A = A + self.noise * rng.standard_normal(A.shape)
        return A @ state + p * self.b

    def restrict(self, state: np.ndarray) -> np.ndarray:
        return state


def linear_map(multipliers: np.ndarray, seed: int = 1, **kwargs: float) -> LinearMap:
    rng = np.random.default_rng(seed)
    Q, _ = np.linalg.qr(rng.standard_normal((len(multipliers), len(multipliers))))
    return LinearMap(Q @ np.diag(multipliers) @ Q.T, rng.standard_normal(len(multipliers)),
                     **kwargs)


def test_dominant_multipliers_and_gap_of_a_linear_map(caplog: pytest.LogCaptureFixture) -> None:
    rng = np.random.default_rng(0)
    mu = np.concatenate([[1.3, 0.9, 0.7, 0.2], rng.uniform(-0.01, 0.01, 56)])
    model = linear_map(mu)
    phi = CoarseTimestepper(model)
    with caplog.at_level(logging.WARNING, logger="coarseframe.subspace"):
        lin = SlowSubspace().linearize(phi, np.zeros(60), 0.0)
    assert not caplog.records
    assert isinstance(lin, SlowLinearization) and lin.converged and lin.slow == 3
    np.testing.assert_allclose(np.abs(lin.multipliers[:3]), [1.3, 0.9, 0.7], rtol=1e-6)
    assert lin.gap == pytest.approx(0.2, abs=1e-3)
    k = lin.basis.shape[1]
    assert lin.basis.shape == (60, k) and lin.reduced.shape == (k, k) and k < 10
    np.testing.assert_allclose(lin.B, model.b, atol=1e-7)
    assert lin.coarse_steps < 60  # fewer products than the m + 1 of a dense estimate
    # warm start from a nearby point: one pass
    again = SlowSubspace().linearize(phi, np.full(60, 0.01), 0.0, previous=lin)
    assert again.iterations == 1
    np.testing.assert_allclose(again.multipliers[:3], lin.multipliers[:3], rtol=1e-6)


def test_no_gap_is_warned_about(caplog: pytest.LogCaptureFixture) -> None:
    phi = CoarseTimestepper(linear_map(np.linspace(0.95, 0.3, 40)))
    with caplog.at_level(logging.WARNING, logger="coarseframe.subspace"):
        lin = SlowSubspace().linearize(phi, np.zeros(40), 0.0)
    assert lin.gap > 0.8 * np.min(np.abs(lin.multipliers[:lin.slow]))
    assert any("no clear gap" in r.getMessage() for r in caplog.records)


def test_small_models_keep_the_dense_estimate() -> None:
    phi = CoarseTimestepper(linear_map(np.array([0.9, 0.5, 0.1])))
    lin = SlowSubspace().linearize(phi, np.zeros(3), 0.0)
    assert isinstance(lin, Linearization) and lin.method == "finite-difference"


def test_stochastic_multipliers_are_honest_with_common_random_numbers() -> None:
    """Over 30 seeds the slow multipliers' z-scores against the mean map's lie within 4.5
    and spread like standard normals (their standard deviation within 0.6..1.5, the range a
    sample of 30 leaves at more than 4 sigma)."""
    mu = np.concatenate([[1.2, 0.8], np.linspace(0.02, -0.02, 18)])
    z = []
    for seed in range(30):
        model = linear_map(mu, noise=0.02, realizations=40)
        phi = CoarseTimestepper(model, seed=seed, executor="serial")
        lin = SlowSubspace().linearize(phi, np.ones(20), 0.0)
        assert lin.slow == 2
        error = lin.multipliers[:2].real - mu[:2]
        z.extend(error / lin.eigenvalues_stderr[:2, 0])
    z = np.array(z)
    assert np.max(np.abs(z)) < 4.5
    assert 0.6 < np.std(z) < 1.5


def _exact_slow_linearization(rng: np.random.Generator, m: int, k: int,
                              multipliers: np.ndarray | None = None) -> SlowLinearization:
    """An exact slow linearization with a random orthonormal basis V (m, k) and B; the image
    Y = A V is random, or V diag(multipliers) (an invariant subspace)."""
    V, _ = np.linalg.qr(rng.standard_normal((m, k)))
    Y = rng.standard_normal((m, k)) if multipliers is None else V @ np.diag(multipliers)
    return SlowLinearization(
        x=np.zeros(m), p=0.0, horizon=1.0, base_mean=np.zeros(m), base_stderr=np.zeros(m),
        basis=V, image=Y, image_stderr=np.zeros((m, k)), reduced=V.T @ Y,
        reduced_covariance=np.zeros((k * k, k * k)), B=rng.standard_normal(m),
        B_stderr=np.zeros(m), eigenvalues=np.linalg.eigvals(V.T @ Y),
        eigenvalues_stderr=np.zeros((k, 2)), slow=k, gap=math.nan, converged=True,
        iterations=1, realizations=1, coarse_steps=k, method="slow-subspace",
        seed=coarseframe.Seed(0, ()))


def test_newton_picard_step_is_the_newton_step_of_the_reduced_jacobian() -> None:
    """The (k + 1) solve equals the dense solve of J = [[A V V^T - I, B], [a, beta]]."""
    rng = np.random.default_rng(3)
    m = 12
    lin = _exact_slow_linearization(rng, m, 3)
    V, Y, B = lin.basis, lin.image, lin.B
    scales = rng.uniform(0.5, 2.0, m + 1)
    tangent = rng.standard_normal(m + 1)
    arc = Arc(np.zeros(m + 1), tangent / np.linalg.norm(tangent), 0.3, Scaling(scales))
    operator = SlowModel(lin, None).operator(arc)
    s_x, s_p = scales[:-1], scales[-1]
    A_s = (Y @ V.T) * s_x[None, :] / s_x[:, None]
    J = np.block([[A_s - np.eye(m), (B * s_p / s_x)[:, None]],
                  [arc.a[None, :], np.array([[arc.beta]])]])
    F = rng.standard_normal(m + 1)
    np.testing.assert_allclose(operator.solve(F), np.linalg.solve(J, F), rtol=1e-10)
    np.testing.assert_allclose(operator.noise_space(F), (J @ F)[:-1], rtol=1e-12)
    variance = np.append(rng.uniform(0, 1, m), 0.0)
    J_inv = np.linalg.inv(J)
    np.testing.assert_allclose(operator.propagate(variance), J_inv @ np.diag(variance) @ J_inv.T,
                               rtol=1e-9, atol=1e-12)


@attrs.frozen
class SlowFast:
    """A cubic fold in x0, x0 -> x0 + T (p + x0 - x0^3 + e mean(x_f)), driving ``fast_dim``
    fast coordinates x_j -> r_j x_j + c_j x0^2 (r_j in [0, 0.04], c_j in [0, 0.1]): one slow mode, an S-curve
    with two folds (:meth:`folds`), m = 1 + fast_dim."""

    fast_dim: int = bounded(29, 0, 10_000, integer=True, doc="fast coordinates")
    p: float = bounded(-0.8, doc="parameter")

    parameter = "p"
    parameter_bounds = (-2.0, 2.0)
    horizon = 0.1
    coupling = 0.1
    stochastic = False
    realizations = 1

    @property
    def parameter_default(self) -> float:
        return self.p

    @property
    def coarse_names(self) -> tuple[str, ...]:
        return ("x0", *(f"x{j + 1}" for j in range(self.fast_dim)))

    @property
    def coarse_bounds(self) -> tuple[tuple[float, float], ...]:
        return ((-3.0, 3.0),) + ((-50.0, 50.0),) * self.fast_dim

    def _fast(self) -> tuple[np.ndarray, np.ndarray]:
        j = np.arange(self.fast_dim)
        return 0.04 * j / max(self.fast_dim, 1), 0.05 * (1.0 + np.sin(j))

    def lift(self, x: np.ndarray, p: float, rng: np.random.Generator) -> np.ndarray:
        return np.array(x, dtype=np.float64)

    def evolve(self, state: np.ndarray, p: float, horizon: float,
               rng: np.random.Generator) -> np.ndarray:
        rates, gains = self._fast()
        x0, fast = state[0], state[1:]
        drive = self.coupling * float(np.mean(fast)) if fast.size else 0.0
        return np.concatenate([[x0 + horizon * (p + x0 - x0**3 + drive)],
                               rates * fast + gains * x0**2])

    def restrict(self, state: np.ndarray) -> np.ndarray:
        return state

    def steady(self, x0: float) -> tuple[np.ndarray, float]:
        rates, gains = self._fast()
        fast = gains * x0**2 / (1 - rates)
        drive = self.coupling * float(np.mean(fast)) if fast.size else 0.0
        return np.append(x0, fast), x0**3 - x0 - drive

    def folds(self) -> list[float]:
        """p at the folds: dp/dx0 = 3 x0^2 - 1 - 2 e kappa x0 = 0."""
        rates, gains = self._fast()
        kappa = self.coupling * float(np.mean(gains / (1 - rates))) if self.fast_dim else 0.0
        roots = np.roots([3.0, -2 * kappa, -1.0])
        return sorted(self.steady(float(r))[1] for r in roots)


class _Plugin:
    @coarseframe.hookimpl
    def coarseframe_timesteppers(self) -> dict[str, type]:
        return {"slow-fast": SlowFast}


@pytest.fixture(scope="module")
def registry() -> Registry:
    return Registry(make_plugin_manager(plugins=[_Plugin()]))


def _start(model: SlowFast) -> Start:
    (x0, p0), (x1, p1) = (model.steady(v) for v in (-1.2, -1.15))
    return Start.from_points(x0, p0, x1, p1)


@pytest.mark.parametrize("continuator", ["newton", "feedback"])
def test_many_variable_trace_on_the_slow_subspace(registry: Registry, continuator: str,
                                                  tmp_path: Path) -> None:
    """Default options, m = 30: every estimate is a slow-subspace one, both folds are found
    to 1e-8, the corrector settles well within its cap (the fast complement
    contracts by 0.04 or better per step), and branch points carry no m x m matrix."""
    model = SlowFast()
    config = TraceConfig(model="slow-fast", continuator=continuator,
                         continuator_params={"p_range": (-0.8, 0.8)}, start=_start(model),
                         seed=1)
    path = tmp_path / "trace.mcap"
    with Recorder(path) as recorder:
        branch = run_trace(config, registry=registry, observers=[recorder])
    assert branch.stop_reason == "p_range"
    found = sorted(f.p for f in branch.folds)
    assert len(found) == 2
    np.testing.assert_allclose(found, model.folds(), rtol=1e-8)
    entries = read_log(path).entries
    estimates = [e.record for e in entries if e.topic == "estimate"]
    assert estimates and all(isinstance(r, SlowLinearization) for r in estimates)
    assert all(pt.A.size == 0 and pt.covariance.size == 0 and pt.tangent.size == 31
               for pt in branch.points)
    iterations = [e.record.iterations for e in entries
                  if e.topic == "branch_point" and e.record.reason == "accepted"]
    assert np.mean(iterations) < 30  # the fast complement contracts: far below the cap of 40
    report = check_replay(path, registry=registry)
    assert not report.mismatches


def test_log_size_per_coarse_step_scales_with_m(registry: Registry, tmp_path: Path) -> None:
    """Bytes per coarse step and per state number of an m = 200 trace stay within 3 times
    those of the same model at m = 1 (dense path): no record grows like m^2."""
    sizes = {}
    for fast_dim in (0, 199):
        model = SlowFast(fast_dim=fast_dim)
        config = TraceConfig(model="slow-fast", model_params={"fast_dim": fast_dim},
                             continuator="newton",
                             continuator_params={"p_range": (-0.8, 0.8), "max_points": 12},
                             start=_start(model), seed=1)
        path = tmp_path / f"m{fast_dim + 1}.mcap"
        with Recorder(path) as recorder:
            run_trace(config, registry=registry, observers=[recorder])
        steps = read_log(path).counts()["coarse_step"]
        sizes[fast_dim + 1] = path.stat().st_size / steps / (fast_dim + 1)
    assert sizes[200] < 3 * sizes[1]


@pytest.mark.parametrize("trim", [True, False])
def test_warm_starts_keep_the_basis_it_needs(trim: bool) -> None:
    """A chain of warm starts (as along a branch) keeps the basis at the size the slow modes,
    the margin and the edge need, and each estimate costs one pass (and B); without ``trim``
    (format 4) every estimate adds B's direction to the previous basis and the basis grows
    by one column each time."""
    mu = np.concatenate([[1.3, 0.9, 0.7, 0.2], np.linspace(0.01, -0.01, 56)])
    phi = CoarseTimestepper(linear_map(mu))
    estimator = SlowSubspace(trim=trim)
    lin = estimator.linearize(phi, np.zeros(60), 0.0)
    sizes, costs = [], []
    for step in range(1, 6):
        lin = estimator.linearize(phi, np.full(60, 0.01 * step), 0.0, previous=lin)
        sizes.append(lin.basis.shape[1])
        costs.append(lin.coarse_steps)
        np.testing.assert_allclose(np.abs(lin.multipliers[:3]), [1.3, 0.9, 0.7], rtol=1e-6)
    if trim:
        assert len(set(sizes)) == 1 and sizes[0] < 10
        assert all(cost == sizes[0] + 2 for cost in costs)  # the base run, B, one pass
    else:
        assert np.all(np.diff(sizes) == 1)


def _slow_point(multipliers: list[complex]) -> BranchPoint:
    """A slow-subspace branch point carrying the given Ritz values (no A)."""
    values = np.array(multipliers, dtype=np.complex128)
    return BranchPoint(x=[0.0], x_stderr=[0.0], p=0.0, p_stderr=0.0,
                       eigenvalues=np.column_stack([values.real, values.imag]),
                       stable=bool(np.all(np.abs(values) < 1)), coarse_steps=1)


def test_a_crossing_of_one_is_not_read_from_the_number_of_ritz_values() -> None:
    """Two stable slow points with 3 and 4 Ritz values: det(A - I) of the Ritz values has
    opposite signs (the old test saw a crossing, and bisected for it), the parity of the
    real multipliers above 1 does not; a real multiplier that does cross is seen by both."""
    three, four = _slow_point([0.8, 0.3, 0.1]), _slow_point([0.8, 0.3, 0.1, 0.05])
    assert not crosses_one(three, four)
    assert crosses_one(three, four, parity=False)
    crossed = _slow_point([1.2, 0.3, 0.1, 0.05])
    assert crosses_one(four, crossed) and crosses_one(four, crossed, parity=False)
    assert crosses_one(three, crossed)


def test_format_4_configs_read_with_the_options_they_ran() -> None:
    """A format-4 trace config (default estimator and detectors) reads back naming the
    slow-subspace estimator without trimming, no slow chord, plain Newton-Picard steps, and the
    format-4 detectors."""
    from coarseframe import serialize
    from coarseframe.log import upgrade

    config = TraceConfig(model="slow-fast", continuator="newton", seed=1)
    data = upgrade.record(serialize.to_jsonable(config), 4)
    old = serialize.from_jsonable(data)
    assert old.estimator.name == "slow-subspace" and old.estimator.params == {
        **FORMAT_13_ESTIMATOR, "expand": False, "trim": False, "max_step": 0.0}
    assert old.continuator_params == {**FORMAT_13, "refuse_hairpins": False, "jump_margin": 0.0, "stop_closed": False, "turn_noise_chord": False, "slow_tolerance": 0.0, "verify_points": False,
                                      "slow_chord": False, "krylov": 0,
                                      "retry_along_tangent": False, "refuse_jumps": False,
                                      "detector_retries": False,
        "max_point_noise": 0.0, "reuse_point_linearizations": False,
        "refresh_diverged": True, "slow_retry_chord": False}
    assert [(d.name, d.params) for d in old.detectors] == [
        ("fold", {**FORMAT_13_FOLD, "refute_unlocated": False, "unrefined_reach": False, "denoised_change": False, "precision": 0.0, "tangent_retry": False, "one_per_crossing": False, "refine_by_points": False, "relinearize": False, "parity": False, "missed_turns": False}),
        ("hopf", {**FORMAT_14_DETECTOR, "counted": False, "illinois": False, "precision": 0.0, "real_pairs": False,
                  "bridge": False, "angle_noise": False, "solve_crossing": False,
                  "relinearize": False, "position_noise": False, "angle_interpolation": False, "continued": False})]
    assert upgrade.record(serialize.to_jsonable(config), FORMAT_VERSION) == serialize.to_jsonable(config)


def test_krylov_step_recovers_the_newton_step_a_non_normal_coupling_spoils() -> None:
    """A map whose range is its slow subspace but which couples the complement into it
    strongly (A = V H V^T + 50 V C (I - V V^T)): the slow model misses the coupling, so its
    Newton-Picard step is far from the Newton step of the exact J; GMRES on a few
    Jacobian-vector products, preconditioned by the slow model, recovers it."""
    rng = np.random.default_rng(4)
    m = 40
    V, _ = np.linalg.qr(rng.standard_normal((m, 2)))
    H = np.array([[1.5, 0.3], [0.0, 0.8]])
    A = V @ H @ V.T + 50 * V @ rng.standard_normal((2, m)) @ (np.eye(m) - V @ V.T)
    model = LinearMap(A, rng.standard_normal(m))
    phi = CoarseTimestepper(model)
    x = rng.standard_normal(m)
    base = phi(x, 0.0)
    lin = SlowSubspace().linearize(phi, x, 0.0, base=base)
    # Ritz residuals within 1e-5, which the non-normality amplifies in the values
    np.testing.assert_allclose(np.sort(np.abs(lin.multipliers[:2])), [0.8, 1.5], rtol=1e-4)
    tangent = rng.standard_normal(m + 1)
    arc = Arc(np.append(x, 0.0), tangent / np.linalg.norm(tangent), 0.3,
              Scaling(np.ones(m + 1)))
    J = SlowModel(lin, base).operator(arc)
    exact = np.block([[A - np.eye(m), model.b[:, None]],
                      [arc.a[None, :], np.array([[arc.beta]])]])
    F = rng.standard_normal(m + 1)
    newton = np.linalg.solve(exact, F)
    plain = J.solve(F)
    assert np.linalg.norm(plain - newton) > 0.5 * np.linalg.norm(newton)
    steps = phi.calls
    refined = krylov_step(J, F, jacobian_action(phi, arc, base), 3, 1e-10)
    assert phi.calls - steps == 3  # one coarse step per product
    # the coupling has rank 2: three products leave the forward differences' own error,
    # sqrt(eps) |J| |d| ~ 1e-5 |d| per product, amplified by the solve
    assert np.linalg.norm(refined - newton) < 1e-2 * np.linalg.norm(newton)


def test_a_carried_slow_models_diverging_newton_asks_for_no_fresh_model() -> None:
    """A step too long for the carried slow model (across the fold of ``slow-fast``) makes
    Newton-Picard's residuals grow: the correction says a fresh model is not worth a try
    (``refresh``), unless ``refresh_diverged``; a shorter step settles. A model made at the
    predictor itself may always be retried (it is not carried)."""
    from coarseframe.continuation import ContinuationConfig
    from coarseframe.correct import linear_model
    from coarseframe.newton import NewtonCorrector
    from coarseframe.observe import Broadcast

    model = SlowFast()
    x, p = model.steady(-1.2)
    z1 = np.append(x, p)
    tangent = np.zeros(z1.size)
    tangent[0], tangent[-1] = 0.2, 1.0
    rule = ContinuationConfig().rule
    with CoarseTimestepper(model, seed=1) as phi:
        slow = linear_model(SlowSubspace(), phi, x, p, Broadcast([]))
        outcomes = {}
        for step in (0.5, 2.0):
            arc = Arc(z1, tangent / np.linalg.norm(tangent), step, Scaling(np.ones(z1.size)))
            predictor = arc.predictor
            carried = slow.carried_to(phi(predictor[:-1], float(predictor[-1])))
            for refresh in (False, True):
                outcomes[step, refresh] = NewtonCorrector(6, 0.01, refresh).correct(
                    phi, arc, carried, rule, 40, Broadcast([]))
    assert outcomes[0.5, False].success and outcomes[0.5, True].success
    assert not outcomes[2.0, False].success and not outcomes[2.0, False].refresh
    assert not outcomes[2.0, True].success and outcomes[2.0, True].refresh


def test_a_rejected_steps_retries_keep_the_last_points_slow_model(registry: Registry) -> None:
    """The slow-fast trace rejects 4 steps: with ``slow_retry_chord`` (the default) their
    retries start from the last point's slow model instead of a fresh estimate each, so
    the trace makes 4 fewer estimates, spends fewer coarse steps, and finds the same folds."""
    class Estimates:
        def __init__(self) -> None:
            self.count = 0

        def notify(self, topic: str, record: object) -> None:
            self.count += topic == "estimate"

    runs = {}
    for retry in (True, False):
        counted = Estimates()
        config = TraceConfig(model="slow-fast", continuator="newton", seed=1,
                             continuator_params={"p_range": (-0.8, 0.8),
                                                 "slow_retry_chord": retry},
                             start=_start(SlowFast()))
        runs[retry] = run_trace(config, registry=registry, observers=[counted]), counted.count
    (kept, kept_estimates), (fresh, fresh_estimates) = runs[True], runs[False]
    assert kept.rejected_steps == fresh.rejected_steps == 4
    assert kept_estimates == fresh_estimates - 4
    assert kept.coarse_steps < fresh.coarse_steps
    np.testing.assert_allclose(sorted(f.p for f in kept.folds),
                               sorted(f.p for f in fresh.folds), rtol=1e-9)


def test_the_feedback_loop_on_the_slow_subspace_takes_newton_picard_steps(
        registry: Registry) -> None:
    """With ``slow_finish`` (the default) the slow-fast feedback trace's loop steps to the
    one-step estimate on its Broyden-updated reduced operator where the last move checked
    it: both folds to 1e-9 (its own points settle to slow_tolerance, 1e-8, since log format
    10; 1e-10 before), in about half the coarse steps of the closed loop alone."""
    runs = {}
    for finish in (True, False):
        config = TraceConfig(model="slow-fast", continuator="feedback", seed=1,
                             continuator_params={"p_range": (-0.8, 0.8),
                                                 "slow_finish": finish},
                             start=_start(SlowFast()))
        runs[finish] = run_trace(config, registry=registry)
    for branch in runs.values():
        np.testing.assert_allclose(sorted(f.p for f in branch.folds), SlowFast().folds(),
                                   rtol=1e-9)
    assert runs[True].coarse_steps < 0.7 * runs[False].coarse_steps


def _tubular(continuator: str, **options: object) -> Branch:
    """The m = 20 tubular reactor's S-curve, traced with ``options``."""
    return run_trace(TraceConfig(model="tubular-reactor", model_params={"points": 10},
                                 continuator=continuator, seed=1,
                                 continuator_params={"p_range": (0.05, 0.4), **options}))


def test_own_slow_points_settle_to_the_slow_tolerance() -> None:
    """An exact trace's own points on the slow subspace settle to ``slow_tolerance`` (1e-8),
    a Newton-Picard iteration or so fewer per point than to ``tolerance`` (1e-12); the
    fold detector's extra points keep ``tolerance``, and the folds move by less than 1e-9
    (m = 20: 1065 -> 970 coarse steps measured, the same 22 points)."""
    tight, loose = _tubular("newton", slow_tolerance=0.0), _tubular("newton")
    assert len(loose.points) == len(tight.points)
    assert loose.coarse_steps < 0.95 * tight.coarse_steps
    np.testing.assert_allclose([f.p for f in loose.folds], [f.p for f in tight.folds],
                               rtol=1e-9)


def test_a_stalled_feedback_loop_goes_on_by_krylov_refined_steps() -> None:
    """Where the carried slow model stalls the ``feedback`` loop (the tubular reactor's
    non-normal middle branch), Krylov-refined Newton-Picard steps at the iterate
    (``stall_krylov``) settle it, where a fresh estimate at the predictor and the loop
    again from there did less often: m = 20, 4037 -> 1262 coarse steps measured (63
    points, 25 rejected -> 31, 9), the same folds. Compared with whole new blocks of
    subspace iteration (``expand`` off): growing the basis by residual directions makes
    the fresh estimates cheap enough that the Krylov steps save less (1120 -> 908)."""
    blocks = SlowSubspace(expand=False)
    fresh = _tubular("feedback", stall_krylov=0, estimator=blocks)
    refined = _tubular("feedback", estimator=blocks)
    assert refined.coarse_steps < 0.5 * fresh.coarse_steps
    assert refined.rejected_steps < fresh.rejected_steps
    np.testing.assert_allclose([f.p for f in refined.folds], [f.p for f in fresh.folds],
                               rtol=1e-9)


@pytest.mark.parametrize("commensurate", [True, False])
def test_the_reduced_design_is_the_dense_one_on_the_slow_subspace(commensurate: bool) -> None:
    """Gains designed on the reduced model (:meth:`SlowModel.control_model`) and mapped to the
    scaled state (:meth:`SlowModel.state_gains`) give the dense model A_s = Y_s W_s^T the
    closed-loop poles designed, in either coordinates of the slow state."""
    rng = np.random.default_rng(5)
    m, k = 10, 3
    lin = _exact_slow_linearization(rng, m, k, np.array([1.2, 0.8, 0.6]))
    scales = 10.0 ** rng.uniform(-2, 0, m + 1)
    tangent = rng.standard_normal(m + 1)
    arc = Arc(np.zeros(m + 1), tangent / np.linalg.norm(tangent), 0.3, Scaling(scales))
    model = SlowModel(lin, None)
    A_r, B_r, a_r = model.control_model(arc, commensurate)
    design = design_feedback(PolePlacement(poles=(0.3, 0.2, 0.1, 0.05, 0.02)), A_r, B_r, a_r,
                             arc.beta)
    s_x, s_p = scales[:-1], scales[-1]
    A_s = (lin.image @ lin.basis.T) * s_x[None, :] / s_x[:, None]
    A_aug, B_aug = augment(A_s, lin.B * s_p / s_x, arc.a, arc.beta)
    K = np.append(model.state_gains(design.k1, arc, commensurate), design.k2)
    closed = np.linalg.eigvals(A_aug - B_aug @ K[None, :])
    closed = np.sort_complex(closed[np.abs(closed) > 1e-9])
    np.testing.assert_allclose(closed, np.sort_complex([0.3, 0.2, 0.1, 0.05, 0.02]),
                               atol=1e-8)


def test_commensurate_slow_coordinates_keep_the_parameters_authority() -> None:
    """With a variable on a scale 1e-4 of the others, the slow coordinates in physical units
    put the arclength row's entries 1e4 above the slow block, and the PBH test, normalized by
    the matrix's norm, finds the parameter without authority (margin below the default
    tolerance); measured in the arc's scaled
    units (``commensurate``) the same model is plainly controllable."""
    rng = np.random.default_rng(6)
    m, k = 10, 3
    lin = _exact_slow_linearization(rng, m, k, np.array([0.9, 0.7, 0.6]))
    scales = np.ones(m + 1)
    scales[:3] = 1e-4
    tangent = rng.standard_normal(m + 1)
    arc = Arc(np.zeros(m + 1), tangent / np.linalg.norm(tangent), 0.3, Scaling(scales))
    margins = {}
    for commensurate in (True, False):
        A_r, B_r, a_r = SlowModel(lin, None).control_model(arc, commensurate)
        margins[commensurate] = controllability(*augment(A_r, B_r, a_r, arc.beta)).margin
    assert margins[False] < DEFAULT_RTOL < 1000 * DEFAULT_RTOL < margins[True]


@attrs.frozen
class ScaledSlowFast(SlowFast):
    """:class:`SlowFast` with its fast coordinates measured in units ``1 / fast_scale`` as
    large (the same dynamics, the same folds, variables on unlike scales)."""

    fast_scale: float = bounded(1e-4, 0.0, math.inf, lo_open=True, doc="unit of the fast "
                                                                        "coordinates")

    @property
    def coupling(self) -> float:  # type: ignore[override]
        return 0.1 / self.fast_scale

    @property
    def coarse_bounds(self) -> tuple[tuple[float, float], ...]:
        bound = 50.0 * self.fast_scale
        return ((-3.0, 3.0),) + ((-bound, bound),) * self.fast_dim

    def _fast(self) -> tuple[np.ndarray, np.ndarray]:
        rates, gains = super()._fast()
        return rates, gains * self.fast_scale


@pytest.mark.parametrize("commensurate", [True, False])
def test_a_feedback_trace_over_unlike_scales_finds_both_folds(commensurate: bool) -> None:
    """Fast coordinates on a scale 1e-4 of the fold variable: with the default
    (``commensurate``) the feedback trace runs through both folds to 1e-8, as at equal scales;
    before log format 12, every design at the first arc found the parameter without
    authority and the trace stopped after its start (Newton steps in place of the loop,
    ``newton_fallback``, off here: this is about the loop's design)."""

    class Plugin:
        @coarseframe.hookimpl
        def coarseframe_timesteppers(self) -> dict[str, type]:
            return {"scaled-slow-fast": ScaledSlowFast}

    model = ScaledSlowFast()
    config = TraceConfig(model="scaled-slow-fast", continuator="feedback",
                         continuator_params={"p_range": (-0.8, 0.8),
                                             "commensurate": commensurate,
                                             "newton_fallback": False},
                         start=_start(model), seed=1)
    branch = run_trace(config, registry=Registry(make_plugin_manager(plugins=[Plugin()])))
    if not commensurate:
        assert branch.stop_reason == "step_underflow" and len(branch.points) == 2
        return
    assert branch.stop_reason == "p_range"
    np.testing.assert_allclose(sorted(f.p for f in branch.folds), model.folds(), rtol=1e-8)


@attrs.frozen
class UnitBoxMap(LinearMap):
    """x -> 1/2 + A (x - 1/2) + p b on the unit box, as coverages are."""

    @property
    def coarse_bounds(self) -> tuple[tuple[float, float], ...]:
        return ((0.0, 1.0),) * len(self.b)

    def evolve(self, state: np.ndarray, p: float, horizon: float,
               rng: np.random.Generator) -> np.ndarray:
        return 0.5 + self.A @ (state - 0.5) + p * self.b


def test_products_at_a_state_on_its_bounds_move_each_coordinate_inward() -> None:
    """Two coordinates at their upper bound, and basis directions moving them in opposite
    senses (a lattice whose compartments are fully covered): neither sense of such a
    direction stays inside the bounds, so the product is split into the coordinates that
    move forward and those that move back, and the image is still A V (before, the trace
    stopped at its start: "theta[6] = 1.0018 is outside the accepted range [0.0, 1.0]")."""
    rng = np.random.default_rng(7)
    m = 20
    mu = np.concatenate([[0.95, 0.8, 0.6], rng.uniform(-0.01, 0.01, m - 3)])
    Q, _ = np.linalg.qr(rng.standard_normal((m, m)))
    model = UnitBoxMap(Q @ np.diag(mu) @ Q.T, 0.01 * rng.standard_normal(m))
    x = rng.uniform(0.45, 0.55, m)
    x[:2] = 1.0
    lin = SlowSubspace().linearize(CoarseTimestepper(model, seed=1), x, 0.1)
    assert isinstance(lin, SlowLinearization)
    np.testing.assert_allclose(lin.image, model.A @ lin.basis, atol=1e-6)
    np.testing.assert_allclose(sorted(np.abs(lin.multipliers))[-3:], [0.6, 0.8, 0.95],
                               rtol=1e-6)


def test_a_warm_basis_grows_by_residual_directions() -> None:
    """Warm-started from a nearby point's basis that misses the tolerance, ``expand`` adds
    the unconverged slow pairs' residual directions (a product each) where a new block of
    subspace iteration recomputes every column: the same multipliers, fewer products."""
    rng = np.random.default_rng(4)
    mu = np.concatenate([[1.3, 0.9, 0.7, 0.2], rng.uniform(-0.01, 0.01, 56)])
    model = linear_map(mu)
    nearby = attrs.evolve(model, A=model.A + 1e-3 * rng.standard_normal(model.A.shape))
    previous = SlowSubspace().linearize(CoarseTimestepper(nearby), np.zeros(60), 0.0)
    runs = {expand: SlowSubspace(expand=expand).linearize(
        CoarseTimestepper(model), np.zeros(60), 0.0, previous=previous)
        for expand in (True, False)}
    for lin in runs.values():
        assert lin.converged and lin.iterations > 1
        np.testing.assert_allclose(np.abs(lin.multipliers[:3]), [1.3, 0.9, 0.7], rtol=1e-5)
    assert runs[True].basis.shape[1] > runs[False].basis.shape[1]
    assert runs[True].coarse_steps < runs[False].coarse_steps
