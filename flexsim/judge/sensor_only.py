"""Is what the best set leaves a sensor-only effect? The set refitted without each output channel in turn.

A sensor the catalog cannot describe (a low-pass filter, an offset, a
nonlinear gauge on one channel) pulls the joint fit of the chosen set: its
parameters move to follow the wrong channel, and the error spreads over the
channels that were right (a 2 ms low-pass on the hub angle, fitted with
Kelvin-Voigt damping and an actuator lag, left the contact force at 17 noise
and the hub angle at 2). Refitting the set on the other channels alone tells
them apart: when every other channel then matches (within
:data:`flexsim.judge.verdict.LEFT` noise) and the excluded one does not, the
excluded sensor reads something the model, which explains the rest, does
not. One joint fit per channel, warm-started from the set's values, on the
whole record.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from flexsim.errors import FlexsimError, PluginError
from flexsim.judge.combine import JOINT_NFEV, Combination
from flexsim.judge.fit import FitFailure, Job, fit_parameters
from flexsim.judge.residuals import rms
from flexsim.judge.verdict import LEFT


@dataclass
class SensorOnly:
    """The channel off alone once the set is fitted to the others, and the per-channel errors [noise_std]."""

    channel: str
    errors: dict[str, float]
    parameters: list[dict]


def sensor_only(job: Job, problem, model0, members, tables) -> SensorOnly | None:
    """The channel whose exclusion lets the set ``members`` (at ``tables``) match every other channel, if any.

    Returns None for a record with one output, when no channel qualifies, or when a refit fails. Of several
    that qualify, the one left furthest off is returned. ``problem`` is the run's problem (all outputs).
    """
    if len(job.outputs) < 2 or job.large_motion is not None:
        return None
    comb = Combination(tuple(members))
    found = None
    for channel in job.outputs:
        others = [c for c in job.outputs if c != channel]
        without = replace(job, outputs=others).problem()
        try:
            values, _, _, _ = fit_parameters(without, comb, model0, [None], start=comb.join(tables), scan=False,
                                             max_nfev=JOINT_NFEV)
            R = problem.residual(comb, values)
        except (FitFailure, PluginError, FlexsimError, np.linalg.LinAlgError):
            continue
        errors = {c: float(rms(R[:, j])) for j, c in enumerate(job.outputs)}
        if not all(math.isfinite(v) for v in errors.values()):
            continue
        if errors[channel] > LEFT and all(errors[c] <= LEFT for c in others):
            if found is None or errors[channel] > found.errors[found.channel]:
                found = SensorOnly(channel, errors, comb.split(values))
    return found
