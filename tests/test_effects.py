"""Effects: registry contract, declarations in model files, each effect's physics, user effects."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from flexsim.files import modelfile
from flexsim.model.arms import ARMS
from flexsim.model.effects import BUILTIN, EFFECTS, Effect, Parameter, apply_effects, effects_markdown, get_effect, load_user_effects, register_effect
from flexsim.errors import ModelFileError, PluginError
from flexsim.model.form import Model
from flexsim.linear.modal import natural_frequencies
from flexsim.linear.statics import static_outputs

REPO = Path(__file__).resolve().parents[1]
PARAMS = {"link.length": 0.9, "link.mass_per_length": 0.405, "link.EI": 2.9046, "hub.inertia": 0.01}

#: a valid declaration of every built-in (values inside the bounds)
DECLARATIONS = {
    "kelvin_voigt_damping": {"c": 2.5e-3},
    "hub_viscous_friction": {"b": 0.02},
    "hub_coulomb_friction": {"torque": 0.02},
    "contact_compliance": {"stiffness": 500.0},
    "tip_rotary_inertia": {"inertia": 2e-3},
    "actuator_lag": {"time_constant": 2e-3},
    "sensor_gain": {"gain": 1.1, "channel": "contact_force"},
    "parameter:hub.inertia": {"value": 0.012},
    "parameter:link.EI": {"value": 3.2},
    "parameter:link.mass_per_length": {"value": 0.45},
}

#: a valid declaration of every built-in that applies to the two-link arm only (values inside the bounds)
TWO_LINK_DECLARATIONS = {
    "gravity": {"g": 2.0},
    "joint_viscous_friction": {"b": 0.01, "joint": "2"},
    "joint_coulomb_friction": {"torque": 0.02, "joint": "all"},
    "joint_compliance": {"k": 50.0, "joint": "1"},
    **{f"parameter:{name}": {"value": value} for name, value in (
        ("tip1.mass", 1.1), ("tip2.mass", 0.9), ("tip1.inertia", 1.2e-3), ("tip2.inertia", 0.8e-3),
        ("rotor1.inertia", 1.1e-3), ("rotor2.inertia", 0.9e-3), ("rotor2.mass", 0.05), ("link1.mass", 0.11),
        ("link2.mass", 0.09), ("link1.EI", 1.1), ("link2.EI", 0.9))},
}


@pytest.fixture
def arm() -> Model:
    return ARMS["constrained_single_link"].build(PARAMS, 8)


@pytest.fixture
def registry():
    """Restore the registry after a test that registers effects."""
    import flexsim.model.effects as fx

    saved, loaded = dict(EFFECTS), dict(fx._LOADED_FILES)
    yield EFFECTS
    EFFECTS.clear()
    EFFECTS.update(saved)
    fx._LOADED_FILES.clear()
    fx._LOADED_FILES.update(loaded)


# --------------------------------------------------------------------------- registry contract


def test_builtins_registered():
    assert set(DECLARATIONS) | set(TWO_LINK_DECLARATIONS) == {cls.name for cls in BUILTIN} <= set(EFFECTS)


@pytest.mark.parametrize("name", sorted(DECLARATIONS), ids=sorted(DECLARATIONS))
def test_effect_contract(arm, name):
    """Every built-in: documented parameters with units and bounds, apply returns a new Model, info records it."""
    cls = get_effect(name)
    assert get_effect(cls) is cls
    assert cls.__doc__ and cls.title and cls.signature
    effect = cls()
    for p in effect.parameters:
        assert p.unit and p.doc
        lo, hi = effect.bounds(arm)[p.name]
        assert 0 < lo <= effect.defaults(arm)[p.name] <= hi
    model = apply_effects(arm, [{"name": name, **DECLARATIONS[name]}], where="test")
    assert isinstance(model, Model) and model is not arm
    assert [e["name"] for e in model.info["effects"]] == [name]
    assert "effects" not in arm.info  # the input model is left alone
    assert set(model.channels) >= {"hub_angle", "contact_force", "root_moment"}


def test_register_rejects_duplicates(registry):
    class Twice(Effect):
        name = "kelvin_voigt_damping"
        title = "duplicate"
        parameters = (Parameter("c", "s", "doc", 1e-3, bounds=(1e-6, 1.0)),)

    with pytest.raises(PluginError, match=r"effect name 'kelvin_voigt_damping' is registered twice"):
        register_effect(Twice)


def test_register_rejects_bad_parameter_table(registry):
    class NoBounds(Effect):
        name = "no_bounds"
        parameters = (Parameter("x", "m", "doc", 1.0, bounds=(2.0, 1.0)),)

    with pytest.raises(PluginError, match=r"bounds must be 0 < lo < hi"):
        register_effect(NoBounds)


def test_plain_tuple_parameters(registry, arm):
    """A parameters table of plain (name, unit, default, (lo, hi), doc) tuples is accepted."""

    @register_effect
    class Plain(Effect):
        name = "plain_tuple_effect"
        parameters = (("k", "N m/rad", 0.1, (1e-3, 10.0), "a stiffness"),)

        def apply(self, model, values, context):
            return model

    assert isinstance(Plain.parameters[0], Parameter) and Plain.parameters[0].bounds == (1e-3, 10.0)
    assert apply_effects(arm, [{"name": "plain_tuple_effect", "k": 1.0}]).info["effects"][0]["parameters"] == {"k": 1.0}


def test_unknown_effect_lists_known():
    with pytest.raises(PluginError, match=r"effect must be one of \[.*'kelvin_voigt_damping'.*\].*did you mean 'kelvin_voigt_damping'"):
        get_effect("kelvin_voight_damping")


def test_docs_generated_from_tables():
    """docs/effects.md holds the reference generated from the parameter tables (no drift)."""
    text = (REPO / "docs" / "effects.md").read_text(encoding="utf-8")
    start, end = "<!-- generated: flexsim.model.effects.effects_markdown() -->", "<!-- end of generated reference -->"
    assert start in text and end in text, "docs/effects.md lost its generated reference markers"
    body = text.split(start, 1)[1].split(end, 1)[0].strip()
    assert body == effects_markdown([cls.name for cls in BUILTIN]).strip(), \
        "docs/effects.md is out of date: paste flexsim.model.effects.effects_markdown() between the markers"


# --------------------------------------------------------------------------- declarations in model files

GOOD = """
arm = "constrained_single_link"
[link]
length = 0.9
mass_per_length = 0.405
EI = 2.9046
[hub]
inertia = 0.01
[mesh]
elements = 6
"""


@pytest.mark.parametrize(
    "table,match",
    [
        ('name = "kelvin_voight_damping"\nc = 1e-3', r"effects\[0\]\.name: unknown effect 'kelvin_voight_damping' \(did you mean 'kelvin_voigt_damping'\?\)"),
        ('name = "kelvin_voigt_damping"\ncc = 1e-3', r"effects\[0\]\.cc: unknown key of effect 'kelvin_voigt_damping'.*allowed: name, file, c, coefficient"),
        ('name = "kelvin_voigt_damping"', r"effects\[0\]: effect 'kelvin_voigt_damping' needs parameters: c \[s\]"),
        ('name = "kelvin_voigt_damping"\nc = 5.0', r"effects\[0\]\.c: kelvin_voigt_damping: c must lie in \[1e-07, 0\.1\] s; got 5"),
        ('name = "kelvin_voigt_damping"\nc = "small"', r"effects\[0\]\.c: must be a finite number \[s\]; got 'small'"),
        ('name = "sensor_gain"\ngain = 1.1', r"effects\[0\]: effect 'sensor_gain' needs options: channel"),
        ('name = "sensor_gain"\ngain = 1.1\nchannel = "hub_angel"', r"sensor_gain channel 'hub_angel' is not a channel of the model"),
        ('name = "parameter:link.EI"\nvalue = 100.0', r"parameter:link\.EI: value must lie in \[0\.72615, 11\.6184\] N m\^2"),
        ('name = "my_effect"\nfile = "missing.py"\nx = 1', r"effects\[0\]\.file: .*missing\.py: effect file not found"),
    ],
    ids=["unknown-effect", "unknown-key", "missing-parameter", "out-of-bounds", "not-a-number", "missing-option",
         "unknown-channel", "recalibration-bounds", "missing-user-file"],
)
def test_bad_declarations(tmp_path, table, match):
    path = tmp_path / "bad.toml"
    path.write_text(GOOD + "\n[[effects]]\n" + table + "\n")
    spec = modelfile.load(path)
    with pytest.raises(ModelFileError, match=match):
        modelfile.build(spec)


def test_duplicate_declaration_rejected(arm):
    decl = {"name": "hub_viscous_friction", "b": 0.01}
    with pytest.raises(ModelFileError, match=r"effects\[1\]: effect 'hub_viscous_friction' is declared twice"):
        apply_effects(arm, [decl, decl], where="m.toml")
    # a sensor gain may be declared once per channel
    apply_effects(arm, [{"name": "sensor_gain", "gain": 1.1, "channel": "hub_angle"},
                        {"name": "sensor_gain", "gain": 0.9, "channel": "root_moment"}])


def test_alias_and_order(arm):
    """Aliases are accepted; recalibrations are applied first whatever the order of declaration."""
    a = apply_effects(arm, [{"name": "kelvin_voigt_damping", "coefficient": 1e-3}, {"name": "parameter:link.EI", "value": 3.0}])
    b = apply_effects(arm, [{"name": "parameter:link.EI", "value": 3.0}, {"name": "kelvin_voigt_damping", "c": 1e-3}])
    assert [e["name"] for e in a.info["effects"]] == ["parameter:link.EI", "kelvin_voigt_damping"]
    np.testing.assert_allclose(a.block("C"), b.block("C"), rtol=1e-12, atol=0)  # same model either way
    assert a.params["link.EI"] == 3.0


# --------------------------------------------------------------------------- physics of each effect


def test_kelvin_voigt_modal_damping(arm):
    """C = c K_beam gives ζ_n = c ω_n / 2 for every mode (shared/data/README.md table), to round-off."""
    from flexsim.judge.modes import model_modes

    c = 2.5e-3
    damped = apply_effects(arm, [{"name": "kelvin_voigt_damping", "c": c}])
    omega, _ = natural_frequencies(arm, 4)
    for mode, w in zip(model_modes(damped, 4, ["hub_angle"]), omega):
        # proportional damping: lambda^2 + c w^2 lambda + w^2 = 0, so |lambda| = w and zeta = c w / 2 exactly;
        # rtol 1e-6: eigenvalues of a 34-state matrix with a stiff (real) filter state
        assert mode["damping_ratio"] == pytest.approx(c * w / 2, rel=1e-6)
        assert 2 * np.pi * mode["frequency_hz"] == pytest.approx(w, rel=1e-6)


def test_kelvin_voigt_root_moment_statics(arm):
    """In equilibrium the elastic root moment equals τ (measurement.md), and the contact force is unchanged."""
    damped = apply_effects(arm, [{"name": "kelvin_voigt_damping", "c": 2.5e-3}])
    s0, s1 = static_outputs(arm, np.array([0.9])), static_outputs(damped, np.array([0.9]))
    assert s1["root_moment"] == pytest.approx(0.9, rel=1e-9)
    assert s1["contact_force"] == pytest.approx(s0["contact_force"], rel=1e-12)


def test_contact_compliance_statics(arm):
    """A stiff spring recovers the pin; a soft one lets the tip penetrate by λ/k (λ = τ/ℓ in statics either way)."""
    r = np.array([0.9])
    pinned = static_outputs(arm, r)
    stiff = static_outputs(apply_effects(arm, [{"name": "contact_compliance", "stiffness": 1e9}]), r)
    assert stiff["contact_force"] == pytest.approx(pinned["contact_force"], rel=1e-6)
    soft_model = apply_effects(arm, [{"name": "contact_compliance", "stiffness": 50.0}])
    assert soft_model.m == 0 and soft_model.constraint_names == ()
    soft = static_outputs(soft_model, r)
    # moment balance of the link about the hub: λ ℓ = τ, whatever the contact stiffness
    assert soft["contact_force"] == pytest.approx(0.9 / 0.9, rel=1e-9)
    assert soft["hub_angle"] > pinned["hub_angle"]
    # λ = k w(ℓ): the tip deflection v(ℓ) = ℓθ − w(ℓ)
    w_tip = 0.9 * soft["hub_angle"] - soft["tip_deflection"]
    assert soft["contact_force"] == pytest.approx(50.0 * w_tip, rel=1e-9)


def test_tip_inertia_and_recalibration_frequencies(arm):
    """Tip inertia lowers the frequencies; EI × 1.21 raises all of them by 1.1 (ω ∝ sqrt(EI), exact for the FE model)."""
    w0, _ = natural_frequencies(arm, 4)
    w_tip, _ = natural_frequencies(apply_effects(arm, [{"name": "tip_rotary_inertia", "inertia": 5e-3}]), 4)
    assert np.all(w_tip < w0)
    w_ei, _ = natural_frequencies(apply_effects(arm, [{"name": "parameter:link.EI", "value": 2.9046 * 1.21}]), 4)
    np.testing.assert_allclose(w_ei, 1.1 * w0, rtol=1e-10, atol=0)


def test_actuator_lag_and_sensor_gain_statics(arm):
    """Statics: the lag changes nothing (τ_a = τ), a gain scales its channel only."""
    r = np.array([0.9])
    s0 = static_outputs(arm, r)
    lag = static_outputs(apply_effects(arm, [{"name": "actuator_lag", "time_constant": 2e-3}]), r)
    for name in ("hub_angle", "contact_force", "root_moment"):
        assert lag[name] == pytest.approx(s0[name], rel=1e-10)
    assert lag["hub_torque_applied"] == pytest.approx(0.9, rel=1e-12)
    g = static_outputs(apply_effects(arm, [{"name": "sensor_gain", "gain": 1.1, "channel": "contact_force"}]), r)
    assert g["contact_force"] == pytest.approx(1.1 * s0["contact_force"], rel=1e-12)
    assert g["hub_angle"] == pytest.approx(s0["hub_angle"], rel=1e-12)


def test_coulomb_friction_force():
    """The regularized law −T_c tanh(v/v_s): saturates at ±T_c, Jacobian matches finite differences."""
    from flexsim.model.effects import CoulombTorque

    force = CoulombTorque(0, 3, torque=0.05, smoothing=1e-3)
    f, _, dv = force(0.0, np.zeros(3), np.array([1.0, 0, 0]))
    assert f[0] == pytest.approx(-0.05, rel=1e-12)
    v = 3e-4
    num = (force.rate_force(0.0, v + 1e-9)[0] - force.rate_force(0.0, v - 1e-9)[0]) / 2e-9
    assert force.rate_force(0.0, v)[1] == pytest.approx(num, rel=1e-5)


# --------------------------------------------------------------------------- user effects


def test_user_effect_by_name_in_model_file(tmp_path, registry):
    """examples/user_effect.py, outside flexsim/, is used by name from a model file (file relative to it)."""
    example = REPO / "examples" / "user_effect.py"
    (tmp_path / "effects").mkdir()
    (tmp_path / "effects" / "mine.py").write_text(example.read_text())
    path = tmp_path / "model.toml"
    path.write_text(GOOD + '\n[[effects]]\nname = "hub_torsional_spring"\nfile = "effects/mine.py"\nstiffness = 0.5\n')
    model = modelfile.build(modelfile.load(path))
    assert "hub_torsional_spring" in EFFECTS
    base = ARMS["constrained_single_link"].build(PARAMS, 6)
    theta = base.info["theta_dof"]
    assert model.block("K")[theta, theta] == pytest.approx(base.block("K")[theta, theta] + 0.5, rel=1e-12)
    # loading the same file again does not register twice
    assert load_user_effects(tmp_path / "effects" / "mine.py") == ["hub_torsional_spring"]


def test_user_effect_file_errors(tmp_path, registry):
    bad = tmp_path / "broken.py"
    bad.write_text("raise RuntimeError('oops')\n")
    with pytest.raises(PluginError, match=r"broken\.py: importing the effect file failed: RuntimeError: oops"):
        load_user_effects(bad)
    dup = tmp_path / "dup.py"
    dup.write_text("from flexsim.model.effects import register_effect, KelvinVoigtDamping\n"
                   "class K(KelvinVoigtDamping):\n    pass\nregister_effect(K)\n")
    with pytest.raises(PluginError, match=r"dup\.py: effect name 'kelvin_voigt_damping' is registered twice"):
        load_user_effects(dup)


# --------------------------------------------------------------------------- the two-link arm


@pytest.fixture
def nonlinear_two_link():
    from flexsim.model.flexible.description import NonlinearTwoLink

    return NonlinearTwoLink(dict(modelfile.load(REPO / "models" / "damaren1998.toml").params))


TWO_LINK_FIELDS = {  # effect declaration -> (field of NonlinearTwoLink, value it sets)
    "gravity": ("gravity", 2.0),
    "joint_viscous_friction": ("joint_viscous", (0.0, 0.01)),
    "joint_coulomb_friction": ("joint_coulomb", (0.02, 0.02)),
    "joint_compliance": ("joint_stiffness", (50.0, np.inf)),
    "kelvin_voigt_damping": ("kelvin_voigt", (2.5e-3, 2.5e-3)),
    "actuator_lag": ("actuator_lag", (2e-3, 2e-3)),
}


@pytest.mark.parametrize("name", sorted(TWO_LINK_DECLARATIONS) + ["kelvin_voigt_damping", "actuator_lag", "sensor_gain"])
def test_two_link_effect_contract(nonlinear_two_link, name):
    """Every two-link effect on the nonlinear model: documented bounds holding the default, apply returns a new
    NonlinearTwoLink with its one field set and the rest as they were, info records it."""
    from dataclasses import fields

    model0 = nonlinear_two_link
    declaration = {**DECLARATIONS, **TWO_LINK_DECLARATIONS}[name]
    declaration = {"kelvin_voigt_damping": {"c": 2.5e-3, "link": "all"},
                   "actuator_lag": {"time_constant": 2e-3, "input": "all"},
                   "sensor_gain": {"gain": 1.1, "channel": "tip_x"}}.get(name, declaration)
    effect = get_effect(name)()
    assert "two_link" in effect.arms and effect.candidate_options(model0, ["tip_x"])
    for p in effect.parameters:
        lo, hi = effect.bounds(model0)[p.name]
        assert 0 < lo <= effect.defaults(model0)[p.name] <= hi
    model = apply_effects(model0, [{"name": name, **declaration}], where="test")
    assert type(model) is type(model0) and [e["name"] for e in model.info["effects"]] == [name]
    if name.startswith("parameter:"):
        changed = {"params"}
        assert model.params[name.split(":", 1)[1]] == declaration["value"]
    elif name == "sensor_gain":
        changed = {"sensor_gain"}
        assert model.sensor_gain == {"tip_x": 1.1}
    else:
        field, value = TWO_LINK_FIELDS[name]
        changed = {field} | ({"coulomb_smoothing"} if name == "joint_coulomb_friction" else set())
        assert getattr(model, field) == value
    for f in fields(model0):
        if f.name not in changed | {"info"}:
            assert getattr(model, f.name) == getattr(model0, f.name), f.name


def test_two_link_joint_variants_are_separate_candidates(nonlinear_two_link):
    """Per joint and every joint alike: three candidates with three keys; the same joint twice is refused."""
    for name in ("joint_viscous_friction", "joint_coulomb_friction", "joint_compliance", "kelvin_voigt_damping",
                 "actuator_lag"):
        effect = get_effect(name)()
        options = [effect.option_values(o) for o in effect.candidate_options(nonlinear_two_link, [])]
        assert len(options) == 3 and len({effect.key(o) for o in options}) == 3, name
        assert len({effect.label(o) for o in options}) == 3, name
    model = apply_effects(nonlinear_two_link, [{"name": "joint_viscous_friction", "b": 0.01, "joint": "1"}])
    with pytest.raises(ModelFileError, match="joint 1 already has it"):
        apply_effects(model, [{"name": "joint_viscous_friction", "b": 0.02, "joint": "all"}])
    with pytest.raises(ModelFileError, match=r"effects\[0\]\.joint: must be one of"):
        apply_effects(nonlinear_two_link, [{"name": "joint_compliance", "k": 10.0, "joint": "3"}])
    k_lo, k_hi = get_effect("joint_compliance")().bounds(nonlinear_two_link)["k"]
    assert k_lo < 1.0 / 0.5 < k_hi  # EI/ℓ of the Damaren links lies well inside


def test_two_link_linear_model_effects():
    """The linear two-link model: viscous joint friction is b on θ_n in C; a recalibration keeps the configuration;
    the nonlinear-only effects say so."""
    params = dict(modelfile.load(REPO / "models" / "damaren1998.toml").params)
    linear = ARMS["two_link"].build(params, 4, theta=(0.3, 1.0))
    model = apply_effects(linear, [{"name": "joint_viscous_friction", "b": 0.05, "joint": "all"}])
    d = linear.info["theta_dofs"]
    assert np.allclose(np.diag(np.asarray(model.C))[list(d)], 0.05) and np.count_nonzero(np.asarray(model.C)) == 2
    rebuilt = apply_effects(linear, [{"name": "parameter:link2.EI", "value": 1.5}])
    assert rebuilt.info["configuration"] == linear.info["configuration"] and rebuilt.params["link2.EI"] == 1.5
    for name, decl in (("gravity", {"g": 1.0}), ("joint_compliance", {"k": 10.0}),
                       ("joint_coulomb_friction", {"torque": 0.01})):
        with pytest.raises(ModelFileError, match="needs the nonlinear two-link model"):
            apply_effects(linear, [{"name": name, **decl}])
        assert get_effect(name)().candidate_options(linear, []) == []
