"""The signal contract: the :class:`Signal` base, its spec values, the :data:`SIGNALS` registry and :func:`signal_from_spec`."""

from __future__ import annotations

import inspect
import math
import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from flexsim.errors import ScenarioError, did_you_mean
from flexsim.registry import REQUIRED, Parameter, Registry

#: Converts a spec value at ``place`` (``"<where>: <key>"``) to the field's value;
#: the third argument is the directory relative file names are taken from.
Converter = Callable[[Any, str, "Path | None"], Any]


# --------------------------------------------------------------------------- spec values


def _did_you_mean(word: str, names: Sequence[str]) -> str:
    """``"; did you mean 'x'?"`` after a list of the known names (difflib's default cutoff)."""
    return did_you_mean(word, names, "; did you mean {!r}?", cutoff=0.6)


def _choices(names: Sequence[str]) -> str:
    return ", ".join(repr(n) for n in names)


def number(value: Any, place: str, directory: Path | None = None) -> float:
    """Spec value -> float; NaN and booleans rejected, ``inf`` kept (TOML has it)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ScenarioError(f"{place}: must be a number, got {value!r}")
    if math.isnan(value):
        raise ScenarioError(f"{place}: must be a number, got nan")
    return float(value)


def numbers(value: Any, place: str, directory: Path | None = None) -> tuple[float, ...]:
    """Spec value -> tuple of floats (a TOML array of numbers)."""
    if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, (Sequence, np.ndarray)):
        raise ScenarioError(f"{place}: must be an array of numbers, got {value!r}")
    return tuple(number(v, f"{place}[{i}]") for i, v in enumerate(value))


def pairs(value: Any, place: str, directory: Path | None = None) -> tuple[tuple[float, float], ...]:
    """Spec value -> tuple of (a, b) float pairs (a TOML array of 2-element arrays)."""
    if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, Sequence):
        raise ScenarioError(f"{place}: must be an array of [amplitude, rate] pairs, got {value!r}")
    result = []
    for i, pair in enumerate(value):
        items = numbers(pair, f"{place}[{i}]")
        if len(items) != 2:
            raise ScenarioError(f"{place}[{i}]: must be a pair [amplitude, rate], got {len(items)} numbers")
        result.append(items)
    return tuple(result)


def text(value: Any, place: str, directory: Path | None = None) -> str:
    """Spec value -> str."""
    if not isinstance(value, str):
        raise ScenarioError(f"{place}: must be a string, got {value!r}")
    return value


def signal_list(value: Any, place: str, directory: Path | None = None) -> tuple[Signal, ...]:
    """Spec value -> tuple of signals (a TOML array of signal tables)."""
    if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, Sequence):
        raise ScenarioError(f"{place}: must be an array of signal tables, got {value!r}")
    return tuple(signal_from_spec(item, f"{place}[{i}]", directory) for i, item in enumerate(value))


#: kind of a parameter -> its converter and its type in the generated docs
_CONVERTERS: dict[str, tuple[Converter, str]] = {
    "number": (number, "float"),
    "numbers": (numbers, "array of float"),
    "pairs": (pairs, "array of [float, float]"),
    "text": (text, "str"),
    "signals": (signal_list, "array of signal tables"),
}


def _check(condition: bool, key: str, message: str) -> None:
    """Raise ``ScenarioError("<key>: <message>")`` unless `condition` holds."""
    if not condition:
        raise ScenarioError(f"{key}: {message}")


def _positive(key: str, value: float, unit: str) -> None:
    _check(math.isfinite(value) and value > 0.0, key, f"must be finite and > 0 [{unit}], got {value!r}")


def _nonnegative(key: str, value: float, unit: str) -> None:
    _check(math.isfinite(value) and value >= 0.0, key, f"must be finite and >= 0 [{unit}], got {value!r}")


def _finite(key: str, value: float, unit: str) -> None:
    _check(math.isfinite(value), key, f"must be finite [{unit}], got {value!r}")


# --------------------------------------------------------------------------- base class and registry


def _param(name: str, unit: str, default: Any, doc: str, kind: str = "number") -> Parameter:
    """One row of a signal's ``parameters`` table: any sign, ``inf`` allowed (the signal checks its ranges)."""
    return Parameter(name, unit, doc, default, positive=None, finite=False, kind=kind)


