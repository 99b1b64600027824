"""The linear path of the Newmark family: one step map, stepped mode by mode or in blocks of steps.

For a linear model the Newmark step is a fixed linear map of (state, r_n, r_{n+1}),
s_{n+1} = P s_n + Q0 r_n + Q1 r_{n+1} (:meth:`NewmarkFamily.linear_step_matrices`,
one LU factorization). With the equations collocated at t_{n+1} (α = 0) it acts on
x = (q, v, z) alone (:meth:`NewmarkLinearPath._lifting`). Where the reduced mass and
stiffness matrices give energy coordinates, the map is diagonalized once and stepped
mode by mode (:mod:`~flexsim.simulate.integrators.modal`); otherwise (a closed loop,
a rigid-body mode), or when the eigenvectors are ill-conditioned, it is stepped in
blocks of steps (:mod:`~flexsim.simulate.integrators.blocks`). Both are the same
map as the step-by-step product, to round-off; ``metadata["stats"]["linear_path"]``
says which ran, ``setup_time`` and ``stepping_time`` what each part cost.
"""

from __future__ import annotations

import time as _time

import numpy as np
import scipy.linalg as la

from flexsim.errors import IntegrationError
from flexsim.linear.statespace import constraint_basis
from flexsim.simulate.integrators.blocks import block_recurrence
from flexsim.simulate.integrators.modal import ModalRecurrence, scaled_eigen, energy_coordinates


