"""Two-parameter curves: a fold or a Hopf point of a one-parameter branch continued in a
second parameter, with the codimension-two points on them (cusps, Bogdanov-Takens points).

A fold of Phi_T(x, p1) is a fixed point where A - I is singular; a Hopf point one where a
complex pair of multipliers mu, conj(mu) lies on the unit circle, mu conj(mu) = 1, so that
the second compound matrix A (.) A (the 2x2 minors of A, whose eigenvalues are the products
mu_i mu_j, i < j) has an eigenvalue 1. With the bordered test function g of the curve's
matrix M (A - I for folds, A (.) A - I for Hopf points): the last component of
[[M, b], [c^T, 0]] [v; g] = [0; 1], for b the left and c the right null vector of M at the
starting point (g = 0 exactly where M is singular and is smooth near it; the bordered matrix
stays regular while b is outside M's range and c not orthogonal to its kernel, which the
swapped choice loses where left and right null vectors become orthogonal, at a
Bogdanov-Takens point of a fold curve), the points at each value of a
second parameter p2 are the fixed points of the coarse map

    Psi_T((x, p1), p2) = (Phi_T(x, p1), p1 - g(x, p1)),

a timestepper like any other (:class:`FoldCurve`, :class:`HopfCurve`), with A estimated
inside each step by central differences. The ordinary continuation traces its branch in p2:
that branch is the curve. A turn of a fold curve in p2 across which the normal form's
quadratic coefficient changes sign is a cusp, where the two folds of an S-curve meet and
vanish (:func:`trace_fold_curve`).

A real pair mu_1 mu_2 = 1 (a neutral saddle, no oscillation) zeroes A (.) A - I too: a Hopf
curve runs on into a neutral-saddle curve where its pair's angle reaches 0 and both
multipliers 1, the Bogdanov-Takens point where it ends on a fold curve. There the pair's sum
mu_1 + mu_2 - 2 (2 cos(arg mu) - 2 < 0 for a complex pair, (mu - 1)^2 / mu > 0 for a real
one; linear in the arclength through the point) changes sign: :func:`trace_hopf_curve`
reports that as a ``bogdanov-takens`` point and labels the points beyond as neutral saddles
(:func:`pair_frequencies` gives them frequency NaN). Along a fold curve the same point is
where a second multiplier reaches 1: the sum of the principal (m-1)-minors of I - A, which is
prod(1 - mu_i) over the multipliers other than the fold's, changes sign.

Deterministic models only: on a noisy model the nested estimate of g drowns. A stochastic
model's fold curves, with confidence bands, come from the sweep of :mod:`coarseframe.sweep`
(local one-parameter traces at a sequence of values of the second parameter, the cusp fitted
to the folds near it).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any, ClassVar, Self

import attrs
import numpy as np
from numpy.typing import NDArray

from coarseframe.arc import stacked
from coarseframe.coarse import CoarseTimestepper
from coarseframe.detect import DetectionContext
from coarseframe.errors import InputError, SimulatorError
from coarseframe.fields import vector_field
from coarseframe.folds import FoldDetector
from coarseframe.observe import Observer
from coarseframe.params import bounded
from coarseframe.protocols import Timestepper
from coarseframe.results import Branch, BranchPoint, SpecialPoint

if TYPE_CHECKING:
    from coarseframe.continuators import Start

Vector = NDArray[np.float64]

_CBRT_EPS = float(np.finfo(np.float64).eps) ** (1 / 3)

NESTED_TOLERANCE = 1e-10
"""Relative noise floor of the curves' maps: their test function is a difference quotient
of the model's step, whose rounding eps / eps^(1/3) = eps^(2/3) ~ 4e-11 the derivatives the
continuation takes of it see again."""

BOGDANOV_TAKENS = "bogdanov-takens"

MAX_HOPF_VARIABLES = 40
"""Most coarse variables a Hopf curve is traced for: its test matrix A (.) A is m(m-1)/2
square (780 at m = 40, a bordered solve of ~20 ms in each step of the curve's map, whose
linearization takes 2m + 3 of them)."""


def _second_bounds(model: Any, second: str) -> tuple[float, float]:
    """The accepted range of the model's option ``second`` (from its ``bounded`` field)."""
    if not attrs.has(type(model)) or second not in attrs.fields_dict(type(model)):
        options = ", ".join(f.name for f in attrs.fields(type(model))) if attrs.has(
            type(model)) else "none"
        raise InputError(f"second = {second!r} is not an option of the model (options: "
                         f"{options})")
    if second == model.parameter:
        raise InputError(f"second = {second!r} is the model's bifurcation parameter; name "
                         "another of its options")
    lo, hi, *_ = attrs.fields_dict(type(model))[second].metadata.get(
        "range", (-math.inf, math.inf))
    return float(lo), float(hi)


