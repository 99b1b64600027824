"""Natural frequencies and mode shapes of an assembled model (constraints applied)."""

from __future__ import annotations

import numpy as np
import scipy.linalg as la

from flexsim.linear.statespace import constraint_basis
from flexsim.model.form import Model, _dense

#: An eigenvalue of the Jacobi-scaled stiffness D K D (D = diag(K)^-1/2: unit diagonal, invariant under any
#: scaling of the coordinates, so rotations [rad] and deflections [m] weigh alike) at or below this fraction of
#: the largest is a rigid-body zero. Round-off leaves a rigid mode within a few machine epsilons of 0 (exactly 0
#: for a joint angle that no stiffness holds); the smallest elastic one of n Hermite elements falls as 1/n^4,
#: measured 1.7e4 eps at n = 1024 on the Liu link, so about 1e3 eps at the 2048-element limit (MAX_ELEMENTS).
RIGID_TOLERANCE = 64 * np.finfo(float).eps


def rigid_mode_count(K: np.ndarray) -> int:
    """Number of rigid-body modes of a symmetric stiffness K: the dimension of its null space.

    Decided from K alone, after Jacobi scaling (:data:`RIGID_TOLERANCE`), never from the size of the
    eigenvalues ω² of K φ = ω² M φ: a heavy hub (Liu 2016, ε = I_h/(ρℓ³) large) makes a true mode of
    ω² ≈ 3EI/(ℓ I_h) many decades below the highest one of a fine mesh, and it is not rigid.

    Parameters
    ----------
    K
        Stiffness on the constraint null space, shape (n, n), symmetric positive semi-definite.

    Returns
    -------
    int
    """
    if K.size == 0:
        return 0
    d = np.sqrt(np.abs(np.diag(K)))
    d[d == 0] = 1.0  # a coordinate without stiffness: its row and column are zero already
    scaled = np.linalg.eigvalsh(K / d[:, None] / d[None, :])
    return int(np.count_nonzero(np.abs(scaled) <= RIGID_TOLERANCE * max(1.0, np.abs(scaled).max())))


def natural_frequencies(model: Model, count: int | None = None, include_rigid: bool = False):
    """Undamped natural frequencies [rad/s] of the constrained second-order model.

    Solves K φ = ω² M φ on the null space of the constraints (first-order
    states and damping ignored). The rigid-body modes are the null space of K
    (:func:`rigid_mode_count`): their ω² are set to 0, whatever round-off made of them.

    Parameters
    ----------
    model
        The assembled model (M, K symmetric).
    count
        How many of the lowest frequencies to return (all when None).
    include_rigid
        Keep zero-frequency (rigid-body) modes; by default they are dropped.

    Returns
    -------
    (omega, shapes)
        omega shape (k,) [rad/s] ascending; shapes (n2, k), mass-normalized.
    """
    # the SVD basis: the lowest frequencies of fine meshes are round-off sensitive (1e-8 at 256 elements),
    # and the frequency studies (flexsim converge, Rayleigh-Ritz bounds from above) are made with it
    Z = constraint_basis(model.block("G"), select=False)
    M = Z.T @ _dense(model.M) @ Z
    K = Z.T @ _dense(model.K) @ Z
    M = 0.5 * (M + M.T)
    K = 0.5 * (K + K.T)
    w2, phi = la.eigh(K, M)
    rigid = rigid_mode_count(K)  # the lowest `rigid` of w2 are the rigid zeros (the others are > 0)
    w2[:rigid] = 0.0
    omega = np.sqrt(np.clip(w2, 0.0, None))
    if not include_rigid:
        # an elastic ω² that round-off left <= 0 cannot be resolved in double precision: dropped with the rigid ones
        keep = np.arange(omega.size) >= rigid
        keep &= w2 > 0
        omega, phi = omega[keep], phi[:, keep]
    if count is not None:
        omega, phi = omega[:count], phi[:, :count]
    return omega, Z @ phi
