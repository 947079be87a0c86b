"""Pseudo-arclength continuation of coarse steady states: the driver every arclength
continuator shares, assembled from swappable stages (:class:`Stages`).

Each step: from the two last points, the secant and the arclength condition in scaled units
(:mod:`coarseframe.arc`); A and B estimated at the predictor by the linearizing estimator (for
deterministic models, by default, those of the last point, a chord that the corrector updates
by Broyden's rule as it goes, with a fresh estimate only where that fails); a corrector (the
paper's feedback loop, or Newton) iterated on the coarse timestepper until the noise-based
rule says it has settled (:mod:`coarseframe.settle`). A point is accepted only if
the corrector settled, the branch turned by less than ``max_turn`` degrees, and p stays in
range; otherwise the step is halved and retried (a too-large step is never accepted on another
branch), as it is when the simulator fails on the way (``failure_retries`` times in a row at
most: an overshoot past the unstable branch may blow a model up). Easy steps grow. After each
accepted point the detectors look for special points (:mod:`coarseframe.detect`).
"""

from __future__ import annotations

import functools
import logging
import math
from collections.abc import Sequence
from typing import Any

import attrs
import numpy as np
from numpy.typing import ArrayLike

from coarseframe.arc import (
    Arc,
    Scaling,
    point_tangent,
    returns_to_start,
    stacked,
    stacked_stderr,
    stretch,
    tangent_turn,
)
from coarseframe.coarse import CoarseTimestepper, Work
from coarseframe.correct import (
    Correction,
    Corrector,
    LinearModel,
    Model,
    linear_model,
    parameter_outside,
)
from coarseframe.detect import DetectionContext
from coarseframe.errors import InputError, LeftBounds, SimulatorError
from coarseframe.jacobian import FiniteDifference
from coarseframe.folds import hairpin, jumped, side_of_one, turns_back
from coarseframe.loopfit import LoopFit, absorb, change_rate
from coarseframe.observe import Broadcast, Observer
from coarseframe.params import bounded, switch
from coarseframe.protocols import Detector, Linearizer
from coarseframe.reduced import SlowModel
from coarseframe.results import (
    STOP_REASONS,
    Branch,
    BranchPoint,
    CoarseStep,
    Linearization,
    SpecialPoint,
    StepDecision,
    Stop,
    is_stable,
)
from coarseframe.settle import SettleRule
from coarseframe.subspace import SlowSubspace

log = logging.getLogger(__name__)

OWN_KEPT = 4
"""Points whose own linearization a trace keeps (``reuse_point_linearizations``): those the
fold detector and a retry can ask for again are the last two or three."""

END_SIGMAS = 4.0
"""How near the parameter's bound, in standard errors of the last point's p, a trace whose
corrector runs past it ends there (``bounded_end``); and how near p_range's end a trace has
reached it (``end_within_noise``)."""


@attrs.frozen
class Stages:
    """The swappable parts of a continuation: how A and B are estimated at each predictor,
    how the point on each arc is found, and which detectors look at every accepted point."""

    linearizer: Linearizer
    corrector: Corrector
    detectors: tuple[Detector, ...] = attrs.field(default=(), converter=tuple)


def _p_range(value: Any) -> tuple[float, float]:
    """Two numbers lo < hi, as a pair or a ``"lo,hi"`` string (the CLI's ``--option``)."""
    items = value.split(",") if isinstance(value, str) else value
    try:
        lo, hi = (float(v) for v in items)
    except (TypeError, ValueError):
        raise InputError(f"p_range must be two numbers lo,hi; got {value!r}") from None
    if not lo < hi:
        raise InputError(f"p_range = ({lo}, {hi}) must have lo < hi")
    return lo, hi


