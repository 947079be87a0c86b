"""Result value types shared across stages: small frozen attrs classes, compared by value.

Arrays inside results compare with :func:`numpy.array_equal` (NaNs equal), so a result read
back from a log equals the live one.
"""

from __future__ import annotations

import math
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


def as_pairs(values: Any) -> NDArray[np.float64]:
    """Complex numbers as an (n, 2) float array of (real, imag) rows: JSON-friendly and
    comparable (an (n, 2) real array is taken as already converted)."""
    array = np.asarray(values)
    if array.ndim == 2 and array.shape[1] == 2 and not np.iscomplexobj(array):
        return as_float_array(array)
    array = np.asarray(array, dtype=np.complex128).reshape(-1)
    return as_float_array(np.column_stack([array.real, array.imag]))


def from_pairs(pairs: Any) -> NDArray[np.complex128]:
    """The complex numbers of an (n, 2) array of (real, imag) rows."""
    pairs = np.asarray(pairs, dtype=np.float64).reshape(-1, 2)
    return pairs[:, 0] + 1j * pairs[:, 1]


def pairs_field(**kwargs: Any) -> Any:
    """An attrs field holding complex numbers as (real, imag) rows, compared by value."""
    return attrs.field(converter=as_pairs, eq=attrs.cmp_using(eq=_array_eq), **kwargs)


def _to_float(value: Any) -> float:
    return math.nan if value is None else float(value)


def _same_float(a: float, b: float) -> bool:
    return a == b or (math.isnan(a) and math.isnan(b))


def float_field(**kwargs: Any) -> Any:
    """An attrs field holding a float; NaN equals NaN (a record read back from a log equals the
    live one) and None (NaN in plain JSON) reads back as NaN."""
    return attrs.field(converter=_to_float, eq=attrs.cmp_using(eq=_same_float), **kwargs)


def plain(value: Any) -> Any:
    """``value`` in JSON types: records become dicts, arrays lists, NaN and inf ``None``."""
    if attrs.has(type(value)):
        return {field.name: plain(getattr(value, field.name))
                for field in attrs.fields(type(value))}
    if isinstance(value, np.ndarray):
        return plain(value.tolist())
    if isinstance(value, list | tuple):
        return [plain(item) for item in value]
    if isinstance(value, dict):
        return {str(key): plain(item) for key, item in value.items()}
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        number = float(value)
        return number if math.isfinite(number) else None
    return value


class Record:
    """``to_dict()`` (plain JSON types, :func:`plain`) and ``from_dict()`` for result records."""

    __slots__ = ()

    def to_dict(self) -> dict[str, Any]:
        return plain(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Any:
        return cls(**data)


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
    p: float = float_field()
    horizon: float = float_field()
    mean: NDArray[np.float64] = array_field()
    stderr: NDArray[np.float64] = array_field()
    samples: NDArray[np.float64] = array_field()
    seed: Seed

    @property
    def realizations(self) -> int:
        return int(self.samples.shape[0])


@attrs.frozen
class BranchPoint(Record):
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
        covariance: joint covariance of (x, p), physical units; empty when unknown.
    """

    x: NDArray[np.float64] = array_field()
    x_stderr: NDArray[np.float64] = array_field()
    p: float = float_field()
    p_stderr: float = float_field()
    eigenvalues: NDArray[np.float64] = pairs_field()
    stable: bool = attrs.field(converter=bool)
    coarse_steps: int = attrs.field(converter=int)
    step_size: float = float_field(default=0.0)
    A: NDArray[np.float64] = matrix_field()
    A_stderr: NDArray[np.float64] = matrix_field()
    B: NDArray[np.float64] = array_field(factory=lambda: np.empty(0))
    B_stderr: NDArray[np.float64] = array_field(factory=lambda: np.empty(0))
    covariance: NDArray[np.float64] = matrix_field()

    @property
    def z_covariance(self) -> NDArray[np.float64]:
        """(m+1, m+1) covariance of (x, p): the errors of x and p are correlated (they lie
        along one direction of the augmented model), so use this, not x_stderr and p_stderr
        alone, to propagate them; diagonal from the stderrs where it was not recorded."""
        if self.covariance.size:
            return self.covariance
        return np.diag(np.append(self.x_stderr, self.p_stderr) ** 2)

    @property
    def multipliers(self) -> NDArray[np.complex128]:
        return from_pairs(self.eigenvalues)


@attrs.frozen
class Fold(Record):
    """A turning point located between branch points ``after`` and ``after + 1``."""

    x: NDArray[np.float64] = array_field()
    p: float = float_field()
    p_stderr: float = float_field()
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
        """The branch in plain JSON types (the schema of ``coarseframe trace --json``)."""
        return plain(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Branch:
        return cls(model=data["model"], parameter=data["parameter"],
                   continuator=data.get("continuator", ""),
                   points=[BranchPoint.from_dict(pt) for pt in data["points"]],
                   folds=[Fold.from_dict(f) for f in data.get("folds", [])],
                   stop_reason=data.get("stop_reason", ""),
                   coarse_steps=data.get("coarse_steps", 0),
                   rejected_steps=data.get("rejected_steps", 0))
