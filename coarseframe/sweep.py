"""Fold curves of stochastic models: a sweep in the second parameter, with confidence bands.

The deterministic path (:mod:`coarseframe.codim2`) continues a fold as a fixed point of a
map whose test function is a difference quotient of A - I estimated inside each step: on a
noisy model that nested estimate drowns. The sweep instead steps the second parameter p2 and,
at each value, locates the fold(s) in p1 by a short local one-parameter trace of the ordinary
continuator and fold detector, which give each fold its location and standard error (the
band). The local trace stops once it has found the fold (``stop_on``).

Each local trace starts from the previous p2's located fold and its own points: two points
on the fold's outer side (the side away from the other fold), interpolated along the
previous local trace at scaled distances 2h and h from the fold (h a fraction ``spread`` of
the two folds' scaled separation), then shifted along the fold curve's slope estimated from
the last two folds. So the sweep depends neither on the spacing of the original branch nor
on that of its own traces. At the first value the previous trace is the one-parameter
branch the folds were found on.

Both folds of an S-curve are followed. A fold found far from where its track's slope puts
it, nearer the other track's, or not resolved from the other fold by its errors, is not
taken. A value where no fold is taken is tried again (``retries``) from start points closer
to the predicted fold (a start beyond where the branch turns has no steady state) and, on a
stochastic model, with fresh seeds (a noisy trace misses its fold by chance). When it still
finds none, the step is
halved back from the last value where all were found, and later steps bisect toward the failed value; after
``halvings`` failures in a row, or once the bisection is finer than the step of the first
failure / 2^``halvings``, the folds have vanished: the cusp has been passed. The cusp is then located by a weighted least-squares fit
of its normal form to the fold pairs nearest it (:func:`fit_cusp`): the folds' p1 separation
grows as t^(3/2) and their mid-point is smooth in t = |p2c - p2|, their state separation as
t^(1/2).

The sweep announces its own records to its observers on topic :data:`SWEEP` (what it
follows, :class:`SweepStart`; each attempt at a value, :class:`SweepValue`; the outcome,
:class:`SweepResult`), and runs each local trace through a :data:`Tracer`: by default on a
coarse timestepper of its own; :mod:`coarseframe.log.sweep` runs them as runs of a log.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any, ClassVar

import attrs
import numpy as np
from numpy.typing import NDArray

from coarseframe.coarse import CoarseTimestepper, ExecutorChoice
from coarseframe.arc import ABSOLUTE_FLOOR
from coarseframe.continuators import ArclengthContinuator, NewtonContinuator, Start
from coarseframe.errors import InputError, SimulatorError
from coarseframe.fields import vector_field
from coarseframe.folds import FoldDetector
from coarseframe.hopf import HopfDetector
from coarseframe.observe import Broadcast, Observer
from coarseframe.params import bounded, switch
from coarseframe.protocols import Timestepper
from coarseframe.results import Branch, BranchPoint, SpecialPoint

Vector = NDArray[np.float64]
log = logging.getLogger(__name__)

FOLD = "fold"
HOPF = "hopf"
CUSP = "cusp"
BOGDANOV_TAKENS = "bogdanov-takens"
SWEEP = "sweep"
"""The topic of a sweep's own records."""
COMPONENTS = ("continuator", "detector")
"""The sweep fields that are components (Python objects), not options."""
EXACT_FLOOR = 1e-9
"""A fold's p1 standard error in the cusp fit is at least this times (1 + |p1|): the
refinement of an exact model's fold reports its last change, which may be 0."""


def _optional_step(value: Any) -> float | None:
    if value is None:
        return None
    step = float(value)
    if not math.isfinite(step) or step == 0:
        raise InputError(f"step = {value!r}: a nonzero finite step of the second parameter "
                         "(its sign sets the direction), or None for the automatic step")
    return step


def _check_direction(value: Any) -> None:
    if value not in (1, -1):
        raise InputError(f"direction = {value!r}; accepted: 1 (up) or -1 (down)")


@attrs.frozen
class CuspFit:
    """The cusp from the normal-form fit (or, ``kind`` bogdanov-takens, the end of a swept
    Hopf curve, :func:`fit_bogdanov_takens`): p2c, p1c and the state there, with standard
    errors.

    Attributes:
        p2, p2_stderr: the second parameter at the cusp.
        p1, p1_stderr: the bifurcation parameter at the cusp.
        x, x_stderr: the state at the cusp.
        chi2, dof: the fit's weighted residual sum of squares and its degrees of freedom (the
            covariance is scaled by chi2 / dof where that exceeds 1).
        values: the p2 values whose folds were fitted.
        kind: the special point it is.
    """

    p2: float
    p2_stderr: float
    p1: float
    p1_stderr: float
    x: Vector = vector_field()
    x_stderr: Vector = vector_field()
    chi2: float
    dof: int
    values: tuple[float, ...]
    kind: str = CUSP

    def special_point(self, after: int) -> SpecialPoint:
        """The fitted point as a special point of the curve (x = (state, p1), p = p2)."""
        return SpecialPoint(kind=self.kind, x=np.append(self.x, self.p1),
                            x_stderr=np.append(self.x_stderr, self.p1_stderr), p=self.p2,
                            p_stderr=self.p2_stderr, after=after, detector="sweep")


@attrs.frozen
class SweepResult:
    """A sweep's outcome.

    Attributes:
        curve: the fold points as a branch in p2 (x = (state, p1), x_stderr their standard
            errors, p = p2): the first fold's points in the sweep's direction, then the
            second's back, so that the curve runs through the cusp (its special point).
        folds: per fold followed, its located folds (x = state, p = p1) at ``values``.
        values: the p2 values where every fold was found, in sweep order.
        tried: every p2 value a local trace ran at.
        cusp: the fitted cusp (None with one fold, or fewer than three pairs).
        entropy: the root seed the local traces' seeds were drawn from.
    """

    curve: Branch
    folds: tuple[tuple[SpecialPoint, ...], ...]
    values: tuple[float, ...]
    tried: tuple[float, ...]
    cusp: CuspFit | None
    entropy: int


