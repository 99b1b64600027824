"""A user's own effect, outside flexsim/: a torsional spring between the hub and the ground.

Real hubs are seldom free: cables, a slip ring or a position loop that was
left on pull the hub back with a torque −k_h θ. This file adds that effect to
flexsim without touching flexsim itself. Use it by name:

* in a model file, with ``file`` pointing here (relative to the model file)::

      [[effects]]
      name = "hub_torsional_spring"
      file = "../examples/user_effect.py"
      stiffness = 0.5                 # [N m/rad]

* as a candidate of ``flexsim diagnose`` (and in ``flexsim compare``)::

      flexsim diagnose models/liu2016.toml run.h5 --effects examples/user_effect.py

* from Python::

      from flexsim.model.effects import load_user_effects
      load_user_effects("examples/user_effect.py")

The contract (docs/effects.md): a subclass of ``Effect`` with a registry
``name``, a ``parameters`` table of ``Parameter(name, unit, doc, default,
bounds=(lo, hi))`` (what diagnose fits, in log-parameters within the bounds),
``apply(model, values, context) -> Model`` returning a new model (models are
frozen dataclasses: change them with ``dataclasses.replace``), and the
``register_effect`` decorator.
"""

from __future__ import annotations

from dataclasses import replace

from flexsim.model.effects import Effect, register_effect
from flexsim.registry import Parameter
from flexsim.model.effects.base import dense


@register_effect
class HubTorsionalSpring(Effect):
    """A linear torsional spring −k_h θ between the hub and the ground.

    Adds k_h to the stiffness matrix on the hub-angle DOF (the hub equation
    I_h θ'' + k_h θ + (link reaction) = τ). The static hub angle per torque
    falls, the first frequencies rise; the root moment (the link's reaction
    on the hub) is read as before.
    """

    name = "hub_torsional_spring"
    title = "torsional spring between the hub and the ground"
    parameters = (
        Parameter("stiffness", "N m/rad", "torsional stiffness k_h: torque −k_h θ on the hub", 0.1, bounds=(1e-4, 1e3)),
    )
    stage = 1  # mechanics: applied after recalibrations, before actuators and sensors
    signature = "static hub angle per torque too small in the model, low frequencies raised"

    def apply(self, model, values, context):
        theta = int(model.info["theta_dof"])
        K = dense(model.K)
        K[theta, theta] += float(values["stiffness"])
        return replace(model, K=K)
