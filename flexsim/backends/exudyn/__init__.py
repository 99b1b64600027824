"""The exudyn backend: flexsim's arms as nonlinear flexible multibody systems, stepped by exudyn.

A scenario with ``solver.backend = "exudyn"`` is run here instead of by
flexsim's own finite elements and Newmark integrator. The arm is rebuilt from
the same model-file parameters as an exudyn multibody system: large rigid
rotations, geometrically nonlinear beams, all inertial coupling. Everything
exudyn calls (nodes, objects, markers, loads, PascalCase methods) stays in
this module (``shared/STYLE.md`` §1).

Arms
----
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

Controllers
-----------
The controllers of :mod:`flexsim.controllers` are called from exudyn's
pre-step hook (``coupling = "prestep"``, the default, as exudyn's
``Examples/serialRobotFlexible.py``): before the step to t_{n+1} the
controller reads the sensors at t_n and the references at t_{n+1}, and its
output is held over the step. That is a zero-order hold of the measurements
over one step, a delay of h: an O(h) error in the closed loop (first order,
where the integrator is second order). Controllers without sensors
(feed-forward) and open-loop inputs are evaluated at t_{n+1} and are exact.
``coupling = "implicit"`` evaluates the controller inside exudyn's load user
functions at every Newton iteration on the current iterate (no delay,
slower; the Jacobian of the controller is not given to Newton). Linear
controllers run through their realization, their states stepped exactly
for the held input (zero-order-hold discretization); states of nonlinear
controllers are stepped by explicit Euler. A nonlinear controller's
``output(t, xc, y, params)`` receives in ``params`` its own parameters and
the plant's physical parameters by dotted name (``link1.length``, ...).

Results carry the channel names, units and signs of the custom backend
(``shared/formats/measurement.md``); the two-link channels are absolute
(joint angles, end-effector position in the base frame), not deviations from
a configuration as in the linearized custom model. Runs are checked for NaN
at every step (exudyn reports success with NaN results).

References
----------
J. Gerstmayr, "Exudyn - a C++-based Python package for flexible multibody
systems", Multibody System Dynamics 60 (2024) 533-561.
M. Arnold, O. Brüls, "Convergence of the generalized-α scheme for
constrained mechanical systems", Multibody Syst. Dyn. 18 (2007) 185-202.
"""

from __future__ import annotations

import math
import time as _time
import warnings
from dataclasses import dataclass
from typing import Callable, Mapping

import numpy as np
import scipy.linalg as la

from flexsim import __version__
from flexsim.errors import FlexsimError, IntegrationError, PluginError, ScenarioError, located
from flexsim.result import CHANNEL_UNITS, Result

#: the exudyn release this adapter is written and tested for
EXUDYN_VERSION = "1.13.6"

#: beam elements of the links
BEAMS = ("ancf", "ge")

#: ways of calling controllers (module docstring)
COUPLINGS = ("prestep", "implicit")

#: contact_force = CONTACT_SIGN * (multiplier of the tip constraint [ground y, tip node y]) in
#: exudyn's dynamic solver. Calibrated on a static case run dynamically: τ = 0.9 N m held on the
#: Liu arm settles at the multiplier +1.0009 N, and the surface pushes back with λ = τ/ℓ = +1 N
#: (tests/test_exudyn_backend.py). exudyn 1.13.6's *static* solver returns the multipliers with
#: the opposite sign (−1.0009 N for the same state): see :data:`STATIC_MULTIPLIER_SIGN`.
CONTACT_SIGN = 1.0

#: root_moment = ROOT_MOMENT_SIGN * (z torque of the clamp [hub, link root node]) in the dynamic
#: solver: +0.9 N m for τ = 0.9 N m, and root_moment equals τ in equilibrium.
ROOT_MOMENT_SIGN = 1.0

#: factor on every multiplier read after exudyn's static solver (SolveStatic): −1 (measured above).
STATIC_MULTIPLIER_SIGN = -1.0

class ExudynUnavailable(FlexsimError, ImportError):
    """exudyn is not installed (or not importable): the exudyn backend cannot run."""


_EXU = None


def require_exudyn():
    """Import exudyn on first use; name the missing dependency clearly.

    Raises
    ------
    ExudynUnavailable
        exudyn cannot be imported; the message says how to install it.
    """
    global _EXU
    if _EXU is not None:
        return _EXU
    try:
        import exudyn
        import exudyn.itemInterface  # noqa: F401
    except ImportError as exc:
        raise ExudynUnavailable(
            f"solver.backend = \"exudyn\" needs the Python package exudyn=={EXUDYN_VERSION}, which cannot be "
            f"imported ({exc}); install it with: pip install exudyn=={EXUDYN_VERSION}, or run with "
            "solver.backend = \"custom\""
        ) from None
    if getattr(exudyn, "__version__", "") != EXUDYN_VERSION:
        warnings.warn(
            f"the exudyn backend is tested with exudyn {EXUDYN_VERSION}; found {exudyn.__version__}",
            stacklevel=2,
        )
    _EXU = exudyn
    return exudyn


# --------------------------------------------------------------------------- options


