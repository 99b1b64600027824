"""Physical effects: the built-ins, and the validation and application of their declarations to an assembled model.

An effect (contract in :mod:`flexsim.model.effects.base`) is declared in a model
file as an ``[[effects]]`` table with its ``name`` and its parameters::

    [[effects]]
    name = "kelvin_voigt_damping"
    c = 2.5e-3                      # [s]

and :func:`apply_effects` adds the declared effects to the assembled model,
in the order of their stage (recalibrations, mechanics, actuators, sensors).
Built-ins are imported explicitly, so a broken one fails at import. A user's
effect lives in a Python file of their own that defines an :class:`Effect`
subclass decorated with :func:`register_effect`; a model file loads it with
``file = "my_effects.py"`` in the effect's table (relative to the model
file), the command line with ``--effects my_effects.py``, Python with
:func:`load_user_effects` (docs/effects.md, examples/user_effect.py).
"""

from __future__ import annotations

from pathlib import Path
from typing import Iterable

from flexsim.errors import ModelFileError, PluginError, did_you_mean, located
from flexsim.model.flexible.description import NonlinearTwoLink
from flexsim.model.form import Model
from flexsim.registry import Parameter
from flexsim.model.effects.base import Effect, EffectContext, applied, with_info
from flexsim.model.effects.registry import _LOADED_FILES, EFFECTS, get_effect, load_user_effects, register_effect  # noqa: F401
from flexsim.model.effects.markdown import effect_markdown, effects_markdown

# the built-ins, imported explicitly (a broken one fails at import) and in this order, the registry's:
# the order in which diagnose tries the candidates and docs/effects.md lists them
from flexsim.model.effects.damping import KelvinVoigtDamping
from flexsim.model.effects.hub import CoulombTorque, HubCoulombFriction, HubViscousFriction
from flexsim.model.effects.contact import ContactCompliance, TipRotaryInertia
from flexsim.model.effects.actuator import ActuatorLag
from flexsim.model.effects.sensors import SensorGain
from flexsim.model.effects.two_link import Gravity, JointCompliance, JointCoulombFriction, JointViscousFriction
from flexsim.model.effects.recalibration import (ParameterRecalibration, RecalibrateEI, RecalibrateHubInertia,
                                                 RecalibrateMassPerLength, TWO_LINK as TWO_LINK_RECALIBRATIONS)

#: the built-in effects, in registry order
BUILTIN = (
    KelvinVoigtDamping,
    HubViscousFriction,
    HubCoulombFriction,
    ContactCompliance,
    TipRotaryInertia,
    ActuatorLag,
    SensorGain,
    Gravity,
    JointViscousFriction,
    JointCoulombFriction,
    JointCompliance,
    RecalibrateHubInertia,
    RecalibrateEI,
    RecalibrateMassPerLength,
    *TWO_LINK_RECALIBRATIONS,
)


# --------------------------------------------------------------------------- declarations


def resolve_declaration(model: Model, declaration: dict, where: str = "<model>", place: str = "effects[0]",
                        require_parameters: bool = True):
    """Validate one ``[[effects]]`` table against ``model``.

    Returns
    -------
    (effect, values, options)
        The effect instance, its fitted parameters by canonical name and its options (defaults filled in).

    Raises
    ------
    ModelFileError
        Unknown effect or key, a parameter missing, not a number or out of bounds, a required option missing.
    """
    decl = dict(declaration)
    if "file" in decl:
        file = Path(str(decl.pop("file")))
        base = Path(where).parent if where and Path(where).suffix else Path(".")
        try:
            load_user_effects(file if file.is_absolute() else base / file)
        except PluginError as exc:
            raise ModelFileError(located(where, f"{place}.file", str(exc))) from None
    if "name" not in decl:
        raise ModelFileError(located(where, place, f"missing 'name' of the effect; one of {sorted(EFFECTS)}"))
    name = decl.pop("name")
    try:
        cls = get_effect(name)
    except PluginError:
        raise ModelFileError(located(where, f"{place}.name", f"unknown effect {name!r}{did_you_mean(name, EFFECTS)}; "
                                     f"known: {', '.join(sorted(EFFECTS))} (a user effect needs file = \"...\")")) from None
    effect = cls()
    if model.arm not in effect.arms:
        raise ModelFileError(located(where, f"{place}.name", f"effect {cls.name!r} applies to arms {list(effect.arms)}, "
                                     f"not {model.arm!r}"))
    aliases = {}
    for p in effect.parameters:
        aliases[p.name] = p.name
        for a in p.aliases:
            aliases[a] = p.name
    option_names = {o.name: o for o in effect.options}
    bounds = effect.bounds(model)
    values: dict[str, float] = {}
    options: dict[str, object] = {}
    for key, value in decl.items():
        if key in aliases:
            canonical = aliases[key]
            if canonical in values:
                raise ModelFileError(located(where, f"{place}.{key}", f"{cls.name}: parameter {canonical!r} given twice"))
            p = next(p for p in effect.parameters if p.name == canonical)
            fault = p.check(value, bounds[canonical])
            if fault:
                within = f"{cls.name}: {canonical} " if fault.startswith("must lie") else ""
                raise ModelFileError(located(where, f"{place}.{key}", within + fault))
            values[canonical] = float(value)
        elif key in option_names:
            o = option_names[key]
            fault = o.check(value)
            if fault:
                raise ModelFileError(located(where, f"{place}.{key}", fault))
            options[key] = float(value) if o.kind == "number" else value
        else:
            known = list(aliases) + list(option_names)
            raise ModelFileError(located(where, f"{place}.{key}", f"unknown key of effect {cls.name!r}{did_you_mean(key, known)}; "
                                         f"allowed: {', '.join(['name', 'file'] + known)}"))
    missing = [f"{p.name} [{p.unit}]" for p in effect.parameters if p.name not in values]
    if missing and require_parameters:
        raise ModelFileError(located(where, place, f"effect {cls.name!r} needs parameters: {', '.join(missing)}"))
    for name_, default in effect.defaults(model).items():
        values.setdefault(name_, default)
    options = effect.option_values(options)
    required = [o.name for o in effect.options if o.required and options.get(o.name) is None]
    if required:
        raise ModelFileError(located(where, place, f"effect {cls.name!r} needs options: {', '.join(required)}"))
    return effect, values, options


