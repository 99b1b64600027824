"""Read and write measurement files (``shared/formats/measurement.md``, format version 1).

A measurement is what a lab records on an arm: input and output channels on
one time base, with the nominal parameters the experimenter believes. Two
encodings carry the same content, HDF5 (``.h5``, ``.hdf5``) and CSV
(``.csv``); :func:`read` tells them apart by content, :func:`write` by the
file extension.

Every fault of a file is a :class:`~flexsim.errors.MeasurementFormatError`
with a one-line message ``"<path>: <field or place>: <fault>; <fix>"``.
Units are checked, never guessed: a channel without a unit is rejected.

Examples
--------
>>> m = read("shared/data/example_damped.h5")            # doctest: +SKIP
>>> m.inputs, m.outputs                                   # doctest: +SKIP
(['hub_torque'], ['hub_angle', 'contact_force', 'root_moment'])
>>> write(m, "copy.csv")                                  # doctest: +SKIP
"""

from __future__ import annotations

import difflib
import math
import os
import re
import secrets
import warnings
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

from flexsim.errors import MeasurementFormatError, located
from flexsim.result import CHANNEL_UNITS, Result

__all__ = [
    "ARM_CHANNELS",
    "ARM_PARAMETERS",
    "FORMAT",
    "FORMAT_VERSION",
    "Channel",
    "Measurement",
    "default_role",
    "from_result",
    "read",
    "to_measurement_file",
    "write",
]

#: Value of the ``format`` key.
FORMAT = "flexsim.measurement"
#: The one ``format_version`` this module reads and writes.
FORMAT_VERSION = 1
#: First 8 bytes of an HDF5 file (HDF5 File Format Specification, "Superblock").
HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"

ROLES = ("input", "output")
INITIAL_STATES = ("rest", "equilibrium")
INPUT_HOLDS = ("linear", "zero_order")
#: Channels whose role is "input" when a file does not say (measurement.md roles).
INPUT_CHANNELS = ("hub_torque", "joint_torque_1", "joint_torque_2")

HDF5_EXTENSIONS = (".h5", ".hdf5")
CSV_EXTENSIONS = (".csv",)

_SPEC = "shared/formats/measurement.md"


def _units(*names: str) -> dict[str, str]:
    return {name: CHANNEL_UNITS[name] for name in names}


#: Channel names and units of each arm, in the order of the format document's tables.
ARM_CHANNELS: dict[str, dict[str, str]] = {
    "constrained_single_link": _units(
        "hub_torque", "hub_angle", "contact_force", "root_moment", "contact_force_reference"
    ),
    "two_link": _units(
        "joint_torque_1", "joint_torque_2", "joint_angle_1", "joint_angle_2",
        "tip_x", "tip_y", "root_moment_1", "root_moment_2",
    ),
}


def _two_link_parameters() -> dict[str, str]:
    names: dict[str, str] = {}
    for n in (1, 2):
        names.update({
            f"link{n}.length": "m", f"link{n}.mass": "kg", f"link{n}.EI": "N m²",
            f"tip{n}.mass": "kg", f"tip{n}.inertia": "kg m²",
            f"rotor{n}.mass": "kg", f"rotor{n}.inertia": "kg m²",
        })
    return names


#: Parameter names and units of each arm (Liu 2016; Damaren 1998), as in the format document.
ARM_PARAMETERS: dict[str, dict[str, str]] = {
    "constrained_single_link": {
        "link.length": "m", "link.mass_per_length": "kg/m", "link.EI": "N m²", "hub.inertia": "kg m²",
    },
    "two_link": _two_link_parameters(),
}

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
    """Return ``"; did you mean 'x'?"`` for the nearest name (difflib), or ``""``."""
    near = difflib.get_close_matches(word, list(names), n=1)
    return f"; did you mean {near[0]!r}?" if near else ""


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


# --------------------------------------------------------------------------- reading


