"""Layout of a result archive (``docs/archive.md``, format version 1) and the provenance it records.

The names of the root, provenance and field entries, and how a run was
obtained: flexsim version, git commit and platform, after EXUDYN's
``processing.GetVersionPlatformString``.
"""

from __future__ import annotations

import datetime
import os
import platform as _platform
import subprocess
from importlib import metadata as _importlib_metadata
from pathlib import Path
from typing import Any

import h5py
import numpy as np

import flexsim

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
    package = Path(flexsim.__file__).resolve().parent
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
