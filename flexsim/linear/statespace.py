"""First-order state-space form x' = A x + B r, y = C x + D r of an assembled model.

The constraints G q = 0 are eliminated with an orthonormal null-space basis
Z (q = Z p), and the multipliers and accelerations are solved from the
dynamic equation together with G a = 0, so that x = (p, p', z). Used for
closed-loop poles and for exact (matrix-exponential) discretization.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as la

from flexsim.errors import IntegrationError
from flexsim.linear.modal import constraint_basis
from flexsim.model.form import Model


@dataclass(frozen=True)
class StateSpace:
    """x' = A x + B r, y = C x + D r, with maps back to the model's coordinates.

    Attributes
    ----------
    A, B, C, D
        Shapes (n, n), (n, n_r), (n_y, n), (n_y, n_r).
    outputs
        Names of the rows of C.
    inputs
        Names of the columns of B.
    Z
        Null-space basis, q = Z p, shape (n2, n2 - m).
    to_q, to_v, to_z
        Matrices mapping x to q, v and z.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    outputs: tuple[str, ...]
    inputs: tuple[str, ...]
    Z: np.ndarray
    to_q: np.ndarray
    to_v: np.ndarray
    to_z: np.ndarray

    def state_of(self, q: np.ndarray, v: np.ndarray, z: np.ndarray) -> np.ndarray:
        """x of model coordinates (q, v satisfying the constraints)."""
        return np.concatenate([self.Z.T @ q, self.Z.T @ v, z])


def to_state_space(model: Model, channels=None) -> StateSpace:
    """Eliminate constraints and multipliers of a linear model (see module docstring)."""
    if not model.is_linear:
        raise IntegrationError("state-space form needs a linear model (no nonlinear forces)")
    b = model.block
    n2, m, n1, nr = model.n2, model.m, model.n1, model.nr
    Z = constraint_basis(model)
    k = Z.shape[1]
    # [M, -F_mu; G, 0; H_a, H_mu] [a; mu] = [B r - C v - K q + F_z z; 0; H_r r - H_q q - H_z z]
    mp = model.m_pos
    S = np.block([[b("M"), -b("F_mu")], [b("G"), np.zeros((mp, m))], [b("H_a"), b("H_mu")]])
    try:
        lu = la.lu_factor(S)
    except la.LinAlgError:
        raise IntegrationError("mass matrix with constraints is singular") from None

    def solve(rhs_top: np.ndarray, rhs_alg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        cols = rhs_top.shape[1]
        x = la.lu_solve(lu, np.vstack([rhs_top, np.zeros((mp, cols)), rhs_alg]))
        return x[:n2], x[n2:]

    # a, mu as linear maps of (p, p', z, r)
    a_p, mu_p = solve(-b("K") @ Z, -b("H_q") @ Z)
    a_dp, mu_dp = solve(-b("C") @ Z, np.zeros((model.m_alg, Z.shape[1])))
    a_z, mu_z = solve(b("F_z"), -b("H_z"))
    a_r, mu_r = solve(b("B"), b("H_r"))
    n = 2 * k + n1
    A = np.zeros((n, n))
    B = np.zeros((n, nr))
    A[:k, k : 2 * k] = np.eye(k)
    A[k : 2 * k, :k] = Z.T @ a_p
    A[k : 2 * k, k : 2 * k] = Z.T @ a_dp
    A[k : 2 * k, 2 * k :] = Z.T @ a_z
    B[k : 2 * k] = Z.T @ a_r
    if n1:
        Azq, Azv, Aza, Azmu = b("A_zq"), b("A_zv"), b("A_za"), b("A_zmu")
        A[2 * k :, :k] = Azq @ Z + Aza @ a_p + Azmu @ mu_p
        A[2 * k :, k : 2 * k] = Azv @ Z + Aza @ a_dp + Azmu @ mu_dp
        A[2 * k :, 2 * k :] = b("A_z") + Aza @ a_z + Azmu @ mu_z
        B[2 * k :] = b("B_z") + Aza @ a_r + Azmu @ mu_r
    names, blk = model.channel_matrix(channels)
    C = np.hstack(
        [
            blk["q"] @ Z + blk["a"] @ a_p + blk["mu"] @ mu_p,
            blk["v"] @ Z + blk["a"] @ a_dp + blk["mu"] @ mu_dp,
            blk["z"] + blk["a"] @ a_z + blk["mu"] @ mu_z,
        ]
    )
    D = blk["r"] + blk["a"] @ a_r + blk["mu"] @ mu_r
    to_q = np.hstack([Z, np.zeros((n2, k + n1))])
    to_v = np.hstack([np.zeros((n2, k)), Z, np.zeros((n2, n1))])
    to_z = np.hstack([np.zeros((n1, 2 * k)), np.eye(n1)])
    return StateSpace(A, B, C, D, tuple(names), tuple(model.inputs), Z, to_q, to_v, to_z)


def poles(model: Model) -> np.ndarray:
    """Eigenvalues of the state matrix [rad/s], sorted by |imag| then |real|."""
    ev = la.eigvals(to_state_space(model).A)
    order = np.lexsort((np.abs(ev.real), np.round(np.abs(ev.imag), 9)))
    return ev[order]
