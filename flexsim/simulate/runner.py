"""Run a scenario: resolve it once into a plain value, then step it (custom integrator or a backend) -> Result.

The one driver chain::

    Scenario --resolve--> ResolvedScenario --execute--> Result (+ provenance)

:func:`resolve` builds the model with its effects, the input signals, the
controller (its parameters checked once, by their declarations) closed into the
model for the custom integrator or handed as an object to a backend, the
initial state and the solver settings. :func:`execute` runs that value with
:func:`flexsim.simulate.driver.simulate` or hands it to the exudyn backend.
:mod:`flexsim.studies.poles` reads the closed loop of the same value.
"""

from __future__ import annotations

import time as _time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from flexsim import __version__
from flexsim.backends import exudyn as exudyn_backend
from flexsim.controllers import close, resolve_controller
from flexsim.controllers.base import Controller
from flexsim.errors import FlexsimError, PluginError, ScenarioError, did_you_mean, located
from flexsim.files import modelfile, scenario as scenario_mod
from flexsim.model.arms import ARMS
from flexsim.model.form import Model
from flexsim.result import Result
from flexsim.simulate.driver import input_function, simulate, stop_at_nonfinite
from flexsim.simulate.initial import InitialState, initial_state
from flexsim.simulate import two_link_run
from flexsim.simulate.integrators import get_integrator


@dataclass(frozen=True)
class ResolvedScenario:
    """Everything a run needs, resolved from a scenario: no files, no tables left to interpret.

    Change with :func:`dataclasses.replace` (e.g. ``backend_options`` of a benchmark).

    Attributes
    ----------
    arm, params, elements
        Arm kind, its physical parameters by dotted name [SI] and beam elements per link.
    plant
        The arm's model with its effects (open loop).
    model
        What the custom integrator steps: the plant with the controller closed into it
        (the plant itself when open loop or on another backend).
    signals
        Input or reference name -> signal r(t), for the inputs of ``model`` (custom) or the plant and
        the controller's references (backend).
    controller
        The controller object (None: open loop); closed into ``model`` on the custom backend.
    controller_info
        ``name``, ``parameters`` and ``states`` of the controller (custom backend).
    initial
        The initial state (coordinates of ``model``; the equilibrium's inputs and targets).
    backend, integrator, dt, t_end, integrator_options
        Solver settings [s].
    backend_options
        Settings of the backend (:class:`flexsim.backends.exudyn.ExudynOptions`), of the nonlinear two-link
        arm on the custom one (:class:`flexsim.simulate.two_link_run.NonlinearOptions`), else None.
    output_every, channels, keep_states
        Outputs: every k-th step, the channels (all when None), the coordinates and fields.
    provenance
        Scenario and model texts, names and paths for the Result's metadata.
    solver
        The scenario's ``[solver]`` table, as recorded in the metadata.
    """

    arm: str
    params: dict
    elements: int
    plant: Model
    model: Model
    signals: dict
    controller: Controller | None
    controller_info: dict
    initial: InitialState
    backend: str
    integrator: str
    dt: float
    t_end: float
    integrator_options: dict
    backend_options: object | None
    output_every: int
    channels: tuple[str, ...] | None
    keep_states: bool
    provenance: dict = field(default_factory=dict)
    solver: dict = field(default_factory=dict)


def resolve(sc: scenario_mod.Scenario) -> ResolvedScenario:
    """Resolve a scenario once: model, signals, controller, initial state, solver settings.

    Raises
    ------
    ScenarioError
        A controller or initial state the scenario's backend cannot run.
    PluginError
        The custom backend gets a controller without a linear realization.
    """
    where = sc.path or sc.name
    base = Path(sc.path).parent if sc.path else Path(".")
    solver = sc.solver
    backend = solver["backend"]
    nonlinear = two_link_run.nonlinear_model(solver, sc.model.arm, where)
    if (backend == "exudyn" or nonlinear) and sc.model.effects:
        names = [e.get("name") for e in sc.model.effects]
        raise ScenarioError(located(where, "model", f"effects {names} of the model file are not modelled by the exudyn "
                                    "backend; run with solver.backend = \"custom\" or remove them"))
    try:
        plant = modelfile.build(sc.model)
    except FlexsimError as exc:
        raise ScenarioError(located(where, "model", str(exc))) from None
    signals = scenario_mod.signals(sc)
    _check_channels(sc, plant, where)
    controller = resolve_controller(sc.controller, where, base) if sc.controller else None
    model, info, backend_options = plant, {}, None
    if nonlinear:  # the nonlinear two-link arm: the controller called as on a backend (two_link_run)
        table = {k: v for k, v in sc.initial.items() if k not in ("perturbation", "perturbation_shape")}
        initial = initial_state(plant, table, where, coordinates=False)
        backend_options = two_link_run.options_for(solver, int(sc.model.elements), sc.initial, where)
    elif backend == "custom":
        try:
            if controller is not None:
                model, signals, info = close(plant, controller, signals)
            initial = initial_state(model, sc.initial, where)
            initializer = model.info.get("controller_initializer")
            if initializer is not None:
                r0 = input_function(model, signals)(np.array([0.0]))[0]
                initial = replace(initial, z=initializer(model, initial.q, initial.v, initial.z, r0))
        except KeyError as exc:
            raise _wrong_arm(sc, exc, where) from None
    else:
        # the backend reaches the equilibrium with its own statics; a perturbation is its configuration
        table = {k: v for k, v in sc.initial.items() if k not in ("perturbation", "perturbation_shape")}
        initial = initial_state(plant, table, where, coordinates=False)
        backend_options = exudyn_backend.options_for(sc.model.arm, sc.initial.get("perturbation", {}), where)
    return ResolvedScenario(
        arm=sc.model.arm, params=dict(sc.model.params), elements=int(sc.model.elements), plant=plant, model=model, signals=signals, controller=controller, controller_info=info, initial=initial,
        backend=backend, integrator=solver["integrator"], dt=float(solver["dt"]), t_end=float(solver["t_end"]),
        # the options are the integrator's own ``parameters`` declarations (checked by files/scenario.py)
        integrator_options={p.name: solver[p.name] for p in getattr(get_integrator(solver["integrator"]),
                                                                     "parameters", ()) if p.name in solver},
        backend_options=backend_options, output_every=int(sc.outputs.get("every", 1)),
        channels=sc.outputs.get("channels"), keep_states=bool(sc.outputs.get("fields", False)),
        provenance={
            "name": sc.name,
            "arm": sc.model.arm,
            "scenario_path": sc.path or "",
            "scenario_text": sc.text,
            "scenario_overrides": dict(sc.overrides),
            "model_path": sc.model.path or "",
            "model_text": sc.model.text,
            "model_effects": list(sc.model.effects),
        },
        solver=dict(solver),
    )


