"""SettleRule on a linear coarse model with a known fixed point z*: exact, noisy, moving and
over-scattered sequences of iterates.

With F(z) = J (z - z*) + (eps, 0), eps the coarse step's noise, every one-step estimate
z - J^-1 F is z* - J^-1 (eps, 0) whatever z is; iterates placed on their own estimate have
zero residual, so the settling decision is the chi-square test's alone.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from coarseframe.settle import Iterate, SettleRule

A = np.array([[0.6, 0.1], [0.05, 0.8]])
B = np.array([0.3, -0.2])
TANGENT = np.array([0.3, 0.4, math.sqrt(1 - 0.25)])  # (a, beta): unit secant, scaled units
J = np.block([[A - np.eye(2), B[:, None]], [TANGENT[None, :]]])
Z_STAR = np.array([0.2, -0.1, 1.5])
NOISE = np.array([0.01, 0.02])
DRAWS = 2000
RULE = SettleRule()  # window 3, z_crit 4, alpha 0.01


def iterate(z: np.ndarray, eps: np.ndarray, stderr: np.ndarray = NOISE,
            noisy: bool = True) -> Iterate:
    """What the rule sees at z: the coarse step y = x + (J (z - z*))_x + eps and the arclength
    residual g = t . (z - z*), whose noise is the one x inherits (t_x . stderr)."""
    F = J @ (z - Z_STAR)
    return Iterate(z=z, y=z[:2] + F[:2] + eps, y_stderr=stderr, g=F[2],
                   g_noise=float(np.abs(TANGENT[:2]) @ stderr), noisy=noisy)


def on_estimate(eps: np.ndarray, drift: np.ndarray | None = None) -> Iterate:
    """The iterate placed on its own one-step estimate (residual zero), the fixed point moved
    by ``drift`` (the fixed point of a model that is still moving)."""
    shift = np.zeros(3) if drift is None else drift
    z = Z_STAR + shift - np.linalg.solve(J, np.append(eps, 0.0))
    F = J @ (z - Z_STAR - shift)
    return Iterate(z=z, y=z[:2] + F[:2] + eps, y_stderr=NOISE, g=F[2],
                   g_noise=float(np.abs(TANGENT[:2]) @ NOISE))


def test_deterministic_iterates_settle_on_the_exact_fixed_point() -> None:
    """A Newton step on a linear model lands on z*: once the window holds only such iterates
    it settles there, with zero covariance (the tolerance floor is not an error bar)."""
    floor = np.full(2, 1e-12)
    far = Z_STAR + np.array([0.1, -0.05, 0.3])
    history = [iterate(far, np.zeros(2), floor, noisy=False)]
    newton = history[0].z - np.linalg.solve(J, np.append(history[0].y - far[:2], history[0].g))
    history += [iterate(newton, np.zeros(2), floor, noisy=False) for _ in range(2)]
    assert RULE.settled(history, J) is None  # the far iterate is still in the window
    history.append(iterate(newton, np.zeros(2), floor, noisy=False))
    settled = RULE.settled(history, J)
    assert settled is not None
    np.testing.assert_allclose(settled.z, Z_STAR, rtol=0, atol=1e-14)
    assert not np.any(settled.covariance)


def test_too_short_a_history_never_settles() -> None:
    assert RULE.settled([on_estimate(np.zeros(2))] * 2, J) is None


def test_converging_iterates_do_not_settle_until_within_noise() -> None:
    """z_k = z* + 0.5^k d, d about 1000 noise units: every prefix of six iterates stays
    unsettled (the last is still 15 noise units away, its residual beyond noise)."""
    d = np.array([10.0, -20.0, 5.0])
    history = [iterate(Z_STAR + 0.5**k * d, np.zeros(2)) for k in range(6)]
    assert all(RULE.settled(history[:k], J) is None for k in range(1, 7))


def test_noisy_stationary_iterates_settle_with_the_noise_covariance() -> None:
    """Over 2000 windows of pure noise: the settle rate is 1 - alpha (residuals are zero, the
    chi-square has m (window - 1) = 4 degrees of freedom), the settled points scatter about z*
    with the covariance the rule reports, J^-1 diag(s^2, 0) J^-T / window."""
    rng = np.random.default_rng(11)
    settled = [RULE.settled([on_estimate(NOISE * rng.standard_normal(2)) for _ in range(3)], J)
               for _ in range(DRAWS)]
    found = [s for s in settled if s is not None]
    rate = len(found) / DRAWS
    assert abs(rate - (1 - RULE.alpha)) < 4.5 * math.sqrt(RULE.alpha * (1 - RULE.alpha) / DRAWS)
    J_inv = np.linalg.inv(J)
    expected = J_inv @ np.diag(np.append(NOISE**2, 0.0)) @ J_inv.T / RULE.window
    np.testing.assert_allclose(found[0].covariance, expected, rtol=1e-12)
    points = np.array([s.z for s in found])
    sd = np.sqrt(np.diag(expected))
    assert np.all(np.abs(points.mean(axis=0) - Z_STAR) < 4.5 * sd / math.sqrt(len(found)))
    # the sample variance of n normal draws has relative standard error sqrt(2 / (n - 1))
    relative = np.var(points, axis=0, ddof=1) / sd**2 - 1
    assert np.all(np.abs(relative) < 4.5 * math.sqrt(2 / (len(found) - 1)))


@pytest.mark.parametrize("excess", [2.0, 3.0])
def test_chi_square_rejects_scatter_beyond_the_noise(excess: float) -> None:
    """Estimates scattered ``excess`` times more than the reported noise: the rule settles
    (falsely) only when the chi-square, excess^2 times a chi-square of 4 degrees of freedom,
    stays below its 99 % quantile; the empirical rate over 2000 windows matches that
    probability within 4.5 binomial standard errors."""
    rng = np.random.default_rng(int(excess * 10))
    settles = sum(RULE.settled([on_estimate(excess * NOISE * rng.standard_normal(2))
                                for _ in range(3)], J) is not None for _ in range(DRAWS))
    dof = 2 * (RULE.window - 1)
    expected = stats.chi2.cdf(stats.chi2.ppf(1 - RULE.alpha, dof) / excess**2, dof)
    assert abs(settles / DRAWS - expected) < 4.5 * math.sqrt(expected * (1 - expected) / DRAWS)


def test_a_moving_fixed_point_does_not_settle() -> None:
    """Each iterate's fixed point 10 noise units further along (what a still-moving loop or a
    wrong model shows): residuals are zero, yet no window of 200 settles."""
    rng = np.random.default_rng(5)
    step = np.linalg.solve(J, np.append(10 * NOISE, 0.0))
    for _ in range(200):
        window = [on_estimate(NOISE * rng.standard_normal(2), k * step) for k in range(3)]
        assert RULE.settled(window, J) is None


def test_a_coarse_step_at_the_settled_point_confirms_it_within_its_noise() -> None:
    """A linear noisy map x -> x* + A (x - x*) + B (p - p*) + eps (m = 2): a settled point
    drawn around (x*, p*) from its covariance, checked by a fresh step there, is refused at
    the rule's alpha (1 %) of the time; a point where the flow is slow but not steady
    (the step moves it by 6 noise units along one coordinate, as beyond a fold) is refused."""
    from coarseframe.settle import Settled

    rng = np.random.default_rng(4)
    A, B = np.array([[0.5, 0.2], [0.0, 0.95]]), np.array([1.0, 0.5])
    J = np.block([[A - np.eye(2), B[:, None]], [np.array([[0.3, 0.4, 0.5]])]])
    covariance = np.diag([0.04, 0.01, 0.02])
    noise = np.diag([0.09, 0.04])
    rule = SettleRule(verify=True)
    trials, refused = 2000, 0
    for _ in range(trials):
        error = rng.multivariate_normal(np.zeros(3), covariance)
        point = Settled(error, covariance)
        step = error[:2] + (A - np.eye(2)) @ error[:2] + B * error[2] \
            + rng.multivariate_normal(np.zeros(2), noise)
        refused += not rule.confirmed(point, lambda x, y=step: (y, noise), J)
    expected = rule.alpha * trials
    assert abs(refused - expected) < 5 * math.sqrt(expected * (1 - rule.alpha))
    slow = Settled(np.zeros(3), covariance)
    drift = np.array([0.0, 6 * math.sqrt(0.04 + 0.01 * 0.05**2 + 0.5**2 * 0.02)])
    assert not rule.confirmed(slow, lambda x: (drift, noise), J)


def test_chained_confirming_steps_next_to_a_fold_refuse_its_ghost_not_its_steady_states(
        ) -> None:
    """m = 1, the model's multiplier 0.97 (a fold near): ``confirm_horizon`` 0.25 chains
    ceil(0.25 / 0.03) = 9 steps. From a steady state's settled point (drawn from its
    covariance) the chain is refused at most at the rule's alpha; from a ghost, where the flow
    moves x by 2 noise units a step, it is refused almost always, where one step (the rule
    without a horizon) refuses only about a quarter (|2 + N(0, 1)| beyond 2.6 of the
    spread)."""
    from coarseframe.settle import Settled

    rng = np.random.default_rng(6)
    A, B, s = 0.97, 0.5, 1.0
    J = np.array([[A - 1, B], [0.6, 0.8]])
    covariance = 0.01 * np.outer(*2 * [np.linalg.solve(J, [1.0, 0.0])])  # c: 0.1 noise units
    noise = np.array([[s ** 2]])
    chained = SettleRule(verify=True, confirm_horizon=0.25)
    single = SettleRule(verify=True)
    assert chained.chain_length(J, None) == 9 and single.chain_length(J, None) == 1

    trials, refused = 1000, 0
    for _ in range(trials):
        error = rng.multivariate_normal(np.zeros(2), covariance)
        fixed = np.array([-B * error[1] / (A - 1)])  # the fixed point at the point's p
        point = Settled(error, covariance)
        refused += not chained.confirmed(
            point, lambda x: (fixed + A * (x - fixed) + rng.normal(0, s, 1), noise), J)
    expected = chained.alpha * trials
    assert refused <= expected + 5 * math.sqrt(expected * (1 - chained.alpha))
    ghost_chained = ghost_single = 0
    for _ in range(trials):
        point = Settled(np.zeros(2), covariance)
        ghost = lambda x: (x + 2 * s + rng.normal(0, s, 1), noise)  # noqa: E731
        ghost_chained += not chained.confirmed(point, ghost, J)
        ghost_single += not single.confirmed(point, ghost, J)
    assert ghost_chained >= 0.97 * trials
    assert ghost_single <= 0.35 * trials
