"""A trace described by plain data, and the one place that turns that data into a run.

:class:`TraceConfig` names the model, the continuator, their parameters, the start and the
seed: everything that determines a trace, so a log that holds it can redo the run (replay,
resume). :func:`run_trace` builds the components through the registry, announces the
configuration on the ``config`` topic, and traces.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from importlib import metadata
import json
from typing import Any

import attrs
import numpy as np

from coarseframe import serialize
from coarseframe.codim2 import CurveMap
from coarseframe.coarse import CoarseTimestepper
from coarseframe.continuators import Start
from coarseframe.errors import CoarseframeError, InputError
from coarseframe.observe import Broadcast, Observer
from coarseframe.params import accepted_parameters
from coarseframe.plugins import Kind, Registry
from coarseframe.results import Branch, Stop


def _versions(registry: Registry, names: Sequence[tuple[str, str]]) -> dict[str, str]:
    """Versions of coarseframe, the distributions providing the components, and numerics."""
    versions = {}
    for kind, name in names:
        component = registry.get(kind, name)
        if component.distribution:
            versions[component.distribution] = component.version or "unknown"
    for package in ("coarseframe", "numpy", "scipy", "control", "numba", "mcap"):
        try:
            versions[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            continue
    versions["blas"] = blas_kernels()
    return dict(sorted(versions.items()))


def blas_libraries() -> set[tuple[str, str, str]]:
    """(library, version, kernels) of each BLAS loaded (numpy's and scipy's), the kernels
    those it picked for this CPU: kernels round differently, so a replay is bit for bit only
    under the same ones."""
    import scipy.linalg  # noqa: F401  (loads scipy's BLAS too)
    from threadpoolctl import threadpool_info

    return {(str(lib.get("internal_api")), str(lib.get("version")),
             str(lib.get("architecture"))) for lib in threadpool_info()
            if lib.get("user_api") == "blas"}


def blas_kernels() -> str:
    """:func:`blas_libraries` in one line, as a log's provenance records it."""
    return "; ".join(sorted(" ".join(lib) for lib in blas_libraries()))


@attrs.frozen
class Choice:
    """A component chosen by registry name, with the parameters to build it with."""

    name: str
    params: Mapping[str, Any] = attrs.field(factory=dict, converter=dict)

    def build(self, registry: Registry, kind: Kind) -> Any:
        return registry.create(kind, self.name, **self.params)


def _optional_choices(value: Any) -> tuple[Choice, ...] | None:
    return None if value is None else tuple(value)


