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

import os
import secrets
import warnings
from collections.abc import Iterable, Mapping
from pathlib import Path

import h5py

from flexsim.files.measurement.data import (ARM_CHANNELS, ARM_PARAMETERS, CSV_EXTENSIONS, Channel, FORMAT,
    FORMAT_VERSION, HDF5_EXTENSIONS, HDF5_SIGNATURE, Measurement, MeasurementWarning, default_role, _check_arm,
    _choices, _fail)
from flexsim.files.measurement.csv import _read_csv, _write_csv
from flexsim.files.measurement.hdf5 import _read_hdf5, _write_hdf5
from flexsim.result import Result

__all__ = [
    "ARM_CHANNELS",
    "ARM_PARAMETERS",
    "FORMAT",
    "FORMAT_VERSION",
    "Channel",
    "Measurement",
    "MeasurementWarning",
    "default_role",
    "from_result",
    "read",
    "to_measurement_file",
    "write",
]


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
