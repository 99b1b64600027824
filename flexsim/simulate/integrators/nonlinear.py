"""Implicit Gauss-Legendre collocation (order 4) for nonlinear mechanical systems M(q) q'' + f(q, q') = B u(t).

The two-stage Gauss-Legendre Runge-Kutta method (Butcher 1964; Hairer &
Wanner, *Solving Ordinary Differential Equations II*, 2nd ed., 1996,
sec. IV.5, Table 5.1) written on the second-order system, with the stage
accelerations A_i as unknowns (Hairer, Lubich & Wanner, *Geometric Numerical
Integration*, 2nd ed., 2006, sec. II.2 for the Nyström form):

    V_i = v_n + h Σ_j a_ij A_j,   Q_i = q_n + c_i h v_n + h² Σ_j (a²)_ij A_j,
    R(Q_i, V_i, A_i, u(t_n + c_i h)) = 0,   i = 1, 2,
    q_{n+1} = q_n + h v_n + h² Σ_i (b^T a)_i A_i,   v_{n+1} = v_n + h Σ_i b_i A_i.

It is A-stable, symmetric and symplectic, of order 4 (order 2s), with no
numerical dissipation: the energy of a free undamped arm stays bounded with
an O(h⁴) oscillation (Hairer, Lubich & Wanner, sec. X.3). A step that ends
on input samples sees a first-order-hold input as one straight line, so the
order is not lost at the samples.

The stage equations are solved by simplified Newton with the matrix
I⊗M + h a⊗C + h² (a²)⊗K_t (M = M(q), K_t the tangent stiffness with the geometric stiffness of the
inertia forces carried along the links, both at the step start; C the structural damping), the Coriolis and centrifugal terms
left to the iteration: they contract it by about h |θ'| per iteration. A system may correct each step for a
part of its Jacobian that changes too fast to be frozen in the matrix (``newton_correction(V, dX, J_inv, h, A)``;
the arm: the slope of its smooth Coulomb friction, by a low-rank update). Its inverse is reused over steps while Newton
converges in at most ``reuse_iterations`` iterations (and at most
``reuse_steps`` steps), and is rebuilt otherwise.

The system is any object with ``n``, ``tangent_stiffness(q)``, ``geometric_stiffness(q, v, a)``, ``damping(v)``
(shape (n, n), at the rates v: a nonlinear damping force enters by its slope), ``residual(q, v, a, u)`` (batched over a leading axis, returning
M(q) a + f(q, v) − B u) and ``mass_matrix(q)``; see
:class:`flexsim.model.flexible.arm.TwoLinkArm`. Optionally it offers the
iterations compiled: ``newton_stages(q, v, X, u, h, c, A, A2, J_inv, tol, max_iterations)
-> (X, iterations, converged)`` (the steps of :meth:`GaussLegendre._solve_stages`) and
``corrected_acceleration(q, v, a, u, M_inv, tol, iterations) -> (a, converged)`` (those of
:meth:`GaussLegendre.acceleration`), each returning None where it has no compiled form.
"""

from __future__ import annotations

import time as _time
from typing import Callable

import numpy as np
import scipy.linalg as la

#: Butcher tableau of the 2-stage Gauss-Legendre method (Hairer & Wanner 1996, Table IV.5.1)
_R3 = np.sqrt(3.0) / 6.0
C = np.array([0.5 - _R3, 0.5 + _R3])
A = np.array([[0.25, 0.25 - _R3], [0.25 + _R3, 0.25]])
B = np.array([0.5, 0.5])
A2 = A @ A
BA = B @ A

#: u(t) -> inputs; t shape (k,) gives shape (k, n_u)
InputFunction = Callable[[np.ndarray], np.ndarray]


