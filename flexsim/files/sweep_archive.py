"""The sweep archive: one HDF5 file holding the state of a parameter sweep (format ``flexsim.sweep`` version 1).

Layout::

    /                 attrs: format, format_version, kind, name, target, spec (JSON), spec_hash,
                             flexsim_version, git_commit, platform, created, points, points_done, completed
    /values           float64[n]: the swept x_i; attrs label, spacing (lin | log | list)
    /assignments/<k>  float64[n]: the value given to key k at each point (x_i · scale)
    /done             uint8[n]: 1 when the point is stored
    /results/<q>      float64[n] or [n, m]: quantity q of each point, NaN where not done; attr unit
                      (the channel's unit for <channel>.final/.peak/.rms, "Hz" for frequencies_hz,
                      "" for the dimensionless J_alpha and success)
    /wall_time        float64[n]: seconds spent on each point (not part of the result)
    /errors           text[n]: why a point failed ("" when it did not)

:func:`write` rewrites the whole archive to a temporary file beside it,
fsync's it and renames it over the old one (as :func:`flexsim.files.archive.write`),
so the file on disk is always a whole sweep state.
"""

from __future__ import annotations

import datetime
import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

from flexsim import __version__
from flexsim.errors import SweepError, located
from flexsim.files.archive import git_commit, platform_string, temporary_path

__all__ = ["FORMAT", "FORMAT_VERSION", "SweepArchive", "axis_label", "load", "write"]

#: root attribute ``format`` of a sweep archive
FORMAT = "flexsim.sweep"
#: the one format version written and read
FORMAT_VERSION = 1


def axis_label(keys, per: str) -> str:
    """Axis label of the swept values x: ``"tip1.mass = tip2.mass, in units of link1.mass"`` when each key is set
    to x · ``per``, else the keys (all set to x)."""
    keys = " = ".join(keys)
    return f"{keys}, in units of {per}" if per else keys


@dataclass
class SweepArchive:
    """State of a sweep, as stored in its archive.

    Attributes
    ----------
    path
        The archive file.
    spec
        :meth:`flexsim.studies.sweep_plan.Sweep.spec` of the sweep.
    spec_hash
        :attr:`flexsim.studies.sweep_plan.Sweep.spec_hash`.
    values
        The swept x_i, shape (n,).
    assignments
        Key -> value given at each point, shape (n,).
    done
        Which points are stored, shape (n,).
    results
        Quantity -> values shape (n,) or (n, m); NaN where not done.
    units
        Quantity -> its unit (``""`` when dimensionless or unknown).
    errors
        Why each point failed ("" if it did not), length n.
    wall_time
        Seconds per point [s], shape (n,).
    metadata
        Root attributes (versions, platform, created, ...).
    """

    path: Path
    spec: dict
    spec_hash: str
    values: np.ndarray
    assignments: dict[str, np.ndarray]
    done: np.ndarray
    results: dict[str, np.ndarray] = field(default_factory=dict)
    units: dict[str, str] = field(default_factory=dict)
    errors: list[str] = field(default_factory=list)
    wall_time: np.ndarray | None = None
    metadata: dict = field(default_factory=dict)

    @property
    def completed(self) -> bool:
        """True when every point is stored."""
        return bool(np.all(self.done))

    @property
    def failed(self) -> list[int]:
        """Indices of the points that failed."""
        return [i for i, e in enumerate(self.errors) if e]

    def store(self, point: dict) -> None:
        """Record the output of :func:`flexsim.studies.sweep_point.evaluate_point`."""
        i = int(point["index"])
        n = self.values.size
        for name, value in point["results"].items():
            value = np.asarray(value, dtype=float)
            if name not in self.results:
                self.results[name] = np.full((n,) + value.shape, np.nan)
            self.results[name][i] = value
        self.units.update(point.get("units", {}))
        self.errors[i] = point["error"]
        self.wall_time[i] = point["wall_time"]
        self.done[i] = True


