"""Kelvin-Voigt material damping of the link."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from flexsim.model.form import Channel, Model
from flexsim.registry import Parameter
from flexsim.model.effects.registry import register_effect
from flexsim.model.effects.base import Effect, EffectContext, channel_rows, dense, with_info


@register_effect
class KelvinVoigtDamping(Effect):
    """Kelvin-Voigt (strain-rate) damping of the Euler-Bernoulli link.

    The link obeys ρ w_tt + EI (w_xxxx + c w_xxxxt) = 0: the bending moment is
    EI (w_xx + c w_xxt), elastic plus viscous. In finite elements this is the
    stiffness-proportional damping matrix c K_beam (Rayleigh damping without
    the mass term; Clough & Penzien, *Dynamics of Structures*, 1993, sec. 12-5),
    which gives the modal damping ratios ζ_n = c ω_n / 2, growing with frequency.

    Outputs: the contact force stays the pin reaction (elastic plus viscous
    shear: the full physical force). The root moment a strain gauge reads is
    the elastic part m_el = EI v_xx(0, t); the reaction on the hub is the total
    m = m_el + c m_el' (the Kelvin-Voigt law at the root section). So m_el
    obeys c m_el' = m − m_el, one first-order state driven by the total root
    moment (row θ of M_link a + K q + c K v), and the ``root_moment`` channel
    reads that state: exact, with no differentiation of shape functions
    (shared/data/README.md, "root_moment ... lags it").
    """

    name = "kelvin_voigt_damping"
    title = "Kelvin-Voigt material damping of the link"
    parameters = (
        Parameter("c", "s", "retardation time c of EI (w_xxxx + c w_xxxxt); modal damping ratio ζ_n = c ω_n / 2",
                  1e-3, bounds=(1e-7, 0.1), aliases=("coefficient",)),
    )
    stage = 1
    signature = "damping that grows in proportion to frequency (ζ_n = c ω_n / 2): resonant peaks too high, more so at high frequency"

    def apply(self, model: Model, values: dict, context: EffectContext) -> Model:
        c = float(values["c"])
        K_beam = dense(model.info["beam_stiffness"])
        theta = int(model.info["theta_dof"])
        C = dense(model.C) + c * K_beam
        beam_damping = dense(model.info["beam_damping"]) if "beam_damping" in model.info else np.zeros_like(K_beam)
        new = with_info(replace(model, C=C), beam_damping=beam_damping + c * K_beam)
        if "root_moment" not in new.channels:
            return new
        # total root moment = (the elastic reaction the channel reads) + the viscous part c K_beam[theta] v
        rows = channel_rows(new, "root_moment")
        rows["v"] = rows["v"] + c * K_beam[theta]
        n1 = new.n1
        A_rows = np.concatenate([rows["z"], [0.0]]) / c
        A_rows[-1] = -1.0 / c
        new = new.add_first_order_states(
            ["root_moment_elastic"], A_rows[None, :],
            A_zq=rows["q"][None, :] / c, A_zv=rows["v"][None, :] / c, A_za=rows["a"][None, :] / c,
            A_zmu=rows["mu"][None, :] / c, B_z=rows["r"][None, :] / c,
        )
        z = np.zeros(n1 + 1)
        z[-1] = 1.0
        old = new.channels["root_moment"]
        return new.with_channel(Channel(
            "root_moment", old.unit, z=z,
            doc="elastic root moment EI v_xx(0): c m_el' = (total root moment) - m_el (Kelvin-Voigt law at the root)",
        ))
