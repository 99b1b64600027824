"""Kelvin-Voigt material damping of the link."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from flexsim.errors import PluginError
from flexsim.model.flexible.description import NonlinearTwoLink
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

    Two-link arm: the option ``link`` puts the damping on link 1, link 2 or both
    alike (``"all"``, one c; the default); the damping matrix is blockdiag(0,
    c_1 K_ee1, c_2 K_ee2) and ``root_moment_n`` reads the elastic part EI κ(0):
    on the nonlinear model the clamp's reaction minus c_n EI κ'(0)
    (``flexsim.model.flexible.arm``), on the linear one the state of
    c m_el' = m − m_el driven by the reaction m, as for the single link.
    """

    name = "kelvin_voigt_damping"
    title = "Kelvin-Voigt material damping of the link"
    parameters = (
        Parameter("c", "s", "retardation time c of EI (w_xxxx + c w_xxxxt); modal damping ratio ζ_n = c ω_n / 2",
                  1e-3, bounds=(1e-7, 0.1), aliases=("coefficient",)),
    )
    options = (Parameter("link", "", "two-link arm: the link that is damped, \"1\", \"2\" or \"all\" (both alike, "
                         "one c; the default); the single link: not given", None, kind="text",
                         choices=("1", "2", "all")),)
    arms = ("constrained_single_link", "two_link")
    stage = 1
    signature = "damping that grows in proportion to frequency (ζ_n = c ω_n / 2): resonant peaks too high, more so at high frequency"

    def option_values(self, options: dict) -> dict:
        out = super().option_values(options)
        if out.get("link") is None:
            out.pop("link")  # the single link has one; the two-link arm's default is both alike
        return out

    def key(self, options: dict) -> str:
        link = options.get("link", "all")
        return self.name if link == "all" else f"{self.name}[link {link}]"

    def label(self, options: dict) -> str:
        link = options.get("link")
        return self.name if link is None else f"{self.name} of {'both links (one c)' if link == 'all' else 'link ' + link}"

    def candidate_options(self, model, outputs: list[str]) -> list[dict]:
        if model.arm != "two_link":
            return [{}]
        return [{"link": link} for link in ("1", "2", "all")]

    def _apply_linear_two_link(self, model: Model, c: float, link: str) -> Model:
        """The linear two-link model (small motion about θ̄): c_n K_ee,n added to C on each damped link, and
        root_moment_n, the clamp's reaction m (row θ_n of (M − rotor) a, the total moment EI (κ + c κ')),
        replaced by its elastic part m_el, the state of c m_el' = m − m_el, as for the single link."""
        links = (0, 1) if link == "all" else (int(link) - 1,)
        C, K = dense(model.C), dense(model.K)
        for i in links:
            dofs = np.asarray(model.info["link_dofs"][i])
            C[np.ix_(dofs, dofs)] += c * K[np.ix_(dofs, dofs)]
        new = replace(model, C=C)
        for i in links:
            name = f"root_moment_{i + 1}"
            if name not in new.channels:
                continue
            rows = channel_rows(new, name)
            n1 = new.n1
            A_rows = np.concatenate([rows["z"], [0.0]]) / c
            A_rows[-1] = -1.0 / c
            new = new.add_first_order_states(
                [f"{name}_elastic"], A_rows[None, :], A_zq=rows["q"][None, :] / c, A_zv=rows["v"][None, :] / c,
                A_za=rows["a"][None, :] / c, A_zmu=rows["mu"][None, :] / c, B_z=rows["r"][None, :] / c)
            z = np.zeros(n1 + 1)
            z[-1] = 1.0
            new = new.with_channel(Channel(
                name, new.channels[name].unit, z=z,
                doc=f"elastic root moment of link {i + 1}: c m_el' = (the clamp's reaction) − m_el (Kelvin-Voigt)"))
        return new

    def apply(self, model: Model, values: dict, context: EffectContext) -> Model:
        c = float(values["c"])
        link = values.get("link") or "all"
        if isinstance(model, NonlinearTwoLink):
            old = list(model.kelvin_voigt)
            for i in ((0, 1) if link == "all" else (int(link) - 1,)):
                if old[i]:
                    raise PluginError(f"{self.name}: link {i + 1} is already damped (c = {old[i]:g} s); declare it "
                                      f"for link 1, link 2 or both links, once")
                old[i] = c
            return replace(model, kelvin_voigt=tuple(old))
        if model.arm == "two_link":
            return self._apply_linear_two_link(model, c, link)
        if link != "all":
            raise PluginError(f"{self.name}: option link = {link!r} is for the two-link arm; the single link has one")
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
