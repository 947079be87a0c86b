"""Small models written from docs/writing-a-plugin.md, not developed on: deterministic ones
with their special points known in closed form, and a noisy cubic S-curve, traced with
default options by ``tests/test_exact_models.py`` and ``benchmarks/exact_models.py``.

The ODEs are integrated by classical RK4 with steps of at most ``dt``; its map has exactly
the ODE's steady states and folds (a zero eigenvalue of the ODE's Jacobian is a multiplier
1 of the map), while its Hopf points lie off the ODE's by O(dt^5) relative (|R(i w dt)| < 1
for RK4's stability function R), below 1e-7 here (measured: 7e-7 for Lorenz with dt =
0.01, whose steps are therefore 0.004).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import solve_banded
from scipy.optimize import brentq, fsolve


class Deterministic:
    """A deterministic timestepper whose microscopic state is the coarse one (subclasses
    give ``evolve`` and the coarse variables)."""

    stochastic = False
    realizations = 1

    def lift(self, x, p, rng):
        return np.array(x, dtype=float)

    def restrict(self, state):
        return state


class RK4Model(Deterministic):
    """Evolved by RK4 (subclasses give ``rate``)."""

    horizon = 0.5
    dt = 0.01

    def evolve(self, state, p, horizon, rng):
        steps = max(1, math.ceil(horizon / self.dt - 1e-9))
        h = horizon / steps
        y = np.array(state, dtype=float)
        with np.errstate(over="ignore", invalid="ignore"):  # a blow-up (inf, nan) is a failure
            for _ in range(steps):
                k1 = self.rate(y, p)
                k2 = self.rate(y + h / 2 * k1, p)
                k3 = self.rate(y + h / 2 * k2, p)
                k4 = self.rate(y + h * k3, p)
                y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return y


class Lorenz(RK4Model):
    """The Lorenz system (sigma = 10, beta = 8/3) in r: the branch C+ = (s, s, r - 1), s =
    sqrt(beta (r - 1)), loses stability at the subcritical Hopf point r = sigma (sigma + beta
    + 3) / (sigma - beta - 1), frequency sqrt(beta (sigma + r)). The middle of its box lies
    on the invariant z axis, whose points flow to the origin, a saddle for r > 1."""

    coarse_names = ("x", "y", "z")
    coarse_bounds = ((-50.0, 50.0), (-50.0, 50.0), (0.0, 100.0))
    parameter = "r"
    parameter_bounds = (0.0, 100.0)
    parameter_default = 2.0
    trace_range = (2.0, 30.0)
    horizon = 0.2
    dt = 0.004  # the Hopf frequency is near 10: RK4's modulus error (w dt)^6 / 144 per step
    sigma, beta = 10.0, 8.0 / 3.0

    def rate(self, s, r):
        x, y, z = s
        return np.array([self.sigma * (y - x), x * (r - z) - y, x * y - self.beta * z])

    def hopf(self) -> tuple[float, float]:
        """(r, angular frequency) of the Hopf point."""
        s, b = self.sigma, self.beta
        r = s * (s + b + 3) / (s - b - 1)
        return r, math.sqrt(b * (s + r))


class CSTR(RK4Model):
    """A first-order exothermic reaction in a cooled stirred tank (Uppal, Ray and Poore,
    dimensionless, infinite activation energy): conversion x1, temperature x2, Damköhler
    number Da. x1' = -x1 + Da (1 - x1) e^x2, x2' = -x2 + B Da (1 - x1) e^x2 - beta x2 with
    B = 14, beta = 2: an S-curve in Da with two folds and a Hopf point on its upper branch.
    At the middle of its box (x2 = 10) RK4 blows up."""

    coarse_names = ("conversion", "temperature")
    coarse_bounds = ((0.0, 1.0), (0.0, 20.0))
    parameter = "Da"
    parameter_bounds = (0.0, 1.0)
    parameter_default = 0.05
    trace_range = (0.05, 0.3)
    B, beta = 14.0, 2.0

    def rate(self, s, da):
        x1, x2 = s
        with np.errstate(over="ignore", invalid="ignore"):  # blowing up is its failure
            reaction = da * (1 - x1) * np.exp(x2)
        return np.array([-x1 + reaction, -x2 + self.B * reaction - self.beta * x2])

    def _da(self, x1: float) -> float:
        """The Damköhler number at which conversion x1 is steady (x2 = B x1 / (1 + beta))."""
        return x1 / ((1 - x1) * math.exp(self.B * x1 / (1 + self.beta)))

    def folds(self) -> list[float]:
        """Da at the folds: d ln Da / d x1 = 1 / (x1 (1 - x1)) - B / (1 + beta) = 0."""
        root = math.sqrt(1 - 4 * (1 + self.beta) / self.B)
        return [self._da((1 - root) / 2), self._da((1 + root) / 2)]

    def hopf(self) -> tuple[float, float]:
        """(Da, angular frequency) where the Jacobian's trace, -1/(1 - x1) - 1 - beta + B x1,
        vanishes on the upper branch, its determinant positive."""
        x1 = brentq(lambda c: -1 / (1 - c) - 1 - self.beta + self.B * c, 0.7, 0.99)
        det = (1 + self.beta - self.B * x1) / (1 - x1) + self.B * x1 / (1 - x1) * x1
        return self._da(x1), math.sqrt(det)


class Selkov(RK4Model):
    """Sel'kov's glycolysis model x' = -x + a y + x^2 y, y' = b - a y - x^2 y (a = 0.08) in
    b: the steady state (b, b / (a + b^2)) is unstable between two Hopf points, b^2 = (1 - 2a
    -+ sqrt(1 - 8a)) / 2, frequency sqrt(a + b^2). Its slowest mode decays as e^(-0.12 t) at
    b = 0.1: simulation from the middle of the box does not settle in 200 steps."""

    coarse_names = ("x", "y")
    coarse_bounds = ((0.0, 10.0), (0.0, 10.0))
    parameter = "b"
    parameter_bounds = (0.01, 3.0)
    parameter_default = 0.1
    trace_range = (0.1, 1.5)
    a = 0.08

    def rate(self, s, b):
        x, y = s
        return np.array([-x + self.a * y + x * x * y, b - self.a * y - x * x * y])

    def hopf(self) -> list[tuple[float, float]]:
        root = math.sqrt(1 - 8 * self.a)
        values = [math.sqrt((1 - 2 * self.a + sign * root) / 2) for sign in (-1, 1)]
        return [(b, math.sqrt(self.a + b * b)) for b in values]


class Henon(Deterministic):
    """The Hénon map x' = 1 - a x^2 + y, y' = b x (b = 0.3), one iterate per coarse step: its
    fixed points are born in a fold at a = -(1 - b)^2 / 4 and the stable one period-doubles
    (a multiplier crosses -1) at a = 3 (1 - b)^2 / 4."""

    horizon = 1.0
    coarse_names = ("x", "y")
    coarse_bounds = ((-5.0, 5.0), (-5.0, 5.0))
    parameter = "a"
    parameter_bounds = (-1.0, 1.0)
    parameter_default = 0.0
    trace_range = (-0.2, 0.5)
    b = 0.3

    def evolve(self, state, a, horizon, rng):
        x, y = state
        for _ in range(max(1, round(horizon / self.horizon))):
            x, y = 1 - a * x * x + y, self.b * x
        return np.array([x, y])

    def fixed_point(self, a: float) -> np.ndarray:
        """The fixed point that is stable for small a > 0."""
        x = (-(1 - self.b) + math.sqrt((1 - self.b) ** 2 + 4 * a)) / (2 * a) if a else \
            1 / (1 - self.b)
        return np.array([x, self.b * x])

    def fold(self) -> float:
        return -((1 - self.b) ** 2) / 4

    def flip(self) -> float:
        return 3 * (1 - self.b) ** 2 / 4


class ScaledCubic(RK4Model):
    """The cubic normal form u' = q + u - u^3 in other units: x = 1e4 u, p = 1e-3 q. Folds at
    p = -+2e-3 / (3 sqrt 3); the same diagram as the unit cubic, point for point, if step
    control is scale-free."""

    coarse_names = ("x",)
    coarse_bounds = ((-3e4, 3e4),)
    parameter = "p"
    parameter_bounds = (-1e-3, 1e-3)
    parameter_default = -1e-3
    trace_range = (-1e-3, 1e-3)
    X, P = 1e4, 1e-3

    def rate(self, y, p):
        u, q = y / self.X, p / self.P
        return self.X * (q + u - u**3)

    def folds(self) -> list[float]:
        return [self.P * 2 / (3 * math.sqrt(3)), -self.P * 2 / (3 * math.sqrt(3))]


class Bratu(Deterministic):
    """The Bratu problem u_t = u_xx + lam e^u on (0, 1), u = 0 at both ends, on m interior
    grid points, by semi-implicit Euler steps (I - dt L) u' = u + dt lam e^u: its fixed
    points are the discrete problem's steady states exactly. One fold, near the continuous
    problem's lam = 3.5138; the upper branch returns to small lam with max u growing."""

    parameter = "lam"
    parameter_bounds = (0.0, 10.0)
    parameter_default = 1.0
    trace_range = (0.5, 4.0)
    horizon = 0.05
    dt = 0.005

    def __init__(self, m: int = 40):
        self.m = m
        self.coarse_names = tuple(f"u{i}" for i in range(m))
        self.coarse_bounds = ((-1.0, 30.0),) * m
        self.h2 = 1.0 / (m + 1) ** 2
        r = self.dt / self.h2
        self.banded = np.zeros((3, m))
        self.banded[0, 1:] = self.banded[2, :-1] = -r
        self.banded[1] = 1 + 2 * r

    def evolve(self, u, lam, horizon, rng):
        with np.errstate(over="ignore"):  # from the box's middle e^u overflows: inf is
            for _ in range(max(1, math.ceil(horizon / self.dt - 1e-9))):  # a failure
                u = solve_banded((1, 1), self.banded, u + self.dt * lam * np.exp(u))
        return u

    def residual(self, u: np.ndarray, lam: float) -> np.ndarray:
        """u_xx + lam e^u on the grid."""
        padded = np.concatenate([[0.0], u, [0.0]])
        return (padded[:-2] - 2 * u + padded[2:]) / self.h2 + lam * np.exp(u)

    def fold(self) -> float:
        """lam at the fold, from the extended system F = 0, F_u v = 0, |v| = 1."""
        m = self.m

        def extended(z):
            u, lam, v = z[:m], z[m], z[m + 1:]
            padded = np.concatenate([[0.0], v, [0.0]])
            jv = (padded[:-2] - 2 * v + padded[2:]) / self.h2 + lam * np.exp(u) * v
            return np.concatenate([self.residual(u, lam), jv, [v @ v - 1]])

        mode = np.sin(np.pi * np.arange(1, m + 1) / (m + 1))
        guess = np.concatenate([1.4 * mode, [3.5], mode / np.linalg.norm(mode)])
        return float(fsolve(extended, guess, xtol=1e-13)[m])


