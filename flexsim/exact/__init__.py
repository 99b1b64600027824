"""Closed-form references of the papers: transcendental roots, transfer functions, exact time responses.

Liu (2016), the constrained single flexible link: :mod:`flexsim.exact.liu2016`
(``parameters``, the entire ``functions`` of the beam, ``transfer`` functions,
``open_loop`` and ``closed_loop`` responses) and :mod:`flexsim.exact.roots`
(roots of Table 1 and the Appendix).
"""

from flexsim.exact import liu2016, roots
from flexsim.exact.liu2016 import *  # noqa: F403 (the names of liu2016.__all__, listed there once)
from flexsim.exact.roots import *  # noqa: F403 (the names of roots.__all__)

__all__ = [*liu2016.__all__, *roots.__all__]
