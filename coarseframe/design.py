"""Feedback design on the arclength-augmented discrete-time model.

The continuator linearizes the coarse timestepper at the predictor and appends the arclength
condition as an integrator state ``q``; with ``z = [dx; q]`` and ``u = dp``::

    z(k+1) = [[A, 0], [a, 1]] z(k) + [[B], [beta]] u(k),   u = -K z

Designers (:class:`PolePlacement`, :class:`DiscreteLQR`) take the augmented matrices and return
a :class:`Design`. Before any gain is computed, the PBH test (:func:`controllability`) refuses a
model whose modes the parameter cannot move, with a message that says which mode and why,
because a gain computed for such a model is garbage rather than merely poor.
"""

from __future__ import annotations

import logging
import math
import numbers
from collections.abc import Sequence
from typing import Any

import attrs
import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray

from coarseframe.errors import ControllabilityError, InputError, check_range
from coarseframe.observe import Broadcast
from coarseframe.params import bounded, switch
from coarseframe.protocols import Designer
from coarseframe.fields import as_pairs, from_pairs
from coarseframe.results import Controllability, Design, UncontrollableMode, format_complex

log = logging.getLogger(__name__)

DEFAULT_RTOL = 1e-6
"""Default PBH tolerance on the normalized margin, see :func:`controllability`."""

POLE_RTOL = 1e-6
"""Accepted relative mismatch between the achieved and the target characteristic polynomial.

It catches a solver that misses, not rounding: the closed-loop polynomial is computed to about
eps * cond * |A - B K|, far below 1e-6 for a few modes whose gains mean something, and a pole
off by 1e-6 changes the loop's convergence rate by as little. A many-variable spectrum with
several poles sent near 0 can miss it nonetheless (:meth:`PolePlacement.design`'s
``slow_fallback``)."""


