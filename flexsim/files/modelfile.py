"""Read and validate model files (TOML) into :class:`ModelSpec`.

A model file describes a physical arm: its kind, its nominal parameters by
dotted name (tables ``[link]``, ``[hub]``, ...), the mesh and the physical
effects added to it. The format is documented in ``docs/model_files.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Mapping

import numpy as np
from scipy import sparse

from flexsim.errors import ModelFileError, did_you_mean, located
from flexsim.files.toml import read_toml
from flexsim.model.arms import ARM_CONFIGURATIONS, ARMS
from flexsim.model.effects import apply_effects
from flexsim.model.form import Model
from flexsim.registry import Parameter

TOP_LEVEL_KEYS = ("arm", "name", "description", "reference", "mesh", "effects", "configuration")
MESH_KEYS = ("elements",)
#: beam elements per link the assembly accepts: the state matrix of n elements is dense,
#: (4 n + 4)^2 float64 numbers, 0.5 GiB at this limit; converged results need 32 (docs/model_files.md)
MAX_ELEMENTS = 2048
#: physical range of a nonzero arm parameter by unit [SI]: robot arms from a 1 mm flexure to a 1 km boom.
#: Outside it the assembled matrices lose all digits (EI/h^3 overflows, eigenvalues of M^-1 K lose
#: their relative precision) long before the floating-point limits (docs/model_files.md, "Bounds").
PHYSICAL_RANGES = {
    "m": (1e-3, 1e3),
    "kg/m": (1e-6, 1e6),
    "kg": (1e-9, 1e9),
    "N m^2": (1e-9, 1e12),
    "kg m^2": (1e-12, 1e9),
}


def _link_frequency(EI: float, mass_per_length: float, length: float) -> float:
    """sqrt(EI / (ρ ℓ⁴)) [rad/s]: the scale of a uniform link's bending frequencies (Meirovitch 1967, ch. 5)."""
    return math.sqrt(EI / (mass_per_length * length**4))


#: dimensionless groups and scales of each arm that keep its matrices and its exact roots well conditioned:
#: (name, function of the parameters, (lo, hi)). The inertia ratio ε = I_h/(ρ ℓ³) of Liu (2016, eq. 20) is
#: 3.4e-2 for the apparatus; the bracketing of the exact roots (flexsim.exact.roots) needs it far from 0 and
#: infinity, and a frequency scale outside [1e-3, 1e7] rad/s makes the FE spectrum leave double precision.
CONDITIONING = {
    "constrained_single_link": (
        ("inertia ratio I_h/(ρ ℓ³) (Liu 2016, eq. 20)",
         lambda p: p["hub.inertia"] / (p["link.mass_per_length"] * p["link.length"] ** 3), (1e-6, 1e6)),
        ("frequency scale sqrt(EI/(ρ ℓ⁴)) [rad/s]",
         lambda p: _link_frequency(p["link.EI"], p["link.mass_per_length"], p["link.length"]), (1e-3, 1e7)),
    ),
    "two_link": tuple(
        (f"frequency scale sqrt(EI ℓ/(m ℓ⁴)) of link {n} [rad/s]",
         (lambda p, n=n: _link_frequency(p[f"link{n}.EI"], p[f"link{n}.mass"] / p[f"link{n}.length"],
                                         p[f"link{n}.length"])), (1e-3, 1e7))
        for n in (1, 2)
    ),
}


def check_conditioning(arm: str, params: dict, where: str) -> None:
    """Refuse parameters that are each in range but together ill-conditioned (:data:`CONDITIONING`)."""
    for name, group, (lo, hi) in CONDITIONING.get(arm, ()):
        try:
            value = group(params)
        except (KeyError, ZeroDivisionError, OverflowError, ValueError):
            continue
        # the ends belong to the range up to the rounding of the group's arithmetic (ε = 1e6 given as I_h = 1e6 ρℓ³)
        if not lo * (1 - 1e-12) <= value <= hi * (1 + 1e-12):
            raise ModelFileError(located(where, None, f"the {name} is {value:.3g}, outside [{lo:g}, {hi:g}]: the "
                                         "parameters together are ill-conditioned (docs/model_files.md, Bounds)"))


def check_parameter(p: Parameter, value: object) -> str | None:
    """The fault of an arm parameter's value (declaration, then :data:`PHYSICAL_RANGES`), or None."""
    fault = p.check(value)
    if fault:
        return fault
    lo, hi = PHYSICAL_RANGES.get(p.unit, (None, None))
    value = float(value)
    if lo is not None and value != 0 and not lo <= abs(value) <= hi:
        return (f"{value:g} {p.unit} lies outside the physical range [{lo:g}, {hi:g}] {p.unit} of flexsim's arms "
                "(docs/model_files.md, Bounds); check the unit (SI)")
    return None


