"""Trace the paper-scale KMC bifurcation diagram with both continuators, in one run.

Targets (issue 4): the whole diagram in <= 120 s on 2 cores with <= 8 coarse steps per
point. The machine is shared and noisy, so besides seconds every figure is also given in
units of one paper-scale coarse step measured in the same run, and feedback against newton.
Also times the ODE trace (target: under a second on one core).

    python benchmarks/trace_kmc.py [--sites 640000] [--seed 1] [--json results.json]
        [--estimator-option one_sided=auto] [--continuator-option loop_fit=true]
        [--continuator-option adaptive_ensemble=true]

``--estimator-option`` sets an option of the ``finite-difference`` estimator of the KMC
traces, e.g. ``one_sided=auto``: forward differences, the default before log format 4;
``--continuator-option`` one of both continuators' options in the KMC traces, e.g.
``loop_fit=true`` (``benchmarks/loop_reuse.md``) or ``adaptive_ensemble=true``
(``benchmarks/adaptive_ensemble.md``). Realization-runs (each coarse step's ensemble size,
summed) are the machine-independent work figure.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from coarseframe import CoarseTimestepper, Registry
from coarseframe.params import parse_assignments
from coarseframe.run import Choice, TraceConfig, run_trace

FOLDS_KR = (26.020412504, 3.959587496)


def trace(registry: Registry, model: str, params: dict, continuator: str, seed: int,
          executor: str = "auto", estimator: Choice | None = None,
          options: dict | None = None) -> tuple[float, object]:
    config = TraceConfig(model=model, model_params=params, continuator=continuator,
                         continuator_params={"p_range": (2.0, 30.0), **(options or {})},
                         seed=seed,
                         executor=executor, estimator=estimator)
    started = time.perf_counter()
    branch = run_trace(config, registry=registry)
    return time.perf_counter() - started, branch


def off_the_ode_curve(ode, branch) -> float:
    """Largest distance of a point from the mean-field branch, in its own standard errors:
    the residual of equation (7) at (theta, kr) over the error propagated from the point's
    joint (theta, kr) covariance."""
    worst = 0.0
    for point in branch.points:
        theta, kr = point.x[0], point.p
        gradient = np.array([float(ode.rate_dtheta(theta, kr)), float(ode.rate_dkr(theta))])
        error = float(np.sqrt(gradient @ point.z_covariance @ gradient))
        if error > 0:
            worst = max(worst, abs(float(ode.rate(theta, kr))) / error)
    return worst


def summary(name: str, seconds: float, branch, step_seconds: float, ode) -> dict:
    points = branch.points[2:]  # after the two starting points
    per_point = float(np.mean([pt.coarse_steps for pt in points]))
    folds = [(f.p, f.p_stderr) for f in branch.folds]
    worst = off_the_ode_curve(ode, branch)
    runs = float(np.mean([pt.realization_runs for pt in points]))
    events = float(np.mean([pt.events for pt in points]))
    counted = (f", {events:.3g} simulated events/point ({branch.events:.3g} in all)"
               if branch.events else "")
    print(f"  {name:9s} {seconds:7.1f} s = {seconds / step_seconds:6.0f} coarse-step times, "
          f"{len(branch.points)} points, {per_point:.2f} coarse steps/point "
          f"({branch.coarse_steps} in all), {runs:.0f} realization-runs/point "
          f"({branch.realization_runs} in all){counted}, {branch.rejected_steps} rejected, "
          f"stop: {branch.stop_reason}, farthest point {worst:.1f} sigma off the ODE curve")
    for (p, se), exact in zip(folds, FOLDS_KR, strict=False):
        # the ODE values are known to 9 decimals: sigmas only mean something above that
        sigmas = f", {(p - exact) / se:+.1f} sigma" if se > 1e-8 else ""
        print(f"            fold kr = {p:.9g} ± {se:.2g} (ODE {exact:.9g}: "
              f"{(p - exact) / exact:+.1e} relative{sigmas})")
    return {"seconds": seconds, "points": len(branch.points), "steps_per_point": per_point,
            "max_sigma_off_ode": worst,
            "coarse_steps": branch.coarse_steps, "realization_runs": branch.realization_runs,
            "realization_runs_per_point": runs, "events": branch.events,
            "events_per_point": events, "folds": folds,
            "stop_reason": branch.stop_reason}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sites", type=int, default=640_000)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--json", help="write the figures to this file")
    parser.add_argument("--estimator-option", action="append", default=[],
                        metavar="NAME=VALUE", help="finite-difference option (KMC traces)")
    parser.add_argument("--continuator-option", action="append", default=[],
                        metavar="NAME=VALUE", help="continuator option (KMC traces)")
    args = parser.parse_args()
    options = parse_assignments(args.estimator_option, flag="--estimator-option")
    continuator_options = parse_assignments(args.continuator_option,
                                            flag="--continuator-option")
    estimator = Choice("finite-difference", options) if options else None
    registry = Registry()
    ode = registry.create("timestepper", "no-oxidation-ode")
    results: dict = {}

    print("ODE (one core):")
    for name in ("feedback", "newton"):
        trace(registry, "no-oxidation-ode", {}, name, args.seed)  # compile, warm caches
        seconds, branch = trace(registry, "no-oxidation-ode", {}, name, args.seed)
        results[f"ode_{name}"] = summary(name, seconds, branch, 1.0, ode)

    kmc = registry.create("timestepper", "no-oxidation-kmc", sites=args.sites)
    with CoarseTimestepper(kmc, seed=0) as phi:
        phi([0.492], 3.9617)
        started = time.perf_counter()
        for _ in range(3):
            phi([0.492], 3.9617)
        step_seconds = (time.perf_counter() - started) / 3
    print(f"KMC, {args.sites} sites x {kmc.realizations} realizations, all cores; one coarse "
          f"step at (0.492, 3.9617) takes {step_seconds:.3f} s:")
    for name in ("feedback", "newton"):
        seconds, branch = trace(registry, "no-oxidation-kmc", {"sites": args.sites}, name,
                                args.seed, estimator=estimator, options=continuator_options)
        results[f"kmc_{name}"] = summary(name, seconds, branch, step_seconds, ode)
    ratio = results["kmc_feedback"]["seconds"] / results["kmc_newton"]["seconds"]
    print(f"  feedback / newton wall time: {ratio:.2f}")
    results["coarse_step_seconds"] = step_seconds
    if args.json:
        with open(args.json, "w") as handle:
            json.dump(results, handle, indent=1)


if __name__ == "__main__":
    main()
