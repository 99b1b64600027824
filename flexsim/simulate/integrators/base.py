"""The integrator contract and registry, after SciPy's ``OdeSolver`` (``_ivp/base.py``).

An integrator steps a :class:`flexsim.model.form.Model` from an initial state
under external inputs r(t). It has an ``order`` (of its global error in the
step), a ``status`` (``running``, ``finished``, ``failed``) and ``step()``
returning ``(success, message)``; stepping after it finished is a
RuntimeError. ``run()`` steps to the end and collects the outputs.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from flexsim.registry import Registry

#: r(t) -> inputs; for t of shape (k,) returns shape (k, n_r)
InputFunction = Callable[[np.ndarray], np.ndarray]

#: registry key -> integrator class
INTEGRATORS = Registry("integrator")
register_integrator = INTEGRATORS.register
get_integrator = INTEGRATORS.lookup


@dataclass
class Trajectory:
    """What an integrator returns: output samples and, optionally, the coordinates.

    Attributes
    ----------
    time
        Output times [s], shape (k,).
    outputs
        Channel name -> values, shape (k,).
    states
        Optional ``q``, ``v``, ``z`` arrays of shape (k, n).
    success, message
        Status of the run.
    stats
        Counters (steps, factorizations, Newton iterations, wall time).
    """

    time: np.ndarray
    outputs: dict[str, np.ndarray]
    states: dict[str, np.ndarray] = field(default_factory=dict)
    success: bool = True
    message: str = ""
    stats: dict = field(default_factory=dict)
