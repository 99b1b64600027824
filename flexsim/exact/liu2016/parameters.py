"""Physical parameters, gains and desired force of the constrained single flexible link (Liu 2016)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from flexsim.exact.roots import ExactSolutionError

#: Virtual-output weight and PD gains of Liu (2016) section 8 (dimensionless).
LIU2016_GAINS: dict[str, float] = {"k": 0.7, "kp": 3.054, "kd": 1.847}

#: Desired contact force of Liu (2016) eq. 58, λ_d(t) = 1 − 6 e^{−5t} + 5 e^{−6t} [N]:
#: (constant [N], ((amplitude [N], rate [1/s]), ...)).
LIU2016_LAMBDA_D: tuple[float, tuple[tuple[float, float], ...]] = (1.0, ((-6.0, 5.0), (5.0, 6.0)))


@dataclass(frozen=True)
class ConstrainedArmParameters:
    """Physical parameters of the hub + tip-pinned link (Liu 2016 section 2).

    Change one with :func:`dataclasses.replace`.
    """

    #: ℓ, link length [m].
    length: float
    #: ρ, mass per unit length of the link [kg/m].
    mass_per_length: float
    #: EI, flexural rigidity of the link [N m²].
    EI: float
    #: I_h, moment of inertia of the hub [kg m²].
    hub_inertia: float

    def __post_init__(self) -> None:
        bad = []
        for name, unit in (("length", "m"), ("mass_per_length", "kg/m"), ("EI", "N m^2"), ("hub_inertia", "kg m^2")):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
                bad.append(f"{name} must be a number [{unit}]; got {value!r}")
            elif not (math.isfinite(value) and value > 0):
                bad.append(f"{name} must be finite and > 0 [{unit}]; got {value!r}")
            else:
                object.__setattr__(self, name, float(value))
        if bad:
            raise ExactSolutionError("ConstrainedArmParameters: " + "; ".join(bad))

    @property
    def eps(self) -> float:
        """ε = I_h/(ρℓ³), hub inertia over link inertia scale (eq. 21), dimensionless."""
        return self.hub_inertia / (self.mass_per_length * self.length**3)

    @property
    def time_scale(self) -> float:
        """√(ρℓ⁴/EI) [s]: s = ŝ / time_scale, ω [rad/s] = β² / time_scale (eq. 21)."""
        return math.sqrt(self.mass_per_length * self.length**4 / self.EI)

    @classmethod
    def nominal(cls) -> ConstrainedArmParameters:
        """Liu (2016) section 8 (apparatus of Matsuno & Kasai 1998).

        ρ = 0.405 kg/m, EI = 2.06e11 Pa × 1.41e-11 m⁴ = 2.9046 N m², ℓ = 0.9 m,
        I_h = 0.01 kg m² (ε = 3.387e-2).
        """
        return cls(length=0.9, mass_per_length=0.405, EI=2.06e11 * 1.41e-11, hub_inertia=0.01)


def _check_params(params: Any) -> ConstrainedArmParameters:
    if not isinstance(params, ConstrainedArmParameters):
        raise TypeError(f"params must be a ConstrainedArmParameters; got {type(params).__name__}")
    return params


def _check_k(k: float) -> float:
    k = float(k)
    if not 0.0 <= k < 1.0:
        raise ExactSolutionError(f"k must satisfy 0 <= k < 1 (Liu 2016, eq. 34); got {k!r}")
    return k

