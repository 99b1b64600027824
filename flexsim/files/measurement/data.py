"""Measurement data types (:class:`Channel`, :class:`Measurement`) and their validation against ``shared/formats/measurement.md``."""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

import numpy as np

from flexsim.errors import MeasurementFormatError, did_you_mean, located
from flexsim.model.arms import ARM_CHANNELS, ARM_PARAMETERS, INPUT_CHANNELS

#: Value of the ``format`` key.
FORMAT = "flexsim.measurement"
#: The one ``format_version`` this module reads and writes.
FORMAT_VERSION = 1
#: First 8 bytes of an HDF5 file (HDF5 File Format Specification, "Superblock").
HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"

ROLES = ("input", "output")
INITIAL_STATES = ("rest", "equilibrium")
INPUT_HOLDS = ("linear", "zero_order")
HDF5_EXTENSIONS = (".h5", ".hdf5")
CSV_EXTENSIONS = (".csv",)

_SPEC = "shared/formats/measurement.md"


# Keys of the HDF5 root attributes and of the CSV "# key = value" lines.
_ROOT_KEYS = ("format", "format_version", "arm", "description", "initial_state", "input_hold")
_CHANNEL_ATTRS = ("unit", "role", "noise_std")
_ROOT_MEMBERS = ("time", "channels", "parameters")
_CSV_PREFIXES = ("parameter.", "role.", "noise_std.")


# --------------------------------------------------------------------------- messages


def _fail(where: object, place: str | None, message: str) -> MeasurementFormatError:
    """Build the error ``"<where>: <place>: <message>"`` (one line)."""
    return MeasurementFormatError(located(where, place, message))


def _choices(names: Iterable[str]) -> str:
    return ", ".join(repr(n) for n in names)


def _did_you_mean(word: str, names: Iterable[str]) -> str:
    """``"; did you mean 'x'?"`` after a list of the known names (difflib's default cutoff)."""
    return did_you_mean(word, names, "; did you mean {!r}?", cutoff=0.6)


def _unknown(kind: str, word: str, names: Iterable[str]) -> str:
    names = list(names)
    return f"unknown {kind} {word!r}; known: {_choices(names)}{_did_you_mean(word, names)}"


# --------------------------------------------------------------------------- data classes


def default_role(name: str) -> str:
    """Role of channel `name` when a file does not give one: "input" for torques, else "output"."""
    return "input" if name in INPUT_CHANNELS else "output"


def _readonly(values: object) -> np.ndarray:
    """Copy `values` into a read-only float64 array (so frozen objects stay frozen)."""
    array = np.array(values, dtype=np.float64, copy=True)
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class Channel:
    """One recorded signal of a measurement.

    Parameters
    ----------
    name
        Channel name of the format document, e.g. ``"hub_angle"``.
    values
        Samples on the measurement's time base, shape (n,), in `unit`.
    unit
        Unit string exactly as in the format document (``"N m"``, ``"rad"``, ``"N"``, ``"m"``).
    role
        ``"input"`` (commanded signal) or ``"output"`` (sensor); None gives
        :func:`default_role` of `name`.
    noise_std
        Standard deviation of the sensor noise [`unit`], if known.
    """

    name: str
    values: np.ndarray
    unit: str
    role: str | None = None
    noise_std: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "values", _readonly(self.values))
        if self.role is None:
            object.__setattr__(self, "role", default_role(self.name))
        if self.noise_std is not None:
            object.__setattr__(self, "noise_std", float(self.noise_std))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Channel):
            return NotImplemented
        return (
            (self.name, self.unit, self.role, self.noise_std)
            == (other.name, other.unit, other.role, other.noise_std)
            and np.array_equal(self.values, other.values)
        )


