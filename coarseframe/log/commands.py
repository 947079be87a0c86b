"""Command-line subcommands on run logs: ``show``, ``replay`` and ``resume``.

``register(commands)`` adds them to the ``coarseframe`` parser's subcommands. A file that is
not a readable trace log raises :class:`~coarseframe.log.LogError`, which the CLI prints as
one line (exit status 2); warnings (a truncated or damaged log, an interrupted run, a topic
this version does not know) are printed as ``coarseframe: warning: ...`` lines on stderr.
:func:`recorded_run` is how ``trace`` and ``resume`` run with a log: a write failure or Ctrl-C
ends them with one line saying how far the log got. :func:`record_runs` is how a command of
several runs (``fold-curve``, ``hopf-curve``) logs them all in one file, after a
:class:`~coarseframe.run.Command` record with which ``resume`` redoes the command: the runs
the log holds resumed from it (replayed, the interrupted one continued), the rest run. A
fold sweep's log (``fold-curve --sweep``) is read as a sweep (:mod:`coarseframe.log.sweep`):
``show`` tells it value by value, ``replay`` redoes its decisions too.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import warnings
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any, TypeVar

import attrs
import numpy as np

from coarseframe import serialize
from coarseframe.cli import executor_choice
from coarseframe.errors import CoarseframeError, InputError
from coarseframe.log.format import LogError, LogWriteFailed
from coarseframe.log.outputs import Output, OutputError, check_outputs, writing
from coarseframe.log.reader import read_log
from coarseframe.log.recorder import Recorder
from coarseframe.log.sweep import LocalRun, SweepLog, check_sweep, read_sweep
from coarseframe.log.reader import RunLog
from coarseframe.log.replay import (
    ReplayReport,
    check_replays,
    check_max_points,
    check_target,
    resume,
    resume_run,
    with_max_points,
    without_max_points,
)
from coarseframe.log.show import (
    INTERRUPTED,
    branch_from_run_log,
    log_command,
    rebuild_branch,
    split_runs,
    trace_config,
)
from coarseframe.observable import Observable, default_names
from coarseframe.observe import Broadcast, Observer
from coarseframe.plugins import Registry
from coarseframe.progress import SHOWN, summarize_state
from coarseframe.results import STOP_REASONS, Branch, BranchPoint
from coarseframe.plot import png_argument
from coarseframe.run import Command, TraceConfig, plot_with_reference, run_trace
from coarseframe.sweep import SweepResult

CommandFunction = Callable[[argparse.Namespace, Registry], int]
T = TypeVar("T")


@contextlib.contextmanager
def _warnings_as_lines() -> Iterator[None]:
    """Show warnings as one ``coarseframe: warning:`` line each, without source lines."""
    def show(message: Warning | str, *args: Any, **kwargs: Any) -> None:
        print(f"coarseframe: warning: {message}", file=sys.stderr)

    with warnings.catch_warnings():
        warnings.simplefilter("always")
        warnings.showwarning = show
        yield


def _quietly_warned(command: CommandFunction) -> CommandFunction:
    def run(args: argparse.Namespace, registry: Registry) -> int:
        with _warnings_as_lines():
            return command(args, registry)
    return run


def add_observable_argument(parser: argparse.ArgumentParser) -> None:
    """``--observable``: what of a many-variable state tables, progress lines and figures show."""
    parser.add_argument("--observable", metavar="WHAT",
                        help="what of the state to show and plot: a variable's name or index, "
                             "or max, min, mean or norm, optionally of the variables whose "
                             "names start with a prefix (max:T); default: the model's own "
                             "choice, else every variable (the first on figures)")


def _model(config: TraceConfig, registry: Registry) -> Any | None:
    """The run's plugin timestepper, for names and the reference curve (None: not installed)."""
    try:
        return config.build_model(registry)
    except CoarseframeError:
        return None


def _coarse_names(model: Any | None, dim: int) -> tuple[str, ...]:
    if model is not None and len(model.coarse_names) == dim:
        return tuple(model.coarse_names)
    return default_names(dim)


