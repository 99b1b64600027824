"""Time integrators: the contract, the registry and the built-in Newmark family."""

from flexsim.simulate.integrators.base import INTEGRATORS, Trajectory, get_integrator, register_integrator
from flexsim.simulate.integrators.newmark import HHTAlpha, Newmark, NewmarkFamily

__all__ = ["INTEGRATORS", "Trajectory", "get_integrator", "register_integrator", "Newmark", "HHTAlpha", "NewmarkFamily"]
