"""Classical coarse pseudo-arclength correction: Newton on F(z) = (Phi_T(x, p) - x, g(x, p)).

The Jacobian J = [[A - I, B], [a, beta]] is the one estimated at the predictor (a chord
method: one coarse step per iteration, as the feedback loop), or one carried from the last
point and updated by Broyden's rule as the iterates move
(:class:`~coarseframe.correct.CorrectorRun`). Iterates stop by the same noise-based settling
rule as the feedback corrector, so the two are compared on equal terms.
"""

from __future__ import annotations

import attrs
import numpy as np

from coarseframe.arc import Arc
from coarseframe.coarse import CoarseTimestepper
from coarseframe.correct import Correction, LinearModel, CorrectorRun
from coarseframe.observe import Broadcast
from coarseframe.settle import SettleRule


@attrs.frozen
class NewtonCorrector:
    """Chord-Newton iteration on the augmented fixed-point equations."""

    def correct(self, phi: CoarseTimestepper, arc: Arc, model: LinearModel, rule: SettleRule,
                max_iterations: int, observers: Broadcast) -> Correction:
        J = model.jacobian(arc)
        if np.linalg.cond(J) > 1e12:
            return Correction(False, "augmented Jacobian is singular at the predictor", 0, 0)
        track = CorrectorRun(phi, arc, model, rule, observers)
        z = arc.predictor
        for _ in range(max_iterations):
            iterate, settled = track.step(z)
            if settled is not None:
                return track.success(settled)
            if track.stalled():
                return track.failure("the carried model converges too slowly")
            z = z - np.linalg.solve(track.J, np.append(iterate.y - z[:-1], iterate.g))
            problem = track.out_of_range(z)
            if problem:
                return track.failure(f"Newton diverged: {problem}")
        return track.failure(f"Newton did not settle in {max_iterations} iterations")
