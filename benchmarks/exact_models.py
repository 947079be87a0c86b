"""Trace small deterministic models the defaults were not developed on (tests/exact_models.py)
with default options, both continuators, and score their special points against the
closed-form (or extended-system) ones.

    python benchmarks/exact_models.py [--models lorenz,cstr,...,brusselator]

Lorenz (3 variables, Hopf; default start from the middle of its box, on the invariant z
axis), a stirred tank reactor (folds and a Hopf point; the simulator blows up at the middle
of the box), Sel'kov's glycolysis model (two Hopf points; a slow start), the Hénon map (a
fold and a period doubling, from its fixed point at a = 0, each way), the cubic in units of
1e4 and 1e-3 and the shipped unit cubic (the same diagram in other units), and the Bratu
problem on 40 grid points (a PDE on the slow subspace; its fold from the extended system),
a stirred tank in kelvin and mol/L (variables three decades apart in size), a quintic with
four folds, the Chafee-Infante problem on 30 grid points (branch points of its trivial
branch, two of them in one step), a Brusselator chain of 32 cells (two Hopf points and a
Turing crossing in one step), a predator-prey model (a transcritical point on a branch that
lies on its box's bound), a node either side of a Hopf point (taken in one step), the
delayed logistic map (a Neimark-Sacker point), the cubic in units of 1e-6 in its own box,
FitzHugh-Nagumo with a fast voltage (two Hopf points), an SIR epidemic (a transcritical
point on a branch at a corner of the box) and a branch point beside a fold (both in one
step).
Per trace: points, rejected steps, coarse steps in all and per point, wall time, each special
point's relative error (absolute where it is 0; frequencies too), and, for the Bratu
problem, the largest residual
|Phi(x) - x| of a point relative to 1 + |x|.
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from exact_models import (  # noqa: E402
    CSTR,
    Bratu,
    BranchPointBesideFold,
    BrusselatorChain,
    ChafeeInfante,
    DelayedLogistic,
    DimensionalCSTR,
    FitzHughNagumo,
    Henon,
    Lorenz,
    NodeFocusNode,
    PredatorPrey,
    Quintic,
    ScaledCubic,
    Selkov,
    SIRVital,
    TinyCubic,
)

from coarseframe import CoarseTimestepper, Registry  # noqa: E402
from coarseframe.continuators import Start  # noqa: E402


def _unit_cubic():
    model = Registry().create("timestepper", "cubic")
    return model, None, {"fold": [p for _, p in model.folds()]}


def _cases():
    """name -> (model, start or None, {kind: exact values}, {kind: exact frequencies})."""
    lorenz, cstr, selkov, henon, scaled = Lorenz(), CSTR(), Selkov(), Henon(), ScaledCubic()
    bratu, chafee, brusselator = Bratu(), ChafeeInfante(), BrusselatorChain()
    kelvin, quintic = DimensionalCSTR(), Quintic()
    prey, nodes, delayed, tiny, fhn = (PredatorPrey(), NodeFocusNode(), DelayedLogistic(),
                                       TinyCubic(), FitzHughNagumo())
    beside = BranchPointBesideFold()
    at_zero = henon.fixed_point(0.0)
    hopf = brusselator.hopf(3.0)
    uniform = np.concatenate([np.full(brusselator.cells, brusselator.a),
                              np.full(brusselator.cells, 1 / brusselator.a)])
    return {
        "lorenz": (lorenz, None, {"hopf": [lorenz.hopf()[0]]}, {"hopf": [lorenz.hopf()[1]]}),
        "cstr": (cstr, None, {"fold": cstr.folds(), "hopf": [cstr.hopf()[0]]},
                 {"hopf": [cstr.hopf()[1]]}),
        "selkov": (selkov, None, {"hopf": [b for b, _ in selkov.hopf()]},
                   {"hopf": [w for _, w in selkov.hopf()]}),
        "henon-up": (henon, Start.at_parameter(0.0, at_zero), {"flip": [henon.flip()]}, {}),
        "henon-down": (henon, Start.at_parameter(0.0, at_zero, direction=-1),
                       {"fold": [henon.fold()]}, {}),
        "scaled-cubic": (scaled, None, {"fold": scaled.folds()}, {}),
        "cubic": (*_unit_cubic(), {}),
        "bratu": (bratu, None, {"fold": [bratu.fold()]}, {}),
        "cstr-kelvin": (kelvin, None, {"fold": kelvin.folds(), "hopf": [kelvin.hopf()[0]]},
                        {"hopf": [kelvin.hopf()[1]]}),
        "quintic": (quintic, None, {"fold": quintic.folds()}, {}),
        "chafee-infante": (chafee, None,
                           {"multiplier-crossing": chafee.branch_points(chafee.trace_range[1])},
                           {}),
        "brusselator": (brusselator, Start.at_parameter(1.0, uniform),
                        {"hopf": [b for b, _ in hopf],
                         "multiplier-crossing": [brusselator.turing()]},
                        {"hopf": [w for _, w in hopf]}),
        "predator-prey": (prey, None, {"multiplier-crossing": [prey.transcritical()]}, {}),
        "node-focus-node": (nodes, None, {"hopf": [0.0]}, {"hopf": [nodes.D]}),
        "delayed-logistic": (delayed, None, {"hopf": [2.0]}, {"hopf": [math.pi / 3]}),
        "tiny-cubic": (tiny, None, {"fold": tiny.folds()}, {}),
        "fitzhugh-nagumo": (fhn, None, {"hopf": [i for i, _ in fhn.hopf()]},
                            {"hopf": [w for _, w in fhn.hopf()]}),
        "sir": (SIRVital(), None, {"multiplier-crossing": [1.0]}, {}),
        "branch-point-fold": (beside, Start.at_parameter(1.0, [1.0, 0.0], direction=-1),
                              {"multiplier-crossing": [beside.c**2], "fold": [0.0]}, {}),
    }


def _errors(found, exact):
    """Relative error of each exact value's nearest found one (absolute where the exact one
    is 0; None where none was found)."""
    return [min((abs(f - e) / (abs(e) or 1.0) for f in found), default=None) for e in exact]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    cases = _cases()
    parser.add_argument("--models", default=",".join(
        ["henon" if name.startswith("henon") else name for name in cases
         if name != "henon-down"]), help="comma-separated, of " + ", ".join(
        ["henon" if name.startswith("henon") else name for name in cases
         if name != "henon-down"]))
    args = parser.parse_args()
    logging.getLogger("coarseframe").setLevel(logging.ERROR)
    names = [n for name in args.models.split(",")
             for n in ((f"{name}-up", f"{name}-down") if name == "henon" else (name,))]
    print("| model | continuator | points (rejected) | coarse steps (per point) | wall | stop "
          "| special points: relative error |")
    print("|---|---|---|---|---|---|---|")
    for name in names:
        model, start, exact, frequencies = cases[name]
        for continuator in ("feedback", "newton"):
            tracer = Registry().create("continuator", continuator, p_range=model.trace_range)
            started = time.perf_counter()
            with CoarseTimestepper(model) as phi:
                branch = tracer.trace(phi, start) if start else tracer.trace(phi)
            seconds = time.perf_counter() - started
            scores = []
            for kind, values in exact.items():
                found = [s for s in branch.special_points if s.kind == kind]
                errors = _errors([s.p for s in found], values)
                scores.append(f"{kind} " + ", ".join(
                    "missed" if e is None else f"{e:.1e}" for e in errors))
                if kind in frequencies:
                    errors = _errors([s.frequency for s in found], frequencies[kind])
                    scores.append("frequency " + ", ".join(
                        "missed" if e is None else f"{e:.1e}" for e in errors))
            extra = len(branch.special_points) - sum(len(v) for v in exact.values())
            if extra:
                scores.append(f"{extra:+d} special points")
            if isinstance(model, Bratu):
                residual = max(float(np.max(np.abs(model.evolve(pt.x, pt.p, model.horizon, None)
                                                   - pt.x) / (1 + np.abs(pt.x))))
                               for pt in branch.points)
                scores.append(f"points' residual {residual:.1e}")
            print(f"| {name} | {continuator} | {len(branch.points)} ({branch.rejected_steps}) "
                  f"| {branch.coarse_steps} ({branch.coarse_steps / len(branch.points):.1f}) "
                  f"| {seconds:.1f} s | {branch.stop_reason} | {'; '.join(scores)} |")


if __name__ == "__main__":
    main()
