"""Run a model in time: inputs, initial state, integrator -> :class:`Result`."""

from __future__ import annotations

import time as _time
from typing import Callable, Mapping

import numpy as np

from flexsim import __version__
from flexsim.errors import IntegrationError
from flexsim.simulate.integrators import get_integrator
from flexsim.model.form import Model
from flexsim.result import Result

Signal = Callable[[np.ndarray], np.ndarray]


def input_function(model: Model, signals: Mapping[str, Signal]) -> Callable[[np.ndarray], np.ndarray]:
    """r(t) of shape (k, n_r) from one signal per model input (missing inputs are zero)."""
    unknown = set(signals) - set(model.inputs)
    if unknown:
        raise IntegrationError(f"inputs {sorted(unknown)} are not inputs of the model; inputs are {list(model.inputs)}")
    order = [signals.get(name) for name in model.inputs]

    def r(t: np.ndarray) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        out = np.zeros((t.size, len(order)))
        for j, sig in enumerate(order):
            if sig is not None:
                out[:, j] = np.broadcast_to(np.asarray(sig(t), dtype=float), t.shape)
        return out

    return r


def stop_at_nonfinite(result: Result) -> Result:
    """Cut ``result`` at its first non-finite sample and mark it failed, naming the time and the channels.

    A state that overflows (an input of 1e306 N m, an unstable step) turns every later sample into
    inf or NaN; such a run is not a success and must not be stored as one. The samples before the
    fault are kept (at least the first), ``success`` is set False and ``message`` says when and where.
    """
    bad = np.zeros(np.asarray(result.time).size, dtype=bool)
    names = []
    for name, values in result.channels.items():
        fault = ~np.isfinite(np.asarray(values, dtype=float))
        if fault.any():
            names.append(name)
            bad |= fault
    if not bad.any():
        return result
    k = int(np.argmax(bad))
    t = float(result.time[k])
    keep = max(k, 1)
    result.time = result.time[:keep]
    result.channels = {name: values[:keep] for name, values in result.channels.items()}
    for attr in ("states", "fields"):
        table = getattr(result, attr, None)
        if isinstance(table, dict):
            setattr(result, attr, {name: v[:keep] for name, v in table.items()})
    result.success = False
    result.message = (f"the state became non-finite at t = {t:.6g} s (channels {', '.join(names[:4])}"
                      f"{' ...' if len(names) > 4 else ''}); the run was stopped there: check the input "
                      "amplitudes and the step dt")
    return result


def simulate(
    model: Model,
    signals: Mapping[str, Signal],
    t_end: float,
    dt: float,
    integrator: str = "newmark",
    options: Mapping[str, object] | None = None,
    q0: np.ndarray | None = None,
    v0: np.ndarray | None = None,
    z0: np.ndarray | None = None,
    output_every: int = 1,
    channels=None,
    keep_states: bool = False,
    progress=None,
) -> Result:
    """Integrate ``model`` from t = 0 to ``t_end`` with a constant step ``dt``.

    Parameters
    ----------
    model
        The assembled model.
    signals
        Input name -> signal r_i(t) (vectorized callable).
    t_end, dt
        End time and step [s]; dt must divide t_end.
    integrator
        Registry key (``newmark``, ``hht_alpha``) or class.
    options
        Integrator parameters (``beta``, ``gamma``; ``spectral_radius``).
    q0, v0, z0
        Initial state (rest when None).
    output_every
        Keep every k-th step.
    channels
        Channels to output (all when None).
    keep_states
        Also return the coordinates q, v, mu, z (``Result.states``, and as ``Result.fields`` ``state.q``, ...)
        and the field outputs of the model (deflections at the nodes).
    progress
        Callback(fraction, t).

    Returns
    -------
    Result
    """
    cls = get_integrator(integrator)
    r = input_function(model, signals)
    wall0 = _time.perf_counter()
    solver = cls(model, dt, r, q0=q0, v0=v0, z0=z0, **dict(options or {}))
    with np.errstate(over="ignore", invalid="ignore"):  # an overflowing state is detected and named below
        result = solver.run(t_end, output_every=output_every, channels=channels, keep_states=keep_states,
                            progress=progress)
    wall = _time.perf_counter() - wall0
    stop_at_nonfinite(result)
    if keep_states:
        # the archive keeps the coordinates as fields ``state.q``, ... beside the deflections
        result.fields = {f"state.{k}": v for k, v in result.states.items()}
        for name, matrix in model.info.get("field_matrices", {}).items():
            result.fields[name] = result.states["q"] @ matrix.T
    result.metadata = {
        "flexsim_version": __version__,
        "solver": {"backend": "custom", "integrator": cls.name, "dt": dt, "t_end": t_end, **dict(options or {}),
                   "elements": model.info.get("elements"), "output_every": output_every},
        "stats": result.metadata["stats"],
        "wall_time": wall,
    }
    return result
