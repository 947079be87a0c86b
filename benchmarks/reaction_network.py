"""One coarse step of a reaction network: the reaction-network plugin's numba SSA against
GillesPy2's C++ SSACSolver (variable=True, so parameters and initial counts change per call
without a rebuild), same model, state, horizon and ensemble, one core each, in one run: the
toggle switch at three volumes and three states, and the Vilar oscillator (9 species, 16
reactions, GillesPy2's own example model) so that the speed-up is not tuned to one network.

Per coarse step: the best (and median) of ``--repeats`` steps after the first. Start-up: ours
is timed in a fresh process (build the timestepper: model import, code generation, numba's
compile or cache load, and its first coarse step), with the kernel cache warm (the normal
case: numba compiles once per machine) and cold (an empty cache folder); SSACSolver's is
building the solver (a C++ compile) and its first step. Both exclude importing Python
packages. The ``agree`` column is the z-score of the two ensembles' means of the first coarse
species (a check that both simulate the same thing, not a test).

    python benchmarks/reaction_network.py [--realizations 100] [--repeats 5]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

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


def step_times(phi: CoarseTimestepper, x: np.ndarray, p: float, repeats: int
               ) -> tuple[list[float], np.ndarray, np.ndarray]:
    """Times of ``repeats`` coarse steps after a first one; the last step's mean and stderr."""
    phi(x, p)
    times = []
    for _ in range(repeats):
        tic = time.perf_counter()
        step = phi(x, p)
        times.append(time.perf_counter() - tic)
    return times, step.mean, step.stderr


def ours(case: Case, realizations: int, repeats: int) -> dict:
    model = case.build(realizations)
    x = case.state(model)
    with CoarseTimestepper(model, seed=1, executor="serial") as phi:
        times, mean, stderr = step_times(phi, x, case.p, repeats)
    out = np.empty((realizations, len(model.chosen)))
    kernels = model.network.kernels(model.parameter_index)
    events = kernels.ensemble(model.lift(x, case.p, None), model.rate_constants(case.p),
                              model.volume, T, np.zeros(4, dtype=np.uint64),
                              np.arange(realizations), np.asarray(model.chosen), out)
    return {"times": times, "events": events, "mean": mean[0], "stderr": stderr[0],
            "x": x, "model": model}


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
    times = []
    for seed in range(repeats):
        tic = time.perf_counter()
        results = solver.run(number_of_trajectories=realizations, variables=variables,
                             seed=seed + 2)
        times.append(time.perf_counter() - tic)
    first = model.coarse_names[0]
    final = np.array([trajectory[first][-1] for trajectory in results]) / model.volume
    return {"startup": start, "times": times, "mean": final.mean(),
            "stderr": final.std(ddof=1) / np.sqrt(len(final))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--realizations", type=int, default=100)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--startup", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.startup:
        return _startup_child(args.startup)
    print(f"{args.realizations} realizations, T = {T}, one core each; times in ms "
          f"(best of {args.repeats} steps; start-up: build and first step, fresh process)")
    header = ("| case | events/step | ours: ns/event | ours: step | SSACSolver: ns/event | "
              "SSACSolver: step | **ratio per step** | ours: start-up warm / cold | "
              "SSACSolver: start-up | ratio, start-up + 1st step (warm) | agree (z) |")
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
            ratio = their_best / best
            ratios.append(ratio)
            z = (mine["mean"] - other["mean"]) / np.hypot(mine["stderr"], other["stderr"])
            print(f"| {case.label} | {mine['events']:,} | {best / mine['events'] * 1e9:.0f} | "
                  f"{best * 1e3:.2f} (median {np.median(mine['times']) * 1e3:.2f}) | "
                  f"{their_best / mine['events'] * 1e9:.0f} | {their_best * 1e3:.1f} "
                  f"(median {np.median(other['times']) * 1e3:.1f}) | **{ratio:.1f}x** | "
                  f"{warm:.2f} s / {cold:.1f} s | {other['startup']:.1f} s | "
                  f"{other['startup'] / warm:.0f}x | {z:+.1f} |", flush=True)
    print(f"smallest ratio per step {min(ratios):.1f}x: the 5x target is "
          f"{'met' if min(ratios) >= 5 else 'NOT met'} in every case")


if __name__ == "__main__":
    main()
