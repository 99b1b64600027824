"""The registry of effects: the one decorator that registers an effect class, and the loader of a user's effect file."""

from __future__ import annotations

import math
from pathlib import Path

from flexsim.errors import PluginError
from flexsim.model.effects.base import Effect
from flexsim.registry import REQUIRED, Parameter, Registry

#: registry key -> effect class
EFFECTS = Registry("effect", base=Effect)
#: resolved path -> keys, of the user files loaded (the registry's own record)
_LOADED_FILES = EFFECTS._files
#: the kinds of an effect option: ``"number"`` (a float, in the option's unit) or ``"text"`` (a string, e.g. a
#: channel name); a model file's value is converted (number) or kept (text) by the kind
OPTION_KINDS = ("number", "text")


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
        unit, bounds or doc, an option's ``kind`` is not one of
        :data:`OPTION_KINDS` (``"number"``, ``"text"``) or an option lacks a
        doc, or another class is registered under the name.
        Parameters and options given as plain tuples ``(name, unit, default,
        (lo, hi), doc)`` and ``(name, unit, default, doc)`` are converted to
        :class:`flexsim.registry.Parameter`.
    """
    if not isinstance(cls, type) or not issubclass(cls, Effect):
        raise PluginError(f"effect {cls!r} must be a subclass of flexsim.model.effects.Effect")
    name = getattr(cls, "name", "")
    for o in cls.options:  # before conversion, so a tuple's wrong kind gets this message, not Parameter's
        kind = o.kind if isinstance(o, Parameter) else (tuple(o)[4] if len(tuple(o)) > 4 else "number")
        if kind not in OPTION_KINDS:
            label = o.name if isinstance(o, Parameter) else tuple(o)[0]
            raise PluginError(f"effect {name!r}: option {label!r} has kind {kind!r}; an option's kind must be one "
                              f"of {', '.join(map(repr, OPTION_KINDS))}")
    try:
        cls.parameters = tuple(_declaration(p, "parameter") for p in cls.parameters)
        cls.options = tuple(_declaration(o, "option") for o in cls.options)
    except (TypeError, ValueError) as exc:
        raise PluginError(f"effect {name!r}: parameters must be (name, unit, default, (lo, hi), doc) and options "
                          f"(name, unit, default, doc); {exc}") from None
    for o in cls.options:
        if not o.doc:
            raise PluginError(f"effect {name!r}: option {o.name!r} needs a doc")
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
    """A user's file of effects: :meth:`flexsim.registry.Registry.load_file` of :data:`EFFECTS` (returns, raises)."""
    return EFFECTS.load_file(path)
