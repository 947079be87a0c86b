"""Pseudo-arclength geometry in scaled units.

Each coordinate (the m coarse variables and p) is divided by a scale before distances are
taken, so that x and p count comparably wherever the branch goes. The scale of a coordinate is
its spread over the last few accepted points, floored by the noise of the points (a step is
never measured in units smaller than the fluctuations) and by a small fraction of the
coordinate's spread along the whole branch. On the NO model's upper branch, where theta moves
by 0.01 while kr moves by 24, theta is measured in hundredths and kr in units; past the fold
the scales follow the branch.

With ``per_coordinate`` the scales also grow with the number of coordinates, by
sqrt((m + 1) / 2), so that a scaled distance is a root-mean-square over the coordinates (m = 1
is unchanged): a chord along which every coordinate moves by its recent spread then has the
same scaled length, and a step of one scaled unit the same number of point spacings, whether
the state has one variable or a hundred (in the Euclidean norm it would grow as sqrt(m + 1)).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import attrs
import numpy as np
from numpy.typing import NDArray

from coarseframe.fields import array_field
from coarseframe.results import BranchPoint

Vector = NDArray[np.float64]

NOISE_FLOOR = 30.0
"""A scale is at least this many standard errors of the points' coordinates."""
BRANCH_FLOOR = 1e-3
"""A scale is at least this fraction of the coordinate's spread along the whole branch."""
ABSOLUTE_FLOOR = 1e-9
"""A scale is at least this times (1 + |value|), for exact (deterministic) data."""
STILL = 1e-3
"""A coordinate the branch has moved by at most this fraction of its floor ``widths`` has not
moved at all (see :meth:`Scaling.from_points`)."""


def stacked(point: BranchPoint) -> Vector:
    """(x, p) of a point as one vector."""
    return np.append(point.x, point.p)


def stacked_stderr(point: BranchPoint) -> Vector:
    """The standard errors of (x, p) of a point as one vector."""
    return np.append(point.x_stderr, point.p_stderr)


@attrs.frozen
class Scaling:
    """Per-coordinate scales of (x_1..x_m, p)."""

    scales: Vector = array_field()

    @classmethod
    def from_points(cls, points: Sequence[BranchPoint], window: int,
                    noise: Vector | None = None, widths: Vector | None = None,
                    per_coordinate: bool = False) -> Scaling:
        """Scales from the last ``window`` points; ``noise`` is the standard error of one
        coarse step of the timestepper (x part), which floors the x scales too; ``widths``
        (per coordinate, x then p; 0 for none) floor the coordinates the branch has not moved
        (a symmetric state's zero, say), which would otherwise get a vanishing scale and make
        the scaled linear model singular; ``per_coordinate``: distances are root-mean-square
        over the coordinates (module docstring)."""
        values = np.array([stacked(pt) for pt in points])
        errors = np.array([stacked_stderr(pt) for pt in points])
        recent = values[-window:]
        spread = recent.max(axis=0) - recent.min(axis=0)
        step_noise = np.zeros(values.shape[1]) if noise is None else np.append(noise, 0.0)
        travelled = values.max(axis=0) - values.min(axis=0)
        still = np.zeros(values.shape[1]) if widths is None else np.where(
            travelled <= STILL * widths, widths, 0.0)
        floors = np.maximum.reduce([
            NOISE_FLOOR * np.maximum(errors[-window:].max(axis=0), step_noise),
            BRANCH_FLOOR * travelled,
            ABSOLUTE_FLOOR * (1.0 + np.abs(values[-1])),
            still,
        ])
        size = math.sqrt(values.shape[1] / 2) if per_coordinate else 1.0
        return cls(np.maximum(spread, floors) * size)

    def to_scaled(self, z: Vector) -> Vector:
        return np.asarray(z, dtype=np.float64) / self.scales

    def to_physical(self, z: Vector) -> Vector:
        return np.asarray(z, dtype=np.float64) * self.scales


