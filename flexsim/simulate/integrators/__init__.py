"""Time integrators: the contract, the registry and the built-in Newmark family."""

from flexsim.simulate.integrators.base import INTEGRATORS, get_integrator, register_integrator
from flexsim.simulate.integrators.newmark import HHTAlpha, Newmark, NewmarkFamily

__all__ = ["INTEGRATORS", "get_integrator", "register_integrator", "Newmark", "HHTAlpha", "NewmarkFamily"]