@dataclass(frozen=True, eq=False)
class Measurement:
    """Content of a measurement file, validated on construction.

    Parameters
    ----------
    time
        Sample times [s], shape (n,), n >= 2, finite and strictly increasing.
    channels
        Channels by name (a mapping, or an iterable of :class:`Channel`); stored in
        the order of the format document's channel table.
    arm
        ``"constrained_single_link"`` or ``"two_link"``.
    description
        Free text, one line in CSV files.
    initial_state
        ``"rest"`` (undeformed, at rest) or ``"equilibrium"`` (static equilibrium
        under the initial inputs).
    input_hold
        How inputs continue between samples: ``"linear"`` (first-order hold) or
        ``"zero_order"`` (held at the earlier sample).
    parameters
        Nominal physical parameters by dotted name (``"link.EI"`` [N m²], ...),
        in the units of :data:`ARM_PARAMETERS`.
    source
        File the measurement was read from; used to locate error messages and
        ignored by ``==``.

    Raises
    ------
    MeasurementFormatError
        If any field breaks the format document (message names `source` and the field).
    """

    time: np.ndarray
    channels: dict[str, Channel]
    arm: str
    description: str = ""
    initial_state: str = "rest"
    input_hold: str = "linear"
    parameters: dict[str, float] = field(default_factory=dict)
    source: str | None = None

    def __post_init__(self) -> None:
        where = self.source or "measurement"
        channels = self.channels
        if not isinstance(channels, Mapping):
            channels = {channel.name: channel for channel in channels}
        _check_arm(where, self.arm)
        _check_choice(where, "initial_state", self.initial_state, INITIAL_STATES)
        _check_choice(where, "input_hold", self.input_hold, INPUT_HOLDS)
        if not isinstance(self.description, str):
            raise _fail(where, "description", f"must be text, got {type(self.description).__name__}")
        time = _checked_time(where, self.time)
        object.__setattr__(self, "time", time)
        object.__setattr__(self, "channels", _checked_channels(where, self.arm, channels, time.size))
        object.__setattr__(self, "parameters", _checked_parameters(where, self.arm, self.parameters))

    @property
    def inputs(self) -> list[str]:
        """Names of the input channels, in channel order."""
        return [name for name, channel in self.channels.items() if channel.role == "input"]

    @property
    def outputs(self) -> list[str]:
        """Names of the output channels, in channel order."""
        return [name for name, channel in self.channels.items() if channel.role == "output"]

    def values(self, name: str) -> np.ndarray:
        """Samples of channel `name`, shape (n,), read-only.

        Raises
        ------
        KeyError
            If the measurement has no channel `name` (the message lists those it has).
        """
        try:
            return self.channels[name].values
        except KeyError:
            raise KeyError(
                f"{self.source or 'measurement'}: no channel {name!r}; it has {_choices(self.channels)}"
            ) from None

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Measurement):
            return NotImplemented
        return (
            (self.arm, self.description, self.initial_state, self.input_hold, self.parameters, self.channels)
            == (other.arm, other.description, other.initial_state, other.input_hold, other.parameters,
                other.channels)
            and np.array_equal(self.time, other.time)
        )


# --------------------------------------------------------------------------- validation


def _check_arm(where: str, arm: object) -> None:
    if arm is None or arm == "":
        raise _fail(where, "arm", f"missing; give arm = one of {_choices(ARM_CHANNELS)}")
    if arm not in ARM_CHANNELS:
        raise _fail(where, "arm", _unknown("arm", str(arm), ARM_CHANNELS))