class GaussLegendre:
    """Fixed-step two-stage Gauss-Legendre integrator (module docstring).

    Parameters
    ----------
    system
        The mechanical system (module docstring).
    inputs
        u(t) for the stage times, vectorized.
    q0, v0
        Initial coordinates and rates, shape (n,).
    t_end, h
        End time and step [s]; h must divide t_end.
    tol
        Newton stops when h² ‖ΔA‖_∞ (the change it makes to the coordinates) is below tol [m, rad],
        or, below 30 tol, when the corrections stall at the round-off floor. The error it leaves
        accumulates over the steps: 1e-11 leaves 3e-6 of the energy of a free arm over 400 steps,
        1e-13 leaves 2e-7.
    max_iterations
        Newton iterations per attempt; a failed attempt is retried once with fresh factors.
    reuse_iterations, reuse_steps
        Factor reuse (module docstring).
    subdivisions
        A step whose Newton fails (also with fresh factors) is taken as :attr:`parts` steps of h/parts, each
        subdivided again if it fails, down to this many levels (5: h/1024); 0: the run fails there.

    Attributes
    ----------
    order
        4, of the global error in h.
    t, q, v, a
        Current time, coordinates, rates, accelerations (a: the collocation polynomial at t, order 2).
    status
        ``running``, ``finished`` or ``failed``.
    stats
        steps, newton_iterations, factorizations, mass_matrices.
    """

    order = 4
    stages = 2

    #: a step whose Newton fails is retried as this many steps of h/parts, recursively to ``subdivisions`` levels
    parts = 4

    def __init__(self, system, inputs: InputFunction, q0, v0, t_end: float, h: float, tol: float = 1e-12,
                 max_iterations: int = 12, reuse_iterations: int = 6, reuse_steps: int = 20,
                 subdivisions: int = 5) -> None:
        self.subdivisions = int(subdivisions)
        steps = int(round(t_end / h))
        if steps < 1 or abs(steps * h - t_end) > 1e-9 * max(1.0, t_end):
            raise ValueError(f"step h = {h!r} s must divide t_end = {t_end!r} s into whole steps")
        self.system, self.inputs = system, inputs
        self.h, self.t_end, self.steps, self.k = float(h), float(t_end), steps, 0
        self.t = 0.0
        self.q = np.array(q0, dtype=float)
        self.v = np.array(v0, dtype=float)
        self.tol, self.max_iterations = float(tol), int(max_iterations)
        self.reuse_iterations, self.reuse_steps = int(reuse_iterations), int(reuse_steps)
        self.status = "running"
        self.stats = {"steps": 0, "newton_iterations": 0, "factorizations": 0, "mass_matrices": 0}
        self._lu = None
        self._age = 0
        # the inputs at every step's stage times and at the step ends, in one vectorized call each (a call per
        # step cost as much as a third of the compiled replay)
        k = np.arange(steps)[:, None]
        self._stage_inputs = np.asarray(inputs(((k + C[None, :]) * self.h).ravel()), dtype=float).reshape(steps, 2, -1)
        self._node_inputs = np.asarray(inputs(np.arange(steps + 1) * self.h), dtype=float)
        self.a = self.acceleration(self.t, self.q, self.v)
        self._stage_a = np.vstack([self.a, self.a])

    # ----- helpers ---------------------------------------------------------------------
    def _factor(self, q) -> None:
        n, h = self.system.n, self.h
        M, Kt, Ct = self.jacobians(self.t, q, self.v, self.a)
        J = np.empty((2 * n, 2 * n))  # I⊗M + h A⊗C + h² A²⊗K_t, block by block
        for i in range(2):
            for j in range(2):
                J[i * n:(i + 1) * n, j * n:(j + 1) * n] = (i == j) * M + h * A[i, j] * Ct + h * h * A2[i, j] * Kt
        # explicit inverses: a simplified Newton only needs an approximate inverse, and one product
        # costs less than a call of the triangular solves
        self._J_inv = la.inv(J, check_finite=False)
        self._M_inv = la.inv(M, check_finite=False)
        self._lu = True
        self.stats["factorizations"] += 1
        self._age = 0
        self._n = n

    def jacobians(self, t: float, q, v, a) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """M(q), the stiffness K_t + K_geo and the damping C of the Newton matrix, each shape (n, n).

        The velocity terms ∂h/∂v and ∂(M(q) a)/∂q are left to the iteration: on the slew a
        Jacobian by finite differences of the whole residual (2n + 1 evaluations) left the
        iteration count unchanged (19754 against 19965 iterations over 4000 steps)."""
        M = self.system.mass_matrix(q)
        self.stats["mass_matrices"] += 1
        Kt = self.system.tangent_stiffness(q) + self.system.geometric_stiffness(q[None], v[None], a[None])
        return M, Kt, self.system.damping(v)

    def acceleration(self, t: float, q, v, guess=None, tol: float = 1e-6) -> np.ndarray:
        """Accelerations at (t, q, v) from M(q) a = B u − f(q, v), shape (n,).

        From ``guess``, by iterations on the residual with the stored inverse of M (the
        residual is linear in a: they converge at the rate of the change of M since it was
        factored), else by a fresh M; ``tol`` bounds the last correction [m/s², rad/s²]
        relative to max |a|."""
        k = int(round(t / self.h))
        u = self._node_inputs[k:k + 1] if abs(k * self.h - t) <= 1e-12 * max(1.0, t) else self.inputs(np.array([t]))
        q1, v1 = q[None], v[None]
        if guess is not None and self._lu is not None:
            fast = getattr(self.system, "corrected_acceleration", None)
            out = fast(q, v, np.asarray(guess, dtype=float), u, self._M_inv, tol, 5) if fast else None
            if out is not None:
                if out[1]:
                    return out[0]
            else:
                a = self._corrected_acceleration(q1, v1, u, guess, tol)
                if a is not None:
                    return a
        M = self.system.mass_matrix(q)
        self.stats["mass_matrices"] += 1
        rhs = -self.system.residual(q1, v1, np.zeros((1, q.size)), u)[0]
        return la.solve(M, rhs, assume_a="pos")

    def _corrected_acceleration(self, q1, v1, u, guess, tol):
        """The corrections of :meth:`acceleration` from a guess; None if they did not converge."""
        a = np.array(guess, dtype=float)
        for _ in range(5):
            R = self.system.residual(q1, v1, a[None], u)[0]
            da = -(self._M_inv @ R)
            a = a + da
            if np.max(np.abs(da)) <= tol * max(1.0, np.max(np.abs(a))):
                return a
        return None

    def _solve_stages(self, X):
        h, q, v = self.h, self.q, self.v
        u = self._stage_inputs[self.k]
        fast = getattr(self.system, "newton_stages", None)
        out = fast(q, v, X, u, h, C, A, A2, self._J_inv, self.tol, self.max_iterations) if fast else None
        if out is not None:
            self.stats["newton_iterations"] += out[1]
            return out
        previous = np.inf
        correction = getattr(self.system, "newton_correction", None)
        for it in range(1, self.max_iterations + 1):
            V = v + h * (A @ X)
            Q = q + h * C[:, None] * v + h * h * (A2 @ X)
            R = self.system.residual(Q, V, X, u)
            dX = -(self._J_inv @ R.ravel()).reshape(X.shape)
            if correction is not None:
                dX = correction(V, dX, self._J_inv, h, A)
            X = X + dX
            self.stats["newton_iterations"] += 1
            if not np.all(np.isfinite(X)):
                return X, it, False
            change = h * h * np.max(np.abs(dX))
            if change <= self.tol:
                return X, it, True
            if change < 30 * self.tol and change > 0.8 * previous:
                return X, it, True  # at the round-off floor of the residual: the corrections stall
            previous = change
        return X, self.max_iterations, False

    def _predictor(self) -> np.ndarray:
        """The previous step's (linear) acceleration polynomial, extrapolated to this step's stages."""
        slope = (self._stage_a[1] - self._stage_a[0]) / (C[1] - C[0])
        return self._stage_a[0] + slope * ((1.0 + C) - C[0])[:, None]

    def _accept(self, X) -> None:
        """Take the step with the stage accelerations X."""
        h = self.h
        self.q = self.q + h * self.v + h * h * (BA @ X)
        self.v = self.v + h * (B @ X)
        self._stage_a = X
        slope = (X[1] - X[0]) / (C[1] - C[0])
        self.a = X[0] + slope * (1.0 - C[0])
        self.k += 1
        self.t = self.k * h
        self._age += 1
        self.stats["steps"] += 1
        if self.k >= self.steps:
            self.status = "finished"

    def _subdivided(self) -> bool:
        """Take the step h as :attr:`parts` steps of h/parts (each subdivided again if its Newton fails, down to
        ``subdivisions`` levels): where the solution turns within a step faster than Newton can follow from the
        predictor (a joint's rate through the core of its smooth Coulomb law). The step still ends on the samples.
        False if that fails too."""
        if self.subdivisions < 1:
            return False
        t0 = self.t
        try:
            sub = GaussLegendre(self.system, lambda t: self.inputs(t0 + np.asarray(t, dtype=float)), self.q, self.v,
                                self.h, self.h / self.parts, tol=self.tol * self.parts ** -2,
                                max_iterations=self.max_iterations, reuse_iterations=self.reuse_iterations,
                                reuse_steps=self.reuse_steps, subdivisions=self.subdivisions - 1)
        except (ValueError, np.linalg.LinAlgError):
            return False
        while sub.status == "running":
            if not sub.step()[0]:
                return False
        for key in ("newton_iterations", "factorizations", "mass_matrices"):
            self.stats[key] += sub.stats[key]
        self.stats["subdivided_steps"] = self.stats.get("subdivided_steps", 0) + 1
        self._lu = None  # the factors of this step's h are stale, and the system's recorded slopes are the sub-steps'
        self.q, self.v, self.a = sub.q, sub.v, sub.a
        self._stage_a = np.vstack([sub.a, sub.a])
        self.k += 1
        self.t = self.k * self.h
        self._age = 0
        self.stats["steps"] += 1
        if self.k >= self.steps:
            self.status = "finished"
        return True

    def _failure(self) -> str:
        self.status = "failed"
        return f"Newton did not converge at t = {self.t + self.h:.6g} s in {self.max_iterations} iterations"

    # ----- the contract ----------------------------------------------------------------
    def step(self) -> tuple[bool, str]:
        """Advance one step h; returns (success, message)."""
        if self.status != "running":
            raise RuntimeError(f"the integrator is {self.status}; it cannot be stepped again")
        if self._lu is None or self._age >= self.reuse_steps:
            self._factor(self.q)
        X0 = self._predictor()
        X, iterations, ok = self._solve_stages(X0)
        if not ok or iterations > self.reuse_iterations:
            self._factor(self.q)
            if not ok:
                X, iterations, ok = self._solve_stages(X0)
        if not ok:
            if self._subdivided():
                return True, ""
            return False, self._failure()
        self._accept(X)
        return True, ""

    def run(self, every: int, runner) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, bool, str]:
        """Step to the end with the system's compiled steps ``runner`` (``system.run_steps``), the same steps and
        factor decisions as :meth:`step` (the compiled loop hands back at each refactorization, a Newton that took
        more than ``reuse_iterations`` or failed, and this finishes that step as :meth:`step` does), keeping
        every ``every``-th step with its exact accelerations (:meth:`acceleration`).

        Returns
        -------
        (time, q, v, a, success, message)
        """
        h, n = self.h, self.q.size
        kept = np.array([0] + [k for k in range(1, self.steps + 1) if k % every == 0 or k == self.steps])
        Q_out, V_out, A_out = (np.empty((kept.size, n)) for _ in range(3))
        Q_out[0], V_out[0], A_out[0] = self.q, self.v, self.a
        exact = np.ones(kept.size, dtype=bool)
        counters = np.zeros(1, dtype=np.int64)
        row, ok, message = 1, True, f"finished: {self.steps} steps of {h:g} s"
        state = (self.q, self.v, self.a, self._stage_a)
        while self.status == "running":
            if self._lu is None or self._age >= self.reuse_steps:
                self._factor(self.q)
            state = tuple(np.ascontiguousarray(x, dtype=float).copy() for x in (self.q, self.v, self.a, self._stage_a))
            k0 = self.k
            k, age, row, code, X = runner(state, self.k, self.steps, self._age, self._stage_inputs, self._node_inputs,
                                          h, C, A, A2, B, BA, self._J_inv, self._M_inv, self.tol, self.max_iterations,
                                          self.reuse_iterations, self.reuse_steps, every, Q_out, V_out, A_out, exact,
                                          row, counters)
            self.q, self.v, self.a, self._stage_a = state
            self.k, self._age, self.t = int(k), int(age), int(k) * h
            self.stats["steps"] += int(k) - k0
            if self.k >= self.steps:
                self.status = "finished"
                break
            if code == 1:
                continue
            # a Newton that took too many iterations (code 2) or failed (code 3): the rest of step()
            X0 = self._predictor()
            self._factor(self.q)
            if code == 3:
                X, _, converged = self._solve_stages(X0)
                if not converged:
                    if not self._subdivided():
                        ok, message = False, self._failure()
                        break
                    X = None
            if X is not None:
                self._accept(np.array(X))
            if self.k % every == 0 or self.status == "finished":
                Q_out[row], V_out[row] = self.q, self.v
                A_out[row] = self.acceleration(self.t, self.q, self.v, self.a)
                row += 1
        self.stats["newton_iterations"] += int(counters[0])
        for r in np.flatnonzero(~exact[:row]):  # corrections that did not converge: solve afresh, as acceleration()
            A_out[r] = self.acceleration(kept[r] * h, Q_out[r], V_out[r])
        return kept[:row] * h, Q_out[:row], V_out[:row], A_out[:row], ok, message