def compound(A: Vector) -> Vector:
    """The second (multiplicative) compound of A: its 2x2 minors, rows and columns indexed by
    the pairs i < j; its eigenvalues are the products mu_i mu_j of A's (the bialternate
    product A (.) A of Govaerts' book)."""
    pairs = np.array(list(itertools.combinations(range(A.shape[0]), 2)), dtype=int)
    if pairs.size == 0:
        return np.empty((0, 0))
    i, j = pairs[:, 0], pairs[:, 1]
    return (A[np.ix_(i, i)] * A[np.ix_(j, j)] - A[np.ix_(i, j)] * A[np.ix_(j, i)])


@attrs.frozen
class _Curve:
    """The coarse map Psi of the module docstring for the test matrix :meth:`singular`;
    build one with :meth:`at`.

    Attributes:
        model: the timestepper whose special points are followed.
        second: the name of the option continued in.
        column, row: the border b, c: the left and the right null vector of the test matrix
            at the starting point.
    """

    model: Timestepper
    second: str
    column: Vector = attrs.field(converter=lambda v: np.asarray(v, dtype=np.float64))
    row: Vector = attrs.field(converter=lambda v: np.asarray(v, dtype=np.float64))

    stochastic = False
    realizations = 1
    kind: ClassVar[str] = ""
    """The :class:`CurveMap` kind ("fold", "hopf") that rebuilds the curve."""
    title: ClassVar[str] = "special point"
    """The kind of curve, for messages ("fold curves are ...")."""
    points_name: ClassVar[str] = "special points"
    """What its points are, for the branch's name ("folds of ...")."""
    stochastic_hint: ClassVar[str] = ""
    """Where a stochastic model's curves of this kind come from instead, for the refusal."""

    @staticmethod
    def singular(A: Vector) -> Vector:
        """The matrix that is singular at the curve's points."""
        raise NotImplementedError

    @classmethod
    def check(cls, model: Timestepper, second: str) -> None:
        """Refuse a model or a ``second`` the curve cannot be traced for (an InputError
        naming them): before a one-parameter trace, so that the refusal costs nothing."""
        if model.stochastic:
            raise InputError(f"{cls.title} curves are continued for deterministic models only"
                             f"{cls.stochastic_hint}")
        _second_bounds(model, second)

    @classmethod
    def at(cls, model: Timestepper, second: str, x: Any, p: float) -> Self:
        """The curve through the point (x, p) of ``model``."""
        cls.check(model, second)
        x = np.atleast_1d(np.asarray(x, dtype=np.float64))
        u, _, vt = np.linalg.svd(cls.singular(_jacobian(model, x, p)))
        return cls(model, second, u[:, -1], vt[-1])

    def describe(self) -> CurveMap:
        """The curve as plain data (a run config's ``curve``), which rebuilds it exactly."""
        return CurveMap(self.kind, self.second, self.column, self.row)

    def detectors(self) -> tuple[Any, ...]:
        """The detectors a trace of the curve runs (the special points of its kind)."""
        raise NotImplementedError

    @property
    def coarse_names(self) -> tuple[str, ...]:
        return (*self.model.coarse_names, self.model.parameter)

    @property
    def coarse_bounds(self) -> tuple[tuple[float, float], ...]:
        return (*self.model.coarse_bounds, tuple(self.model.parameter_bounds))

    @property
    def parameter(self) -> str:
        return self.second

    @property
    def parameter_bounds(self) -> tuple[float, float]:
        return _second_bounds(self.model, self.second)

    @property
    def parameter_default(self) -> float:
        return float(getattr(self.model, self.second))

    @property
    def horizon(self) -> float:
        return self.model.horizon

    def lift(self, z: Vector, p2: float, rng: np.random.Generator) -> Vector:
        return np.array(z, dtype=np.float64)

    def evolve(self, z: Vector, p2: float, horizon: float, rng: np.random.Generator) -> Vector:
        model = attrs.evolve(self.model, **{self.second: p2})
        x, p1 = z[:-1], float(z[-1])
        M = self.singular(_jacobian(model, x, p1, horizon))
        n = M.shape[0]
        bordered = np.block([[M, self.column[:, None]],
                             [self.row[None, :], np.zeros((1, 1))]])
        g = float(np.linalg.solve(bordered, np.append(np.zeros(n), 1.0))[-1])
        return np.append(_step(model, x, p1, horizon), p1 - g)

    def restrict(self, z: Vector) -> Vector:
        return z


