"""Arm kinds: one module per kind, each with ``ARM``, ``PARAMETERS``, ``CHANNELS``, ``INPUTS`` and ``build``.

The tables below are derived from the arm modules; nothing else lists arm
parameters or channels. Adding an arm kind means writing its module and
adding it to :data:`ARMS`.
"""

from __future__ import annotations

from flexsim.model.arms import constrained_single_link, two_link
from flexsim.model.arms.base import ChannelDeclaration

#: arm kind key -> module (the registration of the arm kinds)
ARMS = {module.ARM: module for module in (constrained_single_link, two_link)}


def _format_unit(unit: str) -> str:
    """A unit as shared/formats/measurement.md writes it (``N m^2`` -> ``N m²``)."""
    return unit.replace("^2", "²").replace("^3", "³")


#: arm -> {measured channel name: unit}, in the order of the format document's tables
ARM_CHANNELS: dict[str, dict[str, str]] = {
    arm: {c.name: c.unit for c in module.CHANNELS if c.measured} for arm, module in ARMS.items()
}
#: arm -> {parameter name: unit} (units as the format document writes them)
ARM_PARAMETERS: dict[str, dict[str, str]] = {
    arm: {p.name: _format_unit(p.unit) for p in module.PARAMETERS} for arm, module in ARMS.items()
}
#: units of every channel that flexsim knows
CHANNEL_UNITS: dict[str, str] = {c.name: c.unit for module in ARMS.values() for c in module.CHANNELS}
#: channels whose role is "input" when a file does not say
INPUT_CHANNELS: tuple[str, ...] = tuple(
    c.name for module in ARMS.values() for c in module.CHANNELS if c.role == "input"
)
#: first parts of the dotted parameter names of every arm (``link``, ``hub``, ``link1``, ...)
PARAMETER_GROUPS: tuple[str, ...] = tuple(
    dict.fromkeys(p.name.split(".")[0] for module in ARMS.values() for p in module.PARAMETERS)
)

__all__ = ["ARMS", "ARM_CHANNELS", "ARM_PARAMETERS", "CHANNEL_UNITS", "INPUT_CHANNELS", "PARAMETER_GROUPS",
           "ChannelDeclaration"]
