"""End-effector tracking of a two-link run: the desired tip path ρ_d(t) and the error |ρ − ρ_d|.

The desired path is taken, in this order, from the run's ``tip_x_reference``
and ``tip_y_reference`` channels (Damaren's controllers record it), else
rebuilt from the controller recorded in the run's metadata: the rigid
joint trajectory θ_n(t) of Damaren (1998), sec. 5
(:func:`flexsim.controllers.damaren1998.joint_trajectory`) mapped through the
rigid forward kinematics ρ_d = F(θ_n, 0)
(:func:`flexsim.model.kinematics.forward`). A run without either has no
desired path (None).

References
----------
C. J. Damaren, "Modal properties and control system design for two-link
flexible manipulators", Int. J. Robotics Research 17(6), 1998, pp. 667-678,
sec. 5, Figs 7-8.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

from flexsim.controllers.damaren1998 import MuTipPD, RigidInverseDynamics, joint_trajectory
from flexsim.model import kinematics

__all__ = ["desired_tip_path", "joint_rates", "tip_error"]

#: Controllers whose reference is θ_n(t) with parameters ``theta_d`` [rad] and ``duration`` [s].
TRAJECTORY_CONTROLLERS = (RigidInverseDynamics.name, MuTipPD.name)


def desired_tip_path(time: np.ndarray, channels: Mapping[str, np.ndarray], params: Mapping[str, object],
                     controller: Mapping[str, object] | None) -> tuple[np.ndarray, str] | None:
    """ρ_d(t) [m], shape (n, 2), and where it came from; None when the run has no desired path.

    Parameters
    ----------
    time
        Sample times [s], shape (n,).
    channels
        The run's channels; ``tip_x_reference``/``tip_y_reference`` [m] are used when present.
    params
        Physical parameters by dotted name (``link1.length`` [m], ...).
    controller
        The run's ``metadata["controller"]``: ``{"name": ..., "parameters": {...}}``.
    """
    if "tip_x_reference" in channels and "tip_y_reference" in channels:
        return np.column_stack([channels["tip_x_reference"], channels["tip_y_reference"]]), "recorded reference"
    controller = controller or {}
    if controller.get("name") not in TRAJECTORY_CONTROLLERS:
        return None
    values = dict(controller.get("parameters") or {})
    try:
        props = kinematics.TwoLinkProperties.from_params({k: float(v) for k, v in params.items()
                                                         if isinstance(v, (int, float))})
        theta_d, duration = float(values["theta_d"]), float(values["duration"])
    except (KeyError, TypeError, ValueError):
        return None
    angle, _, _ = joint_trajectory(np.asarray(time, dtype=float), theta_d, duration)
    return kinematics.forward(props, np.stack([angle, angle], axis=-1)), "rigid path F(θ_n(t), 0)"


def tip_error(channels: Mapping[str, np.ndarray], desired: np.ndarray) -> np.ndarray | None:
    """|ρ − ρ_d| [m], shape (n,); None when the run has no ``tip_x``/``tip_y``."""
    if "tip_x" not in channels or "tip_y" not in channels:
        return None
    return np.hypot(channels["tip_x"] - desired[:, 0], channels["tip_y"] - desired[:, 1])


def joint_rates(time: np.ndarray, channels: Mapping[str, np.ndarray]) -> tuple[dict[str, np.ndarray], bool]:
    """θ_1', θ_2' [rad/s] by channel name, and whether they were differentiated from the joint angles.

    The recorded ``joint_rate_n`` channels are used when present; else the
    second-order central difference of ``joint_angle_n`` (``numpy.gradient``).
    """
    rates, differentiated = {}, False
    for n in (1, 2):
        if f"joint_rate_{n}" in channels:
            rates[f"joint_rate_{n}"] = channels[f"joint_rate_{n}"]
        elif f"joint_angle_{n}" in channels and len(time) > 2:
            rates[f"joint_rate_{n}"] = np.gradient(channels[f"joint_angle_{n}"], time)
            differentiated = True
    return rates, differentiated
