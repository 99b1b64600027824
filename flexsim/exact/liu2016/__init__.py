"""Exact solution of the constrained single flexible link of Liu (2016).

A hub of inertia I_h drives a uniform Euler-Bernoulli link (length ℓ, mass per
length ρ, rigidity EI) whose tip is pinned against a rigid surface. This module
gives, without any spatial discretization:

* the natural frequencies (roots of eq. 33, :mod:`flexsim.exact.roots`);
* the transfer functions of eqs. 29, 34, 37, 39-41 as functions of the
  physical Laplace variable s [rad/s], stable for all |s|;
* the open-loop responses to a hub torque, from rest, by residues at the exact
  poles with a static (mode-acceleration) correction;
* the closed-loop poles (eq. 56) and responses (eqs. 46, 52-55) of the
  passivity-based PD force control of section 7.

Conventions (``shared/formats/measurement.md``): hub_torque τ > 0 drives the
arm into the surface; hub_angle θ counter-clockwise positive; contact_force
λ > 0 while pressing; root_moment = EI v_xx(0, t), equal to τ in static
equilibrium (eq. 20: θ = λℓ²/(3EI) = τℓ/(3EI), τ = λℓ). With these signs
eq. 29 holds as printed; eq. 27 must read τ = −C₁ EI (β²/ℓ²)[...] (see
``docs/exact.md``, errata).

Notes
-----
With β⁴ = −ŝ², ŝ = √(ρℓ⁴/EI)·s (eq. 21), every transfer function is a ratio
of the five entire functions of z = ŝ² (each 1 at z = 0, Appendix A1-A4)

* P = sin β sinh β / β²                                  (A2)
* Q = 3 (cosh β sin β − cos β sinh β) / (2 β³)           (A3)
* Z = (sin β + sinh β) / (2 β)                           (A1)
* R = (1 + cosh β cos β) / 2                             (A4)
* Δ = [β (1 + cosh β cos β) − (sin β + sinh β)] / (−11 β⁵/60)   (eq. 38)

which are even in β and unchanged by β → jβ, so the branch of β does not
matter. In terms of them, with D = P + (ε/3) ŝ² Q (eq. 33 / 2β²):

* G_λτ = Z / (ℓ D),  G_θτ = ℓ Q / (3 EI D),  G_Mτ = P / D = 1 − I_h s² G_θτ
* G_λu = 3 Z / (ℓ ε ŝ² Q),  G_fu = 3 (k Z + (1 − k) R) / (ℓ ε ŝ² Q)
* T = G_fu − G_λu = 11 (1 − k) Δ / (40 ℓ ε Q)
* G_θu = 1 / (I_h s²),  G_τu = 3 D / (ε ŝ² Q)

For |β| < 1.5 the functions are summed from their Taylor series in β⁴ = −z
(no 0/0 at s = 0); beyond, from exponentials e^{±β ± jβ} scaled by
e^{−(|Re β| + |Im β|)}, a factor common to all five that cancels in every
ratio (no overflow of cosh at large |s|).

References
----------
L.-Y. Liu, "Stability analysis for a constrained single-link flexible arm using
linear distributed parameter approach", Appl. Math. Inf. Sci. 10(4), 2016.
"""


from __future__ import annotations

from flexsim.exact.liu2016.closed_loop import closed_loop_poles, closed_loop_response
from flexsim.exact.liu2016.open_loop import natural_frequencies, open_loop_residues, open_loop_response
from flexsim.exact.liu2016.parameters import LIU2016_GAINS, LIU2016_LAMBDA_D, ConstrainedArmParameters
from flexsim.exact.liu2016.transfer import (
    G_f_u,
    G_lambda_tau,
    G_lambda_u,
    G_root_moment_tau,
    G_tau_u,
    G_theta_tau,
    G_theta_u,
    T_parallel,
)

__all__ = [
    "LIU2016_GAINS",
    "LIU2016_LAMBDA_D",
    "ConstrainedArmParameters",
    "G_f_u",
    "G_lambda_tau",
    "G_lambda_u",
    "G_root_moment_tau",
    "G_tau_u",
    "G_theta_tau",
    "G_theta_u",
    "T_parallel",
    "closed_loop_poles",
    "closed_loop_response",
    "natural_frequencies",
    "open_loop_residues",
    "open_loop_response",
]
