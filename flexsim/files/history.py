"""The comparison history: every model version compared with the same measurement, its effects and errors.

The archive is one JSON file, by default ``flexsim_history.json`` beside the report
directories (in the parent of ``-o REPORT_DIR``; ``--history PATH`` puts it elsewhere), so that the
reports of successive model versions share it::

    reports/
      flexsim_history.json        <- the archive
      nominal/summary.md          <- flexsim compare model.toml run.h5 -o reports/nominal
      damped/summary.md           <- flexsim compare model+kv.toml run.h5 -o reports/damped

Entries are grouped by measurement, identified by its content
(:func:`measurement_digest`: the SHA-256 of its arm, time base and channels'
names, units, roles and values), so a renamed copy and the ``.h5`` and
``.csv`` copies of the same data are one measurement. Groups of an older
archive keyed by the file's bytes are moved to the content key when met. A model version is
identified by the SHA-256 of its model file's text and of the effects
applied: comparing the same version again updates its entry in place, a new
version is appended with the next version number. The archive is written
atomically (temporary file, then rename). Its figure is
:func:`flexsim.plots.history.figure`.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import os
from pathlib import Path

import numpy as np

from flexsim.errors import FlexsimError
from flexsim.files import measurement as measurement_io
from flexsim.files.output import check_output

FORMAT = "flexsim.compare_history"
VERSION = 1
FILENAME = "flexsim_history.json"


def archive_path(report_dir: str | os.PathLike, history: str | os.PathLike | None = None) -> Path:
    """The archive: ``history`` when given (``--history PATH``), else ``<parent of report_dir>/flexsim_history.json``."""
    if history is not None:
        return Path(history).resolve()
    report_dir = Path(report_dir).resolve()
    return report_dir.parent / FILENAME


def check_archive_path(history: str | os.PathLike, report_dir: str | os.PathLike | None) -> Path:
    """Check, before any work, a history named by ``--history PATH``: a writable ``.json`` file that is a history or new.

    Raises
    ------
    FlexsimError
        No report directory (the history records reports), or the path cannot be written
        (:func:`flexsim.files.output.check_output`), or the file there is not a comparison history.
    """
    if report_dir is None:
        raise FlexsimError(f"--history {history}: the history records reports; give -o REPORT_DIR as well")
    path = check_output(history, "json", option="--history")
    if path.exists():
        load(path)
    return path


def file_digest(path: str | os.PathLike) -> str:
    """SHA-256 of a file's bytes (hex)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def measurement_digest(measurement: "measurement_io.Measurement") -> str:
    """SHA-256 of a measurement's content: arm, time base [s], and each channel's name, unit, role and values.

    The values enter as little-endian float64 bytes: the HDF5 and CSV writers
    round-trip them exactly (CSV with 17 significant digits), so the two copies
    of one measurement have one digest; descriptions and noise levels do not enter.
    """
    h = hashlib.sha256()
    h.update(measurement.arm.encode())
    h.update(np.ascontiguousarray(measurement.time, dtype="<f8").tobytes())
    for name in sorted(measurement.channels):
        channel = measurement.channels[name]
        h.update(f"\0{name}\0{channel.unit}\0{channel.role}\0".encode())
        h.update(np.ascontiguousarray(channel.values, dtype="<f8").tobytes())
    return h.hexdigest()


def _measurement_key(data: dict, measurement_path: str | os.PathLike) -> str:
    """The content key of a measurement file; an older group keyed by the file's bytes is moved to it."""
    key = measurement_digest(measurement_io.read(measurement_path))
    legacy = file_digest(measurement_path)
    groups = data["measurements"]
    if legacy in groups and key not in groups:
        groups[key] = groups.pop(legacy)
    return key


def model_digest(text: str, effects: list) -> str:
    """SHA-256 of a model file's text and of the effects applied to it."""
    payload = json.dumps({"text": text, "effects": effects}, sort_keys=True, default=float)
    return hashlib.sha256(payload.encode()).hexdigest()


def load(path: str | os.PathLike) -> dict:
    """Read an archive (an empty one when the file does not exist).

    Raises
    ------
    FlexsimError
        The file is not a flexsim comparison history.
    """
    path = Path(path)
    if not path.exists():
        return {"format": FORMAT, "format_version": VERSION, "measurements": {}}
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise FlexsimError(f"{path}: not a comparison history ({exc}); move it away or delete it") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise FlexsimError(f"{path}: not a comparison history (format is not {FORMAT!r}); move it away or delete it")
    if data.get("format_version") != VERSION:
        raise FlexsimError(f"{path}: comparison history version {data.get('format_version')!r} is not known "
                           f"(this flexsim reads {VERSION})")
    data.setdefault("measurements", {})
    return data


def _write(path: Path, data: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.name}.tmp{os.getpid()}")
    try:
        tmp.write_text(json.dumps(data, indent=1, default=float) + "\n", encoding="utf-8")
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def entry_of(comparison, model_text: str, command: str, report: str = "") -> dict:
    """A history entry of a :class:`flexsim.judge.compare.Comparison`."""
    effects = [{"name": e["name"], **e.get("options", {}), **e.get("parameters", {})} for e in comparison.effects]
    return {
        "model": comparison.model_name,
        "model_path": comparison.model_path,
        "model_digest": model_digest(model_text, effects),
        "effects": effects,
        "errors": {name: {"error": c.error, "error_noise": c.error_noise} for name, c in comparison.channels.items()},
        "error": comparison.error,
        "error_noise": comparison.error_noise,
        "matches_noise": comparison.matches,
        "command": command,
        "report": report,
        "time": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
    }


def record(path: str | os.PathLike, measurement_path: str | os.PathLike, entry: dict) -> list[dict]:
    """Add (or update) ``entry`` for the measurement in the archive at ``path``; return its entries, in version order."""
    path = Path(path)
    data = load(path)
    key = _measurement_key(data, measurement_path)
    group = data["measurements"].setdefault(key, {"measurement": str(measurement_path), "entries": []})
    group["measurement"] = str(measurement_path)
    entries = group["entries"]
    for old in entries:
        if old["model_digest"] == entry["model_digest"]:
            entry = {**entry, "version": old["version"]}
            entries[entries.index(old)] = entry
            break
    else:
        entry = {**entry, "version": 1 + max((e["version"] for e in entries), default=0)}
        entries.append(entry)
    entries.sort(key=lambda e: e["version"])
    _write(path, data)
    return list(entries)


def entries(path: str | os.PathLike, measurement_path: str | os.PathLike) -> list[dict]:
    """The entries of one measurement in the archive (empty when none)."""
    data = load(path)
    group = data["measurements"].get(_measurement_key(data, measurement_path))
    return list(group["entries"]) if group else []


def markdown(entries: list[dict]) -> str:
    """The history as a Markdown table."""
    channels = sorted({c for e in entries for c in e["errors"]})
    head = "| version | model | effects | " + " | ".join(f"{c} [x noise]" for c in channels) + " | mean rel. error |"
    rows = [head, "|" + "---|" * (4 + len(channels))]
    for e in entries:
        effects = "; ".join(", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in x.items())
                            for x in e["effects"]) or "none"
        vals = " | ".join(f"{e['errors'].get(c, {}).get('error_noise', float('nan')):.3g}" for c in channels)
        rows.append(f"| {e['version']} | {e['model']} | {effects} | {vals} | {e['error']:.3g} |")
    return "\n".join(rows)
