"""Estimators against exact answers: the ODE model (analytic branch and linearization) and a
two-dimensional test map with three fixed points, one a saddle."""

from __future__ import annotations

import json
import math

import attrs
import numpy as np
import pytest

from coarseframe import CoarseTimestepper, InputError, serialize
from coarseframe.results import Linearization, SteadyState, Spectrum
from coarseframe.jacobian import FiniteDifference, lattice_quantum, linearize, spectrum
from coarseframe.observe import Broadcast, Collect
from coarseframe.results import Seed
from coarseframe.steady import coarse_newton, drift, relax
from test_subspace import LinearMap

KR = 10.0  # three steady states: lower (stable), middle (unstable), upper (stable)


@pytest.fixture(scope="module")
def phi(ode):
    with CoarseTimestepper(ode) as coarse:
        yield coarse


@pytest.fixture(scope="module")
def branches(ode):
    lower, middle, upper = ode.steady_states(KR)
    return {"lower": lower, "middle": middle, "upper": upper}


# -- the ODE: exact A, B and steady states -------------------------------------------------------

@pytest.mark.parametrize("points", [1, 3])
@pytest.mark.parametrize("branch", ["lower", "middle", "upper"])
def test_ode_A_and_B_match_the_variational_equations(ode, phi, branches, branch, points):
    theta = branches[branch]
    lin = linearize(phi, [theta], KR, points=points)
    A, B = ode.linearization(theta, KR)
    assert lin.A.shape == (1, 1) and lin.B.shape == (1,)
    assert abs(lin.A[0, 0] - A) < 1e-6
    assert abs(lin.B[0] - B) < 1e-6
    assert np.all(lin.covariance == 0) and lin.coarse_steps == 1 + 2 * points * 2
    assert lin.base_mean[0] == pytest.approx(ode.time_T_map(theta, KR), abs=1e-12)


def test_ode_A_and_B_off_the_branch(ode, phi):
    for theta, kr in [(0.3, 2.0), (0.7, 25.0), (0.05, 0.0)]:
        lin = linearize(phi, [theta], kr)
        A, B = ode.linearization(theta, kr)
        assert abs(lin.A[0, 0] - A) < 1e-6 and abs(lin.B[0] - B) < 1e-6


@pytest.mark.parametrize("branch", ["lower", "middle", "upper"])
@pytest.mark.parametrize("offset", [-0.01, 0.01])
def test_newton_converges_on_every_branch(ode, phi, branches, branch, offset):
    theta = branches[branch]
    result = coarse_newton(phi, [theta + offset], KR)
    assert result.success, result.message
    assert abs(result.x[0] - theta) < 1e-9
    assert abs(result.x[0] - ode.time_T_map(result.x[0], KR)) <= 1e-10
    assert abs(result.residual[0]) <= 1e-10
    assert result.method == "newton" and result.coarse_steps >= result.iterations > 0


@pytest.mark.parametrize("kr", [2.0, 5.0, 20.0])
def test_newton_at_other_parameters(ode, phi, kr):
    for theta in ode.steady_states(kr):
        result = coarse_newton(phi, [theta + 0.002], kr)
        assert result.success and abs(result.x[0] - theta) < 1e-9


@pytest.mark.parametrize("branch", ["lower", "upper"])
@pytest.mark.parametrize("offset", [-0.005, 0.0, 0.005])
def test_simulation_converges_on_the_stable_branches(ode, phi, branches, branch, offset):
    theta = branches[branch]
    result = relax(phi, [theta + offset], KR)
    assert result.success, result.message
    assert abs(result.x[0] - theta) < 1e-9
    A, _ = ode.linearization(theta, KR)
    assert result.spectral_radius == pytest.approx(A, abs=1e-3)
    assert result.error_bound <= 1e-12


@pytest.mark.parametrize("offset", [-1e-3, 0.0, 1e-6, 1e-3])
def test_simulation_never_claims_the_unstable_branch(phi, branches, offset):
    middle = branches["middle"]
    result = relax(phi, [middle + offset], KR)
    assert not (result.success and abs(result.x[0] - middle) < 0.05)
    assert not result.success and "move away" in result.message


