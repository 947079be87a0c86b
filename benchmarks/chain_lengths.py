"""Trace the NO chain's mean field at chain lengths it was not developed on, with default
options, and score the folds against the extended-system ones.

    python benchmarks/chain_lengths.py [--compartments 16,20,24,32] [--seed 1]
        [--set boundary=0.5 --set hop=1 ...]

The ``no-chain-ode`` plugin was developed at 16 compartments, where the default estimator
is dense (m <= ``dense_below``); from 17 on it is the slow subspace, and the diffusive
chain then has no clear gap between slow and fast multipliers. For each length and both
continuators it prints the points, the stop reason, coarse steps per point after the start
(the CLI's figure), the wall time, and each fold's relative error against
``coarseframe_no_chain.reference.folds`` (where that solve fails, as at 64 compartments,
the row says so and the folds are listed unscored). ``--set`` gives the chain other
parameters (the plugin's, e.g. the reservoir's coverage ``boundary`` or the hopping rate
``hop``), the reference the same.
"""

from __future__ import annotations

import argparse
import logging
import time

from coarseframe_no_chain.reference import folds

from coarseframe import CoarseTimestepper, Registry
from coarseframe.params import parse_assignments


def _error(p: float, reference: list[float]) -> str:
    """p's relative error against the nearest reference fold ('?' with none)."""
    if not reference:
        return "?"
    return f"{abs(p - min(reference, key=lambda r: abs(r - p))) / abs(p):.1e}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--compartments", default="16,20,24,32",
                        help="comma-separated chain lengths")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                        help="a parameter of the chain (repeatable)")
    args = parser.parse_args()
    params = parse_assignments(args.set)
    logging.getLogger("coarseframe").setLevel(logging.ERROR)
    registry = Registry()
    print("| M | continuator | points | stop | coarse steps / point | wall | folds (relative "
          "error) |")
    print("|---|---|---|---|---|---|---|")
    for m in (int(value) for value in args.compartments.split(",")):
        try:
            reference = [kr for kr, _ in folds(m, **params)]
        except RuntimeError as exc:  # the extended system's solve can fail at a flat fold
            print(f"| {m} | reference | {str(exc).splitlines()[0]} |")
            reference = []
        model = registry.create("timestepper", "no-chain-ode", compartments=m, **params)
        for name in ("feedback", "newton"):
            continuator = registry.create("continuator", name, p_range=model.trace_range)
            phi = CoarseTimestepper(model, seed=args.seed)
            started = time.perf_counter()
            branch = continuator.trace(phi)
            seconds = time.perf_counter() - started
            found = ", ".join(f"{f.p:.9g} ({_error(f.p, reference)})" for f in branch.folds)
            print(f"| {m} | `{name}` | {len(branch.points)} | {branch.stop_reason} | "
                  f"{branch.coarse_steps / len(branch.points):.1f} | {seconds:.1f} s | "
                  f"{found or 'none'} of {len(reference)} |")


if __name__ == "__main__":
    main()
