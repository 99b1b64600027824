"""Registries of plugin classes (integrators, controllers, effects), after SfePy's ``register_solver``."""

from __future__ import annotations

import difflib

from flexsim.errors import PluginError


class Registry(dict):
    """Registry key (the class attribute ``name``) -> plugin class.

    ``register`` is a class decorator that rejects a missing name and a second
    class under a taken name; ``lookup`` takes a key or the class itself, as
    ``solve_ivp`` takes a method name or an ``OdeSolver`` class.
    """

    def __init__(self, kind: str) -> None:
        super().__init__()
        self.kind = kind

    def register(self, cls: type) -> type:
        """Store ``cls`` under ``cls.name``; duplicates are rejected."""
        name = getattr(cls, "name", "")
        if not name or not isinstance(name, str):
            raise PluginError(f"{self.kind} class {cls.__name__} has no 'name' (its registry key)")
        if name in self and self[name] is not cls:
            raise PluginError(f"{self.kind} name {name!r} is registered twice ({self[name].__name__}, {cls.__name__})")
        self[name] = cls
        return cls

    def lookup(self, key) -> type:
        """The class registered under ``key``, or ``key`` itself when it is a class."""
        if isinstance(key, type):
            return key
        try:
            return self[key]
        except (KeyError, TypeError):
            match = difflib.get_close_matches(str(key), list(self), n=1, cutoff=0.5)
            hint = f" (did you mean {match[0]!r}?)" if match else ""
            raise PluginError(f"{self.kind} must be one of {sorted(self)}; got {key!r}{hint}") from None
