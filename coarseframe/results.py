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
