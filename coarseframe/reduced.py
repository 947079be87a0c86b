"""The correctors' view of a slow-subspace linearization: Newton-Picard and reduced design.

A :class:`~coarseframe.results.SlowLinearization` models A by A V V^T = Y V^T (V the slow
basis, Y = A V): exact on the slow subspace, zero on its fast complement. In the arc's scaled
coordinates (x_s = x / s_x) that is A_s = Y_s W_s^T with Y_s = Y / s_x and W_s = V s_x, so
W_s^T x_s = V^T x are the slow coordinates whatever the scaling.

* Newton with the augmented Jacobian J = [[Y_s W_s^T - I, B_s], [a, beta]] is the recursive
  projection method of Shroff and Keller: Newton on the slow coordinates and p, a (k + 1)
  system, and on the fast complement the Picard update x <- Phi_T(x, p) (with the linear
  correction for the change of p and of the slow coordinates); J is never formed. What the
  model lacks, A's coupling of the complement into the slow coordinates (large for a
  non-normal A, it turns a complement error e into a slow one (H - I)^-1 G e), is learnt by
  Broyden updates along the steps (:meth:`ReducedJacobian.updated`) for exact models; where
  it is large (the tubular reactor's middle branch: |V^T A (I - V V^T)| ~ 300 against slow
  multipliers ~ 20) the plain step overshoots out of the linear regime, and
  :func:`krylov_step` refines it by GMRES on Jacobian-vector products at the iterate,
  preconditioned by the slow model.
* The feedback corrector designs on the reduced augmented model, state (R V^T dx, a dx, q)
  (:meth:`SlowModel.control_model`; R measures the slow coordinates in the arc's scaled
  units), so u = -K_c R V^T (x - x1) - K_a a (x - x1) - k2 q leaves
  the fast complement to the simulator's own damping (and, as for a dense model, the modes
  below the corrector's ``fast`` in place).
"""

from __future__ import annotations

from collections.abc import Callable

import attrs
import numpy as np
from numpy.typing import NDArray

from coarseframe.arc import Arc
from coarseframe.coarse import CoarseTimestepper
from coarseframe.jacobian import SQRT_EPS, magnitudes
from coarseframe.results import CoarseStep, SlowLinearization

Vector = NDArray[np.float64]
Matrix = NDArray[np.float64]


KRYLOV_TOLERANCE = 0.01
"""The default of :func:`krylov_step`'s tolerance: GMRES stops once the linearized residual
is this fraction of the residual (the Newton step then contracts it about 100-fold)."""


@attrs.frozen
class ReducedJacobian:
    """J = [[Y W^T - I, B], [a, beta]] (scaled units) as its factors; what the settling rule
    and Newton-Picard need of it, in O(m k) per vector."""

    Y: Matrix
    W: Matrix
    B: Vector
    a: Vector
    beta: float
    Y_stderr: Matrix
    B_stderr: Vector

    @property
    def system(self) -> Matrix:
        """The (k + 1) system of the slow coordinates and p (see :meth:`solve`)."""
        k = self.Y.shape[1]
        return np.block([[self.W.T @ self.Y - np.eye(k), (self.W.T @ self.B)[:, None]],
                         [(self.a @ self.Y)[None, :], np.array([[self.a @ self.B + self.beta]])]])

    def condition(self) -> float:
        return float(np.linalg.cond(self.system))

    def solve(self, F: NDArray[np.float64]) -> NDArray[np.float64]:
        """J^-1 F for F of shape (m + 1,) or (m + 1, n): with c = W^T x, x = Y c + B p - F_x,
        and (c, p) from the (k + 1) system with right-hand side [W^T F_x, F_g + a F_x]."""
        F = np.asarray(F, dtype=np.float64)
        columns = F.reshape(F.shape[0], -1)
        f_x, f_g = columns[:-1], columns[-1]
        rhs = np.vstack([self.W.T @ f_x, (f_g + self.a @ f_x)[None, :]])
        reduced = np.linalg.solve(self.system, rhs)
        x = self.Y @ reduced[:-1] + np.outer(self.B, reduced[-1]) - f_x
        return np.vstack([x, reduced[-1:]]).reshape(F.shape)

    apply_inverse = solve

    def updated(self, dz: Vector, dF: Vector) -> ReducedJacobian:
        """Broyden's update along a step dz that changed F by dF: J + (dF - J dz) dz^T / |dz|^2.
        The arclength row is exact, so only the [A, B] block changes, by the rank-one
        u dz^T, u = dF_x - (J dz)_x: what the model did not know of A off its subspace (its
        coupling into the slow coordinates), learnt along the directions the iteration takes;
        it is one more column of Y and W."""
        u = dF[:-1] - self.noise_space(dz)
        w = dz / float(dz @ dz)
        return attrs.evolve(self, Y=np.column_stack([self.Y, u]),
                            W=np.column_stack([self.W, w[:-1]]), B=self.B + u * w[-1],
                            Y_stderr=np.column_stack([self.Y_stderr, np.zeros_like(u)]))

    def noise_space(self, z: Vector) -> Vector:
        """(J z)[:m]."""
        x, p = z[:-1], z[-1]
        return self.Y @ (self.W.T @ x) + self.B * p - x

    def propagate(self, variance: Vector) -> Matrix:
        """J^-1 diag(variance) J^-T (variance of the m state entries; the last is zero)."""
        m = len(variance) - 1
        columns = np.zeros((m + 1, m))
        columns[np.arange(m), np.arange(m)] = np.sqrt(variance[:m])
        factor = self.solve(columns)
        return factor @ factor.T

    def model_variance(self, moves: NDArray[np.float64]) -> NDArray[np.float64]:
        """Variance the model's error adds to J applied to ``moves`` ((n, m + 1) or (m + 1,)),
        per state entry, from the standard errors of Y and B (independent entries)."""
        moves = np.asarray(moves, dtype=np.float64)
        coordinates = moves[..., :-1] @ self.W
        return (coordinates ** 2) @ (self.Y_stderr ** 2).T \
            + np.multiply.outer(moves[..., -1] ** 2, self.B_stderr ** 2)


