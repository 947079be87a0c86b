"""Period doublings: a real multiplier crossing -1 between two branch points.

A fixed point of a map (a timestepper that is itself a discrete-time system, or an
experiment sampled once per forcing period) loses its stability there to a 2-cycle. The
time-T map of an ODE's flow has no lone real negative multiplier, so on such models this
detector finds nothing and costs nothing. The crossing is seen by the sign of prod(1 + mu)
over the real multipliers (the parity of those below -1, which the number of Ritz values of
a slow-subspace point does not change), judged only where the real multiplier nearest -1
lies beyond the noise from it, located by regula falsi (Illinois) on 1 + mu of that
multiplier with extra points solved along the branch, and reported with a standard error: an
exact model's last change of location (half the bracket where nothing refined it), a noisy
one's from the two ends' multiplier errors carried through the interpolation and from how
their position errors move the multiplier (linearizations either side of the crossing).
"""

from __future__ import annotations

import math

import attrs
import numpy as np

from coarseframe.arc import stacked, stacked_stderr
from coarseframe.detect import (
    DetectionContext,
    complex_outside,
    narrowed,
    noisy,
    real,
    separated,
    several,
)
from coarseframe.errors import InputError
from coarseframe.hopf import PROBE_SIGMAS
from coarseframe.params import bounded, switch
from coarseframe.results import BranchPoint, SpecialPoint

KIND = "flip"
Z_SIDE = 3.0
"""Standard errors 1 + mu must be from 0 for a noisy point's side of -1 to count."""


def _nearest(point: BranchPoint, side: int = 0) -> tuple[float, float] | None:
    """(1 + mu, its standard error) for the point's real multiplier nearest -1 (of those
    above it, ``side`` 1, or below, -1); None where it has no such multiplier."""
    mu = point.multipliers
    if not mu.size:
        return None
    stderr = (point.eigenvalues_stderr[:, 0] if point.eigenvalues_stderr.shape[0] == mu.size
              else np.zeros(mu.size))
    reals = real(mu) & ((side == 0) | (np.sign(mu.real + 1) == side))
    if not np.any(reals):
        return None
    index = np.flatnonzero(reals)[np.argmin(np.abs(mu.real[reals] + 1))]
    return float(mu.real[index] + 1), float(stderr[index])


def side_of_minus_one(point: BranchPoint) -> int:
    """The sign of prod(1 + mu) over the point's real multipliers, (-1)^(those below -1);
    0 where it has none, or where the one nearest -1 lies within :data:`Z_SIDE` standard
    errors of it."""
    nearest = _nearest(point)
    if nearest is None or abs(nearest[0]) <= Z_SIDE * nearest[1]:
        return 0
    mu = point.multipliers
    return int(np.sign(np.prod(1 + mu.real[real(mu)])))


def _below_minus_one(point: BranchPoint) -> int:
    """How many real multipliers lie below -1."""
    mu = point.multipliers
    return int(np.sum(real(mu) & (mu.real < -1)))


def crosses_minus_one(first: BranchPoint, second: BranchPoint) -> bool:
    """Whether a real multiplier crossed -1 between two points, beyond their noise."""
    sides = side_of_minus_one(first), side_of_minus_one(second)
    return 0 not in sides and sides[0] != sides[1]