@attrs.frozen
class SweepStart:
    """What a sweep follows, announced before its first local trace: with the sweep's
    options, all a reader needs to rebuild it.

    Attributes:
        kind: the kind of point followed (``fold``: a :class:`FoldSweep`; ``hopf``: a
            :class:`HopfSweep`).
        second: the swept parameter p2; ``value`` its value at the start (the branch's).
        p_range: the window of p2; ``window`` that of the local traces in p1 (None: each
            trace's own, around its track's prediction).
        folds: the points of the branch followed.
        options: the sweep's options (:meth:`FoldSweep.options`).
        entropy: the root seed of the local traces.
    """

    kind: str
    second: str
    value: float
    p_range: tuple[float, float] = attrs.field(converter=tuple)
    window: tuple[float, float] | None = attrs.field(
        converter=attrs.converters.optional(tuple))
    folds: tuple[SpecialPoint, ...] = attrs.field(converter=tuple)
    options: Mapping[str, Any] = attrs.field(converter=dict)
    entropy: int


@attrs.frozen
class SweepValue:
    """One attempt at a value of p2 (``index``: its place among the values tried;
    ``attempt``: 0, then the retries, from closer starts and with fresh seeds), announced
    after its local traces:
    the points taken there, one per track (none: a trace found none, or what they found was
    not taken)."""

    index: int
    value: float
    attempt: int
    folds: tuple[SpecialPoint, ...] = attrs.field(converter=tuple)


@attrs.frozen
class LocalTrace:
    """A trace the sweep runs: ``continuator`` on ``model`` (at its value of p2) from
    ``start`` (None: the continuator's default), its coarse timestepper seeded by ``seed``."""

    model: Timestepper
    seed: int
    start: Start | None
    continuator: ArclengthContinuator


Tracer = Callable[[LocalTrace, Sequence[Observer]], Branch | None]
"""Runs a :class:`LocalTrace`, its coarse timestepper telling the observers given (the sweep
counts its coarse steps so): its branch, or None where the start or the model failed
(:class:`SimulatorError`, :class:`InputError`), which the sweep counts as a lost point."""


def simulated(executor: ExecutorChoice = "serial", scheduler: str | None = None) -> Tracer:
    """The default :data:`Tracer`: each trace on a coarse timestepper of its own."""
    def trace(local: LocalTrace, observers: Sequence[Observer]) -> Branch | None:
        with CoarseTimestepper(local.model, seed=local.seed, executor=executor,
                               scheduler=scheduler, observers=observers) as phi:
            try:
                return local.continuator.trace(phi, local.start)
            except (SimulatorError, InputError):  # the start failed, or the model
                return None
    return trace


class _Spent:
    """Counts the coarse steps of a trace (failed ones too) as its timestepper announces
    them."""

    def __init__(self) -> None:
        self.calls = 0

    def notify(self, topic: str, record: Any) -> None:
        if topic in ("coarse_step", "failed_step"):
            self.calls += 1


@attrs.frozen
class _Track:
    """One fold followed: its located folds so far and the path leading to the last one (the
    points of the trace that found it on its outer side, far to near, then the fold)."""

    folds: tuple[SpecialPoint, ...]
    values: tuple[float, ...]
    path: Vector

    def shift(self, p2: float) -> Vector:
        """How far the fold moves from its last value to ``p2``, along the curve's slope
        from its last two folds (none known at the first value: no shift)."""
        if len(self.folds) < 2:
            return np.zeros(len(self.path[-1]))
        slope = (_stacked(self.folds[-1]) - _stacked(self.folds[-2])) / (
            self.values[-1] - self.values[-2])
        return slope * (p2 - self.values[-1])


def _stacked(fold: SpecialPoint) -> Vector:
    return np.append(fold.x, fold.p)


def _branch_scales(model: Timestepper, points: Vector) -> Vector:
    """Per-coordinate scales of (x, p1): the branch's extent; a coordinate the branch has not
    moved beyond roundoff (a symmetric state's zero) gets the width of its declared bounds
    instead (1 where they are unbounded), not a scale of roundoff that would blow its
    differences up."""
    extent = np.ptp(points, axis=0)
    bounds = np.vstack([np.reshape(np.asarray(model.coarse_bounds, dtype=np.float64), (-1, 2)),
                        [model.parameter_bounds]])
    widths = bounds[:, 1] - bounds[:, 0]
    still = extent <= ABSOLUTE_FLOOR * (1 + np.abs(points).max(axis=0))
    return np.where(still, np.where(np.isfinite(widths), widths, 1.0), extent)


def _along(path: Vector, distance: float, scales: Vector) -> Vector:
    """The point at scaled arclength ``distance`` back from the path's last point (the fold),
    linear between its points and beyond its far end along its far segment."""
    z = path[::-1] / scales
    walked = 0.0
    for k in range(len(z) - 1):
        near, far = z[k], z[k + 1]
        length = float(np.linalg.norm(far - near))
        if length == 0:
            continue
        if walked + length >= distance or k == len(z) - 2:
            return (near + (far - near) * (distance - walked) / length) * scales
        walked += length
    raise InputError("a fold's path has no extent to start a local trace from")


def _around(p1: float, span: float, bounds: tuple[float, float]) -> tuple[float, float]:
    """A local trace's window: ``span`` either side of its predicted ``p1``, within bounds."""
    return max(bounds[0], p1 - span), min(bounds[1], p1 + span)


def _extent(path: Vector, scales: Vector) -> float:
    """The scaled arclength of a path."""
    return float(np.sum(np.linalg.norm(np.diff(path / scales, axis=0), axis=1)))


