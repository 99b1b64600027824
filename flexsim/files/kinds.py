"""Which of flexsim's files a path holds, told by its content (never by its name alone).

Kinds (:data:`KINDS`): ``archive`` (a run written by ``flexsim run``),
``measurement`` (HDF5 or CSV, ``shared/formats/measurement.md``), ``sweep``
(``flexsim sweep``), ``scenario`` and ``model`` (TOML), ``history`` (the
comparison history, JSON), else ``unknown``.
"""

from __future__ import annotations

import json
import os
import tomllib
from pathlib import Path

import h5py

__all__ = ["KINDS", "describe", "file_kind"]

#: What each kind is, as a message names it.
KINDS = {
    "archive": "a result archive (written by flexsim run)",
    "measurement": "a measurement file",
    "sweep": "a sweep archive (written by flexsim sweep)",
    "scenario": "a scenario file",
    "model": "a model file",
    "history": "a comparison history",
    "unknown": "not a file flexsim knows",
}

#: The HDF5 ``format`` attribute of each kind.
HDF5_FORMATS = {"flexsim.archive": "archive", "flexsim.measurement": "measurement", "flexsim.sweep": "sweep"}


def file_kind(path: str | os.PathLike) -> str:
    """The kind of file at `path` (a key of :data:`KINDS`); ``"unknown"`` also for a missing file."""
    path = Path(path)
    if not path.is_file():
        return "unknown"
    if h5py.is_hdf5(path):
        try:
            with h5py.File(path, "r") as f:
                fmt = f.attrs.get("format")
        except OSError:
            return "unknown"
        fmt = fmt.decode() if isinstance(fmt, bytes) else fmt
        return HDF5_FORMATS.get(str(fmt), "unknown")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return "unknown"
    head = text.lstrip()[:200]
    if head.startswith("# format = flexsim.measurement") or head.startswith("time [s]"):
        return "measurement"
    try:
        data = json.loads(text)
        if isinstance(data, dict) and data.get("format") == "flexsim.compare_history":
            return "history"
        return "unknown"
    except ValueError:
        pass
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError:
        return "unknown"
    if "arm" in data:
        return "model"
    if "model" in data:
        return "scenario"
    return "unknown"


def describe(path: str | os.PathLike) -> str:
    """``"<path> is a scenario file"``: what `path` holds, for an error message."""
    return f"{path} is {KINDS[file_kind(path)]}"