class BrusselatorChain(RK4Model):
    """The Brusselator u' = a - (b + 1) u + u^2 v + Du u'', v' = b u - u^2 v + Dv v'' on N
    cells with no-flux ends (m = 2N: the slow subspace), by classical RK4: its uniform state
    (a, b / a) loses stability to the uniform oscillation at b = 1 + a^2 (frequency a), and
    to a Turing mode at :meth:`turing`, neither of which p, acting on every cell alike, can
    hold once it is unstable (spatial modes, and the oscillation beside them)."""

    a, Du, Dv, cells = 1.0, 0.01, 0.02, 32
    parameter = "b"
    parameter_bounds = (0.0, 10.0)
    parameter_default = 1.0
    trace_range = (1.0, 3.0)
    horizon = 0.5
    dt = 0.01

    @property
    def coarse_names(self) -> tuple[str, ...]:
        return (*(f"u{i}" for i in range(self.cells)), *(f"v{i}" for i in range(self.cells)))

    @property
    def coarse_bounds(self) -> tuple[tuple[float, float], ...]:
        return ((0.0, 20.0),) * (2 * self.cells)

    def rate(self, y: np.ndarray, b: float) -> np.ndarray:
        u, v = y[:self.cells], y[self.cells:]
        padded = np.pad(y.reshape(2, -1), ((0, 0), (1, 1)), mode="edge")
        lap = (padded[:, 2:] - 2 * padded[:, 1:-1] + padded[:, :-2]) * self.cells**2
        return np.concatenate([self.a - (b + 1) * u + u * u * v + self.Du * lap[0],
                               b * u - u * u * v + self.Dv * lap[1]])

    def hopf(self, upto: float) -> list[tuple[float, float]]:
        """(b, angular frequency) of the Hopf points up to ``upto``: where the trace of
        J - diag(Du, Dv) lambda_n vanishes for a cosine mode n >= 0 (eigenvalue -lambda_n),
        b = 1 + a^2 + (Du + Dv) lambda_n, with a positive determinant, the frequency's
        square: a^2 b - (a^2 + Dv lambda_n)^2."""
        found = []
        for n in range(self.cells):
            lam = (2 - 2 * math.cos(n * math.pi / self.cells)) * self.cells**2
            b = 1 + self.a**2 + (self.Du + self.Dv) * lam
            square = self.a**2 * b - (self.a**2 + self.Dv * lam) ** 2
            if b <= upto and square > 0:
                found.append((b, math.sqrt(square)))
        return found

    def turing(self) -> float:
        """The least b at which det(J - lambda_n D) of a cosine mode n >= 1 of the cells'
        Laplacian (eigenvalue -lambda_n) vanishes: a real eigenvalue crosses 0."""
        def det(b: float, n: int) -> float:
            lam = (2 - 2 * math.cos(n * math.pi / self.cells)) * self.cells**2
            return ((b - 1 - self.Du * lam) * (-self.a**2 - self.Dv * lam)
                    + b * self.a**2)

        grid = np.linspace(1.0, 5.0, 401)
        return min(brentq(det, lo, hi, args=(n,)) for n in range(1, self.cells)
                   for lo, hi in zip(grid[:-1], grid[1:], strict=True)
                   if det(lo, n) * det(hi, n) < 0)


