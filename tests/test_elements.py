"""Hermite beam elements: exactness where theory says so."""

import numpy as np
import pytest
import scipy.sparse.linalg as spla

from flexsim.model.assembly import assemble_beam
from flexsim.model.elements import beam_mass, beam_stiffness, point_inertia
from flexsim.model.mesh import BeamMesh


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


def _cantilever_tip_body_equation(b, mu, j):
    """Clamped-free beam with a tip body (mass ratio mu = m/(rho l), inertia ratio j = J/(rho l^3)):
    1 + cos b cosh b + mu b (cos b sinh b - sin b cosh b) - j b^3 (cosh b sin b + sinh b cos b)
    + mu j b^4 (1 - cos b cosh b) = 0 (Blevins, Formulas for Natural Frequency, table 8-1), divided by cosh b."""
    c, s = np.cos(b), np.sin(b)
    t = np.tanh(b)
    sech = 1.0 / np.cosh(b)
    return sech + c + mu * b * (c * t - s) - j * b**3 * (s + t * c) + mu * j * b**4 * (sech - c)


def test_tip_body_on_a_cantilever_converges_to_the_exact_frequencies():
    from scipy.optimize import brentq

    from flexsim.model.assembly import add_point_inertia
    import scipy.linalg as la

    L, rho, EI, m, J = 0.5, 0.2, 1.5, 0.07, 4e-4
    mu, j = m / (rho * L), J / (rho * L**3)
    grid = np.linspace(0.05, 12.0, 4000)
    g = _cantilever_tip_body_equation(grid, mu, j)
    roots = [brentq(_cantilever_tip_body_equation, grid[i], grid[i + 1], args=(mu, j))
             for i in range(grid.size - 1) if g[i] * g[i + 1] < 0][:3]
    exact = np.array(roots) ** 2 * np.sqrt(EI / (rho * L**4))
    errs = []
    for n in (8, 16):
        mesh = BeamMesh(L, n)
        M, K = assemble_beam(mesh, rho, EI)
        M = add_point_inertia(M, n, m, J)
        free = np.arange(2, M.shape[0])
        w2 = la.eigh(K[free][:, free].toarray(), M[free][:, free].toarray(), eigvals_only=True)[:3]
        errs.append(np.abs(np.sqrt(w2) - exact) / exact)
    # order 4 in h for the eigenfrequencies: the error falls by 2^4 = 16 (>= 12 allowed)
    assert np.all(errs[0] / errs[1] > 12), errs
    assert errs[1].max() < 1e-5, errs
