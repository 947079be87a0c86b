"""One coarse step of a reaction network: the reaction-network plugin's numba SSA against
GillesPy2's C++ SSACSolver (variable=True, so parameters and initial counts change per call
without a rebuild), same model, state, horizon and ensemble, one core each, in one run: the
toggle switch at three volumes and three states, and the Vilar oscillator (9 species, 16
reactions, GillesPy2's own example model) so that the speed-up is not tuned to one network.

Per coarse step: the best of ``--repeats`` steps after a first, in wall-clock time and in
CPU time (this process and its finished children: SSACSolver simulates in a child process),
the latter less disturbed by other jobs on a shared machine. Start-up: ours is timed in a fresh
process (build the timestepper: model import, code generation, numba's compile or cache load,
and its first coarse step), with the kernel cache warm (the normal case: numba compiles once
per machine) and cold (an empty cache folder); SSACSolver's is building the solver (a C++
compile) and its first step. Both exclude importing Python packages. The ``agree`` column is
the z-score of the two ensembles' means of the first coarse species (a check that both
simulate the same thing, not a test).

    python benchmarks/reaction_network.py [--realizations 100] [--repeats 5]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import attrs
import gillespy2
import numpy as np
from coarseframe_reaction_network import ReactionNetworkSSA
from coarseframe_reaction_network.toggle import toggle_switch

from coarseframe import CoarseTimestepper

T = 0.5
VILAR = "reaction_network:vilar_oscillator"
"""This file, imported by name (benchmarks/ is on the path of its processes)."""


def vilar_oscillator() -> gillespy2.Model:
    """The circadian oscillator of Vilar, Kueh, Barkai and Leibler (PNAS 99, 5988 (2002)), as
    GillesPy2 ships it (examples/Models/Starting_Models/vilar_oscillator.py): volume 1, mass
    action throughout."""
    model = gillespy2.Model(name="VilarOscillator", volume=1.0)
    species = {name: gillespy2.Species(name=name, initial_value=value) for name, value in (
        ("Da", 1), ("Da_prime", 0), ("Ma", 0), ("Dr", 1), ("Dr_prime", 0), ("Mr", 0), ("C", 0),
        ("A", 0), ("R", 0))}
    model.add_species(list(species.values()))
    model.add_parameter([gillespy2.Parameter(name=name, expression=value) for name, value in (
        ("alphaA", 50), ("alphaA_prime", 500), ("alphaR", 0.01), ("alphaR_prime", 50),
        ("betaA", 50), ("betaR", 5), ("deltaMA", 10), ("deltaMR", 0.5), ("deltaA", 1),
        ("deltaR", 0.2), ("gammaA", 1), ("gammaR", 1), ("gammaC", 2), ("thetaA", 50),
        ("thetaR", 100))])
    reactions = [  # name, reactants, products, rate
        ("r1", {"A": 1, "R": 1}, {"C": 1}, "gammaC"), ("r2", {"A": 1}, {}, "deltaA"),
        ("r3", {"C": 1}, {"R": 1}, "deltaA"), ("r4", {"R": 1}, {}, "deltaR"),
        ("r5", {"A": 1, "Da": 1}, {"Da_prime": 1}, "gammaA"),
        ("r6", {"Da_prime": 1}, {"A": 1, "Da": 1}, "thetaA"),
        ("r7", {"Da": 1}, {"Da": 1, "Ma": 1}, "alphaA"),
        ("r8", {"Da_prime": 1}, {"Da_prime": 1, "Ma": 1}, "alphaA_prime"),
        ("r9", {"Ma": 1}, {}, "deltaMA"), ("r10", {"Ma": 1}, {"A": 1, "Ma": 1}, "betaA"),
        ("r11", {"A": 1, "Dr": 1}, {"Dr_prime": 1}, "gammaR"),
        ("r12", {"Dr_prime": 1}, {"A": 1, "Dr": 1}, "thetaR"),
        ("r13", {"Dr": 1}, {"Dr": 1, "Mr": 1}, "alphaR"),
        ("r14", {"Dr_prime": 1}, {"Dr_prime": 1, "Mr": 1}, "alphaR_prime"),
        ("r15", {"Mr": 1}, {}, "deltaMR"), ("r16", {"Mr": 1}, {"Mr": 1, "R": 1}, "betaR")]
    model.add_reaction([gillespy2.Reaction(name=name, reactants=reactants, products=products,
                                           rate=rate)
                        for name, reactants, products, rate in reactions])
    return model


@attrs.frozen
class Case:
    label: str
    options: dict  # of ReactionNetworkSSA
    x: tuple[float, ...] | None  # concentrations; None: a state on the Vilar cycle
    p: float

    def build(self, realizations: int) -> ReactionNetworkSSA:
        return ReactionNetworkSSA(**self.options, T=T, realizations=realizations)

    def state(self, model: ReactionNetworkSSA) -> np.ndarray:
        return np.array(self.x) if self.x is not None else vilar_state(model)


def vilar_state(model: ReactionNetworkSSA) -> np.ndarray:
    """A state on the oscillator's cycle: one run of our SSA from the model's initial counts
    to t = 30 (seed 0)."""
    counts = model.evolve(model.lift(model.initial_concentrations(), 50.0, None), 50.0, 30.0,
                          np.random.default_rng(0))
    return counts / model.volume


CASES = [
    Case("toggle, vol 40, middle (1.0, 2.5)", {"volume": 40.0}, (1.0, 2.5), 4.5),
    Case("toggle, vol 400, middle (1.0, 2.5)", {"volume": 400.0}, (1.0, 2.5), 4.5),
    Case("toggle, vol 400, U high (4.4, 0.2)", {"volume": 400.0}, (4.4, 0.2), 4.5),
    Case("toggle, vol 400, V high (0.25, 3.7)", {"volume": 400.0}, (0.25, 3.7), 4.5),
    Case("toggle, vol 4000, middle (1.0, 2.5)", {"volume": 4000.0}, (1.0, 2.5), 4.5),
    Case("Vilar oscillator (9 species, 16 reactions)", {"model": VILAR, "x_max": 1e5}, None,
         50.0),
]


def cpu_seconds() -> float:
    """CPU time of this process and of its finished children (SSACSolver's simulation runs
    in a child process): less sensitive than wall-clock time to other jobs on the machine."""
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + children.ru_utime + children.ru_stime


def timed(run: Callable[[], Any], repeats: int) -> tuple[list[float], list[float], Any]:
    """Wall-clock and CPU seconds of ``repeats`` calls of ``run``; the last call's result."""
    walls, cpus = [], []
    for _ in range(repeats):
        wall, cpu = time.perf_counter(), cpu_seconds()
        result = run()
        cpus.append(cpu_seconds() - cpu)
        walls.append(time.perf_counter() - wall)
    return walls, cpus, result


