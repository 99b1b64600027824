"""Controllers called from exudyn's hooks: what the coupling costs in accuracy, and how states are stepped.

The controllers of :mod:`flexsim.controllers` are called from exudyn's
pre-step hook (``coupling = "prestep"``, the default, as exudyn's
``Examples/serialRobotFlexible.py``): before the step to t_{n+1} the
controller reads the sensors at t_n and the references at t_{n+1}, and its
output is held over the step. That is a zero-order hold of the measurements
over one step, a delay of h: an O(h) error in the closed loop (first order,
where the integrator is second order). Controllers without sensors
(feed-forward) and open-loop inputs are evaluated at t_{n+1} and are exact.
``coupling = "implicit"`` evaluates the controller inside exudyn's load user
functions at every Newton iteration on the current iterate (no delay,
slower; the Jacobian of the controller is not given to Newton). Linear
controllers run through their realization, their states stepped exactly
for the held input (zero-order-hold discretization); states of nonlinear
controllers are stepped by explicit Euler. A nonlinear controller's
``output(t, xc, y, params)`` receives in ``params`` its own parameters and
the plant's physical parameters by dotted name (``link1.length``, ...).

The cost of the pre-step hold is measured in tests/test_exudyn_backend.py
(``test_prestep_hold_is_a_first_order_delay``: observed order 1 against the
implicit coupling).
"""

from __future__ import annotations

from typing import Mapping

import numpy as np
import scipy.linalg as la

from flexsim.errors import PluginError


class ControllerCoupling:
    """Runs a flexsim controller from exudyn's hooks: states, sampling, held outputs (module docstring)."""

    def __init__(self, ctrl, plant_params: Mapping[str, float], plant_model=None) -> None:
        self.ctrl = ctrl
        self.params = {**dict(plant_params), **dict(ctrl.params)}
        self.sensors = tuple(ctrl.sensors)
        self.references = tuple(ctrl.references)
        self.actuators = tuple(ctrl.actuators)
        self.real = ctrl.realization(plant_model) if plant_model is not None else None
        if self.real is not None:
            self.sensors, self.references, self.actuators = self.real.sensors, self.real.references, self.real.actuators
            self.nstates = len(self.real.state_names)
        else:
            self.nstates = int(getattr(ctrl, "nstates", 0))
        self.xc = np.zeros(self.nstates)
        self.sample = getattr(ctrl, "dt", None)
        self._phi = None
        #: time of the last evaluation, and of the next one of a sampled controller
        self.last_t = 0.0
        self.next_sample = self.sample or 0.0

    def _discretize(self, h: float) -> None:
        """Zero-order-hold discretization of the realization's states for step h."""
        A = self.real.A
        n = A.shape[0]
        Bfull = np.hstack([self.real.B_y, self.real.B_r])
        E = la.expm(np.block([[A, Bfull], [np.zeros((Bfull.shape[1], n + Bfull.shape[1]))]]) * h)
        self._phi, self._gamma, self._h = E[:n, :n], E[:n, n:], h

    def outputs(self, t: float, y: Mapping[str, float]) -> dict[str, float]:
        """Controller outputs (actuators and extra channels) at t for sensors/references y."""
        if self.real is not None:
            r = self.real
            yv = np.array([y[s] for s in r.sensors])
            rv = np.array([y[s] for s in r.references])
            u = r.C @ self.xc + r.D_y @ yv + r.D_r @ rv
            out = dict(zip(r.actuators, u))
            for name, (unit, cx, dy, dr) in r.extra_outputs.items():
                out[name] = float(np.asarray(cx) @ self.xc + np.asarray(dy) @ yv + np.asarray(dr) @ rv)
            return out
        try:
            out = self.ctrl.output(t, self.xc, dict(y), self.params)
        except NotImplementedError:  # the contract's default: neither a realization nor an output()
            raise PluginError(f"controller {self.ctrl.name!r} has neither a linear realization for this plant "
                              "nor an output()") from None
        return {k: float(v) for k, v in out.items()}

    def advance(self, t: float, h: float, y: Mapping[str, float]) -> None:
        """Step the controller states from t to t + h with y held."""
        if not self.nstates:
            return
        if self.real is not None:
            if self._phi is None or abs(self._h - h) > 1e-15 * h:
                self._discretize(h)
            inp = np.array([y[s] for s in self.real.sensors] + [y[s] for s in self.real.references])
            self.xc = self._phi @ self.xc + self._gamma @ inp
        else:
            self.xc = self.xc + h * np.asarray(self.ctrl.update(t, self.xc, dict(y), self.params), dtype=float)

    def units(self) -> dict[str, str]:
        if self.real is not None:
            return {name: unit for name, (unit, *_rest) in self.real.extra_outputs.items()}
        return dict(getattr(self.ctrl, "output_units", {}))
