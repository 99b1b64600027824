"""Newmark-family integrators for the constrained second-order model.

Second-order coordinates are stepped by Newmark's scheme (Newmark 1959):

    q_{n+1} = q_n + h v_n + h² [(1/2 − β) a_n + β a_{n+1}]
    v_{n+1} = v_n + h [(1 − γ) a_n + γ a_{n+1}]

with the dynamic equation collocated at t_{n+1} (Newmark) or weighted by
(1 + α, −α) between t_{n+1} and t_n (HHT-α, Hilber, Hughes & Taylor 1977).
The constraints G q = 0 are enforced on q_{n+1} (position level, so no
drift), their multipliers are unknowns of the step. First-order states z
are stepped with the same γ (the trapezoidal rule for γ = 1/2):
z_{n+1} = z_n + h [(1 − γ) z'_n + γ z'_{n+1}].

For a linear model the step is a fixed linear map of (state, r_n, r_{n+1});
it is formed once (one LU factorization) and stepped mode by mode or in
blocks of steps, O(n) or O(n²/L) per step and no Python loop per step
(:mod:`flexsim.simulate.integrators.newmark_linear`).
Nonlinear forces are handled by Newton iterations on the same matrix plus
their Jacobians: the iteration on the few coordinates the forces act on, with
the step matrix factored once (band LU) and its low-rank change by Woodbury's
identity, the full Newton to round-off
(:mod:`flexsim.simulate.integrators.newmark_nonlinear`).

References
----------
N. M. Newmark, "A method of computation for structural dynamics",
J. Eng. Mech. Div. ASCE 85 (1959) 67-94.
H. M. Hilber, T. J. R. Hughes, R. L. Taylor, "Improved numerical dissipation
for time integration algorithms in structural dynamics", Earthquake Eng.
Struct. Dyn. 5 (1977) 283-292.
"""

from __future__ import annotations

import time as _time
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
import scipy.linalg as la

from flexsim.errors import IntegrationError
from flexsim.model.form import Model
from flexsim.registry import Parameter
from flexsim.result import Result
from flexsim.simulate.integrators.base import InputFunction, initial_coordinates, register_integrator
from flexsim.simulate.integrators.newmark_linear import NewmarkLinearPath
from flexsim.simulate.integrators.newmark_nonlinear import LocalForces, ReducedNewton

#: progress(fraction_done, t) is called about twice a second on long runs
ProgressCallback = Callable[[float, float], None]


@dataclass(frozen=True)
class _Blocks:
    """Dense blocks of a model, read once."""

    M: np.ndarray
    C: np.ndarray
    K: np.ndarray
    B: np.ndarray
    G: np.ndarray
    F_mu: np.ndarray
    F_z: np.ndarray
    A_z: np.ndarray
    A_zq: np.ndarray
    A_zv: np.ndarray
    A_za: np.ndarray
    A_zmu: np.ndarray
    B_z: np.ndarray
    H_q: np.ndarray
    H_a: np.ndarray
    H_mu: np.ndarray
    H_z: np.ndarray
    H_r: np.ndarray

    @classmethod
    def of(cls, model: Model) -> "_Blocks":
        return cls(**{name: model.block(name) for name in cls.__dataclass_fields__})