class ChafeeInfante(Bratu):
    """The Chafee-Infante problem u_t = u_xx + lam (u - u^3) on (0, 1), u = 0 at both ends,
    on m interior grid points by semi-implicit Euler steps: the trivial branch u = 0 has a
    branch point (a pitchfork) wherever lam is an eigenvalue of minus the grid Laplacian,
    where a real multiplier crosses 1; the trace's steps along the straight branch grow to
    take two at once."""

    parameter_bounds = (0.0, 200.0)
    parameter_default = 0.0
    trace_range = (0.0, 100.0)

    def __init__(self, m: int = 30):
        super().__init__(m)
        self.coarse_bounds = ((-3.0, 3.0),) * m

    def evolve(self, u, lam, horizon, rng):
        for _ in range(max(1, math.ceil(horizon / self.dt - 1e-9))):
            u = solve_banded((1, 1), self.banded, u + self.dt * lam * (u - u**3))
        return u

    def branch_points(self, upto: float) -> list[float]:
        """lam at the trivial branch's branch points up to ``upto``."""
        k = np.arange(1, self.m + 1)
        values = 4 / self.h2 * np.sin(k * np.pi / (2 * (self.m + 1))) ** 2
        return [float(v) for v in values if v <= upto]


class DimensionalCSTR(RK4Model):
    """An exothermic stirred tank in its own units (Seborg's example): concentration C in
    mol/L (0-1), temperature T in K (300-500), the coolant's temperature Tc in K the
    parameter; C' = q (Cf - C) - k(T) C, T' = q (Tf - T) + beta k(T) C + gamma (Tc - T),
    k(T) = k0 exp(-E/T). An S-curve in Tc with two folds and a Hopf point on its upper
    branch, from the extended systems det J = 0 and tr J = 0 (scipy)."""

    coarse_names = ("C", "T")
    coarse_bounds = ((0.0, 1.0), (250.0, 600.0))
    parameter = "Tc"
    parameter_bounds = (250.0, 350.0)
    parameter_default = 280.0
    trace_range = (280.0, 320.0)
    horizon = 0.5
    dt = 0.005
    q, Cf, Tf, k0, E = 1.0, 1.0, 350.0, 7.2e10, 8750.0
    beta, gamma = 5e4 / (1000 * 0.239), 5e4 / (100 * 1000 * 0.239)

    def rate(self, y, Tc):
        C, T = y
        with np.errstate(over="ignore", invalid="ignore"):  # blowing up is its failure
            r = self.k0 * np.exp(-self.E / T) * C
            return np.array([self.q * (self.Cf - C) - r,
                             self.q * (self.Tf - T) + self.beta * r + self.gamma * (Tc - T)])

    def jacobian(self, C: float, T: float) -> np.ndarray:
        k = self.k0 * math.exp(-self.E / T)
        dk = k * self.E / T**2
        return np.array([[-self.q - k, -dk * C],
                         [self.beta * k, -self.q + self.beta * dk * C - self.gamma]])

    def _solved(self, test, guess) -> np.ndarray:
        def extended(z):
            return [*self.rate(z[:2], z[2]), test(self.jacobian(z[0], z[1]))]
        z = fsolve(extended, guess, xtol=1e-13)
        if not np.allclose(extended(z), 0.0, atol=1e-8):
            raise RuntimeError(f"the extended system did not converge from {guess}")
        return z

    def folds(self) -> list[float]:
        return sorted(float(self._solved(np.linalg.det, guess)[2])
                      for guess in ([0.1, 400.0, 300.0], [0.9, 320.0, 310.0]))

    def hopf(self) -> tuple[float, float]:
        """(Tc, angular frequency) of the Hopf point."""
        C, T, Tc = self._solved(np.trace, [0.3, 380.0, 306.0])
        return float(Tc), math.sqrt(np.linalg.det(self.jacobian(C, T)))


