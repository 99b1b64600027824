"""The nonlinear two-link model as a value: the arm's parameters, the physical effects added to it, its discretization.

:class:`NonlinearTwoLink` is to the large-motion two-link arm what
:class:`flexsim.model.form.Model` is to a linear arm: what the effects of
``flexsim.model.effects`` change (``dataclasses.replace``: it is frozen), what
``flexsim.simulate.two_link_nonlinear.simulate_model`` replays and what
compare and diagnose judge. It holds no matrices: the equations are built
from it when it is simulated (:func:`flexsim.model.flexible.arm.two_link_arm`).

Fields are SI; every effect field defaults to "absent", so
``NonlinearTwoLink(params)`` is the nominal arm of the model file.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from flexsim.model.arms.two_link import ARM, CHANNELS as _DECLARED

#: output channels with units (shared/formats/measurement.md, two-link table)
OUTPUTS = {c.name: c.unit for c in _DECLARED if c.role == "output" and c.measured}
#: the inputs (commanded joint torques) in the order of U's columns
INPUTS = tuple(c.name for c in _DECLARED if c.role == "input")


@dataclass(frozen=True)
class ChannelUnit:
    """A channel's name and unit (what compare and diagnose read of ``model.channels[name]``)."""

    name: str
    unit: str


@dataclass(frozen=True)
class NonlinearTwoLink:
    """The planar two-link flexible arm at large motion, with the effects added to it (module docstring).

    Attributes
    ----------
    params
        The arm's parameters by dotted name (``link1.length`` ... ``rotor2.inertia``) [SI].
    elements, modes
        Hermite elements of each link, component modes kept per link (None: every nodal DOF). The defaults
        (24, 14) replay the 4 s slew of ``models/damaren1998.toml`` at 1 kHz within 0.04 noise_std (RMS, joint
        angles; 0.12 at most) of 32 elements and 16 modes (docs/two_link_nonlinear.md, "Speed").
    tol
        Newton tolerance of the integrator on the coordinates [m, rad] (1e-11: the outputs as at 1e-12 to
        0.01 noise_std; 1e-10 leaves 1.5 noise_std in the joint angles).
    step
        Integrator step [s]; None: the sample interval of the record replayed (it must divide it).
    initial_angles
        (θ1, θ2) at t = 0 [rad]; None: the record's first samples of the joint angles.
    gravity
        g [m/s²] along −y of the base frame (0: horizontal plane).
    joint_viscous
        b_n [N m s/rad] of joint n: torque −b_n θ_n' on rotor n, its reaction on the stator.
    joint_coulomb
        T_c,n [N m] of joint n (smooth law: see ``coulomb_smoothing``).
    coulomb_smoothing
        ω_s [rad/s]: the Coulomb torque is −T_c tanh(θ_n'/ω_s).
    joint_stiffness
        k_n [N m/rad] of a torsional spring between rotor n (driven by τ_n, read by encoder n) and the
        root of link n; ``math.inf``: a rigid transmission.
    kelvin_voigt
        c_kv,n [s] of link n: bending moment EI (κ + c_kv κ'); the root-moment channel reads EI κ.
    actuator_lag
        T_n [s] of input n: T τ_a' + τ_a = τ (0: none).
    sensor_gain
        Channel name -> recorded / true value (absent: 1).
    info
        ``effects`` (declarations applied, as ``Model.info``) and anything the effects record.
    """

    params: dict[str, float]
    elements: int = 24
    modes: int | None = 14
    step: float | None = None
    initial_angles: tuple[float, float] | None = None
    gravity: float = 0.0
    joint_viscous: tuple[float, float] = (0.0, 0.0)
    joint_coulomb: tuple[float, float] = (0.0, 0.0)
    coulomb_smoothing: float = 1e-2
    joint_stiffness: tuple[float, float] = (math.inf, math.inf)
    kelvin_voigt: tuple[float, float] = (0.0, 0.0)
    actuator_lag: tuple[float, float] = (0.0, 0.0)
    sensor_gain: dict[str, float] = field(default_factory=dict)
    info: dict = field(default_factory=dict)
    tol: float = 1e-11

    #: arm kind key (``flexsim.model.arms``)
    arm = ARM
    #: never linear: compare and diagnose replay it by :func:`flexsim.simulate.two_link_nonlinear.simulate_model`
    is_linear = False
    inputs = INPUTS

    @property
    def channels(self) -> dict[str, ChannelUnit]:
        """Output channels the model simulates, name -> :class:`ChannelUnit`."""
        return {name: ChannelUnit(name, unit) for name, unit in OUTPUTS.items()}