@attrs.frozen(kw_only=True)
class ContinuationConfig:
    """Step control and stopping, common to the feedback and Newton continuators."""

    step: float = bounded(0.7, 0.0, math.inf, lo_open=True,
                          doc="initial arclength step (scaled units: about one recent spacing)")
    step_min: float = bounded(0.01, 0.0, math.inf, lo_open=True, doc="smallest step tried")
    step_max: float = bounded(1.4, 0.0, math.inf, lo_open=True, doc="largest step")
    grow: float = bounded(1.4, 1.0, math.inf, doc="step growth after an easy point")
    shrink: float = bounded(0.5, 0.0, 1.0, lo_open=True, hi_open=True,
                            doc="step reduction after a rejected point")
    max_points: int = bounded(80, 3, math.inf, integer=True, doc="points on the branch")
    p_range: tuple[float, float] = attrs.field(
        default=(-math.inf, math.inf), converter=_p_range,
        metadata={"doc": "parameter window the trace stays in: it ends at a point that "
                         "settles beyond it, which it keeps (CLI default: the model's "
                         "trace_range)", "accepted": "two numbers lo,hi with lo < hi"})
    max_turn: float = bounded(35.0, 0.0, 90.0, lo_open=True,
                              doc="largest angle (degrees) between successive secants")
    max_iterations: int = bounded(40, 2, math.inf, integer=True,
                                  doc="safety cap on corrector iterations per point")
    settle_window: int = bounded(3, 2, math.inf, integer=True,
                                 doc="iterations the settling rule looks at")
    tolerance: float = bounded(1e-12, 0.0, math.inf, lo_open=True,
                               doc="noise floor (relative) for deterministic models")
    slow_tolerance: float = bounded(
        1e-8, 0.0, math.inf,
        doc="deterministic models on the slow subspace: the noise floor (relative) the "
            "trace's own points settle to, if above tolerance; the linearization at a point "
            "(forward differences, accurate to sqrt(eps), and Ritz pairs to the estimator's "
            "tolerance) knows it no better, while the last iterations to tolerance cost a "
            "Newton-Picard step and its products each. So do the Hopf detector's extra "
            "points (it locates a crossing to its precision, 1e-6); the fold detector's, "
            "whose positions locate a fold, keep tolerance (0: tolerance, as before log "
            "format 10)")
    scale_window: int = bounded(4, 2, math.inf, integer=True,
                                doc="points over which coordinate scales are taken")
    failure_retries: int = bounded(
        3, 0, math.inf, integer=True,
        doc="consecutive simulator failures met by halving the step before the trace stops "
            "with simulator_error (an overshoot where the model blows up; 0: stop at once), "
            "or left_bounds where the last was a state beyond the model's coarse_bounds")
    max_point_noise: float = bounded(
        0.25, 0.0, math.inf,
        doc="stochastic models: a corrected point whose standard error (the norm over its "
            "coordinates, in the scales of the points before it, which are at least 30 of "
            "their errors) exceeds this is refused as unresolved; a loop that settled on a "
            "poorly conditioned model extrapolates to such points (0: no limit)")
    detector_retries: bool = switch(True, doc=(
        "a simulator failure in a detector's extra solve (a fold's refinement, say) counts "
        "as one of the failure_retries, and the trace goes on with what the detector found "
        "(false: it ends the trace, as before log format 6)"))
    bounds_floor: float = bounded(
        1e-3, 0.0, 1.0,
        doc="a coordinate the branch has not moved (by a millionth of its declared bounds' "
            "width) is scaled by this fraction of that width, not by a vanishing spread")
    runaway: float = bounded(
        10.0, 0.0, math.inf,
        doc="a corrector gives up when its iterate gets this far from the predictor (scaled "
            "units per unit of max(step, 1)): the parameter ran away from the arc (0: never)")
    chord: bool = switch(True, doc=(
        "deterministic models: each arc's corrector starts from the linearization at "
        "the last point, Broyden-updated by its iterates, instead of a fresh estimate "
        "at the predictor (after a rejected step it gets one), and the point's "
        "linearization reuses the corrector's last coarse step"))
    settle_once: bool = switch(True, doc=(
        "deterministic models: settled at the one-step estimate of the first iterate "
        "whose residuals contract and would be inside the noise floor at the next one "
        "(or that the model predicted to within it), not after settle_window iterates "
        "inside it"))
    rms_distance: bool = switch(True, doc=(
        "arclength distances are root-mean-square over the coordinates (m = 1 "
        "unchanged), so that a step means the same number of point spacings whatever "
        "the number of variables (false: Euclidean, which shrinks the steps of a "
        "many-variable state)"))
    forward_points: bool = switch(True, doc=(
        "deterministic models with chord: a branch point's linearization is by "
        "forward differences against the corrector's last coarse step (m + 1 coarse "
        "steps, accuracy sqrt(eps)) when the estimator is finite-difference (or "
        "slow-subspace linearizing densely, m <= dense_below); the "
        "detectors' extra points, which locate folds, keep central ones"))
    slow_chord: bool = switch(True, doc=(
        "deterministic models on the slow subspace: each arc's corrector starts from the "
        "last point's slow linearization (its basis, image and B), carried to the "
        "predictor, instead of a fresh one there (after a rejected step, or where the "
        "carried model stalls, it gets one)"))
    slow_retry_chord: bool = switch(True, doc=(
        "with slow_chord: the retries of a rejected step start from the last point's slow "
        "linearization too (made at that point itself, it is not what failed, the step's "
        "length is), not from a fresh estimate at each shorter step's predictor (false: "
        "fresh ones, as before log format 9)"))
    retry_along_tangent: bool = switch(True, doc=(
        "after a rejected step, the next tries leave the last point along its branch "
        "tangent, not the secant (a stochastic model's from a linearization at the point "
        "itself, once per point): a step that ended at a fold leaves a secant pointing past "
        "it, whose hyperplanes meet the branch beyond almost tangentially, so that shorter "
        "steps do not help"))
    refuse_jumps: bool = switch(True, doc=(
        "a point is refused when p turned at the last point (beyond the noise) while the "
        "points either side of it lie on one side of a real multiplier at 1 (both "
        "decided): a fold lies between them only if one crossed, so the step jumped to "
        "another branch (false: accept it; the fold detector's missed_turns then reports "
        "the turn)"))
    jump_margin: float = bounded(1e-5, 0.0, 1.0, doc=(
        "exact models: refuse_jumps counts a point's side of 1 only where its real "
        "multipliers lie farther than this from 1: a slow-subspace point's Ritz values are "
        "accurate to the estimator's tolerance (1e-5), and along a flat fold, where |1 - mu| "
        "is about that, the points' tiny turns of p are their own error (0: every side "
        "counts, as before log format 13)"))
    stop_closed: bool = switch(True, doc=(
        "the trace stops, reason closed, once a step passes back over its first point "
        "heading the way the branch left it: the branch is closed (an isola), and going on "
        "would trace it again (false: on until another stop, as before log format 13)"))
    refuse_hairpins: bool = switch(True, doc=(
        "deterministic models: a point is refused, and a shorter step tried, where the "
        "cubic Hermite curve through it and the last point (with their tangents) turns "
        "twice in p: the step passed over a pair of folds (a narrow hysteresis loop), "
        "whose ends agree in stability and in the sign of dp/ds, so that no detector sees "
        "them; at the smallest step the point is kept (false: accepted, the folds "
        "unreported, as before log format 13)"))
    turn_noise_chord: bool = switch(True, doc=(
        "the turn a point's noise explains is that noise over its chord's length, not the "
        "step's: a loop that settled far along the arc's hyperplane (where the predictor "
        "overshot a hump of the branch and the hyperplane meets it again far away) has a long "
        "chord that the same noise tilts less (false: over the step, as before log format "
        "11, which let such a point through)"))
    reuse_point_linearizations: bool = switch(True, doc=(
        "stochastic models: a point linearized at itself (by the fold detector's "
        "relinearize, or for the tangent of a retried step) keeps that linearization for "
        "the rest of the trace instead of being linearized again, 2m + 3 coarse steps each "
        "time (false: each asks anew, as before log format 7)"))
    loop_fit: bool = switch(False, doc=(
        "stochastic models: each arc's corrector starts from the last point's "
        "linearization, updated by the coarse steps its loops measured (recursive least "
        "squares weighted by their noise, A and B drifting along the branch: "
        "coarseframe.loopfit), where that model predicts the coarse step at the predictor "
        "within noise (or with a drift grown at most 100 times) and tells the side of 1 of "
        "its multipliers beyond its errors; elsewhere, after a rejected step, where its "
        "loop fails or the loop's steps disagree with it, a fresh estimate on that step. A "
        "point carries the updated model and its errors (false: a fresh estimate at every "
        "predictor, 2m + 2 coarse steps)"))
    verify_points: bool = switch(True, doc=(
        "stochastic models: a settled point is taken only once a coarse step at the "
        "point itself leaves a residual within its noise (one coarse step per point; "
        "beyond a fold, where the flow is slow but nothing is steady, a loop's one-step "
        "estimates agree with each other at a place no coarse step was taken; false: "
        "taken as settled)"))
    confirm_horizon: float = bounded(
        0.0, 0.0, math.inf,
        doc="stochastic models with verify_points: the confirming coarse steps are chained "
            "from the point, ceil(confirm_horizon / gap) of them (at most confirm_max), gap "
            "being |1 - mu| less 3 standard errors for the loop's model's multiplier nearest 1 "
            "(a dense model; one step on the slow subspace): in a fold's ghost the flow per "
            "step is below the noise but keeps drifting, while a steady state's chained "
            "residual levels off within about 1/|1 - mu| steps. Off by default: at 40,000 "
            "sites 0.25 cost 7 % (17 % with loop_fit) more coarse steps per point "
            "(benchmarks/loop_reuse.md, 2026-12-24) (0: one step)")
    confirm_max: int = bounded(10, 1, math.inf, integer=True,
                               doc="most confirming coarse steps chained (confirm_horizon)")
    stop_on: tuple[str, ...] = attrs.field(
        default=(), converter=lambda kinds: tuple(
            k.strip() for k in (kinds.split(",") if isinstance(kinds, str) else kinds)
            if k.strip()),
        metadata={"doc": "kinds of special points (fold, hopf, ...) whose detection ends the "
                         "trace, stop reason special_point: a short local trace that only "
                         "has to locate one (empty: the trace goes on)",
                  "accepted": "special-point kinds, comma-separated"})
    adaptive_ensemble: bool = switch(False, doc=(
        "stochastic models: each arc (its estimate, corrector and point linearization) "
        "runs the first n of the model's realizations, n chosen so that the last point's "
        "standard error, scaled to n, would be ensemble_noise of the step (scaled units): "
        "fewer on smooth stretches, more where steps shrink at folds and where weak "
        "authority inflates p's error; within ensemble_min and the model's realizations, "
        "its budget per coarse step; a detector's extra solves choose theirs the same way "
        "from their own, shorter, steps (false: every coarse step runs them all)"))
    ensemble_noise: float = bounded(
        0.01, 0.0, 1.0, lo_open=True,
        doc="adaptive_ensemble: a point's standard error (norm over its coordinates, scaled "
            "units) aimed at, as a fraction of the step; with ensemble_noise * step_max "
            "below 1/30 (the scales' noise floor: 30 point errors) the aim never makes the "
            "noise set the scales, and where it already does (a coordinate the branch hardly "
            "moves) every realization runs")
    ensemble_min: int = bounded(10, 2, math.inf, integer=True,
                                doc="adaptive_ensemble: fewest realizations an arc runs")
    realization_budget: int = bounded(
        0, 0, math.inf, integer=True,
        doc="realization-runs the trace may spend after its start; once they are spent it "
            "stops, stop reason budget (0: no limit)")
    turn_from_tangent: bool = switch(True, doc=(
        "deterministic models: judge a step by the smaller of its turns from the "
        "secant and from the last point's tangent (a step that crossed a fold leaves "
        "a secant that cuts across it)"))
    turn_between_tangents: bool = switch(True, doc=(
        "deterministic models: step control aims at max_turn/3 of the angle between the "
        "branch tangents at a step's two ends (each oriented along its chord), the whole "
        "turn of the branch over it. The turn from one end's tangent to the chord, which "
        "still decides whether a step is refused, is half that on a circle and blind to "
        "where the branch bends after the chord: steps of the cubic S-curve went over a "
        "fold and along the whole unstable branch in two (false: step control by that "
        "turn too, as before log format 14)"))
    inner_points: bool = switch(True, doc=(
        "a detector's extra point between two points, solved by a step along the first "
        "one's tangent, that lands beyond either of them (projected on their chord: where "
        "the branch curves away from the tangent over a long bracket) is solved again on "
        "the chord's hyperplane at the same fraction, and none is taken where that one "
        "too lands outside (false: taken, as before log format 14: the Hopf detector's "
        "regula falsi then closed in on a place outside the crossing, 8e-5 off near the CO "
        "model's Bogdanov-Takens point, with an error bar of 6e-7)"))
    slow_points_on_floor: bool = switch(True, doc=(
        "an exact iteration on a slow-subspace model has settled only once its residuals are "
        "inside the floor (slow_tolerance): the one-step estimate by the slow model alone, "
        "which lacks what the Newton-Picard steps' Broyden updates and Krylov products "
        "learnt, does not contract as they did (false: settled where the iteration's rate "
        "promised the floor at the next iterate, as before log format 14: the tubular "
        "reactor's points were up to 2.7e-5 off, relative, with slow_tolerance 1e-8)"))
    bounded_end: bool = switch(True, doc=(
        "a step rejected because the corrector went past the parameter's bound, heading "
        "there from a point within 4 standard errors of p of it, where p_range ends no "
        "earlier, ends the trace (stop reason p_range): no point can settle beyond that end, "
        "and a noisy loop's iterates near it wander past (false: shorter steps until "
        "step_underflow, as before log format 14)"))
    floor_within_bounds: bool = switch(True, doc=(
        "exact models: an iterate's floor is tolerance relative to |x_j| plus 1, or plus the "
        "width of x_j's bounds where that is less (false: plus 1, as before log format 16: "
        "the cubic in units of 1e-6 in its own box had points known to 1e-6 of their size "
        "and folds 2.5e-9 off)"))
    jump_counted: bool = switch(True, doc=(
        "with refuse_jumps: exact neighbours of a turn of p between which the number of real "
        "multipliers above 1 changed did not jump to another branch (false: judged by the "
        "sign of prod(1 - mu) alone, as before log format 16: a fold with a branch point "
        "beside it crosses two, the sign stays, and every step past them was refused)"))
    edge_of_box: bool = switch(True, doc=(
        "a trace whose step fell below step_min after its first predictor from the last "
        "point left the coarse bounds (the branch runs out of the box, as where it meets a "
        "bound at a transcritical point) stops with left_bounds, saying where (false: "
        "step_underflow, as before log format 16, with the corrector's last failure only: "
        "'closed loop diverged: r = -3.3e5 left its range')"))
    end_within_noise: bool = switch(True, doc=(
        "noisy models: a trace whose last point's p lies within 4 of its standard errors of "
        "the end of p_range it heads for has reached it (false: a step shortened to end "
        "there, as before log format 16: shorter than the noise, its point landed behind "
        "the last one, and a Schlögl trace turned back at the end, traced the S-curve again "
        "and reported its folds twice)"))
    keep_step_length: bool = switch(True, doc=(
        "after a point, the step (in scaled units: recent spacings) grows by as much as the "
        "new scales measure the last chord longer than the old ones did (within step_max): "
        "the step's physical length then shrinks only when step control shrinks it. The "
        "scales are the recent spacings; after short steps at a fold they shrink with "
        "them, and a step in their units, growing by grow per point, shrank physically for "
        "a dozen points more (false: as before log format 14)"))

    project_bounds: bool = switch(True, doc=(
        "exact models: a corrector's iterate outside the coarse bounds is moved onto them "
        "before it is evaluated, and a point that settled outside them by no more than its "
        "last correction lies on them (false: evaluated clipped while the corrector went on "
        "from outside, as before log format 16: on a branch lying on a bound, predator = 0, "
        "past a transcritical point the iterates ran away from the bound 20-fold per "
        "iteration, and the settled points were refused at predator = -1.5e-10)"))

    @settle_window.validator
    def _no_contradictions(self, attribute: attrs.Attribute, value: int) -> None:
        """Options that contradict each other are refused, naming both. A field validator
        (on the last field involved; attrs runs validators once every field is set), not
        ``__attrs_post_init__``, so that subclasses with their own cannot skip it."""
        fields = attrs.fields_dict(ContinuationConfig)

        def shown(name: str) -> str:
            value = getattr(self, name)
            return f"{name} = {value!r}" + (" (the default)" if value == fields[name].default
                                           else "")

        for small, large in (("step_min", "step_max"), ("step_min", "step"),
                             ("step", "step_max"), ("settle_window", "max_iterations")):
            if getattr(self, small) > getattr(self, large):
                raise InputError(f"{shown(small)} must not exceed {shown(large)}")

    @property
    def rule(self) -> SettleRule:
        return SettleRule(window=self.settle_window, tolerance=self.tolerance,
                          runaway=self.runaway, once=self.settle_once,
                          verify=self.verify_points, confirm_horizon=self.confirm_horizon,
                          confirm_max=self.confirm_max,
                          approximate_on_floor=self.slow_points_on_floor,
                          project_bounds=self.project_bounds,
                          floor_within_bounds=self.floor_within_bounds)


