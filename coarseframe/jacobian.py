"""Coarse Jacobian A = dPhi_T/dx and control matrix B = dPhi_T/dp from the timestepper alone.

Every perturbed run reuses the base run's :class:`~coarseframe.results.Seed` (common random
numbers): realization i meets the same random stream at every perturbation, so its own slope
is a low-noise difference. Realizations are independent, so the standard errors, and the
covariance of [vec(A), B], are the spread of the per-realization slopes divided by sqrt(R).

Perturbation rule (:func:`perturbation_units`). Every coordinate v (each x_j, and p) moves by
the same relative amount, h = rel * s_v, with s_v = max(1, |v|) but no more than the width of
v's bounds (:func:`magnitudes`: a concentration confined to [0, 3e-3] is perturbed within its
box, not by a unit's fraction of 1):

* deterministic model: rel = eps^(1/3), which balances the O(h^2) truncation error of a central
  difference against rounding;
* stochastic model: rel = ``factor`` * max_j sigma_j / s_j, sigma_j the spread of a
  single realization of Phi_T at the base point. Such a step stands out of each realization's
  own noise, and its truncation bias Phi''' h^2 / 6 = O(sigma^2) (O(1/N) for a lattice of N
  sites, the order of the model's own finite-size bias) stays small against the
  common-random-number noise, which for a jump process falls only like 1/sqrt(N h R);
* the noise rule's relative step is at most ``max_step`` (0.1): the truncation bias of a
  central difference grows like h^2, and where one realization's spread is a large part of
  the state (a few tens of molecules) ``factor`` spreads are no local perturbation. On the
  toggle switch at volume 40 (a single realization's spread 11% of the state, so h = 44%)
  A was biased by up to 18 standard errors at 1000 realizations against the mean field's
  Jacobian at four states; capped, within 2.5;
* when a state coordinate's samples lie on a lattice (a KMC coverage n/N), its step is a whole
  number of lattice quanta, at least ``min_quanta``, so that the rounding in ``lift`` cancels
  exactly between the two sides of the stencil;
* a stochastic perturbation that fewer than 75% of the realizations respond to at all (a
  parameter that matters only through rare events) is grown until they do
  (:data:`MIN_RESPONSE`).

The runs go to +-h k/K, k = 1..K (K = ``points``); the per-realization slope is the least-squares
slope over them (K = 1: the central difference). Near a bound the stencil is moved inward until
it fits, which makes the estimate refer to the moved centre.

Why not forward differences for stochastic models. A forward difference against the base run
saves one coarse step per direction, but its truncation bias Phi'' h / 2 is O(h) = O(sigma),
not O(sigma^2). The common-random-number noise of a slope over h falls only like
1/sqrt(N h R) (for a jump process the paired runs drift apart like a random walk), so with
h = ``factor`` sigma the bias in standard errors grows like Phi'' factor^(3/2) sqrt(R)
(T/N)^(1/4): on the NO-oxidation KMC's unstable steady state at kr = 10 (N = 10,000 sites,
R = 50) it is -4.7 standard errors, and over the three steady states the 2-sigma intervals of A
covered the exact value 65% of the time, central ones 95% (``benchmarks/coverage.md``). A smaller forward step trades that bias for noise
(for the same noise a central difference at the same h needs the same number of runs, and has
no O(h) bias at all). So :class:`FiniteDifference` takes central differences by default.
"""

from __future__ import annotations

import logging
import math
from typing import Any

import attrs
import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray

from coarseframe.coarse import CoarseTimestepper
from coarseframe.errors import InputError
from coarseframe.fields import as_pairs
from coarseframe.observe import announce
from coarseframe.observe import Broadcast
from coarseframe.params import bounded, switch, to_switch
from coarseframe.protocols import Vector
from coarseframe.results import CoarseStep, Linearization, Spectrum, is_stable

log = logging.getLogger(__name__)

DEFAULT_FACTOR = 4.0
"""Stochastic step in single-realization spreads (see the module docstring)."""

DEFAULT_MIN_QUANTA = 4
"""Smallest step, in lattice quanta, when the restricted samples lie on a lattice."""

