"""Condensation of the lifted-space MPC (eq. 13) into a QP over the stacked inputs only.

The lifted dynamics ``z[i+1] = A z[i] + B v[i]`` are substituted into the cost, so the
decision vector is ``V = [v_0; ...; v_{R-1}]`` with R*m entries whatever the lifted dimension
N is (a dense Koopman A makes the sparse, state-as-variable form about 25x slower). Every
matrix that depends only on the model, the weights and the horizon is built here once;
per step only the linear term q and the bounds l, u change, and they are affine in the
current lifted state, the previous input and the target.

Cost, with stage weights w_i = 1 for i < R and ``terminal`` at i = R (z_0 is fixed):

    sum_{i=1..R} w_i [(z_i - z_des)' Q (z_i - z_des) + (C z_i + c - x_des)' W (C z_i + c - x_des)]
    + sum_{i=0..R-1} [v_i' Rw v_i + (v_i - v_{i-1})' S (v_i - v_{i-1})
                      + (v_i - v_ref)' Rref (v_i - v_ref)],   v_{-1} = v_prev.

OSQP minimises ``1/2 V' P V + q' V`` subject to ``l <= A_c V <= u``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp


@dataclass(frozen=True)
class CostWeights:
    """The cost matrices of eq. 13 plus the two documented extras (decoded state, increments).

    Q (N, N) lifted; W (n, n) on the readout ``C z + c`` (C (n, N), c (n,)); Rw and S (m, m)
    on inputs and input increments; Rref (m, m) on the inputs' distance to a reference (the
    pressure that holds the target; zero by default); ``terminal`` scales the last stage's
    state terms.
    """

    Q: np.ndarray
    W: np.ndarray
    C: np.ndarray
    c: np.ndarray
    Rw: np.ndarray
    S: np.ndarray
    terminal: float = 1.0
    Rref: np.ndarray | None = None


def prediction_matrices(
    A: np.ndarray, B: np.ndarray, horizon: int
) -> tuple[np.ndarray, np.ndarray]:
    """Stacked predictions ``Z = Phi z0 + Gamma V`` with Z = [z_1; ...; z_R].

    Phi is (R N, N) and Gamma (R N, R m), block lower triangular with A^(i-j) B blocks.
    """
    N, m = B.shape
    Phi = np.zeros((horizon * N, N))
    Gamma = np.zeros((horizon * N, horizon * m))
    power = np.eye(N)
    blocks = []  # A^k B for k = 0..R-1
    for i in range(horizon):
        blocks.append(power @ B)
        power = A @ power
        Phi[i * N:(i + 1) * N] = power
    for i in range(horizon):
        for j in range(i + 1):
            Gamma[i * N:(i + 1) * N, j * m:(j + 1) * m] = blocks[i - j]
    return Phi, Gamma


def difference_matrix(horizon: int, m: int) -> np.ndarray:
    """D with ``D V = [v_0; v_1 - v_0; ...]``: the increments (v_{-1} enters the bounds)."""
    return np.eye(horizon * m) - np.eye(horizon * m, k=-m)


@dataclass(frozen=True)
class CondensedQP:
    """The fixed part of the QP and the affine maps that give q, l and u at each step."""

    horizon: int
    n_input: int
    P: sp.csc_matrix          # upper triangle, (R m, R m)
    A_c: sp.csc_matrix        # [I; D] with rate rows, [I] without
    F_z0: np.ndarray          # (R m, N):  q += F_z0 z0
    F_zdes: np.ndarray        # (R m, N):  q -= F_zdes z_des
    F_xdes: np.ndarray        # (R m, n):  q -= F_xdes (x_des - c)
    F_vprev: np.ndarray       # (R m, m):  q -= F_vprev v_prev
    F_vref: np.ndarray        # (R m, m):  q -= F_vref v_ref
    readout_offset: np.ndarray  # c (n,)
    has_rate_rows: bool

    @property
    def n_variables(self) -> int:
        return self.horizon * self.n_input

    def target_term(self, z_des: np.ndarray, x_des: np.ndarray) -> np.ndarray:
        """The part of q fixed by the target, computed once per plan."""
        return -(self.F_zdes @ z_des) - self.F_xdes @ (x_des - self.readout_offset)

    def reference_term(self, v_ref: np.ndarray) -> np.ndarray:
        """The part of q fixed by the input reference, computed once per plan."""
        return -(self.F_vref @ v_ref)

    def linear_term(
        self, q_target: np.ndarray, z0: np.ndarray, v_prev: np.ndarray
    ) -> np.ndarray:
        return q_target + self.F_z0 @ z0 - self.F_vprev @ v_prev

    def bounds(
        self,
        v_prev: np.ndarray,
        low: np.ndarray,
        high: np.ndarray,
        max_step: np.ndarray | None,
        direction: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Box rows ``low <= v_i <= high`` and, with rate rows, ``|v_i - v_{i-1}| <= max_step``.

        When v_prev lies outside the box (a pressure left over from an earlier command), the
        box of step i is widened to what the rate limit can reach by then, so the QP stays
        feasible and the plan walks into the box at the full rate instead of failing.
        ``direction`` (m,) of -1, 0, +1 makes input j's increments all >= 0 (+1) or all <= 0
        (-1): a monotone plan; 0 leaves them free.
        """
        R, m = self.horizon, self.n_input
        if not self.has_rate_rows:
            return np.tile(low, R), np.tile(high, R)
        lo, hi = np.empty((2 * R, m)), np.empty((2 * R, m))
        reach = np.arange(1.0, R + 1.0)[:, None] * max_step
        np.minimum(low, v_prev + reach, out=lo[:R])
        np.maximum(high, v_prev - reach, out=hi[:R])
        lo[R:] = -max_step
        hi[R:] = max_step
        if direction is not None:
            lo[R:, direction > 0] = 0.0
            hi[R:, direction < 0] = 0.0
        lo[R] += v_prev
        hi[R] += v_prev
        return lo.ravel(), hi.ravel()


