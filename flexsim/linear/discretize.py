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
