"""Static equilibrium of an assembled model under constant inputs."""

from __future__ import annotations

import numpy as np
import scipy.linalg as la

from flexsim.errors import IntegrationError
from flexsim.model.form import Model


def static_state(model: Model, r: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Solve K q = F_mu mu + F_z z + B r, G q = 0, 0 = A_z z + A_zq q + A_zmu mu + B_z r.

    Parameters
    ----------
    model
        A linear model (nonlinear forces are ignored).
    r
        Constant inputs, shape (n_r,).

    Returns
    -------
    (q, mu, z)
        Static coordinates, multipliers and first-order states.
    """
    n2, m, n1 = model.n2, model.m, model.n1
    mp = model.m_pos
    b = model.block
    A = np.block(
        [
            [b("K"), -b("F_mu"), -b("F_z")],
            [b("G"), np.zeros((mp, m)), np.zeros((mp, n1))],
            [b("H_q"), b("H_mu"), b("H_z")],
            [-b("A_zq"), -b("A_zmu"), -b("A_z")],
        ]
    )
    rhs = np.concatenate([b("B") @ r, np.zeros(mp), b("H_r") @ r, b("B_z") @ r])
    try:
        x = la.solve(A, rhs)
    except la.LinAlgError:
        raise IntegrationError(
            "the model has no unique static equilibrium (a rigid-body mode or a free integrator state)"
        ) from None
    return x[:n2], x[n2 : n2 + m], x[n2 + m :]


def static_outputs(model: Model, r: np.ndarray) -> dict[str, float]:
    """Output channels in static equilibrium under constant inputs r."""
    q, mu, z = static_state(model, np.asarray(r, dtype=float))
    names, blk = model.channel_matrix()
    y = blk["q"] @ q + blk["mu"] @ mu + blk["z"] @ z + blk["r"] @ r
    return dict(zip(names, y))
