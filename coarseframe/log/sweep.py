"""A fold sweep as runs of a log: each trace it makes a run of its own, its decisions beside.

:func:`logged_sweep` does what :func:`~coarseframe.sweep.sweep_fold_curve` does, with every
trace described by a :class:`~coarseframe.run.TraceConfig` of a registered model and made by
the ``run`` given (:func:`~coarseframe.run.run_trace` with a recorder among the observers, or
``fold-curve``'s :class:`~coarseframe.log.commands.Runs`, which resumes the runs a log
holds): the branch (Newton over the model's trace range, seeded by the root's
:data:`~coarseframe.sweep.BRANCH_KEY` child), then each local trace (the model at its value
of the second parameter, the two start points with their ``polish``, the child seed of its
value and fold). Each run therefore replays and resumes on its own; the sweep's own records
(topic :data:`~coarseframe.sweep.SWEEP`) say what it followed, what it took at each value
and its outcome, and :func:`read_sweep` gives them back with the runs they belong to.
:func:`check_sweep` redoes the sweep from its log: every run replayed (without simulating)
and compared, and the sweep's own decisions taken again from them and compared.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import attrs
import numpy as np

from coarseframe.errors import InputError, SimulatorError
from coarseframe.log.format import LogError
from coarseframe.log.reader import RunLog, read_log
from coarseframe.log.replay import (
    LogSource,
    ReplayReport,
    check_replay,
    mismatch,
    without_max_points,
)
from coarseframe.log.show import final_stop, split_runs, trace_config
from coarseframe.observe import Collect, Observer
from coarseframe.plugins import Registry
from coarseframe.results import Branch, SpecialPoint, Stop
from coarseframe.run import Choice, TraceConfig
from coarseframe.sweep import (
    BRANCH_KEY,
    SWEEP,
    FoldSweep,
    HopfSweep,
    LocalTrace,
    SweepResult,
    SweepStart,
    SweepValue,
    Tracer,
    child_seed,
    followed,
)

RunConfig = Callable[[TraceConfig, Sequence[Observer]], Branch]
"""Makes the run of a configuration, its timestepper telling the observers given too."""
SWEEPS: dict[str, type[FoldSweep]] = {cls.kind: cls for cls in (FoldSweep, HopfSweep)}
"""The sweeps by the kind of point they follow (a :class:`SweepStart` names it)."""


def _check_components(sweep: FoldSweep) -> None:
    default = type(sweep)()
    if sweep.continuator != default.continuator or sweep.detector != default.detector:
        raise InputError(f"a logged sweep names its local traces' continuator and detector "
                         f"by registry name: it runs the default newton continuator and "
                         f"{sweep.kind} detector (give {type(sweep).__name__} no components "
                         "of its own)")


def configured(run: RunConfig, model: str, params: Mapping[str, Any], second: str,
               executor: str, kind: str) -> Tracer:
    """A :data:`~coarseframe.sweep.Tracer` that makes each local trace the run of its
    configuration (the ``newton`` continuator, the detector of ``kind``: the sweep's
    defaults); a run that fails in its start or its model is the sweep's lost point (its
    log ends on the error), a failure of the log's own (:class:`LogError`: a resume that
    diverged) ends the sweep."""
    def trace(local: LocalTrace, observers: Sequence[Observer]) -> Branch | None:
        continuator = local.continuator
        config = TraceConfig(
            model=model, model_params={**params, second: getattr(local.model, second)},
            continuator="newton", continuator_params={
                "p_range": continuator.p_range, "max_points": continuator.max_points,
                "stop_on": continuator.stop_on},
            detectors=(Choice(kind),), seed=local.seed, start=local.start,
            executor=executor)
        try:
            return run(config, observers)
        except LogError:
            raise
        except (SimulatorError, InputError):
            return None
    return trace


def logged_sweep(run: RunConfig, model: str, second: str, *,
                 params: Mapping[str, Any] | None = None, registry: Registry | None = None,
                 p_range: tuple[float, float] | None = None, near: float | None = None,
                 seed: int | None = None, executor: str = "auto",
                 sweep: FoldSweep | None = None, observers: Sequence[Observer] = ()
                 ) -> tuple[Branch, SweepResult]:
    """:func:`~coarseframe.sweep.sweep_fold_curve` of the registered ``model`` (with
    ``params``), every trace made by ``run`` from its configuration (the module docstring);
    ``observers`` (a recorder among them, last) get the sweep's own records. Same ``seed``,
    the same runs and result as the unlogged sweep."""
    from coarseframe.codim2 import _second_bounds

    params = dict(params or {})
    sweep = sweep or FoldSweep()
    _check_components(sweep)
    built = (registry or Registry()).create("timestepper", model, **params)
    _second_bounds(built, second)
    entropy = int(np.random.SeedSequence(seed).entropy)
    window = tuple(getattr(built, "trace_range", None) or built.parameter_bounds)
    branch = run(TraceConfig(model=model, model_params=params, continuator="newton",
                             continuator_params={"p_range": window},
                             seed=child_seed(entropy, BRANCH_KEY), executor=executor), ())
    return branch, sweep.run(built, branch, second, p_range=p_range,
                             folds=followed(branch, sweep, near), seed=entropy,
                             tracer=configured(run, model, params, second, executor,
                                               sweep.kind), observers=observers)


@attrs.frozen
class LocalRun:
    """A local trace's run in a sweep's log: the value of the second parameter it ran at
    (``index`` among those tried, ``attempt`` there: 0, then the retries with fresh seeds),
    the track it followed (``number``), its place among the log's runs (``run``, from 1:
    the branch's) and its log."""

    index: int
    value: float
    attempt: int
    number: int
    run: int
    log: RunLog

    @property
    def outcome(self) -> Branch | str:
        """Its branch, or what ended it short of its stop (the error it recorded, or
        ``"interrupted"`` when the log ends inside it)."""
        stop = final_stop(self.log)
        if stop is not None:
            assert stop.branch is not None
            return stop.branch
        errors = [r.message for r in self.log.records("error") if isinstance(r, Stop)]
        return errors[-1] if errors else "interrupted"


