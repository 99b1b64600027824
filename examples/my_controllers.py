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


@register_controller
class SaturatedHubPD(Controller):
    """PD on the hub angle through a smooth torque limit: τ = τ_max tanh((k_p e − k_d θ')/τ_max), e = θ_ref − θ.

    A nonlinear controller: it has no realization, so it implements ``output``
    (and would implement ``update`` with ``nstates`` if it had states); the
    exudyn backend calls it from its pre-step hook with the sensors at the start
    of each step, holding the torque over the step (``dt = None``: every step).
    For small errors it is the linear ``hub_pd`` (tanh x ≈ x); for large ones
    the torque stays within ±τ_max, as a current-limited drive's does.
    """

    name = "saturated_hub_pd"
    parameters = (
        Parameter("kp", "N m/rad", "proportional gain"),
        Parameter("kd", "N m s/rad", "derivative gain", positive=False),
        Parameter("torque_limit", "N m", "largest torque τ_max of the drive"),
    )
    sensors = ("hub_angle", "hub_rate")
    references = ("hub_angle_reference",)
    actuators = ("hub_torque",)

    def output(self, t, xc, y, params):
        kp, kd, limit = (float(params[k]) for k in ("kp", "kd", "torque_limit"))
        demand = kp * (y["hub_angle_reference"] - y["hub_angle"]) - kd * y["hub_rate"]
        return {"hub_torque": limit * np.tanh(demand / limit)}
