"""The ``coarseframe`` command line.

User mistakes (unknown names, values out of range, a failing simulator, an output path that
cannot be written) print one line on stderr and exit with status 2, before any simulation
when they can be known then; a run whose results could not be written (disk full, a file
size limit) ends with one line and status 1; Ctrl-C with one line and status 130. Only
genuine bugs show a traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any, NoReturn

import attrs
import numpy as np

from coarseframe import serialize
from coarseframe.coarse import CoarseTimestepper, Work, step_timeout
from coarseframe.errors import CoarseframeError, InputError, format_range
from coarseframe.params import describe_parameters, parse_assignments
from coarseframe.plot import png_argument
from coarseframe.plugins import KINDS, Registry
from coarseframe.results import Branch, SpecialPoint

EXIT_USAGE = 2
EXIT_WRITE_FAILED = 1
EXIT_INTERRUPTED = 130

Command = Callable[[argparse.Namespace, Registry], int]


class Parser(argparse.ArgumentParser):
    """argparse, with a usage mistake reported as the one line every other mistake gets."""

    def error(self, message: str) -> NoReturn:
        print(f"coarseframe: error: {message} (see `{self.prog} --help`)", file=sys.stderr)
        sys.exit(EXIT_USAGE)


def _vector(text: str) -> list[float]:
    """``"0.49"`` or ``"0.1,0.2"`` -> list of finite floats (argparse type)."""
    try:
        values = [float(part) for part in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated numbers, got {text!r}") from None
    if not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"expected finite numbers, got {text!r}")
    return values


def _finite(text: str) -> float:
    """A finite float (argparse type): nan and inf are never a meaningful input."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def _positive(text: str) -> float:
    """A positive finite float (argparse type)."""
    value = _finite(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text!r}")
    return value


def _nonzero(text: str) -> float:
    value = _finite(text)
    if value == 0:
        raise argparse.ArgumentTypeError("expected a nonzero number")
    return value


def _timeout(text: str) -> float | None:
    """``--timeout``: positive seconds, or ``none`` to lift the model's own timeout."""
    return None if text.strip().lower() == "none" else _positive(text)


def add_timeout_argument(parser: argparse.ArgumentParser) -> None:
    """--timeout: for every command that runs a simulator."""
    parser.add_argument("--timeout", type=_timeout, default=argparse.SUPPRESS,
                        metavar="SECONDS",
                        help="stop with an error if one coarse step takes longer ('none': no "
                             "limit; default: the model's step_timeout, if it declares one)")


def add_executor_arguments(parser: argparse.ArgumentParser, *, default: str | None,
                           default_help: str) -> None:
    """--executor and --scheduler: where realizations run (it never changes a result)."""
    parser.add_argument("--executor", default=default,
                        choices=("auto", "serial", "processes", "threads", "dask"),
                        help="how realizations run; 'dask': a LocalCluster on this machine, "
                             f"started and closed by the command (default: {default_help})")
    parser.add_argument("--scheduler", metavar="ADDRESS", default=None,
                        help="run realizations on the running Dask cluster whose scheduler is "
                             "at ADDRESS, e.g. tcp://scheduler-host:8786 (docs/dask.md)")


def executor_choice(args: argparse.Namespace) -> str | None:
    """The executor ``--executor`` and ``--scheduler`` ask for (``"dask"`` for a scheduler)."""
    if args.scheduler is None:
        return args.executor
    if args.executor not in (None, "auto", "dask"):
        raise InputError(f"--scheduler runs the realizations on a Dask cluster; it cannot be "
                         f"combined with --executor {args.executor}")
    return "dask"


def add_model_arguments(parser: argparse.ArgumentParser) -> None:
    """MODEL, --set, --seed, --executor and --scheduler: shared by every command that runs a
    simulator."""
    parser.add_argument("model", metavar="MODEL", help="timestepper name (see `coarseframe plugins`)")
    parser.add_argument("--set", dest="params", action="append", default=[], metavar="NAME=VALUE",
                        help="model parameter, e.g. --set sites=800x800 (repeatable)")
    parser.add_argument("--seed", type=int, default=None, help="root random seed (default: fresh)")
    add_executor_arguments(parser, default="auto",
                           default_help="processes for stochastic models")
    add_timeout_argument(parser)


def add_point_arguments(parser: argparse.ArgumentParser) -> None:
    """--x and --p: one coarse state and parameter value."""
    parser.add_argument("--x", type=_vector, required=True, metavar="X",
                        help="coarse state, comma-separated for m > 1")
    parser.add_argument("--p", type=_finite, default=None, metavar="P",
                        help="bifurcation parameter (default: the model's configured value)")


def open_timestepper(args: argparse.Namespace, registry: Registry) -> CoarseTimestepper:
    """Build the coarse timestepper described by the model arguments."""
    model = registry.create("timestepper", args.model, **parse_assignments(args.params))
    return CoarseTimestepper(model, seed=args.seed, executor=executor_choice(args),
                             scheduler=args.scheduler, name=args.model)


def point_parameter(args: argparse.Namespace, phi: CoarseTimestepper) -> float:
    return phi.model.parameter_default if args.p is None else args.p


def _format_vector(names: Sequence[str], values: np.ndarray,
                   errors: np.ndarray | None = None) -> str:
    if errors is None:
        return ", ".join(f"{n} = {v:.6g}" for n, v in zip(names, values, strict=True))
    return ", ".join(f"{n} = {v:.6g} ± {e:.2g}" for n, v, e in zip(names, values, errors,
                                                                    strict=True))


def _print_options(args: argparse.Namespace, registry: Registry) -> int:
    """Every parameter of the components named ``args.options``: meaning, default, range."""
    kinds = [k for k in KINDS if args.options in registry.names(k)]
    if not kinds:
        every = sorted({n for k in KINDS for n in registry.names(k)})
        raise InputError(f"no component named {args.options!r}; components: {', '.join(every)}")
    described = {kind: describe_parameters(registry.get(kind, args.options).factory,
                                         registry.name_of)
                 for kind in kinds}
    if args.json:
        _print_json({kind: [serialize.to_plain(d) for d in params]
                     for kind, params in described.items()})
        return 0
    for kind, params in described.items():
        print(f"{kind} {args.options!r}: {registry.get(kind, args.options).summary}")
        for param in params or ():
            print(f"  {param.name} = {param.default}  {param.accepted}")
            if param.doc:
                print(f"      {param.doc}")
        if not params:
            print("  (no parameters)")
    return 0


