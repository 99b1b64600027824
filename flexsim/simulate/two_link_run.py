"""Run a two-link scenario on flexsim's nonlinear arm: joint torques from a controller, a Result out.

``solver.backend = "custom"`` with ``solver.model = "nonlinear"`` runs the
nonlinear two-link arm of :mod:`flexsim.model.flexible.arm` (Damaren's floating
frame at large motion, geometrically exact inextensible links, component modes)
under the scenario's controller, stepped by the two-stage Gauss-Legendre method
of :mod:`flexsim.simulate.integrators.nonlinear` (implicit, order 4). The
run produces the channels of the exudyn backend's two-link run
(:class:`flexsim.backends.exudyn.arms.TwoLinkArm`: joint angles and rates, the
end-effector position and rate in the base frame, root moments, the joint
torques and the controller's extra outputs), with the signs of
``shared/formats/measurement.md``.

How the controller is called (``NonlinearOptions.coupling``):

``"implicit"`` (default)
    a controller with sensors is evaluated inside the stage equations: the
    integrator steps the closed loop M(q) q'' + h(q, q') + K q = B τ(t, q, q'),
    whose residual adds −B τ at every Newton iteration on the stage iterates
    (:class:`ClosedLoopArm`). No delay: the loop keeps the method's order 4.
    The Newton matrix leaves out ∂τ/∂(q, q') (for the μ-tip PD at h = 1 ms,
    h K_d is 1e-3 of M: Newton still contracts), and the stages are solved by
    the integrator's Python loop (the compiled one knows the arm only).
``"sampled"``
    the controller reads the sensors at t_n and its output is held over the
    step to t_{n+1} (a sampled, digital controller; the exudyn backend's
    ``coupling = "prestep"``): a delay of h, an O(h) error of the closed loop;
    the stages use the compiled Newton. A controller with ``dt > 0`` is
    sampled every ``dt`` (a multiple of the step) in either coupling.

Controllers without sensors (the rigid feed-forward) and open-loop input
signals are functions of time only: they are evaluated at the stage times,
exactly, with the compiled Newton, in either coupling.

The choice of the default is measured against the exudyn backend in
``docs/two_link_nonlinear.md`` ("Closed-loop runs").

The sensors a controller may read are :data:`SENSORS`; the end-effector rate
is the exact time derivative of the position (:func:`tip_kinematics`). The root
moments are read from accelerations and are outputs only (feeding them back
would make an algebraic loop). Controllers with states are not run here (the
states would have to join the stage equations): they run on the exudyn backend.
"""

from __future__ import annotations

import time as _time
from dataclasses import dataclass
from typing import Callable, Mapping

import numpy as np

from flexsim import __version__
from flexsim.errors import IntegrationError, PluginError, ScenarioError, did_you_mean, located
from flexsim.model.flexible.arm import TwoLinkArm, two_link_arm
from flexsim.model.flexible.description import NonlinearTwoLink
from flexsim.result import CHANNEL_UNITS, Result
from flexsim.simulate.integrators.nonlinear import GaussLegendre

#: values of a scenario's ``solver.model``: the linearized arm of the custom backend, or the nonlinear one
MODELS = ("linearized", "nonlinear")

#: ways of calling a controller with sensors (module docstring)
COUPLINGS = ("implicit", "sampled")

INPUTS = ("joint_torque_1", "joint_torque_2")

#: channels a controller may read, with units (those of the exudyn backend's two-link arm)
SENSORS = {"joint_angle_1": "rad", "joint_angle_2": "rad", "joint_rate_1": "rad/s", "joint_rate_2": "rad/s",
           "tip_x": "m", "tip_y": "m", "tip_x_rate": "m/s", "tip_y_rate": "m/s"}

#: every measured channel of a run, in the order of the exudyn backend's two-link arm
CHANNELS = {**SENSORS, "root_moment_1": "N m", "root_moment_2": "N m"}

#: default component modes per link (docs/two_link_nonlinear.md: 12 modes converge the slew to 4e-7 rad)
DEFAULT_MODES = 12