def _plural(n: int, word: str) -> str:
    return f"{n} {word}{'' if n == 1 else 's'}"


def _summary(branch: Branch) -> str:
    why = "interrupted before its stop" if branch.stop_reason == INTERRUPTED else (
        f"stopped: {branch.stop_reason} ({STOP_REASONS.get(branch.stop_reason, '')})"
        if branch.stop_reason in STOP_REASONS else f"stopped: {branch.stop_reason}")
    how = f", {branch.continuator} continuation" if branch.continuator else ""
    kinds = dict.fromkeys(s.kind for s in branch.special_points if s.kind != "fold")
    others = "".join(f", {sum(s.kind == kind for s in branch.special_points)} {kind}"
                     for kind in kinds)  # cusps, Hopf and Bogdanov-Takens points
    return (f"{branch.model}{how}: {_plural(len(branch.points), 'point')}, "
            f"{_plural(len(branch.folds), 'fold')}{others}; {why}; "
            f"{_plural(branch.coarse_steps, 'coarse step')}, "
            f"{_plural(branch.rejected_steps, 'rejected step')}"
            f"{f', {branch.events:.4g} simulated events' if branch.events else ''}")


def _which(number: int, count: int) -> str:
    """`` run K of N`` for one of several runs of a log, nothing for a log of one."""
    return "" if count == 1 else f" run {number} of {count}"


def _print_one_or_list(items: Sequence[Any]) -> None:
    """A log of one run's item as JSON, a list of them for a log of several runs."""
    plain = [serialize.to_plain(item) for item in items]
    print(json.dumps(plain[0] if len(plain) == 1 else plain, indent=1))


def _state_cells(point: BranchPoint, observable: Observable | None) -> list[str]:
    if observable is None:
        return [f"{v:.6g} ± {e:.2g}" for v, e in zip(point.x, point.x_stderr, strict=True)]
    m = len(point.x)
    error = observable.stderr(point.x, point.x_stderr, point.z_covariance[:m, :m])
    return [f"{observable.value(point.x):.6g} ± {error:.2g}"]


def _print_branch(branch: Branch, names: tuple[str, ...],
                  observable: Observable | None = None) -> None:
    """The points as a table: every variable, or the ``observable`` alone (by default for
    states of more than :data:`~coarseframe.progress.SHOWN` variables: their maximum)."""
    if observable is None and len(names) > SHOWN:
        observable = Observable.parse("max", names)
    header = ["#", branch.parameter, *([observable.label] if observable else names),
              "stable", "max|mu|"]
    rows = []
    for index, point in enumerate(branch.points):
        state = _state_cells(point, observable)
        mu = np.max(np.abs(point.multipliers)) if point.eigenvalues.size else float("nan")
        rows.append([str(index), f"{point.p:.6g} ± {point.p_stderr:.2g}", *state,
                     "yes" if point.stable else "no", f"{mu:.4f}"])
    widths = [max(len(row[i]) for row in [header, *rows]) for i in range(len(header))]
    for row in [header, *rows]:
        print("  " + "  ".join(cell.rjust(width) for cell, width in zip(row, widths, strict=True)))
    for special in branch.special_points:
        state = summarize_state(names, special.x, observable)
        print(f"  {special.kind}: {branch.parameter} = {special.p:.6g} ± {special.p_stderr:.2g} "
              f"at {state} (between points {special.after} and {special.after + 1})")


class _Announced:
    """Counts the branch points a run announces (accepted ``branch_point`` records)."""

    def __init__(self) -> None:
        self.points = 0

    def notify(self, topic: str, record: Any) -> None:
        if topic == "branch_point" and getattr(record, "accepted", False):
            self.points += 1


