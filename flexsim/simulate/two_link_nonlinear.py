"""Run the nonlinear two-link arm: joint torques in, a :class:`~flexsim.result.Result` out.

The arm is :mod:`flexsim.model.flexible.arm` (large rigid motion of both
joints, geometrically exact inextensible links, tip bodies and rotors), stepped
by :class:`flexsim.simulate.integrators.nonlinear.GaussLegendre` (implicit,
order 4). Torques given as samples are held linearly between them
(first-order hold, ``shared/formats/measurement.md``); the step must divide
the sample interval so that every step sees one straight line.

Examples
--------
>>> from flexsim.files import modelfile
>>> from flexsim.simulate.slew import slew_torques
>>> params = modelfile.load("models/damaren1998.toml").params
>>> result = simulate_two_link(params, slew_torques(params, 4.0, 1e-3), t_end=4.0, dt=1e-3)  # doctest: +SKIP
>>> result.channels["tip_x"][-1]  # doctest: +SKIP
"""

from __future__ import annotations

import time as _time
from dataclasses import asdict
from typing import Callable

import numpy as np

from flexsim import __version__
from flexsim.model.flexible.arm import CHANNELS, Terms, two_link_arm
from flexsim.model.flexible.description import NonlinearTwoLink
from flexsim.result import Result
from flexsim.simulate.integrators.nonlinear import GaussLegendre, integrate
from flexsim.simulate.slew import slew_torques

#: joint torques: a callable t [s] -> (τ1, τ2) [N m], or samples (time (k,), torques (k, 2))
Torques = Callable[[float], np.ndarray] | tuple[np.ndarray, np.ndarray]

INPUTS = ("joint_torque_1", "joint_torque_2")


def _input_function(torques: Torques, t_end: float, dt: float, lag=(0.0, 0.0)):
    """u(t) of shape (k, 2) for t shape (k,), and the sample interval (None for a callable); with ``lag``
    the applied torques after the actuators' first-order lag (:func:`lagged_inputs`)."""
    if callable(torques):
        if any(lag):
            raise ValueError("an actuator lag needs the torques as samples (time, values), not a callable")
        def u(t):
            t = np.atleast_1d(np.asarray(t, dtype=float))
            return np.array([np.asarray(torques(float(ti)), dtype=float).reshape(2) for ti in t])

        return u, None
    time, values = (np.asarray(x, dtype=float) for x in torques)
    if time.ndim != 1 or values.shape != (time.size, 2):
        raise ValueError(f"Wrong shape of the torque samples: time {time.shape}, torques {values.shape}. "
                         f"Expected: (k,) and (k, 2)")
    if np.any(np.diff(time) <= 0):
        raise ValueError("the torque sample times must be strictly increasing")
    if time[0] > 0 or time[-1] < t_end * (1 - 1e-12):
        raise ValueError(f"the torque samples cover [{time[0]:g}, {time[-1]:g}] s; the run needs [0, {t_end:g}] s")
    ratio = np.diff(time) / dt
    if np.any(np.abs(ratio - np.round(ratio)) > 1e-6) or np.abs(time[0] / dt - round(time[0] / dt)) > 1e-6:
        raise ValueError(f"the step dt = {dt:g} s must divide the sample intervals of the torques, so that each "
                         "step sees one straight line of the first-order hold")

    if any(lag):
        return lagged_inputs(time, values, lag), float(np.min(np.diff(time)))
    slopes = np.vstack([np.diff(values, axis=0) / np.diff(time)[:, None], np.zeros((1, 2))])
    last = time.size - 1

    def u(t):
        # the straight line through the samples (np.interp on both columns in one pass); held after the last
        t = np.atleast_1d(np.asarray(t, dtype=float))
        i = np.clip(np.searchsorted(time, t, side="right") - 1, 0, last)
        return values[i] + slopes[i] * (np.minimum(t, time[-1]) - time[i])[:, None]

    return u, float(np.min(np.diff(time)))


