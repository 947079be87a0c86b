"""Arclength continuators: the public base :class:`ArclengthContinuator` and the two built-ins,
``feedback`` (the paper's method) and ``newton`` (baseline).

An arclength continuator traces a branch from a :class:`Start` with the shared driver
(:mod:`coarseframe.continuation`), assembled from components (given as objects, or by
registry name through :meth:`Registry.create <coarseframe.plugins.Registry.create>`): the
linearizing ``estimator``, the ``detectors`` of special points and, for ``feedback``, the
``designer``. The two built-ins differ only in how the point on each arc is
found (their corrector): by the closed loop of a state-feedback controller on the parameter,
or by chord-Newton iteration on the augmented equations. A third party subclasses
:class:`ArclengthContinuator` and provides :meth:`~ArclengthContinuator.corrector`, or writes
any object with the :class:`~coarseframe.protocols.Continuator` protocol.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from typing import Any

import attrs
import numpy as np
from numpy.typing import ArrayLike

from coarseframe.coarse import CoarseTimestepper
from coarseframe.continuation import ContinuationConfig, Stages, describe_point, trace_branch
from coarseframe.correct import Corrector
from coarseframe.design import DiscreteLQR, PolePlacement, _check_poles, _to_poles
from coarseframe.errors import InputError, SimulatorError
from coarseframe.feedback import FeedbackCorrector
from coarseframe.folds import FoldDetector
from coarseframe.flip import FlipDetector
from coarseframe.hopf import HopfDetector
from coarseframe.jacobian import linearize, spectrum
from coarseframe.newton import NewtonCorrector
from coarseframe.observe import Broadcast, Observer
from coarseframe.params import bounded, component_field, switch
from coarseframe.protocols import Designer, Detector, Linearizer
from coarseframe.reduced import KRYLOV_TOLERANCE
from coarseframe.results import Branch, BranchPoint, SteadyState
from coarseframe.steady import approach, coarse_newton, relax
from coarseframe.subspace import SlowSubspace

log = logging.getLogger(__name__)


def _optional_vector(value: Any) -> tuple[float, ...] | None:
    return None if value is None else tuple(float(v) for v in np.atleast_1d(value))


START_ATTEMPTS = 3
"""Deterministic models: simulations a start runs at one parameter value, each going on from
where the last one stopped, before it gives up."""


def _steady_state(phi: CoarseTimestepper, x: np.ndarray, p: float, transient: float,
                  broadcast: Broadcast) -> SteadyState:
    """A stable steady state at ``p`` to start from: the slow transient from ``x`` run
    through with growing horizons for up to ``transient`` horizons of simulated time
    (:func:`~coarseframe.steady.approach`), then simulation at the model's horizon until
    nothing visibly changes (:func:`~coarseframe.steady.relax`). A deterministic model's
    simulation that does not settle is finished by coarse Newton from where it stopped,
    taken where the state it finds is stable (a slow approach the iteration's tolerance
    would need thousands of steps for); where that fails too, the simulation goes on from
    there, up to :data:`START_ATTEMPTS` times (a transient that passed near a saddle, say,
    and was leaving it)."""
    spent = 0
    for _ in range(1 if phi.stochastic else START_ATTEMPTS):
        near, used = approach(phi, x, p, budget=transient) if transient > 0 else (x, 0)
        # a deterministic simulation that does not settle is finished by Newton below
        steady = relax(phi, near, p) if phi.stochastic else _quietly(relax, phi, near, p)
        spent += used + steady.coarse_steps
        if steady.success or phi.stochastic:
            break
        solved = _stable_newton(phi, steady)
        spent += solved.coarse_steps
        if solved.success:
            log.info("simulation at %s = %g: %s", phi.model.parameter, p, solved.message)
            steady = solved
            break
        x = steady.x
    steady = attrs.evolve(steady, coarse_steps=spent)
    broadcast.notify("estimate", steady)
    if not steady.success:
        raise InputError(f"no stable steady state found by simulation at "
                         f"{phi.model.parameter} = {p:g} from x = {x.tolist()}: "
                         f"{steady.message}; give --x-start or two starting points instead")
    return steady


def _stable_newton(phi: CoarseTimestepper, simulated: SteadyState) -> SteadyState:
    """The steady state coarse Newton finds from where a simulation stopped, successful only
    where a linearization there has every |mu| < 1."""
    solved = _quietly(coarse_newton, phi, simulated.x, simulated.p)
    if not solved.success:
        return solved
    linearization = linearize(phi, solved.x, solved.p, parameter=False)
    radius = spectrum(linearization).spectral_radius
    steps = solved.coarse_steps + linearization.coarse_steps
    message = (f"{simulated.message}; coarse Newton from there: {solved.message}, "
               f"|mu| = {radius:.4g}")
    return attrs.evolve(solved, success=bool(radius < 1), spectral_radius=radius,
                        coarse_steps=steps, message=message)


def _polished(phi: CoarseTimestepper, x: np.ndarray, p: float, iterations: int) -> np.ndarray:
    """A known start point's state solved at ``p`` by coarse Newton (an interpolated point is
    off the branch where the branch curves); kept as given where Newton fails."""
    lo, hi = phi.model.parameter_bounds
    if not lo <= p <= hi:
        raise InputError(f"a start point's {phi.model.parameter} = {p:.6g} lies outside the "
                         "parameter's bounds")
    solved = _quietly(coarse_newton, phi, x, p, max_iter=iterations)
    return phi.clip(solved.x) if solved.success else x


def _quietly(solver: Callable[..., SteadyState], *args: Any, **kwargs: Any) -> SteadyState:
    """A steady-state ``solver`` (coarse Newton, a simulation) without its warning on
    failure: here a failed attempt is expected, and handled (a start that fails in the end
    says why)."""
    steady = logging.getLogger("coarseframe.steady")
    level = steady.level
    steady.setLevel(logging.ERROR)
    try:
        return solver(*args, **kwargs)
    finally:
        steady.setLevel(level)


def default_start_states(model: Any) -> list[np.ndarray]:
    """Where a start simulates from when it names no state, in the order tried: the model's
    optional ``start_state`` alone (for a model whose box holds states it refuses, e.g.
    coverages that must sum to at most 1), else the middle of its coarse bounds (0 where
    unbounded), then the box's lower and upper corners (where finite): from the middle a
    simulator may blow up (a stiff reaction at a high temperature) or the simulation find
    no stable state, from a corner another basin."""
    declared = getattr(model, "start_state", None)
    if declared is not None:
        return [np.asarray(declared, dtype=np.float64)]
    lo, hi = np.array(model.coarse_bounds, dtype=np.float64).T
    states = [np.where(np.isfinite(lo + hi), (lo + hi) / 2, 0.0)]
    states += [corner for corner in (lo, hi) if np.all(np.isfinite(corner))]
    return states


def parameter_step(p: float, fraction: float, window: tuple[float, float]) -> float:
    """``fraction`` of p's size (at least 1), or of the window's width where that is less:
    a parameter whose whole range is narrower than 1 is not stepped out of it."""
    return fraction * min(max(1.0, abs(p)), window[1] - window[0])


@attrs.frozen(kw_only=True)
class Start:
    """Where a trace begins: two known points, or a parameter value to simulate at (None: the
    continuator's default, the lower end of its p_range).

    Known points may be approximate (interpolated, as a fold sweep's local traces start):
    with ``polish`` each is first solved at its p by that many coarse Newton updates at most
    (kept as given where Newton fails), on the trace's own timestepper, so that the polish
    is part of the run and its log.

    From a parameter value the first point is the stable steady state reached by simulation
    from ``x`` (default: each of :func:`default_start_states` until one settles), the second
    the one reached at ``p + direction * first_step * min(max(1, |p|), w)`` from the first,
    w the width of the trace's window in p (its p_range within the parameter's bounds): a
    parameter whose whole range is narrower than 1 is not stepped out of it. The simulation first runs
    through the transient with growing horizons, for up to ``transient`` model horizons of
    simulated time, then settles at the model's own horizon.
    """

    points: tuple[tuple[tuple[float, ...], float], ...] | None = None
    p: float | None = None
    x: tuple[float, ...] | None = attrs.field(default=None, converter=_optional_vector)
    direction: int = 1
    first_step: float = bounded(0.05, 0.0, math.inf, lo_open=True,
                                doc="relative parameter step to the second starting point")
    transient: float = bounded(1000.0, 0.0, math.inf,
                               doc="simulated time, in horizons T, the start may spend on a "
                                   "transient with growing horizons (0: none)")
    polish: int = bounded(0, 0, 1000, integer=True,
                          doc="coarse Newton updates allowed to solve each known point at its "
                              "p before the trace (0: taken as given)")

    @classmethod
    def from_points(cls, x0: ArrayLike, p0: float, x1: ArrayLike, p1: float, *,
                    polish: int = 0) -> Start:
        return cls(points=((tuple(np.atleast_1d(x0).astype(float)), float(p0)),
                           (tuple(np.atleast_1d(x1).astype(float)), float(p1))),
                   polish=polish)

    @classmethod
    def at_parameter(cls, p: float, x: ArrayLike | None = None, direction: int = 1,
                     first_step: float = 0.05, transient: float = 1000.0) -> Start:
        if direction not in (1, -1):
            raise InputError(f"direction = {direction!r}; accepted: 1 or -1")
        return cls(p=float(p), x=x, direction=direction, first_step=first_step,
                   transient=transient)

    def build(self, phi: CoarseTimestepper, linearizer: Linearizer, broadcast: Broadcast,
              default_p: float, window: tuple[float, float] = (-math.inf, math.inf),
              ) -> tuple[list[BranchPoint], list[np.ndarray]]:
        """The two starting points (with eigenvalues) and the coarse-step noise at each;
        ``default_p`` is where to simulate when the start names no parameter value, ``window``
        the trace's p_range."""
        if self.points is not None:
            known = [(np.asarray(x, dtype=np.float64), p) for x, p in self.points]
            if self.polish:
                solved = [(_polished(phi, x, p, self.polish), p) for x, p in known]
                # near a fold each p has two states: a polish that swapped the points' order
                # along the branch would reverse the trace's direction
                given, polished = (np.append(*b) - np.append(*a) for a, b in (known, solved))
                known = solved if float(given @ polished) > 0 else known
            described = [describe_point(phi, x, p, linearizer, broadcast) for x, p in known]
            if np.allclose(np.append(*known[0]), np.append(*known[1])):
                raise InputError("the two starting points coincide; give two distinct points")
            return [d[0] for d in described], [d[1] for d in described]
        p0 = phi.check_parameter(default_p if self.p is None else self.p)
        lo, hi = phi.model.parameter_bounds
        within = (max(window[0], lo), min(window[1], hi))
        p1 = phi.check_parameter(p0 + self.direction * parameter_step(p0, self.first_step,
                                                                       within))
        points, noises = [], []
        x = None
        for p in (p0, p1):
            before = phi.work
            if x is None:
                steady = self._first_steady_state(phi, p, broadcast)
            else:
                steady = _steady_state(phi, x, p, self.transient, broadcast)
            point, noise = describe_point(phi, steady.x, p, linearizer, broadcast)
            spent = phi.work - before
            points.append(attrs.evolve(point, x_stderr=steady.x_stderr,
                                       coarse_steps=point.coarse_steps + steady.coarse_steps,
                                       realization_runs=spent.realization_runs,
                                       events=spent.events))
            noises.append(noise)
            x = steady.x
        return points, noises

    def _first_steady_state(self, phi: CoarseTimestepper, p: float,
                            broadcast: Broadcast) -> SteadyState:
        """The steady state the first point starts at: from ``x``, or else from each of
        :func:`default_start_states` in turn until one settles (a simulator failure there
        counts as that state's failure; where all fail, the error names each)."""
        if self.x is not None:
            return _steady_state(phi, np.asarray(self.x), p, self.transient, broadcast)
        failures = []
        for x in default_start_states(phi.model):
            try:
                return _steady_state(phi, x, p, self.transient, broadcast)
            except (InputError, SimulatorError) as exc:
                failures.append(str(exc))
        if len(failures) == 1:
            raise InputError(failures[0])
        raise InputError(f"no stable steady state found by simulation at "
                         f"{phi.model.parameter} = {p:g} from any default start state: "
                         + "; ".join(failures))


def _label(value: Any) -> str:
    """How an error names a component: its class."""
    return type(value).__name__


def _require(value: Any, protocol: type, kind: str, problem: str) -> None:
    if isinstance(value, str):
        raise InputError(f"{kind} {value!r} is a registry name: build the continuator with "
                         f"Registry.create(...), which resolves names, or pass the {kind} "
                         "object")
    if not isinstance(value, protocol):
        raise InputError(f"{kind} {_label(value)} {problem}")


@attrs.frozen(kw_only=True)
class ArclengthContinuator(ContinuationConfig):
    """Base class of continuators built on the pseudo-arclength driver: subclass it, give the
    class a ``kind`` (its registry name, recorded in the branch) and implement
    :meth:`corrector`; step control, the start, estimation and detection come with it.

    ``estimator`` and ``detectors`` are component objects; :meth:`Registry.create
    <coarseframe.plugins.Registry.create>` also takes their registry names.
    """

    estimator: Linearizer = component_field(
        "estimator", SlowSubspace,
        doc="linearizing estimator of A and B at each predictor (default slow-subspace: "
            "finite differences up to m = 16, the matrix-free slow subspace above)",
        accepted="an estimator with linearize() (registry name or object)")
    detectors: tuple[Detector, ...] = component_field(
        "detector", lambda: (FoldDetector(), HopfDetector(), FlipDetector()), many=True,
        doc="detectors of special points, run at every corrected point before it is "
            "accepted",
        accepted="detectors (registry names, comma-separated, or objects)")

    kind = ""

    def corrector(self) -> Corrector:
        """How the point on each arc is found (see :mod:`coarseframe.correct`)."""
        raise NotImplementedError(f"{type(self).__name__} must implement corrector()")

    def __attrs_post_init__(self) -> None:
        _require(self.estimator, Linearizer, "estimator", "cannot linearize (it has no "
                 "linearize(phi, x, p, base=...) method); a continuation needs A and B, e.g. "
                 "'finite-difference' or 'regression'")
        for detector in self.detectors:
            _require(detector, Detector, "detector", "has no detect(context) method")

    def stages(self) -> Stages:
        """The driver's stages: the estimator, the corrector and the detectors."""
        return Stages(self.estimator, self.corrector(), self.detectors)

    def trace(self, phi: CoarseTimestepper, start: Start | None = None, *,
              observers: Sequence[Observer] = (), name: str | None = None) -> Branch:
        """Trace the branch of ``phi`` from ``start`` (default: simulate at the lower end of
        ``p_range``, or at the model's configured parameter, and go up in p)."""
        stages = self.stages()
        lo = self.p_range[0]
        default_p = lo if math.isfinite(lo) else phi.model.parameter_default
        points, noises = (start or Start()).build(phi, stages.linearizer, Broadcast(observers),
                                                  default_p, self.p_range)
        return trace_branch(phi, points, stages, self, name=name or phi.name,
                            observers=observers, start_noise=noises, continuator=self.kind)


DEFAULT_POLES = (0.05, 0.02)


@attrs.frozen(kw_only=True)
class FeedbackContinuator(ArclengthContinuator):
    """The paper's method: a state-feedback loop on the parameter settles on each branch
    point, stable or unstable.

    The gains come from ``designer`` (a registry name or object; default: pole placement at
    ``poles`` for exact models, LQR with default weights for stochastic ones, ``noisy_lqr``).
    The default poles are nearly deadbeat (the paper used 0.93 and 0.91): the loop
    then reaches the point in two or three coarse steps, and the settling rule's window does
    the rest; every coarse step of a microscopic simulator is costly. On a stochastic model
    they can cost more than they save: where a slow mode the parameter hardly reaches must
    be moved (the CO-oxidation KMC's unstable focus, PBH margins 0.05-0.08), placing it near
    0 takes gains of 40-170 that turn the noise of the steps and the errors of the estimated
    A and B into parameter moves that show in every residual (13-28 times the noise by
    :func:`~coarseframe.design.noise_amplification`): no loop settles. LQR keeps the gains
    on such modes small (1.3-3 there) and lets them relax at their own pace. On
    deterministic models the loop steps to its model's one-step estimate wherever that model has been checked
    (``finish``, ``secant_memory``; see :mod:`coarseframe.feedback`).
    """

    designer: Designer | None = component_field(
        "designer", lambda: None,
        doc="controller designer; None: pole placement at poles (stochastic models: dlqr, "
            "see noisy_lqr)",
        accepted="a designer (registry name or object), or None")
    poles: tuple[complex | float, ...] | None = attrs.field(
        default=None, converter=attrs.converters.optional(_to_poles),
        validator=attrs.validators.optional(_check_poles),
        metadata={"doc": "closed-loop poles of the default designer, slowest first "
                         "(None: 0.05,0.02)",
                  "accepted": "numbers inside the unit circle, complex ones in pairs"})
    fast: float = bounded(0.5, 0.0, 1.0, doc="open-loop modes with |mu| below stay in place")
    finish: float = bounded(
        1.0, 0.0, math.inf,
        doc="deterministic models: the loop steps to its one-step estimate (a Newton step) "
            "where its model, checked along its last secant (the last move, or the step "
            "from the last point to the predictor), is expected to leave at most this share "
            "of the residual, no farther than that secant (0: the closed loop alone)")
    slow_finish: bool = switch(True, doc=(
        "with finish, an exact model's loop on the slow subspace takes the Newton-Picard "
        "step too, on its reduced operator Broyden-updated along the loop's moves, checked "
        "along the last move (false: the closed loop alone there, as before log format 9, "
        "whose gains, designed on the slow model, miss a non-normal model's coupling of "
        "the complement into the slow coordinates)"))
    stall_krylov: int = bounded(
        6, 0, 50, integer=True,
        doc="with slow_finish: where the carried slow model's loop stalls, it goes on by "
            "Newton-Picard steps refined by up to this many Jacobian-vector products at the "
            "iterate (one coarse step each, as newton's krylov) instead of starting again "
            "from the predictor with a fresh estimate (0: a fresh estimate, as before log "
            "format 10)")
    secant_memory: int = bounded(
        2, 1, math.inf, integer=True,
        doc="deterministic models: secants (up to m + 1: the loop's moves, and the step from "
            "the last point to the predictor) the carried model is fitted to after each "
            "iteration (1: Broyden's rank-one rule on the last move)")
    slow_fallback: bool = switch(True, doc=(
        "the default designer, with fewer poles than modes, redoes a whole-spectrum "
        "placement that misses on the slow modes alone, leaving the fast ones in place "
        "(false: the miss is a design failure)"))
    slow_first_step: bool = switch(True, doc=(
        "with slow_finish, the loop's first iterate has the carried slow model's "
        "Newton-Picard step too, taken where the closed-loop move (gains designed on a model "
        "no secant has checked yet) would run away from the arc or leave the parameter's "
        "range (false: that move stands and the step is rejected, as before log format 12)"))
    commensurate: bool = switch(True, doc=(
        "on the slow subspace the designer sees the slow coordinates in the arc's scaled "
        "units, as a dense model's state and the arclength coordinate are (false: V^T dx in "
        "physical units, as before log format 12: where the variables' scales differ, the "
        "PBH test finds the parameter without authority and LQR weighs unlike units)"))
    must_move_fallback: bool = switch(True, doc=(
        "a failed design of every mode with |mu| >= fast (clustered slow modes that one "
        "input cannot place apart) is redone on the modes that must move, |mu| >= 1, the "
        "others left to relax at their own pace (false: the failure rejects the step, as "
        "before log format 12)"))
    newton_fallback: bool = switch(True, doc=(
        "deterministic models: where no design exists because the parameter has no "
        "authority over a mode that must move (an unstable mode p does not reach, such as a "
        "spatial mode of a uniformly actuated PDE), the arc's point is found by "
        "Newton(-Picard) steps on the same model, as newton finds it (false: the step is "
        "rejected, and such a stretch of branch ends the trace, as before log format 13)"))
    noisy_lqr: bool = switch(True, doc=(
        "with no designer and no poles given, a stochastic model's loop is designed by LQR "
        "with default weights (dlqr), an exact model's by pole placement at the default "
        "poles (false: pole placement for every model)"))

    kind = "feedback"

    def __attrs_post_init__(self) -> None:
        super().__attrs_post_init__()
        if self.designer is not None:
            _require(self.designer, Designer, "designer", "has no design(A, B) method")
        if self.designer is not None and self.poles is not None:
            raise InputError(f"poles configure the default designer; with designer "
                             f"{_label(self.designer)} set that designer's own options instead")

    def corrector(self) -> Corrector:
        designer = self.designer or PolePlacement(poles=self.poles or DEFAULT_POLES,
                                                  slow_fallback=self.slow_fallback)
        default = self.designer is None and self.poles is None
        return FeedbackCorrector(designer, fast=self.fast, finish=self.finish,
                                 slow_finish=self.slow_finish,
                                 stall_krylov=self.stall_krylov,
                                 slow_first_step=self.slow_first_step,
                                 commensurate=self.commensurate,
                                 must_move_fallback=self.must_move_fallback,
                                 newton_fallback=self.newton_fallback,
                                 secant_memory=self.secant_memory,
                                 noisy_designer=DiscreteLQR() if default and self.noisy_lqr
                                 else None)


@attrs.frozen(kw_only=True)
class NewtonContinuator(ArclengthContinuator):
    """Classical coarse pseudo-arclength continuation: chord-Newton on the augmented equations
    with Jacobians estimated at each predictor."""

    krylov: int = bounded(
        6, 0, 50, integer=True,
        doc="exact models on the slow subspace: most Jacobian-vector products (one coarse "
            "step each) that refine a Newton-Picard step, by GMRES preconditioned with the "
            "slow model, where a non-normal A couples the basis's complement into the slow "
            "coordinates (0: plain Newton-Picard; 3 before log format 9)")
    krylov_tolerance: float = bounded(
        KRYLOV_TOLERANCE, 0.0, 1.0, lo_open=True, hi_open=True,
        doc="the refinement stops once the linearized residual is this fraction of the "
            "residual")
    refresh_diverged: bool = switch(False, doc=(
        "exact models on the slow subspace: where the carried slow model's iteration "
        "diverges (leaves the parameter's range or the arc, or stalls with grown residuals), "
        "a fresh estimate at the predictor gets its own try (false: only where it converged "
        "too slowly; a diverging one is the step overshooting out of the linear regime, and "
        "a fresh model made at the same predictor diverges the same way, so the step is "
        "shortened instead; true as before log format 9)"))

    kind = "newton"

    def corrector(self) -> Corrector:
        return NewtonCorrector(self.krylov, self.krylov_tolerance, self.refresh_diverged)
