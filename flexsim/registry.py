"""One ``Registry`` and one ``Parameter`` declaration for every plugin kind, after SfePy's ``register_solver``.

Integrators, controllers, effects, signals and arms declare what they take
as a ``parameters`` table of :class:`Parameter` (dotted name, unit, default
or required, bounds, kind, doc), checked here by :meth:`Parameter.check`
and nowhere else. Plugin classes carry a registry key ``name`` and are
stored by :meth:`Registry.register` (a class decorator that rejects
duplicates); a user's plugins live in a Python file of their own, imported
by :meth:`Registry.load_file`.
"""

from __future__ import annotations

import hashlib
import importlib.util
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from flexsim.errors import PluginError, did_you_mean


#: (kind, resolved path, names added) of every user plugin file imported in this process (its code ran);
#: the command line prints them
LOADED_FILES: list[tuple[str, str, list[str]]] = []


class _Required:
    """Type of :data:`REQUIRED`."""

    def __repr__(self) -> str:
        return "REQUIRED"


#: Default of a parameter that must be given.
REQUIRED: Any = _Required()

#: kinds of value a parameter takes
KINDS = ("number", "text", "numbers", "pairs", "signals")


@dataclass(frozen=True)
class Parameter:
    """One declared parameter of a plugin or an arm, after the ``_parameters`` tables of SfePy's solvers.

    Attributes
    ----------
    name
        Dotted name as in shared/formats/measurement.md (``link.EI``), or the plugin's key (``kp``, ``c``).
    unit
        SI unit string (``"N m^2"``); ``""`` for text.
    doc
        What it is, with its symbol and source.
    default
        Value when not given; :data:`REQUIRED`: must be given; None: optional (or, for an
        effect, computed from the model by ``Effect.defaults``).
    positive
        Sign of a number: True > 0, False >= 0, None any sign.
    finite
        A number must be finite (signals accept ``inf`` as TOML has it).
    bounds
        (lo, hi), 0 < lo < hi: the closed range a number must lie in, which a fit
        stays inside (effects); None: no range.
    kind
        ``"number"``, ``"text"``, ``"numbers"`` (array), ``"pairs"`` (array of
        [a, b]) or ``"signals"`` (array of signal tables).
    choices
        Allowed values of a text parameter (empty: any text).
    aliases
        Other accepted keys.
    fit_bounds
        (lo, hi) of a setting that diagnose may refine (a nuisance setting); None: never fitted.
    """

    name: str
    unit: str
    doc: str
    default: Any = REQUIRED
    positive: bool | None = True
    finite: bool = True
    bounds: tuple[float, float] | None = None
    kind: str = "number"
    choices: tuple[str, ...] = ()
    aliases: tuple[str, ...] = ()
    fit_bounds: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise PluginError(f"parameter {self.name!r}: kind must be one of {list(KINDS)}; got {self.kind!r}")

    @property
    def required(self) -> bool:
        """True when the value must be given."""
        return self.default is REQUIRED

    def check(self, value: object, bounds: tuple[float, float] | None = None) -> str | None:
        """A one-line fault of ``value``, or None when it is allowed.

        ``bounds`` replaces :attr:`bounds` when the range depends on the model
        (the nominal value of a recalibrated parameter). Arrays (``numbers``,
        ``pairs``, ``signals``) are converted and checked by their owner, the signal.
        """
        if self.kind == "text":
            if not isinstance(value, str):
                return f"must be text; got {value!r}"
            if self.choices and value not in self.choices:
                return f"must be one of {list(self.choices)}; got {value!r}{did_you_mean(value, self.choices)}"
            return None
        if self.kind != "number":
            return None
        bounds = bounds or self.bounds
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return f"must be {'a finite' if bounds else 'a'} number [{self.unit}]; got {value!r}"
        value = float(value)
        if math.isnan(value) or (self.finite and math.isinf(value)):
            return f"must be finite [{self.unit}]; got {value!r}"
        if self.positive and value <= 0:
            return f"must be > 0 [{self.unit}]; got {value!r}"
        if self.positive is False and value < 0:
            return f"must be >= 0 [{self.unit}]; got {value!r}"
        lo, hi = bounds or (None, None)
        if lo is not None and not lo * (1 - 1e-12) <= value <= hi * (1 + 1e-12):
            return f"must lie in [{lo:g}, {hi:g}] {self.unit}; got {value:g}"
        return None


