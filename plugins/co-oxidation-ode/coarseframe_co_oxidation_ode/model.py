"""CO oxidation on platinum with a buffer species: the Bykov-Yablonskii-Kim mechanism.

Steps (``*`` a vacant site): O2 + 2* <-> 2O* (adsorption q1, desorption q5), CO + * <-> CO*
(q2, q6), O* + CO* -> CO2 + 2* (q3), B + * <-> B* (an inert buffer: q4, k q4). With
x = theta_O, y = theta_CO, s = theta_B and the vacant fraction z = 1 - x - y - s,

    dx/dt = 2 q1 z^2 - 2 q5 x^2 - q3 x y
    dy/dt = q2 z - q6 y - q3 x y
    ds/dt = q4 z - k q4 s

The model and the parameter set q1 = 2.5, q3 = 10, q4 = 0.0675, q5 = 1, q6 = 0.1, k = 0.4,
with the CO adsorption rate q2 as the bifurcation parameter, are those of the bifurcation
studies of this model: W. Govaerts, *Numerical Methods for Bifurcations of Dynamical
Equilibria* (SIAM, 2000), and Yu. A. Kuznetsov's MatCont Tutorial IV (2011, "Two-parameter
bifurcation analysis of equilibria and limit cycles with MATCONT"), also the CO-oxidation
demos of COCO, PyDSTool and BifurcationKit.jl; after V. I. Bykov, G. S. Yablonskii and
V. F. Kim, Dokl. Akad. Nauk SSSR 242, 637 (1978).

The branch in q2 has two folds and two Hopf points, all in 1.04 < q2 < 1.053 (computed here
from the analytic Jacobian with scipy's brentq, see :meth:`CoOxidationKinetics.folds` and
:meth:`CoOxidationKinetics.hopf_points`): from low q2, a stable focus loses stability at a
Hopf point (q2 = 1.040992), the unstable focus turns at a fold (q2 = 1.052200) into a saddle,
which turns back at a second fold (q2 = 1.042049) into an unstable node, then focus, which
regains stability at the second Hopf point (q2 = 1.051557) on the CO-covered branch.

Steady states are a graph over x: ds/dt = 0 gives s = z/k, so z = (1 - x - y)/(1 + 1/k);
dx/dt = 0 is then a quadratic in y with one root in [0, 1 - x]; dy/dt = 0 gives q2. The
module carries these known answers beside the timestepper, for tests and benchmarks.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import attrs
import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.integrate import solve_ivp
from scipy.optimize import brentq, root

from coarseframe.params import bounded

Vector = NDArray[np.float64]

STEP_LIPSCHITZ = 0.02
"""RK4 steps are taken with h L <= this, L bounding the Jacobian's infinity norm on the
simplex (:meth:`CoOxidationKinetics.lipschitz`): the map then agrees with DOP853 at rtol 1e-13
to 1e-11 (checked in the tests)."""

MAX_RK4_STEPS = 10**7
"""At most this many RK4 steps per coarse step: a horizon or rates beyond it are refused with
an error rather than integrated for minutes."""

SIMPLEX_TOLERANCE = 1e-12
"""Coverages may sum to 1 + this (rounding) and still be a state of the surface."""

Q2_MAX = 100.0
"""Largest CO adsorption rate accepted: 100 times the window of the bifurcations, where the
surface is CO-poisoned (theta_CO > 0.99)."""


def _solved(equations: Callable[[Vector], Vector], guess: Vector) -> Vector:
    """The root of ``equations`` from ``guess`` (scipy's hybr), to a residual of 1e-13."""
    solution = root(equations, guess, method="hybr", tol=1e-15)
    residual = float(np.max(np.abs(equations(solution.x))))
    if not residual <= 1e-13:
        raise RuntimeError(f"root finding from {guess.tolist()} stopped at a residual of "
                           f"{residual:.3g}: {solution.message}")
    return solution.x


def check_coverages(x: ArrayLike) -> Vector:
    """Three coverages of a surface: each in [0, 1], summing to at most 1 (a ValueError
    naming the sum otherwise)."""
    u = np.asarray(x, dtype=np.float64).reshape(3)
    total = float(u.sum())
    if not total <= 1.0 + SIMPLEX_TOLERANCE:
        raise ValueError(f"coverages theta_O + theta_CO + theta_B = {total:.6g} exceed 1: "
                         "a surface state has theta_O, theta_CO, theta_B >= 0 summing to at "
                         "most 1")
    return u


@numba.njit(cache=True)
def _rates(x: float, y: float, s: float, q1: float, q2: float, q3: float, q4: float,
           q5: float, q6: float, k: float) -> tuple[float, float, float]:
    z = 1.0 - x - y - s
    reaction = q3 * x * y
    return (2 * q1 * z * z - 2 * q5 * x * x - reaction, q2 * z - q6 * y - reaction,
            q4 * z - k * q4 * s)


@numba.njit(cache=True)
def rk4_coverages(u: NDArray[np.float64], q1: float, q2: float, q3: float, q4: float,
                  q5: float, q6: float, k: float, horizon: float,
                  steps: int) -> NDArray[np.float64]:
    """Classical RK4 for the three coverages, compiled; increments added with Kahan
    compensation so that rounding does not accumulate over thousands of steps (differences
    of nearby trajectories, which finite-difference Jacobians take, stay smooth)."""
    h = horizon / steps
    y = u.copy()
    carry = np.zeros(3)
    k1 = np.empty(3)
    k2 = np.empty(3)
    k3 = np.empty(3)
    k4 = np.empty(3)
    for _ in range(steps):
        k1[0], k1[1], k1[2] = _rates(y[0], y[1], y[2], q1, q2, q3, q4, q5, q6, k)
        k2[0], k2[1], k2[2] = _rates(y[0] + 0.5 * h * k1[0], y[1] + 0.5 * h * k1[1],
                                     y[2] + 0.5 * h * k1[2], q1, q2, q3, q4, q5, q6, k)
        k3[0], k3[1], k3[2] = _rates(y[0] + 0.5 * h * k2[0], y[1] + 0.5 * h * k2[1],
                                     y[2] + 0.5 * h * k2[2], q1, q2, q3, q4, q5, q6, k)
        k4[0], k4[1], k4[2] = _rates(y[0] + h * k3[0], y[1] + h * k3[1], y[2] + h * k3[2],
                                     q1, q2, q3, q4, q5, q6, k)
        for i in range(3):
            increment = h * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]) / 6 - carry[i]
            total = y[i] + increment
            carry[i] = (total - y[i]) - increment
            y[i] = total
    return y


