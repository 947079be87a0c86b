"""Trace small models the defaults were not developed on, with default options, and score
their folds against the exact ones.

    python benchmarks/new_models.py [--seeds 10] [--models cubic,rot3]

Each model is a cubic normal form dy/dt = q + y - y^3 (folds at q = -+2/(3 sqrt 3)) seen
another way:

- ``cubic-X-P``: the SDE dy = (q + y - y^3) dt + 0.05 dW (Euler-Maruyama, 50 realizations),
  observed as X y with the parameter p = P q: scales of 1 (1, 1), of a state of 1e-3 and a
  parameter of 1e3, and of a state of 1e4 and a parameter whose whole range is 0.04
  (1e4, 1e-2). Its coarse map is not the ODE's (the noise shifts the mean by O(0.05^2)).
- ``rot3``: (u, v, y) with the fold in y and a fast damped rotation (u, v) forced by y and
  y^2 (complex fast multipliers), classical RK4; ``rot3-noisy``: the same map plus N(0,
  0.02^2) per coordinate per realization (40 of them), so that its mean map is exactly the
  exact one's and its folds are the cubic's.

For each model and continuator it prints, per seed, the points, coarse steps per point and
folds with their z-scores against the exact folds; then the folds' z mean, sd and 2-sigma
coverage over the seeds.
"""

from __future__ import annotations

import argparse
import logging
import math
import time

import attrs
import numpy as np

from coarseframe import CoarseTimestepper, Registry

FOLD_Q = 2 / (3 * math.sqrt(3))


@attrs.frozen
class NoisyCubic:
    """dy = (q + y - y^3) dt + 0.05 dW over T = 0.5 (50 Euler-Maruyama steps), seen as
    X y, with p = P q."""

    X: float = 1.0
    P: float = 1.0
    coarse_names = ("x",)
    parameter = "p"
    stochastic = True
    realizations = 50
    horizon = 0.5

    @property
    def coarse_bounds(self) -> tuple[tuple[float, float], ...]:
        return ((-3.0 * self.X, 3.0 * self.X),)

    @property
    def parameter_bounds(self) -> tuple[float, float]:
        return (-2.0 * self.P, 2.0 * self.P)

    @property
    def parameter_default(self) -> float:
        return -self.P

    def lift(self, x: np.ndarray, p: float, rng: np.random.Generator) -> float:
        return float(x[0]) / self.X

    def evolve(self, y: float, p: float, horizon: float, rng: np.random.Generator) -> float:
        q, dt = p / self.P, horizon / 50
        for kick in 0.05 * math.sqrt(dt) * rng.standard_normal(50):
            y += (q + y - y**3) * dt + kick
        return y

    def restrict(self, y: float) -> np.ndarray:
        return np.array([y * self.X])


@attrs.frozen
class Rot3:
    """du = -u - 3v + y, dv = 3u - v + y^2, dy = p + y - y^3 (RK4, 50 steps over T = 0.5);
    with ``noise``, N(0, noise^2) added to each coordinate of each realization."""

    noise: float = 0.0
    coarse_names = ("u", "v", "y")
    coarse_bounds = ((-10.0, 10.0), (-10.0, 10.0), (-3.0, 3.0))
    parameter = "p"
    parameter_bounds = (-2.0, 2.0)
    parameter_default = -1.0
    horizon = 0.5

    @property
    def stochastic(self) -> bool:
        return self.noise > 0

    @property
    def realizations(self) -> int:
        return 40 if self.noise else 1

    def lift(self, x: np.ndarray, p: float, rng: np.random.Generator) -> np.ndarray:
        return np.array(x, dtype=float)

    def evolve(self, s: np.ndarray, p: float, horizon: float,
               rng: np.random.Generator) -> np.ndarray:
        def rate(z: np.ndarray) -> np.ndarray:
            u, v, y = z
            return np.array([-u - 3 * v + y, 3 * u - v + y * y, p + y - y**3])

        h = horizon / 50
        for _ in range(50):
            k1 = rate(s)
            k2 = rate(s + h / 2 * k1)
            k3 = rate(s + h / 2 * k2)
            k4 = rate(s + h * k3)
            s = s + h * (k1 + 2 * k2 + 2 * k3 + k4) / 6
        return s + self.noise * rng.standard_normal(3) if self.noise else s

    def restrict(self, s: np.ndarray) -> np.ndarray:
        return np.array(s, dtype=float)


MODELS = {
    "cubic-1-1": (NoisyCubic(1.0, 1.0), 1.0),
    "cubic-1e-3-1e3": (NoisyCubic(1e-3, 1e3), 1e3),
    "cubic-1e4-1e-2": (NoisyCubic(1e4, 1e-2), 1e-2),
    "rot3": (Rot3(), 1.0),
    "rot3-noisy": (Rot3(0.02), 1.0),
}
"""name: (model, its parameter scale P: the folds at -+P FOLD_Q, the window P (-1, 1))."""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--models", default=",".join(MODELS),
                        help=f"comma-separated, of {', '.join(MODELS)}")
    parser.add_argument("--continuators", default="feedback,newton")
    args = parser.parse_args()
    logging.getLogger("coarseframe.jacobian").setLevel(logging.ERROR)
    registry = Registry()
    for name in args.models.split(","):
        model, scale = MODELS[name]
        for continuator in args.continuators.split(","):
            z: list[float] = []
            steps, started = [], time.perf_counter()
            seeds = range(1, 1 + (args.seeds if model.stochastic else 1))
            for seed in seeds:
                branch = registry.create("continuator", continuator,
                                         p_range=(-scale, scale)).trace(
                    CoarseTimestepper(model, seed=seed))
                scores = [(f.p - math.copysign(scale * FOLD_Q, f.p)) / f.p_stderr
                          if f.p_stderr > 0 else 0.0 for f in branch.folds]
                z += scores if model.stochastic else []
                steps.append(branch.coarse_steps / len(branch.points))
                print(f"{name} {continuator} seed {seed}: {len(branch.points)} points, "
                      f"{steps[-1]:.1f} coarse steps/point, stop {branch.stop_reason}, folds "
                      + ", ".join(f"{f.p / scale:+.5f} ± {f.p_stderr / scale:.2g} ("
                                  + (f"{s:+.2f}σ" if model.stochastic else
                                     f"{abs(f.p) / (scale * FOLD_Q) - 1:+.1e} relative") + ")"
                                  for f, s in zip(branch.folds, scores))
                      + f" (exact ±{FOLD_Q:.5f}, in units of P)", flush=True)
            summary = (f"{name} {continuator}: {len(seeds)} seed(s), "
                       f"{np.mean(steps):.1f} coarse steps/point, "
                       f"{time.perf_counter() - started:.0f} s")
            if len(z) > 1:
                zs = np.array(z)
                summary += (f"; {zs.size} folds, z mean {zs.mean():+.2f}, sd "
                            f"{zs.std(ddof=1):.2f}, 2σ coverage {np.mean(np.abs(zs) <= 2):.0%}")
            print(summary, flush=True)


if __name__ == "__main__":
    main()