@dataclass(frozen=True)
class NonlinearOptions:
    """Settings of a run of the nonlinear two-link arm; change with :func:`dataclasses.replace`."""

    #: Hermite elements of each link's mesh
    elements: int = 24
    #: component modes per link (>= 2; at most 2 ``elements``, every nodal DOF)
    modes: int = DEFAULT_MODES
    #: ``"implicit"`` or ``"sampled"`` (module docstring)
    coupling: str = "implicit"
    #: Newton tolerance on the coordinates [m, rad] (:class:`GaussLegendre`), the arm's one default
    tol: float = NonlinearTwoLink.tol
    #: initial joint angles (θ1, θ2) [rad], at rest and undeformed
    configuration: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        if self.coupling not in COUPLINGS:
            raise PluginError(f"coupling of the nonlinear two-link run must be one of {COUPLINGS}; got {self.coupling!r}")
        object.__setattr__(self, "configuration", tuple(float(v) for v in self.configuration))


def nonlinear_model(solver: Mapping, arm: str, where: str = "") -> bool:
    """Whether a scenario's ``[solver]`` asks for the nonlinear two-link arm on the custom backend.

    ``solver.model`` is ``"linearized"`` (the default: the arm linearized about a configuration,
    :mod:`flexsim.model.arms.two_link`) or ``"nonlinear"`` (this module); the exudyn backend's arm is
    nonlinear whatever it says.

    Raises
    ------
    ScenarioError
        An unknown value, or ``"nonlinear"`` for an arm other than the two-link arm.
    """
    model = solver.get("model", "linearized")
    if model not in MODELS:
        raise ScenarioError(located(where, "solver.model", f"unknown model {model!r}{did_you_mean(str(model), MODELS)}; "
                                    f"allowed: {', '.join(MODELS)}"))
    if model == "nonlinear" and arm != "two_link":
        raise ScenarioError(located(where, "solver.model", f"\"nonlinear\" is the two-link arm at large motion; "
                                    f"the {arm} arm has no nonlinear custom model (use solver.backend = \"exudyn\")"))
    return model == "nonlinear" and solver.get("backend") == "custom"


def options_for(solver: Mapping, elements: int, initial: Mapping, where: str = "") -> NonlinearOptions:
    """The options of a scenario: ``solver.modes``, the mesh, and the start configuration.

    The arm starts at rest, undeformed (``initial.state = "rest"``);
    ``initial.perturbation = {joint_angle_1 = a, joint_angle_2 = b}`` [rad] starts it at θ = (a, b), as
    on the exudyn backend.

    Raises
    ------
    ScenarioError
        ``solver.modes`` out of range, another initial state, or a perturbation of anything but the joint angles.
    """
    state = initial.get("state", "rest")
    if state != "rest":
        raise ScenarioError(located(where, "initial.state", f"the nonlinear two-link arm starts at rest; got {state!r} "
                                    "(use initial.perturbation for the joint angles it starts from)"))
    perturbation = initial.get("perturbation", {})
    modes = solver.get("modes")
    if modes is None:
        modes = min(DEFAULT_MODES, 2 * elements)
    elif not 2 <= int(modes) <= 2 * elements:
        raise ScenarioError(located(where, "solver.modes", f"must be a whole number from 2 to 2 × elements = "
                                    f"{2 * elements} (every nodal DOF of the {elements}-element links); got {modes!r}"))
    config = [0.0, 0.0]
    allowed = ("joint_angle_1", "joint_angle_2")
    for name, value in dict(perturbation).items():
        if name not in allowed:
            raise ScenarioError(located(where, f"initial.perturbation.{name}", "the nonlinear two-link arm starts "
                                        f"from joint angles only; allowed: {', '.join(allowed)}"))
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ScenarioError(located(where, f"initial.perturbation.{name}", f"must be a number [rad]; got {value!r}"))
        config[allowed.index(name)] = float(value)
    return NonlinearOptions(elements=int(elements), modes=int(modes), configuration=tuple(config))