class Quintic(RK4Model):
    """x' = p - (x^5 - 5 x^3 + 4 x) / 4: a branch with four folds, where x^2 = (15 +-
    sqrt(145)) / 10, traced over two stable and two unstable stretches between them."""

    coarse_names = ("x",)
    coarse_bounds = ((-3.0, 3.0),)
    parameter = "p"
    parameter_bounds = (-3.0, 3.0)
    parameter_default = -1.5
    trace_range = (-1.5, 1.5)

    @staticmethod
    def _g(x: float) -> float:
        return (x**5 - 5 * x**3 + 4 * x) / 4

    def rate(self, y, p):
        return np.array([p - self._g(y[0])])

    def folds(self) -> list[float]:
        roots = [math.sqrt((15 + s * math.sqrt(145)) / 10) for s in (1, -1)]
        return sorted(self._g(sign * x) for x in roots for sign in (1, -1))


class PredatorPrey(RK4Model):
    """Rosenzweig and MacArthur's predator and prey: N' = N (1 - N / K) - f(N) P,
    P' = f(N) P - P / 2, f(N) = N / (1 + N), in the prey's carrying capacity K. Its
    predator-free branch (K, 0) lies on the predator's bound 0; the predator invades at the
    transcritical point K = 1 (f(K) = 1/2), where that branch's multiplier e^((f(K) - 1/2) T)
    crosses 1, and the coexistence branch N = 1 loses stability at a Hopf point, K = 3."""

    coarse_names = ("prey", "predator")
    coarse_bounds = ((0.0, 10.0), (0.0, 10.0))
    parameter = "K"
    parameter_bounds = (0.1, 20.0)
    parameter_default = 0.5
    trace_range = (0.5, 5.0)

    def rate(self, s, K):
        N, P = s
        eaten = N / (1 + N) * P
        return np.array([N * (1 - N / K) - eaten, eaten - P / 2])

    def transcritical(self) -> float:
        """K where the predator-free state (K, 0) meets the coexistence branch N = 1."""
        return 1.0


