"""Entry point: registers the ODE timestepper with coarseframe."""

import coarseframe
from coarseframe_no_oxidation_ode.model import NoOxidationODE


@coarseframe.hookimpl
def coarseframe_timesteppers():
    return {"no-oxidation-ode": NoOxidationODE}