def make_point(correction: Correction, arc: Arc, model: Model, spent: Work) -> BranchPoint:
    """The branch point of a successful correction, in physical units (a slow-subspace
    model's point carries no (m + 1)^2 covariance, only the standard errors)."""
    z = arc.scaling.to_physical(correction.z)
    scales = arc.scaling.scales
    covariance = correction.covariance * np.outer(scales, scales)
    stderr = np.sqrt(np.clip(np.diag(covariance), 0, None))
    fields = model.point_fields()
    if isinstance(model, LinearModel):
        fields["covariance"] = covariance
    return BranchPoint(x=z[:-1], x_stderr=stderr[:-1], p=z[-1], p_stderr=stderr[-1],
                       stable=is_stable(fields["eigenvalues"]), step_size=arc.step,
                       **attrs.asdict(spent), **fields)


class _Driver:
    """One trace: the stages, the configuration and what has been spent so far.

    ``chord`` is the linear model of the last accepted point when the next arcs may start
    from it (deterministic models with the ``chord`` option), else None.
    """

    def __init__(self, phi: CoarseTimestepper, stages: Stages, config: ContinuationConfig,
                 broadcast: Broadcast) -> None:
        self.phi, self.stages, self.config, self.broadcast = phi, stages, config, broadcast
        self.chord: Model | None = None
        """The last point's model, carried to the next arc (``chord`` for a dense one,
        ``slow_chord`` for a slow-subspace one)."""
        self.previous: Model | None = None
        """The last linear model made, a warm start for the next (slow-subspace basis)."""
        self.own: dict[int, tuple[BranchPoint, BranchPoint]] = {}
        """The last points linearized at themselves, by identity: (point, linearized)."""
        self.fit: LoopFit | None = None
        """The last point's model, updated by its loop's steps (``loop_fit``)."""
        self.fresh: tuple[np.ndarray, Linearization] | None = None
        """Where (physical z) the last fresh estimate of ``loop_fit`` was made, and it."""
        self.measured: tuple[BranchPoint, int] | None = None
        """The last accepted point and the ensemble size it was found with
        (``adaptive_ensemble``)."""
        self.fastest: np.ndarray | None = None
        """The fastest each entry of (A, B) has changed per scaled unit between successive
        fresh estimates of ``loop_fit`` so far (:func:`~coarseframe.loopfit.change_rate`)."""

    def scaling(self, points: Sequence[BranchPoint], noise: np.ndarray | None) -> Scaling:
        """Coordinate scales from the recent points (see :class:`Scaling`)."""
        model = self.phi.model
        bounds = np.array([*model.coarse_bounds, model.parameter_bounds], dtype=np.float64)
        widths = bounds[:, 1] - bounds[:, 0]
        floors = np.where(np.isfinite(widths), self.config.bounds_floor * widths, 0.0)
        return Scaling.from_points(points, self.config.scale_window, noise, floors,
                                   self.config.rms_distance)

    def ensemble_size(self, arc: Arc) -> int:
        """Realizations for ``arc`` (``adaptive_ensemble``): the last point's standard error,
        scaled like 1/sqrt(n) from the ensemble it was found with, brought to
        ``ensemble_noise`` of the arc's step; all of them for exact models or when off. A
        detector's arcs get theirs the same way: shorter steps (a fold's refinement), more
        realizations.

        The error is taken in the arc's own scales. Where a coordinate's scale is its noise
        floor (the branch moves it by less than 30 point errors: a flat stretch, weak
        authority), its scaled error stays about 1/30 whatever the ensemble, above the aim
        for ``ensemble_noise`` * ``step_max`` < 1/30, so such stretches run every
        realization: counting only the coordinates the branch moves let the noise of the
        others make spurious folds on the upper branch at 40,000 sites."""
        phi, config = self.phi, self.config
        if not (config.adaptive_ensemble and phi.stochastic) or self.measured is None:
            return phi.realizations
        last, measured_with = self.measured
        stderr = np.sqrt(np.clip(np.diag(last.z_covariance), 0, None))
        noise = float(np.linalg.norm(arc.scaling.to_scaled(stderr)))
        wanted = math.ceil(measured_with * (noise / (config.ensemble_noise * arc.step)) ** 2)
        size = min(max(wanted, config.ensemble_min), phi.realizations)
        log.debug("ensemble of %d for step %.3g: the last point's noise %.3g with %d",
                  size, arc.step, noise, measured_with)
        return size

    def linearize(self, z: np.ndarray) -> Model:
        """The linear model at the physical point z = (x, p)."""
        return self._estimate(self.stages.linearizer, z[:-1], float(z[-1]))

    def _estimate(self, linearizer: Linearizer, x: np.ndarray, p: float,
                  base: CoarseStep | None = None) -> Model:
        """The linear model at (x, p) by ``linearizer`` (on ``base`` if given), offered the
        last model made as a warm start (``previous=``, to linearizers that take one)."""
        previous = None if self.previous is None else self.previous.linearization
        self.previous = linear_model(linearizer, self.phi, x, p, self.broadcast, base=base,
                                     previous=previous)
        return self.previous

    def linearized_at(self, point: BranchPoint) -> BranchPoint:
        """``point`` carrying a linearization at itself: a stochastic model's points carry
        the one made at their predictor, so one is made there, once with
        ``reuse_point_linearizations`` (an exact model's point has its own already)."""
        if not self.phi.stochastic:
            return point
        kept = self.own.get(id(point))
        if kept is not None and kept[0] is point and self.config.reuse_point_linearizations:
            return kept[1]
        linearized = attrs.evolve(point, **self.linearize(stacked(point)).point_fields())
        self.own[id(point)] = (point, linearized)
        while len(self.own) > OWN_KEPT:
            del self.own[next(iter(self.own))]
        return linearized

    def corrected(self, arc: Arc, predictor: np.ndarray, *, carry: bool = False,
                  rough: bool = False) -> tuple[Model, Correction]:
        """The corrector's outcome on ``arc`` and the model it steered by, at an arc's
        physical predictor, its state moved into the coarse bounds (an extrapolated predictor
        may leave them). The model is the chord if there is one, from a coarse step at the
        predictor; where it fails (near a fold the last point's model may be poor), a fresh
        estimate there, on the same base step, gets its own try (a slow-subspace one
        warm-started from the last basis). With ``carry`` (the trace's own arcs, not a
        detector's) and ``loop_fit``, a stochastic model's arc starts the same way from the
        last point's fitted model (:meth:`_fitted`). The trace's own arcs, and a detector's
        ``rough`` ones, settle to ``slow_tolerance`` on an exact slow model."""
        own = carry or rough
        z = np.append(self.phi.clip(predictor[:-1]), predictor[-1])
        if carry and self.phi.stochastic and self.config.loop_fit:
            return self._fitted(arc, z)
        if self.chord is None:
            model = self.linearize(z)
            return model, self.correct(arc, model, own=own)
        carried = self.chord.carried_to(self.phi(z[:-1], float(z[-1])))
        correction = self.correct(arc, carried, own=own)
        if correction.success or not correction.refresh:
            return carried, correction
        base = carried.base
        model = self._estimate(self.stages.linearizer, base.x, base.p, base)
        return model, self.correct(arc, model, own=own)

    def _fitted(self, arc: Arc, z: np.ndarray) -> tuple[Model, Correction]:
        """The outcome on ``arc`` from the coarse step at the physical predictor ``z``, steered
        by the last point's fitted model updated by that step where the model predicted it
        (:meth:`~coarseframe.loopfit.LoopFit.carried`), tells the side of 1 and its loop
        settles; otherwise by a fresh estimate on the same step, which starts the fit anew
        with a drift that includes the fastest A and B have changed between successive fresh
        estimates (a fold ahead changes them faster than the flat branch before it)."""
        step = self.phi(z[:-1], float(z[-1]))
        fit = self.fit and self.fit.carried(step, float(np.linalg.norm(
            arc.scaling.to_scaled(z) - arc.scaling.to_scaled(np.append(self.fit.x,
                                                                       self.fit.p)))))
        if fit is not None:
            fit = fit.updated(step).recentred(step.x, step.p)
            model = LinearModel(fit.linearization(), step)
            if self._decided(model, z):
                correction = self.correct(arc, model)
                if correction.success:
                    self.fit = fit
                    return model, correction
                log.debug("loop_fit: the fitted model's loop failed (%s)",
                          correction.message)
            else:
                log.debug("loop_fit: the fitted model cannot tell the side of 1")
        elif self.fit is not None:
            log.debug("loop_fit: the fitted model missed the predictor's step")
        model = self._estimate(self.stages.linearizer, step.x, step.p, step)
        self.fit = None
        if isinstance(model, LinearModel):
            rate = None if self.fresh is None else change_rate(
                self.fresh[1], model.linearization, float(np.linalg.norm(
                    arc.scaling.to_scaled(z) - arc.scaling.to_scaled(self.fresh[0]))))
            if rate is not None:
                self.fastest = rate if self.fastest is None else np.maximum(self.fastest, rate)
            self.fresh = z, model.linearization
            self.fit = LoopFit.start(model.linearization, self.config.tolerance, self.fastest)
        return model, self.correct(arc, model)

    def _decided(self, model: LinearModel, z: np.ndarray) -> bool:
        """Whether a fitted model tells which side of 1 its real multipliers lie (the sign of
        prod(1 - mu) beyond its errors, as the fold detector asks of a point): what the
        point's stability, tangent and the fold tests take from it."""
        fields = model.point_fields()
        point = BranchPoint(x=z[:-1], x_stderr=np.zeros(z.size - 1), p=float(z[-1]),
                            p_stderr=0.0, stable=is_stable(fields["eigenvalues"]),
                            coarse_steps=0, **fields)
        return side_of_one(point) != 0

    def absorbed(self, correction: Correction, arc: Arc, model: Model) -> Model:
        """The model of an accepted point of the trace (``loop_fit``): the fit updated by the
        loop's steps after the predictor's, about the point. Where those steps disagreed with
        it beyond noise, the point keeps the model its loop steered by, and the next arc
        gets a fresh estimate."""
        if self.fit is None or not isinstance(model, LinearModel):
            return model
        base = model.base
        steps = [attrs.evolve(it, x=self.phi.clip(it.x)) for it in correction.history]
        steps = [it for it in steps if not (np.array_equal(it.x, base.x) and it.p == base.p
                                            and np.array_equal(it.mean, base.mean))]
        fit, consistent = absorb(self.fit, steps)
        z = arc.scaling.to_physical(correction.z)
        if not consistent:
            log.debug("loop_fit: the loop's steps disagree with the fitted model")
            self.fit = None
            return model
        self.fit = fit.recentred(z[:-1], float(z[-1]))
        return LinearModel(self.fit.linearization(), base)

    def at_point(self, correction: Correction, arc: Arc, *, forward: bool = False
                 ) -> Model:
        """The linear model at a corrected point: for exact models with the ``chord`` option,
        at the corrector's last iterate (within its last, contracting, correction of the
        point), on its coarse step, by the estimator; with ``forward`` and the
        ``forward_points`` option, a finite-difference estimator takes forward differences
        against that step (so does ``slow-subspace`` where it linearizes densely, m <=
        ``dense_below``). Otherwise a fresh estimate at the point itself."""
        step = correction.last_step
        if not self.config.chord or self.phi.stochastic or step is None:
            return self.linearize(arc.scaling.to_physical(correction.z))
        linearizer = self.stages.linearizer
        if forward and self.config.forward_points:
            if isinstance(linearizer, SlowSubspace) and self.phi.dim <= linearizer.dense_below:
                linearizer = linearizer.dense()
            if isinstance(linearizer, FiniteDifference):
                linearizer = attrs.evolve(linearizer, one_sided=True)
        return self._estimate(linearizer, step.x, step.p, step)

    def correct(self, arc: Arc, model: Model, *, own: bool = False) -> Correction:
        """The corrector's outcome on ``arc`` from ``model``; a point of the trace's ``own``
        on an exact slow model settles to ``slow_tolerance``."""
        rule = self.config.rule
        if own and isinstance(model, SlowModel) and not self.phi.stochastic \
                and self.config.slow_tolerance > rule.tolerance:
            rule = attrs.evolve(rule, tolerance=self.config.slow_tolerance)
        return self.stages.corrector.correct(self.phi, arc, model, rule,
                                             self.config.max_iterations, self.broadcast)

    def solve(self, arc: Arc, rough: bool = False) -> BranchPoint | None:
        """The branch point on ``arc``, with the eigenvalues of a linearization at the point
        (a detector's extra points), ``rough``ly as the trace's own where the detector asks
        no more; None if the corrector does not settle."""
        predictor = arc.scaling.to_physical(arc.predictor)
        lo, hi = self.phi.model.parameter_bounds
        if not lo <= predictor[-1] <= hi:  # an arc of a detector's choosing may leave them
            return None
        phi, ensemble = self.phi, self.phi.ensemble
        before = phi.work
        phi.ensemble = self.ensemble_size(arc)
        try:
            _, correction = self.corrected(arc, predictor, rough=rough)
            if not correction.success:
                return None
            model = self.at_point(correction, arc)
            return make_point(correction, arc, model, phi.work - before)
        finally:
            phi.ensemble = ensemble

    def passed_hairpin(self, first: BranchPoint, last: BranchPoint, scaling: Scaling) -> bool:
        """Whether a step from ``first`` to ``last`` passed over a pair of folds: their
        Hermite curve turns back in p (:func:`~coarseframe.folds.hairpin`), and so does the
        branch at the point solved on the chord's hyperplane between its two turns (a long
        step on a curved branch can fit such a curve; where that point is not found, or the
        simulator fails, nothing is confirmed)."""
        fraction = hairpin(first, last, scaling)
        if fraction is None:
            return False
        z0 = scaling.to_scaled(stacked(first))
        chord = scaling.to_scaled(stacked(last)) - z0
        length = float(np.linalg.norm(chord))
        try:
            middle = self.solve(Arc(z0, chord / length, fraction * length, scaling))
        except SimulatorError as exc:
            log.debug("the point between a step's two turns of p failed: %s", exc)
            return False
        return middle is not None and turns_back(first, middle, last, scaling)

    def detect(self, points: Sequence[BranchPoint], noise: np.ndarray | None,
               special: Sequence[SpecialPoint] = (), refutable: bool = True
               ) -> DetectionContext:
        """The detectors run at the newest point, before it is accepted (``special``: what
        they found before): their context holds what they found (``found`` past
        ``special``), a simulator failure that ended one of their solves, and why the newest
        point was refuted, if it was (``refutable``: the continuation would reject it, so
        the detectors after the refuting one do not run, and what it found is dropped)."""
        context = DetectionContext(self.phi, tuple(points),
                                   self.scaling(points, noise),
                                   self.config.tolerance, self.solve,
                                   linearizer=self.linearized_at, found=tuple(special),
                                   rough_solver=functools.partial(self.solve, rough=True),
                                   inner_points=self.config.inner_points)
        for detector in self.stages.detectors:
            found = tuple(detector.detect(context))
            if refutable and context.refuted is not None:
                break
            context.found += found
        return context