@attrs.frozen
class SweepLog:
    """A sweep as a log holds it.

    Attributes:
        start: what it followed, with its options (:attr:`sweep` rebuilds it).
        branch: the run of the branch the folds were found on.
        traces: the local traces' runs, in order.
        values: every attempt at a value whose traces are all in the log, with the points
            taken.
        result: its outcome (None: the log ends before the sweep did).
    """

    start: SweepStart
    branch: RunLog
    traces: tuple[LocalRun, ...]
    values: tuple[SweepValue, ...]
    result: SweepResult | None

    @property
    def sweep(self) -> FoldSweep:
        return SWEEPS[self.start.kind].from_options(**self.start.options)

    @property
    def tried(self) -> tuple[float, ...]:
        """The values of the second parameter the log has local traces at, in order (the
        last without its :class:`SweepValue` where the log ends inside its traces)."""
        return tuple({t.index: t.value for t in self.traces}.values())

    def at(self, index: int) -> tuple[LocalRun, ...]:
        """The local traces at the ``index``-th value tried (every attempt's)."""
        return tuple(t for t in self.traces if t.index == index)

    def taken(self, index: int) -> bool | None:
        """Whether points were taken at the ``index``-th value tried (None: the log ends
        before the sweep said)."""
        if any(v.folds for v in self.values if v.index == index):
            return True
        past = self.result is not None or any(t.index > index for t in self.traces)
        return False if past else None

    @property
    def folds(self) -> tuple[tuple[SpecialPoint, ...], ...]:
        """Per fold followed, its folds so far (the branch's, then each value's taken), as
        :attr:`SweepResult.folds` holds them once the sweep is done."""
        taken = [v.folds for v in self.values if v.folds]
        return tuple((fold, *(folds[k] for folds in taken))
                     for k, fold in enumerate(self.start.folds))