def focus(modulus: float, stretch: float = 10.0) -> LinearMap:
    """x -> S R S^-1 x: a focus with multipliers modulus * exp(+-0.15 i), the rotation R
    seen through the shear S, so that successive differences grow for stretches of 5 steps
    at modulus 0.85 (the spiral sweeps the long axis of an ellipse)."""
    angle = 0.15
    rotation = modulus * np.array([[math.cos(angle), -math.sin(angle)],
                                   [math.sin(angle), math.cos(angle)]])
    shear = np.array([[1.0, stretch], [0.0, 1.0]])
    return LinearMap(shear @ rotation @ np.linalg.inv(shear), np.zeros(2))


def test_simulation_converges_on_a_non_normal_stable_focus():
    model = focus(0.85)
    x = [1.0, 0.0]
    norms = [np.linalg.norm(model.A @ x - x)]
    for _ in range(40):
        x = model.A @ x
        norms.append(np.linalg.norm(model.A @ x - x))
    assert np.all(np.diff(norms[4:10]) > 0)  # 5 growing differences: "moving away" before
    result = relax(CoarseTimestepper(model), [1.0, 0.0], 0.0, max_steps=400)
    assert result.success, result.message
    assert np.abs(result.x).max() < 1e-11


@pytest.mark.parametrize("start", [[1e-6, 0.0], [0.0, 1e-3]])
def test_simulation_never_claims_an_unstable_focus(start):
    result = relax(CoarseTimestepper(focus(1.05)), start, 0.0)
    assert not result.success and "move away" in result.message


def test_simulation_runs_out_of_steps_with_a_failure_not_an_exception(phi, branches):
    result = relax(phi, [branches["upper"] - 0.05], KR, max_steps=5)
    assert not result.success and "max_steps = 5" in result.message
    assert result.coarse_steps == 5 and result.trajectory.shape == (6, 1)


def test_newton_out_of_iterations_is_a_failure(phi, branches):
    result = coarse_newton(phi, [0.5], KR, max_iter=1)
    assert not result.success and "max_iter = 1" in result.message


def test_ode_spectrum_gives_the_continuous_eigenvalue(ode, phi, branches):
    for branch, theta in branches.items():
        stability = spectrum(linearize(phi, [theta], KR))
        assert stability.rates[0, 0] == pytest.approx(float(ode.rate_dtheta(theta, KR)),
                                                      abs=1e-6)
        assert stability.rates[0, 1] == 0
        assert stability.stable == (branch != "middle")
        assert stability.confidence == 1.0 and stability.spectral_radius_stderr == 0


# -- a two-dimensional map: Newton-Krylov, relax and covariances for m > 1 ----------------------

@attrs.frozen
class SaddleMap:
    """x + tau f(x) with f = (v - u, p + u - v^3): fixed points u = v, v^3 - v = p.

    For |p| < 2/sqrt(27) there are three; the middle one is a saddle. With ``noise`` each
    realization adds noise * (xi_a u + xi_b v + xi_c, xi_b u - xi_a v + xi_d), so that the
    per-realization Jacobian is A + noise * [[xi_a, xi_b], [xi_b, -xi_a]] exactly.
    """

    noise: float = 0.0
    realizations: int = 1
    tau: float = 0.2
    coarse_names = ("u", "v")
    coarse_bounds = ((-3.0, 3.0), (-3.0, 3.0))
    parameter = "p"
    parameter_bounds = (-1.0, 1.0)
    parameter_default = 0.1
    horizon = 1.0

    @property
    def stochastic(self) -> bool:
        return self.noise > 0

    def lift(self, x, p, rng):
        return np.array(x, dtype=np.float64)

    def evolve(self, state, p, horizon, rng):
        u, v = state
        mean = np.array([u + self.tau * (v - u), v + self.tau * (p + u - v**3)])
        if not self.stochastic:
            return mean
        a, b, c, d = rng.standard_normal(4)
        return mean + self.noise * np.array([a * u + b * v + c, b * u - a * v + d])

    def restrict(self, state):
        return np.clip(state, -3.0, 3.0)  # inside coarse_bounds, as the protocol requires

    def fixed_points(self, p):
        roots = np.sort(np.roots([1.0, 0.0, -1.0, -p]).real)
        return [np.array([r, r]) for r in roots]

    def jacobian(self, x):
        return np.array([[1 - self.tau, self.tau], [self.tau, 1 - 3 * self.tau * x[1] ** 2]])


