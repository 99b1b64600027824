"""The configuration a two-link model is linearized about, taken from a measurement when its file gives none."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from flexsim.files.modelfile import ModelSpec, build
from flexsim.simulate.replay import replay


def with_measured_configuration(spec: ModelSpec, measurement) -> tuple[ModelSpec, str]:
    """For a two-link spec without ``[configuration]``: linearize at the measurement's initial joint angles.

    Returns the spec and a sentence saying what was done ('' when nothing was).
    """
    if spec.arm != "two_link" or spec.configuration:
        return spec, ""
    names = ("joint_angle_1", "joint_angle_2")
    if not all(n in measurement.channels for n in names):
        return spec, ""
    # first guess: the first samples; then the offset that the replayed deviations leave on average
    # (one sample carries the sensor noise; the mean over the record does not)
    theta = {f"theta{i + 1}": float(measurement.channels[n].values[0]) for i, n in enumerate(names)}
    trial = replace(spec, configuration=theta)
    rep = replay(build(trial), measurement, outputs=list(names))
    for i, n in enumerate(names):
        theta[f"theta{i + 1}"] += float(np.mean(measurement.channels[n].values - rep.channels[n]))
    note = (f"linearized at the measured joint angles theta1 = {theta['theta1']:.6g} rad, "
            f"theta2 = {theta['theta2']:.6g} rad (the record's mean offset from the replayed deviations; "
            "no [configuration] in the model file)")
    return replace(spec, configuration=theta), note