def _first_tracks(branch: Branch, folds: Sequence[SpecialPoint], p2: float) -> list[_Track]:
    """The tracks at the branch's own p2: each fold's outer side of the branch (away from the
    other fold; with one fold, the side of its stable neighbour), far to near."""
    points = np.array([np.append(pt.x, pt.p) for pt in branch.points])
    tracks = []
    for fold in folds:
        k = fold.after
        before, after = points[:k + 1], points[k + 1:][::-1]
        if len(folds) == 2:
            other = folds[1] if fold is folds[0] else folds[0]
            outer = before if other.after > k else after
        else:
            outer = before if branch.points[k].stable or not len(after) else after
        if len(outer) < 1:
            raise InputError(f"the fold at {branch.parameter} = {fold.p:.6g} is the branch's "
                             "end: no points on its outer side to start a sweep from")
        tracks.append(_Track((fold,), (p2,), np.vstack([outer, _stacked(fold)])))
    return tracks


def _pair_key(folds: Sequence[SpecialPoint], scales: Vector) -> Vector:
    """The two folds' scaled difference (orientation: a fold that swapped sides is another)."""
    return (_stacked(folds[0]) - _stacked(folds[1])) / scales


@attrs.frozen(kw_only=True)
class FoldSweep:
    """Fold curves by sweeping the second parameter, each fold located by a local trace (the
    module docstring); works for stochastic and deterministic models alike."""

    kind: ClassVar[str] = FOLD
    """The kind of special point followed, which stops the local traces."""
    points_name: ClassVar[str] = "folds"
    """What the curve's points are, for its name (as the deterministic curves')."""
    most: ClassVar[int] = 2
    """How many of them a sweep follows at most."""

    step: float | None = attrs.field(default=None, converter=_optional_step, metadata={
        "doc": "change of the second parameter between local traces, its sign the direction "
               "(None: automatic, steps toward the cusp predicted from the folds' approach)",
        "accepted": "a nonzero number, or None"})
    direction: int = attrs.field(default=1, validator=lambda _, a, v: _check_direction(v),
                                 metadata={"doc": "automatic step: +1 sweeps up in the second "
                                                  "parameter, -1 down",
                                           "accepted": "1 or -1"})
    steps: int = bounded(10, 2, 1000, integer=True, doc=(
        "automatic step: the predicted cusp is this many steps from the start"))
    first_step: float = bounded(0.005, 0.0, 1.0, lo_open=True, doc=(
        "automatic step: the first, as a fraction of the window ahead (of |p2|, or 1 at "
        "p2 = 0, when it is unbounded)"))
    approach: float = bounded(0.5, 0.0, 1.0, lo_open=True, doc=(
        "automatic step: at most this fraction of the distance to the predicted cusp, so "
        "that the pairs nearest it, which the cusp fit uses, crowd toward it (down to the "
        "uniform step / 2^halvings)"))
    spread: float = bounded(0.25, 0.0, 0.5, lo_open=True, doc=(
        "local traces start 2h and h before their fold on its outer side, h this fraction "
        "of the two folds' scaled separation (of the branch's extent with one fold)"))
    radius: float = bounded(3.0, 0.0, math.inf, lo_open=True, doc=(
        "a fold found farther than this many h (plus 4 of its standard errors) from where "
        "its track's slope predicts it, or nearer the other track's prediction, is not "
        "taken (a turn of the noise, or the other fold): a failure at that value"))
    max_points: int = bounded(12, 4, 1000, integer=True, doc=(
        "points of a local trace (it stops at its fold; none by then: the fold is lost)"))
    halvings: int = bounded(3, 0, 20, integer=True, doc=(
        "where a fold is not found, the step is halved this many times before the folds "
        "count as vanished (past the cusp)"))
    retries: int = bounded(2, 0, 20, integer=True, doc=(
        "a value where a local trace finds no point it can take is tried again this many "
        "times before it counts as a failure, each time from start points half as far from "
        "the predicted point (a start beyond where the branch turns, near a cusp or a "
        "Bogdanov-Takens point, has no steady state) and, on a stochastic model, with fresh "
        "seeds (a noisy trace misses its point by chance): a failure far from the curve's "
        "end would end the sweep there"))
    max_values: int = bounded(60, 1, 10_000, integer=True, doc=(
        "most values of the second parameter tried"))
    fit_values: int = bounded(6, 2, 1000, integer=True, doc=(
        "the cusp is fitted to the fold pairs at this many values nearest it"))
    cusp_terms: int = bounded(4, 4, 6, integer=True, doc=(
        "parameters of the cusp's normal-form fit: 4 = p2c, p1c, the mid-point's slope and "
        "the separation's amplitude; 5 adds the mid-point's curvature; 6 the separation's "
        "next order (fewer where the pairs cannot determine them)"))
    polish: bool = switch(True, doc=(
        "each local trace's two start points, interpolated along the last trace and shifted, "
        "are solved at their p by coarse Newton first (false: taken as they are; an "
        "interpolated point is off the branch where the branch curves, and a start off the "
        "branch may fail)"))
    polish_iterations: int = bounded(8, 1, 100, integer=True, doc=(
        "Newton updates allowed to a start point's polish"))
    continuator: ArclengthContinuator = attrs.field(factory=NewtonContinuator, metadata={
        "doc": "the continuator of the local traces (its p_range, max_points, stop_on and "
               "detectors are set by the sweep)", "accepted": "an arclength continuator"})
    detector: FoldDetector = attrs.field(factory=FoldDetector, metadata={
        "doc": "the fold detector of the local traces", "accepted": "a fold detector"})

    @classmethod
    def from_options(cls, **options: Any) -> FoldSweep:
        """A sweep from user options (numbers and switches; the components are Python-only),
        an InputError naming an unknown one."""
        accepted = [f.name for f in attrs.fields(cls) if f.name not in COMPONENTS]
        unknown = sorted(set(options) - set(accepted))
        if unknown:
            raise InputError(f"{unknown[0]!r} is not a sweep option; accepted: "
                             f"{', '.join(accepted)}")
        return cls(**options)

    def options(self) -> dict[str, Any]:
        """The sweep's options, which :meth:`from_options` rebuilds it from (with the
        default components)."""
        return {f.name: getattr(self, f.name) for f in attrs.fields(type(self))
                if f.name not in COMPONENTS}

    def run(self, model: Timestepper, branch: Branch, second: str, *,
            p_range: tuple[float, float] | None = None, window: tuple[float, float] | None = None,
            folds: Sequence[SpecialPoint] | None = None, seed: int | None = None,
            executor: ExecutorChoice = "serial", scheduler: str | None = None,
            tracer: Tracer | None = None, observers: Sequence[Observer] = ()) -> SweepResult:
        """Sweep the folds of ``branch`` (``model``'s, at its value of ``second``) in
        ``second`` over ``p_range`` (default: its accepted range); local traces in p1 stay
        in ``window`` (default: each within the branch's p extent either side of where its
        track's slope predicts its point, within the model's bounds: a Hopf curve may travel
        far in p1). ``folds``: the one or two to follow (a HopfSweep's: the one Hopf
        point; default: the branch's first). Same ``seed``, same result. ``tracer`` runs
        the local traces (default: :func:`simulated` on ``executor``); ``observers`` get
        the sweep's records on :data:`SWEEP`."""
        from coarseframe.codim2 import _second_bounds

        lo, hi = p_range or _second_bounds(model, second)
        p2_start = float(getattr(model, second))
        if not lo <= p2_start <= hi:
            raise InputError(f"p_range = [{lo:g}, {hi:g}] does not contain {second} = "
                             f"{p2_start:g}, the model's value, where the sweep starts")
        found = [s for s in branch.special_points if s.kind == self.kind]
        chosen = list(found[:self.most] if folds is None else folds)
        if not 1 <= len(chosen) <= self.most or any(s.kind != self.kind for s in chosen):
            raise InputError(f"a {type(self).__name__} follows one "
                             f"{'or two ' if self.most == 2 else ''}{self.kind} point"
                             f"{'s' if self.most == 2 else ''}; the branch has {len(found)} "
                             f"(give folds=)")
        chosen.sort(key=lambda f: f.after)
        points = np.array([np.append(pt.x, pt.p) for pt in branch.points])
        scales = _branch_scales(model, points)
        span = float(np.ptp(points[:, -1]))
        tracks = _first_tracks(branch, chosen, p2_start)
        entropy = int(np.random.SeedSequence(seed).entropy)
        tracer = tracer or simulated(executor, scheduler)
        broadcast = Broadcast(observers)
        broadcast.notify(SWEEP, SweepStart(self.kind, second, p2_start, (lo, hi), window,
                                           chosen, self.options(), entropy))
        direction = float(self.direction if self.step is None else np.sign(self.step))
        ahead = hi - p2_start if direction > 0 else p2_start - lo
        step = abs(self.step) if self.step is not None else self.first_step * (
            ahead if math.isfinite(ahead) else abs(p2_start) or 1.0)
        values, tried, coarse_steps = [p2_start], [], 0
        h = min([self._spacing(tracks, scales)] + [_extent(t.path, scales) / 2
                                                   for t in tracks])
        failures, beyond, resolution, reason = 0, math.nan, 0.0, "max_points"
        for index in range(self.max_values):
            p2 = values[-1] + direction * step
            if not lo <= p2 <= hi:
                if not (lo < values[-1] < hi):
                    reason = "p_range"
                    break
                p2 = min(max(p2, lo), hi)  # the window's end itself, once
            tried.append(p2)
            windows = [window or _around(float((_stacked(t.folds[-1]) + t.shift(p2))[-1]),
                                         span, model.parameter_bounds) for t in tracks]
            found, spent = self._attempts(model, second, p2, tracks, scales, windows, h,
                                          (entropy, index), tracer, broadcast)
            coarse_steps += spent
            if found is None:
                failures += 1
                resolution = resolution or step / 2**self.halvings
                if failures > self.halvings or step / 2 < resolution:
                    reason = "vanished"
                    break
                beyond = p2
                step /= 2
                continue
            failures = 0
            tracks = [_Track((*t.folds, fold), (*t.values, p2), path) for t, (fold, path)
                      in zip(tracks, found, strict=True)]
            values.append(p2)
            if p2 in (lo, hi):
                reason = "p_range"
                break
            h = min(h, self._spacing(tracks, scales))
            if self.step is None:
                step = self._auto_step(step, values, tracks, p2_start, direction, h, scales)
            if not math.isnan(beyond):  # bisect toward where the folds were not found
                step = min(step, abs(beyond - p2) / 2)
                if step < resolution:
                    reason = "vanished"
                    break
        cusp = self._end(values, tracks, reason)
        curve = _curve(model, branch, second, values, tracks, cusp, reason, coarse_steps,
                       self.points_name)
        result = SweepResult(curve=curve, folds=tuple(t.folds for t in tracks),
                             values=tuple(values), tried=tuple(tried), cusp=cusp,
                             entropy=entropy)
        broadcast.notify(SWEEP, result)
        return result

    def _end(self, values: Sequence[float], tracks: Sequence[_Track],
             reason: str) -> CuspFit | None:
        """Where the curve ends: the cusp the two folds' pairs fit (None with one fold)."""
        if len(tracks) != 2:
            return None
        return fit_cusp(values[1:], [t.folds[1:] for t in tracks], terms=self.cusp_terms,
                        last=self.fit_values)

    def _spacing(self, tracks: Sequence[_Track], scales: Vector) -> float:
        """h: ``spread`` times the two folds' scaled separation (of the box's diagonal,
        sqrt(m + 1) in scaled units, with one fold)."""
        if len(tracks) == 2:
            return self.spread * float(np.linalg.norm(_pair_key([t.folds[-1] for t in tracks],
                                                                 scales)))
        return self.spread * math.sqrt(len(scales))

    def _auto_step(self, step: float, values: Sequence[float], tracks: Sequence[_Track],
                   p2_start: float, direction: float, h: float, scales: Vector) -> float:
        """The next automatic step: at most the one over which the fastest fold moves by h
        (scaled; its slope from its last two folds), so that the shifted start stays in its
        margin; with two folds also at most (predicted cusp - start) / ``steps``, the cusp
        predicted from the last two pairs' p1 separations by their t^(3/2) law; at most twice
        the last step."""
        slope = max(float(np.linalg.norm(t.shift(t.values[-1] + 1.0) / scales))
                    for t in tracks)
        wanted = 2 * step if slope == 0 else h / slope
        end = self._predicted_end(values, tracks) if len(values) >= 3 else None
        if end is not None:
            uniform = direction * (end - p2_start) / self.steps
            floor = uniform / 2**self.halvings
            remaining = direction * (end - values[-1])
            # halfway to the predicted end (points for its fit near it), never below the
            # floor, from which a step past it is bisected back
            wanted = min(wanted, uniform, max(self.approach * remaining, floor))
        return float(min(max(wanted, step / 4), 2 * step))

    def _predicted_end(self, values: Sequence[float],
                       tracks: Sequence[_Track]) -> float | None:
        """The cusp, predicted from the last two pairs' p1 separations by their t^(3/2) law
        (None with one fold, or where they do not close)."""
        if len(tracks) != 2:
            return None
        separations = [abs(tracks[0].folds[k].p - tracks[1].folds[k].p) for k in (-2, -1)]
        if not 0 < separations[1] < separations[0]:
            return None
        ratio = (separations[1] / separations[0]) ** (2 / 3)
        return (values[-1] - ratio * values[-2]) / (1 - ratio)

    def _attempts(self, model: Timestepper, second: str, p2: float, tracks: Sequence[_Track],
                  scales: Vector, windows: Sequence[tuple[float, float]], h: float,
                  seed: tuple[int, int], tracer: Tracer, broadcast: Broadcast
                  ) -> tuple[list[tuple[SpecialPoint, Vector]] | None, int]:
        """:meth:`_locate` at ``p2``, tried again up to ``retries`` times (closer starts,
        fresh seeds); the folds found (None: every attempt failed) and the coarse steps all
        attempts spent. A pair found swapped is not these folds: a failure. Each attempt is
        announced (:class:`SweepValue`)."""
        attempts = 1 + self.retries
        spent = 0
        for attempt in range(attempts):
            found, cost = self._locate(model, second, p2, tracks, scales, windows, h,
                                       (*seed, attempt), tracer)
            spent += cost
            if found is not None and len(found) == 2 and _pair_key(
                    [f for f, _ in found], scales) @ _pair_key(
                    [t.folds[-1] for t in tracks], scales) <= 0:
                found = None
            broadcast.notify(SWEEP, SweepValue(seed[1], p2, attempt,
                                               [f for f, _ in found or ()]))
            if found is not None:
                return found, spent
            if attempt + 1 < attempts:
                log.info("sweep: no %s point taken at %s = %.6g (attempt %d of %d); again, "
                         "closer", self.kind, second, p2, attempt + 1, attempts)
        return None, spent

    def _locate(self, model: Timestepper, second: str, p2: float, tracks: Sequence[_Track],
                scales: Vector, windows: Sequence[tuple[float, float]], h: float,
                seed: tuple[int, int, int], tracer: Tracer
                ) -> tuple[list[tuple[SpecialPoint, Vector]] | None, int]:
        """Each track's fold at ``p2`` and its new path, by a local trace each (None when one
        finds none), and the coarse steps spent. ``seed``: (root entropy, value index,
        attempt); the first attempt's seeds do not depend on the retries, and attempt k
        starts 2h / 2^k and h / 2^k from the predicted point. The two start points are moved
        into the model's coarse bounds (an extrapolated one may leave them) and, with
        ``polish``, solved by the trace's start."""
        at = attrs.evolve(model, **{second: p2})
        lo, hi = np.array(at.coarse_bounds, dtype=np.float64).T
        found, spent = [], 0
        for number, (track, window) in enumerate(zip(tracks, windows, strict=True)):
            continuator = attrs.evolve(self.continuator, p_range=window,
                                       max_points=self.max_points, stop_on=(self.kind,),
                                       detectors=(self.detector,))
            shift = track.shift(p2)
            start = [_along(track.path, d * h / 2**seed[2], scales) + shift
                     for d in (2.0, 1.0)]
            key = (seed[1], number) + ((seed[2],) if seed[2] else ())
            (x0, p0), (x1, p1) = ((np.clip(z[:-1], lo, hi), z[-1]) for z in start)
            counted = _Spent()
            trace = tracer(LocalTrace(at, child_seed(seed[0], *key), Start.from_points(
                x0, p0, x1, p1, polish=self.polish_iterations if self.polish else 0),
                continuator), [counted])
            spent += counted.calls
            if trace is None:
                return None, spent
            folds = [s for s in trace.special_points if s.kind == self.kind]
            if trace.stop_reason != "special_point" or not folds:
                return None, spent
            fold = folds[0]
            path = np.array([np.append(pt.x, pt.p) for pt in trace.points[:fold.after + 1]])
            found.append((fold, np.vstack([path, _stacked(fold)])))
        if not self._plausible([f for f, _ in found], tracks, p2, h, scales):
            return None, spent
        return found, spent

    def _plausible(self, found: Sequence[SpecialPoint], tracks: Sequence[_Track], p2: float,
                   h: float, scales: Vector) -> bool:
        """Whether each fold found is its track's: within ``radius`` h (plus 4 of its scaled
        standard errors) of where the track's slope predicts it, nearer that than the other
        track's prediction (a noisy trace may turn on noise, or run on to the other fold),
        and resolved: 4 of its scaled standard errors less than the two folds' distance
        (near the cusp a noisy fold's location can no longer tell the two apart)."""
        predicted = [_stacked(t.folds[-1]) + t.shift(p2) for t in tracks]
        apart = (float(np.linalg.norm(_pair_key(found, scales))) if len(found) == 2
                 else math.inf)
        for number, fold in enumerate(found):
            z = _stacked(fold)
            noise = 4 * float(np.linalg.norm(np.append(fold.x_stderr, fold.p_stderr) / scales))
            distances = [float(np.linalg.norm((z - q) / scales)) for q in predicted]
            if distances[number] > self.radius * h + noise:
                return False
            if len(found) == 2 and (distances[1 - number] < distances[number]
                                    or noise >= apart):
                return False
        return True


