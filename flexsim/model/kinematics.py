"""Kinematics and rigid dynamics of the planar two-link arm (Damaren 1998, eqs. 16-30).

Conventions: the arm moves in a horizontal plane (no gravity), base frame F_0
at joint 1; angles counter-clockwise positive (``shared/formats/measurement.md``).
θ1 is the angle of link 1's root frame F_1 from the x axis of F_0; θ2 is the
angle of link 2's root frame F_2 from the *tip* frame of link 1 (so that it is
the joint encoder angle; with elastic links F_2 follows the tip slope of
link 1, as in the paper's eq. 17). The elastic state of the links enters the
kinematics only through the tip displacements of each link in its own frame,
``tip = (w1, phi1, w2)``: transverse deflection w1 [m] and rotation phi1 [rad]
of the tip of link 1, deflection w2 [m] of the tip of link 2 (the rotation of
the tip of link 2 does not move the end-effector). A discretization maps its
coordinates to these: w_n = Ψ_n q_en, phi_n = Φ_n q_en (eq. 14), so that
J_e = J_tip · blockdiag([Ψ_1; Φ_1], Ψ_2).

API (stable; used by the two-link arm, the feedforward and the μ-tip controllers)
---------------------------------------------------------------------------------
``TwoLinkProperties.from_params(params)``
    Lengths and mass properties from the dotted parameter names
    (``link<n>.length``, ``link<n>.mass``, ``tip<n>.mass``, ``tip<n>.inertia``,
    ``rotor<n>.mass``, ``rotor<n>.inertia``).
``forward(props, theta, tip=None) -> rho`` shape (..., 2)
    End-effector position ρ = F(θ, q_e) [m] in F_0; rigid when ``tip`` is None.
``jacobian(props, theta, tip=None) -> J_theta`` shape (..., 2, 2)
    ∂F/∂θ; at tip=None the rigid Jacobian J_θ(θ, 0) of eq. 19.
``tip_jacobian(props, theta, tip=None) -> J_tip`` shape (..., 2, 3)
    ∂F/∂(w1, phi1, w2).
``jacobian_rate(props, theta, theta_dot) -> dJ_theta/dt`` shape (..., 2, 2), rigid.
``inverse_kinematics(props, rho, elbow=+1) -> theta`` shape (..., 2), rigid; elbow = +1 gives θ2 in [0, π].
``mass_matrix(props, theta) -> M_thth`` shape (..., 2, 2)
    Mass matrix of the rigid arm with the same mass properties (uniform rods,
    tip bodies, rotors): the θθ block of the flexible arm at q_e = 0 (eqs. 24, 27, 30).
``coriolis(props, theta, theta_dot) -> h`` shape (..., 2)
    Centrifugal and Coriolis torques h(θ, θ') of the rigid arm.
``inverse_dynamics(props, theta, theta_dot, theta_ddot) -> tau`` shape (..., 2)
    τ_inv = M_θθ(θ) θ'' + h(θ, θ') [N m], the rigid inverse dynamics.

All functions broadcast over leading dimensions: ``theta`` of shape (n, 2)
gives n results (a trajectory at once).

Notes
-----
Rigid mass matrix, with s2 = sin θ2, c2 = cos θ2 (link masses m_ℓn, tip
bodies m_tn, J_tn at the outboard end of link n, rotors m_rn, J_rn at joint n;
m_r1 does not move and does not enter)::

    M11 = (m_ℓ1/3 + m_ℓ2 + m_t1 + m_r2 + m_t2) ℓ1² + m_ℓ2 ℓ2²/3 + m_t2 ℓ2²
          + 2 b c2 + J_r1 + J_t1 + J_r2 + J_t2
    M12 = m_ℓ2 ℓ2²/3 + m_t2 ℓ2² + b c2 + J_r2 + J_t2
    M22 = m_ℓ2 ℓ2²/3 + m_t2 ℓ2² + J_r2 + J_t2,     b = ℓ1 ℓ2 (m_ℓ2/2 + m_t2)

and h = b s2 (−2 θ1' θ2' − θ2'², θ1'²) from the Christoffel symbols of M.

The paper's eqs. 17-19 print −ℓ1 s2 and −s2 Ψ1 in the first row of the
link-2 frame Jacobians; with counter-clockwise θ2 the sign is +, as the
derivative of the forward kinematics shows (checked in tests/test_kinematics.py;
docs/two_link.md, errata). J_α and the frequencies are even in θ2 and do not
see the difference.

References
----------
C. J. Damaren, "Modal properties and control system design for two-link
flexible manipulators", Int. J. Robotics Research 17(6), 1998, pp. 667-678.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "TwoLinkProperties", "forward", "jacobian", "tip_jacobian", "jacobian_rate", "inverse_kinematics",
    "mass_matrix", "coriolis", "inverse_dynamics",
]


@dataclass(frozen=True)
class TwoLinkProperties:
    """Lengths and mass properties of the two-link arm, per link (index 0: link 1).

    Attributes
    ----------
    length
        (ℓ1, ℓ2) [m].
    link_mass
        (m_ℓ1, m_ℓ2), whole links [kg].
    tip_mass, tip_inertia
        (m_t1, m_t2) [kg], (J_t1, J_t2) [kg m²]: bodies at the outboard end of each link.
    rotor_mass, rotor_inertia
        (m_r1, m_r2) [kg], (J_r1, J_r2) [kg m²]: rotors at each joint.
    """

    #: link lengths (ℓ1, ℓ2) [m]
    length: tuple[float, float]
    #: link masses (m_ℓ1, m_ℓ2) [kg]
    link_mass: tuple[float, float]
    #: tip masses (m_t1, m_t2) [kg]
    tip_mass: tuple[float, float] = (0.0, 0.0)
    #: tip inertias (J_t1, J_t2) [kg m²]
    tip_inertia: tuple[float, float] = (0.0, 0.0)
    #: rotor masses (m_r1, m_r2) [kg]; m_r1 sits on the fixed base and does not enter
    rotor_mass: tuple[float, float] = (0.0, 0.0)
    #: rotor inertias (J_r1, J_r2) [kg m²]
    rotor_inertia: tuple[float, float] = (0.0, 0.0)

    @classmethod
    def from_params(cls, params: dict[str, float]) -> "TwoLinkProperties":
        """From dotted names (``link1.length``, ``tip2.inertia``, ...); tip and rotor entries default to 0."""

        def pair(group: str, key: str, default: float | None = None) -> tuple[float, float]:
            out = []
            for n in (1, 2):
                name = f"{group}{n}.{key}"
                if name not in params and default is None:
                    raise KeyError(f"parameter {name!r} missing; two-link parameters are link<n>.length, "
                                   "link<n>.mass, link<n>.EI, tip<n>.mass, tip<n>.inertia, rotor<n>.mass, rotor<n>.inertia")
                out.append(float(params.get(name, default)))
            return tuple(out)

        return cls(
            length=pair("link", "length"),
            link_mass=pair("link", "mass"),
            tip_mass=pair("tip", "mass", 0.0),
            tip_inertia=pair("tip", "inertia", 0.0),
            rotor_mass=pair("rotor", "mass", 0.0),
            rotor_inertia=pair("rotor", "inertia", 0.0),
        )


def _theta(theta) -> tuple[np.ndarray, np.ndarray]:
    theta = np.asarray(theta, dtype=float)
    if theta.shape[-1:] != (2,):
        raise ValueError(f"Wrong shape of theta: {theta.shape}. Expected: (..., 2)")
    return theta[..., 0], theta[..., 1]


def _tip(tip, shape) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    if tip is None:
        z = np.zeros(shape)
        return z, z, z
    tip = np.asarray(tip, dtype=float)
    if tip.shape[-1:] != (3,):
        raise ValueError(f"Wrong shape of tip: {tip.shape}. Expected: (..., 3) for (w1, phi1, w2)")
    return tip[..., 0], tip[..., 1], tip[..., 2]


def forward(props: TwoLinkProperties, theta, tip=None) -> np.ndarray:
    """End-effector position ρ = F(θ, q_e) [m] in the base frame.

    Parameters
    ----------
    props
        The arm (only the lengths enter).
    theta
        Joint angles (θ1, θ2) [rad], shape (..., 2).
    tip
        Tip displacements (w1 [m], phi1 [rad], w2 [m]) of the links in their own
        frames, shape (..., 3); None for the rigid arm.

    Returns
    -------
    numpy.ndarray
        ρ = R(θ1) (ℓ1, w1) + R(θ1 + phi1 + θ2) (ℓ2, w2), shape (..., 2).
    """
    t1, t2 = _theta(theta)
    w1, p1, w2 = _tip(tip, np.shape(t1))
    l1, l2 = props.length
    a2 = t1 + p1 + t2
    x = l1 * np.cos(t1) - w1 * np.sin(t1) + l2 * np.cos(a2) - w2 * np.sin(a2)
    y = l1 * np.sin(t1) + w1 * np.cos(t1) + l2 * np.sin(a2) + w2 * np.cos(a2)
    return np.stack([x, y], axis=-1)


def jacobian(props: TwoLinkProperties, theta, tip=None) -> np.ndarray:
    """J_θ = ∂F/∂θ, shape (..., 2, 2); rigid (eq. 19 at q_e = 0) when ``tip`` is None."""
    t1, t2 = _theta(theta)
    w1, p1, w2 = _tip(tip, np.shape(t1))
    l1, l2 = props.length
    a2 = t1 + p1 + t2
    dx2 = -l2 * np.sin(a2) - w2 * np.cos(a2)  # ∂(link-2 part)/∂a2
    dy2 = l2 * np.cos(a2) - w2 * np.sin(a2)
    dx1 = -l1 * np.sin(t1) - w1 * np.cos(t1)
    dy1 = l1 * np.cos(t1) - w1 * np.sin(t1)
    J = np.empty(np.shape(t1) + (2, 2))
    J[..., 0, 0] = dx1 + dx2
    J[..., 1, 0] = dy1 + dy2
    J[..., 0, 1] = dx2
    J[..., 1, 1] = dy2
    return J


def tip_jacobian(props: TwoLinkProperties, theta, tip=None) -> np.ndarray:
    """J_tip = ∂F/∂(w1, phi1, w2), shape (..., 2, 3)."""
    t1, t2 = _theta(theta)
    w1, p1, w2 = _tip(tip, np.shape(t1))
    l1, l2 = props.length
    a2 = t1 + p1 + t2
    J = np.empty(np.shape(t1) + (2, 3))
    J[..., 0, 0] = -np.sin(t1)
    J[..., 1, 0] = np.cos(t1)
    J[..., 0, 1] = -l2 * np.sin(a2) - w2 * np.cos(a2)
    J[..., 1, 1] = l2 * np.cos(a2) - w2 * np.sin(a2)
    J[..., 0, 2] = -np.sin(a2)
    J[..., 1, 2] = np.cos(a2)
    return J


def jacobian_rate(props: TwoLinkProperties, theta, theta_dot) -> np.ndarray:
    """dJ_θ/dt of the rigid arm, shape (..., 2, 2), so that ρ'' = J_θ θ'' + J_θ' θ'."""
    t1, t2 = _theta(theta)
    d1, d2 = _theta(theta_dot)
    l1, l2 = props.length
    a2 = t1 + t2
    r1, r2 = d1, d1 + d2
    J = np.empty(np.shape(t1) + (2, 2))
    J[..., 0, 1] = -l2 * np.cos(a2) * r2
    J[..., 1, 1] = -l2 * np.sin(a2) * r2
    J[..., 0, 0] = -l1 * np.cos(t1) * r1 + J[..., 0, 1]
    J[..., 1, 0] = -l1 * np.sin(t1) * r1 + J[..., 1, 1]
    return J


def inverse_kinematics(props: TwoLinkProperties, rho, elbow: int = 1) -> np.ndarray:
    """Joint angles of the rigid arm that put the end-effector at ``rho``.

    Parameters
    ----------
    rho
        End-effector position [m], shape (..., 2), within reach |ℓ1 − ℓ2| <= |ρ| <= ℓ1 + ℓ2.
    elbow
        +1: θ2 in [0, π] (counter-clockwise elbow); −1: θ2 in [−π, 0].

    Raises
    ------
    ValueError
        If a point is out of reach.
    """
    rho = np.asarray(rho, dtype=float)
    l1, l2 = props.length
    x, y = rho[..., 0], rho[..., 1]
    c2 = (x * x + y * y - l1 * l1 - l2 * l2) / (2 * l1 * l2)
    if np.any(np.abs(c2) > 1 + 1e-12):
        raise ValueError(f"rho out of reach of the arm: |rho| must lie in [{abs(l1 - l2)}, {l1 + l2}] m")
    c2 = np.clip(c2, -1.0, 1.0)
    t2 = np.sign(elbow) * np.arccos(c2)
    t1 = np.arctan2(y, x) - np.arctan2(l2 * np.sin(t2), l1 + l2 * np.cos(t2))
    return np.stack([t1, t2], axis=-1)


def _inertia_constants(props: TwoLinkProperties) -> tuple[float, float, float, float]:
    """(a, b, d, e) with M11 = d + 2 b c2, M12 = a + b c2, M22 = e."""
    l1, l2 = props.length
    ml1, ml2 = props.link_mass
    mt1, mt2 = props.tip_mass
    Jt1, Jt2 = props.tip_inertia
    _, mr2 = props.rotor_mass
    Jr1, Jr2 = props.rotor_inertia
    e = ml2 * l2**2 / 3 + mt2 * l2**2 + Jr2 + Jt2
    a = e
    b = l1 * l2 * (ml2 / 2 + mt2)
    d = (ml1 / 3 + ml2 + mt1 + mr2 + mt2) * l1**2 + Jr1 + Jt1 + e
    return a, b, d, e


def mass_matrix(props: TwoLinkProperties, theta) -> np.ndarray:
    """Mass matrix M_θθ(θ) [kg m²] of the rigid arm with the same mass properties, shape (..., 2, 2).

    Equal to the θθ block of the flexible arm's mass matrix at q_e = 0
    (Damaren 1998, eqs. 24 + 27 + 30; module Notes).
    """
    _, t2 = _theta(theta)
    a, b, d, e = _inertia_constants(props)
    c2 = np.cos(t2)
    M = np.empty(np.shape(t2) + (2, 2))
    M[..., 0, 0] = d + 2 * b * c2
    M[..., 0, 1] = M[..., 1, 0] = a + b * c2
    M[..., 1, 1] = e
    return M


def coriolis(props: TwoLinkProperties, theta, theta_dot) -> np.ndarray:
    """Centrifugal and Coriolis torques h(θ, θ') [N m] of the rigid arm, shape (..., 2)."""
    _, t2 = _theta(theta)
    d1, d2 = _theta(theta_dot)
    _, b, _, _ = _inertia_constants(props)
    s2 = np.sin(t2)
    return np.stack([-b * s2 * (2 * d1 * d2 + d2 * d2), b * s2 * d1 * d1], axis=-1)


def inverse_dynamics(props: TwoLinkProperties, theta, theta_dot, theta_ddot) -> np.ndarray:
    """Rigid inverse dynamics τ_inv = M_θθ(θ) θ'' + h(θ, θ') [N m], shape (..., 2).

    The joint torques that move the rigid arm of the same mass properties
    along θ(t); the feedforward of Damaren (1998), sec. 5.
    """
    M = mass_matrix(props, theta)
    acc = np.asarray(theta_ddot, dtype=float)
    return np.einsum("...ij,...j->...i", M, acc) + coriolis(props, theta, theta_dot)