DEFAULT_MAX_STEP = 0.1
"""Largest relative step (of max(1, |v|)) the stochastic noise rule may choose."""

MIN_RESPONSE = 0.75
"""Share of realizations that must respond to a perturbation (a different outcome on its two
sides; judged by one side against the base run, the share expected over both). A difference made of a few discrete events (a parameter that barely matters where the
reaction rarely fires) is mostly zero, and the spread of such samples understates its error;
at 75% the responses average 1.4 or more events (Poisson)."""

MAX_GROWTH_ROUNDS = 3
"""How often a perturbation too small to respond to is grown (by up to 10x each time)."""

MAX_RELATIVE_STEP = 0.5
"""Largest perturbation the growth may reach, relative to max(1, |v|)."""

_CBRT_EPS = float(np.finfo(np.float64).eps) ** (1 / 3)

SQRT_EPS = math.sqrt(float(np.finfo(np.float64).eps))
"""The relative step of a forward difference (Jacobian-vector products), and of rounding."""


def lattice_quantum(values: ArrayLike) -> float | None:
    """Spacing of the lattice that ``values`` lie on, or ``None`` when they do not look like one.

    It takes three distinct values at least: the spacing is the smallest gap, accepted when
    every other gap is a whole multiple of it.
    """
    distinct = np.unique(np.asarray(values, dtype=np.float64))
    if distinct.size < 3:
        return None
    gaps = np.diff(distinct)
    quantum = float(gaps.min())
    multiples = gaps / quantum
    return quantum if bool(np.all(np.abs(multiples - np.rint(multiples)) < 1e-6)) else None


def require_spread(phi: CoarseTimestepper) -> None:
    """Refuse a stochastic timestepper whose single realization gives no standard error."""
    if phi.stochastic and phi.realizations < 2:
        raise InputError(f"realizations = {phi.realizations}: stochastic estimates need at "
                         "least 2 realizations for their standard errors")


def magnitudes(values: ArrayLike, bounds: ArrayLike, within: bool = True) -> Vector:
    """The size each coordinate's perturbation is relative to: max(1, |value|), or with
    ``within`` the width of its ``bounds`` ((n, 2) lows and highs) where that is less (a
    variable whose whole box is narrower than 1, or than its value)."""
    size = np.maximum(1.0, np.abs(np.asarray(values, dtype=np.float64)))
    if not within:
        return size
    lo, hi = np.asarray(bounds, dtype=np.float64).T
    return np.minimum(size, hi - lo)


def room(x: Vector, v: Vector, lo: Vector, hi: Vector) -> float:
    """The largest t >= 0 with x + t v inside the bounds [lo, hi]."""
    with np.errstate(divide="ignore", invalid="ignore"):
        limits = np.where(v > 0, (hi - x) / v, np.where(v < 0, (lo - x) / v, np.inf))
    return float(np.min(limits))


def moves_inside(x: Vector, v: Vector, h: float, lo: Vector,
                 hi: Vector) -> list[tuple[Vector, float]]:
    """The moves (direction, step) from x whose difference quotients add up to the slope
    along v for the step h, each inside the bounds [lo, hi]: forward, or backward where the
    forward step leaves them (a state at its bound). Where both would (a state at the bounds
    of coordinates that v moves in opposite senses: a corner of the box, a lattice's fully
    covered compartments), v is split: the coordinates the forward step keeps inside move
    forward, the others backward, with a step both fit (J v = J v_f + J v_b)."""
    if room(x, v, lo, hi) >= h:
        return [(v, h)]
    if room(x, -v, lo, hi) >= h:
        return [(v, -h)]
    outside = (x + h * v > hi) | (x + h * v < lo)
    forward, backward = np.where(outside, 0.0, v), np.where(outside, v, 0.0)
    h = min(h, room(x, forward, lo, hi), room(x, -backward, lo, hi))
    if h <= 0:
        raise InputError(f"the state {x.tolist()} lies on its coarse bounds in both senses "
                         "of a direction: no difference quotient along it there")
    return [(backward, -h)] + ([(forward, h)] if np.any(forward) else [])