@dataclass(frozen=True)
class ExudynOptions:
    """Settings of the exudyn model and solver; change with :func:`dataclasses.replace`."""

    #: link elements: ``"ancf"`` (ObjectANCFCable2D, Euler-Bernoulli) or ``"ge"`` (geometrically exact, Timoshenko)
    beam: str = "ancf"
    #: EA ℓ²/EI: axial stiffness of the links relative to bending; flexsim's links are inextensible
    axial_stiffness_ratio: float = 1e6
    #: EA [N] of the links; overrides the ratio when given (stiff links: see docs/exudyn_backend.md)
    axial_stiffness: float | None = None
    #: GA/EA (``beam = "ge"``)
    shear_stiffness_ratio: float = 0.4
    #: ``"prestep"`` (controller sampled before each step, held over it) or ``"implicit"`` (load user functions)
    coupling: str = "prestep"
    #: Newton tolerances of exudyn: the defaults 1e-8/1e-10 stall on stiff beams (shared/notes/exudyn.md);
    #: the absolute one (residual forces) grows with the mesh: 1e-7 stalls at 16 elements per link
    newton_relative_tolerance: float = 1e-6
    newton_absolute_tolerance: float = 1e-6
    #: sparse LU (EigenSparse) or dense
    sparse: bool = True
    #: initial joint angles (θ1, θ2) [rad] of the two-link arm, at rest and undeformed
    configuration: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        if self.beam not in BEAMS:
            raise PluginError(f"exudyn option beam must be one of {BEAMS}; got {self.beam!r}")
        if self.coupling not in COUPLINGS:
            raise PluginError(f"exudyn option coupling must be one of {COUPLINGS}; got {self.coupling!r}")
        if not self.axial_stiffness_ratio > 0:
            raise PluginError(f"exudyn option axial_stiffness_ratio must be > 0; got {self.axial_stiffness_ratio!r}")
        if self.axial_stiffness is not None and not self.axial_stiffness > 0:
            raise PluginError(f"exudyn option axial_stiffness must be > 0 [N]; got {self.axial_stiffness!r}")
        object.__setattr__(self, "configuration", tuple(float(v) for v in self.configuration))

    def EA(self, EI: float, length: float) -> float:
        """Axial stiffness [N] of a link of flexural rigidity EI [N m²] and length ℓ [m]."""
        if self.axial_stiffness is not None:
            return float(self.axial_stiffness)
        return self.axial_stiffness_ratio * EI / length**2


# --------------------------------------------------------------------------- building blocks


def _rotation(phi: float) -> np.ndarray:
    return np.array([math.cos(phi), math.sin(phi)])


def _normal(phi: float) -> np.ndarray:
    return np.array([-math.sin(phi), math.cos(phi)])


class _Builder:
    """Small composition helpers on one exudyn MainSystem."""

    def __init__(self, exu, mbs, options: ExudynOptions) -> None:
        from exudyn import itemInterface as ii

        self.exu, self.mbs, self.ii, self.options = exu, mbs, ii, options
        self.ground = mbs.AddObject(ii.ObjectGround())
        self.ground_node = mbs.AddNode(ii.NodePointGround())
        self.energy_objects: list[int] = []

    def rigid_body(self, position, angle: float, mass: float, inertia: float) -> tuple[int, int]:
        """A 2D rigid body (node, object); mass or inertia may be 0 when constraints hold it."""
        ii = self.ii
        node = self.mbs.AddNode(ii.NodeRigidBody2D(referenceCoordinates=[float(position[0]), float(position[1]), float(angle)]))
        body = self.mbs.AddObject(ii.ObjectRigidBody2D(nodeNumber=node, mass=float(mass), inertia=float(inertia)))
        self.energy_objects.append(body)
        return node, body

    def body_on_node(self, node: int, mass: float, inertia: float) -> int | None:
        """A rigid body sharing a geometrically exact beam node (none when it has no inertia)."""
        if mass == 0 and inertia == 0:
            return None
        body = self.mbs.AddObject(self.ii.ObjectRigidBody2D(nodeNumber=node, mass=float(mass), inertia=float(inertia)))
        self.energy_objects.append(body)
        return body

    def link(self, start, angle: float, length: float, mass: float, EI: float, elements: int) -> dict:
        """A straight link of ``elements`` beam elements from ``start`` along ``angle``."""
        from exudyn.beams import GenerateBeamElementsAlongLine

        ii, opt = self.ii, self.options
        rho = mass / length
        EA = opt.EA(EI, length)
        if opt.beam == "ancf":
            template = ii.ObjectANCFCable2D(massPerLength=rho, bendingStiffness=EI, axialStiffness=EA)
        else:
            # rotary inertia ρ I = ρ A · (I/A), with I/A = EI/EA of the same section
            template = ii.ObjectBeamGeometricallyExact2D(
                massPerLength=rho, crossSectionInertia=rho * EI / EA, bendingStiffness=EI, axialStiffness=EA,
                shearStiffness=opt.shear_stiffness_ratio * EA,
            )
        start = np.asarray(start, dtype=float)
        end = start + length * _rotation(angle)
        link = GenerateBeamElementsAlongLine(
            self.mbs, positionStart=[start[0], start[1], 0.0], positionEnd=[end[0], end[1], 0.0],
            numberOfElements=int(elements), beamTemplate=template,
        )
        self.energy_objects.extend(link["elements"])
        return link

    def pivot(self, marker_a: int, marker_b: int) -> int:
        """A 2D revolute joint between two position markers."""
        return self.mbs.AddObject(self.ii.RevoluteJoint2D(markerNumbers=[marker_a, marker_b]))

    def body_position(self, body: int) -> int:
        return self.mbs.AddMarker(self.ii.MarkerBodyPosition(bodyNumber=body))

    def node_position(self, node: int) -> int:
        return self.mbs.AddMarker(self.ii.MarkerNodePosition(nodeNumber=node))

    def ground_position(self, position=(0.0, 0.0)) -> int:
        return self.mbs.AddMarker(self.ii.MarkerBodyPosition(bodyNumber=self.ground, localPosition=[position[0], position[1], 0.0]))

    def clamp(self, body: int, node: int) -> int:
        """The 2D clamp of a beam node to a rigid body (GenericJoint x, y, rot z; exudyn issue #1)."""
        ii = self.ii
        return self.mbs.AddObject(ii.GenericJoint(
            markerNumbers=[self.mbs.AddMarker(ii.MarkerBodyRigid(bodyNumber=body)),
                           self.mbs.AddMarker(ii.MarkerNodeRigid(nodeNumber=node))],
            constrainedAxes=[1, 1, 0, 0, 0, 1],
        ))

    def torque(self, marker: int, user_function=None) -> int:
        """A z torque on a rigid marker, set later (or by a load user function)."""
        ii = self.ii
        if user_function is None:
            return self.mbs.AddLoad(ii.LoadTorqueVector(markerNumber=marker, loadVector=[0.0, 0.0, 0.0]))
        return self.mbs.AddLoad(ii.LoadTorqueVector(markerNumber=marker, loadVector=[0.0, 0.0, 0.0],
                                                    loadVectorUserFunction=user_function))

    def body_rigid(self, body: int) -> int:
        return self.mbs.AddMarker(self.ii.MarkerBodyRigid(bodyNumber=body))

    def node_rigid(self, node: int) -> int:
        return self.mbs.AddMarker(self.ii.MarkerNodeRigid(nodeNumber=node))


