"""Well-mixed lattice of ``sites`` sites N: n_O hold O, n_CO hold CO, n_B the buffer, and
V = N - n_O - n_CO - n_B are vacant.

Events (propensities), a pair being two distinct sites drawn at random (probability
n_a n_b / (N (N - 1)) that they hold a and b):

==========================  ==============================  =====================
O2 adsorption               q1 N V (V - 1) / (N (N - 1))     n_O += 2
O2 desorption               q5 N n_O (n_O - 1) / (N (N - 1)) n_O -= 2
CO adsorption               q2 V                             n_CO += 1
CO desorption               q6 n_CO                          n_CO -= 1
CO + O reaction             q3 N n_O n_CO / (N (N - 1))      n_O -= 1, n_CO -= 1
buffer adsorption           q4 V                             n_B += 1
buffer desorption           k q4 n_B                         n_B -= 1
==========================  ==============================  =====================

Per site and unit time these are the rates of the mean-field equations of
:mod:`coarseframe_co_oxidation_ode` (pairs up to O(1/N)), which is its limit as N grows.
"""

from __future__ import annotations

import math

import attrs
import numba
import numpy as np
from numpy.typing import NDArray

from coarseframe.params import bounded
from coarseframe_co_oxidation_ode import CoOxidationKinetics
from coarseframe_co_oxidation_ode.model import check_coverages


@numba.njit(nogil=True, cache=True)
def ssa_direct(counts: NDArray[np.int64], sites: int, q1: float, q2: float, q3: float,
               q4: float, q5: float, q6: float, k: float, horizon: float,
               rng: np.random.Generator) -> int:
    """Exact SSA over ``horizon`` from ``counts`` = (n_O, n_CO, n_B), updated in place;
    returns the number of events."""
    n_o, n_co, n_b = counts[0], counts[1], counts[2]
    pair = 1.0 / (sites - 1) if sites > 1 else 0.0
    t = 0.0
    events = 0
    while True:
        vacant = sites - n_o - n_co - n_b
        a1 = q1 * vacant * (vacant - 1) * pair
        a2 = a1 + q5 * n_o * (n_o - 1) * pair
        a3 = a2 + q2 * vacant
        a4 = a3 + q6 * n_co
        a5 = a4 + q3 * n_o * n_co * pair
        a6 = a5 + q4 * vacant
        total = a6 + k * q4 * n_b
        if total <= 0.0:
            break
        t += rng.standard_exponential() / total
        if t > horizon:
            break
        r = rng.random() * total
        if r < a1:
            n_o += 2
        elif r < a2:
            n_o -= 2
        elif r < a3:
            n_co += 1
        elif r < a4:
            n_co -= 1
        elif r < a5:
            n_o -= 1
            n_co -= 1
        elif r < a6:
            n_b += 1
        else:
            n_b -= 1
        events += 1
    counts[0], counts[1], counts[2] = n_o, n_co, n_b
    return events


def lattice_counts(x: NDArray[np.float64], sites: int) -> NDArray[np.int64]:
    """Site counts nearest ``x`` * N that fit the lattice: rounded, and where rounding up
    left more occupied sites than N, the count rounded up most goes down by one."""
    target = check_coverages(x) * sites
    counts = np.rint(target).astype(np.int64)
    while counts.sum() > sites:
        counts[int(np.argmax(counts - target))] -= 1
    return counts


@attrs.frozen
class CoOxidationKMC(CoOxidationKinetics):
    """Kinetic Monte Carlo of CO oxidation with a buffer on a well-mixed lattice (exact
    Gillespie SSA, direct method)."""

    sites: int = bounded(400_000, 2, math.inf, integer=True,
                         doc="lattice sites N (400000: a coarse step has the standard errors, "
                             "1e-4, and the events, 4e7, of the NO paper-scale one)")
    realizations: int = bounded(100, 1, math.inf, integer=True, doc="ensemble size N_run")

    stochastic = True
    reference_model = "co-oxidation-ode"
    """Its mean-field limit, overlaid on figures."""

    def lift(self, x: NDArray[np.float64], p: float,
             rng: np.random.Generator) -> NDArray[np.int64]:
        """(n_O, n_CO, n_B) = the coverages times N, rounded onto the lattice."""
        return lattice_counts(x, self.sites)

    def evolve_counted(self, state: NDArray[np.int64], p: float, horizon: float,
                       rng: np.random.Generator) -> tuple[NDArray[np.int64], int]:
        """The state after ``horizon`` and the number of events simulated on the way."""
        counts = state.copy()
        events = ssa_direct(counts, self.sites, self.q1, p, self.q3, self.q4, self.q5, self.q6,
                            self.k, horizon, rng)
        return counts, int(events)

    def evolve(self, state: NDArray[np.int64], p: float, horizon: float,
               rng: np.random.Generator) -> NDArray[np.int64]:
        return self.evolve_counted(state, p, horizon, rng)[0]

    def restrict(self, state: NDArray[np.int64]) -> NDArray[np.float64]:
        return state / self.sites
