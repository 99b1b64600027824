"""Recalibration of a nominal parameter: the arm rebuilt with a corrected value."""

from __future__ import annotations

from dataclasses import replace

from flexsim.errors import PluginError
from flexsim.model.form import Model
from flexsim.registry import Parameter
from flexsim.model.effects.registry import register_effect
from flexsim.model.effects.base import Effect, EffectContext, applied


class ParameterRecalibration(Effect):
    """A nominal parameter of the arm replaced by a recalibrated value.

    The experimenter's value (the model file's, or the measurement's
    ``parameters``) is off; the arm is assembled again with ``value`` on the
    same mesh. Applied first (stage 0), since the other effects act on the
    assembled arm. Bounds: 1/4 to 4 times the nominal value.
    """

    #: dotted parameter name (measurement.md)
    parameter: str = ""
    #: (lo, hi) as factors of the nominal value
    relative_bounds = (0.25, 4.0)
    stage = 0

    def defaults(self, model: Model) -> dict[str, float]:
        return {"value": float(model.params[self.parameter])}

    def bounds(self, model: Model) -> dict[str, tuple[float, float]]:
        nominal = float(model.params[self.parameter])
        return {"value": (self.relative_bounds[0] * nominal, self.relative_bounds[1] * nominal)}

    def apply(self, model: Model, values: dict, context: EffectContext) -> Model:
        others = [e["name"] for e in applied(model) if e.get("stage", 1) != 0]
        if others:
            raise PluginError(f"{context.where}: {self.name} rebuilds the arm, so it must come before {others}")
        params = dict(model.params)
        params[self.parameter] = float(values["value"])
        new = context.rebuild(model, params)
        info = dict(new.info)
        info["effects"] = applied(model)
        return replace(new, info=info)


def _recalibration(parameter: str, unit: str, meaning: str, signature: str) -> type:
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