@dataclass
class _Node:
    """ODE2 index and reference coordinates of a node (rigid: x, y, φ; ANCF: x, y, slope x, slope y)."""

    index: int
    reference: np.ndarray


class ExudynArm:
    """An arm built as an exudyn multibody system, with flexsim's inputs and channels.

    Build one with :func:`build`. The arm owns its exudyn ``SystemContainer``
    (``mbs.Reset()`` would delete the model; build a new arm per run).

    Attributes
    ----------
    arm
        Arm kind (``constrained_single_link``, ``two_link``).
    params
        Physical parameters by dotted name [SI].
    elements
        Beam elements per link.
    options
        The :class:`ExudynOptions` it was built with.
    inputs
        Actuated inputs (``hub_torque``; ``joint_torque_1``, ``joint_torque_2``).
    channels
        Measured channel name -> unit (inputs not included).
    rigid_modes
        Number of zero-frequency modes of the linearized arm (joints free).
    """

    arm: str = ""
    inputs: tuple[str, ...] = ()
    channels: dict[str, str] = {}
    rigid_modes: int = 0

    def __init__(self, params: Mapping[str, float], elements: int, options: ExudynOptions) -> None:
        exu = require_exudyn()
        self.exu = exu
        self.params = dict(params)
        self.elements = int(elements)
        self.options = options
        self.system_container = exu.SystemContainer()
        self.mbs = self.system_container.AddSystem()
        self.builder = _Builder(exu, self.mbs, options)
        self._loads: dict[str, list[tuple[int, float]]] = {}
        self._values: dict[str, float] = {name: 0.0 for name in self.inputs}
        self._user_function = None
        #: sign of the multipliers in the current state: 1 after dynamic steps, STATIC_MULTIPLIER_SIGN after SolveStatic
        self._multiplier_sign = 1.0
        self._build()
        self.mbs.Assemble()
        self._nodes = {key: _Node(self.mbs.GetNodeODE2Index(n), np.asarray(self.mbs.GetNodeParameter(n, "referenceCoordinates"), dtype=float))
                       for key, n in self._node_numbers.items()}

    # ----- subclass hooks ----------------------------------------------------------------
    def _build(self) -> None:
        raise NotImplementedError

    def _measure(self, q: np.ndarray, v: np.ndarray, names) -> dict[str, float]:
        raise NotImplementedError

    def fields(self) -> dict[str, np.ndarray]:
        """Field outputs at the current state (name -> values at the nodes)."""
        return {}

    # ----- inputs ------------------------------------------------------------------------
    def _actuator(self, name: str, marker: int, sign: float = 1.0) -> None:
        uf = None
        if self.options.coupling == "implicit":
            def uf(mbs, t, load, _name=name, _sign=sign):
                return [0.0, 0.0, _sign * self._user_function(t)[_name]] if self._user_function else [0.0, 0.0, 0.0]
        self._loads.setdefault(name, []).append((self.builder.torque(marker, uf), sign))

    def apply(self, values: Mapping[str, float]) -> None:
        """Set the actuated inputs (N m), held until set again."""
        for name, value in values.items():
            value = float(value)
            self._values[name] = value
            for load, sign in self._loads[name]:
                self.mbs.SetLoadParameter(load, "loadVector", [0.0, 0.0, sign * value])

    def applied(self) -> dict[str, float]:
        """The inputs as last set by :meth:`apply`."""
        return dict(self._values)

    # ----- reading the state --------------------------------------------------------------
    def _state(self):
        sd = self.mbs.systemData
        return np.asarray(sd.GetODE2Coordinates()), np.asarray(sd.GetODE2Coordinates_t())

    def measure(self, names=None) -> dict[str, float]:
        """Channels at the current state (all of :attr:`channels` when ``names`` is None)."""
        names = self.channels if names is None else names
        q, v = self._state()
        return self._measure(q, v, names)

    def coordinates(self) -> tuple[np.ndarray, np.ndarray]:
        """exudyn's ODE2 coordinates and their rates (displacements from the reference configuration)."""
        q, v = self._state()
        return q.copy(), v.copy()

    def _angle(self, q, key: str) -> float:
        node = self._nodes[key]
        return node.reference[2] + q[node.index + 2]

    def _rate(self, v, key: str) -> float:
        return v[self._nodes[key].index + 2]

    def _position(self, q, key: str) -> np.ndarray:
        node = self._nodes[key]
        return node.reference[:2] + q[node.index:node.index + 2]

    def _velocity(self, v, key: str) -> np.ndarray:
        node = self._nodes[key]
        return v[node.index:node.index + 2]

    def _angular_acceleration(self, key: str) -> float:
        return float(self.mbs.systemData.GetODE2Coordinates_tt()[self._nodes[key].index + 2])

    def _node_positions(self, nodes) -> np.ndarray:
        q, _ = self._state()
        out = []
        for n in nodes:
            i = self.mbs.GetNodeODE2Index(n)
            ref = np.asarray(self.mbs.GetNodeParameter(n, "referenceCoordinates"), dtype=float)
            out.append(ref[:2] + q[i:i + 2])
        return np.array(out)

    def _reaction_torque(self, constraint: int) -> float:
        torque = self.mbs.GetObjectOutput(constraint, self.exu.OutputVariableType.TorqueLocal)[2]
        return self._multiplier_sign * float(torque)

    def _multiplier(self, constraint: int) -> float:
        return self._multiplier_sign * float(self.mbs.GetObjectOutput(constraint, self.exu.OutputVariableType.Force))

    def energy(self) -> tuple[float, float]:
        """(kinetic, potential) energy [J] of the current state: bodies and beam elements."""
        exu, mbs = self.exu, self.mbs
        T = V = 0.0
        for obj in self.builder.energy_objects:
            T += mbs.GetObjectOutputBody(obj, exu.OutputVariableType.KineticEnergy, [0.0, 0.0, 0.0])
            if obj in self._elastic:
                V += mbs.GetObjectOutputBody(obj, exu.OutputVariableType.PotentialEnergy, [0.0, 0.0, 0.0])
        return float(T), float(V)

    # ----- linearized model --------------------------------------------------------------
    def frequencies(self, count: int | None = None) -> np.ndarray:
        """Natural frequencies [rad/s] of the arm linearized about its reference configuration at rest.

        exudyn's eigenproblem on the null space of the constraint Jacobian
        (``ComputeODE2Eigenvalues(ignoreAlgebraicEquations=False)``); the
        :attr:`rigid_modes` lowest (zero) are dropped. Axial modes of the
        links are included, far above the first bending modes.
        """
        s = self.exu.SimulationSettings()
        values = self.mbs.ComputeODE2Eigenvalues(s, useSparseSolver=False, numberOfEigenvalues=0,
                                                 ignoreAlgebraicEquations=False)[0]
        omega = np.sort(np.sqrt(np.abs(np.asarray(values, dtype=float))))[self.rigid_modes:]
        return omega if count is None else omega[:count]

    def linearized_system(self) -> dict[str, np.ndarray]:
        """exudyn's linearization about the current state: ``M``, ``K``, ``D`` projected on the constraint null space."""
        s = self.exu.SimulationSettings()
        M, K, D = self.mbs.ComputeLinearizedSystem(s, projectIntoConstraintNullspace=True)[:3]
        return {"M": np.asarray(M), "K": np.asarray(K), "D": np.asarray(D)}


