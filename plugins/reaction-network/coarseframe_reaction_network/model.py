"""Any GillesPy2 or SBML reaction network as a coarse timestepper, and its mean field.

Coarse variables are chosen species as concentrations (counts / volume), the bifurcation
parameter any model parameter. Species not chosen start every coarse step from the model's
initial counts (initial concentrations for the mean field): the lift is the model's own
initial state with the chosen species set, so both timesteppers lift the same way.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import attrs
import numpy as np
from numpy.typing import NDArray
from scipy.integrate import solve_ivp

from coarseframe.errors import InputError, SimulatorError
from coarseframe.params import bounded
from coarseframe.results import Seed
from coarseframe_reaction_network.network import Network, from_gillespy2, load_model
from coarseframe_reaction_network.rng import entropy_prefix, seed_state

Vector = NDArray[np.float64]

DEFAULT_MODEL = "coarseframe_reaction_network.toggle:toggle_switch"


def _optional_positive(instance: Any, attribute: attrs.Attribute, value: Any) -> None:
    if value is not None and not (isinstance(value, (int, float)) and math.isfinite(value)
                                  and value > 0):
        raise InputError(f"{attribute.name} = {value!r} must be a positive number")


def _optional_number(value: Any) -> Any:
    if isinstance(value, str):
        return None if value.strip().lower() in ("", "none") else float(value)
    return value


def optional_positive(doc: str, accepted: str) -> Any:
    """A positive number, or None for the model's own."""
    return attrs.field(default=None, converter=_optional_number, validator=_optional_positive,
                       metadata={"doc": doc, "accepted": accepted})


@attrs.frozen
class NetworkModel:
    """What both timesteppers share: the network, the chosen species and parameter."""

    model: str = attrs.field(default=DEFAULT_MODEL, metadata={
        "doc": "an SBML file, or module:attribute naming a gillespy2.Model or a function "
               "returning one (default: the Gardner-Cantor-Collins toggle switch)",
        "accepted": "FILE.xml or module:attribute"})
    species: str = attrs.field(default="", metadata={
        "doc": "coarse variables: species, as concentrations (default: all species)",
        "accepted": "comma-separated species names"})
    parameter: str = attrs.field(default="", metadata={
        "doc": "bifurcation parameter (default: the model's first parameter)",
        "accepted": "a parameter name"})
    volume: float | None = optional_positive(
        "system volume (counts = concentration x volume; default: the model's volume)",
        "a positive number, or none")
    x_max: float = bounded(10.0, 0.0, math.inf, lo_open=True,
                           doc="upper bound of every coarse concentration (a state beyond it "
                               "is refused: raise it for a model with larger ones)")
    T: float = bounded(0.5, 0.0, math.inf, lo_open=True, doc="horizon of one coarse step")

    network: Network = attrs.field(init=False, repr=False, eq=False)
    chosen: tuple[int, ...] = attrs.field(init=False, repr=False, eq=False)
    parameter_index: int = attrs.field(init=False, repr=False, eq=False)

    def __attrs_post_init__(self) -> None:
        network = from_gillespy2(load_model(self.model), self.volume)
        chosen = network.check_species(self.species)
        index = network.check_parameter(self.parameter)
        network.source(index)  # a rate law that cannot be compiled is refused here, by name
        resolved = {"network": network, "chosen": chosen, "parameter_index": index,
                    "species": ",".join(network.species[i] for i in chosen),
                    "parameter": network.parameters[index], "volume": network.volume}
        for name, value in resolved.items():  # the names and volume the options resolve to
            object.__setattr__(self, name, value)

    parameter_bounds = (0.0, math.inf)

    @property
    def coarse_names(self) -> tuple[str, ...]:
        return tuple(self.network.species[i] for i in self.chosen)

    @property
    def coarse_bounds(self) -> tuple[tuple[float, float], ...]:
        return ((0.0, self.x_max),) * len(self.chosen)

    @property
    def parameter_default(self) -> float:
        return self.network.values[self.parameter_index]

    @property
    def horizon(self) -> float:
        return self.T

    def rate_constants(self, p: float) -> Vector:
        """The parameter values with the bifurcation parameter at ``p``."""
        k = np.array(self.network.values, dtype=np.float64)
        k[self.parameter_index] = p
        return k

    def initial_concentrations(self) -> Vector:
        return np.array(self.network.initial_counts, dtype=np.float64) / self.network.volume


