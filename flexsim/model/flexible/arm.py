"""Equations of motion of the planar two-link flexible arm at large rigid motion: M(q) q'' + h(q, q') + K q = B τ.

The floating-frame formulation of Damaren (1998, eqs. 13-23), which
:mod:`flexsim.model.arms.two_link` linearizes, kept nonlinear. Each link n is
an inextensible, unshearable Euler-Bernoulli link (the elastica) clamped in its
root frame F_n (origin o_n, angle α_n); its tangent turns by φ(x) = ψ'(x) e_n
from the frame, so that a material point at arc length x sits at

    p = o_n + R(α_n) r(x),   r(x) = ∫_0^x (cos φ, sin φ) dξ

(:mod:`flexsim.model.flexible.links`), and its curvature is φ' = ψ'' e_n: the
strain energy ½ e^T K e is exact at any deflection. α_1 = θ1, o_1 = 0; o_2 is
the tip of link 1 and α_2 = θ1 + φ1(ℓ1) + θ2 (θ2 is the motor-2 encoder angle
from the link-1 tip body, ``shared/formats/measurement.md``).
Tip bodies (m_tn, J_tn) sit at the link tips and turn with the tip tangent;
the rotors (m_rn, J_rn) turn with F_n; m_r2 sits at o_2.

Coordinates q = (θ1, θ2, e_1, e_2). The generalized inertia forces are formed
by the principle of virtual power (Kane's equations; Kane & Levinson,
*Dynamics: Theory and Applications*, 1985, ch. 6) from the exact
accelerations of the quadrature points and bodies, in each link's own frame,

    ã = R(α)^T ö + α'' S r − α'² r + 2 α' S r' + r'',   S = [[0, −1], [1, 0]],

and projected back link by link (link 2's resultant force acts on link 1's tip,
its moment on α_2): Q_inertia = M(q) q'' + h(q, q'), with M(q) = ∂Q/∂q''
(the same forces at q' = 0 against unit accelerations) and h the quadratic
velocity terms. The joint torques do the virtual work τ1 δθ1 + τ2 δθ2
(τ2 acts on rotor 2 and, reacting, on the tip body of link 1), so B = [I 0]^T.

Geometric terms (:class:`Terms`), switchable so that their effect can be measured
(``benchmarks/two_link_nonlinear.py``):

``geometry``
    ``"exact"``: (cos φ, sin φ) as above; ``"quadratic"``: (1 − φ²/2, φ), the
    second-order foreshortening s = ½∫w'² with w = ∫φ (the centrifugal stiffening
    of Kane, Ryan & Banerjee 1987); ``"linear"``: (1, φ), no foreshortening.
``coriolis``
    2 α' S r': the Coriolis acceleration of the elastic velocity in the turning frame.

Effects (the fields of :class:`flexsim.model.flexible.description.NonlinearTwoLink`), each by
virtual power like the rest:

gravity
    g along −y of the base frame is the base accelerating by +g ŷ: R(θ1)^T (0, g) =
    (g sin θ1, g cos θ1) is added to ã of every point of link 1 and so, through its tip, of link 2
    (the mass matrix is unchanged; :meth:`TwoLinkArm.mass_matrix` evaluates without it). Its
    potential Σ_k m_k g y_k enters :meth:`TwoLinkArm.energy`.
joint friction
    the bearing torque f_n = b_n θ_n' + T_c,n tanh(θ_n'/ω_s) acts on rotor n and, reacting, on its
    stator, against their relative rate θ_n' (the rotor coordinate's rate with compliance): virtual
    power −f_n δθ_n', a generalized force on that coordinate only. b_n sits in the damping matrix C,
    the slope T_c,n/ω_s sech²(θ_n'/ω_s) in the Newton matrix (:meth:`TwoLinkArm.damping`).
Kelvin-Voigt
    the bending moment EI_n (κ + c_n κ') of link n: C = blockdiag(0, c_1 K_ee1, c_2 K_ee2).
joint compliance
    a compliant joint n gets a rotor coordinate θ_rn (rotor n's angle from its stator: the encoder
    reading), appended after e_2; the rotor's inertia leaves the link frame F_n and turns with
    α_rn = θ_r1 (joint 1) or θ1 + φ1(ℓ1) + θ_r2 (joint 2); its inertia torque J_rn α_rn'' does virtual
    work on θ_rn and, for joint 2, on θ1 and e_1 (partial angular velocities 1 and Φ1). The spring's
    potential ½ k_n (θ_rn − θ_n)² is a block of K. τ_n drives θ_rn. Rotor 2's mass stays at o_2.

Outputs: joint_angle_n = θ_n (θ_rn with compliance: the encoder reads the rotor); tip_x, tip_y =
the link-2 tip in the base frame; root_moment_n = the elastic bending moment EI_n κ(0) at the
root of link n (a strain gauge). The clamp's reaction, the total moment EI (κ + c κ')(0), is read
from the equation of rotation of what drives the root: for a rigid joint the rotor, τ_n − f_n −
J_rn α_n'' (as the linear model in :mod:`flexsim.model.arms.two_link`), read from accelerations;
for a compliant joint the spring, k_n (θ_rn − θ_n), the link root having no inertia of its own. With
Kelvin-Voigt damping the viscous part c_n EI_n κ'(0) is subtracted, κ(0) = −ψ''(0)·e_n in the
channel's sign (positive = τ_n in static equilibrium).

References
----------
C. J. Damaren, "Modal properties and control system design for two-link
flexible manipulators", Int. J. Robotics Research 17(6), 1998, pp. 667-678.
T. R. Kane, R. R. Ryan, A. K. Banerjee, "Dynamics of a cantilever beam attached
to a moving base", J. Guidance, Control and Dynamics 10(2), 1987, pp. 139-151.
S. S. Antman, *Nonlinear Problems of Elasticity*, 2nd ed., Springer, 2005, ch. 4.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as la

from flexsim.model import kinematics
from flexsim.model.flexible import kernel
from flexsim.model.flexible.links import LinkModes, link_modes

#: output channels with units (shared/formats/measurement.md)
CHANNELS = {"joint_angle_1": "rad", "joint_angle_2": "rad", "tip_x": "m", "tip_y": "m",
            "root_moment_1": "N m", "root_moment_2": "N m"}


#: kinematics of the link's tangent (module docstring)
GEOMETRIES = ("exact", "quadratic", "linear")


@dataclass(frozen=True)
class Terms:
    """Geometric terms kept in the equations (module docstring)."""

    #: ``"exact"``, ``"quadratic"`` (second-order foreshortening) or ``"linear"`` (none)
    geometry: str = "exact"
    #: Coriolis acceleration 2 α' S r' of the elastic velocity
    coriolis: bool = True

    def __post_init__(self) -> None:
        if self.geometry not in GEOMETRIES:
            raise ValueError(f"geometry must be one of {GEOMETRIES}; got {self.geometry!r}")


def _rotate(angle, v):
    """R(angle) v for angle shape (b,) and v shape (b, 2)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], axis=-1)


