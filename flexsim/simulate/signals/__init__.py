"""Input signals of scenario files: named, vectorized functions of time.

Each signal is a frozen dataclass with a registry key ``name``, a
``parameters`` table ``(key, unit, default, doc)`` from which its docstring's
Parameters section is generated, ``__call__(t)`` and ``derivative(t)``. Both
take a time [s], scalar (returning a float) or an array (returning an array of
the same shape). ``u`` stands for the unit of the input the signal drives: N m
for a hub or joint torque, N for a contact-force reference.

A scenario file gives a signal as a TOML table with a ``type`` key, built by
:func:`signal_from_spec`::

    hub_torque = {type = "raised_cosine_step", amplitude = 0.9, duration = 0.5}
    lambda_d = {type = "exponentials", constant = 1.0, terms = [[-6.0, 5.0], [5.0, 6.0]]}

Examples
--------
>>> step = signal_from_spec({"type": "smoothstep", "amplitude": 0.9, "duration": 0.45}, "inputs.hub_torque")
>>> step(0.45), step.derivative(0.45)
(0.9, 0.0)
"""

from flexsim.registry import Parameter
from flexsim.simulate.signals.base import SIGNALS, Signal, register, signal_from_spec
from flexsim.simulate.signals.library import (Chirp, Constant, Exponentials, Multisine, RaisedCosineStep, Ramp,
                                             Smoothstep, Sum, Table, table_from_measurement)

__all__ = [
    "SIGNALS",
    "Chirp",
    "Constant",
    "Exponentials",
    "Multisine",
    "Parameter",
    "RaisedCosineStep",
    "Ramp",
    "Signal",
    "Smoothstep",
    "Sum",
    "Table",
    "register",
    "signal_from_spec",
    "table_from_measurement",
]