@attrs.frozen
class FoldCurve(_Curve):
    """The folds of a deterministic ``model`` as the fixed points of a coarse map in its
    option ``second`` (test matrix A - I; see the module docstring)."""

    kind: ClassVar[str] = "fold"
    title: ClassVar[str] = "fold"
    points_name: ClassVar[str] = "folds"
    stochastic_hint: ClassVar[str] = (" (a stochastic model's are swept, with confidence "
                                      "bands: coarseframe.sweep.FoldSweep, or `coarseframe "
                                      "fold-curve`)")

    @staticmethod
    def singular(A: Vector) -> Vector:
        return A - np.eye(A.shape[0])

    def detectors(self) -> tuple[Any, ...]:
        """Its turns in p2 (cusps where the quadratic coefficient changes sign) and the
        Bogdanov-Takens points where a second multiplier reaches 1; not the hopf detector: a
        complex pair of Psi's own multipliers is no Hopf point of the model (it reported
        some on the CO-oxidation fold curve in k)."""
        bt = _ModelTest(self.model, self.second, second_unit_multiplier)
        return (CuspDetector(self), ZeroDetector(BOGDANOV_TAKENS, bt))


@attrs.frozen
class HopfCurve(_Curve):
    """The Hopf points (and, past a Bogdanov-Takens point, the neutral saddles) of a
    deterministic ``model`` as the fixed points of a coarse map in its option ``second``
    (test matrix A (.) A - I; see the module docstring)."""

    kind: ClassVar[str] = "hopf"
    title: ClassVar[str] = "Hopf"
    points_name: ClassVar[str] = "Hopf points"
    stochastic_hint: ClassVar[str] = (" (a stochastic model's are swept, with confidence "
                                      "bands: coarseframe.sweep.HopfSweep, or `coarseframe "
                                      "hopf-curve`)")

    @staticmethod
    def singular(A: Vector) -> Vector:
        C = compound(A)
        return C - np.eye(C.shape[0])

    def detectors(self) -> tuple[Any, ...]:
        """Its turns in p2 (folds of the curve) and its Bogdanov-Takens points, where its
        pair's sum mu_1 + mu_2 - 2 changes sign."""
        bt = _ModelTest(self.model, self.second, pair_sum_excess)
        return (FoldDetector(), ZeroDetector(BOGDANOV_TAKENS, bt))

    @classmethod
    def check(cls, model: Timestepper, second: str) -> None:
        super().check(model, second)
        m = len(model.coarse_names)
        if m < 2:
            raise InputError(f"a Hopf point needs a pair of multipliers: the model has {m} "
                             f"coarse variable; accepted: 2 to {MAX_HOPF_VARIABLES}")
        if m > MAX_HOPF_VARIABLES:
            raise InputError(f"the model has m = {m} coarse variables: Hopf curves are traced "
                             f"for 2 to {MAX_HOPF_VARIABLES} (the test matrix A (.) A is "
                             f"m(m-1)/2 = {m * (m - 1) // 2} square and dense, solved in every "
                             "step of the curve's map); choose a coarser model")