class Registry(dict):
    """Registry key (the class attribute ``name``) -> plugin class.

    ``register`` is a class decorator that rejects a missing name and a second
    class under a taken name; ``lookup`` takes a key or the class itself, as
    ``solve_ivp`` takes a method name or an ``OdeSolver`` class; ``load_file``
    imports a user's file of plugins.
    """

    def __init__(self, kind: str, base: type | None = None) -> None:
        super().__init__()
        self.kind = kind
        #: class every plugin of the kind derives from (None: any)
        self.base = base
        self._files: dict[str, list[str]] = {}

    def register(self, cls: type) -> type:
        """Store ``cls`` under ``cls.name``; duplicates are rejected."""
        if self.base is not None and not (isinstance(cls, type) and issubclass(cls, self.base)):
            raise PluginError(f"{self.kind} {cls!r} must be a subclass of {self.base.__module__}.{self.base.__name__}")
        name = getattr(cls, "name", "")
        if not name or not isinstance(name, str):
            raise PluginError(f"{self.kind} class {cls.__name__} has no 'name' (its registry key)")
        if name in self and self[name] is not cls:
            old = self[name]
            raise PluginError(f"{self.kind} name {name!r} is registered twice ({old.__module__}.{old.__name__}, "
                              f"{cls.__module__}.{cls.__name__}): {self.kind} name {name!r} already registered by "
                              f"{old.__name__}; choose another name")
        for p in getattr(cls, "parameters", ()):
            if not isinstance(p, Parameter):
                raise PluginError(f"{self.kind} {name!r}: parameters must be flexsim.registry.Parameter; got {p!r}")
        self[name] = cls
        return cls

    def lookup(self, key) -> type:
        """The class registered under ``key``, or ``key`` itself when it is a class."""
        if isinstance(key, type) and (self.base is None or issubclass(key, self.base)):
            return key
        try:
            return self[key]
        except (KeyError, TypeError):
            hint = did_you_mean(key, self)
            raise PluginError(f"{self.kind} must be one of {sorted(self)}; got {key!r}{hint}") from None

    def load_file(self, path: str | Path) -> list[str]:
        """Import a user's Python file (anywhere) that registers plugins of this kind.

        The file is imported once per resolved path (a second call returns the
        same names without importing again).

        Returns
        -------
        list[str]
            Registry keys the file added.

        Raises
        ------
        PluginError
            The file is missing, or importing it failed (the message gives the exception on one line).
        """
        path = Path(path).expanduser()
        if not path.is_file():
            raise PluginError(f"{path}: {self.kind} file not found")
        resolved = str(path.resolve())
        if resolved in self._files:
            return list(self._files[resolved])
        before = set(self)
        tag = hashlib.sha1(resolved.encode()).hexdigest()[:12]
        spec = importlib.util.spec_from_file_location(f"flexsim_user_{self.kind}_{tag}", path)
        if spec is None or spec.loader is None:
            raise PluginError(f"{path}: not a Python file that can be imported")
        module = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = module
        try:
            spec.loader.exec_module(module)
        except PluginError as exc:
            sys.modules.pop(spec.name, None)
            raise PluginError(f"{path}: {exc}") from None
        except SystemExit as exc:  # a user's file must not end the command silently
            sys.modules.pop(spec.name, None)
            raise PluginError(f"{path}: importing the {self.kind} file called SystemExit({exc.code!r}); "
                              "a plugin file must define and register classes, not exit") from None
        except Exception as exc:  # a user's file: report it on one line
            sys.modules.pop(spec.name, None)
            raise PluginError(f"{path}: importing the {self.kind} file failed: {type(exc).__name__}: {exc}") from None
        added = sorted(set(self) - before)
        self._files[resolved] = added
        LOADED_FILES.append((self.kind, resolved, added))
        return added