class _ConstrainedArm(ExudynArm):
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
                out[name] = -float(self._position(q, "tip") @ _normal(theta))
            else:
                raise KeyError(name)
        return out

    def fields(self) -> dict[str, np.ndarray]:
        q, _ = self._state()
        theta = self._angle(q, "hub")
        return {"deflection": -(self._node_positions(self.link_nodes) @ _normal(theta))}


class _TwoLinkArm(ExudynArm):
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
        elbow = origin + l1 * _rotation(t1)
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
            n_t2, tb2 = b.rigid_body(elbow + l2 * _rotation(t1 + t2), t1 + t2, p["tip2.mass"], p["tip2.inertia"])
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
            out[f"deflection_{n}"] = (self._node_positions(nodes) - o) @ _normal(self._angle(q, key))
        return out


#: arm kind -> exudyn arm class
ARMS: dict[str, type] = {_ConstrainedArm.arm: _ConstrainedArm, _TwoLinkArm.arm: _TwoLinkArm}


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


# --------------------------------------------------------------------------- controllers


class _ControllerDriver:
    """Runs a flexsim controller from exudyn's hooks: states, sampling, held outputs."""

    def __init__(self, ctrl, plant_params: Mapping[str, float], plant_model=None) -> None:
        self.ctrl = ctrl
        self.params = {**dict(plant_params), **dict(ctrl.params)}
        self.sensors = tuple(ctrl.sensors)
        self.references = tuple(ctrl.references)
        self.actuators = tuple(ctrl.actuators)
        self.real = ctrl.realization(plant_model) if plant_model is not None else None
        if self.real is not None:
            self.sensors, self.references, self.actuators = self.real.sensors, self.real.references, self.real.actuators
            self.nstates = len(self.real.state_names)
        else:
            if type(ctrl).output is _base_output():
                raise PluginError(f"controller {ctrl.name!r} has neither a linear realization for this plant nor an output()")
            self.nstates = int(getattr(ctrl, "nstates", 0))
        self.xc = np.zeros(self.nstates)
        self.sample = getattr(ctrl, "dt", None)
        self._phi = None
        #: time of the last evaluation, and of the next one of a sampled controller
        self.last_t = 0.0
        self.next_sample = self.sample or 0.0

    def _discretize(self, h: float) -> None:
        """Zero-order-hold discretization of the realization's states for step h."""
        A = self.real.A
        n = A.shape[0]
        Bfull = np.hstack([self.real.B_y, self.real.B_r])
        E = la.expm(np.block([[A, Bfull], [np.zeros((Bfull.shape[1], n + Bfull.shape[1]))]]) * h)
        self._phi, self._gamma, self._h = E[:n, :n], E[:n, n:], h

    def outputs(self, t: float, y: Mapping[str, float]) -> dict[str, float]:
        """Controller outputs (actuators and extra channels) at t for sensors/references y."""
        if self.real is not None:
            r = self.real
            yv = np.array([y[s] for s in r.sensors])
            rv = np.array([y[s] for s in r.references])
            u = r.C @ self.xc + r.D_y @ yv + r.D_r @ rv
            out = dict(zip(r.actuators, u))
            for name, (unit, cx, dy, dr) in r.extra_outputs.items():
                out[name] = float(np.asarray(cx) @ self.xc + np.asarray(dy) @ yv + np.asarray(dr) @ rv)
            return out
        return {k: float(v) for k, v in self.ctrl.output(t, self.xc, dict(y), self.params).items()}

    def advance(self, t: float, h: float, y: Mapping[str, float]) -> None:
        """Step the controller states from t to t + h with y held."""
        if not self.nstates:
            return
        if self.real is not None:
            if self._phi is None or abs(self._h - h) > 1e-15 * h:
                self._discretize(h)
            inp = np.array([y[s] for s in self.real.sensors] + [y[s] for s in self.real.references])
            self.xc = self._phi @ self.xc + self._gamma @ inp
        else:
            self.xc = self.xc + h * np.asarray(self.ctrl.update(t, self.xc, dict(y), self.params), dtype=float)

    def units(self) -> dict[str, str]:
        if self.real is not None:
            return {name: unit for name, (unit, *_rest) in self.real.extra_outputs.items()}
        return dict(getattr(self.ctrl, "output_units", {}))