@attrs.frozen
class Arc:
    """The pseudo-arclength condition from the two last points, in scaled units.

    ``g(z) = t . (z - z1) - step`` with ``t`` the unit secant from ``z0`` to ``z1``; its zero
    set is the hyperplane ``step`` ahead of ``z1`` along the secant, and ``predictor`` is the
    point of it on the secant line.
    """

    z1: Vector = array_field()
    tangent: Vector = array_field()
    step: float = attrs.field(converter=float)
    scaling: Scaling
    curvature: Vector | None = attrs.field(default=None, eq=False)
    """Second derivative of the branch at z1 per unit chord length (scaled), if known."""

    @classmethod
    def through(cls, points: Sequence[BranchPoint], step: float, scaling: Scaling) -> Arc:
        """The arc from the last two of ``points``; with three, the predictor also follows
        the branch's curvature (second differences over chord length)."""
        z = [scaling.to_scaled(stacked(pt)) for pt in points[-3:]]
        chord = z[-1] - z[-2]
        curvature = None
        if len(z) == 3:
            h0, h1 = np.linalg.norm(z[1] - z[0]), np.linalg.norm(chord)
            curvature = 2 * ((z[2] - z[1]) / h1 - (z[1] - z[0]) / h0) / (h0 + h1)
        return cls(z[-1], chord / np.linalg.norm(chord), step, scaling, curvature)

    @property
    def a(self) -> Vector:
        """dg/dx (scaled): the secant's x part, the paper's a."""
        return self.tangent[:-1]

    @property
    def beta(self) -> float:
        """dg/dp (scaled): the secant's p part, the paper's beta."""
        return float(self.tangent[-1])

    @property
    def predictor(self) -> Vector:
        """Scaled step along the secant, bent by the curvature where known, on g = 0."""
        guess = self.z1 + self.step * self.tangent
        if self.curvature is None:
            return guess
        bent = guess + 0.5 * self.step**2 * self.curvature
        return bent - self.residual(bent) * self.tangent / float(self.tangent @ self.tangent)

    def residual(self, z: Vector) -> float:
        """g(z) for a scaled point z."""
        return float(self.tangent @ (np.asarray(z) - self.z1) - self.step)

    def turn_noise(self, z_stderr: Vector, z1_stderr: Vector, z: Vector | None = None) -> float:
        """Angle (radians) by which the noise of the new point and of z1 can tilt the chord
        to the scaled point z: the same noise tilts a longer chord less (one on g = 0 is at
        least the step long; without z, one of the step's length)."""
        length = self.step if z is None else max(self.step, float(np.linalg.norm(z - self.z1)))
        return float(np.hypot(np.linalg.norm(z_stderr), np.linalg.norm(z1_stderr)) / length)

    def turn_angle(self, z: Vector) -> float:
        """Angle (radians) between the secant and the chord from z1 to the scaled point z."""
        chord = np.asarray(z) - self.z1
        cosine = float(self.tangent @ chord) / float(np.linalg.norm(chord))
        return float(np.arccos(np.clip(cosine, -1.0, 1.0)))


def tangent(A: NDArray[np.float64], B: NDArray[np.float64]) -> Vector:
    """Unit null vector (dx, dp) of [A - I, B], physical units: the branch direction."""
    m = A.shape[0]
    jacobian = np.hstack([A - np.eye(m), np.reshape(B, (m, 1))])
    return np.linalg.svd(jacobian)[2][-1]


def point_tangent(point: BranchPoint, scaling: Scaling, along: Vector) -> Vector | None:
    """The point's branch tangent in scaled units, oriented like ``along``; None if unknown
    (the point's own ``tangent`` where it carries one, else from its A and B)."""
    if point.tangent.size:
        direction = scaling.to_scaled(point.tangent)
    elif point.A.size:
        direction = scaling.to_scaled(tangent(point.A, point.B))
    else:
        return None
    direction /= np.linalg.norm(direction)
    return direction if direction @ along >= 0 else -direction


def tangent_turn(first: BranchPoint, second: BranchPoint, scaling: Scaling) -> float | None:
    """Angle (degrees) between the branch tangents at two points, in scaled units, each
    oriented along the chord from ``first`` to ``second``: how far the branch turned over
    the step (None where a tangent is unknown)."""
    chord = scaling.to_scaled(stacked(second)) - scaling.to_scaled(stacked(first))
    ends = [point_tangent(point, scaling, chord) for point in (first, second)]
    if ends[0] is None or ends[1] is None:
        return None
    return math.degrees(float(np.arccos(np.clip(ends[0] @ ends[1], -1.0, 1.0))))


def stretch(points: Sequence[BranchPoint], old: Scaling, new: Scaling) -> float:
    """How many times longer the newest chord is in ``new`` scaled units than in ``old``
    ones: the factor that keeps a step's physical length across a change of scales."""
    chord = stacked(points[-1]) - stacked(points[-2])
    before = float(np.linalg.norm(old.to_scaled(chord)))
    return float(np.linalg.norm(new.to_scaled(chord))) / before if before > 0 else 1.0


CLOSING = 0.25
"""How near (a fraction of the newest chord's length) the newest chord must pass to the first
point for the branch to have closed (:func:`returns_to_start`)."""


def returns_to_start(points: Sequence[BranchPoint], scaling: Scaling) -> bool:
    """Whether the branch has closed on itself: its newest chord passes within
    :data:`CLOSING` of its length over the first point, heading the way the branch left it
    (an isola; a branch is the solution of an ODE in its arclength, so once back at a point
    with the same heading it repeats). Needs four points."""
    if len(points) < 4:
        return False
    start, second, before, newest = (scaling.to_scaled(stacked(pt)) for pt in
                                     (points[0], points[1], points[-2], points[-1]))
    chord = newest - before
    length = float(np.linalg.norm(chord))
    if length == 0 or float((second - start) @ chord) <= 0:
        return False
    along = float((start - before) @ chord) / length**2
    if not 0.0 <= along <= 1.0:
        return False
    return float(np.linalg.norm(before + along * chord - start)) <= CLOSING * length