def read_sweep(run_log: RunLog) -> SweepLog | None:
    """The sweep a log holds (None: it holds none, as a trace's or a curve's).

    :raises LogError: the log's sweep records are out of order (not a sweep's log).
    """
    records = [e for e in run_log.entries if e.topic == SWEEP]
    if not records:
        return None
    starts = [e for e in records if isinstance(e.record, SweepStart)]
    if len(starts) != 1 or records[0] is not starts[0]:
        raise LogError(f"{run_log.path!r}: its {SWEEP!r} records do not begin with one "
                       "SweepStart: not a sweep's log")
    begun = starts[0].sequence
    runs = split_runs(run_log)
    branch = [r for r in runs if r.entries[0].sequence < begun]
    if len(branch) != 1:
        raise LogError(f"{run_log.path!r}: {len(branch)} runs before its sweep began, one "
                       "(the branch) expected")
    values = [e for e in records if isinstance(e.record, SweepValue)]
    traces: list[LocalRun] = []
    number, said = 0, 0
    for run in runs[1:]:
        first = run.entries[0].sequence
        while said < len(values) and values[said].sequence < first:
            said, number = said + 1, 0
        if said < len(values):  # the attempt its SweepValue, announced after its traces, says
            told = values[said].record
            index, value, tries = told.index, told.value, told.attempt
        else:  # the attempt the log ends in: a retry of the last value, or the next value
            value = float(run.records("config")[0].model_params[starts[0].record.second])
            last = values[-1].record if values else None
            again = last is not None and last.value == value
            index = (last.index if again else last.index + 1) if last else 0
            tries = last.attempt + 1 if again else 0
        traces.append(LocalRun(index, value, tries, number, len(traces) + 2, run))
        number += 1
    results = [e.record for e in records if isinstance(e.record, SweepResult)]
    return SweepLog(start=starts[0].record, branch=branch[0], traces=tuple(traces),
                    values=tuple(v.record for v in values),
                    result=results[-1] if results else None)


@attrs.frozen
class SweepReplay:
    """How a sweep redone from its log compares with it.

    Attributes:
        reports: each run's replay (:func:`~coarseframe.log.replay.check_replay`): the
            branch's, then each local trace's.
        result: the sweep's result, redone.
        mismatches: one line per difference in the sweep's own records (empty: identical).
    """

    reports: tuple[ReplayReport, ...]
    result: SweepResult
    mismatches: tuple[str, ...] = attrs.field(converter=tuple)

    @property
    def matched(self) -> bool:
        return not self.mismatches and all(r.matched for r in self.reports)


def check_sweep(source: LogSource, *, registry: Registry | None = None) -> SweepReplay:
    """Redo a finished sweep from its log without simulating: the branch's run replayed, the
    sweep run again on it with the recorded options, each local trace it asks for served by
    replaying the log's next one (after checking that it asks for that configuration), and
    its own records compared with the log's.

    :raises LogError: the log holds no finished sweep, or the sweep redone asks for other
        local traces, or more or fewer, than the log holds; as
        :func:`~coarseframe.log.replay.check_replay` for a run.
    """
    run_log = source if isinstance(source, RunLog) else read_log(source)
    sweep = read_sweep(run_log)
    if sweep is None or sweep.result is None:
        raise LogError(f"{run_log.path!r} holds no finished fold sweep"
                       + ("" if sweep is None else " (resume it first)"))
    registry = registry or Registry()
    reports = [check_replay(sweep.branch, registry=registry)]
    recorded = list(sweep.traces)

    def replayed(config: TraceConfig, observers: Sequence[Observer]) -> Branch:
        if not recorded:
            raise LogError(f"replay diverged: the sweep asks for more local traces than "
                           f"the {len(sweep.traces)} the log holds")
        local = recorded.pop(0)
        if without_max_points(trace_config(local.log)) != without_max_points(config):
            raise LogError(f"replay diverged at run {local.run}: the sweep asks for a local "
                           "trace of another configuration than the log's")
        report = check_replay(local.log, registry=registry, observers=observers)
        reports.append(report)
        return report.branch

    config = trace_config(sweep.branch)
    start, keep = sweep.start, Collect()
    result = sweep.sweep.run(
        config.build_model(registry), reports[0].branch, start.second, p_range=start.p_range,
        window=start.window, folds=start.folds, seed=start.entropy, observers=[keep],
        tracer=configured(replayed, config.model, config.model_params, start.second,
                          config.executor, start.kind))
    if recorded:
        raise LogError(f"replay diverged: the sweep finished after "
                       f"{len(sweep.traces) - len(recorded)} of the {len(sweep.traces)} local "
                       "traces the log holds")
    logged = [e.record for e in run_log.entries if e.topic == SWEEP]
    found = mismatch(SWEEP, logged, keep.of(SWEEP))
    return SweepReplay(reports, result, [] if found is None else [found])