class Transcritical(RK4Model):
    """x' = r x - x^2 in a box whose lower bound is the branch x = 0: the branch x = r, traced
    down from r = 0.5, meets the bound at the transcritical point r = 0 and runs out of the
    box below it."""

    coarse_names = ("x",)
    coarse_bounds = ((0.0, 2.0),)
    parameter = "r"
    parameter_bounds = (-1.0, 2.0)
    parameter_default = 0.5
    trace_range = (-0.5, 1.0)

    def rate(self, s, r):
        return np.array([r * s[0] - s[0] ** 2])


class SIRVital(RK4Model):
    """An SIR epidemic with births and deaths (rate 1/5; recovery 4/5), R dropped: S' = 1/5 -
    R0 S I - S / 5, I' = R0 S I - I. Its disease-free state (1, 0) is a corner of the box
    (S on its upper bound, I on its lower); the endemic branch (1/R0, (1 - 1/R0) / 5) meets
    it at the transcritical point R0 = 1."""

    coarse_names = ("S", "I")
    coarse_bounds = ((0.0, 1.0), (0.0, 1.0))
    parameter = "R0"
    parameter_bounds = (0.0, 10.0)
    parameter_default = 0.5
    trace_range = (0.5, 3.0)

    def rate(self, s, r0):
        S, I = s
        return np.array([0.2 - r0 * S * I - 0.2 * S, r0 * S * I - I])