def _curve_kinds() -> dict[str, type[_Curve]]:
    return {"fold": FoldCurve, "hopf": HopfCurve}


@attrs.frozen
class CurveMap:
    """A curve's map Psi as plain data: what a run's config (``TraceConfig.curve``) holds so
    that, with the model the config names, the log rebuilds the timestepper and the detectors
    the run traced the curve with, exactly.

    Attributes:
        kind: ``"fold"`` (:class:`FoldCurve`) or ``"hopf"`` (:class:`HopfCurve`).
        second: the model option the curve is continued in.
        column, row: the borders b and c of the curve's bordered test function.
    """

    kind: str = attrs.field(validator=attrs.validators.in_(("fold", "hopf")))
    second: str
    column: Vector = vector_field()
    row: Vector = vector_field()

    @staticmethod
    def points_name(kind: str) -> str:
        """What the points of a curve of ``kind`` are ("folds")."""
        return _curve_kinds()[kind].points_name

    def build(self, model: Timestepper) -> _Curve:
        """The curve's map for ``model`` (refused as :meth:`_Curve.check` refuses)."""
        curve = _curve_kinds()[self.kind]
        curve.check(model, self.second)
        return curve(model, self.second, self.column, self.row)


def _step(model: Any, x: Vector, p: float, horizon: float | None = None) -> Vector:
    """Phi_T(x, p) of a deterministic model, straight through lift, evolve and restrict."""
    rng = np.random.default_rng(0)
    state = model.lift(np.array(x), p, rng)
    state = model.evolve(state, p, model.horizon if horizon is None else horizon, rng)
    return np.asarray(model.restrict(state), dtype=np.float64)


def _jacobian(model: Any, x: Vector, p: float, horizon: float | None = None) -> Vector:
    """A = dPhi_T/dx by central differences (steps eps^(1/3) max(1, |x_j|))."""
    m = len(x)
    A = np.empty((m, m))
    for j in range(m):
        h = _CBRT_EPS * max(1.0, abs(x[j]))
        up, down = x.copy(), x.copy()
        up[j] += h
        down[j] -= h
        A[:, j] = (_step(model, up, p, horizon) - _step(model, down, p, horizon)) / (2 * h)
    return A


def quadratic_coefficient(curve: FoldCurve, z: Vector, p2: float) -> float:
    """w^T D^2 Phi_T(v, v) at the fold (x, p1) = z of the model at ``second`` = p2, for the
    null vectors v, w of A - I: the normal form's quadratic coefficient, which vanishes (and
    changes sign along the fold curve) at a cusp."""
    model = attrs.evolve(curve.model, **{curve.second: p2})
    x, p1 = np.asarray(z[:-1], dtype=np.float64), float(z[-1])
    A = _jacobian(model, x, p1)
    u, _, vt = np.linalg.svd(A - np.eye(len(x)))
    v, w = vt[-1], u[:, -1]
    w = w if w @ curve.column >= 0 else -w  # one orientation along the curve, so signs compare
    h = float(np.finfo(np.float64).eps) ** 0.25 * max(1.0, float(np.max(np.abs(x))))
    second = _step(model, x + h * v, p1) - 2 * _step(model, x, p1) + _step(model, x - h * v, p1)
    return float(w @ second) / h**2


