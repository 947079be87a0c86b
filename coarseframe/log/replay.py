"""Replay and resume: a trace redone from its log, with a timestepper serving the recorded steps.

Everything a trace decides follows from its configuration and the outputs of its coarse
timestepper. :class:`ReplayTimestepper` serves the log's recorded coarse steps, in order, to
the same continuation code that ran live, after checking that each request (x, p, horizon,
seed) is exactly the one recorded: so a replay recomputes every estimate, design, closed-loop
iteration, branch point, fold and the stop bit for bit, without running the simulator, and
a changed algorithm shows up as the first coarse step where the requests part.

:func:`resume` continues a killed run: it replays what the log recorded and, when the
recorded steps run out, lets the same timestepper simulate. Seeds come from the
timestepper's call counter, so the live part draws exactly the random numbers the
uninterrupted run would have, and the resumed branch equals the uninterrupted one.

:func:`redesign` re-runs a designer on the augmented models a feedback trace recorded.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import attrs
import numpy as np
from numpy.typing import NDArray

from coarseframe.coarse import CoarseTimestepper
from coarseframe.errors import (
    CoarseframeError,
    ControllabilityError,
    InputError,
    LeftBounds,
    SimulatorError,
    check_range,
)
from coarseframe.log.format import LogError
from coarseframe.log.reader import RunLog, read_log
from coarseframe.log.recorder import Recorder
from coarseframe.log.show import final_stop, rebuild_branch, split_runs, trace_config
from coarseframe.observe import TOPICS, Collect, Observer
from coarseframe.plugins import Registry
from coarseframe.protocols import Designer, Timestepper, Vector
from coarseframe.results import (
    Branch,
    BranchPoint,
    CoarseStep,
    Design,
    FailedStep,
    Seed,
    SpecialPoint,
    StepDecision,
    Stop,
)
from coarseframe.run import TraceConfig, blas_kernels, run_trace

LogSource = str | os.PathLike[str] | RunLog
"""A log file, or a log already read with :func:`~coarseframe.log.read_log`."""


def _read(source: LogSource) -> RunLog:
    return source if isinstance(source, RunLog) else read_log(source)


def _differences(step: CoarseStep | FailedStep, x: Vector, p: float, horizon: float,
                 seed: Seed) -> list[str]:
    """What differs between a recorded call and a request, as 'name requested/recorded'."""
    wanted = {"x": x.tolist(), "p": p, "horizon": horizon,
              "seed": (seed.entropy, seed.spawn_key)}
    recorded = {"x": step.x.tolist(), "p": step.p, "horizon": step.horizon,
                "seed": (step.seed.entropy, step.seed.spawn_key)}
    return [f"{name} = {wanted[name]!r} requested, {recorded[name]!r} recorded"
            for name in wanted if wanted[name] != recorded[name]]


class ReplayTimestepper(CoarseTimestepper):
    """A coarse timestepper that serves recorded coarse steps instead of simulating.

    Call ``n`` must ask for exactly recorded step ``n`` (same x, p, horizon and seed), and gets
    its recorded samples, from which mean and standard error are recomputed as live; a call
    recorded as failed (:class:`~coarseframe.results.FailedStep`) raises its
    :class:`SimulatorError` again. The model's lift, evolve and restrict are never called
    while recorded steps last; after that, ``live=True`` simulates (resume), a recorded
    simulator ``failure`` is raised again (the run ended on it), and otherwise the replay
    stops with :class:`LogError`.

    :param model: the run's plugin timestepper (its metadata: names, bounds, ensemble size).
    :param steps: the recorded coarse steps, in call order.
    :param failed: the recorded failed calls.
    :param live: simulate once the recorded steps run out.
    :param failure: the message of the simulator failure the recorded run ended on (logs
        from before failed calls were recorded).
    :param interrupted: the log ends before its run did (said in the error when steps run out).
    :param kwargs: as for :class:`CoarseTimestepper`; the executor is only used when live.
    """

    def __init__(self, model: Timestepper, steps: Sequence[CoarseStep],
                 failed: Sequence[FailedStep] = (), *, live: bool = False,
                 failure: str | None = None, interrupted: bool = False, **kwargs: Any) -> None:
        if not live:
            kwargs["executor"] = "serial"
            kwargs.pop("scheduler", None)
        super().__init__(model, **kwargs)
        self.recorded = tuple(steps)
        self.failed = {f.call: f for f in failed}
        self.live = live
        self.failure = failure
        self.interrupted = interrupted
        self.served = 0
        """Recorded steps served so far."""
        self.simulated = 0
        """Steps simulated after the recorded ones ran out."""

    def _run(self, x: Vector, p: float, horizon: float, seed: Seed, count: int
             ) -> tuple[NDArray[np.float64], int]:
        if self.calls in self.failed:
            failed = self.failed[self.calls]
            problems = _differences(failed, x, p, horizon, seed)
            if problems:
                raise LogError(f"replay diverged at failed call {self.calls}: "
                               + "; ".join(problems))
            raise (LeftBounds if failed.left_bounds else SimulatorError)(failed.message)
        if self.served < len(self.recorded):
            step = self.recorded[self.served]
            problems = _differences(step, x, p, horizon, seed)
            if step.samples.shape != (count, self.dim):
                problems.append(f"samples of shape {step.samples.shape} recorded, "
                                f"{(count, self.dim)} expected")
            if problems:
                raise LogError(f"replay diverged at coarse step {self.served + 1}: "
                               + "; ".join(problems))
            self.served += 1
            return np.array(step.samples), step.events
        if self.live:
            self.simulated += 1
            return super()._run(x, p, horizon, seed, count)
        if self.failure is not None:
            raise SimulatorError(self.failure)
        if self.interrupted:
            raise LogError(f"the log ends after {len(self.recorded)} coarse step(s), before its "
                           "run did: replay redoes only what was recorded; resume continues "
                           "the run")
        raise LogError(f"replay diverged at coarse step {self.served + 1}: the run asks for "
                       f"more coarse steps than the {len(self.recorded)} the log recorded")

    def check_exhausted(self) -> None:
        """Raise :class:`LogError` if the run ended before using every recorded step."""
        if self.served < len(self.recorded):
            raise LogError(f"replay diverged: the run finished after {self.served} of the "
                           f"{len(self.recorded)} coarse steps the log recorded")


def _failure(run_log: RunLog) -> str | None:
    """The simulator failure a run ended on, if its log says so."""
    failures = [r.message for r in run_log.records("error")
                if isinstance(r, Stop) and r.reason == "simulator_error"]
    return failures[-1] if failures else None


def replay_timestepper(run_log: RunLog, *, live: bool = False,
                       registry: Registry | None = None, observers: Sequence[Observer] = (),
                       executor: str | None = None,
                       scheduler: str | None = None) -> ReplayTimestepper:
    """A :class:`ReplayTimestepper` for the trace a log recorded (the model is built from the
    log's configuration, for its metadata only); when live, its realizations run on
    ``executor`` (None: the log's) or the Dask cluster at ``scheduler``."""
    config = trace_config(run_log)
    model = config.build_model(registry or Registry())
    return ReplayTimestepper(model, run_log.records("coarse_step"),
                             run_log.records("failed_step"), live=live,
                             failure=_failure(run_log), interrupted=final_stop(run_log) is None,
                             seed=config.seed, executor=executor or config.executor,
                             scheduler=scheduler, observers=observers,
                             name=config.model)


def _rerun(run_log: RunLog, phi: ReplayTimestepper, registry: Registry,
           observers: Sequence[Observer], config: TraceConfig | None = None) -> Branch:
    config = config or trace_config(run_log)
    try:
        branch = run_trace(config, registry=registry, observers=observers, phi=phi)
        phi.check_exhausted()
    except LogError as exc:
        written, here = config.versions.get("blas"), blas_kernels()
        if "diverged" not in str(exc) or written in (None, here):
            raise
        raise LogError(f"{exc} (the log was written under BLAS {written}, this machine runs "
                       f"{here}: kernels round differently, and a trace's solves near a fold "
                       "amplify that; replay on a machine with the log's kernels, e.g. "
                       "OPENBLAS_CORETYPE set to them, where the CPU can run them)") from exc
    return branch


def replay(source: LogSource, *, registry: Registry | None = None,
           observers: Sequence[Observer] = ()) -> Branch:
    """Redo a finished trace from its log alone, without simulating; returns its branch.

    ``observers`` see every record of the replayed run, as they would have seen the live one.

    :raises LogError: the log is unreadable or not a trace's; the replay diverged from the
        log (the continuation code asks for a coarse step other than the one recorded, or for
        more or fewer of them); the log ends before its run did (use :func:`resume`).
    """
    run_log = _read(source)
    registry = registry or Registry()
    with replay_timestepper(run_log, registry=registry, observers=observers) as phi:
        return _rerun(run_log, phi, registry, observers)


@attrs.frozen
class ReplayReport:
    """How a replay compares with the log it replayed.

    Attributes:
        path: the log.
        branch: the replayed branch.
        recorded, replayed: records per topic in the log and in the replay.
        mismatches: one line per topic whose records differ (empty: every record identical).
    """

    path: str
    branch: Branch
    recorded: dict[str, int]
    replayed: dict[str, int]
    mismatches: tuple[str, ...] = attrs.field(converter=tuple)

    @property
    def matched(self) -> bool:
        return not self.mismatches


def comparable(record: Any) -> Any:
    """Package versions are provenance of the machine, not a decision: left out."""
    return attrs.evolve(record, versions={}) if isinstance(record, TraceConfig) else record


def _counted(new: BranchPoint | Branch, old: BranchPoint | Branch) -> dict[str, int]:
    """``new``'s realization-runs and events, each 0 where ``old`` did not count it."""
    return {name: getattr(new, name) if getattr(old, name) else 0
            for name in ("realization_runs", "events")}


def as_recorded(new: Any, old: Any) -> Any:
    """``new`` without what ``old`` could not record, so that a replay's is not compared
    against it: format-1 logs have no special point ``x_stderr`` (NaN once read), and logs
    written before realization-runs (or events) were counted have none for points and
    branches (0)."""
    if isinstance(new, SpecialPoint) and isinstance(old, SpecialPoint) and \
            old.x_stderr.size and np.all(np.isnan(old.x_stderr)):
        return attrs.evolve(new, x_stderr=old.x_stderr)
    if isinstance(new, BranchPoint) and isinstance(old, BranchPoint):
        return attrs.evolve(new, **_counted(new, old))
    if isinstance(new, StepDecision) and isinstance(old, StepDecision) and \
            new.point is not None and old.point is not None:
        return attrs.evolve(new, point=as_recorded(new.point, old.point))
    if isinstance(new, Branch) and isinstance(old, Branch):
        return attrs.evolve(
            new, special_points=_each_as_recorded(new.special_points, old.special_points),
            points=_each_as_recorded(new.points, old.points), **_counted(new, old))
    if isinstance(new, Stop) and isinstance(old, Stop) and new.branch is not None:
        return attrs.evolve(new, branch=as_recorded(new.branch, old.branch))
    return new


def _each_as_recorded(new: Sequence[Any], old: Sequence[Any]) -> Sequence[Any]:
    """:func:`as_recorded` item by item where the two have as many items (else ``new``)."""
    if len(new) != len(old):
        return new
    return [as_recorded(n, o) for n, o in zip(new, old, strict=True)]


def mismatch(topic: str, recorded: Sequence[Any], replayed: Sequence[Any]) -> str | None:
    """How a topic's replayed records differ from the recorded ones (None: they do not)."""
    recorded = [comparable(r) for r in recorded]
    replayed = [comparable(r) for r in replayed]
    for number, (old, new) in enumerate(zip(recorded, replayed, strict=False), start=1):
        if old != as_recorded(new, old):
            return f"{topic}: record {number} differs ({type(old).__name__})"
    if len(recorded) != len(replayed):
        return f"{topic}: {len(recorded)} record(s) recorded, {len(replayed)} replayed"
    return None


def _ended_on(run_log: RunLog, exc: CoarseframeError) -> bool:
    """Whether a run's log ends on ``exc``: the error its run raised (recorded on
    ``error``, a fold sweep's local trace whose start failed), not a stop."""
    raised = [r.message for r in run_log.records("error")
              if isinstance(r, Stop) and r.reason == "error"]
    return final_stop(run_log) is None and raised[-1:] == [f"{type(exc).__name__}: {exc}"]


def check_replay(source: LogSource, *, registry: Registry | None = None,
                 observers: Sequence[Observer] = ()) -> ReplayReport:
    """Replay a finished trace and compare every replayed record with the recorded one; a
    run that ended on an error (its log's last ``error`` record, no stop) must raise it
    again, and its report's branch is the one it had then, stop reason ``"error"``.
    ``observers`` see the replayed records too.

    :raises LogError: as :func:`replay`.
    """
    run_log = _read(source)
    keep = Collect()
    try:
        branch = replay(run_log, registry=registry, observers=[keep, *observers])
    except LogError:
        raise
    except CoarseframeError as exc:
        if not _ended_on(run_log, exc):
            raise
        branch = attrs.evolve(rebuild_branch(run_log, registry=registry), stop_reason="error")
    recorded = {topic: [e.record for e in run_log.entries if e.topic == topic]
                for topic in TOPICS}
    replayed = {topic: [r for t, r in keep.records if t == topic] for topic in TOPICS}
    mismatches = [m for topic in TOPICS
                  if (m := mismatch(topic, recorded[topic], replayed[topic])) is not None]
    return ReplayReport(path=run_log.path, branch=branch,
                        recorded={t: len(r) for t, r in recorded.items() if r},
                        replayed={t: len(r) for t, r in replayed.items() if r},
                        mismatches=mismatches)


def check_replays(source: LogSource, *, registry: Registry | None = None
                  ) -> tuple[ReplayReport, ...]:
    """:func:`check_replay` for each run of a log (one report per run, in order: a
    two-parameter command's log holds its trace and its curves).

    :raises LogError: as :func:`replay`, for the first run that fails.
    """
    runs = split_runs(_read(source))
    reports = []
    for number, run in enumerate(runs, start=1):
        try:
            reports.append(check_replay(run, registry=registry))
        except LogError as exc:
            if len(runs) == 1:
                raise
            raise LogError(f"run {number} of {len(runs)}: {exc}") from None
    return tuple(reports)


def _same_file(a: Path, b: Path) -> bool:
    return a.resolve() == b.resolve() or (a.exists() and b.exists() and os.path.samefile(a, b))


def resume(source: LogSource, out: str | os.PathLike[str] | Recorder, *,
           registry: Registry | None = None, observers: Sequence[Observer] = (),
           executor: str | None = None, scheduler: str | None = None,
           max_points: int | None = None) -> Branch:
    """Continue an interrupted trace from its log, writing the whole run to the log ``out``
    (a path, or a :class:`Recorder` made with the options wanted; it is closed at the end).

    The recorded coarse steps are replayed, then the run goes on simulating with the seeds
    the uninterrupted run would have drawn, so the branch equals the uninterrupted run's. A
    finished run's log resumes to its branch without simulating. ``out`` holds every record
    of the resumed run (the replayed ones and the new ones), as a log of an uninterrupted
    run would.

    The simulated part runs on ``executor`` (None: the one the log's run used) or on the
    Dask cluster at ``scheduler``; neither changes a result.

    :param max_points: continue the run to this many points (a run that stopped at its
        ``max_points`` goes on): the resumed run is the uninterrupted run of the log's
        configuration with this ``max_points``, which ``out``'s configuration says.
    :raises LogError: the log is unreadable or not a trace's, the replay diverged from it,
        or ``out`` is the log itself.
    :raises InputError: ``max_points`` out of range, or fewer than the log's run reached.
    """
    run_log = _read(source)
    target = out.path if isinstance(out, Recorder) else Path(out)
    check_target(run_log, target)
    config = trace_config(run_log)  # refused before the new log is created
    if max_points is not None:
        config = with_max_points(config, max_points)
        check_max_points(run_log, max_points)
    with out if isinstance(out, Recorder) else Recorder(out) as recorder:
        return resume_run(run_log, [*observers, recorder], registry=registry,
                          executor=executor, scheduler=scheduler, config=config)


def with_max_points(config: TraceConfig, max_points: int) -> TraceConfig:
    """``config`` with the continuator's ``max_points`` (checked against its range)."""
    check_range("max_points", max_points, 3, math.inf)
    return attrs.evolve(config, continuator_params={**config.continuator_params,
                                                    "max_points": max_points})


def check_max_points(run_log: RunLog, max_points: int) -> None:
    """Refuse to resume a run to fewer points than its log holds (an InputError)."""
    reached = sum(1 for r in run_log.records("branch_point") if getattr(r, "accepted", False))
    if max_points < reached:
        raise InputError(f"max_points = {max_points}: the log's run already holds {reached} "
                         f"points; give {reached} or more")


def without_max_points(config: TraceConfig) -> TraceConfig:
    """``config`` as :func:`comparable` compares it, ``max_points`` left out (what a resume
    to more points may change)."""
    params = {k: v for k, v in config.continuator_params.items() if k != "max_points"}
    return comparable(attrs.evolve(config, continuator_params=params))


def check_target(run_log: RunLog, target: Path) -> None:
    """Refuse to write a resumed run over the log it resumes (:class:`LogError`)."""
    if _same_file(Path(run_log.path), target):
        raise LogError(f"out = {str(target)!r} is the log being resumed; write the resumed "
                       "run to another file")


def resume_run(run_log: RunLog, observers: Sequence[Observer], *,
               registry: Registry | None = None, executor: str | None = None,
               scheduler: str | None = None, config: TraceConfig | None = None) -> Branch:
    """Continue the one run ``run_log`` holds (a log of one run, or one of
    :func:`~coarseframe.log.show.split_runs`) as :func:`resume` does, announcing every record
    to ``observers`` (a recorder among them, last: the others see what it failed on).

    :param config: the configuration to run (default: the log's); one that differs from it
        in ``max_points`` only continues a run that stopped there.
    :raises InputError: ``config`` asks for fewer points than the log's run reached.
    """
    registry = registry or Registry()
    recorded = trace_config(run_log)
    config = attrs.evolve(config or recorded, versions=recorded.versions)  # whose kernels
    if without_max_points(config) != without_max_points(recorded):
        raise LogError(f"{run_log.path!r}: resume can change only max_points of its run's "
                       "configuration")
    wanted = config.continuator_params.get("max_points")
    if comparable(config) != comparable(recorded) and wanted is not None:
        check_max_points(run_log, wanted)
    live = final_stop(run_log) is None or comparable(config) != comparable(recorded)
    with replay_timestepper(run_log, live=live, registry=registry, executor=executor,
                            scheduler=scheduler) as phi:
        for observer in observers:
            phi.observers.attach(observer)
        return _rerun(run_log, phi, registry, observers, config)


@attrs.frozen
class Redesign:
    """A recorded design and what another designer makes of the same augmented model.

    Attributes:
        index: the design's place among the log's ``design`` records (0-based).
        recorded: the design the run used.
        redesigned: the other designer's design, or None if it failed.
        error: why it failed.
    """

    index: int
    recorded: Design
    redesigned: Design | None
    error: str = ""


def redesign(source: LogSource, designer: Designer) -> tuple[Redesign, ...]:
    """Run ``designer`` on the augmented model (A, B) of every design a trace recorded.

    The models are those the run designed for: at each predictor, in the arc's scaled
    coordinates. This needs no simulation, so designers can be compared on one run's data.

    :raises LogError: the log holds no designs (a Newton trace, for instance, has none).
    """
    run_log = _read(source)
    designs = [d for d in run_log.records("design") if isinstance(d, Design)]
    if not designs:
        raise LogError(f"{run_log.path!r} holds no design records: nothing to redesign (only "
                       "feedback traces design controllers)")
    results = []
    for index, design in enumerate(designs):
        try:
            results.append(Redesign(index, design, designer.design(design.A, design.B)))
        except (ControllabilityError, InputError) as exc:
            results.append(Redesign(index, design, None, str(exc)))
    return tuple(results)
