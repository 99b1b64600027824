"""``flexsim export ARCHIVE -o FILE``: an archived run as a measurement file (HDF5 or CSV).

So that simulated runs can be treated as data: the file follows
``shared/formats/measurement.md`` and is read by ``flexsim.files.measurement.read``.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

from flexsim.files import archive, measurement
from flexsim.errors import ArchiveError, FlexsimError, located


def add_parser(sub) -> None:
    p = sub.add_parser("export", help="write an archived run as a measurement file (.h5 or .csv)")
    p.add_argument("archive", metavar="ARCHIVE", help="result archive (HDF5), e.g. results/step.h5")
    p.add_argument("-o", "--output", required=True, metavar="FILE",
                   help="measurement file to write: .h5/.hdf5 (HDF5) or .csv")
    p.add_argument("--noise-std", action="append", metavar="CHANNEL=VALUE", default=[],
                   help="record the sensor noise standard deviation of a channel [channel unit], "
                        "e.g. contact_force=0.01; the values are not changed")
    p.set_defaults(func=run)


def parse_noise(items: list[str]) -> dict[str, float]:
    """``["contact_force=0.01"]`` -> ``{"contact_force": 0.01}``; values finite and >= 0."""
    out: dict[str, float] = {}
    for item in items:
        name, sep, text = item.partition("=")
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not sep or not name.strip() or not (math.isfinite(value) and value >= 0.0):
            raise FlexsimError(f"--noise-std {item!r}: expected CHANNEL=VALUE with VALUE >= 0, e.g. contact_force=0.01")
        out[name.strip()] = value
    return out


def description(run: archive.Archive) -> str:
    """One-line description naming the run and how it was obtained."""
    meta = run.metadata
    commit = meta.get("git_commit") or "unknown commit"
    return (f"simulated by flexsim {meta.get('flexsim_version', '?')} ({commit}): run {run.name!r} "
            f"from archive {run.path.name}, created {meta.get('created', '?')}")


def scenario_initial_state(run: archive.Archive) -> str | None:
    """``[initial] state`` of the run's scenario text, or None when there is none to read."""
    try:
        state = tomllib.loads(str(run.metadata.get("scenario_text", ""))).get("initial", {}).get("state")
    except (tomllib.TOMLDecodeError, AttributeError):
        return None
    return state if isinstance(state, str) else None


def export(run: archive.Archive, output: str | Path, noise_std: dict[str, float] | None = None) -> measurement.Measurement:
    """Write the archived `run` as measurement file `output`; return what was written.

    ``initial_state`` and ``input_hold`` are taken from the run's metadata when
    it has them (``initial_state`` also from the ``[initial] state`` of its
    scenario text), else the format's defaults (``rest``, ``linear``).

    Raises
    ------
    ArchiveError
        If the run's arm has no measurement format.
    FlexsimError
        If a `noise_std` name is not an exported channel.
    MeasurementFormatError
        If a unit does not fit the format, or `output` has an unknown extension.
    """
    if run.arm not in measurement.ARM_CHANNELS:
        raise ArchiveError(located(
            run.path, "arm", f"{run.arm!r} has no measurement format; known arms: {', '.join(measurement.ARM_CHANNELS)}"
        ))
    exported = [name for name in run.channels if name in measurement.ARM_CHANNELS[run.arm]]
    for name in noise_std or {}:
        if name not in exported:
            raise FlexsimError(f"--noise-std {name}: not a channel of the exported measurement; it has {', '.join(exported)}")
    options = {key: run.metadata[key] for key in ("initial_state", "input_hold") if key in run.metadata}
    if "initial_state" not in options and (state := scenario_initial_state(run)) is not None:
        options["initial_state"] = state
    m = measurement.from_result(run.to_result(), run.arm, description=description(run), noise_std=noise_std, **options)
    measurement.write(m, output)
    return m


def run(args) -> int:
    source = archive.load(args.archive)
    m = export(source, args.output, parse_noise(args.noise_std))
    left_out = [name for name in source.channels if name not in m.channels]
    print(f"wrote {args.output} ({len(m.channels)} channels, {m.time.size} samples"
          + (f"; left out, not in the measurement format: {', '.join(left_out)})" if left_out else ")"))
    return 0