@attrs.frozen(kw_only=True)
class HopfSweep(FoldSweep):
    """A Hopf curve by sweeping the second parameter: the one Hopf point of a branch, located
    at each value by a local trace through it from the side of its stable neighbour, with its
    frequency and standard errors (the Hopf detector's); the Hopf points vanish where the curve
    ends (on a fold curve, at a Bogdanov–Takens point) or leaves the window. The cusp options
    (``steps``, ``approach``, ``fit_values``, ``cusp_terms``) do not apply."""

    kind: ClassVar[str] = HOPF
    points_name: ClassVar[str] = "Hopf points"
    most: ClassVar[int] = 1
    detector: HopfDetector = attrs.field(factory=HopfDetector, metadata={  # type: ignore[assignment]
        "doc": "the Hopf detector of the local traces", "accepted": "a Hopf detector"})

    def _predicted_end(self, values: Sequence[float],
                       tracks: Sequence[_Track]) -> float | None:
        """The Bogdanov–Takens point, predicted from the last two frequencies by omega^2
        linear in p2 (None where they do not fall)."""
        w2 = [tracks[0].folds[k].frequency ** 2 for k in (-2, -1)]
        if not 0 < w2[1] < w2[0]:
            return None
        return values[-1] + (values[-1] - values[-2]) * w2[1] / (w2[0] - w2[1])

    def _end(self, values: Sequence[float], tracks: Sequence[_Track],
             reason: str) -> CuspFit | None:
        """The Bogdanov–Takens point the last ``fit_values`` Hopf points' frequencies fit,
        where the Hopf points vanished (elsewhere the curve ran out of its window or range)."""
        if reason != "vanished":
            return None
        return fit_bogdanov_takens(values[1:], tracks[0].folds[1:], last=self.fit_values)


