"""Are the error bars honest? Trace the KMC diagram for several seeds at a reduced lattice and
look at every traced point's distance from the mean-field curve in its own standard errors,
and at how often the fold intervals cover the mean-field folds.

For honest error bars the z-scores have standard deviation near 1, about 5 % of them lie
beyond 2 and almost none beyond 3, and the 2-sigma fold intervals cover the ODE folds about
95 % of the time (the lattice's finite-size shift of the folds is small at 40,000 sites
against their noise, which the per-fold z-scores show).

    python benchmarks/seed_study.py [--sites 40000] [--seeds 8] [--first-seed 1]
        [--continuator feedback]
        [--continuator-option loop_fit=true] [--continuator-option adaptive_ensemble=true]
"""

from __future__ import annotations

import argparse
import logging
import time

import numpy as np

from coarseframe import Registry
from coarseframe.params import parse_assignments
from coarseframe.run import TraceConfig, run_trace

FOLDS_KR = (26.020412504, 3.959587496)


def z_scores(ode, branch) -> list[float]:
    """Residual of equation (7) at each point after the start, over the error propagated from
    the point's joint (theta, kr) covariance (as benchmarks/trace_kmc.py)."""
    scores = []
    for point in branch.points[2:]:
        theta, kr = point.x[0], point.p
        gradient = np.array([float(ode.rate_dtheta(theta, kr)), float(ode.rate_dkr(theta))])
        error = float(np.sqrt(gradient @ point.z_covariance @ gradient))
        if error > 0:
            scores.append(float(ode.rate(theta, kr)) / error)
    return scores


def paired(folds) -> list[tuple[object, float]]:
    """Traced folds with the ODE folds they are scored against: the nearest pairs in kr
    first, each fold in one pair at most (an extra fold, or a missing one, then leaves the
    others' pairing alone)."""
    distances = sorted((abs(fold.p - exact), i, j) for i, fold in enumerate(folds)
                       for j, exact in enumerate(FOLDS_KR))
    traced, exacts, pairs = set(), set(), []
    for _, i, j in distances:
        if i not in traced and j not in exacts:
            traced.add(i)
            exacts.add(j)
            pairs.append((folds[i], FOLDS_KR[j]))
    return pairs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sites", type=int, default=40_000)
    parser.add_argument("--seeds", type=int, default=8)
    parser.add_argument("--first-seed", type=int, default=1,
                        help="the first of the seeds (the next --seeds - 1 follow)")
    parser.add_argument("--continuator", default="feedback")
    parser.add_argument("--continuator-option", action="append", default=[],
                        metavar="NAME=VALUE", help="an option of the continuator")
    args = parser.parse_args()
    options = parse_assignments(args.continuator_option, flag="--continuator-option")
    # at 40,000 sites a kr perturbation moves only some realizations; the estimator warns at
    # every point of the upper branch, which would bury the figures
    logging.getLogger("coarseframe.jacobian").setLevel(logging.ERROR)
    registry = Registry()
    ode = registry.create("timestepper", "no-oxidation-ode")
    scores: list[float] = []
    fold_z: list[float] = []
    missing = extra = 0
    steps: list[int] = []
    runs = 0
    started = time.perf_counter()
    for seed in range(args.first_seed, args.first_seed + args.seeds):
        config = TraceConfig(model="no-oxidation-kmc", model_params={"sites": args.sites},
                             continuator=args.continuator,
                             continuator_params={"p_range": (2.0, 30.0), **options},
                             seed=seed)
        branch = run_trace(config, registry=registry)
        scores += z_scores(ode, branch)
        steps += [pt.coarse_steps for pt in branch.points[2:]]
        runs += branch.realization_runs
        folds = sorted(branch.folds, key=lambda f: -f.p)
        missing += max(0, len(FOLDS_KR) - len(folds))
        extra += max(0, len(folds) - len(FOLDS_KR))
        fold_z += [(fold.p - exact) / fold.p_stderr for fold, exact in paired(folds)]
        print(f"seed {seed}: {len(branch.points)} points, {len(folds)} fold(s) "
              + ", ".join(f"{f.p:.4f} ± {f.p_stderr:.2g}" for f in folds)
              + f", stop: {branch.stop_reason}", flush=True)
    z = np.array(scores)
    fz = np.array(fold_z)
    print(f"{args.seeds} seeds at {args.sites} sites ({args.continuator}), "
          f"{time.perf_counter() - started:.0f} s:")
    print(f"  points: {z.size}, z-score mean {z.mean():+.2f}, sd {z.std(ddof=1):.2f}, "
          f"|z| > 2: {np.mean(np.abs(z) > 2):.1%}, |z| > 3: {int(np.sum(np.abs(z) > 3))}, "
          f"{np.mean(steps):.2f} coarse steps per point, {runs} realization-runs in all")
    print(f"  folds: {fz.size} scored ({missing} missing, {extra} extra), "
          f"z mean {fz.mean():+.2f}, "
          f"sd {fz.std(ddof=1):.2f}, 2-sigma coverage {np.mean(np.abs(fz) <= 2):.0%}")


if __name__ == "__main__":
    main()