@attrs.frozen
class CuspDetector:
    """The fold detector on a fold curve, reporting a turn of the curve in p2 across which
    the quadratic coefficient changes sign as a ``cusp`` (elsewhere the curve is merely
    tangent to p2 = constant there): decided as the turn is found, so that the special point
    the run announces, and its log records, carries its kind."""

    curve: FoldCurve
    folds: FoldDetector = attrs.field(factory=FoldDetector)

    def detect(self, context: DetectionContext) -> list[SpecialPoint]:
        points = context.points
        found = []
        for point in self.folds.detect(context):
            k = point.after
            if point.kind == "fold" and 0 <= k < len(points) - 1:
                signs = [np.sign(quadratic_coefficient(self.curve, pt.x, pt.p))
                         for pt in (points[k], points[k + 1])]
                if signs[0] * signs[1] < 0:
                    point = attrs.evolve(point, kind="cusp")
            found.append(point)
        return found


# -- the multipliers of the model at a point of a curve ------------------------------------

def model_jacobian(model: Timestepper, second: str, point: BranchPoint) -> Vector:
    """The model's A at a point of one of its curves in ``second`` (central differences: the
    continuation's own linearization of Psi may be a forward difference, O(eps^(1/3)))."""
    at = attrs.evolve(model, **{second: point.p})
    return _jacobian(at, np.asarray(point.x[:-1], dtype=np.float64), float(point.x[-1]))


def unit_pair(A: Vector) -> tuple[complex, complex]:
    """The two multipliers of A whose product is nearest 1 (the pair a Hopf curve follows)."""
    mu = np.linalg.eigvals(A)
    i, j = min(itertools.combinations(range(len(mu)), 2),
               key=lambda ij: abs(mu[ij[0]] * mu[ij[1]] - 1))
    return complex(mu[i]), complex(mu[j])


def pair_sum_excess(A: Vector) -> float:
    """mu_1 + mu_2 - 2 of the pair of A whose product is 1: < 0 for a complex pair on the unit
    circle, > 0 for a neutral saddle's real pair mu, 1/mu; it changes sign at a
    Bogdanov-Takens point, where both multipliers are 1."""
    return float(sum(unit_pair(A)).real) - 2.0


def second_unit_multiplier(A: Vector) -> float:
    """The sum of the principal (m-1)-minors of I - A, the derivative at 1 of det(mu I - A):
    prod(1 - mu_i) over the multipliers other than the fold's (1) at a point of a fold curve,
    so it changes sign where a second multiplier crosses 1 (a Bogdanov-Takens point)."""
    return float(np.polyval(np.polyder(np.poly(A)), 1.0).real)


def pair_frequency(A: Vector, horizon: float) -> float:
    """arg(mu)/T of the pair of A on the unit circle: the angular frequency of the oscillation
    born at a Hopf point (up to the aliasing of a coarse map, which sees only |omega| T < pi as
    such); NaN where the pair is real (a neutral saddle)."""
    mu = unit_pair(A)
    if pair_sum_excess(A) >= 0 or mu[0].imag == 0:
        return math.nan
    return abs(float(np.angle(mu[0]))) / horizon


def pair_frequencies(model: Timestepper, second: str, branch: Branch) -> Vector:
    """:func:`pair_frequency` at each point of a Hopf curve of ``model`` in ``second``."""
    return np.array([pair_frequency(model_jacobian(model, second, pt), model.horizon)
                     for pt in branch.points])


@attrs.frozen
class _ModelTest:
    """A scalar function of the model's A at the points of a curve (a detector's test)."""

    model: Timestepper
    second: str
    function: Callable[[Vector], float]

    def __call__(self, point: BranchPoint) -> float:
        return self.function(model_jacobian(self.model, self.second, point))


