"""Registry of controllers, and closing the loop of a scenario.

Built-ins are imported explicitly, so a broken one fails at import. A user
adds a controller from a Python file of their own: the scenario's
``[controller]`` table names it with ``file = "my_controller.py"`` (relative
to the scenario), and that file defines a :class:`Controller` subclass
decorated with :func:`register_controller` (see docs/controllers.md).
"""

from __future__ import annotations

from pathlib import Path

from flexsim.errors import PluginError, ScenarioError, did_you_mean, located
from flexsim.controllers.base import (CONTROLLERS, Controller, LinearRealization, close_loop_linear, get_controller,
                                      register_controller)
from flexsim.controllers.damaren1998 import MuTipPD, RigidInverseDynamics
from flexsim.controllers.liu2016 import PassivePD, PassivePDBeamCompensator, RootMomentInput, warn
from flexsim.controllers.pd import HubPD

#: the built-in controllers, imported explicitly so that a broken one fails at import
BUILTIN = (RootMomentInput, PassivePD, PassivePDBeamCompensator, HubPD, RigidInverseDynamics, MuTipPD)


def load_user_controllers(path: str | Path) -> list[str]:
    """Import a user's Python file that registers controllers (once per file); the keys it added."""
    return CONTROLLERS.load_file(path)


def _resolve(table: dict, where: str, base: Path):
    table = dict(table)
    if "file" in table:
        file = Path(table.pop("file"))
        load_user_controllers(file if file.is_absolute() else base / file)
    if "name" not in table:
        raise ScenarioError(located(where, "controller.name", f"missing; one of {sorted(CONTROLLERS)}"))
    name = table.pop("name")
    try:
        cls = get_controller(name)
    except PluginError as exc:
        raise ScenarioError(located(where, "controller.name", str(exc))) from None
    declared = {p.name: p for p in cls.parameters}
    params = {}
    for key, value in table.items():
        if key not in declared:
            raise ScenarioError(located(where, f"controller.{key}", f"unknown parameter of {name!r}{did_you_mean(key, declared)}; parameters: {', '.join(declared) or 'none'}"))
        fault = declared[key].check(value)
        if fault:
            raise ScenarioError(located(where, f"controller.{key}", fault))
        params[key] = value
    missing = [p.name for p in cls.parameters if p.required and p.name not in params]
    if missing:
        raise ScenarioError(located(where, "controller", f"{name!r} needs parameters: {', '.join(missing)}"))
    for p in cls.parameters:
        params.setdefault(p.name, p.default)
    return cls, params


def validate_controller(table: dict, where: str, base: Path) -> None:
    """Check a scenario's ``[controller]`` table (name, parameters, user file)."""
    _resolve(table, where, base)


def references_of(table: dict, where: str, base: Path) -> tuple[str, ...]:
    """Reference signal names that the controller of ``table`` reads."""
    if not table:
        return ()
    cls, _ = _resolve(table, where, base)
    return tuple(cls.references)


def resolve_controller(table: dict, where: str, base: Path) -> Controller:
    """The controller of a scenario's ``[controller]`` table, its parameters checked by their declarations."""
    cls, params = _resolve(table, where, base)
    return cls(params)


def close_loop(model, table: dict, signals: dict, scenario) -> tuple:
    """Close the loop of a scenario: (closed model, signals, info)."""
    where = scenario.path or scenario.name
    base = Path(scenario.path).parent if scenario.path else Path(".")
    return close(model, resolve_controller(table, where, base), signals)


def close(model, ctrl: Controller, signals: dict) -> tuple:
    """Close the loop of ``model`` with the controller ``ctrl``: (closed model, signals, info)."""
    cls, params = type(ctrl), ctrl.params
    warn(ctrl.warnings(model, signals))
    if hasattr(ctrl, "augment"):
        closed = ctrl.augment(model)
        states = [s for s in closed.state_names if s not in model.state_names]
    else:
        real = ctrl.realization(model)
        if real is None:
            raise PluginError(f"controller {cls.name!r} has no linear realization, which the custom backend needs; "
                              "run it with solver.backend = \"exudyn\"")
        closed = close_loop_linear(model, real)
        states = list(real.state_names)
    sig = {name: s for name, s in signals.items() if name in closed.inputs}
    return closed, sig, {"name": cls.name, "parameters": params, "states": states}


__all__ = ["BUILTIN", "CONTROLLERS", "Controller", "LinearRealization", "close", "close_loop", "close_loop_linear",
           "get_controller", "register_controller", "load_user_controllers", "resolve_controller"]
