"""The first-order state-space form of an assembled model: the one builder, for poles, replays and fits.

The assembled model (``flexsim.model.form``) is brought to the form

    x' = A x + B r + B_f f,    y = C x + D r + D_f f,    x = (p, p', z):

* the position constraints G q = 0 are eliminated with a basis Z of the null
  space of G (q = Z p; when G selects single DOFs, as the pinned tip, Z is the
  selection of the other DOFs, which keeps the banded structure; otherwise an
  orthonormal basis, SVD);
* the accelerations and the multipliers are solved from the dynamic equation
  together with the algebraic constraints (the unknowns mu of H, e.g. the
  command of the Liu compensator loop): the square system

      [M Z,   -F_mu] [p''] = [B r + F_z z + S_f f - C Z p' - K Z p]
      [H_a Z,  H_mu] [mu ]   [H_r r - H_q Z p - H_z z             ]

  gives them at every instant, so that channels reading a or mu (contact
  force, root moment) are exact functions of (x, r, f);
* f are the nonlinear generalized forces (friction) of ``model.nonlinear_forces``,
  each on its few DOFs (``dofs``; S_f selects them), treated as an extra input
  that the replay solves for (``flexsim.simulate.nonlinear``). Without them
  nf = 0 and B_f, D_f are empty.

Used for closed-loop poles (:func:`poles`), for the modes of a model
(``flexsim.judge.modes``) and for the exact replay of a measurement
(``flexsim.simulate.replay``, discretized by ``flexsim.linear.discretize``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
import scipy.linalg as la

from flexsim.errors import FlexsimError, IntegrationError
from flexsim.model.form import Model


def constraint_basis(G: np.ndarray, select: bool = True) -> np.ndarray:
    """Basis Z of the null space of G, shape (n2, n2 - m), with Z^T Z = I.

    When every row of G has a single non-zero entry (a DOF fixed to zero, as
    the pinned tip) and ``select`` is True, Z is the selection of the other
    DOFs (banded matrices stay banded); otherwise an orthonormal basis (SVD,
    ``scipy.linalg.null_space``).
    """
    G = np.atleast_2d(np.asarray(G, dtype=float))
    n2 = G.shape[1]
    if G.shape[0] == 0:
        return np.eye(n2)
    nz = [np.flatnonzero(row) for row in G]
    if select and all(idx.size == 1 for idx in nz):
        fixed = sorted({int(idx[0]) for idx in nz})
        if len(fixed) != G.shape[0]:
            raise FlexsimError("constraint rows of the model are dependent (the same DOF is fixed twice)")
        free = [i for i in range(n2) if i not in fixed]
        return np.eye(n2)[:, free]
    return la.null_space(G)


@dataclass(frozen=True)
class StateSpace:
    """First-order form of a model, as in the module docstring.

    Attributes
    ----------
    A, B, C, D
        x' = A x + B r, y = C x + D r; shapes (nx, nx), (nx, nr), (ny, nx), (ny, nr).
    outputs, inputs
        Channel names of the rows of C and input names of the columns of B.
    Z
        Null-space basis of the constraints, q = Z p, shape (n2, np).
    n1
        Number of first-order states z (the last entries of x).
    B_f, D_f
        How the nonlinear forces enter, shapes (nx, nf), (ny, nf); nf = 0 when linear.
    E
        Rows of x giving the local coordinates (q_d, v_d) of the nonlinear forces, shape (2 nf, nx).
    forces
        The nonlinear forces, each with ``dofs`` (indices into q) and ``local(t, q_d, v_d)``.
    force_slices
        Slice of the force vector f of each force.
    mu_x, mu_r
        The multipliers as functions of the state and the inputs, mu = mu_x x + mu_r r (+ the forces' part),
        shapes (m, nx), (m, nr).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    outputs: tuple[str, ...]
    inputs: tuple[str, ...]
    Z: np.ndarray
    n1: int
    B_f: np.ndarray
    D_f: np.ndarray
    E: np.ndarray
    forces: tuple = ()
    force_slices: tuple = ()
    mu_x: np.ndarray | None = None
    mu_r: np.ndarray | None = None

    @property
    def nx(self) -> int:
        return self.A.shape[0]

    def state(self, q: np.ndarray, v: np.ndarray, z: np.ndarray) -> np.ndarray:
        """x = (p, p', z) of coordinates q, rates v (which satisfy the constraints) and states z."""
        Zp = la.pinv(self.Z) if not _is_selection(self.Z) else self.Z.T
        return np.concatenate([Zp @ q, Zp @ v, z])


def _is_selection(Z: np.ndarray) -> bool:
    return bool(np.all((Z == 0) | (Z == 1)) and np.all(Z.sum(axis=0) == 1))


class _FullForce:
    """Adapter: a nonlinear force without ``dofs`` acts on (and reads) every coordinate."""

    def __init__(self, force, n2: int) -> None:
        self.force = force
        self.dofs = tuple(range(n2))

    def local(self, t, q, v):
        return self.force(t, q, v)


def state_space(model: Model, outputs: Sequence[str] | None = None) -> StateSpace:
    """Eliminate constraints and multipliers; return the first-order form (module docstring).

    Parameters
    ----------
    model
        The assembled model.
    outputs
        Channel names to output (rows of C); every channel of the model when None.

    Raises
    ------
    FlexsimError
        A channel is unknown, or the mass matrix with constraints is singular.
    """
    outputs = list(model.channels) if outputs is None else list(outputs)
    unknown = [name for name in outputs if name not in model.channels]
    if unknown:
        raise FlexsimError(f"model has no channel {unknown[0]!r}; its channels are {sorted(model.channels)}")
    b = model.block
    M, Cm, K, Bm = b("M"), b("C"), b("K"), b("B")
    G, F_mu, F_z = b("G"), b("F_mu"), b("F_z")
    n2, m, n1, nr = model.n2, model.m, model.n1, model.nr
    ma = model.m_alg
    Z = constraint_basis(G)
    npp = Z.shape[1]
    T = np.hstack([M @ Z, -F_mu])
    if ma:
        T = np.vstack([T, np.hstack([b("H_a") @ Z, b("H_mu")])])
    try:
        lu = la.lu_factor(T)
    except (la.LinAlgError, ValueError) as exc:
        raise FlexsimError(f"the mass matrix with constraints cannot be factored: {exc}") from None
    if np.min(np.abs(np.diag(lu[0]))) <= 1e-14 * np.abs(lu[0]).max():
        raise FlexsimError("the mass matrix with constraints is singular: check the constraints and the mass matrix")

    forces = []
    for force in model.nonlinear_forces:
        forces.append(force if hasattr(force, "dofs") and hasattr(force, "local") else _FullForce(force, n2))
    dofs = [np.asarray(f.dofs, dtype=int) for f in forces]
    nf = int(sum(d.size for d in dofs))
    S_f = np.zeros((n2, nf))
    slices, start = [], 0
    for d in dofs:
        S_f[d, start + np.arange(d.size)] = 1.0
        slices.append(slice(start, start + d.size))
        start += d.size

    # [p''; mu] = T^-1 (right-hand side): columns for x = (p, p', z), r and f
    nx = 2 * npp + n1
    rhs_x = np.hstack([-K @ Z, -Cm @ Z, F_z])           # (n2, nx)
    rhs_r, rhs_f = Bm, S_f
    if ma:
        H_q, H_z, H_r = b("H_q"), b("H_z"), b("H_r")
        rhs_x = np.vstack([rhs_x, np.hstack([-H_q @ Z, np.zeros((ma, npp)), -H_z])])
        rhs_r = np.vstack([rhs_r, H_r])
        rhs_f = np.vstack([rhs_f, np.zeros((ma, nf))])
    sol_x = la.lu_solve(lu, rhs_x)                      # (np + m, nx)
    sol_r = la.lu_solve(lu, rhs_r) if nr else np.zeros((npp + m, 0))
    sol_f = la.lu_solve(lu, rhs_f) if nf else np.zeros((npp + m, 0))
    acc_x, mu_x = sol_x[:npp], sol_x[npp:]
    acc_r, mu_r = sol_r[:npp], sol_r[npp:]
    acc_f, mu_f = sol_f[:npp], sol_f[npp:]

    Qx = np.zeros((n2, nx))
    Qx[:, :npp] = Z
    Vx = np.zeros((n2, nx))
    Vx[:, npp : 2 * npp] = Z
    z_sel = np.zeros((n1, nx))
    z_sel[:, 2 * npp :] = np.eye(n1)
    Ax_ = Z @ acc_x  # a as a function of x, (n2, nx)
    A_zq, A_zv, A_za, A_zmu, A_z, B_z = b("A_zq"), b("A_zv"), b("A_za"), b("A_zmu"), b("A_z"), b("B_z")

    A = np.zeros((nx, nx))
    A[:npp, npp : 2 * npp] = np.eye(npp)
    A[npp : 2 * npp] = acc_x
    A[2 * npp :] = A_zq @ Qx + A_zv @ Vx + A_za @ Ax_ + A_zmu @ mu_x + A_z @ z_sel
    B = np.zeros((nx, nr))
    B[npp : 2 * npp] = acc_r
    B[2 * npp :] = A_za @ (Z @ acc_r) + A_zmu @ mu_r + B_z
    B_f = np.zeros((nx, nf))
    B_f[npp : 2 * npp] = acc_f
    B_f[2 * npp :] = A_za @ (Z @ acc_f) + A_zmu @ mu_f

    names, blk = model.channel_matrix(outputs)
    C = blk["q"] @ Qx + blk["v"] @ Vx + blk["a"] @ Ax_ + blk["mu"] @ mu_x + blk["z"] @ z_sel
    D = blk["a"] @ (Z @ acc_r) + blk["mu"] @ mu_r + blk["r"]
    D_f = blk["a"] @ (Z @ acc_f) + blk["mu"] @ mu_f
    E = np.zeros((2 * nf, nx))
    if nf:
        sel = np.concatenate(dofs)
        E[:nf] = Qx[sel]
        E[nf:] = Vx[sel]
    return StateSpace(A=A, B=B, C=C, D=D, outputs=tuple(names), inputs=tuple(model.inputs), Z=Z, n1=n1,
                      B_f=B_f, D_f=D_f, E=E, forces=tuple(forces), force_slices=tuple(slices),
                      mu_x=mu_x, mu_r=mu_r)


def poles(model: Model) -> np.ndarray:
    """Eigenvalues of the state matrix [rad/s] of a linear model, sorted by |imag| then |real|.

    Raises
    ------
    IntegrationError
        The model has nonlinear forces, or its mass matrix with constraints is singular.
    """
    if not model.is_linear:
        raise IntegrationError("state-space form needs a linear model (no nonlinear forces)")
    first = next(iter(model.channels), None)
    try:
        ss = state_space(model, [first] if first is not None else [])
    except FlexsimError as exc:
        raise IntegrationError(str(exc)) from None
    ev = la.eigvals(ss.A)
    order = np.lexsort((np.abs(ev.real), np.round(np.abs(ev.imag), 9)))
    return ev[order]
