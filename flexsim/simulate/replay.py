"""Replay a measurement's inputs through a model, exactly for a linear model.

The assembled model (``flexsim.model.form``) is brought to first-order form
x' = A x + B r + B_f f, y = C x + D r + D_f f, with x = (p, p', z):

* the constraints G q = 0 are eliminated with a basis Z of the null space of
  G (q = Z p; when G selects single DOFs, Z drops them, keeping the banded
  structure), and the multipliers with them: the square system
  [M Z, -F_mu] [p''; mu] = B r + F_z z + f - C Z p' - K Z p gives the
  accelerations and the reactions at every instant, so channels that read
  a or mu (contact force, root moment) are exact functions of (x, r, f);
* f are the nonlinear generalized forces (friction), treated as an extra
  input that is solved for at every sample (below).

The linear part is discretized exactly for the measurement's input hold
(Franklin, Powell & Workman, *Digital Control of Dynamic Systems*, 3rd ed.,
1998, ch. 6, the triangle-hold equivalent; Van Loan, "Computing integrals
involving the matrix exponential", IEEE TAC 23, 1978): with the sample step h,

    expm(h [[A, B, 0], [0, 0, I], [0, 0, 0]]) = [[Phi, Ga, Gb], [0, I, I], [0, 0, I]]
    x_{k+1} = Phi x_k + (Ga - Gb) r_k + Gb r_{k+1}          (first-order hold)
    expm(h [[A, B], [0, 0]]) = [[Phi, G], [0, I]],  x_{k+1} = Phi x_k + G r_k   (zero-order hold)

so a linear model is replayed with no time-step error at all: the only
discretization left is the mesh, which :func:`converged_replay` checks by
refinement (difference to the 2N-element model in units of the sensor noise).
The recurrence is evaluated in blocks of samples (state recursion between
blocks, Markov parameters inside), which makes a 6000-sample replay of an
80-element model take milliseconds.

A nonlinear force (friction) is an input that depends on the state. It is
held linearly between solution points (trapezoidal, second order) and solved
for at every point with a safeguarded Newton iteration on the few DOFs it
acts on (the force's ``dofs``; a bracketed scalar iteration for a force of
the rate alone). A sample interval is taken in one step where the force
hardly changes; elsewhere it is bisected by step doubling (one step against
two half steps, on the force and on the rates it reads) down to
``substeps`` sub-steps, so that the sharp transitions of dry friction are
resolved at little cost. Its convergence is checked by replaying again with
twice the sub-steps and a quarter of the tolerance (:func:`converged_replay`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np
import scipy.linalg as la

from flexsim.errors import FlexsimError, IntegrationError
from flexsim.model.form import Model
from flexsim.simulate.initial import initial_state as resolve_initial_state

#: block length of the linear recurrence (samples); any value gives the same result
BLOCK = 64
#: most sub-steps of a sample interval for a nonlinear model (a power of 2; checked against twice as many)
DEFAULT_SUBSTEPS = 128
#: relative change of a nonlinear force over a step below which the step is accepted as it is
DEFAULT_CHANGE = 1e-3
#: step-doubling tolerance on the end force and on the rates, relative to their scales (checked against a quarter)
DEFAULT_TOL = 1e-2


# --------------------------------------------------------------------------- first-order form


def constraint_basis(G: np.ndarray) -> np.ndarray:
    """Basis Z of the null space of G, shape (n2, n2 - m).

    When every row of G has a single non-zero entry (a DOF fixed to zero, as
    the pinned tip), Z is the selection of the other DOFs; otherwise an
    orthonormal basis (SVD).
    """
    G = np.atleast_2d(np.asarray(G, dtype=float))
    n2 = G.shape[1]
    if G.shape[0] == 0:
        return np.eye(n2)
    nz = [np.flatnonzero(row) for row in G]
    if all(idx.size == 1 for idx in nz):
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


def state_space(model: Model, outputs: Sequence[str]) -> StateSpace:
    """Eliminate constraints and multipliers; return the first-order form (module docstring).

    Parameters
    ----------
    model
        The assembled model.
    outputs
        Channel names to output (rows of C).

    Raises
    ------
    FlexsimError
        A channel is unknown, or the mass matrix with constraints is singular.
    """
    unknown = [name for name in outputs if name not in model.channels]
    if unknown:
        raise FlexsimError(f"model has no channel {unknown[0]!r}; its channels are {sorted(model.channels)}")
    b = model.block
    M, Cm, K, Bm = b("M"), b("C"), b("K"), b("B")
    G, F_mu, F_z = b("G"), b("F_mu"), b("F_z")
    n2, m, n1, nr = model.n2, model.m, model.n1, model.nr
    Z = constraint_basis(G)
    npp = Z.shape[1]
    T = np.hstack([M @ Z, -F_mu])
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

    # [p''; mu] = T^-1 (B r + F_z z + S_f f - C Z p' - K Z p): columns for x = (p, p', z), r and f
    nx = 2 * npp + n1
    rhs_x = np.hstack([-K @ Z, -Cm @ Z, F_z])           # (n2, nx)
    sol_x = la.lu_solve(lu, rhs_x)                      # (np + m, nx)
    sol_r = la.lu_solve(lu, Bm) if nr else np.zeros((npp + m, 0))
    sol_f = la.lu_solve(lu, S_f) if nf else np.zeros((npp + m, 0))
    acc_x, mu_x = sol_x[:npp], sol_x[npp:]
    acc_r, mu_r = sol_r[:npp], sol_r[npp:]
    acc_f, mu_f = sol_f[:npp], sol_f[npp:]

    def q_rows(x_cols: int) -> np.ndarray:
        out = np.zeros((n2, x_cols))
        out[:, :npp] = Z
        return out

    def v_rows(x_cols: int) -> np.ndarray:
        out = np.zeros((n2, x_cols))
        out[:, npp : 2 * npp] = Z
        return out

    z_sel = np.zeros((n1, nx))
    z_sel[:, 2 * npp :] = np.eye(n1)
    Qx, Vx = q_rows(nx), v_rows(nx)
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
                      B_f=B_f, D_f=D_f, E=E, forces=tuple(forces), force_slices=tuple(slices))


# --------------------------------------------------------------------------- discretization


def discretize(A: np.ndarray, B: np.ndarray, h: float, hold: str = "linear") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact discretization of x' = A x + B u over one step h.

    Returns (Phi, G0, G1) with x_{k+1} = Phi x_k + G0 u_k + G1 u_{k+1}: for
    ``hold="linear"`` the input is the straight line between u_k and u_{k+1}
    (first-order hold), for ``"zero_order"`` it is u_k (then G1 = 0).
    """
    nx, nu = B.shape
    if hold == "linear":
        aug = np.zeros((nx + 2 * nu, nx + 2 * nu))
        aug[:nx, :nx] = A * h
        aug[:nx, nx : nx + nu] = B * h
        aug[nx : nx + nu, nx + nu :] = np.eye(nu)
        E = la.expm(aug)
        Phi, Ga, Gb = E[:nx, :nx], E[:nx, nx : nx + nu], E[:nx, nx + nu :]
        return Phi, Ga - Gb, Gb
    if hold == "zero_order":
        aug = np.zeros((nx + nu, nx + nu))
        aug[:nx, :nx] = A * h
        aug[:nx, nx:] = B * h
        E = la.expm(aug)
        return E[:nx, :nx], E[:nx, nx:], np.zeros((nx, nu))
    raise FlexsimError(f"input hold must be 'linear' or 'zero_order'; got {hold!r}")