@attrs.frozen
class FlipDetector:
    """Period doublings: a real multiplier crossing -1, located by regula falsi on 1 + mu
    with extra points (``refinements`` for noisy models, at most ``exact_refinements`` for
    exact ones)."""

    refinements: int = bounded(3, 0, 50, integer=True,
                               doc="noisy models: extra points solved near each flip")
    exact_refinements: int = bounded(12, 0, 50, integer=True,
                                     doc="deterministic models: most extra points per flip")
    precision: float = bounded(1e-8, 0.0, 1.0, doc=(
        "deterministic models: refinement stops once the location moves by less than this "
        "(relative; never below the continuation's tolerance)"))
    relinearize: bool = switch(True, doc=(
        "noisy models: the bracket's points are linearized again at themselves before the "
        "crossing is judged and located (a noisy point carries the linearization made at "
        "its predictor, whose multipliers may differ from the point's by many times their "
        "noise; false: judged and located with those)"))
    position_noise: bool = switch(True, doc=(
        "noisy models: the standard error includes how the bracket's position errors move "
        "the crossing, through its ends' p and, by linearizations either side of it along "
        "the principal directions of those errors (2 (m + 1) of them), their 1 + mu (false: "
        "the ends' p errors alone, which left the intervals 1.55 times too narrow on the "
        "noisy logistic map, 80-85 % coverage at 2 sigma against 95 %: "
        "benchmarks/flip_coverage.py)"))
    illinois: bool = switch(True, doc=(
        "an end of the bracket kept twice in a row has its 1 + mu halved in the next "
        "interpolation, so that the bracket closes from both sides (false: plain regula "
        "falsi)"))

    separate: bool = switch(True, doc=(
        "deterministic models: a step across which more than one real multiplier crossed "
        "-1 (the number below -1 changed by 2 or more, beyond what collisions off the "
        "circle explain) is halved by extra points until each piece holds one crossing, and each "
        "is located, at each end by the multiplier nearest -1 on the side the crossing one "
        "is on (false: a sign test sees one crossing, or none where two cancel, and the "
        "multiplier nearest -1 is taken, as before log format 15: a step over a pair of "
        "logistic maps' flips at r = 2.857 and 3 reported none; separated by the nearest "
        "multipliers, the first was put at 2.979)"))
    single_events: bool = switch(True, doc=(
        "deterministic models, with separate: a separated step is halved until each piece "
        "holds one event of any kind (a real multiplier or a complex pair crossing the "
        "circle, or two real ones outside it meeting as a pair), and the pieces are kept by "
        "their crossings of -1 less what collisions explain; the detectors share those extra "
        "points (false: halved by its own count alone, as before log format 16: x' = J(p) x "
        "- |x|^2 x, a node either side of a Hopf point taken in one step, reported a "
        "multiplier crossing at the collision, p = 0.1, and no Hopf point)"))

    def detect(self, context: DetectionContext) -> list[SpecialPoint]:
        points = context.points
        if len(points) < 2:
            return []
        left, right = points[-2:]
        exact = not noisy((left, right))
        if self.separate and exact and several(left, right, _below_minus_one, 1,
                                               complex_outside):
            pieces = separated(context, (left, right), _below_minus_one, 1,
                               self.exact_refinements, rough=True,
                               partner=complex_outside if self.single_events else None)
            return [found for piece in pieces
                    for found in self._located_in(context, *piece)]
        if not crosses_minus_one(left, right):
            return []
        if not exact and self.relinearize:
            left, right = (context.relinearized(pt) for pt in (left, right))
            if not crosses_minus_one(left, right):
                return []
        return self._located_in(context, left, right)

    def _located_in(self, context: DetectionContext, left: BranchPoint,
                    right: BranchPoint) -> list[SpecialPoint]:
        """The flip in the bracket ``left``, ``right`` (the last two points, or a piece of
        their step), by regula falsi on 1 + mu of the multiplier nearest -1: with
        ``separate``, where the number below -1 differs between the exact ends, on the side
        of -1 the crossing one is at each end (another may be nearer: a bracket's value
        there had the wrong sign, and the location stuck at its end)."""
        points = context.points
        exact = not noisy((left, right))
        sides, below = (0, 0), _below_minus_one(right) - _below_minus_one(left)
        if self.separate and exact and below:
            sides = (1, -1) if below > 0 else (-1, 1)
        budget = self.exact_refinements if exact else self.refinements
        outer = left, right  # the step's own bracket: 1 + mu's slope along it
        weights, kept, change = [1.0, 1.0], -1, math.inf
        fraction = _fraction(left, right, weights, sides)
        p = _at(left, right, fraction)[-1]
        for _ in range(budget):
            inner = context.solve_between(left, right, fraction, rough=True)
            if inner is None or side_of_minus_one(inner) == 0:
                break
            step = narrowed((left, right), inner, crosses_minus_one, weights, kept,
                            self.illinois)
            if step is None:
                break
            (left, right), weights, kept = step
            fraction = _fraction(left, right, weights, sides)
            moved = _at(left, right, _fraction(left, right, [1.0, 1.0], sides))[-1]
            change, p = abs(moved - p), moved
            if change <= max(context.tolerance, self.precision) * (1.0 + abs(p)):
                break
        t = _fraction(left, right, [1.0, 1.0], sides)
        z = _at(left, right, t)
        errors = (1 - t) * stacked_stderr(left) + t * stacked_stderr(right)
        width = abs(right.p - left.p)
        if not exact:  # 1 + mu's noise at the crossing, over its slope across the bracket
            (_, sa), (_, sb) = _value(left), _value(right)
            (a0, _), (b0, _) = (_value(pt) for pt in outer)
            slope = (b0 - a0) / (outer[1].p - outer[0].p)
            spread = math.hypot((1 - t) * sa, t * sb) / abs(slope)
            moved = (_position_spread(context, left, right, z, slope, t)
                     if self.position_noise else None)
            p_stderr = math.hypot(spread, errors[-1] if moved is None else moved,
                                  width / 2 if change == math.inf else 0.0)
        else:
            p_stderr = width / 2 if change == math.inf else change
        return [SpecialPoint(kind=KIND, x=z[:-1], x_stderr=errors[:-1], p=float(z[-1]),
                             p_stderr=float(p_stderr), after=len(points) - 2, detector=KIND)]


