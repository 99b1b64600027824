"""Items composed the exudyn way: rigid bodies, beam links, joints, clamps, torques, markers."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flexsim.backends.exudyn.options import ExudynOptions


def rotation(phi: float) -> np.ndarray:
    return np.array([math.cos(phi), math.sin(phi)])


def normal(phi: float) -> np.ndarray:
    return np.array([-math.sin(phi), math.cos(phi)])


class Builder:
    """Small composition helpers on one exudyn MainSystem, after ``exudyn/mainSystemExtensions.py``.

    ``exu`` is the module :func:`flexsim.backends.exudyn.dependency.require_exudyn` returned.
    """

    def __init__(self, exu, mbs, options: ExudynOptions) -> None:
        ii = exu.itemInterface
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
        end = start + length * rotation(angle)
        link = self.exu.beams.GenerateBeamElementsAlongLine(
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
class Node:
    """ODE2 index and reference coordinates of a node (rigid: x, y, φ; ANCF: x, y, slope x, slope y)."""

    index: int
    reference: np.ndarray


