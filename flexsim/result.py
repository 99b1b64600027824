"""The one time response of flexsim, for simulated runs and replays alike: time, named channels, provenance."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from flexsim.model.arms import CHANNEL_UNITS, INPUT_CHANNELS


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
            # a reference <channel>_reference is in the unit of the channel it sets
            if not self.units.get(name):
                self.units[name] = CHANNEL_UNITS.get(name) or CHANNEL_UNITS.get(name.removesuffix("_reference"), "")
            self.roles.setdefault(name, "input" if name in INPUT_CHANNELS else "output")