class NewmarkFamily(NewmarkLinearPath):
    """Shared machinery of :class:`Newmark` and :class:`HHTAlpha`.

    Parameters
    ----------
    model
        The model to step.
    dt
        Constant step h [s], > 0.
    inputs
        r(t): for an array of times, shape (k,), returns shape (k, n_r).
    q0, v0, z0
        Initial coordinates, rates and first-order states (zeros when None).
    t0
        Initial time [s].
    """

    name = ""
    order = 2
    alpha = 0.0
    beta = 0.25
    gamma = 0.5

    def __init__(
        self,
        model: Model,
        dt: float,
        inputs: InputFunction,
        q0: np.ndarray | None = None,
        v0: np.ndarray | None = None,
        z0: np.ndarray | None = None,
        t0: float = 0.0,
    ) -> None:
        if not (dt > 0 and np.isfinite(dt)):
            raise IntegrationError(f"time step must be a positive finite number [s]; got {dt!r}")
        self.model = model
        self.h = float(dt)
        self.inputs = inputs
        self.t = float(t0)
        self.status = "running"
        self.blocks = _Blocks.of(model)
        n2, m, n1 = model.n2, model.m, model.n1
        self.sizes = (n2, m, n1)
        self.m_pos = model.m_pos
        q, v, z = initial_coordinates(n2, n1, q0, v0, z0)
        #: the nonlinear forces on their coordinates, None when one is a plain callable (the full Newton)
        self._local = None if model.is_linear else LocalForces.of(model.nonlinear_forces)
        self.r_now = self._r(self.t)
        a, mu, zdot = self._consistent_acceleration(self.t, q, v, z, self.r_now)
        self.state = self._pack(q, v, a, mu, z, zdot)
        self._factor()
        self.stats = {"steps": 0, "factorizations": 1, "newton_iterations": 0}
        if not model.is_linear:
            self.stats["newton_path"] = self._newton.path if self._newton is not None else "full, dense"

    # ------------------------------------------------------------------ utils
    def _r(self, t: float) -> np.ndarray:
        r = np.asarray(self.inputs(np.array([t])), dtype=float).reshape(1, -1)
        return r[0]

    def _pack(self, q, v, a, mu, z, zdot) -> np.ndarray:
        return np.concatenate([q, v, a, mu, z, zdot])

    def _unpack(self, s: np.ndarray):
        n2, m, n1 = self.sizes
        i = np.cumsum([0, n2, n2, n2, m, n1, n1])
        return tuple(s[i[k] : i[k + 1]] for k in range(6))

    def _nonlinear(self, t: float, q: np.ndarray, v: np.ndarray):
        n2 = self.sizes[0]
        f = np.zeros(n2)
        dq = np.zeros((n2, n2))
        dv = np.zeros((n2, n2))
        for force in self.model.nonlinear_forces:
            fi, dqi, dvi = force(t, q, v)
            f += fi
            if dqi is not None:
                dq += dqi
            if dvi is not None:
                dv += dvi
        return f, dq, dv

    def _consistent_acceleration(self, t, q, v, z, r):
        """Solve the equations at t for (a, mu), with G a = 0 and the algebraic rows, then z'."""
        b = self.blocks
        n2, m, n1 = self.sizes
        mp = self.m_pos
        if self._local is not None:  # on their coordinates: a force built on the plant serves a closed loop too
            D = self._local.dofs
            f_nl = np.zeros(n2)
            f_nl[D] = self._local(t, q[D], v[D])[0]
        else:
            f_nl = self._nonlinear(t, q, v)[0] if self.model.nonlinear_forces else 0.0
        rhs1 = b.B @ r - b.C @ v - b.K @ q + b.F_z @ z + f_nl
        A = np.block([[b.M, -b.F_mu], [b.G, np.zeros((mp, m))], [b.H_a, b.H_mu]])
        rhs = np.concatenate([rhs1, np.zeros(mp), b.H_r @ r - b.H_q @ q - b.H_z @ z])
        try:
            x = la.solve(A, rhs)
        except la.LinAlgError as exc:
            raise IntegrationError(f"the mass matrix with constraints is singular: {exc}") from None
        a, mu = x[:n2], x[n2:]
        zdot = b.A_z @ z + b.A_zq @ q + b.A_zv @ v + b.A_za @ a + b.A_zmu @ mu + b.B_z @ r
        return a, mu, zdot

    # ------------------------------------------------------------------ step matrix
    def _factor(self) -> None:
        b, h = self.blocks, self.h
        al, be, ga = self.alpha, self.beta, self.gamma
        n2, m, n1 = self.sizes
        w = 1.0 + al
        S11 = b.M + w * (ga * h * b.C + be * h * h * b.K)
        S12 = -w * b.F_mu
        S13 = -w * ga * h * b.F_z
        mp = self.m_pos
        # position rows scaled by 1/(beta h^2): G a = -G q~/(beta h^2)
        S21 = np.vstack([b.G, be * h * h * b.H_q + b.H_a])
        S22 = np.vstack([np.zeros((mp, m)), b.H_mu])
        S23 = np.vstack([np.zeros((mp, n1)), ga * h * b.H_z])
        S31 = -(b.A_za + be * h * h * b.A_zq + ga * h * b.A_zv)
        S32 = -b.A_zmu
        S33 = np.eye(n1) - ga * h * b.A_z
        self.S = np.block(
            [
                [S11, S12, S13],
                [S21, S22, S23],
                [S31, S32, S33],
            ]
        )
        try:
            self.lu = la.lu_factor(self.S, check_finite=True)
        except (la.LinAlgError, ValueError) as exc:
            raise IntegrationError(f"step matrix cannot be factored: {exc}") from None
        if not np.all(np.isfinite(self.lu[0])) or np.min(np.abs(np.diag(self.lu[0]))) == 0.0:
            raise IntegrationError("step matrix is singular: check the constraints and the mass matrix")
        self._newton = ReducedNewton(self, self._local) if self._local is not None else None

    def _rhs(self, s: np.ndarray, r0: np.ndarray, r1: np.ndarray, f_nl0, f_nl1) -> tuple[np.ndarray, tuple]:
        """Right-hand side of the step system for (columns of) states s."""
        b, h = self.blocks, self.h
        al, be, ga = self.alpha, self.beta, self.gamma
        q, v, a, mu, z, zdot = self._unpack(s)
        qt = q + h * v + h * h * (0.5 - be) * a
        vt = v + h * (1.0 - ga) * a
        zt = z + h * (1.0 - ga) * zdot
        w = 1.0 + al
        rhs1 = (
            w * (b.B @ r1 + f_nl1 - b.C @ vt - b.K @ qt + b.F_z @ zt)
            - al * (b.B @ r0 + f_nl0 - b.C @ v - b.K @ q + b.F_mu @ mu + b.F_z @ z)
        )
        rhs2 = np.concatenate([-(b.G @ qt) / (be * h * h), b.H_r @ r1 - b.H_q @ qt - b.H_z @ zt])
        rhs3 = b.A_z @ zt + b.A_zq @ qt + b.A_zv @ vt + b.B_z @ r1
        return np.concatenate([rhs1, rhs2, rhs3]), (qt, vt, zt)

    def _finish(self, x: np.ndarray, pred: tuple) -> np.ndarray:
        n2, m, n1 = self.sizes
        h, be, ga = self.h, self.beta, self.gamma
        qt, vt, zt = pred
        a1, mu1, zdot1 = x[:n2], x[n2 : n2 + m], x[n2 + m :]
        return np.concatenate([qt + be * h * h * a1, vt + ga * h * a1, a1, mu1, zt + ga * h * zdot1, zdot1])

    def linear_step_matrices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(P, Q0, Q1) with s_{n+1} = P s_n + Q0 r_n + Q1 r_{n+1} (linear models)."""
        if not self.model.is_linear:
            raise IntegrationError("linear_step_matrices needs a model without nonlinear forces")
        dim = self.state.size
        nr = self.model.nr
        cols = []
        for s, r0, r1 in (
            (np.eye(dim), np.zeros((nr, dim)), np.zeros((nr, dim))),
            (np.zeros((dim, nr)), np.eye(nr), np.zeros((nr, nr))),
            (np.zeros((dim, nr)), np.zeros((nr, nr)), np.eye(nr)),
        ):
            rhs, pred = self._rhs(s, r0, r1, 0.0, 0.0)
            x = la.lu_solve(self.lu, rhs)
            cols.append(self._finish(x, pred))
        return cols[0], cols[1], cols[2]

    # ------------------------------------------------------------------ stepping
    def step(self) -> tuple[bool, str]:
        """Advance one step h. Returns (success, message)."""
        if self.status != "running":
            raise RuntimeError(f"{type(self).__name__}.step() called after the integration {self.status}")
        return self._advance(self._r(self.t + self.h))

    def _advance(self, r1: np.ndarray) -> tuple[bool, str]:
        """:meth:`step` with the inputs r_{n+1} given (a run reads them from its grid, one vectorized call)."""
        t1 = self.t + self.h
        s = self.state
        if self.model.is_linear:
            rhs, pred = self._rhs(s, self.r_now, r1, 0.0, 0.0)
            new = self._finish(la.lu_solve(self.lu, rhs), pred)
        else:
            new = self._newton_step(s, t1, r1)
        if not np.all(np.isfinite(new)):
            self.status = "failed"
            return False, f"non-finite state at t = {t1:.6g} s: reduce the time step"
        self.state, self.t, self.r_now = new, t1, r1
        self.stats["steps"] += 1
        return True, ""

    def _newton_step(self, s, t1, r1, tol: float = 1e-10, max_iter: int = 25) -> np.ndarray:
        """The state at t1 from s by Newton's method on the step system with the nonlinear forces.

        Reduced to the forces' coordinates with the factors of S reused
        (:mod:`~flexsim.simulate.integrators.newmark_nonlinear`) where every force has ``dofs`` and
        ``local``; else the full Newton, :meth:`_full_newton_step`. Both stop when the residual is
        below ``tol`` (relative to the iterate and to S) or the correction below ``tol`` (relative).
        """
        if self._newton is None:
            return self._full_newton_step(s, t1, r1, tol, max_iter)
        x, pred, iterations = self._newton.step(s, self.t, t1, self.r_now, r1, tol, max_iter)
        self.stats["newton_iterations"] += iterations
        return self._finish(x, pred)

    def _full_newton_step(self, s, t1, r1, tol: float = 1e-10, max_iter: int = 25) -> np.ndarray:
        """Newton on the whole step system: S minus the forces' Jacobians, solved densely at every iteration."""
        n2, m, n1 = self.sizes
        h, be, ga, al = self.h, self.beta, self.gamma, self.alpha
        q, v, *_ = self._unpack(s)
        f0 = self._nonlinear(self.t, q, v)[0]
        rhs_lin, pred = self._rhs(s, self.r_now, r1, f0, 0.0)
        x = la.lu_solve(self.lu, rhs_lin)
        scale = max(1.0, np.abs(x).max())
        for it in range(max_iter):
            new = self._finish(x, pred)
            q1, v1 = new[:n2], new[n2 : 2 * n2]
            f1, dq, dv = self._nonlinear(t1, q1, v1)
            resid = self.S @ x - rhs_lin
            resid[:n2] -= (1.0 + al) * f1
            self.stats["newton_iterations"] += 1
            if np.abs(resid).max() <= tol * scale * max(1.0, np.abs(self.S).max()):
                return new
            J = self.S.copy()
            J[:n2, :n2] -= (1.0 + al) * (be * h * h * dq + ga * h * dv)
            dx = la.solve(J, resid)
            x = x - dx
            if np.abs(dx).max() <= tol * scale:
                return self._finish(x, pred)
        raise IntegrationError(
            f"Newton iterations did not converge at t = {t1:.6g} s in {max_iter} iterations: reduce the time step"
        )

    def run(
        self,
        t_end: float,
        output_every: int = 1,
        channels: Sequence[str] | None = None,
        keep_states: bool = False,
        progress: ProgressCallback | None = None,
    ) -> Result:
        """Step to ``t_end`` and return the outputs every ``output_every`` steps.

        The Result holds the channels with their units, the coordinates ``q``,
        ``v``, ``mu``, ``z`` in ``states`` when ``keep_states``, and the counters
        (steps, factorizations, Newton iterations, wall time) in ``metadata["stats"]``.

        The number of steps is round((t_end − t)/h); t_end must be reached to
        within 1e-9 h, so choose h dividing the span.
        """
        wall0 = _time.perf_counter()
        span = t_end - self.t
        n_steps = int(round(span / self.h))
        if n_steps < 1 or abs(n_steps * self.h - span) > 1e-6 * self.h:
            raise IntegrationError(
                f"time step {self.h:g} s must divide the span {span:g} s into a whole number (>= 1) of steps"
            )
        names, blocks = self.model.channel_matrix(channels)
        Cs = np.hstack([blocks["q"], blocks["v"], blocks["a"], blocks["mu"], blocks["z"], np.zeros_like(blocks["z"])])
        D = blocks["r"]
        k_out = np.arange(0, n_steps + 1, output_every)
        t_grid = self.t + self.h * np.arange(n_steps + 1)
        R = np.asarray(self.inputs(t_grid), dtype=float).reshape(n_steps + 1, -1)
        # a linear run without kept states computes only the channels' rows Cs s (O(n) per output, not O(n²))
        project = None if keep_states or not self.model.is_linear else Cs
        states = np.empty((k_out.size, self.state.size if project is None else Cs.shape[0]))
        if self.model.is_linear:
            self._run_linear(n_steps, R, output_every, states, progress, project)
        else:
            self._run_general(n_steps, output_every, states, progress, R)
        ok = self.status != "failed"
        if ok:
            self.status = "finished"
        y = (states if project is not None else states @ Cs.T) + R[k_out] @ D.T
        outputs = {name: y[:, i] for i, name in enumerate(names)}
        saved = {}
        if keep_states:
            q, v, a, mu, z, zdot = (states[:, sl] for sl in self._slices())
            saved = {"q": q, "v": v, "mu": mu, "z": z}
        self.stats["wall_time"] = _time.perf_counter() - wall0
        return Result(
            time=t_grid[k_out],
            channels=outputs,
            units={name: self.model.channels[name].unit for name in outputs},
            roles={name: ("input" if name in self.model.inputs else "output") for name in outputs},
            params=dict(self.model.params),
            success=ok,
            message="finished" if ok else self.message,
            metadata={"stats": dict(self.stats)},
            states=saved,
        )

    def _slices(self):
        n2, m, n1 = self.sizes
        i = np.cumsum([0, n2, n2, n2, m, n1, n1])
        return [slice(i[k], i[k + 1]) for k in range(6)]

    def _run_general(self, n_steps, every, states, progress, R) -> None:
        states[0] = self.state
        row = 1
        last = _time.perf_counter()
        for k in range(1, n_steps + 1):
            ok, msg = self._advance(R[k])
            if not ok:
                self.message = msg
                raise IntegrationError(msg)
            if k % every == 0:
                states[row] = self.state
                row += 1
            if progress is not None and _time.perf_counter() - last > 0.5:
                progress(k / n_steps, self.t)
                last = _time.perf_counter()

    message = ""


