"""flexsim: simulation of flexible robot arms, checked against exact solutions.

The package reads in the order the data flows::

    files/      model and scenario files, archives, measurement files, the comparison history (the only package
                that opens files)
    model/      mesh, elements, assembly, the assembled Model; arms/ (one module per arm kind); effects/
    linear/     the one state-space form, exact discretization, statics, natural frequencies, poles
    simulate/   input signals, integrators, the driver (model + inputs -> Result), the replay of a measurement
    backends/   exudyn (the same models as flexible multibody systems)
    controllers/  the controller contract, the literature's controllers, closing the loop
    judge/      residual statistics, modal identification, compare, diagnose
    studies/    refinement against exact solutions, parameter sweeps
    exact/      closed-form references of the papers
    plots/      every figure
    cli/        the command line: parses, calls the functions below, prints

The same work from Python (each a plain function; the command line is a thin layer over them)::

    import flexsim

    scenario = flexsim.load_scenario("scenarios/liu2016_open_loop.toml", {"solver.t_end": 0.5})
    result = flexsim.run(scenario)                  # Result: time, channels, units, metadata (provenance)
    result.channels["contact_force"]                # [N], shape (n,)

    spec = flexsim.load_model("models/liu2016.toml")
    measurement = flexsim.read_measurement("example_damped.h5")
    replayed = flexsim.replay(flexsim.build_model(spec), measurement)   # a Result on the measurement's times
    comparison, model = flexsim.compare(spec, measurement)              # errors per channel, modes, whiteness
    diagnosis = flexsim.diagnose(spec, measurement)                     # ranked candidate effects, verdict

The names are loaded on first use, so ``import flexsim`` (and the command line's start) stays fast.
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

#: public name -> (module, attribute)
_PUBLIC = {
    "load_model": ("flexsim.files.modelfile", "load"),
    "build_model": ("flexsim.files.modelfile", "build"),
    "ModelSpec": ("flexsim.files.modelfile", "ModelSpec"),
    "load_scenario": ("flexsim.files.scenario", "load"),
    "Scenario": ("flexsim.files.scenario", "Scenario"),
    "run": ("flexsim.simulate.runner", "run"),
    "Result": ("flexsim.result", "Result"),
    "Model": ("flexsim.model.form", "Model"),
    "write_archive": ("flexsim.files.archive", "write"),
    "load_archive": ("flexsim.files.archive", "load"),
    "read_measurement": ("flexsim.files.measurement", "read"),
    "write_measurement": ("flexsim.files.measurement", "write"),
    "Measurement": ("flexsim.files.measurement", "Measurement"),
    "replay": ("flexsim.simulate.replay", "replay"),
    "compare": ("flexsim.judge.compare", "compare_spec"),
    "diagnose": ("flexsim.judge.diagnose", "diagnose"),
    "Parameter": ("flexsim.registry", "Parameter"),
    "Effect": ("flexsim.model.effects", "Effect"),
    "register_effect": ("flexsim.model.effects", "register_effect"),
    "Controller": ("flexsim.controllers", "Controller"),
    "register_controller": ("flexsim.controllers", "register_controller"),
}

__all__ = ["__version__", *_PUBLIC]


def __getattr__(name: str):
    """Load a public name on first use (PEP 562)."""
    try:
        module, attribute = _PUBLIC[name]
    except KeyError:
        raise AttributeError(f"module 'flexsim' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(module), attribute)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_PUBLIC))