def _curve(model: Timestepper, branch: Branch, second: str, values: Sequence[float],
           tracks: Sequence[_Track], cusp: CuspFit | None, reason: str,
           coarse_steps: int, name: str) -> Branch:
    """The points (``name``: what they are) as one branch in p2: the first track's in sweep
    order, the second's back, the cusp between them."""
    runs = []
    for number, track in enumerate(tracks):
        run = [BranchPoint(x=_stacked(fold), x_stderr=np.append(fold.x_stderr, fold.p_stderr),
                           p=p2, p_stderr=0.0, eigenvalues=np.empty((0, 2)), stable=False,
                           coarse_steps=0)
               for fold, p2 in zip(track.folds, track.values, strict=True)]
        runs.append(run if number == 0 else run[::-1])
    points = [pt for run in runs for pt in run]
    special = [] if cusp is None else [cusp.special_point(len(runs[0]) - 1)]
    return Branch(model=f"{name} of {type(model).__name__}", parameter=second, points=points,
                  special_points=special, stop_reason=reason, coarse_steps=coarse_steps,
                  continuator="sweep")


def _cusp_model(params: Vector, p2: Vector, side: Vector, direction: float,
                terms: int) -> Vector:
    """p1 of the folds at ``p2`` (``side`` +1 / -1: which fold) by the cusp's normal form:
    mid-point p1c + c1 t (+ c2 t^2), separation a t^(3/2) (1 + e t), t = direction (p2c - p2)."""
    p2c, p1c, c1, a = params[:4]
    c2 = params[4] if terms >= 5 else 0.0
    e = params[5] if terms >= 6 else 0.0
    t = np.maximum(direction * (p2c - p2), 0.0)
    return p1c + c1 * t + c2 * t**2 + side * a * t**1.5 * (1 + e * t) / 2