def trace_branch(phi: CoarseTimestepper, start: Sequence[BranchPoint], stages: Stages,
                 config: ContinuationConfig, *, name: str, observers: Sequence[Observer] = (),
                 start_noise: Sequence[np.ndarray] = (), continuator: str = "") -> Branch:
    """Continue the branch from the two points ``start`` (each with the linearization at
    itself, as :meth:`~coarseframe.continuators.Start.build` makes them) until a stop reason.
    ``phi``'s ensemble is the whole again afterwards (``adaptive_ensemble`` varies it).

    :param start_noise: standard errors of coarse steps taken at the start points (they
        floor the coordinate scales before the first estimate, see :class:`Scaling`).
    :param continuator: the continuator's name, recorded in the branch.
    """
    try:
        return _trace(phi, start, stages, config, name=name, observers=observers,
                      start_noise=start_noise, continuator=continuator)
    finally:
        phi.ensemble = phi.realizations


def _trace(phi: CoarseTimestepper, start: Sequence[BranchPoint], stages: Stages,
           config: ContinuationConfig, *, name: str, observers: Sequence[Observer],
           start_noise: Sequence[np.ndarray], continuator: str) -> Branch:
    broadcast = Broadcast(observers)
    driver = _Driver(phi, stages, config, broadcast)
    points = list(start)
    driver.own.update((id(point), (point, point)) for point in points)
    for index, point in enumerate(points):
        broadcast.notify("branch_point", StepDecision(True, "start", 0.0, index,
                                                      np.append(point.x, point.p), point))
    special: list[SpecialPoint] = []
    step = config.step
    failures = rejections = 0
    rejected = False
    heading_out = ""  # where the first step from the last point left the coarse bounds
    retry_from: BranchPoint | None = None
    """The last point, linearized at itself, whose tangent the retries of a rejected step
    follow (``retry_along_tangent``)."""
    at_start = phi.work
    driver.measured = points[-1], phi.realizations
    reason, message = "max_points", STOP_REASONS["max_points"]
    lo, hi = config.p_range
    noise = np.max(start_noise, axis=0) if start_noise else None
    stretch_from: Scaling | None = None
    """The scaling of the arc that found the newest point (``keep_step_length``)."""
    while len(points) < config.max_points:
        if config.realization_budget and (phi.work - at_start).realization_runs >= \
                config.realization_budget:
            reason, message = "budget", (f"{STOP_REASONS['budget']} "
                                         f"({config.realization_budget} realization-runs)")
            break
        scaling = driver.scaling(points, noise)
        if stretch_from is not None:
            step = min(step * max(1.0, stretch(points, stretch_from, scaling)),
                       max(step, config.step_max))
            stretch_from = None
        arc = Arc.through(points, step, scaling)
        phi.ensemble = driver.ensemble_size(arc)
        if rejected and config.retry_along_tangent:
            retry_from = retry_from or driver.linearized_at(points[-1])
            direction = point_tangent(retry_from, scaling, arc.tangent)
            if direction is not None:
                arc = attrs.evolve(arc, tangent=direction, curvature=None)
        arc = _limit_to_range(arc, points[-1].p, config.p_range,
                              points[-1].p_stderr if config.end_within_noise else 0.0)
        if arc is None:
            reason, message = "p_range", (f"{phi.model.parameter} reached the end of p_range "
                                          f"[{lo}, {hi}]")
            break
        # a step shortened at the end of p_range needs the noise of its own length
        phi.ensemble = driver.ensemble_size(arc)
        predictor = scaling.to_physical(arc.predictor)
        if not rejected:  # the first step from the last point: does the branch head out?
            heading_out = _outside_box(predictor, phi.model) if config.edge_of_box else ""
        before = phi.work
        iterations = beyond = 0
        try:
            model, correction = driver.corrected(arc, predictor, carry=True)
            iterations, beyond = correction.iterations, correction.beyond
            noise = model.base.stderr
            verdict, turn = _judge(correction, arc, points[-1], config,
                                   tangent=config.turn_from_tangent and not phi.stochastic,
                                   bounds=phi.model.parameter_bounds)
            if verdict is None and not phi.stochastic:  # exact eigenvalues, tangent at the point
                model = driver.at_point(correction, arc, forward=True)
            elif verdict is None and config.loop_fit:
                model = driver.absorbed(correction, arc, model)
        except SimulatorError as exc:
            failures += 1
            if failures > config.failure_retries:
                reason, message = _failed(exc)
                broadcast.notify("error", Stop(reason, message))
                break
            verdict = f"the simulator failed: {exc}"
        shorter = step * config.shrink >= config.step_min  # a retry would have a step left
        if verdict is None:
            point = make_point(correction, arc, model, phi.work - before)
            if config.turn_between_tangents and not phi.stochastic:
                across = tangent_turn(points[-1], point, scaling)
                turn = turn if across is None else across
            if config.refuse_jumps and jumped([*points[-2:], point], config.jump_margin,
                                              config.jump_counted):
                verdict = ("p turned at the last point, but no real multiplier crossed 1 "
                           "between its neighbours: the step jumped to another branch")
            elif (config.refuse_hairpins and not phi.stochastic and shorter
                  and driver.passed_hairpin(points[-1], point, scaling)):
                verdict = ("p turns back between the last point and this one: the step "
                           "passed over a pair of folds")
        if verdict is None:  # the detectors see the point before it is accepted
            kept = driver.chord, driver.measured
            driver.measured = point, phi.ensemble
            driver.chord = model if not phi.stochastic and (
                config.chord and isinstance(model, LinearModel)
                or config.slow_chord and isinstance(model, SlowModel)) else None
            detection = driver.detect([*points, point], noise, special, shorter)
            if shorter and detection.refuted is not None:
                verdict = detection.refuted
                driver.chord, driver.measured = kept
        if verdict is None:
            failures = 0
            points.append(point)
            broadcast.notify("branch_point", StepDecision(
                True, "accepted", step, len(points) - 1, predictor, point,
                correction.iterations, point.coarse_steps))
            found = list(detection.found[len(special):])
            for found_point in found:
                broadcast.notify("special_point", found_point)
            special.extend(found)
            failure = detection.failure
            if failure is not None:
                failures += 1
                if not config.detector_retries or failures > config.failure_retries:
                    reason, message = _failed(failure)
                    broadcast.notify("error", Stop(reason, message))
                    break
                log.info("a detector's solve failed, the trace goes on: %s", failure)
            stops = [s.kind for s in found if s.kind in config.stop_on]
            if stops:
                reason, message = "special_point", f"{stops[0]} found (stop_on)"
                break
            if not lo <= point.p <= hi:  # the predictor stayed inside, the loop settled past
                reason, message = "p_range", (f"{phi.model.parameter} = {point.p:.6g} settled "
                                              f"beyond the end of p_range [{lo}, {hi}]")
                break
            if config.stop_closed and returns_to_start(points, scaling):
                reason, message = "closed", (f"{STOP_REASONS['closed']}: the last step passed "
                                             f"over it, at {phi.model.parameter} = "
                                             f"{points[0].p:.6g}")
                break
            step = _next_step(step, turn, config)
            stretch_from = scaling if config.keep_step_length else None
            rejected, retry_from = False, None
            continue
        spent = (phi.work - before).coarse_steps
        if not (config.slow_retry_chord and isinstance(driver.chord, SlowModel)):
            driver.chord = None  # the model may be what failed: a fresh estimate
        driver.fit = None
        rejections += 1
        rejected = True
        broadcast.notify("branch_point", StepDecision(
            False, verdict, step, len(points), predictor, None, iterations, spent))
        log.info("step %.3g rejected: %s", step, verdict)
        if config.bounded_end and beyond and _at_bounded_end(points, beyond, config.p_range,
                                                              phi.model.parameter_bounds):
            reason, message = "p_range", (
                f"{phi.model.parameter} = {points[-1].p:.6g} is within {END_SIGMAS:g} "
                f"standard errors of the parameter's bound, where p_range [{lo}, {hi}] ends "
                f"too: {verdict}")
            break
        step *= config.shrink
        if step < config.step_min and heading_out:
            reason, message = "left_bounds", (
                f"{STOP_REASONS['left_bounds']}: the branch heads out of them at "
                f"{phi.model.parameter} = {points[-1].p:.6g} (the first step from there "
                f"predicted {heading_out}, and no shorter one was accepted: {verdict})")
            break
        if step < config.step_min:
            reason, message = "step_underflow", f"{STOP_REASONS['step_underflow']}: {verdict}"
            if not phi.stochastic:
                message += _not_isolated(points, phi.model.coarse_names)
            message += _expanding(points, phi.horizon)
            break
    branch = Branch(model=name, parameter=phi.model.parameter, points=points,
                    special_points=special, stop_reason=reason, rejected_steps=rejections,
                    continuator=continuator, **attrs.asdict(phi.work - at_start))
    broadcast.notify("stop", Stop(reason, message, branch))
    return branch


