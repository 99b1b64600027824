"""Read and validate scenario files (TOML) into :class:`Scenario`.

A scenario says what is done with a model: which model file (and overrides
of its parameters), the input signals, the initial state, the controller,
the solver and the outputs. Every key, unit and default is documented in
``docs/scenario_files.md``.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from pathlib import Path

from flexsim.controllers import references_of
from flexsim.errors import FlexsimError, ModelFileError, ScenarioError, did_you_mean, located
from flexsim.files import modelfile
from flexsim.files.toml import read_toml
from flexsim.model.arms import ARMS, PARAMETER_GROUPS
from flexsim.simulate.integrators import INTEGRATORS
from flexsim.simulate.signals import signal_from_spec

#: allowed keys of each table, with their types (for messages)
SCHEMA: dict[str, dict[str, tuple[type, ...]]] = {
    "": {"name": (str,), "description": (str,), "model": (str,), "parameters": (dict,), "inputs": (dict,),
         "initial": (dict,), "controller": (dict,), "solver": (dict,), "outputs": (dict,)},
    "initial": {"state": (str,), "contact_force": (int, float), "hub_torque": (int, float),
                "perturbation": (dict,), "perturbation_shape": (str,)},
    "solver": {"backend": (str,), "integrator": (str,), "dt": (int, float), "t_end": (int, float),
               "elements": (int,), "beta": (int, float), "gamma": (int, float), "spectral_radius": (int, float),
               "compensator_modes": (int,), "model": (str,), "modes": (int,)},
    "outputs": {"channels": (list,), "every": (int,), "fields": (bool,)},
}
INITIAL_STATES = ("rest", "equilibrium")
BACKENDS = ("custom", "exudyn")

SOLVER_DEFAULTS = {"backend": "custom", "integrator": "newmark", "dt": 1e-4, "t_end": 1.0}
#: most time steps a run may take (t_end/dt): 1e8 steps of a 32-element arm take hours, and more would
#: need more than a few GiB for the stored channels alone
MAX_STEPS = 100_000_000


@dataclass(frozen=True)
class Scenario:
    """A validated scenario.

    Attributes
    ----------
    name
        Run name (file stem by default); the default archive is results/<name>.h5.
    model
        The model spec, with the scenario's parameter overrides applied.
    inputs
        Input name -> signal spec (a table of ``flexsim.simulate.signals``).
    initial
        Initial-state table (``state`` = rest | equilibrium, ...).
    controller
        Controller table (empty: open loop).
    solver
        Solver table with defaults filled in.
    outputs
        Outputs table.
    path, text
        The file and its text (as run, after command-line overrides).
    overrides
        Command-line ``--set`` assignments applied.
    """

    name: str
    model: modelfile.ModelSpec
    inputs: dict
    initial: dict
    controller: dict
    solver: dict
    outputs: dict
    description: str = ""
    path: str | None = None
    text: str = ""
    overrides: dict = field(default_factory=dict)


def _blame(where: str, key: str, overrides: dict) -> str:
    """``"--set"`` when the command line set ``key`` (or a key under it), else the scenario file ``where``."""
    if any(k == key or k.startswith(key + ".") for k in overrides):
        return f"{where}: --set"
    return where


def _check_table(where: str, table_name: str, table: dict, overrides: dict | None = None) -> None:
    allowed = SCHEMA[table_name]
    for key, value in table.items():
        dotted = f"{table_name}.{key}" if table_name else key
        if key not in allowed:
            raise ScenarioError(
                located(_blame(where, dotted, overrides or {}), dotted, f"unknown key{did_you_mean(key, allowed)}; allowed in "
                        f"{'[' + table_name + ']' if table_name else 'the top level'}: {', '.join(allowed)}")
            )
        types = allowed[key]
        if isinstance(value, bool) and bool not in types:
            ok = False
        else:
            ok = isinstance(value, types)
        if not ok:
            names = " or ".join(t.__name__.replace("dict", "table").replace("list", "array") for t in types)
            raise ScenarioError(located(_blame(where, dotted, overrides or {}), dotted, f"must be {names}; got {value!r}"))


def _set_dotted(data: dict, key: str, value, where: str) -> None:
    parts = key.split(".")
    node = data
    for part in parts[:-1]:
        node = node.setdefault(part, {})
        if not isinstance(node, dict):
            raise ScenarioError(located(where, key, f"{part!r} is not a table"))
    node[parts[-1]] = value


def parse(data: dict, path: str | None = None, text: str = "", overrides: dict | None = None) -> Scenario:
    """Validate the TOML tables of a scenario (see :func:`load`)."""
    where = path or "<scenario>"
    data = copy.deepcopy(data)
    overrides = dict(overrides or {})
    model_overrides: dict = {}
    for key, value in overrides.items():
        if key.split(".")[0] in PARAMETER_GROUPS + ("mesh",):
            model_overrides[key] = value
        else:
            _set_dotted(data, key, value, f"{where}: --set")
    _check_table(where, "", data, overrides)
    for table in ("initial", "solver", "outputs"):
        _check_table(where, table, data.get(table, {}), overrides)
    if "model" not in data:
        raise ScenarioError(located(where, "model", "missing: the model file, e.g. model = \"../models/liu2016.toml\""))
    run_name = str(data.get("name") or (Path(path).stem if path else "scenario"))
    if not run_name or "/" in run_name or "\\" in run_name or run_name in (".", "..") or "\0" in run_name:
        raise ScenarioError(located(_blame(where, "name", overrides), "name", f"{run_name!r} is not a run name: it names the "
                                    "archive results/<name>.h5 and must hold no path separator; use -o for another place"))
    base = Path(path).parent if path else Path(".")
    if not str(data["model"]).strip():
        raise ScenarioError(located(where, "model", "is empty; give the model file, e.g. model = \"../models/liu2016.toml\""))
    model_path = (base / data["model"]).resolve() if not Path(data["model"]).is_absolute() else Path(data["model"])
    if model_path.exists() and not model_path.is_file():
        raise ScenarioError(located(where, "model", f"{data['model']!r} is not a file (looked at {model_path}); "
                                    "give the model file, e.g. model = \"../models/liu2016.toml\""))
    if not model_path.exists():
        raise ScenarioError(
            located(where, "model", f"model file {data['model']!r} not found (looked for {model_path}); "
                    "paths are relative to the scenario file")
        )
    try:
        spec = modelfile.load(model_path)
        params = {**{k: v for k, v in data.get("parameters", {}).items()}, **model_overrides}
        solver_elements = data.get("solver", {}).get("elements")
        if solver_elements is not None and "mesh.elements" not in params:
            spec = spec.with_overrides({"solver.elements": solver_elements}, where=_blame(where, "solver.elements", overrides))
        if params:
            spec = spec.with_overrides(params, where=f"{where}: parameters" if not model_overrides else f"{where}: --set")
    except ModelFileError as exc:
        raise ScenarioError(str(exc)) from None
    solver = {**SOLVER_DEFAULTS, **data.get("solver", {})}
    if solver["backend"] not in BACKENDS:
        raise ScenarioError(located(where, "solver.backend", f"unknown backend {solver['backend']!r}{did_you_mean(solver['backend'], BACKENDS)}; allowed: {', '.join(BACKENDS)}"))
    if solver["integrator"] not in INTEGRATORS:
        raise ScenarioError(located(where, "solver.integrator", f"unknown integrator {solver['integrator']!r}{did_you_mean(solver['integrator'], INTEGRATORS)}; allowed: {', '.join(sorted(INTEGRATORS))}"))
    declared = {p.name: p for p in getattr(INTEGRATORS[solver["integrator"]], "parameters", ())}
    for key in sorted({p.name for cls in INTEGRATORS.values() for p in getattr(cls, "parameters", ())}):
        if key in solver and key not in declared:
            raise ScenarioError(located(where, f"solver.{key}", f"is not an option of integrator {solver['integrator']!r}; its options: {', '.join(declared) or 'none'}"))
        fault = declared[key].check(solver[key]) if key in solver else None
        if fault:
            raise ScenarioError(located(_blame(where, f"solver.{key}", overrides), f"solver.{key}", fault))
    if "beta" in declared and "beta" in solver and not solver["beta"] > 0:
        raise ScenarioError(located(_blame(where, "solver.beta", overrides), "solver.beta",
                                    f"must be > 0; got {solver['beta']!r}: beta = 0 is the explicit central-difference "
                                    "method, which this implicit Newmark solver cannot take (it divides by beta); "
                                    "use beta = 0.25 (average acceleration, Newmark 1959)"))
    dt, t_end = float(solver["dt"]), float(solver["t_end"])
    if not math.isfinite(dt) or not dt > 0:
        raise ScenarioError(located(_blame(where, "solver.dt", overrides), "solver.dt", f"must be a finite number > 0 [s]; got {dt!r}"))
    if not math.isfinite(t_end) or not t_end > 0:
        raise ScenarioError(located(_blame(where, "solver.t_end", overrides), "solver.t_end", f"must be a finite number > 0 [s]; got {t_end!r}"))
    if t_end / dt > MAX_STEPS:
        raise ScenarioError(located(_blame(where, "solver.t_end", overrides), "solver.t_end",
                                    f"t_end/dt = {t_end / dt:.3g} steps exceeds the limit of {MAX_STEPS:.0e} steps; "
                                    "shorten t_end or lengthen dt"))
    if dt > t_end:
        raise ScenarioError(located(where, "solver.dt", f"step {dt:g} s is larger than the end time solver.t_end = {t_end:g} s; choose dt <= t_end (e.g. dt = {t_end / 1000:g})"))
    steps = t_end / dt
    if abs(steps - round(steps)) > 1e-6 * max(1.0, steps):
        raise ScenarioError(located(where, "solver.dt", f"step {dt:g} s does not divide t_end = {t_end:g} s into whole steps; choose t_end/dt a whole number"))
    outputs = dict(data.get("outputs", {}))
    every = outputs.get("every", 1)
    if every < 1:
        raise ScenarioError(located(_blame(where, "outputs.every", overrides), "outputs.every", f"must be >= 1; got {every}"))
    if round(steps) // every < 1:
        raise ScenarioError(located(_blame(where, "outputs.every", overrides), "outputs.every",
                                    f"keeping every {every}th of {round(steps)} steps stores fewer than 2 samples; "
                                    f"choose every <= {max(1, round(steps) // 2)}"))
    if "channels" in outputs:
        channels = outputs["channels"]
        if not channels or not all(isinstance(c, str) for c in channels):
            raise ScenarioError(located(_blame(where, "outputs.channels", overrides), "outputs.channels",
                                        f"must be a non-empty array of channel names; got {channels!r} "
                                        "(leave the key out to store every channel)"))
    initial = dict(data.get("initial", {}))
    state = initial.get("state", "rest")
    if state not in INITIAL_STATES:
        raise ScenarioError(located(where, "initial.state", f"unknown state {state!r}{did_you_mean(state, INITIAL_STATES)}; allowed: {', '.join(INITIAL_STATES)}"))
    if state == "rest" and ({"contact_force", "hub_torque"} & set(initial)):
        raise ScenarioError(located(where, "initial.state", "contact_force/hub_torque need state = \"equilibrium\""))
    shape = initial.get("perturbation_shape", "static")
    if shape not in ("static", "coordinate"):
        raise ScenarioError(located(where, "initial.perturbation_shape", f"unknown shape {shape!r}{did_you_mean(shape, ('static', 'coordinate'))}; allowed: static (the other coordinates relax statically), coordinate (only the named coordinate moves)"))
    if state == "equilibrium" and len({"contact_force", "hub_torque"} & set(initial)) != 1:
        raise ScenarioError(located(where, "initial", "state = \"equilibrium\" needs exactly one of contact_force [N] or hub_torque [N m]"))
    inputs = data.get("inputs", {})
    controller = dict(data.get("controller", {}))
    arm_inputs = tuple(ARMS[spec.arm].INPUTS) + references_of(controller, where, base)
    for name, sig in inputs.items():
        if name not in arm_inputs:
            raise ScenarioError(located(where, f"inputs.{name}", f"not an input of arm {spec.arm!r} nor a reference of the controller{did_you_mean(name, arm_inputs)}; allowed: {', '.join(arm_inputs)}"))
        if not isinstance(sig, dict):
            raise ScenarioError(located(where, f"inputs.{name}", "must be a signal table, e.g. {type = \"constant\", value = 0.9}"))
        _build_signal(sig, f"{where}: inputs.{name}", base)
    return Scenario(
        name=run_name,
        model=spec,
        inputs=inputs,
        initial=initial,
        controller=controller,
        solver=solver,
        outputs=outputs,
        description=str(data.get("description", "")),
        path=path,
        text=text,
        overrides=overrides,
    )


def _build_signal(spec: dict, where: str, base: Path):
    spec = dict(spec)
    if spec.get("type") == "table" and "file" in spec and not Path(spec["file"]).is_absolute():
        spec["file"] = str((base / spec["file"]).resolve())
    try:
        return signal_from_spec(spec, where)
    except ScenarioError:
        raise
    except FlexsimError as exc:
        raise ScenarioError(f"{where}: {exc}") from None


def signals(scenario: Scenario) -> dict:
    """Input name -> signal callable of a scenario."""
    base = Path(scenario.path).parent if scenario.path else Path(".")
    where = scenario.path or scenario.name
    return {name: _build_signal(sig, f"{where}: inputs.{name}", base) for name, sig in scenario.inputs.items()}


def load(path: str | Path, overrides: dict | None = None) -> Scenario:
    """Read and validate a scenario file; ``overrides`` are ``--set`` assignments.

    Raises
    ------
    ScenarioError
        Missing or invalid file, unknown key (with the nearest valid key),
        wrong type, missing model file, a step larger than the end time; the
        message names the file, the key and the fix.
    """
    data, text = read_toml(path, ScenarioError, "scenario file")
    return parse(data, str(path), text, overrides)