def fit_cusp(values: Sequence[float], folds: Sequence[Sequence[SpecialPoint]], *,
             terms: int = 4, last: int = 6) -> CuspFit | None:
    """The cusp of two fold sequences (``folds[0][k]``, ``folds[1][k]`` at ``values[k]``, in
    sweep order) by weighted least squares of the cusp's normal form (:func:`_cusp_model`)
    to the pairs at the ``last`` values, weights 1/stderr^2 of the folds' p1; the state at
    the cusp from a linear fit of mid-point + s sqrt(t) to the folds' states at that p2c.
    None with fewer than three pairs. Standard errors from the fit's covariance, scaled by
    chi2/dof where above 1; the state's also carries p2c's."""
    from scipy.optimize import least_squares

    n = min(last, len(values))
    if n < 3:  # two pairs fix the 4 leading terms exactly: no error estimate
        return None
    p2 = np.asarray(values[-n:], dtype=np.float64)
    direction = 1.0 if len(values) < 2 or values[-1] >= values[0] else -1.0
    pairs = [(fa, fb) for fa, fb in zip(folds[0][-n:], folds[1][-n:], strict=True)]
    p1 = np.array([[fa.p, fb.p] for fa, fb in pairs])
    sigma = np.array([[max(fa.p_stderr, EXACT_FLOOR * (1 + abs(fa.p))),
                       max(fb.p_stderr, EXACT_FLOOR * (1 + abs(fb.p)))] for fa, fb in pairs])
    terms = min(terms, 2 * n - 2)  # at least 2 degrees of freedom
    x2 = np.repeat(p2, 2)
    side = np.tile([1.0, -1.0], n)
    data, weights = p1.ravel(), 1 / sigma.ravel()
    separation = p1[:, 0] - p1[:, 1]
    mid = p1.mean(axis=1)
    # start: the cusp where the last two separations' t^(3/2) law puts it
    d = np.abs(separation[-2:])
    ratio = min((d[1] / d[0]) ** (2 / 3), 0.9) if d[0] > d[1] > 0 else 0.5
    p2c0 = (p2[-1] - ratio * p2[-2]) / (1 - ratio)
    t_last = max(direction * (p2c0 - p2[-1]), 1e-12)
    gap = direction * (p2[-1] - p2[-2])
    c10 = (mid[-2] - mid[-1]) / gap if gap > 0 else 0.0
    guess = np.array([p2c0, mid[-1] - c10 * t_last, c10,
                      separation[-1] / t_last**1.5, 0.0, 0.0][:terms])
    bound = p2[-1]  # the cusp lies beyond the last pair
    lower = np.full(terms, -np.inf)
    upper = np.full(terms, np.inf)
    if direction > 0:
        lower[0] = bound
        guess[0] = max(guess[0], bound + 1e-9 * (1 + abs(bound)))
    else:
        upper[0] = bound
        guess[0] = min(guess[0], bound - 1e-9 * (1 + abs(bound)))

    def residuals(params: Vector) -> Vector:
        return (_cusp_model(params, x2, side, direction, terms) - data) * weights

    solved = least_squares(residuals, guess, bounds=(lower, upper), x_scale="jac",
                           xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=2000)
    chi2 = float(np.sum(solved.fun**2))
    dof = data.size - terms
    covariance = np.linalg.pinv(solved.jac.T @ solved.jac)
    if dof > 0:
        covariance *= max(1.0, chi2 / dof)
    p2c, p1c = solved.x[:2]
    stderr = np.sqrt(np.clip(np.diag(covariance), 0, None))
    x, x_stderr = _cusp_state(p2, [[fa.x, fb.x] for fa, fb in pairs],
                              [[fa.x_stderr, fb.x_stderr] for fa, fb in pairs],
                              float(p2c), float(stderr[0]), direction)
    return CuspFit(p2=float(p2c), p2_stderr=float(stderr[0]), p1=float(p1c),
                   p1_stderr=float(stderr[1]), x=x, x_stderr=x_stderr, chi2=chi2, dof=dof,
                   values=tuple(float(v) for v in p2))