@attrs.frozen
class ReactionNetworkSSA(NetworkModel):
    """A GillesPy2 or SBML reaction network by the exact SSA (numba-compiled direct method)."""

    realizations: int = bounded(100, 1, math.inf, integer=True, doc="ensemble size N_run")

    stochastic = True
    reference_model = "reaction-network-ode"
    """The same network's rate equations (its mean field)."""

    def lift(self, x: Vector, p: float, rng: np.random.Generator) -> NDArray[np.int64]:
        """Counts: the model's initial ones, the chosen species at round(x volume)."""
        n = np.array(self.network.initial_counts, dtype=np.int64)
        n[list(self.chosen)] = np.round(np.asarray(x, dtype=np.float64) * self.network.volume)
        return n

    def evolve(self, state: NDArray[np.int64], p: float, horizon: float,
               rng: np.random.Generator) -> NDArray[np.int64]:
        """One realization, its xoshiro256++ state seeded from 128 bits drawn from ``rng``."""
        n = state.copy()
        random_state = np.empty(4, dtype=np.uint64)
        seed_state(rng.integers(2**32, size=4, dtype=np.uint64), 0, random_state)
        self.network.kernels(self.parameter_index).ssa(
            n, self.rate_constants(p), self.network.volume, horizon, random_state)
        return n

    def run_realizations(self, x: Vector, p: float, horizon: float, seed: Seed,
                         indices: Sequence[int]) -> Vector:
        """Realizations ``indices`` of a coarse step in one numba call (no Python per
        realization), realization i seeded from ``seed.realization(i)`` by a compiled
        SeedSequence, so the ensemble is the same however an executor splits it."""
        out = np.empty((len(indices), len(self.chosen)))
        self.network.kernels(self.parameter_index).ensemble(
            self.lift(x, p, None), self.rate_constants(p), self.network.volume, horizon,
            entropy_prefix(seed.entropy, seed.spawn_key), np.asarray(indices, dtype=np.int64),
            np.asarray(self.chosen, dtype=np.int64), out)
        return out

    def restrict(self, state: NDArray[np.int64]) -> Vector:
        return state[list(self.chosen)] / self.network.volume


@attrs.frozen
class ReactionNetworkODE(NetworkModel):
    """The rate equations of a GillesPy2 or SBML network in concentrations (deterministic)."""

    rtol: float = bounded(1e-10, 0.0, 1e-3, lo_open=True, doc="relative tolerance of LSODA")

    stochastic = False
    realizations = 1

    def rate(self, x: Vector, p: float) -> Vector:
        """dx/dt: the stoichiometry times the reaction rates."""
        r = np.empty(len(self.network.reactions))
        self.network.kernels(self.parameter_index).rates(
            np.asarray(x, dtype=np.float64), self.rate_constants(p), self.network.volume, r)
        return self.network.stoichiometry.T @ r

    def lift(self, x: Vector, p: float, rng: np.random.Generator) -> Vector:
        """Concentrations: the model's initial ones, the chosen species at x."""
        c = self.initial_concentrations()
        c[list(self.chosen)] = x
        return c

    def evolve(self, state: Vector, p: float, horizon: float,
               rng: np.random.Generator) -> Vector:
        solution = solve_ivp(lambda _t, c: self.rate(c, p), (0.0, horizon), state,
                             method="LSODA", rtol=self.rtol, atol=self.rtol * 1e-2)
        if not solution.success:
            raise SimulatorError(f"reaction-network-ode: integration failed at "
                                 f"{self.parameter} = {p}: {solution.message}")
        return solution.y[:, -1]

    def restrict(self, state: Vector) -> Vector:
        return state[list(self.chosen)]
