"""One-variable S-curves from a cubic rate f(x, p) = p + c1 x + c2 x^2 - c3 x^3 (c3 > 0).

Three timesteppers share it:

- ``cubic``: the normal form dx/dt = p + a x - x^3, states and parameter O(1); for a > 0 the
  folds are at x = ±sqrt(a/3), p = ∓(2a/3) sqrt(a/3).
- ``schlogl-ode``: the mean field of Schlögl's model (A + 2X <-> 3X, B <-> X) in concentration
  x = X/volume, dx/dt = k3 + k1 x^2 - k2 x^3 - k4 x with p = k3 (the B -> X inflow);
  concentrations and parameter O(100), rate constants from 1e-5 to 1e2. Rate constants are
  Gillespie's classic bistable set (Gillespie, Annu. Rev. Phys. Chem. 58, 35 (2007): c1 = 3e-7,
  c2 = 1e-4, c3 = 1e-3, c4 = 3.5, N_A = 1e5, N_B = 2e5, i.e. k1 = c1 N_A / 2 = 0.015,
  k2 = c2 / 6, k3 = c3 N_B = 200, k4 = c4), with steady states near 85, 248 and 563.
- ``schlogl-ssa``: the exact Gillespie SSA of Schlögl's model in a volume ``volume``;
  its mean field (volume -> inf) is ``schlogl-ode``.

The folds of a cubic are where df/dx = 0: 3 c3 x^2 - 2 c2 x - c1 = 0, known in closed form.
"""

from __future__ import annotations

import math

import attrs
import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from coarseframe.params import bounded

Vector = NDArray[np.float64]

STEP_LIPSCHITZ = 0.005
"""RK4 steps are taken with h L <= this, L bounding |df/dx| on the interval the trajectory can
visit: the global error is then ~1e-13 relative (checked against quadrature in the tests)."""


@numba.njit(cache=True)
def rk4_cubic(x: float, p: float, c1: float, c2: float, c3: float, horizon: float,
              steps: int) -> float:
    """Classical RK4 for dx/dt = p + c1 x + c2 x^2 - c3 x^3, Kahan-compensated so rounding does
    not accumulate over thousands of steps (finite differences of Phi_T stay smooth)."""
    h = horizon / steps
    y = x
    carry = 0.0
    for _ in range(steps):
        k1 = p + y * (c1 + y * (c2 - c3 * y))
        y2 = y + 0.5 * h * k1
        k2 = p + y2 * (c1 + y2 * (c2 - c3 * y2))
        y3 = y + 0.5 * h * k2
        k3 = p + y3 * (c1 + y3 * (c2 - c3 * y3))
        y4 = y + h * k3
        k4 = p + y4 * (c1 + y4 * (c2 - c3 * y4))
        increment = h * (k1 + 2 * k2 + 2 * k3 + k4) / 6 - carry
        total = y + increment
        carry = (total - y) - increment
        y = total
    return y


