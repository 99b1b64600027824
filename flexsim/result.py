"""The one time response of flexsim, for simulated runs and replays alike: time, named channels, provenance."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: Units of the channels flexsim knows (names of shared/formats/measurement.md).
CHANNEL_UNITS: dict[str, str] = {
    "hub_torque": "N m",
    "hub_angle": "rad",
    "hub_rate": "rad/s",
    "contact_force": "N",
    "root_moment": "N m",
    "contact_force_reference": "N",
    "virtual_contact_force": "N",
    "control_input": "N m",
    "tip_deflection": "m",
    "joint_torque_1": "N m",
    "joint_torque_2": "N m",
    "joint_angle_1": "rad",
    "joint_angle_2": "rad",
    "tip_x": "m",
    "tip_y": "m",
    "root_moment_1": "N m",
    "root_moment_2": "N m",
}


@dataclass
class Result:
    """Time series of one run, after python-control's ``TimeResponseData``.

    Attributes
    ----------
    time
        Sample times [s], shape (n,), strictly increasing.
    channels
        Output and input channels by name, each shape (n,).
    units
        Unit of each channel, e.g. ``{"contact_force": "N"}``.
    roles
        ``"input"`` or ``"output"`` for each channel (measurement.md roles).
    params
        Resolved physical parameters by dotted name (``link.EI``, ...).
    success
        False when the integration stopped early; ``message`` says why.
    message
        Human-readable status.
    metadata
        Provenance: scenario text, solver settings, flexsim version, wall time, ...
    fields
        Optional field data (e.g. nodal deflections), name -> array shape (n, m).
    states
        Optional coordinates of the integrator at the sample times: ``q``, ``v``
        (shape (n, n_dof)), ``mu`` (multipliers), ``z`` (first-order states).
        Integrator counters (steps, factorizations, ...) are in ``metadata["stats"]``.
    """

    time: np.ndarray
    channels: dict[str, np.ndarray]
    units: dict[str, str] = field(default_factory=dict)
    roles: dict[str, str] = field(default_factory=dict)
    params: dict[str, float] = field(default_factory=dict)
    success: bool = True
    message: str = ""
    metadata: dict = field(default_factory=dict)
    fields: dict[str, np.ndarray] = field(default_factory=dict)
    states: dict[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.time = np.asarray(self.time, dtype=float)
        for name, values in self.channels.items():
            values = np.asarray(values, dtype=float)
            if values.shape != self.time.shape:
                raise ValueError(
                    f"channel {name!r} has shape {values.shape}; expected {self.time.shape} like time"
                )
            self.channels[name] = values
            self.units.setdefault(name, CHANNEL_UNITS.get(name, ""))
            self.roles.setdefault(name, "input" if name in ("hub_torque", "joint_torque_1", "joint_torque_2") else "output")