def _check_choice(where: str, key: str, value: object, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise _fail(where, key, f"{value!r} is not allowed; expected one of {_choices(allowed)}")


def _first_bad(values: np.ndarray) -> str | None:
    """Describe the first NaN or infinite value of `values`, or None if all are finite."""
    bad = np.flatnonzero(~np.isfinite(values))
    if bad.size == 0:
        return None
    return f"{float(values[bad[0]])!r} at index {bad[0]} (first non-finite value); all values must be finite"


def _checked_time(where: str, time: object) -> np.ndarray:
    try:
        time = _readonly(time)
    except (TypeError, ValueError) as exc:
        raise _fail(where, "time", f"is not numeric ({exc}); expected float64 seconds") from None
    if time.ndim != 1:
        raise _fail(where, "time", f"has shape {time.shape}; expected 1-D, shape (n,)")
    if time.size < 2:
        raise _fail(where, "time", f"has {time.size} sample(s); a measurement needs at least 2")
    bad = _first_bad(time)
    if bad:
        raise _fail(where, "time", bad)
    steps = np.flatnonzero(np.diff(time) <= 0.0)
    if steps.size:
        i = steps[0] + 1
        raise _fail(
            where, "time",
            f"not strictly increasing at index {i} (t[{i}] = {float(time[i])!r} s after t[{i - 1}] = "
            f"{float(time[i - 1])!r} s); each sample time must exceed the one before",
        )
    return time


def _checked_channels(where: str, arm: str, channels: Mapping, n: int) -> dict[str, Channel]:
    if not channels:
        raise _fail(where, "channels", f"none; a measurement needs at least one of {_choices(ARM_CHANNELS[arm])}")
    for key, channel in channels.items():
        if not isinstance(channel, Channel):
            raise _fail(where, f"channel {key}", f"is a {type(channel).__name__}; expected a Channel")
        if key != channel.name:
            raise _fail(where, f"channel {key}", f"is stored under another name than its own ({channel.name!r})")
        _check_channel(where, arm, channel, n)
    # Canonical order (the format document's table), so both encodings give equal objects.
    return {name: channels[name] for name in ARM_CHANNELS[arm] if name in channels}


#: largest magnitude of a measured value that can be compared with a model [SI unit of its channel]:
#: angles, rates, forces and torques of robot arms stay many decades below it, and its square (1e24)
#: keeps every residual statistic finite
MAX_MAGNITUDE = 1e12
#: fewest samples a measurement needs to be compared: 8 windows of 4 (judge.residuals)
MIN_SAMPLES = 32


def check_comparable(m: "Measurement", where: str) -> None:
    """Refuse a valid measurement that cannot be judged: too few samples, or values no arm produces.

    The format allows any finite value and 2 samples; comparing needs :data:`MIN_SAMPLES` samples (time
    windows, a spectrum and a whiteness test of the residual) and values within :data:`MAX_MAGNITUDE`
    (their squares must stay finite).

    Raises
    ------
    MeasurementFormatError
        Naming the file, the field and the limit.
    """
    if m.time.size < MIN_SAMPLES:
        raise _fail(where, "time", f"has {m.time.size} samples; comparing needs at least {MIN_SAMPLES} (time "
                    "windows, a spectrum and a whiteness test of the residual)")
    for name, channel in m.channels.items():
        big = np.flatnonzero(np.abs(channel.values) > MAX_MAGNITUDE)
        if big.size:
            raise _fail(where, f"channel {name}", f"{float(channel.values[big[0]])!r} at index {big[0]} exceeds "
                        f"{MAX_MAGNITUDE:g} [{channel.unit}], beyond any arm flexsim models (its squares would "
                        "overflow the residual statistics); check the unit and scale")


def _check_channel(where: str, arm: str, channel: Channel, n: int) -> None:
    known = ARM_CHANNELS[arm]
    place = f"channel {channel.name}"
    if channel.name not in known:
        raise _fail(where, place, _unknown(f"channel name for arm {arm!r}:", channel.name, known))
    expected = known[channel.name]
    if not channel.unit:
        raise _fail(where, place, f"has no unit; give unit {expected!r} (units are never guessed)")
    if channel.unit != expected:
        raise _fail(
            where, place,
            f"unit {channel.unit!r} does not match {expected!r}; convert the values to {expected!r} and give that unit",
        )
    _check_choice(where, f"{place}: role", channel.role, ROLES)
    if channel.values.ndim != 1:
        raise _fail(where, place, f"has shape {channel.values.shape}; expected 1-D, shape ({n},) like time")
    if channel.values.size != n:
        raise _fail(where, place, f"has {channel.values.size} samples; expected {n} like time")
    bad = _first_bad(channel.values)
    if bad:
        raise _fail(where, place, bad)
    if channel.noise_std is not None and not (math.isfinite(channel.noise_std) and channel.noise_std >= 0.0):
        raise _fail(
            where, f"{place}: noise_std", f"is {channel.noise_std!r}; expected a finite value >= 0 [{expected}]"
        )


def _checked_parameters(where: str, arm: str, parameters: Mapping) -> dict[str, float]:
    known = ARM_PARAMETERS[arm]
    checked: dict[str, float] = {}
    for name, value in parameters.items():
        place = f"parameter {name}"
        if name not in known:
            raise _fail(where, place, _unknown(f"parameter name for arm {arm!r}:", name, known))
        checked[name] = _as_float(where, place, value)
    return {name: checked[name] for name in known if name in checked}  # canonical order, as channels


def _as_float(where: str, place: str, value: object) -> float:
    """Convert a scalar attribute or CSV value to a finite float, or raise."""
    if isinstance(value, np.ndarray) and value.size == 1:
        value = value.reshape(()).item()
    if isinstance(value, (bytes, np.bytes_)):
        value = value.decode("utf-8", "replace")
    if isinstance(value, bool) or isinstance(value, np.bool_):
        raise _fail(where, place, f"is a boolean ({value!r}); expected a number")
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise _fail(where, place, f"{value!r} is not a number; expected a finite decimal number") from None
    if not math.isfinite(number):
        raise _fail(where, place, f"is {number!r}; expected a finite number")
    return number


def _as_text(where: str, place: str, value: object) -> str:
    """Convert a string attribute (str, bytes or a 1-element array of them) to str."""
    if isinstance(value, np.ndarray) and value.size == 1:
        value = value.reshape(()).item()
    if isinstance(value, (bytes, np.bytes_)):
        value = value.decode("utf-8", "replace")
    if not isinstance(value, str):
        raise _fail(where, place, f"is {value!r}; expected text")
    return str(value)


def _check_header(where: str, fmt: object, version: object) -> None:
    """Check the ``format`` and ``format_version`` keys (given as read, None if absent)."""
    if fmt is None:
        raise _fail(where, "format", f"missing; a measurement file says format = {FORMAT!r} ({_SPEC})")
    fmt = _as_text(where, "format", fmt)
    if fmt != FORMAT:
        hint = "; it is a result archive, read it with flexsim.files.archive.load" if fmt == "flexsim.archive" else ""
        raise _fail(where, "format", f"{fmt!r} is not known; expected {FORMAT!r} ({_SPEC}){hint}")
    if version is None:
        raise _fail(where, "format_version", f"missing; expected format_version = {FORMAT_VERSION}")
    number = _as_float(where, "format_version", version)
    if number != FORMAT_VERSION:
        raise _fail(
            where, "format_version",
            f"{number:g} is not known; this reader knows version {FORMAT_VERSION} only ({_SPEC})",
        )


class MeasurementWarning(UserWarning):
    """A measurement file holds something the format does not define; it is ignored."""


def _check_known(where: str, place: str, kind: str, names: Iterable[str], known: tuple[str, ...]) -> None:
    """Warn about (and ignore) attributes and members that the format does not define.

    The format prescribes which faults are errors (unknown format or version,
    bad time, lengths, non-finite values, unknown channels, missing units);
    an extra attribute is none of them, so it is reported, not rejected.
    """
    for name in names:
        if name not in known:
            warnings.warn(f"{where}: {place}: {_unknown(kind, name, known)}; ignored", MeasurementWarning, stacklevel=4)
