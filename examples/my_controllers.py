"""Example of a user controller (docs/controllers.md): a PID on the hub angle."""

import numpy as np
from flexsim.controllers import Controller, LinearRealization, register_controller
from flexsim.registry import Parameter


@register_controller
class HubPID(Controller):
    """PID on the hub angle: τ = k_p e + k_i ∫e − k_d θ', e = θ_ref − θ."""

    name = "hub_pid"
    parameters = (
        Parameter("kp", "N m/rad", "proportional gain"),
        Parameter("ki", "N m/(rad s)", "integral gain"),
        Parameter("kd", "N m s/rad", "derivative gain", positive=False),
    )
    sensors = ("hub_angle", "hub_rate")
    references = ("hub_angle_reference",)
    actuators = ("hub_torque",)

    def realization(self, plant):
        kp, ki, kd = (float(self.params[k]) for k in ("kp", "ki", "kd"))
        # state: the integral of the error
        return LinearRealization(
            A=np.zeros((1, 1)), B_y=np.array([[-1.0, 0.0]]), B_r=np.array([[1.0]]),
            C=np.array([[ki]]), D_y=np.array([[-kp, -kd]]), D_r=np.array([[kp]]),
            sensors=self.sensors, references=self.references, actuators=self.actuators,
            state_names=("hub_pid.integral",),
        )
