"""Writing a result archive, atomically.

:func:`write` writes a temporary file beside the target, sets the root
attribute ``completed`` as its very last action and only then renames the
file onto the target, so an archive at a path is always whole.
"""

from __future__ import annotations

import json
import os
import shlex
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

import h5py
import numpy as np

from flexsim import __version__
from flexsim.errors import ArchiveError, located
from flexsim.files.archive.layout import (
    BOOKKEEPING,
    COORDINATE_UNIT,
    COORDINATES_SUFFIX,
    FIELD_METADATA,
    FIELD_UNITS,
    FLOAT_PROVENANCE,
    FORMAT,
    FORMAT_VERSION,
    ROOT_METADATA,
    TEXT_PROVENANCE,
    _to_builtin,
    _utc_now,
    git_commit,
    platform_string,
)
from flexsim.files.output import remove_stale_temporaries
from flexsim.result import Result

__all__ = ["temporary_path", "write"]


def _check_name(path: Path, kind: str, name: object) -> str:
    if not isinstance(name, str) or not name or "/" in name or name in (".", ".."):
        raise ArchiveError(located(path, f"{kind} {name!r}", "is not a valid name; use non-empty text without '/'"))
    return name


def _scalar_attr(path: Path, place: str, value: object) -> object:
    """Parameter value as an HDF5 attribute: float64, int64, bool or text."""
    if isinstance(value, (bool, np.bool_)):
        return np.bool_(value)
    if isinstance(value, (int, np.integer)):
        return np.int64(value)
    if isinstance(value, (float, np.floating)):
        return np.float64(value)
    if isinstance(value, str):
        return value
    raise ArchiveError(located(path, place, f"is a {type(value).__name__}; expected a number or text"))


def _json(path: Path, key: str, value: object) -> str:
    try:
        return json.dumps(value, default=_to_builtin, ensure_ascii=False)
    except (TypeError, ValueError) as exc:
        raise ArchiveError(located(path, f"metadata {key!r}", f"cannot be stored as JSON ({exc})")) from None


def _provenance_attrs(path: Path, metadata: Mapping[str, object]) -> dict[str, object]:
    """The /provenance attributes: text, float64 or JSON text, by key (see docs/archive.md)."""
    attrs: dict[str, object] = {}
    for key, value in metadata.items():
        if key in ROOT_METADATA or key in BOOKKEEPING or key in FIELD_METADATA:
            continue
        if key in TEXT_PROVENANCE:
            if key == "command_line" and isinstance(value, (list, tuple)):
                value = shlex.join(map(str, value))
            if not isinstance(value, str):
                raise ArchiveError(located(path, f"metadata {key!r}", f"is a {type(value).__name__}; expected text"))
            attrs[key] = value
        elif key in FLOAT_PROVENANCE:
            try:
                attrs[key] = np.float64(value)
            except (TypeError, ValueError):
                raise ArchiveError(located(path, f"metadata {key!r}", f"is {value!r}; expected seconds")) from None
        else:
            attrs[key] = _json(path, key, value)
    return attrs


def _field_plan(path: Path, result: Result, metadata: Mapping[str, object]) -> list[tuple[str, np.ndarray, str, np.ndarray | None]]:
    """(name, values shape (n, k), unit, coordinates shape (k,) or None) of every field."""
    coordinates = dict(metadata.get("field_coordinates") or {})
    units = dict(metadata.get("field_units") or {})
    plan = []
    for name, values in result.fields.items():
        _check_name(path, "field", name)
        values = np.asarray(values, dtype=np.float64)
        if values.ndim != 2 or values.shape[0] != result.time.size:
            raise ArchiveError(located(
                path, f"field {name}", f"has shape {values.shape}; expected ({result.time.size}, k), one row per time"
            ))
        coords = coordinates.get(name)
        if coords is not None:
            coords = np.asarray(coords, dtype=np.float64)
            if coords.shape != (values.shape[1],):
                raise ArchiveError(located(
                    path, f"field_coordinates {name}", f"have shape {coords.shape}; expected ({values.shape[1]},)"
                ))
            if name + COORDINATES_SUFFIX in result.fields:
                raise ArchiveError(located(
                    path, f"field {name + COORDINATES_SUFFIX}", f"clashes with the coordinates of field {name!r}; rename it"
                ))
        plan.append((name, values, str(units.get(name, FIELD_UNITS.get(name, ""))), coords))
    return plan


@dataclass(frozen=True)
class _Plan:
    """Everything an archive holds, checked and converted before the file is opened."""

    root: dict[str, object]
    time: np.ndarray
    channels: list[tuple[str, np.ndarray, str, str]]
    fields: list[tuple[str, np.ndarray, str, np.ndarray | None]]
    parameters: dict[str, object]
    provenance: dict[str, object]