def perturbation_units(phi: CoarseTimestepper, base: CoarseStep, *, points: int = 1,
                       factor: float = DEFAULT_FACTOR,
                       min_quanta: int = DEFAULT_MIN_QUANTA,
                       max_step: float = DEFAULT_MAX_STEP,
                       within_bounds: bool = True) -> tuple[Vector, float]:
    """Offset unit u for each state coordinate and for p: the runs go to +-u k, k = 1..points.

    ``base`` is Phi_T at the base point; its realization spread sets the stochastic step.
    Each step is relative to :func:`magnitudes` (p's always within its bounds; the state's
    with ``within_bounds``, else max(1, |x_j|) as before log format 16).
    """
    x_scale = magnitudes(base.x, phi.model.coarse_bounds, within_bounds)
    rel = _CBRT_EPS
    if phi.stochastic:
        spread = base.samples.std(axis=0, ddof=1)
        noise_rule = factor * float(np.max(spread / x_scale))
        rel = max(rel, min(noise_rule, max_step) if max_step else noise_rule)
    unit_x = rel * x_scale / points
    if phi.stochastic:
        for j in range(phi.dim):
            quantum = lattice_quantum(base.samples[:, j])
            if quantum is not None:
                unit_x[j] = quantum * max(min_quanta, round(unit_x[j] / quantum))
    p_scale = float(magnitudes([base.p], [phi.model.parameter_bounds])[0])
    return unit_x, rel * p_scale / points


def _centre(name: str, value: float, reach: float, bounds: tuple[float, float]) -> float:
    """``value`` moved inward just enough that ``value +- reach`` lies within ``bounds``."""
    lo, hi = bounds
    if hi - lo < 2 * reach:
        raise InputError(f"{name}: perturbations of +-{reach:.3g} do not fit in [{lo}, {hi}]; "
                         "lower factor or points")
    centre = min(max(value, lo + reach), hi - reach)
    if centre != value:
        log.debug("stencil for %s moved from %r to %r to stay inside [%r, %r]",
                  name, value, centre, lo, hi)
    return centre


def _coordinate(phi: CoarseTimestepper, base: CoarseStep,
                direction: int) -> tuple[str, float, tuple[float, float]]:
    """Name, base value and bounds of direction j (j < m: the state coordinate x_j; m: p)."""
    model = phi.model
    if direction < phi.dim:
        lo, hi = model.coarse_bounds[direction]
        return model.coarse_names[direction], float(base.x[direction]), (lo, hi)
    lo, hi = model.parameter_bounds
    return model.parameter, base.p, (lo, hi)


def _perturbed(phi: CoarseTimestepper, base: CoarseStep, direction: int,
               value: float) -> NDArray[np.float64]:
    """Per-realization outcomes with coordinate ``direction`` set to ``value`` (same seed).
    ``value`` is clipped into the coordinate's bounds: a stencil moved inward reaches a bound
    exactly only up to rounding (centre - h for centre = lo + h can be an ulp below lo)."""
    _, _, (lo, hi) = _coordinate(phi, base, direction)
    value = min(max(value, lo), hi)
    x, p = base.x.copy(), base.p
    if direction < phi.dim:
        x[direction] = value
    else:
        p = value
    return phi(x, p, seed=base.seed, realizations=base.realizations).samples


def _forward(phi: CoarseTimestepper, base: CoarseStep, direction: int,
             unit: float) -> tuple[NDArray[np.float64], float]:
    """Per-realization one-sided slopes (R, m) against the base run (one coarse step: the
    base is shared), stepping inward if +unit would leave the bounds; and the share of
    realizations whose outcome differs from the base."""
    _, value, bounds = _coordinate(phi, base, direction)
    offset = unit if value + unit <= bounds[1] else -unit
    samples = _perturbed(phi, base, direction, value + offset)
    responded = float(np.mean(np.any(samples != base.samples, axis=1)))
    return (samples - base.samples) / offset, responded


