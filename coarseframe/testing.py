"""Checks for plugin authors to call from their own pytest suites.

A stochastic timestepper is trusted when its coarse mean agrees with a deterministic reference
(its mean-field limit, an ODE) within ``sigmas`` standard errors, and when its standard error
shrinks as 1/sqrt(system size x realizations). Each check returns a report and raises
``AssertionError`` with a readable message when it fails::

    from coarseframe.testing import assert_consistent_with

    def test_kmc_matches_ode():
        assert_consistent_with(MyKMC(sites=10_000), MyODE(), [([0.3], 2.0), ([0.5], 4.0)])

:func:`check_reference_agreement` does the same for an installed model by registry name,
against the deterministic timestepper its ``reference_model`` attribute names; the pytest
plugin (:mod:`coarseframe.pytest_plugin`) runs it over every installed model.
"""

from __future__ import annotations

import math
import functools
import inspect
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import TYPE_CHECKING, Any

import attrs
import numpy as np
from numpy.typing import ArrayLike

from coarseframe.coarse import CoarseTimestepper
from coarseframe.protocols import Timestepper, Vector
from coarseframe.results import Seed

if TYPE_CHECKING:
    from coarseframe.plugins import Registry

Reference = Timestepper | Callable[[Vector, float], ArrayLike]
State = tuple[ArrayLike, float]


def assert_timestepper_conforms(model: object, x: ArrayLike, p: float) -> None:
    """``model`` has every attribute of the Timestepper protocol and lift/evolve/restrict
    round-trip a coarse state of the declared dimension (its ``evolve_counted``, if any,
    too, with a count of events; its ``run_realizations``, if any, gives each realization
    the same numbers however the ensemble is split)."""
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
    if hasattr(model, "evolve_counted"):
        counted, events = model.evolve_counted(model.lift(x, p, rng), p, model.horizon, rng)
        assert isinstance(events, int | np.integer) and events >= 0, (
            f"evolve_counted() must return (state, events), events a non-negative integer; "
            f"got events = {events!r}")
        assert np.asarray(model.restrict(counted)).shape == (dim,), (
            "evolve_counted()'s state does not restrict to the declared dimension")
    if hasattr(model, "run_realizations"):
        _assert_blocks_conform(model, x, p)


def _assert_blocks_conform(model: Any, x: Vector, p: float) -> None:
    """``run_realizations`` returns one finite row per realization, each a function of its
    own index alone: realizations 0..3 in one block equal them split in two interleaved."""
    seed = Seed(20240917, (0,))
    whole = np.asarray(model.run_realizations(x.copy(), p, model.horizon, seed, [0, 1, 2, 3]))
    dim = len(model.coarse_names)
    assert whole.shape == (4, dim) and np.all(np.isfinite(whole)), (
        f"run_realizations() of 4 realizations gave {whole!r}, not 4 rows of {dim} numbers")
    for part in ([0, 2], [1, 3]):
        rows = np.asarray(model.run_realizations(x.copy(), p, model.horizon, seed, part))
        assert np.array_equal(rows, whole[part]), (
            f"run_realizations() of realizations {part} differ from the same realizations run "
            "in one block: realization i must draw only from seed.realization(i)")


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


def _show(values: tuple[float, ...], digits: int = 6) -> str:
    """``(0.171292,)``: enough digits to read a difference of a few standard errors."""
    shown = ", ".join(f"{v:.{digits}g}" for v in values)
    return f"({shown},)" if len(values) == 1 else f"({shown})"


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
            f"x={_show(a.x)}, p={a.p:.6g}: mean {_show(a.mean)} ± {_show(a.stderr, 2)} vs "
            f"{_show(a.reference)} ({max(a.z_scores):.1f} sigma)" for a in failures))
    return report


@attrs.frozen
class StderrScaling:
    """Standard errors at two system sizes against the 1/sqrt(N N_run) law.

    ``ratio_sigma`` is the standard deviation of ``ratio`` (``ratio`` times that of its log).
    """

    sizes: tuple[int, int]
    stderrs: tuple[float, float]
    ratio: float
    expected: float
    ratio_sigma: float


def assert_stderr_scaling(make_model: Callable[[int], Timestepper], sizes: Sequence[int],
                          x: ArrayLike, p: float, *, sigmas: float = 4.5, seed: int = 0,
                          realizations: int | None = None,
                          executor: str = "auto") -> StderrScaling:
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
    result = StderrScaling((sizes[0], sizes[1]), (errors[0], errors[1]), ratio, expected,
                            ratio * log_sigma)
    assert abs(math.log(ratio / expected)) <= sigmas * log_sigma, (
        f"stderr ratio {ratio:.3f} between sizes {sizes[0]} and {sizes[1]} is off the "
        f"1/sqrt(N) law ({expected:.3f}) by more than {sigmas} sigma (log-sigma {log_sigma:.3f})")
    return result


# -- installed models against their reference_model --------------------------------------------

_MISSING = object()
DEFAULT_FRACTIONS = (0.25, 0.5, 0.75)
"""Where :func:`reference_states` puts its states: these fractions of the coarse bounds and of
the parameter's ``trace_range``, paired in order (a diagonal across the traced box)."""


