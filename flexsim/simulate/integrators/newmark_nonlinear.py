"""The Newton path of the Newmark family: the step with nonlinear forces, reduced to the coordinates they act on.

The step of :class:`~flexsim.simulate.integrators.newmark.NewmarkFamily` with nonlinear forces solves

    S x = b + w E f_D(x),    w = 1 + α,

for x = (a_{n+1}, mu_{n+1}, z'_{n+1}), where S is the constant step matrix, b the right-hand side of the
linear part (a linear map of the state and inputs), f_D the forces on the d coordinates D they act on and read
(``dofs``, docs/effects.md) and E the n x d selection of those rows of a_{n+1}. Newton's method on it, with
the forces' Jacobian W = w (β h² ∂f/∂q + γ h ∂f/∂v) on D x D, changes S by the rank-d term −E W Eᵀ only.
With Z = S⁻¹E (d solves, once per factorization) and C = EᵀZ (d x d) every Newton iterate stays
x = x_lin + Z c, x_lin = S⁻¹b, and the iteration is the d-dimensional one

    F(c) = c − w f_D(x_lin + Z c),   (I − W C) Δc = F(c),   c ← c − Δc,

because S x − b − w E f_D = E F(c) and (S − E W Eᵀ) Z = E (I − W C) (the Sherman-Morrison-Woodbury identity,
Golub & Van Loan, *Matrix Computations*, 4th ed., 2013, sec. 2.1.4). It is the full Newton of the
(n x n) step system, iterate for iterate, to round-off: the same residual E F(c) and the same correction
Z Δc, so the same stopping tests and iteration counts. A step costs one product with the right-hand-side
operator and one solve with the factors of S, both O(n) with S banded, plus O(n d) per iteration (one force
of one rate with ``rate_force``: floats); before, each iteration copied S and solved it densely, O(n³).

S of a finite-element arm is banded once renumbered (banded blocks M, C, K, a few constraint rows and
columns): it is factored by LAPACK's band LU after the reverse Cuthill-McKee order (:class:`BandedLU`) when
its band storage is no larger than S (:data:`BAND_SHARE`), else the dense LU of the integrator serves. The
right-hand-side operator and the predictor are :meth:`NewmarkFamily._rhs` applied once to the identity
columns as a sparse array (the one formula of the step; dense blocks times a sparse identity keep their
zeros), O(n²) once.

A force without ``dofs`` and ``local`` (a plain callable f(t, q, v) on all coordinates) is stepped by the
full Newton, a dense solve per iteration (:meth:`NewmarkFamily._full_newton_step`).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as la
import scipy.sparse as sp
from scipy.linalg import lapack
from scipy.sparse.csgraph import reverse_cuthill_mckee

from flexsim.errors import IntegrationError

#: largest share of the band of the step matrix (2 kl + ku + 1 rows of LAPACK's band storage, after the reverse
#: Cuthill-McKee order) in its size n for which it is factored as a banded matrix (the storage no larger than the
#: dense matrix); wider: dense LU. The band LU solves in O(n (2 kl + ku)), the dense one in O(n²). The constrained
#: arm has kl = ku = 3 at every mesh, and its band solve was the faster at every mesh measured (8 elements: 5.9 µs
#: against 13.3 µs, 256: 29 µs against 77 µs; ``benchmarks/bench_nonlinear.py --solves``, load 1.2); the
#: force-regulation loop's compensator couples densely (2 kl + ku + 1 > n): dense LU
BAND_SHARE = 1.0
#: entries of the dense right-hand-side operator below which it is kept dense: a scipy.sparse product costs
#: 5-10 µs at any size, the dense one 4.6 µs at 48 elements (28 812 entries), 8.0 µs at 64 (50 700) against
#: 6.3 µs sparse (``benchmarks/bench_nonlinear.py --solves``, load 1.2)
DENSE_OPERATOR_SIZE = 40_000


def band_order(S: np.ndarray) -> tuple[np.ndarray, int, int]:
    """(order, kl, ku): the reverse Cuthill-McKee order of the pattern of S + Sᵀ
    (``scipy.sparse.csgraph.reverse_cuthill_mckee``) and the lower and upper bandwidths of S renumbered by it."""
    order = reverse_cuthill_mckee(sp.csr_matrix(S), symmetric_mode=False)
    i, j = np.nonzero(S[np.ix_(order, order)])
    return order, int(max(0, (i - j).max(initial=0))), int(max(0, (j - i).max(initial=0)))


class BandedLU:
    """LU factors of a square matrix in band storage, after the reverse Cuthill-McKee order.

    The order gathers the nonzeros of a finite-element matrix with a few constraint rows and columns
    near the diagonal (:func:`band_order`); the renumbered matrix is factored by LAPACK's band LU with
    partial pivoting (``dgbtrf``; Golub & Van Loan 2013, sec. 4.3.5) and solved by ``dgbtrs``, O(n (2 kl + ku))
    per solve. Pivoting widens the upper band to kl + ku, which LAPACK's storage provides.

    Parameters
    ----------
    S
        The matrix, dense, shape (n, n).
    band
        :func:`band_order` of S, if known.

    Raises
    ------
    IntegrationError
        S is singular.
    """

    def __init__(self, S: np.ndarray, band: tuple[np.ndarray, int, int] | None = None) -> None:
        n = S.shape[0]
        self.order, self.kl, self.ku = band_order(S) if band is None else band
        kl, ku = self.kl, self.ku
        P = S[np.ix_(self.order, self.order)]
        ab = np.zeros((2 * kl + ku + 1, n))
        for d in range(-kl, ku + 1):  # element (i, j) in row kl + ku + i − j, column j
            if d >= 0:
                ab[kl + ku - d, d:] = np.diagonal(P, d)
            else:
                ab[kl + ku - d, :n + d] = np.diagonal(P, d)
        self.lu, self.piv, info = lapack.dgbtrf(ab, kl, ku)
        if info != 0:
            raise IntegrationError("step matrix is singular: check the constraints and the mass matrix")

    def solve(self, b: np.ndarray) -> np.ndarray:
        """S⁻¹ b for b of shape (n,) or (n, k)."""
        x, _ = lapack.dgbtrs(self.lu, self.kl, self.ku, b[self.order], self.piv)
        out = np.empty_like(x)
        out[self.order] = x
        return out


class LocalForces:
    """The model's nonlinear forces on the union D of the coordinates they act on and read.

    Parameters
    ----------
    forces
        Each with ``dofs`` (indices into q) and ``local(t, q_d, v_d) -> (f_d, df_d/dq_d, df_d/dv_d)``
        (docs/effects.md, "Nonlinear forces").
    """

    def __init__(self, forces) -> None:
        dofs = sorted({int(d) for force in forces for d in force.dofs})
        #: the coordinates D, shape (d,)
        self.dofs = np.array(dofs, dtype=int)
        where = {d: i for i, d in enumerate(dofs)}
        #: each force with the positions of its dofs in D (and their block of D x D)
        self.parts = []
        for force in forces:
            idx = np.array([where[int(d)] for d in force.dofs], dtype=int)
            self.parts.append((force, idx, np.ix_(idx, idx)))
        self.single = len(self.parts) == 1 and self.parts[0][1].tolist() == list(range(len(dofs)))

    @classmethod
    def of(cls, forces) -> "LocalForces | None":
        """The forces on their coordinates, or None when one of them has no ``dofs`` and ``local``."""
        if not forces or not all(hasattr(f, "dofs") and hasattr(f, "local") for f in forces):
            return None
        return cls(forces)

    def __call__(self, t: float, q_d: np.ndarray, v_d: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(f on D, shape (d,); the Jacobians (df/dq, df/dv) on D x D, each shape (d, d))."""
        d = self.dofs.size
        if self.single:
            force = self.parts[0][0]
            f, dq, dv = force.local(t, q_d, v_d)
            return (np.asarray(f, dtype=float).reshape(d), _square(dq, d), _square(dv, d))
        f = np.zeros(d)
        dq = np.zeros((d, d))
        dv = np.zeros((d, d))
        for force, idx, block in self.parts:
            fi, dqi, dvi = force.local(t, q_d[idx], v_d[idx])
            f[idx] += np.asarray(fi, dtype=float).reshape(idx.size)
            if dqi is not None:
                dq[block] += np.asarray(dqi, dtype=float).reshape(idx.size, idx.size)
            if dvi is not None:
                dv[block] += np.asarray(dvi, dtype=float).reshape(idx.size, idx.size)
        return f, dq, dv


