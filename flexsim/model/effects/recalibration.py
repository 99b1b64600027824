"""Recalibration of a nominal parameter: the arm rebuilt with a corrected value."""

from __future__ import annotations

from dataclasses import replace

from flexsim.errors import PluginError
from flexsim.model.flexible.description import NonlinearTwoLink
from flexsim.model.form import Model
from flexsim.registry import Parameter
from flexsim.model.effects.registry import register_effect
from flexsim.model.effects.base import Effect, EffectContext, applied


class ParameterRecalibration(Effect):
    """A nominal parameter of the arm replaced by a recalibrated value.

    The experimenter's value (the model file's, or the measurement's
    ``parameters``) is off; the arm is assembled again with ``value`` on the
    same mesh. Applied first (stage 0), since the other effects act on the
    assembled arm. Bounds: 1/4 to 4 times the nominal value; a nominal value of
    zero (a mass or an inertia the model file leaves out) ranges from 1e-4 to 1
    times its scale (:meth:`zero_scale`). On the nonlinear two-link model the
    parameter is set in ``params`` (the equations are built from them when it
    is replayed).
    """

    #: dotted parameter name (measurement.md)
    parameter: str = ""
    #: (lo, hi) as factors of the nominal value
    relative_bounds = (0.25, 4.0)
    stage = 0

    def zero_scale(self, model: Model) -> float:
        """The scale of a parameter whose nominal value is 0: the tip masses' sum [kg] for a mass, that
        mass at a tenth of link 1's length [kg m²] for an inertia."""
        p = model.params
        mass = sum(float(p.get(f"tip{n}.mass", 0.0)) for n in (1, 2)) or 1.0
        if self.parameter.endswith(".inertia"):
            return mass * (0.1 * float(p.get("link1.length", 1.0))) ** 2
        return mass

    def defaults(self, model: Model) -> dict[str, float]:
        nominal = float(model.params[self.parameter])
        return {"value": nominal if nominal else 1e-2 * self.zero_scale(model)}

    def bounds(self, model: Model) -> dict[str, tuple[float, float]]:
        nominal = float(model.params[self.parameter])
        if not nominal:
            return {"value": (1e-4 * self.zero_scale(model), self.zero_scale(model))}
        return {"value": (self.relative_bounds[0] * nominal, self.relative_bounds[1] * nominal)}

    def apply(self, model: Model, values: dict, context: EffectContext) -> Model:
        others = [e["name"] for e in applied(model) if e.get("stage", 1) != 0]
        if others:
            raise PluginError(f"{context.where}: {self.name} rebuilds the arm, so it must come before {others}")
        params = dict(model.params)
        params[self.parameter] = float(values["value"])
        if isinstance(model, NonlinearTwoLink):
            return replace(model, params=params)
        new = context.rebuild(model, params)
        info = dict(new.info)
        info["effects"] = applied(model)
        return replace(new, info=info)


def _recalibration(parameter: str, unit: str, meaning: str, signature: str,
                   arms: tuple[str, ...] = ("constrained_single_link",)) -> type:
    doc = (f"Recalibrated {meaning} ``{parameter}`` [{unit}].\n\n" + ParameterRecalibration.__doc__)
    return register_effect(type(
        "Recalibrate_" + parameter.replace(".", "_"),
        (ParameterRecalibration,),
        {
            "__doc__": doc,
            "__module__": __name__,
            "name": f"parameter:{parameter}",
            "parameter": parameter,
            "title": f"recalibrated {meaning}",
            "parameters": (Parameter("value", unit, f"recalibrated {parameter} [{unit}] (nominal: the model file's value)",
                                     None),),
            "signature": signature,
            "arms": arms,
        },
    ))


RecalibrateHubInertia = _recalibration(
    "hub.inertia", "kg m^2", "hub inertia I_h",
    "frequencies shifted most for the modes with hub motion; statics unchanged")
RecalibrateEI = _recalibration(
    "link.EI", "N m^2", "flexural rigidity EI",
    "all natural frequencies scaled by about sqrt(EI), and the static angle per torque by 1/EI")
RecalibrateMassPerLength = _recalibration(
    "link.mass_per_length", "kg/m", "link mass per length ρ",
    "natural frequencies scaled by about 1/sqrt(ρ), statics unchanged")


#: the two-link arm's recalibrations (``parameter:<name>``, the names of shared/formats/measurement.md)
TWO_LINK = tuple(
    _recalibration(name, unit, meaning, signature, arms=("two_link",))
    for name, unit, meaning, signature in (
        ("tip1.mass", "kg", "tip-1 body mass m_t1",
         "frequencies of the modes that move the elbow shifted, joint-1 torque per acceleration changed"),
        ("tip2.mass", "kg", "payload mass m_t2",
         "the lowest frequencies shifted (the payload dominates them), root moments scaled"),
        ("tip1.inertia", "kg m^2", "tip-1 body inertia J_t1",
         "frequencies of the modes that turn the link-1 tip shifted"),
        ("tip2.inertia", "kg m^2", "payload inertia J_t2",
         "frequencies of the modes that turn the payload shifted"),
        ("rotor1.inertia", "kg m^2", "rotor-1 inertia J_r1",
         "root moment 1 = τ1 − J_r1 θ1'' off at high acceleration; joint-1 modes shifted"),
        ("rotor2.inertia", "kg m^2", "rotor-2 inertia J_r2",
         "root moment 2 = τ2 − J_r2 α2'' off at high acceleration; joint-2 modes shifted"),
        ("rotor2.mass", "kg", "rotor-2 mass m_r2 (at the tip of link 1)",
         "as a heavier link-1 tip body: elbow modes and joint-1 torque"),
        ("link1.mass", "kg", "link-1 mass m_l1",
         "frequencies of the link-1 modes scaled by about 1/sqrt(m_l1)"),
        ("link2.mass", "kg", "link-2 mass m_l2",
         "frequencies of the link-2 modes scaled by about 1/sqrt(m_l2)"),
        ("link1.EI", "N m^2", "link-1 flexural rigidity (EI)_1",
         "frequencies of the modes bending link 1 scaled by about sqrt(EI_1), root moment 1 static part unchanged"),
        ("link2.EI", "N m^2", "link-2 flexural rigidity (EI)_2",
         "frequencies of the modes bending link 2 scaled by about sqrt(EI_2)"),
    )
)