def _finite_matrix(name: str, value: ArrayLike, ndim: int) -> NDArray[np.float64]:
    """``value`` as a finite float array of ``ndim`` dimensions, or an InputError."""
    try:
        array = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a real array, got {value!r}") from None
    if ndim == 1 and (array.ndim == 0 or (array.ndim == 2 and 1 in array.shape)):
        array = array.reshape(-1)  # a scalar, a row or a column
    if array.ndim != ndim:
        raise InputError(f"{name} must be {'a vector' if ndim == 1 else 'a matrix'}, "
                         f"got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise InputError(f"{name} must be finite, got {array.tolist()}")
    return array


def augment(A: ArrayLike, B: ArrayLike, a: ArrayLike,
            beta: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The augmented pair ``([[A, 0], [a, 1]], [[B], [beta]])`` of shapes (m+1, m+1), (m+1, 1).

    :param A: coarse Jacobian dPhi_T/dx, (m, m); a scalar model passes a 1x1 matrix.
    :param B: control matrix dPhi_T/dp, (m,) or (m, 1).
    :param a: secant row (x1 - x0)^T / dS, (m,) or (1, m).
    :param beta: secant slope (p1 - p0) / dS.
    """
    A, B = _single_input_pair(A, B)
    m = A.shape[0]
    a = _finite_matrix("a", a, 1)
    if a.shape != (m,):
        raise InputError(f"a must have m = {m} entries to match A, got {a.size}")
    if not (isinstance(beta, numbers.Real) and math.isfinite(beta)):
        raise InputError(f"beta must be a finite real number, got {beta!r}")
    A_aug = np.zeros((m + 1, m + 1))
    A_aug[:m, :m] = A
    A_aug[m, :m] = a
    A_aug[m, m] = 1.0
    B_aug = np.vstack([B, [[float(beta)]]])
    return A_aug, B_aug


def _slowest_first(values: ArrayLike) -> NDArray[np.complex128]:
    """Eigenvalues ordered by decreasing modulus (ties: real part, then imaginary part)."""
    values = np.asarray(values, dtype=np.complex128).reshape(-1)
    return values[np.lexsort((-values.imag, -values.real, -np.abs(values)))]


def _unpaired(values: Sequence[complex], tol: float = 1e-12) -> complex | None:
    """A non-real value in ``values`` whose complex conjugate is missing, else None."""
    lower = [complex(v) for v in values if complex(v).imag < 0]
    for value in (complex(v) for v in values if complex(v).imag > 0):
        match = next((w for w in lower if abs(w - value.conjugate()) <= tol * (1 + abs(w))), None)
        if match is None:
            return value
        lower.remove(match)
    return lower[0] if lower else None


def controllability(A: ArrayLike, B: ArrayLike, *, rtol: float = DEFAULT_RTOL) -> Controllability:
    """PBH test of the pair ``(A, B)`` with margins relative to the matrices' scale.

    The PBH matrix is normalized as ``[(mu I - A)/|A|_2, B/|B|_2]``: controllability does not
    depend on the units of the input, so neither does the margin, and dividing by ``|A|`` makes
    it relative to the size of the dynamics (an augmented A has an eigenvalue 1, so
    ``|A| >= 1``). A mode counts as uncontrollable when its margin is below ``rtol``. The default
    1e-6 sits above the rounding error of the test itself (at a fold, mu -> 1 meets the
    integrator's eigenvalue 1 in a Jordan block whose eigenvalues are computed only to about
    sqrt(eps) = 1.5e-8, which shifts the margin as much) and below any authority a controller
    could use: the gain needed grows like 1/margin, and a gain 1e6 times the model's scale
    computed from estimated A and B would steer the noise, not the system.

    :param A: square (n, n) matrix, usually the augmented ``[[A, 0], [a, 1]]``.
    :param B: (n,) or (n, 1) single input, usually ``[[B], [beta]]``.
    :param rtol: tolerance in (0, 1) on the normalized margin.
    """
    A, B = _single_input_pair(A, B)
    _check_rtol(rtol)
    n = A.shape[0]
    scale_A = np.linalg.norm(A, 2) or 1.0
    norm_B = np.linalg.norm(B)
    B_hat = B / norm_B if norm_B > 0 else B
    eigenvalues = _slowest_first(scipy.linalg.eigvals(A))
    margins, modes = [], []
    for mu in eigenvalues:
        pbh = np.hstack([(mu * np.eye(n) - A) / scale_A, B_hat])
        left, sigma, _ = np.linalg.svd(pbh)
        margin = float(sigma[-1])
        margins.append(margin)
        if margin < rtol:
            w = left[:, -1]
            cause = "parameter" if abs(w[-1]) <= math.sqrt(rtol) else "arclength"
            modes.append(UncontrollableMode(as_pairs(mu)[0], as_pairs(w), margin, cause))
    return Controllability(controllable=not modes, eigenvalues=as_pairs(eigenvalues),
                           margins=np.array(margins), rtol=rtol, uncontrollable=tuple(modes))


def _check_rtol(rtol: float) -> None:
    if not (isinstance(rtol, numbers.Real) and math.isfinite(rtol)):
        raise InputError(f"rtol must be a finite real number, got {rtol!r}")
    check_range("rtol", rtol, 0.0, 1.0, lo_open=True, hi_open=True)


def _single_input_pair(A: ArrayLike,
                       B: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``A`` as a square (n, n) and ``B`` as an (n, 1) float array, or an InputError."""
    A = _finite_matrix("A", A, 2)
    n = A.shape[0]
    if A.shape != (n, n) or n < 1:
        raise InputError(f"A must be a square (n, n) matrix, got shape {A.shape}")
    B = _finite_matrix("B", B, 1)
    if B.shape != (n,):
        raise InputError(f"B must be a single input column with n = {n} entries, "
                         f"got shape {B.shape}")
    return A, B.reshape(n, 1)


def _make_design(A: NDArray[np.float64], B: NDArray[np.float64], K: NDArray[np.float64],
                 requested: ArrayLike, method: str, report: Controllability) -> Design:
    closed = _slowest_first(scipy.linalg.eigvals(A - B @ K))
    design = Design(K=K, A=A, B=B, requested_poles=as_pairs(requested),
                    closed_loop_poles=as_pairs(closed), open_loop_poles=report.eigenvalues,
                    method=method, controllability=report)
    log.debug("%s design: K = %s, closed-loop poles %s", method, K.tolist(),
              ", ".join(map(format_complex, closed)))
    return design


def _to_poles(value: Any) -> tuple[complex | float, ...]:
    """Poles from a sequence or a ``"0.93, 0.91"`` string; real ones stored as floats."""
    items = value.replace(",", " ").split() if isinstance(value, str) else value
    if isinstance(items, numbers.Number):
        items = (items,)
    try:
        poles = tuple(complex(item) for item in items)
    except (TypeError, ValueError):
        raise InputError(f"poles must be a sequence of numbers, got {value!r}") from None
    return tuple(p.real if p.imag == 0 else p for p in poles)


def _check_poles(instance: Any, attribute: attrs.Attribute, poles: tuple[complex, ...]) -> None:
    if not poles:
        raise InputError("poles must name at least one pole, got none")
    for pole in poles:
        if not (math.isfinite(abs(pole)) and abs(pole) < 1):
            raise InputError(f"poles = {pole!r} is outside the accepted range |lambda| < 1 "
                             f"(the open unit disc, where the discrete-time loop is stable)")
    unpaired = _unpaired(poles)
    if unpaired is not None:
        raise InputError(f"poles: complex poles must come in conjugate pairs, "
                         f"{format_complex(unpaired)} has no partner {format_complex(unpaired.conjugate())}")


def _rtol_field() -> Any:
    return bounded(DEFAULT_RTOL, 0.0, 1.0, lo_open=True, hi_open=True,
                   doc="PBH tolerance on the normalized margin (see controllability)")


@attrs.frozen
class PolePlacement:
    """Pole placement on the augmented model (the paper's design): slow poles where you say.

    With ``n = m + 1`` poles every closed-loop eigenvalue is placed. With fewer, they go to the
    slowest open-loop modes (largest ``|mu|``) and the remaining fast modes stay where they are,
    as the separation of slow and fast time scales allows.
    """

    poles: tuple[complex | float, ...] = attrs.field(default=(0.93, 0.91), converter=_to_poles,
                                                    validator=_check_poles)
    rtol: float = _rtol_field()
    slow_fallback: bool = switch(True, doc=(
        "with fewer poles than modes, a whole-spectrum placement that misses its target "
        "polynomial (clustered fast modes of a many-variable model make that polynomial "
        "ill-conditioned) is redone on the slow modes alone, which leaves the fast ones "
        "exactly in place (false: the miss is a design failure)"))

    def target(self, open_loop: ArrayLike) -> NDArray[np.complex128]:
        """The full closed-loop spectrum asked for: the poles, then the kept fast modes."""
        open_loop = _slowest_first(open_loop)
        n, k = open_loop.size, len(self.poles)
        if k > n:
            raise InputError(f"poles: {k} given, but the augmented model has only n = m + 1 = {n} "
                             f"modes; give at most {n}")
        kept = open_loop[k:]
        unstable = int(np.sum(np.abs(open_loop) >= 1))
        if k < unstable:
            raise InputError(f"poles: {k} given, but {unstable} open-loop modes have |mu| >= 1 "
                             f"(the integrator's 1 among them) and would stay so; give at least "
                             f"{unstable}")
        split = _unpaired(kept)
        if split is not None:
            raise InputError(f"poles: {k} given, which splits the complex open-loop pair "
                             f"{format_complex(split)} and its conjugate; give {k - 1} or {k + 1}")
        kept = np.where(kept.imag == 0, kept.real, kept)
        return np.concatenate([np.asarray(self.poles, dtype=np.complex128), kept])

    def design(self, A: ArrayLike, B: ArrayLike) -> Design:
        """Gains placing the poles of the augmented pair ``(A, B)``.

        Where modes that keep their place are uncontrollable (fast modes of a many-variable
        model the parameter does not reach), the poles are placed on the slow modes alone
        (:func:`_place_slow`): those modes then need no authority, and keep their place. So
        they are, with ``slow_fallback``, where the whole-spectrum placement misses: with
        five slow modes sent near 0 and eleven fast ones kept (the 16-compartment NO chain
        near its upper fold) the degree-17 polynomial that ``place`` achieves is off by
        1.5e-6 to 8.7e-6 of its leading coefficient with gains that agree with the slow-mode
        ones to 4-6 digits, YT refuses a requested pole that a kept mode repeats, and
        ``acker``'s controllability matrix is numerically singular; the placement on the
        slow modes alone hits the whole polynomial to 1e-7 and leaves the fast modes where
        they are by construction."""
        A, B = _single_input_pair(A, B)
        report = controllability(A, B, rtol=self.rtol)
        target = self.target(from_pairs(report.eigenvalues))
        k = len(self.poles)
        placed = from_pairs(report.eigenvalues)[:k]
        blocking = [mode for mode in report.uncontrollable
                    if np.min(np.abs(placed - mode.value)) <= self.rtol * (1 + abs(mode.value))]
        if not (report.controllable or blocking):
            K = _place_slow(A, B, target[:k], report)
            return _make_design(A, B, K, target, "place-slow", report)
        report.check()
        try:
            K, method = _place(A, B, target, report)
        except ControllabilityError:
            if not self.slow_fallback or k == A.shape[0]:
                raise
            K, method = _place_slow(A, B, target[:k], report), "place-slow"
        return _make_design(A, B, K, target, method, report)


def _place_slow(A: NDArray[np.float64], B: NDArray[np.float64],
                poles: NDArray[np.complex128], report: Controllability) -> NDArray[np.float64]:
    """Gains that act on the ``len(poles)`` slowest modes only.

    With W (k x n) spanning their left invariant subspace (W A = S W, from an ordered real
    Schur form of A^T), the input u = -K_s W x moves them as the k-dimensional pair (S, W B)
    and leaves every other eigenvalue of A in place (its right eigenvectors v have W v = 0),
    controllable or not.
    """
    k = len(poles)
    slow = from_pairs(report.eigenvalues)[:k]
    cutoff = float(np.min(np.abs(slow))) * (1 - 1e-9)
    T, Z, found = scipy.linalg.schur(A.T, output="real",
                                     sort=lambda re, im: math.hypot(re, im) >= cutoff)
    if found != k:
        raise ControllabilityError(f"the {k} slowest modes cannot be told apart from the others "
                                   f"(|mu| = {cutoff:.6g} is shared); give another number of "
                                   "poles")
    W, S = Z[:, :k].T, T[:k, :k].T
    reduced = controllability(S, W @ B, rtol=report.rtol)
    reduced.check()
    K_slow, _ = _place(S, W @ B, np.asarray(poles, dtype=np.complex128), reduced)
    return K_slow @ W




def _polynomial_mismatch(closed_loop: NDArray[np.float64], target: ArrayLike) -> float:
    """Relative distance of the characteristic polynomials.

    Polynomials, not eigenvalues: a repeated target pole becomes a Jordan block whose computed
    eigenvalues split by about sqrt(eps), while its polynomial coefficients stay exact to eps.
    """
    want = np.poly(np.asarray(target))
    got = np.poly(closed_loop)
    return float(np.max(np.abs(got - want)) / np.max(np.abs(want)))


def _place(A: NDArray[np.float64], B: NDArray[np.float64], target: NDArray[np.complex128],
           report: Controllability) -> tuple[NDArray[np.float64], str]:
    """``control.place`` (robust, distinct poles) and, failing that, ``control.acker``.

    scipy's YT method behind ``place`` refuses a pole repeated more than rank(B) = 1 times;
    Ackermann's formula takes any poles of a single-input pair. ``acker`` returns (n,) or
    (1, n) depending on the version, hence ``atleast_2d``.
    """
    import control  # deferred: importing python-control costs ~1 s, paid only when designing

    misses = []
    for method, solver in (("place", control.place), ("acker", control.acker)):
        try:
            K = np.atleast_2d(np.real(solver(A, B, target))).astype(np.float64)
        except ValueError as exc:
            misses.append(f"{method}: {exc}")
            continue
        mismatch = _polynomial_mismatch(A - B @ K, target)
        if mismatch <= POLE_RTOL:
            return K, method
        misses.append(f"{method}: closed-loop polynomial off by {mismatch:.2g}")
    raise ControllabilityError(
        f"pole placement missed the requested poles ({'; '.join(misses)}): the model is nearly "
        f"uncontrollable (PBH margin {report.margin:.2g}); change the step dS, the poles or the "
        f"parameter")


def _to_weight_matrix(value: Any) -> tuple[tuple[float, ...], ...] | None:
    """A state weight as nested tuples (hashable, comparable, JSON-safe), or None."""
    if value is None:
        return None
    matrix = _finite_matrix("Q", value, 2)
    return tuple(tuple(float(x) for x in row) for row in matrix)


@attrs.frozen
class DiscreteLQR:
    """Infinite-horizon discrete LQR on the augmented model, an alternative to pole placement.

    Minimizes ``sum z^T Q z + r u^2`` with ``Q = q_weight * (Q or I)`` and ``r = r_weight``
    (one input, so R is that scalar). It needs only stabilizability: uncontrollable modes that
    are already stable are accepted and stay where they are.
    """

    q_weight: float = bounded(1.0, 0.0, math.inf, lo_open=True, doc="scale of the state weight")
    r_weight: float = bounded(1.0, 0.0, math.inf, lo_open=True, doc="weight of the input dp^2")
    Q: tuple[tuple[float, ...], ...] | None = attrs.field(default=None,
                                                         converter=_to_weight_matrix)
    rtol: float = _rtol_field()

    def state_weight(self, n: int) -> NDArray[np.float64]:
        """The (n, n) state weight, checked symmetric positive semi-definite."""
        if self.Q is None:
            return self.q_weight * np.eye(n)
        Q = np.array(self.Q)
        if Q.shape != (n, n):
            raise InputError(f"Q must be an (n, n) = ({n}, {n}) matrix for this model, "
                             f"got shape {Q.shape}")
        if not np.allclose(Q, Q.T) or np.min(np.linalg.eigvalsh(Q)) < -1e-12 * np.abs(Q).max():
            raise InputError("Q must be symmetric positive semi-definite")
        return self.q_weight * Q

    def design(self, A: ArrayLike, B: ArrayLike) -> Design:
        """LQR gains for the augmented pair ``(A, B)``."""
        import control  # deferred, as in _place

        A, B = _single_input_pair(A, B)
        report = controllability(A, B, rtol=self.rtol)
        report.check(stabilizable=True)
        Q = self.state_weight(A.shape[0])
        try:
            K, _, _ = control.dlqr(A, B, Q, [[self.r_weight]])
        except ValueError as exc:  # numpy's LinAlgError is a ValueError
            raise InputError(f"Q: the Riccati equation has no stabilizing solution with this "
                             f"state weight ({exc}); every unstable mode must show in Q") from None
        design = _make_design(A, B, np.atleast_2d(K), np.empty(0), "dlqr", report)
        if design.spectral_radius >= 1:
            raise ControllabilityError(f"dlqr returned an unstable closed loop (spectral radius "
                                       f"{design.spectral_radius:.6g}); the model is nearly "
                                       f"uncontrollable (PBH margin {report.margin:.2g})")
        return design


def design_feedback(designer: Designer, A: ArrayLike, B: ArrayLike, a: ArrayLike, beta: float,
                    *, observers: Broadcast | None = None) -> Design:
    """Augment ``(A, B)`` with the secant ``(a, beta)``, design, and announce the design.

    The built-in designers run the PBH test on the augmented pair themselves (each with the
    acceptance rule it needs), so it is not repeated here.
    """
    A_aug, B_aug = augment(A, B, a, beta)
    design = designer.design(A_aug, B_aug)
    if observers is not None:
        observers.notify("design", design)
    return design


def noise_amplification(design: Design, noise: ArrayLike) -> NDArray[np.float64]:
    """How much the closed loop amplifies the coarse step's noise in the steady-state residual.

    The settling rule (:mod:`coarseframe.settle`) expects each residual ``y_k - x_k`` of a
    settled loop within a few ``hypot(s_k, s_{k-1})``: the noise of the step and of the lifted
    state. In the loop on the design's model (dense: its state is the scaled state), with
    ``eps_k`` the step's noise (standard errors ``noise``, independent components)::

        z(k+1) = (A - B K) z(k) + [eps_k; 0],   r(k+1) = ([A - I, 0] - B K) z(k+1) + eps(k+1)

    (``x(k+1)`` is the last step's noisy mean, ``p(k+1)`` the gains' answer to it), so the
    residual's stationary covariance is ``C P C^T + S`` with ``P`` the closed loop's
    stationary covariance (a discrete Lyapunov equation) and ``S = diag(noise^2)``. Returned:
    each component's residual standard deviation over ``sqrt(2) noise`` (the rule's own
    allowance); about 1 for a loop that only relays the noise, large where the gains turn
    it into parameter moves that the model's ``B`` carries into every residual. Infinite for
    an unstable closed loop, NaN components where the noise is zero.
    """
    A, B, K = design.A, design.B, design.K
    n = A.shape[0]
    noise = np.asarray(noise, dtype=np.float64).reshape(-1)
    m = noise.size
    if m != n - 1:
        raise InputError(f"noise must have m = {n - 1} entries to match the design, got {m}")
    closed = A - B @ K
    if np.max(np.abs(scipy.linalg.eigvals(closed))) >= 1:
        return np.full(m, math.inf)
    S = np.diag(noise ** 2)
    G = np.zeros((n, m))
    G[:m] = np.eye(m)
    P = scipy.linalg.solve_discrete_lyapunov(closed, G @ S @ G.T)
    C = np.hstack([A[:m, :m] - np.eye(m), np.zeros((m, 1))]) - B[:m] @ K
    variance = np.diag(C @ P @ C.T) + noise ** 2
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.sqrt(variance / 2.0) / np.where(noise > 0, noise, np.nan)