@attrs.frozen
class CoOxidationKinetics:
    """Rate constants of the BYK mechanism with a buffer, and the analytic facts of its
    mean field (steady-state branch, Jacobian, folds, Hopf points)."""

    q1: float = bounded(2.5, 0.0, math.inf, doc="O2 adsorption rate constant")
    q2: float = bounded(1.0, 0.0, Q2_MAX,
                        doc="CO adsorption rate constant (bifurcation parameter)")
    q3: float = bounded(10.0, 0.0, math.inf, doc="CO + O reaction rate constant")
    q4: float = bounded(0.0675, 0.0, math.inf, doc="buffer adsorption rate constant")
    q5: float = bounded(1.0, 0.0, math.inf, doc="O2 desorption rate constant")
    q6: float = bounded(0.1, 0.0, math.inf, doc="CO desorption rate constant")
    k: float = bounded(0.4, 0.0, math.inf, lo_open=True,
                       doc="buffer desorption over adsorption rate constant")
    T: float = bounded(2.0, 0.0, math.inf, lo_open=True,
                       doc="reporting horizon of one coarse step (the fast mode, rate ~7, is "
                           "slaved after it; the slow ones, rates ~0.05, move by ~0.1)")

    coarse_names = ("theta_O", "theta_CO", "theta_B")
    coarse_bounds = ((0.0, 1.0), (0.0, 1.0), (0.0, 1.0))
    parameter = "q2"
    parameter_bounds = (0.0, Q2_MAX)
    trace_range = (0.9, 1.2)
    """Both folds and both Hopf points (1.041 < q2 < 1.053) inside."""
    start_state = (0.15, 0.12, 0.52)
    """A surface state near the low-q2 branch (the middle of the box is no surface state)."""
    reference_states = (((0.1, 0.2, 0.5), 1.0), ((0.05, 0.3, 0.45), 1.05),
                        ((0.02, 0.5, 0.3), 1.1))
    """States the KMC is checked against the ODE at: on and near the traced branch."""

    @property
    def parameter_default(self) -> float:
        return self.q2

    @property
    def horizon(self) -> float:
        return self.T

    def rate(self, u: ArrayLike, q2: float) -> Vector:
        """Right-hand side f(u, q2) for u = (theta_O, theta_CO, theta_B)."""
        x, y, s = np.asarray(u, dtype=np.float64)
        return np.array(_rates(x, y, s, self.q1, q2, self.q3, self.q4, self.q5, self.q6,
                               self.k))

    def jacobian(self, u: ArrayLike, q2: float) -> NDArray[np.float64]:
        """df/du, analytic: its eigenvalues at a steady state are the continuous-time ones."""
        x, y, s = np.asarray(u, dtype=np.float64)
        z = 1.0 - x - y - s
        q1, q3, q4, q5, q6, k = self.q1, self.q3, self.q4, self.q5, self.q6, self.k
        return np.array([[-4 * q5 * x - q3 * y - 4 * q1 * z, -q3 * x - 4 * q1 * z, -4 * q1 * z],
                         [-q2 - q3 * y, -q2 - q6 - q3 * x, -q2],
                         [-q4, -q4, -q4 * (1 + k)]])

    @staticmethod
    def rate_dq2(u: ArrayLike) -> Vector:
        """df/dq2."""
        x, y, s = np.asarray(u, dtype=np.float64)
        return np.array([0.0, 1.0 - x - y - s, 0.0])

    # -- the steady-state branch, a graph over theta_O -------------------------------------

    @property
    def theta_o_max(self) -> float:
        """Largest O coverage of a steady state (the branch's end at q2 = 0)."""
        a = 2 * self.q1 / (1 + 1 / self.k) ** 2
        # a (1 - x)^2 = 2 q5 x^2: the CO-free steady state
        return 1.0 / (1.0 + math.sqrt(2 * self.q5 / a)) if a > 0 else 0.0

    def branch_state(self, x: float) -> tuple[Vector, float]:
        """The steady state with O coverage ``x`` in (0, :attr:`theta_o_max`] and its q2."""
        c = 1 + 1 / self.k
        a = 2 * self.q1 / c**2
        # a (1 - x - y)^2 = 2 q5 x^2 + q3 x y: the smaller root is the one with y <= 1 - x
        b = -2 * a * (1 - x) - self.q3 * x
        constant = a * (1 - x) ** 2 - 2 * self.q5 * x * x
        y = (-b - math.sqrt(max(b * b - 4 * a * constant, 0.0))) / (2 * a)
        z = (1 - x - y) / c
        return np.array([x, y, z / self.k]), y * (self.q6 + self.q3 * x) / z

    def _along_branch(self, condition: Callable[[Vector, float], float], grid: int = 4001) -> list[float]:
        """Roots in theta_O of ``condition(state, q2)`` along the branch (brentq)."""
        def value(x: float) -> float:
            return condition(*self.branch_state(x))

        xs = np.linspace(1e-6, self.theta_o_max * (1 - 1e-9), grid)
        values = [value(x) for x in xs]
        return [brentq(value, a, b, xtol=1e-15, rtol=1e-15)
                for a, b, va, vb in zip(xs, xs[1:], values, values[1:], strict=False)
                if va * vb < 0]

    def steady_states(self, q2: float) -> list[Vector]:
        """All steady states at ``q2``, in ascending O coverage."""
        return [self.branch_state(x)[0]
                for x in self._along_branch(lambda _u, p: p - q2)]

    def folds(self) -> list[tuple[Vector, float]]:
        """Folds (state, q2) of the branch, where det J = 0, ascending in theta_O."""
        roots = self._along_branch(lambda u, p: np.linalg.det(self.jacobian(u, p)))
        return [self.branch_state(x) for x in roots]

    def invariants(self, u: ArrayLike, q2: float) -> tuple[float, float, float]:
        """c1, c2, c3 of J's characteristic polynomial l^3 + c1 l^2 + c2 l + c3: -trace, the
        sum of the principal 2x2 minors, -det."""
        jac = self.jacobian(u, q2)
        trace = np.trace(jac)
        return -trace, 0.5 * (trace**2 - np.trace(jac @ jac)), -np.linalg.det(jac)

    def hopf_points(self) -> list[tuple[Vector, float, float]]:
        """Hopf points (state, q2, omega) of the branch, ascending in theta_O: where the
        characteristic polynomial l^3 + c1 l^2 + c2 l + c3 of J has roots +-i omega, that
        is c1 c2 = c3 with c2 = omega^2 > 0 (c2 < 0 would be a neutral saddle)."""
        def condition(u: Vector, p: float) -> float:
            c1, c2, c3 = self.invariants(u, p)
            return c1 * c2 - c3

        points = []
        for x in self._along_branch(condition):
            u, p = self.branch_state(x)
            c2 = self.invariants(u, p)[1]
            if c2 > 0:
                points.append((u, p, math.sqrt(c2)))
        return points

    def hopf_point_on(self, second: str, point: ArrayLike,
                      normal: ArrayLike) -> tuple[Vector, float]:
        """The Hopf point or neutral saddle (state, q2, value of the rate constant
        ``second``) on the hyperplane through ``point`` (the same five numbers) normal to
        ``normal``, and its omega (NaN for a neutral saddle, c2 <= 0): scipy's root on f = 0,
        c1 c2 - c3 = 0 and normal . (v - point) = 0. With ``normal`` along ``second`` that is
        the Hopf point at the given value of it; a normal along a Hopf curve stays
        well-conditioned where the curve turns in ``second``, as the points at one value
        of it merge there."""
        start = np.asarray(point, dtype=np.float64)
        direction = np.asarray(normal, dtype=np.float64)

        def equations(v: Vector) -> Vector:
            at = attrs.evolve(self, **{second: float(v[4])})
            c1, c2, c3 = at.invariants(v[:3], v[3])
            return np.append(at.rate(v[:3], v[3]), [c1 * c2 - c3, direction @ (v - start)])

        solved = _solved(equations, start)
        c2 = attrs.evolve(self, **{second: float(solved[4])}).invariants(solved[:3],
                                                                         solved[3])[1]
        return solved, math.sqrt(c2) if c2 > 0 else math.nan

    def bogdanov_takens(self, k_values: ArrayLike) -> list[tuple[Vector, float, float]]:
        """Bogdanov-Takens points (state, q2, k) for k over the grid ``k_values``: folds of
        the branch (det J = 0) where J has a double zero eigenvalue, c2 = 0 too. Bracketed
        where c2 at the i-th fold (:meth:`folds`) changes sign between neighbouring grid
        values, then solved by scipy's root on f = 0, det J = 0, c2 = 0 for (state, q2, k)."""
        def equations(v: Vector) -> Vector:
            at = attrs.evolve(self, k=float(v[4]))
            _, c2, c3 = at.invariants(v[:3], v[3])
            return np.append(at.rate(v[:3], v[3]), [c2, c3])

        grid = [float(k) for k in np.asarray(k_values, dtype=np.float64)]
        folds = [[(u, q2, attrs.evolve(self, k=k).invariants(u, q2)[1])
                  for u, q2 in attrs.evolve(self, k=k).folds()] for k in grid]
        points = []
        for k0, k1, before, after in zip(grid, grid[1:], folds, folds[1:], strict=False):
            if len(before) != len(after):
                continue  # a cusp in between: the folds do not pair up
            for (u0, p0, c0), (u1, p1, c1) in zip(before, after, strict=True):
                if c0 * c1 < 0:
                    t = c0 / (c0 - c1)
                    guess = np.append((1 - t) * u0 + t * u1, [(1 - t) * p0 + t * p1,
                                                              (1 - t) * k0 + t * k1])
                    solved = _solved(equations, guess)
                    points.append((solved[:3], float(solved[3]), float(solved[4])))
        return points

    # -- the time-T map ---------------------------------------------------------------------

    def lipschitz(self, q2: float) -> float:
        """A bound on the infinity norm of J over the simplex (row by row)."""
        q1, q3, q4, q5, q6, k = self.q1, self.q3, self.q4, self.q5, self.q6, self.k
        return max(4 * q5 + q3, 12 * q1, 3 * abs(q2) + q6 + q3, (3 + k) * q4, 1e-12)

    def time_T_map(self, u: ArrayLike, q2: float, T: float | None = None) -> Vector:
        """Phi_T(u, q2) of the ODE (compiled RK4)."""
        horizon = self.T if T is None else T
        steps = max(16, math.ceil(horizon * self.lipschitz(q2) / STEP_LIPSCHITZ))
        if steps > MAX_RK4_STEPS:
            raise ValueError(f"T = {horizon:.4g} with these rate constants needs {steps:.3g} "
                             f"RK4 steps for an accurate coarse step; at most "
                             f"{MAX_RK4_STEPS:.0e} are taken: choose a shorter horizon T or "
                             "smaller rate constants")
        return rk4_coverages(np.asarray(u, dtype=np.float64), self.q1, q2, self.q3, self.q4,
                             self.q5, self.q6, self.k, horizon, steps)

    def linearization(self, u: ArrayLike, q2: float,
                      T: float | None = None) -> tuple[NDArray[np.float64], Vector]:
        """Exact A = dPhi_T/du (3x3) and B = dPhi_T/dq2 from the variational equations
        (scipy's DOP853 at rtol 1e-13: an integrator independent of :meth:`time_T_map`)."""

        def rhs(_t: float, w: Vector) -> Vector:
            state, sens = w[:3], w[3:].reshape(3, 4)
            jac = self.jacobian(state, q2)
            forcing = np.zeros((3, 4))
            forcing[:, 3] = self.rate_dq2(state)
            return np.concatenate([self.rate(state, q2), (jac @ sens + forcing).ravel()])

        start = np.concatenate([np.asarray(u, dtype=np.float64),
                                np.hstack([np.eye(3), np.zeros((3, 1))]).ravel()])
        horizon = self.T if T is None else T
        solution = solve_ivp(rhs, (0.0, horizon), start, method="DOP853", rtol=1e-13,
                             atol=1e-15)
        if not solution.success:
            raise RuntimeError(f"ODE integration failed: {solution.message}")
        sens = solution.y[3:, -1].reshape(3, 4)
        return sens[:, :3], sens[:, 3]


@attrs.frozen
class CoOxidationODE(CoOxidationKinetics):
    """Mean-field CO oxidation with a buffer species (deterministic)."""

    stochastic = False
    realizations = 1

    def lift(self, x: Vector, p: float, rng: np.random.Generator) -> Vector:
        return check_coverages(x).copy()

    def evolve(self, state: Vector, p: float, horizon: float,
               rng: np.random.Generator) -> Vector:
        return self.time_T_map(state, p, horizon)

    def restrict(self, state: Vector) -> Vector:
        return state