def options_reference(registry: Registry, distribution: str = "coarseframe") -> str:
    """Markdown reference of every option of the components ``distribution`` provides (what
    docs/components.md holds for coarseframe's built-ins)."""
    lines = [f"# Options of the components in {distribution}", "",
             "Generated by `coarseframe plugins --reference`; `coarseframe plugins --options "
             f"NAME` shows the same for any installed component.", ""]
    for component in registry.components():
        if component.distribution != distribution:
            continue
        lines += [f"## {component.kind} `{component.name}`", "", component.summary, ""]
        params = describe_parameters(component.factory, registry.name_of)
        if not params:
            lines += ["No options.", ""]
            continue
        lines += ["| option | default | accepted | meaning |", "|---|---|---|---|"]
        for p in params:
            cells = (f"`{p.name}`", f"`{p.default}`", p.accepted, p.doc)
            lines.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
        lines.append("")
    return "\n".join(lines)


def cmd_plugins(args: argparse.Namespace, registry: Registry) -> int:
    if args.options:
        return _print_options(args, registry)
    if args.reference:
        print(options_reference(registry), end="")
        return 0
    components = registry.components()
    if args.json:
        rows = [{"kind": c.kind, "name": c.name, "distribution": c.distribution,
                 "version": c.version, "plugin": c.plugin, "summary": c.summary}
                for c in components]
        failures = [{"plugin": f.name, "where": f.where, "error": f.error}
                    for f in registry.failures]
        print(json.dumps({"components": rows, "failures": failures}, indent=2))
        return 0
    header = ("KIND", "NAME", "DISTRIBUTION", "VERSION", "SUMMARY")
    rows = [(c.kind, c.name, c.distribution or "-", c.version or "-", c.summary)
            for c in components]
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(4)]
    for row in [header, *rows]:
        print("  ".join(cell.ljust(w) for cell, w in zip(row[:4], widths, strict=True)), row[4])
    for failure in registry.failures:
        print(f"failed: plugin {failure.name!r} ({failure.where}): {failure.error}",
              file=sys.stderr)
    return 0


def cmd_step(args: argparse.Namespace, registry: Registry) -> int:
    with open_timestepper(args, registry) as phi:
        p = point_parameter(args, phi)
        started = time.perf_counter()
        step = phi(args.x, p)
        elapsed = time.perf_counter() - started
    tasks = max(phi.blocks, 1)
    if args.json:
        record = {key: value for key, value in serialize.to_plain(step).items()
                  if key != "samples"}
        _print_json({"model": args.model, "parameter": phi.model.parameter, **record,
                     "realizations": step.realizations, "seconds": elapsed, "tasks": tasks})
        return 0
    names = phi.model.coarse_names
    print(f"{args.model}: Phi_T at {_format_vector(names, step.x)}, "
          f"{phi.model.parameter} = {step.p:g}, T = {step.horizon:g}, "
          f"{step.realizations} realization(s)")
    print(f"  mean: {_format_vector(names, step.mean, step.stderr)} (± one standard error)")
    print(f"  {elapsed:.2f} s in {tasks} task(s), seed entropy {step.seed.entropy}")
    return 0


def _print_json(data: Any) -> None:
    """Strict JSON on stdout: the codec's plain view (non-finite numbers as null)."""
    print(json.dumps(serialize.to_plain(data), allow_nan=False))


def cmd_estimate(args: argparse.Namespace, registry: Registry) -> int:
    from coarseframe.results import Linearization, Spectrum, SteadyState

    params = parse_assignments(args.options, flag="--option")
    if args.points is not None:
        params["points"] = args.points
    estimator = registry.create("estimator", args.estimator, **params)
    with open_timestepper(args, registry) as phi:
        result = estimator.estimate(phi, args.x, point_parameter(args, phi))
    if args.json:
        _print_json({"model": args.model, "parameter": phi.model.parameter,
                     "estimator": args.estimator, **serialize.to_plain(result)})
        return 0
    if isinstance(result, SteadyState):
        state = _format_vector(phi.model.coarse_names, result.x, result.x_stderr)
        print(f"{args.model}: steady state {state} at {phi.model.parameter} = {result.p:g} "
              f"({result.method}, {result.coarse_steps} coarse steps): {result.message}")
        return 0 if result.success else 1
    if isinstance(result, Linearization):
        _print_linearization(args.model, phi, result)
        return 0
    if not isinstance(result, Spectrum):
        print(json.dumps(serialize.to_plain(result), allow_nan=False))
        return 0
    spec, lin = result, result.linearization
    _print_linearization(args.model, phi, lin)
    for (re, im), (se, _), (rr, ri) in zip(spec.eigenvalues, spec.eigenvalues_stderr,
                                           spec.rates, strict=True):
        mu = f"{re:.6g}" + (f"{im:+.3g}j" if im else "")
        rate = f"{rr:.4g}" + (f"{ri:+.3g}j" if ri else "")
        print(f"  mu   = {mu} ± {se:.2g}   (log(mu)/T = {rate})")
    print(f"  {'stable' if spec.stable else 'unstable'} (confidence {spec.confidence:.3f})")
    return 0


def _print_linearization(name: str, phi: CoarseTimestepper, lin: Any) -> None:
    m = phi.dim
    print(f"{name} at {_format_vector(phi.model.coarse_names, lin.x)}, "
          f"{phi.model.parameter} = {lin.p:g} (T = {lin.horizon:g}, {lin.coarse_steps} coarse "
          f"steps, {lin.method})")
    for i in range(m):
        row = "  ".join(f"{lin.A[i, j]: .6g} ± {lin.A_stderr[i, j]:.2g}" for j in range(m))
        print(f"  A[{i}] = {row}")
    print("  B    = " + "  ".join(f"{b: .6g} ± {e:.2g}" for b, e in
                                 zip(lin.B, lin.B_stderr, strict=True)))