def lagged_inputs(time: np.ndarray, values: np.ndarray, lag) -> Callable[[np.ndarray], np.ndarray]:
    """u(t), shape (k, m) for t shape (k,): the samples ``values`` (n, m), held linearly, after first-order lags.

    Each column j obeys T_j τ_a' + τ_a = τ(t) (T_j = ``lag[j]`` [s], 0: no lag) with τ_a(0) = τ(0) (the drive
    settled on its first command). On a sample interval the command is a straight line τ_k + s_k (t − t_k),
    so the lag is exact in closed form (the particular solution τ − T s and the homogeneous e^{−(t−t_k)/T}):

        τ_a(t) = τ(t) − T s_k + (τ_a(t_k) − τ_k + T s_k) e^{−(t − t_k)/T},

    from the values τ_a(t_k) at the samples by the same formula, sample to sample. After the last
    sample the command is held. Evaluated at any times (the integrator's stage times), vectorized.
    """
    time = np.asarray(time, dtype=float)
    values = np.asarray(values, dtype=float)
    T = np.broadcast_to(np.asarray(lag, dtype=float), (values.shape[1],)).copy()
    dT = np.diff(time)
    slopes = np.vstack([np.diff(values, axis=0) / dT[:, None], np.zeros((1, values.shape[1]))])
    lagged = T > 0
    Tl = np.where(lagged, T, 1.0)
    decay = np.where(lagged, np.exp(-dT[:, None] / Tl), 0.0)  # (n − 1, m)
    # d_k = τ_a(t_k) − τ_k + T s_k, the amplitude of the homogeneous part on interval k
    d = np.zeros_like(values)
    d[0] = T * slopes[0]
    for k in range(time.size - 1):
        d[k + 1] = d[k] * decay[k] + T * (slopes[k + 1] - slopes[k])
    last = time.size - 1

    def u(t):
        t = np.atleast_1d(np.asarray(t, dtype=float))
        i = np.clip(np.searchsorted(time, t, side="right") - 1, 0, last)
        s = np.minimum(t, time[-1]) - time[i]
        line = values[i] + slopes[i] * s[:, None]
        h = np.maximum(t - time[i], 0.0)[:, None]
        return line - T * slopes[i] + np.where(lagged, d[i] * np.exp(-h / Tl), 0.0)

    return u


