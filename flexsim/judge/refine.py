"""A replay on a mesh fine enough: doubling it changes no output by more than a tolerance in units of the noise.

The exact replay (``flexsim.simulate.replay``) leaves one discretization,
the mesh: :func:`converged_replay` doubles it until the replay differs from
the replay on the doubled mesh by at most ``tolerance`` (RMS, in units of
each channel's noise_std), and for a nonlinear model checks the sub-steps
too (twice as many, a quarter of the tolerance). The nonlinear two-link arm
(:class:`flexsim.model.flexible.description.NonlinearTwoLink`, time-stepped) is
refined the same way, its component modes growing with the mesh (the builder
decides how: ``flexsim.judge.large_motion.modes_for``), and its time step is
checked too: the step is halved (at most :data:`MAX_STEP_HALVINGS` times) until
half of it changes no output by more than the tolerance.
Compare and diagnose judge a model by a replay checked this way.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Callable, Sequence

import numpy as np

from flexsim.judge.residuals import channel_scales, rms
from flexsim.model.flexible.description import NonlinearTwoLink
from flexsim.model.form import Model
from flexsim.result import Result
from flexsim.simulate.nonlinear import DEFAULT_SUBSTEPS, DEFAULT_TOL
from flexsim.simulate.replay import replay


#: times the nonlinear two-link arm's step is halved at most (each halving doubles the replay's cost)
MAX_STEP_HALVINGS = 2


@dataclass
class Convergence:
    """How far the replay is from converged, in units of each channel's noise.

    Attributes
    ----------
    elements
        Mesh used for the replay.
    reference_elements
        Mesh it was checked against (twice ``elements``; half of it when the finest mesh allowed was kept).
    difference
        Channel -> RMS(y_N − y_ref) / scale, with scale the noise_std (or, without it, the noise
        estimated from the residual's second differences).
    scale
        ``"noise_std"`` or ``"estimated noise"`` per channel.
    substeps, reference_substeps, substep_difference
        For nonlinear models: the most sub-steps per sample used and checked against (twice as many,
        a quarter of the tolerance), and the channel differences between the two.
    modes, reference_modes
        For the nonlinear two-link arm: component modes per link of the replay and of its reference.
    step, reference_step, step_difference
        For the nonlinear two-link arm: the integrator step [s], half of it, and the channel differences
        between the two replays.
    history
        (elements, max difference to twice as many) of every level tried.
    converged
        True when every difference is within the tolerance.
    tolerance
        The tolerance, in the same units.
    """

    elements: int
    reference_elements: int
    difference: dict[str, float]
    scale: dict[str, str]
    tolerance: float
    converged: bool
    history: list = field(default_factory=list)
    substeps: int | None = None
    reference_substeps: int | None = None
    substep_difference: dict[str, float] = field(default_factory=dict)
    modes: int | None = None
    reference_modes: int | None = None
    step: float | None = None
    reference_step: float | None = None
    step_difference: dict[str, float] = field(default_factory=dict)

    @property
    def worst(self) -> float:
        """Largest difference over channels (mesh and, when nonlinear, substeps or the time step)."""
        values = (list(self.difference.values()) + list(self.substep_difference.values())
                  + list(self.step_difference.values()))
        return max(values) if values else 0.0

    def describe(self) -> str:
        """One sentence: the meshes compared, the largest difference, converged or not."""
        unit = "noise_std" if all(s == "noise_std" for s in self.scale.values()) else "noise_std (some estimated)"
        worst = max(self.difference, key=self.difference.get) if self.difference else "-"
        modes = f" ({self.modes} modes per link)" if self.modes else ""
        ref_modes = f" ({self.reference_modes} modes)" if self.reference_modes else ""
        text = (f"replay with {self.elements} elements{modes} differs from {self.reference_elements} elements"
                f"{ref_modes} by at most {max(self.difference.values(), default=0.0):.3g} {unit} ({worst})")
        if self.step:
            worst_step = max(self.step_difference.values()) if self.step_difference else 0.0
            text += f"; step {self.step:g} s differs from {self.reference_step:g} s by {worst_step:.3g}"
        if self.substeps:
            worst_sub = max(self.substep_difference.values()) if self.substep_difference else 0.0
            text += (f"; nonlinear part: {self.substeps} substeps per sample differ from {self.reference_substeps} "
                     f"by {worst_sub:.3g}")
        text += "; converged" if self.converged else f"; NOT converged to {self.tolerance:g}"
        return text


def converged_replay(
    build: Callable[[int], Model],
    measurement,
    elements: int,
    outputs: Sequence[str] | None = None,
    tolerance: float = 0.1,
    max_elements: int = 128,
    refine: bool = True,
    substeps: int | None = None,
    progress: Callable[[str], None] | None = None,
) -> tuple[Result, Convergence, Model]:
    """Replay on a mesh fine enough that doubling it changes no output by more than ``tolerance`` noise_std.

    Starting from ``elements``, the mesh is doubled while the replay differs
    from the replay on the doubled mesh by more than ``tolerance`` (RMS, in
    units of each channel's noise_std) and ``refine`` is True, up to
    ``max_elements``. For a nonlinear model the sub-steps are checked too
    (``substeps`` against twice as many, with a quarter of the tolerance).

    Returns
    -------
    (replay, convergence, model)
        The replay on the first mesh that passed the check (or, not
        converged, the finest tried; with ``refine`` False, the given one),
        its convergence record, and the model it was computed with.
    """
    outputs = list(outputs) if outputs is not None else None
    n = int(elements)
    model = build(n)
    if outputs is None:
        outputs = [name for name in measurement.outputs if name in model.channels and name not in model.inputs]
    rep = replay(model, measurement, outputs, substeps)
    scale, kind = channel_scales(measurement, outputs, rep.channels)
    history = []
    while True:
        fine_model = build(2 * n)
        fine = replay(fine_model, measurement, outputs, substeps)
        diff = {name: rms(rep.channels[name] - fine.channels[name]) / scale[name] for name in outputs}
        history.append((n, max(diff.values()) if diff else 0.0))
        if progress:
            progress(f"mesh {n} vs {2 * n} elements: max difference {history[-1][1]:.3g} noise_std")
        ok = history[-1][1] <= tolerance
        if ok or not refine or 2 * n >= max_elements:
            break
        n, model, rep = 2 * n, fine_model, fine
    reference = 2 * n
    if not ok and refine:
        # the finest mesh tried is kept; its error is below the difference to the one before
        n, reference, model, rep = 2 * n, n, fine_model, fine
    conv = Convergence(elements=n, reference_elements=reference, difference=diff, scale=kind, tolerance=tolerance,
                       converged=ok, history=history)
    if isinstance(model, NonlinearTwoLink):
        conv.modes, conv.reference_modes = model.modes, (fine_model if reference > n else build(reference)).modes
        h = float(model.step or np.median(np.diff(measurement.time)))
        for halving in range(MAX_STEP_HALVINGS + 1):
            halved_model = replace(model, step=h / 2)
            halved = replay(halved_model, measurement, outputs)
            conv.step, conv.reference_step = h, h / 2
            conv.step_difference = {name: rms(rep.channels[name] - halved.channels[name]) / scale[name]
                                    for name in outputs}
            worst = max(conv.step_difference.values())
            if progress:
                progress(f"step {h:g} vs {h / 2:g} s: max difference {worst:.3g} noise_std")
            if worst <= tolerance or not refine or halving == MAX_STEP_HALVINGS:
                break
            model, rep, h = halved_model, halved, h / 2
        conv.converged = conv.converged and worst <= tolerance
    elif not model.is_linear:
        m = int(substeps or DEFAULT_SUBSTEPS)
        finer = replay(model, measurement, outputs, 2 * m, tol=DEFAULT_TOL / 4)
        sdiff = {name: rms(rep.channels[name] - finer.channels[name]) / scale[name] for name in outputs}
        conv.substeps, conv.reference_substeps = m, 2 * m
        conv.substep_difference = sdiff
        conv.converged = conv.converged and max(sdiff.values()) <= tolerance
    return rep, conv, model