def _held(out: str, announced: int, registry: Registry) -> str:
    """How far the log ``out`` got, read back from the file itself (every run it holds)."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            runs = split_runs(read_log(out))
            points = sum(len(rebuild_branch(run, registry=registry).points) for run in runs)
    except CoarseframeError as exc:
        return f"log {out} holds no readable branch ({exc})"
    whose = "the run" if len(runs) == 1 else f"its {len(runs)} runs"
    return (f"log {out} holds {points} of the {_plural(announced, 'branch point')} {whose} "
            f"announced (`coarseframe resume {out}` continues from there)")


def recorded_run(out: str, recorder: Recorder, registry: Registry,
                 run: Callable[[list[Observer]], T]) -> T:
    """``run(observers)``, which records with ``recorder`` (made with
    ``stop_run_on_failure``) and tells ``observers`` too; the log is closed whatever happens.

    :raises OutputError: the log could not be written; the run was stopped there, and the
        message says how many branch points the log holds.
    :raises KeyboardInterrupt: Ctrl-C, with a message saying what the log holds.
    """
    announced = _Announced()
    try:
        with recorder:
            result = run([announced])
    except LogWriteFailed as exc:
        raise OutputError(f"{exc}; the run stopped; {_held(out, announced.points, registry)}"
                          ) from None
    except KeyboardInterrupt:
        raise KeyboardInterrupt(_held(out, announced.points, registry)) from None
    if recorder.failed:  # the run finished; writing the log's summary failed
        raise OutputError(f"{recorder.failure()}; {_held(out, announced.points, registry)}")
    return result


_NOT_ARGUMENTS = frozenset({"run", "command", "out", "force", "json", "plot", "verbose",
                            "resumed"})
"""What of a command's parsed arguments a :class:`~coarseframe.run.Command` record leaves
out: the outputs, which ``resume`` chooses afresh, and argparse's own."""


class Runs:
    """Runs one command's runs, each announced to ``observers`` (the log's recorder last);
    with ``resumed`` (the runs of an earlier log of the same command), run ``k`` that log
    holds is resumed from it instead (replayed without simulating, and continued where it
    was interrupted), once its configuration is checked to be the one the command makes now.
    """

    def __init__(self, observers: Sequence[Observer], registry: Registry,
                 resumed: Sequence[RunLog] = (), scheduler: str | None = None) -> None:
        self.observers = list(observers)
        self.registry = registry
        self.resumed = tuple(resumed)
        self.scheduler = scheduler
        """The Dask scheduler the runs' realizations run on (None: their executor's)."""
        self.made = 0
        """Runs made so far."""

    def __call__(self, config: TraceConfig, observers: Sequence[Observer] = ()) -> Branch:
        """Make the next run, of ``config``, announced to ``observers`` too (before the
        command's); its branch."""
        self.made += 1
        everyone = [*observers, *self.observers]
        if self.made > len(self.resumed):
            return run_trace(config, registry=self.registry, observers=everyone,
                             scheduler=self.scheduler)
        recorded = self.resumed[self.made - 1]
        if without_max_points(trace_config(recorded)) != without_max_points(config):
            raise LogError(f"resume diverged at run {self.made} of {recorded.path!r}: the "
                           "command now makes a run of another configuration than the one "
                           "the log recorded (a changed model or coarseframe)")
        # the same run, or (resume --max-points) the same run continued to more points
        return resume_run(recorded, everyone, registry=self.registry, config=config,
                          scheduler=self.scheduler)

    def notify(self, topic: str, record: Any) -> None:
        """Announce a record of the command's own (a sweep's, between its runs)."""
        Broadcast(self.observers).notify(topic, record)

    def check_exhausted(self) -> None:
        """Refuse a resumed command that made fewer runs than its log holds."""
        if self.made < len(self.resumed):
            raise LogError(f"resume diverged: the command made {self.made} run(s), the log "
                           f"{self.resumed[0].path!r} holds {len(self.resumed)}")


