"""The initial state of a run: rest, or static equilibrium under constant inputs, plus perturbations.

One routine for every consumer: the scenario runner (a scenario's ``[initial]``
table), the replay of a measurement (its ``initial_state`` attribute, the
equilibrium under the measured inputs at t = 0) and the exudyn backend, which
is handed the constant inputs and the channel targets of the equilibrium and
reaches them with its own (geometrically nonlinear) static solver.

``state = "rest"``: everything zero. ``state = "equilibrium"``: the static
state under the constant hub torque that gives ``contact_force`` [N] (or under
``hub_torque`` [N m], or under given inputs r). ``perturbation`` adds offsets
to coordinates read by single channels, e.g. ``{hub_angle = -0.1}`` [rad].
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping

import numpy as np
import scipy.linalg as la

from flexsim.errors import ScenarioError, located
from flexsim.linear.statics import static_outputs, static_state
from flexsim.model.form import Model

#: allowed values of ``state``
STATES = ("rest", "equilibrium")


@dataclass(frozen=True)
class InitialState:
    """A resolved initial state.

    Attributes
    ----------
    state
        ``"rest"`` or ``"equilibrium"``.
    q, v, z
        Coordinates [m, rad], rates and first-order states of the custom model,
        shapes (n2,), (n2,), (n1,).
    inputs
        Constant inputs that hold the equilibrium, by input name (``{"hub_torque": 0.9}``) [N m].
    targets
        Channel values the equilibrium is to meet, by channel name (``{"contact_force": 1.0}``) [N];
        a nonlinear backend corrects ``inputs`` until they are met.
    """

    state: str
    q: np.ndarray
    v: np.ndarray
    z: np.ndarray
    inputs: dict[str, float] = field(default_factory=dict)
    targets: dict[str, float] = field(default_factory=dict)


def equilibrium_inputs(model: Model, table: Mapping, where: str = "") -> np.ndarray:
    """Constant inputs r, shape (n_r,), of the equilibrium a ``[initial]`` table asks for.

    The first input of the model carries ``hub_torque`` [N m], or the torque
    whose linear static contact force is ``contact_force`` [N].

    Raises
    ------
    ScenarioError
        ``contact_force`` is asked of a model without a contact force.
    """
    j = model.input_index(model.inputs[0])
    unit = np.zeros(model.nr)
    unit[j] = 1.0
    if "hub_torque" in table:
        return unit * float(table["hub_torque"])
    per_unit = static_outputs(model, unit).get("contact_force")
    if not per_unit:
        raise ScenarioError(located(where, "initial.contact_force", "this model has no contact force; use hub_torque"))
    return unit * float(table["contact_force"]) / per_unit


def initial_state(model: Model, table: Mapping, where: str = "", r: np.ndarray | None = None,
                  coordinates: bool = True) -> InitialState:
    """The initial state of ``model`` that an ``[initial]`` table describes (module docstring).

    Parameters
    ----------
    model
        The model whose coordinates are returned (the closed loop when a controller is closed).
    table
        ``state`` (``rest`` | ``equilibrium``), ``hub_torque`` or ``contact_force``,
        ``perturbation`` (channel -> offset), ``perturbation_shape`` (``static`` | ``coordinate``).
    where
        The file or run named in error messages.
    r
        Constant inputs of the equilibrium, shape (n_r,), when the table names none (a replay).
    coordinates
        False: resolve the equilibrium's inputs and targets only (for a backend with its own
        statics); q, v, z are then zero and ``perturbation`` is left to the backend.

    Raises
    ------
    ScenarioError
        Unknown state, a perturbation of a channel that is not one coordinate, or not a number.
    """
    state = table.get("state", "rest")
    if state not in STATES:
        raise ScenarioError(located(where, "initial.state", f"must be one of {', '.join(STATES)}; got {state!r}"))
    q0, v0, z0 = np.zeros(model.n2), np.zeros(model.n2), np.zeros(model.n1)
    inputs: dict[str, float] = {}
    targets = {"contact_force": float(table["contact_force"])} if "contact_force" in table else {}
    if state == "equilibrium":
        r = equilibrium_inputs(model, table, where) if r is None else np.asarray(r, dtype=float)
        inputs = {name: float(r[j]) for j, name in enumerate(model.inputs) if r[j] != 0.0}
        if coordinates:
            q0, _, z0 = static_state(model, r)
    if not coordinates:
        return InitialState(state, q0, v0, z0, inputs, targets)
    for channel, offset in table.get("perturbation", {}).items():
        ch = model.channels.get(channel)
        if ch is None or ch.q is None or np.count_nonzero(ch.q) != 1:
            allowed = [n for n, c in model.channels.items() if c.q is not None and np.count_nonzero(c.q) == 1]
            raise ScenarioError(located(where, f"initial.perturbation.{channel}",
                                        f"must be a coordinate channel; allowed: {', '.join(allowed)}"))
        if not isinstance(offset, (int, float)) or isinstance(offset, bool):
            raise ScenarioError(located(where, f"initial.perturbation.{channel}", f"must be a number; got {offset!r}"))
        i = int(np.flatnonzero(ch.q)[0])
        delta = float(offset) / ch.q[i]
        if table.get("perturbation_shape", "static") == "static":
            q0 = q0 + static_shape(model, i, delta)
        else:
            q0[i] += delta
    return InitialState(state, q0, v0, z0, inputs, targets)


def static_shape(model: Model, i: int, delta: float) -> np.ndarray:
    """Change of q when coordinate i moves by ``delta`` and the others relax statically.

    Minimizes the strain energy under the position constraints: K d + G^T mu + e_i nu = 0,
    G d = 0, d_i = delta. The link thus keeps a deflection that fits the pinned tip (a
    perturbation of the hub angle alone would put a kink into the first element, whose
    forces grow without bound as the mesh is refined).
    """
    n2, mp = model.n2, model.m_pos
    K, G = model.block("K"), model.block("G")
    e = np.zeros((1, n2))
    e[0, i] = 1.0
    A = np.block([[K, G.T, e.T], [G, np.zeros((mp, mp + 1))], [e, np.zeros((1, mp + 1))]])
    rhs = np.zeros(n2 + mp + 1)
    rhs[-1] = delta
    return la.solve(A, rhs)[:n2]
