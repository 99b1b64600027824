"""Component modes of one clamped-free Euler-Bernoulli link, sampled at quadrature points.

A link of length ℓ is meshed with ``elements`` Hermite elements
(:mod:`flexsim.model.elements`), clamped at its root. Its transverse
deflection in the root frame is w(x, t) = Σ_β ψ_β(x) e_β(t). The basis ψ is
either every nodal DOF of the mesh (``modes=None``) or a Craig-Bampton set
(Craig & Bampton 1968): the two static constraint modes of the tip
(unit tip deflection and unit tip slope, the rest of the link in static
equilibrium) plus the ``modes − 2`` lowest fixed-interface modes (tip clamped),
re-orthogonalized to the clamped-free modes of the reduced link. The
constraint modes make the static response to tip forces and moments, which
dominate with heavy tip bodies (Damaren 1998, sec. 3), exact with any mode
count; the interior modes carry the link's own inertia.

For the nonlinear arm the link mass is represented by its quadrature points
(Gauss-Legendre, ``points`` per element: 4 integrate the mass ρ∫ψ_α ψ_β of
the cubic shapes exactly), each with ψ, ψ', ψ''. The geometrically exact
inextensible link (the elastica; Antman, *Nonlinear Problems of Elasticity*,
2nd ed., 2005, ch. 4) takes φ(x) = ψ'(x) e as the angle of its tangent, so that
a material point at arc length x sits at

    r(x) = ∫_0^x (cos φ, sin φ) dξ ≈ Σ_j C_j(x) (cos φ(ξ_j), sin φ(ξ_j))

in the root frame, and its curvature is φ' = ψ'' e (the strain energy
½ EI ∫ φ'² is the Hermite element's, K_ee). ``integration`` holds the
weights C_j(x_k) on the same Gauss points ξ_j: the Gauss rule on the whole
elements before x_k, and on the part of its own element up to x_k the
integral of the Lagrange interpolant through the element's points (exact for
polynomials of degree ``points`` − 1, so with 4 points Σ_j C_j(x) ψ'(ξ_j) = ψ(x)
for the quadratic ψ' and the link linearized is the Hermite element exactly).

References
----------
S. S. Antman, *Nonlinear Problems of Elasticity*, 2nd ed., Springer, 2005, ch. 4.
R. R. Craig, M. C. C. Bampton, "Coupling of substructures for dynamic analyses",
AIAA Journal 6(7), 1968, pp. 1313-1319.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as la

from flexsim.model.assembly import assemble_beam
from flexsim.model.mesh import BeamMesh


@dataclass(frozen=True)
class LinkModes:
    """A clamped-free link in a reduced basis, sampled at quadrature points (module docstring).

    Attributes
    ----------
    length, mass, EI
        ℓ [m], m_ℓ (whole link) [kg], EI [N m²].
    basis
        Columns: the FE nodal DOFs (w_1, w_1', ..., w_N, w_N') of each basis function, shape (2N, n).
    M_ee, K_ee
        ρ∫ψ_α ψ_β and EI∫ψ_α'' ψ_β'', shape (n, n).
    x, weight
        Quadrature points [m] and weights [m], shape (k,).
    psi, dpsi, ddpsi
        ψ, ψ' [1/m], ψ'' [1/m²] at the points, shape (k, n).
    fine_dpsi, integration
        ψ' at the integration points ξ_j (the quadrature points), shape (k, n), and C, shape
        (k + 1, k), with ∫_0^{x_k} g dx = Σ_j C_kj g(ξ_j) at the points and (last row) at the tip.
    whole_weights, partial_weights
        The weights of C per element: shape (points,) (the Gauss rule) and (points, points)
        (row g: ∫ from the element's start to its point g) [m].
    Psi, Phi
        ψ(ℓ), ψ'(ℓ) [1/m], shapes (n,).
    root_curvature
        ψ''(0), shape (n,): EI ψ''(0) e is the root moment EI w''(0).
    """

    length: float
    mass: float
    EI: float
    basis: np.ndarray
    M_ee: np.ndarray
    K_ee: np.ndarray
    x: np.ndarray
    weight: np.ndarray
    psi: np.ndarray
    dpsi: np.ndarray
    ddpsi: np.ndarray
    fine_dpsi: np.ndarray
    integration: np.ndarray
    whole_weights: np.ndarray
    partial_weights: np.ndarray
    Psi: np.ndarray
    Phi: np.ndarray
    root_curvature: np.ndarray

    @property
    def n(self) -> int:
        """Number of coordinates of the link."""
        return self.basis.shape[1]

    @property
    def point_mass(self) -> np.ndarray:
        """ρ w_k [kg] of each quadrature point, shape (k,)."""
        return self.mass / self.length * self.weight


def _hermite(xi: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cubic Hermite shapes N(ξ), dN/dx, d²N/dx² on an element of length h, each shape (len(ξ), 4)."""
    xi = np.asarray(xi, dtype=float)
    N = np.stack([1 - 3 * xi**2 + 2 * xi**3, h * (xi - 2 * xi**2 + xi**3), 3 * xi**2 - 2 * xi**3,
                  h * (xi**3 - xi**2)], axis=-1)
    dN = np.stack([(-6 * xi + 6 * xi**2) / h, 1 - 4 * xi + 3 * xi**2, (6 * xi - 6 * xi**2) / h,
                   3 * xi**2 - 2 * xi], axis=-1)
    ddN = np.stack([(-6 + 12 * xi) / h**2, (-4 + 6 * xi) / h, (6 - 12 * xi) / h**2, (6 * xi - 2) / h], axis=-1)
    return N, dN, ddN


def _craig_bampton(M: np.ndarray, K: np.ndarray, modes: int, M_tip: np.ndarray) -> np.ndarray:
    """Craig-Bampton basis (tip constraint modes + fixed-interface modes), re-orthogonalized, shape (2N, modes)."""
    n = M.shape[0]
    b = np.array([n - 2, n - 1])  # tip deflection and slope
    i = np.arange(n - 2)
    constraint = np.zeros((n, 2))
    constraint[b, [0, 1]] = 1.0
    if i.size:
        constraint[i] = -la.solve(K[np.ix_(i, i)], K[np.ix_(i, b)], assume_a="pos")
    k = modes - 2
    columns = [constraint]
    if k > 0:
        if k > i.size:
            raise ValueError(f"modes = {modes} exceeds the {n} DOFs of the mesh; refine the mesh")
        _, phi = la.eigh(K[np.ix_(i, i)], M[np.ix_(i, i)], subset_by_index=[0, k - 1])
        interior = np.zeros((n, k))
        interior[i] = phi
        columns.append(interior)
    T = np.hstack(columns)
    # the clamped-free modes of the reduced link loaded by its tip body: same subspace, and
    # coordinates scaled by the inertia they move (the tip body dominates, Damaren 1998, sec. 3)
    Mt = M.copy()
    Mt[np.ix_(b, b)] += M_tip
    _, X = la.eigh(T.T @ K @ T, T.T @ Mt @ T)
    return T @ X


def link_modes(length: float, mass: float, EI: float, elements: int, modes: int | None = None,
               points: int = 4, tip_mass: float = 0.0, tip_inertia: float = 0.0) -> LinkModes:
    """Discretize one clamped-free uniform link (module docstring).

    Parameters
    ----------
    length, mass, EI
        ℓ [m], m_ℓ (whole link) [kg], EI [N m²].
    elements
        Hermite elements of the mesh, >= 1.
    modes
        Coordinates of the reduced link (>= 2: two constraint modes and ``modes − 2`` interior
        modes); None keeps every nodal DOF (2 ``elements``).
    points
        Gauss points per element.
    tip_mass, tip_inertia
        Mass [kg] and inertia [kg m²] at the tip that load the reduced modes (their subspace
        does not depend on it, only their scaling).

    Returns
    -------
    LinkModes
        The basis normalized to ψ^T (M + M_tip) ψ = (m_ℓ + m_t) I (reduced) or the nodal DOFs (full).
    """
    if int(elements) != elements or elements < 1:
        raise ValueError(f"elements must be a whole number >= 1; got {elements!r}")
    if modes is not None and (int(modes) != modes or modes < 2):
        raise ValueError(f"modes must be a whole number >= 2 or None; got {modes!r}")
    mesh = BeamMesh(length, int(elements))
    h = mesh.h
    Mfull, Kfull = (A.toarray()[2:, 2:] for A in assemble_beam(mesh, mass / length, EI))  # root clamped
    nfe = Mfull.shape[0]
    if modes is None:
        T = np.eye(nfe)
    else:
        M_tip = np.diag([tip_mass, tip_inertia])
        T = _craig_bampton(Mfull, Kfull, int(modes), M_tip)
        Mt = Mfull.copy()
        Mt[-2:, -2:] += M_tip
        T = T / np.sqrt(np.einsum("ij,ik,kj->j", T, Mt, T) / (mass + tip_mass))
    xi, wi = np.polynomial.legendre.leggauss(points)
    xi = 0.5 * (xi + 1.0)
    N, dN, ddN = _hermite(xi, h)
    # shapes of each element in the clamped-root DOFs: rows element e, point g, column FE DOF
    E = mesh.elements
    k = E * points
    values, slopes, curvatures = (np.zeros((k, nfe + 2)) for _ in range(3))
    for e in range(E):
        rows = slice(e * points, (e + 1) * points)
        cols = slice(2 * e, 2 * e + 4)
        values[rows, cols], slopes[rows, cols], curvatures[rows, cols] = N, dN, ddN
    values, slopes, curvatures = values[:, 2:], slopes[:, 2:], curvatures[:, 2:]
    x = (mesh.nodes[:-1, None] + h * xi[None, :]).ravel()
    weight = np.tile(0.5 * h * wi, E)
    # ∫_0^{x_k} g = Σ_j C_kj g(x_j) over the same Gauss points: the whole elements before x_k by the
    # Gauss rule, the part of its own element up to it by the integral of the Lagrange interpolant
    # through the element's points (exact for polynomials of degree points − 1 on an element)
    V = np.vander(xi, points, increasing=True)  # ℓ_i(ξ) = Σ_m c_mi ξ^m: V c = I
    coefficients = la.solve(V, np.eye(points))
    powers = np.arange(points)
    Lint = (xi[:, None] ** (powers + 1)[None, :] / (powers + 1)[None, :]) @ coefficients  # ∫_0^{ξ_g} ℓ_i
    whole = 0.5 * h * wi
    partial = h * Lint
    C = np.zeros((k + 1, k))  # rows: the quadrature points, then the tip
    for e in range(E):
        cols = slice(e * points, (e + 1) * points)
        C[(e + 1) * points:, cols] = whole  # every point of a later element, and the tip
        C[e * points:(e + 1) * points, cols] = partial
    fine = slopes
    ddN0 = _hermite(np.array([0.0]), h)[2]
    Psi = T[nfe - 2].copy()
    Phi = T[nfe - 1].copy()
    root = np.zeros(nfe + 2)
    root[:4] = ddN0[0]
    return LinkModes(
        length=float(length), mass=float(mass), EI=float(EI), basis=T,
        M_ee=T.T @ Mfull @ T, K_ee=T.T @ Kfull @ T, x=x, weight=weight,
        psi=values @ T, dpsi=slopes @ T, ddpsi=curvatures @ T, fine_dpsi=fine @ T, integration=C,
        whole_weights=whole, partial_weights=partial, Psi=Psi, Phi=Phi,
        root_curvature=root[2:] @ T,
    )
