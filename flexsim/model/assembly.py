"""Global matrices of a beam mesh, and selection of its free degrees of freedom.

Node i of the mesh carries the global DOFs 2i (deflection w_i [m]) and 2i+1
(slope w_i' [rad]).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from flexsim.model.elements import beam_mass, beam_stiffness, point_inertia
from flexsim.model.mesh import BeamMesh


def deflection_dof(node: int) -> int:
    """Global index of the deflection DOF of ``node``."""
    return 2 * node


def slope_dof(node: int) -> int:
    """Global index of the slope DOF of ``node``."""
    return 2 * node + 1


def assemble_beam(mesh: BeamMesh, mass_per_length: float, EI: float) -> tuple[sp.csr_matrix, sp.csr_matrix]:
    """Assemble the consistent mass and stiffness matrices of a uniform beam.

    Parameters
    ----------
    mesh
        The beam mesh.
    mass_per_length
        ρ [kg/m].
    EI
        Flexural rigidity [N m²].

    Returns
    -------
    (M, K)
        Sparse matrices of shape (2(N+1), 2(N+1)), banded (bandwidth 3).
    """
    n_el = mesh.elements
    me = beam_mass(mass_per_length, mesh.h)
    ke = beam_stiffness(EI, mesh.h)
    dofs = 2 * np.arange(n_el)[:, None] + np.arange(4)[None, :]
    rows = np.repeat(dofs, 4, axis=1).ravel()
    cols = np.tile(dofs, (1, 4)).ravel()
    n = 2 * (n_el + 1)
    M = sp.coo_matrix((np.tile(me.ravel(), n_el), (rows, cols)), shape=(n, n)).tocsr()
    K = sp.coo_matrix((np.tile(ke.ravel(), n_el), (rows, cols)), shape=(n, n)).tocsr()
    return M, K


def selection(n_total: int, keep: np.ndarray) -> sp.csr_matrix:
    """Matrix S of shape (n_total, len(keep)) with q_full = S q_kept (other DOFs zero)."""
    keep = np.asarray(keep, dtype=int)
    return sp.csr_matrix((np.ones(keep.size), (keep, np.arange(keep.size))), shape=(n_total, keep.size))


def add_point_inertia(M: sp.spmatrix, node: int, mass: float = 0.0, rotary_inertia: float = 0.0) -> sp.csr_matrix:
    """M with a rigid body's point mass [kg] and rotary inertia [kg m²] lumped at ``node``.

    The body sits on the node's deflection DOF (mass) and slope DOF (rotary
    inertia); its centre of mass is at the node.
    """
    inertia = point_inertia(mass, rotary_inertia)
    dofs = [deflection_dof(node), slope_dof(node)]
    M = M.tolil(copy=True)
    for i in range(2):
        M[dofs[i], dofs[i]] += inertia[i, i]
    return M.tocsr()