def _outside_box(predictor: np.ndarray, model: Any) -> str:
    """The first state coordinate of a physical ``predictor`` (x, p) outside the model's
    coarse bounds, as 'name = value, below (above) its bound', or empty where none is."""
    x = np.asarray(predictor[:-1], dtype=np.float64)
    lo, hi = np.array(model.coarse_bounds, dtype=np.float64).T
    for j in np.flatnonzero((x < lo) | (x > hi)):
        side, bound = ("below", lo[j]) if x[j] < lo[j] else ("above", hi[j])
        return f"{model.coarse_names[j]} = {x[j]:.4g}, {side} its bound {bound:g}"
    return ""


UNIT_MULTIPLIER = 1e-8
"""How near 1 a real multiplier of every exact point must be for a trace that fails to
step to say that its steady states are not isolated (:func:`_not_isolated`)."""


def _not_isolated(points: Sequence[BranchPoint], names: Sequence[str]) -> str:
    """Why an exact trace may fail to step, where every point has a real multiplier 1 (to
    :data:`UNIT_MULTIPLIER`): its steady states are not isolated (a model that conserves a
    quantity, given all the variables of a conserved sum), and the branch's direction is not
    defined; where the points carry A, the combination of the variables that multiplier
    keeps (its left eigenvector: what a conservation law conserves). Empty otherwise."""
    def unit(point: BranchPoint) -> bool:
        mu = point.multipliers
        return bool(np.any((np.abs(mu.imag) <= UNIT_MULTIPLIER)
                           & (np.abs(mu.real - 1) <= UNIT_MULTIPLIER)))

    if not points or not all(unit(point) for point in points):
        return ""
    hint = (f"; every point has a real multiplier within {UNIT_MULTIPLIER:g} of 1: its "
            "steady states are not isolated, as where the model conserves a quantity (all "
            "the variables of a conserved sum given as coarse variables), so that no branch "
            "direction is defined; give coarse variables without it (drop one of the sum)")
    last = points[-1]
    if last.A.size:
        values, vectors = np.linalg.eig(last.A.T)
        v = np.real(vectors[:, int(np.argmin(np.abs(values - 1)))])
        v = v / v[int(np.argmax(np.abs(v)))]
        hint += " (the combination that multiplier keeps: " + ", ".join(
            f"{name} {value:.3g}" for name, value in zip(names, v, strict=True)
            if abs(value) > 1e-3) + ")"
    return hint