class BranchPointBesideFold(RK4Model):
    """x' = p - x^2, y' = (c - x) y - y^3 (c = 0.05) on y = 0, traced down from p = 1 along
    x = sqrt(p): the y mode crosses 1 at the branch point p = c^2 = 0.0025 (a pitchfork of
    the symmetry y -> -y), the x mode at the fold p = 0, both in one step."""

    coarse_names = ("x", "y")
    coarse_bounds = ((-2.0, 2.0), (-1.0, 1.0))
    parameter = "p"
    parameter_bounds = (-1.0, 2.0)
    parameter_default = 1.0
    trace_range = (-0.5, 1.0)
    c = 0.05

    def rate(self, s, p):
        x, y = s
        return np.array([p - x * x, (self.c - x) * y - y**3])


class NodeFocusNode(RK4Model):
    """x' = J(p) x - |x|^2 x, J = [[p, 1], [p^2 - D^2, p]] (D = 0.1): eigenvalues
    p +- sqrt(p^2 - D^2) at the steady state 0, a stable node for p < -D, a focus between
    and an unstable node for p > D; a Hopf point at p = 0 of frequency D, between two
    collisions on the real axis (at -D inside the circle, at D outside it), which a step
    across all three sees only as two real multipliers crossing 1."""

    coarse_names = ("x", "y")
    coarse_bounds = ((-2.0, 2.0), (-2.0, 2.0))
    parameter = "p"
    parameter_bounds = (-2.0, 2.0)
    parameter_default = -1.0
    trace_range = (-1.0, 1.0)
    D = 0.1

    def rate(self, s, p):
        x, y = s
        r2 = x * x + y * y
        return np.array([p * x + y - r2 * x, (p * p - self.D**2) * x + p * y - r2 * y])


