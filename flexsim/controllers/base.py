"""The controller contract, and the assembly of plant and linear controller into one model.

A controller reads named sensor signals (channels of the plant: ``hub_angle``,
``contact_force``, ``root_moment``, ...) and named references (signals of
the scenario, e.g. ``contact_force_reference``), and writes actuator
commands (inputs of the plant, e.g. ``hub_torque``); after python-control's
``updfcn/outfcn(t, x, u, params)``.

A linear controller hands over a state-space realization
(:class:`LinearRealization`)::

    xc' = A xc + B_y y + B_r ref
    u   = C xc + D_y y + D_r ref

and :func:`close_loop_linear` substitutes it into the plant, giving one
linear model that the custom integrator steps implicitly: no finite
differences of measured signals, no one-step delay.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from flexsim.errors import PluginError
from flexsim.model.form import Channel, Model
from flexsim.registry import Parameter, Registry


@dataclass(frozen=True)
class LinearRealization:
    """State-space realization of a linear controller (see module docstring).

    Attributes
    ----------
    A, B_y, B_r, C, D_y, D_r
        Matrices; shapes (nx, nx), (nx, ny), (nx, nref), (nu, nx), (nu, ny), (nu, nref).
    sensors
        Plant channel names of y, in order.
    references
        Reference signal names, in order.
    actuators
        Plant input names of u, in order.
    state_names
        Names of the controller states.
    extra_outputs
        Additional channels of the controller: name -> (unit, C_x row, D_y row, D_r row).
    """

    A: np.ndarray
    B_y: np.ndarray
    B_r: np.ndarray
    C: np.ndarray
    D_y: np.ndarray
    D_r: np.ndarray
    sensors: tuple[str, ...]
    references: tuple[str, ...]
    actuators: tuple[str, ...]
    state_names: tuple[str, ...]
    extra_outputs: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        nx, ny, nr, nu = len(self.state_names), len(self.sensors), len(self.references), len(self.actuators)
        expected = {"A": (nx, nx), "B_y": (nx, ny), "B_r": (nx, nr), "C": (nu, nx), "D_y": (nu, ny), "D_r": (nu, nr)}
        for name, shape in expected.items():
            value = np.asarray(getattr(self, name), dtype=float).reshape(shape) if np.size(getattr(self, name)) == shape[0] * shape[1] else None
            if value is None:
                raise PluginError(
                    f"controller realization: wrong shape {np.shape(getattr(self, name))} of {name}; expected {shape}"
                )
            object.__setattr__(self, name, value)


class Controller:
    """Base class of controller plugins.

    Subclasses set ``name`` (registry key), ``parameters`` (table of
    :class:`flexsim.registry.Parameter`), ``sensors``, ``references``,
    ``actuators``, and implement :meth:`realization` (linear controllers)
    or :meth:`output` / :meth:`update` with ``nstates`` (others).
    """

    name: str = ""
    parameters: tuple[Parameter, ...] = ()
    sensors: tuple[str, ...] = ()
    references: tuple[str, ...] = ()
    actuators: tuple[str, ...] = ("hub_torque",)
    nstates: int = 0
    #: None: evaluated every step; > 0: sampled with hold [s]
    dt: float | None = None

    def __init__(self, params: dict[str, float]) -> None:
        self.params = dict(params)

    def realization(self, plant: Model) -> LinearRealization | None:
        """State-space realization for ``plant``, or None for a nonlinear controller."""
        return None

    def output(self, t: float, xc: np.ndarray, y: dict, params: dict) -> dict:
        """Actuator commands (name -> value) from states, sensors and references."""
        raise NotImplementedError

    def update(self, t: float, xc: np.ndarray, y: dict, params: dict) -> np.ndarray:
        """xc' of a controller with internal dynamics."""
        return np.zeros(self.nstates)

    def warnings(self, plant: Model, references: dict) -> list[str]:
        """Conditions where the controller or the model leaves its range of validity."""
        return []


#: registry key -> controller class
CONTROLLERS = Registry("controller", base=Controller)
register_controller = CONTROLLERS.register
get_controller = CONTROLLERS.lookup