@attrs.frozen(kw_only=True, hash=False)
class TraceConfig:
    """Everything that determines a trace.

    Attributes:
        model, model_params: the timestepper's registry name and parameters.
        continuator, continuator_params: the continuator's registry name and parameters.
        estimator, designer, detectors: components the continuator is assembled from, by
            registry name (None: the continuator's own defaults); each is passed to the
            continuator as the parameter of that name.
        seed: root random seed (the run's entropy: always set, so the run can be redone).
        start: where the trace begins (None: the continuator's default).
        executor: how realizations run ("auto", "serial", "processes", "threads", "dask"). A
            Dask scheduler's address is not part of the config (it is given to
            :func:`run_trace`): where the realizations ran never changes a result, and a log
            resumes on any executor.
        curve: the run traces a two-parameter curve of the model (:mod:`coarseframe.codim2`):
            its timestepper is the curve's map Psi of the model, rebuilt from this, and its
            detectors (when ``detectors`` is None) the curve's own; None: the model itself.
        versions: package versions (provenance; not used to rebuild the run).
    """

    model: str
    model_params: Mapping[str, Any] = attrs.field(factory=dict, converter=dict)
    continuator: str = "feedback"
    continuator_params: Mapping[str, Any] = attrs.field(factory=dict, converter=dict)
    estimator: Choice | None = None
    designer: Choice | None = None
    detectors: tuple[Choice, ...] | None = attrs.field(default=None,
                                                       converter=_optional_choices)
    seed: int = attrs.field(factory=lambda: int(np.random.SeedSequence().entropy),
                            converter=int)
    start: Start | None = None
    executor: str = "auto"
    curve: CurveMap | None = None
    versions: Mapping[str, str] = attrs.field(factory=dict, converter=dict)

    def __hash__(self) -> int:
        """Hash of the canonical encoding: equal configs (dicts compared by value) hash equal."""
        return hash(json.dumps(serialize.to_jsonable(self), sort_keys=True))

    def components(self) -> list[tuple[Kind, str]]:
        """(kind, name) of every component the config names."""
        chosen: list[tuple[Kind, Choice | None]] = [("estimator", self.estimator),
                                                     ("designer", self.designer)]
        chosen += [("detector", d) for d in self.detectors or ()]
        return [("timestepper", self.model), ("continuator", self.continuator),
                *((kind, c.name) for kind, c in chosen if c is not None)]

    def with_versions(self, registry: Registry) -> TraceConfig:
        return attrs.evolve(self, versions=_versions(registry, self.components()))

    @property
    def name(self) -> str:
        """The traced branch's name: the model's, or its curve's (``folds of MODEL``)."""
        if self.curve is None:
            return self.model
        return f"{CurveMap.points_name(self.curve.kind)} of {self.model}"

    def build_model(self, registry: Registry) -> Any:
        """The timestepper the run steps: the plugin the config names, with its parameters,
        or the map of its curve."""
        model = registry.create("timestepper", self.model, **self.model_params)
        return model if self.curve is None else self.curve.build(model)

    def timestepper(self, registry: Registry, observers: Sequence[Observer] = (),
                    scheduler: str | None = None) -> CoarseTimestepper:
        model = self.build_model(registry)
        return CoarseTimestepper(model, seed=self.seed, executor=self.executor,
                                 scheduler=scheduler, observers=observers, name=self.model)

    def continuation(self, registry: Registry) -> Any:
        """The continuator, with the chosen components built through ``registry``."""
        parts: dict[str, Any] = {}
        if self.estimator is not None:
            parts["estimator"] = self.estimator.build(registry, "estimator")
        if self.designer is not None:
            parts["designer"] = self.designer.build(registry, "designer")
        if self.detectors is not None:
            parts["detectors"] = tuple(d.build(registry, "detector") for d in self.detectors)
        elif self.curve is not None:
            parts["detectors"] = self.build_model(registry).detectors()
        component = registry.get("continuator", self.continuator)
        accepted = accepted_parameters(component.factory)
        for part in parts:
            if part not in accepted:
                raise InputError(f"continuator {self.continuator!r} takes no {part}; its "
                                 f"parameters: {', '.join(accepted) or 'none'}")
        clash = sorted(set(parts) & set(self.continuator_params))
        if clash:
            raise InputError(f"{', '.join(clash)} given both as a component and as a "
                             "continuator option; give it once")
        return registry.create("continuator", self.continuator,
                               **{**self.continuator_params, **parts})


@attrs.frozen
class Command:
    """The command that made a log of several runs (``fold-curve``, ``hopf-curve``): its name
    and the arguments that decide which runs it makes, announced on the ``config`` topic
    before its first run, so that ``resume`` can redo the command (the runs the log holds
    replayed, the rest run).

    Attributes:
        name: the subcommand (``"fold-curve"``).
        arguments: its parsed arguments, outputs (``--out``, ``--json``, ``--plot``) left
            out.
    """

    name: str
    arguments: Mapping[str, Any] = attrs.field(factory=dict, converter=dict)


