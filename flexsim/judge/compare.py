"""Compare a model with a measurement: its converged replay beside the record, channel by channel.

For every output channel of the measurement the residual is judged against
the sensor noise (``flexsim.judge.residuals``: error in noise units, failing
time windows and frequency bands, whiteness), the model's modes are put
beside the modes identified from the data (``flexsim.judge.modes``), and the
replay's mesh convergence is recorded (``flexsim.judge.refine``). A
two-link record is replayed by the model its motion needs
(``flexsim.judge.large_motion``: linearized about the measured configuration,
or the nonlinear arm from estimated initial angles), and the comparison says
which.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np

from flexsim.errors import FlexsimError
from flexsim.judge.configuration import with_measured_configuration
from flexsim.files import modelfile
from flexsim.judge import large_motion
from flexsim.judge.modes import mode_table
from flexsim.judge.refine import Convergence, converged_replay
from flexsim.judge.residuals import NOISE_MATCH, ChannelComparison, channel_comparison
from flexsim.model.form import Model
from flexsim.pool import blas_threads
from flexsim.result import Result


#: finest mesh per link the nonlinear two-link replay is refined to (64 elements, 24 modes: minutes per replay)
NONLINEAR_MAX_ELEMENTS = 64


def finite_json(obj):
    """``obj`` with numpy scalars as Python numbers and NaN or infinite floats as None (strict JSON)."""
    if isinstance(obj, (np.floating, float)):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    if isinstance(obj, dict):
        return {k: finite_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [finite_json(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return finite_json(obj.tolist())
    return obj


@dataclass
class Comparison:
    """A model's replay beside a measurement, channel by channel.

    Attributes
    ----------
    model_name, model_path, effects
        The model compared (``effects``: declarations applied, as in ``Model.info``).
    measurement_path
        The measurement file.
    time
        Sample times [s].
    channels
        Output channel -> :class:`ChannelComparison`.
    modes
        Mode table (:func:`mode_table`), possibly empty.
    convergence
        How the replay was checked (:class:`flexsim.judge.refine.Convergence`), or None.
    replay_method
        How the replay was computed.
    skipped
        Measured output channels the model has no counterpart for.
    large_motion
        Two-link records: the model choice and the initial angles (:meth:`flexsim.judge.large_motion.LargeMotion.to_dict`).
    """

    model_name: str
    model_path: str
    effects: list
    measurement_path: str
    time: np.ndarray
    channels: dict[str, ChannelComparison]
    modes: list[dict] = field(default_factory=list)
    convergence: Convergence | None = None
    replay_method: dict = field(default_factory=dict)
    skipped: list[str] = field(default_factory=list)
    large_motion: dict = field(default_factory=dict)

    @property
    def error(self) -> float:
        """RMS(e)/RMS(measured) averaged over the output channels."""
        return float(np.mean([c.error for c in self.channels.values()]))

    @property
    def error_noise(self) -> float:
        """RMS(e)/σ averaged over the output channels."""
        return float(np.mean([c.error_noise for c in self.channels.values()]))

    @property
    def matches(self) -> bool:
        """Every channel within :data:`NOISE_MATCH` of its noise."""
        return all(c.matches for c in self.channels.values())

    def verdict(self) -> str:
        """One line: matches the noise, or where it fails."""
        if self.matches:
            return (f"the model matches the measurement to the noise in every channel "
                    f"(RMS residual <= {NOISE_MATCH} noise_std)")
        worst = sorted(self.channels.values(), key=lambda c: -c.error_noise)
        parts = ", ".join(f"{c.name} {c.error_noise:.3g} x noise" for c in worst if not c.matches)
        return f"the model does not match the measurement: {parts}"

    def to_dict(self) -> dict:
        """Every number of the comparison (strict JSON: non-finite values are None)."""
        conv = None
        if self.convergence is not None:
            c = self.convergence
            conv = {"elements": c.elements, "reference_elements": c.reference_elements,
                    "difference_noise": c.difference, "substeps": c.substeps,
                    "substep_difference_noise": c.substep_difference or None,
                    "tolerance_noise": c.tolerance, "converged": c.converged, "history": c.history}
        return finite_json({
            "model": self.model_name,
            "model_path": self.model_path,
            "effects": [{"name": e["name"], **e.get("options", {}), **e.get("parameters", {})} for e in self.effects],
            "measurement": self.measurement_path,
            "verdict": self.verdict(),
            "matches_noise": self.matches,
            "error": self.error,
            "error_noise": self.error_noise,
            "channels": {name: c.to_dict() for name, c in self.channels.items()},
            "modes": self.modes,
            "replay": {**self.replay_method, "convergence": conv},
            "skipped_channels": self.skipped,
            **({"two_link": self.large_motion} if self.large_motion else {}),
        })


def compared_outputs(model: Model, measurement) -> tuple[list[str], list[str]]:
    """(outputs the model can replay, measured outputs it has no channel for).

    A model input recorded as an output (the torque of a closed-loop run) drives the replay and is
    not compared.
    """
    outputs = [name for name in measurement.outputs if name in model.channels and name not in model.inputs]
    skipped = [name for name in measurement.outputs if name not in model.channels]
    if not outputs:
        raise FlexsimError(f"{measurement.source or 'measurement'}: none of its output channels "
                           f"{measurement.outputs} is a channel of the model ({sorted(model.channels)})")
    return outputs, skipped


def check_compatible(model: Model, measurement, where: str = "") -> None:
    """Raise FlexsimError if the measurement is of another arm or lacks the model's inputs."""
    source = measurement.source or "measurement"
    if measurement.arm != model.arm:
        raise FlexsimError(f"{source}: arm {measurement.arm!r} does not match the model's arm {model.arm!r}"
                           f"{f' ({where})' if where else ''}")
    missing = [name for name in model.inputs if name not in measurement.channels]
    if missing:
        raise FlexsimError(f"{source}: the model's input {missing[0]!r} is not an input channel of the measurement; "
                           f"it has {list(measurement.channels)}")
    if not [name for name in measurement.outputs if name not in model.inputs]:
        raise FlexsimError(f"{source}: no output channels to compare")


