"""Arm kinds: one module per kind, each with ``ARM``, ``PARAMETERS``, ``CHANNELS``, ``INPUTS`` and ``build``.

An arm linearized about a configuration (the two-link arm) declares it by
``DEFAULT_CONFIGURATION``, one angle [rad] per joint: its model files may then
have a ``[configuration]`` table (``theta1``, ``theta2``, ...) and ``build`` takes
``theta``. The tables below are derived from the arm modules; nothing else lists
arm parameters, channels or configurations. Adding an arm kind means writing its
module and registering it in :data:`ARMS`.
"""

from __future__ import annotations

from types import ModuleType

from flexsim.errors import PluginError
from flexsim.model.arms import constrained_single_link, two_link
from flexsim.model.arms.base import ChannelDeclaration
from flexsim.registry import Registry

#: arm kind key -> module: a :class:`flexsim.registry.Registry` as the plugin kinds have (``lookup`` suggests the
#: nearest key), filled by :func:`register` under each module's ``ARM``
ARMS = Registry("arm kind")


def register(module: ModuleType) -> ModuleType:
    """Enter an arm module under its ``ARM`` key; a second module under a taken key is refused."""
    key = getattr(module, "ARM", "")
    if not key or not isinstance(key, str):
        raise PluginError(f"arm module {module.__name__} has no 'ARM' (its registry key)")
    if key in ARMS and ARMS[key] is not module:
        raise PluginError(f"arm kind {key!r} is registered twice ({ARMS[key].__name__}, {module.__name__})")
    ARMS[key] = module
    return module


for _module in (constrained_single_link, two_link):
    register(_module)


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
#: arm -> {configuration key: default angle [rad]} of the arms linearized about a configuration (those that
#: declare ``DEFAULT_CONFIGURATION``): the keys of a model file's ``[configuration]`` table, theta1, theta2, ...
ARM_CONFIGURATIONS: dict[str, dict[str, float]] = {
    arm: {f"theta{i + 1}": float(angle) for i, angle in enumerate(module.DEFAULT_CONFIGURATION)}
    for arm, module in ARMS.items() if hasattr(module, "DEFAULT_CONFIGURATION")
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

__all__ = ["ARMS", "ARM_CHANNELS", "ARM_CONFIGURATIONS", "ARM_PARAMETERS", "CHANNEL_UNITS", "INPUT_CHANNELS", "PARAMETER_GROUPS",
           "ChannelDeclaration", "register"]
