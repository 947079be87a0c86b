"""z-scores of the Hopf detector's location and frequency on a noisy Bogdanov-Takens normal
form, against the exact map's Hopf point (``benchmarks/hopf_frequency_z.md``).

dx/dt = y, dy/dt = b1 + b2 x + x^2 - x y, its RK4 map over T = 0.5 (tests/test_codim2.py);
the noisy model adds Gaussian noise 0.002 (1 + |x|) per realization (16 realizations), so its
coarse mean is the exact map. The branch in b1 is traced through the Hopf point at b1 = 0
with the Newton continuator for each seed; z = (found - exact) / standard error.

    .venv/bin/python benchmarks/hopf_frequency_z.py --b2 -0.9 --seeds 16
    .venv/bin/python benchmarks/hopf_frequency_z.py --b2 -0.9 --off   # relinearize and
                                                                        # position_noise off
    .venv/bin/python benchmarks/hopf_frequency_z.py --seeds 48 --adaptive-ensemble false
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import attrs
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from test_codim2 import BogdanovTakensNormalForm, gaussian_draws, rk4  # noqa: E402

from coarseframe import CoarseTimestepper  # noqa: E402
from coarseframe.continuators import NewtonContinuator, Start  # noqa: E402
from coarseframe.folds import FoldDetector  # noqa: E402
from coarseframe.hopf import HopfDetector  # noqa: E402
from coarseframe.params import bounded  # noqa: E402


@attrs.frozen
class Exact(BogdanovTakensNormalForm):
    parameter_bounds = (-1.0, 1.0)


@attrs.frozen
class Noisy(Exact):
    noise: float = bounded(0.002, 0.0, math.inf, doc="noise per unit of 1 + |x|")
    realizations: int = bounded(16, 1, math.inf, integer=True, doc="realizations")
    stochastic = True

    def run_realizations(self, x, p, horizon, seed, indices):
        mean = rk4(lambda v: self.rate(v, p), x, horizon)
        return mean + self.noise * gaussian_draws(seed, indices, len(x)) * (1 + np.abs(x))


def hopf_points(model, seed, detector=None, **options):
    """The Hopf points of the branch in b1 from b1 = min(0.15, 0.2 b2^2) (below the fold at
    b2^2 / 4) down through b1 = 0 (``options``: the continuator's, adaptive_ensemble say)."""
    b2 = model.b2
    first = min(0.15, 0.2 * b2 * b2)
    def state(b1):
        return np.array([(-b2 - math.sqrt(b2 * b2 - 4 * b1)) / 2, 0.0])
    detectors = (FoldDetector(), detector or HopfDetector())
    with CoarseTimestepper(model, seed=seed, executor="serial") as phi:
        branch = NewtonContinuator(p_range=(-0.3, 0.2), detectors=detectors,
                                   **options).trace(
            phi, Start.from_points(state(first), first, state(first - 0.01), first - 0.01))
    return [s for s in branch.special_points if s.kind == "hopf"]


def z_scores(b2, seeds, detector=None, noise=0.002, **options):
    """(z of p, z of the frequency) per seed with one Hopf point, and the seeds that found
    another number of them."""
    exact = hopf_points(Exact(b2=b2), 0)[0]
    scores, other = [], []
    for seed in seeds:
        found = hopf_points(Noisy(b2=b2, noise=noise), seed, detector, **options)
        if len(found) != 1:
            other.append((seed, len(found)))
            continue
        h = found[0]
        scores.append(((h.p - exact.p) / h.p_stderr,
                       (h.frequency - exact.frequency) / h.frequency_stderr))
    return np.array(scores), other


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--b2", type=float, default=-0.9)
    parser.add_argument("--seeds", type=int, default=16)
    parser.add_argument("--first", type=int, default=0)
    parser.add_argument("--off", action="store_true",
                        help="relinearize and position_noise off (log format 7's detector)")
    parser.add_argument("--adaptive-ensemble", choices=("true", "false"),
                        help="the continuator's adaptive_ensemble (default: its default)")
    args = parser.parse_args()
    options = {} if args.adaptive_ensemble is None else {
        "adaptive_ensemble": args.adaptive_ensemble == "true"}
    detector = HopfDetector(relinearize=not args.off, position_noise=not args.off)
    z, other = z_scores(args.b2, range(args.first, args.first + args.seeds), detector,
                        **options)
    print(f"b2 = {args.b2}, {len(z)} seeds with one Hopf point; others: {other}")
    for name, column in zip(("p", "frequency"), z.T, strict=True):
        print(f"  z of {name}: sd {column.std(ddof=1):.2f}, mean {column.mean():+.2f}, "
              f"max |z| {np.abs(column).max():.2f}")


if __name__ == "__main__":
    main()