def _stencil(phi: CoarseTimestepper, base: CoarseStep, direction: int, unit: float,
             points: int, at_bounds: bool = False) -> tuple[NDArray[np.float64], float]:
    """Per-realization least-squares slopes (R, m) over the runs at +-unit k, k = 1..points,
    and the share of realizations whose outcome differs between the two outermost runs.
    With ``at_bounds``, a deterministic central difference that does not fit inside the
    bounds is one-sided at the point instead (:func:`_one_sided_second_order`)."""
    name, value, bounds = _coordinate(phi, base, direction)
    levels = np.concatenate([-np.arange(points, 0, -1), np.arange(1, points + 1)])
    offsets = unit * levels
    centre = _centre(name, value, float(offsets.max()), bounds)
    if at_bounds and centre != value and points == 1 and not phi.stochastic:
        inward = unit if centre > value else -unit
        if bounds[0] <= value + 2 * inward <= bounds[1]:
            return _one_sided_second_order(phi, base, direction, value, inward)
    weighted = np.zeros_like(base.samples)
    outcomes = []
    for offset in offsets:
        samples = _perturbed(phi, base, direction, centre + offset)
        weighted += offset * samples
        outcomes.append(samples)
    responded = float(np.mean(np.any(outcomes[0] != outcomes[-1], axis=1)))
    return weighted / float(np.sum(offsets**2)), responded


def _one_sided_second_order(phi: CoarseTimestepper, base: CoarseStep, direction: int,
                            value: float, offset: float) -> tuple[NDArray[np.float64], float]:
    """Slopes (-3 f(x) + 4 f(x + h) - f(x + 2 h)) / (2 h) at the base point itself, h =
    ``offset`` (its sign the side that fits), and the share of realizations that respond:
    second order as a central difference is, where a stencil moved inward to fit would refer
    to its moved centre, O(h) from the point (a branch on its bound)."""
    near = _perturbed(phi, base, direction, value + offset)
    far = _perturbed(phi, base, direction, value + 2 * offset)
    responded = float(np.mean(np.any(far != base.samples, axis=1)))
    return (4 * near - far - 3 * base.samples) / (2 * offset), responded


def _slopes(phi: CoarseTimestepper, base: CoarseStep, direction: int, unit: float,
            points: int, one_sided: bool = False, grow_one_side: bool = False,
            far_side: bool = False, at_bounds: bool = False
            ) -> tuple[NDArray[np.float64], float, int]:
    """Per-realization slopes (R, m) along one coordinate (j < m: x_j; j = m: p), with the
    offset unit finally used and the coarse steps spent.

    A stochastic perturbation that fewer than :data:`MIN_RESPONSE` of the realizations respond
    to is grown and run again (at most :data:`MAX_GROWTH_ROUNDS` times, never beyond
    :data:`MAX_RELATIVE_STEP`). With ``grow_one_side`` a central difference (points = 1) is
    judged by its first side, -unit, against the base run, and its second side is run only
    once the unit is final: a round costs one coarse step instead of two. With ``far_side``
    the first side is the one farther from the base, which differs where the stencil moved
    up from a lower bound: there the side below can be the base run itself, to which no
    realization responds. ``at_bounds``: see :func:`_stencil`.
    """
    name, value, bounds = _coordinate(phi, base, direction)
    by_one_side = grow_one_side and phi.stochastic and points == 1 and not one_sided
    steps = rounds = 0
    while True:
        if one_sided:
            slopes, responded = _forward(phi, base, direction, unit)
            steps += 1
        elif by_one_side:
            centre = _centre(name, value, unit, bounds)
            first = centre + unit if far_side and centre > value else centre - unit
            judged = _perturbed(phi, base, direction, first)
            share = float(np.mean(np.any(judged != base.samples, axis=1)))
            # the events behind a response add up over the stencil's length, 2 unit, of
            # which the judged side covers |first - value| (Poisson)
            cover = 2 * unit / abs(first - value) if far_side else 2.0
            responded = 1 - (1 - share) ** cover
            steps += 1
        else:
            slopes, responded = _stencil(phi, base, direction, unit, points, at_bounds)
            steps += 2 * points
        if phi.stochastic and responded < MIN_RESPONSE:
            events = -math.log1p(-responded)  # mean number of events behind a response
            growth = 10 if events == 0 else min(10, max(2, math.ceil(3 / events)))
            reach = growth * unit * points
            if not (rounds == MAX_GROWTH_ROUNDS
                    or reach > MAX_RELATIVE_STEP * max(1.0, abs(value))
                    or bounds[1] - bounds[0] < 2 * reach):
                unit *= growth
                rounds += 1
                continue
            log.warning("only %.0f%% of the realizations respond to a perturbation of +-%.3g "
                        "in %s; its standard error may be too small",
                        100 * responded, unit * points, name)
        if by_one_side:
            other = _perturbed(phi, base, direction, 2 * centre - first)
            low, high = (judged, other) if first < centre else (other, judged)
            slopes = (unit * high - unit * low) / (2 * unit**2)  # as _stencil, to the last bit
            steps += 1
        return slopes, unit, steps