def read(path: str | os.PathLike) -> Measurement:
    """Read a measurement file, HDF5 or CSV, recognized by its content.

    Parameters
    ----------
    path
        File to read. An HDF5 file is recognized by its signature; a text file
        starting with ``#`` or with the header ``time [s],...`` is read as CSV.
        A file named ``.h5``/``.hdf5`` must be HDF5.

    Returns
    -------
    Measurement
        The validated content, with ``source`` set to `path`.

    Raises
    ------
    MeasurementFormatError
        If the file is missing, empty, damaged, of another format or version,
        or breaks any rule of ``shared/formats/measurement.md``.
    """
    where = str(path)
    path = Path(path)
    if _sniff(path, where) == "hdf5":
        return _read_hdf5(path, where)
    return _read_csv(path, where)


def _sniff(path: Path, where: str) -> str:
    """Return "hdf5" or "csv" (the latter only tried) from the content of `path`, or raise."""
    if not path.is_file():
        raise _fail(where, "file", "not found (or not a regular file); check the path")
    if path.stat().st_size == 0:
        raise _fail(where, "file", "is empty (0 bytes); expected an HDF5 or CSV measurement file")
    with path.open("rb") as fh:
        head = fh.read(8)
    if head == HDF5_SIGNATURE or h5py.is_hdf5(path):  # is_hdf5 also finds a signature after a user block
        return "hdf5"
    if path.suffix.lower() in HDF5_EXTENSIONS:
        raise _fail(
            where, "file",
            f"is not HDF5 (no HDF5 signature; starts with {head!r}); write it with an HDF5 library, "
            "or name it .csv if it is a CSV measurement",
        )
    return "csv"


def _read_hdf5(path: Path, where: str) -> Measurement:
    try:
        with h5py.File(path, "r") as f:
            return _from_hdf5(f, where)
    except (OSError, RuntimeError) as exc:  # h5py reports damaged and truncated files as OSError
        reason = " ".join(str(exc).split())
        raise _fail(
            where, "file", f"HDF5 file cannot be read ({reason}); it is damaged or incomplete, write it again"
        ) from None


class MeasurementWarning(UserWarning):
    """A measurement file holds something the format does not define; it is ignored."""


def _check_known(where: str, place: str, kind: str, names: Iterable[str], known: tuple[str, ...]) -> None:
    """Warn about (and ignore) attributes and members that the format does not define.

    The format prescribes which faults are errors (unknown format or version,
    bad time, lengths, non-finite values, unknown channels, missing units);
    an extra attribute is none of them, so it is reported, not rejected.
    """
    import warnings

    for name in names:
        if name not in known:
            warnings.warn(f"{where}: {place}: {_unknown(kind, name, known)}; ignored", MeasurementWarning, stacklevel=4)


def _from_hdf5(f: h5py.File, where: str) -> Measurement:
    attrs = f.attrs
    _check_header(where, attrs.get("format"), attrs.get("format_version"))
    _check_known(where, "/", "root attribute", attrs.keys(), _ROOT_KEYS)
    _check_known(where, "/", "member", f.keys(), _ROOT_MEMBERS)
    text = {key: _as_text(where, key, attrs[key]) for key in _ROOT_KEYS[2:] if key in attrs}
    _check_arm(where, text.get("arm"))
    return Measurement(
        time=_hdf5_time(f, where),
        channels=_hdf5_channels(f, where),
        arm=text["arm"],
        description=text.get("description", ""),
        initial_state=text.get("initial_state", "rest"),
        input_hold=text.get("input_hold", "linear"),
        parameters=_hdf5_parameters(f, where),
        source=where,
    )


def _hdf5_array(dataset: object, where: str, place: str) -> np.ndarray:
    if not isinstance(dataset, h5py.Dataset):
        raise _fail(where, place, f"is a {type(dataset).__name__}; expected a float64 dataset")
    if not (np.issubdtype(dataset.dtype, np.integer) or np.issubdtype(dataset.dtype, np.floating)):
        raise _fail(where, place, f"has dtype {dataset.dtype}; expected float64")
    return dataset[()]


