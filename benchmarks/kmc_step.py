"""Time one paper-scale KMC coarse step (800x800 sites, 100 realizations, T = 0.5).

Target (issue 2): <= 1 s on one core. The machine is shared and noisy, so the figure is also
reported as a ratio against a baseline measured in the same run: the textbook direct method
(three reaction channels, -log(u)/a0 waiting times, numba's legacy generator), i.e. the
"plain numba direct-method loop" of GUIDE.md.

When GillesPy2 is importable (the ``bench`` extra: ``pip install -e '.[bench]'``, with g++ on
the machine), the same ensemble also runs through its C++ ``SSACSolver`` on the identical
model (three channels: adsorption alpha (N - n), desorption gamma n, reaction
kr n (1 - n/N)^2), as one more row; its events/s count the events one coarse step of our
kernel simulated (its ``evolve_counted``), the same process's expected number. GillesPy2 builds its solver with SCons run by the
interpreter on the PATH, so this script puts its own interpreter's scripts first there.

    python benchmarks/kmc_step.py [--repeats 5]
"""

from __future__ import annotations

import argparse
import importlib.util
import math
import os
import statistics
import sys
import time

import numba
import numpy as np

from coarseframe import CoarseTimestepper, Registry

THETA, KR = 0.4920, 3.9617


@numba.njit(nogil=True)
def textbook_direct_method(n: int, sites: int, alpha: float, gamma: float, kr: float,
                           horizon: float, seed: int) -> int:
    np.random.seed(seed)
    t = 0.0
    events = 0
    while True:
        vacant = 1.0 - n / sites
        rates = (alpha * (sites - n), gamma * n, kr * n * vacant * vacant)
        total = rates[0] + rates[1] + rates[2]
        t += -math.log(1.0 - np.random.random()) / total
        if t > horizon:
            return events
        pick = np.random.random() * total
        if pick < rates[0]:
            n += 1
        elif pick < rates[0] + rates[1]:
            n -= 1
        else:
            n -= 1
        events += 1


def gillespy2_ensemble(model, theta: float, kr: float):
    """A run() of GillesPy2's SSACSolver over the model's ensemble (compiled here, once);
    returns the final coverages."""
    import gillespy2

    os.environ["PATH"] = os.path.dirname(sys.executable) + os.pathsep + os.environ["PATH"]
    system = gillespy2.Model(name="no_oxidation")
    system.add_parameter([gillespy2.Parameter(name=name, expression=value) for name, value in
                          (("alpha", model.alpha), ("gamma", model.gamma), ("kr", kr),
                           ("N", model.sites))])
    no = gillespy2.Species(name="NO", initial_value=round(theta * model.sites), mode="discrete")
    system.add_species(no)
    system.add_reaction([
        gillespy2.Reaction(name="adsorption", reactants={}, products={no: 1},
                           propensity_function="alpha*(N-NO)"),
        gillespy2.Reaction(name="desorption", reactants={no: 1}, products={},
                           propensity_function="gamma*NO"),
        gillespy2.Reaction(name="reaction", reactants={no: 1}, products={},
                           propensity_function="kr*NO*(1-NO/N)*(1-NO/N)")])
    system.timespan(np.array([0.0, model.T]))
    solver = gillespy2.SSACSolver(model=system)

    def run(seed: int = 1) -> np.ndarray:
        results = system.run(solver=solver, number_of_trajectories=model.realizations,
                             seed=seed)
        return np.array([trajectory["NO"][-1] for trajectory in results]) / model.sites

    return run


def best_of(repeats: int, run) -> float:
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        run()
        times.append(time.perf_counter() - started)
    return min(times), statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()

    model = Registry().create("timestepper", "no-oxidation-kmc")  # shipped defaults
    serial = CoarseTimestepper(model, seed=1, executor="serial")
    serial([THETA], KR)  # compile / load the numba cache
    step = serial([THETA], KR)
    n0 = round(THETA * model.sites)
    events = step.events  # the plugin's evolve_counted counts them

    def baseline() -> None:
        for i in range(model.realizations):
            textbook_direct_method(n0, model.sites, model.alpha, model.gamma, KR, model.T, i)

    baseline()  # compile
    base_best, base_median = best_of(args.repeats, baseline)
    one_best, one_median = best_of(args.repeats, lambda: serial([THETA], KR))
    with CoarseTimestepper(model, seed=1) as parallel:  # default executor: all cores
        parallel([THETA], KR)
        all_best, all_median = best_of(args.repeats, lambda: parallel([THETA], KR))

    print(f"paper-scale coarse step: {model.sites} sites x {model.realizations} realizations, "
          f"T = {model.T}, {events / 1e6:.1f} M events (theta {THETA} -> {step.mean[0]:.4f})")
    print(f"  baseline textbook direct method, 1 core: {base_best:.3f} s best, "
          f"{base_median:.3f} s median ({events / base_best / 1e6:.0f} M events/s)")
    print(f"  coarseframe KMC, 1 core:                 {one_best:.3f} s best, "
          f"{one_median:.3f} s median ({events / one_best / 1e6:.0f} M events/s), "
          f"{base_best / one_best:.2f}x the baseline")
    print(f"  coarseframe KMC, {parallel.workers} processes:             {all_best:.3f} s best, "
          f"{all_median:.3f} s median, {one_best / all_best:.2f}x one core")
    if importlib.util.find_spec("gillespy2") is not None:
        gillespy2_run = gillespy2_ensemble(model, THETA, KR)
        coverages = gillespy2_run()
        g_best, g_median = best_of(min(args.repeats, 3), gillespy2_run)
        print(f"  GillesPy2 SSACSolver (C++), 1 core:      {g_best:.3f} s best, "
              f"{g_median:.3f} s median ({events / g_best / 1e6:.1f} M events/s); "
              f"coarseframe 1 core is {g_best / one_best:.1f}x faster")
        print(f"    same model: theta {THETA} -> {coverages.mean():.5f} "
              f"± {coverages.std(ddof=1) / math.sqrt(coverages.size):.5f} (GillesPy2), "
              f"{step.mean[0]:.5f} ± {step.stderr[0]:.5f} (coarseframe)")
    else:
        print("  GillesPy2 not installed: no SSACSolver row (pip install -e '.[bench]')")
    print(f"  target <= 1 s on one core: {'met' if one_best <= 1.0 else 'NOT met'}")


if __name__ == "__main__":
    main()
