"""Effects of the two-link arm's joints and environment: gravity, joint friction, joint compliance.

Each effect sets its field of the nonlinear two-link model
(:class:`flexsim.model.flexible.description.NonlinearTwoLink`, replayed by
:func:`flexsim.simulate.two_link_nonlinear.simulate_model`; the physics is built
in :mod:`flexsim.model.flexible.arm`). The joint effects take an option
``joint``: ``"1"``, ``"2"`` or ``"all"`` (both joints, one parameter shared by
both); diagnose tries each as a separate candidate. On the linear two-link
model (:mod:`flexsim.model.arms.two_link`, small motion about a configuration)
viscous friction is linear (Kelvin-Voigt damping and the recalibrations apply
there too); gravity, Coulomb friction and compliance raise a
:class:`PluginError` that names the nonlinear model.
"""

from __future__ import annotations

import math
from dataclasses import replace

from flexsim.errors import PluginError
from flexsim.model.flexible.description import NonlinearTwoLink
from flexsim.model.form import Model
from flexsim.registry import Parameter
from flexsim.model.effects.registry import register_effect
from flexsim.model.effects.base import Effect, EffectContext, dense

#: values of the ``joint`` option
JOINTS = ("1", "2", "all")


def _joint_option(what: str) -> Parameter:
    return Parameter("joint", "", f"the joint whose {what}: \"1\", \"2\" or \"all\" (both alike, one parameter)",
                     "all", kind="text", choices=JOINTS)


def joint_indices(joint: str) -> tuple[int, ...]:
    """0-based joints of a ``joint`` option value (``"1"``, ``"2"``, ``"all"``)."""
    if joint not in JOINTS:
        raise PluginError(f"joint must be one of {list(JOINTS)}; got {joint!r}")
    return (0, 1) if joint == "all" else (int(joint) - 1,)


def set_per_joint(model, field: str, joint: str, value: float, absent: float, effect: str):
    """``model`` with ``value`` at the joints of ``joint`` in the pair ``model.<field>``.

    Raises
    ------
    PluginError
        A joint of ``joint`` already has the effect (declared at that joint and at every joint).
    """
    old = list(getattr(model, field))
    for i in joint_indices(joint):
        if old[i] != absent:
            raise PluginError(f"{effect}: joint {i + 1} already has it ({field} = {old[i]:g}); "
                              f"declare it at joint 1, joint 2 or every joint, once")
        old[i] = float(value)
    return replace(model, **{field: tuple(old)})


def needs_nonlinear(effect: str, why: str) -> PluginError:
    """The error of an effect the linear two-link model cannot hold."""
    return PluginError(f"{effect} needs the nonlinear two-link model (flexsim.model.flexible.description."
                       f"NonlinearTwoLink, replayed by simulate_model): {why}")


class JointEffect(Effect):
    """An effect at joint 1, joint 2 or every joint (option ``joint``); key, label and candidates per joint."""

    arms = ("two_link",)
    stage = 1

    def key(self, options: dict) -> str:
        joint = self.option_values(options)["joint"]
        return f"{self.name}[{'all joints' if joint == 'all' else 'joint ' + joint}]"

    def label(self, options: dict) -> str:
        joint = self.option_values(options)["joint"]
        return f"{self.name} at {'every joint (one parameter)' if joint == 'all' else 'joint ' + joint}"

    #: whether the linear two-link model holds it too
    linear = False

    def candidate_options(self, model, outputs: list[str]) -> list[dict]:
        if not (self.linear or isinstance(model, NonlinearTwoLink)):
            return []  # apply() would refuse it
        return [{"joint": joint} for joint in JOINTS]