class FitzHughNagumo(RK4Model):
    """FitzHugh-Nagumo with a fast voltage: v' = (v - v^3/3 - w + I) / eps, w' = v + 0.7 -
    0.8 w (eps = 0.01), in the applied current I. Its one steady state loses stability at a
    Hopf point and regains it at another, where v = -+sqrt(1 - 0.8 eps) (tr J = 0), both of
    frequency sqrt((1 - 0.64 eps) / eps); between them a node either side of each. The fast
    rate, up to 1/eps, sets RK4's step and a horizon short enough that |mu| stays moderate."""

    coarse_names = ("v", "w")
    coarse_bounds = ((-3.0, 3.0), (-2.0, 4.0))
    parameter = "I"
    parameter_bounds = (-1.0, 3.0)
    parameter_default = 0.0
    trace_range = (0.0, 1.8)
    horizon = 0.05
    dt = 0.002
    eps, a, b = 0.01, 0.7, 0.8

    def rate(self, s, current):
        v, w = s
        return np.array([(v - v**3 / 3 - w + current) / self.eps, v + self.a - self.b * w])

    def hopf(self) -> list[tuple[float, float]]:
        """(I, angular frequency) of the two Hopf points."""
        points = []
        for sign in (-1, 1):
            v = sign * math.sqrt(1 - self.b * self.eps)
            w = (v + self.a) / self.b
            points.append((w - v + v**3 / 3, math.sqrt((1 - self.b**2 * self.eps) / self.eps)))
        return points


class DelayedLogistic(Deterministic):
    """The delayed logistic map x' = a x (1 - y), y' = x, one iterate per coarse step: its
    fixed point 1 - 1/a loses stability at a Neimark-Sacker point, a = 2, the multipliers
    e^(+-i pi/3) (a Hopf point of a map; frequency pi/3 per iterate). From the middle of
    its box, (1, 1), the map lands on the origin, a saddle, in two iterates."""

    coarse_names = ("x", "y")
    coarse_bounds = ((0.0, 2.0), (0.0, 2.0))
    parameter = "a"
    parameter_bounds = (1.01, 3.0)
    parameter_default = 1.5
    trace_range = (1.5, 2.2)
    horizon = 1.0

    def evolve(self, state, a, horizon, rng):
        x, y = state
        for _ in range(max(1, round(horizon / self.horizon))):
            x, y = a * x * (1 - y), x
        return np.array([x, y])

    def fixed_point(self, a: float) -> np.ndarray:
        return np.full(2, 1 - 1 / a)


class TinyCubic(RK4Model):
    """The cubic normal form u' = q + u - u^3 in units of 1e-6 (x = 1e-6 u, the box its
    natural one, +-3e-6) with p = q: folds at p = -+2 / (3 sqrt 3)."""

    coarse_names = ("x",)
    coarse_bounds = ((-3e-6, 3e-6),)
    parameter = "p"
    parameter_bounds = (-1.0, 1.0)
    parameter_default = -1.0
    trace_range = (-1.0, 1.0)
    X = 1e-6

    def rate(self, y, p):
        u = y / self.X
        return self.X * (p + u - u**3)

    def folds(self) -> list[float]:
        return [2 / (3 * math.sqrt(3)), -2 / (3 * math.sqrt(3))]


class TwoScaleNoisyCubic:
    """The noisy cubic dy = (q + y - y^3) dt + 0.05 dW with a relaxing partner
    dw = 2 (y^2 - w) dt + 0.05 dW, seen as u = 1e-3 y and v = 1e3 w (each in its own box),
    p = 3e4 + 1e4 q: its folds are the cubic's, at p = 3e4 -+ 1e4 * 2 / (3 sqrt 3) for the
    mean field. v's relative noise sets a stochastic perturbation's relative step; u's box is
    6e-3 wide."""

    coarse_names = ("u", "v")
    coarse_bounds = ((-3e-3, 3e-3), (-1e3, 1e4))
    parameter = "p"
    parameter_bounds = (5e3, 5.5e4)
    parameter_default = 1e4
    trace_range = (1e4, 5e4)
    horizon = 0.5
    stochastic = True
    realizations = 100
    s, dt = 0.05, 0.01
    U, V, P0, P = 1e-3, 1e3, 3e4, 1e4

    def lift(self, x, p, rng):
        return np.array([x[0] / self.U, x[1] / self.V])

    def evolve(self, state, p, horizon, rng):
        y, w = state
        q = (p - self.P0) / self.P
        steps = max(1, math.ceil(horizon / self.dt - 1e-9))
        h = horizon / steps
        for _ in range(steps):
            dy, dw = self.s * math.sqrt(h) * rng.standard_normal(2)
            y, w = y + h * (q + y - y**3) + dy, w + h * 2 * (y * y - w) + dw
        return np.array([y, w])

    def restrict(self, state):
        return np.array([self.U * state[0], self.V * state[1]])

    def folds(self) -> list[float]:
        return [self.P0 + self.P * 2 / (3 * math.sqrt(3)),
                self.P0 - self.P * 2 / (3 * math.sqrt(3))]