def _arm_parameters(arm: str) -> tuple[Parameter, ...]:
    return ARMS[arm].PARAMETERS


def known_arms() -> list[str]:
    """Registry keys of the arm kinds."""
    return sorted(ARMS)


@dataclass(frozen=True)
class ModelSpec:
    """A validated model file.

    Attributes
    ----------
    arm
        Arm kind (``constrained_single_link``, ``two_link``).
    name
        Model name (defaults to the file stem).
    params
        Physical parameters by dotted name [SI units], defaults filled in.
    elements
        Beam elements per link.
    effects
        Effect declarations: each a dict with ``name`` and its parameters.
    path
        The file it was read from (None when built in code).
    text
        The file's text, for provenance.
    description
        Free text.
    """

    arm: str
    name: str
    params: dict[str, float]
    elements: int = 16
    effects: tuple[dict, ...] = ()
    path: str | None = None
    text: str = ""
    description: str = ""
    #: joint angles [rad] of the configuration a two-link model is linearized about (empty: the default)
    configuration: dict = field(default_factory=dict)

    def with_overrides(self, overrides: dict[str, object], where: str = "--set") -> "ModelSpec":
        """A copy with parameters (dotted names) or ``mesh.elements`` replaced, validated."""
        params = dict(self.params)
        elements = self.elements
        declared = {p.name: p for p in _arm_parameters(self.arm)}
        for key, value in overrides.items():
            if key in ("mesh.elements", "solver.elements"):
                elements = _check_elements(value, where, key)
            elif key in declared:
                fault = check_parameter(declared[key], value)
                if fault:
                    raise ModelFileError(located(where, key, fault))
                params[key] = float(value)
            else:
                raise ModelFileError(
                    located(where, key, f"unknown parameter{did_you_mean(key, list(declared) + ['mesh.elements'])}; "
                            f"known: {', '.join(sorted(declared))}, mesh.elements")
                )
        check_conditioning(self.arm, params, where)
        return replace(self, params=params, elements=elements)


def _check_elements(value, path, key="mesh.elements") -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ModelFileError(located(path, key, f"must be a whole number >= 1; got {value!r}"))
    if value > MAX_ELEMENTS:
        states = 4 * value + 4
        raise ModelFileError(located(path, key, f"{value} elements per link exceed the limit of {MAX_ELEMENTS}: its dense "
                                     f"state matrix alone would need {8.0 * states * states / 2**30:.3g} GiB "
                                     f"(({states})^2 float64); 32 elements converge the first modes to 1e-6"))
    return int(value)


def parse(data: dict, path: str | None = None, text: str = "") -> ModelSpec:
    """Validate the TOML tables ``data`` of a model file (see :func:`load`)."""
    where = path or "<model>"
    unknown = [k for k in data if k not in TOP_LEVEL_KEYS and not isinstance(data[k], dict)]
    arm = data.get("arm")
    if arm is None:
        raise ModelFileError(located(where, "arm", f"missing; must be one of {known_arms()}"))
    if arm not in known_arms():
        raise ModelFileError(located(where, "arm", f"unknown arm {arm!r}{did_you_mean(str(arm), known_arms())}; must be one of {known_arms()}"))
    declared = {p.name: p for p in _arm_parameters(arm)}
    groups = sorted({name.split(".")[0] for name in declared})
    for key in data:
        if key in TOP_LEVEL_KEYS:
            continue
        if isinstance(data[key], dict) and key in groups:
            continue
        if key in groups or key in ("mesh", "configuration"):
            raise ModelFileError(located(where, key, f"must be a table [{key}]; got {data[key]!r}"))
        choices = list(TOP_LEVEL_KEYS) + groups
        raise ModelFileError(
            located(where, key, f"unknown key{did_you_mean(key, choices)}; allowed: {', '.join(choices)}")
        )
    del unknown
    params: dict[str, float] = {}
    missing: list[str] = []
    for group in groups:
        table = data.get(group, {})
        for sub, value in table.items():
            name = f"{group}.{sub}"
            if name not in declared:
                raise ModelFileError(
                    located(where, name, f"unknown parameter{did_you_mean(name, declared)}; known: {', '.join(sorted(declared))}")
                )
            fault = check_parameter(declared[name], value)
            if fault:
                raise ModelFileError(located(where, name, fault))
            params[name] = float(value)
    for name, p in declared.items():
        if name not in params:
            if p.required:
                missing.append(f"{name} [{p.unit}]")
            else:
                params[name] = float(p.default)
    if missing:
        raise ModelFileError(located(where, None, f"required parameters missing: {', '.join(missing)}"))
    mesh = data.get("mesh", {})
    if not isinstance(mesh, dict):
        raise ModelFileError(located(where, "mesh", "must be a table [mesh] with key 'elements'"))
    for key in mesh:
        if key not in MESH_KEYS:
            raise ModelFileError(located(where, f"mesh.{key}", f"unknown key{did_you_mean(key, MESH_KEYS)}; allowed: elements"))
    elements = _check_elements(mesh.get("elements", 16), where)
    effects = data.get("effects", [])
    if not isinstance(effects, list) or not all(isinstance(e, dict) for e in effects):
        raise ModelFileError(located(where, "effects", "must be an array of tables [[effects]], each with a 'name'"))
    for i, effect in enumerate(effects):
        if "name" not in effect:
            raise ModelFileError(located(where, f"effects[{i}]", "missing 'name' of the effect"))
    check_conditioning(arm, params, where)
    configuration = _check_configuration(data.get("configuration", {}), arm, where)
    name = data.get("name") or (Path(path).stem if path else "model")
    return ModelSpec(
        arm=arm,
        name=str(name),
        params=params,
        elements=elements,
        effects=tuple(dict(e) for e in effects),
        path=path,
        text=text,
        description=str(data.get("description", "")),
        configuration=configuration,
    )