def _hdf5_time(f: h5py.File, where: str) -> np.ndarray:
    if "time" not in f:
        raise _fail(where, "time", "missing; expected dataset /time, float64 [s], strictly increasing")
    dataset = f["time"]
    time = _hdf5_array(dataset, where, "time")
    _check_known(where, "time", "attribute", dataset.attrs.keys(), ("unit",))
    if "unit" in dataset.attrs and _as_text(where, "time: unit", dataset.attrs["unit"]) != "s":
        raise _fail(where, "time: unit", f"{dataset.attrs['unit']!r}; time is in seconds, unit 's'")
    return time


def _hdf5_channels(f: h5py.File, where: str) -> dict[str, Channel]:
    if "channels" not in f or not isinstance(f["channels"], h5py.Group):
        raise _fail(where, "channels", "missing; expected group /channels with one dataset per channel")
    channels: dict[str, Channel] = {}
    for name, dataset in f["channels"].items():
        place = f"channel {name}"
        values = _hdf5_array(dataset, where, place)
        attrs = dataset.attrs
        _check_known(where, place, "attribute", attrs.keys(), _CHANNEL_ATTRS)
        noise = attrs.get("noise_std")
        channels[name] = Channel(
            name=name,
            values=values,
            unit=_as_text(where, f"{place}: unit", attrs["unit"]) if "unit" in attrs else "",
            role=_as_text(where, f"{place}: role", attrs["role"]) if "role" in attrs else None,
            noise_std=None if noise is None else _as_float(where, f"{place}: noise_std", noise),
        )
    return channels


def _hdf5_parameters(f: h5py.File, where: str) -> dict[str, float]:
    if "parameters" not in f:
        return {}
    group = f["parameters"]
    if not isinstance(group, h5py.Group):
        raise _fail(where, "parameters", "is not a group; expected group /parameters with one attribute per parameter")
    return {name: _as_float(where, f"parameter {name}", value) for name, value in group.attrs.items()}


# CSV ------------------------------------------------------------------------


_HEADER_CELL = re.compile(r"^\s*([^\[\]]*?)\s*(?:\[([^\[\]]*)\])?\s*$")


def _read_csv(path: Path, where: str) -> Measurement:
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        raise _fail(
            where, "file",
            f"neither HDF5 nor UTF-8 text (byte {exc.start} undecodable); expected an HDF5 or CSV measurement file",
        ) from None
    lines = text.splitlines()
    first = next((line.strip() for line in lines if line.strip()), "")
    if not (first.startswith("#") or first.lower().startswith("time")):
        raise _fail(
            where, "file",
            f"neither HDF5 nor a CSV measurement (first line {first[:40]!r}); a CSV measurement starts "
            f"with '# format = {FORMAT}' ({_SPEC})",
        )
    meta, header_line = _csv_metadata(lines, where)
    _check_header(where, _meta_value(meta, "format"), _meta_value(meta, "format_version"))
    arm = _meta_value(meta, "arm")
    _check_arm(where, arm)
    if header_line is None:
        raise _fail(where, "header", "missing; after the '# key = value' lines comes 'time [s],<name> [<unit>],...'")
    columns = _csv_columns(lines[header_line - 1], header_line, where)
    data = _csv_rows(lines, header_line, columns, where)
    return Measurement(
        time=data[:, 0],
        channels=_csv_channels(meta, columns, data, where),
        arm=arm,
        description=_meta_value(meta, "description") or "",
        initial_state=_meta_value(meta, "initial_state") or "rest",
        input_hold=_meta_value(meta, "input_hold") or "linear",
        parameters={key[len("parameter."):]: _as_float(where, f"line {line}: {key}", value)
                    for key, (value, line) in meta.items() if key.startswith("parameter.")},
        source=where,
    )