def ours(case: Case, realizations: int, repeats: int) -> dict:
    model = case.build(realizations)
    x = case.state(model)
    with CoarseTimestepper(model, seed=1, executor="serial") as phi:
        phi(x, case.p)
        times, cpus, step = timed(lambda: phi(x, case.p), repeats)
    out = np.empty((realizations, len(model.chosen)))
    kernels = model.network.kernels(model.parameter_index)
    events = kernels.ensemble(model.lift(x, case.p, None), model.rate_constants(case.p),
                              model.volume, T, np.zeros(4, dtype=np.uint64),
                              np.arange(realizations), np.asarray(model.chosen), out)
    return {"times": times, "cpus": cpus, "events": events, "mean": step.mean[0],
            "stderr": step.stderr[0], "x": x, "model": model}


def startup(case: Case, realizations: int, cache: str | None) -> float:
    """Seconds to build the timestepper and run its first coarse step, in a fresh process
    (packages imported before the clock starts); ``cache``: the kernel cache folder."""
    env = dict(os.environ, **({"COARSEFRAME_CACHE": cache} if cache else {}))
    env["PYTHONPATH"] = os.pathsep.join([str(Path(__file__).parent),
                                         env.get("PYTHONPATH", "")])
    request = json.dumps({"case": CASES.index(case), "realizations": realizations})
    result = subprocess.run([sys.executable, __file__, "--startup", request], env=env,
                            capture_output=True, text=True, check=True)
    return float(result.stdout.strip().splitlines()[-1])


