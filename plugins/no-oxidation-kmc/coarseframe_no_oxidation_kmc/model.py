"""Well-mixed lattice of ``sites`` sites, ``n`` of them holding NO.

Events (rates): adsorption alpha (N - n), n -> n + 1; desorption gamma n, n -> n - 1;
reaction kr n (1 - n/N)^2 (an NO site meets two vacant sites), n -> n - 1. Its mean-field
limit is equation (7). Desorption and reaction both remove one NO, so the direct method only
needs the total up and down rates: one exponential and one uniform per event.
"""

from __future__ import annotations

import math

import attrs
import numba
import numpy as np
from numpy.typing import NDArray

from coarseframe.params import bounded
from coarseframe_no_oxidation_ode import NoOxidationKinetics


@numba.njit(nogil=True, cache=True)
def ssa_direct(n: int, sites: int, alpha: float, gamma: float, kr: float, horizon: float,
               rng: np.random.Generator) -> tuple[int, int]:
    """Exact SSA from ``n`` occupied sites over ``horizon``; returns (n, number of events)."""
    t = 0.0
    events = 0
    inv_sites = 1.0 / sites
    while True:
        vacant = 1.0 - n * inv_sites
        up = alpha * (sites - n)
        total = up + gamma * n + kr * n * vacant * vacant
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
class NoOxidationKMC(NoOxidationKinetics):
    """Kinetic Monte Carlo of NO oxidation on a well-mixed lattice (exact Gillespie SSA)."""

    sites: int = bounded(800 * 800, 1, math.inf, integer=True, doc="lattice sites N (e.g. 800x800)")
    realizations: int = bounded(100, 1, math.inf, integer=True, doc="ensemble size N_run")

    stochastic = True
    reference_model = "no-oxidation-ode"
    """Its mean-field limit, overlaid on figures."""

    def lift(self, x: NDArray[np.float64], p: float, rng: np.random.Generator) -> int:
        """n = round(theta N) occupied sites."""
        return int(round(float(x[0]) * self.sites))

    def evolve_counted(self, state: int, p: float, horizon: float,
                       rng: np.random.Generator) -> tuple[int, int]:
        """The state after ``horizon`` and the number of events simulated on the way."""
        n, events = ssa_direct(state, self.sites, self.alpha, self.gamma, p, horizon, rng)
        return int(n), int(events)

    def evolve(self, state: int, p: float, horizon: float, rng: np.random.Generator) -> int:
        return self.evolve_counted(state, p, horizon, rng)[0]

    def restrict(self, state: int) -> NDArray[np.float64]:
        return np.array([state / self.sites])
