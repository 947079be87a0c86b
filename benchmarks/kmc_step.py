"""Time one paper-scale KMC coarse step (800x800 sites, 100 realizations, T = 0.5).

Target (issue 2): <= 1 s on one core. The machine is shared and noisy, so the figure is also
reported as a ratio against a baseline measured in the same run: the textbook direct method
(three reaction channels, -log(u)/a0 waiting times, numba's legacy generator), i.e. the
"plain numba direct-method loop" of GUIDE.md.

    python benchmarks/kmc_step.py [--repeats 5]
"""

from __future__ import annotations

import argparse
import math
import statistics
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
    from coarseframe_no_oxidation_kmc import ssa_direct

    events = sum(ssa_direct(n0, model.sites, model.alpha, model.gamma, KR, model.T,
                            np.random.default_rng(i))[1] for i in range(model.realizations))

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
    print(f"  target <= 1 s on one core: {'met' if one_best <= 1.0 else 'NOT met'}")


if __name__ == "__main__":
    main()
