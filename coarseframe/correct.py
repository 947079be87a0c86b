"""What a corrector gets and returns: the linear model at the predictor and the outcome.

A corrector takes the arc (the pseudo-arclength condition in scaled units) and the coarse
linearization estimated at the predictor, and iterates on the coarse timestepper until the
noise-based settling rule (:mod:`coarseframe.settle`) says it has found the point of the branch
on the arc, or gives up. The feedback corrector runs the paper's closed loop; the Newton
corrector solves the same equations directly.
"""

from __future__ import annotations

import inspect
import math
from typing import TYPE_CHECKING, Protocol

import attrs
import numpy as np
from numpy.typing import NDArray

from coarseframe.arc import Arc
from coarseframe.coarse import CoarseTimestepper
from coarseframe.errors import InputError
from coarseframe.jacobian import SQRT_EPS, magnitudes
from coarseframe.observe import Broadcast
from coarseframe.reduced import ReducedJacobian, SlowModel
from coarseframe.results import CoarseStep, Linearization, LoopIteration, SlowLinearization
from coarseframe.settle import DenseJacobian, Iterate, SettleRule, Settled

if TYPE_CHECKING:
    from coarseframe.protocols import Linearizer

Vector = NDArray[np.float64]


@attrs.frozen
class LinearModel:
    """A and B = dPhi_T/dx, dPhi_T/dp at the predictor, physical units, and its base step.

    ``update``: the model was estimated elsewhere (at the last branch point: a chord), so the
    corrector's own iterates update it (Broyden's rule) as they move.
    """

    linearization: Linearization
    base: CoarseStep
    update: bool = False

    def carried_to(self, base: CoarseStep) -> LinearModel:
        """This model used as a chord from ``base``'s point on, updated along the way."""
        return attrs.evolve(self, base=base, update=True)

    @property
    def carried(self) -> bool:
        """Whether the model was estimated elsewhere (a chord): the same as ``update``."""
        return self.update

    @property
    def A(self) -> NDArray[np.float64]:
        return self.linearization.A

    @property
    def B(self) -> Vector:
        return self.linearization.B

    @property
    def A_stderr(self) -> NDArray[np.float64]:
        return self.linearization.A_stderr

    @property
    def B_stderr(self) -> Vector:
        return self.linearization.B_stderr

    @property
    def coarse_steps(self) -> int:
        """Coarse steps spent on the model, its base step included."""
        return self.linearization.coarse_steps + 1

    def scaled(self, arc: Arc) -> tuple[NDArray[np.float64], Vector]:
        """(A, B) in the arc's scaled coordinates."""
        s_x, s_p = arc.scaling.scales[:-1], arc.scaling.scales[-1]
        return self.A * s_x[None, :] / s_x[:, None], self.B * s_p / s_x

    def jacobian_stderr(self, arc: Arc) -> NDArray[np.float64]:
        """Standard errors of the [A, B] block of :meth:`jacobian`, scaled units."""
        s_x, s_p = arc.scaling.scales[:-1], arc.scaling.scales[-1]
        A_se = self.A_stderr * s_x[None, :] / s_x[:, None]
        return np.hstack([A_se, (self.B_stderr * s_p / s_x)[:, None]])

    def jacobian(self, arc: Arc) -> NDArray[np.float64]:
        """J = [[A - I, B], [a, beta]] of F(z) = (Phi(z) - x, g(z)) in scaled units."""
        A, B = self.scaled(arc)
        m = A.shape[0]
        return np.block([[A - np.eye(m), B[:, None]], [arc.a[None, :], np.array([[arc.beta]])]])

    def operator(self, arc: Arc) -> DenseJacobian:
        """J with the standard errors of its [A, B] block, as the correctors use it."""
        return DenseJacobian(self.jacobian(arc), self.jacobian_stderr(arc))

    def control_model(self, arc: Arc, commensurate: bool = True
                      ) -> tuple[NDArray[np.float64], Vector, Vector]:
        """(A, B, a): the pair and secant row the designer augments, scaled units (so
        commensurate whatever ``commensurate``, see :meth:`SlowModel.control_model`)."""
        A, B = self.scaled(arc)
        return A, B, arc.a

    def state_gains(self, gains: Vector, arc: Arc, commensurate: bool = True) -> Vector:
        """The designed gains on the (scaled) state: those of the model itself."""
        return gains

    def point_fields(self) -> dict[str, NDArray[np.float64]]:
        """What a branch point carries of the model: the eigenvalues of A, A and B."""
        return {"eigenvalues": np.linalg.eigvals(self.A), "A": self.A,
                "A_stderr": self.A_stderr, "B": self.B, "B_stderr": self.B_stderr}


