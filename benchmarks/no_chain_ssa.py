"""The stochastic m = 16 model of issue 9: the NO chain's exact SSA (`no-chain-ssa`, 16
compartments of 2500 sites, 100 realizations) traced with default options by both
continuators, against its mean field (`coarseframe_no_chain.reference`).

    python benchmarks/no_chain_ssa.py [--out DIR] [--seed 1] [--logs DIR]

Every run is ``coarseframe trace no-chain-ssa --continuator C --seed S --out RUN.mcap``
(``--logs`` re-analyses the logs of an earlier run instead). Reported per run: points, coarse
steps per point, each fold against the mean field's (extended-system solve) in its own
standard errors, and each point's distance from the mean-field curve: the residual
F(theta, kr) of the mean-field steady-state equations at the point, 16 numbers, against its
covariance G S G^T propagated from the point's joint (theta, kr) covariance S (G = [dF/dtheta,
dF/dkr]); its chi-square (16 degrees of freedom, or the covariance's rank) is quoted as the
two-sided normal z of the same tail probability, so "4 sigma" means what it means for m = 1.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy import stats

from coarseframe.log.show import branch_from_log
from coarseframe_no_chain.kinetics import ChainKinetics
from coarseframe_no_chain.reference import FOLDS, ChainSteady

BIN = Path(sys.executable).parent / "coarseframe"


def curve_z(problem: ChainSteady, x: np.ndarray, p: float,
            covariance: np.ndarray) -> tuple[float, float, int]:
    """The point's distance from the mean-field curve F = 0: the chi-square of the nearest
    curve point in the metric of the point's covariance S (Gauss-Newton on the constraint:
    z* = z - S G^T (G S G^T)^-1 r, with r the linearized residual at z*, G = dF/d(theta, kr)
    there; its first step is the plain residual test, the later ones matter near a fold, where
    F is curved on the scale of the noise), as the two-sided normal z of the same tail
    probability; also the chi-square and its degrees of freedom (the rank of G S G^T)."""
    z = np.append(x, p)
    nearest = z.copy()
    for _ in range(20):
        gradient = np.column_stack([problem.jacobian(nearest[:-1], nearest[-1]),
                                    problem.d_kr(nearest[:-1])])
        residual = problem.residual(nearest[:-1], nearest[-1]) + gradient @ (z - nearest)
        spread = gradient @ covariance @ gradient.T
        weights = np.linalg.pinv(spread, rcond=1e-10)
        moved = z - covariance @ gradient.T @ weights @ residual
        done = np.abs(moved - nearest).max() < 1e-12
        nearest = moved
        if done:
            break
    dof = int(np.linalg.matrix_rank(spread, tol=1e-10 * np.abs(spread).max()))
    chi2 = float(residual @ weights @ residual)
    return float(stats.norm.isf(stats.chi2.sf(chi2, dof) / 2)), chi2, dof


def analyse(path: Path, seconds: float | None) -> list[str]:
    branch = branch_from_log(path)
    points, steps = branch.points, branch.coarse_steps
    rows = [f"{path.stem}: {len(points)} points, {steps} coarse steps after the start "
            f"({steps / len(points):.1f} per point), stop {branch.stop_reason}"
            + ("" if seconds is None else f", {seconds:.0f} s wall")]
    folds = [sp for sp in branch.special_points if sp.kind == "fold"]
    for sp in folds:
        exact = min(FOLDS, key=lambda kr: abs(kr - sp.p))
        rows.append(f"  fold: kr = {sp.p:.5f} +- {sp.p_stderr:.5f}; mean field {exact:.5f} "
                    f"({(sp.p - exact) / sp.p_stderr:+.2f} sigma)")
    missed = [kr for kr in FOLDS if not any(abs(sp.p - kr) < 4 * sp.p_stderr for sp in folds)]
    if missed:
        rows.append(f"  mean-field folds with no fold within 4 sigma: {missed}")
    problem = ChainSteady(ChainKinetics())
    found = [curve_z(problem, np.asarray(pt.x), pt.p, np.asarray(pt.z_covariance))
             for pt in points]
    z = np.array([f[0] for f in found])
    chi2 = np.array([f[1] for f in found])
    rows.append(f"  distance from the mean-field curve: max z {z.max():.2f}, median "
                f"{np.median(z):.2f}, {int((z > 4).sum())} beyond 4 sigma; chi-square mean "
                f"{chi2.mean():.1f} on {found[0][2]} degrees of freedom")
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, help="directory for the logs (default: temporary)")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--logs", type=Path, help="analyse the logs of an earlier run here")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        out = args.logs or args.out or Path(scratch)
        out.mkdir(parents=True, exist_ok=True)
        for continuator in ("feedback", "newton"):
            path = out / f"no-chain-ssa-{continuator}.mcap"
            seconds = None
            if args.logs is None:
                command = [str(BIN), "trace", "no-chain-ssa", "--continuator", continuator,
                           "--seed", str(args.seed), "--out", str(path), "--force"]
                print("$", " ".join(command[1:]).replace(str(out) + "/", ""), flush=True)
                start = time.perf_counter()
                subprocess.run(command, check=True, capture_output=True, text=True)
                seconds = time.perf_counter() - start
            print("\n".join(analyse(path, seconds)), flush=True)


if __name__ == "__main__":
    main()
