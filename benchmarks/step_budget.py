"""Where the coarse steps of one NO-oxidation KMC trace go, per accepted point after the start.

Phases: the estimate at each arc's predictor (``estimate``, 2m + 2 coarse steps beyond its base
for central differences) and the corrector's own steps (``loop``) of accepted and of rejected
arcs; the detectors' work after a point (``detect``: a fold's relinearized bracket and its
refinement solves); a point linearized at itself for a retry's tangent (``own``). Also how
far the points' A lies from a fresh estimate at the point itself, in their joint standard
errors (a noisy point carries the linearization its corrector steered by, made elsewhere).

    python benchmarks/step_budget.py [--sites 40000] [--seed 1] [--continuator feedback]
        [--option loop_fit=true]

The phases are told apart by wrapping three methods of the continuation driver (a benchmark's
instrument, not an interface).
"""

from __future__ import annotations

import argparse
import collections
import logging
import time
from typing import Any

import numpy as np

from coarseframe import CoarseTimestepper, Registry, continuation
from coarseframe.jacobian import FiniteDifference
from coarseframe.params import parse_assignments
from coarseframe.run import TraceConfig, run_trace

from trace_kmc import FOLDS_KR, off_the_ode_curve

STACK = ["outside"]


def phased(name: str, method: Any) -> Any:
    def wrapped(self: Any, *args: Any, **kwargs: Any) -> Any:
        STACK.append(name)
        try:
            return method(self, *args, **kwargs)
        finally:
            STACK.pop()
    return wrapped


class Budget:
    """Counts coarse steps by phase (an observer of the trace)."""

    def __init__(self) -> None:
        self.counts: collections.Counter[str] = collections.Counter()
        self.arc: collections.Counter[str] = collections.Counter()

    def notify(self, topic: str, record: Any) -> None:
        phase = "detect" if "detect" in STACK else STACK[-1]
        if topic == "coarse_step":
            (self.arc if phase == "arc" else self.counts)[
                "steps" if phase == "arc" else phase] += 1
        elif topic == "estimate" and phase == "arc":
            self.arc["estimate"] += record.coarse_steps
        elif topic == "branch_point" and record.reason != "start" and phase == "outside":
            kind = "accepted" if record.accepted else "rejected"
            self.counts[f"{kind} estimate"] += self.arc["estimate"]
            self.counts[f"{kind} loop"] += self.arc["steps"] - self.arc["estimate"]
            self.arc.clear()


def budget_arguments(description: str, size: str, default: int, continuator: str,
                     help: str = "") -> argparse.Namespace:
    """A budget script's command line: the model's size, --seed, --continuator, --option."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument(size, type=int, default=default, help=help)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--continuator", default=continuator)
    parser.add_argument("--option", action="append", default=[], metavar="NAME=VALUE",
                        help="a continuator option")
    return parser.parse_args()


def instrument(**methods: str) -> None:
    """Wrap the driver's arc correction, detection and the named ``methods`` in phases."""
    driver = continuation._Driver
    for method, name in {"corrected": "arc", "detect": "detect", **methods}.items():
        setattr(driver, method, phased(name, getattr(driver, method)))


def budget_trace(args: argparse.Namespace, model: str, params: dict[str, Any],
                 p_range: tuple[float, float], budget: Any,
                 registry: Registry | None = None) -> tuple[Any, float]:
    """The trace the command line asks for, watched by ``budget``, and its wall time."""
    config = TraceConfig(model=model, model_params=params, continuator=args.continuator,
                         continuator_params={"p_range": p_range,
                                             **parse_assignments(args.option, "--option")},
                         seed=args.seed)
    started = time.perf_counter()
    branch = run_trace(config, registry=registry, observers=[budget])
    return branch, time.perf_counter() - started


def main() -> None:
    args = budget_arguments(__doc__.splitlines()[0], "--sites", 40_000, "feedback")
    logging.getLogger("coarseframe.jacobian").setLevel(logging.ERROR)
    instrument(linearized_at="own")
    registry = Registry()
    ode = registry.create("timestepper", "no-oxidation-ode")
    budget = Budget()
    branch, seconds = budget_trace(args, "no-oxidation-kmc", {"sites": args.sites},
                                   (2.0, 30.0), budget, registry)
    n = len(branch.points) - 2
    print(f"{args.continuator} {' '.join(args.option)} at {args.sites} sites, seed "
          f"{args.seed}: {seconds:.0f} s, {len(branch.points)} points, "
          f"{branch.coarse_steps / n:.2f} coarse steps per point in all, "
          f"{np.mean([pt.coarse_steps for pt in branch.points[2:]]):.2f} on the points, "
          f"{branch.rejected_steps} rejected, farthest point "
          f"{off_the_ode_curve(ode, branch):.1f} sigma off the ODE curve")
    print("  per point: " + ", ".join(f"{k} {v / n:.2f}" for k, v in sorted(
        budget.counts.items()) if k != "outside"))
    for fold in branch.folds:
        exact = min(FOLDS_KR, key=lambda value: abs(value - fold.p))
        print(f"  fold {fold.p:.5g} ± {fold.p_stderr:.2g} ({(fold.p - exact) / fold.p_stderr:+.1f}"
              f" sigma from the ODE's)")
    with CoarseTimestepper(registry.create("timestepper", "no-oxidation-kmc",
                                           sites=args.sites), seed=1000 + args.seed) as phi:
        z = []
        for pt in branch.points[2:]:
            fresh = FiniteDifference().linearize(phi, pt.x, pt.p)
            z.append(float((pt.A[0, 0] - fresh.A[0, 0])
                           / np.hypot(pt.A_stderr[0, 0], fresh.A_stderr[0, 0])))
    z_a = np.array(z)
    print(f"  the points' A against a fresh estimate at each: z rms "
          f"{np.sqrt(np.mean(z_a ** 2)):.2f}, beyond 3: {int(np.sum(np.abs(z_a) > 3))} of "
          f"{z_a.size}")


if __name__ == "__main__":
    main()
