"""Hermite beam elements: exactness where theory says so."""

import numpy as np
import pytest
import scipy.sparse.linalg as spla

from flexsim.assembly import assemble_beam
from flexsim.elements import beam_mass, beam_stiffness, point_inertia
from flexsim.mesh import BeamMesh


def test_element_matrices_are_symmetric_and_rigid_modes_are_free():
    k = beam_stiffness(2.0, 0.3)
    m = beam_mass(0.5, 0.3)
    np.testing.assert_allclose(k, k.T, rtol=0, atol=0)
    np.testing.assert_allclose(m, m.T, rtol=0, atol=0)
    # translation and rotation about node 1 carry no strain energy (round-off)
    for rigid in (np.array([1.0, 0.0, 1.0, 0.0]), np.array([0.0, 1.0, 0.3, 1.0])):
        assert np.abs(k @ rigid).max() <= 1e-12 * np.abs(k).max()
    # the mass of the element is recovered by a unit translation
    t = np.array([1.0, 0.0, 1.0, 0.0])
    assert t @ m @ t == pytest.approx(0.5 * 0.3, rel=1e-14)


@pytest.mark.parametrize("elements", [1, 3, 8], ids=lambda n: f"N={n}")
def test_cantilever_tip_load_is_exact_at_nodes(elements):
    # cubic Hermite elements reproduce the cubic static deflection exactly:
    # w(x) = P x^2 (3L - x) / (6 EI) under a tip force P (round-off tolerance)
    L, EI, P = 1.3, 2.5, 0.7
    mesh = BeamMesh(L, elements)
    _, K = assemble_beam(mesh, 1.0, EI)
    free = np.arange(2, K.shape[0])
    f = np.zeros(K.shape[0])
    f[2 * elements] = P
    q = spla.spsolve(K[free][:, free].tocsc(), f[free])
    x = mesh.nodes[1:]
    exact_w = P * x**2 * (3 * L - x) / (6 * EI)
    exact_slope = P * x * (2 * L - x) / (2 * EI)
    np.testing.assert_allclose(q[0::2], exact_w, rtol=1e-12, atol=0)
    np.testing.assert_allclose(q[1::2], exact_slope, rtol=1e-12, atol=0)


def test_point_inertia_rejects_negative():
    with pytest.raises(ValueError, match=">= 0"):
        point_inertia(-1.0, 0.0)


def test_mesh_validation_and_refinement():
    with pytest.raises(ValueError, match="positive"):
        BeamMesh(-1.0, 4)
    with pytest.raises(ValueError, match="whole number"):
        BeamMesh(1.0, 0)
    assert BeamMesh(1.0, 4).refined().h == pytest.approx(0.125, rel=1e-15)