SECANT_CUTOFF = 1e-3
"""A unit move whose component outside the span of the later (kept) ones is below this is
not used by the multi-secant update: its secant condition would be noise on the others."""

Model = LinearModel | SlowModel
"""A linear model at the predictor: dense, or on the slow subspace (many-variable models)."""


def _takes_previous(linearizer: Linearizer) -> bool:
    """Whether the linearizer accepts a warm start (``previous=``)."""
    try:
        return "previous" in inspect.signature(linearizer.linearize).parameters
    except (TypeError, ValueError):
        return False


def parameter_outside(p: float, bounds: tuple[float, float]) -> str | None:
    """Why a point found at parameter ``p`` is no branch point, or None within ``bounds``."""
    if bounds[0] <= p <= bounds[1]:
        return None
    return f"the point found, p = {p:.6g}, lies outside the parameter's bounds"


def linear_model(linearizer: Linearizer, phi: CoarseTimestepper, x: Vector, p: float,
                 observers: Broadcast, base: CoarseStep | None = None,
                 previous: Linearization | SlowLinearization | None = None) -> Model:
    """A and B at (x, p) from the linearizing estimator, announced on the ``estimate`` topic;
    the base step (``base`` if already computed there) is kept, so the corrector's first
    iteration reuses it. ``previous`` (a linearization at a nearby point) is offered to
    linearizers that take a warm start."""
    base = phi(x, p) if base is None else base
    extra = {"previous": previous} if previous is not None and _takes_previous(linearizer) \
        else {}
    estimate = linearizer.linearize(phi, x, p, base=base, **extra)
    m = phi.dim
    if isinstance(estimate, SlowLinearization) and estimate.basis.shape[0] == m \
            and estimate.B.shape == (m,):
        observers.notify("estimate", estimate)
        return SlowModel(estimate, base)
    if not (isinstance(estimate, Linearization) and estimate.A.shape == (m, m)
            and estimate.B.shape == (m,)):
        raise InputError(f"estimator {linearizer!r} must return a Linearization with A of "
                         f"shape ({m}, {m}) and B of shape ({m},), or a SlowLinearization, "
                         f"got {estimate!r:.200}")
    observers.notify("estimate", estimate)
    return LinearModel(estimate, base)


def _same_array(a: NDArray[np.float64] | None, b: NDArray[np.float64] | None) -> bool:
    return (a is None) == (b is None) and (a is None or bool(np.array_equal(a, b)))


@attrs.frozen
class Correction:
    """A corrector's outcome: the point in scaled units with its covariance, or why not."""

    success: bool
    message: str
    iterations: int
    coarse_steps: int
    z: Vector | None = attrs.field(default=None, eq=attrs.cmp_using(eq=_same_array))
    covariance: NDArray[np.float64] | None = attrs.field(default=None,
                                                        eq=attrs.cmp_using(eq=_same_array))
    history: tuple[LoopIteration, ...] = ()
    last_step: CoarseStep | None = None
    """The coarse step of the last iteration (a base for the linearization at the point)."""
    refresh: bool = True
    """Whether a failed carried model's arc is worth a fresh model's try at the predictor
    (:meth:`~coarseframe.continuation._Driver.corrected`)."""
    beyond: int = 0
    """+1 (-1) where the correction failed because an iterate's p, or the point's, went past
    the parameter's upper (lower) bound; 0 otherwise."""


class Corrector(Protocol):
    def correct(self, phi: CoarseTimestepper, arc: Arc, model: Model,
                rule: SettleRule, max_iterations: int, observers: Broadcast) -> Correction:
        """Find the branch point on ``arc``."""
        ...


