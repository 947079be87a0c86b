"""Mean-field NO oxidation model, equation (7) of Siettos, Maroudas and Kevrekidis."""

from coarseframe_no_oxidation_ode.model import NoOxidationKinetics, NoOxidationODE

__all__ = ["NoOxidationKinetics", "NoOxidationODE"]
