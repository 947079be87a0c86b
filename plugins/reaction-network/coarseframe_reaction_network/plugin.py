"""Entry point: registers the reaction-network timesteppers with coarseframe."""

import coarseframe
from coarseframe_reaction_network.model import ReactionNetworkODE, ReactionNetworkSSA


@coarseframe.hookimpl
def coarseframe_timesteppers():
    return {"reaction-network": ReactionNetworkSSA, "reaction-network-ode": ReactionNetworkODE}
