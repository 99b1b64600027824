"""Euler-Bernoulli Hermite beam element matrices and lumped inertias.

The element has the degrees of freedom (w_1, w_1', w_2, w_2'): transverse
deflection [m] and slope [rad] at its two nodes, interpolated by the cubic
Hermite polynomials. Consistent mass and exact stiffness of the uniform
element (Przemieniecki, *Theory of Matrix Structural Analysis*, 1968, ch. 5
and 11). Their eigenfrequencies converge at order 4 in h (Strang & Fix,
*An Analysis of the Finite Element Method*, 1973, sec. 6.3).
"""

from __future__ import annotations

import numpy as np


def beam_stiffness(EI: float, h: float) -> np.ndarray:
    """Stiffness matrix of a uniform Hermite beam element.

    Parameters
    ----------
    EI
        Flexural rigidity [N m²].
    h
        Element length [m].

    Returns
    -------
    numpy.ndarray
        Shape (4, 4) [N/m, N, N m] for the DOFs (w_1, w_1', w_2, w_2').
    """
    return (EI / h**3) * np.array(
        [
            [12.0, 6.0 * h, -12.0, 6.0 * h],
            [6.0 * h, 4.0 * h * h, -6.0 * h, 2.0 * h * h],
            [-12.0, -6.0 * h, 12.0, -6.0 * h],
            [6.0 * h, 2.0 * h * h, -6.0 * h, 4.0 * h * h],
        ]
    )


def beam_mass(mass_per_length: float, h: float) -> np.ndarray:
    """Consistent mass matrix of a uniform Hermite beam element.

    Parameters
    ----------
    mass_per_length
        ρ [kg/m].
    h
        Element length [m].

    Returns
    -------
    numpy.ndarray
        Shape (4, 4) for the DOFs (w_1, w_1', w_2, w_2').
    """
    return (mass_per_length * h / 420.0) * np.array(
        [
            [156.0, 22.0 * h, 54.0, -13.0 * h],
            [22.0 * h, 4.0 * h * h, 13.0 * h, -3.0 * h * h],
            [54.0, 13.0 * h, 156.0, -22.0 * h],
            [-13.0 * h, -3.0 * h * h, -22.0 * h, 4.0 * h * h],
        ]
    )


def point_inertia(mass: float = 0.0, rotary_inertia: float = 0.0) -> np.ndarray:
    """Lumped inertia of a rigid body at a node, for the DOFs (w, w').

    Parameters
    ----------
    mass
        Point mass [kg] on the deflection DOF.
    rotary_inertia
        Rotary inertia about the node [kg m²] on the slope DOF.

    Returns
    -------
    numpy.ndarray
        diag(mass, rotary_inertia), shape (2, 2).
    """
    if mass < 0 or rotary_inertia < 0:
        raise ValueError(f"point inertias must be >= 0; got mass={mass}, rotary_inertia={rotary_inertia}")
    return np.diag([float(mass), float(rotary_inertia)])


def hermite_shape(xi: np.ndarray, h: float) -> np.ndarray:
    """Hermite cubic shape functions at ξ = (x − x_1)/h ∈ [0, 1], shape (len(ξ), 4)."""
    xi = np.asarray(xi, dtype=float)
    return np.stack(
        [
            1 - 3 * xi**2 + 2 * xi**3,
            h * (xi - 2 * xi**2 + xi**3),
            3 * xi**2 - 2 * xi**3,
            h * (-(xi**2) + xi**3),
        ],
        axis=-1,
    )


def linear_load(h: float, x1: float, q1: float, q2: float) -> np.ndarray:
    """Consistent load vector of a load varying linearly from q1 to q2 [N/m] over the element.

    Three-point Gauss quadrature, exact for the degree-4 integrand.
    ``x1`` is unused by the formula but kept for symmetry with field loads.
    """
    del x1
    g = np.array([0.5 - np.sqrt(0.15), 0.5, 0.5 + np.sqrt(0.15)])
    w = np.array([5.0, 8.0, 5.0]) / 18.0
    N = hermite_shape(g, h)
    q = q1 + (q2 - q1) * g
    return h * (w * q) @ N