def simulate_two_link(params: dict[str, float], torques: Torques, t_end: float, dt: float, elements: int = 24,
                      modes: int | None = 14, terms: Terms = Terms(), kelvin_voigt=0.0,
                      theta0=(0.0, 0.0), rates0=(0.0, 0.0), output_every: int = 1, tol: float = 1e-11,
                      energy: bool = False, gravity: float = 0.0, joint_viscous=(0.0, 0.0),
                      joint_coulomb=(0.0, 0.0), coulomb_smoothing: float = 1e-2, joint_stiffness=(np.inf, np.inf),
                      actuator_lag=(0.0, 0.0)) -> Result:
    """Simulate the nonlinear two-link flexible arm under joint torques.

    Parameters
    ----------
    params
        Two-link parameters by dotted name (``link1.length``, ..., ``rotor2.inertia``, as read by
        :func:`flexsim.files.modelfile.load` from ``models/damaren1998.toml``) [SI].
    torques
        (τ1, τ2) [N m]: a callable of t [s], or samples ``(time, values)`` of shapes (k,) and
        (k, 2), held linearly between them (``dt`` must divide their intervals).
    t_end, dt
        End time and step [s]; dt must divide t_end.
    elements
        Hermite elements of each link's mesh.
    modes
        Component modes per link (:func:`flexsim.model.flexible.links.link_modes`); None keeps every
        nodal DOF.
    terms
        Geometric terms kept (:class:`flexsim.model.flexible.arm.Terms`; default all, exact geometry).
    kelvin_voigt
        Bending damping c_kv [s] of both links, or (c_1, c_2) per link (0: undamped).
    theta0, rates0
        Initial joint angles [rad] and rates [rad/s]; the links start undeformed, at rest in their frames.
    output_every
        Keep every k-th step.
    tol
        Newton tolerance on the coordinates [m, rad] (the defaults: docs/two_link_nonlinear.md, "Speed").
    energy
        Also return ``kinetic_energy`` and ``potential_energy`` [J] (strain, joint springs, gravity).
    gravity, joint_viscous, joint_coulomb, coulomb_smoothing, joint_stiffness, actuator_lag
        The effects, as the fields of :class:`~flexsim.model.flexible.description.NonlinearTwoLink`
        (physics in :mod:`flexsim.model.flexible.arm`; the lag by :func:`lagged_inputs`, the inputs
        channels then the applied torques). With joint compliance the rotors start at the link angles.

    Returns
    -------
    Result
        Channels ``joint_angle_1``, ``joint_angle_2`` [rad], ``tip_x``, ``tip_y`` [m] (base frame),
        ``root_moment_1``, ``root_moment_2`` [N m] (signs of ``shared/formats/measurement.md``) and the
        inputs ``joint_torque_1``, ``joint_torque_2`` [N m]; ``success`` False with the reason if
        Newton failed. ``metadata`` holds the discretization, the solver and its counters.
    """
    wall = _time.perf_counter()
    u, sample = _input_function(torques, t_end, dt, actuator_lag)
    arm = two_link_arm(params, elements, modes, terms, kelvin_voigt, gravity=gravity, joint_viscous=joint_viscous,
                       joint_coulomb=joint_coulomb, coulomb_smoothing=coulomb_smoothing,
                       joint_stiffness=joint_stiffness)
    q0 = np.zeros(arm.n)
    v0 = np.zeros(arm.n)
    q0[:2] = theta0
    v0[:2] = rates0
    for j in range(2):  # a compliant joint's rotor starts with its link, the spring relaxed
        q0[arm.drive[j]] = q0[j]
        v0[arm.drive[j]] = v0[j]
    out = integrate(arm, u, q0, v0, t_end, dt, output_every=output_every, tol=tol)
    tau = u(out["time"])
    y = arm.outputs(out["q"], out["v"], out["a"], tau)
    channels = {name: y[name] for name in CHANNELS}
    channels.update({name: tau[:, i] for i, name in enumerate(INPUTS)})
    units = {**CHANNELS, **dict.fromkeys(INPUTS, "N m")}
    if energy:
        T, V = arm.energy(out["q"], out["v"])
        channels.update(kinetic_energy=T, potential_energy=V)
        units.update(kinetic_energy="J", potential_energy="J")
    roles = {name: ("input" if name in INPUTS else "output") for name in channels}
    return Result(
        time=out["time"], channels=channels, units=units, roles=roles, params=dict(params),
        success=bool(out["success"]), message=out["message"],
        fields={"state.q": out["q"], "state.v": out["v"]},
        metadata={
            "flexsim_version": __version__,
            "model": {"arm": "two_link", "formulation": "floating frame, geometrically exact inextensible links",
                      "elements": int(elements), "modes": modes, "terms": asdict(terms),
                      "kelvin_voigt": list(arm.kelvin_voigt), "coordinates": arm.n, "gravity": arm.gravity,
                      "joint_viscous": list(arm.joint_viscous), "joint_coulomb": list(arm.joint_coulomb),
                      "coulomb_smoothing": arm.coulomb_smoothing, "joint_stiffness": list(arm.joint_stiffness),
                      "actuator_lag": [float(x) for x in np.broadcast_to(actuator_lag, (2,))]},
            "solver": {"integrator": "gauss_legendre", "order": GaussLegendre.order, "dt": float(dt),
                       "t_end": float(t_end), "tol": float(tol), "input_hold": "linear" if sample else "callable",
                       "output_every": int(output_every)},
            "stats": out["stats"],
            "wall_time": _time.perf_counter() - wall,
        },
    )


