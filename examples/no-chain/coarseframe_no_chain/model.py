"""The NO chain's two timesteppers: the mean field (compiled RK4) and the exact SSA.

SSA: compartment i holds n_i NO on ``sites`` sites. Per compartment, adsorption alpha (S - n_i),
desorption gamma n_i, reaction kr n_i (1 - n_i/S)^2 (an NO meets two vacant sites, as in the
well-mixed KMC plugin), hopping D n_i (1 - n_j/S) to each neighbour j; the reservoir next to
compartment 1 has coverage theta_b: NO enter at D S theta_b (1 - n_1/S) and leave at
D n_1 (1 - theta_b). Gillespie's direct method over the compartments' total rates.
"""

from __future__ import annotations

import math

import attrs
import numba
import numpy as np

from coarseframe.params import bounded
from coarseframe_no_chain.kinetics import ChainKinetics, Vector, chain_rate

STEP_LIPSCHITZ = 0.005
"""RK4 steps with h L <= this, L = alpha + gamma + kr + 4 D bounding the Jacobian's norm on
[0, 1]^M: global error ~1e-13 (checked against DOP853 in the tests)."""


@numba.njit(cache=True)
def rk4_chain(theta0, alpha, gamma, kr, hop, boundary, horizon, steps):
    """Classical RK4 for the chain's mean field."""
    m = theta0.shape[0]
    y = theta0.copy()
    k1 = np.empty(m)
    k2 = np.empty(m)
    k3 = np.empty(m)
    k4 = np.empty(m)
    tmp = np.empty(m)
    h = horizon / steps
    for _ in range(steps):
        chain_rate(y, alpha, gamma, kr, hop, boundary, k1)
        for i in range(m):
            tmp[i] = y[i] + 0.5 * h * k1[i]
        chain_rate(tmp, alpha, gamma, kr, hop, boundary, k2)
        for i in range(m):
            tmp[i] = y[i] + 0.5 * h * k2[i]
        chain_rate(tmp, alpha, gamma, kr, hop, boundary, k3)
        for i in range(m):
            tmp[i] = y[i] + h * k3[i]
        chain_rate(tmp, alpha, gamma, kr, hop, boundary, k4)
        for i in range(m):
            y[i] += h * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]) / 6
    return y


@attrs.frozen
class NoChainODE(ChainKinetics):
    """NO oxidation in a chain of compartments with a reservoir boundary: mean field."""

    stochastic = False
    realizations = 1
    trace_range = (2.0, 8.0)
    """Both folds of the default chain (kr ~ 3.945 and ~ 4.404) inside."""

    def lift(self, x: Vector, p: float, rng: np.random.Generator) -> Vector:
        return np.array(x, dtype=np.float64)

    def evolve(self, state: Vector, p: float, horizon: float,
               rng: np.random.Generator) -> Vector:
        lipschitz = self.alpha + self.gamma + abs(p) + 4 * self.hop
        steps = max(16, math.ceil(horizon * lipschitz / STEP_LIPSCHITZ))
        return rk4_chain(state, self.alpha, self.gamma, float(p), self.hop, self.boundary,
                         float(horizon), steps)

    def restrict(self, state: Vector) -> Vector:
        return state


@numba.njit(cache=True)
def _compartment_rate(n, i, sites, alpha, gamma, kr, hop, boundary):
    """Total event rate of compartment i (its channels are re-derived in ``ssa_chain``)."""
    m = n.shape[0]
    occupied = n[i]
    vacant = 1.0 - occupied / sites
    left_vacant = 1.0 - (boundary if i == 0 else n[i - 1] / sites)
    rate = alpha * (sites - occupied) + gamma * occupied + kr * occupied * vacant * vacant
    rate += hop * occupied * left_vacant
    if i < m - 1:
        rate += hop * occupied * (1.0 - n[i + 1] / sites)
    if i == 0:
        rate += hop * sites * boundary * vacant
    return rate


@numba.njit(nogil=True, cache=True)
def ssa_chain(n, sites, alpha, gamma, kr, hop, boundary, horizon, rng):
    """Exact SSA (direct method) of the chain over ``horizon``, ``n`` updated in place;
    returns the number of events."""
    m = n.shape[0]
    rates = np.empty(m)
    for i in range(m):
        rates[i] = _compartment_rate(n, i, sites, alpha, gamma, kr, hop, boundary)
    t = 0.0
    events = 0
    while True:
        total = 0.0
        for i in range(m):
            total += rates[i]
        if total <= 0.0:
            break
        t += rng.standard_exponential() / total
        if t > horizon:
            break
        target = rng.random() * total
        i = 0
        while i < m - 1 and target >= rates[i]:
            target -= rates[i]
            i += 1
        occupied = n[i]
        vacant = 1.0 - occupied / sites
        # channels of compartment i, in a fixed order
        target -= alpha * (sites - occupied)
        if target < 0.0:
            n[i] += 1
        else:
            target -= gamma * occupied + kr * occupied * vacant * vacant
            if target < 0.0:
                n[i] -= 1
            else:
                left_vacant = 1.0 - (boundary if i == 0 else n[i - 1] / sites)
                target -= hop * occupied * left_vacant
                if target < 0.0:
                    n[i] -= 1
                    if i > 0:
                        n[i - 1] += 1
                elif i < m - 1 and target - hop * occupied * (1.0 - n[i + 1] / sites) < 0.0:
                    n[i] -= 1
                    n[i + 1] += 1
                else:  # inflow from the reservoir (i == 0), or rounding at the last channel
                    if i == 0:
                        n[0] += 1
                    else:
                        n[i] -= 1
                        n[i + 1 if i < m - 1 else i - 1] += 1
        for j in range(max(0, i - 2), min(m, i + 3)):
            rates[j] = _compartment_rate(n, j, sites, alpha, gamma, kr, hop, boundary)
        events += 1
    return events


@attrs.frozen
class NoChainSSA(ChainKinetics):
    """NO oxidation in a chain of compartments with a reservoir boundary: exact SSA."""

    sites: int = bounded(2500, 1, math.inf, integer=True, doc="sites S per compartment")
    realizations: int = bounded(100, 1, math.inf, integer=True, doc="ensemble size N_run")

    stochastic = True
    reference_model = "no-chain-ode"
    """Its mean field (S -> inf)."""
    trace_range = (2.0, 8.0)

    def lift(self, x: Vector, p: float, rng: np.random.Generator) -> np.ndarray:
        return np.rint(np.asarray(x, dtype=np.float64) * self.sites).astype(np.int64)

    def evolve_counted(self, state: np.ndarray, p: float, horizon: float,
                       rng: np.random.Generator) -> tuple[np.ndarray, int]:
        """The state after ``horizon`` and the number of events simulated on the way."""
        n = state.copy()
        events = ssa_chain(n, self.sites, self.alpha, self.gamma, float(p), self.hop,
                           self.boundary, float(horizon), rng)
        return n, int(events)

    def evolve(self, state: np.ndarray, p: float, horizon: float,
               rng: np.random.Generator) -> np.ndarray:
        return self.evolve_counted(state, p, horizon, rng)[0]

    def restrict(self, state: np.ndarray) -> Vector:
        return state / self.sites
