"""The ``coarseframe`` command line.

User mistakes (unknown names, values out of range, a failing simulator) print one line on
stderr and exit with status 2; only genuine bugs show a traceback.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from collections.abc import Callable, Sequence


import numpy as np

from coarseframe.coarse import CoarseTimestepper
from coarseframe.errors import CoarseframeError
from coarseframe.params import parse_assignments
from coarseframe.plugins import Registry

EXIT_USAGE = 2

Command = Callable[[argparse.Namespace, Registry], int]


def _vector(text: str) -> list[float]:
    """``"0.49"`` or ``"0.1,0.2"`` -> list of floats (argparse type)."""
    try:
        return [float(part) for part in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated numbers, got {text!r}") from None


def add_model_arguments(parser: argparse.ArgumentParser) -> None:
    """MODEL, --set, --seed and --executor: shared by every command that runs a simulator."""
    parser.add_argument("model", metavar="MODEL", help="timestepper name (see `coarseframe plugins`)")
    parser.add_argument("--set", dest="params", action="append", default=[], metavar="NAME=VALUE",
                        help="model parameter, e.g. --set sites=800x800 (repeatable)")
    parser.add_argument("--seed", type=int, default=None, help="root random seed (default: fresh)")
    parser.add_argument("--executor", default="auto",
                        choices=("auto", "serial", "processes", "threads"),
                        help="how realizations run (default: processes for stochastic models)")


def add_point_arguments(parser: argparse.ArgumentParser) -> None:
    """--x and --p: one coarse state and parameter value."""
    parser.add_argument("--x", type=_vector, required=True, metavar="X",
                        help="coarse state, comma-separated for m > 1")
    parser.add_argument("--p", type=float, default=None, metavar="P",
                        help="bifurcation parameter (default: the model's configured value)")


def open_timestepper(args: argparse.Namespace, registry: Registry) -> CoarseTimestepper:
    """Build the coarse timestepper described by the model arguments."""
    model = registry.create("timestepper", args.model, **parse_assignments(args.params))
    return CoarseTimestepper(model, seed=args.seed, executor=args.executor, name=args.model)


def point_parameter(args: argparse.Namespace, phi: CoarseTimestepper) -> float:
    return phi.model.parameter_default if args.p is None else args.p


def _format_vector(names: Sequence[str], values: np.ndarray,
                   errors: np.ndarray | None = None) -> str:
    if errors is None:
        return ", ".join(f"{n} = {v:.6g}" for n, v in zip(names, values, strict=True))
    return ", ".join(f"{n} = {v:.6g} ± {e:.2g}" for n, v, e in zip(names, values, errors,
                                                                    strict=True))


def cmd_plugins(args: argparse.Namespace, registry: Registry) -> int:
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
    if args.json:
        print(json.dumps({
            "model": args.model, "parameter": phi.model.parameter, "x": step.x.tolist(),
            "p": step.p, "horizon": step.horizon, "realizations": step.realizations,
            "mean": step.mean.tolist(), "stderr": step.stderr.tolist(),
            "seed": {"entropy": step.seed.entropy, "spawn_key": list(step.seed.spawn_key)},
            "seconds": elapsed}))
        return 0
    names = phi.model.coarse_names
    print(f"{args.model}: Phi_T at {_format_vector(names, step.x)}, "
          f"{phi.model.parameter} = {step.p:g}, T = {step.horizon:g}, "
          f"{step.realizations} realization(s)")
    print(f"  mean: {_format_vector(names, step.mean, step.stderr)} (± one standard error)")
    print(f"  {elapsed:.2f} s, seed entropy {step.seed.entropy}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="coarseframe",
        description="Coarse bifurcation diagrams of microscopic simulators by feedback control.")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    plugins = commands.add_parser("plugins", help="list every registered component")
    plugins.add_argument("--json", action="store_true", help="machine-readable output")
    plugins.set_defaults(run=cmd_plugins)

    step = commands.add_parser("step", help="one coarse timestep: mean and standard error")
    add_model_arguments(step)
    add_point_arguments(step)
    step.add_argument("--json", action="store_true", help="machine-readable output")
    step.set_defaults(run=cmd_step)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING - 10 * args.verbose,
                        format="%(levelname)s %(name)s: %(message)s")
    run: Command = args.run
    try:
        return run(args, Registry())
    except CoarseframeError as exc:
        print(f"coarseframe: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("coarseframe: interrupted", file=sys.stderr)
        return 130