class Signal:
    """Base of the input signals: a function of time with an optional analytic derivative."""

    #: Registry key, the ``type`` of a spec.
    name: ClassVar[str]
    #: Spec keys (:class:`flexsim.registry.Parameter`); default ``REQUIRED`` if a spec must give it.
    parameters: ClassVar[tuple[Parameter, ...]]

    def __call__(self, t: float | np.ndarray) -> float | np.ndarray:
        """Value at time(s) `t` [s], in [u]; a float for scalar `t`, else an array of its shape."""
        return _scalar_or_array(self._value, t)

    def derivative(self, t: float | np.ndarray) -> float | np.ndarray:
        """Time derivative at `t` [s], in [u/s]; one-sided (right) at kinks."""
        return _scalar_or_array(self._derivative, t)

    def _value(self, t: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def _derivative(self, t: np.ndarray) -> np.ndarray:
        raise NotImplementedError(f"signal {self.name!r} has no analytic derivative")

    @classmethod
    def from_spec(cls, spec: Mapping[str, Any], where: str, directory: Path | None = None) -> Signal:
        """Build the signal from a spec table (``type`` already checked), see :func:`signal_from_spec`."""
        values = _spec_values(cls, spec, where, directory)
        try:
            return cls._build(values, directory)
        except ScenarioError as exc:
            raise ScenarioError(f"{where}: {exc}") from None

    @classmethod
    def _build(cls, values: dict[str, Any], directory: Path | None) -> Signal:
        return cls(**values)


def _scalar_or_array(function: Callable[[np.ndarray], np.ndarray], t: float | np.ndarray) -> float | np.ndarray:
    t = np.asarray(t, dtype=float)
    y = np.asarray(function(t), dtype=float)
    if y.shape != t.shape:  # constants evaluate to a scalar
        y = np.broadcast_to(y, t.shape).copy()
    return float(y) if t.ndim == 0 else y


def _spec_values(cls: type[Signal], spec: Mapping[str, Any], where: str, directory: Path | None) -> dict[str, Any]:
    """Check the keys of `spec` against ``cls.parameters`` and convert the values."""
    table = {p.name: p for p in cls.parameters}
    allowed = ["type", *table]
    for key in spec:
        if key not in table and key != "type":
            raise ScenarioError(
                f"{where}: {key}: unknown key for type {cls.name!r}; allowed keys: {_choices(allowed)}"
                f"{_did_you_mean(str(key), allowed)}"
            )
    missing = [p.name for p in cls.parameters if p.required and p.name not in spec]
    if missing:
        raise ScenarioError(f"{where}: type {cls.name!r}: missing required key(s) {_choices(missing)}")
    return {
        key: _CONVERTERS[p.kind][0](spec[key], f"{where}: {key}", directory) if key in spec else p.default
        for key, p in table.items()
    }


#: Signal classes by registry key.
SIGNALS = Registry("signal", base=Signal)


def register(cls: type[Signal]) -> type[Signal]:
    """Class decorator: store `cls` in :data:`SIGNALS` under ``cls.name`` and document its parameters.

    Raises
    ------
    PluginError
        If another signal already has the name (a ``ValueError``).
    """
    SIGNALS.register(cls)
    cls.__doc__ = _with_parameter_docs(inspect.cleandoc(cls.__doc__ or cls.__name__), cls.parameters)
    return cls


def _with_parameter_docs(doc: str, parameters: tuple[Parameter, ...]) -> str:
    """Insert a numpydoc Parameters section made from `parameters` before Notes (or at the end)."""
    rows = ["Parameters", "----------"]
    for p in parameters:
        default = {id(REQUIRED): "required", id(None): "optional"}.get(id(p.default), f"default {p.default!r}")
        unit = f" [{p.unit}]" if p.unit else ""
        rows += [f"{p.name} : {_CONVERTERS[p.kind][1]}{unit}, {default}", f"    {p.doc}"]
    section = "\n".join(rows)
    head, sep, notes = doc.partition("\nNotes\n-----")
    return f"{head.rstrip()}\n\n{section}\n" + (f"\nNotes\n-----{notes}" if sep else "")


def signal_from_spec(spec: Mapping[str, Any], where: str, directory: str | os.PathLike | None = None) -> Signal:
    """Build a signal from its scenario-file table.

    Parameters
    ----------
    spec
        Table with ``type`` (a key of :data:`SIGNALS`) and that type's keys,
        e.g. ``{"type": "raised_cosine_step", "amplitude": 0.9, "duration": 0.5}``.
    where
        Location for messages, e.g. ``"scenarios/x.toml: inputs.hub_torque"``.
    directory
        Directory that a relative ``file`` of a ``table`` spec is taken from
        (None: the current directory).

    Returns
    -------
    Signal

    Raises
    ------
    ScenarioError
        If the type or a key is unknown (the message lists the allowed ones and
        the nearest), a required key is missing, or a value is invalid.
    """
    if not isinstance(spec, Mapping):
        raise ScenarioError(f"{where}: must be a table with a 'type' key, got {spec!r}")
    if "type" not in spec:
        raise ScenarioError(f"{where}: type: missing; give type = one of {_choices(list(SIGNALS))}")
    kind = spec["type"]
    if kind not in SIGNALS:
        raise ScenarioError(
            f"{where}: type: unknown signal type {kind!r}; known: {_choices(list(SIGNALS))}"
            f"{_did_you_mean(str(kind), list(SIGNALS))}"
        )
    return SIGNALS[kind].from_spec(spec, where, None if directory is None else Path(directory))