def _startup_child(request: str) -> None:
    given = json.loads(request)
    case, realizations = CASES[given["case"]], given["realizations"]
    import coarseframe_reaction_network.network  # noqa: F401  (packages before the clock)
    import numba  # noqa: F401

    tic = time.perf_counter()
    model = case.build(realizations)
    with CoarseTimestepper(model, seed=1, executor="serial") as phi:
        phi(case.state(model), case.p)
    print(time.perf_counter() - tic)


def theirs(case: Case, model: ReactionNetworkSSA, x: np.ndarray, realizations: int,
           repeats: int) -> dict:
    import SCons  # GillesPy2 builds with `python -m SCons` in the base interpreter: show it ours

    os.environ["PYTHONPATH"] = os.pathsep.join(
        [str(Path(SCons.__file__).parents[1]), os.environ.get("PYTHONPATH", "")])
    gmodel = vilar_oscillator() if case.x is None else toggle_switch(volume=model.volume)
    gmodel.timespan(gillespy2.TimeSpan(np.array([0.0, T])))
    counts = dict(zip(model.network.species, (int(c) for c in model.lift(x, case.p, None)),
                      strict=True))
    variables = {**counts, model.parameter: case.p}
    tic = time.perf_counter()
    solver = gillespy2.SSACSolver(model=gmodel, variable=True)
    solver.run(number_of_trajectories=realizations, variables=variables, seed=1)
    start = time.perf_counter() - tic
    seeds = iter(range(2, repeats + 2))
    times, cpus, results = timed(lambda: solver.run(
        number_of_trajectories=realizations, variables=variables, seed=next(seeds)), repeats)
    first = model.coarse_names[0]
    final = np.array([trajectory[first][-1] for trajectory in results]) / model.volume
    return {"startup": start, "times": times, "cpus": cpus, "mean": final.mean(),
            "stderr": final.std(ddof=1) / np.sqrt(len(final))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--realizations", type=int, default=100)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--startup", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.startup:
        return _startup_child(args.startup)
    print(f"{args.realizations} realizations, T = {T}, one core each; times in ms: the best "
          f"of {args.repeats} steps after a first, wall-clock (CPU time: this process and its "
          "children); start-up: build and first step, in a fresh process, wall-clock")
    header = ("| case | events/step | ours: ns/event | ours: step, wall (CPU) | "
              "SSACSolver: ns/event | SSACSolver: step, wall (CPU) | **ratio per step, wall** "
              "| ratio per step, CPU | ours: start-up warm / cold | SSACSolver: start-up | "
              "ratio, start-up + 1st step (warm) | agree (z) |")
    print(header)
    print("|" + "---|" * (header.count("|") - 1))
    ratios = []
    with tempfile.TemporaryDirectory() as cold_root:
        for number, case in enumerate(CASES):
            mine = ours(case, args.realizations, args.repeats)
            warm = startup(case, args.realizations, None)
            cold = startup(case, args.realizations, os.path.join(cold_root, str(number)))
            other = theirs(case, mine["model"], mine["x"], args.realizations, args.repeats)
            best, their_best = min(mine["times"]), min(other["times"])
            cpu, their_cpu = min(mine["cpus"]), min(other["cpus"])
            ratios.append((their_best / best, their_cpu / cpu))
            z = (mine["mean"] - other["mean"]) / np.hypot(mine["stderr"], other["stderr"])
            print(f"| {case.label} | {mine['events']:,} | {best / mine['events'] * 1e9:.0f} | "
                  f"{best * 1e3:.2f} ({cpu * 1e3:.2f}) | "
                  f"{their_best / mine['events'] * 1e9:.0f} | {their_best * 1e3:.1f} "
                  f"({their_cpu * 1e3:.1f}) | **{their_best / best:.1f}x** | "
                  f"{their_cpu / cpu:.1f}x | {warm:.2f} s / {cold:.1f} s | "
                  f"{other['startup']:.1f} s | "
                  f"{other['startup'] / warm:.0f}x | {z:+.1f} |",
                  flush=True)
    wall, cpu = (min(r[i] for r in ratios) for i in (0, 1))
    print(f"smallest ratio per step: {wall:.1f}x wall-clock, {cpu:.1f}x CPU; the 5x target is "
          f"{'met' if min(wall, cpu) >= 5 else 'NOT met'} in every case")

if __name__ == "__main__":
    main()
