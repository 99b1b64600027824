"""Reading a result archive: :class:`Archive` and :func:`load`.

:func:`load` refuses files that are missing, not HDF5, not flexsim archives,
of an unknown version, incomplete, or inconsistent, with a one-line
:class:`~flexsim.errors.ArchiveError` ``"<path>: <fault>; <fix>"``.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

from flexsim import __version__
from flexsim.errors import ArchiveError, located
from flexsim.files.archive.layout import (
    BOOKKEEPING,
    FLOAT_PROVENANCE,
    FORMAT,
    FORMAT_VERSION,
    HDF5_SIGNATURE,
    TEXT_PROVENANCE,
)
from flexsim.result import Result

__all__ = ["Archive", "load"]


@dataclass(frozen=True, eq=False)
class Archive:
    """Content of an archive file, as :func:`load` returns it.

    Attributes
    ----------
    path
        File it was read from.
    time
        Sample times [s], shape (n,).
    channels
        Channel values by name, each shape (n,), in the channel's unit.
    units, roles
        Unit and role (``"input"``/``"output"``) of each channel.
    params
        Resolved physical parameters by dotted name [SI units].
    fields
        Field data by name, each shape (n, k).
    field_units
        Unit of each field (``""`` when its columns mix units, as the FE state).
    field_coordinates
        Coordinates [m] of the columns of a field, shape (k,), for the fields that have them.
    metadata
        Root attributes and provenance attributes, JSON entries decoded.
    """

    path: Path
    time: np.ndarray
    channels: dict[str, np.ndarray]
    units: dict[str, str]
    roles: dict[str, str]
    params: dict[str, object]
    fields: dict[str, np.ndarray] = field(default_factory=dict)
    field_units: dict[str, str] = field(default_factory=dict)
    field_coordinates: dict[str, np.ndarray] = field(default_factory=dict)
    metadata: dict[str, object] = field(default_factory=dict)

    @property
    def name(self) -> str:
        """Run name."""
        return str(self.metadata.get("name", ""))

    @property
    def arm(self) -> str:
        """Arm kind (``constrained_single_link``, ``two_link``) or ``""``."""
        return str(self.metadata.get("arm", ""))

    @property
    def success(self) -> bool:
        """False when the run's integration stopped early."""
        return bool(self.metadata.get("success", False))

    @property
    def message(self) -> str:
        """Status message of the run."""
        return str(self.metadata.get("message", ""))

    @property
    def completed(self) -> bool:
        """True when the writer finished the file."""
        return bool(self.metadata.get("completed", False))

    def to_result(self) -> Result:
        """The run as a :class:`~flexsim.result.Result`; ``write`` of it gives an equal archive.

        ``metadata`` holds the run's metadata (name, arm, versions, provenance),
        not the file bookkeeping (format, version, completed, created).
        """
        metadata = {k: v for k, v in self.metadata.items() if k not in BOOKKEEPING}
        if self.fields:
            metadata["field_units"] = dict(self.field_units)
        if self.field_coordinates:
            metadata["field_coordinates"] = {k: v.copy() for k, v in self.field_coordinates.items()}
        return Result(
            time=self.time.copy(),
            channels={k: v.copy() for k, v in self.channels.items()},
            units=dict(self.units),
            roles=dict(self.roles),
            params=dict(self.params),
            success=self.success,
            message=self.message,
            metadata=metadata,
            fields={k: v.copy() for k, v in self.fields.items()},
        )


def _fail(path: Path, message: str) -> ArchiveError:
    return ArchiveError(located(path, None, message))


def _text(value: object) -> object:
    """HDF5 attribute value to a Python value (str, bool, int, float)."""
    if isinstance(value, bytes):
        return value.decode("utf-8", "replace")
    if isinstance(value, np.generic):
        return value.item()
    return value


def _sniff(path: Path) -> None:
    if not path.exists():
        raise _fail(path, "file not found; check the path (archives are written to results/ by flexsim run)")
    if not path.is_file():
        raise _fail(path, "is not a regular file; expected an HDF5 archive")
    with path.open("rb") as fh:
        head = fh.read(8)
    if head != HDF5_SIGNATURE and not h5py.is_hdf5(path):  # is_hdf5 also finds a signature after a user block
        raise _fail(path, f"not an HDF5 file (starts with {head!r}); expected a flexsim archive written by flexsim run")