class Conserved(RK4Model):
    """x <-> y with a cubic autocatalysis, r = p y - x - x^3 + 1.5 x^2 y, x' = r, y' = -r:
    x + y is conserved, and a new user gives both as coarse variables. Its steady states
    are not isolated (a line of them for each p), every multiplier set has a 1, and no
    branch direction is defined."""

    coarse_names = ("x", "y")
    coarse_bounds = ((0.0, 2.0), (0.0, 2.0))
    parameter = "p"
    parameter_bounds = (0.0, 5.0)
    parameter_default = 0.5
    trace_range = (0.5, 3.0)

    def rate(self, s, p):
        x, y = s
        r = p * y - x - x**3 + 1.5 * x**2 * y
        return np.array([r, -r])


class NoisyConserved(Conserved):
    """:class:`Conserved` with noise that keeps x + y too (each realization moves x by
    N(0, 0.01^2) and y back by as much): the noisy estimate of A has its multiplier 1 to
    rounding."""

    stochastic = True
    realizations = 100

    def evolve(self, state, p, horizon, rng):
        moved = 0.01 * rng.standard_normal()
        return super().evolve(state, p, horizon, rng) + np.array([moved, -moved])


class NoisyCubic:
    """dx = (p + x - x^3) dt + s dW by Euler-Maruyama, an ensemble of paths: a stochastic
    S-curve whose parameter's bounds are its trace range, so the corrector's noisy iterates
    wander past the range's end near it."""

    coarse_names = ("x",)
    coarse_bounds = ((-3.0, 3.0),)
    parameter = "p"
    parameter_bounds = (-1.0, 1.0)
    parameter_default = 0.0
    trace_range = (-1.0, 1.0)
    horizon = 0.5
    stochastic = True
    realizations = 100
    s = 0.05
    dt = 0.01

    def lift(self, x, p, rng):
        return float(x[0])

    def evolve(self, y, p, horizon, rng):
        steps = max(1, math.ceil(horizon / self.dt - 1e-9))
        h = horizon / steps
        for _ in range(steps):
            y = y + h * (p + y - y**3) + self.s * math.sqrt(h) * rng.standard_normal()
        return y

    def restrict(self, y):
        return np.array([y])


class ChainBinomialSIS:
    """An SIS epidemic among N people by chain-binomial steps (infection rate beta, recovery
    rate 1): the disease-free state i = 0 is absorbing, its multiplier e^((beta - 1) T)
    crosses 1 at the transcritical point beta = 1, where the endemic branch i = 1 - 1/beta
    meets it."""

    coarse_names = ("i",)
    coarse_bounds = ((0.0, 1.0),)
    parameter = "beta"
    parameter_bounds = (0.0, 10.0)
    parameter_default = 2.0
    trace_range = (0.5, 4.0)
    horizon = 1.0
    stochastic = True
    realizations = 100
    N = 2000
    dt = 0.05

    def lift(self, x, p, rng):
        return int(round(x[0] * self.N))

    def evolve(self, infected, beta, horizon, rng):
        for _ in range(round(horizon / self.dt)):
            force = beta * infected / self.N
            new = rng.binomial(self.N - infected, 1 - math.exp(-force * self.dt))
            infected = infected + new - rng.binomial(infected, 1 - math.exp(-self.dt))
        return infected

    def restrict(self, infected):
        return np.array([infected / self.N])
