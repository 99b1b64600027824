"""The actuator: a first-order lag between the commanded and the applied torque."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from flexsim.errors import PluginError
from flexsim.model.flexible.description import NonlinearTwoLink
from flexsim.model.form import Channel, Model
from flexsim.registry import Parameter
from flexsim.model.effects.registry import register_effect
from flexsim.model.effects.base import Effect, EffectContext


@register_effect
class ActuatorLag(Effect):
    """First-order lag T τ_a' + τ_a = τ between the commanded torque τ (the file's input) and the applied τ_a.

    The input column of ``hub_torque`` in B moves to a first-order state τ_a
    (F_z), driven by the command (B_z = 1/T, A_z = −1/T): the current loop and
    amplifier of a DC drive, whose electrical time constant L/R sets T
    (Franklin, Powell & Emami-Naeini, *Feedback Control of Dynamic Systems*,
    sec. 2.3). The ``hub_torque`` channel stays the command, as recorded;
    ``hub_torque_applied`` reads τ_a. Channels that read the input r directly
    keep reading the command. Initial state: τ_a = 0 at rest, τ_a = τ at
    equilibrium.

    Two-link arm: ``input`` is ``joint_torque_1``, ``joint_torque_2`` or
    ``"all"`` (every input alike, one T). On the nonlinear model the lag is
    exact: the lag of the piecewise-linear command has a closed form between
    samples, evaluated at the integrator's stage times
    (:func:`flexsim.simulate.two_link_nonlinear.lagged_inputs`); there τ_a = τ
    at t = 0 (the drive settled on its first command).
    """

    name = "actuator_lag"
    title = "first-order lag of the actuator torque"
    parameters = (
        Parameter("time_constant", "s", "time constant T of T τ_a' + τ_a = τ", 1e-3, bounds=(1e-6, 1.0),
                  aliases=("T", "tau")),
    )
    options = (Parameter("input", "", "the commanded input that lags (\"all\": every input alike, one T)",
                         "hub_torque", kind="text"),)
    arms = ("constrained_single_link", "two_link")
    stage = 2
    signature = "response delayed and attenuated more the higher the frequency (phase lag ωT), statics unchanged"

    def key(self, options: dict) -> str:
        return f"{self.name}[{self.option_values(options)['input']}]"

    def label(self, options: dict) -> str:
        name = self.option_values(options)["input"]
        if name == "all":
            return "actuator_lag on every input (one T)"
        return self.name if name == "hub_torque" else f"actuator_lag on {name}"

    def candidate_options(self, model: Model, outputs: list[str]) -> list[dict]:
        names = [{"input": name} for name in model.inputs]
        return names + [{"input": "all"}] if len(names) > 1 else names

    def apply(self, model: Model, values: dict, context: EffectContext) -> Model:
        T = float(values["time_constant"])
        name = values.get("input", "hub_torque")
        if isinstance(model, NonlinearTwoLink):
            if name != "all" and name not in model.inputs:
                raise PluginError(f"{context.where}: actuator_lag input {name!r} is not an input of the model; "
                                  f"inputs: {list(model.inputs)} or 'all'")
            lag = list(model.actuator_lag)
            for j in (range(len(lag)) if name == "all" else (model.inputs.index(name),)):
                if lag[j]:
                    raise PluginError(f"{context.where}: actuator_lag: {model.inputs[j]} already lags "
                                      f"(T = {lag[j]:g} s); declare it per input or for all inputs, once")
                lag[j] = T
            return replace(model, actuator_lag=tuple(lag))
        if name == "all":
            for each in model.inputs:
                model = self.apply(model, {**values, "input": each}, context)
            return model
        if name not in model.inputs:
            raise PluginError(f"{context.where}: actuator_lag input {name!r} is not an input of the model; "
                              f"inputs: {list(model.inputs)}")
        j = model.inputs.index(name)
        B = model.block("B")
        column = B[:, j].copy()
        B = B.copy()
        B[:, j] = 0.0
        b_z = np.zeros((1, model.nr))
        b_z[0, j] = 1.0 / T
        A_rows = np.zeros((1, model.n1 + 1))
        A_rows[0, -1] = -1.0 / T
        new = replace(model, B=B).add_first_order_states([f"{name}_applied"], A_rows, B_z=b_z, F_z=column[:, None])
        z = np.zeros(new.n1)
        z[-1] = 1.0
        unit = model.channels[name].unit if name in model.channels else "N m"
        return new.with_channel(Channel(f"{name}_applied", unit, z=z, doc=f"applied {name} after the actuator lag"))
