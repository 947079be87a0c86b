"""Fold curves: a fold of a one-parameter branch continued in a second parameter, through its
cusp.

A fold of Phi_T(x, p1) is a fixed point where A - I is singular. With the bordered test
function g (the last component of [[A - I, b], [c^T, 0]] [v; g] = [0; 1], for b, c the null
vectors of A - I at the starting fold; g = 0 exactly at folds and is smooth near them), the
folds at each value of a second parameter p2 are the fixed points of the coarse map

    Psi_T((x, p1), p2) = (Phi_T(x, p1), p1 - g(x, p1)),

a timestepper like any other (:class:`FoldCurve`), with A estimated inside each step by
central differences. The ordinary continuation traces its branch in p2: that branch is the
fold curve, and a turn of it in p2 across which the normal form's quadratic coefficient
changes sign is a cusp, where the two folds of the S-curve meet and vanish
(:func:`trace_fold_curve`).

Only deterministic models for now: the confidence bands of a stochastic model's fold curve
need the noise of g propagated through the nested estimate.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import attrs
import numpy as np
from numpy.typing import NDArray

from coarseframe.coarse import CoarseTimestepper
from coarseframe.errors import InputError
from coarseframe.observe import Observer
from coarseframe.protocols import Timestepper
from coarseframe.results import Branch, SpecialPoint

Vector = NDArray[np.float64]

_CBRT_EPS = float(np.finfo(np.float64).eps) ** (1 / 3)

NESTED_TOLERANCE = 1e-10
"""Relative noise floor of the fold curve's map: its test function is a difference quotient
of the model's step, whose rounding eps / eps^(1/3) = eps^(2/3) ~ 4e-11 the derivatives the
continuation takes of it see again."""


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


@attrs.frozen
class FoldCurve:
    """The folds of a deterministic ``model`` as the fixed points of a coarse map in its
    option ``second`` (see the module docstring); build it with :meth:`at`.

    Attributes:
        model: the timestepper whose folds are followed.
        second: the name of the option continued in.
        right, left: the null vectors b, c of A - I at the starting fold (the border).
    """

    model: Timestepper
    second: str
    right: Vector = attrs.field(converter=lambda v: np.asarray(v, dtype=np.float64))
    left: Vector = attrs.field(converter=lambda v: np.asarray(v, dtype=np.float64))

    stochastic = False
    realizations = 1

    @classmethod
    def at(cls, model: Timestepper, second: str, x: Vector, p: float) -> FoldCurve:
        """The fold curve through the fold (x, p) of ``model``."""
        if model.stochastic:
            raise InputError("fold curves are traced for deterministic models only (a "
                             "stochastic model's bands are not implemented yet)")
        _second_bounds(model, second)
        A = _jacobian(model, np.asarray(x, dtype=np.float64), p)
        u, _, vt = np.linalg.svd(A - np.eye(A.shape[0]))
        return cls(model, second, vt[-1], u[:, -1])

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
        A = _jacobian(model, x, p1, horizon)
        m = len(x)
        bordered = np.block([[A - np.eye(m), self.right[:, None]],
                             [self.left[None, :], np.zeros((1, 1))]])
        g = float(np.linalg.solve(bordered, np.append(np.zeros(m), 1.0))[-1])
        return np.append(_step(model, x, p1, horizon), p1 - g)

    def restrict(self, z: Vector) -> Vector:
        return z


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
    w = w if w @ curve.left >= 0 else -w  # one orientation along the curve, so signs compare
    h = float(np.finfo(np.float64).eps) ** 0.25 * max(1.0, float(np.max(np.abs(x))))
    second = _step(model, x + h * v, p1) - 2 * _step(model, x, p1) + _step(model, x - h * v, p1)
    return float(w @ second) / h**2


def _relabel_cusps(curve: FoldCurve, branch: Branch) -> Branch:
    """A turn of the fold curve in p2 across which the quadratic coefficient changes sign is
    a cusp (elsewhere the curve is merely tangent to p2 = constant there)."""
    special = []
    for point in branch.special_points:
        k = point.after
        if point.kind == "fold" and 0 <= k < len(branch.points) - 1:
            ends = branch.points[k], branch.points[k + 1]
            signs = [np.sign(quadratic_coefficient(curve, pt.x, pt.p)) for pt in ends]
            if signs[0] * signs[1] < 0:
                point = attrs.evolve(point, kind="cusp")
        special.append(point)
    return attrs.evolve(branch, special_points=special)


def trace_fold_curve(model: Timestepper, fold: SpecialPoint, second: str, *,
                     p_range: tuple[float, float] | None = None, first_step: float = 1e-3,
                     observers: Sequence[Observer] = (), **options: Any) -> Branch:
    """The fold curve through ``fold`` (a fold of ``model``'s branch) in the model's option
    ``second``, traced by Newton continuation; its points' x are (x, p1), their p the value
    of ``second``; a turning point in p2 that is a cusp is reported as a ``cusp`` special
    point (the points' stability refers to the fold curve's own map, not to the model).

    :param p_range: window of ``second`` (default: its accepted range).
    :param first_step: relative change of ``second`` to the second starting point (its sign
        sets the direction the curve is traced in).
    :param options: further options of the Newton continuator (``max_points``, ...; the
        noise floor ``tolerance`` defaults to :data:`NESTED_TOLERANCE`).
    """
    from coarseframe.continuators import NewtonContinuator, Start
    from coarseframe.steady import coarse_newton

    curve = FoldCurve.at(model, second, fold.x, fold.p)
    p2 = curve.parameter_default
    with CoarseTimestepper(curve, executor="serial") as phi:
        p2_next = p2 + first_step * max(1.0, abs(p2))
        ends = []
        for value in (p2, p2_next):  # the fold as located, solved again on the curve's map
            solved = coarse_newton(phi, np.append(fold.x, fold.p) if not ends else ends[-1],
                                   value, ftol=NESTED_TOLERANCE, xtol=NESTED_TOLERANCE)
            if not solved.success:
                raise InputError(f"the fold at {model.parameter} = {fold.p:.6g} could not be "
                                 f"followed to {second} = {value:.6g}: {solved.message}")
            ends.append(solved.x)
        options.setdefault("tolerance", NESTED_TOLERANCE)
        continuator = NewtonContinuator(p_range=p_range or curve.parameter_bounds, **options)
        branch = continuator.trace(phi, Start.from_points(ends[0], p2, ends[1], p2_next),
                                   observers=observers, name=f"folds of {type(model).__name__}")
    return _relabel_cusps(curve, branch)
