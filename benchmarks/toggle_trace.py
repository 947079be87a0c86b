"""The toggle switch's SSA (reaction-network plugin) traced through its folds with default
options, over several seeds: each fold against the mean field's (reaction-network-ode, the
same network's rate equations: folds at a1 = 3.2294 and 5.7961), in its own standard errors,
and what else the traces did (stop reason, extra folds, reversals of direction).

A fold is counted as covering the mean-field fold when it lies within 2 of its standard
errors; one more than 3 standard errors from both is reported as spurious. A trace that passes a fold it
already reported (p turning back over the same fold) has reversed its direction.

``--forward-differences`` traces with the estimator the plugin's first trace used (dense
finite differences, forward for stochastic models: the default before log format 4), whose
bias where Phi_T is curved pulls the middle branch's multiplier towards 1. The ``middle |mu|``
column is the median largest multiplier of the unstable points (the mean field's: 1.05 near
the folds to 1.17 between them).

    python benchmarks/toggle_trace.py [--volume 40] [--seeds 1 2 3 4] [--realizations 100]
        [--forward-differences]
"""

from __future__ import annotations

import argparse
import logging
import time

import numpy as np

from coarseframe import CoarseTimestepper, Registry
from coarseframe.run import Choice, TraceConfig, run_trace

P_RANGE = (2.0, 8.0)
FORWARD = Choice("finite-difference", {"one_sided": "auto", "grow_one_side": False})
"""Forward differences for stochastic models, as every trace took them before format 4."""


def mean_field_folds(registry: Registry, volume: float) -> list[float]:
    """The rate equations' folds, traced by the same framework (exact to 1e-7, the tests)."""
    model = registry.create("timestepper", "reaction-network-ode", volume=volume)
    branch = registry.create("continuator", "feedback", p_range=P_RANGE).trace(
        CoarseTimestepper(model))
    return sorted(f.p for f in branch.folds)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--volume", type=float, default=40.0)
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4])
    parser.add_argument("--realizations", type=int, default=100)
    parser.add_argument("--continuator", default="feedback")
    parser.add_argument("--forward-differences", action="store_true")
    args = parser.parse_args()
    logging.getLogger("coarseframe.jacobian").setLevel(logging.ERROR)
    registry = Registry()
    exact = mean_field_folds(registry, args.volume)
    print(f"toggle switch SSA, volume {args.volume:g}, {args.realizations} realizations, "
          f"{args.continuator}, p_range {P_RANGE}"
          f"{', forward differences' if args.forward_differences else ''}; mean-field folds "
          + ", ".join(f"{f:.4f}" for f in exact))
    print("| seed | points | coarse steps | stop | folds: a1 ± stderr (z against the nearest "
          "mean-field fold) | spurious | reversed | middle \\|mu\\| | seconds |")
    print("|---|---|---|---|---|---|---|---|---|")
    z_all, spurious_all, runs = [], 0, 0
    for seed in args.seeds:
        config = TraceConfig(model="reaction-network",
                             model_params={"volume": args.volume,
                                           "realizations": args.realizations},
                             continuator=args.continuator,
                             continuator_params={"p_range": P_RANGE}, seed=seed,
                             estimator=FORWARD if args.forward_differences else None)
        started = time.perf_counter()
        branch = run_trace(config, registry=registry)
        seconds = time.perf_counter() - started
        cells, seen, reversed_, spurious = [], set(), False, 0
        for fold in branch.folds:
            nearest = min(range(len(exact)), key=lambda i: abs(fold.p - exact[i]))
            z = (fold.p - exact[nearest]) / fold.p_stderr
            if abs(z) > 3:
                spurious += 1
            else:
                reversed_ |= nearest in seen
                seen.add(nearest)
                z_all.append(z)
            cells.append(f"{fold.p:.3f} ± {fold.p_stderr:.2g} ({z:+.1f})")
        spurious_all += spurious
        runs += 1
        middle = [float(np.abs(pt.eigenvalues[:, 0] + 1j * pt.eigenvalues[:, 1]).max())
                  for pt in branch.points if not pt.stable]
        print(f"| {seed} | {len(branch.points)} | {branch.coarse_steps} | "
              f"{branch.stop_reason} | {'; '.join(cells) or 'none'} | {spurious} | "
              f"{'yes' if reversed_ else 'no'} | "
              f"{f'{np.median(middle):.3f}' if middle else '-'} | {seconds:.0f} |", flush=True)
    z = np.array(z_all)
    if z.size:
        print(f"{z.size} folds near a mean-field fold in {runs} traces: z mean "
              f"{z.mean():+.2f}, sd {z.std(ddof=1) if z.size > 1 else float('nan'):.2f}, "
              f"within 2 sigma {np.mean(np.abs(z) <= 2):.0%}; {spurious_all} spurious")


if __name__ == "__main__":
    main()
