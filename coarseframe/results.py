"""The record vocabulary: every value that crosses a stage or a log topic, in one module.

Small frozen attrs classes compared by value (arrays with NaNs equal, so a record read back from
a log equals the live one). The same name means the same thing in every record: ``x`` and
``x_stderr`` a coarse state and its standard error, ``p`` and ``p_stderr`` the parameter,
``covariance`` a joint covariance, ``coarse_steps`` the coarse-timestepper calls spent, ``A``
an (m, m) Jacobian and ``B`` an (m,) control vector, each with its ``_stderr``; complex
numbers are (n, 2) arrays of ``[real, imag]`` rows. :mod:`coarseframe.serialize` writes and
reads them (logs and ``--json`` alike).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import attrs
import numpy as np
from numpy.typing import ArrayLike, NDArray

from coarseframe.errors import ControllabilityError
from coarseframe.fields import (
    array_field,
    float_field,
    from_pairs,
    matrix_field,
    pairs_field,
    vector_field,
)


def is_stable(multipliers: ArrayLike) -> bool:
    """A coarse fixed point is stable when every multiplier mu of Phi_T has |mu| < 1 (the one
    stability rule; eigenvalues as complex numbers or ``[real, imag]`` rows)."""
    mu = from_pairs(multipliers) if np.ndim(multipliers) == 2 else np.asarray(multipliers)
    return bool(np.all(np.abs(mu) < 1))


def format_complex(value: complex) -> str:
    value = complex(value)
    return f"{value.real:.6g}" if value.imag == 0 else f"{value.real:.6g}{value.imag:+.6g}j"


@attrs.frozen
class Seed:
    """Where a coarse step's random numbers come from.

    Realization ``i`` draws from ``SeedSequence(entropy, spawn_key=spawn_key + (i,))``, so the
    numbers depend only on this record, never on the executor or on how work was split.
    """

    entropy: int
    spawn_key: tuple[int, ...] = attrs.field(converter=tuple)

    def realization(self, index: int) -> np.random.SeedSequence:
        return np.random.SeedSequence(self.entropy, spawn_key=(*self.spawn_key, index))


@attrs.frozen
class CoarseStep:
    """One evaluation of the coarse timestepper Phi_T(x, p) over an ensemble.

    Attributes:
        x, p, horizon: the input coarse state, parameter value and horizon T.
        mean: ensemble mean of the restricted states (the estimate of Phi_T(x, p)).
        stderr: standard error of ``mean`` (zeros for a deterministic model; NaN when a
            stochastic model ran a single realization).
        samples: per-realization restricted states, shape (realizations, m).
        seed: the random-number record that reproduces this step.
        events: microscopic events the realizations simulated, summed (a model's optional
            ``evolve_counted``); 0 where the model does not count them.
    """

    x: NDArray[np.float64] = array_field()
    p: float = float_field()
    horizon: float = float_field()
    mean: NDArray[np.float64] = array_field()
    stderr: NDArray[np.float64] = array_field()
    samples: NDArray[np.float64] = array_field()
    seed: Seed
    events: int = attrs.field(converter=int, default=0)

    @property
    def realizations(self) -> int:
        return int(self.samples.shape[0])

    @property
    def mean_covariance(self) -> NDArray[np.float64]:
        """Covariance of the ensemble mean (zeros with fewer than two realizations)."""
        if self.realizations < 2:
            return np.zeros((self.mean.size, self.mean.size))
        return np.atleast_2d(np.cov(self.samples, rowvar=False)) / self.realizations


@attrs.frozen
class FailedStep:
    """A coarse step whose simulation failed: the ``failed_step`` topic. A trace may go on
    after it (a smaller step is tried), so a replay must fail at the same call to redo it.

    Attributes:
        call: which call of the coarse timestepper it was (1 for the first).
        x, p, horizon, seed: what was asked for.
        message: what the simulator error said.
        left_bounds: whether it was a coarse state beyond the model's declared
            ``coarse_bounds`` (:class:`~coarseframe.errors.LeftBounds`; false in logs before
            format 14, which did not tell).
    """

    call: int = attrs.field(converter=int)
    x: NDArray[np.float64] = array_field()
    p: float = float_field()
    horizon: float = float_field()
    seed: Seed
    message: str
    left_bounds: bool = False


@attrs.frozen
class SteadyState:
    """A coarse fixed point x = Phi_T(x, p) and how it was found.

    Attributes:
        x, x_stderr, covariance: the estimate, its standard error and its (m, m) covariance
            (zeros for a deterministic model).
        p: the parameter value.
        success: whether the method's convergence test passed; ``message`` says why not.
        method: ``"simulation"`` or ``"newton"``.
        iterations: simulation steps or Newton iterations taken.
        coarse_steps: coarse-timestepper calls spent (each over all realizations), estimation included.
        residual, residual_stderr: x - Phi_T(x, p) at the last evaluated point (simulation,
            stochastic: averaged over the final window).
        spectral_radius: the largest |mu| measured on the way: the contraction of successive
            differences (deterministic simulation) or the spectral radius of the estimated
            coarse Jacobian (stochastic); NaN where the method did not measure it.
        error_bound: deterministic simulation: bound on |x - x*| from the contraction; NaN
            otherwise.
        trajectory: the iterates, first row the starting point.
    """

    x: NDArray[np.float64] = array_field()
    x_stderr: NDArray[np.float64] = array_field()
    covariance: NDArray[np.float64] = array_field()
    p: float = float_field()
    success: bool = attrs.field(converter=bool)
    message: str
    method: str
    iterations: int = attrs.field(converter=int)
    coarse_steps: int = attrs.field(converter=int)
    residual: NDArray[np.float64] = array_field()
    residual_stderr: NDArray[np.float64] = array_field()
    spectral_radius: float = float_field()
    error_bound: float = float_field()
    trajectory: NDArray[np.float64] = array_field()


@attrs.frozen
class Linearization:
    """A = dPhi_T/dx and B = dPhi_T/dp at (x, p), with their joint covariance.

    Attributes:
        x, p, horizon: where and over which T the derivatives were taken.
        base_mean, base_stderr: Phi_T(x, p) from the base run and its standard error.
        A, A_stderr: (m, m) coarse Jacobian and the standard error of each entry.
        B, B_stderr: (m,) control vector dPhi_T/dp and its standard errors (NaN when not
            estimated).
        covariance: covariance of the vector [vec(A), B], vec(A) = ``A.ravel()`` (row-major, entry
            (i, j) at i*m + j), from the spread of the per-realization slopes.
        h_x, h_p: largest perturbation applied to each state coordinate and to p.
        points: perturbations per side (1: central difference; K > 1: least squares over
            +-h k/K, k = 1..K).
        realizations, coarse_steps: ensemble size and coarse-timestepper calls spent.
        method: ``"finite-difference"`` (central), ``"forward-difference"`` or
            ``"regression"``.
        seed: the common random numbers shared by every run (replays the estimate).
    """

    x: NDArray[np.float64] = array_field()
    p: float = float_field()
    horizon: float = float_field()
    base_mean: NDArray[np.float64] = array_field()
    base_stderr: NDArray[np.float64] = array_field()
    A: NDArray[np.float64] = array_field()
    A_stderr: NDArray[np.float64] = array_field()
    B: NDArray[np.float64] = vector_field()
    B_stderr: NDArray[np.float64] = vector_field()
    covariance: NDArray[np.float64] = array_field()
    h_x: NDArray[np.float64] = array_field()
    h_p: float = float_field()
    points: int = attrs.field(converter=int)
    realizations: int = attrs.field(converter=int)
    coarse_steps: int = attrs.field(converter=int)
    method: str
    seed: Seed

    @property
    def A_cov(self) -> NDArray[np.float64]:
        """(m^2, m^2) covariance of vec(A) = ``A.ravel()``."""
        n = self.A.size
        return self.covariance[:n, :n]

    @property
    def B_cov(self) -> NDArray[np.float64]:
        """(m, m) covariance of B."""
        n = self.A.size
        return self.covariance[n:, n:]


@attrs.frozen
class SlowLinearization:
    """dPhi_T/dx on its dominant (slow) invariant subspace, and B = dPhi_T/dp, at (x, p),
    from Jacobian-vector products: what a many-variable model is linearized by, with no
    m x m matrix formed (:mod:`coarseframe.subspace`).

    With the orthonormal ``basis`` V (m, k) and its ``image`` Y = A V, A is modelled as
    A V V^T (exact on span V, zero on the fast complement): ``reduced`` = V^T Y is the (k, k)
    matrix whose eigenvalues are the dominant multipliers.

    Attributes:
        x, p, horizon, base_mean, base_stderr: as in :class:`Linearization`.
        basis: V, (m, k), orthonormal columns spanning the slow modes and ``margin`` more.
        image, image_stderr: Y = A V (m, k), from the last subspace iteration's products,
            and its standard errors.
        reduced, reduced_covariance: V^T A V (k, k) and the covariance of its ``ravel()``.
        B, B_stderr: (m,) control vector dPhi_T/dp and its standard errors.
        eigenvalues, eigenvalues_stderr: the k Ritz values (multipliers, largest |mu| first)
            as ``[real, imag]`` rows, and their first-order standard errors.
        slow: how many of them have |mu| >= the estimator's ``fast`` threshold.
        gap: the largest |mu| not among the slow ones (an estimate of the fast spectrum's
            edge; NaN when the basis holds only slow modes).
        converged: whether the slow Ritz pairs met the residual tolerance.
        iterations, realizations, coarse_steps: subspace iterations, ensemble size, coarse
            steps spent (the base run not included).
        method: ``"slow-subspace"``.
        seed: the common random numbers shared by every product.
    """

    x: NDArray[np.float64] = array_field()
    p: float = float_field()
    horizon: float = float_field()
    base_mean: NDArray[np.float64] = array_field()
    base_stderr: NDArray[np.float64] = array_field()
    basis: NDArray[np.float64] = array_field()
    image: NDArray[np.float64] = array_field()
    image_stderr: NDArray[np.float64] = array_field()
    reduced: NDArray[np.float64] = array_field()
    reduced_covariance: NDArray[np.float64] = array_field()
    B: NDArray[np.float64] = vector_field()
    B_stderr: NDArray[np.float64] = vector_field()
    eigenvalues: NDArray[np.float64] = pairs_field()
    eigenvalues_stderr: NDArray[np.float64] = array_field()
    slow: int = attrs.field(converter=int)
    gap: float = float_field()
    converged: bool = attrs.field(converter=bool)
    iterations: int = attrs.field(converter=int)
    realizations: int = attrs.field(converter=int)
    coarse_steps: int = attrs.field(converter=int)
    method: str
    seed: Seed

    @property
    def multipliers(self) -> NDArray[np.complex128]:
        return from_pairs(self.eigenvalues)


@attrs.frozen
class Spectrum:
    """Eigenvalues mu of A with first-order error bars, and the stability verdict.

    Attributes:
        eigenvalues: discrete-time multipliers mu as ``[real, imag]`` rows, largest |mu| first.
        eigenvalues_stderr: standard errors of the real and imaginary parts.
        moduli_stderr: standard error of each |mu|.
        rates, rates_stderr: continuous-time equivalents log(mu)/T, same layout.
        spectral_radius, spectral_radius_stderr: max |mu| and its standard error.
        stable: ``spectral_radius < 1``.
        confidence: probability that the verdict is right if the error of the spectral radius
            is normal with that standard error (1 for a deterministic model).
        linearization: the A (and B) the spectrum was computed from.
    """

    eigenvalues: NDArray[np.float64] = array_field()
    eigenvalues_stderr: NDArray[np.float64] = array_field()
    moduli_stderr: NDArray[np.float64] = array_field()
    rates: NDArray[np.float64] = array_field()
    rates_stderr: NDArray[np.float64] = array_field()
    spectral_radius: float = float_field()
    spectral_radius_stderr: float = float_field()
    stable: bool = attrs.field(converter=bool)
    confidence: float = float_field()
    linearization: Linearization

    @property
    def multipliers(self) -> NDArray[np.complex128]:
        """The eigenvalues mu as complex numbers."""
        return from_pairs(self.eigenvalues)

    @property
    def continuous_rates(self) -> NDArray[np.complex128]:
        """log(mu)/T as complex numbers."""
        return from_pairs(self.rates)


@attrs.frozen
class UncontrollableMode:
    """A mode the input cannot move: ``w^H A = lambda w^H`` and ``w^H B ~ 0``.

    Attributes:
        eigenvalue: ``[real, imag]`` of the mode's eigenvalue.
        left_vector: ``w`` (unit norm) as ``[real, imag]`` rows, the left singular vector of the
            PBH matrix belonging to its smallest singular value.
        margin: that smallest singular value of the normalized PBH matrix.
        cause: ``"parameter"`` when ``w`` has no component on the arclength state ``q`` (the
            control matrix alone fails to reach the mode), ``"arclength"`` otherwise (the
            secant row ``(a, beta)`` cancels what B would do).
    """

    eigenvalue: NDArray[np.float64] = array_field()
    left_vector: NDArray[np.float64] = array_field()
    margin: float = attrs.field(converter=float)
    cause: str

    @property
    def value(self) -> complex:
        return complex(*self.eigenvalue)

    @property
    def message(self) -> str:
        """One line: which mode, how uncontrollable, and what to change."""
        head = (f"the augmented model's mode mu = {format_complex(self.value)} is uncontrollable "
                f"(PBH margin {self.margin:.2g})")
        if self.cause == "parameter":
            return (f"{head}: the control matrix B = dPhi_T/dp is (nearly) zero along it, so the "
                    f"parameter has no authority there; choose or rescale another parameter, or "
                    f"change the step dS so the predictor moves off this point")
        return (f"{head}: the secant/arclength row (a, beta) does not see it (the secant is "
                f"orthogonal to the branch); change the step dS or the two previous points")


@attrs.frozen
class Controllability:
    """PBH test of an augmented pair: ``rank [mu I - A, B] = n`` at every eigenvalue ``mu``.

    Attributes:
        controllable: no eigenvalue's margin is below ``rtol``.
        eigenvalues: eigenvalues of ``A`` as ``[real, imag]`` rows, slowest first.
        margins: per eigenvalue, the smallest singular value of the normalized PBH matrix
            ``[(mu I - A)/|A|, B/|B|]`` (0 = exactly uncontrollable, at most about 1).
        rtol: the tolerance the margins were judged by.
        uncontrollable: the modes whose margin is below ``rtol``.
    """

    controllable: bool
    eigenvalues: NDArray[np.float64] = array_field()
    margins: NDArray[np.float64] = array_field()
    rtol: float = attrs.field(converter=float)
    uncontrollable: tuple[UncontrollableMode, ...] = attrs.field(converter=tuple)

    @property
    def margin(self) -> float:
        """The smallest margin: the distance of the model from losing controllability."""
        return float(np.min(self.margins))

    @property
    def stabilizable(self) -> bool:
        """Every uncontrollable mode is already stable (``|mu| < 1``)."""
        return all(abs(mode.value) < 1 for mode in self.uncontrollable)

    def check(self, *, stabilizable: bool = False) -> None:
        """Raise :class:`ControllabilityError` for the first mode a designer cannot accept.

        :param stabilizable: accept uncontrollable modes that are already stable.
        """
        for mode in self.uncontrollable:
            if not (stabilizable and abs(mode.value) < 1):
                raise ControllabilityError(mode.message)


@attrs.frozen
class Design:
    """Gains ``K`` (``u = -K z``) for an augmented model, with what they achieve.

    Attributes:
        K: (1, n) gain row; ``k1 = K[0, :-1]`` act on dx, ``k2 = K[0, -1]`` on q.
        A, B: the augmented model the gains were designed for.
        requested_poles: the target spectrum as ``[real, imag]`` rows (given poles first, then
            any open-loop eigenvalues kept in place); empty for designs that place no poles.
        closed_loop_poles: eigenvalues of ``A - B K``, slowest first, ``[real, imag]`` rows.
        open_loop_poles: eigenvalues of ``A``, slowest first, ``[real, imag]`` rows.
        method: the algorithm that produced ``K`` (``"place"``, ``"acker"``, ``"dlqr"``).
        controllability: the PBH report of ``(A, B)``.
    """

    K: NDArray[np.float64] = array_field()
    A: NDArray[np.float64] = array_field()
    B: NDArray[np.float64] = array_field()
    requested_poles: NDArray[np.float64] = array_field()
    closed_loop_poles: NDArray[np.float64] = array_field()
    open_loop_poles: NDArray[np.float64] = array_field()
    method: str
    controllability: Controllability

    @property
    def k1(self) -> NDArray[np.float64]:
        """Gains on the state deviation dx (length m)."""
        return self.K[0, :-1]

    @property
    def k2(self) -> float:
        """Gain on the arclength integrator q."""
        return float(self.K[0, -1])

    @property
    def spectral_radius(self) -> float:
        """Largest closed-loop |mu|; below 1 the loop is locally stable."""
        return float(np.max(np.abs(from_pairs(self.closed_loop_poles))))


@attrs.frozen
class LoopIteration:
    """One closed-loop (or Newton) iteration, physical units: the ``closed_loop`` topic."""

    k: int
    x: NDArray[np.float64] = array_field()
    p: float = attrs.field(converter=float)
    q: float = attrs.field(converter=float)
    g: float = attrs.field(converter=float)
    mean: NDArray[np.float64] = array_field()
    stderr: NDArray[np.float64] = array_field()


@attrs.frozen
class BranchPoint:
    """A converged coarse steady state on the branch.

    Attributes:
        x, x_stderr: the coarse state and its standard error.
        p, p_stderr: the parameter value and its standard error.
        eigenvalues: (n, 2) array of (real, imag) parts of the eigenvalues mu of the coarse
            Jacobian of Phi_T there (discrete time; log(mu)/T is the continuous-time rate).
        stable: all |mu| < 1.
        coarse_steps: coarse timestep calls spent on this point (estimation included).
        step_size: the arclength step (scaled units) that led to it (0 for starting points).
        A, A_stderr, B, B_stderr: the coarse linearization the eigenvalues and the branch
            tangent come from (estimated at the point for deterministic models, at its
            predictor for stochastic ones); A empty when unknown or not formed (a
            slow-subspace linearization of a many-variable model).
        covariance: joint covariance of (x, p), physical units; empty when unknown or not
            formed (slow-subspace points carry x_stderr and p_stderr only).
        eigenvalues_stderr: standard errors of the eigenvalues' real and imaginary parts
            (slow-subspace points; empty otherwise).
        tangent: unit branch direction (dx, dp), physical units, where it is not derived
            from A and B (slow-subspace points); empty otherwise.
        realization_runs: realizations simulated for this point, summed over its coarse
            steps (the work an adaptive ensemble varies; 0 in logs written before it was
            counted).
        events: microscopic events simulated for this point, summed over its coarse steps
            (0 where the model does not count them, and in logs written before they were).
    """

    x: NDArray[np.float64] = array_field()
    x_stderr: NDArray[np.float64] = array_field()
    p: float = float_field()
    p_stderr: float = float_field()
    eigenvalues: NDArray[np.float64] = pairs_field()
    stable: bool = attrs.field(converter=bool)
    coarse_steps: int = attrs.field(converter=int)
    step_size: float = float_field(default=0.0)
    A: NDArray[np.float64] = matrix_field()
    A_stderr: NDArray[np.float64] = matrix_field()
    B: NDArray[np.float64] = vector_field(factory=lambda: np.empty(0))
    B_stderr: NDArray[np.float64] = vector_field(factory=lambda: np.empty(0))
    covariance: NDArray[np.float64] = matrix_field()
    eigenvalues_stderr: NDArray[np.float64] = pairs_field(factory=lambda: np.empty((0, 2)))
    tangent: NDArray[np.float64] = vector_field(factory=lambda: np.empty(0))
    realization_runs: int = attrs.field(converter=int, default=0)
    events: int = attrs.field(converter=int, default=0)

    @property
    def z_covariance(self) -> NDArray[np.float64]:
        """(m+1, m+1) covariance of (x, p): the errors of x and p are correlated (they lie
        along one direction of the augmented model), so use this, not x_stderr and p_stderr
        alone, to propagate them; diagonal from the stderrs where it was not recorded."""
        if self.covariance.size:
            return self.covariance
        return np.diag(np.append(self.x_stderr, self.p_stderr) ** 2)

    @property
    def multipliers(self) -> NDArray[np.complex128]:
        return from_pairs(self.eigenvalues)


@attrs.frozen
class SpecialPoint:
    """A special point a detector located on the branch, between points ``after`` and
    ``after + 1``, with the uncertainty the noise gives it.

    Attributes:
        kind: what it is (``"fold"``, ...): detectors name their kinds.
        x, x_stderr, p, p_stderr: its location and standard errors (for an exact model, how
            closely the detector located it: its refinement's last change, or half its final
            bracket where it was only bracketed, as a multiplier crossing is).
        after: index of the branch point before it (-1 when unknown).
        detector: registry name of the detector that found it.
        frequency, frequency_stderr: angular frequency (per unit time) of the oscillation a
            Hopf point gives birth to, and its standard error (NaN for other kinds).
    """

    kind: str
    x: NDArray[np.float64] = array_field()
    p: float = float_field()
    p_stderr: float = float_field()
    x_stderr: NDArray[np.float64] = array_field(factory=lambda: np.empty(0))
    after: int = attrs.field(converter=int, default=-1)
    detector: str = ""
    frequency: float = float_field(default=math.nan)
    frequency_stderr: float = float_field(default=math.nan)


STOP_REASONS: Mapping[str, str] = {
    "p_range": "the branch left the parameter range",
    "max_points": "the requested number of points was reached",
    "step_underflow": "the step fell below step_min without an accepted point",
    "simulator_error": "the simulator failed",
    "left_bounds": "the branch left the model's coarse_bounds (the simulator returned states "
                   "beyond them, or the steps head out of them)",
    "error": "the run failed (the message says why)",
    "interrupted": "the run was interrupted",
    "special_point": "a special point of a kind in stop_on was found",
    "budget": "the trace spent its realization_budget",
    "vanished": "the special points followed were found no more (past a cusp, or lost)",
    "closed": "the branch closed on itself (it came back to its first point)",
}
"""The closed set of reasons a trace stops for."""


def _stop_reason(instance: Any, attribute: attrs.Attribute, value: str) -> None:
    if value not in STOP_REASONS:
        raise ValueError(f"{attribute.name} = {value!r}; stop reasons are "
                         f"{', '.join(STOP_REASONS)}")


@attrs.frozen
class Branch:
    """A traced branch: its points in order, the special points on it and why it stopped
    (``realization_runs``: the ensemble sizes of its coarse steps summed, after the start
    as ``coarse_steps``; 0 in logs written before it was counted; ``events``: the
    microscopic events they simulated, likewise, 0 where the model does not count them)."""

    model: str
    parameter: str
    points: tuple[BranchPoint, ...] = attrs.field(converter=tuple)
    special_points: tuple[SpecialPoint, ...] = attrs.field(converter=tuple, default=())
    stop_reason: str = attrs.field(default="max_points", validator=_stop_reason)
    coarse_steps: int = attrs.field(converter=int, default=0)
    rejected_steps: int = attrs.field(converter=int, default=0)
    continuator: str = ""
    realization_runs: int = attrs.field(converter=int, default=0)
    events: int = attrs.field(converter=int, default=0)

    @property
    def x(self) -> NDArray[np.float64]:
        """(n, m) array of the points' states."""
        return np.array([pt.x for pt in self.points])

    @property
    def p(self) -> NDArray[np.float64]:
        return np.array([pt.p for pt in self.points])

    @property
    def folds(self) -> tuple[SpecialPoint, ...]:
        """The special points of kind ``"fold"`` (turning points in p)."""
        return tuple(sp for sp in self.special_points if sp.kind == "fold")


@attrs.frozen
class StepDecision:
    """An accepted or rejected attempt at the next branch point: the ``branch_point`` topic."""

    accepted: bool
    reason: str
    step: float = attrs.field(converter=float)
    index: int
    predictor: NDArray[np.float64] = array_field()
    point: BranchPoint | None = None
    iterations: int = 0
    coarse_steps: int = 0


@attrs.frozen
class Stop:
    """Why a trace ended, with the finished branch: the ``stop`` topic (``error`` too)."""

    reason: str = attrs.field(validator=_stop_reason)
    message: str
    branch: Branch | None = None