class TipKinematics:
    """End-effector position ρ [m] and its rate ρ' [m/s] in the base frame of an arm, shapes (b, 2).

    ρ = R(θ1) r_1(ℓ1) + R(α2) r_2(ℓ2), α2 = θ1 + φ1(ℓ1) + θ2, with r_n(ℓ) = ∫(cos φ, sin φ) on
    the arm's quadrature (:mod:`flexsim.model.flexible.arm`); its exact time derivative

        ρ' = θ1' S R(θ1) r_1 + R(θ1) r_1' + α2' S R(α2) r_2 + R(α2) r_2',   r_n' = ∫(−sin φ, cos φ) φ',

    S = [[0, −1], [1, 0]] (``geometry = "exact"`` only). The matrices are taken from the arm once: the
    controller reads these at every Newton iteration.
    """

    def __init__(self, arm: TwoLinkArm) -> None:
        if arm.terms.geometry != "exact":
            raise ValueError(f"tip kinematics need the exact geometry; the arm keeps {arm.terms.geometry!r}")
        #: ∫ up to each link's tip (zero off the link), shape (points, 2)
        self.WT = np.ascontiguousarray(arm.integration[[arm.tip1, arm.tip2]].T)
        self.DT = np.ascontiguousarray(arm.fine_dpsi.T)  # e -> φ at the points
        self.slope = np.ascontiguousarray(arm.Phi[:, 0])  # e -> φ1(ℓ1)

    def __call__(self, q, v) -> tuple[np.ndarray, np.ndarray]:
        q, v = np.atleast_2d(q), np.atleast_2d(v)
        e, de = q[:, 2:], v[:, 2:]
        phi, dphi = e @ self.DT, de @ self.DT
        c, s = np.cos(phi), np.sin(phi)
        rx, ry, drx, dry = c @ self.WT, s @ self.WT, (-s * dphi) @ self.WT, (c * dphi) @ self.WT  # (b, link)
        alpha = np.empty_like(rx)  # frame angles α1 = θ1, α2 and their rates
        omega = np.empty_like(rx)
        alpha[:, 0], omega[:, 0] = q[:, 0], v[:, 0]
        alpha[:, 1] = q[:, 0] + e @ self.slope + q[:, 1]
        omega[:, 1] = v[:, 0] + de @ self.slope + v[:, 1]
        ca, sa = np.cos(alpha), np.sin(alpha)
        x, y = ca * rx - sa * ry, sa * rx + ca * ry  # R(α) r
        tip, rate = np.empty((q.shape[0], 2)), np.empty((q.shape[0], 2))
        tip[:, 0], tip[:, 1] = x.sum(axis=1), y.sum(axis=1)
        rate[:, 0] = (ca * drx - sa * dry - omega * y).sum(axis=1)  # R(α) r' + α' S R(α) r
        rate[:, 1] = (sa * drx + ca * dry + omega * x).sum(axis=1)
        return tip, rate


def tip_kinematics(arm: TwoLinkArm, q, v) -> tuple[np.ndarray, np.ndarray]:
    """ρ and ρ' of ``arm`` at states q, v (:class:`TipKinematics`), shapes (b, 2)."""
    return TipKinematics(arm)(q, v)


def sensors(arm: TwoLinkArm | TipKinematics, q, v) -> dict[str, np.ndarray]:
    """The :data:`SENSORS` at states q, v (shape (b, n)), each shape (b,), of an arm or its :class:`TipKinematics`."""
    q, v = np.atleast_2d(q), np.atleast_2d(v)
    tip, rate = (arm if isinstance(arm, TipKinematics) else TipKinematics(arm))(q, v)
    return {"joint_angle_1": q[:, 0], "joint_angle_2": q[:, 1], "joint_rate_1": v[:, 0], "joint_rate_2": v[:, 1],
            "tip_x": tip[:, 0], "tip_y": tip[:, 1], "tip_x_rate": rate[:, 0], "tip_y_rate": rate[:, 1]}