def _base_output():
    from flexsim.controllers.base import Controller

    return Controller.output


# --------------------------------------------------------------------------- time integration


def _settings(exu, options: ExudynOptions, integrator: str, integrator_options: Mapping, dt: float, t_end: float):
    s = exu.SimulationSettings()
    ti = s.timeIntegration
    ti.numberOfSteps = int(round(t_end / dt))
    ti.endTime = float(t_end)
    ti.adaptiveStep = False  # a fixed step h, as the custom backend; a Newton failure ends the run
    ti.verboseMode = 0
    ti.newton.relativeTolerance = options.newton_relative_tolerance
    ti.newton.absoluteTolerance = options.newton_absolute_tolerance
    ti.newton.useModifiedNewton = True
    ga = ti.generalizedAlpha
    if integrator == "newmark":
        ga.useNewmark = True
        ga.newmarkBeta = float(integrator_options.get("beta", 0.25))
        ga.newmarkGamma = float(integrator_options.get("gamma", 0.5))
    elif integrator == "hht_alpha":
        ga.spectralRadius = float(integrator_options.get("spectral_radius", 0.9))
    else:
        raise PluginError(f"the exudyn backend runs integrators 'newmark' and 'hht_alpha'; got {integrator!r}")
    s.solution.file.write = False
    s.solution.sensors.active = False
    s.staticSolver.verboseMode = 0
    s.staticSolver.newton.relativeTolerance = 1e-8  # full Newton: 2 iterations; 1e-10 stalls at round-off
    s.staticSolver.newton.absoluteTolerance = 1e-10
    s.show.statistics = False
    s.show.computationTime = False
    s.linearSolver.solverType = exu.LinearSolverType.EigenSparse if options.sparse else exu.LinearSolverType.EXUdense
    return s


def _integrator_description(integrator: str, integrator_options: Mapping) -> str:
    if integrator == "newmark":
        return (f"exudyn GeneralizedAlpha with useNewmark (beta = {integrator_options.get('beta', 0.25)}, "
                f"gamma = {integrator_options.get('gamma', 0.5)}), index-3 constraints")
    return (f"exudyn GeneralizedAlpha (Chung-Hulbert, Arnold-Bruls) with spectralRadius = "
            f"{integrator_options.get('spectral_radius', 0.9)}, index-3 constraints")


