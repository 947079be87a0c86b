"""The slow subspace of a many-variable coarse timestepper, matrix-free (``slow-subspace``).

The paper's separation of time scales: of the m multipliers of Phi_T only a few, the slow
ones (|mu| >= ``fast``), matter for control and stability; the others are damped within a
coarse step. They are found by subspace iteration on Jacobian-vector products,

    A v ~ (Phi_T(x + h v, p) - Phi_T(x, p)) / h,

each one coarse step against the base run, whose :class:`~coarseframe.results.Seed` every
product reuses (common random numbers: realization i sees the same random stream, so its own
difference is a low-noise slope). A block V (m, k) of orthonormal columns is mapped to
Y = A V, the Ritz values of V^T Y are the dominant multipliers, and the block is replaced by
Y's leading Schur directions until the slow Ritz pairs' residuals |Y s - mu V s| fall below
``tolerance`` (relative to |mu|; a cold start's random block is never accepted). The basis
holds the slow modes and ``margin`` more (they measure the gap to the fast spectrum, the
largest |mu| not counted as slow), every mode down to |mu| = ``contraction`` and one vector
beyond (the correctors leave only the complement of the basis to the simulator's own damping,
which then contracts their error at least that fast per coarse step: Newton-Picard,
:mod:`coarseframe.reduced`), and B's direction: the model A V V^T then knows A where a change
of p pushes the state, so it sees how the fast response to p feeds back into the slow
coordinates (for a non-normal A that coupling, V^T A (I - V V^T), is large, and a design blind
to it destabilizes the loop). A continuation offers the previous point's basis
(``previous``): nearby, one or two iterations suffice; the warm block is the previous
basis's leading Schur directions, as many as it needed, and B's new direction (``trim``).
Where its slow Ritz pairs miss the tolerance, the warm basis grows by their residual
directions (``expand``: span{V, A V s}, one product per new column, as an Arnoldi step
would, since A V is known), not by a whole new block.
B = dPhi_T/dp is one forward difference in p (grown, for stochastic models, until the
realizations respond, as in :mod:`coarseframe.jacobian`).

Models with m <= ``dense_below`` are linearized densely instead (exactly as
``finite-difference`` with its defaults: central differences): there m + 1
differences cost no more than the iteration, and give the whole A with its covariance.

Step length along a unit direction v: the largest coordinate move is one perturbation unit of
:func:`~coarseframe.jacobian.perturbation_units` (stochastic models: ``factor``
single-realization spreads) or, for deterministic models, sqrt(eps) s_j (s_j = max(1, |x_j|),
at most the width of x_j's bounds: :func:`~coarseframe.jacobian.magnitudes`), the
optimum of a forward difference. Standard errors come from the per-realization products; the
multipliers' errors are propagated through the reduced matrix on the final basis (first
order), which omits the noise the basis itself carries: for a strongly non-normal Jacobian,
whose slow left eigenvectors reach outside the basis, they may be somewhat too small.
"""

from __future__ import annotations

import functools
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
from coarseframe.jacobian import (
    DEFAULT_FACTOR,
    DEFAULT_MAX_STEP,
    DEFAULT_MIN_QUANTA,
    SQRT_EPS,
    FiniteDifference,
    _slopes,
    _stderr,
    eigen_sensitivities,
    magnitudes,
    moves_inside,
    perturbation_units,
    require_spread,
)
from coarseframe.observe import Broadcast, announce
from coarseframe.params import bounded, switch
from coarseframe.results import CoarseStep, Linearization, SlowLinearization

log = logging.getLogger(__name__)

Matrix = NDArray[np.float64]


START_SEED = 20260
"""Seed of the random starting block of a cold start (fixed: a replay redoes the same run)."""


def _orthonormal(block: Matrix) -> Matrix:
    """Orthonormal columns spanning ``block`` (QR; columns that add nothing are dropped)."""
    q, r = np.linalg.qr(block)
    keep = np.abs(np.diag(r)) > 1e-12 * max(1.0, float(np.max(np.abs(np.diag(r)))))
    return q[:, keep]