def integrate(system, inputs: InputFunction, q0, v0, t_end: float, h: float, output_every: int = 1,
              exact_accelerations: bool = True, compiled: bool = True, **options) -> dict:
    """Step a system to ``t_end`` and collect the states every ``output_every`` steps.

    Parameters
    ----------
    system, inputs, q0, v0, t_end, h
        As :class:`GaussLegendre`.
    output_every
        Keep every k-th step.
    exact_accelerations
        Recompute the accelerations at the kept steps from the equations of motion (else
        the collocation polynomial's, of order 2).
    compiled
        Step by the system's compiled loop where it has one (``system.run_steps``, :meth:`GaussLegendre.run`:
        the same steps as :meth:`GaussLegendre.step`); False: one Python call per step.
    **options
        Passed to :class:`GaussLegendre`.

    Returns
    -------
    dict
        ``time`` (k,), ``q``, ``v``, ``a`` (k, n), ``success``, ``message``, ``stats`` (with ``wall_time``).
    """
    wall = _time.perf_counter()
    solver = GaussLegendre(system, inputs, q0, v0, t_end, h, **options)
    every = max(1, int(output_every))
    runner = getattr(system, "run_steps", None) if exact_accelerations and compiled else None
    if runner is not None and runner(None) is not None:
        time, q, v, a, ok, message = solver.run(every, runner)
        stats = dict(solver.stats, wall_time=_time.perf_counter() - wall)
        return {"time": time, "q": q, "v": v, "a": a, "success": ok, "message": message, "stats": stats}
    times, qs, vs, accs = [0.0], [solver.q.copy()], [solver.v.copy()], [solver.a.copy()]
    ok, message = True, f"finished: {solver.steps} steps of {h:g} s"
    while solver.status == "running":
        ok, msg = solver.step()
        if not ok:
            message = msg
            break
        if solver.k % every == 0 or solver.status == "finished":
            times.append(solver.t)
            qs.append(solver.q.copy())
            vs.append(solver.v.copy())
            accs.append(solver.acceleration(solver.t, solver.q, solver.v, solver.a) if exact_accelerations
                        else solver.a.copy())
    stats = dict(solver.stats, wall_time=_time.perf_counter() - wall)
    return {"time": np.array(times), "q": np.array(qs), "v": np.array(vs), "a": np.array(accs),
            "success": ok, "message": message, "stats": stats}
