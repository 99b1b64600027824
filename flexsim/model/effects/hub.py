"""Friction in the hub bearing: viscous and (regularized) Coulomb."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from flexsim.model.form import Model
from flexsim.registry import Parameter
from flexsim.model.effects.registry import register_effect
from flexsim.model.effects.base import Effect, EffectContext, dense


@register_effect
class HubViscousFriction(Effect):
    """Viscous friction torque −b θ' in the hub bearing.

    Adds b to the damping matrix on the hub-angle DOF (the hub equation
    I_h θ'' + b θ' + (link reaction) = τ). The root moment, read as the link's
    reaction on the hub, is unchanged by it. Its modal damping is largest for
    the modes with most hub motion (the low ones).
    """

    name = "hub_viscous_friction"
    title = "viscous friction in the hub bearing"
    parameters = (
        Parameter("b", "N m s/rad", "viscous friction coefficient b: friction torque −b θ'", 1e-3, bounds=(1e-7, 10.0),
                  aliases=("coefficient",)),
    )
    stage = 1
    signature = "damping of the modes with hub motion (the low ones), not growing with frequency"

    def apply(self, model: Model, values: dict, context: EffectContext) -> Model:
        theta = int(model.info["theta_dof"])
        C = dense(model.C)
        C[theta, theta] += float(values["b"])
        return replace(model, C=C)


class CoulombTorque:
    """Regularized Coulomb friction torque −T_c tanh(θ'/v_s) on one DOF.

    Callable as the model's nonlinear force f_nl(t, q, v) -> (f, df/dq, df/dv)
    and, on its own DOF, as ``local(t, q_d, v_d)`` (the exact replay uses that).
    """

    #: the replay steps this law compiled (:mod:`flexsim.simulate.nonlinear_kernel`: −T tanh(v/v_s), no time)
    compiled_law = "tanh"

    def __init__(self, dof: int, n2: int, torque: float, smoothing: float) -> None:
        self.dof = int(dof)
        self.n2 = int(n2)
        self.torque = float(torque)
        self.smoothing = float(smoothing)
        #: coordinates the force acts on and reads
        self.dofs = (self.dof,)
        #: largest magnitude of the force (the replay's scale for its changes)
        self.scale = self.torque
        #: width of the rate over which the force changes sign (the replay's scale for rate errors)
        self.rate_scale = self.smoothing

    def rate_force(self, t: float, v: float) -> tuple[float, float]:
        """(f, df/dv) at hub rate v, as Python floats (the replay's scalar fast path)."""
        x = v / self.smoothing
        if abs(x) > 40.0:
            return (-self.torque if x > 0 else self.torque), 0.0
        th = math.tanh(x)
        return -self.torque * th, -self.torque / self.smoothing * (1.0 - th * th)

    def local(self, t: float, q_d: np.ndarray, v_d: np.ndarray):
        x = v_d / self.smoothing
        f = -self.torque * np.tanh(x)
        dv = -self.torque / self.smoothing / np.cosh(np.clip(x, -350, 350)) ** 2
        return f, None, np.atleast_2d(dv)

    def __call__(self, t: float, q: np.ndarray, v: np.ndarray):
        f_d, _, dv_d = self.local(t, q[[self.dof]], v[[self.dof]])
        f = np.zeros(self.n2)
        f[self.dof] = f_d[0]
        dv = np.zeros((self.n2, self.n2))
        dv[self.dof, self.dof] = dv_d[0, 0]
        return f, None, dv


@register_effect
class HubCoulombFriction(Effect):
    """Coulomb (dry) friction torque in the hub bearing, smoothly regularized.

    The friction torque opposes the hub rate with constant magnitude T_c:
    −T_c sign(θ'). The sign is regularized as −T_c tanh(θ'/v_s), with the
    smoothing rate v_s an option (Andersson, Söderberg & Björklund, "Friction
    models for sliding dry, viscous and hydrodynamic lubricated contacts",
    Tribology Int. 40 (2007), sec. 2.1). The default v_s = 1e-4 rad/s is far
    below the hub rates of a run, so the law behaves as dry friction, its
    steep viscous core (slope T_c/v_s) standing for sticking: on the example's
    3 s input with T_c = 0.02 N m it differs from v_s = 1e-6 (ideal Coulomb) by
    0.35 noise_std in the hub angle, v_s = 1e-3 by 2.8. It is a nonlinear
    force: the replay solves for it at every point (``flexsim.simulate.replay``).
    """

    name = "hub_coulomb_friction"
    title = "Coulomb (dry) friction in the hub bearing, regularized with tanh"
    parameters = (
        Parameter("torque", "N m", "Coulomb friction torque T_c: friction torque −T_c tanh(θ'/v_s)", 1e-2,
                  bounds=(1e-6, 2.0), aliases=("T_c",)),
    )
    options = (
        Parameter("smoothing", "rad/s", "regularization rate v_s of tanh(θ'/v_s); refined by diagnose "
                  "for the winning fit when that lowers the error", 1e-4, fit_bounds=(1e-6, 0.1)),
    )
    stage = 1
    signature = "amplitude-dependent damping: small motions damped most, hub angle offsets after each reversal"

    def apply(self, model: Model, values: dict, context: EffectContext) -> Model:
        theta = int(model.info["theta_dof"])
        force = CoulombTorque(theta, model.n2, float(values["torque"]), float(values["smoothing"]))
        return replace(model, nonlinear_forces=tuple(model.nonlinear_forces) + (force,))
