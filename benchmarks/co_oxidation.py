"""CO oxidation with a buffer (the BYK model): every fold and Hopf point a trace reports
against an independent computation.

    python benchmarks/co_oxidation.py [--out DIR] [--kmc-log RUN.mcap ...] [--skip-kmc]

(a) The mean field, ``coarseframe trace co-oxidation-ode --continuator C`` for both built-in
continuators with default options. The reference is computed here, from the published
equations written out again below (not the plugin's code): each special point is polished by
scipy's root (hybr) on its extended system, F(u, q2) = 0 with det J = 0 (fold) or with the Hurwitz
condition c1 c2 = c3 of J's characteristic polynomial (Hopf; c2 = omega^2 > 0), J the analytic
Jacobian. Reported: relative error of q2, of the state (max norm) and of the frequency.

(b) The KMC at its default size (400000 sites, 100 realizations, T = 2): the standard errors
of one coarse step against the NO paper-scale one, then ``coarseframe trace co-oxidation-kmc
--continuator C --seed 1 --from X0,P0 --to X1,P1 --p-range 1.02 1.058`` for ``newton`` and
for ``feedback --designer dlqr`` (from two points of the mean-field branch before the first
Hopf point: simulating to a steady state would cost hundreds of coarse steps; the default
pole placement does not get through, see benchmarks/co_oxidation.md). Reported per special point: q2 +- 2
standard errors and whether that covers the mean-field value; per branch point, its distance
from the mean-field curve in standard errors (the Mahalanobis distance of (x, q2) under the
point's covariance to the nearest point of the curve, a graph over theta_O). ``--kmc-log``
analyses recorded runs instead of tracing again.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from scipy.optimize import minimize_scalar, root

BIN = Path(sys.executable).parent / "coarseframe"
Q1, Q3, Q4, Q5, Q6, K = 2.5, 10.0, 0.0675, 1.0, 0.1, 0.4
KMC_START = ["--from", "0.09,0.2064694770,0.5025218021,1.0271667623",
             "--to", "0.087,0.2126892246,0.5002219824,1.0310849736", "--p-range", "1.02", "1.058"]


def rate(u: np.ndarray, q2: float) -> np.ndarray:
    x, y, s = u
    z = 1 - x - y - s
    return np.array([2 * Q1 * z * z - 2 * Q5 * x * x - Q3 * x * y, q2 * z - Q6 * y - Q3 * x * y,
                     Q4 * z - K * Q4 * s])


def jacobian(u: np.ndarray, q2: float) -> np.ndarray:
    x, y, s = u
    z = 1 - x - y - s
    return np.array([[-4 * Q5 * x - Q3 * y - 4 * Q1 * z, -Q3 * x - 4 * Q1 * z, -4 * Q1 * z],
                     [-q2 - Q3 * y, -q2 - Q6 - Q3 * x, -q2],
                     [-Q4, -Q4, -Q4 * (1 + K)]])


def invariants(jac: np.ndarray) -> tuple[float, float, float]:
    """c1, c2, c3 of det(l I - J) = l^3 + c1 l^2 + c2 l + c3."""
    trace = np.trace(jac)
    return -trace, 0.5 * (trace ** 2 - np.trace(jac @ jac)), -np.linalg.det(jac)


def reference(kind: str, x: list[float], p: float) -> tuple[np.ndarray, float, float | None]:
    """The special point of ``kind`` nearest (x, p), by fsolve on its extended system."""
    def system(w: np.ndarray) -> np.ndarray:
        u, q2 = w[:3], w[3]
        jac = jacobian(u, q2)
        if kind == "fold":
            return np.append(rate(u, q2), np.linalg.det(jac))
        c1, c2, c3 = invariants(jac)
        return np.append(rate(u, q2), c1 * c2 - c3)

    solution = root(system, np.append(x, p), method="hybr", tol=1e-14)
    u, q2 = solution.x[:3], float(solution.x[3])
    if np.abs(system(solution.x)).max() > 1e-13:
        raise RuntimeError(f"no {kind} near q2 = {p}: {solution.message}")
    omega = float(np.sqrt(invariants(jacobian(u, q2))[1])) if kind == "hopf" else None
    return u, q2, omega


def branch(theta_o: float) -> np.ndarray:
    """The mean-field steady state with O coverage theta_o, and its q2: (x, y, s, q2)."""
    c = 1 + 1 / K
    a = 2 * Q1 / c ** 2
    b = -2 * a * (1 - theta_o) - Q3 * theta_o
    constant = a * (1 - theta_o) ** 2 - 2 * Q5 * theta_o ** 2
    y = (-b - np.sqrt(b * b - 4 * a * constant)) / (2 * a)
    z = (1 - theta_o - y) / c
    return np.array([theta_o, y, z / K, y * (Q6 + Q3 * theta_o) / z])


def distance_to_curve(z: np.ndarray, covariance: np.ndarray) -> float:
    """Mahalanobis distance of (x, p) from the mean-field branch (pseudo-inverse: a point's
    covariance can be singular along the arclength constraint)."""
    inverse = np.linalg.pinv(covariance, rcond=1e-10)

    def squared(theta_o: float) -> float:
        d = z - branch(theta_o)
        return float(d @ inverse @ d)

    grid = np.linspace(1e-3, 0.3, 3000)
    start = grid[int(np.argmin([squared(t) for t in grid]))]
    spacing = grid[1] - grid[0]
    best = minimize_scalar(squared, bounds=(start - spacing, start + spacing), method="bounded",
                           options={"xatol": 1e-12})
    return float(np.sqrt(min(best.fun, squared(start))))


def trace(model: str, continuator: str, out: Path, extra: list[str]) -> tuple[Path, float]:
    stem = out / f"{model}-{continuator}"
    command = [str(BIN), "trace", model, "--continuator", continuator, *extra,
               "--out", f"{stem}.mcap", "--json", f"{stem}.json", "--force"]
    print("$", " ".join(command[1:]).replace(str(out) + "/", ""), flush=True)
    start = time.perf_counter()
    subprocess.run(command, check=True, capture_output=True, text=True)
    return Path(f"{stem}.mcap"), time.perf_counter() - start


def ode_rows(path: Path, seconds: float | None) -> list[str]:
    data = json.loads(path.with_suffix(".json").read_text())
    points, steps = len(data["points"]), data["coarse_steps"]
    rows = [f"{data['continuator']}: {points} points, {steps} coarse steps after the start "
            f"({steps / points:.1f} per point), stop {data['stop_reason']}"
            + ("" if seconds is None else f", {seconds:.1f} s wall")]
    for sp in data["special_points"]:
        if sp["kind"] not in ("fold", "hopf"):
            continue
        u, q2, omega = reference(sp["kind"], sp["x"], sp["p"])
        state = np.abs(np.array(sp["x"]) - u).max() / np.abs(u).max()
        freq = "" if omega is None else \
            f", omega {sp['frequency']:.10f} (rel. {abs(sp['frequency'] / omega - 1):.1e})"
        rows.append(f"  {sp['kind']}: q2 = {sp['p']:.12f}, reference {q2:.12f} "
                    f"(rel. {abs(sp['p'] / q2 - 1):.1e}), state rel. {state:.1e}{freq}")
    return rows


def kmc_rows(path: Path, seconds: float | None) -> list[str]:
    from coarseframe.log import read_log

    run = read_log(path)
    stops = run.records("stop")
    result = stops[-1].branch if stops else None
    points = result.points if result else run.records("branch_point")
    special = result.special_points if result else run.records("special_point")
    steps = result.coarse_steps if result else sum(pt.coarse_steps for pt in points[2:])
    rows = [f"{path.stem}: {len(points)} points, {steps} coarse steps after the start "
            f"({steps / len(points):.1f} per point)"
            + (f", stop {result.stop_reason}" if result else ", unfinished")
            + ("" if seconds is None else f", {seconds:.0f} s wall")]
    for sp in special:
        if sp.kind not in ("fold", "hopf"):
            continue
        u, q2, omega = reference(sp.kind, list(sp.x), sp.p)
        lo, hi = sp.p - 2 * sp.p_stderr, sp.p + 2 * sp.p_stderr
        covered = "covers" if lo <= q2 <= hi else f"misses by {min(abs(lo - q2), abs(hi - q2)):.2g}"
        freq = "" if omega is None else \
            f", omega {sp.frequency:.4f} +- {sp.frequency_stderr:.4f} (mean field {omega:.4f})"
        rows.append(f"  {sp.kind}: q2 = {sp.p:.5f} +- {sp.p_stderr:.5f}; mean field "
                    f"{q2:.5f}: [{lo:.5f}, {hi:.5f}] {covered}{freq}")
    sigmas = [distance_to_curve(np.append(pt.x, pt.p), pt.z_covariance) for pt in points]
    rows.append(f"  distance of the points from the mean-field curve: max "
                f"{max(sigmas):.2f} sigma, median {np.median(sigmas):.2f} "
                f"({sum(s > 4 for s in sigmas)} beyond 4 sigma)")
    return rows


def noise_rows() -> list[str]:
    """Standard errors of one coarse step: the NO paper-scale KMC at its fold against the
    CO KMC at its default size at each mean-field special point (seed 1, two workers)."""
    from coarseframe import CoarseTimestepper, Registry

    registry = Registry()
    no = CoarseTimestepper(registry.create("timestepper", "no-oxidation-kmc"), seed=1)
    step = no([0.505156855], 3.959587496)
    rows = [f"NO paper scale (640000 sites, 100 realizations, T = 0.5) at its fold: stderr "
            f"{step.stderr[0]:.2g}"]
    co = CoarseTimestepper(registry.create("timestepper", "co-oxidation-kmc"), seed=1)
    for kind, u, q2 in [(kind, *reference(kind, x, p)[:2]) for kind, x, p in
                        [("hopf", [0.078, 0.233, 0.492], 1.041),
                         ("fold", [0.054, 0.302, 0.460], 1.0522),
                         ("fold", [0.0247, 0.450, 0.375], 1.042),
                         ("hopf", [0.0164, 0.524, 0.328], 1.0516)]]:
        step = co(u, q2)
        rows.append(f"CO (400000 sites, 100 realizations, T = 2) at the {kind} q2 = {q2:.5f}: "
                    f"stderr {', '.join(f'{v:.2g}' for v in step.stderr)}")
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("out/co-oxidation"))
    parser.add_argument("--kmc-log", type=Path, nargs="*", default=None,
                        help="analyse these recorded KMC traces instead of running them")
    parser.add_argument("--skip-kmc", action="store_true")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    for continuator in ("feedback", "newton"):
        path, seconds = trace("co-oxidation-ode", continuator, args.out, [])
        print("\n".join(ode_rows(path, seconds)), flush=True)
    if args.skip_kmc:
        return
    print("\n".join(noise_rows()), flush=True)
    if args.kmc_log is not None:
        for path in args.kmc_log:
            print("\n".join(kmc_rows(path, None)), flush=True)
        return
    for continuator, designer in (("newton", []), ("feedback", ["--designer", "dlqr"])):
        path, seconds = trace("co-oxidation-kmc", continuator, args.out,
                              ["--seed", "1", *designer, *KMC_START])
        print("\n".join(kmc_rows(path, seconds)), flush=True)


if __name__ == "__main__":
    main()