@register_integrator
class Newmark(NewmarkFamily):
    """Newmark's method; average acceleration (β = 1/4, γ = 1/2) by default.

    Average acceleration is unconditionally stable, second order, and keeps
    the energy of an undamped linear system (Newmark 1959).
    """

    name = "newmark"
    parameters = (
        Parameter("beta", "1", "Newmark's β (Newmark 1959; 1/4: average acceleration)", 0.25, positive=False),
        Parameter("gamma", "1", "Newmark's γ, >= 1/2 (Newmark 1959; 1/2: no numerical damping)", 0.5),
    )

    def __init__(self, model, dt, inputs, q0=None, v0=None, z0=None, t0=0.0, beta: float = 0.25, gamma: float = 0.5):
        if not (gamma >= 0.5 and beta >= 0.0):
            raise IntegrationError(f"newmark needs gamma >= 1/2 and beta >= 0; got beta={beta}, gamma={gamma}")
        self.beta, self.gamma = float(beta), float(gamma)
        self.order = 2 if abs(gamma - 0.5) < 1e-14 else 1
        super().__init__(model, dt, inputs, q0, v0, z0, t0)


@register_integrator
class HHTAlpha(NewmarkFamily):
    """HHT-α with its high-frequency spectral radius ρ∞ in [1/2, 1] as the parameter.

    α = (ρ∞ − 1)/(ρ∞ + 1) ∈ [−1/3, 0], γ = 1/2 − α, β = (1 − α)²/4: second
    order, unconditionally stable, dissipative at high frequency
    (Hilber, Hughes & Taylor 1977). ρ∞ = 1 is average acceleration.
    """

    name = "hht_alpha"
    parameters = (
        Parameter("spectral_radius", "1", "high-frequency spectral radius ρ∞ (Hilber, Hughes & Taylor 1977)", 0.9,
                  bounds=(0.5, 1.0)),
    )

    def __init__(self, model, dt, inputs, q0=None, v0=None, z0=None, t0=0.0, spectral_radius: float = 0.9):
        if not (0.5 <= spectral_radius <= 1.0):
            raise IntegrationError(f"hht_alpha spectral_radius must lie in [0.5, 1]; got {spectral_radius}")
        self.spectral_radius = float(spectral_radius)
        self.alpha = (spectral_radius - 1.0) / (spectral_radius + 1.0)
        self.gamma = 0.5 - self.alpha
        self.beta = 0.25 * (1.0 - self.alpha) ** 2
        super().__init__(model, dt, inputs, q0, v0, z0, t0)