def record_runs(args: argparse.Namespace, registry: Registry, out: str,
                body: Callable[[Runs], T],
                topic_classes: Mapping[str, Sequence[type]] | None = None) -> T:
    """``body(run)`` with every run it makes (``run(config)``) logged in ``out`` after the
    command's :class:`~coarseframe.run.Command` record (``args.command`` and its arguments),
    and the command's own records (``run.notify``; ``topic_classes``: the classes whose
    fields a topic's schema lists); with ``args.resumed`` (a log of the same command, read)
    the runs it holds are resumed from it. A write failure or Ctrl-C ends the command as
    :func:`recorded_run` says."""
    resumed: RunLog | None = getattr(args, "resumed", None)
    recorder = Recorder(out, overwrite=args.force, stop_run_on_failure=True,
                        topic_classes={"config": [Command, TraceConfig],  # both in its schema
                                       **(topic_classes or {})})

    def everything(counting: list[Observer]) -> T:
        arguments = {k: v for k, v in vars(args).items() if k not in _NOT_ARGUMENTS}
        recorder.notify("config", Command(args.command, arguments))
        runs = Runs([*counting, recorder], registry,
                    split_runs(resumed) if resumed is not None else (),
                    getattr(args, "scheduler", None))
        result = body(runs)
        runs.check_exhausted()
        return result

    return recorded_run(out, recorder, registry, everything)


def _input(option: str, path: str) -> tuple[str, str]:
    return (f"the {option} {path}", path)


def _unfinished(log: str, sweep: SweepLog) -> InputError:
    return InputError(f"{log}: its sweep did not finish ({len(sweep.values)} value(s) tried "
                      f"are in the log): no fold curve yet (`coarseframe resume {log}` "
                      "continues it)")


def _local_runs(runs: Sequence[LocalRun], kind: str, first: str) -> str:
    """One value's local traces in a few words each: points, the fold (or how it ended)."""
    parts = []
    for local in runs:
        run = f"run {local.run}" + (f" (attempt {local.attempt + 1})" if local.attempt else "")
        outcome = local.outcome
        if isinstance(outcome, str):
            parts.append(f"{run}: {outcome}")
            continue
        found = [s for s in outcome.special_points if s.kind == kind]
        what = (f"{kind} at {first} = {found[0].p:.6g} ± {found[0].p_stderr:.2g}" if found
                else f"no {kind}, stopped: {outcome.stop_reason}")
        parts.append(f"{run}: {_plural(len(outcome.points), 'point')}, {what}")
    return "; ".join(parts)


def _curve_line(log: str, result: SweepResult, kind: str) -> str:
    curve = result.curve
    return (f"{log}: the {kind} curve: {_plural(len(curve.points), f'{kind} point')} at "
            f"{_plural(len(result.values), 'value')} of {curve.parameter}, stopped: "
            f"{curve.stop_reason} ({STOP_REASONS.get(curve.stop_reason, '')}); "
            f"{_plural(curve.coarse_steps, 'coarse step')} in the local traces")


def _show_sweep(args: argparse.Namespace, sweep: SweepLog, registry: Registry) -> None:
    """A sweep's log: what it followed and with which options, the branch, each value's
    local traces briefly, the fold curve with its cusp."""
    model = _model(trace_config(sweep.branch), registry)
    first = model.parameter if model is not None else "p1"
    start = sweep.start
    if args.json or args.plot:
        if sweep.result is None:
            raise _unfinished(args.log, sweep)
        if args.plot:
            from coarseframe import plot

            with writing("--plot", args.plot):
                plot.save(plot.plot_fold_band(sweep.result.curve, first=first), args.plot)
        if args.json:
            print(json.dumps(serialize.to_plain(sweep.result.curve), indent=1))
            return
    defaults = type(sweep.sweep)().options()
    changed = [f"{k}={v}" for k, v in start.options.items() if defaults.get(k) != v]
    print(f"{args.log}: a {start.kind} sweep in {start.second} from {start.second} = "
          f"{start.value:.6g} over [{start.p_range[0]:g}, {start.p_range[1]:g}], following "
          f"{_plural(len(start.folds), start.kind)} at {first} = "
          f"{', '.join(f'{f.p:.6g}' for f in start.folds)}; options: "
          f"{', '.join(changed) or 'the defaults'}; seed entropy {start.entropy}")
    branch = branch_from_run_log(sweep.branch, registry=registry)
    print(f"{args.log} run 1 (the branch): {_summary(branch)}")
    dim = len(branch.points[0].x) if branch.points else 1
    _print_branch(branch, _coarse_names(model, dim),
                  Observable.of_model(model, dim, args.observable))
    print(f"{args.log}: {_plural(len(sweep.traces), 'local trace')} (runs 2 to "
          f"{len(sweep.traces) + 1}) at {_plural(len(sweep.tried), 'value')} of "
          f"{start.second}:")
    for index, value in enumerate(sweep.tried):
        taken = sweep.taken(index)
        verdict = "" if taken is None else " (taken)" if taken else f" (no {start.kind} taken)"
        print(f"  {start.second} = {value:.6g}: "
              f"{_local_runs(sweep.at(index), start.kind, first)}{verdict}")
    if sweep.result is None:
        print(f"{args.log}: the sweep was interrupted (`coarseframe resume {args.log}` "
              "continues it)")
        return
    curve = sweep.result.curve
    print(_curve_line(args.log, sweep.result, start.kind))
    names = (*_coarse_names(model, len(curve.points[0].x) - 1 if curve.points else 1), first)
    _print_branch(curve, names)