def _plan(result: Result, path: Path, provenance: Mapping[str, object] | None) -> _Plan:
    metadata = {**result.metadata, **dict(provenance or {})}
    defaults = {
        "name": path.stem,
        "arm": "",
        "flexsim_version": __version__,
        "git_commit": None,  # computed only when not given: it runs git
        "platform": None,
    }
    root: dict[str, object] = {"format": FORMAT, "format_version": np.int64(FORMAT_VERSION), "completed": np.bool_(False)}
    for key in ROOT_METADATA:
        value = metadata.get(key)
        if value is None:
            value = defaults[key]
            if key == "git_commit":
                value = git_commit()
            elif key == "platform":
                value = platform_string()
        root[key] = str(value)
    root["created"] = _utc_now()
    root["success"] = np.bool_(result.success)
    root["message"] = str(result.message)
    time = np.asarray(result.time, dtype=np.float64)
    if time.ndim != 1:
        raise ArchiveError(located(path, "time", f"has shape {time.shape}; expected (n,)"))
    channels = []
    for name, values in result.channels.items():
        _check_name(path, "channel", name)
        values = np.asarray(values, dtype=np.float64)
        if values.shape != time.shape:
            raise ArchiveError(located(path, f"channel {name}", f"has shape {values.shape}; expected {time.shape} like time"))
        channels.append((name, values, str(result.units.get(name, "")), str(result.roles.get(name, "output"))))
    parameters = {
        _check_name(path, "parameter", key): _scalar_attr(path, f"parameter {key}", value)
        for key, value in result.params.items()
    }
    return _Plan(root, time, channels, _field_plan(path, result, metadata), parameters, _provenance_attrs(path, metadata))


def _dataset(group: h5py.Group, name: str, values: np.ndarray, **attrs: object) -> h5py.Dataset:
    # track_times=False: no modification time in the object header, so equal runs give equal files
    dataset = group.create_dataset(name, data=values, dtype=np.float64, track_times=False)
    for key, value in attrs.items():
        dataset.attrs[key] = value
    return dataset


def _write_channels(f: h5py.File, plan: _Plan) -> None:
    _dataset(f, "time", plan.time, unit="s")
    group = f.create_group("channels", track_order=True)
    for name, values, unit, role in plan.channels:
        _dataset(group, name, values, unit=unit, role=role)


def _write_fields(f: h5py.File, plan: _Plan) -> None:
    if not plan.fields:
        return
    group = f.create_group("fields", track_order=True)
    for name, values, unit, coords in plan.fields:
        _dataset(group, name, values, unit=unit)
        if coords is not None:
            _dataset(group, name + COORDINATES_SUFFIX, coords, unit=COORDINATE_UNIT, coordinates_of=name)


def _write_attrs_group(f: h5py.File, name: str, attrs: Mapping[str, object]) -> None:
    group = f.create_group(name, track_order=True)
    for key, value in attrs.items():
        group.attrs[key] = value


def _write_file(tmp: Path, plan: _Plan) -> None:
    with h5py.File(tmp, "w", track_order=True) as f:
        for key, value in plan.root.items():
            f.attrs[key] = value
        _write_channels(f, plan)
        _write_fields(f, plan)
        _write_attrs_group(f, "parameters", plan.parameters)
        _write_attrs_group(f, "provenance", plan.provenance)
        f.attrs["completed"] = np.bool_(True)  # the very last action: a file without it did not finish
        f.flush()
    with tmp.open("rb") as fh:
        os.fsync(fh.fileno())


def temporary_path(path: str | os.PathLike) -> Path:
    """Name of the temporary file :func:`write` uses for `path`: ``.<name>.tmp-<pid>`` beside it."""
    path = Path(path)
    return path.with_name(f".{path.name}.tmp-{os.getpid()}")


def write(result: Result, path: str | os.PathLike, provenance: Mapping[str, object] | None = None) -> Path:
    """Write `result` as an archive at `path`, atomically.

    Parameters
    ----------
    result
        The run to store.
    path
        Target file, conventionally ``results/<name>.h5``; its directory must exist.
    provenance
        Extra metadata, overriding ``result.metadata`` key by key: ``name`` (run
        name; default the file name without its suffix), ``arm`` (arm kind),
        ``scenario_text``, ``model_text``, ``command_line`` (text), ``wall_time``
        [s], ``solver``, ``stats`` and any other JSON-serializable entries;
        ``field_coordinates`` and ``field_units`` (by field name) go with the fields.

    Returns
    -------
    Path
        `path`.

    Raises
    ------
    ArchiveError
        If the directory does not exist, or a name, shape or metadata value
        cannot be stored (checked before any file is created).

    Notes
    -----
    The data are written to :func:`temporary_path` in the same directory (so the
    final ``os.replace`` is an atomic rename), the root attribute ``completed``
    is set True last, and the file is flushed, closed and fsync'ed before the
    rename. On any exception, KeyboardInterrupt included, the temporary file is
    removed and whatever was at `path` is left unchanged. Two writes of the same
    result hold the same datasets and attributes except ``created``,
    ``wall_time`` and the timings inside ``stats``: no random names, fixed
    creation order, no compression, no object timestamps.
    """
    path = Path(path)
    if not path.parent.is_dir():
        raise ArchiveError(located(path, None, f"directory {str(path.parent)!r} does not exist; create it first"))
    plan = _plan(result, path, provenance)
    tmp = temporary_path(path)
    remove_stale_temporaries(path)  # hidden leftovers of writers that were killed
    try:
        tmp.unlink(missing_ok=True)  # a leftover of an earlier process with the same pid
        _write_file(tmp, plan)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path