EXPANDING = 100.0
"""How large the last point's largest |mu| must be for a trace that fails to step to say
that its horizon may be too long (:func:`_expanding`)."""


def _expanding(points: Sequence[BranchPoint], horizon: float) -> str:
    """Why a trace may fail to step where its last point's largest multiplier is above
    :data:`EXPANDING`: its mode grows that much over the horizon (|mu| = e^(lambda T)), and
    the corrector's linear model of Phi_T holds over ever smaller steps (a cubic's unstable
    branch at T = 50: |mu| up to 2000 before the steps underflowed; at T = 5, |mu| up to 150,
    it is traced). Empty otherwise."""
    largest = float(np.max(np.abs(points[-1].multipliers))) if points else 0.0
    if not largest > EXPANDING:
        return ""
    return (f"; the last point's largest multiplier is |mu| = {largest:.3g}: over the horizon "
            f"T = {horizon:g} its mode grows that much (|mu| = e^(lambda T), lambda = "
            f"{math.log(largest) / horizon:.3g} here, and it may grow further along the "
            "branch), and a linear model of Phi_T holds over ever smaller steps; a shorter "
            "horizon keeps |mu| moderate")


def _at_bounded_end(points: Sequence[BranchPoint], side: int, p_range: tuple[float, float],
                    bounds: tuple[float, float]) -> bool:
    """Whether the trace, heading for the parameter's bound on ``side`` (+1 upper, -1 lower)
    where p_range ends no earlier, has come within :data:`END_SIGMAS` standard errors of its
    last point's p of it: no point can settle beyond that end, and nearer it a noisy loop's
    iterates wander past; a point beyond p_range's end elsewhere ends the trace likewise."""
    end = bounds[1] if side > 0 else bounds[0]
    window_end = p_range[1] if side > 0 else p_range[0]
    last, before = points[-1].p, points[-2].p
    return (side * (window_end - end) >= 0 and side * (last - before) > 0
            and abs(end - last) <= END_SIGMAS * points[-1].p_stderr)


