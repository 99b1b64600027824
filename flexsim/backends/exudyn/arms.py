"""The arms as exudyn multibody systems: the constrained arm (Liu 2016) and the two-link arm (Damaren 1998).

``constrained_single_link`` (Liu 2016)
    Hub (rigid body, inertia I_h) on a revolute joint to ground, the link
    clamped to it, its tip held on the surface y = 0 by a coordinate
    constraint on the tip node (sliding along the surface is free). The
    contact force λ is the constraint's Lagrange multiplier, the root moment
    the reaction torque of the clamp; both signs calibrated by a static case
    (:data:`CONTACT_SIGN`, :data:`ROOT_MOMENT_SIGN`, tests/test_exudyn_backend.py).
``two_link`` (Damaren 1998)
    Rotor 1 (J_r1) on a revolute joint to ground; link 1 clamped to it;
    the tip body of link 1 (m_t1, J_t1) clamped to the end of link 1; rotor 2
    (m_r2, J_r2) on a revolute joint to that body; link 2 clamped to rotor 2;
    the tip body (payload) m_t2, J_t2 clamped to the end of link 2. Joint
    torque τ1 acts on rotor 1; τ2 on rotor 2 and −τ2 on the tip body of
    link 1. θ1 is the angle of rotor 1, θ2 the angle of rotor 2 from the tip
    body of link 1 (the encoder angle of :mod:`flexsim.model.kinematics`).

Links are ``ObjectANCFCable2D`` elements (the default, ``beam = "ancf"``): a
cubic Hermite interpolation of the position with consistent translational
mass and Euler-Bernoulli bending, so that linearized about a straight link at
rest the transverse part is flexible's Hermite element exactly; the
frequencies agree with flexsim's FE to round-off at equal refinement. The
element has an axial stiffness EA, which flexsim's links do not (they are
inextensible): EA = ``axial_stiffness_ratio`` · EI/ℓ² (default 1e6), which
moves the bending frequencies of a bent two-link arm by less than 5e-5, of a
straight link not at all (docs/exudyn_backend.md).
``beam = "ge"`` uses ``ObjectBeamGeometricallyExact2D`` (Simo-Reissner:
shear and rotary inertia, about twice as fast per element, not the same
discretization).


Adding an arm: a subclass of :class:`flexsim.backends.exudyn.arm.ExudynArm` here
and its entry in :data:`ARMS`.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

from flexsim.backends.exudyn.arm import CONTACT_SIGN, ROOT_MOMENT_SIGN, ExudynArm
from flexsim.backends.exudyn.builder import normal, rotation
from flexsim.backends.exudyn.options import ExudynOptions
from flexsim.errors import PluginError


class ConstrainedArm(ExudynArm):
    """Liu (2016): hub, link, tip on the surface y = 0 (module docstring)."""

    arm = "constrained_single_link"
    inputs = ("hub_torque",)
    channels = {"hub_angle": "rad", "hub_rate": "rad/s", "contact_force": "N", "root_moment": "N m",
                "tip_deflection": "m"}
    rigid_modes = 0

    def _build(self) -> None:
        p, b, opt = self.params, self.builder, self.options
        length, rho, EI, Ih = p["link.length"], p["link.mass_per_length"], p["link.EI"], p["hub.inertia"]
        link = b.link((0.0, 0.0), 0.0, length, rho * length, EI, self.elements)
        self.link_nodes = list(link["nodes"])
        self._elastic = set(link["elements"])
        if opt.beam == "ancf":
            hub_node, hub = b.rigid_body((0.0, 0.0), 0.0, 0.0, Ih)
            b.pivot(b.ground_position(), b.body_position(hub))
            self.clamp = b.clamp(hub, link["nodes"][0])
            self._actuator("hub_torque", b.body_rigid(hub))
        else:
            hub_node = link["nodes"][0]
            b.body_on_node(hub_node, 0.0, Ih)
            b.pivot(b.ground_position(), b.node_position(hub_node))
            self.clamp = None
            self._actuator("hub_torque", b.node_rigid(hub_node))
        ii = b.ii
        self.contact = self.mbs.AddObject(ii.CoordinateConstraint(markerNumbers=[
            self.mbs.AddMarker(ii.MarkerNodeCoordinate(nodeNumber=b.ground_node, coordinate=0)),
            self.mbs.AddMarker(ii.MarkerNodeCoordinate(nodeNumber=link["nodes"][-1], coordinate=1)),
        ]))
        self.hub_inertia = Ih
        self._node_numbers = {"hub": hub_node, "tip": link["nodes"][-1]}

    def _measure(self, q, v, names) -> dict[str, float]:
        out = {}
        theta = self._angle(q, "hub")
        for name in names:
            if name == "hub_angle":
                out[name] = theta
            elif name == "hub_rate":
                out[name] = self._rate(v, "hub")
            elif name == "contact_force":
                out[name] = CONTACT_SIGN * self._multiplier(self.contact)
            elif name == "root_moment":
                if self.clamp is not None:
                    out[name] = ROOT_MOMENT_SIGN * self._reaction_torque(self.clamp)
                else:  # hub equation I_h θ'' = τ − root moment (Liu eq. 7)
                    out[name] = self._values["hub_torque"] - self.hub_inertia * self._angular_acceleration("hub")
            elif name == "tip_deflection":
                # v(ℓ) = ℓθ − w(ℓ) linearized: minus the tip position across the hub frame
                out[name] = -float(self._position(q, "tip") @ normal(theta))
            else:
                raise KeyError(name)
        return out

    def fields(self) -> dict[str, np.ndarray]:
        q, _ = self._state()
        theta = self._angle(q, "hub")
        return {"deflection": -(self._node_positions(self.link_nodes) @ normal(theta))}


class TwoLinkArm(ExudynArm):
    """Damaren (1998): two flexible links, rotors and tip bodies (module docstring)."""

    arm = "two_link"
    inputs = ("joint_torque_1", "joint_torque_2")
    channels = {"joint_angle_1": "rad", "joint_angle_2": "rad", "joint_rate_1": "rad/s", "joint_rate_2": "rad/s",
                "tip_x": "m", "tip_y": "m", "tip_x_rate": "m/s", "tip_y_rate": "m/s",
                "root_moment_1": "N m", "root_moment_2": "N m"}
    rigid_modes = 2

    def _build(self) -> None:
        p, b, opt = self.params, self.builder, self.options
        t1, t2 = opt.configuration
        l1, l2 = p["link1.length"], p["link2.length"]
        origin = np.zeros(2)
        elbow = origin + l1 * rotation(t1)
        link1 = b.link(origin, t1, l1, p["link1.mass"], p["link1.EI"], self.elements)
        link2 = b.link(elbow, t1 + t2, l2, p["link2.mass"], p["link2.EI"], self.elements)
        self.link_nodes = (list(link1["nodes"]), list(link2["nodes"]))
        self._elastic = set(link1["elements"]) | set(link2["elements"])
        J_r = (p["rotor1.inertia"], p["rotor2.inertia"])
        self.rotor_inertia = J_r
        if opt.beam == "ancf":
            # rotor 1 on the base: its mass does not move (and does not enter)
            n_r1, r1 = b.rigid_body(origin, t1, 0.0, J_r[0])
            n_t1, tb1 = b.rigid_body(elbow, t1, p["tip1.mass"], p["tip1.inertia"])
            n_r2, r2 = b.rigid_body(elbow, t1 + t2, p.get("rotor2.mass", 0.0), J_r[1])
            n_t2, tb2 = b.rigid_body(elbow + l2 * rotation(t1 + t2), t1 + t2, p["tip2.mass"], p["tip2.inertia"])
            b.pivot(b.ground_position(), b.body_position(r1))
            self.clamps = (b.clamp(r1, link1["nodes"][0]), b.clamp(r2, link2["nodes"][0]))
            b.clamp(tb1, link1["nodes"][-1])
            b.clamp(tb2, link2["nodes"][-1])
            b.pivot(b.body_position(tb1), b.body_position(r2))
            self._actuator("joint_torque_1", b.body_rigid(r1))
            self._actuator("joint_torque_2", b.body_rigid(r2))
            self._actuator("joint_torque_2", b.body_rigid(tb1), -1.0)
        else:
            n_r1, n_t1 = link1["nodes"][0], link1["nodes"][-1]
            n_r2, n_t2 = link2["nodes"][0], link2["nodes"][-1]
            b.body_on_node(n_r1, 0.0, J_r[0])
            b.body_on_node(n_t1, p["tip1.mass"], p["tip1.inertia"])
            b.body_on_node(n_r2, p.get("rotor2.mass", 0.0), J_r[1])
            b.body_on_node(n_t2, p["tip2.mass"], p["tip2.inertia"])
            b.pivot(b.ground_position(), b.node_position(n_r1))
            b.pivot(b.node_position(n_t1), b.node_position(n_r2))
            self.clamps = None
            self._actuator("joint_torque_1", b.node_rigid(n_r1))
            self._actuator("joint_torque_2", b.node_rigid(n_r2))
            self._actuator("joint_torque_2", b.node_rigid(n_t1), -1.0)
        self._node_numbers = {"rotor1": n_r1, "tip1": n_t1, "rotor2": n_r2, "tip": link2["nodes"][-1]}
        # the nodes turning with link 1 and with link 2 (for rigid initial velocity fields)
        self._groups = (set(link1["nodes"]) | {n_r1, n_t1}, set(link2["nodes"]) | {n_r2, n_t2})
        self._elbow = elbow

    def set_initial_rates(self, rates) -> None:
        """Start with joint rates (θ1', θ2') [rad/s]: the rigid velocity field of the undeformed arm.

        Link 1 and what it carries turn at θ1' about the base; link 2 and what it
        carries also turn at θ2' about the elbow. Call before :func:`simulate`.
        """
        exu, mbs = self.exu, self.mbs
        w1, w2 = (float(x) for x in rates)
        v = np.zeros(mbs.systemData.ODE2Size())

        def cross(w, r):
            return w * np.array([-r[1], r[0]])

        for group, (omega, about) in enumerate(((w1, None), (w1 + w2, w2))):
            for node in self._groups[group]:
                i = mbs.GetNodeODE2Index(node)
                ref = np.asarray(mbs.GetNodeParameter(node, "referenceCoordinates"), dtype=float)
                r = ref[:2]
                vel = cross(w1, r) + (cross(w2, r - self._elbow) if group == 1 else 0.0)
                v[i:i + 2] = vel
                if ref.size == 4:  # ANCF node: the slope vector turns with the link
                    v[i + 2:i + 4] = cross(omega, ref[2:4])
                else:  # rigid-body node: (x, y, φ)
                    v[i + 2] = omega
        mbs.systemData.SetODE2Coordinates_t(v, exu.ConfigurationType.Initial)

    def _measure(self, q, v, names) -> dict[str, float]:
        out = {}
        for name in names:
            if name == "joint_angle_1":
                out[name] = self._angle(q, "rotor1")
            elif name == "joint_angle_2":
                out[name] = self._angle(q, "rotor2") - self._angle(q, "tip1")
            elif name == "joint_rate_1":
                out[name] = self._rate(v, "rotor1")
            elif name == "joint_rate_2":
                out[name] = self._rate(v, "rotor2") - self._rate(v, "tip1")
            elif name in ("tip_x", "tip_y"):
                out[name] = float(self._position(q, "tip")[int(name == "tip_y")])
            elif name in ("tip_x_rate", "tip_y_rate"):
                out[name] = float(self._velocity(v, "tip")[int(name == "tip_y_rate")])
            elif name in ("root_moment_1", "root_moment_2"):
                n = int(name[-1])
                if self.clamps is not None:
                    out[name] = ROOT_MOMENT_SIGN * self._reaction_torque(self.clamps[n - 1])
                else:  # rotor equation J_rn ω_n' = τ_n − root moment
                    out[name] = (self._values[f"joint_torque_{n}"]
                                 - self.rotor_inertia[n - 1] * self._angular_acceleration(f"rotor{n}"))
            else:
                raise KeyError(name)
        return out

    def fields(self) -> dict[str, np.ndarray]:
        """Transverse deflection of each link in its root frame F_n [m], at its nodes."""
        q, _ = self._state()
        out = {}
        origin2 = self._position(q, "rotor2")
        for n, (nodes, o, key) in enumerate(((self.link_nodes[0], np.zeros(2), "rotor1"),
                                             (self.link_nodes[1], origin2, "rotor2")), start=1):
            out[f"deflection_{n}"] = (self._node_positions(nodes) - o) @ normal(self._angle(q, key))
        return out


#: arm kind -> exudyn arm class
ARMS: dict[str, type] = {ConstrainedArm.arm: ConstrainedArm, TwoLinkArm.arm: TwoLinkArm}


def build(arm: str, params: Mapping[str, float], elements: int, options: ExudynOptions | None = None) -> ExudynArm:
    """Build an arm as an exudyn multibody system.

    Parameters
    ----------
    arm
        Arm kind, a key of :data:`ARMS`.
    params
        Physical parameters by dotted name [SI], as in the model files.
    elements
        Beam elements per link, >= 1.
    options
        Beam type, axial stiffness, coupling, configuration, solver tolerances.

    Returns
    -------
    ExudynArm

    Raises
    ------
    ExudynUnavailable
        exudyn is not installed.
    PluginError
        Unknown arm kind.
    """
    if arm not in ARMS:
        raise PluginError(f"the exudyn backend has no arm {arm!r}; arms: {sorted(ARMS)}")
    if isinstance(elements, bool) or int(elements) != elements or elements < 1:
        raise PluginError(f"elements must be a whole number >= 1; got {elements!r}")
    return ARMS[arm](params, int(elements), options or ExudynOptions())


def linearized_frequencies(arm: str, params: Mapping[str, float], elements: int, count: int | None = None,
                           options: ExudynOptions | None = None) -> np.ndarray:
    """Natural frequencies [rad/s] of the exudyn model linearized at rest (see :meth:`ExudynArm.frequencies`).

    For the two-link arm, the configuration is ``options.configuration``.
    """
    return build(arm, params, elements, options).frequencies(count)