def _ordered(H: Matrix) -> NDArray[np.complex128]:
    """Eigenvalues of H, largest |mu| first."""
    mu = np.linalg.eigvals(H)
    return mu[np.lexsort((-mu.imag, -mu.real, -np.abs(mu)))]


def _leading(H: Matrix, mu: NDArray[np.complex128], count: int) -> Matrix:
    """Orthonormal real Schur vectors of H spanning its ``count`` largest-|mu| modes."""
    if count >= H.shape[0]:
        return np.eye(H.shape[0])
    cutoff = float(np.abs(mu[count - 1])) * (1 - 1e-12)
    _, Z, found = scipy.linalg.schur(H, output="real",
                                     sort=lambda re, im: math.hypot(re, im) >= cutoff)
    return Z[:, :max(found, count)]


def _eigen_errors(H: Matrix, cov: Matrix) -> tuple[NDArray[np.complex128], Matrix]:
    """Eigenvalues of H (largest |mu| first) and first-order standard errors of their real
    and imaginary parts from the covariance of vec(H): d(mu) = l^H dH r / (l^H r)."""
    mu, gradient = eigen_sensitivities(H)
    return mu, np.column_stack(_stderr(gradient, cov))


@attrs.frozen
class SlowSubspace:
    """The dominant multipliers and their invariant subspace by subspace iteration on
    Jacobian-vector products, and B = dPhi_T/dp; dense finite differences for m <=
    ``dense_below`` (see :mod:`coarseframe.subspace`)."""

    fast: float = bounded(0.5, 0.0, 1.0, lo_open=True, hi_open=True,
                          doc="multipliers with |mu| below are fast (not slow modes)")
    margin: int = bounded(2, 1, 50, integer=True,
                          doc="basis vectors beyond the slow modes (they measure the gap)")
    contraction: float = bounded(0.05, 0.0, 1.0, lo_open=True, hi_open=True,
                                 doc="modes down to this |mu| join the basis too, so that "
                                     "the fast complement a corrector leaves to the "
                                     "simulator contracts at least this fast per step")
    max_dim: int = bounded(24, 2, 1000, integer=True, doc="largest basis")
    iterations: int = bounded(12, 1, 1000, integer=True, doc="most subspace iterations")
    tolerance: float = bounded(1e-5, 0.0, 1.0, lo_open=True,
                               doc="residual of the slow Ritz pairs, relative to max(|mu|, fast)")
    separation: float = bounded(0.8, 0.0, 1.0, lo_open=True,
                                doc="warn when the gap exceeds this share of the smallest "
                                    "slow |mu| (or of fast, with no slow mode)")
    dense_below: int = bounded(16, 0, math.inf, integer=True,
                               doc="models with m at most this are linearized densely "
                                   "(finite-difference)")
    factor: float = bounded(DEFAULT_FACTOR, 0.0, math.inf, lo_open=True,
                            doc="stochastic step, in single-realization spreads")
    min_quanta: int = bounded(DEFAULT_MIN_QUANTA, 1, math.inf, integer=True,
                              doc="smallest step in lattice quanta (dense path, and B)")
    max_step: float = bounded(DEFAULT_MAX_STEP, 0.0, math.inf,
                              doc="largest stochastic step, relative to max(1, |value|) (0: "
                                  "no cap, as before log format 6)")
    expand: bool = switch(True, doc=(
        "a warm basis whose slow Ritz pairs miss the tolerance grows by their residual "
        "directions, one product each (an Arnoldi-like expansion: A V is known, only the new "
        "columns need products), rather than being replaced by a whole new block of "
        "subspace iteration, a product per column (false: a new block, as before log "
        "format 12)"))
    trim: bool = switch(True, doc=(
        "a warm start keeps only the previous basis's leading Schur directions (the modes "
        "the basis must hold, see contraction), then adds B's direction (false: the whole "
        "previous basis, which then grows by one column at every estimate)"))
    far_side: bool = switch(True, doc=(
        "dense path: finite-difference's far_side (a stochastic stencil moved up from a lower "
        "bound is judged by its upper side; false: as before log format 14)"))
    at_bounds: bool = switch(True, doc=(
        "dense path: finite-difference's at_bounds (a deterministic stencil that does not "
        "fit inside the bounds is one-sided at the point, second order; false: as before "
        "log format 16)"))
    within_bounds: bool = switch(True, doc=(
        "a state coordinate's step is relative to max(1, |x_j|) but no more than the width "
        "of its bounds, as finite-difference's within_bounds (false: max(1, |x_j|), as "
        "before log format 16)"))

    def dense(self) -> FiniteDifference:
        """The estimator of the dense path (m <= ``dense_below``): ``finite-difference`` with
        this one's ``factor``, ``min_quanta``, ``max_step``, ``far_side``, ``at_bounds``
        and ``within_bounds`` and its own defaults otherwise."""
        return FiniteDifference(factor=self.factor, min_quanta=self.min_quanta,
                                max_step=self.max_step, far_side=self.far_side,
                                at_bounds=self.at_bounds, within_bounds=self.within_bounds)

    def linearize(self, phi: CoarseTimestepper, x: ArrayLike, p: float, *,
                  base: CoarseStep | None = None,
                  previous: Any = None) -> Linearization | SlowLinearization:
        """The slow-subspace linearization at (x, p) (dense for small m); ``previous``, a
        linearization at a nearby point, warm-starts the basis."""
        if phi.dim <= self.dense_below:
            return self.dense().linearize(phi, x, p, base=base)
        return _Iteration(self, phi, x, p, base).run(previous)

    def estimate(self, phi: CoarseTimestepper, x: ArrayLike, p: float,
                 observers: Broadcast | None = None) -> Linearization | SlowLinearization:
        return announce(observers, self.linearize(phi, x, p))


