"""Natural frequencies and mode shapes of an assembled model (constraints applied)."""

from __future__ import annotations

import numpy as np
import scipy.linalg as la

from flexsim.linear.statespace import constraint_basis
from flexsim.model.form import Model, _dense


def natural_frequencies(model: Model, count: int | None = None, include_rigid: bool = False):
    """Undamped natural frequencies [rad/s] of the constrained second-order model.

    Solves K φ = ω² M φ on the null space of the constraints (first-order
    states and damping ignored).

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
    w2 = np.where(np.abs(w2) < 1e-9 * max(1.0, np.abs(w2).max()), 0.0, w2)
    omega = np.sqrt(np.clip(w2, 0.0, None))
    if not include_rigid:
        keep = omega > 0
        omega, phi = omega[keep], phi[:, keep]
    if count is not None:
        omega, phi = omega[:count], phi[:, :count]
    return omega, Z @ phi
