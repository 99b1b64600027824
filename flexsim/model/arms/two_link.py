"""The planar two-link flexible arm of Damaren (1998), linearized about a configuration θ̄.

Each link n is an Euler-Bernoulli beam clamped in its own joint frame F_n
(the paper's "cantilevered" modelling, eq. 13): its transverse deflection is
u_n(x, t) = Σ ψ_nβ(x) q_nβ(t) with ψ_nβ(0) = ψ'_nβ(0) = 0. At the outboard end
of link n sits a tip body (m_tn, J_tn: stator of the next joint or payload), at
joint n a rotor (m_rn, J_rn) turning with F_n. The joint angles θ1, θ2 are those
of the paper (θ2 from the tip tangent of link 1; ``flexsim.model.kinematics``).

Coordinates, in this order (``Model.dof_names``)::

    q = (θ1, θ2, q_e1, q_e2),   n2 = 2 + n_e1 + n_e2

with q_en the coordinates of the basis of link n (:data:`BASES`):

``hermite`` (default)
    ``elements`` Hermite Euler-Bernoulli elements per link, root node clamped;
    q_en = (w_1, w_1', ..., w_N, w_N') nodal deflections [m] and slopes [rad]
    in F_n. Eigenfrequencies converge at order 4 in h.
``cantilever``
    the exact clamped-free modes of the uniform beam, ``elements`` of them per
    link, normalized to ∫ψ² dx = ℓ (the paper's discretization, sec. 5).
``linear``
    one linear shape ψ = x per link on a torsional root spring k = 3 EI/ℓ (a
    rigid link on a root spring with the cantilever's static tip stiffness):
    the discretization of Lemma 2 (``elements`` must be 1).

Linearization about q̄ = (θ̄, 0) at rest (eq. 4) gives M(θ̄) δq'' + K δq = B τ,
with no constraints (G has 0 rows), B = [1 0]^T (τ only in the θ rows, eq. 1)
and K = blockdiag(0, K_ee1, K_ee2). M is assembled from the kinetic energy,
eqs. 16-23: the generalized velocities of the frames F_n and of the tip bodies,
linear in q', give ``velocity_rows`` R with v = R q'; each body adds R^T M_body R:

    link n:  (v_n, q_en')^T [[M_lnk,n, (0, P_n, H_n)^T], [., M_n,ee]] (v_n, q_en')   (eqs. 21-22)
    tip n:   v_tn^T diag(m_tn, m_tn, J_tn) v_tn                                      (eq. 20)
    rotor n: v_n^T diag(m_rn, m_rn, J_rn) v_n                                        (eq. 23)

with P_n = ρ_n ∫ψ, H_n = ρ_n ∫xψ, Ψ_n = ψ(ℓ_n), Φ_n = ψ'(ℓ_n) (eqs. 14-15).

API (stable; the exudyn backend cross-checks against it)
--------------------------------------------------------
``link_shapes(length, mass, EI, count, basis) -> LinkShapes``
    M_ee, K_ee, P, H, Ψ, Φ of one link.
``linearized_matrices(params, elements, theta, basis="hermite") -> LinearizedArm``
    M (and its parts per body), K, J_θ, J_e (base frame) at θ̄, the velocity
    rows and the DOF index layout.
``modal_quantities(params, elements, theta, mu=1.0, basis="hermite") -> ModalQuantities``
    unconstrained modes of eq. 5 (ω_α, q_α mass-normalized as in eqs. 6-7),
    b_α = J_θ θ_α, c_α = J_θ θ_α + μ J_e q_eα (eq. 12), ρ_α and J_α (eq. 33),
    and the Lemma 1 residual M_θθ J_θ^{-1} J_e − M_θe.
``build(params, elements, theta=None, basis="hermite") -> Model``
    the linear Model at θ̄ (default :data:`DEFAULT_CONFIGURATION`).

Channels of the linear model are *deviations* from the configuration (the
Model form has no constant term): joint_angle_n = δθ_n, tip_x/tip_y = δx, δy
= J_θ δθ + J_e δq_e in the base frame; the configuration θ̄ and its tip
position F(θ̄, 0) are ``model.info["configuration"]`` and
``model.info["tip_position"]``. root_moment_n is the reaction of the clamp of
link n on the link, the moment about joint n of the inertia forces of
everything outboard of the root of link n: row θ_n of (M − M_rotor-n inertia) a,
equal to τ_n − J_rn ω_n' by the θ_n equation (as the single link's
τ − I_h θ''); it is read from accelerations only, so a controller may feed it
back without an algebraic loop.

References
----------
C. J. Damaren, "Modal properties and control system design for two-link
flexible manipulators", Int. J. Robotics Research 17(6), 1998, pp. 667-678.
L. Meirovitch, *Elements of Vibration Analysis*, 2nd ed., 1986, sec. 5.10
(clamped-free beam modes, β_i ℓ roots of cos βℓ cosh βℓ = −1).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as la

from flexsim.model import kinematics
from flexsim.model.arms.base import ChannelDeclaration
from flexsim.model.arms.link_shapes import LinkShapes, link_shapes
from flexsim.model.form import Channel, Model
from flexsim.registry import Parameter

#: arm kind key used in model and measurement files
ARM = "two_link"

#: parameters of this arm kind (names of shared/formats/measurement.md), n = 1, 2
PARAMETERS = tuple(
    p
    for n in (1, 2)
    for p in (
        Parameter(f"link{n}.length", "m", f"length ℓ_{n} of link {n} (Damaren 1998, sec. 3)"),
        Parameter(f"link{n}.mass", "kg", f"mass m_ℓ{n} of the whole uniform link {n}"),
        Parameter(f"link{n}.EI", "N m^2", f"flexural rigidity (EI)_{n} of link {n}"),
        Parameter(f"tip{n}.mass", "kg", f"mass m_t{n} of the body at the outboard end of link {n}", positive=False),
        Parameter(f"tip{n}.inertia", "kg m^2", f"moment of inertia J_t{n} of that body about the link tip", positive=False),
        Parameter(f"rotor{n}.mass", "kg", f"mass m_r{n} of the rotor of joint {n}"
                  + (" (on the fixed base: does not enter)" if n == 1 else " (at the tip of link 1)"),
                  default=0.0, positive=False),
        Parameter(f"rotor{n}.inertia", "kg m^2", f"moment of inertia J_r{n} of the rotor of joint {n}", positive=False),
    )
)

#: channels of this arm kind, in the order of the format document's table
CHANNELS = (
    ChannelDeclaration("joint_torque_1", "N m", "input"),
    ChannelDeclaration("joint_torque_2", "N m", "input"),
    ChannelDeclaration("joint_angle_1", "rad"),
    ChannelDeclaration("joint_angle_2", "rad"),
    ChannelDeclaration("tip_x", "m"),
    ChannelDeclaration("tip_y", "m"),
    ChannelDeclaration("root_moment_1", "N m"),
    ChannelDeclaration("root_moment_2", "N m"),
)

INPUTS = tuple(c.name for c in CHANNELS if c.role == "input")

#: default configuration θ̄ = (θ1, θ2) [rad]: the L-shaped setpoint of the paper's sec. 5
DEFAULT_CONFIGURATION = (0.0, np.pi / 2)


# --------------------------------------------------------------------------- the arm at θ̄


@dataclass(frozen=True)
class LinearizedArm:
    """Matrices of the two-link arm linearized at θ̄ (module docstring).

    Attributes
    ----------
    theta
        Configuration θ̄ = (θ1, θ2) [rad].
    M, K
        Mass and stiffness matrices, shape (n2, n2); M symmetric positive definite.
    M_parts
        Contributions of each body to M: ``link1``, ``link2``, ``tip1``, ``tip2``, ``rotor1``, ``rotor2``.
    J_theta, J_e
        End-effector Jacobians in the base frame at (θ̄, 0), shapes (2, 2) and (2, n_e) (eq. 19).
    velocity_rows
        v = R q' for ``frame1``, ``tip1``, ``frame2``, ``tip2``: (v_x, v_y, ω) in the frame's own
        axes, each shape (3, n2) (eqs. 16-18).
    theta_dofs, elastic_dofs
        Indices of θ (0, 1) and of (q_e1, q_e2) in q.
    link_dofs
        Indices of q_e1 and of q_e2.
    shapes
        The two :class:`LinkShapes`.
    props
        Mass properties (:class:`flexsim.model.kinematics.TwoLinkProperties`).
    dof_names
        Names of the coordinates.
    basis, elements
        The discretization.
    """

    theta: tuple[float, float]
    M: np.ndarray
    K: np.ndarray
    M_parts: dict[str, np.ndarray]
    J_theta: np.ndarray
    J_e: np.ndarray
    velocity_rows: dict[str, np.ndarray]
    theta_dofs: np.ndarray
    elastic_dofs: np.ndarray
    link_dofs: tuple[np.ndarray, np.ndarray]
    shapes: tuple[LinkShapes, LinkShapes]
    props: kinematics.TwoLinkProperties
    dof_names: tuple[str, ...]
    basis: str
    elements: int

    @property
    def n2(self) -> int:
        """Number of coordinates."""
        return self.M.shape[0]

    def block(self, rows: str, cols: str) -> np.ndarray:
        """Partition of M (eq. 2): ``block("theta", "e")`` is M_θe; names ``theta`` and ``e``."""
        index = {"theta": self.theta_dofs, "e": self.elastic_dofs}
        return self.M[np.ix_(index[rows], index[cols])]


def _body(mass: float, inertia: float) -> np.ndarray:
    return np.diag([mass, mass, inertia])


def linearized_matrices(params: dict[str, float], elements: int, theta=DEFAULT_CONFIGURATION,
                        basis: str = "hermite") -> LinearizedArm:
    """Mass and stiffness matrices and Jacobians of the two-link arm at θ̄, from the kinetic energy (eqs. 16-23).

    Parameters
    ----------
    params
        The :data:`PARAMETERS` by dotted name [SI units].
    elements
        Elements (or modes, basis ``cantilever``) per link.
    theta
        Configuration θ̄ = (θ1, θ2) [rad].
    basis
        One of :data:`BASES`.

    Returns
    -------
    LinearizedArm
    """
    props = kinematics.TwoLinkProperties.from_params(params)
    t1, t2 = (float(v) for v in theta)
    shapes = tuple(
        link_shapes(params[f"link{n}.length"], params[f"link{n}.mass"], params[f"link{n}.EI"], elements, basis)
        for n in (1, 2)
    )
    s1, s2 = shapes
    n1, ne2 = s1.n, s2.n
    n2 = 2 + n1 + ne2
    e1 = np.arange(2, 2 + n1)
    e2 = np.arange(2 + n1, n2)
    l1, l2 = props.length
    c, s = np.cos(t2), np.sin(t2)

    def row(theta_coef=(0.0, 0.0), link1=None, link2=None) -> np.ndarray:
        r = np.zeros(n2)
        r[:2] = theta_coef
        if link1 is not None:
            r[e1] = link1
        if link2 is not None:
            r[e2] = link2
        return r

    zero = np.zeros(n2)
    # eq. 16: frame 1 and tip body 1, in F1
    frame1 = np.array([zero, zero, row((1.0, 0.0))])
    vy1 = row((l1, 0.0), link1=s1.Psi)  # transverse velocity of the tip of link 1, in F1
    tip1 = np.array([zero, vy1, row((1.0, 0.0), link1=s1.Phi)])
    # eq. 17: frame 2 (origin at the tip of link 1, turned by θ2 from the tip tangent), in F2
    omega2 = row((1.0, 1.0), link1=s1.Phi)
    frame2 = np.array([s * vy1, c * vy1, omega2])
    # eq. 18: tip body 2, in F2
    tip2 = np.array([s * vy1, c * vy1 + l2 * omega2 + row(link2=s2.Psi), omega2 + row(link2=s2.Phi)])

    parts: dict[str, np.ndarray] = {}
    for n, (frame, sh, dofs) in enumerate(((frame1, s1, e1), (frame2, s2, e2)), start=1):
        m, length = props.link_mass[n - 1], props.length[n - 1]
        ne = sh.n
        body = np.zeros((3 + ne, 3 + ne))  # eqs. 21-22 in (v_x, v_y, ω, q_e')
        body[:3, :3] = m * np.array([[1, 0, 0], [0, 1, length / 2], [0, length / 2, length**2 / 3]])
        body[1, 3:] = body[3:, 1] = sh.P
        body[2, 3:] = body[3:, 2] = sh.H
        body[3:, 3:] = sh.M_ee
        L = np.zeros((3 + ne, n2))
        L[:3] = frame
        L[3 + np.arange(ne), dofs] = 1.0
        parts[f"link{n}"] = L.T @ body @ L
    parts["tip1"] = tip1.T @ _body(props.tip_mass[0], props.tip_inertia[0]) @ tip1
    parts["tip2"] = tip2.T @ _body(props.tip_mass[1], props.tip_inertia[1]) @ tip2
    parts["rotor1"] = frame1.T @ _body(props.rotor_mass[0], props.rotor_inertia[0]) @ frame1
    parts["rotor2"] = frame2.T @ _body(props.rotor_mass[1], props.rotor_inertia[1]) @ frame2
    M = sum(parts.values())
    M = 0.5 * (M + M.T)
    K = np.zeros((n2, n2))
    K[np.ix_(e1, e1)] = s1.K_ee
    K[np.ix_(e2, e2)] = s2.K_ee
    # eq. 19: tip velocity in the base frame, ρ' = C_02 (tip-2 velocity in F2)
    a = t1 + t2
    C02 = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    J = C02 @ tip2[:2]
    dof_names = ("theta1", "theta2") + tuple(f"link1.{x}" for x in s1.names) + tuple(f"link2.{x}" for x in s2.names)
    return LinearizedArm(
        theta=(t1, t2), M=M, K=K, M_parts=parts, J_theta=J[:, :2], J_e=J[:, 2:],
        velocity_rows={"frame1": frame1, "tip1": tip1, "frame2": frame2, "tip2": tip2},
        theta_dofs=np.arange(2), elastic_dofs=np.arange(2, n2), link_dofs=(e1, e2), shapes=shapes, props=props,
        dof_names=dof_names, basis=basis, elements=int(elements),
    )


@dataclass(frozen=True)
class ModalQuantities:
    """Unconstrained vibration modes at θ̄ and their input/output vectors (eqs. 5-12, 33).

    Attributes
    ----------
    omega
        ω_α [rad/s], ascending, shape (N_e,) (rigid modes excluded); ``inf`` for a coordinate
        without inertia of its own (basis ``linear`` with a rotor inertia J_rn = 0).
    shapes
        q_α = col{θ_α, q_eα}, columns, shape (n2, N_e); q_α^T M q_β = δ_αβ (eq. 6),
        sign fixed so that the largest |entry| of q_eα is positive.
    theta_alpha, qe_alpha
        The joint (2, N_e) and elastic (n_e, N_e) parts.
    b_alpha, c_alpha
        J_θ θ_α and J_θ θ_α + μ J_e q_eα, shape (2, N_e) (eq. 12).
    rho_alpha
        Tip motion J_θ θ_α + J_e q_eα of each mode (μ = 1), shape (2, N_e) (eq. 33).
    J_alpha
        ‖ρ_α‖ / ‖J_θ θ_α‖, shape (N_e,) (eq. 33).
    mu
        The μ of c_α.
    lemma1_residual
        M_θθ J_θ^{-1} J_e − M_θe, shape (2, n_e): zero iff every mode has a node at the tip (Lemma 1);
        NaN where J_θ is singular (θ̄2 = 0, π).
    arm
        The :class:`LinearizedArm`.
    """

    omega: np.ndarray
    shapes: np.ndarray
    theta_alpha: np.ndarray
    qe_alpha: np.ndarray
    b_alpha: np.ndarray
    c_alpha: np.ndarray
    rho_alpha: np.ndarray
    J_alpha: np.ndarray
    mu: float
    lemma1_residual: np.ndarray
    arm: LinearizedArm = field(repr=False)

    @property
    def frequencies_hz(self) -> np.ndarray:
        """ω_α / 2π [Hz]."""
        return self.omega / (2 * np.pi)


def modal_quantities(params: dict[str, float], elements: int, theta=DEFAULT_CONFIGURATION, mu: float = 1.0,
                     basis: str = "hermite") -> ModalQuantities:
    """Unconstrained modes of eq. 5 with b_α, c_α (eq. 12) and J_α (eq. 33) at θ̄.

    The elastic modes are solved on the joint-free subspace: the θ rows of eq. 5
    (K has none) give M_θθ θ_α + M_θe q_eα = 0, so θ_α = −M_θθ^{-1} M_θe q_eα and
    K_ee q_eα = ω_α² (M_ee − M_eθ M_θθ^{-1} M_θe) q_eα — the rigid modes Q_r = [1 0]^T
    are removed exactly, and q_α^T M q_α equals q_eα^T (Schur complement) q_eα.

    Parameters
    ----------
    params, elements, theta, basis
        As :func:`linearized_matrices`.
    mu
        μ of the μ-tip output (eq. 3); 1 is the true tip rate.
    """
    arm = linearized_matrices(params, elements, theta, basis)
    Mtt = arm.block("theta", "theta")
    Mte = arm.block("theta", "e")
    Mee = arm.block("e", "e")
    Kee = arm.K[np.ix_(arm.elastic_dofs, arm.elastic_dofs)]
    X = la.solve(Mtt, Mte, assume_a="pos")  # M_θθ^{-1} M_θe
    Mhat = Mee - Mte.T @ X
    Mhat = 0.5 * (Mhat + Mhat.T)
    scale = np.linalg.eigvalsh(Mee)[-1]
    if np.linalg.eigvalsh(Mhat)[0] > 1e-10 * scale:
        w2, qe = la.eigh(Kee, Mhat)
    else:
        # M̂_ee singular: a coordinate moves like a joint with no rotor inertia (basis ``linear``
        # with J_rn = 0, Lemma 2). Solve M̂ q = λ K q (K_ee is positive definite); λ = 0 are modes of
        # infinite frequency, normalized to q^T K q = 1; the others are rescaled to q^T M q = 1.
        lam, qe = la.eigh(Mhat, Kee)
        lam, qe = lam[::-1], qe[:, ::-1]
        finite = lam > 1e-10 * la.eigh(Mee, Kee, eigvals_only=True)[-1]  # λ <= λ_max(M_ee, K_ee)
        w2 = np.full(lam.size, np.inf)
        w2[finite] = 1.0 / lam[finite]
        qe = qe.copy()
        qe[:, finite] /= np.sqrt(lam[finite])
    # fix the sign of each mode: largest |entry| of q_eα positive (results reproducible everywhere)
    pivot = np.argmax(np.abs(qe), axis=0)
    qe = qe * np.sign(qe[pivot, np.arange(qe.shape[1])])
    th = -X @ qe
    shapes = np.vstack([th, qe])
    b = arm.J_theta @ th
    rho = b + arm.J_e @ qe
    c = b + mu * (arm.J_e @ qe)
    J_alpha = np.linalg.norm(rho, axis=0) / np.linalg.norm(b, axis=0)
    if np.linalg.cond(arm.J_theta) < 1e12:
        residual = Mtt @ la.solve(arm.J_theta, arm.J_e) - Mte
    else:  # θ̄2 = 0 or π: J_θ singular, Lemma 1 does not apply
        residual = np.full(Mte.shape, np.nan)
    return ModalQuantities(
        omega=np.sqrt(np.clip(w2, 0.0, None)), shapes=shapes, theta_alpha=th, qe_alpha=qe, b_alpha=b, c_alpha=c,
        rho_alpha=rho, J_alpha=J_alpha, mu=float(mu), lemma1_residual=residual, arm=arm,
    )


# --------------------------------------------------------------------------- the Model


def build(params: dict[str, float], elements: int, theta=None, basis: str = "hermite") -> Model:
    """Assemble the two-link arm linearized at θ̄.

    Parameters
    ----------
    params
        :data:`PARAMETERS` by dotted name [SI units].
    elements
        Hermite elements per link (modes per link for basis ``cantilever``).
    theta
        Configuration θ̄ [rad]; :data:`DEFAULT_CONFIGURATION` (0, π/2) when None.
    basis
        One of :data:`BASES`.

    Returns
    -------
    Model
        No constraints; inputs ``joint_torque_1``, ``joint_torque_2``; channels
        (deviations from θ̄) ``joint_angle_1/2``, ``joint_rate_1/2``, ``tip_x``,
        ``tip_y``, ``root_moment_1/2``, ``joint_torque_1/2``.
    """
    theta = DEFAULT_CONFIGURATION if theta is None else tuple(float(v) for v in theta)
    arm = linearized_matrices(params, elements, theta, basis)
    n2 = arm.n2

    def unit(i: int, size: int = n2) -> np.ndarray:
        e = np.zeros(size)
        e[i] = 1.0
        return e

    B = np.zeros((n2, 2))
    B[0, 0] = B[1, 1] = 1.0
    J = np.hstack([arm.J_theta, arm.J_e])
    Jr = arm.props.rotor_inertia
    omega_rows = (arm.velocity_rows["frame1"][2], arm.velocity_rows["frame2"][2])
    channels = {}
    for n in (1, 2):
        i = n - 1
        channels[f"joint_angle_{n}"] = Channel(f"joint_angle_{n}", "rad", q=unit(i), doc=f"δθ{n} (deviation from θ̄{n})")
        channels[f"joint_rate_{n}"] = Channel(f"joint_rate_{n}", "rad/s", v=unit(i), doc=f"θ{n}'")
    channels["tip_x"] = Channel("tip_x", "m", q=J[0].copy(), doc="δx of the end-effector in the base frame (deviation from F(θ̄, 0))")
    channels["tip_y"] = Channel("tip_y", "m", q=J[1].copy(), doc="δy of the end-effector in the base frame")
    for n in (1, 2):
        i = n - 1
        outboard = arm.M[i] - Jr[i] * omega_rows[i][i] * omega_rows[i]
        channels[f"root_moment_{n}"] = Channel(
            f"root_moment_{n}", "N m", a=outboard,
            doc=f"bending moment at the root of link {n}: reaction of its clamp, = τ{n} − J_r{n} ω{n}'",
        )
    for n in (1, 2):
        channels[f"joint_torque_{n}"] = Channel(f"joint_torque_{n}", "N m", r=unit(n - 1, 2), doc=f"applied joint torque τ{n}")
    fields, coords = {}, {}
    for n, (sh, dofs) in enumerate(zip(arm.shapes, arm.link_dofs), start=1):
        matrix = np.zeros((sh.field.shape[0], n2))
        matrix[:, dofs] = sh.field
        fields[f"deflection_{n}"] = matrix
        coords[f"deflection_{n}"] = sh.coordinates
    return Model(
        arm=ARM, M=arm.M, C=np.zeros((n2, n2)), K=arm.K, B=B, inputs=INPUTS, G=np.zeros((0, n2)),
        channels=channels, dof_names=arm.dof_names, params=dict(params),
        info={
            "configuration": arm.theta,
            "tip_position": kinematics.forward(arm.props, arm.theta),
            "channels_are_deviations": True,
            "linearized": arm,
            "basis": basis,
            "elements": int(elements),
            "theta_dofs": arm.theta_dofs,
            "link_dofs": arm.link_dofs,
            "field_matrices": fields,
            "field_coordinates": coords,
        },
    )