@attrs.frozen
class SlowModel:
    """A slow-subspace linearization at the predictor, physical units, and its base step:
    the same role as :class:`~coarseframe.correct.LinearModel` for a dense one."""

    linearization: SlowLinearization
    base: CoarseStep
    carried: bool = False
    """The linearization was made elsewhere (at the last branch point: the continuation's
    ``slow_chord`` option), so a corrector that converges slowly on it gives up early
    (:meth:`~coarseframe.correct.CorrectorRun.stalled`) for a fresh estimate."""

    update = False
    """No dense Broyden update (it acts on the whole m x m J): a slow model's Newton-Picard
    iterations update its operator instead (:meth:`ReducedJacobian.updated`)."""

    def carried_to(self, base: CoarseStep) -> SlowModel:
        """This model, made at the last point, used from ``base``'s point on (the next
        arc's predictor): its basis and projected model, with no new products."""
        return attrs.evolve(self, base=base, carried=True)

    @property
    def coarse_steps(self) -> int:
        return self.linearization.coarse_steps + 1

    def _scaled(self, arc: Arc) -> tuple[Matrix, Matrix, Vector, Matrix, Vector]:
        """Y_s, W_s, B_s and the standard errors of Y_s and B_s."""
        lin = self.linearization
        s_x, s_p = arc.scaling.scales[:-1], arc.scaling.scales[-1]
        return (lin.image / s_x[:, None], lin.basis * s_x[:, None], lin.B * s_p / s_x,
                lin.image_stderr / s_x[:, None], lin.B_stderr * s_p / s_x)

    def operator(self, arc: Arc) -> ReducedJacobian:
        Y, W, B, Y_se, B_se = self._scaled(arc)
        return ReducedJacobian(Y, W, B, arc.a, arc.beta, Y_se, B_se)

    def _commensurate(self, arc: Arc, commensurate: bool) -> Matrix:
        """R with |R V^T dx| = |dx_s| for a move dx in the slow span, dx_s = dx / s_x (the
        upper triangle of QR of V / s_x), or the identity (``commensurate`` false)."""
        k = self.linearization.basis.shape[1]
        if not commensurate:
            return np.eye(k)
        return np.linalg.qr(self.linearization.basis / arc.scaling.scales[:-1, None],
                            mode="r")

    def control_model(self, arc: Arc, commensurate: bool = True
                      ) -> tuple[Matrix, Vector, Vector]:
        """(A_r, B_r, a_r): the reduced pair and secant row the designer augments.

        The state is (c, gamma) = (R W_s^T dx, a dx): all the model's future depends on of dx
        (dx(k+1) = Y_s V^T dx + B_s u) and what the arclength condition sees of it, so that
        c(k+1) = R H R^-1 c + R W_s^T B_s u, gamma(k+1) = a Y_s R^-1 c + a B_s u exactly, and q
        sums gamma + beta u; the fast complement is not a state (the simulator damps it).
        With ``commensurate``, R (:meth:`_commensurate`) measures c in the scaled units of
        gamma and of a dense model's state: without it (R = I, V^T dx in physical units) a
        variable with a small scale makes a Y_s orders of magnitude larger than H, and the
        PBH test, normalized by the augmented matrix's norm, then finds every mode
        uncontrollable (the 24-compartment NO chain at its first arc: margins 1e-7 against
        1e-3 in commensurate units); LQR's unit weights likewise weigh unlike units."""
        Y, W, B, _, _ = self._scaled(arc)
        R = self._commensurate(arc, commensurate)
        k = Y.shape[1]
        A = np.zeros((k + 1, k + 1))
        A[:k, :k] = np.linalg.solve(R.T, (R @ W.T @ Y).T).T
        A[k, :k] = np.linalg.solve(R.T, arc.a @ Y)
        return A, np.append(R @ (W.T @ B), arc.a @ B), np.eye(k + 1)[k]

    def state_gains(self, gains: Vector, arc: Arc, commensurate: bool = True) -> Vector:
        """The reduced gains as gains on the scaled state: W_s R^T K_c + a K_gamma."""
        _, W, _, _, _ = self._scaled(arc)
        R = self._commensurate(arc, commensurate)
        return W @ (R.T @ gains[:-1]) + arc.a * gains[-1]

    def point_fields(self) -> dict[str, NDArray[np.float64]]:
        """What a branch point carries of the model: the Ritz values with their errors, B,
        and the tangent, the null vector of [A V V^T - I, B] (no m x m matrix)."""
        lin = self.linearization
        _, _, rows = np.linalg.svd(np.hstack([lin.reduced - np.eye(lin.reduced.shape[0]),
                                              (lin.basis.T @ lin.B)[:, None]]))
        c, dp = rows[-1][:-1], rows[-1][-1]
        direction = np.append(lin.image @ c + lin.B * dp, dp)
        return {"eigenvalues": lin.eigenvalues, "eigenvalues_stderr": lin.eigenvalues_stderr,
                "B": lin.B, "B_stderr": lin.B_stderr,
                "tangent": direction / np.linalg.norm(direction)}