def cmd_show(args: argparse.Namespace, registry: Registry) -> int:
    if args.plot:
        check_outputs([Output("--plot", args.plot, "png")], inputs=[_input("log", args.log)])
    run_log = read_log(args.log)
    sweep = read_sweep(run_log)
    if sweep is not None:
        _show_sweep(args, sweep, registry)
        return 0
    runs = split_runs(run_log)
    shown = []
    for number, run in enumerate(runs, start=1):
        config = trace_config(run)
        branch = branch_from_run_log(run, registry=registry)
        model = _model(config, registry)
        dim = len(branch.points[0].x) if branch.points else 1
        shown.append(branch)
        if args.plot and len(runs) == 1:
            with writing("--plot", args.plot):
                plot_with_reference(branch, model, registry, args.plot, args.observable)
        if args.json:
            continue
        print(f"{args.log}{_which(number, len(runs))}: {_summary(branch)}")
        _print_branch(branch, _coarse_names(model, dim),
                      Observable.of_model(model, dim, args.observable))
    if args.plot and len(runs) > 1:
        _plot_curves(args.log, [trace_config(run) for run in runs], shown, registry, args.plot)
    if args.json:  # the schema of `trace --json`
        _print_one_or_list(shown)
    return 0


def _plot_curves(log: str, configs: Sequence[TraceConfig], branches: Sequence[Branch],
                 registry: Registry, path: str) -> None:
    """The two-parameter diagram of a log's curve runs, as `hopf-curve --plot` draws it
    (the Hopf curves' neutral saddles, where the model's pair is real, dotted)."""
    from coarseframe import plot
    from coarseframe.codim2 import pair_frequencies

    curves = [(c.curve, b) for c, b in zip(configs, branches, strict=True)
              if c.curve is not None]
    if not curves:
        raise InputError(f"--plot: {log} holds {len(configs)} runs and no curve to draw")
    model = attrs.evolve(configs[0], curve=None).build_model(registry)
    hopf = [b for curve, b in curves if curve.kind == "hopf"]
    folds = [b for curve, b in curves if curve.kind == "fold"]
    second = curves[0][0].second
    with writing("--plot", path):
        plot.save(plot.plot_two_parameter(
            hopf, folds, hopf_frequencies=[pair_frequencies(model, second, b) for b in hopf],
            first=model.parameter, title=f"{Path(log).name}: two-parameter diagram"), path)


def _report_json(report: ReplayReport) -> dict[str, Any]:
    return {"log": report.path, "matched": report.matched, "mismatches": list(report.mismatches),
            "recorded": report.recorded, "replayed": report.replayed,
            "branch": serialize.to_plain(report.branch)}


