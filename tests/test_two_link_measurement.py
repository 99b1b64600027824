"""compare and diagnose of two-link slews at large motion, through the nonlinear arm (flexsim.judge.large_motion).

The measurements are synthesized with flexsim's own nonlinear model (flexsim.simulate.replay.synthesize of a
NonlinearTwoLink) on a finer mesh than diagnose starts from, with one hidden effect at a random value within
physical bounds and white sensor noise of the example's sizes (1e-5 rad, 1e-5 m, 1e-3 N m).
"""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from conftest import MODELS, REPO

from flexsim.files import modelfile
from flexsim.files.measurement import Channel, Measurement
from flexsim.judge import large_motion
from flexsim.judge.large_motion import choose_model, stated_initial_angles
from flexsim.model.flexible.description import NonlinearTwoLink
from flexsim.simulate.replay import replay, simulate_outputs, synthesize
from flexsim.simulate.slew import slew_torques
from flexsim.simulate.two_link_nonlinear import simulate_model

NOISE = {"joint_angle_1": 1e-5, "joint_angle_2": 1e-5, "tip_x": 1e-5, "tip_y": 1e-5, "root_moment_1": 1e-3,
         "root_moment_2": 1e-3}


def _spec(elements: int = 8):
    return replace(modelfile.load(MODELS / "damaren1998.toml"), elements=elements)


def _slew(spec, t_end: float, hidden=(), angles=(0.0, 0.0), elements: int = 32, seed: int = 3,
          description: str = "synthetic slew; both joint angles 0 at t = 0"):
    """Damaren's 2 s slew (plus the example's multisine) recorded over [0, t_end] from a converged truth."""
    time, tau = slew_torques(spec.params, t_end=t_end, sample=1e-3, duration=2.0, multisine_rms=5e-3)
    truth = large_motion.nonlinear_model(spec, elements, angles, list(hidden))
    meas = synthesize(truth, time, {"joint_torque_1": tau[:, 0], "joint_torque_2": tau[:, 1]}, NOISE, seed=seed)
    return replace(meas, description=description)


def _joint_record(theta1, theta2, noise=1e-5):
    t = np.arange(theta1.size) * 1e-3
    ch = {"joint_torque_1": Channel("joint_torque_1", np.zeros(t.size), "N m", "input"),
          "joint_torque_2": Channel("joint_torque_2", np.zeros(t.size), "N m", "input"),
          "joint_angle_1": Channel("joint_angle_1", theta1, "rad", "output", noise),
          "joint_angle_2": Channel("joint_angle_2", theta2, "rad", "output", noise)}
    return Measurement(time=t, channels=ch, arm="two_link")


def test_the_model_is_chosen_from_the_second_order_motion_the_linearization_drops():
    spec = _spec()
    t = np.arange(2000) * 1e-3
    # RMS of (a sin)^2 over whole periods is a^2 sqrt(3/8): the criterion in closed form, up to its start
    # reference (the mean of the first 10 samples, 0.03 a here: a few percent of the RMS)
    for a, kind in ((1e-4, "linear"), (1e-2, "nonlinear")):
        meas = _joint_record(a * np.sin(2 * np.pi * 2 * t), 0.5 * a * np.sin(2 * np.pi * 2 * t))
        choice = choose_model(spec, meas)
        assert choice.kind == kind and not choice.forced
        assert choice.neglected["joint_angle_1"] == pytest.approx(a**2 * np.sqrt(3 / 8) / 1e-5, rel=0.05)
    assert choose_model(spec, meas, "linear").kind == "linear"
    assert choose_model(spec, meas, "linear").forced
    with pytest.raises(Exception, match="one of auto, linear, nonlinear"):
        choose_model(spec, meas, "quadratic")


def test_initial_angles_stated_in_a_description():
    assert stated_initial_angles("starting at rest and undeformed with both joint angles 0 (arm along +x)") == (0, 0)
    assert stated_initial_angles("the joint angles (0.1, -0.25) at rest") == (0.1, -0.25)
    assert stated_initial_angles("joint angles from the encoders") is None
    assert stated_initial_angles("") is None


