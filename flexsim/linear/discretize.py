"""Exact discretization of x' = A x + B u over one step, for a zero-order or a first-order (linear) input hold.

One matrix exponential of an augmented matrix gives the state transition and
the input matrices, as python-control's ``sample`` (``c2d``) does for ZOH and
FOH (Franklin, Powell & Workman, *Digital Control of Dynamic Systems*, 3rd
ed., 1998, ch. 6, the triangle-hold equivalent; Van Loan, "Computing
integrals involving the matrix exponential", IEEE TAC 23, 1978): with the
step h,

    expm(h [[A, B, 0], [0, 0, I], [0, 0, 0]]) = [[Phi, Ga, Gb], [0, I, I], [0, 0, I]]
    x_{k+1} = Phi x_k + (Ga - Gb) u_k + Gb u_{k+1}          (first-order hold)
    expm(h [[A, B], [0, 0]]) = [[Phi, G], [0, I]],  x_{k+1} = Phi x_k + G u_k   (zero-order hold)

so a linear model driven by a held input is stepped with no time-step error.
:func:`phi_inputs` extends this to an input that is a polynomial in the step
(the chain of integrators of the augmented matrix carries its powers).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as la

from flexsim.errors import FlexsimError

#: the input holds between samples (measurement.md ``input_hold``)
HOLDS = ("linear", "zero_order")


def discretize(A: np.ndarray, B: np.ndarray, h: float, hold: str = "linear") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact discretization of x' = A x + B u over one step h.

    Returns (Phi, G0, G1) with x_{k+1} = Phi x_k + G0 u_k + G1 u_{k+1}: for
    ``hold="linear"`` the input is the straight line between u_k and u_{k+1}
    (first-order hold), for ``"zero_order"`` it is u_k (then G1 = 0).

    Raises
    ------
    FlexsimError
        ``hold`` is not one of :data:`HOLDS`.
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


def phi_inputs(A: np.ndarray, B: np.ndarray, h: float, degree: int) -> tuple[np.ndarray, list[np.ndarray]]:
    """Phi = e^{hA} and Γ_j = h j! φ_{j+1}(hA) B, j = 0..degree, from one matrix exponential.

    For an input polynomial over the step, u(t_k + θh) = Σ_j u_j θ^j (θ in [0, 1]),
    x_{k+1} = Phi x_k + Σ_j Γ_j u_j exactly: Γ_j = ∫_0^h e^{A(h−s)} B (s/h)^j ds
    (Van Loan 1978, with the states θ^j/j! of a chain of integrators; the
    φ-functions of Hochbruck & Ostermann, Acta Numerica 19, 2010).
    """
    nx, nu = B.shape
    nb = degree + 1
    size = nx + nb * nu
    aug = np.zeros((size, size))
    aug[:nx, :nx] = A * h
    aug[:nx, nx : nx + nu] = B * h
    for j in range(degree):   # d/dθ (θ^{j+1}/(j+1)!) = θ^j/j!: block j+1 feeds block j
        aug[nx + j * nu : nx + (j + 1) * nu, nx + (j + 1) * nu : nx + (j + 2) * nu] = np.eye(nu)
    E = la.expm(aug)
    # the state driven by the block of θ^j/j! gives h φ_{j+1}(hA) B; times j! for the power θ^j
    fact = np.cumprod([1.0] + list(range(1, nb)))
    return E[:nx, :nx], [E[:nx, nx + j * nu : nx + (j + 1) * nu] * fact[j] for j in range(nb)]