class CorrectorRun:
    """Runs a corrector's iterations: evaluates Phi at scaled points (reusing the
    linearization's base step), announces each iteration and applies the settling rule.

    ``J`` is the augmented Jacobian the corrector steers by; a carried model (``update``) has
    its [A - I, B] rows corrected after every iteration by Broyden's rank-one rule, so that
    they match the last move's change of the residual (the arclength row is exact), or with
    ``secant_memory`` k > 1 by the least-change update that matches the last k moves at once
    (:meth:`_broyden`).
    ``operator`` is the model's J as the correctors talk to it (:meth:`LinearModel.operator`,
    :meth:`~coarseframe.reduced.SlowModel.operator`); a slow-subspace model has no dense J
    (``J`` is None), is never carried, and its Newton-Picard corrector updates the operator
    itself (:meth:`~coarseframe.reduced.ReducedJacobian.updated`).
    """

    def __init__(self, phi: CoarseTimestepper, arc: Arc, model: Model, rule: SettleRule,
                 observers: Broadcast, secant_memory: int = 1) -> None:
        self.phi, self.arc, self.model, self.rule = phi, arc, model, rule
        self.observers = observers
        self.secant_memory = secant_memory
        self.secants: list[tuple[Vector, Vector]] = []
        """(move, change of the [Phi - x] residual) of the secants a carried model has been
        fitted to so far (:meth:`_secant`), scaled units."""
        self.mismatch: Vector | None = None
        """How far the last secant's change of the [Phi - x] residual (:meth:`_secant`) was
        from the change the model predicted before it was updated by it (scaled units), and
        the move ``checked_over``; None before any secant."""
        self.checked_over: Vector | None = None
        self.operator = model.operator(arc)
        self.J: NDArray[np.float64] | None = None
        self.J_stderr: NDArray[np.float64] | None = None
        if isinstance(model, LinearModel):
            self.J = self.operator.J
            self.J_stderr = self.operator.J_stderr
        self.calls = 0
        self.history: list[Iterate] = []
        self.loop: list[LoopIteration] = []
        self.last_step: CoarseStep | None = None

    def floor(self, values: Vector) -> Vector:
        """The rule's ``tolerance`` in physical units at ``values``: relative to 1 + |x_j|
        (an integrator's rounding does not shrink when a coordinate is scaled up), with
        ``floor_within_bounds`` 1 no more than the width of x_j's bounds (a variable of
        size 1e-6 in its own box is known to 1e-12 of 1e-6, not of 1)."""
        unit = magnitudes(np.zeros_like(values), self.phi.model.coarse_bounds,
                          self.rule.floor_within_bounds)
        return self.rule.tolerance * (unit + np.abs(values))

    def onto_bounds(self, z: Vector) -> Vector:
        """The scaled iterate z moved onto the coarse bounds where it lies outside them by no
        more than rounding can put it there (sqrt(eps) of each coordinate's magnitude, as a
        Jacobian-vector product's step): near a branch on its bound a clipped evaluation
        with the iterate left outside makes the residual there -x, and the model's next
        step moves it out further, 1 / (mu - 1) times, where mu is near 1. An iterate
        farther out is left as it was (evaluated clipped: a corrector run off its branch)."""
        s_x = self.arc.scaling.scales[:-1]
        x = z[:-1] * s_x
        clipped = self.phi.clip(x)
        rounding = SQRT_EPS * magnitudes(x, self.phi.model.coarse_bounds)
        if np.array_equal(clipped, x) or np.any(np.abs(clipped - x) > rounding):
            return z
        return np.append(clipped / s_x, z[-1])

    def physical(self, z: Vector) -> tuple[Vector, float]:
        full = self.arc.scaling.to_physical(z)
        return full[:-1], float(full[-1])

    def evaluate(self, z: Vector) -> CoarseStep:
        x, p = self.physical(z)
        base = self.model.base
        if np.array_equal(x, base.x) and p == base.p:
            return base
        self.calls += 1
        return self.phi(self.phi.clip(x), p)

    def step(self, z: Vector, q: float = 0.0,
             g_sensitivity: Vector | None = None) -> tuple[Iterate, Settled | None]:
        """Evaluate at ``z``; ``g_sensitivity`` says how noise in x reaches g (feedback)."""
        s_x = self.arc.scaling.scales[:-1]
        if self.rule.project_bounds and not self.phi.stochastic:
            z = self.onto_bounds(z)
        step = self.evaluate(z)
        floor = self.floor(step.mean)
        stderr = np.maximum(step.stderr, floor) / s_x
        g_noise = self.rule.tolerance * (1.0 + self.arc.step)
        if g_sensitivity is not None:
            noise_in_x = self.history[-1].y_stderr if self.history else stderr
            g_noise = max(g_noise, float(np.linalg.norm(g_sensitivity * noise_in_x)))
        iterate = Iterate(z=z, y=step.mean / s_x, y_stderr=stderr, g=self.arc.residual(z),
                          g_noise=g_noise, noisy=bool(np.any(step.stderr > 0)))
        self.history.append(iterate)
        self.last_step = step
        x, p = self.physical(z)
        record = LoopIteration(k=len(self.loop), x=x, p=p, q=q, g=iterate.g, mean=step.mean,
                               stderr=step.stderr)
        self.loop.append(record)
        self.observers.notify("closed_loop", record)
        settled = self.rule.settled(self.history, *self._settling())  # the model that moved
        if settled is not None and self.rule.verify and iterate.noisy:
            settled = settled if self._confirmed(settled) else None
        secant = self._secant(iterate)
        if secant is not None:
            move, change = secant
            self.mismatch, self.checked_over = change - self.J[:-1] @ move, move
            first = len(self.history) == 1
            if self.model.update and np.array_equal(step.x, x) and (
                    not first or self.secant_memory > 1):
                self.secants.append(secant)
                self._broyden()
        return iterate, settled

    def _confirmed(self, settled: Settled) -> bool:
        """Whether coarse steps chained from the settled point confirm it
        (:meth:`SettleRule.confirmed`; one step unless near a multiplier at 1). A point
        outside the parameter's bounds is not simulated: the step's judge refuses it."""
        lo, hi = self.phi.model.parameter_bounds
        if not lo <= self.physical(settled.z)[1] <= hi:
            return True
        s_x = self.arc.scaling.scales[:-1]

        def step(x: Vector) -> tuple[Vector, NDArray[np.float64]]:
            check = self.evaluate(np.append(x, settled.z[-1]))
            return check.mean / s_x, check.mean_covariance / np.outer(s_x, s_x)

        return self.rule.confirmed(settled, step, *self._settling())

    def _secant(self, iterate: Iterate) -> tuple[Vector, Vector] | None:
        """(move, change of the [Phi - x] residual) from the previous iterate to ``iterate``, or,
        at the first iterate of a carried model, from where that model was estimated (the last
        point's last coarse step: a secant that costs no coarse step); None for a model
        without a dense J, or a first iterate of a fresh one."""
        if self.J is None:
            return None
        if len(self.history) > 1:
            before = self.history[-2]
            return (iterate.z - before.z,
                    (iterate.y - iterate.z[:-1]) - (before.y - before.z[:-1]))
        if not self.model.update:
            return None
        origin = self.model.linearization
        s_x = self.arc.scaling.scales[:-1]
        z = self.arc.scaling.to_scaled(np.append(origin.x, origin.p))
        change = (iterate.y - iterate.z[:-1]) - (origin.base_mean - origin.x) / s_x
        return iterate.z - z, change

    def newton_step(self, F: Vector) -> Vector:
        """J^-1 F on the dense J as updated so far (the move to the one-step estimate)."""
        return np.linalg.solve(self.J, F)

    def expected_residual(self, step: Vector) -> float:
        """The residual (norm, scaled units) a Newton ``step`` from the last iterate is
        expected to leave: the model error per unit move that the last secant showed
        (:attr:`mismatch`), over the step's length; inf before a secant has checked the
        model, or for a step longer than that secant (the model is not trusted beyond the
        distance it was checked over)."""
        if self.mismatch is None:
            return math.inf
        checked = float(np.linalg.norm(self.checked_over))
        if checked == 0.0 or float(np.linalg.norm(step)) > checked:
            return math.inf
        return float(np.linalg.norm(self.mismatch)) * float(np.linalg.norm(step)) / checked

    def _settling(self) -> tuple[NDArray[np.float64] | ReducedJacobian,
                                 NDArray[np.float64] | None]:
        """What the settling rule judges by: a dense model's J (as updated so far) with the
        standard errors of its [A, B] block, or a slow model's operator."""
        if self.J is None:
            return self.operator, None
        return self.J, self.J_stderr

    def stalled(self, expected: float = 0.0) -> bool:
        """Whether a carried model (dense or slow) steers an exact iteration too slowly to be
        worth going on with: its residuals (in floor units) shrank over the last two
        iterations by less than a factor 4, and by less than the iteration's ``expected``
        contraction per iteration promises (a feedback loop leaves fast modes to decay at
        their own rate)."""
        if not self.model.carried or len(self.history) < 3 or self.history[-1].noisy:
            return False
        sizes = self._sizes()
        return sizes[2] > max(0.25, expected) * sizes[0]

    def _sizes(self) -> list[float]:
        """The last three iterates' residuals, in floor units (:meth:`stalled`)."""
        return [float(np.linalg.norm(np.append((it.y - it.z[:-1]) / it.y_stderr,
                                               it.g / it.g_noise)))
                for it in self.history[-3:]]

    def grown(self) -> bool:
        """Whether the residuals of a :meth:`stalled` iteration grew over its last two
        iterations (it diverged, rather than converging slowly)."""
        sizes = self._sizes()
        return sizes[2] > sizes[0]

    def _broyden(self) -> None:
        """Update of J's [A - I, B] rows from the last move (Broyden's rank-one rule) or, with
        ``secant_memory`` k > 1, the least-change update J += (Y - J S) S^+ that reproduces
        the residual changes Y of the last k moves S at once: for m = 1 two moves determine
        the row, where Broyden's rule forgets the first. Moves nearly in the span of later
        ones (QR pivot below ``SECANT_CUTOFF`` of the unit moves) are left out, newest kept."""
        move, change = self.secants[-1]
        size = float(move @ move)
        if size == 0.0:
            return
        m = move.size - 1
        if self.secant_memory == 1:
            self.J[:m] += np.outer(change - self.J[:m] @ move, move) / size
            return
        recent = self.secants[::-1][:min(self.secant_memory, m + 1)]
        lengths = np.array([np.linalg.norm(s) for s, _ in recent])
        recent = [pair for pair, length in zip(recent, lengths, strict=True) if length > 0]
        lengths = lengths[lengths > 0]
        S = np.array([s for s, _ in recent]).T / lengths
        Y = np.array([y for _, y in recent]).T / lengths
        pivots = np.abs(np.diag(np.linalg.qr(S, mode="r")))
        independent = int(np.argmin(pivots > SECANT_CUTOFF)) if np.any(
            pivots <= SECANT_CUTOFF) else pivots.size
        S, Y = S[:, :independent], Y[:, :independent]
        self.J[:m] += (Y - self.J[:m] @ S) @ np.linalg.pinv(S)

    def success(self, settled: Settled) -> Correction:
        """The settled point, moved into the model's coarse bounds where it lies within 3
        standard errors of them; one farther outside is no branch point (the iterates were
        evaluated clipped into the bounds, so nothing was simulated there), nor is one whose
        parameter lies outside its bounds (a noisy loop's estimate can extrapolate there; a
        detector's solve would otherwise hand it on to be simulated); that failure asks for
        no fresh model, as the step's judge, which refused such a point before, did not."""
        outside_bounds = parameter_outside(float(self.physical(settled.z)[1]),
                                           self.phi.model.parameter_bounds)
        if outside_bounds:
            return self.failure(outside_bounds, refresh=False,
                                beyond=self.past_bound(settled.z))
        scales = self.arc.scaling.scales[:-1]
        x = settled.z[:-1] * scales
        stderr = np.sqrt(np.clip(np.diag(settled.covariance)[:-1], 0, None)) * scales
        if self.rule.project_bounds and not np.any(stderr) and self.history:
            # an exact point is known to within its last correction (from the last iterate:
            # near a multiplier 1 the floor of the residuals is amplified in x) or the floor
            last = self.history[-1].z[:-1] * scales
            stderr = np.maximum(np.abs(x - last) / 3, self.floor(x))
        lo, hi = np.array(self.phi.model.coarse_bounds, dtype=np.float64).T
        outside = np.flatnonzero((x < lo - 3 * stderr) | (x > hi + 3 * stderr))
        if outside.size:
            j = int(outside[0])
            return self.failure(f"the loop settled at {self.phi.model.coarse_names[j]} = "
                                f"{x[j]:.4g}, outside its range [{lo[j]:g}, {hi[j]:g}]")
        z = np.append(np.clip(x, lo, hi) / scales, settled.z[-1])
        return Correction(True, "settled", len(self.loop), self.calls, z,
                          settled.covariance, tuple(self.loop), self.last_step)

    def failure(self, message: str, refresh: bool = True, beyond: int = 0) -> Correction:
        return Correction(False, message, len(self.loop), self.calls, history=tuple(self.loop),
                          last_step=self.last_step, refresh=refresh, beyond=beyond)

    def past_bound(self, z: Vector) -> int:
        """+1 (-1) where the scaled point z's p lies above (below) the parameter's bounds."""
        p = float(z[-1] * self.arc.scaling.scales[-1])
        lo, hi = self.phi.model.parameter_bounds
        return 1 if p > hi else -1 if p < lo else 0

    def out_of_range(self, z: Vector) -> str | None:
        """Why the scaled point z is not worth evaluating, or None: p outside its bounds, or
        z so far from the predictor (the rule's ``runaway``) that the iteration has left the
        arc (with an unbounded parameter it would otherwise run on while the state is
        clipped)."""
        p = float(z[-1] * self.arc.scaling.scales[-1])
        lo, hi = self.phi.model.parameter_bounds
        if not (np.isfinite(p) and lo <= p <= hi):
            return f"{self.phi.model.parameter} = {p:.4g} left its range [{lo}, {hi}]"
        distance = float(np.linalg.norm(z - self.arc.predictor))
        if self.rule.runaway and distance > self.rule.runaway * max(self.arc.step, 1.0):
            return (f"{self.phi.model.parameter} = {p:.4g} ran away from the arc: the iterate "
                    f"is {distance:.3g} scaled units from the predictor, for a step of "
                    f"{self.arc.step:.3g}")
        return None