def test_replay_of_a_nonlinear_model_is_its_replay_body():
    spec = _spec(4)
    model = large_motion.nonlinear_model(spec, 4, (0.2, 0.4))
    meas = _slew(spec, 0.1, elements=4)
    U = np.column_stack([meas.channels[n].values for n in model.inputs])
    outputs = list(NOISE)
    direct, _ = simulate_model(model, meas.time, U, outputs)
    via, method = simulate_outputs(model, meas.time, U, outputs)
    assert np.array_equal(direct, via) and method["elements"] == 4
    rep = replay(model, meas)
    assert np.array_equal(rep.channels["tip_x"], direct[:, outputs.index("tip_x")])
    with pytest.raises(Exception, match="starts at rest"):
        simulate_outputs(model, meas.time, U, outputs, initial="equilibrium")


def test_initial_angles_are_recovered_to_their_uncertainty():
    # an offset of a few noise_std from the nominal start: the first samples alone miss it by one noise_std
    spec = _spec(4)
    truth = (0.1 + 3e-5, -0.2 - 4e-5)
    meas = _slew(spec, 0.3, angles=truth, elements=4, description="synthetic slew", seed=5)
    outputs = list(NOISE)

    def make(angles):
        return large_motion.nonlinear_model(spec, 4, angles)

    est = large_motion.initial_angles(make, meas, outputs, NOISE)
    assert est.how == "estimated"
    # a 4-sigma bound (of the Gauss-Newton standard uncertainty) on each angle, and the estimate beats the
    # first samples (which carry one noise_std each)
    for value, true, std in zip(est.values, truth, est.uncertainty):
        assert 0 < std < 1e-5
        assert abs(value - true) < 4 * std
    first = np.array([meas.channels[n].values[0] for n in ("joint_angle_1", "joint_angle_2")])
    assert np.linalg.norm(np.array(est.values) - truth) < np.linalg.norm(first - truth)


def _check_diagnosis(d, name, key, true, meas, spec):
    assert d.verdict == name
    fit = d.effects[0]
    assert fit.parameters[key] == pytest.approx(true, rel=0.10)
    assert all(ch.error_noise < 1.5 for ch in d.final.channels.values())
    # the applied model, compared on its own, is within 1.5 noise_std too
    from flexsim.judge.compare import compare_spec

    applied = replace(spec, effects=tuple(spec.effects) + (fit.declaration(),))
    comparison, _ = compare_spec(applied, meas, modes=False, max_elements=32)
    assert comparison.to_dict()["two_link"]["model_choice"]["kind"] == "nonlinear"
    assert all(ch.error_noise < 1.5 for ch in comparison.channels.values())


def test_diagnose_names_a_hidden_sensor_gain():
    # the cheapest hidden effect: a gain needs no replay of its own (the fit replays are cached by the arm)
    from flexsim.judge.diagnose import diagnose

    spec = _spec(8)
    gain = float(np.random.default_rng(11).uniform(0.9, 1.1))
    meas = _slew(spec, 0.5, [{"name": "sensor_gain", "channel": "root_moment_2", "gain": gain}], elements=16)
    d = diagnose(spec, meas, names=["sensor_gain", "kelvin_voigt_damping"], max_elements=16, workers=1)
    _check_diagnosis(d, "sensor_gain", "gain", gain, meas, spec)


def test_diagnose_of_the_nominal_arm_from_unstated_angles_is_none():
    # the initial angles are not in the description: estimated (a few noise_std off the first samples), and
    # the nominal arm then matches to the noise
    from flexsim.judge.diagnose import diagnose

    spec = _spec(8)
    truth = (0.05 + 2e-5, 0.1 - 3e-5)
    meas = _slew(spec, 0.5, angles=truth, elements=16, description="synthetic slew", seed=8)
    d = diagnose(spec, meas, names=["sensor_gain", "kelvin_voigt_damping"], max_elements=16, workers=1)
    assert d.verdict == "none"
    angles = d.nominal.large_motion["initial_angles"]
    assert angles["how"] == "estimated"
    for value, true, std in zip((angles["theta1"], angles["theta2"]), truth, angles["uncertainty"]):
        assert abs(value - true) < 4 * std  # a 4-sigma bound of the Gauss-Newton standard uncertainty


@pytest.mark.slow(reason="a 1 s slew: 50 s on the 2-core machine at load 7")
def test_diagnose_names_hidden_kelvin_voigt_damping():
    from flexsim.judge.diagnose import diagnose

    spec = _spec(8)
    c = float(np.exp(np.random.default_rng(7).uniform(np.log(2e-4), np.log(1e-3))))
    meas = _slew(spec, 1.0, [{"name": "kelvin_voigt_damping", "c": c}])
    d = diagnose(spec, meas, max_elements=32)
    _check_diagnosis(d, "kelvin_voigt_damping", "c", c, meas, spec)