def _default_detectors(registry: Registry, continuator: str) -> list[str]:
    """Registry names of the detectors a continuator uses by default."""
    factory = registry.get("continuator", continuator).factory
    fields = attrs.fields_dict(factory) if attrs.has(factory) else {}
    default = fields["detectors"].default if "detectors" in fields else ()
    if isinstance(default, attrs.Factory):  # type: ignore[arg-type]
        default = default.factory()
    names = (registry.name_of("detector", d) for d in default)
    return [n for n in names if n is not None]


def _components(args: argparse.Namespace, registry: Registry,
                options: dict[str, Any]) -> dict[str, Any]:
    """The components chosen with --estimator/--designer/--detector, each with the dotted
    options meant for it (``estimator.NAME=V``, ``designer.NAME=V``, ``DETECTOR.NAME=V``),
    which are taken out of ``options``."""
    from coarseframe.run import Choice

    def take(prefix: str) -> dict[str, Any]:
        mine = {k.partition(".")[2]: options.pop(k) for k in list(options)
                if k.startswith(prefix + ".")}
        return mine

    chosen: dict[str, Any] = {}
    for kind in ("estimator", "designer"):
        name, params = getattr(args, kind), take(kind)
        if name is None and params:
            raise InputError(f"--option {kind}.{next(iter(params))}=... needs --{kind} NAME "
                             f"(the {kind} it configures)")
        if name is not None:
            chosen[kind] = Choice(name, params)
    names = args.detectors
    if names is None:
        named = _default_detectors(registry, args.continuator)
        if any(k.partition(".")[0] in named for k in options):
            names = named  # options for a default detector: choose the defaults explicitly
    if names is not None:
        names = [] if names == ["none"] else names
        chosen["detectors"] = tuple(Choice(n, take(n)) for n in names)
    dotted = sorted(k for k in options if "." in k)
    if dotted:
        raise InputError(f"--option {dotted[0]}: no chosen component is called "
                         f"{dotted[0].partition('.')[0]!r} (prefix options with estimator., "
                         "designer. or a detector's name)")
    return chosen


def _continuation_params(args: argparse.Namespace, model: Any,
                         params: dict[str, Any]) -> dict[str, Any]:
    if args.p_range is not None:
        params["p_range"] = tuple(args.p_range)
    elif "p_range" not in params and getattr(model, "trace_range", None) is not None:
        params["p_range"] = tuple(model.trace_range)
    return params


def _start(args: argparse.Namespace) -> Any:
    """The trace's start from --from/--to (two known points) or --p-start (simulate there)."""
    from coarseframe.continuators import Start

    if (args.start is None) != (args.end is None):
        raise InputError("--from and --to go together: give both starting points, or neither")
    if args.start is not None:
        if args.p_start is not None:
            raise InputError("--p-start cannot be combined with --from/--to")
        return Start.from_points(args.start[:-1], args.start[-1], args.end[:-1], args.end[-1])
    if args.p_start is not None:
        return Start.at_parameter(args.p_start, x=args.x_start,
                                  direction=-1 if args.downward else 1)
    if args.downward:
        raise InputError("--downward needs --p-start (where to start going down in p)")
    if args.x_start is not None:
        raise InputError("--x-start needs --p-start (the parameter value to simulate at)")
    return None


def _output(option: str, path: str | None, kind: str) -> Any:
    """An output to check before the run (None when the option was not given)."""
    from coarseframe.log.outputs import Output

    return None if path is None else Output(option, path, kind)


def cmd_trace(args: argparse.Namespace, registry: Registry) -> int:
    from coarseframe.log import Recorder
    from coarseframe.log.commands import recorded_run
    from coarseframe.log.outputs import check_outputs, writing
    from coarseframe.progress import Progress
    from coarseframe.run import TraceConfig, run_trace

    model_params = parse_assignments(args.params)
    model = registry.create("timestepper", args.model, **model_params)
    options = parse_assignments(args.options, flag="--option")
    components = _components(args, registry, options)
    config = TraceConfig(model=args.model, model_params=model_params,
                         continuator=args.continuator,
                         continuator_params=_continuation_params(args, model, options),
                         start=_start(args), executor=executor_choice(args), **components,
                         **({} if args.seed is None else {"seed": args.seed}))
    # every name and option checked before anything runs
    _check_trace_options(args, model, config.continuation(registry))
    from coarseframe.observable import Observable

    observable = Observable.of_model(model, len(model.coarse_names), args.observable)
    out = log_path(args)
    check_outputs([_output("--out", out, "log"), _output("--json", args.json, "json"),
                   _output("--plot", args.plot, "png"),
                   _output("--plot-eigenvalues", args.plot_eigenvalues, "png")],
                  force=args.force)  # all before the run: it may take an hour
    observers = [] if args.quiet else [Progress(model.parameter, model.coarse_names,
                                                observable=observable)]
    recorder = Recorder(out, overwrite=args.force, stop_run_on_failure=True)
    branch = recorded_run(out, recorder, registry, lambda counting: run_trace(
        config, registry=registry, observers=[*counting, recorder, *observers],
        scheduler=args.scheduler))
    others = len(branch.special_points) - len(branch.folds)
    print(f"{args.model}: {len(branch.points)} points, {len(branch.folds)} fold(s)"
          f"{f', {others} other special point(s)' if others else ''}, stopped: "
          f"{branch.stop_reason}; {branch.coarse_steps} coarse steps after the start "
          f"({branch.realization_runs} realization-runs of T = {model.horizon:g}"
          f"{f', {branch.events:.4g} simulated events' if branch.events else ''}); log: {out}",
          file=sys.stderr)
    _report(branch, model.coarse_names, args.json, observable)
    if args.plot:
        from coarseframe.run import plot_with_reference

        with writing("--plot", args.plot):
            plot_with_reference(branch, model, registry, args.plot, args.observable)
    if args.plot_eigenvalues:
        from coarseframe import plot

        with writing("--plot-eigenvalues", args.plot_eigenvalues):
            plot.save(plot.plot_eigenvalues(branch, horizon=model.horizon),
                      args.plot_eigenvalues)
    return 0


