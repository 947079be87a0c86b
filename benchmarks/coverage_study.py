"""Do the 2-sigma intervals of the stochastic A and B cover the truth? A coverage study of the
estimator the continuation uses by default, and of the alternatives, on the NO-oxidation KMC.

At each steady state at kr = 10 (three of them; the middle one unstable) and for each seed,
one base run Phi_T(x, kr) is made and every estimator linearizes against it (the base is
shared as in the continuation, where the corrector's first iteration reuses it), so the
estimators are compared on the same random numbers. The truth is the mean-field ODE's exact
A and B (variational equations); the KMC's own A and B differ from them by O(1/N), measured
here with one large ensemble (``--truth-realizations``) and shown against the standard error
at the study's ensemble size, so that an estimator is not blamed for a finite-size shift.
(Not called ``coverage.py``: that name would shadow the ``coverage`` package, which numba
imports, for every script in this directory.)

For honest 2-sigma intervals about 95% cover (90-99% for 300 intervals), and the z-scores
(estimate - truth) / stderr have mean near 0 and standard deviation near 1.

    python benchmarks/coverage_study.py [--seeds 100] [--first-seed 200] [--sites 10000]
        [--realizations 50] [--truth-realizations 20000]
"""

from __future__ import annotations

import argparse
import logging
import os
import time
from concurrent.futures import ProcessPoolExecutor

import attrs
import numpy as np

from coarseframe import CoarseTimestepper, Registry
from coarseframe.continuators import FeedbackContinuator
from coarseframe.jacobian import FiniteDifference

KR = 10.0

ALTERNATIVES = {
    "forward, factor 4": FiniteDifference(one_sided=True),
    "forward, factor 1": FiniteDifference(one_sided=True, factor=1.0),
    "forward, factor 0.5": FiniteDifference(one_sided=True, factor=0.5),
    "central, factor 2": FiniteDifference(one_sided=False, factor=2.0),
}
"""Estimators compared with the continuation's default (central differences, factor 4): forward
differences against the shared base run (one coarse step per direction) as the default was
before format 3 and with smaller steps, and central ones with a smaller step."""


def finite_size_shift(model, states, exact, realizations: int, pool) -> None:
    """The KMC's own A and B from one large ensemble, against the ODE: central differences with
    a quarter of the default step, whose O(h^2) bias is then 16 times smaller than the
    default's (at the middle state the default's is +0.005, measured so)."""
    big = attrs.evolve(model, realizations=realizations)
    with CoarseTimestepper(big, seed=1, executor=pool) as phi:
        for theta, (A, B) in zip(states, exact, strict=True):
            lin = FiniteDifference(one_sided=False, factor=1.0).linearize(phi, [theta], KR)
            print(f"  theta = {theta:.5f}: KMC A = {lin.A[0, 0]:.5f} ± {lin.A_stderr[0, 0]:.5f} "
                  f"(ODE {A:.5f}), B = {lin.B[0]:.6f} ± {lin.B_stderr[0]:.6f} (ODE {B:.6f})",
                  flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=100)
    parser.add_argument("--first-seed", type=int, default=200)
    parser.add_argument("--sites", type=int, default=10_000)
    parser.add_argument("--realizations", type=int, default=50)
    parser.add_argument("--truth-realizations", type=int, default=20_000,
                        help="ensemble for the KMC's own A and B (0: skip)")
    args = parser.parse_args()
    # a kr perturbation on the upper branch moves few realizations and is grown: not news here
    logging.getLogger("coarseframe.jacobian").setLevel(logging.ERROR)
    registry = Registry()
    ode = registry.create("timestepper", "no-oxidation-ode")
    model = registry.create("timestepper", "no-oxidation-kmc", sites=args.sites,
                            realizations=args.realizations, kr=KR)
    states = [float(theta) for theta in ode.steady_states(KR)]
    exact = [ode.linearization(theta, KR) for theta in states]
    estimators = {"default": FeedbackContinuator().estimator, **ALTERNATIVES}
    print(f"default estimator: {estimators['default']!r}")
    started = time.perf_counter()
    rows: dict[str, list[tuple[int, float, float, float, float, int]]] = {
        name: [] for name in estimators}
    with ProcessPoolExecutor(os.cpu_count()) as pool:
        if args.truth_realizations:
            print(f"finite-size shift ({args.truth_realizations} realizations, central, factor 1):")
            finite_size_shift(model, states, exact, args.truth_realizations, pool)
        for seed in range(args.first_seed, args.first_seed + args.seeds):
            with CoarseTimestepper(model, seed=seed, executor=pool) as phi:
                for index, theta in enumerate(states):
                    base = phi([theta], KR)
                    for name, estimator in estimators.items():
                        lin = estimator.linearize(phi, [theta], KR, base=base)
                        rows[name].append((index, lin.A[0, 0], lin.A_stderr[0, 0], lin.B[0],
                                           lin.B_stderr[0], lin.coarse_steps + 1))
    seconds = time.perf_counter() - started
    print(f"{args.seeds} seeds ({args.first_seed}-{args.first_seed + args.seeds - 1}) x "
          f"{len(states)} states at kr = {KR:g}, N = {args.sites}, R = {args.realizations}, "
          f"{seconds:.0f} s; truth: the ODE's exact A, B")
    print(f"{'estimator':20s} {'steps':>5s}  {'A: 2σ cover':>11s} {'mean z':>7s} {'sd z':>5s}"
          f" {'se':>7s}  {'B: 2σ cover':>11s} {'mean z':>7s} {'sd z':>5s}"
          f"   mean z(A) per state")
    for name, values in rows.items():
        table = np.array(values)
        index, steps = table[:, 0].astype(int), table[:, 5]
        truth_A = np.array([exact[i][0] for i in index])
        truth_B = np.array([exact[i][1] for i in index])
        z_A = (table[:, 1] - truth_A) / table[:, 2]
        z_B = (table[:, 3] - truth_B) / table[:, 4]
        per_state = " ".join(f"{z_A[index == i].mean():+.2f}" for i in range(len(states)))
        print(f"{name:20s} {steps.mean():5.1f}  {np.mean(np.abs(z_A) <= 2):11.1%} "
              f"{z_A.mean():+7.2f} {z_A.std(ddof=1):5.2f} {table[:, 2].mean():7.4f}  "
              f"{np.mean(np.abs(z_B) <= 2):11.1%} {z_B.mean():+7.2f} {z_B.std(ddof=1):5.2f}"
              f"   {per_state}")


if __name__ == "__main__":
    main()
