"""Checks for plugin authors to call from their own pytest suites.

A stochastic timestepper is trusted when its coarse mean agrees with a deterministic reference
(its mean-field limit, an ODE) within ``sigmas`` standard errors, and when its standard error
shrinks as 1/sqrt(system size x realizations). Each check returns a report and raises
``AssertionError`` with a readable message when it fails::

    from coarseframe.testing import assert_consistent_with

    def test_kmc_matches_ode():
        assert_consistent_with(MyKMC(sites=10_000), MyODE(), [([0.3], 2.0), ([0.5], 4.0)])
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence

import attrs
import numpy as np
from numpy.typing import ArrayLike

from coarseframe.coarse import CoarseTimestepper
from coarseframe.protocols import Timestepper, Vector

Reference = Timestepper | Callable[[Vector, float], ArrayLike]


def assert_timestepper_conforms(model: object, x: ArrayLike, p: float) -> None:
    """``model`` has every attribute of the Timestepper protocol and lift/evolve/restrict
    round-trip a coarse state of the declared dimension."""
    members = (*Timestepper.__annotations__, "lift", "evolve", "restrict")
    assert isinstance(model, Timestepper), (
        f"{type(model).__name__} lacks Timestepper attributes: "
        + ", ".join(name for name in members if not hasattr(model, name)))
    dim = len(model.coarse_names)
    assert len(model.coarse_bounds) == dim, "coarse_bounds needs one (lo, hi) per coarse name"
    rng = np.random.default_rng(0)
    x = np.asarray(x, dtype=np.float64)
    state = model.lift(x, p, rng)
    lifted = np.asarray(model.restrict(state), dtype=np.float64)
    assert lifted.shape == (dim,), f"restrict() returned shape {lifted.shape}, expected ({dim},)"
    evolved = np.asarray(model.restrict(model.evolve(state, p, model.horizon, rng)))
    assert evolved.shape == (dim,) and np.all(np.isfinite(evolved)), (
        f"evolve() then restrict() gave {evolved!r}")


@attrs.frozen
class Agreement:
    """Stochastic mean versus reference at one (x, p)."""

    x: tuple[float, ...]
    p: float
    mean: tuple[float, ...]
    stderr: tuple[float, ...]
    reference: tuple[float, ...]

    @property
    def z_scores(self) -> tuple[float, ...]:
        return tuple(abs(m - r) / s if s > 0 else (0.0 if m == r else math.inf)
                     for m, s, r in zip(self.mean, self.stderr, self.reference, strict=True))


def _floats(values: ArrayLike) -> tuple[float, ...]:
    return tuple(float(v) for v in np.asarray(values).reshape(-1))


def _reference_map(reference: Reference) -> Callable[[Vector, float, float], Vector]:
    if isinstance(reference, Timestepper):
        phi = CoarseTimestepper(reference, executor="serial")
        return lambda x, p, horizon: phi(x, p, horizon=horizon).mean
    return lambda x, p, horizon: np.asarray(reference(x, p), dtype=np.float64).reshape(-1)


def assert_consistent_with(model: Timestepper, reference: Reference,
                           states: Iterable[tuple[ArrayLike, float]], *, sigmas: float = 4.5,
                           seed: int = 0, realizations: int | None = None,
                           executor: str = "auto") -> list[Agreement]:
    """Phi_T of ``model`` lies within ``sigmas`` standard errors of ``reference`` at each state.

    :param reference: a deterministic timestepper (run at ``model``'s horizon), or a function
        ``(x, p) -> Phi_T(x, p)`` at that horizon.
    :param states: ``(x, p)`` pairs to compare at.
    """
    reference_map = _reference_map(reference)
    report = []
    with CoarseTimestepper(model, seed=seed, realizations=realizations,
                           executor=executor) as phi:
        for x, p in states:
            step = phi(x, p)
            report.append(Agreement(_floats(step.x), step.p, _floats(step.mean),
                                    _floats(step.stderr),
                                    _floats(reference_map(step.x, step.p, step.horizon))))
    failures = [a for a in report if max(a.z_scores) > sigmas]
    assert not failures, "stochastic mean off the reference by more than " + (
        f"{sigmas} standard errors: " + "; ".join(
            f"x={a.x}, p={a.p}: mean {a.mean} ± {a.stderr} vs {a.reference} "
            f"({max(a.z_scores):.1f} sigma)" for a in failures))
    return report


@attrs.frozen
class Scaling:
    """Standard errors at two system sizes against the 1/sqrt(N N_run) law."""

    sizes: tuple[int, int]
    stderrs: tuple[float, float]
    ratio: float
    expected: float
    ratio_sigma: float


def assert_stderr_scaling(make_model: Callable[[int], Timestepper], sizes: Sequence[int],
                          x: ArrayLike, p: float, *, sigmas: float = 4.5, seed: int = 0,
                          realizations: int | None = None,
                          executor: str = "auto") -> Scaling:
    """The standard error scales as 1/sqrt(size): stderr(N1)/stderr(N2) = sqrt(N2/N1).

    The sample standard deviation of R realizations has relative error about
    1/sqrt(2(R-1)), so the log of the ratio of two of them has standard deviation
    1/sqrt(R-1); the check allows ``sigmas`` of it.

    :param make_model: builds the model at a given system size.
    :param sizes: two system sizes N1 < N2.
    """
    if len(sizes) != 2:
        raise ValueError(f"sizes must hold two system sizes, got {sizes!r}")
    errors = []
    for index, size in enumerate(sizes):
        with CoarseTimestepper(make_model(size), seed=seed + index, realizations=realizations,
                               executor=executor) as phi:
            step = phi(x, p)
            errors.append(float(step.stderr[0]))
            count = step.realizations
    ratio = errors[0] / errors[1]
    expected = math.sqrt(sizes[1] / sizes[0])
    log_sigma = 1.0 / math.sqrt(count - 1)
    result = Scaling((sizes[0], sizes[1]), (errors[0], errors[1]), ratio, expected,
                     ratio * log_sigma)
    assert abs(math.log(ratio / expected)) <= sigmas * log_sigma, (
        f"stderr ratio {ratio:.3f} between sizes {sizes[0]} and {sizes[1]} is off the "
        f"1/sqrt(N) law ({expected:.3f}) by more than {sigmas} sigma (log-sigma {log_sigma:.3f})")
    return result
