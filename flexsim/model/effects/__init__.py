"""Registry of physical effects, and their application to an assembled model.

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

import math
from pathlib import Path
from typing import Iterable

from flexsim.errors import ModelFileError, PluginError, did_you_mean, located
from flexsim.model.form import Model
from flexsim.registry import REQUIRED, Parameter, Registry
from flexsim.model.effects.base import Effect, EffectContext, applied, with_info

#: registry key -> effect class
EFFECTS = Registry("effect", base=Effect)
#: resolved path -> keys, of the user files loaded (the registry's own record)
_LOADED_FILES = EFFECTS._files


def _declaration(row, kind: str) -> Parameter:
    """A row of ``parameters`` or ``options`` as a :class:`Parameter` (plain tuples are accepted)."""
    if isinstance(row, Parameter):
        return row
    if kind == "parameter":  # (name, unit, default, (lo, hi), doc[, aliases])
        name, unit, default, bounds, doc, *aliases = row
        return Parameter(name, unit, doc, default, bounds=bounds, aliases=tuple(aliases[0]) if aliases else ())
    name, unit, default, doc, *rest = row  # (name, unit, default, doc[, kind, fit_bounds])
    kind_, fit_bounds = (list(rest) + ["number", None])[:2]
    return Parameter(name, unit, doc, REQUIRED if default is None else default, kind=kind_,
                     fit_bounds=fit_bounds)


def register_effect(cls: type) -> type:
    """Class decorator: store ``cls`` in :data:`EFFECTS` under ``cls.name``; duplicates are rejected.

    Raises
    ------
    PluginError
        The class has no ``name``, is not an :class:`Effect`, a parameter lacks
        unit, bounds or doc, or another class is registered under the name.
        Parameters and options given as plain tuples ``(name, unit, default,
        (lo, hi), doc)`` and ``(name, unit, default, doc)`` are converted to
        :class:`flexsim.registry.Parameter`.
    """
    if not isinstance(cls, type) or not issubclass(cls, Effect):
        raise PluginError(f"effect {cls!r} must be a subclass of flexsim.model.effects.Effect")
    name = getattr(cls, "name", "")
    try:
        cls.parameters = tuple(_declaration(p, "parameter") for p in cls.parameters)
        cls.options = tuple(_declaration(o, "option") for o in cls.options)
    except (TypeError, ValueError) as exc:
        raise PluginError(f"effect {name!r}: parameters must be (name, unit, default, (lo, hi), doc) and options "
                          f"(name, unit, default, doc); {exc}") from None
    for p in cls.parameters:
        if not p.doc or p.unit is None:
            raise PluginError(f"effect {name!r}: parameter {p.name!r} needs a unit and a doc")
        if p.bounds is None and cls.bounds is Effect.bounds:
            raise PluginError(f"effect {name!r}: parameter {p.name!r} has no bounds; give (lo, hi) or override bounds()")
        if p.bounds is not None and not (0 < p.bounds[0] < p.bounds[1] < math.inf):
            raise PluginError(f"effect {name!r}: parameter {p.name!r} bounds must be 0 < lo < hi < inf; got {p.bounds}")
        if p.default is None and cls.defaults is Effect.defaults:
            raise PluginError(f"effect {name!r}: parameter {p.name!r} has no default; give one or override defaults()")
    return EFFECTS.register(cls)


def get_effect(key) -> type:
    """An effect class by registry key, or the class itself (``Registry.lookup``)."""
    if isinstance(key, type) and not issubclass(key, Effect):
        raise PluginError(f"effect must be one of {sorted(EFFECTS)} or an Effect subclass; got {key!r}")
    return EFFECTS.lookup(key)


def load_user_effects(path: str | Path) -> list[str]:
    """Import a user's Python file (anywhere, e.g. outside flexsim/) that registers effects.

    The file is imported once per resolved path (``Registry.load_file``).

    Returns
    -------
    list[str]
        Registry keys the file added.

    Raises
    ------
    PluginError
        The file is missing, or importing it failed (the message gives the exception on one line).
    """
    return EFFECTS.load_file(path)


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
    required = [o.name for o in effect.options if options.get(o.name) is None]
    if required:
        raise ModelFileError(located(where, place, f"effect {cls.name!r} needs options: {', '.join(required)}"))
    return effect, values, options


def apply_effects(model: Model, declarations: Iterable[dict], where: str = "<model>") -> Model:
    """Add the declared effects to an assembled model.

    Parameters
    ----------
    model
        The arm as assembled (``flexsim.model.arms.<kind>.build``), possibly with effects already.
    declarations
        ``[[effects]]`` tables: each a dict with ``name``, its parameters (by
        name or alias) and options, and optionally ``file`` (a user's effect file).
    where
        The model file (for messages, and to find ``file`` relative to it).

    Returns
    -------
    Model
        A new model; ``info["effects"]`` lists what was applied, in order.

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
        if not isinstance(new, Model):
            raise PluginError(f"effect {effect.name!r}: apply() must return a Model; got {type(new).__name__}")
        entry = {"name": effect.name, "key": key, "stage": stage, "parameters": dict(values), "options": dict(options)}
        model = with_info(new, effects=applied(new) + [entry])
    return model


def declaration(name: str, parameters: dict, options: dict | None = None) -> dict:
    """An ``[[effects]]`` table as a dict: ``{"name": name, **parameters, **options}``."""
    return {"name": name, **dict(parameters), **dict(options or {})}


# --------------------------------------------------------------------------- documentation


def _fmt(x) -> str:
    return "nominal" if x is None else f"{x:g}"


def effect_markdown(cls: type) -> str:
    """Markdown section of one effect, generated from its class (physics, parameters, options)."""
    effect = cls()
    lines = [f"### `{cls.name}`: {cls.title}", ""]
    doc = (cls.__doc__ or "").strip()
    lines += [" ".join(part.split()) for part in doc.split("\n\n")]
    lines = [lines[0], ""] + [p + "\n" for p in lines[2:]]
    lines += ["| parameter | unit | default | bounds | meaning |", "|---|---|---|---|---|"]
    for p in effect.parameters:
        if p.bounds is None:
            lo, hi = getattr(cls, "relative_bounds", (None, None))
            bounds = f"{lo:g} – {hi:g} × nominal" if lo else "computed"
        else:
            bounds = f"{p.bounds[0]:g} – {p.bounds[1]:g}"
        alias = f" (also `{'`, `'.join(p.aliases)}`)" if p.aliases else ""
        lines.append(f"| `{p.name}`{alias} | {p.unit} | {_fmt(p.default)} | {bounds} | {p.doc} |")
    if effect.options:
        lines += ["", "| option | unit | default | meaning |", "|---|---|---|---|"]
        for o in effect.options:
            default = "required" if o.required else f"`{o.default}`"
            if o.fit_bounds:
                default += f" (diagnose may refine it within {o.fit_bounds[0]:g} – {o.fit_bounds[1]:g})"
            lines.append(f"| `{o.name}` | {o.unit or '-'} | {default} | {o.doc} |")
    lines += ["", f"Applies to: {', '.join(f'`{a}`' for a in effect.arms)}. Stage {effect.stage} "
              f"({['recalibration', 'mechanics', 'actuators', 'sensors'][effect.stage] if 0 <= effect.stage <= 3 else 'custom'}). "
              f"Residual signature: {cls.signature}.", ""]
    return "\n".join(lines)


def effects_markdown(names: Iterable[str] | None = None) -> str:
    """The generated reference of docs/effects.md (built-ins, in registry order)."""
    names = list(EFFECTS) if names is None else list(names)
    return "\n".join(effect_markdown(EFFECTS[name]) for name in names)


# --------------------------------------------------------------------------- built-ins

from flexsim.model.effects.actuator import ActuatorLag  # noqa: E402
from flexsim.model.effects.contact import ContactCompliance, TipRotaryInertia  # noqa: E402
from flexsim.model.effects.damping import KelvinVoigtDamping  # noqa: E402
from flexsim.model.effects.hub import CoulombTorque, HubCoulombFriction, HubViscousFriction  # noqa: E402
from flexsim.model.effects.recalibration import ParameterRecalibration, RecalibrateEI, RecalibrateHubInertia, RecalibrateMassPerLength
from flexsim.model.effects.sensors import SensorGain  # noqa: E402

BUILTIN = (
    KelvinVoigtDamping,
    HubViscousFriction,
    HubCoulombFriction,
    ContactCompliance,
    TipRotaryInertia,
    ActuatorLag,
    SensorGain,
    RecalibrateHubInertia,
    RecalibrateEI,
    RecalibrateMassPerLength,
)
for _cls in BUILTIN:
    register_effect(_cls)

__all__ = [
    "EFFECTS", "BUILTIN", "Effect", "EffectContext", "Parameter", "apply_effects",
    "declaration", "effect_markdown", "effects_markdown", "get_effect", "load_user_effects", "register_effect",
    "resolve_declaration", "ActuatorLag", "ContactCompliance", "CoulombTorque", "HubCoulombFriction",
    "HubViscousFriction", "KelvinVoigtDamping", "ParameterRecalibration", "RecalibrateEI",
    "RecalibrateHubInertia", "RecalibrateMassPerLength", "SensorGain", "TipRotaryInertia",
]
