"""Settings of the exudyn model and solver, and the ones a scenario implies."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

from flexsim.errors import PluginError, ScenarioError, located

#: beam elements of the links
BEAMS = ("ancf", "ge")

#: ways of calling controllers (:mod:`flexsim.backends.exudyn.coupling`)
COUPLINGS = ("prestep", "implicit")


@dataclass(frozen=True)
class ExudynOptions:
    """Settings of the exudyn model and solver; change with :func:`dataclasses.replace`."""

    #: link elements: ``"ancf"`` (ObjectANCFCable2D, Euler-Bernoulli) or ``"ge"`` (geometrically exact, Timoshenko)
    beam: str = "ancf"
    #: EA ℓ²/EI: axial stiffness of the links relative to bending; flexsim's links are inextensible
    axial_stiffness_ratio: float = 1e6
    #: EA [N] of the links; overrides the ratio when given (stiff links: see docs/exudyn_backend.md)
    axial_stiffness: float | None = None
    #: GA/EA (``beam = "ge"``)
    shear_stiffness_ratio: float = 0.4
    #: ``"prestep"`` (controller sampled before each step, held over it) or ``"implicit"`` (load user functions)
    coupling: str = "prestep"
    #: Newton tolerances of exudyn: the defaults 1e-8/1e-10 stall on stiff beams (shared/notes/exudyn.md);
    #: the absolute one (residual forces) grows with the mesh: 1e-7 stalls at 16 elements per link
    newton_relative_tolerance: float = 1e-6
    newton_absolute_tolerance: float = 1e-6
    #: sparse LU (EigenSparse) or dense
    sparse: bool = True
    #: initial joint angles (θ1, θ2) [rad] of the two-link arm, at rest and undeformed
    configuration: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        if self.beam not in BEAMS:
            raise PluginError(f"exudyn option beam must be one of {BEAMS}; got {self.beam!r}")
        if self.coupling not in COUPLINGS:
            raise PluginError(f"exudyn option coupling must be one of {COUPLINGS}; got {self.coupling!r}")
        if not self.axial_stiffness_ratio > 0:
            raise PluginError(f"exudyn option axial_stiffness_ratio must be > 0; got {self.axial_stiffness_ratio!r}")
        if self.axial_stiffness is not None and not self.axial_stiffness > 0:
            raise PluginError(f"exudyn option axial_stiffness must be > 0 [N]; got {self.axial_stiffness!r}")
        object.__setattr__(self, "configuration", tuple(float(v) for v in self.configuration))

    def EA(self, EI: float, length: float) -> float:
        """Axial stiffness [N] of a link of flexural rigidity EI [N m²] and length ℓ [m]."""
        if self.axial_stiffness is not None:
            return float(self.axial_stiffness)
        return self.axial_stiffness_ratio * EI / length**2


def options_for(arm: str, perturbation: Mapping[str, object], where: str = "") -> ExudynOptions:
    """Backend options of a run: the two-link start configuration from a scenario's ``initial.perturbation``.

    On the exudyn backend ``initial.perturbation = {joint_angle_1 = a, joint_angle_2 = b}``
    [rad] starts the two-link arm undeformed and at rest at θ = (a, b) (offsets from the
    fully extended reference configuration θ = 0, which is exact for the nonlinear model).
    """
    perturbation = dict(perturbation)
    if not perturbation:
        return ExudynOptions()
    if arm != "two_link":
        raise ScenarioError(located(where, "initial.perturbation", "is not supported by the exudyn backend for the "
                                    "constrained arm (it would break the tip constraint); use the custom backend"))
    allowed = ("joint_angle_1", "joint_angle_2")
    config = [0.0, 0.0]
    for name, value in perturbation.items():
        if name not in allowed:
            raise ScenarioError(located(where, f"initial.perturbation.{name}", f"the exudyn two-link arm starts from "
                                        f"joint angles only; allowed: {', '.join(allowed)}"))
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ScenarioError(located(where, f"initial.perturbation.{name}", f"must be a number [rad]; got {value!r}"))
        config[allowed.index(name)] = float(value)
    return ExudynOptions(configuration=tuple(config))