def _meta_value(meta: dict[str, tuple[str, int]], key: str) -> str | None:
    return meta[key][0] if key in meta else None


def _csv_metadata(lines: list[str], where: str) -> tuple[dict[str, tuple[str, int]], int | None]:
    """Parse the ``# key = value`` lines; return {key: (value, line number)} and the header's line number."""
    meta: dict[str, tuple[str, int]] = {}
    for number, line in enumerate(lines, start=1):
        stripped = line.strip()
        if not stripped or stripped == "#":
            continue
        if not stripped.startswith("#"):
            return meta, number
        key, sep, value = stripped[1:].partition("=")
        key = key.strip()
        if not sep or not key:
            raise _fail(
                where, f"line {number}", f"{stripped[:40]!r} is not '# key = value'; metadata lines are '# key = value'"
            )
        _check_csv_key(where, number, key)
        if key in meta:
            raise _fail(
                where, f"line {number}", f"key {key!r} repeated (first on line {meta[key][1]}); give each key once"
            )
        meta[key] = (value.strip(), number)
    return meta, None


def _check_csv_key(where: str, number: int, key: str) -> None:
    if key in _ROOT_KEYS or (key.startswith(_CSV_PREFIXES) and key.partition(".")[2]):
        return
    import warnings

    allowed = list(_ROOT_KEYS) + [f"{prefix}<name>" for prefix in _CSV_PREFIXES]
    near = _did_you_mean(key, list(_ROOT_KEYS) + [p.rstrip(".") for p in _CSV_PREFIXES])
    warnings.warn(f"{where}: line {number}: unknown key {key!r}; known: {', '.join(allowed)}{near}; ignored",
                  MeasurementWarning, stacklevel=4)


def _csv_columns(header: str, number: int, where: str) -> list[tuple[str, str]]:
    """Parse the header row into (name, unit) pairs; unit "" when the cell has no ``[unit]``."""
    columns: list[tuple[str, str]] = []
    for j, cell in enumerate(header.split(","), start=1):
        match = _HEADER_CELL.match(cell)
        if not match or not match.group(1):
            raise _fail(where, f"line {number}, column {j}", f"header cell {cell!r} is not 'name [unit]'")
        name, unit = match.group(1), (match.group(2) or "").strip()
        if any(name == previous for previous, _ in columns):
            raise _fail(where, f"line {number}, column {j}", f"column {name!r} repeated; give each channel once")
        columns.append((name, unit))
    if columns[0] != ("time", "s"):
        first = header.split(",")[0]
        raise _fail(where, f"line {number}, column 1", f"header cell {first!r}; the first column must be 'time [s]'")
    if len(columns) < 2:
        raise _fail(where, "channels", "none; the header needs at least one channel column after 'time [s]'")
    return columns


def _csv_rows(lines: list[str], header_line: int, columns: list[tuple[str, str]], where: str) -> np.ndarray:
    """Parse the data rows below the header into an array, shape (n, number of columns)."""
    rows: list[list[float]] = []
    for number in range(header_line + 1, len(lines) + 1):
        line = lines[number - 1]
        if not line.strip():
            continue
        cells = line.split(",")
        if len(cells) != len(columns):
            raise _fail(where, f"line {number}", f"has {len(cells)} cells; expected {len(columns)} like the header")
        try:
            rows.append([float(cell) for cell in cells])
        except ValueError:
            raise _csv_cell_fault(cells, number, columns, where) from None
    if not rows:
        raise _fail(where, "time", "no samples; data rows follow the header")
    return np.array(rows, dtype=np.float64)


