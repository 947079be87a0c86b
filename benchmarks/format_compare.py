"""Today's defaults against the options the previous log format ran (an exact regression
check of a format bump): each model traced with default options and with its config read
back as a format-(N - 1) log's (:func:`coarseframe.log.upgrade.record`), compared by
points, rejected steps, coarse steps per point and special points.

    python benchmarks/format_compare.py [--models cubic schlogl-ode ...] [--continuators ...]
"""

from __future__ import annotations

import argparse
import logging
import time

from coarseframe import Registry, serialize
from coarseframe.log import upgrade
from coarseframe.log.format import FORMAT_VERSION
from coarseframe.run import TraceConfig, run_trace

MODELS = ("cubic", "schlogl-ode", "no-chain-ode", "no-oxidation-ode", "co-oxidation-ode")


def _row(config: TraceConfig, registry: Registry) -> str:
    started = time.perf_counter()
    branch = run_trace(config, registry=registry)
    specials = ", ".join(f"{s.kind} {s.p:.13g}" for s in branch.special_points)
    return (f"{len(branch.points)} points ({branch.rejected_steps} rejected), "
            f"{branch.coarse_steps / len(branch.points):.1f} steps/point, "
            f"{time.perf_counter() - started:.1f} s; {specials}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--models", nargs="*", default=list(MODELS))
    parser.add_argument("--continuators", nargs="*", default=["newton", "feedback"])
    args = parser.parse_args()
    logging.getLogger("coarseframe").setLevel(logging.ERROR)
    registry = Registry()
    for name in args.models:
        model = registry.create("timestepper", name)
        window = getattr(model, "trace_range", None)
        for continuator in args.continuators:
            config = TraceConfig(model=name, continuator=continuator, seed=1,
                                 continuator_params={} if window is None
                                 else {"p_range": tuple(window)})
            old = serialize.from_jsonable(upgrade.record(serialize.to_jsonable(config),
                                                         FORMAT_VERSION - 1))
            print(f"{name} {continuator}\n  today:    {_row(config, registry)}\n"
                  f"  format {FORMAT_VERSION - 1}: {_row(old, registry)}", flush=True)


if __name__ == "__main__":
    main()