class CubicRate:
    """Analytic facts of f(x, p) = p + c1 x + c2 x^2 - c3 x^3 and its exact time-T map.

    Subclasses provide ``coefficients`` = (c1, c2, c3), ``coarse_bounds`` and ``T``."""

    coefficients: tuple[float, float, float]
    coarse_bounds: tuple[tuple[float, float], ...]
    T: float

    @property
    def horizon(self) -> float:
        return self.T

    def rate(self, x: ArrayLike, p: float) -> NDArray[np.float64]:
        c1, c2, c3 = self.coefficients
        x = np.asarray(x, dtype=np.float64)
        return p + x * (c1 + x * (c2 - c3 * x))

    def rate_dx(self, x: ArrayLike) -> NDArray[np.float64]:
        """df/dx: the continuous-time eigenvalue at a steady state."""
        c1, c2, c3 = self.coefficients
        x = np.asarray(x, dtype=np.float64)
        return c1 + x * (2 * c2 - 3 * c3 * x)

    def steady_parameter(self, x: ArrayLike) -> NDArray[np.float64]:
        """The p at which ``x`` is a steady state: the branch p(x) = c3 x^3 - c2 x^2 - c1 x."""
        return -self.rate(x, 0.0)

    def steady_states(self, p: float) -> NDArray[np.float64]:
        """All real steady states at ``p``, ascending (one or three), Newton-polished."""
        c1, c2, c3 = self.coefficients
        roots = np.roots([-c3, c2, c1, p])
        real = np.sort(roots[np.abs(roots.imag) <= 1e-7 * np.abs(roots)].real)
        for _ in range(3):
            slope = self.rate_dx(real)
            real = np.where(slope != 0, real - self.rate(real, p) / np.where(slope != 0, slope, 1),
                            real)
        return real

    def folds(self) -> list[tuple[float, float]]:
        """Turning points (x, p), ascending in x, from 3 c3 x^2 - 2 c2 x - c1 = 0 (closed form;
        the root pair is formed without cancellation)."""
        c1, c2, c3 = self.coefficients
        disc = c2 * c2 + 3 * c1 * c3
        if disc <= 0:
            return []
        q = c2 + math.copysign(math.sqrt(disc), c2) if c2 != 0 else math.sqrt(disc)
        xs = sorted({q / (3 * c3), -c1 / q})
        return [(x, float(self.steady_parameter(x))) for x in xs]

    def _steps(self, p: float, horizon: float) -> int:
        """RK4 steps for ``horizon`` at ``p``: h L <= STEP_LIPSCHITZ with L = max |df/dx| over
        [-X, X], X covering the coarse bounds and every root (Fujiwara's bound), so the count
        does not depend on the initial state (Phi_T stays smooth in x)."""
        c1, c2, c3 = self.coefficients
        root_bound = 2 * max(abs(c2) / c3, math.sqrt(abs(c1) / c3), (abs(p) / (2 * c3)) ** (1 / 3))
        reach = max(root_bound, *(abs(b) for b in self.coarse_bounds[0]))
        lipschitz = abs(c1) + 2 * abs(c2) * reach + 3 * c3 * reach * reach
        return max(16, math.ceil(horizon * lipschitz / STEP_LIPSCHITZ))

    def time_T_map(self, x: float, p: float, T: float | None = None) -> float:
        """Phi_T(x, p) of the ODE (compiled RK4), accurate to about 1e-13 relative."""
        horizon = self.T if T is None else T
        c1, c2, c3 = self.coefficients
        return float(rk4_cubic(float(x), float(p), c1, c2, c3, horizon, self._steps(p, horizon)))


class _Deterministic:
    """lift/evolve/restrict of a one-variable ODE whose microscopic state is the coarse one."""

    stochastic = False
    realizations = 1

    def lift(self, x: Vector, p: float, rng: np.random.Generator) -> Vector:
        return np.array(x, dtype=np.float64)

    def evolve(self, state: Vector, p: float, horizon: float,
               rng: np.random.Generator) -> Vector:
        return np.array([self.time_T_map(float(state[0]), p, horizon)])

    def restrict(self, state: Vector) -> Vector:
        return state


@attrs.frozen
class CubicODE(_Deterministic, CubicRate):
    """Normal-form S-curve dx/dt = p + a x - x^3: folds at x = ±sqrt(a/3) (deterministic)."""

    a: float = bounded(1.0, 0.0, 100.0, lo_open=True, doc="linear coefficient (folds need a > 0)")
    p: float = bounded(0.0, -10.0, 10.0, doc="constant source (bifurcation parameter)")
    T: float = bounded(0.5, 0.0, math.inf, lo_open=True, doc="horizon of one coarse step")

    coarse_names = ("x",)
    coarse_bounds = ((-4.0, 4.0),)
    parameter = "p"
    parameter_bounds = (-10.0, 10.0)
    """|p| <= 10 keeps every steady state inside the coarse bounds for a <= 3."""
    trace_range = (-1.0, 1.0)
    """Both folds (p = ∓0.385 for a = 1) inside, one steady state at each end."""

    @property
    def coefficients(self) -> tuple[float, float, float]:
        return (self.a, 0.0, 1.0)

    @property
    def parameter_default(self) -> float:
        return self.p


