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

from flexsim.registry import Registry

#: r(t) -> inputs; for t of shape (k,) returns shape (k, n_r)
InputFunction = Callable[[np.ndarray], np.ndarray]

#: registry key -> integrator class
INTEGRATORS = Registry("integrator")
register_integrator = INTEGRATORS.register
get_integrator = INTEGRATORS.lookup
