"""The paper's corrector: the closed loop of a state-feedback controller on the parameter.

With the arclength condition integrated as the extra state q and u = p - p1 = -K (x - x1, q),

    x(k+1) = Phi_T(x(k), p(k)),   q(k+1) = q(k) + g(x(k), p(k)),

settles (for a stabilizing K) where x = Phi_T(x, p) and g = 0: the branch point on the arc,
stable or not. The loop starts at the predictor, with q(0) chosen so that p(0) is the
predicted parameter, so its first coarse step is the linearization's base step.

A model carried from the last point (a chord, exact models) is corrected by every iteration
(:class:`~coarseframe.correct.CorrectorRun`), and the gains are designed anew on it after
each one, q reset so that p does not jump (bumpless transfer): with fixed gains a poor model
leaves the loop contracting slowly however fast its poles.

With ``finish`` (exact models, the feedback continuator's default), the loop steps to the
model's one-step estimate (a Newton step: x lifted there, q reset bumplessly) wherever the
model has been checked along its last secant, its last move or, at the first iterate of a
carried model, the step from the last point to the predictor, and is expected to remove the
residual; without noise there is nothing for slow poles to filter, and fast modes left in
place would set the pace. The closed loop steers where the model is not verified (near folds,
after a rejected step). On the slow subspace, where the carried model stalls the loop (a
strongly non-normal A couples the basis's complement into the slow coordinates, which the
model lacks), the loop goes on by Newton-Picard steps refined by Jacobian-vector products at
the iterate (``stall_krylov``, as the Newton corrector's), not from the predictor again with
a fresh estimate. A carried model is fitted to several secants at once (``secant_memory``),
so that it is right after as many of them as it has unknowns per row.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

import attrs
import numpy as np

from coarseframe.arc import Arc
from coarseframe.coarse import CoarseTimestepper
from coarseframe.correct import Correction, CorrectorRun, Model
from coarseframe.design import Design, PolePlacement, augment, design_feedback
from coarseframe.errors import ControllabilityError, InputError
from coarseframe.newton import NewtonCorrector
from coarseframe.observe import Broadcast
from coarseframe.protocols import Designer
from coarseframe.reduced import (
    KRYLOV_TOLERANCE,
    ReducedJacobian,
    SlowModel,
    jacobian_action,
    krylov_step,
)
from coarseframe.settle import Iterate, SettleRule

log = logging.getLogger(__name__)


@attrs.frozen
class FeedbackCorrector:
    """Designs K on the augmented model at the predictor and runs the closed loop.

    With a pole-placement designer, only the critical modes are placed: the open-loop modes of
    the augmented model with |mu| >= ``fast`` (the integrator's 1 always among them; stable
    ones only while the gains stay within the noise budget) get the designer's poles, slowest
    first (if more modes are slow than poles were given, the sequence continues by halving);
    faster modes keep their place, as the paper's separation of time scales allows, so the
    gains do not fight the simulator's own fast relaxation.
    """

    designer: Designer
    fast: float = 0.5
    noise_budget: float | None = 0.25
    """Largest share of the step that one coarse step's noise may move p through the gains
    (None: place exactly the modes asked for, whatever the gains)."""
    finish: float = 0.0
    """Exact models: the loop moves to the one-step estimate (a Newton step on its model)
    where the model, checked along its last secant, is expected to leave at most this share
    of the residual there (0: never; the closed loop alone, as the paper runs it)."""
    slow_finish: bool = False
    """With ``finish``, an exact slow-subspace model's loop takes the Newton-Picard step too,
    on its reduced operator Broyden-updated along the loop's moves
    (:meth:`_reduced_newton`)."""
    stall_krylov: int = 0
    """With ``slow_finish``, where the carried slow model's loop stalls, the loop goes on by
    Newton-Picard steps refined by up to this many Jacobian-vector products at the iterate
    (:meth:`_rescued`) instead of giving up for a fresh estimate (0: it gives up)."""
    slow_first_step: bool = False
    """With ``slow_finish``, the loop has the carried slow model's Newton-Picard step at its
    first iterate too, for a closed-loop move that would run away (:meth:`_reduced_newton`;
    false: the closed loop's move, whatever it is)."""
    commensurate: bool = False
    """A slow model's coordinates measured in the arc's scaled units
    (:meth:`~coarseframe.reduced.SlowModel.control_model`; false: V^T dx, physical units)."""
    must_move_fallback: bool = False
    """A failed design of the modes with |mu| >= ``fast`` is redone on fewer of them, down
    to those that must move (:meth:`_placed`; false: the failure rejects the step)."""
    newton_fallback: bool = False
    """An exact model's arc whose design fails for want of authority
    (:class:`~coarseframe.errors.ControllabilityError`) is corrected by Newton(-Picard)
    steps on the same model (:class:`~coarseframe.newton.NewtonCorrector`, refined by up to
    ``stall_krylov`` Jacobian-vector products; false: the step is rejected)."""
    secant_memory: int = 1
    """Secants a carried model is fitted to after each iteration (1: Broyden's rank-one
    rule on the last move; see :class:`~coarseframe.correct.CorrectorRun`)."""
    noisy_designer: Designer | None = None
    """The designer of a stochastic model's loop (one whose coarse steps have standard
    errors), in place of ``designer`` (None: ``designer`` for every model). Gains that place
    slow modes of weak authority far inside the circle turn the estimated model's errors
    and the steps' noise into parameter moves that no settling test accepts
    (:func:`~coarseframe.design.noise_amplification`); LQR keeps such gains small."""

    def for_noisy(self) -> FeedbackCorrector:
        """The corrector a stochastic model's loop runs: ``noisy_designer`` in place of
        ``designer`` (this one where there is none)."""
        if self.noisy_designer is None:
            return self
        return attrs.evolve(self, designer=self.noisy_designer, noisy_designer=None)

    def _critical(self, A: np.ndarray, B: np.ndarray, a: np.ndarray, arc: Arc,
                  floor: float) -> int:
        """How many modes of the augmented model have |mu| >= floor."""
        A_aug, _ = augment(A, B, a, arc.beta)
        return int(np.sum(np.abs(np.linalg.eigvals(A_aug)) >= floor))

    def _designer_placing(self, count: int) -> Designer:
        """The designer placing the ``count`` slowest modes (pole placement; any other
        designer as it is)."""
        if not isinstance(self.designer, PolePlacement):
            return self.designer
        poles = list(self.designer.poles)
        while len(poles) < count:  # continue the sequence geometrically (real poles)
            poles.append(0.5 * abs(poles[-1]))
        return attrs.evolve(self.designer, poles=tuple(poles[:count]))

    def _placed(self, A: np.ndarray, B: np.ndarray, a: np.ndarray, arc: Arc) -> Design:
        """Gains for the modes with |mu| >= ``fast``; with ``must_move_fallback``, where that
        design fails, for fewer of them, slowest first, down to those that must move (|mu| >=
        1: unstable ones and the integrator); a count that would split a complex pair is
        skipped."""
        wanted = self._critical(A, B, a, arc, self.fast)
        counts = [wanted]
        if self.must_move_fallback and isinstance(self.designer, PolePlacement):
            counts += range(wanted - 1, self._critical(A, B, a, arc, 1.0 - 1e-9) - 1, -1)
        failure: Exception | None = None
        for count in counts:
            try:
                return design_feedback(self._designer_placing(count), A, B, a, arc.beta)
            except (ControllabilityError, InputError) as exc:
                if count == wanted:
                    failure = exc
        assert failure is not None
        raise failure

    def _design(self, A: np.ndarray, B: np.ndarray, arc: Arc, noise: np.ndarray,
                observers: Broadcast, a: np.ndarray | None = None,
                to_state: Callable[[np.ndarray], np.ndarray] | None = None) -> Design:
        """Gains for the slow modes (:meth:`_placed`), unless they would turn the state's
        noise into parameter moves beyond ``noise_budget`` of the step (weak authority: gains
        ~ 1/B); then only the modes that must move are placed.

        :param a: the secant row of the pair (A, B) (default the arc's own: a dense model).
        :param to_state: the designed state gains as gains on the scaled state (a reduced
            model's :meth:`~coarseframe.reduced.SlowModel.state_gains`; default: the same).
        """
        a = arc.a if a is None else a
        to_state = to_state or (lambda gains: gains)
        design = self._placed(A, B, a, arc)
        if (self.noise_budget is not None and float(np.linalg.norm(
                to_state(design.k1) * noise)) > self.noise_budget * arc.step):
            design = design_feedback(
                self._designer_placing(self._critical(A, B, a, arc, 1.0 - 1e-9)), A, B, a,
                arc.beta)
        observers.notify("design", design)
        return design

    def _redesigned(self, track: CorrectorRun, arc: Arc, noise: np.ndarray, design: Design,
                    observers: Broadcast) -> Design:
        """Gains designed on the corrector's updated model, or ``design`` if that fails (a
        carried dense model only: ``track.J`` is the whole augmented Jacobian)."""
        m = arc.a.size
        A, B = track.J[:m, :m] + np.eye(m), track.J[:m, m]
        try:
            new = self._design(A, B, arc, noise, observers)
        except (ControllabilityError, InputError):
            return design
        return new if new.spectral_radius < 1 and new.k2 != 0 else design

    def correct(self, phi: CoarseTimestepper, arc: Arc, model: Model, rule: SettleRule,
                max_iterations: int, observers: Broadcast) -> Correction:
        if self.noisy_designer is not None and np.any(model.base.stderr > 0):
            return self.for_noisy().correct(phi, arc, model, rule, max_iterations, observers)
        noise = model.base.stderr / arc.scaling.scales[:-1]
        A, B, a = model.control_model(arc, self.commensurate)

        def to_state(gains: np.ndarray) -> np.ndarray:
            return model.state_gains(gains, arc, self.commensurate)

        try:
            design = self._design(A, B, arc, noise, observers, a, to_state)
        except ControllabilityError as exc:
            if self.newton_fallback and not np.any(model.base.stderr > 0):
                log.info("design failed (%s): the point is found by Newton steps", exc)
                return NewtonCorrector(self.stall_krylov).correct(
                    phi, arc, model, rule, max_iterations, observers)
            return Correction(False, f"design failed: {exc}", 0, 0)
        except InputError as exc:
            return Correction(False, f"design failed: {exc}", 0, 0)
        if design.spectral_radius >= 1:
            return Correction(False, f"designed loop is unstable (spectral radius "
                                     f"{design.spectral_radius:.3g})", 0, 0)
        k1, k2 = to_state(design.k1), design.k2
        track = CorrectorRun(phi, arc, model, rule, observers, self.secant_memory)
        x1, p1 = arc.z1[:-1], float(arc.z1[-1])
        z = arc.predictor

        def bumpless(z: np.ndarray) -> float:
            """The integrator state at which the gains give z's own parameter."""
            return -(z[-1] - p1 + k1 @ (z[:-1] - x1)) / k2 if k2 != 0 else 0.0

        q = bumpless(z)
        g_sensitivity = arc.a - arc.beta * k1  # noise in x moves g directly and through p(x)
        reduced = bool(self.finish and self.slow_finish and isinstance(model, SlowModel)
                       and not np.any(model.base.stderr > 0))
        J, last = track.operator, None
        rescued: int | None = None  # the iteration the Krylov-refined steps took over at
        for _ in range(max_iterations):
            iterate, settled = track.step(z, q, g_sensitivity)
            z = iterate.z  # moved onto the coarse bounds, where it left them
            if settled is not None:
                return track.success(settled)
            if reduced:
                J, newton, last = self._reduced_newton(track, J, last, iterate,
                                                       self.slow_first_step)
            else:
                newton = self._newton_step(track, iterate)
            if rescued is not None:
                if len(track.history) - rescued >= 3 and track.stalled():
                    return track.failure("the Krylov-refined steps converge too slowly",
                                         refresh=False)
                z = z - self._rescued(phi, arc, track, J, iterate)
                q = bumpless(z)
            elif newton is not None and track.expected_residual(newton) <= self.finish * float(
                    np.linalg.norm(np.append(iterate.y - iterate.z[:-1], iterate.g))):
                z = z - newton
                q = bumpless(z)
            elif reduced and self.stall_krylov and track.stalled(design.spectral_radius):
                rescued = len(track.history) - 1
                z = z - self._rescued(phi, arc, track, J, iterate)
                q = bumpless(z)
            else:
                if track.stalled(design.spectral_radius):
                    return track.failure("the carried model converges too slowly")
                if model.update:
                    design = self._redesigned(track, arc, noise, design, observers)
                    k1, k2 = design.k1, design.k2
                    q = bumpless(z)
                q += iterate.g
                p_next = p1 - float(k1 @ (iterate.y - x1) + k2 * q)
                looped = np.append(iterate.y, p_next)
                if (newton is not None and track.out_of_range(looped)
                        and not track.out_of_range(z - newton)):
                    looped = z - newton  # the model's step, where the loop's would diverge
                    q = bumpless(looped)
                z = looped
            problem = track.out_of_range(z)
            if problem:
                return track.failure(f"closed loop diverged: {problem}",
                                     refresh=rescued is None, beyond=track.past_bound(z))
        return track.failure(f"closed loop did not settle in {max_iterations} iterations")

    def _rescued(self, phi: CoarseTimestepper, arc: Arc, track: CorrectorRun,
                 J: ReducedJacobian, iterate: Iterate) -> np.ndarray:
        """The Newton-Picard step from an exact iterate whose carried slow model stalled the
        loop, refined by up to ``stall_krylov`` Jacobian-vector products there (as
        ``newton``'s, :func:`~coarseframe.reduced.krylov_step`; on ``J``, the operator
        Broyden-updated along the loop's moves): the loop stalls where the model misses A's
        coupling of the basis's complement into the slow coordinates, which a few products
        at the iterate recover, while a fresh estimate at the predictor (a subspace
        iteration) would start the loop again from there. The plain step where the iterate
        was clipped into the coarse bounds (the products need the step at the iterate)."""
        F = np.append(iterate.y - iterate.z[:-1], iterate.g)
        step = track.last_step
        if not np.array_equal(step.x, track.physical(iterate.z)[0]):
            return J.solve(F)
        return krylov_step(J, F, jacobian_action(phi, arc, step), self.stall_krylov,
                           KRYLOV_TOLERANCE)

    @staticmethod
    def _reduced_newton(track: CorrectorRun, J: ReducedJacobian,
                        last: tuple[np.ndarray, np.ndarray] | None, iterate: Iterate,
                        first_step: bool = False
                        ) -> tuple[ReducedJacobian, np.ndarray | None,
                                   tuple[np.ndarray, np.ndarray]]:
        """``finish`` on an exact slow-subspace model, which has no dense J to update and
        check: the reduced operator updated by Broyden's rule along the loop's last move
        (:meth:`~coarseframe.reduced.ReducedJacobian.updated`: it learns the non-normal
        coupling the slow model lacks), the model error that move showed set as the
        track's mismatch (as a dense model's secant sets it, for
        :meth:`~coarseframe.correct.CorrectorRun.expected_residual`), and the Newton-Picard
        step on the updated operator. Before the loop's first move, with ``first_step``, the
        plain step on the carried operator: no secant has checked it, so the loop takes it
        only in place of a closed-loop move that would run away (as a dense model's
        unverified step), and without, none. Returns the operator, the step (or None) and
        the iterate's (z, F) for the next move."""
        F = np.append(iterate.y - iterate.z[:-1], iterate.g)
        here = (iterate.z, F)
        if last is None and first_step:
            return J, J.solve(F), here
        if last is None or not np.any(iterate.z != last[0]):
            return J, None, here
        dz, dF = iterate.z - last[0], F - last[1]
        track.mismatch, track.checked_over = dF[:-1] - J.noise_space(dz), dz
        J = J.updated(dz, dF)
        return J, J.solve(F), here

    def _newton_step(self, track: CorrectorRun, iterate: Iterate) -> np.ndarray | None:
        """With ``finish``, the Newton step from an exact iterate to its one-step estimate on
        the dense model as updated so far (None otherwise). The loop takes it when the model's
        error along the last secant, carried over the step's length, is expected to leave at
        most ``finish`` of the iterate's residual (the closed loop contracts at its poles'
        rate, and fast modes it leaves in place at theirs, which a verified model beats), and
        in place of a closed-loop step that would leave the parameter's range or run away
        from the arc (gains designed on a poor model) if the Newton step does not."""
        if not self.finish or iterate.noisy or track.J is None:
            return None
        return track.newton_step(np.append(iterate.y - iterate.z[:-1], iterate.g))
