"""Run a scenario: model, controller, initial state, solver -> :class:`Result` with provenance."""

from __future__ import annotations

import time as _time

import numpy as np

from flexsim import __version__
from flexsim.files import modelfile, scenario as scenario_mod
from flexsim.errors import ScenarioError, located
from flexsim.model.form import Model
from flexsim.result import Result
from flexsim.simulate.driver import simulate
from flexsim.linear.statics import static_outputs, static_state


def initial_state(model: Model, sc: scenario_mod.Scenario) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(q0, v0, z0) of a scenario's ``[initial]`` table.

    ``state = "rest"``: everything zero. ``state = "equilibrium"``: the static
    state under the constant hub torque that gives ``contact_force`` [N]
    (or under ``hub_torque`` [N m]). ``perturbation`` adds offsets to
    coordinates read by single channels, e.g. ``{hub_angle = -0.1}`` [rad].
    """
    where = sc.path or sc.name
    init = sc.initial
    n2, n1 = model.n2, model.n1
    q0, v0, z0 = np.zeros(n2), np.zeros(n2), np.zeros(n1)
    if init.get("state", "rest") == "equilibrium":
        j = model.input_index(model.inputs[0])
        unit = np.zeros(model.nr)
        unit[j] = 1.0
        if "hub_torque" in init:
            r = unit * float(init["hub_torque"])
        else:
            per_unit = static_outputs(model, unit).get("contact_force")
            if not per_unit:
                raise ScenarioError(located(where, "initial.contact_force", "this model has no contact force; use hub_torque"))
            r = unit * float(init["contact_force"]) / per_unit
        q0, _, z0 = static_state(model, r)
    for channel, offset in init.get("perturbation", {}).items():
        ch = model.channels.get(channel)
        if ch is None or ch.q is None or np.count_nonzero(ch.q) != 1:
            allowed = [n for n, c in model.channels.items() if c.q is not None and np.count_nonzero(c.q) == 1]
            raise ScenarioError(located(where, f"initial.perturbation.{channel}", f"must be a coordinate channel; allowed: {', '.join(allowed)}"))
        if not isinstance(offset, (int, float)) or isinstance(offset, bool):
            raise ScenarioError(located(where, f"initial.perturbation.{channel}", f"must be a number; got {offset!r}"))
        i = int(np.flatnonzero(ch.q)[0])
        delta = float(offset) / ch.q[i]
        if init.get("perturbation_shape", "static") == "static":
            q0 = q0 + _static_shape(model, i, delta)
        else:
            q0[i] += delta
    return q0, v0, z0


def _static_shape(model: Model, i: int, delta: float) -> np.ndarray:
    """Change of q when coordinate i moves by ``delta`` and the others relax statically.

    Minimizes the strain energy under the position constraints: K d + G^T mu + e_i nu = 0,
    G d = 0, d_i = delta. The link thus keeps a deflection that fits the pinned tip (a
    perturbation of the hub angle alone would put a kink into the first element, whose
    forces grow without bound as the mesh is refined).
    """
    import scipy.linalg as la

    n2, mp = model.n2, model.m_pos
    K, G = model.block("K"), model.block("G")
    e = np.zeros((1, n2))
    e[0, i] = 1.0
    A = np.block([[K, G.T, e.T], [G, np.zeros((mp, mp + 1))], [e, np.zeros((1, mp + 1))]])
    rhs = np.zeros(n2 + mp + 1)
    rhs[-1] = delta
    return la.solve(A, rhs)[:n2]


def run(sc: scenario_mod.Scenario, progress=None) -> Result:
    """Simulate a scenario and return its Result, provenance in ``metadata``."""
    wall0 = _time.perf_counter()
    model = modelfile.build(sc.model)
    signals = scenario_mod.signals(sc)
    controller_info = {}
    solver = sc.solver
    if sc.controller and solver["backend"] == "custom":
        from flexsim.controllers import close_loop

        model, signals, controller_info = close_loop(model, sc.controller, signals, sc)
    if solver["backend"] != "custom":
        from flexsim.backends.exudyn import run_scenario

        result = run_scenario(sc, progress=progress)
        controller_info = result.metadata.get("controller", {})
    else:
        q0, v0, z0 = initial_state(model, sc)
        init = model.info.get("controller_initializer")
        if init is not None:
            from flexsim.simulate.driver import input_function

            z0 = init(model, q0, v0, z0, input_function(model, signals)(np.array([0.0]))[0])
        options = {k: solver[k] for k in ("beta", "gamma", "spectral_radius") if k in solver}
        result = simulate(
            model, signals, float(solver["t_end"]), float(solver["dt"]), integrator=solver["integrator"],
            options=options, q0=q0, v0=v0, z0=z0, output_every=int(sc.outputs.get("every", 1)),
            channels=sc.outputs.get("channels"), keep_states=bool(sc.outputs.get("fields", False)), progress=progress,
        )
    result.metadata.update(
        {
            "name": sc.name,
            "arm": sc.model.arm,
            "scenario_path": sc.path or "",
            "scenario_text": sc.text,
            "scenario_overrides": {k: v for k, v in sc.overrides.items()},
            "model_path": sc.model.path or "",
            "model_text": sc.model.text,
            "model_effects": list(sc.model.effects),
            "controller": controller_info,
            "initial_state": sc.initial.get("state", "rest"),
            "flexsim_version": __version__,
            "wall_time": _time.perf_counter() - wall0,
        }
    )
    result.metadata.setdefault("solver", {}).update({k: v for k, v in solver.items()})
    if "field_coordinates" in model.info and sc.outputs.get("fields"):
        result.metadata["field_coordinates"] = {k: np.asarray(v).tolist() for k, v in model.info["field_coordinates"].items()}
    return result
