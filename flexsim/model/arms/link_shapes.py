"""Shape functions of one clamped-free flexible link of the two-link arm (Damaren 1998, eqs. 13-15, 22).

Three discretizations (:data:`BASES`): Hermite finite elements, clamped-free
beam modes (Meirovitch 1986, sec. 5.10), and one linear shape.

References
----------
C. J. Damaren, "Modal properties and control system design for two-link
flexible manipulators", Int. J. Robotics Research 17(6), 1998, pp. 667-678.
L. Meirovitch, *Elements of Vibration Analysis*, 2nd ed., 1986, sec. 5.10
(clamped-free beam modes, β_i ℓ roots of cos βℓ cosh βℓ = −1).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from flexsim.model.assembly import assemble_beam
from flexsim.model.mesh import BeamMesh

#: link discretizations (module docstring)
BASES = ("hermite", "cantilever", "linear")


@dataclass(frozen=True)
class LinkShapes:
    """Clamped-free discretization of one uniform link, u(x, t) = Σ ψ_β(x) q_β(t) (eqs. 13-15, 22).

    Attributes
    ----------
    M_ee, K_ee
        Mass ρ∫ψ_α ψ_β and stiffness EI∫ψ_α'' ψ_β'' matrices, shape (n_e, n_e).
    P, H
        Momentum coefficients ρ∫ψ and ρ∫xψ, shape (n_e,).
    Psi, Phi
        Tip deflection ψ(ℓ) and tip slope ψ'(ℓ) rows, shape (n_e,).
    names
        Coordinate names.
    field, coordinates
        u(x_i) = field @ q_e at the points x_i [m] (field shape (k, n_e)).
    """

    M_ee: np.ndarray
    K_ee: np.ndarray
    P: np.ndarray
    H: np.ndarray
    Psi: np.ndarray
    Phi: np.ndarray
    names: tuple[str, ...]
    field: np.ndarray
    coordinates: np.ndarray

    @property
    def n(self) -> int:
        """Number of coordinates n_e."""
        return self.P.size


def _hermite_link(length: float, mass: float, EI: float, elements: int) -> LinkShapes:
    mesh = BeamMesh(length, elements)
    rho = mass / length
    M, K = assemble_beam(mesh, rho, EI)
    h = mesh.h
    n_full = 2 * (elements + 1)
    P = np.zeros(n_full)
    H = np.zeros(n_full)
    # ∫N ds and ∫s N ds over an element of the cubic Hermite shapes (w1, w1', w2, w2'), s in [0, h]
    int_N = h * np.array([0.5, h / 12, 0.5, -h / 12])
    int_sN = h * h * np.array([3 / 20, h / 30, 7 / 20, -h / 20])
    for e, xa in enumerate(mesh.nodes[:-1]):
        dofs = slice(2 * e, 2 * e + 4)
        P[dofs] += rho * int_N
        H[dofs] += rho * (xa * int_N + int_sN)
    keep = slice(2, n_full)  # root node clamped: w_0 = w_0' = 0
    n = n_full - 2
    Psi = np.zeros(n)
    Phi = np.zeros(n)
    Psi[n - 2] = 1.0
    Phi[n - 1] = 1.0
    names = tuple(name for i in range(1, elements + 1) for name in (f"w{i}", f"w{i}'"))
    field = np.zeros((elements + 1, n))
    for i in range(1, elements + 1):
        field[i, 2 * (i - 1)] = 1.0
    return LinkShapes(M[keep, keep].toarray(), K[keep, keep].toarray(), P[keep], H[keep], Psi, Phi, names, field,
                      mesh.nodes)


def cantilever_roots(count: int) -> np.ndarray:
    """The first ``count`` roots β_i ℓ of cos(βℓ) cosh(βℓ) = −1 (clamped-free beam)."""
    f = lambda z: np.cos(z) + 1.0 / np.cosh(z)  # noqa: E731  (same roots, no overflow)
    return np.array([brentq(f, max((i - 1) * np.pi, 1e-3), i * np.pi, xtol=1e-15, rtol=1e-15)
                     for i in range(1, count + 1)])


def cantilever_mode(beta_l: float, length: float, x: np.ndarray, derivative: int = 0) -> np.ndarray:
    """Clamped-free mode ψ = cosh βx − cos βx − σ(sinh βx − sin βx), or its first/second derivative.

    Normalized to ∫_0^ℓ ψ² dx = ℓ (ψ(ℓ) = ±2). Written with 1 − σ and
    exponentials scaled by e^{−βℓ} so that high modes keep full precision.
    """
    L = beta_l
    beta = L / length
    z = beta * np.asarray(x, dtype=float)
    denom = 0.5 * (1 - np.exp(-2 * L)) + np.sin(L) * np.exp(-L)  # (sinh L + sin L) e^{-L}
    one_minus_sigma_ez = (np.sin(L) - np.cos(L) - np.exp(-L)) * np.exp(z - L) / denom  # (1 − σ) e^z
    sigma = 1.0 - (np.sin(L) - np.cos(L) - np.exp(-L)) * np.exp(-L) / denom
    em = (1 + sigma) * np.exp(-z)
    if derivative == 0:
        return 0.5 * (one_minus_sigma_ez + em) - np.cos(z) + sigma * np.sin(z)
    if derivative == 1:
        return beta * (0.5 * (one_minus_sigma_ez - em) + np.sin(z) + sigma * np.cos(z))
    if derivative == 2:
        return beta**2 * (0.5 * (one_minus_sigma_ez + em) + np.cos(z) - sigma * np.sin(z))
    raise ValueError(f"derivative must be 0, 1 or 2; got {derivative}")


def _gauss(length: float, pieces: int = 16, order: int = 16) -> tuple[np.ndarray, np.ndarray]:
    xi, wi = np.polynomial.legendre.leggauss(order)
    edges = np.linspace(0.0, length, pieces + 1)
    a, b = edges[:-1, None], edges[1:, None]
    x = (0.5 * (b - a) * xi[None, :] + 0.5 * (a + b)).ravel()
    w = (0.5 * (b - a) * wi[None, :]).ravel()
    return x, w


def _cantilever_link(length: float, mass: float, EI: float, count: int) -> LinkShapes:
    rho = mass / length
    roots = cantilever_roots(count)
    x, w = _gauss(length)
    psi = np.array([cantilever_mode(L, length, x) for L in roots])
    P = rho * psi @ w
    H = rho * psi @ (w * x)
    Psi = np.array([cantilever_mode(L, length, length) for L in roots])
    Phi = np.array([cantilever_mode(L, length, length, 1) for L in roots])
    M_ee = mass * np.eye(count)  # ρ ∫ψ_i ψ_j = ρ ℓ δ_ij
    K_ee = np.diag(EI * (roots / length) ** 4 * length)  # EI ∫ψ''² = EI β⁴ ∫ψ² (clamped-free BCs)
    coordinates = np.linspace(0.0, length, 21)
    field = np.array([cantilever_mode(L, length, coordinates) for L in roots]).T
    names = tuple(f"a{i}" for i in range(1, count + 1))
    return LinkShapes(M_ee, K_ee, P, H, Psi, Phi, names, field, coordinates)


def _linear_link(length: float, mass: float, EI: float) -> LinkShapes:
    # ψ = x: q is the rotation of the rigid link on its root spring; k = 3 EI/ℓ gives the
    # cantilever's static tip stiffness 3 EI/ℓ³ (tip load P: deflection P ℓ³/(3 EI) either way)
    coordinates = np.array([0.0, length])
    return LinkShapes(
        M_ee=np.array([[mass * length**2 / 3]]),
        K_ee=np.array([[3 * EI / length]]),
        P=np.array([mass * length / 2]),
        H=np.array([mass * length**2 / 3]),
        Psi=np.array([length]),
        Phi=np.array([1.0]),
        names=("phi",),
        field=coordinates[:, None].copy(),
        coordinates=coordinates,
    )


def link_shapes(length: float, mass: float, EI: float, count: int, basis: str = "hermite") -> LinkShapes:
    """Discretization of one clamped-free uniform link.

    Parameters
    ----------
    length, mass, EI
        ℓ [m], m_ℓ (whole link) [kg], EI [N m²].
    count
        Elements (``hermite``), modes (``cantilever``); 1 for ``linear``.
    basis
        One of :data:`BASES`.
    """
    if basis not in BASES:
        raise ValueError(f"basis must be one of {BASES}; got {basis!r}")
    if int(count) != count or count < 1:
        raise ValueError(f"count must be a whole number >= 1; got {count!r}")
    if basis == "hermite":
        return _hermite_link(length, mass, EI, int(count))
    if basis == "cantilever":
        return _cantilever_link(length, mass, EI, int(count))
    if count != 1:
        raise ValueError(f"basis 'linear' has one shape per link; elements must be 1, got {count}")
    return _linear_link(length, mass, EI)
