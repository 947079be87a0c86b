"""The branch a trace's log holds: the finished one, or what a killed run had converged.

A log may hold several runs (``fold-curve`` and ``hopf-curve`` log their one-parameter trace
and every curve in one file): each run begins at its configuration record (a
:class:`~coarseframe.run.TraceConfig` on topic ``config``) and holds the records up to the
next; :func:`split_runs` gives them one by one, each as a log of one run, which everything
below reads as it reads a one-run log. Records on :data:`COMMAND_TOPICS` (a fold sweep's own,
between its local traces) are the command's, in no run.

A finished trace's ``stop`` record carries its :class:`~coarseframe.results.Branch`. A run
that was killed or crashed has no ``stop`` record, but every accepted point and every fold
was flushed to disk as it was announced, so the branch up to the kill is rebuilt from the
``branch_point`` and ``special_point`` records, with stop reason ``"interrupted"``.
"""

from __future__ import annotations

import os
import warnings

import attrs

from coarseframe.results import StepDecision, Stop
from coarseframe.errors import CoarseframeError
from coarseframe.log.format import LogError
from coarseframe.log.reader import RunLog, TruncatedLogWarning, read_log
from coarseframe.plugins import Registry
from coarseframe.results import Branch, SpecialPoint
from coarseframe.run import Command, TraceConfig
from coarseframe.sweep import SWEEP

COMMAND_TOPICS = frozenset({SWEEP})
"""Topics of a command's own records, which no run announces."""
INTERRUPTED = "interrupted"
"""Stop reason of a branch rebuilt from a log whose run never reached its stop."""


def split_runs(run_log: RunLog) -> tuple[RunLog, ...]:
    """The runs of a log, in order, each as a log of its own records (from its configuration
    record to the next run's); a log of one run (every log of format 6 and older) is itself.
    Records before the first configuration (a :class:`~coarseframe.run.Command`) belong to no
    run, nor do those on :data:`COMMAND_TOPICS`. Only the last run can be cut short
    (``truncated``, ``damage``)."""
    starts = [i for i, entry in enumerate(run_log.entries)
              if entry.topic == "config" and isinstance(entry.record, TraceConfig)]
    if len(starts) < 2 and not any(e.topic in COMMAND_TOPICS for e in run_log.entries):
        return (run_log,)
    ends = [*starts[1:], len(run_log.entries)]
    last = len(starts) - 1
    return tuple(attrs.evolve(run_log, entries=tuple(e for e in run_log.entries[start:end]
                                                     if e.topic not in COMMAND_TOPICS),
                              truncated=run_log.truncated and i == last,
                              damage=run_log.damage if i == last else ())
                 for i, (start, end) in enumerate(zip(starts, ends, strict=True)))


def log_command(run_log: RunLog) -> Command | None:
    """The command that made a log of several runs, if the log says (None: a trace's log)."""
    commands = [r for r in run_log.records("config") if isinstance(r, Command)]
    return commands[0] if commands else None


def trace_config(run_log: RunLog) -> TraceConfig:
    """The configuration of the run a log (or one of :func:`split_runs`) recorded.

    :raises LogError: the log holds no trace configuration (it records something else, such
        as bare coarse steps) or more than one (a log of several runs: split it first).
    """
    configs = [r for r in run_log.records("config") if isinstance(r, TraceConfig)]
    if not configs:
        raise LogError(f"{run_log.path!r} holds no trace configuration (no TraceConfig record on "
                       "topic 'config'): it is not the log of a trace")
    if len(configs) > 1:
        raise LogError(f"{run_log.path!r} holds {len(configs)} runs; read them one at a time "
                       "(coarseframe.log.show.split_runs)")
    return configs[0]


def final_stop(run_log: RunLog) -> Stop | None:
    """The run's ``stop`` record (with its branch), or None if the run never got there."""
    stops = [r for r in run_log.records("stop") if isinstance(r, Stop) and r.branch is not None]
    return stops[-1] if stops else None


def _parameter_name(config: TraceConfig, registry: Registry | None) -> str:
    """The model's parameter name (the log does not hold it; the plugin does)."""
    try:
        return str(config.build_model(registry or Registry()).parameter)
    except CoarseframeError as exc:
        warnings.warn(f"cannot build model {config.model!r} to name its parameter ({exc}); "
                      "calling it 'p'", stacklevel=3)
        return "p"


def rebuild_branch(run_log: RunLog, *, registry: Registry | None = None) -> Branch:
    """The branch as far as a log's records go, whether or not the run finished.

    Points are the accepted ``branch_point`` records (starting points included), special points the
    ``special_point`` records, ``rejected_steps`` counts the rejected attempts, ``coarse_steps`` the
    coarse steps recorded after the last starting point, ``realization_runs`` their
    ensembles' sizes and ``events`` the events they simulated. For a finished run this equals its
    final branch except for the stop reason, which is always :data:`INTERRUPTED`.
    """
    config = trace_config(run_log)
    points, rejected, last_start = [], 0, None
    for entry in run_log.entries:
        decision = entry.record
        if entry.topic != "branch_point" or not isinstance(decision, StepDecision):
            continue
        if decision.accepted and decision.point is not None:
            points.append(decision.point)
            if decision.reason == "start":
                last_start = entry.sequence
        elif not decision.accepted:
            rejected += 1
    steps = [] if last_start is None else [
        e.record for e in run_log.entries if e.topic == "coarse_step" and e.sequence > last_start]
    special = [s for s in run_log.records("special_point") if isinstance(s, SpecialPoint)]
    return Branch(model=config.name, parameter=_parameter_name(config, registry), points=points,
                  special_points=special, stop_reason=INTERRUPTED, coarse_steps=len(steps),
                  rejected_steps=rejected, continuator=config.continuator,
                  realization_runs=sum(step.realizations for step in steps),
                  events=sum(step.events for step in steps))


def branch_from_run_log(run_log: RunLog, *, registry: Registry | None = None) -> Branch:
    """:func:`branch_from_log` for a log already read."""
    stop = final_stop(run_log)
    if stop is not None:
        assert stop.branch is not None
        return stop.branch
    branch = rebuild_branch(run_log, registry=registry)
    errors = [r.message if isinstance(r, Stop) else str(r) for r in run_log.records("error")]
    why = f"; its last error: {errors[-1]}" if errors else ""
    warnings.warn(f"log {run_log.path!r} has no stop record: its run was interrupted{why}. "
                  f"Branch rebuilt from the {len(branch.points)} point(s) and "
                  f"{len(branch.folds)} fold(s) it had converged; the point it was working on "
                  f"is lost (`coarseframe resume {run_log.path}` continues the run)",
                  TruncatedLogWarning, stacklevel=2)
    return branch


def branch_from_log(path: str | os.PathLike[str], *, registry: Registry | None = None) -> Branch:
    """The final branch of a trace's log; for a killed run's log, the branch up to the kill.

    :param registry: names the model's parameter when the run did not finish.
    :raises LogError: the file is not a readable coarseframe log, or not the log of a trace.
    :warns TruncatedLogWarning: the run did not finish (and, from :func:`read_log`, the file
        was cut short); the warning says what was kept.
    """
    return branch_from_run_log(read_log(path), registry=registry)