class _Iteration:
    """One subspace iteration run at (x, p): the products, the basis, what they cost."""

    def __init__(self, options: SlowSubspace, phi: CoarseTimestepper, x: ArrayLike, p: float,
                 base: CoarseStep | None) -> None:
        self.options, self.phi = options, phi
        self.x, self.p = phi.check_state(x), phi.check_parameter(p)
        require_spread(phi)
        self.steps = 0
        if base is None:
            base = phi(self.x, self.p)
            self.steps += 1
        elif not (np.array_equal(base.x, self.x) and base.p == self.p):
            raise InputError(f"base was computed at x={base.x.tolist()}, p={base.p}, "
                             f"not at x={self.x.tolist()}, p={self.p}")
        self.base = base
        if phi.stochastic:
            self.unit_x, self.unit_p = perturbation_units(
                phi, base, factor=options.factor, min_quanta=options.min_quanta,
                max_step=options.max_step, within_bounds=options.within_bounds)
        else:
            self.unit_x = SQRT_EPS * magnitudes(self.x, phi.model.coarse_bounds,
                                                 options.within_bounds)
            self.unit_p = SQRT_EPS * max(1.0, abs(self.p))
        self.lo, self.hi = np.array(phi.model.coarse_bounds, dtype=np.float64).T

    def product(self, v: NDArray[np.float64]) -> NDArray[np.float64]:
        """Per-realization slopes (R, m) of Phi_T along the unit direction v: one step
        forward, or backward where the forward step leaves the coarse bounds, or v split
        where both would (:func:`~coarseframe.jacobian.moves_inside`), the slopes adding."""
        h = 1.0 / float(np.max(np.abs(v) / self.unit_x))
        moves = moves_inside(self.x, v, h, self.lo, self.hi)
        return functools.reduce(np.add, (self._slopes(direction, step)
                                         for direction, step in moves))

    def _slopes(self, v: NDArray[np.float64], h: float) -> NDArray[np.float64]:
        """(Phi_T(x + h v) - Phi_T(x)) / h per realization, on the base run's seed."""
        samples = self.phi(self.x + h * v, self.p, seed=self.base.seed,
                           realizations=self.base.realizations).samples
        self.steps += 1
        return (samples - self.base.samples) / h

    def needed(self, mu: NDArray[np.complex128]) -> tuple[int, int]:
        """(slow modes, basis size needed) for Ritz values ``mu`` (largest |mu| first): the
        slow ones and ``margin`` more, every one down to ``contraction`` and one beyond (to
        see the edge), never cutting a complex pair."""
        options = self.options
        slow = int(np.sum(np.abs(mu) >= options.fast))
        held = int(np.sum(np.abs(mu) >= options.contraction))
        need = max(slow + options.margin, held + 1)
        if need < len(mu) and mu[need - 1].imag != 0 and abs(mu[need] - mu[need - 1].conj()) \
                < 1e-9 * (1 + abs(mu[need])):
            need += 1
        return slow, need

    def start(self, previous: Any) -> Matrix:
        """The first block: the previous basis (warm; with ``trim``, only its leading Schur
        directions, as many as it needed) or, cold, a fixed random block of 2 margin + 2
        columns."""
        m = self.phi.dim
        if isinstance(previous, SlowLinearization) and previous.basis.shape[0] == m:
            V = np.array(previous.basis)
            if self.options.trim:
                mu = _ordered(previous.reduced)
                V = V @ _leading(previous.reduced, mu, min(self.needed(mu)[1], V.shape[1]))
            return V
        k = min(2 * self.options.margin + 2, self.options.max_dim, m)
        return np.random.default_rng(START_SEED).standard_normal((m, k))

    def run(self, previous: Any) -> SlowLinearization:
        options, m = self.options, self.phi.dim
        slopes_p, used_p, spent = _slopes(self.phi, self.base, m, self.unit_p, 1, True)
        self.steps += spent
        cold = not (isinstance(previous, SlowLinearization) and previous.basis.shape[0] == m)
        B = slopes_p.mean(axis=0)
        V = _orthonormal(np.column_stack([self.start(previous), B]))
        converged = False
        samples = np.empty((self.base.samples.shape[0], m, 0))
        for iteration in range(1, options.iterations + 1):
            samples = np.concatenate([samples, np.stack(
                [self.product(V[:, j]) for j in range(samples.shape[2], V.shape[1])], axis=2)],
                axis=2)
            Y = samples.mean(axis=0)
            H = V.T @ Y
            mu = _ordered(H)
            slow, need = self.needed(mu)
            missed = self._unconverged(V, Y, H)
            # a random block's Ritz values are not yet estimates: it needs one pass first
            converged = not (cold and iteration == 1) and not missed
            if need > V.shape[1] and V.shape[1] < min(options.max_dim, m):
                converged = False  # the basis holds no fast mode yet: it must grow
            if converged or iteration == options.iterations:
                break
            if options.expand and not cold and need <= V.shape[1]:
                grown = self._expanded(V, missed)
                if grown is not None:
                    V = grown
                    continue
            samples = samples[:, :, :0]
            block = np.column_stack([Y @ _leading(H, mu, min(need, V.shape[1])), B])
            keep = min(max(need + 1, block.shape[1]), options.max_dim, m)
            if keep > block.shape[1]:
                extra = np.random.default_rng(START_SEED + iteration).standard_normal(
                    (m, keep - block.shape[1]))
                block = np.hstack([block, extra])
            V = _orthonormal(block)
        return self._record(V, samples, slopes_p, slow, converged, iteration)

    def _unconverged(self, V: Matrix, Y: Matrix, H: Matrix) -> list[NDArray[np.complex128]]:
        """The residuals Y s - mu V s (|V s| = 1) of the slow Ritz pairs beyond tolerance
        (relative to |mu|); none when the basis has converged."""
        fast, tolerance = self.options.fast, self.options.tolerance
        mu, vectors = np.linalg.eig(H)
        missed = []
        for value, s in zip(mu, vectors.T, strict=True):
            image = V @ s
            residual = (Y @ s - value * image) / np.linalg.norm(image)
            if abs(value) >= fast and np.linalg.norm(residual) > tolerance * abs(value):
                missed.append(residual)
        return missed

    def _expanded(self, V: Matrix, missed: list[NDArray[np.complex128]]) -> Matrix | None:
        """V grown by the unconverged slow pairs' residuals ``missed`` (real and imaginary
        parts), orthogonalized against it: span{V, A V s} for each such Ritz vector V s, one
        product per new column (``expand``); None where they add nothing or the basis would
        outgrow ``max_dim``."""
        parts = [part for r in missed
                 for part in ((r.real, r.imag) if np.any(r.imag) else (r.real,))]
        if not parts:
            return None
        Z = np.column_stack(parts)
        for _ in range(2):  # twice is enough (Kahan-Parlett)
            Z = Z - V @ (V.T @ Z)
        q, r = np.linalg.qr(Z)
        keep = np.abs(np.diag(r)) > 1e-10 * max(1.0, float(np.max(np.abs(np.diag(r)))))
        if not np.any(keep) or V.shape[1] + int(np.sum(keep)) > min(self.options.max_dim,
                                                                   self.phi.dim):
            return None
        return np.column_stack([V, q[:, keep]])

    def _record(self, V: Matrix, samples: NDArray[np.float64], slopes_p: NDArray[np.float64],
                slow: int, converged: bool, iterations: int) -> SlowLinearization:
        options = self.options
        R, k = samples.shape[0], V.shape[1]
        Y = samples.mean(axis=0)
        H = V.T @ Y
        reduced = np.einsum("mi,rmj->rij", V, samples).reshape(R, k * k)
        if R > 1:
            deviations = reduced - reduced.mean(axis=0)
            cov = deviations.T @ deviations / ((R - 1) * R)
            image_stderr = samples.std(axis=0, ddof=1) / math.sqrt(R)
            B_stderr = slopes_p.std(axis=0, ddof=1) / math.sqrt(R)
        else:
            cov = np.zeros((k * k, k * k))
            image_stderr = np.zeros_like(Y)
            B_stderr = np.zeros(self.phi.dim)
        mu, mu_stderr = _eigen_errors(H, cov)
        gap = float(np.abs(mu[slow])) if slow < k else math.nan
        if not converged:
            log.warning("slow subspace at %s = %.6g: the slow Ritz pairs did not converge in %d "
                        "iterations (basis of %d)", self.phi.model.parameter, self.p,
                        iterations, k)
        edge = float(np.min(np.abs(mu[:slow]))) if slow else options.fast
        if math.isfinite(gap) and gap > options.separation * edge:
            log.warning("slow subspace at %s = %.6g: no clear gap between slow and fast "
                        "multipliers (largest fast |mu| = %.3g against %.3g): the separation "
                        "of time scales the reduced model relies on fails here",
                        self.phi.model.parameter, self.p, gap, edge)
        return SlowLinearization(
            x=self.x, p=self.p, horizon=self.base.horizon, base_mean=self.base.mean,
            base_stderr=self.base.stderr, basis=V, image=Y, image_stderr=image_stderr,
            reduced=H, reduced_covariance=cov, B=slopes_p.mean(axis=0), B_stderr=B_stderr,
            eigenvalues=as_pairs(mu), eigenvalues_stderr=mu_stderr, slow=slow, gap=gap,
            converged=converged, iterations=iterations, realizations=R,
            coarse_steps=self.steps, method="slow-subspace", seed=self.base.seed)
