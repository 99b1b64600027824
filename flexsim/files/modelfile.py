"""Read and validate model files (TOML) into :class:`ModelSpec`.

A model file describes a physical arm: its kind, its nominal parameters by
dotted name (tables ``[link]``, ``[hub]``, ...), the mesh and the physical
effects added to it. The format is documented in ``docs/model_files.md``.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass, field, replace

import numpy as np
from pathlib import Path

from flexsim.errors import ModelFileError, located
from flexsim.params import Parameter

TOP_LEVEL_KEYS = ("arm", "name", "description", "reference", "mesh", "effects", "configuration")
#: keys of the [configuration] table (two-link arm: the linearization point) [rad]
CONFIGURATION_KEYS = ("theta1", "theta2")
MESH_KEYS = ("elements",)


def _arm_parameters(arm: str) -> tuple[Parameter, ...]:
    from flexsim.model.arms import ARMS

    return ARMS[arm].PARAMETERS


def known_arms() -> list[str]:
    """Registry keys of the arm kinds."""
    from flexsim.model.arms import ARMS

    return sorted(ARMS)


def nearest(word: str, choices) -> str:
    """' (did you mean X?)' for the closest of ``choices``, or ''."""
    match = difflib.get_close_matches(word, list(choices), n=1, cutoff=0.5)
    return f" (did you mean {match[0]!r}?)" if match else ""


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
            if key == "mesh.elements":
                elements = _check_elements(value, where, key)
            elif key in declared:
                fault = declared[key].check(value)
                if fault:
                    raise ModelFileError(located(where, key, fault))
                params[key] = float(value)
            else:
                raise ModelFileError(
                    located(where, key, f"unknown parameter{nearest(key, list(declared) + ['mesh.elements'])}; "
                            f"known: {', '.join(sorted(declared))}, mesh.elements")
                )
        return replace(self, params=params, elements=elements)


def _check_elements(value, path, key="mesh.elements") -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ModelFileError(located(path, key, f"must be a whole number >= 1; got {value!r}"))
    return int(value)


def parse(data: dict, path: str | None = None, text: str = "") -> ModelSpec:
    """Validate the TOML tables ``data`` of a model file (see :func:`load`)."""
    where = path or "<model>"
    unknown = [k for k in data if k not in TOP_LEVEL_KEYS and not isinstance(data[k], dict)]
    arm = data.get("arm")
    if arm is None:
        raise ModelFileError(located(where, "arm", f"missing; must be one of {known_arms()}"))
    if arm not in known_arms():
        raise ModelFileError(located(where, "arm", f"unknown arm {arm!r}{nearest(str(arm), known_arms())}; must be one of {known_arms()}"))
    declared = {p.name: p for p in _arm_parameters(arm)}
    groups = sorted({name.split(".")[0] for name in declared})
    for key in data:
        if key in TOP_LEVEL_KEYS:
            continue
        if isinstance(data[key], dict) and key in groups:
            continue
        choices = list(TOP_LEVEL_KEYS) + groups
        raise ModelFileError(
            located(where, key, f"unknown key{nearest(key, choices)}; allowed: {', '.join(choices)}")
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
                    located(where, name, f"unknown parameter{nearest(name, declared)}; known: {', '.join(sorted(declared))}")
                )
            fault = declared[name].check(value)
            if fault:
                raise ModelFileError(located(where, name, fault))
            params[name] = float(value)
    for name, p in declared.items():
        if name not in params:
            if p.default is None:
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
            raise ModelFileError(located(where, f"mesh.{key}", f"unknown key{nearest(key, MESH_KEYS)}; allowed: elements"))
    elements = _check_elements(mesh.get("elements", 16), where)
    effects = data.get("effects", [])
    if not isinstance(effects, list) or not all(isinstance(e, dict) for e in effects):
        raise ModelFileError(located(where, "effects", "must be an array of tables [[effects]], each with a 'name'"))
    for i, effect in enumerate(effects):
        if "name" not in effect:
            raise ModelFileError(located(where, f"effects[{i}]", "missing 'name' of the effect"))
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
    """The ``[configuration]`` table: joint angles [rad] (two-link arm only)."""
    if not table:
        return {}
    if arm != "two_link":
        raise ModelFileError(located(where, "configuration", f"only the two_link arm has a configuration; arm is {arm!r}"))
    if not isinstance(table, dict):
        raise ModelFileError(located(where, "configuration", "must be a table with theta1, theta2 [rad]"))
    out = {}
    for key, value in table.items():
        if key not in CONFIGURATION_KEYS:
            raise ModelFileError(located(where, f"configuration.{key}", f"unknown key{nearest(key, CONFIGURATION_KEYS)}; allowed: theta1, theta2 [rad]"))
        if isinstance(value, bool) or not isinstance(value, (int, float)) or value != value:
            raise ModelFileError(located(where, f"configuration.{key}", f"must be a number [rad]; got {value!r}"))
        out[key] = float(value)
    return out


def with_measured_configuration(spec: "ModelSpec", measurement) -> tuple["ModelSpec", str]:
    """For a two-link spec without ``[configuration]``: linearize at the measurement's initial joint angles.

    Returns the spec and a sentence saying what was done ('' when nothing was).
    """
    if spec.arm != "two_link" or spec.configuration:
        return spec, ""
    names = ("joint_angle_1", "joint_angle_2")
    if not all(n in measurement.channels for n in names):
        return spec, ""
    from flexsim.simulate.replay import replay

    # first guess: the first samples; then the offset that the replayed deviations leave on average
    # (one sample carries the sensor noise; the mean over the record does not)
    theta = {f"theta{i + 1}": float(measurement.channels[n].values[0]) for i, n in enumerate(names)}
    trial = replace(spec, configuration=theta)
    rep = replay(build(trial), measurement, outputs=list(names))
    for i, n in enumerate(names):
        theta[f"theta{i + 1}"] += float(np.mean(measurement.channels[n].values - rep.channels[n]))
    note = (f"linearized at the measured joint angles theta1 = {theta['theta1']:.6g} rad, "
            f"theta2 = {theta['theta2']:.6g} rad (the record's mean offset from the replayed deviations; "
            "no [configuration] in the model file)")
    return replace(spec, configuration=theta), note


def load(path: str | Path) -> ModelSpec:
    """Read and validate a model file.

    Raises
    ------
    ModelFileError
        The file is missing or not TOML, or a key is unknown, a parameter is
        missing, not a number or out of its bounds; the message names the
        file, the field and what is allowed.
    """
    from flexsim.files.toml import read_toml

    data, text = read_toml(path, ModelFileError, "model file")
    return parse(data, str(path), text)


def build(spec: ModelSpec):
    """Assemble the :class:`flexsim.model.form.Model` of a spec (effects applied)."""
    from flexsim.model.arms import ARMS

    if spec.configuration:
        default = ARMS[spec.arm].DEFAULT_CONFIGURATION
        theta = (spec.configuration.get("theta1", default[0]), spec.configuration.get("theta2", default[1]))
        model = ARMS[spec.arm].build(spec.params, spec.elements, theta=theta)
    else:
        model = ARMS[spec.arm].build(spec.params, spec.elements)
    if spec.effects:
        from flexsim.model.effects import apply_effects

        model = apply_effects(model, spec.effects, where=spec.path or spec.name)
    return model