def _failed(exc: SimulatorError) -> tuple[str, str]:
    """The stop reason and message of a trace whose simulator failed once too often:
    ``left_bounds`` where the last failure was a state beyond the model's coarse_bounds."""
    if isinstance(exc, LeftBounds):
        return "left_bounds", f"{STOP_REASONS['left_bounds']}: {exc}"
    return "simulator_error", str(exc)


def _limit_to_range(arc: Arc, p1: float, p_range: tuple[float, float],
                    p1_stderr: float = 0.0) -> Arc | None:
    """The arc, shortened so that its predictor stays inside p_range; None at the boundary,
    or where the last point's p lies within :data:`END_SIGMAS` standard errors ``p1_stderr``
    of it (a shorter step than its noise lands anywhere around the last point, behind it
    too, and the branch's direction turns back). (The predictor bends with the branch's
    curvature, so one proportional cut may not do.)"""
    lo, hi = p_range
    shortened = arc
    for _ in range(20):
        predicted = float(shortened.scaling.to_physical(shortened.predictor)[-1])
        if lo <= predicted <= hi:
            return shortened
        boundary = hi if predicted > hi else lo
        if abs(boundary - p1) <= END_SIGMAS * p1_stderr:
            return None
        fraction = (boundary - p1) / (predicted - p1)
        if not 0 < fraction < 1 or shortened.step * fraction <= 1e-3 * arc.step:
            return None
        shortened = attrs.evolve(shortened, step=shortened.step * fraction * 0.999)
    return None