def _report(branch: Any, names: Sequence[str], json_path: str | None,
            observable: Any = None) -> None:
    """A traced branch's special points, one line each, and its JSON to ``json_path``."""
    from coarseframe.log.outputs import write_text
    from coarseframe.progress import summarize_state

    for special in branch.special_points:
        state = summarize_state(tuple(names), special.x, observable)
        print(f"  {special.kind}: {branch.parameter} = {special.p:.6g} ± {special.p_stderr:.2g} "
              f"at {state}", file=sys.stderr)
    if json_path:
        write_text("--json", json_path, json.dumps(serialize.to_plain(branch), indent=1))


def _curve_model(args: argparse.Namespace, registry: Registry, curve: type[Any]) -> Any:
    """The model of ``args``, once ``curve`` (a :mod:`coarseframe.codim2` curve class)
    accepts it and --second: before anything runs or a log is created."""
    model = registry.create("timestepper", args.model, **parse_assignments(args.params))
    curve.check(model, args.second)
    return model


def _branch_config(args: argparse.Namespace, model: Any) -> Any:
    """The one-parameter trace a curve starts from: Newton over the model's trace range
    (serially: the curves are traced for deterministic models only, where the seed changes
    nothing, so it is 0 unless --seed says)."""
    from coarseframe.run import TraceConfig

    window = tuple(getattr(model, "trace_range", model.parameter_bounds))
    return TraceConfig(model=args.model, model_params=parse_assignments(args.params),
                       continuator="newton", continuator_params={"p_range": window},
                       executor="serial", seed=0 if args.seed is None else args.seed)


def _curve_config(args: argparse.Namespace, model: Any, kind: str, start: SpecialPoint,
                  direction: int = 1, **options: Any) -> Any:
    """The run that traces the curve of ``kind`` through ``start`` in --second, within
    --p-range, up (``direction`` 1) or down: the curve's map, its starting points (solved
    here, by Newton on the map) and the Newton continuator's options, as the run's config."""
    from coarseframe.codim2 import start_curve

    begun = start_curve(kind, model, start, args.second,
                        p_range=tuple(args.p_range) if args.p_range else None,
                        first_step=direction * 1e-3, **options)
    return attrs.evolve(_branch_config(args, model), continuator_params=begun.options,
                        start=begun.start, curve=begun.curve.describe())


def _nearest(branch: Branch, kind: str, near: float | None, what: str) -> SpecialPoint:
    """The branch's special point of ``kind`` nearest ``near`` in p (None: the first the
    branch meets); an InputError naming the branch ``what`` when it has none."""
    found = [s for s in branch.special_points if s.kind == kind]
    if not found:
        lo, hi = min(branch.p), max(branch.p)
        raise InputError(f"the {what} branch over {branch.parameter} in [{lo:g}, {hi:g}] has "
                         f"no {'fold' if kind == 'fold' else 'Hopf point'} to continue")
    return min(found, key=lambda f: abs(f.p - (found[0].p if near is None else near)))


def _add_sweep_arguments(parser: argparse.ArgumentParser, followed: str) -> None:
    parser.add_argument("--sweep", action="store_true",
                        help=f"sweep the second parameter, locating {followed} by local "
                             "traces (the default for stochastic models; "
                             "docs/two-parameter.md)")
    parser.add_argument("--step", type=_nonzero, metavar="D",
                        help="sweep: change of the second parameter between local traces, "
                             "its sign the direction (implies --sweep; default: automatic)")
    parser.add_argument("--option", dest="options", action="append", default=[],
                        metavar="NAME=VALUE",
                        help="sweep option (implies --sweep): steps, first_step, approach, "
                             "spread, radius, max_points, halvings, retries, max_values, "
                             "fit_values, cusp_terms, polish, polish_iterations "
                             "(docs/two-parameter.md), repeatable")


def _sweeps(args: argparse.Namespace, registry: Registry) -> bool:
    """Whether a curve command sweeps: asked to, or a stochastic model's."""
    return bool(args.sweep or args.step is not None or args.options or registry.create(
        "timestepper", args.model, **parse_assignments(args.params)).stochastic)


def cmd_fold_sweep(args: argparse.Namespace, registry: Registry) -> int:
    """Trace the branch, then sweep its two folds in --second to their cusp (``hopf-curve``:
    its Hopf point to where it ends; stochastic models, or --sweep): points with standard
    errors, the cusp (or Bogdanov-Takens point) fitted; the branch and every local trace are
    runs of the log --out (:mod:`coarseframe.log.sweep`), whose Command record carries the
    seed's entropy, drawn here when --seed is not given."""
    from coarseframe.codim2 import _second_bounds
    from coarseframe.log.commands import record_runs
    from coarseframe.log.outputs import check_outputs, writing
    from coarseframe.log.sweep import logged_sweep
    from coarseframe.sweep import (
        SWEEP, FoldSweep, HopfSweep, SweepResult, SweepStart, SweepValue)

    model = registry.create("timestepper", args.model, **parse_assignments(args.params))
    _second_bounds(model, args.second)  # a mistake in them first, then outputs
    hopf = args.command == "hopf-curve"
    if hopf and (args.folds or args.max_points is not None):
        raise InputError(f"{'--folds' if args.folds else '--max-points'}: not with a sweep "
                         "(it follows the Hopf point alone; its local traces' points are "
                         "--option max_points=N)")
    options = parse_assignments(args.options, flag="--option")
    sweep = (HopfSweep if hopf else FoldSweep).from_options(step=args.step, **options)
    out = log_path(args)
    check_outputs([_output("--out", out, "log"), _output("--json", args.json, "json"),
                   _output("--plot", args.plot, "png")], force=args.force)
    if args.seed is None:
        args.seed = int(np.random.SeedSequence().entropy)
    branch, result = record_runs(args, registry, out, lambda run: logged_sweep(
        run, args.model, args.second, params=parse_assignments(args.params), registry=registry,
        p_range=tuple(args.p_range) if args.p_range else None, near=args.near,
        seed=args.seed, executor=executor_choice(args) or "auto", sweep=sweep,
        observers=[run]), topic_classes={SWEEP: [SweepStart, SweepValue, SweepResult]})
    curve = result.curve
    names = (*model.coarse_names, model.parameter)
    start = ", ".join(f"{f[0].p:.6g}" for f in result.folds)
    print(f"{args.model}: the {sweep.kind} point(s) at {model.parameter} = {start} swept in "
          f"{args.second}: {len(curve.points)} {sweep.kind} points at {len(result.values)} "
          "values "
          f"({len(result.tried)} local traces' values tried), stopped: {curve.stop_reason}; "
          f"{branch.coarse_steps} + {curve.coarse_steps} coarse steps (branch + sweep); "
          f"seed entropy {result.entropy}; log: {out}", file=sys.stderr)
    if result.cusp is None and (len(result.folds) == 2 or curve.stop_reason == "vanished"):
        print(f"  no {'cusp' if not hopf else 'Bogdanov-Takens point'} fitted: "
              f"{sweep.kind} points were found at {len(result.values) - 1} swept value(s), "
              "the fit needs 3" + (" where the frequency falls" if hopf else ""),
              file=sys.stderr)
    _report(curve, names, args.json)
    if args.plot:
        from coarseframe import plot

        with writing("--plot", args.plot):
            reference = None if hopf else _reference_fold_curve(registry, model, args, curve)
            plot.save(plot.plot_fold_band(curve, first=model.parameter, reference=reference,
                                          kind=sweep.kind), args.plot)
    return 0