@register_effect
class Gravity(Effect):
    """Gravity in the plane of the arm: the plane is not horizontal.

    A uniform field of acceleration g along −y of the base frame (the plane
    tilted by β from the horizontal has g = 9.81 sin β m/s²). In the floating
    frame it is the base accelerating by +g ŷ (the equivalence principle), added
    to the acceleration of every material point in Kane's equations, so it loads
    the links, tip bodies and rotor masses with their weights; its potential is
    Σ m g y (``flexsim.model.flexible.arm``). It bends the links statically and
    makes the hanging configuration a stable equilibrium. Bounds: 1e-3 to 10 m/s².
    """

    name = "gravity"
    title = "gravity in the plane of the arm (a tilted plane)"
    parameters = (Parameter("g", "m/s^2", "gravitational acceleration along −y of the base frame", 1.0,
                            bounds=(1e-3, 10.0), aliases=("acceleration",)),)
    arms = ("two_link",)
    stage = 1
    signature = ("a torque that depends on the arm's configuration (the weight's moment ∝ cos θ): static offsets "
                 "of the joint angles and root moments that change sign as the arm passes the vertical")

    def candidate_options(self, model, outputs: list[str]) -> list[dict]:
        return [{}] if isinstance(model, NonlinearTwoLink) else []

    def apply(self, model, values: dict, context: EffectContext):
        if not isinstance(model, NonlinearTwoLink):
            raise needs_nonlinear(self.name, "about a configuration it is a constant torque, which the linear "
                                  "form (no constant term) cannot hold")
        if model.gravity:
            raise PluginError(f"{self.name}: the model already has gravity g = {model.gravity:g} m/s^2")
        return replace(model, gravity=float(values["g"]))


@register_effect
class JointViscousFriction(JointEffect):
    """Viscous friction torque −b θ_n' in the bearing of joint n, between the rotor and the stator.

    θ_n' is the rotor's rate relative to its stator (the base for joint 1, the
    tip body of link 1 carrying motor 2's stator for joint 2); the torque acts
    on the rotor and, reacting, on the stator, so it does the virtual work
    −b θ_n' δθ_n: a generalized force −b θ_n' on the joint coordinate (with joint
    compliance, on the rotor's). The root moment is the clamp's reaction,
    τ_n − b θ_n' − J_rn α_n''. On the linear two-link model it is b added to
    the damping matrix on θ_n. Bounds: 1e-6 to 1 N m s/rad (at the slew's peak
    rate of 1.6 rad/s, 1 N m s/rad is a third of joint 1's peak torque of 4.5 N m).
    """

    name = "joint_viscous_friction"
    title = "viscous friction in a joint bearing"
    parameters = (Parameter("b", "N m s/rad", "viscous friction coefficient b: torque −b θ_n' on rotor n", 1e-3,
                            bounds=(1e-6, 1.0), aliases=("coefficient",)),)
    options = (_joint_option("bearing has the friction"),)
    linear = True
    signature = "damping of the motion of that joint, largest for the slow modes with most joint motion, not growing with frequency"

    def apply(self, model, values: dict, context: EffectContext):
        b, joint = float(values["b"]), values.get("joint", "all")
        if isinstance(model, NonlinearTwoLink):
            return set_per_joint(model, "joint_viscous", joint, b, 0.0, self.name)
        if not isinstance(model, Model):
            raise PluginError(f"{self.name}: cannot apply to {type(model).__name__}")
        C = dense(model.C)
        for i in joint_indices(joint):
            d = int(model.info["theta_dofs"][i])
            C[d, d] += b
        return replace(model, C=C)


