"""The effect contract: a physical effect that turns an assembled model into another one.

An effect is a class with a registry key ``name``, a ``parameters`` table of
:class:`flexsim.registry.Parameter` (name, unit, default, bounds, doc: the
numbers a fit may adjust) and an ``options`` table of the same declarations
(settings that are not fitted, e.g. which channel a sensor gain scales, kind
``"text"``), after the ``_parameters`` tables of SfePy's solvers. Its :meth:`Effect.apply` returns a
new :class:`flexsim.model.form.Model` (models are frozen; use
``dataclasses.replace``) in the form of ``flexsim.model.form``::

    M a + C v + K q = F_mu mu + F_z z + B r + f_nl;  G q = 0;  z' = ...;  y = ...

Effects are applied in the order of their ``stage`` (then of declaration):
0 rebuilds the arm from recalibrated parameters, 1 changes its mechanics
(M, C, K, constraints, nonlinear forces), 2 its actuators (inputs), 3 its
sensors (output channels). A nonlinear effect adds a force object with
``dofs`` (the coordinates it acts on and reads) and ``local(t, q_d, v_d) ->
(f_d, df/dq_d, df/dv_d)``, besides the ``f_nl(t, q, v)`` call of the model
contract, so that the exact replay solves for it on those DOFs only.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from flexsim.errors import PluginError
from flexsim.model.arms import ARMS
from flexsim.model.form import Channel, Model, _dense
from flexsim.registry import Parameter


@dataclass(frozen=True)
class EffectContext:
    """What an effect may need besides the model: where it was declared, and the arm to rebuild.

    Attributes
    ----------
    where
        The model file (or name) of the declaration, for messages.
    """

    where: str = "<model>"

    def rebuild(self, model: Model, params: dict[str, float]) -> Model:
        """The arm of ``model`` assembled again with ``params`` on the same mesh (no effects); the linear
        two-link arm at the same configuration and basis."""
        if model.arm == "two_link":
            return ARMS[model.arm].build(dict(params), int(model.info["elements"]), model.info["configuration"],
                                         model.info.get("basis", "hermite"))
        return ARMS[model.arm].build(dict(params), int(model.info["elements"]))


class Effect:
    """Base class of effect plugins (see the module docstring).

    Subclasses set ``name``, ``title``, ``parameters``, ``options``,
    ``arms``, ``stage``, ``signature`` (the feature of a residual that the
    effect explains, for diagnose's evidence) and implement :meth:`apply`.
    The class docstring documents the physics, with its source.
    """

    name: str = ""
    #: one-line human title
    title: str = ""
    #: fitted parameters (number kind, with ``bounds`` or an overridden :meth:`bounds`)
    parameters: tuple[Parameter, ...] = ()
    #: settings that are not fitted (default ``REQUIRED``: must be given)
    options: tuple[Parameter, ...] = ()
    #: arm kinds it applies to
    arms: tuple[str, ...] = ("constrained_single_link",)
    #: order of application: 0 recalibration (rebuild), 1 mechanics, 2 actuators, 3 sensors
    stage: int = 1
    #: residual feature the effect explains (diagnose evidence)
    signature: str = ""

    # ----- contract ----------------------------------------------------------
    def apply(self, model: Model, values: dict, context: EffectContext) -> Model:
        """Return ``model`` with the effect added; ``values`` holds parameters and options."""
        raise NotImplementedError

    # ----- defaults and identity ---------------------------------------------
    def defaults(self, model: Model) -> dict[str, float]:
        """Start values of the fitted parameters for ``model``."""
        return {p.name: float(p.default) for p in self.parameters}

    def bounds(self, model: Model) -> dict[str, tuple[float, float]]:
        """(lo, hi) of each fitted parameter for ``model``."""
        return {p.name: (float(p.bounds[0]), float(p.bounds[1])) for p in self.parameters}

    def option_values(self, options: dict) -> dict:
        """Options with their defaults filled in."""
        out = {o.name: None if o.required else o.default for o in self.options}
        out.update(options)
        return out

    def key(self, options: dict) -> str:
        """Identity of one declaration: an effect may be declared once per key."""
        return self.name

    def candidate_options(self, model: Model, outputs: list[str]) -> list[dict]:
        """Option sets diagnose tries for this effect (one per measured output for a sensor gain)."""
        return [{}]

    def label(self, options: dict) -> str:
        """Human label of one declaration (with its options)."""
        return self.name


# --------------------------------------------------------------------------- helpers for effects


def applied(model: Model) -> list[dict]:
    """Declarations already applied to ``model`` (``model.info["effects"]``)."""
    return list(model.info.get("effects", ()))


def with_info(model: Model, **items) -> Model:
    """A copy of ``model`` whose ``info`` has ``items`` set (the dict is copied, never shared)."""
    info = dict(model.info)
    info.update(items)
    return replace(model, info=info)


def channel_rows(model: Model, name: str) -> dict[str, np.ndarray]:
    """The rows (q, v, a, mu, z, r) of channel ``name`` as dense vectors (zeros where absent)."""
    _, blk = model.channel_matrix([name])
    return {key: value[0].copy() for key, value in blk.items()}


def channel_from_rows(old: Channel, rows: dict[str, np.ndarray], **changes) -> Channel:
    """``old`` with its rows replaced by ``rows`` (all-zero rows dropped)."""
    kw = {key: (value if np.any(value) else None) for key, value in rows.items()}
    kw.update(changes)
    return replace(old, **kw)


def dense(a) -> np.ndarray:
    """A dense float copy of a (possibly sparse) matrix."""
    return np.array(_dense(a), dtype=float)


def dof_index(model: Model, name: str, where: str = "") -> int:
    """Index of the coordinate named ``name`` (``model.dof_names``)."""
    try:
        return model.dof_names.index(name)
    except ValueError:
        raise PluginError(f"{where}model has no coordinate {name!r}") from None


def tip_slope_dof(model: Model) -> int:
    """Index of the slope DOF of the last node (the tip) of the constrained arm."""
    return dof_index(model, f"w{int(model.info['elements'])}'")