def simulate(
    arm: ExudynArm,
    signals: Mapping[str, Callable],
    t_end: float,
    dt: float,
    controller=None,
    plant_model=None,
    integrator: str = "hht_alpha",
    integrator_options: Mapping[str, float] | None = None,
    output_every: int = 1,
    channels=None,
    keep_states: bool = False,
    progress=None,
    initial: Mapping | None = None,
    energy: bool = False,
) -> Result:
    """Integrate an exudyn arm from rest (or equilibrium) to ``t_end`` with the fixed step ``dt``.

    Parameters
    ----------
    arm
        Built by :func:`build` (one run per arm).
    signals
        Name -> signal r(t) for the inputs not driven by the controller and for the controller's references.
    t_end, dt
        End time and step [s]; dt must divide t_end.
    controller
        A :class:`flexsim.controllers.Controller` instance, or None (open loop).
    plant_model
        The custom backend's :class:`flexsim.model.form.Model` of the same arm, for controllers
        whose ``realization(plant)`` reads it (linear controllers).
    integrator, integrator_options
        ``"hht_alpha"`` (``spectral_radius``) or ``"newmark"`` (``beta``, ``gamma``), run as exudyn's
        generalized-α (module docstring of :mod:`flexsim.backends.exudyn`, docs/exudyn_backend.md).
    output_every
        Keep every k-th step.
    channels
        Channels to return (all when None).
    keep_states
        Also return fields (deflections at the nodes) and exudyn's coordinates as ``Result.fields``.
    progress
        Callback(fraction, t).
    initial
        ``{"hub_torque": τ0}`` or ``{"contact_force": λ0}``: start from the static equilibrium under
        that constant hub torque (constrained arm); None: at rest, undeformed.
    energy
        Also return the channels ``kinetic_energy`` and ``potential_energy`` [J].

    Returns
    -------
    Result
        ``success`` False, with the reason, when exudyn's Newton iteration failed or a state became
        non-finite (exudyn itself reports success with NaN).
    """
    exu = arm.exu
    mbs = arm.mbs
    h = float(dt)
    steps = int(round(t_end / h))
    if steps < 1 or abs(steps * h - t_end) > 1e-9 * max(1.0, t_end):
        raise IntegrationError(f"step {h:g} s does not divide t_end = {t_end:g} s into whole steps")
    integrator_options = dict(integrator_options or {})
    driver = None
    if controller is not None:
        driver = _ControllerDriver(controller, arm.params, plant_model)
        unknown = [s for s in driver.sensors if s not in arm.channels]
        if unknown:
            raise PluginError(f"controller {controller.name!r} reads {unknown}, which the exudyn {arm.arm} arm does "
                              f"not measure; its channels: {sorted(arm.channels)}")
        bad = [a for a in driver.actuators if a not in arm.inputs]
        if bad:
            raise PluginError(f"controller {controller.name!r} drives {bad}, not inputs of the {arm.arm} arm; inputs: {list(arm.inputs)}")
    actuated = set(driver.actuators) if driver else set()
    open_loop = [name for name in arm.inputs if name not in actuated]
    references = tuple(driver.references) if driver else ()
    for name in signals:
        if name not in arm.inputs and name not in references:
            raise IntegrationError(f"signal {name!r} is neither an input of the arm ({list(arm.inputs)}) nor a reference of the controller ({list(references)})")
        if name in actuated:
            raise IntegrationError(f"input {name!r} is driven by the controller; it cannot also be given a signal")

    def signal(name: str, t: float) -> float:
        sig = signals.get(name)
        return 0.0 if sig is None else float(sig(t))

    sensors = tuple(driver.sensors) if driver else ()
    status = {"message": "", "failed": False, "t": 0.0, "exception": None}

    def commands(t: float, y_sensors: Mapping[str, float]) -> tuple[dict, dict]:
        """(actuator inputs, all controller outputs) at t."""
        u = {name: signal(name, t) for name in open_loop}
        extra = {}
        if driver is not None:
            y = dict(y_sensors)
            y.update({name: signal(name, t) for name in references})
            out = driver.outputs(t, y)
            missing = [a for a in driver.actuators if a not in out]
            if missing:
                raise PluginError(f"controller {controller.name!r} output() gave no value for {missing}")
            for name, value in out.items():
                (u if name in actuated else extra)[name] = value
        return u, extra

    # ----- initial state
    s = _settings(exu, arm.options, integrator, integrator_options, h, t_end)
    if initial:
        _equilibrium(arm, s, initial)
    y0 = arm.measure(sensors) if sensors else {}
    u0, extra0 = commands(0.0, y0)
    arm.apply(u0)
    implicit = arm.options.coupling == "implicit"
    last = {"extra": extra0}

    if implicit:
        cache: dict = {}

        def evaluate(t: float) -> dict:
            # once per Newton iteration: the loads of one iteration share a key of time and state
            q, v = arm._state()
            key = (t, q.tobytes(), v.tobytes())
            if cache.get("key") != key:
                y = arm._measure(q, v, sensors) if sensors else {}
                u, extra = commands(t, y)
                cache.update(key=key, u=u)
                last["extra"] = extra
                arm._values.update(u)
            return cache["u"]

        arm._user_function = evaluate

    # ----- recording
    names_all = list(arm.channels) + list(arm.inputs) + list(references)
    extra_names = sorted(set(extra0) | set(driver.units() if driver else {}))
    names_all += [n for n in extra_names if n not in names_all]
    if energy:
        names_all += ["kinetic_energy", "potential_energy"]
    if channels is not None:
        unknown = [c for c in channels if c not in names_all]
        if unknown:
            raise IntegrationError(f"channels {unknown} are not outputs of the exudyn {arm.arm} run; outputs: {names_all}")
        names = list(channels)
    else:
        names = names_all
    every = max(1, int(output_every))
    times: list[float] = []
    rows: dict[str, list[float]] = {n: [] for n in names}
    field_rows: dict[str, list[np.ndarray]] = {}
    measured = [n for n in names if n in arm.channels]
    report_every = max(1, steps // 200)

    def record(t: float) -> None:
        y = arm.measure(measured) if measured else {}
        y.update(arm.applied())
        for name in references:
            y[name] = signal(name, t)
        y.update(last["extra"])
        if energy:
            y["kinetic_energy"], y["potential_energy"] = arm.energy()
        times.append(t)
        for n in names:
            rows[n].append(y.get(n, np.nan))
        if keep_states:
            q, v = arm.coordinates()
            for key, value in {**arm.fields(), "state.q": q, "state.v": v}.items():
                field_rows.setdefault(key, []).append(np.asarray(value, dtype=float))

    def pre_step(mbs_, t: float) -> bool:
        # exudyn calls this with t = t_{n+1} while the state is still that of t_n: the sensors
        # are read at t_n and the output held over the step (module docstring)
        if driver is not None and driver.sample and not implicit and t < driver.next_sample - 1e-9 * h:
            return True  # a sampled controller holds its output between samples
        y = arm.measure(sensors) if sensors else {}
        if driver is not None and driver.nstates:
            # controller states: from the last evaluation to t with the sensors of t_n held
            y_ref = dict(y)
            y_ref.update({name: signal(name, driver.last_t) for name in references})
            driver.advance(driver.last_t, t - driver.last_t, y_ref)
            driver.last_t = t
        if implicit:
            return True  # the outputs are evaluated by the load user functions
        u, extra = commands(t, y)
        bad = [name for name, value in u.items() if not math.isfinite(value)]
        if bad:
            who = f"controller {controller.name!r}" if driver is not None and set(bad) & actuated else "the input signal"
            status.update(failed=True, t=t - h, message=f"{who} gave non-finite {', '.join(bad)} at t = {t:.6g} s")
            return False
        arm.apply(u)
        last["extra"] = extra
        if driver is not None:
            driver.last_t = t
            if driver.sample:
                driver.next_sample += driver.sample
        return True

    def post_step(mbs_, t: float) -> bool:
        k = int(round(t / h))
        q, v = arm._state()
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(v))):
            status.update(failed=True, t=t, message=f"non-finite state at t = {t:.6g} s (exudyn reported no error)")
            return False
        status["t"] = t
        if k % every == 0 or k == steps:
            record(t)
        if progress is not None and k % report_every == 0:
            progress(t / t_end, t)
        return True

    def guarded(hook):
        # exudyn wraps an exception raised in a user function (Ctrl-C included) into its own
        # ModelError: keep it, stop the solver, and raise it again unchanged after SolveDynamic
        def run_hook(mbs_, t):
            if status.get("exception") is not None:
                return False
            try:
                return hook(mbs_, t)
            except BaseException as exc:  # noqa: BLE001 (re-raised below)
                status["exception"] = exc
                return False

        return run_hook

    if implicit:
        evaluate_unguarded = arm._user_function

        def evaluate_guarded(t):
            try:
                return evaluate_unguarded(t)
            except BaseException as exc:  # noqa: BLE001 (re-raised below)
                if status["exception"] is None:
                    status["exception"] = exc
                return dict.fromkeys(arm.inputs, 0.0)

        arm._user_function = evaluate_guarded
    mbs.SetPreStepUserFunction(guarded(pre_step))
    mbs.SetPostStepUserFunction(guarded(post_step))
    arm._multiplier_sign = 1.0  # the dynamic solver recomputes the multipliers at t = 0
    wall0 = _time.perf_counter()
    try:
        ok = mbs.SolveDynamic(s, solverType=exu.DynamicSolverType.GeneralizedAlpha, storeSolver=True)
        solver_error = ""
    except exu.SolverError as exc:  # Newton did not converge with the fixed step
        ok, solver_error = False, str(exc)
    except Exception as exc:  # exudyn's wrapper of an exception in a user function
        if status.get("exception") is None:
            raise
        ok, solver_error = False, str(exc)
    finally:
        mbs.SetPreStepUserFunction(0)
        mbs.SetPostStepUserFunction(0)
        arm._user_function = None
    if status.get("exception") is not None:
        raise status["exception"]
    wall = _time.perf_counter() - wall0
    stats = {}
    try:
        it = mbs.sys["dynamicSolver"].it
        stats = {"steps": int(it.currentStepIndex), "newton_iterations": int(it.newtonStepsCount),
                 "jacobians": int(it.newtonJacobiCount), "wall_time": wall}
    except Exception:  # the solver object is absent after some failures
        stats = {"wall_time": wall}
    success = bool(ok) and not status["failed"]
    if status["failed"]:
        message = status["message"]
    elif not ok:
        message = (f"exudyn's Newton iteration did not converge at t = {status['t'] + h:.6g} s with the fixed step "
                   f"dt = {h:g} s ({solver_error or 'SolveDynamic returned False'}); try a smaller dt")
    else:
        message = f"finished: {steps} steps of {h:g} s"
    time_arr = np.asarray(times)
    data = {n: np.asarray(rows[n], dtype=float) for n in names}
    if success:
        bad = [n for n, values in data.items() if not np.all(np.isfinite(values))]
        if bad:
            success, message = False, f"non-finite values in channels {bad}"
    units = {n: arm.channels.get(n) or (driver.units().get(n) if driver else None) or CHANNEL_UNITS.get(n, "")
             for n in names}
    units.update({"kinetic_energy": "J", "potential_energy": "J"} if energy else {})
    units = {n: units[n] for n in names}
    roles = {n: ("input" if n in arm.inputs else "output") for n in names}
    fields = {k: np.vstack(v) for k, v in field_rows.items()} if keep_states else {}
    return Result(
        time=time_arr, channels=data, units=units, roles=roles, params=dict(arm.params), success=success,
        message=message, fields=fields,
        metadata={
            "flexsim_version": __version__,
            "solver": {
                "backend": "exudyn", "exudyn_version": getattr(exu, "__version__", ""), "integrator": integrator,
                "exudyn_integrator": _integrator_description(integrator, integrator_options), "dt": h,
                "t_end": float(t_end), **integrator_options, "elements": arm.elements, "beam": arm.options.beam,
                "axial_stiffness": [arm.options.EA(arm.params[k], arm.params[k.replace("EI", "length")])
                                    for k in sorted(arm.params) if k.endswith(".EI")],
                "coupling": arm.options.coupling, "output_every": every,
                "newton_relative_tolerance": arm.options.newton_relative_tolerance,
                "newton_absolute_tolerance": arm.options.newton_absolute_tolerance,
            },
            "stats": stats,
            "wall_time": wall,
        },
    )