def _declared(factory: Any, attribute: str, build: Callable[[], Any]) -> Any:
    """A timestepper's attribute, read off its class where it is a plain class attribute (no
    model is built just to list the installed ones), else off an instance ``build()`` gives."""
    value = inspect.getattr_static(factory, attribute, _MISSING) if inspect.isclass(factory) \
        else _MISSING
    if value is _MISSING or hasattr(value, "__get__"):
        value = getattr(build(), attribute, None)
    return value


def reference_pairs(registry: Registry,
                    params: Mapping[str, Mapping[str, Any]] | None = None
                    ) -> list[tuple[str, str | None]]:
    """(name, reference name) of every installed stochastic timestepper naming a
    ``reference_model``, sorted by name.

    A model whose attributes can only be read from an instance that cannot be built (with
    ``params[name]``) is listed with reference ``None``: its check then reports why.
    """
    params = params or {}
    pairs: list[tuple[str, str | None]] = []
    for name in registry.names("timestepper"):
        factory = registry.get("timestepper", name).factory
        build = functools.cache(functools.partial(registry.create, "timestepper", name,
                                                  **params.get(name, {})))
        try:
            stochastic = _declared(factory, "stochastic", build)
            reference = _declared(factory, "reference_model", build)
        except Exception:  # reported by the check itself, where it belongs to one test
            pairs.append((name, None))
            continue
        if stochastic and reference is not None:
            pairs.append((name, str(reference)))
    return pairs


def reference_states(model: Timestepper,
                     fractions: Sequence[float] = DEFAULT_FRACTIONS) -> list[State]:
    """States to compare a model with its reference at when none are given.

    A model's optional ``reference_states`` attribute ((x, p) pairs) is used as it is (for a
    model whose box holds states it refuses, e.g. coverages that must sum to at most 1).
    Otherwise state k has every coarse variable at ``fractions[k]`` of its bounds and p at the
    same fraction of the model's ``trace_range`` (the window ``coarseframe trace`` follows), or
    at ``parameter_default`` when the model declares no range: a diagonal across the box a
    trace explores, away from the edges where a lattice model's boundary effects live.
    """
    declared = getattr(model, "reference_states", None)
    if declared is not None:
        return [([float(v) for v in x], float(p)) for x, p in declared]
    box = [(float(lo), float(hi)) for lo, hi in model.coarse_bounds]
    unbounded = [name for name, (lo, hi) in zip(model.coarse_names, box, strict=True)
                 if not (math.isfinite(lo) and math.isfinite(hi))]
    if unbounded:
        raise ValueError(f"{type(model).__name__}: cannot choose states for "
                         f"{', '.join(unbounded)} (unbounded coarse_bounds); pass states=")
    window = getattr(model, "trace_range", None)
    states: list[State] = []
    for fraction in fractions:
        x = [lo + fraction * (hi - lo) for lo, hi in box]
        if window is None:
            p = float(model.parameter_default)
        else:
            p = float(window[0]) + fraction * (float(window[1]) - float(window[0]))
        states.append((x, p))
    return states


def reference_for(registry: Registry, model: Timestepper) -> Timestepper:
    """The deterministic timestepper ``model.reference_model`` names, built with every
    parameter the two share (rate constants, horizon) except the bifurcation parameter, so
    both describe the same system."""
    from coarseframe.run import reference_parameters  # deferred: the run machinery is heavy

    name = getattr(model, "reference_model", None)
    if name is None:
        raise ValueError(f"{type(model).__name__} names no reference_model")
    return registry.create("timestepper", name, **reference_parameters(registry, model))


def check_reference_agreement(registry: Registry, name: str,
                              states: Iterable[State] | None = None, *, sigmas: float = 4.5,
                              seed: int = 0, params: Mapping[str, Any] | None = None,
                              realizations: int | None = None,
                              executor: str = "serial") -> list[Agreement]:
    """The installed stochastic timestepper ``name`` agrees with its ``reference_model``.

    Builds ``name`` with ``params`` (pass a small system size: the check's cost is a few
    coarse steps), builds the reference with the parameters they share, and runs
    :func:`assert_consistent_with` at ``states`` (default :func:`reference_states`). The
    message of a failure names both models and the parameters.

    :param executor: ``"serial"`` by default: at test sizes a process pool costs more than it
        saves, and the numbers do not depend on it.
    """
    params = dict(params or {})
    model = registry.create("timestepper", name, **params)
    reference = reference_for(registry, model)
    chosen = reference_states(model) if states is None else list(states)
    try:
        return assert_consistent_with(model, reference, chosen, sigmas=sigmas, seed=seed,
                                      realizations=realizations, executor=executor)
    except AssertionError as exc:
        settings = ", ".join(f"{k}={v!r}" for k, v in params.items()) or "defaults"
        raise AssertionError(f"timestepper {name!r} ({settings}, seed {seed}) against its "
                             f"reference_model {model.reference_model!r}: {exc}") from None
