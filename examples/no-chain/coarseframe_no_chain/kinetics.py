"""NO oxidation (equation 7 of Siettos, Maroudas and Kevrekidis) in a chain of well-mixed
compartments 1..M with hopping between neighbours, compartment 1 touching a reservoir held at
coverage theta_b and compartment M closed (no flux):

    dtheta_i/dt = alpha (1 - theta_i) - gamma theta_i - kr (1 - theta_i)^2 theta_i
                  + D (theta_{i-1} - theta_i) + D (theta_{i+1} - theta_i),

theta_0 = theta_b, and no right neighbour for i = M. An NO hops into a vacant site of a
neighbour at rate D per NO and per neighbour; with that exclusion the net flux
D [theta_i (1 - theta_j) - theta_j (1 - theta_i)] = D (theta_i - theta_j) is exactly linear,
so this is the mean field of the exact SSA (``no-chain-ssa``), not an approximation of it
beyond the reaction term's 1/S corrections.
"""

from __future__ import annotations

import math

import attrs
import numba
import numpy as np
from numpy.typing import NDArray

from coarseframe.params import bounded

Vector = NDArray[np.float64]


@numba.njit(cache=True)
def chain_rate(theta, alpha, gamma, kr, hop, boundary, out):
    """Right-hand side of the chain (see the module docstring)."""
    m = theta.shape[0]
    for i in range(m):
        t = theta[i]
        left = boundary if i == 0 else theta[i - 1]
        value = alpha * (1 - t) - gamma * t - kr * (1 - t) * (1 - t) * t + hop * (left - t)
        if i < m - 1:
            value += hop * (theta[i + 1] - t)
        out[i] = value


@attrs.frozen
class ChainKinetics:
    """Parameters shared by the mean field and the SSA: the paper's alpha = 1, gamma = 0.01."""

    alpha: float = bounded(1.0, 0.0, math.inf, doc="adsorption rate constant")
    gamma: float = bounded(0.01, 0.0, math.inf, doc="desorption rate constant")
    kr: float = bounded(10.0, 0.0, 1e4, doc="reaction rate constant (bifurcation parameter)")
    hop: float = bounded(2.0, 0.0, math.inf, doc="hopping rate D per NO and neighbour")
    boundary: float = bounded(0.2, 0.0, 1.0, doc="coverage theta_b held in the reservoir")
    compartments: int = bounded(16, 1, 10_000, integer=True, doc="chain length M (= m)")
    T: float = bounded(0.5, 0.0, math.inf, lo_open=True, doc="horizon of one coarse step")

    parameter = "kr"
    parameter_bounds = (0.0, 1e4)

    @property
    def parameter_default(self) -> float:
        return self.kr

    @property
    def horizon(self) -> float:
        return self.T

    observable = "mean"
    """Tables and figures show the chain's mean coverage."""

    @property
    def coarse_names(self) -> tuple[str, ...]:
        return tuple(f"theta[{i}]" for i in range(1, self.compartments + 1))

    @property
    def coarse_bounds(self) -> tuple[tuple[float, float], ...]:
        return ((0.0, 1.0),) * self.compartments

    def rate(self, theta: Vector, kr: float) -> Vector:
        out = np.empty(len(theta))
        chain_rate(np.asarray(theta, dtype=np.float64), self.alpha, self.gamma, float(kr),
                   self.hop, self.boundary, out)
        return out