def _equilibrium(arm: ExudynArm, s, initial: Mapping) -> None:
    """Static equilibrium under a constant hub torque as the initial state (constrained arm)."""
    if arm.arm != "constrained_single_link":
        raise ScenarioError(f"initial.state = \"equilibrium\" is defined for the constrained arm only; got {arm.arm!r}")
    if "hub_torque" in initial:
        tau = float(initial["hub_torque"])
        arm.apply({"hub_torque": tau})
        _solve_static(arm, s)
        return
    target = float(initial["contact_force"])
    tau = target * arm.params["link.length"]  # linear statics λ = τ/ℓ (Liu eq. 20); corrected below
    for _ in range(3):  # secant on the geometrically nonlinear statics, λ(τ) nearly linear
        arm.apply({"hub_torque": tau})
        _solve_static(arm, s)
        lam = arm.measure(["contact_force"])["contact_force"]
        if lam == 0 or abs(lam - target) <= 1e-12 * max(1.0, abs(target)):
            break
        tau *= target / lam


def _solve_static(arm: ExudynArm, s) -> None:
    exu = arm.exu
    sd = arm.mbs.systemData
    # start from the undeformed reference: from a converged state exudyn's relative Newton
    # criterion (relative to the initial residual) cannot be met and the solver stalls
    for setter, size in ((sd.SetODE2Coordinates, sd.ODE2Size()), (sd.SetODE2Coordinates_t, sd.ODE2Size()),
                         (sd.SetAECoordinates, sd.AEsize())):
        setter(np.zeros(size), exu.ConfigurationType.Initial)
    try:
        ok = arm.mbs.SolveStatic(s, updateInitialValues=True)
        arm._multiplier_sign = STATIC_MULTIPLIER_SIGN
    except exu.SolverError as exc:
        raise IntegrationError(f"exudyn's static solver failed for the initial equilibrium: {exc}") from None
    if not ok:
        raise IntegrationError("exudyn's static solver failed for the initial equilibrium")