P2 = 0.1


@pytest.fixture(scope="module")
def saddle():
    model = SaddleMap()
    with CoarseTimestepper(model, executor="serial") as coarse:
        yield model, coarse


def test_two_dimensional_A_and_B(saddle):
    model, phi = saddle
    for x in [*model.fixed_points(P2), np.array([0.4, -0.7])]:
        lin = linearize(phi, x, P2)
        assert np.abs(lin.A - model.jacobian(x)).max() < 1e-6
        assert np.abs(lin.B - [0.0, model.tau]).max() < 1e-6
        assert lin.covariance.shape == (6, 6) and lin.A_cov.shape == (4, 4) and lin.B_cov.shape == (2, 2)


def test_newton_krylov_finds_all_three_fixed_points(saddle):
    model, phi = saddle
    for x in model.fixed_points(P2):
        result = coarse_newton(phi, x + [0.03, -0.02], P2)
        assert result.success, result.message
        assert np.abs(result.x - x).max() < 1e-9
        assert np.abs(result.residual).max() <= 1e-10


def test_two_dimensional_relax_and_spectrum(saddle):
    model, phi = saddle
    low, middle, high = model.fixed_points(P2)
    for x in (low, high):
        result = relax(phi, x + [0.05, 0.05], P2, max_steps=1000)
        assert result.success and np.abs(result.x - x).max() < 1e-9
        assert spectrum(linearize(phi, x, P2)).stable
    assert not relax(phi, middle + [1e-3, -1e-3], P2, max_steps=1000).success
    exact = np.sort(np.linalg.eigvals(model.jacobian(middle)))[::-1]
    stability = spectrum(linearize(phi, middle, P2))
    assert not stability.stable
    np.testing.assert_allclose(stability.multipliers.real, exact, atol=1e-6)


def test_stochastic_covariance_of_vec_A_is_the_realization_spread():
    """The per-realization Jacobian is A + noise [[a, b], [b, -a]]: vec(A) has variances
    noise^2/R and correlations +1 (A01, A10) and -1 (A00, A11)."""
    model = SaddleMap(noise=1e-3, realizations=400)
    with CoarseTimestepper(model, seed=3, executor="serial") as phi:
        lin = linearize(phi, model.fixed_points(P2)[2], P2)
    expected = model.noise**2 / model.realizations
    np.testing.assert_allclose(np.diag(lin.A_cov), expected, rtol=0.25)
    correlation = lin.A_cov / np.sqrt(np.outer(np.diag(lin.A_cov), np.diag(lin.A_cov)))
    assert correlation[1, 2] == pytest.approx(1.0, abs=1e-6)
    assert correlation[0, 3] == pytest.approx(-1.0, abs=1e-6)


def test_stochastic_two_dimensional_errors_are_honest():
    """Across seeds, the scatter of A's entries and of the eigenvalues matches the reported
    standard errors (40 seeds: the ratio of standard deviations is within 3 sigma of 1)."""
    model = SaddleMap(noise=2e-3, realizations=30)
    x = model.fixed_points(P2)[2]
    exact_A = model.jacobian(x)
    exact_mu = np.sort(np.linalg.eigvals(exact_A))[::-1]
    entries, mu, entry_se, mu_se = [], [], [], []
    for seed in range(40):
        with CoarseTimestepper(model, seed=seed, executor="serial") as phi:
            stability = spectrum(linearize(phi, x, P2))
        lin = stability.linearization
        entries.append(lin.A.ravel())
        entry_se.append(lin.A_stderr.ravel())
        mu.append(stability.multipliers.real)
        mu_se.append(stability.eigenvalues_stderr[:, 0])
    bound = 3 * math.sqrt(1 / (2 * 39))
    for values, se, exact in [(entries, entry_se, exact_A.ravel()), (mu, mu_se, exact_mu)]:
        values, se = np.array(values), np.array(se)
        ratio = values.std(axis=0, ddof=1) / np.sqrt(np.mean(se**2, axis=0))
        assert np.all(np.abs(ratio - 1) < bound), ratio
        assert np.all(np.abs(values.mean(axis=0) - exact) < 4.5 * se.mean(axis=0) / np.sqrt(40))