def cmd_replay(args: argparse.Namespace, registry: Registry) -> int:
    """Replay every run of a log; a finished sweep's is redone whole (:func:`check_sweep`:
    its decisions too), an unfinished one's run by run."""
    run_log = read_log(args.log)
    sweep = read_sweep(run_log)
    redone = check_sweep(run_log, registry=registry) if sweep and sweep.result else None
    reports = redone.reports if redone else check_replays(run_log, registry=registry)
    matched = all(report.matched for report in reports) and (redone is None or redone.matched)
    if args.json:
        plain = [_report_json(report) for report in reports]
        if redone is None:
            _print_one_or_list(plain)
        else:
            print(json.dumps({"runs": plain, "sweep": {
                "matched": not redone.mismatches, "mismatches": list(redone.mismatches),
                "curve": serialize.to_plain(redone.result.curve)}}, indent=1))
        return 0 if matched else 1
    for number, report in enumerate(reports, start=1):
        verdict = ("decisions match the log: every record identical" if report.matched
                   else "the replay DIFFERS from the log")
        print(f"{args.log}{_which(number, len(reports))}: replayed without simulating; "
              f"{verdict}")
        width = max(len(topic) for topic in report.recorded | report.replayed)
        print(f"  {'topic'.ljust(width)}  recorded  replayed")
        for topic in report.recorded | report.replayed:
            print(f"  {topic.ljust(width)}  {report.recorded.get(topic, 0):8d}  "
                  f"{report.replayed.get(topic, 0):8d}")
        for mismatch in report.mismatches:
            print(f"  mismatch: {mismatch}")
        print(f"  {_summary(report.branch)}")
    if redone is not None:
        verdict = ("its decisions match the log: every sweep record identical"
                   if not redone.mismatches else "the sweep redone DIFFERS from the log")
        print(f"{args.log}: the sweep redone from its replayed runs; {verdict}")
        for mismatch in redone.mismatches:
            print(f"  mismatch: {mismatch}")
        print(f"  {_curve_line(args.log, redone.result, sweep.start.kind)}")
    elif sweep is not None:
        print(f"{args.log}: its sweep did not finish: its runs replayed, its decisions not "
              f"redone (`coarseframe resume {args.log}` finishes it)")
    return 0 if matched else 1


def _resumed_name(log: str) -> str:
    return f"{Path(log).stem}-resumed.mcap"


def _resume_command(args: argparse.Namespace, registry: Registry, run_log: RunLog,
                    command: Command, out: str) -> None:
    """Redo the command that made ``run_log`` (its runs resumed from it), logging to ``out``."""
    from coarseframe.cli import RECORDED_COMMANDS, build_parser

    if command.name not in RECORDED_COMMANDS:
        raise LogError(f"{run_log.path!r} was made by `coarseframe {command.name}`, which "
                       f"this version cannot redo (it redoes "
                       f"{', '.join(RECORDED_COMMANDS)})")
    check_target(run_log, Path(out))
    arguments = dict(command.arguments)
    if args.max_points is not None:
        if "max_points" not in arguments:
            raise InputError(f"--max-points: {run_log.path!r} was made by `coarseframe "
                             f"{command.name}`, which has no --max-points to continue its "
                             "runs to")
        arguments["max_points"] = args.max_points
        for run in split_runs(run_log):  # refused before the new log is created
            if "max_points" in trace_config(run).continuator_params:
                check_max_points(run, args.max_points)
    # the command's defaults first: an argument the log's version did not have takes its
    # default, as it would have on the command line
    try:
        redo = build_parser().parse_args([command.name, str(arguments["model"]), "--second",
                                          str(arguments["second"])])
    except (KeyError, SystemExit):
        raise LogError(f"{run_log.path!r}: its {command.name} record lacks the model or "
                       "--second; it cannot be redone") from None
    vars(redo).update(arguments, out=out, force=args.force, json=None, plot=None,
                      resumed=run_log)
    RECORDED_COMMANDS[command.name](redo, registry)