def condense(
    A: np.ndarray, B: np.ndarray, weights: CostWeights, horizon: int, *, rate_rows: bool
) -> CondensedQP:
    """Build the QP of eq. 13 for one model, weight set and horizon."""
    N, m = B.shape
    Phi, Gamma = prediction_matrices(A, B, horizon)
    stage = np.ones(horizon)
    stage[-1] = weights.terminal
    Qz = weights.Q + weights.C.T @ weights.W @ weights.C   # per-stage weight on z_i
    Qbar = np.kron(np.diag(stage), Qz)
    D = difference_matrix(horizon, m)
    Rref = np.zeros_like(weights.Rw) if weights.Rref is None else weights.Rref
    Rbar = np.kron(np.eye(horizon), weights.Rw + Rref)
    Sbar = np.kron(np.eye(horizon), weights.S)
    GtQ = Gamma.T @ Qbar
    H = GtQ @ Gamma + Rbar + D.T @ Sbar @ D
    H = 0.5 * (H + H.T)
    M = sum(stage[i] * Gamma[i * N:(i + 1) * N].T for i in range(horizon))  # (R m, N)
    E = np.zeros((horizon * m, m))
    E[:m] = np.eye(m)
    rows = [sp.identity(horizon * m, format="csc")]
    if rate_rows:
        rows.append(sp.csc_matrix(D))
    return CondensedQP(
        horizon=horizon,
        n_input=m,
        P=sp.triu(sp.csc_matrix(2.0 * H), format="csc"),
        A_c=sp.vstack(rows, format="csc"),
        F_z0=2.0 * GtQ @ Phi,
        F_zdes=2.0 * M @ weights.Q,
        F_xdes=2.0 * M @ weights.C.T @ weights.W,
        F_vprev=2.0 * D.T @ Sbar @ E,
        F_vref=2.0 * np.kron(np.ones((horizon, 1)), Rref),
        readout_offset=np.asarray(weights.c, dtype=float),
        has_rate_rows=rate_rows,
    )