def test_first_order_eigenvalue_errors_match_monte_carlo():
    """Complex pair: propagate a covariance of vec(A) by draws and compare."""
    rng = np.random.default_rng(11)
    A = np.array([[0.9, -0.3], [0.25, 0.8]])
    root = rng.normal(size=(6, 6)) * 1e-3
    cov = root @ root.T
    lin = Linearization(x=[0, 0], p=0, horizon=0.5, base_mean=[0, 0], base_stderr=[0, 0], A=A,
                        A_stderr=np.sqrt(np.diag(cov)[:4]).reshape(2, 2), B=[[0], [0]],
                        B_stderr=[0, 0], covariance=cov, h_x=[0, 0], h_p=0, points=1,
                        realizations=2, coarse_steps=0, method="finite-difference", seed=Seed(0, ()))
    stability = spectrum(lin)
    assert stability.multipliers[0].imag > 0 and stability.multipliers[1].imag < 0
    draws = rng.multivariate_normal(A.ravel(), cov[:4, :4], size=20000).reshape(-1, 2, 2)
    mu = np.linalg.eigvals(draws)
    mu = np.sort_complex(np.where(mu.imag > 0, mu, np.conj(mu)))[:, 0]  # the upper member
    top = stability.multipliers[0]
    assert np.std(mu.real) == pytest.approx(stability.eigenvalues_stderr[0, 0], rel=0.05)
    assert np.std(mu.imag) == pytest.approx(stability.eigenvalues_stderr[0, 1], rel=0.05)
    assert np.std(np.abs(mu)) == pytest.approx(stability.moduli_stderr[0], rel=0.05)
    rates = np.log(mu) / 0.5
    assert np.std(rates.real) == pytest.approx(stability.rates_stderr[0, 0], rel=0.05)
    assert stability.continuous_rates[0] == pytest.approx(np.log(top) / 0.5)
    assert stability.stable and 0.5 < stability.confidence <= 1


# -- a lattice model with a curved response: the default estimate has no O(h) bias -------------

@attrs.frozen
class SurvivingSites:
    """``sites`` lattice sites, n = round(x N) occupied; each occupied site i survives a step
    when its uniform u_i < q = exp(-p x), so Phi_T(x, p) = x exp(-p x) exactly on the lattice.

    The uniforms are the realization's common random numbers: a perturbed run differs from the
    base run by the sites added and by those whose u_i falls between the two q (a jump
    process, like the KMC). At p = 6, x = 0.1 Phi is curved (Phi'' = -4.6 against A = 0.22).
    """

    sites: int = 1000
    realizations: int = 100
    coarse_names = ("x",)
    coarse_bounds = ((0.0, 1.0),)
    parameter = "p"
    parameter_bounds = (0.0, 20.0)
    parameter_default = 6.0
    horizon = 1.0
    stochastic = True

    def lift(self, x, p, rng):
        return int(round(float(x[0]) * self.sites))

    def evolve(self, n, p, horizon, rng):
        uniforms = rng.random(self.sites)
        return int(np.count_nonzero(uniforms[:n] < math.exp(-p * n / self.sites)))

    def restrict(self, n):
        return np.array([n / self.sites])


def test_default_estimate_of_a_curved_lattice_response_is_unbiased():
    """Over 20 seeds the mean error of the default A and B is within 4.5 of its standard errors
    of 0; forward differences with the same perturbation rule, as the default was before
    format 4, miss A by several standard errors per estimate (Phi'' h / 2)."""
    model, x, p = SurvivingSites(), 0.1, 6.0
    exact_A, exact_B = (1 - p * x) * math.exp(-p * x), -x * x * math.exp(-p * x)
    estimates: dict[str, list[Linearization]] = {"default": [], "forward": []}
    for seed in range(20):
        with CoarseTimestepper(model, seed=seed, executor="serial") as phi:
            base = phi([x], p)
            for name, one_sided in (("default", None), ("forward", True)):
                options = {} if one_sided is None else {"one_sided": one_sided}
                estimates[name].append(
                    FiniteDifference(**options).linearize(phi, [x], p, base=base))

    def mean_z(lins: list[Linearization], field: str, exact: float) -> float:
        values = np.array([getattr(lin, field).ravel()[0] for lin in lins])
        stderr = np.array([getattr(lin, f"{field}_stderr").ravel()[0] for lin in lins])
        return float(np.mean(values - exact) / (np.sqrt(np.mean(stderr**2)) / math.sqrt(20)))

    assert abs(mean_z(estimates["default"], "A", exact_A)) < 4.5
    assert abs(mean_z(estimates["default"], "B", exact_B)) < 4.5
    per_estimate = mean_z(estimates["forward"], "A", exact_A) / math.sqrt(20)
    assert per_estimate < -1.5, per_estimate