def _next_step(step: float, turn: float, config: ContinuationConfig) -> float:
    """Curvature control: aim at a turn of max_turn/3 per step, within shrink..grow."""
    target = config.max_turn / 3
    factor = config.grow if turn <= 0 else min(max(target / turn, config.shrink), config.grow)
    return float(min(max(step * factor, config.step_min), config.step_max))


def _local_turn(arc: Arc, last: BranchPoint, z: np.ndarray) -> float:
    """Angle (radians) between the branch tangent at the last point and the chord to the
    scaled point z (pi when the tangent is unknown). Where the last step crossed a fold, the
    secant cuts across the turn and meets the branch beyond at a large angle however short the
    next step is; the tangent at the point does not."""
    direction = point_tangent(last, arc.scaling, arc.tangent)
    if direction is None:
        return math.pi
    chord = np.asarray(z) - arc.z1
    cosine = float(direction @ chord) / float(np.linalg.norm(chord))
    return float(np.arccos(np.clip(cosine, -1.0, 1.0)))


def _judge(correction: Correction, arc: Arc, last: BranchPoint, config: ContinuationConfig,
           *, tangent: bool, bounds: tuple[float, float]) -> tuple[str | None, float]:
    """(None if the corrected point is acceptable else why not, its turn in degrees beyond
    what noise explains). A point outside the model's parameter ``bounds``, or one its noise
    leaves unresolved (``max_point_noise``), is refused. The
    turn is taken from the secant or, with ``tangent`` (exact models, whose points carry the
    linearization at the point itself), from the tangent at the last point, whichever is
    smaller."""
    if not correction.success:
        return correction.message, math.inf
    outside_bounds = parameter_outside(float(arc.scaling.to_physical(correction.z)[-1]), bounds)
    if outside_bounds:
        return outside_bounds, math.inf
    turn = arc.turn_angle(correction.z)
    if tangent:
        turn = min(turn, _local_turn(arc, last, correction.z))
    turn = math.degrees(turn)
    z_stderr = np.sqrt(np.clip(np.diag(correction.covariance), 0, None))
    noise = float(np.linalg.norm(z_stderr))
    if config.max_point_noise and noise > config.max_point_noise:
        return (f"the point found is not resolved: its standard error is {noise:.2g} of the "
                f"scales (max_point_noise {config.max_point_noise:g})"), math.inf
    last_stderr = arc.scaling.to_scaled(stacked_stderr(last))
    noise = math.degrees(arc.turn_noise(z_stderr, last_stderr,
                                        correction.z if config.turn_noise_chord else None))
    excess = max(turn - 3 * noise, 0.0)
    if excess > config.max_turn:
        return (f"branch turned by {turn:.0f} degrees (max_turn {config.max_turn:g} "
                f"+ {3 * noise:.0f} for noise)"), excess
    return None, excess


def describe_point(phi: CoarseTimestepper, x: ArrayLike, p: float, linearizer: Linearizer,
                   broadcast: Broadcast) -> tuple[BranchPoint, np.ndarray]:
    """A given starting point with its eigenvalues and tangent (from an estimate there), and
    the standard error of a coarse step there. The point itself is taken as exact."""
    x = phi.check_state(x)
    before = phi.work
    model = linear_model(linearizer, phi, x, phi.check_parameter(p), broadcast)
    fields = model.point_fields()
    point = BranchPoint(x=x, x_stderr=np.zeros_like(x), p=p, p_stderr=0.0,
                        stable=is_stable(fields["eigenvalues"]),
                        **attrs.asdict(phi.work - before), **fields)
    return point, model.base.stderr


def paper_step(phi: CoarseTimestepper, first: BranchPoint, second: BranchPoint, step: float,
               stages: Stages, config: ContinuationConfig, *,
               observers: Sequence[Observer] = ()) -> tuple[Correction, Arc, Model]:
    """One step exactly as the paper formulates it: natural units, a = (x1 - x0)/dS,
    beta = (p1 - p0)/dS (not normalized), predictor (x1, p1) + dS (a, beta)."""
    driver = _Driver(phi, stages, config, Broadcast(observers))
    z0, z1 = stacked(first), stacked(second)
    arc = Arc(z1, (z1 - z0) / step, step, Scaling(np.ones(phi.dim + 1)))
    model = driver.linearize(arc.predictor)
    return driver.correct(arc, model), arc, model
