"""Kinetic Monte Carlo of CO oxidation with a buffer species on a well-mixed lattice (exact
Gillespie direct method)."""

from coarseframe_co_oxidation_kmc.model import CoOxidationKMC, ssa_direct

__all__ = ["CoOxidationKMC", "ssa_direct"]
