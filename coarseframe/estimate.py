"""What estimators return: steady states, linearizations and spectra, each with its error bars.

The algorithms live in :mod:`coarseframe.steady` (fixed points of Phi_T) and
:mod:`coarseframe.jacobian` (A, B and the eigenvalues of A); this module holds only their result
records, so that the continuator, the recorder and the command line share one vocabulary.
Records are frozen attrs classes whose arrays compare by value; ``to_dict()`` gives plain JSON
types for printing (non-finite numbers become ``None``). Complex eigenvalues are stored as
``(n, 2)`` arrays of ``[real, imag]`` rows, as in :class:`coarseframe.results.BranchPoint`.
"""

from __future__ import annotations

import math
from typing import Any

import attrs
import numpy as np
from numpy.typing import NDArray

from coarseframe.observe import Broadcast
from coarseframe.results import Record, Seed, array_field, float_field, from_pairs


def announce(observers: Broadcast | None, result: Any) -> Any:
    """Tell ``observers`` about an estimate (topic ``"estimate"``) and hand the result back."""
    if observers is not None:
        observers.notify("estimate", result)
    return result


@attrs.frozen
class SteadyState(Record):
    """A coarse fixed point x = Phi_T(x, p) and how it was found.

    Attributes:
        x, stderr, cov: the estimate, its standard error and its (m, m) covariance (zeros for a
            deterministic model).
        p: the parameter value.
        success: whether the method's convergence test passed; ``message`` says why not.
        method: ``"simulation"`` or ``"newton"``.
        iterations: simulation steps or Newton iterations taken.
        steps: coarse-timestepper calls spent (each over all realizations), estimation included.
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
    stderr: NDArray[np.float64] = array_field()
    cov: NDArray[np.float64] = array_field()
    p: float = float_field()
    success: bool = attrs.field(converter=bool)
    message: str
    method: str
    iterations: int = attrs.field(converter=int)
    steps: int = attrs.field(converter=int)
    residual: NDArray[np.float64] = array_field()
    residual_stderr: NDArray[np.float64] = array_field()
    spectral_radius: float = float_field()
    error_bound: float = float_field()
    trajectory: NDArray[np.float64] = array_field()


@attrs.frozen
class Linearization(Record):
    """A = dPhi_T/dx and B = dPhi_T/dp at (x, p), with their joint covariance.

    Attributes:
        x, p, horizon: where and over which T the derivatives were taken.
        phi, phi_stderr: Phi_T(x, p) from the base run and its standard error.
        A, A_stderr: (m, m) coarse Jacobian and the standard error of each entry.
        B, B_stderr: (m, 1) control matrix and its standard errors (NaN when not estimated).
        cov: covariance of the vector [vec(A), B], vec(A) = ``A.ravel()`` (row-major, entry
            (i, j) at i*m + j), from the spread of the per-realization slopes.
        h_x, h_p: largest perturbation applied to each state coordinate and to p.
        points: perturbations per side (1: central difference; K > 1: least squares over
            +-h k/K, k = 1..K).
        realizations, steps: ensemble size and coarse-timestepper calls spent.
        method: ``"finite-difference"`` (central), ``"forward-difference"`` or
            ``"regression"``.
        seed: the common random numbers shared by every run (replays the estimate).
    """

    x: NDArray[np.float64] = array_field()
    p: float = float_field()
    horizon: float = float_field()
    phi: NDArray[np.float64] = array_field()
    phi_stderr: NDArray[np.float64] = array_field()
    A: NDArray[np.float64] = array_field()
    A_stderr: NDArray[np.float64] = array_field()
    B: NDArray[np.float64] = array_field()
    B_stderr: NDArray[np.float64] = array_field()
    cov: NDArray[np.float64] = array_field()
    h_x: NDArray[np.float64] = array_field()
    h_p: float = float_field()
    points: int = attrs.field(converter=int)
    realizations: int = attrs.field(converter=int)
    steps: int = attrs.field(converter=int)
    method: str
    seed: Seed

    @property
    def A_cov(self) -> NDArray[np.float64]:
        """(m^2, m^2) covariance of vec(A) = ``A.ravel()``."""
        n = self.A.size
        return self.cov[:n, :n]

    @property
    def B_cov(self) -> NDArray[np.float64]:
        """(m, m) covariance of B."""
        n = self.A.size
        return self.cov[n:, n:]


@attrs.frozen
class Spectrum(Record):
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
