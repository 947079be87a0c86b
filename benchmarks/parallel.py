"""Parallel throughput of one paper-scale KMC coarse step (no-oxidation-kmc defaults: 800x800
sites, 100 realizations, T = 0.5), one table from one run.

Rows: one core (the baseline), the default executor (a process per core), and Dask
LocalClusters of 1 and 2 single-threaded worker processes, started as ``--executor dask``
starts them (:meth:`coarseframe.cluster.DaskCluster.start`), each ratio against the row it
scales from, measured in the same run. Every timestepper is warmed up first (pool and cluster
start-up, the numba cache loaded in every worker), checked to give the serial numbers, and
then timed ``--repeats`` times, interleaved round by round so that a burst of load from
elsewhere on a shared machine hits every row alike; the best time counts. The last column is
what a call costs on that executor besides simulating: the same ensemble with a horizon of
1e-9 (no KMC event), through a second timestepper on the same pool or cluster (so that the
first one's split is not disturbed), minus the same on one core.

The ceiling row says what the machine itself allows: two independent one-core steps run at
the same time in two processes (no splitting, no scheduler, nothing shared), against one of
them alone in the same pool. No executor can scale better than that, so the LocalCluster's
ratio is read against it as well as against the 1.8x target.

    python benchmarks/parallel.py [--repeats 7]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor

from coarseframe import CoarseTimestepper, Registry
from coarseframe.cluster import DaskCluster

THETA, KR = 0.4920, 3.9617
NO_EVENT = 1e-9


def timed(call: Callable[[], object]) -> float:
    started = time.perf_counter()
    call()
    return time.perf_counter() - started


_ALONE: CoarseTimestepper | None = None


def _start_alone() -> None:
    """Pool initializer: one serial paper-scale timestepper per process, warmed up."""
    global _ALONE
    _ALONE = CoarseTimestepper(Registry().create("timestepper", "no-oxidation-kmc"), seed=1,
                               executor="serial")
    _ALONE([THETA], KR)


def _step_alone(_: int) -> None:
    assert _ALONE is not None
    _ALONE([THETA], KR)


def ceiling(repeats: int) -> tuple[float, float]:
    """Best times of one serial step alone and of two at once, in a pool of two processes."""
    with ProcessPoolExecutor(2, initializer=_start_alone) as pool:
        list(pool.map(_step_alone, range(2)))  # both processes started and warm
        alone, together = [], []
        for _ in range(repeats):
            alone.append(timed(lambda: list(pool.map(_step_alone, range(1)))))
            together.append(timed(lambda: list(pool.map(_step_alone, range(2)))))
    return min(alone), min(together)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()

    load_before = os.getloadavg()[0]
    model = Registry().create("timestepper", "no-oxidation-kmc")  # shipped defaults
    clusters = {1: DaskCluster.start(1), 2: DaskCluster.start(2)}
    rows = {"one core (serial)": ("one core (serial)", dict(executor="serial")),
            "2 processes (default executor)": ("one core (serial)",
                                               dict(executor="processes", workers=2)),
            "LocalCluster, 1 worker": ("one core (serial)", dict(scheduler=clusters[1].client)),
            "LocalCluster, 2 workers": ("LocalCluster, 1 worker",
                                        dict(scheduler=clusters[2].client))}
    phis = {name: CoarseTimestepper(model, seed=1, **options)
            for name, (_, options) in rows.items()}
    # the fixed cost: a second timestepper per pool (the processes row shares none: its own)
    idle = {name: CoarseTimestepper(model, seed=2, **options)
            for name, (_, options) in rows.items()}
    try:
        reference = phis["one core (serial)"]([THETA], KR)
        for phi in phis.values():
            phi.calls = phi.seeds_drawn = 0  # every row simulates the same steps
            assert phi([THETA], KR) == reference, "an executor changed the result"
        for phi in idle.values():
            phi([THETA], KR, horizon=NO_EVENT)
        times: dict[str, list[float]] = {name: [] for name in rows}
        fixed: dict[str, list[float]] = {name: [] for name in rows}
        for _ in range(args.repeats):
            for name in rows:
                times[name].append(timed(lambda: phis[name]([THETA], KR)))
                fixed[name].append(timed(lambda: idle[name]([THETA], KR, horizon=NO_EVENT)))
        tasks = {name: max(phi.blocks, 1) for name, phi in phis.items()}
    finally:
        for phi in [*phis.values(), *idle.values()]:
            phi.close()
        for cluster in clusters.values():
            cluster.shutdown()

    alone, together = ceiling(args.repeats)
    best = {name: min(t) for name, t in times.items()}
    inline = min(fixed["one core (serial)"])
    print(f"paper-scale KMC coarse step: {model.sites} sites x {model.realizations} "
          f"realizations, T = {model.T}; best of {args.repeats} (median in brackets); "
          f"load average {load_before:.1f} before, {os.getloadavg()[0]:.1f} after "
          f"on {os.cpu_count()} cores\n")
    print("| executor | tasks per step | best (median) | ratio | cost of a call besides "
          "simulating |")
    print("|---|---|---|---|---|")
    for name, (base, _) in rows.items():
        ratio = f"{best[base] / best[name]:.2f}x {base}" if base != name else "1 (baseline)"
        print(f"| {name} | {tasks[name]} | {best[name]:.3f} s "
              f"({statistics.median(times[name]):.3f} s) | {ratio} | "
              f"{1e3 * (min(fixed[name]) - inline):.1f} ms |")
    print(f"| ceiling: 2 independent one-core steps at once | 2 | {together:.3f} s for two | "
          f"{2 * alone / together:.2f}x one alone ({alone:.3f} s) | - |")
    target = best["LocalCluster, 1 worker"] / best["LocalCluster, 2 workers"]
    print(f"\ntarget LocalCluster 2 workers >= 1.8x 1 worker: "
          f"{'met' if target >= 1.8 else 'NOT met'} ({target:.2f}x); every row gave the "
          f"serial numbers (theta {THETA} -> {reference.mean[0]:.5f})")


if __name__ == "__main__":  # the LocalCluster's worker processes import this module again
    main()
