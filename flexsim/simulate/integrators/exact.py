"""The exact integrator of a linear model: its first-order-hold discretization at the step, stepped mode by mode.

The model (plant, effects, a closed linear loop with its algebraic rows and
controller states) is brought to x' = A x + B r, y = C x + D r by the one
builder :func:`flexsim.linear.statespace.state_space`. Over each step the
input is interpolated by the polynomial of degree d through r at the d + 1
equispaced points t_k + c_i h (c_i = i/d: d = 1 is the first-order hold of
the replays, Franklin, Powell & Workman, *Digital Control of Dynamic
Systems*, 3rd ed., 1998, ch. 6; the default d = 3 samples two inner points),
r(t_k + θh) = Σ_j u_j θ^j, and the state is propagated exactly: for
A = V diag(λ) V⁻¹ and z = λ h, mode by mode

    ξ_{k+1} = e^z ξ_k + Σ_j h j! φ_{j+1}(z) b u_j,   b = V⁻¹ B,
    φ_1(z) = (e^z − 1)/z,   φ_{j+1}(z) = (φ_j(z) − 1/j!)/z

(the φ-functions of exponential integrators, Hochbruck & Ostermann, Acta
Numerica 19, 2010, 209-286). So there is no time-step error for inputs
polynomial of degree d over each step, and an O(h^{d+1}) error of the
interpolation for smooth ones (``order``).
The states are scaled to energy coordinates and balanced before the
eigen-decomposition (:mod:`flexsim.simulate.integrators.modal`); a model
without energy coordinates (a closed loop, a rigid-body mode) or with
ill-conditioned eigenvectors is stepped with the dense transition matrices of
:func:`flexsim.linear.discretize.phi_inputs` in blocks of steps
(:mod:`flexsim.simulate.integrators.blocks`), n²/L per step.
"""

from __future__ import annotations

import functools
import math
import time as _time
from typing import Sequence

import numpy as np
import scipy.linalg as la

from flexsim.errors import FlexsimError, IntegrationError
from flexsim.linear.discretize import phi_inputs
from flexsim.linear.statespace import state_space
from flexsim.model.form import Model
from flexsim.result import Result
from flexsim.simulate.integrators.base import InputFunction, initial_coordinates, register_integrator
from flexsim.simulate.integrators.blocks import block_recurrence
from flexsim.simulate.integrators.modal import ModalRecurrence, energy_coordinates, scaled_eigen

#: |z| below which the φ-functions are summed as series (their recursion cancels)
_SERIES = 1.0
#: terms of the series there: the first left out is below 1/30! < 1e-32 of φ_j
_TERMS = 30


def phi_functions(z: np.ndarray, count: int) -> list[np.ndarray]:
    """φ_1(z), ..., φ_count(z) (module docstring), complex, accurate to round-off for every z.

    For |z| < 1 the Taylor series φ_count(z) = Σ_m z^m/(m + count)! by Horner's rule (30 terms, remainder
    < 1e-32), then downward in j by φ_j(z) = 1/j! + z φ_{j+1}(z): a product with |z| < 1 added to a
    positive constant, so no cancellation (the upward recursion of large z divides by z instead).
    """
    z = np.asarray(z, dtype=complex)
    small = np.abs(z) < _SERIES
    zs = np.where(small, 1.0, z)
    phis = [np.expm1(zs) / zs]
    fact = 1.0
    for j in range(1, count):
        fact *= j
        phis.append((phis[-1] - 1.0 / fact) / zs)
    if np.any(small):
        zz = z[small]
        series = np.full_like(zz, 1.0 / math.factorial(count + _TERMS - 1))
        for m in range(_TERMS - 2, -1, -1):   # Σ_m z^m/(m + count)!, innermost term first
            series = series * zz + 1.0 / math.factorial(m + count)
        phis[count - 1][small] = series
        for j in range(count - 1, 0, -1):
            series = 1.0 / math.factorial(j) + zz * series
            phis[j - 1][small] = series
    return phis


@functools.lru_cache(maxsize=None)
def node_weights(degree: int) -> np.ndarray:
    """W with u_j = Σ_i W[j, i] r(t_k + c_i h), c_i = i/degree: inverse of the Vandermonde matrix c_i^j
    (a constant of the degree, computed once; read-only)."""
    c = np.linspace(0.0, 1.0, degree + 1)
    W = la.inv(np.vander(c, increasing=True))
    W.setflags(write=False)
    return W