def _csv_cell_fault(
    cells: list[str], number: int, columns: list[tuple[str, str]], where: str
) -> MeasurementFormatError:
    """Name the first cell of a row that does not parse as a number."""
    j = next(j for j, cell in enumerate(cells) if not _is_number(cell))
    return _fail(
        where, f"line {number}, column {j + 1} ({columns[j][0]})",
        f"{cells[j].strip()!r} is not a number; data cells are decimal numbers",
    )


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _csv_channels(meta: dict, columns: list[tuple[str, str]], data: np.ndarray, where: str) -> dict[str, Channel]:
    names = [name for name, _ in columns[1:]]
    for key, (_, line) in meta.items():
        prefix, _, name = key.partition(".")
        if prefix in ("role", "noise_std") and name not in names:
            raise _fail(
                where, f"line {line}: {key}",
                f"no column {name!r}; columns: {_choices(names)}{_did_you_mean(name, names)}",
            )
    channels: dict[str, Channel] = {}
    for j, (name, unit) in enumerate(columns[1:], start=1):
        noise = meta.get(f"noise_std.{name}")
        channels[name] = Channel(
            name=name,
            values=data[:, j],
            unit=unit,
            role=_meta_value(meta, f"role.{name}"),
            noise_std=None if noise is None else _as_float(where, f"line {noise[1]}: noise_std.{name}", noise[0]),
        )
    return channels


# --------------------------------------------------------------------------- writing


def write(measurement: Measurement, path: str | os.PathLike) -> None:
    """Write `measurement` to `path`, HDF5 or CSV by the extension.

    The file is written under a temporary name in the same directory and
    renamed to `path` when complete, so `path` never holds a half-written file
    (an existing file is replaced only on success).

    Parameters
    ----------
    measurement
        What to write.
    path
        Target file; ``.h5``/``.hdf5`` gives HDF5, ``.csv`` gives CSV (floats
        written with ``repr``, so reading gives back the same bits).

    Raises
    ------
    MeasurementFormatError
        If the extension is not one of these, or the description holds a line
        break (CSV metadata values are one line).
    """
    if not isinstance(measurement, Measurement):
        raise TypeError(f"measurement must be a Measurement, got {type(measurement).__name__}")
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix in HDF5_EXTENSIONS:
        writer = _write_hdf5
    elif suffix in CSV_EXTENSIONS:
        writer = _write_csv
        if "\n" in measurement.description or "\r" in measurement.description:
            raise _fail(path, "description", "holds a line break; CSV metadata values are one line, join the lines")
    else:
        allowed = _choices(HDF5_EXTENSIONS + CSV_EXTENSIONS)
        raise _fail(path, "extension", f"{suffix!r} is not known; use one of {allowed}")
    # Name matches the "*.h5.tmp*" pattern of .gitignore; pid and random part keep writers apart.
    tmp = path.with_name(f"{path.name}.tmp{os.getpid()}-{secrets.token_hex(4)}")
    try:
        writer(measurement, tmp)
        with tmp.open("rb") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def _write_hdf5(m: Measurement, path: Path) -> None:
    with h5py.File(path, "x") as f:
        f.attrs["format"] = FORMAT
        f.attrs["format_version"] = np.int64(FORMAT_VERSION)
        f.attrs["arm"] = m.arm
        f.attrs["description"] = m.description
        f.attrs["initial_state"] = m.initial_state
        f.attrs["input_hold"] = m.input_hold
        f.create_dataset("time", data=m.time, dtype=np.float64)
        group = f.create_group("channels", track_order=True)
        for name, channel in m.channels.items():
            dataset = group.create_dataset(name, data=channel.values, dtype=np.float64)
            dataset.attrs["unit"] = channel.unit
            dataset.attrs["role"] = channel.role
            if channel.noise_std is not None:
                dataset.attrs["noise_std"] = np.float64(channel.noise_std)
        parameters = f.create_group("parameters", track_order=True)
        for name, value in m.parameters.items():
            parameters.attrs[name] = np.float64(value)