class TwoLinkArm:
    """The nonlinear two-link arm (module docstring); build with :func:`two_link_arm`.

    Both links' quadrature points (and, last of each link, its tip with the tip
    body's mass) are stacked in one set of arrays, so that one evaluation is a
    few dozen array operations for any batch of states.

    Attributes
    ----------
    params
        Parameters by dotted name [SI].
    links
        The two :class:`~flexsim.model.flexible.links.LinkModes`.
    terms
        The geometric :class:`Terms` kept.
    n
        Number of coordinates, 2 + n_1 + n_2.
    K
        Stiffness matrix blockdiag(0, K_ee1, K_ee2) of the linear curvature and the joint springs, shape (n, n).
    C
        Damping matrix: Kelvin-Voigt blockdiag(0, c_1 K_ee1, c_2 K_ee2) and the joints' viscous friction.
    kelvin_voigt
        (c_1, c_2) [s]: bending damping moment EI_n c_n κ' of each link.
    gravity, joint_viscous, joint_coulomb, coulomb_smoothing, joint_stiffness
        The effects (module docstring; :class:`~flexsim.model.flexible.description.NonlinearTwoLink`).
    drive
        The coordinate τ_n drives, friction acts on and encoder n reads: θ_n, or θ_rn with compliance.
    rotor
        The rotor coordinate θ_rn of joint n, −1 for a rigid joint.
    """

    def __init__(self, params: dict[str, float], links: tuple[LinkModes, LinkModes], terms: Terms = Terms(),
                 kelvin_voigt=0.0, gravity: float = 0.0, joint_viscous=(0.0, 0.0), joint_coulomb=(0.0, 0.0),
                 coulomb_smoothing: float = 1e-2, joint_stiffness=(np.inf, np.inf)) -> None:
        props = kinematics.TwoLinkProperties.from_params(params)
        self.params, self.props, self.terms, self.links = dict(params), props, terms, links
        self.kelvin_voigt = tuple(float(c) for c in np.broadcast_to(np.asarray(kelvin_voigt, dtype=float), (2,)))
        self.gravity = float(gravity)
        self.joint_viscous = tuple(float(b) for b in joint_viscous)
        self.joint_coulomb = tuple(float(t) for t in joint_coulomb)
        self.coulomb_smoothing = float(coulomb_smoothing)
        self.joint_stiffness = tuple(float(k) for k in joint_stiffness)
        if self.coulomb_smoothing <= 0:
            raise ValueError(f"coulomb_smoothing must be > 0 rad/s; got {coulomb_smoothing!r}")
        n1, n2 = links[0].n, links[1].n
        self.e1 = slice(2, 2 + n1)
        self.e2 = slice(2 + n1, 2 + n1 + n2)
        compliant = [j for j in range(2) if np.isfinite(self.joint_stiffness[j])]
        for j in compliant:
            if not props.rotor_inertia[j] > 0:
                raise ValueError(f"joint compliance at joint {j + 1} needs rotor{j + 1}.inertia > 0 (the rotor is a "
                                 f"coordinate of its own); got {props.rotor_inertia[j]!r}")
        self.rotor = np.full(2, -1, dtype=np.int64)
        for i, j in enumerate(compliant):
            self.rotor[j] = 2 + n1 + n2 + i
        self.n = 2 + n1 + n2 + len(compliant)
        self.drive = np.array([self.rotor[j] if self.rotor[j] >= 0 else j for j in range(2)], dtype=np.int64)
        # the rotor inertias that turn with the link frames (0 where the rotor is a coordinate of its own)
        frame_rotor = [0.0 if self.rotor[j] >= 0 else props.rotor_inertia[j] for j in range(2)]
        self._frame_rotor_inertia = tuple(frame_rotor)
        k1, k2 = links[0].x.size + 1, links[1].x.size + 1
        self.k1 = k1
        self.tip1, self.tip2 = k1 - 1, k1 + k2 - 1
        # rotor 2's mass sits at the tip of link 1 with the tip body (same point)
        tips = (props.tip_mass[0] + props.rotor_mass[1], props.tip_mass[1])
        self.mass = np.concatenate([np.append(L.point_mass, m) for L, m in zip(links, tips)])
        self.fine_dpsi = la.block_diag(*(L.fine_dpsi for L in links))  # φ at the integration points, (j, ne)
        self.integration = la.block_diag(*(L.integration for L in links))  # (k, j)
        self.Phi = la.block_diag(*(L.Phi[None] for L in links)).T  # (ne, 2)
        if links[0].x.size != links[1].x.size or links[0].length != links[1].length:
            self._structured = False  # the dense integration matrix
        else:
            self._structured = True
            self._E = links[0].x.size // links[0].partial_weights.shape[0]
            self._wh = np.stack([L.whole_weights for L in links])[:, None, :]  # (2, 1, points)
            self._wp = np.stack([L.partial_weights for L in links])[:, None, :, :]  # (2, 1, points, points)
            # the compiled form of _inertia (flexsim.model.flexible.kernel)
            self._kernel_args = (
                np.ascontiguousarray(links[0].fine_dpsi), np.ascontiguousarray(links[1].fine_dpsi),
                np.ascontiguousarray(links[0].Phi), np.ascontiguousarray(links[1].Phi),
                np.ascontiguousarray(self._wh[:, 0]), np.ascontiguousarray(self._wp[:, 0]),
                self._E, self._wp.shape[2], self.mass,
                np.array([*frame_rotor, *props.tip_inertia], dtype=float),
                kernel.GEOMETRY_CODES[terms.geometry], bool(terms.coriolis), self.gravity)
            self._kernel_args_inertia = self._kernel_args[:-1] + (0.0,)  # without gravity: M(q)
        #: evaluate the inertia forces by the compiled kernel (equal links) or by numpy
        self.compiled = self._structured
        self.link_of_point = np.repeat([0, 1], [k1, k2])
        self.K = np.zeros((self.n, self.n))
        self.K[self.e1, self.e1] = links[0].K_ee
        self.K[self.e2, self.e2] = links[1].K_ee
        self.C = np.zeros((self.n, self.n))
        self.C[self.e1, self.e1] = self.kelvin_voigt[0] * links[0].K_ee
        self.C[self.e2, self.e2] = self.kelvin_voigt[1] * links[1].K_ee
        for j in range(2):
            d = self.drive[j]
            self.C[d, d] += self.joint_viscous[j]
            if self.rotor[j] >= 0:  # the spring ½ k (θ_rn − θ_n)²
                r, k = self.rotor[j], self.joint_stiffness[j]
                self.K[np.ix_([j, r], [j, r])] += k * np.array([[1.0, -1.0], [-1.0, 1.0]])
        self._joints = (self.drive, self.rotor, np.array(props.rotor_inertia, dtype=float),
                        np.array(self.joint_coulomb, dtype=float), self.coulomb_smoothing)
        #: the Coulomb slopes of the last :meth:`damping` (the integrator's factored matrix), for :meth:`newton_correction`
        self._slope0 = np.zeros(2)

    # ----- pieces ------------------------------------------------------------------------
    def _integrate(self, g):
        """Σ_j C_kj g_j: the integrals of g (m, j) from the roots to every point, shape (m, k).

        Structured as the dense C (links.py): whole elements by a cumulative sum, then the
        part of each point's own element."""
        if not self._structured:
            return g @ self.integration.T
        m, E, P = g.shape[0], self._E, self._wh.shape[-1]
        G = g.reshape(m, 2, E, P)
        whole = (G * self._wh).sum(axis=-1)  # (m, 2, E)
        partial = np.einsum("mlei,lgi->mleg", G, self._wp[:, 0])  # (m, 2, E, P)
        nodes = np.cumsum(whole, axis=-1)
        start = np.concatenate([np.zeros((m, 2, 1)), nodes[..., :-1]], axis=-1)
        points = (start[..., None] + partial).reshape(m, 2, E * P)
        return np.concatenate([points, nodes[..., -1:]], axis=-1).reshape(m, -1)

    def _integrate_adjoint(self, f):
        """Σ_k f_k C_kj: forces at the points carried to the integration points, shape (m, j) for f (m, k)."""
        if not self._structured:
            return f @ self.integration
        m, E, P = f.shape[0], self._E, self._wh.shape[-1]
        f = f.reshape(m, 2, E * P + 1)
        fp = f[..., :-1].reshape(m, 2, E, P)
        per_element = fp.sum(axis=-1)
        tail = np.cumsum(per_element[..., ::-1], axis=-1)[..., ::-1] - per_element + f[..., -1:]
        whole = tail[..., None] * self._wh
        partial = np.einsum("mleg,lgi->mlei", fp, self._wp[:, 0])
        return (whole + partial).reshape(m, -1)

    def _tangent(self, phi):
        """(X, Y) of the tangent at angles φ and their first and second derivatives in φ."""
        g = self.terms.geometry
        if g == "exact":
            c, s = np.cos(phi), np.sin(phi)
            return c, s, -s, c, -c, -s
        one, zero = np.ones_like(phi), np.zeros_like(phi)
        if g == "quadratic":
            return 1.0 - 0.5 * phi * phi, phi, -phi, one, -one, zero
        return one, phi, zero, one, zero, zero

    def _inertia(self, q, v, a, gravity: bool = True):
        """Generalized inertia (and gravity) forces of the links, bodies and the rotors turning with the link
        frames (b, n), and F·∂²r/∂φ² at the points (b, j) (the geometric stiffness)."""
        q, v, a = (np.atleast_2d(np.asarray(x, dtype=float)) for x in (q, v, a))
        if self.compiled:
            return kernel.inertia_forces(np.ascontiguousarray(q), np.ascontiguousarray(v), np.ascontiguousarray(a),
                                         *(self._kernel_args if gravity else self._kernel_args_inertia))
        return self._inertia_numpy(q, v, a, self.gravity if gravity else 0.0)

    def _inertia_numpy(self, q, v, a, g=0.0):
        """:meth:`_inertia` in numpy: the readable statement of the equations (module docstring)."""
        b = q.shape[0]
        J_r1, J_r2 = self._frame_rotor_inertia
        J_t1, J_t2 = self.props.tip_inertia
        e = slice(2, self.e2.stop)
        E3 = np.concatenate([q[:, e], v[:, e], a[:, e]])  # (3b, ne): e, e', e''
        D = E3 @ self.fine_dpsi.T
        p, dp, ddp = D[:b], D[b:2 * b], D[2 * b:]  # φ, φ', φ'' at the integration points
        X, Y, X1, Y1, X2, Y2 = self._tangent(p)
        dp2 = dp * dp
        R = self._integrate(np.concatenate([X, Y, X1 * dp, Y1 * dp, X1 * ddp + X2 * dp2, Y1 * ddp + Y2 * dp2]))
        rx, ry, drx, dry, ddrx, ddry = (R[i * b:(i + 1) * b] for i in range(6))
        tip = E3 @ self.Phi  # φ(ℓ) of both links, and rates
        phi, dphi, ddphi = tip[:b], tip[b:2 * b], tip[2 * b:]
        # frame rates: α1 = θ1, α2 = θ1 + φ1 + θ2
        om = np.stack([v[:, 0], v[:, 0] + dphi[:, 0] + v[:, 1]], axis=-1)
        al = np.stack([a[:, 0], a[:, 0] + ddphi[:, 0] + a[:, 1]], axis=-1)
        om_k, al_k = om[:, self.link_of_point], al[:, self.link_of_point]
        cor = 2.0 * om_k if self.terms.coriolis else 0.0
        om2 = om_k * om_k
        # ã = α'' S r − α'² r + 2 α' S r' + r''  (S r = (−r_y, r_x))
        ax = -al_k * ry - om2 * rx - cor * dry + ddrx
        ay = al_k * rx - om2 * ry + cor * drx + ddry
        # gravity: the base accelerates by +g ŷ, seen in F_1 as R(θ1)^T (0, g); link 2 inherits it at its origin
        ax[:, :self.k1] += (g * np.sin(q[:, 0]))[:, None]
        ay[:, :self.k1] += (g * np.cos(q[:, 0]))[:, None]
        # origin of link 2: the tip of link 1, its acceleration turned into F_2 by −γ = −(φ1 + θ2)
        gamma = phi[:, 0] + q[:, 1]
        c, sn = np.cos(gamma), np.sin(gamma)
        t1x, t1y = ax[:, self.tip1].copy(), ay[:, self.tip1].copy()
        k1 = self.k1
        ax[:, k1:] += (c * t1x + sn * t1y)[:, None]
        ay[:, k1:] += (-sn * t1x + c * t1y)[:, None]
        fx, fy = self.mass * ax, self.mass * ay
        F2x, F2y = fx[:, k1:].sum(axis=1), fy[:, k1:].sum(axis=1)
        torque_t2 = J_t2 * (al[:, 1] + ddphi[:, 1])
        M2 = (rx[:, k1:] * fy[:, k1:] - ry[:, k1:] * fx[:, k1:]).sum(axis=1) + torque_t2 + J_r2 * al[:, 1]
        # link 2's resultant acts on the tip of link 1 (in F_1: turned by +γ)
        fx[:, self.tip1] += c * F2x - sn * F2y
        fy[:, self.tip1] += sn * F2x + c * F2y
        torque_t1 = J_t1 * (a[:, 0] + ddphi[:, 0])
        M1 = (rx[:, :k1] * fy[:, :k1] - ry[:, :k1] * fx[:, :k1]).sum(axis=1) + torque_t1 + J_r1 * a[:, 0]
        Q = np.zeros_like(q)
        Q[:, 0] = M1 + M2
        Q[:, 1] = M2
        Fx, Fy = np.split(self._integrate_adjoint(np.concatenate([fx, fy])), 2)  # carried to the integration points
        Q[:, e] = (Fx * X1 + Fy * Y1) @ self.fine_dpsi + np.stack([torque_t1 + M2, torque_t2], axis=-1) @ self.Phi.T
        return Q, Fx * X2 + Fy * Y2

    def joint_forces(self, v, a, tau) -> np.ndarray:
        """The rotors of compliant joints, the joints' Coulomb friction and −B τ, shape (b, n) (module docstring;
        compiled: :func:`flexsim.model.flexible.kernel.joint_forces`)."""
        v, a, tau = (np.atleast_2d(np.asarray(x, dtype=float)) for x in (v, a, tau))
        R = np.zeros((v.shape[0], self.n))
        J_r = self.props.rotor_inertia
        Phi1 = self.links[0].Phi
        if self.rotor[0] >= 0:
            R[:, self.rotor[0]] += J_r[0] * a[:, self.rotor[0]]
        if self.rotor[1] >= 0:  # α_r2 = θ1 + φ1(ℓ1) + θ_r2; partial angular velocities 1 (θ1, θ_r2) and Φ1 (e_1)
            torque = J_r[1] * (a[:, 0] + a[:, self.e1] @ Phi1 + a[:, self.rotor[1]])
            R[:, self.rotor[1]] += torque
            R[:, 0] += torque
            R[:, self.e1] += torque[:, None] * Phi1
        R[:, self.drive] += self.friction_torques(v)[1] - tau
        return R

    def friction_torques(self, v) -> tuple[np.ndarray, np.ndarray]:
        """(viscous b_n θ_n', Coulomb T_c,n tanh(θ_n'/ω_s)) [N m] of each joint's bearing, shapes (b, 2)."""
        rate = np.atleast_2d(v)[:, self.drive]
        return (np.asarray(self.joint_viscous) * rate,
                np.asarray(self.joint_coulomb) * np.tanh(rate / self.coulomb_smoothing))

    # ----- the equations -----------------------------------------------------------------
    def inertia(self, q, v, a) -> np.ndarray:
        """Generalized inertia forces M(q) a + h(q, v) [N m, N] (with the rotors of compliant joints, without
        gravity), shape (b, n) for q, v, a shape (b, n)."""
        Q = self._inertia(q, v, a, gravity=False)[0]
        return Q + self.joint_forces(np.zeros_like(Q), a, np.zeros((Q.shape[0], 2)))

    def elastic(self, q, v) -> np.ndarray:
        """Generalized elastic, Kelvin-Voigt and viscous-friction forces K q + C v (exact for the elastica),
        shape (b, n)."""
        q, v = (np.atleast_2d(np.asarray(x, dtype=float)) for x in (q, v))
        return q @ self.K.T + v @ self.C.T

    def tangent_stiffness(self, q) -> np.ndarray:
        """∂(∂U/∂q)/∂q = K [N/m, N, N m], shape (n, n)."""
        return self.K

    def geometric_stiffness(self, q, v, a) -> np.ndarray:
        """Σ_j (F_j · ∂²r/∂φ²) ψ'(ξ_j) ψ'(ξ_j)^T: the stiffness of the inertia forces carried along
        the link through its tangent (the part of ∂Q_inertia/∂q that grows with the mode number),
        shape (n, n); for the Newton matrix."""
        _, g = self._inertia(q, v, a)
        Kg = np.zeros((self.n, self.n))
        D = self.fine_dpsi
        e = slice(2, self.e2.stop)
        Kg[e, e] = (g[0] * D.T) @ D
        return Kg

    def damping(self, v=None) -> np.ndarray:
        """The damping of the Newton matrix, shape (n, n): C (Kelvin-Voigt, viscous friction) and, at rates v,
        the slope T_c,n/ω_s sech²(θ_n'/ω_s) of each joint's Coulomb friction."""
        if v is None or not any(self.joint_coulomb):
            self._slope0 = np.zeros(2)
            return self.C
        C = self.C.copy()
        x = np.asarray(v, dtype=float).reshape(-1)[self.drive] / self.coulomb_smoothing
        slope = np.asarray(self.joint_coulomb) / self.coulomb_smoothing / np.cosh(np.clip(x, -300, 300)) ** 2
        C[self.drive, self.drive] += slope
        self._slope0 = slope
        return C

    def newton_correction(self, V, dX, J_inv, h, A) -> np.ndarray:
        """The integrator's simplified Newton step dX (s, n) at stage rates V made exact in the Coulomb slopes
        (:func:`flexsim.model.flexible.kernel.coulomb_newton_step`; the Python loop and the compiled one call it)."""
        if not any(self.joint_coulomb):
            return dX
        return kernel.coulomb_newton_step(np.ascontiguousarray(dX), np.ascontiguousarray(V), J_inv, h, A,
                                          self._joints, self._slope0)

    def residual(self, q, v, a, tau) -> np.ndarray:
        """M(q) a + h(q, v) + ∂V_g/∂q + ∂U/∂q + C v + f_c(v) − B τ, shape (b, n); τ shape (b, 2) [N m]."""
        return self._inertia(q, v, a)[0] + self.elastic(q, v) + self.joint_forces(v, a, tau)

    def newton_stages(self, q, v, X, u, h, c, A, A2, J_inv, tol, max_iterations):
        """The integrator's simplified Newton on the stage accelerations, compiled
        (:func:`flexsim.model.flexible.kernel.newton_stages`); None without the compiled kernel."""
        if not self.compiled:
            return None
        return kernel.newton_stages(q, v, X, u, h, c, A, A2, J_inv, tol, max_iterations, self.K, self.C,
                                    self._joints, self._kernel_args, self._slope0)

    def run_steps(self, state, *steps):
        """The integrator's steps while its factors are reused, compiled
        (:func:`flexsim.model.flexible.kernel.run_steps`, for :meth:`GaussLegendre.run
        <flexsim.simulate.integrators.nonlinear.GaussLegendre.run>`); None without the compiled kernel (and
        ``run_steps(None)`` asks whether there is one)."""
        if not self.compiled:
            return None
        if state is None:
            return True
        *head, Q_out, V_out, A_out, exact, row, counters = steps
        return kernel.run_steps(state, *head, self.K, self.C, self._joints, self._kernel_args, self._slope0, Q_out,
                                V_out, A_out, exact, row, counters)

    def corrected_acceleration(self, q, v, a, u, M_inv, tol, iterations):
        """Accelerations by corrections with an approximate inverse mass matrix, compiled
        (:func:`flexsim.model.flexible.kernel.acceleration`); None without the compiled kernel."""
        if not self.compiled:
            return None
        return kernel.acceleration(q, v, a, u, M_inv, tol, iterations, self.K, self.C, self._joints,
                                   self._kernel_args)

    def mass_matrix(self, q) -> np.ndarray:
        """M(q) [kg, kg m, kg m²], shape (n, n): the inertia forces at q' = 0 against unit accelerations."""
        q = np.asarray(q, dtype=float).reshape(1, -1)
        eye = np.eye(self.n)
        M = self.inertia(np.repeat(q, self.n, axis=0), np.zeros((self.n, self.n)), eye).T
        return 0.5 * (M + M.T)

    # ----- outputs -----------------------------------------------------------------------
    def joint_frame_accelerations(self, q, v, a) -> np.ndarray:
        """(α1'', α2'') [rad/s²] of the link root frames, shape (b, 2)."""
        q, a = np.atleast_2d(q), np.atleast_2d(a)
        return np.stack([a[:, 0], a[:, 0] + a[:, self.e1] @ self.links[0].Phi + a[:, 1]], axis=-1)

    def root_moments(self, q, v, a, tau) -> tuple[np.ndarray, np.ndarray]:
        """(clamp reaction EI (κ + c κ')(0), elastic part EI κ(0)) [N m] at the root of each link, shapes (b, 2)
        (module docstring)."""
        q, v, tau = np.atleast_2d(q), np.atleast_2d(v), np.atleast_2d(tau)
        alpha = self.joint_frame_accelerations(q, v, a)
        viscous, coulomb = self.friction_torques(v)
        total = np.empty((q.shape[0], 2))
        for j in range(2):
            if self.rotor[j] >= 0:
                total[:, j] = self.joint_stiffness[j] * (q[:, self.rotor[j]] - q[:, j])
            else:
                total[:, j] = tau[:, j] - viscous[:, j] - coulomb[:, j] - self.props.rotor_inertia[j] * alpha[:, j]
        elastic = total.copy()
        for j, (link, e) in enumerate(zip(self.links, (self.e1, self.e2))):
            if self.kelvin_voigt[j]:  # the root moment is −EI ψ''(0)·e in the channel's sign (= τ_n in statics)
                elastic[:, j] += self.kelvin_voigt[j] * link.EI * (v[:, e] @ link.root_curvature)
        return total, elastic

    def tip_position(self, q) -> np.ndarray:
        """End-effector position (x, y) [m] in the base frame, shape (b, 2)."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        X, Y, *_ = self._tangent(q[:, 2:self.e2.stop] @ self.fine_dpsi.T)
        tips = self.integration[[self.tip1, self.tip2]].T  # (j, 2): the integral to each tip, the rows of C
        r = np.stack([X @ tips, Y @ tips], axis=-1)  # (b, tip, 2)
        phi1 = q[:, self.e1] @ self.links[0].Phi
        return _rotate(q[:, 0], r[:, 0]) + _rotate(q[:, 0] + phi1 + q[:, 1], r[:, 1])

    def point_heights(self, q) -> np.ndarray:
        """y [m] in the base frame of the mass points (:attr:`mass`: each link's quadrature points, then its tip),
        shape (b, k1 + k2)."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        X, Y, *_ = self._tangent(q[:, 2:self.e2.stop] @ self.fine_dpsi.T)
        Rx, Ry = np.split(self._integrate(np.concatenate([X, Y])), 2)
        k1 = self.k1
        a1 = q[:, 0][:, None]
        a2 = (q[:, 0] + q[:, self.e1] @ self.links[0].Phi + q[:, 1])[:, None]
        y1 = np.sin(a1) * Rx[:, :k1] + np.cos(a1) * Ry[:, :k1]
        y2 = y1[:, -1:] + np.sin(a2) * Rx[:, k1:] + np.cos(a2) * Ry[:, k1:]
        return np.concatenate([y1, y2], axis=1)

    def outputs(self, q, v, a, tau) -> dict[str, np.ndarray]:
        """The :data:`CHANNELS` at states q, v, a under torques τ, each shape (b,)."""
        q = np.atleast_2d(q)
        tip = self.tip_position(q)
        _, moment = self.root_moments(q, v, a, tau)
        return {"joint_angle_1": q[:, self.drive[0]], "joint_angle_2": q[:, self.drive[1]],
                "tip_x": tip[:, 0], "tip_y": tip[:, 1], "root_moment_1": moment[:, 0], "root_moment_2": moment[:, 1]}

    def energy(self, q, v) -> tuple[np.ndarray, np.ndarray]:
        """Kinetic ½ v^T M(q) v and potential energy [J] of each state, shapes (b,): the strain and joint
        springs' ½ q^T K q and gravity's Σ_k m_k g y_k (rotor 1 on the base, at y = 0)."""
        q, v = (np.atleast_2d(np.asarray(x, dtype=float)) for x in (q, v))
        T = np.array([0.5 * vi @ self.mass_matrix(qi) @ vi for qi, vi in zip(q, v)])
        V = 0.5 * np.einsum("bi,ij,bj->b", q, self.K, q)
        if self.gravity:
            V = V + self.gravity * self.point_heights(q) @ self.mass
        return T, V


def two_link_arm(params: dict[str, float], elements: int = 24, modes: int | None = 12, terms: Terms = Terms(),
                 kelvin_voigt=0.0, points: int = 4, **effects) -> TwoLinkArm:
    """Build the nonlinear two-link arm.

    Parameters
    ----------
    params
        Two-link parameters by dotted name (``models/damaren1998.toml``) [SI].
    elements
        Hermite elements of each link's mesh.
    modes
        Component modes kept per link (:func:`flexsim.model.flexible.links.link_modes`); None keeps
        every nodal DOF.
    terms
        Geometric terms kept.
    kelvin_voigt
        Bending damping c_kv [s] of both links, or (c_1, c_2) (0: undamped).
    points
        Gauss points per element for the link inertia.
    **effects
        ``gravity``, ``joint_viscous``, ``joint_coulomb``, ``coulomb_smoothing``, ``joint_stiffness``
        (:class:`TwoLinkArm`).
    """
    props = kinematics.TwoLinkProperties.from_params(params)
    tip_mass = (props.tip_mass[0] + props.rotor_mass[1], props.tip_mass[1])
    tip_inertia = (props.tip_inertia[0] + props.rotor_inertia[1], props.tip_inertia[1])
    links = tuple(link_modes(params[f"link{n}.length"], params[f"link{n}.mass"], params[f"link{n}.EI"], elements,
                             modes, points, tip_mass[n - 1], tip_inertia[n - 1]) for n in (1, 2))
    return TwoLinkArm(params, links, terms, kelvin_voigt, **effects)
