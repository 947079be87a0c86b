"""The component kinds, as structural types: timesteppers, estimators (and the linearizing
estimators a continuation uses), designers, detectors and continuators.

A component is any object with these attributes and methods; nothing needs to inherit from
anything (:class:`coarseframe.continuators.ArclengthContinuator` is a base class to reuse the
pseudo-arclength driver, not a requirement). Coarse states are always 1-D float arrays of length ``coarse_dim`` (m >= 1), never
bare floats; the bifurcation parameter ``p`` is a float.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from coarseframe.coarse import CoarseTimestepper
    from coarseframe.detect import DetectionContext
    from coarseframe.observe import Observer
    from coarseframe.results import CoarseStep, Design, Linearization, SpecialPoint

Vector = NDArray[np.float64]
MicroState = Any
"""Whatever a simulator evolves: an array, a lattice, a particle list. Opaque to the core."""


@runtime_checkable
class Timestepper(Protocol):
    """A microscopic simulator seen through lift, evolve and restrict.

    Attributes:
        coarse_names: one name per coarse variable, e.g. ``("theta",)``.
        coarse_bounds: ``(lo, hi)`` per coarse variable; states outside are refused.
        parameter: name of the bifurcation parameter ``p``.
        parameter_bounds: ``(lo, hi)`` accepted for ``p``.
        parameter_default: the model's configured value of ``p``.
        horizon: default reporting horizon ``T`` of one coarse step.
        stochastic: whether ``evolve`` consumes random numbers (ensembles are averaged).
        realizations: default ensemble size ``N_run`` (1 for deterministic models).

    Optional attributes, read where present: ``trace_range = (lo, hi)``, the parameter window
    ``coarseframe trace`` follows by default; ``reference_model``, the registry name of a
    deterministic timestepper (e.g. the mean-field limit) overlaid on figures;
    ``observable``, what tables and figures show of a many-variable state (``"max:T"``, see
    :mod:`coarseframe.observable`; the CLI's ``--observable`` overrides it);
    ``step_timeout``, seconds one coarse step (the whole ensemble) may take before it fails
    with :class:`~coarseframe.errors.SimulatorError` (None or absent: no limit, the default;
    the CLI's ``--timeout`` overrides it). Declare one when a step can hang or run away;
    with a timeout the ``"serial"`` executor runs the model in a worker process, the only
    place a hung compiled loop can be stopped (see :mod:`coarseframe.coarse`);
    ``run_realizations(x, p, horizon, seed, indices) -> (len(indices), m) array``, the
    restricted states of realizations ``indices`` of one coarse step in one call, for a
    simulator whose per-realization Python overhead matters (a compiled SSA of a few
    thousand events). Realization ``i`` must draw only from ``seed.realization(i)`` (a
    :class:`~coarseframe.results.Seed`; it may reimplement that SeedSequence in compiled
    code), so that results do not depend on how an executor splits the ensemble; with it,
    ``evolve`` serves only direct calls. ``evolve_counted(state, p, horizon, rng) -> (state,
    events)``, ``evolve`` that also says how many microscopic events (KMC or SSA events,
    say) it simulated: called in its place, its counts are summed per coarse step
    (:class:`~coarseframe.results.CoarseStep` ``events``, logged), per branch point and per
    branch, and reported as the work the trace cost (not with ``run_realizations``).
    A model whose box ``coarse_bounds`` holds states it refuses (coverages summing to more
    than 1, say) declares where to begin instead: ``start_state``, the state a trace simulates
    from by default (else the middle of the bounds), and ``reference_states``, the ``(x, p)``
    pairs a stochastic model is checked against its reference at (else a diagonal of the box).

    Bounds are a contract: declare the physically meaningful ``parameter_bounds`` (the
    framework refuses other values and stops a closed loop that leaves them), and
    ``restrict`` must return values inside ``coarse_bounds`` (within rounding), or the step
    fails naming the model.
    """

    coarse_names: tuple[str, ...]
    coarse_bounds: tuple[tuple[float, float], ...]
    parameter: str
    parameter_bounds: tuple[float, float]
    parameter_default: float
    horizon: float
    stochastic: bool
    realizations: int

    def lift(self, x: Vector, p: float, rng: np.random.Generator) -> MicroState:
        """Build a microscopic state consistent with the coarse state ``x``."""
        ...

    def evolve(self, state: MicroState, p: float, horizon: float,
               rng: np.random.Generator) -> MicroState:
        """Advance ``state`` by time ``horizon`` at parameter ``p``."""
        ...

    def restrict(self, state: MicroState) -> Vector:
        """Measure the coarse state (length ``len(coarse_names)``) of ``state``."""
        ...


@runtime_checkable
class Estimator(Protocol):
    """Extracts a coarse quantity (a steady state, a Jacobian, ...) from a coarse timestepper.

    Returns a result object (see :mod:`coarseframe.results`) carrying the estimate, its standard
    error and diagnostics.
    """

    def estimate(self, phi: CoarseTimestepper, x: Vector, p: float) -> Any:
        """Estimate at the coarse state ``x`` and parameter ``p``."""
        ...


@runtime_checkable
class Linearizer(Protocol):
    """An estimator of A = dPhi_T/dx and B = dPhi_T/dp: what a continuation linearizes with
    (chosen by name, ``--estimator NAME``)."""

    def linearize(self, phi: CoarseTimestepper, x: Vector, p: float, *,
                  base: CoarseStep | None = None) -> Linearization:
        """A (m, m) and B (m,) at (x, p) with standard errors; ``base`` is Phi_T(x, p) already
        computed (reuse its seed for common random numbers), not counted in ``coarse_steps``."""
        ...


@runtime_checkable
class Designer(Protocol):
    """Computes feedback gains ``K`` (``u = -K z``) for a discrete-time linear model."""

    def design(self, A: NDArray[np.float64], B: NDArray[np.float64]) -> Design:
        """Return a design result for ``z(k+1) = A z(k) + B u(k)``."""
        ...


@runtime_checkable
class Detector(Protocol):
    """Finds special points (folds, ...) on a branch as it is traced.

    The continuation calls :meth:`detect` after every accepted point; the context holds the
    points so far (each with its linearization and noise), the scaling the step control uses,
    and a way to solve for extra points (to refine a location). Return the special points
    located since the previous call, with their uncertainty; an empty sequence otherwise.
    A detector whose extra points show that the newest point lies on another branch says so
    by :meth:`~coarseframe.detect.DetectionContext.refute`; the continuation then rejects it
    (the point is not yet accepted while the detectors run) and retries a shorter step.
    """

    def detect(self, context: DetectionContext) -> Sequence[SpecialPoint]:
        """Special points between the last accepted point and the one before it."""
        ...


@runtime_checkable
class Continuator(Protocol):
    """Traces a branch of coarse steady states and returns a :class:`~coarseframe.results.Branch`.

    ``start`` is a :class:`~coarseframe.continuators.Start` (two known points, or a parameter
    value to simulate at) or None for the continuator's default; observers see every record.
    """

    def trace(self, phi: CoarseTimestepper, start: Any = None, *,
              observers: Sequence[Observer] = (), name: str | None = None) -> Any:
        """Follow the branch of ``phi``'s coarse fixed points."""
        ...