def _reference_fold_curve(registry: Registry, model: Any, args: argparse.Namespace,
                          curve: Branch) -> Branch | None:
    """The exact fold curve of a stochastic model's ``reference_model`` (its mean field) over
    the swept window, for the figure (None for a deterministic model, or where the exact
    continuation fails: the figure goes without it)."""
    from coarseframe.codim2 import trace_fold_curve
    from coarseframe.testing import reference_for

    if not model.stochastic or getattr(model, "reference_model", None) is None:
        return None
    try:
        exact = reference_for(registry, model)
        window = tuple(getattr(exact, "trace_range", exact.parameter_bounds))
        with CoarseTimestepper(exact, executor="serial") as phi:
            from coarseframe.continuators import NewtonContinuator

            branch = NewtonContinuator(p_range=window).trace(phi)
        values = [pt.p for pt in curve.points]
        span = max(values) - min(values)
        return trace_fold_curve(exact, branch.folds[0], args.second,
                                p_range=(min(values) - 0.05 * span, max(values) + span))
    except (CoarseframeError, IndexError) as exc:
        logging.getLogger(__name__).warning("no reference fold curve for the figure: %s", exc)
        return None


def cmd_fold_curve(args: argparse.Namespace, registry: Registry) -> int:
    """Trace the branch (Newton, the model's trace range), take its fold nearest --near and
    continue it in --second through its cusp; both runs go to the log --out. A stochastic
    model's (or with --sweep, --step or --option) by the sweep of :mod:`coarseframe.sweep`
    (:func:`cmd_fold_sweep`)."""
    if _sweeps(args, registry):
        return cmd_fold_sweep(args, registry)
    from coarseframe.codim2 import FoldCurve
    from coarseframe.log.commands import record_runs
    from coarseframe.log.outputs import check_outputs, writing

    model = _curve_model(args, registry, FoldCurve)  # a mistake in them first, then outputs
    out = log_path(args)
    check_outputs([_output("--out", out, "log"), _output("--json", args.json, "json"),
                   _output("--plot", args.plot, "png")], force=args.force)
    names = (*model.coarse_names, model.parameter)

    def traced(run: Callable[[Any], Branch]) -> tuple[SpecialPoint, Branch]:
        fold = _nearest(run(_branch_config(args, model)), "fold", args.near, args.model)
        return fold, run(_curve_config(args, model, "fold", fold))

    fold, curve = record_runs(args, registry, out, traced)
    print(f"{args.model}: the fold at {model.parameter} = {fold.p:.8g} continued in "
          f"{args.second}: {len(curve.points)} points, stopped: {curve.stop_reason}; "
          f"{curve.coarse_steps} coarse steps; log: {out}", file=sys.stderr)
    _report(curve, names, args.json)
    if args.plot:
        from coarseframe import plot

        with writing("--plot", args.plot):
            plot.save(plot.plot_branch(curve, observable=model.parameter, coarse_names=names),
                      args.plot)
    return 0


def cmd_hopf_curve(args: argparse.Namespace, registry: Registry) -> int:
    """Trace the branch, take its Hopf point nearest --near and continue it in --second both
    ways (to Bogdanov-Takens points, then on as neutral saddles); with --folds the fold
    curve through the branch's fold nearest that point too, both ways."""
    from coarseframe.codim2 import HopfCurve, pair_frequencies
    from coarseframe.continuators import NewtonContinuator
    from coarseframe.log.commands import record_runs
    from coarseframe.log.outputs import check_outputs, write_text, writing

    if _sweeps(args, registry):
        return cmd_fold_sweep(args, registry)
    args.max_points = 80 if args.max_points is None else args.max_points
    NewtonContinuator(max_points=args.max_points)  # refused before the branch is traced
    model = _curve_model(args, registry, HopfCurve)  # a mistake in them first, then outputs
    out = log_path(args)
    check_outputs([_output("--out", out, "log"), _output("--json", args.json, "json"),
                   _output("--plot", args.plot, "png")], force=args.force)
    names = (*model.coarse_names, model.parameter)
    traced: dict[str, list[Any]] = {"hopf": [], "fold": []}

    def trace_all(run: Callable[[Any], Branch]) -> None:
        branch = run(_branch_config(args, model))
        hopf = _nearest(branch, "hopf", args.near, args.model)
        starts = [("hopf", hopf)]
        if args.folds:
            starts.append(("fold", _nearest(branch, "fold", hopf.p, args.model)))
        for kind, start in starts:
            for direction in (1, -1):
                curve = run(_curve_config(args, model, kind, start, direction,
                                          max_points=args.max_points))
                print(f"{args.model}: the {'Hopf point' if kind == 'hopf' else kind} at "
                      f"{model.parameter} = {start.p:.8g} "
                      f"continued in {args.second}, {'up' if direction > 0 else 'down'}: "
                      f"{len(curve.points)} points, stopped: {curve.stop_reason}; "
                      f"{curve.coarse_steps} coarse steps", file=sys.stderr)
                _report(curve, names, None)
                traced[kind].append(curve)

    record_runs(args, registry, out, trace_all)
    print(f"{args.model}: log: {out}", file=sys.stderr)
    frequencies = [pair_frequencies(model, args.second, c) for c in traced["hopf"]]
    for curve, frequency in zip(traced["hopf"], frequencies, strict=True):
        hopf_part = np.isfinite(frequency)
        if np.any(hopf_part):
            print(f"  frequency arg(mu)/T along the Hopf curve: {np.min(frequency[hopf_part]):.6g}"
                  f" to {np.max(frequency[hopf_part]):.6g}"
                  + (f"; {int(np.sum(~hopf_part))} points past a Bogdanov-Takens point are "
                     "neutral saddles" if not np.all(hopf_part) else ""), file=sys.stderr)
    if args.json:
        curves = []
        for curve, frequency in zip(traced["hopf"], frequencies, strict=True):
            plain = serialize.to_plain(curve)
            plain["frequency"] = [float(f) if np.isfinite(f) else None for f in frequency]
            curves.append(plain)
        write_text("--json", args.json, json.dumps(
            {"hopf_curves": curves,
             "fold_curves": [serialize.to_plain(c) for c in traced["fold"]]}, indent=1))
    if args.plot:
        from coarseframe import plot

        with writing("--plot", args.plot):
            plot.save(plot.plot_two_parameter(traced["hopf"], traced["fold"],
                                              hopf_frequencies=frequencies,
                                              first=model.parameter,
                                              title=f"{args.model}: two-parameter diagram"),
                      args.plot)
    return 0


