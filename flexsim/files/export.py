"""An archived run as a measurement file (HDF5 or CSV), so that simulated runs can be treated as data.

The file follows ``shared/formats/measurement.md`` and is read by
:func:`flexsim.files.measurement.read`.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

from flexsim.errors import ArchiveError, FlexsimError, located
from flexsim.files import archive, measurement

__all__ = ["description", "export", "scenario_initial_state"]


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
