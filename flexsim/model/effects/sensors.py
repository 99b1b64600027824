"""Sensors: a calibration gain error of one channel."""

from __future__ import annotations

from dataclasses import replace

from flexsim.errors import PluginError
from flexsim.model.flexible.description import NonlinearTwoLink
from flexsim.model.form import Model
from flexsim.registry import Parameter
from flexsim.model.effects.registry import register_effect
from flexsim.model.effects.base import Effect, EffectContext


@register_effect
class SensorGain(Effect):
    """The recorded value of one channel is gain × its true value (a calibration error).

    Every row of the channel's output equation is multiplied by the gain; the
    arm is unchanged. Applied after every other effect (stage 3), so it scales
    what the sensor sees, whatever the model of the arm. On the nonlinear
    two-link model it is the channel's entry of ``sensor_gain``.
    """

    name = "sensor_gain"
    title = "calibration gain of one sensor"
    parameters = (Parameter("gain", "1", "recorded = gain × true value", 1.0, bounds=(0.2, 5.0)),)
    options = (Parameter("channel", "", "the channel the gain applies to (e.g. contact_force)", kind="text"),)
    arms = ("constrained_single_link", "two_link")
    stage = 3
    signature = "one channel's residual proportional to the channel itself, the others fit"

    def key(self, options: dict) -> str:
        return f"{self.name}[{options.get('channel')}]"

    def label(self, options: dict) -> str:
        return f"sensor_gain on {options.get('channel')}"

    def candidate_options(self, model: Model, outputs: list[str]) -> list[dict]:
        return [{"channel": name} for name in outputs if name in model.channels]

    def apply(self, model: Model, values: dict, context: EffectContext) -> Model:
        name = values.get("channel")
        if name not in model.channels:
            raise PluginError(f"{context.where}: sensor_gain channel {name!r} is not a channel of the model; "
                              f"channels: {sorted(model.channels)}")
        g = float(values["gain"])
        if isinstance(model, NonlinearTwoLink):
            return replace(model, sensor_gain={**model.sensor_gain, name: g})
        ch = model.channels[name]
        scaled = {key: (None if getattr(ch, key) is None else g * getattr(ch, key)) for key in ("q", "v", "a", "mu", "z", "r")}
        return model.with_channel(replace(ch, **scaled))