RECORDED_COMMANDS: dict[str, Command] = {"fold-curve": cmd_fold_curve,
                                         "hopf-curve": cmd_hopf_curve}
"""The commands whose logs hold several runs and a :class:`~coarseframe.run.Command` record,
by name: ``resume`` redoes them from their logs."""


def cmd_point(args: argparse.Namespace, registry: Registry) -> int:
    from coarseframe.continuation import (
        ContinuationConfig,
        Stages,
        describe_point,
        make_point,
        paper_step,
    )
    from coarseframe.design import PolePlacement
    from coarseframe.feedback import FeedbackCorrector
    from coarseframe.log.outputs import check_outputs, writing
    from coarseframe.observe import Broadcast, Collect

    check_outputs([_output("--plot", args.plot, "png")])
    collect = Collect()
    linearizer = registry.create("estimator", "finite-difference")
    with open_timestepper(args, registry) as phi:
        _check_pole_count("--poles", args.poles, phi.dim, args.model)
        first, second = (describe_point(phi, x[:-1], x[-1], linearizer, Broadcast())[0]
                         for x in (args.start, args.end))
        corrector = FeedbackCorrector(PolePlacement(poles=args.poles), fast=0.0,
                                      noise_budget=None)  # exactly the poles asked for
        config = ContinuationConfig(max_iterations=args.max_iterations)
        correction, arc, lin = paper_step(phi, first, second, args.step,
                                          Stages(linearizer, corrector), config,
                                          observers=[collect])
    designs = collect.of("design")
    design = designs[-1] if designs else None
    result = {"model": args.model, "parameter": phi.model.parameter,
              "settled": correction.success, "message": correction.message,
              "iterations": correction.iterations, "A": lin.A.tolist(),
              "A_stderr": lin.A_stderr.tolist(), "B": lin.B.tolist(),
              "B_stderr": lin.B_stderr.tolist(), "a": arc.a.tolist(), "beta": arc.beta,
              "K": design.K.tolist() if design else None,
              "transient": [{"k": it.k, "x": it.x.tolist(), "p": it.p, "q": it.q, "g": it.g}
                            for it in correction.history]}
    if correction.success:
        point = make_point(correction, arc, lin, Work(correction.coarse_steps))
        result.update(x=point.x.tolist(), x_stderr=point.x_stderr.tolist(), p=point.p,
                      p_stderr=point.p_stderr)
    if args.plot:
        from coarseframe import plot

        target = (result["x"], result["p"]) if correction.success else None
        with writing("--plot", args.plot):
            plot.save(plot.plot_transients(correction.history, parameter=phi.model.parameter,
                                           coarse_names=phi.model.coarse_names, target=target),
                      args.plot)
    if args.json:
        _print_json(result)
        return 0 if correction.success else 1
    names = phi.model.coarse_names
    a = ", ".join(f"{v:.4g}" for v in arc.a)
    print(f"predictor estimates: A = {_matrix(lin.A, lin.A_stderr)}, "
          f"B = {_matrix(lin.B, lin.B_stderr)}; a = [{a}], beta = {arc.beta:.4g}")
    if design is not None:
        gains = ", ".join(f"{k:.4g}" for k in design.K.reshape(-1))
        placed = [f"{re:.6g}" + (f"{im:+.6g}j" if im else "")
                  for re, im in design.requested_poles]
        added = len(placed) - len(args.poles)
        note = f" ({added} added by halving the last)" if added > 0 else ""
        print(f"poles [{', '.join(placed)}]{note} -> K = [{gains}] (u = -K z)")
    if not correction.success:
        print(f"did not settle: {correction.message}")
        return 1
    print(f"settled after {correction.iterations} iterations at "
          f"{_format_vector(names, np.array(result['x']), np.array(result['x_stderr']))}, "
          f"{phi.model.parameter} = {result['p']:.5g} ± {result['p_stderr']:.2g}")
    return 0


def _check_pole_count(option: str, poles: Sequence[Any], dim: int, model: str) -> None:
    """The augmented model has m + 1 modes: more poles could only be dropped unseen."""
    if len(poles) > dim + 1:
        raise InputError(f"{option}: {len(poles)} poles given, but the augmented model of "
                         f"{model} has m + 1 = {dim + 1} modes ({dim} coarse variable(s) and "
                         f"the arclength integrator); give at most {dim + 1}")