def _check_channels(sc: scenario_mod.Scenario, plant: Model, where: str) -> None:
    """``outputs.channels`` must name channels of the model (with the nearest name suggested)."""
    known = list(plant.channels)
    for name in sc.outputs.get("channels") or ():
        if name not in plant.channels:
            blame = f"{where}: --set" if "outputs.channels" in sc.overrides else where
            raise ScenarioError(located(blame, "outputs.channels", f"unknown channel {name!r} of arm {sc.model.arm!r}"
                                        f"{did_you_mean(name, known)}; known: {', '.join(known)}"))


def _wrong_arm(sc: scenario_mod.Scenario, exc: KeyError, where: str) -> ScenarioError:
    """A controller that looked up a parameter or channel the scenario's arm does not have."""
    key = exc.args[0] if exc.args else ""
    owners = [arm for arm, module in ARMS.items()
              if key in {p.name for p in module.PARAMETERS} | {c.name for c in module.CHANNELS}]
    for_arm = f"; it is written for the {' or '.join(owners)} arm" if owners else ""
    name = sc.controller.get("name", "") if sc.controller else ""
    return ScenarioError(located(where, "controller", f"controller {name!r} needs {key!r}, which the "
                                 f"{sc.model.arm} arm of model {sc.model.path or sc.model.name} does not have"
                                 f"{for_arm}; point model at a model file of that arm"))


def execute(rs: ResolvedScenario, progress=None) -> Result:
    """Run a resolved scenario on its backend; the Result's metadata says how it was obtained."""
    if isinstance(rs.backend_options, two_link_run.NonlinearOptions):
        result = two_link_run.simulate(rs.params, rs.controller, rs.signals, rs.t_end, rs.dt, rs.backend_options,
                                       output_every=rs.output_every, channels=rs.channels,
                                       keep_states=rs.keep_states, progress=progress)
        controller_info = result.metadata.get("controller", {})
    elif rs.backend == "custom":
        x0 = rs.initial
        result = simulate(
            rs.model, rs.signals, rs.t_end, rs.dt, integrator=rs.integrator, options=rs.integrator_options,
            q0=x0.q, v0=x0.v, z0=x0.z, output_every=rs.output_every, channels=rs.channels,
            keep_states=rs.keep_states, progress=progress,
        )
        controller_info = rs.controller_info
    else:
        arm = exudyn_backend.build(rs.arm, rs.params, rs.elements, rs.backend_options)
        equilibrium = {**rs.initial.inputs, **rs.initial.targets} if rs.initial.state == "equilibrium" else None
        result = exudyn_backend.simulate(
            arm, rs.signals, rs.t_end, rs.dt, controller=rs.controller, plant_model=rs.plant,
            integrator=rs.integrator, integrator_options=rs.integrator_options, output_every=rs.output_every,
            channels=rs.channels, keep_states=rs.keep_states, progress=progress, initial=equilibrium,
        )
        controller_info = result.metadata.get("controller", {})
    stop_at_nonfinite(result)
    result.metadata.update(rs.provenance)
    result.metadata.update({"controller": controller_info, "initial_state": rs.initial.state,
                            "flexsim_version": __version__})
    # the nonlinear arm keeps its own integrator's settings over the scenario's (those of the exudyn backend)
    own = dict(result.metadata.get("solver", {})) if isinstance(rs.backend_options, two_link_run.NonlinearOptions) else {}
    result.metadata.setdefault("solver", {}).update({**rs.solver, **own})
    if "field_coordinates" in rs.model.info and rs.keep_states:
        result.metadata["field_coordinates"] = {k: np.asarray(v).tolist()
                                                for k, v in rs.model.info["field_coordinates"].items()}
    return result


def run(sc: scenario_mod.Scenario, progress=None) -> Result:
    """Simulate a scenario and return its Result, provenance in ``metadata``."""
    wall0 = _time.perf_counter()
    where = sc.path or sc.name
    try:
        result = execute(resolve(sc), progress=progress)
    except ScenarioError:
        raise
    except FlexsimError as exc:  # integrator options, an unstable loop or step: name the scenario and its [solver]
        # the same kind of error (callers catch IntegrationError, PluginError), now naming the scenario file
        text = str(exc)
        if text.startswith(str(where)):
            raise
        if isinstance(exc, PluginError):  # a plugin (controller, effect, signal) and its file name themselves
            raise PluginError(located(where, None, text)) from None
        blame = f"{where}: --set" if any(k.startswith("solver.") for k in sc.overrides) else where
        raise type(exc)(located(blame, "solver", text)) from None
    result.metadata["wall_time"] = _time.perf_counter() - wall0
    return result
