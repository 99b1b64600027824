"""Simulation in time: input signals, integrators, the driver (Model + inputs -> Result), the replay of a measurement."""
