"""Write and read HDF5 result archives (layout: ``docs/archive.md``, format version 1).

An archive holds one run: its time base, named channels, optional field
data, resolved parameters and the provenance that says how it was obtained
(scenario and model text, solver settings, flexsim version, git commit and
platform), after EXUDYN's ``processing.GetVersionPlatformString`` and SfePy's
``HDF5MeshIO``.

:func:`write` is atomic: it writes a temporary file beside the target, sets
the root attribute ``completed`` as its very last action and only then
renames the file onto the target, so an archive at a path is always whole.
:func:`load` refuses files that are missing, not HDF5, not flexsim archives,
of an unknown version, incomplete, or inconsistent, with a one-line
:class:`~flexsim.errors.ArchiveError` ``"<path>: <fault>; <fix>"``.

Examples
--------
>>> path = write(result, "results/step.h5", provenance={"name": "step"})   # doctest: +SKIP
>>> archive = load(path)                                                     # doctest: +SKIP
>>> archive.channels["contact_force"][-1]                                    # doctest: +SKIP
"""

from __future__ import annotations

import datetime
import json
import os
import platform as _platform
import shlex
import subprocess
from dataclasses import dataclass, field
from importlib import metadata as _importlib_metadata
from pathlib import Path
from typing import Any, Mapping

import h5py
import numpy as np

from flexsim import __version__
from flexsim.errors import ArchiveError, located
from flexsim.result import Result

__all__ = ["FORMAT", "FORMAT_VERSION", "Archive", "load", "write"]

#: Value of the root attribute ``format``.
FORMAT = "flexsim.archive"
#: The one ``format_version`` this module writes and reads.
FORMAT_VERSION = 1
#: First 8 bytes of an HDF5 file (HDF5 File Format Specification, "Superblock").
HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"

#: Metadata keys stored as root attributes (the rest goes to /provenance).
ROOT_METADATA = ("name", "arm", "flexsim_version", "git_commit", "platform")
#: Root attributes that the writer sets itself; metadata entries of these names are not stored.
BOOKKEEPING = ("format", "format_version", "completed", "created", "success", "message")
#: Provenance attributes stored as plain text (not JSON).
TEXT_PROVENANCE = ("scenario_text", "model_text", "command_line")
#: Provenance attributes stored as float64.
FLOAT_PROVENANCE = ("wall_time",)
#: Metadata keys stored as datasets or dataset attributes, not as provenance.
FIELD_METADATA = ("field_coordinates", "field_units")
#: Units of the fields flexsim writes, when ``metadata["field_units"]`` does not say.
FIELD_UNITS = {"deflection": "m"}
#: Unit of the field coordinates: positions along the link [m].
COORDINATE_UNIT = "m"
COORDINATES_SUFFIX = "_coordinates"


# --------------------------------------------------------------------------- provenance helpers


def _utc_now() -> str:
    """Current UTC time, ISO 8601 to the second, e.g. ``"2025-01-31T12:00:00Z"``."""
    return datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def _version(distribution: str) -> str:
    try:
        return _importlib_metadata.version(distribution)
    except _importlib_metadata.PackageNotFoundError:
        return "not installed"


def platform_string() -> str:
    """Python, OS and numerical library versions, e.g. for the ``platform`` attribute."""
    return (
        f"python {_platform.python_version()}; {_platform.platform()}; numpy {np.__version__}; "
        f"scipy {_version('scipy')}; h5py {h5py.__version__} (HDF5 {h5py.version.hdf5_version})"
    )


def git_commit() -> str:
    """Commit of the flexsim source tree, or ``""`` when flexsim is not run from a git checkout.

    The checkout must be the one holding this package: a flexsim installed into
    some other repository's virtual environment reports ``""``, not that repository's commit.
    """
    package = Path(__file__).resolve().parent
    try:
        out = subprocess.run(
            ["git", "-C", str(package), "rev-parse", "--show-toplevel", "HEAD"],
            capture_output=True, text=True, timeout=5, check=True,
        ).stdout.split()
    except (OSError, subprocess.SubprocessError):
        return ""
    if len(out) != 2 or Path(out[0]).resolve() != package.parent:
        return ""
    return out[1]


def _to_builtin(obj: Any) -> Any:
    """JSON encoder fallback: numpy arrays and scalars, tuples and paths to builtins."""
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer, np.bool_)):
        return obj.item()
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    raise TypeError(f"{type(obj).__name__} is not JSON serializable")


# --------------------------------------------------------------------------- writing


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
    try:
        tmp.unlink(missing_ok=True)  # a leftover of an earlier process with the same pid
        _write_file(tmp, plan)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


# --------------------------------------------------------------------------- reading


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
    except OSError as exc:  # h5py reports damaged and truncated files as OSError
        reason = " ".join(str(exc).split())
        raise _fail(path, f"HDF5 file cannot be read ({reason}); it is damaged or truncated, write it again") from None
