"""The CSV encoding of a measurement file (``shared/formats/measurement.md``)."""

from __future__ import annotations

import warnings
import re
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from flexsim.errors import MeasurementFormatError
from flexsim.files.measurement.data import (Channel, FORMAT, FORMAT_VERSION, Measurement, MeasurementWarning,
    _CSV_PREFIXES, _ROOT_KEYS, _SPEC, _as_float, _check_arm, _check_header, _choices, _did_you_mean, _fail)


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
