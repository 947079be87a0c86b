"""Parallel throughput of one paper-scale KMC coarse step (no-oxidation-kmc defaults: 800x800
sites, 100 realizations, T = 0.5), one table from one run.

Rows: one core (the baseline), the default executor (a process per core), and Dask
LocalClusters of 1 and 2 single-threaded worker processes (``executor="dask"``), each ratio
against the row it scales from, measured in the same run. Every timestepper is warmed up
first (pool and cluster start-up, the numba cache loaded in every worker) and then timed
``--repeats`` times, interleaved round by round so that a burst of load from elsewhere on a
shared machine hits every row alike; the best time counts.

    python benchmarks/parallel.py [--repeats 7]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np

from coarseframe import CoarseTimestepper, Registry

THETA, KR = 0.4920, 3.9617


def timed(phi: CoarseTimestepper) -> float:
    started = time.perf_counter()
    phi([THETA], KR)
    return time.perf_counter() - started


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()

    load_before = os.getloadavg()[0]
    model = Registry().create("timestepper", "no-oxidation-kmc")  # shipped defaults
    rows = {"one core (serial)": dict(executor="serial"),
            "2 processes (default executor)": dict(executor="processes", workers=2),
            "LocalCluster, 1 worker": dict(executor="dask", workers=1),
            "LocalCluster, 2 workers": dict(executor="dask", workers=2)}
    scales_from = {"2 processes (default executor)": "one core (serial)",
                   "LocalCluster, 1 worker": "one core (serial)",
                   "LocalCluster, 2 workers": "LocalCluster, 1 worker"}
    phis = {name: CoarseTimestepper(model, seed=1, **options) for name, options in rows.items()}
    try:
        reference = phis["one core (serial)"]([THETA], KR)
        for phi in phis.values():
            phi.calls = phi.seeds_drawn = 0  # every row simulates the same steps
            assert phi([THETA], KR) == reference, "an executor changed the result"
        times: dict[str, list[float]] = {name: [] for name in rows}
        for _ in range(args.repeats):
            for name, phi in phis.items():
                times[name].append(timed(phi))
        blocks = {name: phi.blocks for name, phi in phis.items()}
    finally:
        for phi in phis.values():
            phi.close()

    best = {name: min(t) for name, t in times.items()}
    print(f"paper-scale KMC coarse step: {model.sites} sites x {model.realizations} "
          f"realizations, T = {model.T}; best of {args.repeats} (median in brackets); "
          f"load average {load_before:.1f} before, {os.getloadavg()[0]:.1f} after "
          f"on {os.cpu_count()} cores\n")
    print("| executor | tasks per step | best (median) | ratio |")
    print("|---|---|---|---|")
    for name in rows:
        base = scales_from.get(name)
        ratio = f"{best[base] / best[name]:.2f}x {base}" if base else "1 (baseline)"
        print(f"| {name} | {blocks[name] or 1} | {best[name]:.3f} s "
              f"({statistics.median(times[name]):.3f} s) | {ratio} |")
    target = best["LocalCluster, 1 worker"] / best["LocalCluster, 2 workers"]
    print(f"\ntarget LocalCluster 2 workers >= 1.8x 1 worker: {'met' if target >= 1.8 else 'NOT met'}"
          f" ({target:.2f}x)")
    print(f"theta {THETA} -> {np.round(reference.mean[0], 4)} (identical on every executor)")


if __name__ == "__main__":  # the LocalCluster's worker processes import this module again
    main()