def _check_trace_options(args: argparse.Namespace, model: Any, continuator: Any) -> None:
    """What only the model can judge: p_range inside its parameter_bounds, finite when the user
    gave it, and no more poles than its augmented model has modes."""
    p_range = getattr(continuator, "p_range", None)
    given = args.p_range is not None or any(o.partition("=")[0].strip() == "p_range"
                                            for o in args.options)
    if p_range is not None:
        lo, hi = p_range
        bound_lo, bound_hi = model.parameter_bounds
        if given and not (math.isfinite(lo) and math.isfinite(hi)):
            raise InputError(f"p_range = ({lo}, {hi}) must be finite")
        if lo < bound_lo or hi > bound_hi:
            if not given and getattr(model, "trace_range", None) is None:
                raise InputError(f"{args.model} declares no trace_range: give the window to "
                                 f"trace with --p-range LO HI ({model.parameter} accepts "
                                 f"{format_range(bound_lo, bound_hi)})")
            source = "--p-range/--option p_range" if given else f"{args.model}'s trace_range"
            raise InputError(f"p_range = ({lo}, {hi}) ({source}) reaches outside the accepted "
                             f"range of {model.parameter}, {format_range(bound_lo, bound_hi)}")
    poles = getattr(continuator, "poles", None)
    if poles is None:  # a designer chosen by name or object holds its own
        poles = getattr(getattr(continuator, "designer", None), "poles", None)
    if poles is not None:
        _check_pole_count("--option poles", poles, len(model.coarse_names), args.model)


def _matrix(values: np.ndarray, errors: np.ndarray) -> str:
    """``[1.0224 ± 0.0041]`` style, rows separated by ``;``."""
    rows = np.atleast_2d(values)
    errs = np.atleast_2d(errors)
    return "[" + "; ".join(", ".join(f"{v:.5g} ± {e:.2g}" for v, e in zip(r, q, strict=True))
                           for r, q in zip(rows, errs, strict=True)) + "]"


def _pair(text: str) -> list[float]:
    values = _vector(text)
    if len(values) < 2:
        raise argparse.ArgumentTypeError(f"expected X,P (state then parameter), got {text!r}")
    return values


def add_log_arguments(parser: argparse.ArgumentParser, command: str) -> None:
    """--out and --force: the MCAP log of every command that runs a continuation."""
    parser.add_argument("--out", help=f"MCAP log (default: {command}-MODEL-TIME.mcap); an "
                                      "existing log is refused unless --force")
    parser.add_argument("--force", action="store_true",
                        help="replace an existing log at --out (never a file of another kind)")


def log_path(args: argparse.Namespace) -> str:
    """--out, or the default ``COMMAND-MODEL-TIME.mcap`` in the current directory."""
    return args.out or f"{args.command}-{args.model}-{time.strftime('%Y%m%d-%H%M%S')}.mcap"