@register_effect
class JointCoulombFriction(JointEffect):
    """Coulomb (dry) friction torque in the bearing of joint n, smoothly regularized: −T_c tanh(θ_n'/ω_s).

    The torque opposes the rotor's rate relative to its stator with magnitude
    T_c; the sign is regularized by tanh with the smoothing rate ω_s (an option;
    Andersson, Söderberg & Björklund, Tribology Int. 40 (2007), sec. 2.1), whose
    steep core (slope T_c/ω_s) stands for sticking. It acts on the rotor and,
    reacting, on the stator, as the viscous friction (a generalized force on
    the joint coordinate, or on the rotor's with joint compliance). Nonlinear:
    the nonlinear model only. Bounds: 1e-5 to 0.5 N m (a quarter of joint 2's
    peak slew torque of 1.95 N m, a ninth of joint 1's 4.5 N m).
    """

    name = "joint_coulomb_friction"
    title = "Coulomb (dry) friction in a joint bearing, regularized with tanh"
    parameters = (Parameter("torque", "N m", "Coulomb friction torque T_c: torque −T_c tanh(θ_n'/ω_s) on rotor n",
                            1e-2, bounds=(1e-5, 0.5), aliases=("T_c",)),)
    options = (
        _joint_option("bearing has the friction"),
        Parameter("smoothing", "rad/s", "regularization rate ω_s of tanh(θ_n'/ω_s); refined by diagnose for the "
                  "winning fit when that lowers the error", 1e-2, fit_bounds=(1e-4, 0.1)),
    )
    signature = "amplitude-dependent damping: the joint sticks near rest, offsets of the joint angle after each reversal"

    def apply(self, model, values: dict, context: EffectContext):
        if not isinstance(model, NonlinearTwoLink):
            raise needs_nonlinear(self.name, "the friction law is not linear")
        smoothing = float(values.get("smoothing", 1e-2))
        if any(model.joint_coulomb) and smoothing != model.coulomb_smoothing:
            raise PluginError(f"{self.name}: both joints share one smoothing rate; got {smoothing:g} rad/s, the "
                              f"model has {model.coulomb_smoothing:g} rad/s")
        new = set_per_joint(model, "joint_coulomb", values.get("joint", "all"), float(values["torque"]), 0.0,
                            self.name)
        return replace(new, coulomb_smoothing=smoothing)


@register_effect
class JointCompliance(JointEffect):
    """A torsional spring k between the motor rotor and the root of link n (a compliant gear or shaft).

    The rotor (inertia J_rn), driven by τ_n and read by encoder n, is a
    coordinate of its own, θ_rn; the spring torque k (θ_rn − θ_n) acts between
    it and the link root, whose angle θ_n is no longer measured. The root
    moment is then the spring torque (the link root has no inertia of its own).
    Friction acts on the rotor. Adds a rotor-against-link mode of frequency
    about sqrt(k (1/J_rn + 1/J_link)) / 2π. The nonlinear model only (on the linear
    model it would need a coordinate more). Bounds: 0.1 to 1e3 times the links'
    bending stiffness scale EI/ℓ (from far softer than the link to far stiffer:
    k → ∞ is the rigid transmission).
    """

    name = "joint_compliance"
    title = "torsional compliance between a motor rotor and its link"
    parameters = (Parameter("k", "N m/rad", "torsional stiffness k of the spring between rotor n and link n's root",
                            None, aliases=("stiffness",)),)
    options = (_joint_option("transmission is compliant"),)
    #: (lo, hi) as factors of the smallest and largest EI_n/ℓ_n
    relative_bounds = (0.1, 1e3)
    #: what the relative bounds multiply (docs/effects.md)
    bounds_scale = "EI_n/ℓ_n (smallest, largest)"
    signature = ("a mode of the rotor against the link (encoder and root moment out of phase), joint angles that "
                 "lead the link and the tip")

    @staticmethod
    def scale(model) -> tuple[float, float]:
        """(min, max) of EI_n/ℓ_n [N m/rad]."""
        s = [model.params[f"link{n}.EI"] / model.params[f"link{n}.length"] for n in (1, 2)]
        return min(s), max(s)

    def bounds(self, model) -> dict[str, tuple[float, float]]:
        lo, hi = self.scale(model)
        return {"k": (self.relative_bounds[0] * lo, self.relative_bounds[1] * hi)}

    def defaults(self, model) -> dict[str, float]:
        lo, hi = self.scale(model)
        return {"k": 10.0 * math.sqrt(lo * hi)}

    def apply(self, model, values: dict, context: EffectContext):
        if not isinstance(model, NonlinearTwoLink):
            raise needs_nonlinear(self.name, "the rotor needs a coordinate of its own")
        return set_per_joint(model, "joint_stiffness", values.get("joint", "all"), float(values["k"]), math.inf,
                             self.name)