def jacobian_action(phi: CoarseTimestepper, arc: Arc, step: CoarseStep
                    ) -> Callable[[Vector], Vector]:
    """v -> J v, the exact augmented Jacobian at ``step``'s point applied to a scaled vector,
    each by one coarse step: a forward difference of Phi_T along (v_x, v_p) together (so
    A v_x + B v_p at once, on ``step``'s seed), the largest move sqrt(eps) max(1, |.|) of
    its coordinate, at most that of its bounds' width (inward at a bound), then the
    arclength row exactly. Deterministic models only."""
    scales = arc.scaling.scales
    z = np.append(step.x, step.p)
    bounds = np.array([*phi.model.coarse_bounds, phi.model.parameter_bounds], dtype=np.float64)
    unit = SQRT_EPS * magnitudes(z, bounds)
    lo, hi = bounds.T

    def apply(v: Vector) -> Vector:
        move = v * scales
        size = float(np.max(np.abs(move) / unit))
        if size == 0:
            return np.zeros_like(v)
        h = 1.0 / size
        if np.any(z + h * move > hi) or np.any(z + h * move < lo):
            h = -h  # step inward (a state at its bound)
        image = phi(step.x + h * move[:-1], step.p + h * move[-1], seed=step.seed,
                    realizations=step.realizations).mean
        return np.append((image - step.mean) / h / scales[:-1] - v[:-1],
                         arc.a @ v[:-1] + arc.beta * v[-1])

    return apply


def krylov_step(J: ReducedJacobian, F: Vector, apply: Callable[[Vector], Vector],
                products: int, tolerance: float) -> Vector:
    """The Newton step d with J(z) d ~ F by GMRES right-preconditioned with the slow model J:
    Krylov vectors w_j, the candidate J^-1 w_j, one product apply(J^-1 w_j) each (at most
    ``products``), until the true residual |F - J(z) d| is within ``tolerance`` |F|.

    The slow model misses A on the complement of its basis, which a strongly non-normal A
    couples into the slow coordinates far beyond its slow multipliers (the tubular reactor's
    middle branch: |V^T A (I - V V^T)| ~ |A| ~ 300 against multipliers ~ 20): the plain
    Newton-Picard step J^-1 F then overshoots out of the region where the model holds. A
    Krylov vector or two recover what the preconditioned operator J(z) J^-1 has beyond the
    identity, a low-rank part."""
    norm = float(np.linalg.norm(F))
    if norm == 0 or products == 0:
        return J.solve(F)
    basis = [F / norm]
    candidates: list[Vector] = []
    hessenberg = np.zeros((products + 1, products))
    for j in range(products):
        candidates.append(J.solve(basis[j]))
        w = apply(candidates[j])
        for i in range(j + 1):
            hessenberg[i, j] = float(w @ basis[i])
            w = w - hessenberg[i, j] * basis[i]
        hessenberg[j + 1, j] = float(np.linalg.norm(w))
        target = np.zeros(j + 2)
        target[0] = norm
        y = np.linalg.lstsq(hessenberg[:j + 2, :j + 1], target, rcond=None)[0]
        d = np.column_stack(candidates) @ y
        residual = float(np.linalg.norm(hessenberg[:j + 2, :j + 1] @ y - target))
        if residual <= tolerance * norm or hessenberg[j + 1, j] <= 1e-14 * norm:
            break
        basis.append(w / hessenberg[j + 1, j])
    return d