def run_trace(config: TraceConfig, *, registry: Registry | None = None,
              observers: Sequence[Observer] = (),
              phi: CoarseTimestepper | None = None, scheduler: str | None = None) -> Branch:
    """Build and run the trace ``config`` describes; observers see every record.

    :param phi: a coarse timestepper to use instead of the one the config describes (a
        replay serving recorded steps, for instance); it must match the config.
    :param scheduler: the address of a running Dask scheduler to run the realizations on
        (the config's executor is then ``"dask"``).
    """
    registry = registry or Registry()
    config = config.with_versions(registry)
    continuator = config.continuation(registry)
    own = phi is None
    phi = config.timestepper(registry, observers, scheduler) if own else phi
    broadcast = Broadcast(observers)
    try:
        broadcast.notify("config", config)
        try:
            return continuator.trace(phi, config.start, observers=observers, name=config.name)
        except CoarseframeError as exc:  # leave the reason in the log before it propagates
            broadcast.notify("error", Stop("error", f"{type(exc).__name__}: {exc}"))
            raise
        except KeyboardInterrupt:
            broadcast.notify("error", Stop("interrupted", "interrupted by the user"))
            raise
    finally:
        if own:
            phi.close()


def reference_parameters(registry: Registry, model: Any) -> dict[str, Any]:
    """The parameters to build ``model.reference_model`` with: every one the two models share
    (rate constants, horizon) except the bifurcation parameter and the ensemble size, so both
    describe the same system."""
    accepted = accepted_parameters(registry.get("timestepper", model.reference_model).factory)
    return {key: getattr(model, key) for key in accepted
            if hasattr(model, key) and key not in (model.parameter, "realizations")}


def reference_branch(branch: Branch, model: Any, registry: Registry) -> Branch | None:
    """The branch of ``model``'s mean-field reference (its optional ``reference_model``
    attribute names a deterministic timestepper), traced by Newton over the branch's range
    with every parameter the two models share; None without a reference.

    :raises CoarseframeError: the reference cannot be built or traced.
    """
    name = getattr(model, "reference_model", None)
    if name is None or not branch.points:
        return None
    config = TraceConfig(model=name, model_params=reference_parameters(registry, model),
                         continuator="newton",
                         continuator_params={"p_range": (min(branch.p), max(branch.p))},
                         seed=0)
    return run_trace(config, registry=registry)


def plot_with_reference(branch: Branch, model: Any, registry: Registry, path: str,
                        observable: str | None = None) -> None:
    """Write the bifurcation diagram of ``branch`` with the model's reference overlaid, as far
    as the reference could be traced: the figure of the branch the run traced matters more
    than its decoration, so a reference that fails or stops early gives a warning (logged),
    not an error, and the figure is written without it or with the part that was traced.

    :param observable: what of the state to plot (:mod:`coarseframe.observable`; default: the
        model's own ``observable``, else its first variable).
    :raises InputError: the branch has no points to plot, or no such observable.
    """
    import logging

    from coarseframe import plot
    from coarseframe.observable import Observable

    if not branch.points:
        raise InputError(f"--plot {path}: the branch has no points to plot")
    chosen = Observable.of_model(model, len(branch.points[0].x), observable) or 0
    log = logging.getLogger(__name__)
    name = getattr(model, "reference_model", None)
    try:
        reference = reference_branch(branch, model, registry)
    except Exception as exc:  # whatever goes wrong there, the run's own figure is written
        log.warning("%s: drawn without the %r reference curve: tracing it failed (%s: %s)",
                    path, name, type(exc).__name__, exc)
        reference = None
    if reference is not None and reference.stop_reason != "p_range":
        covered = (f"{min(reference.p):.6g} to {max(reference.p):.6g}" if reference.points
                   else "nothing")
        log.warning("%s: the %r reference curve is partial: its trace stopped (%s) after %d "
                    "point(s), covering %s of %s = %.6g to %.6g", path, name,
                    reference.stop_reason, len(reference.points), covered, branch.parameter,
                    min(branch.p), max(branch.p))
    names = getattr(model, "coarse_names", None)
    plot.save(plot.plot_branch(branch, observable=chosen, coarse_names=names,
                               reference=reference if reference and reference.points else None),
              path)