def _check_header(path: Path, attrs: h5py.AttributeManager, allow_incomplete: bool) -> None:
    fmt = _text(attrs.get("format"))
    if fmt != FORMAT:
        hint = "; it is a measurement file, read it with flexsim.files.measurement.read" if fmt == "flexsim.measurement" else ""
        raise _fail(path, f"not a flexsim archive (format = {fmt!r}, expected {FORMAT!r}){hint}")
    version = _text(attrs.get("format_version"))
    if version != FORMAT_VERSION:
        raise _fail(path, f"unknown format_version {version!r}; this flexsim ({__version__}) reads version {FORMAT_VERSION}")
    if not allow_incomplete and not bool(_text(attrs.get("completed", False))):
        raise _fail(path, "incomplete archive: the run that wrote it did not finish; run it again")


def _array(path: Path, obj: object, place: str, ndim: int) -> np.ndarray:
    if not isinstance(obj, h5py.Dataset):
        raise _fail(path, f"{place} is not a dataset")
    values = obj[()]
    if not isinstance(values, np.ndarray) or values.ndim != ndim or not np.issubdtype(values.dtype, np.number):
        raise _fail(path, f"{place} has shape {np.shape(values)} and dtype {getattr(values, 'dtype', '?')}; expected {ndim}-D float64")
    return values.astype(np.float64, copy=False)


def _read_channels(path: Path, f: h5py.File) -> tuple[np.ndarray, dict, dict, dict]:
    if "time" not in f:
        raise _fail(path, "/time missing; the file is damaged")
    time = _array(path, f["time"], "/time", 1)
    channels, units, roles = {}, {}, {}
    for name, dataset in f.get("channels", {}).items():
        values = _array(path, dataset, f"/channels/{name}", 1)
        if values.size != time.size:
            raise _fail(path, f"channel length mismatch: /channels/{name} has {values.size} samples, /time has {time.size}")
        channels[name] = values
        units[name] = str(_text(dataset.attrs.get("unit", "")))
        roles[name] = str(_text(dataset.attrs.get("role", "output")))
    return time, channels, units, roles


def _read_fields(path: Path, f: h5py.File, n: int) -> tuple[dict, dict, dict]:
    fields, units, coordinates = {}, {}, {}
    group = f.get("fields", {})
    for name, dataset in group.items():
        of = dataset.attrs.get("coordinates_of")
        if of is not None:
            coordinates[str(_text(of))] = _array(path, dataset, f"/fields/{name}", 1)
            continue
        values = _array(path, dataset, f"/fields/{name}", 2)
        if values.shape[0] != n:
            raise _fail(path, f"field length mismatch: /fields/{name} has {values.shape[0]} rows, /time has {n} samples")
        fields[name] = values
        units[name] = str(_text(dataset.attrs.get("unit", "")))
    return fields, units, coordinates


def _read_provenance(path: Path, f: h5py.File) -> dict[str, object]:
    out: dict[str, object] = {}
    if "provenance" not in f:
        return out
    for key, value in f["provenance"].attrs.items():
        value = _text(value)
        if key in TEXT_PROVENANCE or key in FLOAT_PROVENANCE:
            out[key] = value
            continue
        try:
            out[key] = json.loads(value)
        except (TypeError, ValueError):
            raise _fail(path, f"/provenance attribute {key!r} is not JSON text; the file is damaged") from None
    return out


def _read(path: Path, f: h5py.File, allow_incomplete: bool) -> Archive:
    _check_header(path, f.attrs, allow_incomplete)
    time, channels, units, roles = _read_channels(path, f)
    fields, field_units, coordinates = _read_fields(path, f, time.size)
    params = {key: _text(value) for key, value in f["parameters"].attrs.items()} if "parameters" in f else {}
    metadata = {key: _text(value) for key, value in f.attrs.items()}
    metadata.update(_read_provenance(path, f))
    return Archive(path, time, channels, units, roles, params, fields, field_units, coordinates, metadata)


def load(path: str | os.PathLike, *, allow_incomplete: bool = False) -> Archive:
    """Read an archive written by :func:`write`.

    Parameters
    ----------
    path
        The archive file.
    allow_incomplete
        Read a file whose ``completed`` flag is false or missing (for
        inspection, e.g. ``flexsim info``); its content may be partial.

    Returns
    -------
    Archive

    Raises
    ------
    ArchiveError
        One line naming the file and the fault: file missing, not HDF5 (by its
        signature), damaged, not a flexsim archive (``format``), unknown
        ``format_version``, incomplete (``completed`` false or missing), or a
        channel or field whose length differs from /time.
    """
    path = Path(path)
    _sniff(path)
    try:
        with h5py.File(path, "r") as f:
            return _read(path, f, allow_incomplete)
    except ArchiveError:
        raise
    except (OSError, KeyError, ValueError, RuntimeError) as exc:  # h5py reports damaged, truncated and partly
        # written files as OSError, or as KeyError/RuntimeError on an object whose header was never written
        reason = " ".join(str(exc).split())
        raise _fail(path, f"HDF5 file cannot be read ({reason}); it is damaged or truncated, write it again") from None