def _square(a, d: int) -> np.ndarray:
    return np.zeros((d, d)) if a is None else np.asarray(a, dtype=float).reshape(d, d)


class ReducedNewton:
    """The Newton step of a Newmark-family integrator reduced to the forces' coordinates (module docstring).

    Parameters
    ----------
    stepper
        The integrator (:class:`~flexsim.simulate.integrators.newmark.NewmarkFamily`), with its step
        matrix ``S`` formed; its ``_rhs`` gives the right-hand-side operator.
    forces
        The nonlinear forces on their coordinates.
    """

    def __init__(self, stepper, forces: LocalForces) -> None:
        self.forces = forces
        n2, _, n1 = stepper.sizes
        self.n2 = n2
        h, be, ga = stepper.h, stepper.beta, stepper.gamma
        self.w = 1.0 + stepper.alpha
        self.alpha = stepper.alpha
        self.bh2, self.gh = be * h * h, ga * h
        dim, nr = stepper.state.size, stepper.model.nr
        D = forces.dofs
        # the right-hand side and the predictor of the step, as linear maps of (s, r_n, r_{n+1}) and of f_n on D
        ncol = dim + 2 * nr
        rhs, pred = self._operators(stepper, dim, nr)
        f0_cols = sp.csr_array((np.ones(D.size), (D, np.arange(D.size))), shape=(n2, D.size))
        self.rhs_f0 = np.asarray(stepper._rhs(sp.csr_array((dim, D.size)), sp.csr_array((nr, D.size)),
                                              sp.csr_array((nr, D.size)), f0_cols, 0.0)[0])
        small = rhs.shape[0] * ncol <= DENSE_OPERATOR_SIZE
        self.rhs_op = rhs.toarray() if small else rhs
        self.pred_op = pred.toarray() if small else pred
        self.pred_sizes = np.cumsum([0, n2, n2, n1])
        # the step matrix, factored once
        S = stepper.S
        n = S.shape[0]
        self.S_max = max(1.0, float(np.abs(S).max()))
        band = band_order(S)
        if 2 * band[1] + band[2] + 1 <= BAND_SHARE * n:
            self.solve = BandedLU(S, band).solve
            self.path = f"reduced, banded LU (kl = {band[1]}, ku = {band[2]})"
        else:
            dense = stepper.lu
            self.solve = lambda b: la.lu_solve(dense, b, check_finite=False)
            self.path = "reduced, dense LU"
        E = np.zeros((n, D.size))
        E[D, np.arange(D.size)] = 1.0
        #: Z = S⁻¹E, shape (n, d), and C = Eᵀ Z, shape (d, d)
        self.Z = np.ascontiguousarray(self.solve(E))
        self.C = np.ascontiguousarray(self.Z[D])
        if not (np.all(np.isfinite(self.Z))):
            raise IntegrationError("step matrix is singular: check the constraints and the mass matrix")
        #: max |Z|: the largest change of x per unit change of c (one force of one coordinate)
        self.z_max = float(np.abs(self.Z).max())
        #: one force of one rate with the scalar fast path ``rate_force(t, v) -> (f, df/dv)``, else None
        force = forces.parts[0][0]
        self.rate_force = (force.rate_force if forces.single and D.size == 1 and hasattr(force, "rate_force")
                           else None)

    #: identity columns per call of ``_rhs`` when its operator is formed (bounds the dense chunk: n x 256)
    CHUNK = 256

    @classmethod
    def _operators(cls, stepper, dim: int, nr: int) -> tuple[sp.csr_array, sp.csr_array]:
        """The step's right-hand side and its predictor (q~, v~, z~) as sparse maps of (s, r_n, r_{n+1}).

        :meth:`NewmarkFamily._rhs` of identity columns given as sparse arrays, a chunk of columns at a
        time: the dense blocks times them give dense chunks whose zeros are exact, kept sparse."""
        ncol = dim + 2 * nr
        eye = sp.identity(ncol, format="csr")
        rhs_parts, pred_parts = [], []
        for start in range(0, ncol, cls.CHUNK):
            cols = sp.csr_array(eye[:, start:start + cls.CHUNK])
            rhs, pred = stepper._rhs(cols[:dim], cols[dim:dim + nr], cols[dim + nr:], 0.0, 0.0)
            rhs_parts.append(sp.csr_array(np.asarray(rhs)))
            pred_parts.append(sp.vstack([sp.csr_array(p) for p in pred]))
        return sp.csr_array(sp.hstack(rhs_parts)), sp.csr_array(sp.hstack(pred_parts)[:, :dim])

    def step(self, s: np.ndarray, t0: float, t1: float, r0: np.ndarray, r1: np.ndarray, tol: float,
             max_iter: int) -> tuple[np.ndarray, tuple, int]:
        """Newton's iterations of one step from the state s at t0 to t1.

        Returns
        -------
        (x, predictor (q~, v~, z~), iterations)
            x solves the step system; the caller finishes the step from x and the predictor.

        Raises
        ------
        IntegrationError
            Newton did not converge in ``max_iter`` iterations, or its matrix I − W C is singular.
        """
        D, n2 = self.forces.dofs, self.n2
        rhs = self.rhs_op @ np.concatenate((s, r0, r1))
        if self.alpha != 0.0:  # HHT-α weighs the forces at t_n by −α
            rhs += self.rhs_f0 @ self.forces(t0, s[:n2][D], s[n2:2 * n2][D])[0]
        x_lin = self.solve(rhs)
        pred_all = self.pred_op @ s
        i = self.pred_sizes
        pred = (pred_all[i[0]:i[1]], pred_all[i[1]:i[2]], pred_all[i[2]:i[3]])
        scale = max(1.0, float(np.abs(x_lin).max()))
        stop_resid = tol * scale * self.S_max
        stop_step = tol * scale
        if self.rate_force is not None:
            c, iterations = self._scalar_rate_newton(t1, float(pred[1][D[0]]), float(x_lin[D[0]]), stop_resid,
                                                     stop_step, max_iter)
            return x_lin + self.Z[:, 0] * c, pred, iterations
        qt_d, vt_d, x_d = pred[0][D], pred[1][D], x_lin[D]
        d = D.size
        c = np.zeros(d)
        w, bh2, gh, C, Z = self.w, self.bh2, self.gh, self.C, self.Z
        for it in range(1, max_iter + 1):
            a_d = x_d + C @ c
            f1, dq, dv = self.forces(t1, qt_d + bh2 * a_d, vt_d + gh * a_d)
            F = c - w * f1
            if np.abs(F).max() <= stop_resid:
                return x_lin + Z @ c, pred, it
            W = w * (bh2 * dq + gh * dv)
            try:
                dc = np.linalg.solve(np.eye(d) - W @ C, F)
            except np.linalg.LinAlgError:
                raise IntegrationError(f"the Newton matrix is singular at t = {t1:.6g} s: reduce the time step") \
                    from None
            c = c - dc
            if np.abs(Z @ dc).max() <= stop_step:
                return x_lin + Z @ c, pred, it
        raise self._no_convergence(t1, max_iter)

    def _scalar_rate_newton(self, t1: float, vt: float, x: float, stop_resid: float, stop_step: float,
                            max_iter: int) -> tuple[float, int]:
        """:meth:`step`'s iterations for one force of one rate, in floats (its ``rate_force``): c and the count."""
        w, gh, C, z_max = self.w, self.gh, float(self.C[0, 0]), self.z_max
        rate_force = self.rate_force
        c = 0.0
        for it in range(1, max_iter + 1):
            f1, df = rate_force(t1, vt + gh * (x + C * c))
            F = c - w * f1
            if abs(F) <= stop_resid:
                return c, it
            g = 1.0 - w * gh * df * C
            if g == 0.0:
                raise IntegrationError(f"the Newton matrix is singular at t = {t1:.6g} s: reduce the time step")
            dc = F / g
            c -= dc
            if abs(dc) * z_max <= stop_step:
                return c, it
        raise self._no_convergence(t1, max_iter)

    @staticmethod
    def _no_convergence(t1: float, max_iter: int) -> IntegrationError:
        return IntegrationError(
            f"Newton iterations did not converge at t = {t1:.6g} s in {max_iter} iterations: reduce the time step"
        )