class ControlLaw:
    """The joint torques τ(t, q, q') of a controller and the open-loop signals, and its extra outputs.

    ``params`` of the controller's ``output`` hold its own parameters and the plant's by dotted
    name (as on the exudyn backend); the same dict at every call (controllers cache on it).
    """

    def __init__(self, arm: TwoLinkArm, controller, signals: Mapping[str, Callable], plant_params: Mapping):
        self.arm, self.controller = arm, controller
        self.tip = TipKinematics(arm)
        self.signals = dict(signals)
        self.actuated = tuple(controller.actuators) if controller is not None else ()
        self.sensors = tuple(controller.sensors) if controller is not None else ()
        self.references = tuple(controller.references) if controller is not None else ()
        self.params = {**dict(plant_params), **(dict(controller.params) if controller is not None else {})}
        self.units = dict(getattr(controller, "output_units", {})) if controller is not None else {}
        if controller is not None:
            name = controller.name
            if int(getattr(controller, "nstates", 0)):
                raise PluginError(f"controller {name!r} has states, which the nonlinear two-link run does not step "
                                  "(they would join the stage equations); run it with solver.backend = \"exudyn\"")
            unknown = [s for s in self.sensors if s not in SENSORS]
            if unknown:
                raise PluginError(f"controller {name!r} reads {unknown}, which the nonlinear two-link arm does not "
                                  f"offer as sensors; its sensors: {list(SENSORS)}")
            bad = [a for a in self.actuated if a not in INPUTS]
            if bad:
                raise PluginError(f"controller {name!r} drives {bad}, not inputs of the two-link arm; inputs: {list(INPUTS)}")
        for name in self.signals:
            if name not in INPUTS and name not in self.references:
                raise IntegrationError(f"signal {name!r} is neither an input of the arm ({list(INPUTS)}) nor a "
                                       f"reference of the controller ({list(self.references)})")
            if name in self.actuated:
                raise IntegrationError(f"input {name!r} is driven by the controller; it cannot also be given a signal")
        #: the torques depend on time only (no sensors): evaluated at the stage times, exactly
        self.open_loop = not self.sensors
        self._xc = np.zeros(0)

    def _signal(self, name: str, t: float) -> float:
        sig = self.signals.get(name)
        return 0.0 if sig is None else float(sig(t))

    def evaluate(self, t: float, y: Mapping[str, float]) -> tuple[np.ndarray, dict]:
        """(τ shape (2,), the controller's other outputs) at t for the sensor values y."""
        tau = np.array([self._signal(name, t) if name not in self.actuated else 0.0 for name in INPUTS])
        extra = {}
        if self.controller is not None:
            yy = {k: float(v) for k, v in y.items()}
            yy.update({name: self._signal(name, t) for name in self.references})
            try:
                out = self.controller.output(t, self._xc, yy, self.params)
            except NotImplementedError:  # the contract's default: a realization only
                raise PluginError(f"controller {self.controller.name!r} has no output(); the nonlinear two-link "
                                  "run calls output(t, xc, y, params)") from None
            missing = [a for a in self.actuated if a not in out]
            if missing:
                raise PluginError(f"controller {self.controller.name!r} output() gave no value for {missing}")
            for name, value in out.items():
                if name in self.actuated:
                    tau[INPUTS.index(name)] = float(value)
                else:
                    extra[name] = float(value)
        return tau, extra

    def torques(self, t, q, v) -> np.ndarray:
        """τ, shape (b, 2), at times t (b,) and states q, v (b, n)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        if self.open_loop:
            return np.array([self.evaluate(float(ti), {})[0] for ti in t])
        y = sensors(self.tip, q, v)
        return np.array([self.evaluate(float(ti), {k: y[k][i] for k in self.sensors})[0] for i, ti in enumerate(t)])


class ClosedLoopArm:
    """The arm with the controller inside its equations: the system :class:`GaussLegendre` steps.

    Its "inputs" are the times of the stages (shape (b, 1)); the residual is the arm's with the
    torques τ(t, q, q') of the law on the current iterate (``coupling = "implicit"``, module
    docstring). It offers no compiled Newton, so the integrator runs its Python stage loop.
    """

    def __init__(self, arm: TwoLinkArm, law: ControlLaw) -> None:
        self.arm, self.law, self.n = arm, law, arm.n

    def mass_matrix(self, q):
        return self.arm.mass_matrix(q)

    def tangent_stiffness(self, q):
        return self.arm.tangent_stiffness(q)

    def geometric_stiffness(self, q, v, a):
        return self.arm.geometric_stiffness(q, v, a)

    def damping(self, v=None):
        return self.arm.damping(v)

    def residual(self, q, v, a, u):
        q, v = np.atleast_2d(q), np.atleast_2d(v)
        return self.arm.residual(q, v, a, self.law.torques(np.asarray(u)[:, 0], q, v))


def _times(t) -> np.ndarray:
    return np.atleast_1d(np.asarray(t, dtype=float))[:, None]


def simulate(params: Mapping[str, float], controller, signals: Mapping[str, Callable], t_end: float, dt: float,
             options: NonlinearOptions = NonlinearOptions(), output_every: int = 1, channels=None,
             keep_states: bool = False, progress=None) -> Result:
    """Integrate the nonlinear two-link arm from rest under a controller and input signals.

    Parameters
    ----------
    params
        Two-link parameters by dotted name [SI] (``models/damaren1998.toml``).
    controller
        A :class:`flexsim.controllers.Controller` with ``output(t, xc, y, params)`` and no states, or None.
    signals
        Input name -> r(t) for the joint torques the controller does not drive and its references.
    t_end, dt
        End time and step [s]; dt must divide t_end.
    options
        Mesh, modes, coupling, Newton tolerance, start configuration (:class:`NonlinearOptions`).
    output_every, channels, keep_states
        Every k-th step; the channels kept (all when None); the coordinates as fields.
    progress
        Callback(fraction, t).

    Returns
    -------
    Result
        ``success`` False with the reason if Newton failed or the state went non-finite.
    """
    wall0 = _time.perf_counter()
    arm = two_link_arm(dict(params), options.elements, options.modes)
    law = ControlLaw(arm, controller, signals, params)
    sample = float(getattr(controller, "dt", None) or 0.0) if controller is not None else 0.0
    sampled = not law.open_loop and (options.coupling == "sampled" or sample > 0)
    every_sample = 1
    if sample > 0:
        every_sample = int(round(sample / dt))
        if every_sample < 1 or abs(every_sample * dt - sample) > 1e-9 * sample:
            raise IntegrationError(f"controller {controller.name!r} samples every {sample:g} s, which is not a "
                                   f"multiple of the step dt = {dt:g} s")
    q0, v0 = np.zeros(arm.n), np.zeros(arm.n)
    q0[:2] = options.configuration
    held = {"tau": np.zeros(2), "extra": {}}

    def held_inputs(t):
        return np.repeat(held["tau"][None], np.atleast_1d(t).size, axis=0)

    def hold(t: float, q, v) -> None:
        y = sensors(law.tip, q, v)
        held["tau"], held["extra"] = law.evaluate(t, {k: y[k][0] for k in law.sensors})

    if law.open_loop:
        system, inputs, called = arm, (lambda t: law.torques(t, None, None)), "stage times (no sensors)"
    elif sampled:
        system, inputs = arm, held_inputs
        called = f"sampled every {every_sample * dt:g} s, output held"
        hold(0.0, q0, v0)
    else:
        system, inputs, called = ClosedLoopArm(arm, law), _times, "stage equations (implicit)"
    try:
        solver = GaussLegendre(system, inputs, q0, v0, t_end, dt, tol=options.tol, live_inputs=sampled)
    except ValueError as exc:
        raise IntegrationError(str(exc)) from None
    every = max(1, int(output_every))
    report_every = max(1, solver.steps // 200)
    times, qs, vs, accs, taus, extras = [], [], [], [], [], []

    def record() -> None:
        t, q, v = solver.t, solver.q.copy(), solver.v.copy()
        a = solver.acceleration(t, q, v, solver.a)  # exact accelerations, as integrate() keeps them
        if law.open_loop:
            tau, extra = law.evaluate(t, {})
        elif sampled:
            tau, extra = held["tau"], held["extra"]
        else:
            y = sensors(law.tip, q, v)
            tau, extra = law.evaluate(t, {k: y[k][0] for k in law.sensors})
        times.append(t), qs.append(q), vs.append(v), accs.append(a), taus.append(tau), extras.append(extra)

    record()
    ok, message = True, f"finished: {solver.steps} steps of {dt:g} s"
    while solver.status == "running":
        if sampled and solver.k % every_sample == 0 and solver.k:
            hold(solver.t, solver.q[None], solver.v[None])
        ok, msg = solver.step()
        if not ok:
            message = msg
            break
        if not (np.all(np.isfinite(solver.q)) and np.all(np.isfinite(solver.v))):
            ok, message = False, f"non-finite state at t = {solver.t:.6g} s"
            break
        if solver.k % every == 0 or solver.status == "finished":
            record()
        if progress is not None and solver.k % report_every == 0:
            progress(solver.t / t_end, solver.t)
    Q, V, Acc, Tau = np.array(qs), np.array(vs), np.array(accs), np.array(taus)
    y = sensors(law.tip, Q, V)
    moments = arm.outputs(Q, V, Acc, Tau)
    data = {**y, "root_moment_1": moments["root_moment_1"], "root_moment_2": moments["root_moment_2"]}
    data.update({name: Tau[:, i] for i, name in enumerate(INPUTS)})
    for name in law.references:
        data[name] = np.array([law._signal(name, t) for t in times])
    extra_names = sorted(set().union(*extras) | set(law.units))
    for name in extra_names:
        data.setdefault(name, np.array([e.get(name, np.nan) for e in extras]))
    units = {**CHANNELS, **dict.fromkeys(INPUTS, "N m")}
    units.update({name: law.units.get(name) or CHANNEL_UNITS.get(name, "") for name in data if name not in units})
    if channels is not None:
        unknown = [c for c in channels if c not in data]
        if unknown:
            raise IntegrationError(f"channels {unknown} are not outputs of the nonlinear two-link run; outputs: {list(data)}")
        data = {name: data[name] for name in channels}
    if ok:
        bad = [n for n, values in data.items() if not np.all(np.isfinite(values))]
        if bad:
            ok, message = False, f"non-finite values in channels {bad}"
    fields = {"state.q": Q, "state.v": V} if keep_states else {}
    stats = dict(solver.stats, wall_time=_time.perf_counter() - wall0)
    return Result(
        time=np.array(times), channels=data, units={n: units[n] for n in data},
        roles={n: ("input" if n in INPUTS else "output") for n in data}, params=dict(params), success=bool(ok),
        message=message, fields=fields,
        metadata={
            "flexsim_version": __version__,
            "model": {"arm": "two_link", "formulation": "floating frame, geometrically exact inextensible links",
                      "elements": options.elements, "modes": options.modes, "coordinates": arm.n},
            "solver": {"backend": "custom", "model": "nonlinear", "integrator": "gauss_legendre",
                       "order": GaussLegendre.order, "dt": float(dt), "t_end": float(t_end), "tol": options.tol,
                       "elements": options.elements, "modes": options.modes, "coupling": options.coupling,
                       "output_every": every},
            "stats": stats,
            "wall_time": stats["wall_time"],
            **({"controller": {"name": controller.name, "parameters": dict(controller.params), "states": [],
                               "called_from": called}} if controller is not None else {}),
        },
    )


__all__ = ["CHANNELS", "COUPLINGS", "ClosedLoopArm", "ControlLaw", "MODELS", "NonlinearOptions", "SENSORS",
           "TipKinematics", "nonlinear_model", "options_for", "sensors", "simulate", "tip_kinematics"]
