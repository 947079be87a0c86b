"""Classical coarse pseudo-arclength correction: Newton on F(z) = (Phi_T(x, p) - x, g(x, p)).

The Jacobian J = [[A - I, B], [a, beta]] is the one estimated at the predictor (a chord
method: one coarse step per iteration, as the feedback loop), or one carried from the last
point and updated by Broyden's rule as the iterates move
(:class:`~coarseframe.correct.CorrectorRun`; dense models only). With a slow-subspace model
(:mod:`coarseframe.reduced`) the same step is Newton-Picard: Newton on the slow coordinates
and p, Picard on the fast complement, its model improved by Broyden updates along the steps
for exact models (:meth:`~coarseframe.reduced.ReducedJacobian.updated`), and each step
refined by a few Jacobian-vector products at the iterate (GMRES preconditioned by the slow
model, :func:`~coarseframe.reduced.krylov_step`) for what the model does not know. Iterates
stop by the same noise-based settling rule as the feedback corrector, so the two are
compared on equal terms.
"""

from __future__ import annotations

import attrs
import numpy as np

from coarseframe.arc import Arc
from coarseframe.coarse import CoarseTimestepper
from coarseframe.correct import Correction, CorrectorRun, Model
from coarseframe.observe import Broadcast
from coarseframe.reduced import KRYLOV_TOLERANCE, SlowModel, jacobian_action, krylov_step
from coarseframe.settle import SettleRule


@attrs.frozen
class NewtonCorrector:
    """Chord-Newton iteration on the augmented fixed-point equations; on a slow-subspace model
    of an exact timestepper, each Newton-Picard step is refined by up to ``krylov``
    Jacobian-vector products at the iterate (:func:`~coarseframe.reduced.krylov_step`,
    until the linearized residual is within ``krylov_tolerance`` of the residual). A carried
    slow model whose iteration diverges (leaves the arc's range, or stalls with grown
    residuals) asks for no fresh model unless ``refresh_diverged``
    (:attr:`~coarseframe.correct.Correction.refresh`)."""

    krylov: int = 0
    krylov_tolerance: float = KRYLOV_TOLERANCE
    refresh_diverged: bool = True

    def correct(self, phi: CoarseTimestepper, arc: Arc, model: Model, rule: SettleRule,
                max_iterations: int, observers: Broadcast) -> Correction:
        track = CorrectorRun(phi, arc, model, rule, observers)
        J = track.operator
        if J.condition() > 1e12:
            return Correction(False, "augmented Jacobian is singular at the predictor", 0, 0)
        z = arc.predictor
        last = None
        # a carried slow model's diverging iteration asks for no fresh model
        diverging = not self.refresh_diverged and model.carried and isinstance(model, SlowModel)
        for _ in range(max_iterations):
            iterate, settled = track.step(z)
            z = iterate.z  # moved onto the coarse bounds, where it left them
            if settled is not None:
                return track.success(settled)
            if track.stalled():
                return track.failure("the carried model converges too slowly",
                                     refresh=not (diverging and track.grown()))
            F = np.append(iterate.y - z[:-1], iterate.g)
            if track.J is not None:  # dense: the chord or the carried, Broyden-updated, J
                z = z - np.linalg.solve(track.J, F)
            else:  # slow subspace: Newton-Picard, its operator updated along exact steps
                if last is not None and not iterate.noisy:
                    J = J.updated(z - last[0], F - last[1])
                last = z, F
                step = track.last_step
                exact = self.krylov and not iterate.noisy and isinstance(model, SlowModel) \
                    and np.array_equal(step.x, track.physical(z)[0])
                z = z - (krylov_step(J, F, jacobian_action(phi, arc, step), self.krylov,
                                     self.krylov_tolerance) if exact else J.solve(F))
            problem = track.out_of_range(z)
            if problem:
                return track.failure(f"Newton diverged: {problem}", refresh=not diverging,
                                     beyond=track.past_bound(z))
        return track.failure(f"Newton did not settle in {max_iterations} iterations")
