"""SIS epidemic among N individuals, i of them infected.

Infection beta i (N - i) / N (i -> i + 1), recovery gamma i (i -> i - 1). Mean field:
d(y)/dt = beta y (1 - y) - gamma y for the infected fraction y = i / N.
"""

from __future__ import annotations

import math

import attrs
import numpy as np

from coarseframe.params import bounded


@attrs.frozen
class SIS:
    """Stochastic SIS epidemic (Gillespie direct method); beta is the bifurcation parameter."""

    beta: float = bounded(2.0, 0.0, math.inf, doc="infection rate")
    gamma: float = bounded(1.0, 0.0, math.inf, doc="recovery rate")
    population: int = bounded(1000, 1, math.inf, integer=True, doc="number of individuals N")
    realizations: int = bounded(50, 1, math.inf, integer=True, doc="ensemble size")
    T: float = bounded(0.5, 0.0, math.inf, lo_open=True, doc="horizon of one coarse step")

    coarse_names = ("infected",)
    coarse_bounds = ((0.0, 1.0),)
    parameter = "beta"
    parameter_bounds = (0.0, math.inf)
    stochastic = True

    @property
    def parameter_default(self) -> float:
        return self.beta

    @property
    def horizon(self) -> float:
        return self.T

    def lift(self, x: np.ndarray, p: float, rng: np.random.Generator) -> int:
        return round(float(x[0]) * self.population)

    def evolve(self, state: int, p: float, horizon: float, rng: np.random.Generator) -> int:
        i, n, t = state, self.population, 0.0
        while i > 0:
            infection = p * i * (n - i) / n
            total = infection + self.gamma * i
            t += rng.exponential(1.0 / total)
            if t > horizon:
                break
            i += 1 if rng.random() * total < infection else -1
        return i

    def restrict(self, state: int) -> np.ndarray:
        return np.array([state / self.population])


def mean_field(x: np.ndarray, beta: float, gamma: float = 1.0, horizon: float = 0.5) -> np.ndarray:
    """Exact solution of the logistic mean-field equation over ``horizon``."""
    y0, r = float(x[0]), beta - gamma
    if r == 0:
        return np.array([y0 / (1 + beta * y0 * horizon)])
    capacity = r / beta
    growth = math.exp(r * horizon)
    return np.array([capacity * y0 * growth / (capacity + y0 * (growth - 1))])
