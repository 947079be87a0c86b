"""Mean-field CO oxidation with a buffer species: the Bykov-Yablonskii-Kim model."""

from coarseframe_co_oxidation_ode.model import CoOxidationKinetics, CoOxidationODE

__all__ = ["CoOxidationKinetics", "CoOxidationODE"]