# --------------------------------------------------------------------------- scenarios


def options_for(sc) -> ExudynOptions:
    """Backend options of a scenario: the two-link start configuration from ``initial.perturbation``.

    On the exudyn backend ``initial.perturbation = {joint_angle_1 = a, joint_angle_2 = b}``
    [rad] starts the two-link arm undeformed and at rest at θ = (a, b) (offsets from the
    fully extended reference configuration θ = 0, which is exact for the nonlinear model).
    """
    where = sc.path or sc.name
    perturbation = dict(sc.initial.get("perturbation", {}))
    if not perturbation:
        return ExudynOptions()
    if sc.model.arm != "two_link":
        raise ScenarioError(located(where, "initial.perturbation", "is not supported by the exudyn backend for the "
                                    "constrained arm (it would break the tip constraint); use the custom backend"))
    allowed = ("joint_angle_1", "joint_angle_2")
    config = [0.0, 0.0]
    for name, value in perturbation.items():
        if name not in allowed:
            raise ScenarioError(located(where, f"initial.perturbation.{name}", f"the exudyn two-link arm starts from "
                                        f"joint angles only; allowed: {', '.join(allowed)}"))
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ScenarioError(located(where, f"initial.perturbation.{name}", f"must be a number [rad]; got {value!r}"))
        config[allowed.index(name)] = float(value)
    return ExudynOptions(configuration=tuple(config))


def run_scenario(sc, progress=None, options: ExudynOptions | None = None) -> Result:
    """Run a scenario with ``solver.backend = "exudyn"`` (the runner's dispatch calls this).

    Builds the arm of the scenario's model file as an exudyn system, resolves its
    controller from the registry and runs :func:`simulate`.

    Raises
    ------
    ExudynUnavailable
        exudyn is not installed.
    ScenarioError
        The model declares effects (not modelled by this backend), or the initial state is not supported.
    """
    from flexsim.files import modelfile, scenario as scenario_mod

    where = sc.path or sc.name
    if sc.model.effects:
        names = [e.get("name") for e in sc.model.effects]
        raise ScenarioError(located(where, "model", f"effects {names} of the model file are not modelled by the exudyn "
                                    "backend; run with solver.backend = \"custom\" or remove them"))
    options = options or options_for(sc)
    solver = sc.solver
    signals = scenario_mod.signals(sc)
    controller = None
    plant_model = None
    if sc.controller:
        from pathlib import Path

        from flexsim.controllers import _resolve

        base = Path(sc.path).parent if sc.path else Path(".")
        cls, params = _resolve(sc.controller, where, base)
        controller = cls(params)
        if type(controller).realization is not _base_realization():
            plant_model = modelfile.build(sc.model)
    initial = None
    if sc.initial.get("state", "rest") == "equilibrium":
        initial = {k: sc.initial[k] for k in ("hub_torque", "contact_force") if k in sc.initial}
    arm = build(sc.model.arm, sc.model.params, sc.model.elements, options)
    integrator_options = {k: solver[k] for k in ("beta", "gamma", "spectral_radius") if k in solver}
    result = simulate(
        arm, signals, float(solver["t_end"]), float(solver["dt"]), controller=controller, plant_model=plant_model,
        integrator=solver["integrator"], integrator_options=integrator_options,
        output_every=int(sc.outputs.get("every", 1)), channels=sc.outputs.get("channels"),
        keep_states=bool(sc.outputs.get("fields", False)), progress=progress, initial=initial,
    )
    if controller is not None:
        result.metadata["controller"] = {"name": controller.name, "parameters": dict(controller.params),
                                         "states": [f"x{i}" for i in range(int(getattr(controller, "nstates", 0)))],
                                         "called_from": options.coupling}
    return result


def _base_realization():
    from flexsim.controllers.base import Controller

    return Controller.realization


__all__ = ["ARMS", "BEAMS", "COUPLINGS", "CONTACT_SIGN", "EXUDYN_VERSION", "ExudynArm", "ExudynOptions",
           "ExudynUnavailable", "ROOT_MOMENT_SIGN", "STATIC_MULTIPLIER_SIGN", "build", "linearized_frequencies", "options_for", "require_exudyn",
           "run_scenario", "simulate"]
