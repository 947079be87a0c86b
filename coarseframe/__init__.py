"""coarseframe: coarse bifurcation diagrams of microscopic simulators through feedback control.

A plugin timestepper (lift, evolve, restrict) becomes a coarse timestepper Phi_T(x, p); a
state-feedback controller on the bifurcation parameter, designed by pole placement on the
arclength-augmented linear model, steers it to successive points of its coarse branch.
"""

from coarseframe.coarse import CoarseTimestepper
from coarseframe.errors import (
    CoarseframeError,
    ControllabilityError,
    InputError,
    SimulatorError,
    UnknownComponentError,
)
from coarseframe.hookspecs import hookimpl
from coarseframe.observe import Observer
from coarseframe.plugins import Registry, make_plugin_manager
from coarseframe.protocols import Continuator, Designer, Estimator, Timestepper
from coarseframe.results import CoarseStep, Seed

__all__ = [
    "CoarseStep",
    "CoarseTimestepper",
    "CoarseframeError",
    "Continuator",
    "ControllabilityError",
    "Designer",
    "Estimator",
    "InputError",
    "Observer",
    "Registry",
    "Seed",
    "SimulatorError",
    "Timestepper",
    "UnknownComponentError",
    "hookimpl",
    "make_plugin_manager",
]