def _check_configuration(table, arm: str, where: str) -> dict:
    """The ``[configuration]`` table: joint angles [rad] of an arm that declares one (:data:`ARM_CONFIGURATIONS`)."""
    keys = tuple(ARM_CONFIGURATIONS.get(arm, ()))
    listed = ", ".join(keys) or "theta1, theta2"
    if not isinstance(table, dict):
        raise ModelFileError(located(where, "configuration", f"must be a table [configuration] with {listed} [rad]; got {table!r}"))
    if not table:
        return {}
    if not keys:
        owners = ", ".join(repr(a) for a in ARM_CONFIGURATIONS)
        raise ModelFileError(located(where, "configuration", f"arm {arm!r} is not linearized about a configuration "
                                     f"(only {owners} is); remove [configuration]"))
    out = {}
    for key, value in table.items():
        if key not in keys:
            raise ModelFileError(located(where, f"configuration.{key}", f"unknown key{did_you_mean(key, keys)}; allowed: {listed} [rad]"))
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ModelFileError(located(where, f"configuration.{key}", f"must be a finite number [rad]; got {value!r}"))
        out[key] = float(value)
    return out


def load(path: str | Path) -> ModelSpec:
    """Read and validate a model file.

    Raises
    ------
    ModelFileError
        The file is missing or not TOML, or a key is unknown, a parameter is
        missing, not a number or out of its bounds; the message names the
        file, the field and what is allowed.
    """
    data, text = read_toml(path, ModelFileError, "model file")
    return parse(data, str(path), text)


def configuration_angles(spec: ModelSpec, given: Mapping[str, float] | None = None) -> tuple[float, ...] | None:
    """θ̄ [rad] a model is linearized about: ``given`` angles over the file's ``[configuration]`` over the arm's
    defaults (:data:`~flexsim.model.arms.ARM_CONFIGURATIONS`), in the arm's key order; None for an arm without one."""
    defaults = ARM_CONFIGURATIONS.get(spec.arm)
    if defaults is None:
        return None
    angles = {**defaults, **spec.configuration, **dict(given or {})}
    return tuple(float(angles[key]) for key in defaults)


def build(spec: ModelSpec) -> Model:
    """Assemble the :class:`flexsim.model.form.Model` of a spec (effects applied)."""
    if spec.configuration:
        model = ARMS[spec.arm].build(spec.params, spec.elements, theta=configuration_angles(spec))
    else:
        model = ARMS[spec.arm].build(spec.params, spec.elements)
    if spec.effects:
        model = apply_effects(model, spec.effects, where=spec.path or spec.name)
    _check_conditioning(model, spec)
    return model


def _check_conditioning(model: Model, spec: ModelSpec) -> None:
    """Refuse assembled matrices that are not finite (parameters at the edges of their ranges combined)."""
    for symbol in ("M", "K"):
        matrix = getattr(model, symbol, None)
        if matrix is None:
            continue
        values = matrix.data if sparse.issparse(matrix) else np.asarray(matrix, dtype=float)
        if not np.all(np.isfinite(values)):
            raise ModelFileError(located(spec.path or spec.name, None, f"the assembled {symbol} matrix is not finite; "
                                         "the parameters together leave floating point (docs/model_files.md, Bounds)"))