def fit_bogdanov_takens(values: Sequence[float], points: Sequence[SpecialPoint], *,
                        last: int = 6) -> CuspFit | None:
    """The Bogdanov–Takens point where a swept Hopf curve ends (``points[k]`` at
    ``values[k]``, in sweep order): the frequency vanishes there like the square root of the
    distance, so omega^2 is fitted by a polynomial in p2 (linear; quadratic from five
    values, for the curvature of the values farther out) over the ``last`` values, weights
    from the frequencies' standard errors (floored at 1e-9 relative for exact ones), and its
    root beyond the last value is p2c; p1 and the state at p2c from linear fits of the Hopf
    points' over the last three values. Standard errors from the fits' covariances, scaled
    by chi2/dof where above 1, p2c's carried into the others. None with fewer than three
    values, or where omega^2 does not fall toward the sweep's end."""
    n = min(last, len(values))
    if n < 3:
        return None
    p2 = np.asarray(values[-n:], dtype=np.float64)
    chosen = points[-n:]
    omega = np.array([pt.frequency for pt in chosen])
    if not np.all(np.isfinite(omega)):
        return None
    sigma = np.array([max(2 * abs(w) * pt.frequency_stderr if math.isfinite(
        pt.frequency_stderr) else 0.0, EXACT_FLOOR * (1 + w * w))
        for w, pt in zip(omega, chosen, strict=True)])
    t = p2 - p2[-1]
    coefficients, covariance, chi2 = _weighted_polynomial(t, omega**2, sigma,
                                                          2 if n >= 5 else 1)
    direction = 1.0 if p2[-1] >= p2[0] else -1.0
    derivative = np.polynomial.polynomial.polyder(coefficients)
    roots = [float(r.real) for r in np.polynomial.polynomial.polyroots(coefficients)
             if abs(r.imag) < 1e-12 and direction * r.real >= 0
             and direction * np.polynomial.polynomial.polyval(r.real, derivative) < 0]
    if not roots:
        return None  # omega^2 does not fall to 0 beyond the end: no BT point ahead
    root = min(roots, key=abs)
    # the root's sensitivity to the coefficients: -t^k / (d omega^2 / dt)
    gradient = -root ** np.arange(len(coefficients)) / np.polynomial.polynomial.polyval(
        root, derivative)
    p2c, p2c_stderr = p2[-1] + root, math.sqrt(max(float(gradient @ covariance @ gradient), 0))
    near = slice(-min(3, n), None)

    def at_p2c(y: Vector, error: Vector) -> tuple[float, float]:
        error = np.maximum(error, EXACT_FLOOR * (1 + np.abs(y)))
        (a, b), cov, _ = _weighted_polynomial(t[near], y[near], error[near], 1)
        spread = math.sqrt(max(float(np.array([1, root]) @ cov @ np.array([1, root])), 0))
        return float(a + b * root), math.hypot(spread, b * p2c_stderr)

    p1, p1_stderr = at_p2c(np.array([pt.p for pt in chosen]),
                           np.array([pt.p_stderr for pt in chosen]))
    state = [at_p2c(np.array([pt.x[j] for pt in chosen]),
                    np.array([pt.x_stderr[j] if len(pt.x_stderr) else 0.0 for pt in chosen]))
             for j in range(len(chosen[0].x))]
    return CuspFit(p2=float(p2c), p2_stderr=p2c_stderr, p1=p1, p1_stderr=p1_stderr,
                   x=[c for c, _ in state], x_stderr=[e for _, e in state], chi2=chi2,
                   dof=n - len(coefficients), values=tuple(float(v) for v in p2),
                   kind=BOGDANOV_TAKENS)


