"""The components that ship with coarseframe, registered through the same hooks as any plugin."""

from __future__ import annotations

from coarseframe.continuators import FeedbackContinuator, NewtonContinuator
from coarseframe.design import DiscreteLQR, PolePlacement
from coarseframe.folds import FoldDetector
from coarseframe.flip import FlipDetector
from coarseframe.hopf import HopfDetector
from coarseframe.hookspecs import hookimpl
from coarseframe.jacobian import FiniteDifference, Regression, Stability
from coarseframe.steady import Newton, Simulation
from coarseframe.subspace import SlowSubspace


@hookimpl
def coarseframe_designers() -> dict[str, type]:
    """Pole placement (the paper's design) and discrete LQR on the augmented model."""
    return {"pole-placement": PolePlacement, "dlqr": DiscreteLQR}


@hookimpl
def coarseframe_estimators() -> dict[str, type]:
    """Steady states ("simulation", "newton"), A and B ("finite-difference", "regression"), the
    eigenvalues of A with the stability verdict ("stability"), and the matrix-free slow
    subspace of a many-variable model ("slow-subspace", the continuators' default)."""
    return {"simulation": Simulation, "newton": Newton, "finite-difference": FiniteDifference,
            "regression": Regression, "stability": Stability, "slow-subspace": SlowSubspace}


@hookimpl
def coarseframe_detectors() -> dict[str, type]:
    """Turning points in the parameter ("fold"), complex pairs of multipliers crossing the
    unit circle ("hopf") and real ones crossing -1 ("flip")."""
    return {"fold": FoldDetector, "hopf": HopfDetector, "flip": FlipDetector}


@hookimpl
def coarseframe_continuators() -> dict[str, type]:
    """The paper's feedback-control continuation and the Newton pseudo-arclength baseline."""
    return {"feedback": FeedbackContinuator, "newton": NewtonContinuator}
