"""The detector seam: what a special-point detector sees after each accepted branch point.

Detectors (:class:`~coarseframe.protocols.Detector`) are registered components; the
continuation hands each of them a :class:`DetectionContext` after every accepted point, and
adds what they return to the branch. A detector that needs more points to locate what it found
(a fold between two points, say) solves for them through :meth:`DetectionContext.solve`, with
the continuation's own estimator and corrector.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import attrs
import numpy as np

from coarseframe.arc import Arc, Scaling, point_tangent, stacked
from coarseframe.errors import SimulatorError
from coarseframe.results import BranchPoint, SpecialPoint

if TYPE_CHECKING:
    from coarseframe.coarse import CoarseTimestepper


@attrs.define
class DetectionContext:
    """The branch so far and the means to solve for extra points on it.

    Attributes:
        phi: the coarse timestepper being traced.
        points: the accepted points, the newest last (each with A, B, its eigenvalues and its
            covariance).
        scaling: the coordinate scales the step control uses (scaled units make x and p
            comparable, see :class:`~coarseframe.arc.Scaling`).
        tolerance: relative precision worth refining a location to (deterministic models).
        failure: the simulator error that ended a :meth:`solve`, if any; once the
            detectors have returned it counts as one of the continuation's
            ``failure_retries`` (with ``detector_retries``; otherwise the trace stops with
            ``simulator_error``).
        refuted: why the newest point does not continue the branch, if a detector's extra
            points showed it (:meth:`refute`).
    """

    phi: CoarseTimestepper
    points: tuple[BranchPoint, ...]
    scaling: Scaling
    tolerance: float
    solver: Callable[[Arc], BranchPoint | None]
    failure: SimulatorError | None = None
    linearizer: Callable[[BranchPoint], BranchPoint] | None = None
    """Gives a point the linearization at itself (a noisy point carries its predictor's)."""
    found: tuple[SpecialPoint, ...] = ()
    """The special points the detectors reported after earlier points of the branch."""
    rough_solver: Callable[[Arc], BranchPoint | None] | None = None
    """Solves a point only as precisely as the trace's own (see :meth:`solve`; None:
    ``solver``)."""
    inner_points: bool = False
    """Whether :meth:`solve_between` keeps its points between the two it is given (the
    continuation's ``inner_points``)."""
    refuted: str | None = None
    halves: dict[tuple[int, int, bool], BranchPoint | None] = attrs.field(factory=dict)
    """The points :func:`separated` halved brackets at, by their ends' ids and roughness:
    the detectors separating the same step share them."""

    def halved(self, left: BranchPoint, right: BranchPoint, rough: bool) -> BranchPoint | None:
        """The point half the chord on from ``left`` towards ``right`` (a separation's), solved
        once for all detectors (a precise one serves a ``rough`` request too)."""
        precise = (id(left), id(right), False)
        if precise in self.halves:
            return self.halves[precise]
        key = (id(left), id(right), rough)
        if key not in self.halves:
            self.halves[key] = self.solve_between(left, right, 0.5, rough=rough)
        return self.halves[key]

    def refute(self, reason: str) -> None:
        """Say that the newest point is not on the branch the others are (the extra points
        between it and the one before show the step jumped to another): the continuation
        then rejects it, retries a shorter step, and drops what the detectors found after
        it; at its smallest step it keeps the point, and what the detector returned."""
        self.refuted = reason

    def relinearized(self, point: BranchPoint) -> BranchPoint:
        """``point`` with a linearization made at the point itself, or as it is where that is
        not possible (no linearizer, or the simulator failed: then :attr:`failure` says
        why)."""
        if self.linearizer is None or self.failure is not None:
            return point
        try:
            return self.linearizer(point)
        except SimulatorError as exc:
            self.failure = exc
            return point

    def solve_between(self, left: BranchPoint, right: BranchPoint,
                      fraction: float, rough: bool = False) -> BranchPoint | None:
        """The branch point ``fraction`` of the chord's length on from ``left`` along
        ``left``'s own tangent (a continuation step, which stays on a branch that turns
        between the two, as the chord's inner points may not); None as for :meth:`solve`.
        With :attr:`inner_points`, a point that lands beyond either of the two (projected on
        their chord) is solved again on the chord's hyperplane at that fraction, and None
        where that one too lies outside."""
        z_left = self.scaling.to_scaled(stacked(left))
        chord = self.scaling.to_scaled(stacked(right)) - z_left
        length = float(np.linalg.norm(chord))
        tangent = point_tangent(left, self.scaling, chord)
        direction = chord / length if tangent is None else tangent
        point = self.solve(Arc(z_left, direction, fraction * length, self.scaling), rough)
        if point is None or not self.inner_points or self._between(point, z_left, chord):
            return point
        # along the tangent the step overshot the right end (the branch curves away from it)
        point = self.solve(Arc(z_left, chord / length, fraction * length, self.scaling), rough)
        return point if point is not None and self._between(point, z_left, chord) else None

    def _between(self, point: BranchPoint, z_left: np.ndarray, chord: np.ndarray) -> bool:
        """Whether ``point`` projects onto the chord from ``z_left`` (scaled) within it."""
        along = float((self.scaling.to_scaled(stacked(point)) - z_left) @ chord)
        return 0.0 <= along <= float(chord @ chord)

    def solve(self, arc: Arc, rough: bool = False) -> BranchPoint | None:
        """The branch point on ``arc`` (linearized at its predictor, corrected, and with the
        eigenvalues of a linearization at the point itself), or None when the corrector does
        not settle or the simulator fails (then :attr:`failure` says why and further solves
        return None at once). A ``rough`` point is settled only as precisely as the trace's
        own (an exact slow-subspace trace's: its ``slow_tolerance``), where the detector
        needs it no more precise."""
        if self.failure is not None:
            return None
        solver = self.rough_solver if rough and self.rough_solver is not None else self.solver
        try:
            return solver(arc)
        except SimulatorError as exc:
            self.failure = exc
            return None


def noisy(points: Sequence[BranchPoint]) -> bool:
    """Whether any of the points carries noise (in x, p, or its linearization)."""
    return any(np.any(pt.x_stderr > 0) or pt.p_stderr > 0 or np.any(pt.A_stderr > 0)
               for pt in points)


def narrowed(bracket: tuple[BranchPoint, BranchPoint], inner: BranchPoint,
             crosses: Callable[[BranchPoint, BranchPoint], bool], weights: list[float],
             kept: int, illinois: bool = True
             ) -> tuple[tuple[BranchPoint, BranchPoint], list[float], int] | None:
    """One regula-falsi step of a detector's bracket: the half of it (left end to ``inner``,
    or ``inner`` to the right end) that ``crosses`` says the special point lies in, with the
    ends' interpolation weights and which end was kept (0 left, 1 right); None where
    neither half holds it. With ``illinois``, an end kept twice in a row has its weight
    halved, so that the bracket closes from both sides."""
    left, right = bracket
    if crosses(left, inner):
        bracket, end = (left, inner), 0
    elif crosses(inner, right):
        bracket, end = (inner, right), 1
    else:
        return None
    if not illinois:
        return bracket, weights, kept
    halved = weights[end] / 2 if end == kept else 1.0
    weights = [1.0, 1.0]
    weights[end] = halved
    return bracket, weights, end


def real(mu: np.ndarray) -> np.ndarray:
    """Which of the multipliers ``mu`` are real (to rounding)."""
    return np.abs(mu.imag) <= 1e-12 * np.maximum(1.0, np.abs(mu))


def outside(point: BranchPoint) -> int:
    """How many multipliers lie outside the unit circle."""
    return int(np.sum(np.abs(point.multipliers) > 1))


def complex_outside(point: BranchPoint) -> int:
    """How many complex multipliers (both of each pair) lie outside the unit circle."""
    mu = point.multipliers
    return int(np.sum(~real(mu) & (np.abs(mu) > 1)))


def real_outside(point: BranchPoint) -> int:
    """How many real multipliers lie outside the unit circle."""
    return outside(point) - complex_outside(point)


def crossings(first: BranchPoint, second: BranchPoint, count: Callable[[BranchPoint], int],
              unit: int, partner: Callable[[BranchPoint], int]) -> int:
    """How many crossings of the circle that ``count`` counts (real multipliers beyond 1 or
    -1, ``unit`` 1; complex ones outside it, 2) lie between two points, at least: the
    count's change less what collisions off the circle can explain (two multipliers outside
    it meeting, real ones turning into a complex pair or back, move two between ``count``
    and its ``partner``, complex outside for real ones and back, the other way)."""
    change, traded = count(second) - count(first), partner(second) - partner(first)
    if change * traded < 0:
        change = int(np.sign(change)) * max(0, abs(change) - 2 * math.ceil(abs(traded) / 2))
    return abs(change) // unit


def several(first: BranchPoint, second: BranchPoint, count: Callable[[BranchPoint], int],
            unit: int, partner: Callable[[BranchPoint], int]) -> bool:
    """Whether more than one crossing lies between two points (:func:`crossings`)."""
    return crossings(first, second, count, unit, partner) >= 2


def single(first: BranchPoint, second: BranchPoint) -> bool:
    """Whether the multipliers outside the circle differ between two exact points by one
    event at most: a real multiplier crossing it, a complex pair crossing it, or two real
    ones outside meeting as a complex pair (or parting); anything else is several, in some
    order (a Hopf point between two nodes: the real pair inside meets, crosses as a complex
    pair and parts outside, and only the real count changes, by 2)."""
    real = real_outside(second) - real_outside(first)
    pairs = complex_outside(second) - complex_outside(first)
    return (abs(real) <= 1 and pairs == 0 or real == 0 and abs(pairs) == 2
            or abs(real) == 2 and pairs == -real)


def hidden_pair(first: BranchPoint, second: BranchPoint) -> bool:
    """Whether a complex pair may have crossed the circle between two exact points that
    neither's complex multipliers show: the real ones outside changed by 2 or more and the
    complex ones did not (two real crossings, or a pair born, crossed and parted)."""
    return (abs(real_outside(second) - real_outside(first)) >= 2
            and complex_outside(second) == complex_outside(first))


def separated(context: DetectionContext, bracket: tuple[BranchPoint, BranchPoint],
              count: Callable[[BranchPoint], int], unit: int, budget: int,
              rough: bool = False, partner: Callable[[BranchPoint], int] | None = None
              ) -> list[tuple[BranchPoint, BranchPoint]]:
    """The pieces of ``bracket``, left to right, that hold one crossing each: where
    ``count`` changes by more than ``unit`` between a piece's ends (a step over several
    crossings, which a test of sign sees as one, or as none where they cancel), the piece
    is halved by an extra point (half its chord on from its left end), at most ``budget``
    of them; pieces where the count does not change are dropped, and one still holding
    several crossings when the budget is spent (or an extra point is not found; crossings
    at the same place, of a symmetric model, say) is kept as it is. With ``partner`` (the
    other kind's count, as :func:`crossings` takes it), a piece is halved until it holds
    one event of any kind (:func:`single`), and kept where its crossings of ``count``'s
    kind, less collisions, are not none (a collision off the circle beside a crossing moves
    the count as a second crossing would, and one beside a Hopf point hides the pair's
    crossing); its extra points are then shared by the detectors
    (:meth:`DetectionContext.halved`)."""
    pieces: list[tuple[BranchPoint, BranchPoint]] = []
    pending, solves = [bracket], 0
    while pending:
        left, right = pending.pop(0)
        if partner is None:
            change = abs(count(right) - count(left))
            done = change <= unit
        else:
            change = crossings(left, right, count, unit, partner)
            done = single(left, right)
        if done or solves >= budget:
            if change:
                pieces.append((left, right))
            continue
        middle = (context.solve_between(left, right, 0.5, rough=rough) if partner is None
                  else context.halved(left, right, rough))
        solves += 1
        if middle is None:
            pieces.append((left, right))
            continue
        pending[:0] = [(left, middle), (middle, right)]
    return pieces