def close_loop_linear(plant: Model, ctrl: LinearRealization) -> Model:
    """Substitute a linear controller into the plant (module docstring).

    The actuated inputs leave the model's inputs; the references join them.
    The actuator commands become output channels under their input names
    (e.g. ``hub_torque``), and the controller's extra outputs are added.

    Raises
    ------
    PluginError
        A sensor is not a channel of the plant, an actuator is not an input,
        or a sensor reads an actuated input directly (an algebraic loop).
    """
    if plant.m_alg:
        raise PluginError("close_loop_linear: the plant already has algebraic constraints (a closed loop); "
                          "chain controllers in one realization instead")
    for s in ctrl.sensors:
        if s not in plant.channels:
            raise PluginError(f"controller sensor {s!r} is not a channel of the plant; channels: {sorted(plant.channels)}")
    for a in ctrl.actuators:
        if a not in plant.inputs:
            raise PluginError(f"controller actuator {a!r} is not an input of the plant; inputs: {list(plant.inputs)}")
    b = plant.block
    act = [plant.inputs.index(a) for a in ctrl.actuators]
    ext = [j for j in range(plant.nr) if j not in act]
    _, Y = plant.channel_matrix(ctrl.sensors)
    if np.any(Y["r"][:, act]):
        raise PluginError("a controller sensor reads an actuated input directly (algebraic loop); use a sensor without feedthrough")
    nx = len(ctrl.state_names)
    n1 = plant.n1
    n_ref = len(ctrl.references)
    # u = C xc + D_y (Yq q + Yv v + Ya a + Ymu mu + Yz z + Yr_ext r_ext) + D_r ref
    Dy = ctrl.D_y
    # sensor map over the new inputs (ext inputs, then references)
    Yr_new = np.hstack([Y["r"][:, ext], np.zeros((len(ctrl.sensors), n_ref))])
    Dr_new = np.hstack([np.zeros((len(ctrl.actuators), len(ext))), ctrl.D_r])
    U = {  # u as linear map of each block
        "q": Dy @ Y["q"], "v": Dy @ Y["v"], "a": Dy @ Y["a"], "mu": Dy @ Y["mu"],
        "z": np.hstack([Dy @ Y["z"], ctrl.C]), "r": Dy @ Yr_new + Dr_new,
    }
    B_act = b("B")[:, act]
    Bz_act = b("B_z")[:, act]
    B_ext = np.hstack([b("B")[:, ext], np.zeros((plant.n2, n_ref))])
    Bz_ext = np.hstack([b("B_z")[:, ext], np.zeros((n1, n_ref))])
    # second-order rows
    M = b("M") - B_act @ U["a"]
    C = b("C") - B_act @ U["v"]
    K = b("K") - B_act @ U["q"]
    F_mu = b("F_mu") + B_act @ U["mu"]
    F_z = np.hstack([b("F_z"), np.zeros((plant.n2, nx))]) + B_act @ U["z"]
    B = B_ext + B_act @ U["r"]
    # first-order rows: old states (their actuated inputs substituted), then controller states
    Ys = {"q": Y["q"], "v": Y["v"], "a": Y["a"], "mu": Y["mu"], "z": np.hstack([Y["z"], np.zeros((len(ctrl.sensors), nx))])}
    A_z = np.zeros((n1 + nx, n1 + nx))
    A_z[:n1, :n1] = b("A_z")
    A_z[:n1] += Bz_act @ U["z"]
    A_z[n1:] = ctrl.B_y @ Ys["z"]
    A_z[n1:, n1:] += ctrl.A
    A_zq = np.vstack([b("A_zq") + Bz_act @ U["q"], ctrl.B_y @ Y["q"]])
    A_zv = np.vstack([b("A_zv") + Bz_act @ U["v"], ctrl.B_y @ Y["v"]])
    A_za = np.vstack([b("A_za") + Bz_act @ U["a"], ctrl.B_y @ Y["a"]])
    A_zmu = np.vstack([b("A_zmu") + Bz_act @ U["mu"], ctrl.B_y @ Y["mu"]])
    B_z = np.vstack([Bz_ext + Bz_act @ U["r"], ctrl.B_y @ Yr_new + np.hstack([np.zeros((nx, len(ext))), ctrl.B_r])])
    inputs = tuple(plant.inputs[j] for j in ext) + tuple(ctrl.references)

    def substituted(ch: Channel) -> Channel:
        r_old = np.zeros(plant.nr) if ch.r is None else np.asarray(ch.r, dtype=float)
        r_act = r_old[act]
        z_old = np.zeros(n1) if ch.z is None else np.asarray(ch.z, dtype=float)

        def row(key, base):
            return base + r_act @ U[key]

        return replace(
            ch,
            q=row("q", _vec(ch.q, plant.n2)), v=row("v", _vec(ch.v, plant.n2)), a=row("a", _vec(ch.a, plant.n2)),
            mu=row("mu", _vec(ch.mu, plant.m)), z=row("z", np.concatenate([z_old, np.zeros(nx)])),
            r=np.concatenate([r_old[ext], np.zeros(n_ref)]) + r_act @ U["r"],
        )

    channels = {name: substituted(ch) for name, ch in plant.channels.items()}
    for i, name in enumerate(ctrl.actuators):
        channels[name] = Channel(
            name, plant.channels[name].unit if name in plant.channels else "",
            q=U["q"][i], v=U["v"][i], a=U["a"][i], mu=U["mu"][i], z=U["z"][i], r=U["r"][i],
            doc=f"actuator command {name} of the controller",
        )
    for j, name in enumerate(ctrl.references):
        if name not in channels:
            e = np.zeros(len(inputs))
            e[len(ext) + j] = 1.0
            # a reference <channel>_reference is in the unit of the channel it sets (contact_force_reference [N])
            tracked = plant.channels.get(name.removesuffix("_reference"))
            channels[name] = Channel(name, tracked.unit if tracked is not None else "", r=e, doc="reference signal")
    for name, (unit, cx, dy, dr) in ctrl.extra_outputs.items():
        cx, dy, dr = (np.asarray(x, dtype=float) for x in (cx, dy, dr))
        channels[name] = Channel(
            name, unit, q=dy @ Y["q"], v=dy @ Y["v"], a=dy @ Y["a"], mu=dy @ Y["mu"],
            z=np.concatenate([dy @ Y["z"], cx]), r=dy @ Yr_new + np.concatenate([np.zeros(len(ext)), dr]),
            doc=f"controller output {name}",
        )
    return replace(
        plant, M=M, C=C, K=K, B=B, inputs=inputs, F_mu=F_mu, F_z=F_z, A_z=A_z, A_zq=A_zq, A_zv=A_zv,
        A_za=A_za, A_zmu=A_zmu, B_z=B_z, state_names=tuple(plant.state_names) + tuple(ctrl.state_names),
        channels=channels, info={**plant.info, "controller_states": tuple(ctrl.state_names)},
    )


def _vec(x, n: int) -> np.ndarray:
    return np.zeros(n) if x is None else np.asarray(x, dtype=float)