def test_a_stencil_moved_up_from_a_lower_bound_is_judged_by_its_upper_side(caplog):
    """At the parameter's lower bound the central difference in p moves up, and its lower
    side is the base run itself: judged by it, no realization responded and the step grew
    tenfold for nothing (before log format 14; far_side off), biasing B by tens of standard
    errors. Judged by the upper side, B is the one 0.01 inside the bound, at a like step."""
    from exact_models import NoisyCubic

    model, x = NoisyCubic(), -1.324717957244746  # x^3 - x + 1 = 0: steady at p = -1
    with CoarseTimestepper(model, seed=0, executor="serial") as phi:
        base = phi([x], -1.0)  # its step h has (-1 + h) - h == -1: the lower side is the base
        with caplog.at_level("WARNING", logger="coarseframe.jacobian"):
            far = FiniteDifference().linearize(phi, [x], -1.0, base=base)
        assert not caplog.records
        near = FiniteDifference(far_side=False).linearize(phi, [x], -1.0, base=base)
        inside = FiniteDifference().linearize(phi, [x], -0.99)
    assert far.h_p < 1.5 * inside.h_p  # not grown (their bases differ in spread)
    assert abs(far.B[0] - inside.B[0]) < 4.5 * math.hypot(far.B_stderr[0], inside.B_stderr[0])
    assert near.h_p >= 5 * far.h_p
    assert abs(near.B[0] - far.B[0]) > 10 * math.hypot(near.B_stderr[0], far.B_stderr[0])
    assert np.array_equal(near.A, far.A)


def test_a_stencil_at_a_bound_stays_inside_it_to_the_last_bit():
    """At the lower bound 0.3 the stencil centred at 0.3 + h reaches 0.3 - an ulp below for
    some h (3 of these 20 seeds): the perturbed runs are clipped into the bounds, where the
    run below them was refused as an input error."""
    from exact_models import NoisyCubic

    class Bounded(NoisyCubic):
        parameter_bounds = (0.3, 2.0)

    for seed in range(20):
        with CoarseTimestepper(Bounded(), seed=seed, executor="serial") as phi:
            lin = FiniteDifference(far_side=False).linearize(phi, [1.2], 0.3)
        assert np.isfinite(lin.B).all()


def test_a_perturbation_too_small_to_respond_is_grown_on_one_side():
    """p barely matters at the toy's base point (half the realizations respond to the first
    kr step): the default grows it judging by one side (a coarse step per round), the former
    rule ran both sides every round; x needs no growth, and both give the same A from the same
    runs."""
    model, x, p = SurvivingSites(), 0.1, 6.0
    with CoarseTimestepper(model, seed=0, executor="serial") as phi:
        base = phi([x], p)
        one = FiniteDifference().linearize(phi, [x], p, base=base)
        both = FiniteDifference(grow_one_side=False).linearize(phi, [x], p, base=base)
    assert np.array_equal(one.A, both.A) and np.array_equal(one.h_x, both.h_x)
    first_p_step = one.h_x[0] * p  # the same relative step as x (< 1, on whole lattice quanta)
    assert one.h_p >= 2 * first_p_step and both.h_p >= 2 * first_p_step  # grown
    assert one.coarse_steps < both.coarse_steps
    exact_B = -x * x * math.exp(-p * x)
    assert abs(one.B[0] - exact_B) < 4.5 * one.B_stderr[0]


# -- building blocks --------------------------------------------------------------------------

