"""One point of a parameter sweep: a pure function of its task, run in a worker process or on a Dask worker.

A task (:meth:`flexsim.studies.sweep_plan.Sweep.task`) is plain data: the
target file's text, the point's assignments and the options; so a worker
needs no file for a modal point. ``kind = "modes"`` gives the natural
frequencies [Hz] (and J_α for the two-link arm, Damaren 1998 eq. 33);
``kind = "run"`` the final value, peak |.| and RMS of every channel of a run.
"""

from __future__ import annotations

import time
import tomllib

import numpy as np

from flexsim.errors import FlexsimError, SweepError
from flexsim.files import modelfile, scenario as scenario_mod
from flexsim.linear import modal
from flexsim.model.arms import ARM_CONFIGURATIONS, two_link
from flexsim.simulate import runner

__all__ = ["CONFIG_KEYS", "evaluate_point", "prepare"]

#: configuration keys of a modal sweep of the two-link arm [rad]: ``config.`` and the arm's configuration keys
CONFIG_KEYS = tuple(f"config.{key}" for key in ARM_CONFIGURATIONS["two_link"])


def prepare(task: dict):
    """The model spec (modes) or scenario (run) of a task, with its assignments applied."""
    where = f"{task['target']}: sweep point {task['index']}"
    assignments = dict(task["assignments"])
    config = list(task["config"]) if task["config"] is not None else None
    data = tomllib.loads(task["target_text"])
    if task["kind"] == "modes":
        for key in CONFIG_KEYS:
            if key in assignments:
                config = config or list(modelfile.configuration_angles(modelfile.parse(data, task["target"],
                                                                                        task["target_text"])))
                config[CONFIG_KEYS.index(key)] = float(assignments.pop(key))
        spec = modelfile.parse(data, task["target"], task["target_text"])
        try:
            spec = spec.with_overrides({**task["overrides"], **assignments}, where=where)
        except FlexsimError as exc:
            raise SweepError(str(exc)) from None
        return spec, config
    try:
        return scenario_mod.parse(data, task["target"], task["target_text"], {**task["overrides"], **assignments}), None
    except FlexsimError as exc:
        raise SweepError(f"{where}: {exc}") from None


def _modes_point(spec, config, task) -> dict[str, np.ndarray]:
    count = task["count"]
    if spec.arm == "two_link":
        basis = task["basis"] or "hermite"
        theta = modelfile.configuration_angles(spec) if config is None else tuple(config)
        mq = two_link.modal_quantities(spec.params, 1 if basis == "linear" else spec.elements, theta,
                                       mu=task["mu"], basis=basis)
        f = np.full(count, np.nan)
        J = np.full(count, np.nan)
        k = min(count, mq.omega.size)
        f[:k] = mq.frequencies_hz[:k]
        J[:k] = mq.J_alpha[:k]
        return {"frequencies_hz": f, "J_alpha": J}
    omega, _ = modal.natural_frequencies(modelfile.build(spec), count)
    f = np.full(count, np.nan)
    f[: omega.size] = omega / (2 * np.pi)
    return {"frequencies_hz": f}


#: Units of the quantities of a modal sweep.
MODE_UNITS = {"frequencies_hz": "Hz", "J_alpha": ""}


def _run_point(sc) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    result = runner.run(sc)
    out: dict[str, np.ndarray] = {"success": np.array(float(result.success))}
    units = {"success": ""}
    for name, values in result.channels.items():
        unit = result.units.get(name, "")
        units.update({f"{name}.final": unit, f"{name}.peak": unit, f"{name}.rms": unit})
        values = np.asarray(values, dtype=float)
        out[f"{name}.final"] = np.array(values[-1] if values.size else np.nan)
        out[f"{name}.peak"] = np.array(np.abs(values).max() if values.size else np.nan)
        out[f"{name}.rms"] = np.array(np.sqrt(np.mean(values**2)) if values.size else np.nan)
    return out, units


def evaluate_point(task: dict) -> dict:
    """Evaluate one sweep point (runs in a worker process or on a Dask worker).

    Returns
    -------
    dict
        ``index``, ``results`` (quantity -> array), ``units`` (quantity -> unit),
        ``error`` ("" or why it failed) and ``wall_time`` [s].
    """
    t0 = time.perf_counter()
    try:
        prepared, config = prepare(task)
        if task["kind"] == "modes":
            results = _modes_point(prepared, config, task)
            units = {k: MODE_UNITS.get(k, "") for k in results}
        else:
            results, units = _run_point(prepared)
        error = ""
    except Exception as exc:  # a failed point is recorded, the sweep goes on
        results, units, error = {}, {}, f"{type(exc).__name__}: {exc}"
    return {"index": task["index"], "results": {k: np.asarray(v, dtype=float) for k, v in results.items()},
            "units": units, "error": error, "wall_time": time.perf_counter() - t0}
