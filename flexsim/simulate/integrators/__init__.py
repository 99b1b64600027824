"""Time integrators: the contract, the registry, the built-in Newmark family and the exact linear stepping."""

from flexsim.simulate.integrators.base import INTEGRATORS, get_integrator, register_integrator
from flexsim.simulate.integrators.newmark import HHTAlpha, Newmark, NewmarkFamily
from flexsim.simulate.integrators.exact import Exact

__all__ = ["INTEGRATORS", "get_integrator", "register_integrator", "Newmark", "HHTAlpha", "NewmarkFamily", "Exact"]
