"""Entry point: registers the ODE timestepper with coarseframe."""

import coarseframe
from coarseframe_co_oxidation_ode.model import CoOxidationODE


@coarseframe.hookimpl
def coarseframe_timesteppers():
    return {"co-oxidation-ode": CoOxidationODE}
