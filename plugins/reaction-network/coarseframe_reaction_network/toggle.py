"""The genetic toggle switch of Gardner, Cantor and Collins (Nature 403, 339 (2000)) as a
GillesPy2 reaction network: two repressors U and V, each made at a Hill-repressed rate and
degraded at rate one,

    du/dt = a1 / (1 + v^b) - u,    dv/dt = a2 / (1 + u^g) - v,

in concentrations u = U / vol, v = V / vol (their equation 1, time in units of the
degradation time). With a2 = 4 and b = g = 2 it is bistable for a1 between its two folds
(about 3.229 and 5.796), the bifurcation parameter a1 being the model's first parameter.
"""

from __future__ import annotations

from typing import Any

from coarseframe_reaction_network.network import import_gillespy2

VOLUME = 40.0
"""Molecules per unit concentration: a moderate system (tens to a hundred of each
repressor), so that the SSA's finite-size shifts of the folds are measurable but small."""


def toggle_switch(a1: float = 4.5, a2: float = 4.0, b: float = 2.0, g: float = 2.0,
                  volume: float = VOLUME) -> Any:
    """The toggle switch (a ``gillespy2.Model``); production is a custom (Hill) propensity,
    decay mass action."""
    gillespy2 = import_gillespy2()
    model = gillespy2.Model(name="toggle_switch", volume=volume)
    model.add_parameter([gillespy2.Parameter(name="a1", expression=a1),
                         gillespy2.Parameter(name="a2", expression=a2),
                         gillespy2.Parameter(name="b", expression=b),
                         gillespy2.Parameter(name="g", expression=g),
                         gillespy2.Parameter(name="mu", expression=1.0)])
    u = gillespy2.Species(name="U", initial_value=0)
    v = gillespy2.Species(name="V", initial_value=0)
    model.add_species([u, v])
    model.add_reaction([
        gillespy2.Reaction(name="make_U", products={u: 1},
                           propensity_function="a1 * vol / (1 + pow(V / vol, b))"),
        gillespy2.Reaction(name="make_V", products={v: 1},
                           propensity_function="a2 * vol / (1 + pow(U / vol, g))"),
        gillespy2.Reaction(name="decay_U", reactants={u: 1}, rate="mu"),
        gillespy2.Reaction(name="decay_V", reactants={v: 1}, rate="mu"),
    ])
    return model
