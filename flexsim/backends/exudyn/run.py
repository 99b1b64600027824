"""Stepping an exudyn arm: solver settings, inputs and controllers through the hooks, sensors -> Result.

The backend is handed resolved inputs (:mod:`flexsim.simulate.runner`): the
built arm, signal callables, the controller object, the equilibrium of the
initial state and the solver settings. Results carry the channel names, units
and signs of the custom backend (``shared/formats/measurement.md``); the
two-link channels are absolute (joint angles, end-effector position in the
base frame), not deviations from a configuration as in the linearized custom
model. Runs are checked for NaN at every step (exudyn reports success with NaN
results).

References
----------
M. Arnold, O. Brüls, "Convergence of the generalized-α scheme for
constrained mechanical systems", Multibody Syst. Dyn. 18 (2007) 185-202.
"""

from __future__ import annotations

import math
import time as _time
from typing import Callable, Mapping

import numpy as np

from flexsim import __version__
from flexsim.backends.exudyn.arm import STATIC_MULTIPLIER_SIGN, ExudynArm
from flexsim.backends.exudyn.coupling import ControllerCoupling
from flexsim.backends.exudyn.options import ExudynOptions
from flexsim.errors import IntegrationError, PluginError, ScenarioError
from flexsim.result import CHANNEL_UNITS, Result


def settings(exu, options: ExudynOptions, integrator: str, integrator_options: Mapping, dt: float, t_end: float):
    """exudyn's SimulationSettings for a fixed-step run of ``integrator`` from 0 to ``t_end``."""
    s = exu.SimulationSettings()
    ti = s.timeIntegration
    ti.numberOfSteps = int(round(t_end / dt))
    ti.endTime = float(t_end)
    ti.adaptiveStep = False  # a fixed step h, as the custom backend; a Newton failure ends the run
    ti.verboseMode = 0
    ti.newton.relativeTolerance = options.newton_relative_tolerance
    ti.newton.absoluteTolerance = options.newton_absolute_tolerance
    ti.newton.useModifiedNewton = True
    ga = ti.generalizedAlpha
    if integrator == "newmark":
        ga.useNewmark = True
        ga.newmarkBeta = float(integrator_options.get("beta", 0.25))
        ga.newmarkGamma = float(integrator_options.get("gamma", 0.5))
    elif integrator == "hht_alpha":
        ga.spectralRadius = float(integrator_options.get("spectral_radius", 0.9))
    else:
        raise PluginError(f"the exudyn backend runs integrators 'newmark' and 'hht_alpha'; got {integrator!r}")
    s.solution.file.write = False
    s.solution.sensors.active = False
    s.staticSolver.verboseMode = 0
    s.staticSolver.newton.relativeTolerance = 1e-8  # full Newton: 2 iterations; 1e-10 stalls at round-off
    s.staticSolver.newton.absoluteTolerance = 1e-10
    s.show.statistics = False
    s.show.computationTime = False
    s.linearSolver.solverType = exu.LinearSolverType.EigenSparse if options.sparse else exu.LinearSolverType.EXUdense
    return s


def _integrator_description(integrator: str, integrator_options: Mapping) -> str:
    if integrator == "newmark":
        return (f"exudyn GeneralizedAlpha with useNewmark (beta = {integrator_options.get('beta', 0.25)}, "
                f"gamma = {integrator_options.get('gamma', 0.5)}), index-3 constraints")
    return (f"exudyn GeneralizedAlpha (Chung-Hulbert, Arnold-Bruls) with spectralRadius = "
            f"{integrator_options.get('spectral_radius', 0.9)}, index-3 constraints")


