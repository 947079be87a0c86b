"""The two built-in continuators: ``feedback`` (the paper's method) and ``newton`` (baseline).

Both trace a branch from a :class:`Start` with the same driver (:mod:`coarseframe.continuation`)
and return the same :class:`~coarseframe.results.Branch`; they differ only in how the point
on each arc is found: by the closed loop of a state-feedback controller on the parameter, or
by chord-Newton iteration on the augmented equations.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import attrs
import numpy as np
from numpy.typing import ArrayLike

from coarseframe.coarse import CoarseTimestepper
from coarseframe.continuation import ContinuationConfig, describe_point, trace_branch
from coarseframe.correct import Corrector, estimate_linear_model
from coarseframe.design import DiscreteLQR, PolePlacement, _check_poles, _to_poles
from coarseframe.errors import InputError
from coarseframe.feedback import FeedbackCorrector
from coarseframe.newton import NewtonCorrector
from coarseframe.observe import Broadcast, Observer
from coarseframe.params import bounded
from coarseframe.protocols import Designer
from coarseframe.results import Branch, BranchPoint
from coarseframe.steady import relax


def _optional_vector(value: Any) -> tuple[float, ...] | None:
    return None if value is None else tuple(float(v) for v in np.atleast_1d(value))


@attrs.frozen(kw_only=True)
class Start:
    """Where a trace begins: two known points, or a parameter value to simulate at.

    From a parameter value the first point is the steady state reached by simulation from
    ``x`` (default: the middle of the coarse bounds), the second the one reached at
    ``p + direction * first_step * max(1, |p|)`` from the first.
    """

    points: tuple[tuple[tuple[float, ...], float], ...] | None = None
    p: float | None = None
    x: tuple[float, ...] | None = attrs.field(default=None, converter=_optional_vector)
    direction: int = 1
    first_step: float = bounded(0.05, 0.0, math.inf, lo_open=True,
                                doc="relative parameter step to the second starting point")

    @classmethod
    def from_points(cls, x0: ArrayLike, p0: float, x1: ArrayLike, p1: float) -> Start:
        return cls(points=((tuple(np.atleast_1d(x0).astype(float)), float(p0)),
                           (tuple(np.atleast_1d(x1).astype(float)), float(p1))))

    @classmethod
    def at_parameter(cls, p: float, x: ArrayLike | None = None, direction: int = 1,
                     first_step: float = 0.05) -> Start:
        if direction not in (1, -1):
            raise InputError(f"direction = {direction!r}; accepted: 1 or -1")
        return cls(p=float(p), x=x, direction=direction, first_step=first_step)

    def build(self, phi: CoarseTimestepper,
              broadcast: Broadcast) -> tuple[list[BranchPoint], list[np.ndarray]]:
        """The two starting points (with eigenvalues) and the coarse-step noise at each."""
        if self.points is not None:
            described = [describe_point(phi, x, p, estimate_linear_model, broadcast)
                         for x, p in self.points]
            if np.allclose(np.append(*self.points[0]), np.append(*self.points[1])):
                raise InputError("the two starting points coincide; give two distinct points")
            return [d[0] for d in described], [d[1] for d in described]
        lo, hi = np.array(phi.model.coarse_bounds, dtype=np.float64).T
        x = np.where(np.isfinite(lo + hi), (lo + hi) / 2, 0.0) if self.x is None else self.x
        p0 = phi.check_parameter(self.p)
        p1 = phi.check_parameter(p0 + self.direction * self.first_step * max(1.0, abs(p0)))
        points, noises = [], []
        for p in (p0, p1):
            steady = relax(phi, x, p)
            broadcast.notify("estimate", steady)
            if not steady.success:
                raise InputError(f"no stable steady state found by simulation at "
                                 f"{phi.model.parameter} = {p:g} from x = {list(x)}: "
                                 f"{steady.message}; give two starting points instead")
            point, noise = describe_point(phi, steady.x, p, estimate_linear_model, broadcast)
            points.append(attrs.evolve(point, x_stderr=steady.stderr,
                                       coarse_steps=point.coarse_steps + steady.steps))
            noises.append(noise)
            x = steady.x
        return points, noises


@attrs.frozen(kw_only=True)
class _Continuator(ContinuationConfig):
    def corrector(self) -> Corrector:
        raise NotImplementedError

    def trace(self, phi: CoarseTimestepper, start: Start | None = None, *,
              observers: Sequence[Observer] = (), name: str | None = None) -> Branch:
        """Trace the branch of ``phi`` from ``start`` (default: simulate at the lower end of
        ``p_range``, or at the model's configured parameter, and go up in p)."""
        if start is None:
            lo = self.p_range[0]
            start = Start.at_parameter(lo if math.isfinite(lo) else phi.model.parameter_default)
        points, noises = start.build(phi, Broadcast(observers))
        return trace_branch(phi, points, self.corrector(), estimate_linear_model, self,
                            name=name or phi.name, observers=observers, start_noise=noises,
                            continuator=self.kind)

    @property
    def kind(self) -> str:
        raise NotImplementedError


def _designer(value: Any) -> Designer | str:
    if isinstance(value, str) and value not in ("pole-placement", "dlqr"):
        raise InputError(f"designer = {value!r}; accepted: 'pole-placement', 'dlqr' or a "
                         "Designer object")
    return value


@attrs.frozen(kw_only=True)
class FeedbackContinuator(_Continuator):
    """The paper's method: a pole-placement state-feedback loop on the parameter settles on
    each branch point, stable or unstable.

    The default poles are nearly deadbeat (the paper used 0.93 and 0.91): the loop then
    reaches the point in two or three coarse steps, and the settling rule's window does the
    rest; every coarse step of a microscopic simulator is costly.
    """

    poles: tuple[complex | float, ...] = attrs.field(default=(0.05, 0.02), converter=_to_poles,
                                                    validator=_check_poles)
    designer: Designer | str = attrs.field(default="pole-placement", converter=_designer)
    fast: float = bounded(0.5, 0.0, 1.0, doc="open-loop modes with |mu| below stay in place")

    kind = "feedback"

    def corrector(self) -> Corrector:
        designer = self.designer
        if designer == "pole-placement":
            designer = PolePlacement(poles=self.poles)
        elif designer == "dlqr":
            designer = DiscreteLQR()
        return FeedbackCorrector(designer, fast=self.fast)


@attrs.frozen(kw_only=True)
class NewtonContinuator(_Continuator):
    """Classical coarse pseudo-arclength continuation: chord-Newton on the augmented equations
    with Jacobians estimated at each predictor."""

    kind = "newton"

    def corrector(self) -> Corrector:
        return NewtonCorrector()