@attrs.frozen
class SchloglRates:
    """Schlögl's rate constants (Gillespie 2007's bistable set) in concentration units."""

    k1: float = bounded(0.015, 0.0, math.inf, lo_open=True,
                        doc="A + 2X -> 3X, per concentration^2 (c1 N_A / 2)")
    k2: float = bounded(1e-4 / 6, 0.0, math.inf, lo_open=True,
                        doc="3X -> A + 2X, per concentration^3 (c2 / 6)")
    k3: float = bounded(200.0, 0.0, 1e4, doc="B -> X inflow, concentration per time "
                                             "(c3 N_B; bifurcation parameter)")
    k4: float = bounded(3.5, 0.0, math.inf, doc="X -> B, per time")
    T: float = bounded(0.5, 0.0, math.inf, lo_open=True, doc="horizon of one coarse step")

    coarse_names = ("x",)
    coarse_bounds = ((0.0, 1500.0),)
    parameter = "k3"
    parameter_bounds = (0.0, 1e4)
    trace_range = (40.0, 300.0)
    """Folds near k3 = 55.9 and 244.3 inside; one steady state at each end (x = 12.4, 600)."""

    @property
    def coefficients(self) -> tuple[float, float, float]:
        return (-self.k4, self.k1, self.k2)

    @property
    def parameter_default(self) -> float:
        return self.k3


@attrs.frozen
class SchloglODE(_Deterministic, CubicRate, SchloglRates):
    """Schlögl model mean field dx/dt = k3 + k1 x^2 - k2 x^3 - k4 x, concentrations O(100)."""


@numba.njit(nogil=True, cache=True)
def ssa_schlogl(n: int, volume: float, k1: float, k2: float, k3: float, k4: float,
                horizon: float, rng: np.random.Generator) -> tuple[int, int]:
    """Exact SSA (direct method) of Schlögl's model from ``n`` X molecules over ``horizon``;
    returns (n, number of events). Propensities: k1 n(n-1)/V, k2 n(n-1)(n-2)/V^2, k3 V, k4 n;
    the two up and the two down channels are lumped (one exponential, one uniform per event)."""
    t = 0.0
    events = 0
    inv_v = 1.0 / volume
    inflow = k3 * volume
    while True:
        x = float(n)
        pair = x * (x - 1.0) * inv_v
        up = k1 * pair + inflow
        down = k2 * pair * (x - 2.0) * inv_v + k4 * x
        total = up + down
        if total <= 0.0:
            break
        t += rng.standard_exponential() / total
        if t > horizon:
            break
        if rng.random() * total < up:
            n += 1
        else:
            n -= 1
        events += 1
    return n, events


@attrs.frozen
class SchloglSSA(CubicRate, SchloglRates):
    """Schlögl's model A + 2X <-> 3X, B <-> X by the exact Gillespie SSA in a volume V."""

    volume: float = bounded(10.0, 0.0, math.inf, lo_open=True,
                            doc="system volume V (molecules = concentration x V)")
    realizations: int = bounded(100, 1, math.inf, integer=True, doc="ensemble size N_run")

    stochastic = True
    reference_model = "schlogl-ode"
    """Its mean field (V -> inf)."""

    def lift(self, x: Vector, p: float, rng: np.random.Generator) -> int:
        """n = round(x V) molecules."""
        return int(round(float(x[0]) * self.volume))

    def evolve_counted(self, state: int, p: float, horizon: float,
                       rng: np.random.Generator) -> tuple[int, int]:
        """The state after ``horizon`` and the number of events simulated on the way."""
        n, events = ssa_schlogl(state, self.volume, self.k1, self.k2, p, self.k4, horizon, rng)
        return int(n), int(events)

    def evolve(self, state: int, p: float, horizon: float, rng: np.random.Generator) -> int:
        return self.evolve_counted(state, p, horizon, rng)[0]

    def restrict(self, state: int) -> Vector:
        return np.array([state / self.volume])
