"""Mesh refinement against the finest mesh: the convergence study for models without an exact solution.

The natural frequencies f_i(N) [Hz] are computed on meshes of N elements per
link; each level's relative difference |f_i(N) − f_i(N_max)| / f_i(N_max)
from the finest mesh N_max estimates its discretization error, and the
observed order between consecutive levels is
log(e_k / e_{k+1}) / log(N_{k+1} / N_k). For conforming cubic (Hermite) beam
elements the eigenvalue error falls as h^4 (Strang & Fix, *An Analysis of the
Finite Element Method*, 1973, sec. 6.3), so the frequencies' observed order
tends to 4 until the finest mesh's own error (or round-off) is reached; the
level just below the finest reads too steep, as in any self-convergence study.
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np

from flexsim.files import modelfile
from flexsim.studies.convergence import observed_orders
from flexsim.studies.frequencies import frequencies

__all__ = ["LEVELS", "NONLINEAR_CHANNELS", "free_arm_energy", "frequency_self_study", "nonlinear_self_study"]

#: mesh levels [elements per link]; the last is the reference
LEVELS = (2, 4, 8, 16, 32)


def frequency_self_study(spec: modelfile.ModelSpec, levels: Sequence[int] = LEVELS, modes: int = 4,
                         progress: Callable[[float, None], None] | None = None, **options) -> dict:
    """Frequencies per mesh level and their relative difference from the finest level.

    Parameters
    ----------
    spec
        The model (any arm kind; its effects are kept).
    levels
        Elements per link, increasing; the last is the reference.
    modes
        How many modes.
    progress
        Called with the fraction of levels done.
    options
        Passed to :func:`flexsim.studies.frequencies.frequencies` (two-link ``theta``, ``basis``, ``mu``).

    Returns
    -------
    dict
        ``elements``, ``frequencies_hz`` [level][mode], ``relative_difference``
        [level][mode] (None for the reference level and missing modes),
        ``observed_order`` [level pair][mode].
    """
    levels = [int(n) for n in levels]
    if len(levels) < 2 or any(b <= a for a, b in zip(levels, levels[1:])):
        raise ValueError(f"levels must be at least two increasing element counts; got {levels}")
    table = []
    for k, n in enumerate(levels):
        f = frequencies(spec.with_overrides({"mesh.elements": n}), modes, **options)["frequencies_hz"]
        table.append([None if v is None else float(v) for v in f] + [None] * (modes - len(f)))
        if progress is not None:
            progress((k + 1) / len(levels), None)
    finest = table[-1]
    diff = [[None if (v is None or r is None or k == len(levels) - 1) else abs(v - r) / r
             for v, r in zip(row, finest)] for k, row in enumerate(table)]
    h = 1.0 / np.asarray(levels[:-1], dtype=float)
    orders = np.array([observed_orders(h, [row[m] for row in diff[:-1]]) for m in range(modes)], dtype=object).T
    return {"elements": levels, "frequencies_hz": table, "relative_difference": diff,
            "observed_order": orders.tolist() if orders.size else []}


# ----- the nonlinear two-link arm: mesh, modes and step against the finest, and the energy balance ----------------

#: channels compared by the nonlinear study
NONLINEAR_CHANNELS = ("joint_angle_1", "joint_angle_2", "tip_x", "tip_y", "root_moment_1", "root_moment_2")
#: default levels of the nonlinear study: elements per link (12 modes), modes per link (16 elements), steps [s]
#: (docs/two_link_nonlinear.md: the slew converges at order 4 in the mesh, about 7 in the mode count, 4 in the step)
NONLINEAR_ELEMENTS = (8, 16, 32)
NONLINEAR_MODES = (6, 8, 10, 12, 14)
NONLINEAR_STEP_DIVISORS = (1, 2, 4)

#: a run of the nonlinear arm at (elements, modes, dt), its channels sampled on a grid common to all levels
NonlinearRun = Callable[[int, int, float], "object"]


def _differences(results: list, channels: Sequence[str]) -> dict[str, list]:
    """max_t |y_k(t) − y_finest(t)| per channel and level (None for the finest level and failed runs)."""
    ref = results[-1]
    out = {}
    for name in channels:
        row = []
        for k, r in enumerate(results):
            if k == len(results) - 1 or r is None or ref is None or not r.success:
                row.append(None)
            else:
                row.append(float(np.max(np.abs(r.channels[name] - ref.channels[name]))))
        out[name] = row
    return out


def _study(label: str, values: Sequence[float], h: Sequence[float], runs: list, channels: Sequence[str]) -> dict:
    diff = _differences(runs, channels)
    return {label: [v for v in values], "max_difference": diff,
            "observed_order": {n: observed_orders(np.asarray(h[:-1], dtype=float), diff[n][:-1]) for n in channels},
            "success": [bool(r is not None and r.success) for r in runs],
            "messages": [r.message if r is not None else "" for r in runs],
            "wall_time": [float(r.metadata.get("wall_time", 0.0)) if r is not None else None for r in runs]}


#: Newton tolerance of the runs of a refinement study [m, rad]: far below the discretization errors it measures
#: (the replays' default, 1e-11, leaves ~4e-10 at the finest steps and would flatten the observed orders there)
STUDY_TOL = 1e-13


def nonlinear_self_study(run: NonlinearRun, dt: float, elements: Sequence[int] = NONLINEAR_ELEMENTS,
                         modes: Sequence[int] = NONLINEAR_MODES, step_divisors: Sequence[int] = NONLINEAR_STEP_DIVISORS,
                         mesh_modes: int | None = None, modes_elements: int = 16, step_elements: int | None = None,
                         step_modes: int | None = None, channels: Sequence[str] = NONLINEAR_CHANNELS,
                         progress: Callable[[float, None], None] | None = None) -> dict:
    """Mesh, mode-count and step refinement of the nonlinear two-link arm, each against its finest level.

    Each level's largest difference max_t |y(t) − y_finest(t)| per channel estimates its error; the
    observed order between consecutive levels is log(e_k/e_{k+1}) / log(h_k/h_{k+1}) with h = 1/N for
    the mesh (cubic Hermite links: 4, Strang & Fix 1973), h = 1/m for the mode count (Craig-Bampton
    modes: fast, algebraic in m for the smooth inputs) and h = dt for the step (Gauss-Legendre: 4,
    :attr:`flexsim.simulate.integrators.nonlinear.GaussLegendre.order`; the root moments, read from
    accelerations that carry the stiff modes near 280 Hz, converge slower at these steps). The level
    just below the finest reads too steep, as in any self-convergence study.

    Parameters
    ----------
    run
        (elements, modes, dt) -> Result with ``channels``, sampled on one time grid for all levels.
    dt
        The coarsest step [s] (of the mesh and mode studies too); the step study divides it by
        ``step_divisors``.
    elements, modes
        Levels of the mesh study (at ``mesh_modes``, default min(12, 2 elements[0]) modes) and of the mode
        study (at ``modes_elements`` elements); increasing, the last the reference.
    step_elements, step_modes
        Mesh of the step study (default elements[0] and the mesh study's modes).
    progress
        Called with the fraction of runs done.

    Returns
    -------
    dict
        ``mesh``, ``modes``, ``step``: the levels, ``max_difference`` [channel][level] (None for the
        reference), ``observed_order`` [channel][level pair], ``success``, ``messages``, ``wall_time``.
    """
    elements, modes = [int(n) for n in elements], [int(m) for m in modes]
    divisors = [int(d) for d in step_divisors]
    for name, levels in (("elements", elements), ("modes", modes), ("step divisors", divisors)):
        if len(levels) < 2 or any(b <= a for a, b in zip(levels, levels[1:])):
            raise ValueError(f"{name} must be at least two increasing levels; got {levels}")
    mesh_modes = int(mesh_modes or min(12, 2 * elements[0]))
    if mesh_modes > 2 * elements[0] or modes[-1] > 2 * modes_elements:
        raise ValueError(f"modes per link must not exceed 2 × elements (every nodal DOF): mesh study {mesh_modes} "
                         f"modes on {elements[0]} elements, mode study {modes[-1]} on {modes_elements}")
    step_elements = int(step_elements or elements[0])
    step_modes = int(step_modes or min(mesh_modes, 2 * step_elements))
    total = len(elements) + len(modes) + len(divisors)
    done = [0]

    def one(n, m, h):
        r = run(n, m, h)
        done[0] += 1
        if progress is not None:
            progress(done[0] / total, None)
        return r

    mesh = [one(n, mesh_modes, dt) for n in elements]
    mode = [one(modes_elements, m, dt) for m in modes]
    steps = [dt / d for d in divisors]
    step = [one(step_elements, step_modes, h) for h in steps]
    out = {"mesh": _study("elements", elements, [1.0 / n for n in elements], mesh, channels),
           "modes": _study("modes", modes, [1.0 / m for m in modes], mode, channels),
           "step": _study("dt", steps, steps, step, channels)}
    out["mesh"].update(modes=mesh_modes, dt=dt)
    out["modes"].update(elements=modes_elements, dt=dt)
    out["step"].update(elements=step_elements, modes=step_modes)
    out["channels"] = list(channels)
    return out


def free_arm_energy(params: dict, steps: Sequence[float] = (1e-3, 5e-4, 2.5e-4), elements: int = 4, modes: int = 6,
                    tol: float = STUDY_TOL) -> dict:
    """Energy balance of the free undamped nonlinear arm: max |E(t)/E(t_0) − 1| after torque pulses, per step.

    Half-sine torque pulses of 0.75 and 0.4 N m for 0.1 s, starting from the L shape θ = (0, π/2), bend
    the links (strain energy up to 97 % of the total) and spin the arm; then no torque for 0.4 s, with
    no damping: the energy E = T + V must stay at its value at the end of the pulses. Gauss-Legendre is
    symplectic, so E oscillates with an O(h⁴) amplitude and does not drift (Hairer, Lubich & Wanner,
    *Geometric Numerical Integration*, 2006, sec. X.3) down to the floor Newton's tolerance ``tol`` leaves.
    The pulses and the mesh are those of tests/test_two_link_nonlinear.py.

    Returns
    -------
    dict
        ``dt`` [s], ``relative_drift`` (None for a failed run), ``observed_order``, ``strain_fraction``
        (largest V/E of the free phase), ``messages``, ``elements``, ``modes``, ``tol``.
    """
    from flexsim.simulate.two_link_nonlinear import simulate_two_link

    t = np.linspace(0.0, 0.5, 501)
    tau = np.zeros((t.size, 2))
    on = t <= 0.1
    tau[on] = np.stack([0.75 * np.sin(np.pi * t[on] / 0.1), -0.4 * np.sin(2 * np.pi * t[on] / 0.1)], axis=-1)
    drift, strain, messages = [], [], []
    for h in steps:
        res = simulate_two_link(params, (t, tau), 0.5, h, elements=elements, modes=modes, theta0=(0.0, np.pi / 2),
                                energy=True, output_every=max(1, int(round(1e-3 / h))), tol=tol)
        messages.append(res.message)
        if not res.success:
            drift.append(None), strain.append(None)
            continue
        free = res.time >= 0.1 - 1e-12
        E = (res.channels["kinetic_energy"] + res.channels["potential_energy"])[free]
        drift.append(float(np.max(np.abs(E / E[0] - 1.0))))
        strain.append(float(np.max(res.channels["potential_energy"][free] / E)))
    return {"dt": list(steps), "relative_drift": drift, "observed_order": observed_orders(np.asarray(steps), drift),
            "strain_fraction": strain, "messages": messages, "elements": elements, "modes": modes, "tol": tol}


def _every(sample: float, dt: float) -> int:
    every = int(round(sample / dt))
    if every < 1 or abs(every * dt - sample) > 1e-9 * sample:
        raise ValueError(f"the output interval {sample:g} s must be a multiple of every step; dt = {dt:g} s")
    return every


def slew_run(params: dict, t_end: float = 1.0, sample: float = 1e-2, tol: float = STUDY_TOL) -> NonlinearRun:
    """Runs of the open-loop 90° slew of :mod:`flexsim.simulate.slew` (torques sampled at 1 kHz, held linearly),
    sampled every ``sample`` [s]: the input of the study on a model file."""
    from flexsim.simulate.slew import slew_torques
    from flexsim.simulate.two_link_nonlinear import simulate_two_link

    time, tau = slew_torques(params, t_end=t_end, sample=1e-3)

    def run(elements: int, modes: int, dt: float):
        return simulate_two_link(params, (time, tau), t_end, dt, elements=elements, modes=modes,
                                 output_every=_every(sample, dt), tol=tol)

    return run


def scenario_run(resolved, t_end: float | None = None, sample: float = 1e-2, tol: float = STUDY_TOL) -> NonlinearRun:
    """Runs of a resolved scenario of the nonlinear two-link arm (its controller, signals and start), to
    ``t_end`` (default the scenario's), sampled every ``sample`` [s]."""
    from dataclasses import replace

    from flexsim.simulate import two_link_run

    if not isinstance(resolved.backend_options, two_link_run.NonlinearOptions):
        raise ValueError("scenario_run needs a scenario of the nonlinear two-link arm (solver.model = \"nonlinear\", "
                         "solver.backend = \"custom\")")
    t_end = float(t_end or resolved.t_end)

    def run(elements: int, modes: int, dt: float):
        options = replace(resolved.backend_options, elements=elements, modes=modes, tol=tol)
        return two_link_run.simulate(resolved.params, resolved.controller, resolved.signals, t_end, dt, options,
                                     output_every=_every(sample, dt))

    return run