def _uniform_step(time: np.ndarray) -> float | None:
    dt = np.diff(time)
    h = float(np.median(dt))
    return h if np.all(np.abs(dt - h) <= 1e-9 * h) else None


def linear_response(C: np.ndarray, D: np.ndarray, Phi, G0, G1, U: np.ndarray, x0: np.ndarray) -> np.ndarray:
    """Outputs y_k = C x_k + D u_k, shape (n, ny), of x_{k+1} = Phi x_k + G0 u_k + G1 u_{k+1}.

    Evaluated in blocks of :data:`BLOCK` samples: the state is propagated
    from block to block (Phi^L), and inside a block the outputs are
    C Phi^j x_block plus a Toeplitz product of the Markov parameters with the
    block's inputs; the same numbers as the sample-by-sample loop, in a few
    matrix products.
    """
    n, nu = U.shape
    ny, nx = C.shape
    L = max(1, min(BLOCK, n))
    nb = -(-n // L)
    Upad = np.vstack([U, np.repeat(U[-1:], nb * L + 1 - n, axis=0)])  # inputs u_0 .. u_{nb L}
    # O_j = C Phi^j (j < L); R: block-end state from the inputs of the block
    O = np.empty((L, ny, nx))
    Oj = np.array(C, dtype=float)
    for j in range(L):
        O[j] = Oj
        Oj = Oj @ Phi
    # Markov parameters H0_m = C Phi^m G0, H1_m = C Phi^m G1, m = 0..L-2
    # y_{k0+j} = O_j x_{k0} + sum_{i<j} (H0_{j-1-i} u_{k0+i} + H1_{j-1-i} u_{k0+i+1}) + D u_{k0+j}
    O2 = O.reshape(L * ny, nx)
    H0 = (O2 @ G0).reshape(L, ny, nu)
    H1 = (O2 @ G1).reshape(L, ny, nu)
    # Toeplitz: T[j, i] (ny, nu) acting on u_{k0+i}, i = 0..L
    Tz = np.zeros((L, L + 1, ny, nu))
    diag = np.arange(L)
    Tz[diag, diag] += D
    jj, ii = np.tril_indices(L, -1)  # i < j
    Tz[jj, ii] += H0[jj - 1 - ii]
    Tz[jj, ii + 1] += H1[jj - 1 - ii]
    T2 = Tz.transpose(0, 2, 1, 3).reshape(L * ny, (L + 1) * nu)
    # state at block ends
    PhiL = np.linalg.matrix_power(Phi, L)
    W = np.zeros((nx, L + 1, nu))
    v0, v1 = G0.copy(), G1.copy()
    for i in range(L - 1, -1, -1):  # Phi^{L-1-i} G0 on u_i, Phi^{L-1-i} G1 on u_{i+1}
        W[:, i, :] += v0
        W[:, i + 1, :] += v1
        v0, v1 = Phi @ v0, Phi @ v1
    idx = np.arange(nb)[:, None] * L + np.arange(L + 1)[None, :]  # (nb, L + 1)
    Ublk = Upad[idx].reshape(nb, (L + 1) * nu)
    drive = Ublk @ W.reshape(nx, (L + 1) * nu).T
    X = np.empty((nb, nx))
    x = np.asarray(x0, dtype=float).copy()
    for k in range(nb):
        X[k] = x
        x = PhiL @ x + drive[k]
    Y = X @ O2.T + Ublk @ T2.T  # (nb, L ny)
    return Y.reshape(nb * L, ny)[:n]


def _force_eval(ss: StateSpace, t: float, s: np.ndarray):
    """Forces f(s) at the local coordinates s = (q_d, v_d) and the Jacobian df/ds, shape (nf, 2 nf)."""
    nf = s.size // 2
    f = np.empty(nf)
    J = np.zeros((nf, 2 * nf))
    for force, sl in zip(ss.forces, ss.force_slices):
        fi, dq, dv = force.local(t, s[:nf][sl], s[nf:][sl])
        f[sl] = fi
        if dq is not None:
            J[sl, sl] = np.atleast_2d(dq)
        if dv is not None:
            J[sl, nf + sl.start : nf + sl.stop] = np.atleast_2d(dv)
    return f, J


def _solve_force(ss: StateSpace, t: float, s_pred: np.ndarray, P: np.ndarray, tol: float = 1e-12,
                 max_iter: int = 60) -> np.ndarray:
    """Solve s = s_pred + P f(s) for the local coordinates s = (q_d, v_d); return f(s).

    Damped Newton (the step is halved until the residual falls, as the
    regularized friction is steep near zero rate).
    """
    s = s_pred.copy()
    f, J = _force_eval(ss, t, s)
    R = s - s_pred - P @ f
    for _ in range(max_iter):
        r0 = np.abs(R).max()
        if r0 <= tol * (1.0 + np.abs(s).max()):
            return f
        ds = np.linalg.solve(np.eye(s.size) - P @ J, R)
        lam = 1.0
        while True:
            trial = s - lam * ds
            ft, Jt = _force_eval(ss, t, trial)
            Rt = trial - s_pred - P @ ft
            if np.abs(Rt).max() < r0 or lam < 1e-8:
                break
            lam *= 0.5
        s, f, J, R = trial, ft, Jt, Rt
    raise IntegrationError(f"the nonlinear force could not be solved for at t = {t:.6g} s; use more substeps")


def _solve_rate_force(force, t: float, v_pred: float, p_v: float, tol: float = 1e-13) -> float:
    """Scalar case: solve v = v_pred + p_v f(v) for a force that reads the rate only; return f.

    With p_v > 0 and f non-increasing in v (dissipative), the residual is
    increasing, so the root is unique and bracketed by v_pred ± p_v max|f|:
    Newton steps, falling back to bisection when they leave the bracket.
    """
    scale = abs(force.scale)
    lo, hi = v_pred - abs(p_v) * scale, v_pred + abs(p_v) * scale
    v = v_pred
    for _ in range(200):
        f, dfv = force.rate_force(t, v)
        g = v - v_pred - p_v * f
        if abs(g) <= tol * (1.0 + abs(v)) + 1e-300:
            return f
        if g > 0:
            hi = v
        else:
            lo = v
        dg = 1.0 - p_v * dfv
        step = v - g / dg if dg > 0 else 0.5 * (lo + hi)
        v = step if lo < step < hi else 0.5 * (lo + hi)
        if hi - lo <= tol * (1.0 + abs(v)):
            return force.rate_force(t, v)[0]
    return force.rate_force(t, v)[0]


class _NonlinearStepper:
    """Sample intervals of a model with nonlinear forces (module docstring).

    The force is held linearly between solution points (trapezoidal). An
    interval is taken in one step when the force hardly changes over it
    (by at most ``change`` of its scale: sliding under dry friction);
    otherwise it is also taken in two half steps, and bisected further
    wherever the two disagree (step doubling) on the end force by more than
    ``tol`` of its scale, or on the rates the force reads by more than
    ``tol`` of the force's ``rate_scale`` (the width v_s of a regularized
    friction law), down to ``substeps`` sub-steps per sample. The
    sub-step maps are exact for the input hold; the coarser ones are built
    from the finest by composition (x -> Phi^2 x, inputs combined exactly),
    so one matrix exponential serves all levels.
    """

    def __init__(self, ss: StateSpace, h: float, hold: str, substeps: int, change: float, tol: float) -> None:
        self.ss, self.hold, self.change, self.tol = ss, hold, float(change), float(tol)
        depth = max(0, int(round(math.log2(max(1, int(substeps))))))
        self.depth = depth
        nf = ss.B_f.shape[1]
        tau = h / 2**depth
        Phi, G0, G1 = discretize(ss.A, ss.B, tau, hold)
        _, Gf0, Gf1 = discretize(ss.A, ss.B_f, tau, "linear")
        levels = [None] * (depth + 1)
        levels[depth] = (Phi, G0, G1, Gf0, Gf1)
        for d in range(depth - 1, -1, -1):
            # two steps of the finer level: x2 = Phi^2 x0 + Phi (G0 u0 + G1 u1) + G0 u1 + G1 u2, u1 = (u0 + u2)/2
            P, A0, A1, F0, F1 = levels[d + 1]
            if hold == "linear":
                B0 = P @ A0 + 0.5 * (P @ A1 + A0)
                B1 = 0.5 * (P @ A1 + A0) + A1
            else:
                B0, B1 = P @ A0 + A0, np.zeros_like(A0)
            H0 = P @ F0 + 0.5 * (P @ F1 + F0)
            H1 = 0.5 * (P @ F1 + F0) + F1
            levels[d] = (P @ P, B0, B1, H0, H1)
        self.levels = [lev + (ss.E @ lev[4],) for lev in levels]
        self.fast = nf == 1 and hasattr(ss.forces[0], "rate_force") and hasattr(ss.forces[0], "scale")
        if self.fast:
            # one matrix product per step: [Phi | G0 | G1 | Gf0] @ (x, u_a, u_b, f)
            self.fast_levels = [(np.hstack([P, A0, A1, F0]), F1[:, 0].copy(), ss.E[1].copy(), float((ss.E[1] @ F1)[0]))
                                for P, A0, A1, F0, F1, _ in self.levels]
            self.force = ss.forces[0]
        self.scale = max((abs(getattr(f, "scale", 0.0)) for f in ss.forces), default=0.0)
        rates = [getattr(force, "rate_scale", None) for force in ss.forces for _ in force.dofs]
        self.rate_scale = None if any(r is None for r in rates) or not rates else np.array(rates, dtype=float)
        self.substeps = 0

    def solve(self, t: float, s_pred: np.ndarray, P: np.ndarray) -> np.ndarray:
        if self.fast:
            return np.array([_solve_rate_force(self.ss.forces[0], t, s_pred[1], P[1, 0])])
        return _solve_force(self.ss, t, s_pred, P)

    def _step(self, d: int, x, f, t1: float, ua, ub):
        self.substeps += 1
        if self.fast:
            M, gf1, ev, pv = self.fast_levels[d]
            base = M @ np.concatenate((x, ua, ub, f))
            fn = _solve_rate_force(self.force, t1, float(ev @ base), pv)
            base += gf1 * fn
            return base, np.array([fn])
        Phi, G0, G1, Gf0, Gf1, P = self.levels[d]
        base = Phi @ x + G0 @ ua + G1 @ ub + Gf0 @ f
        fn = self.solve(t1, self.ss.E @ base, P)
        return base + Gf1 @ fn, fn

    def _rates_agree(self, xa, xb) -> bool:
        """Step doubling on the rates the forces read, relative to their ``rate_scale`` (e.g. v_s of tanh(v/v_s))."""
        if self.rate_scale is None:
            return True
        nf = self.ss.B_f.shape[1]
        dv = np.abs(self.ss.E[nf:] @ (xa - xb))
        return bool(np.all(dv <= self.tol * self.rate_scale))

    def _scale(self, *forces) -> float:
        return max(self.scale, max(float(np.abs(g).max()) for g in forces), 1e-300)

    def _advance(self, d: int, x, f, t0: float, span: float, ua, ub, one=None):
        if one is None:
            one = self._step(d, x, f, t0 + span, ua, ub)
        x1, f1 = one
        if d == self.depth or float(np.abs(f1 - f).max()) <= self.change * self._scale(f, f1):
            return one
        um = 0.5 * (ua + ub) if self.hold == "linear" else ua
        first = self._step(d + 1, x, f, t0 + 0.5 * span, ua, um)
        second = self._step(d + 1, first[0], first[1], t0 + span, um, ub)
        if (float(np.abs(second[1] - f1).max()) <= self.tol * self._scale(f, f1, second[1])
                and self._rates_agree(x1, second[0])):
            return second
        first = self._advance(d + 1, x, f, t0, 0.5 * span, ua, um, one=first)
        return self._advance(d + 1, first[0], first[1], t0 + 0.5 * span, 0.5 * span, um, ub)

    def interval(self, x, f, t0: float, h: float, u0, u1):
        return self._advance(0, x, f, t0, h, u0, u1)


def _nonlinear_response(ss, time, U, x0, hold, substeps, change, tol) -> tuple[np.ndarray, int]:
    """Outputs of a model with nonlinear forces, sample by sample; also the number of sub-steps taken."""
    n = time.size
    Y = np.empty((n, ss.C.shape[0]))
    h = float(time[1] - time[0])
    stepper = _NonlinearStepper(ss, h, hold, substeps, change, tol)
    x = np.asarray(x0, dtype=float).copy()
    f = _force_eval(ss, time[0], ss.E @ x)[0]  # the forces do not depend on the accelerations
    Y[0] = ss.C @ x + ss.D @ U[0] + ss.D_f @ f
    for k in range(n - 1):
        x, f = stepper.interval(x, f, time[k], h, U[k], U[k + 1])
        Y[k + 1] = ss.C @ x + ss.D @ U[k + 1] + ss.D_f @ f
    return Y, stepper.substeps


# --------------------------------------------------------------------------- replay


@dataclass
class Replay:
    """Simulated outputs on the measurement's time base.

    Attributes
    ----------
    time
        Sample times [s], shape (n,).
    outputs
        Channel name -> simulated values, shape (n,).
    method
        How it was computed (discretization, hold, substeps, elements).
    """

    time: np.ndarray
    outputs: dict[str, np.ndarray]
    method: dict = field(default_factory=dict)


def input_matrix(model: Model, measurement) -> np.ndarray:
    """Inputs r_k of the model from the measurement's channels of the same names, shape (n, n_r).

    A channel recorded with role ``output`` (the torque of a closed-loop run,
    where a controller computed it) drives the plant just the same.

    Raises
    ------
    FlexsimError
        A model input is not recorded in the measurement.
    """
    cols = []
    for name in model.inputs:
        channel = measurement.channels.get(name)
        if channel is None:
            have = [c for c, ch in measurement.channels.items() if ch.role == "input"]
            raise FlexsimError(
                f"{measurement.source or 'measurement'}: the model's input {name!r} is not an input channel of the "
                f"measurement (its inputs: {have or 'none'}); record the commanded {name} with role = input"
            )
        cols.append(np.asarray(channel.values, dtype=float))
    return np.column_stack(cols) if cols else np.zeros((measurement.time.size, 0))


def initial_state(model: Model, ss: StateSpace, kind: str, r0: np.ndarray) -> np.ndarray:
    """x_0 for ``initial_state`` ``"rest"`` (zero) or ``"equilibrium"`` (static under r_0)."""
    if kind == "rest":
        return np.zeros(ss.nx)
    x0 = resolve_initial_state(model, {"state": kind}, "initial_state", r=r0)
    return ss.state(x0.q, x0.v, x0.z)


def simulate_outputs(
    model: Model,
    time: np.ndarray,
    U: np.ndarray,
    outputs: Sequence[str],
    hold: str = "linear",
    initial: str = "rest",
    substeps: int | None = None,
    change: float | None = None,
    ss: StateSpace | None = None,
    tol: float | None = None,
) -> tuple[np.ndarray, dict]:
    """Outputs, shape (n, len(outputs)), of ``model`` driven by inputs U on ``time``.

    Parameters
    ----------
    model
        Assembled model.
    time
        Sample times [s], strictly increasing.
    U
        Inputs at the samples, shape (n, n_r), columns in ``model.inputs`` order.
    outputs
        Channel names.
    hold
        ``"linear"`` or ``"zero_order"`` between samples.
    initial
        ``"rest"`` or ``"equilibrium"``.
    substeps
        For nonlinear models: most sub-steps per sample interval (a power of 2; default
        :data:`DEFAULT_SUBSTEPS`); linear models need none.
    change
        Relative force change over a step below which it is accepted (default :data:`DEFAULT_CHANGE`).
    tol
        Step-doubling tolerance on the force, relative to its scale (default :data:`DEFAULT_TOL`).
    ss
        A precomputed :func:`state_space` (to reuse across calls).

    Returns
    -------
    (Y, method)
    """
    time = np.asarray(time, dtype=float)
    change = DEFAULT_CHANGE if change is None else float(change)
    tol = DEFAULT_TOL if tol is None else float(tol)
    ss = ss or state_space(model, outputs)
    x0 = initial_state(model, ss, initial, U[0])
    nonlinear = ss.B_f.shape[1] > 0
    method = {"discretization": "exact (matrix exponential)", "input_hold": hold,
              "elements": model.info.get("elements"), "states": ss.nx}
    if not nonlinear:
        h = _uniform_step(time)
        if h is not None:
            Phi, G0, G1 = discretize(ss.A, ss.B, h, hold)
            Y = linear_response(ss.C, ss.D, Phi, G0, G1, U, x0)
        else:
            Y = _variable_step_response(ss, time, U, x0, hold)
        return Y, method
    m = int(substeps or DEFAULT_SUBSTEPS)
    if m < 1:
        raise FlexsimError(f"substeps must be >= 1; got {m}")
    if _uniform_step(time) is None:
        raise FlexsimError("a nonlinear model is replayed on a uniform time base only; resample the measurement")
    Y, count = _nonlinear_response(ss, time, U, x0, hold, m, change, tol)
    method.update({"nonlinear": "force solved at every point (Newton), held linearly between points; adaptive "
                                "bisection of the sample interval by step doubling",
                   "max_substeps": m, "change": change, "tol": tol, "substeps_taken": count})
    return Y, method


def _variable_step_response(ss, time, U, x0, hold) -> np.ndarray:
    cache: dict[float, tuple] = {}
    x = np.asarray(x0, dtype=float).copy()
    Y = np.empty((time.size, ss.C.shape[0]))
    Y[0] = ss.C @ x + ss.D @ U[0]
    for k in range(time.size - 1):
        h = float(time[k + 1] - time[k])
        key = round(h, 15)
        if key not in cache:
            cache[key] = discretize(ss.A, ss.B, h, hold)
        Phi, G0, G1 = cache[key]
        x = Phi @ x + G0 @ U[k] + G1 @ U[k + 1]
        Y[k + 1] = ss.C @ x + ss.D @ U[k + 1]
    return Y


def output_offsets(model: Model, outputs: Sequence[str]) -> np.ndarray:
    """Constant added to each output so that it reads as measured, shape (len(outputs),).

    Zero, except for a model linearized about a configuration whose channels
    are deviations from it (``info["channels_are_deviations"]``, the two-link
    arm): joint angles from ``info["configuration"]``, the end-effector
    position from ``info["tip_position"]``.
    """
    out = np.zeros(len(outputs))
    if not model.info.get("channels_are_deviations"):
        return out
    theta = list(model.info.get("configuration", ()))
    tip = list(model.info.get("tip_position", ()))
    for i, name in enumerate(outputs):
        if name.startswith("joint_angle_") and name[-1].isdigit() and int(name[-1]) <= len(theta):
            out[i] = float(theta[int(name[-1]) - 1])
        elif name in ("tip_x", "tip_y") and len(tip) >= 2:
            out[i] = float(tip[0] if name == "tip_x" else tip[1])
    return out


def replay(model: Model, measurement, outputs: Sequence[str] | None = None, substeps: int | None = None,
           change: float | None = None, tol: float | None = None) -> Replay:
    """Replay the measurement's inputs through ``model`` from its initial state.

    Parameters
    ----------
    model
        Assembled model (its inputs must be input channels of the measurement).
    measurement
        A :class:`flexsim.files.measurement.Measurement`.
    outputs
        Channels to simulate (default: the measurement's outputs that the model has).
    substeps, change, tol
        For nonlinear models, see :func:`simulate_outputs`.
    """
    if outputs is None:
        outputs = [name for name in measurement.outputs if name in model.channels and name not in model.inputs]
    U = input_matrix(model, measurement)
    Y, method = simulate_outputs(model, measurement.time, U, outputs, measurement.input_hold,
                                 measurement.initial_state, substeps, change, tol=tol)
    Y = Y + output_offsets(model, outputs)[None, :]
    return Replay(time=np.asarray(measurement.time), outputs={n: Y[:, i] for i, n in enumerate(outputs)}, method=method)


# --------------------------------------------------------------------------- convergence


@dataclass
class Convergence:
    """How far the replay is from converged, in units of each channel's noise.

    Attributes
    ----------
    elements
        Mesh used for the replay.
    reference_elements
        Mesh it was checked against (twice ``elements``; half of it when the finest mesh allowed was kept).
    difference
        Channel -> RMS(y_N − y_ref) / scale, with scale the noise_std (or, without it, the noise
        estimated from the residual's second differences).
    scale
        ``"noise_std"`` or ``"estimated noise"`` per channel.
    substeps, reference_substeps, substep_difference
        For nonlinear models: the most sub-steps per sample used and checked against (twice as many,
        a quarter of the tolerance), and the channel differences between the two.
    history
        (elements, max difference to twice as many) of every level tried.
    converged
        True when every difference is within the tolerance.
    tolerance
        The tolerance, in the same units.
    """

    elements: int
    reference_elements: int
    difference: dict[str, float]
    scale: dict[str, str]
    tolerance: float
    converged: bool
    history: list = field(default_factory=list)
    substeps: int | None = None
    reference_substeps: int | None = None
    substep_difference: dict[str, float] = field(default_factory=dict)

    @property
    def worst(self) -> float:
        """Largest difference over channels (mesh and, when nonlinear, substeps)."""
        values = list(self.difference.values()) + list(self.substep_difference.values())
        return max(values) if values else 0.0

    def describe(self) -> str:
        """One sentence: the meshes compared, the largest difference, converged or not."""
        unit = "noise_std" if all(s == "noise_std" for s in self.scale.values()) else "noise_std (some estimated)"
        worst = max(self.difference, key=self.difference.get) if self.difference else "-"
        text = (f"replay with {self.elements} elements differs from {self.reference_elements} elements by at most "
                f"{self.worst:.3g} {unit} ({worst})")
        if self.substeps:
            worst_sub = max(self.substep_difference.values()) if self.substep_difference else 0.0
            text += (f"; nonlinear part: {self.substeps} substeps per sample differ from {self.reference_substeps} "
                     f"by {worst_sub:.3g}")
        text += "; converged" if self.converged else f"; NOT converged to {self.tolerance:g}"
        return text


def estimate_noise(residual: np.ndarray) -> float:
    """Noise std estimated from second differences: for white noise var(Δ²e) = 6σ² (robust: MAD)."""
    d2 = np.diff(np.asarray(residual, dtype=float), 2)
    mad = float(np.median(np.abs(d2 - np.median(d2))))
    return 1.4826 * mad / math.sqrt(6.0)


def channel_scales(measurement, names: Sequence[str], simulated: dict[str, np.ndarray] | None = None
                   ) -> tuple[dict[str, float], dict[str, str]]:
    """Noise scale of each channel: its noise_std, or (not given) an estimate from the residual's second differences."""
    scale, kind = {}, {}
    for name in names:
        ch = measurement.channels[name]
        if ch.noise_std:
            scale[name], kind[name] = float(ch.noise_std), "noise_std"
            continue
        values = np.asarray(ch.values, dtype=float)
        resid = values - simulated[name] if simulated is not None else values
        floor = 1e-9 * (float(np.sqrt(np.mean(values**2))) or 1.0)
        scale[name], kind[name] = max(estimate_noise(resid), floor), "estimated noise"
    return scale, kind


def converged_replay(
    build: Callable[[int], Model],
    measurement,
    elements: int,
    outputs: Sequence[str] | None = None,
    tolerance: float = 0.1,
    max_elements: int = 128,
    refine: bool = True,
    substeps: int | None = None,
    progress: Callable[[str], None] | None = None,
) -> tuple[Replay, Convergence, Model]:
    """Replay on a mesh fine enough that doubling it changes no output by more than ``tolerance`` noise_std.

    Starting from ``elements``, the mesh is doubled while the replay differs
    from the replay on the doubled mesh by more than ``tolerance`` (RMS, in
    units of each channel's noise_std) and ``refine`` is True, up to
    ``max_elements``. For a nonlinear model the sub-steps are checked too
    (``substeps`` against twice as many, with a quarter of the tolerance).

    Returns
    -------
    (replay, convergence, model)
        The replay on the first mesh that passed the check (or, not
        converged, the finest tried; with ``refine`` False, the given one),
        its convergence record, and the model it was computed with.
    """
    outputs = list(outputs) if outputs is not None else None
    n = int(elements)
    model = build(n)
    if outputs is None:
        outputs = [name for name in measurement.outputs if name in model.channels and name not in model.inputs]
    rep = replay(model, measurement, outputs, substeps)
    scale, kind = channel_scales(measurement, outputs, rep.outputs)
    history = []
    while True:
        fine_model = build(2 * n)
        fine = replay(fine_model, measurement, outputs, substeps)
        diff = {name: _rms(rep.outputs[name] - fine.outputs[name]) / scale[name] for name in outputs}
        history.append((n, max(diff.values()) if diff else 0.0))
        if progress:
            progress(f"mesh {n} vs {2 * n} elements: max difference {history[-1][1]:.3g} noise_std")
        ok = history[-1][1] <= tolerance
        if ok or not refine or 2 * n >= max_elements:
            break
        n, model, rep = 2 * n, fine_model, fine
    reference = 2 * n
    if not ok and refine:
        # the finest mesh tried is kept; its error is below the difference to the one before
        n, reference, model, rep = 2 * n, n, fine_model, fine
    conv = Convergence(elements=n, reference_elements=reference, difference=diff, scale=kind, tolerance=tolerance,
                       converged=ok, history=history)
    if not model.is_linear:
        m = int(substeps or DEFAULT_SUBSTEPS)
        finer = replay(model, measurement, outputs, 2 * m, tol=DEFAULT_TOL / 4)
        sdiff = {name: _rms(rep.outputs[name] - finer.outputs[name]) / scale[name] for name in outputs}
        conv.substeps, conv.reference_substeps = m, 2 * m
        conv.substep_difference = sdiff
        conv.converged = conv.converged and max(sdiff.values()) <= tolerance
    return rep, conv, model


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


# --------------------------------------------------------------------------- BLAS threads


class blas_threads:
    """Context manager: run OpenBLAS with ``n`` threads inside, restore on exit.

    The replay's matrices are small (tens to hundreds of states): threads
    cost more than they give (a 6000-sample replay of 32 elements runs about
    5x faster on one thread on a 2-core machine). Done as threadpoolctl
    does, by calling ``openblas_set_num_threads`` of the loaded OpenBLAS
    libraries through ctypes; a no-op where none is found.
    """

    def __init__(self, n: int = 1) -> None:
        self.n = int(n)
        self.saved: list = []

    @staticmethod
    def _libraries():
        import ctypes

        found = []
        try:
            with open("/proc/self/maps") as fh:
                paths = sorted({line.split()[-1] for line in fh if "openblas" in line.lower() and ".so" in line})
        except OSError:
            return found
        for path in paths:
            try:
                lib = ctypes.CDLL(path)
            except OSError:
                continue
            for prefix in ("scipy_openblas", "openblas"):
                for suffix in ("64_", "_64_", "", "_"):
                    get = getattr(lib, f"{prefix}_get_num_threads{suffix}", None)
                    put = getattr(lib, f"{prefix}_set_num_threads{suffix}", None)
                    if get is not None and put is not None:
                        found.append((get, put))
                        break
                else:
                    continue
                break
        return found

    def __enter__(self):
        try:
            for get, put in self._libraries():
                self.saved.append((put, int(get())))
                put(self.n)
        except Exception:  # never let a speed-up break a run
            self.saved = []
        return self

    def __exit__(self, *exc):
        for put, n in self.saved:
            try:
                put(n)
            except Exception:
                pass
        self.saved = []
        return False


# --------------------------------------------------------------------------- synthetic measurements


def synthesize(model: Model, time: np.ndarray, inputs: dict[str, np.ndarray], noise_std: dict[str, float],
               seed: int | None = 0, initial_state: str = "rest", input_hold: str = "linear",
               description: str = "synthetic measurement (flexsim.simulate.replay.synthesize)"):
    """A measurement made by replaying ``model``: its outputs plus white Gaussian noise.

    Parameters
    ----------
    model
        The "true" arm (with whatever hidden effects).
    time
        Sample times [s].
    inputs
        Input name -> commanded samples (noise-free, role input).
    noise_std
        Output channel name -> noise std [channel unit]; these channels are recorded.
    seed
        Seed of ``numpy.random.default_rng`` for the noise.
    initial_state, input_hold
        As in the measurement format.

    Returns
    -------
    flexsim.files.measurement.Measurement
        With the nominal parameters of ``model`` (``model.params``, arm parameters only).
    """
    from flexsim.files.measurement import ARM_PARAMETERS, Channel, Measurement

    time = np.asarray(time, dtype=float)
    U = np.column_stack([np.asarray(inputs[name], dtype=float) for name in model.inputs])
    outputs = list(noise_std)
    Y, _ = simulate_outputs(model, time, U, outputs, input_hold, initial_state)
    Y = Y + output_offsets(model, outputs)[None, :]  # recorded as measured, not as deviations
    rng = np.random.default_rng(seed)
    channels = {name: Channel(name, inputs[name], model.channels[name].unit if name in model.channels else "N m",
                              "input") for name in model.inputs}
    for j, name in enumerate(outputs):
        noisy = Y[:, j] + rng.normal(0.0, float(noise_std[name]), time.size)
        channels[name] = Channel(name, noisy, model.channels[name].unit, "output", float(noise_std[name]))
    params = {k: v for k, v in model.params.items() if k in ARM_PARAMETERS.get(model.arm, {})}
    return Measurement(time=time, channels=channels, arm=model.arm, description=description,
                       initial_state=initial_state, input_hold=input_hold, parameters=params)
