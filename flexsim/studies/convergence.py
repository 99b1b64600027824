"""Refinement studies against exact solutions: mesh (eigenfrequencies) and step (time responses)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from flexsim.errors import FlexsimError
from flexsim.exact import closed_loop_response, open_loop_response
from flexsim.files import modelfile
from flexsim.files import scenario as scenario_mod
from flexsim.linear import modal
from flexsim.studies import poles as loop
from flexsim.model.arms import ARMS
from flexsim.model.arms.constrained_single_link import exact_parameters
from flexsim.simulate import runner
from flexsim.simulate.driver import simulate
from flexsim.simulate.signals import Exponentials

#: mesh levels of the frequency study (issue 2)
ELEMENT_LEVELS = (2, 4, 8, 16, 32, 64)
#: steps of the time study [s]: halved from 4 ms
STEP_LEVELS = (4e-3, 2e-3, 1e-3, 5e-4, 2.5e-4, 1.25e-4)


def observed_orders(h: np.ndarray, err: np.ndarray) -> list:
    """log(e_k/e_{k+1}) / log(h_k/h_{k+1}) between consecutive levels (None where undefined)."""
    out = []
    for k in range(len(h) - 1):
        e0, e1 = err[k], err[k + 1]
        if e0 is None or e1 is None or not (e0 > 0 and e1 > 0):
            out.append(None)
        else:
            out.append(float(np.log(e0 / e1) / np.log(h[k] / h[k + 1])))
    return out


def _arm_with_exact(spec):
    arm = ARMS[spec.arm]
    if not hasattr(arm, "exact_frequencies") or spec.effects:
        raise FlexsimError(
            f"{spec.path or spec.name}: arm {spec.arm!r}{' with effects' if spec.effects else ''} has no exact solution "
            "to converge against"
        )
    return arm


def frequency_study(spec: modelfile.ModelSpec, levels=ELEMENT_LEVELS, modes: int = 6) -> dict:
    """Relative error of the first ``modes`` FE frequencies against the exact ones, per mesh level.

    Returns ``{"elements", "exact_frequencies_hz", "frequencies_hz", "relative_error", "observed_order"}``;
    ``relative_error[level][mode]`` is None where the mesh has fewer modes.
    """
    arm = _arm_with_exact(spec)
    exact = np.asarray(arm.exact_frequencies(spec.params, modes))
    freqs, errors = [], []
    for n in levels:
        omega, _ = modal.natural_frequencies(modelfile.build(replace(spec, elements=int(n))), modes)
        row_f = [float(w / (2 * np.pi)) for w in omega] + [None] * (modes - omega.size)
        row_e = [float(abs(w - e) / e) for w, e in zip(omega, exact)] + [None] * (modes - omega.size)
        freqs.append(row_f)
        errors.append(row_e)
    h = 1.0 / np.asarray(levels, dtype=float)
    per_mode = [observed_orders(h, [errors[k][j] for k in range(len(levels))]) for j in range(modes)]
    orders = [[per_mode[j][k] for j in range(modes)] for k in range(len(levels) - 1)]
    return {
        "elements": list(levels),
        "exact_frequencies_hz": (exact / (2 * np.pi)).tolist(),
        "frequencies_hz": freqs,
        "relative_error": errors,
        "observed_order": orders,
    }


def smooth_torque(amplitude: float = 0.9, rise: float = 0.5):
    """Raised-cosine ramp 0 -> ``amplitude`` [N m] over ``rise`` [s], then held."""

    def tau(t):
        t = np.asarray(t, dtype=float)
        return np.where(t < rise, amplitude * 0.5 * (1.0 - np.cos(np.pi * np.clip(t, 0, rise) / rise)), amplitude)

    return tau


TIME_CHANNELS = ("hub_angle", "contact_force", "root_moment")


def time_study(
    spec: modelfile.ModelSpec,
    steps=STEP_LEVELS,
    t_end: float = 2.0,
    amplitude: float = 0.9,
    rise: float = 0.5,
    integrator: str = "newmark",
    options=None,
) -> dict:
    """Max error of θ, λ, root moment against the exact open-loop response as the step is halved.

    The FE mesh is the spec's; errors are compared on the grid of the
    coarsest step and given relative to each signal's peak.
    """
    arm = _arm_with_exact(spec)
    tau = smooth_torque(amplitude, rise)
    coarse = max(steps)
    t_out = np.arange(0.0, t_end + 0.5 * coarse, coarse)
    exact = open_loop_response(arm.exact_parameters(spec.params), tau, t_out)
    model = modelfile.build(spec)
    max_error = {name: [] for name in TIME_CHANNELS}
    peaks = {name: float(np.abs(exact[name]).max()) for name in TIME_CHANNELS}
    for dt in steps:
        every = int(round(coarse / dt))
        res = simulate(model, {"hub_torque": tau}, t_end, dt, integrator=integrator, options=options,
                       output_every=every, channels=TIME_CHANNELS)
        for name in TIME_CHANNELS:
            max_error[name].append(float(np.abs(res.channels[name] - exact[name]).max() / peaks[name]))
    orders = {name: observed_orders(np.asarray(steps), max_error[name]) for name in TIME_CHANNELS}
    return {
        "dt": list(steps),
        "elements": spec.elements,
        "max_error": max_error,
        "observed_order": orders,
        "error_measure": "max over t of |simulated - exact| / max |exact|",
        "input": f"raised-cosine ramp to {amplitude} N m in {rise} s, held; {t_end} s",
    }


#: refinement levels of the closed-loop study: (elements, step [s]), both halved
LOOP_LEVELS = ((8, 5e-4), (16, 2.5e-4), (32, 1.25e-4))
LOOP_CHANNELS = ("contact_force", "virtual_contact_force", "hub_angle", "hub_torque", "control_input")


def loop_study(sc, levels=LOOP_LEVELS, output_dt: float = 1e-3) -> dict:
    """Closed-loop refinement study of a Liu force-control scenario against the exact solution.

    Elements (plant and compensator) and the step are refined together; at
    each level: the max error of λ, f, θ, τ, u against the exact closed-loop
    response (flexsim.exact.closed_loop_response) on a common output grid,
    and the relative error of the first poles against the roots of eq. 56.
    """
    loop.require_liu(sc)
    ref = sc.inputs.get("contact_force_reference", {})
    if ref.get("type") != "exponentials":
        raise FlexsimError(f"{sc.path or sc.name}: the exact closed-loop response needs an 'exponentials' contact_force_reference")
    lam_d = Exponentials(constant=ref.get("constant", 0.0), terms=tuple(tuple(t) for t in ref.get("terms", ())))
    if sc.initial.get("state", "rest") != "rest":
        raise FlexsimError(f"{sc.path or sc.name}: the exact closed-loop response starts from rest (initial.state = \"rest\")")
    t_end = float(sc.solver["t_end"])
    t = np.arange(0.0, t_end + 0.5 * output_dt, output_dt)
    c = sc.controller
    exact = closed_loop_response(exact_parameters(sc.model.params), c.get("k", 0.7), c["kp"], c["kd"], lam_d, t)
    errors = {name: [] for name in LOOP_CHANNELS}
    pole_err = []
    for elements, dt in levels:
        every = int(round(output_dt / dt))
        lvl = scenario_with(sc, {"mesh.elements": elements, "solver.dt": dt, "outputs.every": every})
        res = runner.run(lvl)
        for name in LOOP_CHANNELS:
            errors[name].append(float(np.abs(res.channels[name] - exact[name]).max()))
        data = loop.loop_poles(lvl)
        fe = np.array([complex(*z) for z in data["poles"]])
        ex = np.array([complex(*z) for z in data["exact_poles"]])
        fe, ex = fe[fe.imag >= 0][:7], ex[ex.imag >= 0][:7]
        pole_err.append(float((np.abs(fe - ex) / np.abs(ex)).max()))
    h = np.array([dt for _, dt in levels])
    return {
        "levels": [{"elements": n, "dt": dt} for n, dt in levels],
        "max_error": errors,
        "units": {name: "N" if "force" in name else ("rad" if name == "hub_angle" else "N m") for name in LOOP_CHANNELS},
        "observed_order": {name: observed_orders(h, errors[name]) for name in LOOP_CHANNELS},
        "pole_relative_error": pole_err,
        "exact_overshoot": float(exact["contact_force"].max() - lam_d(np.array([1e9]))[0]),
        "error_measure": "max over t of |simulated - exact| on a 1 ms grid",
    }


def scenario_with(sc, overrides: dict):
    """The scenario re-read with ``--set`` style overrides added."""
    merged = {**sc.overrides, **overrides}
    return scenario_mod.load(sc.path, merged) if sc.path else sc