def simulate_model(model: NonlinearTwoLink, time: np.ndarray, U: np.ndarray, outputs, hold: str = "linear"
                   ) -> tuple[np.ndarray, dict]:
    """Outputs, shape (n, len(outputs)), of the nonlinear two-link ``model`` driven by the torques U on ``time``.

    The one replay body of the nonlinear two-link arm (compare, diagnose and synthesize call it, as
    :func:`flexsim.simulate.replay.simulate_outputs` for a linear model): the torques U (shape (n, 2), columns
    ``model.inputs``) are held linearly between the samples, the arm starts at rest, undeformed, at
    ``model.initial_angles`` (None: the recorded first samples are not known here, so 0), and is stepped at
    ``model.step`` (None: the sample interval). Every field of the model is simulated: gravity, joint
    friction and compliance, Kelvin-Voigt damping per link (:mod:`flexsim.model.flexible.arm`), the
    actuators' lag (exact, :func:`lagged_inputs`) and the sensor gains.

    Returns
    -------
    (Y, method)
        The channels as recorded, and how they were computed (discretization, step, solver counters).
    """
    from flexsim.errors import FlexsimError

    if hold != "linear":
        raise FlexsimError(f"the nonlinear two-link arm replays first-order-hold inputs only; input_hold = {hold!r}")
    time = np.asarray(time, dtype=float)
    if abs(time[0]) > 1e-12:
        raise FlexsimError(f"the record must start at t = 0; it starts at {time[0]:g} s")
    dt = float(model.step or np.median(np.diff(time)))
    t_end = float(time[-1])
    try:
        result = simulate_two_link(model.params, (time, np.asarray(U, dtype=float)), t_end=t_end, dt=dt,
                                   elements=model.elements, modes=model.modes, kelvin_voigt=model.kelvin_voigt,
                                   theta0=model.initial_angles or (0.0, 0.0),
                                   output_every=max(1, int(round(float(np.median(np.diff(time))) / dt))),
                                   gravity=model.gravity, joint_viscous=model.joint_viscous,
                                   joint_coulomb=model.joint_coulomb, coulomb_smoothing=model.coulomb_smoothing,
                                   joint_stiffness=model.joint_stiffness, actuator_lag=model.actuator_lag,
                                   tol=model.tol)
    except ValueError as exc:
        raise FlexsimError(f"the nonlinear two-link replay: {exc}") from None
    if not result.success:
        raise FlexsimError(f"the nonlinear two-link replay failed: {result.message}")
    Y = np.column_stack([model.sensor_gain.get(name, 1.0) * np.interp(time, result.time, result.channels[name])
                         for name in outputs])
    method = {"model": "nonlinear two-link arm (floating frame, geometrically exact inextensible links)",
              "elements": model.elements, "modes": model.modes, "step": dt, "input_hold": hold,
              **{k: v for k, v in result.metadata["solver"].items() if k in ("integrator", "order", "tol")}}
    return Y, method


def compile_kernels() -> None:
    """Run a 4 ms slew on a coarse arm so that numba compiles (and caches on disk) the compiled equations.

    ``make venv`` calls it once after installing (``python -m flexsim.simulate.two_link_nonlinear``), as an
    extension is built at install: the first run or test then starts without the one-time compile (about 28 s on
    the 2-core machine). The compiled code depends on the argument types only, not on the mesh or the mode count.
    """
    # the arm of Damaren (1998), Table 1 (models/damaren1998.toml)
    params = {"link1.length": 0.5, "link2.length": 0.5, "link1.mass": 0.1, "link2.mass": 0.1, "link1.EI": 1.0,
              "link2.EI": 1.0, "tip1.mass": 1.0, "tip2.mass": 1.0, "tip1.inertia": 1e-3, "tip2.inertia": 1e-3,
              "rotor1.mass": 0.0, "rotor2.mass": 0.0, "rotor1.inertia": 1e-3, "rotor2.inertia": 1e-3}
    time, tau = slew_torques(params, t_end=0.004, sample=1e-3)
    simulate_two_link(params, (time, tau), t_end=0.004, dt=1e-3, elements=4, modes=4)
    # the compiled pieces the Python loop calls (GaussLegendre.run hands a step back to them when Newton needs more
    # than its reuse iterations), so that the first such step of a replay does not compile them
    arm = two_link_arm(params, 4, 4)
    u, _ = _input_function((time, tau), 0.004, 1e-3)
    integrate(arm, u, np.zeros(arm.n), np.zeros(arm.n), 0.004, 1e-3, compiled=False)


if __name__ == "__main__":
    compile_kernels()
