"""Closed-form references of the papers: transcendental roots, transfer functions, exact time responses.

Liu (2016), the constrained single flexible link: :mod:`flexsim.exact.liu2016`
(``parameters``, the entire ``functions`` of the beam, ``transfer`` functions,
``open_loop`` and ``closed_loop`` responses) and :mod:`flexsim.exact.roots`
(roots of Table 1 and the Appendix).
"""

from flexsim.exact.liu2016 import (
    LIU2016_GAINS,
    LIU2016_LAMBDA_D,
    ConstrainedArmParameters,
    G_f_u,
    G_lambda_tau,
    G_lambda_u,
    G_root_moment_tau,
    G_tau_u,
    G_theta_tau,
    G_theta_u,
    T_parallel,
    closed_loop_poles,
    closed_loop_response,
    natural_frequencies,
    open_loop_residues,
    open_loop_response,
)
from flexsim.exact.roots import alpha_roots, beta_roots, delta_roots, p_roots, passivity_limit_k, theta_roots, z_roots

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
    "alpha_roots",
    "beta_roots",
    "closed_loop_poles",
    "closed_loop_response",
    "delta_roots",
    "natural_frequencies",
    "open_loop_residues",
    "open_loop_response",
    "p_roots",
    "passivity_limit_k",
    "theta_roots",
    "z_roots",
]
