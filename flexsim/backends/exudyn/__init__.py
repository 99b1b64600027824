"""The exudyn backend: flexsim's arms as nonlinear flexible multibody systems, stepped by exudyn.

A scenario with ``solver.backend = "exudyn"`` is run here instead of by
flexsim's own finite elements and Newmark integrator. The arm is rebuilt from
the same model-file parameters as an exudyn multibody system: large rigid
rotations, geometrically nonlinear beams, all inertial coupling. Everything
exudyn calls (nodes, objects, markers, loads, PascalCase methods) stays in
this package (``shared/STYLE.md`` §1), which is handed resolved inputs by
:mod:`flexsim.simulate.runner` and never reads files.

Modules, in the order a run uses them:

``dependency``  exudyn imported on first use, named when missing
``options``     :class:`ExudynOptions` (beam, axial stiffness, coupling, tolerances, configuration)
``builder``     items composed the exudyn way (bodies, links, joints, clamps, torques)
``arm``         :class:`ExudynArm`: inputs, the reading of the state, energy, linearization
``arms``        the constrained arm (Liu 2016) and the two-link arm (Damaren 1998); :func:`build`
``coupling``    controllers called from the pre-step hook (or load user functions)
``run``         :func:`simulate`: stepping, sensors -> :class:`flexsim.result.Result`

References
----------
J. Gerstmayr, "Exudyn - a C++-based Python package for flexible multibody
systems", Multibody System Dynamics 60 (2024) 533-561.
"""

from flexsim.backends.exudyn import dependency
from flexsim.backends.exudyn.arm import CONTACT_SIGN, ROOT_MOMENT_SIGN, STATIC_MULTIPLIER_SIGN, ExudynArm
from flexsim.backends.exudyn.arms import ARMS, build, linearized_frequencies
from flexsim.backends.exudyn.dependency import EXUDYN_VERSION, ExudynUnavailable, require_exudyn
from flexsim.backends.exudyn.options import BEAMS, COUPLINGS, ExudynOptions, options_for
from flexsim.backends.exudyn.run import equilibrate, settings, simulate, solve_static

__all__ = ["ARMS", "BEAMS", "COUPLINGS", "CONTACT_SIGN", "EXUDYN_VERSION", "ExudynArm", "ExudynOptions",
           "ExudynUnavailable", "ROOT_MOMENT_SIGN", "STATIC_MULTIPLIER_SIGN", "build", "dependency", "equilibrate",
           "linearized_frequencies", "options_for", "require_exudyn", "settings", "simulate", "solve_static"]
