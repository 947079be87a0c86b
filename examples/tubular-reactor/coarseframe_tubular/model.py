"""Nonadiabatic tubular reactor with axial dispersion (Heinemann and Poore 1981; the
equation-free test case of Theodoropoulos, Qian and Kevrekidis, PNAS 97, 9840 (2000)):

    x1_t = x1_zz / Pe1 - x1_z + Da (1 - x1) exp(x2 / (1 + x2 / gamma))
    x2_t = x2_zz / Pe2 - x2_z - beta (x2 - x2w) + B Da (1 - x1) exp(x2 / (1 + x2 / gamma))

on z in (0, 1), x_z = Pe x at z = 0, x_z = 0 at z = 1 (Danckwerts); x1 is the conversion, x2
the dimensionless temperature, Da (the Damköhler number) the bifurcation parameter. The
coarse state is both profiles at the ``points`` interior nodes, (x1[1..N], x2[1..N]), m = 2N.

Parameters: Pe1 = Pe2 = 5, gamma = 25, beta = 3.5, x2w = 0 as in GUIDE.md §5, but B = 15, not
0.5. With this Arrhenius scaling (x2 = gamma (T - T0)/T0) B = 0.5 bounds the adiabatic rise
by 0.5 and the steady state is unique for every Da (checked in the tests); reading B = 0.5 as
the rise in (T - T0)/T0 (B = 12.5 here) gives a pair of folds only on coarse grids (N <= 50),
merging in a cusp before N = 100. B = 15 gives a grid-converged S-curve with an ignition fold
at Da ~ 0.1840 and an extinction fold at Da ~ 0.151 (reference.py), and Hopf points on both
stable branches near the folds (a complex pair crosses at Da ~ 0.174 on the lower branch).
The slow spectrum is O(1) (|Re lambda| < 7, the next modes at Re ~ -3 to -5 and -9 to -12);
the fastest mode is the diffusion one, ~ -4/(Pe h^2) (-2e3 at N = 50, -2e5 at N = 500).
T = 0.5 (half a residence time) damps every mode with Re lambda < -9 below 0.01 while the
middle branch's unstable multiplier stays below e^(6.7 T) ~ 30.

The time integrator is a fixed-step Rodas3 Rosenbrock method (Sandu et al., Atmos. Environ.
31, 3459 (1997): order 3, L-stable, stiffly accurate) with the exact pentadiagonal Jacobian
(the species interleaved), LU-factored once per step; all compiled with numba. Rosenbrock
methods solve linear systems only, no Newton iteration with a tolerance, so Phi_T is a smooth
function of the initial state, which the finite differences of a coarse continuation need;
fixed steps keep it so (an adaptive step count would jump as x moves).
"""

from __future__ import annotations

import math

import attrs
import numba
import numpy as np
from numpy.typing import NDArray

from coarseframe.params import bounded
from coarseframe_tubular.discretization import stencil

Vector = NDArray[np.float64]


@numba.njit(cache=True)
def reactor_rhs(u, s1, s2, da, gamma, b, beta, x2w, out):
    """Semi-discrete right-hand side, species interleaved: u[2i] = x1_i, u[2i+1] = x2_i."""
    n = s1.shape[0]
    for i in range(n):
        x1 = u[2 * i]
        x2 = u[2 * i + 1]
        d1 = s1[i, 1] * x1
        d2 = s2[i, 1] * x2
        if i > 0:
            d1 += s1[i, 0] * u[2 * i - 2]
            d2 += s2[i, 0] * u[2 * i - 1]
        if i < n - 1:
            d1 += s1[i, 2] * u[2 * i + 2]
            d2 += s2[i, 2] * u[2 * i + 3]
        r = da * (1.0 - x1) * math.exp(gamma * x2 / (gamma + x2))
        out[2 * i] = d1 + r
        out[2 * i + 1] = d2 - beta * (x2 - x2w) + b * r


