"""Result value types shared across stages: small frozen attrs classes, compared by value.

Arrays inside results compare with :func:`numpy.array_equal` (NaNs equal), so a result read
back from a log equals the live one.
"""

from __future__ import annotations

from typing import Any

import attrs
import numpy as np
from numpy.typing import NDArray


def _array_eq(a: Any, b: Any) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and bool(np.array_equal(a, b, equal_nan=a.dtype.kind in "fc"))


def as_float_array(value: Any) -> NDArray[np.float64]:
    """A read-only float64 array copy (results are immutable)."""
    array = np.array(value, dtype=np.float64)
    array.flags.writeable = False
    return array


def array_field(**kwargs: Any) -> Any:
    """An attrs field holding a read-only float array, compared by value."""
    return attrs.field(converter=as_float_array, eq=attrs.cmp_using(eq=_array_eq), **kwargs)


def _as_matrix(value: Any) -> NDArray[np.float64]:
    array = np.array(value, dtype=np.float64)
    return as_float_array(array.reshape(0, 0) if array.size == 0 else np.atleast_2d(array))


def matrix_field() -> Any:
    """A read-only 2-D float array field (empty: shape (0, 0)), compared by value."""
    return attrs.field(converter=_as_matrix, eq=attrs.cmp_using(eq=_array_eq),
                       factory=lambda: np.empty((0, 0)))


@attrs.frozen
class Seed:
    """Where a coarse step's random numbers come from.

    Realization ``i`` draws from ``SeedSequence(entropy, spawn_key=spawn_key + (i,))``, so the
    numbers depend only on this record, never on the executor or on how work was split.
    """

    entropy: int
    spawn_key: tuple[int, ...] = attrs.field(converter=tuple)

    def realization(self, index: int) -> np.random.SeedSequence:
        return np.random.SeedSequence(self.entropy, spawn_key=(*self.spawn_key, index))


@attrs.frozen
class CoarseStep:
    """One evaluation of the coarse timestepper Phi_T(x, p) over an ensemble.

    Attributes:
        x, p, horizon: the input coarse state, parameter value and horizon T.
        mean: ensemble mean of the restricted states (the estimate of Phi_T(x, p)).
        stderr: standard error of ``mean`` (zeros for a deterministic model; NaN when a
            stochastic model ran a single realization).
        samples: per-realization restricted states, shape (realizations, m).
        seed: the random-number record that reproduces this step.
    """

    x: NDArray[np.float64] = array_field()
    p: float = attrs.field(converter=float)
    horizon: float = attrs.field(converter=float)
    mean: NDArray[np.float64] = array_field()
    stderr: NDArray[np.float64] = array_field()
    samples: NDArray[np.float64] = array_field()
    seed: Seed

    @property
    def realizations(self) -> int:
        return int(self.samples.shape[0])


def _complex_pairs(values: Any) -> NDArray[np.float64]:
    """Eigenvalues as an (n, 2) array of (real, imag): JSON-friendly and comparable."""
    array = np.asarray(values)
    if array.ndim == 2 and array.shape[1] == 2 and not np.iscomplexobj(array):
        return as_float_array(array)
    array = np.asarray(array, dtype=np.complex128).reshape(-1)
    return as_float_array(np.column_stack([array.real, array.imag]))


def _plain(value: Any) -> Any:
    """JSON-ready form of a field value (arrays as nested lists)."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    return value


class _Plain:
    """``to_dict``/``from_dict`` for flat attrs records whose fields are numbers and arrays."""

    def to_dict(self) -> dict[str, Any]:
        return {field.name: _plain(getattr(self, field.name)) for field in attrs.fields(type(self))}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Any:
        return cls(**data)


@attrs.frozen
class BranchPoint(_Plain):
    """A converged coarse steady state on the branch.

    Attributes:
        x, x_stderr: the coarse state and its standard error.
        p, p_stderr: the parameter value and its standard error.
        eigenvalues: (n, 2) array of (real, imag) parts of the eigenvalues mu of the coarse
            Jacobian of Phi_T there (discrete time; log(mu)/T is the continuous-time rate).
        stable: all |mu| < 1.
        coarse_steps: coarse timestep calls spent on this point (estimation included).
        step_size: the arclength step (scaled units) that led to it (0 for starting points).
        A, A_stderr, B, B_stderr: the coarse linearization the eigenvalues and the branch
            tangent come from (estimated at the point for deterministic models, at its
            predictor for stochastic ones); empty when unknown.
    """

    x: NDArray[np.float64] = array_field()
    x_stderr: NDArray[np.float64] = array_field()
    p: float = attrs.field(converter=float)
    p_stderr: float = attrs.field(converter=float)
    eigenvalues: NDArray[np.float64] = attrs.field(converter=_complex_pairs,
                                                   eq=attrs.cmp_using(eq=_array_eq))
    stable: bool = attrs.field(converter=bool)
    coarse_steps: int = attrs.field(converter=int)
    step_size: float = attrs.field(converter=float, default=0.0)
    A: NDArray[np.float64] = matrix_field()
    A_stderr: NDArray[np.float64] = matrix_field()
    B: NDArray[np.float64] = array_field(factory=lambda: np.empty(0))
    B_stderr: NDArray[np.float64] = array_field(factory=lambda: np.empty(0))

    @property
    def multipliers(self) -> NDArray[np.complex128]:
        return self.eigenvalues[:, 0] + 1j * self.eigenvalues[:, 1]


@attrs.frozen
class Fold(_Plain):
    """A turning point located between branch points ``after`` and ``after + 1``."""

    x: NDArray[np.float64] = array_field()
    p: float = attrs.field(converter=float)
    p_stderr: float = attrs.field(converter=float)
    after: int = attrs.field(converter=int, default=-1)


@attrs.frozen
class Branch:
    """A traced branch: its points in order, the folds on it and why the trace stopped."""

    model: str
    parameter: str
    points: tuple[BranchPoint, ...] = attrs.field(converter=tuple)
    folds: tuple[Fold, ...] = attrs.field(converter=tuple, default=())
    stop_reason: str = ""
    coarse_steps: int = attrs.field(converter=int, default=0)
    rejected_steps: int = attrs.field(converter=int, default=0)
    continuator: str = ""

    @property
    def x(self) -> NDArray[np.float64]:
        """(n, m) array of the points' states."""
        return np.array([pt.x for pt in self.points])

    @property
    def p(self) -> NDArray[np.float64]:
        return np.array([pt.p for pt in self.points])

    def to_dict(self) -> dict[str, Any]:
        return {"model": self.model, "parameter": self.parameter,
                "continuator": self.continuator,
                "points": [pt.to_dict() for pt in self.points],
                "folds": [fold.to_dict() for fold in self.folds],
                "stop_reason": self.stop_reason, "coarse_steps": self.coarse_steps,
                "rejected_steps": self.rejected_steps}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Branch:
        return cls(model=data["model"], parameter=data["parameter"],
                   continuator=data.get("continuator", ""),
                   points=[BranchPoint.from_dict(pt) for pt in data["points"]],
                   folds=[Fold.from_dict(f) for f in data.get("folds", [])],
                   stop_reason=data.get("stop_reason", ""),
                   coarse_steps=data.get("coarse_steps", 0),
                   rejected_steps=data.get("rejected_steps", 0))
