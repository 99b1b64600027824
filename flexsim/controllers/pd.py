"""Joint PD regulation: τ = k_p (θ_ref − θ) − k_d θ' (collocated, passive)."""

from __future__ import annotations

import numpy as np

from flexsim.model.form import Model
from flexsim.registry import Parameter
from flexsim.controllers.base import Controller, LinearRealization, register_controller


@register_controller
class HubPD(Controller):
    """Collocated PD on the hub angle: τ = k_p (θ_ref − θ) − k_d θ'.

    The reference ``hub_angle_reference`` [rad] is a scenario input.
    """

    name = "hub_pd"
    parameters = (
        Parameter("kp", "N m/rad", "proportional gain"),
        Parameter("kd", "N m s/rad", "derivative gain", positive=False),
    )
    sensors = ("hub_angle", "hub_rate")
    references = ("hub_angle_reference",)
    actuators = ("hub_torque",)

    def realization(self, plant: Model) -> LinearRealization:
        kp, kd = float(self.params["kp"]), float(self.params["kd"])
        return LinearRealization(
            A=np.zeros((0, 0)), B_y=np.zeros((0, 2)), B_r=np.zeros((0, 1)), C=np.zeros((1, 0)),
            D_y=np.array([[-kp, -kd]]), D_r=np.array([[kp]]), sensors=self.sensors, references=self.references,
            actuators=self.actuators, state_names=(),
        )
