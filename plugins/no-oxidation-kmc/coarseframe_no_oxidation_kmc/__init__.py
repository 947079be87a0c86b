"""Kinetic Monte Carlo of NO oxidation on a well-mixed lattice (exact Gillespie direct method)."""

from coarseframe_no_oxidation_kmc.model import NoOxidationKMC, ssa_direct

__all__ = ["NoOxidationKMC", "ssa_direct"]
