"""The HDF5 encoding of a measurement file (``shared/formats/measurement.md``)."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np

from flexsim.errors import MeasurementFormatError

from flexsim.files.measurement.data import (Channel, FORMAT, FORMAT_VERSION, Measurement, _CHANNEL_ATTRS, _ROOT_KEYS,
    _ROOT_MEMBERS, _as_float, _as_text, _check_arm, _check_header, _check_known, _fail)


def _read_hdf5(path: Path, where: str) -> Measurement:
    try:
        with h5py.File(path, "r") as f:
            return _from_hdf5(f, where)
    except MeasurementFormatError:
        raise
    except (OSError, RuntimeError, KeyError, ValueError, TypeError) as exc:  # h5py reports damaged and truncated
        # files as OSError, and objects of a partly written file (a killed writer) as KeyError or ValueError
        reason = " ".join(str(exc).split())
        raise _fail(
            where, "file", f"HDF5 file cannot be read ({reason}); it is damaged or incomplete, write it again"
        ) from None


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
