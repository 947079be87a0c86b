"""What a coarse state is shown as in tables and figures: one number per point.

A discretized profile has tens to thousands of coarse variables; its diagram plots one
observable against the parameter. An observable is a variable, by name (``theta``,
``x2[25]``) or index (``3``), or a summary of the variables: ``max``, ``min``, ``mean`` or
``norm`` (Euclidean), optionally of those whose names start with a prefix (``max:x2``, the
hottest point of a profile whose temperatures are ``x2[1]``, ``x2[2]``, ...). Its standard error
is the point's covariance propagated through the observable's gradient (for ``max`` and
``min``, the gradient of the variable where the extreme lies).

A model may name its own default with the optional attribute ``observable``.
"""

from __future__ import annotations

from collections.abc import Sequence

import attrs
import numpy as np
from numpy.typing import ArrayLike, NDArray

from coarseframe.errors import InputError

SUMMARIES = ("max", "min", "mean", "norm")

Vector = NDArray[np.float64]


def default_names(dim: int) -> tuple[str, ...]:
    """Names for the variables of a model that is not at hand: ``x``, or ``x[0]``, ``x[1]``..."""
    return ("x",) if dim == 1 else tuple(f"x[{i}]" for i in range(dim))


@attrs.frozen
class Observable:
    """One number of a coarse state (see the module docstring); build it with :meth:`parse`.

    Attributes:
        label: how axes and table headers name it.
        indices: the variables it reads.
        summary: one of :data:`SUMMARIES`, or None for a single variable.
    """

    label: str
    indices: tuple[int, ...]
    summary: str | None = None

    @classmethod
    def parse(cls, text: str | int, names: Sequence[str]) -> Observable:
        """The observable ``text`` names among the variables ``names``.

        :raises InputError: naming what was given and what is accepted.
        """
        names = tuple(names)
        if isinstance(text, int) or str(text).strip().isdigit():
            index = int(text)
            if not 0 <= index < len(names):
                raise InputError(f"observable {text!r}: a variable index must be in "
                                 f"[0, {len(names) - 1}]")
            return cls(names[index], (index,))
        text = str(text).strip()
        if text in names:
            return cls(text, (names.index(text),))
        summary, _, prefix = text.partition(":")
        if summary in SUMMARIES:
            indices = tuple(i for i, name in enumerate(names) if name.startswith(prefix))
            if not indices:
                raise InputError(f"observable {text!r}: no variable's name starts with "
                                 f"{prefix!r} ({_listed(names)})")
            label = f"{summary} {prefix}" if prefix else summary
            return cls(label, indices, summary)
        raise InputError(f"observable {text!r}: give a variable ({_listed(names)}), its index, "
                         f"or {', '.join(SUMMARIES)}, optionally as SUMMARY:PREFIX")

    @classmethod
    def of_model(cls, model: object, dim: int,
                 text: str | int | None = None) -> Observable | None:
        """``text`` among ``model``'s variables, or the model's own ``observable`` when None
        (None if it has none); a model that is not at hand (None) or does not match ``dim``
        has the :func:`default_names`."""
        names = tuple(getattr(model, "coarse_names", ()))
        if len(names) != dim:
            names = default_names(dim)
        chosen = text if text is not None else getattr(model, "observable", None)
        return None if chosen is None else cls.parse(chosen, names)

    def gradient(self, x: ArrayLike) -> Vector:
        """d(observable)/dx at the state x."""
        x = np.asarray(x, dtype=np.float64)
        picked = x[list(self.indices)]
        weights = np.zeros(len(self.indices))
        if self.summary is None or self.summary in ("max", "min"):
            weights[int(np.argmax(picked) if self.summary != "min" else np.argmin(picked))] = 1
        elif self.summary == "mean":
            weights[:] = 1 / len(self.indices)
        else:
            size = float(np.linalg.norm(picked))
            weights = picked / size if size > 0 else weights
        full = np.zeros_like(x)
        full[list(self.indices)] = weights
        return full

    def value(self, x: ArrayLike) -> float:
        x = np.asarray(x, dtype=np.float64)
        picked = x[list(self.indices)]
        if self.summary == "norm":
            return float(np.linalg.norm(picked))
        if self.summary == "mean":
            return float(np.mean(picked))
        return float(np.min(picked) if self.summary == "min" else np.max(picked))

    def stderr(self, x: ArrayLike, x_stderr: ArrayLike,
               covariance: ArrayLike | None = None) -> float:
        """The observable's standard error at x, from the state's (m, m) ``covariance`` when
        given (the block of a point's joint covariance), else from independent x_stderr."""
        g = self.gradient(x)
        if covariance is not None and np.shape(covariance)[:1] == g.shape:
            return float(np.sqrt(max(g @ np.asarray(covariance) @ g, 0.0)))
        return float(np.sqrt(np.sum((g * np.asarray(x_stderr)) ** 2)))


def _listed(names: Sequence[str], shown: int = 6) -> str:
    if len(names) <= shown:
        return "variables: " + ", ".join(names)
    return f"{len(names)} variables: {', '.join(names[:3])}, ..., {names[-1]}"
