"""The tip and the surface: a compliant contact instead of a rigid pin, and the tip's rotary inertia."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from flexsim.errors import PluginError
from flexsim.model.form import Model
from flexsim.registry import Parameter
from flexsim.model.effects.registry import register_effect
from flexsim.model.effects.base import Effect, EffectContext, dense, tip_slope_dof


@register_effect
class ContactCompliance(Effect):
    """The surface as a linear spring of stiffness k at the tip instead of a rigid pin.

    The pin constraint w(ℓ) = 0 with multiplier λ is replaced by a spring:
    λ = k w(ℓ) (the surface pushes back in proportion to the tip's
    penetration; λ > 0 while pressing, the sign of measurement.md). In the
    model form the constraint row G_j and its multiplier leave, and
    K ← K − k F_mu,j G_j; every channel or state that read λ reads k G_j q
    instead. The contact stays bilateral (the spring also pulls), as the pin
    it replaces. As k → ∞ the pinned arm is recovered.
    """

    name = "contact_compliance"
    title = "compliant surface: a spring at the tip instead of a rigid pin"
    parameters = (
        Parameter("stiffness", "N/m", "contact stiffness k: λ = k w(ℓ)", 1e4, bounds=(1.0, 1e9), aliases=("k",)),
    )
    stage = 1
    signature = "lower natural frequencies of the modes with tip shear, and a static contact force/angle ratio off"

    def apply(self, model: Model, values: dict, context: EffectContext) -> Model:
        k = float(values["stiffness"])
        names = list(model.constraint_names)
        if "contact" not in names:
            raise PluginError(f"{context.where}: contact_compliance needs the pinned contact constraint; "
                              f"the model's constraints are {names or 'none'} (declare it once)")
        j = names.index("contact")
        G, F_mu = model.block("G"), model.block("F_mu")
        g, fmu = G[j].copy(), F_mu[:, j].copy()
        keep = [i for i in range(model.m) if i != j]
        K = dense(model.K) - k * np.outer(fmu, g)
        channels = {}
        for name, ch in model.channels.items():
            if ch.mu is None or ch.mu[j] == 0.0:
                channels[name] = replace(ch, mu=None if ch.mu is None or not keep else ch.mu[keep])
                continue
            q = (np.zeros(model.n2) if ch.q is None else ch.q.copy()) + ch.mu[j] * k * g
            mu = ch.mu[keep] if keep else None
            channels[name] = replace(ch, q=q, mu=mu)
        changes = dict(K=K, G=G[keep], F_mu=F_mu[:, keep], channels=channels,
                       constraint_names=tuple(names[i] for i in keep))
        if model.A_zmu is not None:
            A_zmu = model.block("A_zmu")
            changes["A_zq"] = model.block("A_zq") + k * np.outer(A_zmu[:, j], g)
            changes["A_zmu"] = A_zmu[:, keep]
        info = dict(model.info)
        info["contact_stiffness"] = k
        changes["info"] = info
        return replace(model, **changes)


@register_effect
class TipRotaryInertia(Effect):
    """A rigid body at the tip with rotary inertia J about the tip (e.g. a contact probe).

    Adds J to the mass matrix on the slope DOF of the tip node (a lumped
    inertia, as ``flexsim.model.elements.point_inertia``); the pinned tip still
    rotates freely, so J lowers the frequencies of the modes with tip
    rotation. Its mass does not enter while the tip is pinned.
    """

    name = "tip_rotary_inertia"
    title = "rotary inertia of a body at the tip"
    parameters = (
        Parameter("inertia", "kg m^2", "rotary inertia J about the tip", 1e-3, bounds=(1e-8, 1.0), aliases=("J",)),
    )
    stage = 1
    signature = "lower natural frequencies of the modes with tip rotation (the higher ones), no static change"

    def apply(self, model: Model, values: dict, context: EffectContext) -> Model:
        i = tip_slope_dof(model)
        M = dense(model.M)
        M[i, i] += float(values["inertia"])
        return replace(model, M=M)
