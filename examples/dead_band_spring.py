"""A user's nonlinear effect, worked through: a torsional spring with a dead band (lash) on the hub.

A cable or a spring that holds the hub through a slack coupling pulls it back
only once the hub has turned past the slack: the torque is zero inside the
gap |θ| <= δ and −k (|θ| − δ) sign θ outside. This is the dead-zone
characteristic of backlash (the "dead-zone model" of Nordin & Gutman,
"Controlling mechanical systems with backlash — a survey", Automatica 38 (2002)).
Such a force is not a matrix: it is a **nonlinear force**, solved for at every
point of a replay and at every Newton iteration of an integrator. Use it as
any effect::

    [[effects]]
    name = "hub_dead_band_spring"
    file = "../examples/dead_band_spring.py"
    stiffness = 0.5        # k [N m/rad]
    gap = 0.01             # half-gap δ [rad]

    flexsim diagnose models/liu2016.toml run.h5 --effects examples/dead_band_spring.py

The nonlinear-force contract (docs/effects.md, "Nonlinear forces"), as this
file meets it:

* ``apply`` appends an object to ``model.nonlinear_forces`` (the model is a
  frozen dataclass: ``dataclasses.replace``);
* the object is callable as ``f(t, q, v) -> (f, df/dq, df/dv)`` on all n2
  coordinates: f shape (n2,), the Jacobians shape (n2, n2) or None where zero
  (the Newmark integrators call this form);
* ``dofs``: the coordinates it acts on and reads, here the hub angle alone;
* ``local(t, q_d, v_d) -> (f_d, df_d/dq_d, df_d/dv_d)`` on those coordinates
  only: shapes (d,), (d, d), (d, d), None where zero (the exact replay solves
  for the force on these few coordinates by Newton's method, so the Jacobian
  must be the derivative of f_d: a test checks it by finite differences);
* ``scale``: a magnitude the force reaches in use [its unit]; the replay's
  step doubling compares changes of the force with max(scale, |f|);
* ``rate_scale``: for a force of the rate (friction, tanh(v/v_s)) the width
  v_s of its sign change, which the step doubling resolves; a force of the
  position alone, as this one, sets it to **None**, and the step doubling then
  judges the force values alone.

The characteristic is smoothed over a width s (an option) so that Newton's
method sees a continuous Jacobian:
dz(θ) = s [softplus((θ − δ)/s) − softplus((−θ − δ)/s)], which tends to the
dead zone as s → 0 and is exactly θ for δ = 0 (softplus(x) − softplus(−x) = x),
so with no gap the effect is the linear spring of ``examples/user_effect.py``.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from flexsim.model.effects import Effect, register_effect
from flexsim.registry import Parameter


def _softplus(x: np.ndarray) -> np.ndarray:
    """log(1 + e^x), without overflow."""
    return np.logaddexp(0.0, x)


def _sigmoid(x: np.ndarray) -> np.ndarray:
    """1 / (1 + e^−x) = d softplus / dx."""
    return 0.5 * (1.0 + np.tanh(0.5 * x))


class DeadBandTorque:
    """Torque −k dz(θ) on one coordinate (the module docstring); the nonlinear-force contract."""

    def __init__(self, dof: int, n2: int, stiffness: float, gap: float, smoothing: float) -> None:
        self.dof, self.n2 = int(dof), int(n2)
        self.stiffness, self.gap, self.smoothing = float(stiffness), float(gap), float(smoothing)
        #: coordinates the force acts on and reads
        self.dofs = (self.dof,)
        #: a magnitude the force reaches: the torque at twice the gap, k δ [N m] (k s with no gap)
        self.scale = self.stiffness * max(self.gap, self.smoothing)
        #: a force of the position alone: no rate to resolve
        self.rate_scale = None

    def dead_zone(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """dz(θ) [rad] and d dz/dθ [-]."""
        a, b = (theta - self.gap) / self.smoothing, (-theta - self.gap) / self.smoothing
        return self.smoothing * (_softplus(a) - _softplus(b)), _sigmoid(a) + _sigmoid(b)

    def local(self, t: float, q_d: np.ndarray, v_d: np.ndarray):
        """(f_d [N m], df_d/dq_d [N m/rad], None): shapes (1,), (1, 1); the force reads no rate."""
        z, dz = self.dead_zone(np.asarray(q_d, dtype=float))
        return -self.stiffness * z, np.atleast_2d(-self.stiffness * dz), None

    def __call__(self, t: float, q: np.ndarray, v: np.ndarray):
        f_d, dq_d, _ = self.local(t, q[[self.dof]], v[[self.dof]])
        f = np.zeros(self.n2)
        f[self.dof] = f_d[0]
        dq = np.zeros((self.n2, self.n2))
        dq[self.dof, self.dof] = dq_d[0, 0]
        return f, dq, None


@register_effect
class HubDeadBandSpring(Effect):
    """A torsional spring with a dead band between the hub and the ground: −k dz(θ), zero for |θ| <= δ.

    The dead-zone model of backlash (Nordin & Gutman 2002), smoothed
    over the width s (module docstring). Small hub motions inside the gap are
    free; larger ones are pulled back with the stiffness k.
    """

    name = "hub_dead_band_spring"
    title = "torsional spring with a dead band (lash) between the hub and the ground"
    parameters = (
        Parameter("stiffness", "N m/rad", "stiffness k outside the gap", 0.1, bounds=(1e-4, 1e3)),
        Parameter("gap", "rad", "half-gap δ: no torque for |θ| <= δ", 1e-2, bounds=(1e-6, 0.5)),
    )
    options = (
        Parameter("smoothing", "rad", "width s over which the dead zone's corners are rounded", 1e-4),
    )
    stage = 1  # mechanics
    signature = "hub angle free for small motions, pulled back beyond a threshold: amplitude-dependent stiffness"

    def apply(self, model, values, context):
        force = DeadBandTorque(int(model.info["theta_dof"]), model.n2, float(values["stiffness"]),
                               float(values["gap"]), float(values["smoothing"]))
        return replace(model, nonlinear_forces=tuple(model.nonlinear_forces) + (force,))