class NewmarkLinearPath:
    """The linear run of :class:`~flexsim.simulate.integrators.newmark.NewmarkFamily` (module docstring)."""

    def _check_stable(self, P: np.ndarray, rho: float | None = None) -> None:
        """Reject a linear recurrence that grows: spectral radius of P (or ``rho``) beyond 1."""
        rho = np.max(np.abs(la.eigvals(P))) if rho is None else rho
        if rho > 1.0 + 1e-8:
            self.status = "failed"
            if self.beta >= 0.5 * self.gamma >= 0.25:
                raise IntegrationError(
                    f"{self.name}: the model itself is unstable (the scheme is unconditionally stable, yet its "
                    f"step map grows: spectral radius {rho:.6f} at h = {self.h:g} s); check the controller and its gains"
                )
            raise IntegrationError(
                f"{self.name}: the step h = {self.h:g} s is unstable for this model (spectral radius {rho:.6f} > 1); "
                "use a smaller solver.dt or the average-acceleration Newmark scheme"
            )

    def _lifting(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(L, L_r, E): s = L x + L_r r for x = (q, v, z) with consistent (a, mu, z'), and x = E s.

        With the equations collocated at t_{n+1} (alpha = 0) every step leaves
        (a, mu, z') consistent with (q, v, z, r), so the step map acts on x alone.
        """
        b = self.blocks
        n2, m, n1 = self.sizes
        mp = self.m_pos
        nr = self.model.nr
        A0 = np.block([[b.M, -b.F_mu], [b.G, np.zeros((mp, m))], [b.H_a, b.H_mu]])
        lu = la.lu_factor(A0)
        nx = 2 * n2 + n1
        # right-hand sides for unit q, v, z (columns of x) and unit r
        top_x = np.hstack([-b.K, -b.C, b.F_z])
        alg_x = np.hstack([-b.H_q, np.zeros((self.model.m_alg, n2)), -b.H_z])
        sol_x = la.lu_solve(lu, np.vstack([top_x, np.zeros((mp, nx)), alg_x]))
        sol_r = la.lu_solve(lu, np.vstack([b.B, np.zeros((mp, nr)), b.H_r]))
        a_x, mu_x = sol_x[:n2], sol_x[n2:]
        a_r, mu_r = sol_r[:n2], sol_r[n2:]
        zdot_x = np.hstack([b.A_zq, b.A_zv, b.A_z]) + b.A_za @ a_x + b.A_zmu @ mu_x
        zdot_r = b.B_z + b.A_za @ a_r + b.A_zmu @ mu_r
        eye_q = np.hstack([np.eye(n2), np.zeros((n2, n2 + n1))])
        eye_v = np.hstack([np.zeros((n2, n2)), np.eye(n2), np.zeros((n2, n1))])
        eye_z = np.hstack([np.zeros((n1, 2 * n2)), np.eye(n1)])
        L = np.vstack([eye_q, eye_v, a_x, mu_x, eye_z, zdot_x])
        L_r = np.vstack([np.zeros((2 * n2, nr)), a_r, mu_r, np.zeros((n1, nr)), zdot_r])
        sl = self._slices()
        keep = np.concatenate([np.arange(sl[0].start, sl[1].stop), np.arange(sl[4].start, sl[4].stop)])
        E = np.zeros((nx, self.state.size))
        E[np.arange(nx), keep] = 1.0
        return L, L_r, E

    def _lifted_step_matrices(self, L, L_r, E) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(E P L, E (P L_r + Q0), E Q1): the step map on x = (q, v, z), for (P, Q0, Q1) of ``linear_step_matrices``.

        E selects rows, so it is applied by indexing (the same numbers as the product, without it). The step is
        not applied to the columns of L directly: that map, the same in exact arithmetic, was measured less
        accurate (the hub angle of the open Liu loop at 32 elements and h = 4 ms off by 6e-8 of its peak after
        500 steps against the map stepped in extended precision, this one by 2e-11).
        """
        P, Q0, Q1 = self.linear_step_matrices()
        keep = E.argmax(axis=1)
        return P[keep] @ L, (P @ L_r + Q0)[keep], Q1[keep]

    def _run_linear(self, n_steps, R, every, states, progress, project=None) -> None:
        """Step a linear model; fill ``states`` with the states (or ``project`` @ states) at the outputs."""
        wall0 = _time.perf_counter()
        lift = None
        if self.alpha == 0.0:
            L, L_r, E = self._lifting()
            P, Q0, Q1 = self._lifted_step_matrices(L, L_r, E)
            lift = (L, L_r, E)
        else:
            P, Q0, Q1 = self.linear_step_matrices()
        s0 = self.state.copy() if lift is None else lift[2] @ self.state
        modal, rho = self._modal(P, Q0, Q1, lifted=lift is not None)
        t0 = self.t
        report = None if progress is None else (lambda f: progress(f, t0 + f * n_steps * self.h))
        if modal is not None:
            rec, T, Tinv = modal
            self._check_stable(P, rho)
            wall1 = _time.perf_counter()
            # the outputs read x = T ξ (lifted: the full state L x + L_r r) through ``project``
            out = None
            if project is not None:
                out = (project @ lift[0] if lift is not None else project) @ T
            try:
                X, s = rec.run(Tinv @ s0, R, every, out=out, progress=report)
            except FloatingPointError:
                self.status = "failed"
                self.message = "non-finite state"
                raise IntegrationError(self.message + ": reduce the time step") from None
            X, s = (X if out is not None else X @ T.T), T @ s
            self.stats["linear_path"] = "modal"
            self.stats["eigenvector_condition"] = rec.condition
            if progress is not None:
                progress(1.0, self.t + n_steps * self.h)
        else:
            check0 = _time.perf_counter()
            self._check_stable(P, rho)
            wall1 = _time.perf_counter()
            self.stats["stability_check_time"] = wall1 - check0
            X, s = self._block_recurrence(P, Q0, Q1, s0, R, every, project, lift, report)
            self.stats["linear_path"] = "blocks"
            if progress is not None:
                progress(1.0, self.t + n_steps * self.h)
        # setup: step matrices, lifting, eigen-decomposition (O(n³) once); stepping: the recurrence
        self.stats["setup_time"] = wall1 - wall0
        self.stats["stepping_time"] = _time.perf_counter() - wall1
        Rk = R[::every][: X.shape[0]]
        if project is not None:
            states[:] = X if lift is None else X + Rk @ (project @ lift[1]).T
        else:
            full = X if lift is None else X @ lift[0].T + Rk @ lift[1].T
            states[:] = full if project is None else full @ project.T
        if lift is not None:
            s = lift[0] @ s + lift[1] @ R[-1]
        states[0] = self.state if project is None else project @ self.state
        self.state = s
        self.t = self.t + n_steps * self.h
        self.r_now = R[-1]
        self.stats["steps"] += n_steps

    def _modal(self, P, Q0, Q1, lifted: bool):
        """((ModalRecurrence, T, Tinv) or None, spectral radius of P or None), in coordinates ξ = Tinv x, x = T ξ.

        With the lifting, x = (q, v, z) and every step leaves G q = G v = 0, so
        x = diag(Z, Z, I) (p, p', z) with Z the orthonormal null-space basis of
        G; this removes the zero eigenvalues of the constrained coordinates.
        Then (p, p', z) are scaled so that the eigenvectors are well
        conditioned: by the energy norm, p̃ = L_Kᵀ p, ṽ = L_Mᵀ p' with the
        Cholesky factors of the reduced K and M, and by a diagonal balancing
        (LAPACK ``dgebal``). When the reduced K and M are not both symmetric
        positive definite (a closed loop, a rigid-body mode) no eigen-decomposition
        is tried (None, None): the eigenvectors of such step maps were too
        ill-conditioned (cond 1.7e8 for the closed Liu loop at 32 elements: its
        compensator repeats the plant's clamped-pinned frequencies), and the
        block recurrence needs none. Without the lifting (HHT-α) the balanced map
        is diagonalized when its eigenvectors allow it; its eigenvalues are
        returned in either case (they judge the stability).
        """
        nx = P.shape[0]
        T, Tinv = np.eye(nx), np.eye(nx)
        if lifted:
            n2, _, n1 = self.sizes
            Z = constraint_basis(self.blocks.G) if self.m_pos else np.eye(n2)
            T = la.block_diag(Z, Z, np.eye(n1))
            energy = energy_coordinates(Z.T @ self.blocks.M @ Z, Z.T @ self.blocks.K @ Z, n1)
            if energy is None:
                return None, None
            S, Sinv = energy
            T, Tinv = T @ Sinv, S @ T.T
        lam, V, T, Tinv = scaled_eigen(P, Tinv, T)
        rho = float(np.max(np.abs(lam))) if lam.size else 0.0
        rec = ModalRecurrence.from_eig(lam, V, Tinv @ Q0, Tinv @ Q1)
        return (None if rec is None else (rec, T, Tinv)), rho

    def _block_recurrence(self, P, Q0, Q1, s0, R, every, project, lift, progress=None):
        """The recurrence in blocks of steps (:mod:`~flexsim.simulate.integrators.blocks`): n²/L per step.

        Returns the outputs (``project`` @ state, lifted: without the input term) or the states at the
        outputs, and the last state.
        """
        C = np.eye(P.shape[0]) if project is None else (project @ lift[0] if lift is not None else project)
        try:
            X, s = block_recurrence(P, np.hstack([Q0, Q1]), np.hstack([R[:-1], R[1:]]), s0, C, every,
                                    progress=progress)
        except FloatingPointError:
            self.status = "failed"
            self.message = "non-finite state"
            raise IntegrationError(self.message + ": reduce the time step") from None
        return X, s