def simulate(
    arm: ExudynArm,
    signals: Mapping[str, Callable],
    t_end: float,
    dt: float,
    controller=None,
    plant_model=None,
    integrator: str = "hht_alpha",
    integrator_options: Mapping[str, float] | None = None,
    output_every: int = 1,
    channels=None,
    keep_states: bool = False,
    progress=None,
    initial: Mapping | None = None,
    energy: bool = False,
) -> Result:
    """Integrate an exudyn arm from rest (or equilibrium) to ``t_end`` with the fixed step ``dt``.

    Parameters
    ----------
    arm
        Built by :func:`build` (one run per arm).
    signals
        Name -> signal r(t) for the inputs not driven by the controller and for the controller's references.
    t_end, dt
        End time and step [s]; dt must divide t_end.
    controller
        A :class:`flexsim.controllers.Controller` instance, or None (open loop).
    plant_model
        The custom backend's :class:`flexsim.model.form.Model` of the same arm, for controllers
        whose ``realization(plant)`` reads it (linear controllers).
    integrator, integrator_options
        ``"hht_alpha"`` (``spectral_radius``) or ``"newmark"`` (``beta``, ``gamma``), run as exudyn's
        generalized-α (module docstring of :mod:`flexsim.backends.exudyn`, docs/exudyn_backend.md).
    output_every
        Keep every k-th step.
    channels
        Channels to return (all when None).
    keep_states
        Also return fields (deflections at the nodes) and exudyn's coordinates as ``Result.fields``.
    progress
        Callback(fraction, t).
    initial
        ``{"hub_torque": τ0}``, ``{"contact_force": λ0}`` or both (τ0 the linear guess): start from
        the static equilibrium under that constant hub torque (constrained arm, :func:`equilibrate`);
        None: at rest, undeformed.
    energy
        Also return the channels ``kinetic_energy`` and ``potential_energy`` [J].

    Returns
    -------
    Result
        ``success`` False, with the reason, when exudyn's Newton iteration failed or a state became
        non-finite (exudyn itself reports success with NaN).
    """
    exu = arm.exu
    mbs = arm.mbs
    h = float(dt)
    steps = int(round(t_end / h))
    if steps < 1 or abs(steps * h - t_end) > 1e-9 * max(1.0, t_end):
        raise IntegrationError(f"step {h:g} s does not divide t_end = {t_end:g} s into whole steps")
    integrator_options = dict(integrator_options or {})
    driver = None
    if controller is not None:
        driver = ControllerCoupling(controller, arm.params, plant_model)
        unknown = [s for s in driver.sensors if s not in arm.channels]
        if unknown:
            raise PluginError(f"controller {controller.name!r} reads {unknown}, which the exudyn {arm.arm} arm does "
                              f"not measure; its channels: {sorted(arm.channels)}")
        bad = [a for a in driver.actuators if a not in arm.inputs]
        if bad:
            raise PluginError(f"controller {controller.name!r} drives {bad}, not inputs of the {arm.arm} arm; inputs: {list(arm.inputs)}")
    actuated = set(driver.actuators) if driver else set()
    open_loop = [name for name in arm.inputs if name not in actuated]
    references = tuple(driver.references) if driver else ()
    for name in signals:
        if name not in arm.inputs and name not in references:
            raise IntegrationError(f"signal {name!r} is neither an input of the arm ({list(arm.inputs)}) nor a reference of the controller ({list(references)})")
        if name in actuated:
            raise IntegrationError(f"input {name!r} is driven by the controller; it cannot also be given a signal")

    def signal(name: str, t: float) -> float:
        sig = signals.get(name)
        return 0.0 if sig is None else float(sig(t))

    sensors = tuple(driver.sensors) if driver else ()
    status = {"message": "", "failed": False, "t": 0.0, "exception": None}

    def commands(t: float, y_sensors: Mapping[str, float]) -> tuple[dict, dict]:
        """(actuator inputs, all controller outputs) at t."""
        u = {name: signal(name, t) for name in open_loop}
        extra = {}
        if driver is not None:
            y = dict(y_sensors)
            y.update({name: signal(name, t) for name in references})
            out = driver.outputs(t, y)
            missing = [a for a in driver.actuators if a not in out]
            if missing:
                raise PluginError(f"controller {controller.name!r} output() gave no value for {missing}")
            for name, value in out.items():
                (u if name in actuated else extra)[name] = value
        return u, extra

    # ----- initial state
    s = settings(exu, arm.options, integrator, integrator_options, h, t_end)
    if initial:
        equilibrate(arm, s, initial)
    y0 = arm.measure(sensors) if sensors else {}
    u0, extra0 = commands(0.0, y0)
    arm.apply(u0)
    implicit = arm.options.coupling == "implicit"
    last = {"extra": extra0}

    if implicit:
        cache: dict = {}

        def evaluate(t: float) -> dict:
            # once per Newton iteration: the loads of one iteration share a key of time and state
            q, v = arm._state()
            key = (t, q.tobytes(), v.tobytes())
            if cache.get("key") != key:
                y = arm._measure(q, v, sensors) if sensors else {}
                u, extra = commands(t, y)
                cache.update(key=key, u=u)
                last["extra"] = extra
                arm._values.update(u)
            return cache["u"]

        arm._user_function = evaluate

    # ----- recording
    names_all = list(arm.channels) + list(arm.inputs) + list(references)
    extra_names = sorted(set(extra0) | set(driver.units() if driver else {}))
    names_all += [n for n in extra_names if n not in names_all]
    if energy:
        names_all += ["kinetic_energy", "potential_energy"]
    if channels is not None:
        unknown = [c for c in channels if c not in names_all]
        if unknown:
            raise IntegrationError(f"channels {unknown} are not outputs of the exudyn {arm.arm} run; outputs: {names_all}")
        names = list(channels)
    else:
        names = names_all
    every = max(1, int(output_every))
    times: list[float] = []
    rows: dict[str, list[float]] = {n: [] for n in names}
    field_rows: dict[str, list[np.ndarray]] = {}
    measured = [n for n in names if n in arm.channels]
    report_every = max(1, steps // 200)

    def record(t: float) -> None:
        y = arm.measure(measured) if measured else {}
        y.update(arm.applied())
        for name in references:
            y[name] = signal(name, t)
        y.update(last["extra"])
        if energy:
            y["kinetic_energy"], y["potential_energy"] = arm.energy()
        times.append(t)
        for n in names:
            rows[n].append(y.get(n, np.nan))
        if keep_states:
            q, v = arm.coordinates()
            for key, value in {**arm.fields(), "state.q": q, "state.v": v}.items():
                field_rows.setdefault(key, []).append(np.asarray(value, dtype=float))

    def pre_step(mbs_, t: float) -> bool:
        # exudyn calls this with t = t_{n+1} while the state is still that of t_n: the sensors
        # are read at t_n and the output held over the step (module docstring)
        if driver is not None and driver.sample and not implicit and t < driver.next_sample - 1e-9 * h:
            return True  # a sampled controller holds its output between samples
        y = arm.measure(sensors) if sensors else {}
        if driver is not None and driver.nstates:
            # controller states: from the last evaluation to t with the sensors of t_n held
            y_ref = dict(y)
            y_ref.update({name: signal(name, driver.last_t) for name in references})
            driver.advance(driver.last_t, t - driver.last_t, y_ref)
            driver.last_t = t
        if implicit:
            return True  # the outputs are evaluated by the load user functions
        u, extra = commands(t, y)
        bad = [name for name, value in u.items() if not math.isfinite(value)]
        if bad:
            who = f"controller {controller.name!r}" if driver is not None and set(bad) & actuated else "the input signal"
            status.update(failed=True, t=t - h, message=f"{who} gave non-finite {', '.join(bad)} at t = {t:.6g} s")
            return False
        arm.apply(u)
        last["extra"] = extra
        if driver is not None:
            driver.last_t = t
            if driver.sample:
                driver.next_sample += driver.sample
        return True

    def post_step(mbs_, t: float) -> bool:
        k = int(round(t / h))
        q, v = arm._state()
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(v))):
            status.update(failed=True, t=t, message=f"non-finite state at t = {t:.6g} s (exudyn reported no error)")
            return False
        status["t"] = t
        if k % every == 0 or k == steps:
            record(t)
        if progress is not None and k % report_every == 0:
            progress(t / t_end, t)
        return True

    def guarded(hook):
        # exudyn wraps an exception raised in a user function (Ctrl-C included) into its own
        # ModelError: keep it, stop the solver, and raise it again unchanged after SolveDynamic
        def run_hook(mbs_, t):
            if status.get("exception") is not None:
                return False
            try:
                return hook(mbs_, t)
            except BaseException as exc:  # noqa: BLE001 (re-raised below)
                status["exception"] = exc
                return False

        return run_hook

    if implicit:
        evaluate_unguarded = arm._user_function

        def evaluate_guarded(t):
            try:
                return evaluate_unguarded(t)
            except BaseException as exc:  # noqa: BLE001 (re-raised below)
                if status["exception"] is None:
                    status["exception"] = exc
                return dict.fromkeys(arm.inputs, 0.0)

        arm._user_function = evaluate_guarded
    mbs.SetPreStepUserFunction(guarded(pre_step))
    mbs.SetPostStepUserFunction(guarded(post_step))
    arm._multiplier_sign = 1.0  # the dynamic solver recomputes the multipliers at t = 0
    wall0 = _time.perf_counter()
    try:
        ok = mbs.SolveDynamic(s, solverType=exu.DynamicSolverType.GeneralizedAlpha, storeSolver=True)
        solver_error = ""
    except exu.SolverError as exc:  # Newton did not converge with the fixed step
        ok, solver_error = False, str(exc)
    except Exception as exc:  # exudyn's wrapper of an exception in a user function
        if status.get("exception") is None:
            raise
        ok, solver_error = False, str(exc)
    finally:
        mbs.SetPreStepUserFunction(0)
        mbs.SetPostStepUserFunction(0)
        arm._user_function = None
    if status.get("exception") is not None:
        raise status["exception"]
    wall = _time.perf_counter() - wall0
    stats = {}
    try:
        it = mbs.sys["dynamicSolver"].it
        stats = {"steps": int(it.currentStepIndex), "newton_iterations": int(it.newtonStepsCount),
                 "jacobians": int(it.newtonJacobiCount), "wall_time": wall}
    except Exception:  # the solver object is absent after some failures
        stats = {"wall_time": wall}
    success = bool(ok) and not status["failed"]
    if status["failed"]:
        message = status["message"]
    elif not ok:
        message = (f"exudyn's Newton iteration did not converge at t = {status['t'] + h:.6g} s with the fixed step "
                   f"dt = {h:g} s ({solver_error or 'SolveDynamic returned False'}); try a smaller dt")
    else:
        message = f"finished: {steps} steps of {h:g} s"
    time_arr = np.asarray(times)
    data = {n: np.asarray(rows[n], dtype=float) for n in names}
    if success:
        bad = [n for n, values in data.items() if not np.all(np.isfinite(values))]
        if bad:
            success, message = False, f"non-finite values in channels {bad}"
    units = {n: arm.channels.get(n) or (driver.units().get(n) if driver else None) or CHANNEL_UNITS.get(n, "")
             for n in names}
    units.update({"kinetic_energy": "J", "potential_energy": "J"} if energy else {})
    units = {n: units[n] for n in names}
    roles = {n: ("input" if n in arm.inputs else "output") for n in names}
    fields = {k: np.vstack(v) for k, v in field_rows.items()} if keep_states else {}
    return Result(
        time=time_arr, channels=data, units=units, roles=roles, params=dict(arm.params), success=success,
        message=message, fields=fields,
        metadata={
            "flexsim_version": __version__,
            "solver": {
                "backend": "exudyn", "exudyn_version": getattr(exu, "__version__", ""), "integrator": integrator,
                "exudyn_integrator": _integrator_description(integrator, integrator_options), "dt": h,
                "t_end": float(t_end), **integrator_options, "elements": arm.elements, "beam": arm.options.beam,
                "axial_stiffness": [arm.options.EA(arm.params[k], arm.params[k.replace("EI", "length")])
                                    for k in sorted(arm.params) if k.endswith(".EI")],
                "coupling": arm.options.coupling, "output_every": every,
                "newton_relative_tolerance": arm.options.newton_relative_tolerance,
                "newton_absolute_tolerance": arm.options.newton_absolute_tolerance,
            },
            "stats": stats,
            "wall_time": wall,
            **({"controller": {"name": controller.name, "parameters": dict(controller.params),
                               "states": [f"x{i}" for i in range(int(getattr(controller, "nstates", 0)))],
                               "called_from": arm.options.coupling}} if controller is not None else {}),
        },
    )


