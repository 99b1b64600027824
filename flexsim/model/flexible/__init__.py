"""Nonlinear flexible two-link arm: component modes of the links, the floating-frame equations, the slew inputs."""
