"""Entry point: registers the KMC timestepper with coarseframe."""

import coarseframe
from coarseframe_co_oxidation_kmc.model import CoOxidationKMC


@coarseframe.hookimpl
def coarseframe_timesteppers():
    return {"co-oxidation-kmc": CoOxidationKMC}
