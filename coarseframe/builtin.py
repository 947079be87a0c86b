"""The components that ship with coarseframe, registered through the same hooks as any plugin."""

from __future__ import annotations

from coarseframe.design import DiscreteLQR, PolePlacement
from coarseframe.hookspecs import hookimpl


@hookimpl
def coarseframe_designers() -> dict[str, type]:
    """Pole placement (the paper's design) and discrete LQR on the augmented model."""
    return {"pole-placement": PolePlacement, "dlqr": DiscreteLQR}
