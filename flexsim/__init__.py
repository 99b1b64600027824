"""flexsim: simulation of flexible robot arms, checked against exact solutions."""

__version__ = "0.1.0"
