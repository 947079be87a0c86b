"""Entry point: registers the KMC timestepper with coarseframe."""

import coarseframe
from coarseframe_no_oxidation_kmc.model import NoOxidationKMC


@coarseframe.hookimpl
def coarseframe_timesteppers():
    return {"no-oxidation-kmc": NoOxidationKMC}