def test_lattice_quantum():
    assert lattice_quantum(np.array([3, 7, 8, 12]) / 640000) == pytest.approx(1 / 640000)
    assert lattice_quantum(np.array([2, 6, 10]) / 100) == pytest.approx(0.04)
    assert lattice_quantum(np.random.default_rng(0).random(50)) is None
    assert lattice_quantum([0.5, 0.5, 0.25]) is None


def test_drift_of_a_line_and_its_stderr():
    values = 0.3 + 0.01 * np.arange(10)[:, None]
    slope, se = drift(values, np.full((10, 1), 0.02))
    assert slope[0] == pytest.approx(0.01)
    assert se[0] == pytest.approx(0.02 / math.sqrt(np.sum((np.arange(10) - 4.5) ** 2)))


# -- components, inputs, observers and output ----------------------------------------------------

@pytest.mark.parametrize(("name", "kind"), [("simulation", SteadyState), ("newton", SteadyState),
                                            ("finite-difference", Linearization),
                                            ("regression", Linearization),
                                            ("stability", Spectrum)])
def test_registered_estimators_notify_and_print(registry, phi, branches, name, kind):
    estimator = registry.create("estimator", name)
    recorder = Collect()
    result = estimator.estimate(phi, [branches["lower"]], KR, observers=Broadcast([recorder]))
    assert isinstance(result, kind)
    assert recorder.records == [("estimate", result)]
    text = json.dumps(serialize.to_plain(result), allow_nan=False)
    assert json.loads(text)["p" if kind is not Spectrum else "spectral_radius"] is not None
    assert serialize.loads(serialize.dumps(result)) == result


@pytest.mark.parametrize(("name", "params", "field"), [
    ("simulation", {"window": 2}, "window"),
    ("simulation", {"tol": 0}, "tol"),
    ("simulation", {"max_steps": 1.5}, "max_steps"),
    ("newton", {"z": -1}, "z"),
    ("newton", {"max_iter": 0}, "max_iter"),
    ("finite-difference", {"factor": 0}, "factor"),
    ("regression", {"points": 1}, "points"),
    ("stability", {"min_quanta": 0}, "min_quanta"),
])
def test_bad_configuration_names_the_field(registry, name, params, field):
    with pytest.raises(InputError, match=field):
        registry.create("estimator", name, **params)


@pytest.mark.parametrize("name", ["simulation", "newton", "finite-difference", "stability"])
def test_bad_state_or_parameter_names_it(registry, phi, name):
    estimator = registry.create("estimator", name)
    with pytest.raises(InputError, match="theta"):
        estimator.estimate(phi, [1.5], KR)
    with pytest.raises(InputError, match="theta"):
        estimator.estimate(phi, [0.5, 0.5], KR)
    with pytest.raises(InputError, match="kr"):
        estimator.estimate(phi, [0.5], -1.0)


def test_stencil_that_cannot_fit_is_refused(registry):
    """Noise so large that the uncapped perturbation rule asks for more room than u has;
    capped (``max_step``, the default), the stencil fits (grown, where too few of the three
    realizations respond, to at most half of max(1, |v|))."""
    with CoarseTimestepper(SaddleMap(noise=5.0, realizations=3), seed=1,
                           executor="serial") as noisy:
        with pytest.raises(InputError, match="u: perturbations"):
            registry.create("estimator", "finite-difference", max_step=0).estimate(
                noisy, [0.0, 0.0], 0.0)
        capped = registry.create("estimator", "finite-difference").estimate(
            noisy, [0.0, 0.0], 0.0)
    assert np.all(capped.h_x <= 0.5) and capped.h_p <= 0.5


def test_stochastic_estimates_need_two_realizations(kmc_factory):
    with CoarseTimestepper(kmc_factory(sites=1000, realizations=1), seed=0,
                           executor="serial") as phi:
        for estimate in (linearize, relax, coarse_newton):
            with pytest.raises(InputError, match="realizations"):
                estimate(phi, [0.5], KR)


def test_stencil_is_moved_inside_the_bounds(ode, phi):
    """At kr = 0 the parameter stencil cannot go below 0: it is moved up by h."""
    lin = linearize(phi, [0.3], 0.0)
    _, B = ode.linearization(0.3, lin.h_p)
    assert abs(lin.B[0] - B) < 1e-6