def write(state: SweepArchive) -> Path:
    """Write the sweep archive atomically (temporary file beside it, fsync, rename)."""
    path = state.path
    meta = state.metadata
    meta.setdefault("git_commit", git_commit())
    meta.setdefault("platform", platform_string())
    tmp = temporary_path(path)
    try:
        tmp.unlink(missing_ok=True)
        with h5py.File(tmp, "w", track_order=True) as f:
            spec = state.spec
            f.attrs["format"] = FORMAT
            f.attrs["format_version"] = np.int64(FORMAT_VERSION)
            f.attrs["kind"] = spec["kind"]
            f.attrs["name"] = spec["name"]
            f.attrs["target"] = spec["target"]
            f.attrs["spec"] = json.dumps(spec, default=str)
            f.attrs["spec_hash"] = state.spec_hash
            f.attrs["flexsim_version"] = __version__
            f.attrs["git_commit"] = meta["git_commit"]
            f.attrs["platform"] = meta["platform"]
            f.attrs["created"] = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
            f.attrs["points"] = np.int64(state.values.size)
            f.attrs["points_done"] = np.int64(state.done.sum())
            f.attrs["completed"] = np.bool_(state.completed)
            d = f.create_dataset("values", data=state.values, dtype=np.float64, track_times=False)
            d.attrs["label"] = axis_label(spec["keys"], spec["per"])
            d.attrs["spacing"] = spec["spacing"]
            g = f.create_group("assignments", track_order=True)
            for key, values in state.assignments.items():
                g.create_dataset(key, data=values, dtype=np.float64, track_times=False)
            f.create_dataset("done", data=state.done.astype(np.uint8), track_times=False)
            g = f.create_group("results", track_order=True)
            for name, values in state.results.items():
                d = g.create_dataset(name, data=values, dtype=np.float64, track_times=False)
                d.attrs["unit"] = state.units.get(name, "")
            f.create_dataset("wall_time", data=state.wall_time, dtype=np.float64, track_times=False)
            f.create_dataset("errors", data=np.array(state.errors, dtype=object), dtype=h5py.string_dtype(),
                             track_times=False)
            f.flush()
        with tmp.open("rb") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def load(path: str | os.PathLike) -> SweepArchive:
    """Read a sweep archive.

    Raises
    ------
    SweepError
        The file is missing, not HDF5, not a sweep archive or of an unknown version.
    """
    path = Path(path)
    if not path.is_file():
        raise SweepError(located(path, None, "sweep archive not found"))
    try:
        with h5py.File(path, "r") as f:
            if f.attrs.get("format") != FORMAT:
                raise SweepError(located(path, None, f"not a sweep archive (format = {f.attrs.get('format')!r}, expected {FORMAT!r})"))
            if int(f.attrs.get("format_version", -1)) != FORMAT_VERSION:
                raise SweepError(located(path, None, f"unknown format_version {f.attrs.get('format_version')!r}; this flexsim reads {FORMAT_VERSION}"))
            meta = {k: (v.item() if isinstance(v, np.generic) else v) for k, v in f.attrs.items()}
            spec = json.loads(meta.pop("spec"))
            errors = [e.decode() if isinstance(e, bytes) else str(e) for e in f["errors"][()]]
            return SweepArchive(
                path=path, spec=spec, spec_hash=str(meta.pop("spec_hash")), values=f["values"][()],
                assignments={k: d[()] for k, d in f["assignments"].items()}, done=f["done"][()].astype(bool),
                results={k: d[()] for k, d in f["results"].items()},
                units={k: str(d.attrs.get("unit", "")) for k, d in f["results"].items()}, errors=errors, wall_time=f["wall_time"][()],
                metadata=meta,
            )
    except OSError as exc:
        raise SweepError(located(path, None, f"HDF5 file cannot be read ({' '.join(str(exc).split())})")) from None