def linearize(phi: CoarseTimestepper, x: ArrayLike, p: float, *, points: int = 1,
              factor: float = DEFAULT_FACTOR, min_quanta: int = DEFAULT_MIN_QUANTA,
              max_step: float = DEFAULT_MAX_STEP, parameter: bool = True,
              base: CoarseStep | None = None, one_sided: bool = False,
              grow_one_side: bool = False, far_side: bool = False,
              at_bounds: bool = False, within_bounds: bool = True) -> Linearization:
    """A (and, with ``parameter``, B) at (x, p) with per-realization error bars.

    :param points: perturbations per side, K (1: central differences, more: regression).
    :param one_sided: forward differences against the base run instead (one coarse step per
        direction rather than two, but a truncation error O(h) instead of O(h^2): for a
        stochastic model, with the perturbation rule above, a bias of several standard errors
        where Phi is curved; see the module docstring).
    :param grow_one_side: a stochastic central difference whose perturbation is too small to
        respond to is grown on its first side alone (one coarse step per round, not two).
    :param far_side: that first side is the one farther from the base run (see
        :func:`_slopes`).
    :param at_bounds: a deterministic central difference that does not fit inside the
        bounds is one-sided at the point, to second order (see :func:`_stencil`).
    :param within_bounds: each state coordinate's step is relative to no more than the
        width of its bounds (:func:`perturbation_units`).
    :param factor, min_quanta, max_step: the stochastic perturbation rule (module
        docstring).
    :param parameter: also estimate B; without it B and its covariance are NaN.
    :param base: Phi_T(x, p) already computed; its seed is reused for every run (otherwise a
        base run is made with a fresh seed).
    :return: the linearization; ``steps`` counts every coarse step, the base run included.
    """
    x = phi.check_state(x)
    p = phi.check_parameter(p)
    require_spread(phi)
    steps = 0
    if base is None:
        base = phi(x, p)
        steps += 1
    elif not (np.array_equal(base.x, x) and base.p == p):
        raise InputError(f"base was computed at x={base.x.tolist()}, p={base.p}, "
                         f"not at x={x.tolist()}, p={p}")
    m, realizations = phi.dim, base.realizations
    unit_x, unit_p = perturbation_units(phi, base, points=points, factor=factor,
                                        min_quanta=min_quanta, max_step=max_step,
                                        within_bounds=within_bounds)
    slopes = np.full((realizations, m, m + 1), np.nan)
    for direction in range(m + 1 if parameter else m):
        unit = unit_x[direction] if direction < m else unit_p
        slopes[:, :, direction], used, spent = _slopes(phi, base, direction, unit, points,
                                                       one_sided, grow_one_side, far_side,
                                                       at_bounds)
        steps += spent
        if direction < m:
            unit_x[direction] = used
        else:
            unit_p = used
    vectors = np.concatenate([slopes[:, :, :m].reshape(realizations, -1), slopes[:, :, m]],
                             axis=1)
    size = vectors.shape[1]
    if realizations > 1:
        deviations = vectors - vectors.mean(axis=0)
        cov = deviations.T @ deviations / ((realizations - 1) * realizations)
    else:
        cov = np.zeros((size, size))
    if not parameter:
        cov[m * m:, :] = np.nan
        cov[:, m * m:] = np.nan
    stderr = np.sqrt(np.diag(cov))
    mean = slopes.mean(axis=0)
    result = Linearization(
        x=x, p=p, horizon=base.horizon, base_mean=base.mean, base_stderr=base.stderr,
        A=mean[:, :m], A_stderr=stderr[:m * m].reshape(m, m), B=mean[:, m],
        B_stderr=stderr[m * m:], covariance=cov, h_x=unit_x * points,
        h_p=unit_p * points, points=points, realizations=realizations, coarse_steps=steps,
        method=("forward-difference" if one_sided else
                "finite-difference" if points == 1 else "regression"), seed=base.seed)
    log.debug("A = %s +- %s, B = %s +- %s at x=%s, p=%r (%d coarse steps)", result.A.tolist(),
              result.A_stderr.tolist(), result.B.tolist(), result.B_stderr.tolist(), x.tolist(),
              p, steps)
    return result


