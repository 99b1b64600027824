"""What an arm kind declares once: its channels (name, unit, role); its parameters are :class:`flexsim.registry.Parameter`."""

from __future__ import annotations

from dataclasses import dataclass

#: roles of a channel in a measurement (shared/formats/measurement.md)
ROLES = ("input", "output")


@dataclass(frozen=True)
class ChannelDeclaration:
    """One channel of an arm kind, after the tables of shared/formats/measurement.md.

    Attributes
    ----------
    name
        Channel name (``hub_angle``).
    unit
        SI unit (``"rad"``).
    role
        ``"input"`` (a commanded actuator) or ``"output"`` (a sensor).
    measured
        True: a channel of the arm's measurement format (in the format document's
        order); False: a channel that runs record but measurements do not have
        (a controller's internal signal).
    """

    name: str
    unit: str
    role: str = "output"
    measured: bool = True