@attrs.frozen
class ZeroDetector:
    """Where a scalar ``test`` of the points changes sign between the last two, located by
    regula falsi with extra points (the Illinois rule: an end of the bracket kept twice in a
    row counts half in the next interpolation, so that both ends close in) until the
    location moves by less than ``precision`` (relative), and reported as ``kind``."""

    kind: str
    test: Callable[[BranchPoint], float]
    refinements: int = bounded(12, 0, 50, integer=True,
                               doc="most extra points solved to locate a zero")
    precision: float = bounded(1e-9, 0.0, 1.0, doc=(
        "refinement stops once the location moves by less than this (relative; never below "
        "the continuation's tolerance)"))

    def detect(self, context: DetectionContext) -> list[SpecialPoint]:
        points = context.points
        if len(points) < 2:
            return []
        ends = [points[-2], points[-1]]
        values = [self.test(pt) for pt in ends]
        if not values[0] * values[1] < 0:
            return []
        weights, kept, change = [1.0, 1.0], -1, math.inf
        z = _zero_between(ends, values)
        for _ in range(self.refinements):
            a, b = (value * weight for value, weight in zip(values, weights, strict=True))
            inner = context.solve_between(ends[0], ends[1], float(np.clip(a / (a - b), 0, 1)))
            if inner is None:
                break
            value = self.test(inner)
            end = 0 if value * values[0] > 0 else 1  # the end the inner point replaces
            ends[end], values[end] = inner, value
            halved = weights[1 - end] / 2 if 1 - end == kept else 1.0  # Illinois
            weights, kept = [1.0, 1.0], 1 - end
            weights[kept] = halved
            moved = _zero_between(ends, values)
            change = float(np.max(np.abs(moved - z) / (1.0 + np.abs(z))))
            z = moved
            if value == 0 or change <= max(context.tolerance, self.precision):
                break
        spread = (np.abs(stacked(ends[1]) - stacked(ends[0])) / 2 if change == math.inf
                  else change * (1.0 + np.abs(z)))
        return [SpecialPoint(kind=self.kind, x=z[:-1], x_stderr=spread[:-1], p=z[-1],
                             p_stderr=float(spread[-1]), after=len(points) - 2,
                             detector=self.kind)]


def _zero_between(ends: Sequence[BranchPoint], values: Sequence[float]) -> Vector:
    """(x, p) where the linear interpolation of ``values`` between the two points vanishes."""
    t = values[0] / (values[0] - values[1])
    return (1 - t) * stacked(ends[0]) + t * stacked(ends[1])


@attrs.frozen
class CurveStart:
    """What a trace of a curve starts from: its map, its two starting points (as located,
    solved again on Psi) and the Newton continuator's options; all plain data but the map
    (:meth:`_Curve.describe`), so that a run config can hold it."""

    curve: _Curve
    start: Start
    options: dict[str, Any]

    @property
    def name(self) -> str:
        """The traced branch's name."""
        return f"{self.curve.points_name} of {type(self.curve.model).__name__}"


def start_curve(kind: str, model: Timestepper, start: SpecialPoint, second: str, *,
                p_range: tuple[float, float] | None = None, first_step: float = 1e-3,
                **options: Any) -> CurveStart:
    """The curve of ``kind`` (``"fold"``, ``"hopf"``) through ``start`` in ``second``, ready
    to trace: ``start`` as located, solved again by Newton on Psi at ``second``'s value and
    one ``first_step`` (relative) on; ``options`` for the Newton continuator (the noise floor
    ``tolerance`` defaults to :data:`NESTED_TOLERANCE`, its window to ``p_range``, by default
    the accepted range of ``second``)."""
    from coarseframe.continuators import Start
    from coarseframe.steady import coarse_newton

    curve = _curve_kinds()[kind].at(model, second, start.x, start.p)
    p2 = curve.parameter_default
    lo, hi = p_range or curve.parameter_bounds
    if not lo <= p2 <= hi:
        raise InputError(f"p_range = [{lo:g}, {hi:g}] does not contain {curve.second} = "
                         f"{p2:g}, the model's value, where the curve starts: give a window "
                         f"around it (or --set {curve.second}=VALUE inside the window)")
    with CoarseTimestepper(curve, executor="serial") as phi:
        p2_next = p2 + first_step * max(1.0, abs(p2))
        ends: list[Vector] = []
        for value in (p2, p2_next):
            failure = None
            try:
                solved = coarse_newton(phi, np.append(start.x, start.p) if not ends
                                       else ends[-1], value, ftol=NESTED_TOLERANCE,
                                       xtol=NESTED_TOLERANCE)
                failure = None if solved.success else solved.message
            except SimulatorError as exc:  # Newton on Psi ran off (the map refused its state)
                failure = str(exc)
            if failure is not None:
                what = "Hopf point" if start.kind == "hopf" else start.kind
                raise InputError(f"the {what} at {model.parameter} = {start.p:.6g} "
                                 f"± {start.p_stderr:.2g} could not be followed to "
                                 f"{curve.second} = {value:.6g}: Newton on the curve's map "
                                 f"did not converge from the point as located (a more "
                                 f"precise location, from a one-parameter trace with a "
                                 f"smaller step, may converge): {failure}")
            ends.append(solved.x)
    options = {"p_range": (float(lo), float(hi)), "tolerance": NESTED_TOLERANCE,
               # the map's own linearization (differences of a map noisy at NESTED_TOLERANCE)
               # is too poor to settle a point on its prediction: each point settles on its
               # residuals
               "settle_once": False, **options}
    return CurveStart(curve, Start.from_points(ends[0], p2, ends[1], p2_next), options)