def compare(model: Model, measurement, replayed: Result, convergence: Convergence | None = None,
            model_name: str = "model", model_path: str = "", modes: bool = True,
            replay_modes: bool = True, progress: Callable[[str], None] | None = None) -> Comparison:
    """Metrics of a replay (:func:`flexsim.simulate.replay.replay`) against the measurement (module docstring).

    ``modes`` identifies natural frequencies and damping ratios from the data (a few seconds);
    ``replay_modes`` also from the replay, by the same fit (it shows the identification's own bias).
    """
    outputs, skipped = compared_outputs(model, measurement)
    time = np.asarray(measurement.time)
    channels = {}
    for name in outputs:
        ch = measurement.channels[name]
        channels[name] = channel_comparison(name, ch.unit, time, ch.values, replayed.channels[name], ch.noise_std)
    table = []
    if modes and isinstance(model, Model):  # the nonlinear arm has no modes of its own to set beside the data's
        with blas_threads(1):
            try:
                table = mode_table(model, measurement, outputs,
                                   {n: replayed.channels[n] for n in outputs} if replay_modes else None,
                                   {n: c.noise_std for n, c in channels.items()}, progress=progress)
            except (np.linalg.LinAlgError, ValueError, FloatingPointError):
                table = []
    return Comparison(model_name=model_name, model_path=model_path, effects=list(model.info.get("effects", [])),
                      measurement_path=str(measurement.source or ""), time=time, channels=channels, modes=table,
                      convergence=convergence, replay_method=dict(replayed.metadata.get("method", {})), skipped=skipped)


def compare_spec(spec, measurement, refine: bool = True, tolerance: float = 0.1, max_elements: int = 128,
                 modes: bool = True, progress: Callable[[str], None] | None = None, two_link_model: str = "auto",
                 initial_angles=None) -> tuple[Comparison, Model]:
    """Build the model of a model file, replay the measurement on a converged mesh, compare.

    Parameters
    ----------
    spec
        A :class:`flexsim.files.modelfile.ModelSpec`.
    measurement
        A :class:`flexsim.files.measurement.Measurement`.
    refine
        Double the mesh until the replay changes by less than ``tolerance`` noise_std (else only check).
    two_link_model, initial_angles
        Two-link records: ``"auto"`` (from the motion), ``"linear"`` or ``"nonlinear"``; the joint angles at
        t = 0 [rad] when known (else stated in the description, or estimated): ``flexsim.judge.large_motion``.
    """
    large = large_motion.prepare(spec, measurement, two_link_model, initial_angles, progress=progress)
    if large is not None and large.nonlinear:
        return _compare_nonlinear(large, measurement, refine, tolerance, max_elements, progress)
    spec, note = with_measured_configuration(spec, measurement)
    if note and progress is not None:
        progress(note)

    def build(n: int) -> Model:
        return modelfile.build(replace(spec, elements=int(n)))

    first = build(spec.elements)
    check_compatible(first, measurement, spec.path or spec.name)
    outputs, _ = compared_outputs(first, measurement)
    with blas_threads(1):
        replayed, conv, model = converged_replay(build, measurement, spec.elements, outputs, tolerance=tolerance,
                                                 max_elements=max_elements, refine=refine, progress=progress)
    comparison = compare(model, measurement, replayed, conv, spec.name, spec.path or "", modes=modes,
                         progress=progress)
    if large is not None:
        comparison.large_motion = large.to_dict()
    return comparison, model


def _compare_nonlinear(large, measurement, refine, tolerance, max_elements, progress):
    """compare_spec for a two-link record replayed by the nonlinear arm (``flexsim.judge.large_motion``)."""
    spec = large.spec
    first = large.build(spec.elements)
    check_compatible(first, measurement, spec.path or spec.name)
    outputs, _ = compared_outputs(first, measurement)
    with blas_threads(1):
        replayed, conv, model = converged_replay(large.build, measurement, spec.elements, outputs,
                                                 tolerance=tolerance, max_elements=min(max_elements, NONLINEAR_MAX_ELEMENTS),
                                                 refine=refine, progress=progress)
    comparison = compare(model, measurement, replayed, conv, spec.name, spec.path or "", modes=False)
    comparison.large_motion = large.to_dict()
    return comparison, model
