"""An arm as an exudyn multibody system: its inputs, the reading of its state, energy, linearization.

The arm kinds (:mod:`flexsim.backends.exudyn.arms`) subclass :class:`ExudynArm`
and build their items in ``_build``; what is read here is common to them.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

from flexsim.backends.exudyn.builder import Builder, Node
from flexsim.backends.exudyn.dependency import require_exudyn
from flexsim.backends.exudyn.options import ExudynOptions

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


class ExudynArm:
    """An arm built as an exudyn multibody system, with flexsim's inputs and channels.

    Build one with :func:`flexsim.backends.exudyn.arms.build`. The arm owns its exudyn ``SystemContainer``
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
        self.builder = Builder(exu, self.mbs, options)
        self._loads: dict[str, list[tuple[int, float]]] = {}
        self._values: dict[str, float] = {name: 0.0 for name in self.inputs}
        self._user_function = None
        #: sign of the multipliers in the current state: 1 after dynamic steps, STATIC_MULTIPLIER_SIGN after SolveStatic
        self._multiplier_sign = 1.0
        self._build()
        self.mbs.Assemble()
        self._nodes = {key: Node(self.mbs.GetNodeODE2Index(n), np.asarray(self.mbs.GetNodeParameter(n, "referenceCoordinates"), dtype=float))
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
        def load_user_function(mbs, t, load, _name=name, _sign=sign):
            # implicit coupling: the controller is evaluated at every Newton iteration (coupling.py)
            return [0.0, 0.0, _sign * self._user_function(t)[_name]] if self._user_function else [0.0, 0.0, 0.0]

        uf = load_user_function if self.options.coupling == "implicit" else None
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
