"""A constant linear recurrence x_{k+1} = P x_k + Q0 r_k + Q1 r_{k+1} stepped in modal coordinates, O(n) per step.

With P = V diag(λ) V⁻¹ (one eigen-decomposition) the recurrence splits into
scalar ones, ξ_{k+1} = λ ξ_k + w_k with w_k = V⁻¹ (Q0 r_k + Q1 r_{k+1}). Only
the states at the outputs (every e steps) are formed: over an output interval
ξ_{k+e} = λ^e ξ_k + Σ_{i<e} λ^(e-1-i) w_{k+i}, the sums of all intervals one
matrix product of the inputs, and each mode's recurrence from output to output
a first-order recursion run in compiled code (:func:`_filter_modes`, numba),
so no Python loop runs per step, per output or per mode. P is real: its
complex eigenvalues come in conjugate pairs with conjugate eigenvectors
(LAPACK ``dgeev``), and a pair contributes 2 Re(v ξ) to x; only one mode of
each pair is stepped, so the states stay real and the work is that of the
real 2×2 blocks.

The recurrence is the same map as the dense product P x_k (the same numbers
in exact arithmetic); in floating point the change of basis costs about
cond(V) units of round-off, so :meth:`ModalRecurrence.of` declines (returns
None) when V is ill-conditioned, e.g. for the Jordan block of a rigid-body
mode, and the caller steps in blocks instead (:mod:`flexsim.simulate.integrators.blocks`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import scipy.linalg as la
from numba import njit

#: largest cond(V) accepted: the closed Liu loop (cond 2.5e6 at 32 elements after balancing) moved its
#: control input by 7e-7 of its peak against the dense product, the open loop (cond 1e2) by 7e-10 at most
MAX_CONDITION = 1e4
#: modal states held per block of modes (modes x outputs): 2^16 complex numbers, 1 MB (measured at 256 elements,
#: 512 modes, 2000 outputs, load 6: stepping 0.070-0.073 s for 2^14 to 2^18, 0.079 s for 2^13, 0.134 s for 2^11)
MODE_BLOCK_VALUES = 2**16


@dataclass(frozen=True)
class ModalRecurrence:
    """The recurrence x_{k+1} = V Λ V⁻¹ x_k + V (W0 r_k + W1 r_{k+1}) on one mode of each conjugate pair.

    Attributes
    ----------
    lam
        Eigenvalues stepped (real ones and the upper one of each pair), shape (k,).
    V
        Their eigenvectors, shape (nx, k); ``weight`` is 1 (real) or 2 (pair).
    Vinv
        The matching rows of V⁻¹, shape (k, nx).
    W0, W1
        Modal input matrices, shape (k, nr).
    weight
        1 for a real mode, 2 for a conjugate pair, shape (k,).
    W_inner
        Modal input matrices of inputs sampled inside the step (at t_k + c h, 0 < c < 1), each (k, nr).
    condition
        cond(V) of the full eigenvector matrix (1-norm).
    """

    lam: np.ndarray
    V: np.ndarray
    Vinv: np.ndarray
    W0: np.ndarray
    W1: np.ndarray
    weight: np.ndarray
    condition: float
    W_inner: tuple = ()

    @property
    def spectral_radius(self) -> float:
        return float(np.max(np.abs(self.lam))) if self.lam.size else 0.0

    @classmethod
    def of(cls, P: np.ndarray, Q0: np.ndarray, Q1: np.ndarray, max_condition: float = MAX_CONDITION):
        """Diagonalize P; None when its eigenvectors are too ill-conditioned (cond(V) > ``max_condition``)."""
        lam, V = la.eig(P)
        return cls.from_eig(lam, V, Q0, Q1, max_condition=max_condition)

    @classmethod
    def from_eig(cls, lam, V, Q0, Q1, g0=None, g1=None, step=None, inner=(), max_condition: float = MAX_CONDITION):
        """From eigenpairs (lam, V) of a real matrix (conjugate pairs adjacent, as ``dgeev`` returns them).

        ``g0``, ``g1`` (shape (nx,), optional) scale the modal inputs mode by mode,
        w_k = g0 (V⁻¹ Q0) r_k + g1 (V⁻¹ Q1) r_{k+1}, and ``step`` (shape (nx,)) replaces
        the eigenvalues as the factors of the recurrence: the exact discretization of
        x' = A x + B r (:mod:`flexsim.simulate.integrators.exact`) passes the eigenpairs
        of A, Q0 = Q1 = B, its hold weights and step = exp(lam h). ``inner`` are pairs
        (Q, g) of inputs sampled inside the step, entering as g (V⁻¹ Q) r(t_k + c h).
        """
        if lam.size == 0:
            e = np.zeros(0)
            return cls(e.astype(complex), np.zeros((0, 0), complex), np.zeros((0, 0), complex),
                       np.zeros((0, Q0.shape[1]), complex), np.zeros((0, Q0.shape[1]), complex), e, 1.0)
        try:
            Vinv = la.inv(V)
        except la.LinAlgError:
            return None
        # 1-norm condition number: O(n²) once V⁻¹ is known (the SVD of cond() would cost as much as eig)
        condition = float(np.abs(V).sum(axis=0).max() * np.abs(Vinv).sum(axis=0).max())
        if not np.isfinite(condition) or condition > max_condition:
            return None
        keep = lam.imag >= 0
        # a pair must be exactly conjugate (dgeev guarantees it); otherwise decline
        upper = np.flatnonzero(lam.imag > 0)
        if upper.size and (np.any(upper + 1 >= lam.size) or not np.array_equal(lam[upper + 1], np.conj(lam[upper]))):
            return None
        W0, W1 = Vinv @ Q0, Vinv @ Q1
        if g0 is not None:
            W0, W1 = g0[:, None] * W0, g1[:, None] * W1
        weight = np.where(lam.imag > 0, 2.0, 1.0)[keep]
        factors = lam if step is None else np.asarray(step, dtype=complex)
        W_inner = tuple((g[:, None] * (Vinv @ Q))[keep] for Q, g in inner)
        return cls(factors[keep], V[:, keep], Vinv[keep], W0[keep], W1[keep], weight, condition, W_inner)

    def run(self, x0: np.ndarray, R: np.ndarray, every: int, inner=(), out=None,
            progress=None) -> tuple[np.ndarray, np.ndarray]:
        """States x_k at k = 0, every, 2 every, ... for inputs r_k = R[k], k = 0..n, and the last state x_n.

        ``inner`` holds the inputs inside the steps, one array of shape (n, nr) per
        matrix of ``W_inner``. With ``out`` (shape (p, nx)) the first array holds
        out @ x_k instead, shape (n // every + 1, p): O(p k) per output, not O(nx k).
        ``progress`` is called with the fraction of the work done (modes stepped), about twice a second.

        The recurrence is stepped from output to output (e = ``every`` steps at a
        time): ξ_{k+e} = λ^e ξ_k + Σ_{i<e} λ^{e-1-i} w_{k+i}, the inner sum one
        matrix product of the e steps' inputs for all outputs at once; the same map
        as e single steps (the same terms, associated differently), and only the
        states at the outputs are formed.

        Returns shapes (n // every + 1, nx) and (nx,). Raises FloatingPointError when a
        state is not finite (a growing mode).
        """
        n = R.shape[0] - 1
        every = int(every)
        n_out = n // every + 1
        k = self.lam.size
        # all inputs of a step side by side, (r_k, r_{k+1}, inner samples): u_k = U[k], w_k = W u_k
        W = np.hstack([self.W0, self.W1, *self.W_inner[: len(inner)]])
        U = np.hstack([R[:-1], R[1:], *inner])
        ncol = W.shape[1]
        powers = np.empty((every + 1, k), dtype=complex)   # λ^i by repeated products, i = 0..e
        powers[0] = 1.0
        for i in range(every):
            powers[i + 1] = powers[i] * self.lam
        mu = powers[every]
        # the e steps of an output interval in one row: step i of the interval enters through λ^(e-1-i) W
        W_interval = (powers[every - 1 :: -1][:, :, None] * W[None, :, :]).transpose(1, 0, 2).reshape(k, every * ncol)
        rows = U[: (n_out - 1) * every].reshape(n_out - 1, every * ncol)
        Vout = self.V if out is None else out @ self.V
        Y = np.zeros((Vout.shape[0], n_out))
        state = self.Vinv @ x0.astype(complex)
        last_report = time.perf_counter()
        # a block of modes at a time, all outputs: its inputs are formed, filtered while in the cache, and summed
        # into the outputs, so no (modes x outputs) array is held and each mode is one filter call
        block = int(max(1, MODE_BLOCK_VALUES // max(n_out, 1)))
        for j0 in range(0, k, block):
            j1 = min(k, j0 + block)
            Wb = W_interval[j0:j1]
            drive = Wb.real @ rows.T + 1j * (Wb.imag @ rows.T)   # (modes of the block, outputs 1..)
            xi = _filter_modes(np.ascontiguousarray(mu[j0:j1]), np.ascontiguousarray(drive),
                               np.ascontiguousarray(state[j0:j1]))
            state[j0:j1] = xi[:, -1]
            if not np.all(np.isfinite(state[j0:j1])):
                raise FloatingPointError(f"non-finite state by step {(n_out - 1) * every}")
            Y += (Vout[:, j0:j1] @ (xi * self.weight[j0:j1, None])).real
            if progress is not None and time.perf_counter() - last_report > 0.5:
                progress(j1 / k)
                last_report = time.perf_counter()
        # the steps after the last output (fewer than e): the same sum over the tail's t steps
        tail = n - (n_out - 1) * every
        if tail:
            u = U[n - tail :].reshape(tail * ncol)
            W_tail = (powers[tail - 1 :: -1][:, :, None] * W[None, :, :]).transpose(1, 0, 2).reshape(k, tail * ncol)
            state = powers[tail] * state + W_tail @ u
            if not np.all(np.isfinite(state)):
                raise FloatingPointError(f"non-finite state at step {n}")
        return Y.T, ((state * self.weight) @ self.V.T).real


@njit(cache=True)
def _filter_modes(mu, drive, state):
    """ξ[j, 0] = state[j], ξ[j, i + 1] = mu[j] ξ[j, i] + drive[j, i]: each mode's recursion over the outputs, mode-major
    (each row streams through the cache), shape (modes, outputs)."""
    k, n = drive.shape
    xi = np.empty((k, n + 1), dtype=np.complex128)
    for j in range(k):
        x = state[j]
        m = mu[j]
        xi[j, 0] = x
        for i in range(n):
            x = m * x + drive[j, i]
            xi[j, i + 1] = x
    return xi


def compile_kernel() -> None:
    """Compile (and cache on disk) :func:`_filter_modes` on the argument types :meth:`ModalRecurrence.run` passes;
    ``make venv`` runs it once."""
    c = np.complex128
    _filter_modes(np.zeros(1, c), np.zeros((1, 1), c), np.zeros(1, c))


def energy_coordinates(Mr: np.ndarray, Kr: np.ndarray, n1: int) -> tuple[np.ndarray, np.ndarray] | None:
    """(S, S⁻¹) of the energy coordinates (p̃, ṽ, z) = S (p, p', z): p̃ = U_K p, ṽ = U_M p', K = U_Kᵀ U_K.

    In these coordinates the free vibration of an undamped model is a rotation
    (|ξ|² is twice its energy), so its modal basis is orthonormal, cond(V) = 1.
    None when M or K is not symmetric positive definite (a rigid-body mode, a
    closed loop): then there is no energy norm to make the modes orthogonal.
    """
    if not (_symmetric(Mr) and _symmetric(Kr)):
        return None
    n = Kr.shape[0]
    S = np.zeros((2 * n + n1, 2 * n + n1))
    try:
        S[:n, :n] = la.cholesky(Kr)
        S[n : 2 * n, n : 2 * n] = la.cholesky(Mr)
    except la.LinAlgError:
        return None
    S[2 * n :, 2 * n :] = np.eye(n1)
    return S, la.solve_triangular(S, np.eye(S.shape[0]))


def scaled_eigen(X: np.ndarray, to: np.ndarray, back: np.ndarray):
    """(λ, V, T, T⁻¹): X = T V diag(λ) V⁻¹ T⁻¹, T = back D, T⁻¹ = D⁻¹ to, D the balancing of to X back.

    The one modal set-up of the Newmark step map and of the exact integrator: X is
    brought to the coordinates y = ``to`` x, x = ``back`` y (the energy coordinates
    of :func:`energy_coordinates`, with the constraint basis), balanced by powers of
    two (LAPACK ``dgebal``, :func:`balanced`) and diagonalized once (``dgeev``).
    """
    Xs = to @ X @ back
    d = balanced(Xs)   # D⁻¹ Xs D, D = diag(d)
    lam, V = la.eig(Xs * d[None, :] / d[:, None])
    return lam, V, back * d[None, :], to / d[:, None]


def balanced(P: np.ndarray) -> np.ndarray:
    """The diagonal d of the balancing D⁻¹ P D, D = diag(d) (LAPACK ``dgebal``, no permutation)."""
    return la.matrix_balance(P, permute=False, separate=True)[1][0]


def _symmetric(a: np.ndarray) -> bool:
    scale = np.abs(a).max() if a.size else 0.0
    return bool(np.abs(a - a.T).max(initial=0.0) <= 1e-12 * max(scale, 1e-300))