def apply_effects(model: Model | NonlinearTwoLink, declarations: Iterable[dict], where: str = "<model>"
                  ) -> Model | NonlinearTwoLink:
    """Add the declared effects to an assembled model.

    Parameters
    ----------
    model
        The arm as assembled (``flexsim.model.arms.<kind>.build``), or the nonlinear two-link model
        (:class:`~flexsim.model.flexible.description.NonlinearTwoLink`), possibly with effects already.
    declarations
        ``[[effects]]`` tables: each a dict with ``name``, its parameters (by
        name or alias) and options, and optionally ``file`` (a user's effect file).
    where
        The model file (for messages, and to find ``file`` relative to it).

    Returns
    -------
    Model or NonlinearTwoLink
        A new model of the same kind; ``info["effects"]`` lists what was applied, in order.

    Raises
    ------
    ModelFileError
        A declaration is invalid (see :func:`resolve_declaration`) or declares an effect twice.
    """
    resolved = []
    seen = {entry["key"]: "the model" for entry in applied(model)}
    for i, declaration in enumerate(declarations):
        place = f"effects[{i}]"
        if not isinstance(declaration, dict):
            raise ModelFileError(located(where, place, "must be a table with 'name' and the effect's parameters"))
        effect, values, options = resolve_declaration(model, declaration, where, place)
        key = effect.key(options)
        if key in seen:
            raise ModelFileError(located(where, place, f"effect {effect.label(options)!r} is declared twice "
                                         f"(also in {seen[key]}); declare it once"))
        seen[key] = place
        resolved.append((effect.stage, i, effect, values, options, key))
    resolved.sort(key=lambda item: (item[0], item[1]))
    context = EffectContext(where=str(where))
    for stage, i, effect, values, options, key in resolved:
        try:
            new = effect.apply(model, {**values, **options}, context)
        except (PluginError, ModelFileError) as exc:
            raise ModelFileError(located(where, f"effects[{i}]", str(exc))) from None
        kind = NonlinearTwoLink if isinstance(model, NonlinearTwoLink) else Model
        if not isinstance(new, kind):
            raise PluginError(f"effect {effect.name!r}: apply() must return a {kind.__name__}; got {type(new).__name__}")
        entry = {"name": effect.name, "key": key, "stage": stage, "parameters": dict(values), "options": dict(options)}
        model = with_info(new, effects=applied(new) + [entry])
    return model


def declaration(name: str, parameters: dict, options: dict | None = None) -> dict:
    """An ``[[effects]]`` table as a dict: ``{"name": name, **parameters, **options}``."""
    return {"name": name, **dict(parameters), **dict(options or {})}


__all__ = [
    "EFFECTS", "BUILTIN", "Effect", "EffectContext", "Parameter", "apply_effects",
    "declaration", "effect_markdown", "effects_markdown", "get_effect", "load_user_effects", "register_effect",
    "resolve_declaration", "ActuatorLag", "ContactCompliance", "CoulombTorque", "HubCoulombFriction",
    "HubViscousFriction", "KelvinVoigtDamping", "ParameterRecalibration", "RecalibrateEI",
    "RecalibrateHubInertia", "RecalibrateMassPerLength", "SensorGain", "TipRotaryInertia",
    "Gravity", "JointViscousFriction", "JointCoulombFriction", "JointCompliance", "TWO_LINK_RECALIBRATIONS",
]
