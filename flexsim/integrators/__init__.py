"""Time integrators: the contract, the registry and the built-in Newmark family."""

from .base import INTEGRATORS, Trajectory, get_integrator, register_integrator
from .newmark import HHTAlpha, Newmark, NewmarkFamily

__all__ = ["INTEGRATORS", "Trajectory", "get_integrator", "register_integrator", "Newmark", "HHTAlpha", "NewmarkFamily"]
