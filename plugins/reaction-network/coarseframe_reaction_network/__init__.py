"""Any GillesPy2 or SBML reaction network as a coarse timestepper (compiled SSA) with its
mean-field rate equations."""

from coarseframe_reaction_network.model import ReactionNetworkODE, ReactionNetworkSSA
from coarseframe_reaction_network.network import Network, from_gillespy2, load_model

__all__ = ["Network", "ReactionNetworkODE", "ReactionNetworkSSA", "from_gillespy2",
           "load_model"]