def _weighted_polynomial(x: Vector, y: Vector, sigma: Vector,
                         degree: int) -> tuple[Vector, Vector, float]:
    """y = sum c_k x^k (k <= degree) by :func:`_weighted_fit`."""
    return _weighted_fit(np.vander(x, degree + 1, increasing=True), y, sigma)


def _weighted_fit(design: NDArray[np.float64], y: Vector,
                  sigma: Vector) -> tuple[Vector, Vector, float]:
    """y = design @ c by weighted least squares (weights 1/sigma): c, its covariance (scaled
    by chi2/dof where above 1) and chi2."""
    w = 1 / sigma
    weighted = design * w[:, None]
    coefficients, *_ = np.linalg.lstsq(weighted, y * w, rcond=None)
    residual = (design @ coefficients - y) * w
    chi2 = float(residual @ residual)
    covariance = np.linalg.pinv(weighted.T @ weighted)
    dof = len(y) - design.shape[1]
    if dof > 0:
        covariance *= max(1.0, chi2 / dof)
    return coefficients, covariance, chi2


def _state_fit(p2: Vector, x: NDArray[np.float64], sigma: NDArray[np.float64], p2c: float,
               direction: float) -> tuple[Vector, Vector]:
    """The state at the cusp p2c, per coordinate, from folds a, b: x = x_c + e t +/- s sqrt(t)
    / 2 (weighted linear least squares), and its standard error."""
    t = np.maximum(direction * (p2c - p2), 0.0)
    design = np.vstack([np.column_stack([np.ones_like(t), t, sign * np.sqrt(t) / 2])
                        for sign in (1.0, -1.0)])
    centre, error = [], []
    for j in range(x.shape[2]):
        y = np.concatenate([x[:, 0, j], x[:, 1, j]])
        s = np.concatenate([sigma[:, 0, j], sigma[:, 1, j]])
        s = np.maximum(s, EXACT_FLOOR * (1 + np.abs(y)))
        coefficients, covariance, _ = _weighted_fit(design, y, s)
        centre.append(coefficients[0])
        error.append(math.sqrt(max(covariance[0, 0], 0.0)))
    return np.array(centre), np.array(error)


def _cusp_state(p2: Vector, x: Any, sigma: Any, p2c: float, p2c_stderr: float,
                direction: float) -> tuple[Vector, Vector]:
    """:func:`_state_fit` at p2c, its error combined with the change p2c's error makes."""
    x, sigma = np.asarray(x, dtype=np.float64), np.asarray(sigma, dtype=np.float64)
    if sigma.shape != x.shape:
        sigma = np.zeros_like(x)
    centre, error = _state_fit(p2, x, sigma, p2c, direction)
    if p2c_stderr > 0:
        moved, _ = _state_fit(p2, x, sigma, p2c + p2c_stderr, direction)
        error = np.hypot(error, moved - centre)
    return centre, error


def child_seed(entropy: int, *key: int) -> int:
    """A seed for one part of a run, drawn from its root entropy (same root, same seeds)."""
    return int(np.random.SeedSequence(entropy, spawn_key=key).generate_state(1)[0])


BRANCH_KEY = 1 << 20
"""The spawn key of the branch trace's seed (a local trace's is (value index, track))."""


def followed(branch: Branch, sweep: FoldSweep, near: float | None = None
             ) -> list[SpecialPoint]:
    """The points of ``branch`` a sweep of ``sweep``'s kind follows: a :class:`FoldSweep`
    the two first folds, or the fold nearest ``near`` and its neighbour along the branch; a
    :class:`HopfSweep` the first Hopf point, or the one nearest ``near``."""
    found = [s for s in branch.special_points if s.kind == sweep.kind]
    if not found:
        raise InputError(f"the branch over {branch.parameter} in [{min(branch.p):g}, "
                         f"{max(branch.p):g}] has no {sweep.kind} point to sweep")
    chosen = found
    if near is not None and len(found) > sweep.most:
        first = min(range(len(found)), key=lambda k: abs(found[k].p - near))
        pair = [k for k in (first - 1, first + 1) if 0 <= k < len(found)]
        chosen = [found[first]] if sweep.most == 1 else sorted(
            [found[first], found[min(pair, key=lambda k: abs(k - first))]],
            key=lambda f: f.after)
    return chosen[:sweep.most]


def sweep_fold_curve(model: Timestepper, second: str, *, p_range: tuple[float, float] | None
                     = None, near: float | None = None, seed: int | None = None,
                     executor: ExecutorChoice = "auto", scheduler: str | None = None,
                     sweep: FoldSweep | None = None) -> tuple[Branch, SweepResult]:
    """Trace ``model``'s branch (Newton, over its ``trace_range``), then sweep its points of
    ``sweep``'s kind in ``second`` (default :class:`FoldSweep`; :func:`followed`). Returns
    the branch and the sweep; the branch's trace draws its seed from the same root as the
    sweep's local traces (:mod:`coarseframe.log.sweep` does the same with every trace
    logged)."""
    from coarseframe.codim2 import _second_bounds

    sweep = sweep or FoldSweep()
    _second_bounds(model, second)
    entropy = int(np.random.SeedSequence(seed).entropy)
    window = tuple(getattr(model, "trace_range", None) or model.parameter_bounds)
    with CoarseTimestepper(model, seed=child_seed(entropy, BRANCH_KEY), executor=executor,
                           scheduler=scheduler) as phi:
        branch = NewtonContinuator(p_range=window).trace(phi)
    return branch, sweep.run(model, branch, second, p_range=p_range,
                             folds=followed(branch, sweep, near), seed=entropy,
                             executor=executor, scheduler=scheduler)