@numba.njit(cache=True)
def factor_shifted(u, s1, s2, da, gamma, b, beta, shift, band):
    """LU of shift I - J(u) in place, J the pentadiagonal Jacobian stored as
    band[i, k] = entry (i, i + k - 2). No pivoting: for the step sizes used, shift (= 2/dt)
    and the diffusion stencil make the matrix strongly diagonally dominant; a vanishing
    pivot raises."""
    n = s1.shape[0]
    size = 2 * n
    band[:, :] = 0.0
    for i in range(n):
        x1 = u[2 * i]
        x2 = u[2 * i + 1]
        e = math.exp(gamma * x2 / (gamma + x2))
        de = e * gamma * gamma / ((gamma + x2) * (gamma + x2))
        r1 = -da * e
        r2 = da * (1.0 - x1) * de
        row = 2 * i
        band[row, 0] = -s1[i, 0]
        band[row, 2] = shift - (s1[i, 1] + r1)
        band[row, 3] = -r2
        band[row, 4] = -s1[i, 2]
        row += 1
        band[row, 0] = -s2[i, 0]
        band[row, 1] = -b * r1
        band[row, 2] = shift - (s2[i, 1] - beta + b * r2)
        band[row, 4] = -s2[i, 2]
    for j in range(size):
        pivot = band[j, 2]
        if abs(pivot) < 1e-300 or not math.isfinite(pivot):
            raise FloatingPointError("tubular reactor: singular or non-finite step matrix")
        for i in range(j + 1, min(j + 3, size)):
            factor = band[i, j - i + 2] / pivot
            band[i, j - i + 2] = factor
            for k in range(j + 1, min(j + 3, size)):
                band[i, k - i + 2] -= factor * band[j, k - j + 2]


@numba.njit(cache=True)
def solve_factored(band, x):
    """Solve (LU) y = x in place with the factors from :func:`factor_shifted`."""
    size = x.shape[0]
    for i in range(size):
        for j in range(max(0, i - 2), i):
            x[i] -= band[i, j - i + 2] * x[j]
    for i in range(size - 1, -1, -1):
        for k in range(i + 1, min(i + 3, size)):
            x[i] -= band[i, k - i + 2] * x[k]
        x[i] /= band[i, 2]


@numba.njit(cache=True)
def rodas3(u0, s1, s2, da, gamma, b, beta, x2w, horizon, steps):
    """``steps`` fixed Rodas3 steps over ``horizon`` (Sandu et al. 1997 coefficients in the
    form (I/(h g) - J) K_i = f(u + sum_j a_ij K_j) + sum_j c_ij K_j / h, g = 1/2)."""
    size = u0.shape[0]
    u = u0.copy()
    band = np.empty((size, 5))
    f0 = np.empty(size)
    k1 = np.empty(size)
    k2 = np.empty(size)
    k3 = np.empty(size)
    k4 = np.empty(size)
    y = np.empty(size)
    h = horizon / steps
    inv_h = 1.0 / h
    for _ in range(steps):
        reactor_rhs(u, s1, s2, da, gamma, b, beta, x2w, f0)
        factor_shifted(u, s1, s2, da, gamma, b, beta, 2.0 * inv_h, band)
        k1[:] = f0
        solve_factored(band, k1)
        for i in range(size):
            k2[i] = f0[i] + 4.0 * inv_h * k1[i]
        solve_factored(band, k2)
        for i in range(size):
            y[i] = u[i] + 2.0 * k1[i]
        reactor_rhs(y, s1, s2, da, gamma, b, beta, x2w, k3)
        for i in range(size):
            k3[i] += (k1[i] - k2[i]) * inv_h
        solve_factored(band, k3)
        for i in range(size):
            y[i] = u[i] + 2.0 * k1[i] + k3[i]
        reactor_rhs(y, s1, s2, da, gamma, b, beta, x2w, k4)
        for i in range(size):
            k4[i] += (k1[i] - k2[i] - (8.0 / 3.0) * k3[i]) * inv_h
        solve_factored(band, k4)
        for i in range(size):
            u[i] += 2.0 * k1[i] + k3[i] + k4[i]
    return u


