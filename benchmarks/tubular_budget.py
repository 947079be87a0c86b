"""Where the coarse steps of one tubular-reactor trace go, per accepted point after the start.

Phases: the corrector's steps on each arc (``loop``: the predictor's base step and one per
iteration; ``krylov``: the Jacobian-vector products of the Newton-Picard steps' GMRES), a
fresh slow-subspace estimate on the arc where the carried model failed (``estimate``), all
split by accepted and rejected arcs; the linearization at each accepted point
(``point``); the detectors' work after a point (``detect``, by detector). Also the
subspace passes per estimate and the Newton iterations per accepted point.

    python benchmarks/tubular_budget.py [--points 50] [--continuator newton] [--seed 1]
        [--option NAME=VALUE]

The phases are told apart by wrapping methods of the continuation driver, the Newton
corrector's Krylov step and the detectors (a benchmark's instrument, not an interface), as
benchmarks/step_budget.py does for the NO KMC (whose instrument this one borrows).
"""

from __future__ import annotations

import collections
import logging
from typing import Any

from coarseframe import folds, hopf, newton
from coarseframe.results import SlowLinearization

from step_budget import STACK, budget_arguments, budget_trace, instrument, phased

class Budget:
    """Counts coarse steps by phase (an observer of the trace)."""

    def __init__(self) -> None:
        self.counts: collections.Counter[str] = collections.Counter()
        self.arc: collections.Counter[str] = collections.Counter()
        self.passes: list[int] = []
        self.iterations: list[int] = []

    def notify(self, topic: str, record: Any) -> None:
        if topic == "coarse_step":
            if "detect" in STACK:
                self.counts[[s for s in STACK if s.startswith("detect")][-1]] += 1
            elif "point" in STACK:
                self.counts["point"] += 1
            elif "arc" in STACK:
                self.arc["krylov" if "krylov" in STACK else "steps"] += 1
            else:
                self.counts["other"] += 1
        elif topic == "estimate" and isinstance(record, SlowLinearization):
            self.passes.append(record.iterations)
            if "arc" in STACK and "detect" not in STACK:
                self.arc["estimate"] += record.coarse_steps
        elif topic == "branch_point" and record.reason != "start" and STACK[-1] == "outside":
            kind = "accepted" if record.accepted else "rejected"
            if record.accepted:
                self.iterations.append(record.iterations)
            self.counts[f"{kind} estimate"] += self.arc["estimate"]
            self.counts[f"{kind} krylov"] += self.arc["krylov"]
            self.counts[f"{kind} loop"] += self.arc["steps"] - self.arc["estimate"]
            self.arc.clear()


def main() -> None:
    args = budget_arguments(__doc__.splitlines()[0], "--points", 50, "newton",
                            "interior nodes (m = 2N)")
    logging.getLogger("coarseframe").setLevel(logging.ERROR)
    instrument(at_point="point")
    newton.krylov_step = phased("krylov", newton.krylov_step)
    for name, detector in (("fold", folds.FoldDetector), ("hopf", hopf.HopfDetector)):
        detector.detect = phased(f"detect {name}", detector.detect)
    budget = Budget()
    branch, seconds = budget_trace(args, "tubular-reactor", {"points": args.points},
                                   (0.05, 0.4), budget)
    n = len(branch.points) - 2
    print(f"{args.continuator} {' '.join(args.option)} m = {2 * args.points}, seed {args.seed}: "
          f"{seconds:.1f} s, {len(branch.points)} points ({branch.rejected_steps} rejected), "
          f"{branch.coarse_steps} coarse steps after the start, "
          f"{branch.coarse_steps / len(branch.points):.1f} per point (CLI's figure), "
          f"{branch.coarse_steps / n:.1f} per point after the start")
    print(f"  folds {[round(f.p, 9) for f in branch.folds]}, stop {branch.stop_reason}")
    print("  per point: " + ", ".join(f"{k} {v / n:.1f}" for k, v in sorted(
        budget.counts.items()) if v))
    print("  totals: " + ", ".join(f"{k} {v}" for k, v in sorted(budget.counts.items()) if v))
    print(f"  subspace passes per estimate: {collections.Counter(budget.passes)}")
    print(f"  corrector iterations per accepted point: {budget.iterations}")


if __name__ == "__main__":
    main()
