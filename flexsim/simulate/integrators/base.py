"""The integrator contract and registry, after SciPy's ``OdeSolver`` (``_ivp/base.py``).

An integrator steps a :class:`flexsim.model.form.Model` from an initial state
under external inputs r(t). It has an ``order`` (of its global error in the
step), a ``status`` (``running``, ``finished``, ``failed``) and ``step()``
returning ``(success, message)``; stepping after it finished is a
RuntimeError. ``run()`` steps to the end and returns the outputs as a
:class:`flexsim.result.Result` (coordinates in ``states``, counters in
``metadata["stats"]``).
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from flexsim.errors import IntegrationError
from flexsim.registry import Registry

#: r(t) -> inputs; for t of shape (k,) returns shape (k, n_r)
InputFunction = Callable[[np.ndarray], np.ndarray]

#: registry key -> integrator class
INTEGRATORS = Registry("integrator")
register_integrator = INTEGRATORS.register
get_integrator = INTEGRATORS.lookup


def initial_coordinates(n2: int, n1: int, q0=None, v0=None, z0=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The initial (q, v, z) of a model with n2 coordinates and n1 first-order states (rest where None), checked.

    Raises
    ------
    IntegrationError
        An initial array of the wrong shape.
    """
    q = np.zeros(n2) if q0 is None else np.array(q0, dtype=float)
    v = np.zeros(n2) if v0 is None else np.array(v0, dtype=float)
    z = np.zeros(n1) if z0 is None else np.array(z0, dtype=float)
    for label, arr, size in (("q0", q, n2), ("v0", v, n2), ("z0", z, n1)):
        if arr.shape != (size,):
            raise IntegrationError(f"initial {label} has shape {arr.shape}; expected ({size},)")
    return q, v, z