def _trace(kind: str, model: Timestepper, start: SpecialPoint, second: str,
           p_range: tuple[float, float] | None, first_step: float,
           observers: Sequence[Observer], options: dict[str, Any]) -> Branch:
    """The branch of the curve's map Psi from ``start`` (:func:`start_curve`), continued by
    Newton with the curve's detectors unless ``options`` names others."""
    from coarseframe.continuators import NewtonContinuator

    begun = start_curve(kind, model, start, second, p_range=p_range, first_step=first_step,
                        **options)
    options = {"detectors": begun.curve.detectors(), **begun.options}
    with CoarseTimestepper(begun.curve, executor="serial") as phi:
        return NewtonContinuator(**options).trace(phi, begun.start, observers=observers,
                                                  name=begun.name)


def trace_fold_curve(model: Timestepper, fold: SpecialPoint, second: str, *,
                     p_range: tuple[float, float] | None = None, first_step: float = 1e-3,
                     observers: Sequence[Observer] = (), **options: Any) -> Branch:
    """The fold curve through ``fold`` (a fold of ``model``'s branch) in the model's option
    ``second``, traced by Newton continuation; its points' x are (x, p1), their p the value
    of ``second``; a turning point in p2 that is a cusp is reported as a ``cusp`` special
    point, one where a second multiplier reaches 1 as a ``bogdanov-takens`` one (the points'
    stability refers to the fold curve's own map, not to the model).

    :param p_range: window of ``second`` (default: its accepted range).
    :param first_step: relative change of ``second`` to the second starting point (its sign
        sets the direction the curve is traced in).
    :param options: further options of the Newton continuator (``max_points``, ...; the
        noise floor ``tolerance`` defaults to :data:`NESTED_TOLERANCE`).
    """
    return _trace("fold", model, fold, second, p_range, first_step, observers, options)


def trace_hopf_curve(model: Timestepper, hopf: SpecialPoint, second: str, *,
                     p_range: tuple[float, float] | None = None, first_step: float = 1e-3,
                     observers: Sequence[Observer] = (), **options: Any) -> Branch:
    """The Hopf curve through ``hopf`` (a ``hopf`` point of ``model``'s branch) in the
    model's option ``second``, traced by Newton continuation, as :func:`trace_fold_curve`
    traces fold curves: its points' x are (x, p1), their p the value of ``second``. Where its
    pair's angle reaches 0 (both multipliers 1) it is reported as a ``bogdanov-takens``
    point; the points beyond are neutral saddles (frequency NaN in
    :func:`pair_frequencies`), which the trace follows on until its window or ``max_points``
    ends it; a turn of the curve in p2 is a ``fold`` of it.
    """
    return _trace("hopf", model, hopf, second, p_range, first_step, observers, options)
