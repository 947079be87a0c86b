"""One coarse step of the toggle switch: the reaction-network plugin's numba kernel against
GillesPy2's C++ SSACSolver (variable=True, so parameters and initial counts change per call
without a rebuild), same model, state, horizon and ensemble, on one core, in one run.

Start-up is timed separately and included in the first step: building the plugin's model
(SBML or Python import, code generation, numba compile or cache load) versus building the
solver (C++ compile, cached by GillesPy2 between runs only in its own build folder).

    python benchmarks/reaction_network.py [--volume 400] [--realizations 100] [--repeats 5]
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import gillespy2
import numpy as np
from coarseframe_reaction_network import ReactionNetworkSSA
from coarseframe_reaction_network.toggle import toggle_switch

from coarseframe import CoarseTimestepper

X, P, T = np.array([1.0, 2.5]), 4.5, 0.5


def ours(volume: float, realizations: int, repeats: int) -> tuple[float, list[float], float]:
    """(start-up, step times, mean events per step)."""
    start = time.perf_counter()
    model = ReactionNetworkSSA(volume=volume, T=T, realizations=realizations)
    kernels = model.network.kernels(model.parameter_index)
    kernels.ssa(model.lift(X, P, None), model.rate_constants(P), volume, 1e-9,
                model.network.stoichiometry, np.random.default_rng(0))
    startup = time.perf_counter() - start
    steps, events = [], []
    with CoarseTimestepper(model, seed=1, executor="serial") as phi:
        for _ in range(repeats):
            tic = time.perf_counter()
            phi(X, P)
            steps.append(time.perf_counter() - tic)
    rng = np.random.default_rng(2)
    for _ in range(realizations):
        n = model.lift(X, P, rng)
        events.append(kernels.ssa(n, model.rate_constants(P), volume, T,
                                  model.network.stoichiometry, rng))
    return startup, steps, float(np.sum(events))


def gillespy(volume: float, realizations: int, repeats: int) -> tuple[float, list[float]]:
    import SCons  # GillesPy2 builds with `python -m SCons` in the base interpreter: show it ours

    os.environ["PYTHONPATH"] = os.pathsep.join(
        [str(Path(SCons.__file__).parents[1]), os.environ.get("PYTHONPATH", "")])
    model = toggle_switch(volume=volume)
    model.timespan(gillespy2.TimeSpan(np.array([0.0, T])))
    start = time.perf_counter()
    solver = gillespy2.SSACSolver(model=model, variable=True)
    startup = time.perf_counter() - start
    counts = {"U": int(round(X[0] * volume)), "V": int(round(X[1] * volume)), "a1": P}
    steps = []
    for seed in range(repeats):
        tic = time.perf_counter()
        solver.run(number_of_trajectories=realizations, variables=counts, seed=seed + 1)
        steps.append(time.perf_counter() - tic)
    return startup, steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--volume", type=float, default=400.0)
    parser.add_argument("--realizations", type=int, default=100)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    ours_start, ours_steps, events = ours(args.volume, args.realizations, args.repeats)
    theirs_start, theirs_steps = gillespy(args.volume, args.realizations, args.repeats)
    print(f"toggle switch, volume {args.volume:g}, {args.realizations} realizations, T = {T}: "
          f"{events:.0f} events per coarse step")
    for label, startup, steps in (("numba kernel", ours_start, ours_steps),
                                  ("SSACSolver", theirs_start, theirs_steps)):
        print(f"  {label:13s} start-up {startup:7.3f} s, step best {min(steps):.4f} s, "
              f"median {np.median(steps):.4f} s ({events / min(steps) / 1e6:.1f} M events/s), "
              f"first step with start-up {startup + steps[0]:.3f} s")
    print(f"  ratio SSACSolver / numba per step: {min(theirs_steps) / min(ours_steps):.1f}x "
          f"(best), {(theirs_start + theirs_steps[0]) / (ours_start + ours_steps[0]):.1f}x "
          "(first step with start-up)")


if __name__ == "__main__":
    main()