def _add_curve_arguments(parser: argparse.ArgumentParser, what: str) -> None:
    """The model, --second, --near, --p-range, --out and --force of the two-parameter
    commands (``what``: the kind of point continued)."""
    add_model_arguments(parser)
    add_log_arguments(parser, parser.prog.split()[-1])
    parser.add_argument("--second", required=True, metavar="NAME",
                        help=f"the model option to continue the {what} in (`coarseframe "
                             "plugins --options MODEL` lists them)")
    parser.add_argument("--near", type=_finite, metavar="P",
                        help=f"continue the {what} nearest this value of the bifurcation "
                             "parameter (default: the first one the branch meets)")
    parser.add_argument("--p-range", type=_finite, nargs=2, metavar=("LO", "HI"),
                        help="window of the second parameter (default: its accepted range)")


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="coarseframe",
        description="Coarse bifurcation diagrams of microscopic simulators by feedback control.")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    plugins = commands.add_parser("plugins", help="list every registered component")
    plugins.add_argument("--json", action="store_true", help="machine-readable output")
    plugins.add_argument("--options", metavar="NAME",
                         help="the parameters of component NAME: meaning, default, range")
    plugins.add_argument("--reference", action="store_true",
                         help="every built-in component's options, as Markdown")
    plugins.set_defaults(run=cmd_plugins)

    step = commands.add_parser("step", help="one coarse timestep: mean and standard error")
    add_model_arguments(step)
    add_point_arguments(step)
    step.add_argument("--json", action="store_true", help="machine-readable output")
    step.set_defaults(run=cmd_step)

    estimate = commands.add_parser("estimate", help="A = dPhi/dx, B = dPhi/dp and eigenvalues, "
                                                    "with standard errors")
    add_model_arguments(estimate)
    add_point_arguments(estimate)
    estimate.add_argument("--estimator", default="stability", metavar="NAME",
                          help="estimator (default: stability; see `coarseframe plugins`)")
    estimate.add_argument("--points", type=int, default=None,
                          help="perturbations per side, for estimators that take it "
                               "(stability: 1 = central differences, >1 = regression)")
    estimate.add_argument("--option", dest="options", action="append", default=[],
                          metavar="NAME=VALUE", help="estimator parameter (repeatable)")
    estimate.add_argument("--json", action="store_true", help="machine-readable output")
    estimate.set_defaults(run=cmd_estimate)

    trace = commands.add_parser("trace", help="trace the coarse bifurcation diagram")
    add_model_arguments(trace)
    trace.add_argument("--continuator", default="feedback", metavar="NAME",
                       help="feedback (the paper's method), newton, or any registered "
                            "continuator (default: feedback)")
    trace.add_argument("--estimator", metavar="NAME",
                       help="linearizing estimator of A and B (default: finite-difference)")
    trace.add_argument("--designer", metavar="NAME",
                       help="feedback designer (default: pole placement at the poles option)")
    trace.add_argument("--detector", dest="detectors", action="append", metavar="NAME",
                       help="special-point detector, repeatable (default: fold; 'none': "
                            "no detection)")
    trace.add_argument("--p-range", type=_finite, nargs=2, metavar=("LO", "HI"),
                       help="parameter range (default: the model's suggested range)")
    trace.add_argument("--from", dest="start", type=_pair, metavar="X0,P0",
                       help="start from two known points (with --to) instead of simulating")
    trace.add_argument("--to", dest="end", type=_pair, metavar="X1,P1")
    trace.add_argument("--p-start", type=_finite, metavar="P",
                       help="simulate to a steady state at P and start there (default: the "
                            "lower end of the range)")
    trace.add_argument("--downward", action="store_true",
                       help="with --p-start: trace towards decreasing p")
    trace.add_argument("--x-start", type=_vector, metavar="X",
                       help="with --p-start: the state the simulation starts from (default: "
                            "the model's start_state, or the middle of its coarse bounds)")
    trace.add_argument("--option", dest="options", action="append", default=[],
                       metavar="NAME=VALUE",
                       help="continuator parameter, e.g. --option max_points=40; a "
                            "component's with its prefix: estimator.NAME=, designer.NAME=, "
                            "DETECTOR.NAME= (repeatable; `coarseframe plugins --options NAME` "
                            "lists them)")
    add_log_arguments(trace, "trace")
    trace.add_argument("--json", metavar="FILE", help="write the branch as JSON")
    trace.add_argument("--plot", type=png_argument, metavar="FILE.png",
                       help="write the bifurcation diagram")
    trace.add_argument("--plot-eigenvalues", type=png_argument, metavar="FILE.png",
                       help="write the multipliers along the branch (paper Fig. 2)")
    trace.add_argument("--quiet", action="store_true", help="no progress lines")
    from coarseframe.log.commands import add_observable_argument

    add_observable_argument(trace)
    trace.set_defaults(run=cmd_trace)

    curve = commands.add_parser(
        "fold-curve", help="a fold continued in a second parameter, through its cusp: "
                           "exactly for deterministic models, by a sweep with confidence "
                           "bands for stochastic ones")
    _add_curve_arguments(curve, "fold")
    _add_sweep_arguments(curve, "both folds")
    curve.add_argument("--json", metavar="FILE", help="write the fold curve as JSON")
    curve.add_argument("--plot", type=png_argument, metavar="FILE.png",
                       help="write the fold curve: the bifurcation parameter against the "
                            "second")
    curve.set_defaults(run=cmd_fold_curve)

    hopf = commands.add_parser(
        "hopf-curve", help="a Hopf point continued in a second parameter, both ways, to its "
                           "Bogdanov-Takens points (deterministic models)")
    _add_curve_arguments(hopf, "Hopf point")
    hopf.add_argument("--folds", action="store_true",
                      help="also continue the branch's fold nearest the Hopf point, both ways "
                           "(for the figure: fold and Hopf curves meet at the BT points)")
    hopf.add_argument("--max-points", type=int, metavar="N",
                      help="points on each curve, each way (3 or more; default 80): past a "
                           "Bogdanov-Takens point the curve goes on as neutral saddles "
                           "(not with a sweep)")
    _add_sweep_arguments(hopf, "the Hopf point")
    hopf.add_argument("--json", metavar="FILE",
                      help="write the curves (with the frequency along the Hopf curves) as "
                           "JSON")
    hopf.add_argument("--plot", type=png_argument, metavar="FILE.png",
                      help="write the two-parameter diagram: the bifurcation parameter "
                           "across, the second up")
    hopf.set_defaults(run=cmd_hopf_curve)

    point = commands.add_parser(
        "point", help="one feedback step from two given points (the paper's Fig. 3)")
    add_model_arguments(point)
    point.add_argument("--from", dest="start", type=_pair, required=True, metavar="X0,P0")
    point.add_argument("--to", dest="end", type=_pair, required=True, metavar="X1,P1")
    point.add_argument("--step", type=_positive, required=True, metavar="DS",
                       help="arclength step, natural units")
    point.add_argument("--poles", type=_vector, default=[0.93, 0.91], metavar="P1,P2",
                       help="closed-loop poles (default: the paper's 0.93,0.91)")
    point.add_argument("--max-iterations", type=int, default=400)
    point.add_argument("--json", action="store_true", help="machine-readable output")
    point.add_argument("--plot", type=png_argument, metavar="FILE.png",
                       help="closed-loop transients (Figs. 3-4)")
    point.set_defaults(run=cmd_point)

    from coarseframe.log.commands import register

    register(commands)  # show, replay, resume
    for name in ("resume", "show"):  # they simulate too (the resumed run, the --plot reference)
        add_timeout_argument(commands.choices[name])
    add_executor_arguments(commands.choices["resume"], default=None,
                           default_help="the one the log's run used")
    return parser


class OncePerMessage(logging.Filter):
    """Lets the first record of each message template through and counts the repeats (a
    trace may meet the same estimation warning at every point of a branch)."""

    def __init__(self) -> None:
        super().__init__()
        self.repeats: dict[str, int] = {}

    def filter(self, record: logging.LogRecord) -> bool:
        key = str(record.msg)
        if key in self.repeats:
            self.repeats[key] += 1
            return False
        self.repeats[key] = 0
        return True

    def summary(self) -> str | None:
        hidden = sum(self.repeats.values())
        return f"({hidden} repeated warning(s) not shown; -v shows all)" if hidden else None


def main(argv: Sequence[str] | None = None) -> int:
    if hasattr(signal, "SIGXFSZ") and threading.current_thread() is threading.main_thread():
        # past a file size limit (ulimit -f), write() then fails with EFBIG, which ends the run
        # with one line saying how far the log got, instead of the signal killing the process
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, or a usage mistake (already reported in one line)
        return exc.code if isinstance(exc.code, int) else EXIT_USAGE
    logging.basicConfig(level=logging.WARNING - 10 * args.verbose,
                        format="%(levelname)s %(name)s: %(message)s")
    once = OncePerMessage()
    if not args.verbose:
        for handler in logging.getLogger().handlers:
            handler.addFilter(once)
    run: Command = args.run
    from coarseframe.log.outputs import OutputError

    timeout = (step_timeout(args.timeout) if hasattr(args, "timeout")
               else contextlib.nullcontext())
    try:
        with timeout:
            return run(args, Registry())
    except OutputError as exc:
        print(f"coarseframe: error: {exc}", file=sys.stderr)
        return EXIT_WRITE_FAILED
    except CoarseframeError as exc:
        print(f"coarseframe: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt as exc:  # the message, if any, says what the log holds
        print(f"coarseframe: interrupted{f'; {exc}' if str(exc) else ''}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:  # output piped into `head`: stop quietly (Python docs' recipe)
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    finally:
        for handler in logging.getLogger().handlers:
            handler.removeFilter(once)
        if once.summary():
            print(once.summary(), file=sys.stderr)


