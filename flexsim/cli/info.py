"""``flexsim info ARCHIVE``: how an archived run was obtained, and what it holds."""

from __future__ import annotations

import json
import textwrap

import numpy as np

from flexsim.cli.common import print_json
from flexsim.files import archive

#: Metadata entries printed in their own sections (the rest under "other metadata").
_SHOWN = set(archive.BOOKKEEPING) | set(archive.ROOT_METADATA) | {
    "solver", "stats", "wall_time", "command_line", "scenario_text", "model_text",
}


def add_parser(sub) -> None:
    p = sub.add_parser("info", help="provenance and content of a result archive")
    p.add_argument("archive", metavar="ARCHIVE", help="result archive (HDF5), e.g. results/step.h5")
    p.add_argument("--json", action="store_true", help="print JSON (metadata, parameters, channel summaries)")
    p.set_defaults(func=run)


def _value(value: object) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, (dict, list)):
        return json.dumps(value)
    return str(value)


def _table(items: dict, indent: str = "  ") -> list[str]:
    """``key  value`` lines, keys padded to one width."""
    if not items:
        return [f"{indent}(none)"]
    width = max(len(str(k)) for k in items)
    return [f"{indent}{str(k):<{width}}  {_value(v)}" for k, v in items.items()]


def _peak(values: np.ndarray) -> int:
    """Index of the sample of largest magnitude."""
    return int(np.argmax(np.abs(values)))


def channel_lines(run: archive.Archive) -> list[str]:
    """One line per channel: name, unit, role, final value and signed peak with its time."""
    if not run.channels:
        return ["  (none)"]
    width = max(len(n) for n in run.channels)
    units = {n: f"[{run.units.get(n, '')}]" for n in run.channels}
    uwidth = max(len(u) for u in units.values())
    lines = [f"  {'name':<{width}}  {'unit':<{uwidth}}  {'role':<6}  {'final':>12}  {'peak':>12}  {'at t [s]':>10}"]
    for name, values in run.channels.items():
        if values.size == 0:
            lines.append(f"  {name:<{width}}  {units[name]:<{uwidth}}  {run.roles.get(name, ''):<6}  (no samples)")
            continue
        k = _peak(values)
        lines.append(
            f"  {name:<{width}}  {units[name]:<{uwidth}}  {run.roles.get(name, ''):<6}  "
            f"{values[-1]:>12.5g}  {values[k]:>12.5g}  {run.time[k]:>10.5g}"
        )
    return lines


def _indented(text: str) -> list[str]:
    return textwrap.indent(text.rstrip("\n"), "    ").splitlines() or ["    (empty)"]


def describe(run: archive.Archive) -> str:
    """The text ``flexsim info`` prints for `run`."""
    meta = run.metadata
    status = "success" if run.success else "FAILED"
    span = f"t = {run.time[0]:.6g} ... {run.time[-1]:.6g} s" if run.time.size else "no samples"
    wall = meta.get("wall_time")
    lines = [f"archive    {run.path}"]
    lines += _table({
        "name": run.name,
        "arm": run.arm or "(not given)",
        "completed": "yes" if run.completed else "NO: the run that wrote it did not finish",
        "status": f"{status}: {run.message}" if run.message else status,
        "flexsim": meta.get("flexsim_version", "?"),
        "git commit": meta.get("git_commit") or "(not from a git checkout)",
        "created": meta.get("created", "?"),
        "wall time": "?" if wall is None else f"{wall:.4g} s",
        "platform": meta.get("platform", "?"),
        "command": meta.get("command_line", "(not recorded)"),
    }, indent="")
    lines += ["solver"] + _table(meta.get("solver") or {})
    lines += ["stats"] + _table(meta.get("stats") or {})
    lines += ["parameters"] + _table(run.params)
    lines += [f"channels ({run.time.size} samples, {span})"] + channel_lines(run)
    if run.fields:
        lines += ["fields"] + _table({
            name: f"shape {values.shape} " + (f"[{run.field_units[name]}]" if run.field_units.get(name) else "(units per column)")
            + (" with coordinates [m]" if name in run.field_coordinates else "")
            for name, values in run.fields.items()
        })
    other = {k: v for k, v in meta.items() if k not in _SHOWN}
    if other:
        lines += ["other metadata"] + _table(other)
    for key, label in (("scenario_text", "scenario"), ("model_text", "model")):
        if key in meta:
            lines += [label] + _indented(str(meta[key]))
    return "\n".join(lines)


def as_json(run: archive.Archive) -> dict:
    """What ``flexsim info --json`` prints: metadata, parameters and, per channel, unit, role, final and peak."""
    channels = {}
    for name, values in run.channels.items():
        k = _peak(values) if values.size else None
        channels[name] = {"unit": run.units.get(name, ""), "role": run.roles.get(name, ""),
                          "final": float(values[-1]) if values.size else None,
                          "peak": None if k is None else float(values[k]),
                          "peak_time": None if k is None else float(run.time[k])}
    return {"archive": str(run.path), "name": run.name, "arm": run.arm, "completed": run.completed,
            "success": run.success, "message": run.message, "samples": int(run.time.size),
            "parameters": run.params, "channels": channels, "metadata": run.metadata}


def run(args) -> int:
    loaded = archive.load(args.archive, allow_incomplete=True)
    if args.json:
        print_json(as_json(loaded))
        return 0
    print(describe(loaded))
    return 0