def _csv_lines(m: Measurement) -> Iterable[str]:
    yield f"# format = {FORMAT}"
    yield f"# format_version = {FORMAT_VERSION}"
    yield f"# arm = {m.arm}"
    if m.description:
        yield f"# description = {m.description}"
    yield f"# initial_state = {m.initial_state}"
    yield f"# input_hold = {m.input_hold}"
    for name, value in m.parameters.items():
        yield f"# parameter.{name} = {float(value)!r}"
    for name, channel in m.channels.items():
        yield f"# role.{name} = {channel.role}"
    for name, channel in m.channels.items():
        if channel.noise_std is not None:
            yield f"# noise_std.{name} = {channel.noise_std!r}"
    yield ",".join(["time [s]"] + [f"{name} [{c.unit}]" for name, c in m.channels.items()])
    columns = np.column_stack([m.time] + [c.values for c in m.channels.values()])
    for row in columns.tolist():  # tolist gives Python floats, whose repr is the shortest exact form
        yield ",".join(map(repr, row))


def _write_csv(m: Measurement, path: Path) -> None:
    with path.open("x", encoding="utf-8", newline="\n") as fh:
        for line in _csv_lines(m):
            fh.write(line)
            fh.write("\n")


# --------------------------------------------------------------------------- from simulation results


def from_result(
    result: Result,
    arm: str,
    description: str = "",
    noise_std: Mapping[str, float] | None = None,
    *,
    channels: Iterable[str] | None = None,
    initial_state: str = "rest",
    input_hold: str = "linear",
) -> Measurement:
    """Convert a simulation :class:`~flexsim.result.Result` into a measurement.

    Parameters
    ----------
    result
        A run; its ``units`` and ``roles`` are kept.
    arm
        Arm kind, ``"constrained_single_link"`` or ``"two_link"``.
    description
        Free text stored with the measurement.
    noise_std
        Noise standard deviation by channel name [channel unit], for runs with
        added noise; channels not named have none.
    channels
        Channels to export; None exports every channel of `result` that the
        format knows for `arm`.
    initial_state, input_hold
        As in :class:`Measurement`; a replayed run should use the hold its
        inputs were generated with.

    Returns
    -------
    Measurement
        The measurement, ``source`` None.

    Raises
    ------
    MeasurementFormatError
        If `arm` or a name in `channels` or `noise_std` is unknown, or a unit of
        `result` differs from the format's.

    Notes
    -----
    With ``channels=None`` the channels the format does not define (e.g.
    ``hub_rate``, ``tip_deflection``) are left out, and so are parameters that
    are not arm parameters of the format (effect and controller parameters).
    A failed run (``success`` False) is exported with a warning: its samples
    stop where the integration stopped.
    """
    _check_arm("measurement", arm)
    known = ARM_CHANNELS[arm]
    noise_std = dict(noise_std or {})
    if channels is None:
        names = [name for name in result.channels if name in known]
    else:
        names = list(channels)
        for name in names:
            if name not in result.channels:
                raise _fail("measurement", f"channel {name}", f"not in the result; it has {_choices(result.channels)}")
    for name in noise_std:
        if name not in names:
            raise _fail("measurement", f"noise_std {name}", f"names no exported channel; exported: {_choices(names)}")
    if not result.success:
        warnings.warn(
            f"exporting a failed run ({result.message}); the measurement stops where the integration stopped",
            stacklevel=2,
        )
    return Measurement(
        time=result.time,
        channels={
            name: Channel(name, result.channels[name], result.units.get(name, ""),
                          result.roles.get(name), noise_std.get(name))
            for name in names
        },
        arm=arm,
        description=description,
        initial_state=initial_state,
        input_hold=input_hold,
        parameters={k: v for k, v in result.params.items() if k in ARM_PARAMETERS[arm]},
    )


def to_measurement_file(result: Result, path: str | os.PathLike, arm: str, **options) -> Measurement:
    """Convert `result` with :func:`from_result` (keyword `options`) and :func:`write` it to `path`.

    Returns
    -------
    Measurement
        What was written.
    """
    measurement = from_result(result, arm, **options)
    write(measurement, path)
    return measurement