def cmd_resume(args: argparse.Namespace, registry: Registry) -> int:
    from coarseframe.progress import Progress

    out = args.out or _resumed_name(args.log)
    check_outputs([Output("--out", out, "log")], force=args.force,
                  inputs=[_input("log", args.log)])
    run_log = read_log(args.log)
    command = log_command(run_log)
    if command is None and read_sweep(run_log) is not None:
        raise LogError(f"{args.log!r} holds a fold sweep but no Command record (it was "
                       "logged from Python): resume it from Python, logged_sweep with a "
                       "coarseframe.log.commands.Runs of its runs (docs/logging.md)")
    if command is not None:
        _resume_command(args, registry, run_log, command, out)
        sweep = read_sweep(read_log(out))
        if sweep is not None:  # finished: the command ends with its sweep
            assert sweep.result is not None
            _report_resumed(args.log, run_log, out)
            if args.json:
                print(json.dumps(serialize.to_plain(sweep.result.curve), indent=1))
            else:
                print(_curve_line(out, sweep.result, sweep.start.kind))
            return 0
        branches = [branch_from_run_log(run, registry=registry)
                    for run in split_runs(read_log(out))]
    else:
        if args.max_points is not None:  # refused before the new log is created
            with_max_points(trace_config(run_log), args.max_points)
            check_max_points(run_log, args.max_points)
        model = _model(trace_config(run_log), registry)
        observers = [] if model is None else [Progress(model.parameter, model.coarse_names)]
        recorder = Recorder(out, overwrite=args.force, stop_run_on_failure=True)
        branches = [recorded_run(out, recorder, registry, lambda counting: resume(
            run_log, recorder, registry=registry, observers=[*counting, *observers],
            executor=executor_choice(args), scheduler=args.scheduler,
            max_points=args.max_points))]
    _report_resumed(args.log, run_log, out)
    if args.json:
        _print_one_or_list(branches)
        return 0
    for number, branch in enumerate(branches, start=1):
        print(f"{out}{_which(number, len(branches))}: {_summary(branch)}")
    return 0


def _report_resumed(log: str, run_log: RunLog, out: str) -> None:
    recorded = len(run_log.records("coarse_step"))
    simulated = read_log(out).counts().get("coarse_step", 0) - recorded
    print(f"{log}: replayed {_plural(recorded, 'recorded coarse step')}, simulated "
          f"{simulated} more; the whole run is in {out}", file=sys.stderr)


def register(commands: Any) -> None:
    """Add ``show``, ``replay`` and ``resume`` to the ``coarseframe`` subcommands
    (``commands`` is the object ``ArgumentParser.add_subparsers`` returned)."""
    show = commands.add_parser("show", help="the branch a run log holds (a killed run's too)")
    show.add_argument("log", metavar="RUN.mcap", help="log written by `coarseframe trace`")
    show.add_argument("--json", action="store_true",
                      help="print the branch as JSON (the schema of `trace --json`)")
    show.add_argument("--plot", type=png_argument, metavar="FILE.png",
                      help="write the bifurcation diagram")
    add_observable_argument(show)
    show.set_defaults(run=_quietly_warned(cmd_show))

    replay = commands.add_parser(
        "replay", help="redo a trace from its log without simulating; check its decisions")
    replay.add_argument("log", metavar="RUN.mcap", help="log of a finished trace")
    replay.add_argument("--json", action="store_true", help="machine-readable report")
    replay.set_defaults(run=_quietly_warned(cmd_replay))

    resume_ = commands.add_parser(
        "resume", help="continue an interrupted trace from its log, to the same branch")
    resume_.add_argument("log", metavar="RUN.mcap", help="log of the interrupted trace")
    resume_.add_argument("--out", metavar="NEW.mcap", default=None,
                         help="log of the resumed run (default: RUN-resumed.mcap in the "
                              "current directory)")
    resume_.add_argument("--force", action="store_true",
                         help="replace an existing log at --out (never a file of another kind)")
    resume_.add_argument("--json", action="store_true", help="print the branch as JSON")
    resume_.add_argument("--max-points", type=int, metavar="N",
                         help="continue to N points a run that stopped at its max_points "
                              "(the new log is the uninterrupted run's with max_points N; a "
                              "hopf-curve log: every curve)")
    resume_.set_defaults(run=_quietly_warned(cmd_resume))
