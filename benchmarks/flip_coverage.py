"""How often the noisy logistic map's period-doubling interval covers r = 3.

    python benchmarks/flip_coverage.py [--seeds 20]

The map x -> r x (1 - x) plus N(0, 0.01^2) per realization, 40 realizations (the mean map
exact, so the flip is at r = 3; the model is ``Logistic`` of tests/test_flip.py), traced over
r in [1.5, 3.5] with default options by both continuators, seeds 1..N. Prints each flip with
its z-score and, per continuator, the z mean, sd and 2-sigma coverage.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

import numpy as np

from coarseframe import CoarseTimestepper
from coarseframe.continuators import FeedbackContinuator, NewtonContinuator, Start

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from test_flip import Logistic  # noqa: E402  (the test model, not a shipped plugin)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20)
    args = parser.parse_args()
    logging.getLogger("coarseframe").setLevel(logging.ERROR)
    start = Start.from_points([1 - 1 / 1.5], 1.5, [1 - 1 / 1.6], 1.6)
    for continuator in (FeedbackContinuator, NewtonContinuator):
        z = []
        for seed in range(1, args.seeds + 1):
            phi = CoarseTimestepper(Logistic(noise=0.01, realizations=40), seed=seed,
                                    executor="serial")
            branch = continuator(p_range=(1.5, 3.5)).trace(phi, start)
            flips = [s for s in branch.special_points if s.kind == "flip"]
            for flip in flips:
                z.append((flip.p - 3.0) / flip.p_stderr)
                print(f"{continuator.kind} seed {seed}: r = {flip.p:.5f} ± {flip.p_stderr:.5f}"
                      f" (z {z[-1]:+.2f})" + ("" if len(flips) == 1 else
                                              f", one of {len(flips)} flips"))
        values = np.array(z)
        print(f"{continuator.kind}: {len(values)} flips over {args.seeds} seeds, z mean "
              f"{values.mean():+.2f}, sd {values.std(ddof=1):.2f}, 2-sigma coverage "
              f"{np.mean(np.abs(values) <= 2):.0%}")


if __name__ == "__main__":
    main()
