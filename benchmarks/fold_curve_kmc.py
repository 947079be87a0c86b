"""The NO model's fold curves in (kr, gamma) from the paper-scale KMC, swept through the cusp.

Runs what ``coarseframe fold-curve no-oxidation-kmc --second gamma --set gamma=G0 --p-range G0
0.15 --seed S`` runs (the branch in kr at gamma = G0 by Newton continuation, then the sweep of
both folds in gamma, ``coarseframe.sweep``) and prints: the fold points with their standard
errors against the mean-field fold curve of equation (7) (z = (kr - kr_ODE) / stderr), the
largest |z|, the fitted cusp against the analytic one (gamma = alpha/8 = 0.125, kr = 3.375,
theta = 2/3), the wall time and the coarse steps.

    python benchmarks/fold_curve_kmc.py [--gamma 0.1] [--seed 1] [--sites 640000]
        [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
from scipy.optimize import brentq

from coarseframe import Registry, serialize
from coarseframe.sweep import sweep_fold_curve

CUSP = {"gamma": 0.125, "kr": 3.375, "theta": 2 / 3}


def ode_fold_kr(ode, gamma: float, theta: float) -> float:
    """The mean-field fold nearest ``theta`` at ``gamma``: the extremum of the branch kr(theta)
    of equation (7) (f = 0 and df/dtheta = 0)."""
    at = ode.__class__(alpha=ode.alpha, gamma=gamma)

    def slope(t: float) -> float:
        h = 1e-7
        return float(at.steady_kr(t + h) - at.steady_kr(t - h)) / (2 * h)

    grid = np.linspace(0.3, 0.999, 4000)
    values = np.array([slope(t) for t in grid])
    roots = [brentq(slope, grid[k], grid[k + 1])
             for k in np.nonzero(np.diff(np.sign(values)))[0]]
    nearest = min(roots, key=lambda t: abs(t - theta))
    return float(at.steady_kr(nearest))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--gamma", type=float, default=0.1, help="where the sweep starts")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--sites", type=int, default=640_000)
    parser.add_argument("--json", help="write the fold curve (a branch) here")
    args = parser.parse_args()
    registry = Registry()
    kmc = registry.create("timestepper", "no-oxidation-kmc", sites=args.sites, gamma=args.gamma)
    ode = registry.create("timestepper", "no-oxidation-ode")
    started = time.perf_counter()
    branch, result = sweep_fold_curve(kmc, "gamma", p_range=(args.gamma, 0.15),
                                      seed=args.seed)
    seconds = time.perf_counter() - started
    curve = result.curve
    print(f"no-oxidation-kmc, {args.sites} sites, seed {args.seed}, from gamma = {args.gamma}: "
          f"{seconds:.0f} s; branch {len(branch.points)} points, {branch.coarse_steps} coarse "
          f"steps; sweep {curve.coarse_steps} coarse steps, {len(result.tried)} values tried, "
          f"stopped: {curve.stop_reason}")
    print("values tried: " + ", ".join(f"{v:.6g}" for v in result.tried))
    print("| gamma | fold | kr ± stderr | kr (ODE) | z | theta ± stderr |")
    print("|---|---|---|---|---|---|")
    worst, count = 0.0, 0
    for number, folds in enumerate(result.folds):
        for gamma, fold in zip(result.values, folds, strict=True):
            exact = ode_fold_kr(ode, gamma, float(fold.x[0]))
            z = (fold.p - exact) / fold.p_stderr if fold.p_stderr > 0 else float("nan")
            if gamma != result.values[0]:  # the branch's own folds are not the sweep's
                worst, count = max(worst, abs(z)), count + 1
            print(f"| {gamma:.6g} | {number + 1} | {fold.p:.5f} ± {fold.p_stderr:.2g} | "
                  f"{exact:.5f} | {z:+.2f} | {fold.x[0]:.4f} ± {fold.x_stderr[0]:.2g} |")
    print(f"fold points located by the sweep: {count}; max |z| against the mean-field fold "
          f"curve: {worst:.2f}")
    cusp = result.cusp
    if cusp is not None:
        print(f"cusp: gamma = {cusp.p2:.5f} ± {cusp.p2_stderr:.2g} "
              f"({(cusp.p2 - CUSP['gamma']) / cusp.p2_stderr:+.2f} sigma), "
              f"kr = {cusp.p1:.4f} ± {cusp.p1_stderr:.2g} "
              f"({(cusp.p1 - CUSP['kr']) / cusp.p1_stderr:+.2f} sigma), "
              f"theta = {cusp.x[0]:.4f} ± {cusp.x_stderr[0]:.2g} "
              f"({(cusp.x[0] - CUSP['theta']) / cusp.x_stderr[0]:+.2f} sigma); fit chi2 "
              f"{cusp.chi2:.1f} on {cusp.dof} dof over gamma in [{min(cusp.values):.5g}, "
              f"{max(cusp.values):.5g}]")
    if args.json:
        with open(args.json, "w") as handle:
            json.dump(serialize.to_plain(curve), handle, indent=1)


if __name__ == "__main__":
    main()