def equilibrate(arm: ExudynArm, s, initial: Mapping[str, float]) -> None:
    """Bring the arm to the static equilibrium a resolved initial state asks for (constrained arm).

    ``initial`` holds constant inputs (``hub_torque`` [N m]) and channel targets
    (``contact_force`` [N]), as :class:`flexsim.simulate.initial.InitialState` resolves
    them from the linear statics; exudyn's (geometrically nonlinear) static solver is run
    under the inputs, which are corrected by a secant until the targets are met.
    """
    if arm.arm != "constrained_single_link":
        raise ScenarioError(f"initial.state = \"equilibrium\" is defined for the constrained arm only; got {arm.arm!r}")
    inputs = {k: float(v) for k, v in initial.items() if k in arm.inputs}
    targets = {k: float(v) for k, v in initial.items() if k not in arm.inputs}
    target = targets.get("contact_force")
    tau = inputs.get("hub_torque")
    if tau is None:  # no linear guess given: statics λ = τ/ℓ (Liu eq. 20)
        tau = target * arm.params["link.length"]
    for _ in range(3 if target is not None else 1):  # secant on the nonlinear statics, λ(τ) nearly linear
        arm.apply({"hub_torque": tau})
        solve_static(arm, s)
        if target is None:
            break
        lam = arm.measure(["contact_force"])["contact_force"]
        if lam == 0 or abs(lam - target) <= 1e-12 * max(1.0, abs(target)):
            break
        tau *= target / lam


def solve_static(arm: ExudynArm, s) -> None:
    """exudyn's static solver from the undeformed reference; multipliers read with the static sign afterwards."""
    exu = arm.exu
    sd = arm.mbs.systemData
    # start from the undeformed reference: from a converged state exudyn's relative Newton
    # criterion (relative to the initial residual) cannot be met and the solver stalls
    for setter, size in ((sd.SetODE2Coordinates, sd.ODE2Size()), (sd.SetODE2Coordinates_t, sd.ODE2Size()),
                         (sd.SetAECoordinates, sd.AEsize())):
        setter(np.zeros(size), exu.ConfigurationType.Initial)
    try:
        ok = arm.mbs.SolveStatic(s, updateInitialValues=True)
        arm._multiplier_sign = STATIC_MULTIPLIER_SIGN
    except exu.SolverError as exc:
        raise IntegrationError(f"exudyn's static solver failed for the initial equilibrium: {exc}") from None
    if not ok:
        raise IntegrationError("exudyn's static solver failed for the initial equilibrium")