@attrs.frozen
class ReactorParameters:
    """Physical and numerical parameters (defaults: see the plugin README and reference.py)."""

    Da: float = bounded(0.1, 0.0, 10.0, doc="Damköhler number (bifurcation parameter)")
    Pe1: float = bounded(5.0, 0.0, math.inf, lo_open=True, doc="Péclet number, mass")
    Pe2: float = bounded(5.0, 0.0, math.inf, lo_open=True, doc="Péclet number, heat")
    gamma: float = bounded(25.0, 0.0, math.inf, lo_open=True, doc="activation energy")
    B: float = bounded(15.0, 0.0, math.inf, doc="heat of reaction (see the module docstring)")
    beta: float = bounded(3.5, 0.0, math.inf, doc="wall heat-transfer coefficient")
    x2w: float = bounded(0.0, -10.0, 10.0, doc="wall temperature")
    points: int = bounded(50, 3, 100_000, integer=True,
                          doc="interior grid nodes N (coarse dimension m = 2N)")

    @property
    def parameter_default(self) -> float:
        return self.Da

    def stencils(self) -> tuple[Vector, Vector]:
        return stencil(self.points, self.Pe1), stencil(self.points, self.Pe2)


def interleave(x: Vector) -> Vector:
    """(x1[1..N], x2[1..N]) -> (x1_1, x2_1, x1_2, x2_2, ...)."""
    n = len(x) // 2
    u = np.empty(2 * n)
    u[0::2], u[1::2] = x[:n], x[n:]
    return u


def deinterleave(u: Vector) -> Vector:
    return np.concatenate([u[0::2], u[1::2]])


@attrs.frozen
class TubularReactor(ReactorParameters):
    """Nonadiabatic tubular reactor, method of lines (m = 2 points); Da is the parameter."""

    T: float = bounded(0.5, 0.0, math.inf, lo_open=True, doc="horizon of one coarse step")
    dt: float = bounded(0.0025, 0.0, math.inf, lo_open=True,
                        doc="largest Rosenbrock time step (steps = ceil(horizon / dt))")

    parameter = "Da"
    parameter_bounds = (0.0, 10.0)
    stochastic = False
    realizations = 1
    observable = "max:x2"
    """Tables and figures show the hottest point of the profile (the classical S-curve)."""

    @property
    def trace_range(self) -> tuple[float, float]:
        """Both folds of the default S-curve (Da ~ 0.151 and ~ 0.184) inside."""
        return (0.05, 0.4)

    @property
    def horizon(self) -> float:
        return self.T

    @property
    def coarse_names(self) -> tuple[str, ...]:
        n = self.points
        return (tuple(f"x1[{i}]" for i in range(1, n + 1))
                + tuple(f"x2[{i}]" for i in range(1, n + 1)))

    @property
    def coarse_bounds(self) -> tuple[tuple[float, float], ...]:
        """Conversion in [-0.5, 1.5] (physical: [0, 1]; the equations are defined beyond, so
        difference quotients near full conversion are not refused); temperature in
        [-gamma/5, gamma] (the Arrhenius factor is singular at -gamma; the default S-curve
        peaks at 9.5). The middle of the box, where a trace without a start point begins, is
        a hot but integrable profile."""
        return (((-0.5, 1.5),) * self.points
                + ((-0.2 * self.gamma, self.gamma),) * self.points)

    def lift(self, x: Vector, p: float, rng: np.random.Generator) -> Vector:
        return interleave(np.asarray(x, dtype=np.float64))

    def evolve(self, state: Vector, p: float, horizon: float,
               rng: np.random.Generator) -> Vector:
        s1, s2 = self.stencils()
        steps = max(1, math.ceil(horizon / self.dt - 1e-9))
        u = rodas3(state, s1, s2, float(p), self.gamma, self.B, self.beta, self.x2w,
                   float(horizon), steps)
        if not (np.all(np.isfinite(u)) and np.max(np.abs(u[0::2])) < 1e3
                and np.min(u[1::2]) > -self.gamma and np.max(u[1::2]) < 1e3 * self.gamma):
            raise FloatingPointError(f"tubular reactor: the solution blew up within "
                                     f"T = {horizon} at Da = {p} (dt = {self.dt})")
        return u

    def restrict(self, state: Vector) -> Vector:
        return deinterleave(state)