@register_integrator
class Exact:
    """Exact stepping of a linear model under a first-order input hold (module docstring).

    Parameters
    ----------
    model
        A linear model (no nonlinear forces).
    dt
        Step h [s], > 0: the inputs are sampled every h (and at inner points) and interpolated.
    inputs
        r(t): for times of shape (k,), returns shape (k, n_r).
    q0, v0, z0
        Initial coordinates (satisfying the constraints), rates and first-order states (zeros when None).
    t0
        Initial time [s].
    input_degree
        Degree d of the input's interpolation over a step (0: zero-order hold on r(t_k); 1: first-order
        hold; 3: cubic through four equispaced samples, the default).
    """

    name = "exact"
    #: order in h of the error of the cubic interpolation of smooth inputs (none for cubic inputs)
    order = 4
    parameters = ()

    def __init__(self, model: Model, dt: float, inputs: InputFunction, q0=None, v0=None, z0=None,
                 t0: float = 0.0, input_degree: int = 3) -> None:
        if input_degree not in (0, 1, 2, 3):
            raise IntegrationError(f"exact input_degree must be 0, 1, 2 or 3; got {input_degree!r}")
        self.degree = int(input_degree)
        self.order = self.degree + 1
        if not (dt > 0 and np.isfinite(dt)):
            raise IntegrationError(f"time step must be a positive finite number [s]; got {dt!r}")
        if not model.is_linear:
            raise IntegrationError("the exact integrator needs a linear model (no nonlinear forces such as friction); "
                                   "use solver.integrator = \"newmark\"")
        self.model, self.h, self.inputs, self.t = model, float(dt), inputs, float(t0)
        self.status, self.message = "running", ""
        try:
            self.ss = state_space(model)
        except FlexsimError as exc:
            raise IntegrationError(str(exc)) from None
        n2, n1 = model.n2, model.n1
        q, v, z = initial_coordinates(n2, n1, q0, v0, z0)
        self.x = self.ss.state(q, v, z)
        self.r_now = np.asarray(inputs(np.array([self.t])), dtype=float).reshape(1, -1)[0]
        self.stats = {"steps": 0, "factorizations": 0, "newton_iterations": 0}
        self._dense = None
        wall0 = _time.perf_counter()
        self.recurrence = self._diagonalize()
        if self.recurrence is None:
            self.transition()   # the dense transition matrices (one matrix exponential) belong to the set-up
        self.stats["setup_time"] = _time.perf_counter() - wall0
        self.stats["linear_path"] = "modal" if self.recurrence is not None else "blocks"

    def _diagonalize(self):
        """(ModalRecurrence, T, Tinv) in scaled coordinates ξ = Tinv x, or None (no energy coordinates, or
        ill-conditioned eigenvectors: as for Newmark, :meth:`NewmarkFamily._modal`)."""
        ss, b = self.ss, self.model.block
        Z, n1 = ss.Z, ss.n1
        energy = energy_coordinates(Z.T @ b("M") @ Z, Z.T @ b("K") @ Z, n1)
        if energy is None:
            return None
        lam, V, T, Tinv = scaled_eigen(ss.A, *energy)
        z = lam * self.h
        g = self._node_gains(phi_functions(z, self.degree + 1))
        Bs = Tinv @ ss.B
        zero = np.zeros(lam.size)
        g1 = g[-1] if self.degree else zero
        inner = [(Bs, gi) for gi in g[1:-1]]
        rec = ModalRecurrence.from_eig(lam, V, Bs, Bs, g0=g[0], g1=g1, step=np.exp(z), inner=inner)
        self.stats["factorizations"] += 1
        return None if rec is None else (rec, T, Tinv)

    def _node_gains(self, gamma: list) -> list:
        """Gains of the samples r(t_k + c_i h): Σ_j Γ_j W[j, i], with Γ_j = h j! φ_{j+1} (scalars or matrices)."""
        W = node_weights(self.degree)
        if gamma and np.ndim(gamma[0]) == 1:   # modal: scalars per mode, Γ_j = h j! φ_{j+1}(z)
            gamma = [self.h * math.factorial(j) * p for j, p in enumerate(gamma)]
        return [sum(W[j, i] * gamma[j] for j in range(self.degree + 1)) for i in range(self.degree + 1)]

    def transition(self) -> tuple[np.ndarray, list]:
        """(Phi, [N_i]) with x_{k+1} = Phi x_k + Σ_i N_i r(t_k + c_i h) (dense, :func:`phi_inputs`)."""
        if self._dense is None:
            Phi, gamma = phi_inputs(self.ss.A, self.ss.B, self.h, self.degree)
            self._dense = (Phi, self._node_gains(gamma))
        return self._dense

    def _samples(self, t: np.ndarray) -> list:
        """Inputs at the inner points t + c_i h, 0 < c_i < 1, each shape (len(t), nr)."""
        c = np.linspace(0.0, 1.0, self.degree + 1)[1:-1]
        nr = self.model.nr
        return [np.asarray(self.inputs(t + ci * self.h), dtype=float).reshape(t.size, nr) for ci in c]

    def step(self) -> tuple[bool, str]:
        """Advance one step h (dense transition). Returns (success, message)."""
        if self.status != "running":
            raise RuntimeError(f"{type(self).__name__}.step() called after the integration {self.status}")
        Phi, N = self.transition()
        t1 = self.t + self.h
        r1 = np.asarray(self.inputs(np.array([t1])), dtype=float).reshape(1, -1)[0]
        x = Phi @ self.x + N[0] @ self.r_now
        for Ni, ri in zip(N[1:-1], self._samples(np.array([self.t]))):
            x = x + Ni @ ri[0]
        if self.degree:
            x = x + N[-1] @ r1
        if not np.all(np.isfinite(x)):
            self.status = "failed"
            return False, f"non-finite state at t = {t1:.6g} s: the model grows without bound"
        self.x, self.t, self.r_now = x, t1, r1
        self.stats["steps"] += 1
        return True, ""

    def run(self, t_end: float, output_every: int = 1, channels: Sequence[str] | None = None,
            keep_states: bool = False, progress=None) -> Result:
        """Step to ``t_end``, outputs every ``output_every`` steps; as :meth:`NewmarkFamily.run`."""
        wall0 = _time.perf_counter()
        span = t_end - self.t
        n_steps = int(round(span / self.h))
        if n_steps < 1 or abs(n_steps * self.h - span) > 1e-6 * self.h:
            raise IntegrationError(
                f"time step {self.h:g} s must divide the span {span:g} s into a whole number (>= 1) of steps")
        names = list(self.ss.outputs) if channels is None else list(channels)
        unknown = [n for n in names if n not in self.ss.outputs]
        if unknown:
            raise IntegrationError(f"model has no channel {unknown[0]!r}; its channels are {sorted(self.ss.outputs)}")
        rows = [self.ss.outputs.index(n) for n in names]
        k_out = np.arange(0, n_steps + 1, output_every)
        t_grid = self.t + self.h * np.arange(n_steps + 1)
        R = np.asarray(self.inputs(t_grid), dtype=float).reshape(n_steps + 1, -1)
        wall1 = _time.perf_counter()
        if self.recurrence is not None:
            rec, T, Tinv = self.recurrence
            # without kept states only the channels' rows are formed (O(n) per output)
            out = None if keep_states else self.ss.C[rows] @ T
            try:
                report = None if progress is None else (lambda f: progress(f, t_grid[0] + f * span))
                X, x = rec.run(Tinv @ self.x, R, output_every, self._samples(t_grid[:-1]), out=out, progress=report)
            except FloatingPointError:
                X = None
            if X is not None:
                X, x = (X if out is not None else X @ T.T), T @ x
        else:
            out = None if keep_states else self.ss.C[rows]
            try:
                X, x = self._run_dense(n_steps, R, output_every, progress, out)
            except FloatingPointError:
                X = None
        if X is None or not np.all(np.isfinite(X)):
            self.status = "failed"
            self.message = "non-finite state: the model grows without bound"
            raise IntegrationError(self.message)
        self.stats["stepping_time"] = _time.perf_counter() - wall1
        self.x, self.t, self.r_now = x, self.t + n_steps * self.h, R[-1]
        self.stats["steps"] += n_steps
        self.status = "finished"
        Rk = R[k_out]
        y = (X if out is not None else X @ self.ss.C[rows].T) + Rk @ self.ss.D[rows].T
        saved = {}
        if keep_states:
            npp = self.ss.Z.shape[1]
            saved = {"q": X[:, :npp] @ self.ss.Z.T, "v": X[:, npp : 2 * npp] @ self.ss.Z.T,
                     "mu": X @ self.ss.mu_x.T + Rk @ self.ss.mu_r.T, "z": X[:, 2 * npp :]}
        self.stats["wall_time"] = _time.perf_counter() - wall0
        return Result(
            time=t_grid[k_out],
            channels={name: y[:, i] for i, name in enumerate(names)},
            units={name: self.model.channels[name].unit for name in names},
            roles={name: ("input" if name in self.model.inputs else "output") for name in names},
            params=dict(self.model.params), success=True, message="finished",
            metadata={"stats": dict(self.stats)}, states=saved,
        )

    def _run_dense(self, n_steps, R, every, progress, out=None):
        """The dense transition in blocks of steps (:mod:`~flexsim.simulate.integrators.blocks`): n²/L per step.

        Returns the outputs ``out`` @ x (or the states when ``out`` is None) at the output steps, and the last state.
        """
        Phi, N = self.transition()
        inputs = [R[:-1], *self._samples(self.t + self.h * np.arange(n_steps))] + ([R[1:]] if self.degree else [])
        Q = np.hstack(N if self.degree else N[:1])
        C = np.eye(Phi.shape[0]) if out is None else out
        t0, span = self.t, n_steps * self.h
        report = None if progress is None else (lambda f: progress(f, t0 + f * span))
        X, x = block_recurrence(Phi, Q, np.hstack(inputs), self.x, C, every, progress=report)
        return X, x