def _position_spread(context: DetectionContext, left: BranchPoint, right: BranchPoint,
                     z: np.ndarray, slope: float, t: float) -> float | None:
    """The standard error in p of the crossing a fraction ``t`` along the bracket, at ``z``,
    from its ends' position errors: an end moved by e moves its p by e_p and its 1 + mu by
    grad(1 + mu) . e, and the interpolated crossing by its weight times e_p - grad . e /
    ``slope`` (1 + mu's slope along the branch, taken across the step's own bracket: a
    refined one is narrower than its ends' noise). The gradient is by central differences
    along each principal direction of the ends' mean covariance of (x, p) (linearizations
    :data:`~coarseframe.hopf.PROBE_SIGMAS` deviations either side of the crossing); the two
    ends' errors independent. None where a probe cannot be linearized or has no real
    multiplier."""
    covariance = (left.z_covariance + right.z_covariance) / 2
    if slope == 0 or not np.all(np.isfinite(covariance)) or not np.any(covariance):
        return None
    values, vectors = np.linalg.eigh(covariance)
    variance = 0.0
    for value, direction in zip(values, vectors.T, strict=True):
        if value <= 1e-12 * values[-1]:
            continue
        step = PROBE_SIGMAS * math.sqrt(value)
        probes = []
        for at in (z + step * direction, z - step * direction):
            probe = attrs.evolve(left, x=at[:-1], p=float(at[-1]))
            try:
                linearized = context.relinearized(probe)
            except InputError:  # outside the model's bounds
                return None
            nearest = None if linearized is probe else _nearest(linearized)
            if nearest is None:
                return None
            probes.append(nearest[0])
        gradient = (probes[0] - probes[1]) / (2 * step)
        variance += (direction[-1] - gradient / slope) ** 2 * value
    return math.sqrt(variance * ((1 - t) ** 2 + t**2))


def _fraction(left: BranchPoint, right: BranchPoint, weights: list[float],
              sides: tuple[int, int] = (0, 0)) -> float:
    """Where along the bracket 1 + mu of the multiplier nearest -1 (on ``sides`` of it, see
    :func:`_nearest`) vanishes, by linear interpolation of the ends' values times
    ``weights`` (Illinois)."""
    a, b = (_value(pt, side)[0] * w for pt, side, w in zip((left, right), sides, weights,
                                                             strict=True))
    return float(np.clip(a / (a - b), 0.0, 1.0))


def _value(point: BranchPoint, side: int = 0) -> tuple[float, float]:
    """:func:`_nearest` of a point whose side of -1 was decided (so it has one)."""
    nearest = _nearest(point, side)
    if nearest is None:
        raise ValueError("a point without real multipliers has no side of -1")
    return nearest


def _at(left: BranchPoint, right: BranchPoint, t: float) -> np.ndarray:
    """(x, p) a fraction ``t`` of the way from ``left`` to ``right``."""
    return (1 - t) * stacked(left) + t * stacked(right)