def _stderr(gradient: NDArray[np.complex128], cov: NDArray[np.float64],
            ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Standard errors of the real and imaginary parts of linear functions of vec(A)."""
    def spread(g: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", g, cov, g), 0.0))

    return spread(gradient.real), spread(gradient.imag)


def eigen_sensitivities(A: NDArray[np.float64]
                        ) -> tuple[NDArray[np.complex128], NDArray[np.complex128]]:
    """Eigenvalues of the square A, largest |mu| first, and the gradient of each with respect
    to vec(A) = ``A.ravel()``, rows of d(mu) = l^H dA r / (l^H r) for its left and right
    eigenvectors l, r (first order; a defective eigenvalue's row is not finite)."""
    m = A.shape[0]
    mu, left, right = scipy.linalg.eig(A, left=True, right=True)
    order = np.lexsort((-mu.imag, -mu.real, -np.abs(mu)))
    mu, left, right = mu[order], left[:, order], right[:, order]
    with np.errstate(divide="ignore", invalid="ignore"):
        gradient = (np.einsum("ji,ki->ijk", left.conj(), right).reshape(m, m * m)
                    / np.sum(left.conj() * right, axis=0)[:, None])
    return mu, gradient


def spectrum(linearization: Linearization) -> Spectrum:
    """Eigenvalues of A with first-order error bars, their rates log(mu)/T, and |mu| < 1.

    The error of each simple eigenvalue is propagated from the covariance of vec(A) through
    d(mu) = l^H dA r / (l^H r), with l and r its left and right eigenvectors.
    """
    cov = linearization.A_cov
    mu, gradient = eigen_sensitivities(linearization.A)
    with np.errstate(divide="ignore", invalid="ignore"):
        modulus = np.abs(mu)
        modulus_gradient = (mu.conj()[:, None] * gradient).real / modulus[:, None]
        rates = np.log(mu.astype(np.complex128)) / linearization.horizon
        rate_gradient = gradient / (mu * linearization.horizon)[:, None]
    mu_re, mu_im = _stderr(gradient, cov)
    moduli_stderr, _ = _stderr(modulus_gradient.astype(np.complex128), cov)
    rate_re, rate_im = _stderr(rate_gradient, cov)
    radius, radius_stderr = float(modulus[0]), float(moduli_stderr[0])
    if radius_stderr > 0:
        confidence = 0.5 * (1 + math.erf(abs(1 - radius) / (radius_stderr * math.sqrt(2))))
    else:
        confidence = 0.5 if radius == 1 or math.isnan(radius_stderr) else 1.0
    return Spectrum(eigenvalues=as_pairs(mu), eigenvalues_stderr=np.column_stack([mu_re, mu_im]),
                    moduli_stderr=moduli_stderr, rates=as_pairs(rates),
                    rates_stderr=np.column_stack([rate_re, rate_im]), spectral_radius=radius,
                    spectral_radius_stderr=radius_stderr, stable=is_stable(mu),
                    confidence=confidence, linearization=linearization)


@attrs.frozen
class _Perturbations:
    """The perturbation rule's knobs, shared by the linearizing estimators."""

    factor: float = bounded(DEFAULT_FACTOR, 0.0, math.inf, lo_open=True,
                            doc="stochastic step, in single-realization spreads")
    min_quanta: int = bounded(DEFAULT_MIN_QUANTA, 1, math.inf, integer=True,
                              doc="smallest step in lattice quanta")
    max_step: float = bounded(DEFAULT_MAX_STEP, 0.0, math.inf,
                              doc="largest stochastic step, relative to max(1, |value|) (0: "
                                  "no cap, as before log format 6)")
    within_bounds: bool = switch(True, doc=(
        "a state coordinate's step is relative to max(1, |x_j|) but no more than the width "
        "of its bounds (false: max(1, |x_j|), as before log format 16: a concentration "
        "near 1e-3 in a box of width 6e-3 was perturbed by 0.05, outside its box, when "
        "another variable's noise set the relative step)"))

    def linearize(self, phi: CoarseTimestepper, x: ArrayLike, p: float, *,
                  base: CoarseStep | None = None) -> Linearization:
        """A and B at (x, p); ``base`` is Phi_T(x, p) already computed (its seed is shared)."""
        return linearize(phi, x, p, base=base, **attrs.asdict(self))

    def estimate(self, phi: CoarseTimestepper, x: ArrayLike, p: float,
                 observers: Broadcast | None = None) -> Linearization:
        return announce(observers, self.linearize(phi, x, p))


def _one_sided(value: Any) -> bool | None:
    return None if value is None or value == "auto" else to_switch(value)


def _check_one_sided(instance: Any, attribute: attrs.Attribute, value: Any) -> None:
    if value is not None and not isinstance(value, bool):
        raise InputError(f"{attribute.name} must be true, false or auto, got {value!r}")


@attrs.frozen
class FiniteDifference(_Perturbations):
    """A and B by finite differences with common random numbers: central ones by default (two
    coarse steps per direction), whose 2-sigma intervals cover the truth for stochastic models
    too; forward ones against the shared base run on request (one step per direction, biased
    where Phi is curved: module docstring)."""

    one_sided: bool | None = attrs.field(
        default=False, converter=_one_sided, validator=_check_one_sided,
        metadata={"doc": "forward differences (true) or central ones (false); auto: forward "
                         "for stochastic models, central for deterministic ones (the default "
                         "of logs before format 4, which replay with it)",
                  "accepted": "true, false or auto"})
    grow_one_side: bool = switch(True, doc=(
        "stochastic central differences: judge whether the realizations respond to a "
        "perturbation by its first side against the base run, so that growing one too small "
        "costs a coarse step per round, not two (false: both sides every round, as before "
        "format 4)"))
    far_side: bool = switch(True, doc=(
        "stochastic central differences grown by one side: judge the side farther from the "
        "base run, the upper one where the stencil moved up from a lower bound, for the "
        "share of the stencil it covers (false: the lower side, counted as half the stencil, "
        "as before log format 14; at a lower bound that is the base run itself: no "
        "realization responded, and the step grew for nothing, to its cap)"))
    at_bounds: bool = switch(True, doc=(
        "deterministic central differences: where the stencil does not fit inside the "
        "bounds (a point on or near one), (-3 f(x) + 4 f(x + h) - f(x + 2 h)) / 2h at the "
        "point itself, second order (false: the stencil moved inward, as before log format "
        "16, which refers to the moved centre: on a branch lying on its bound x = 0, "
        "multipliers 6e-6 off and a transcritical point put 1.2e-5 from 0)"))

    def linearize(self, phi: CoarseTimestepper, x: ArrayLike, p: float, *,
                  base: CoarseStep | None = None) -> Linearization:
        sided = phi.stochastic if self.one_sided is None else self.one_sided
        return linearize(phi, x, p, base=base, factor=self.factor, min_quanta=self.min_quanta,
                         max_step=self.max_step, one_sided=sided,
                         grow_one_side=self.grow_one_side, far_side=self.far_side,
                         at_bounds=self.at_bounds, within_bounds=self.within_bounds)


@attrs.frozen
class Regression(_Perturbations):
    """A and B by per-realization least squares over perturbations +-h k/K, k = 1..K."""

    points: int = bounded(3, 2, 50, integer=True, doc="perturbations K per side")


@attrs.frozen
class Stability(_Perturbations):
    """Eigenvalues of the coarse Jacobian with error bars, and whether all |mu| < 1."""

    points: int = bounded(1, 1, 50, integer=True,
                          doc="perturbations per side (1: central differences)")

    def estimate(self, phi: CoarseTimestepper, x: ArrayLike, p: float,
                 observers: Broadcast | None = None) -> Spectrum:
        return announce(observers, spectrum(self.linearize(phi, x, p)))