@pytest.mark.slow(reason="a 1 s slew: 21 s on the 2-core machine at load 7")
def test_diagnose_of_the_nominal_arm_is_none():
    from flexsim.judge.diagnose import diagnose

    spec = _spec(8)
    meas = _slew(spec, 1.0)
    d = diagnose(spec, meas, max_elements=32)
    assert d.verdict == "none"


@pytest.mark.slow(reason="the 4 s, 6-output example through diagnose --apply and compare: 184 s at load 2-4")
def test_cli_on_the_two_link_example(tmp_path, shared):
    example = shared / "data" / "two_link_example.h5"
    applied = tmp_path / "applied.toml"
    run = [sys.executable, "-m", "flexsim", "diagnose", str(MODELS / "damaren1998.toml"), str(example), "--json",
           "--quiet", "--apply", str(applied)]
    out = subprocess.run(run, cwd=REPO, capture_output=True, text=True, timeout=1800)
    assert out.returncode == 0, out.stderr[-2000:]
    assert json.loads(out.stdout)["verdict"] == "kelvin_voigt_damping"
    run = [sys.executable, "-m", "flexsim", "compare", str(applied), str(example), "--json", "--quiet"]
    out = subprocess.run(run, cwd=REPO, capture_output=True, text=True, timeout=1800)
    assert out.returncode == 0, out.stderr[-2000:]
    result = json.loads(out.stdout)
    assert result["two_link"]["model_choice"]["kind"] == "nonlinear"
    assert all(ch["error_noise"] < 1.5 for ch in result["channels"].values())


#: one hidden effect of the two-link list each: (declaration without the value, fitted parameter, log-uniform range
#: within physical bounds: a few noise_std of effect at the low end, well inside the parameter's bounds at the high)
HIDDEN = {
    "gravity": ({"name": "gravity"}, "g", (0.2, 2.0)),
    "viscous_joint_1": ({"name": "joint_viscous_friction", "joint": "1"}, "b", (1e-3, 1e-2)),
    "viscous_all": ({"name": "joint_viscous_friction", "joint": "all"}, "b", (1e-3, 1e-2)),
    "coulomb_joint_2": ({"name": "joint_coulomb_friction", "joint": "2"}, "torque", (2e-3, 1e-2)),
    "compliance_joint_1": ({"name": "joint_compliance", "joint": "1"}, "k", (20.0, 200.0)),
    "kelvin_voigt_link_2": ({"name": "kelvin_voigt_damping", "link": "2"}, "c", (2e-4, 1e-3)),
    "lag_all": ({"name": "actuator_lag", "input": "all"}, "time_constant", (1e-3, 5e-3)),
    "tip2_mass": ({"name": "parameter:tip2.mass"}, "value", (1.05, 1.2)),
    "link1_EI": ({"name": "parameter:link1.EI"}, "value", (0.8, 0.95)),
}


#: the cases of the default suite: none (each takes 10-16 s on the idle 2-core machine with the search for a second
#: effect; test_diagnose_names_a_hidden_sensor_gain runs diagnose end to end on a two-link slew in the default suite)
DEFAULT_HIDDEN = ()


@pytest.mark.parametrize("case", [
    pytest.param(case, marks=() if case in DEFAULT_HIDDEN else pytest.mark.slow(
        reason="one 1 s slew through the whole two-link catalog per case: 9-16 s each on the idle 2-core machine"))
    for case in sorted(HIDDEN)])
def test_diagnose_names_each_hidden_two_link_effect(case):
    """Every effect of the two-link list hidden at a random value in its range (seeded by the case): diagnose names
    the effect with its option (the joint, link or input), recovers the value within 10 % and the applied model
    matches within 1.5 noise_std (``_check_diagnosis``)."""
    from flexsim.judge.diagnose import diagnose

    declaration, key, (lo, hi) = HIDDEN[case]
    rng = np.random.default_rng(sum(map(ord, case)))
    value = float(np.exp(rng.uniform(np.log(lo), np.log(hi))))
    spec = _spec(8)
    meas = _slew(spec, 1.0, [{**declaration, key: value}])
    d = diagnose(spec, meas, max_elements=32)
    _check_diagnosis(d, declaration["name"], key, value, meas, spec)
    options = {k: v for k, v in declaration.items() if k != "name"}
    assert {k: d.effects[0].candidate.options.get(k) for k in options} == options
