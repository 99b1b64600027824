"""Damaren's scenarios on the custom backend's nonlinear two-link arm (flexsim.simulate.two_link_run): its
sensors, the runner's path against simulate_two_link, the orders of the two controller couplings, the channels
of the exudyn backend, the archive and the Figs 7-8 layout, bad input; (slow) the 10 s runs and the study."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import flexsim.controllers.damaren1998  # noqa: F401  (registers the controllers)
from flexsim.controllers.base import Controller
from flexsim.errors import PluginError, ScenarioError
from flexsim.files import archive, modelfile, scenario
from flexsim.model.flexible.arm import two_link_arm
from flexsim.simulate import runner, two_link_run
from flexsim.simulate.two_link_nonlinear import simulate_two_link

from conftest import MODELS, SCENARIOS

FEEDFORWARD = SCENARIOS / "damaren1998_feedforward.toml"
MU_TIP = SCENARIOS / "damaren1998_mu_tip_pd.toml"
CUSTOM = {"solver.backend": "custom"}


@pytest.fixture(scope="module")
def params():
    return dict(modelfile.load(MODELS / "damaren1998.toml").params)


def resolved(path, overrides=None, coupling=None):
    rs = runner.resolve(scenario.load(path, {**CUSTOM, **(overrides or {})}))
    assert isinstance(rs.backend_options, two_link_run.NonlinearOptions)
    if coupling is not None:
        rs = replace(rs, backend_options=replace(rs.backend_options, coupling=coupling))
    return rs


def test_tip_kinematics_are_the_arms_tip_and_its_time_derivative(params):
    """ρ equals TwoLinkArm.tip_position (its own code, by the integration matrices) to round-off; ρ' equals the
    fourth-order central difference of that tip along v, whose error is O(ε⁴) plus round-off 1e-16/ε = 1e-11 at
    ε = 1e-5 (the second-order one leaves 7e-9 relative here): tolerance 1e-9 relative. Tip slopes up to ~0.3 rad."""
    arm = two_link_arm(params, 4, 6)
    rng = np.random.default_rng(7)
    q = rng.normal(size=(3, arm.n)) * np.r_[1.0, 1.0, np.full(arm.n - 2, 0.05)]
    v = rng.normal(size=(3, arm.n)) * np.r_[2.0, 2.0, np.full(arm.n - 2, 0.5)]
    tip, rate = two_link_run.tip_kinematics(arm, q, v)
    np.testing.assert_allclose(tip, arm.tip_position(q), rtol=0, atol=1e-14)
    eps = 1e-5
    f = {k: arm.tip_position(q + k * eps * v) for k in (-2, -1, 1, 2)}
    fd = (f[-2] - 8 * f[-1] + 8 * f[1] - f[2]) / (12 * eps)
    np.testing.assert_allclose(rate, fd, rtol=0, atol=1e-9 * np.abs(rate).max())
    assert np.abs(q[:, 2:] @ arm.Phi).max() > 0.1, "the links must be bent for the test to mean anything"


def test_feedforward_run_is_simulate_two_link_under_the_controllers_torques(params):
    """No sensors: the runner's path steps the arm with τ_inv(t) at the stage times, as simulate_two_link does with
    the same callable: the same method on the same equations, so equal to round-off (1e-12 rad, m)."""
    rs = resolved(FEEDFORWARD, {"solver.t_end": 0.15, "outputs.every": 10})
    result = runner.execute(rs)
    assert result.success, result.message
    ctrl = rs.controller
    plant = {**rs.params, **ctrl.params}
    direct = simulate_two_link(rs.params, lambda t: ctrl.feedforward(t, plant), 0.15, rs.dt, elements=4, modes=8,
                               output_every=10)
    for name in ("joint_angle_1", "joint_angle_2", "tip_x", "tip_y", "joint_torque_1"):
        np.testing.assert_allclose(result.channels[name], direct.channels[name], rtol=0, atol=1e-12, err_msg=name)
    assert result.metadata["solver"]["integrator"] == "gauss_legendre"
    assert result.metadata["controller"]["called_from"].startswith("stage times")


@pytest.fixture(scope="module")
def mu_tip_runs():
    """The first 0.2 s of the μ-tip PD loop on the 2 s slew of docs/two_link_nonlinear.md (root moments to 4 N m;
    a 0.2 s slew would fold these EI = 1 N m² links), 2 elements and 4 modes per link, at several steps, the
    controller in the stage equations (implicit) and sampled with a hold."""
    runs = {}
    for coupling, steps in (("implicit", (2e-3, 1e-3, 5e-4)), ("sampled", (2e-3, 1e-3))):
        for dt in steps:
            rs = resolved(MU_TIP, {"controller.duration": 2.0, "solver.t_end": 0.2, "solver.dt": dt, "mesh.elements": 2,
                                   "outputs.every": int(round(1e-2 / dt))}, coupling)
            # Newton far below the step's error (the default 1e-11 would flatten the order at the finest step)
            rs = replace(rs, backend_options=replace(rs.backend_options, tol=1e-13))
            result = runner.execute(rs)
            assert result.success, result.message
            runs[coupling, dt] = result
    return runs


def test_controller_in_the_stage_equations_keeps_order_four(mu_tip_runs):
    """Implicit coupling: the closed loop is one smooth ODE, so Gauss-Legendre's order 4 holds: the joint angles
    and the tip against h = 5e-4 s fall by 2^4 from h = 2e-3 to 1e-3 s (the reference's own error, 1/16 of the
    finer level's, biases the estimate by about −0.1; measured 3.9-4.0); observed order within 4 ± 0.5."""
    ref = mu_tip_runs["implicit", 5e-4]
    for name in ("joint_angle_1", "joint_angle_2", "tip_x", "tip_y"):
        e = [np.abs(mu_tip_runs["implicit", h].channels[name] - ref.channels[name]).max() for h in (2e-3, 1e-3)]
        order = np.log2(e[0] / e[1])
        assert 3.5 < order < 4.5, f"{name}: errors {e[0]:.2e}, {e[1]:.2e}, order {order:.2f}"


def test_sampled_controller_is_a_first_order_delay(mu_tip_runs):
    """Sampled coupling: the sensors of t_n held over the step delay the loop by h: its difference to the implicit
    loop at the same step is O(h) and halves with h (observed order within 1 ± 0.2), and is much larger than the
    implicit loop's own error at these steps."""
    d = [np.abs(mu_tip_runs["sampled", h].channels["tip_y"] - mu_tip_runs["implicit", h].channels["tip_y"]).max()
         for h in (2e-3, 1e-3)]
    order = np.log2(d[0] / d[1])
    assert 0.8 < order < 1.2, f"sampled - implicit: {d[0]:.2e}, {d[1]:.2e} m, order {order:.2f}"
    own = np.abs(mu_tip_runs["implicit", 1e-3].channels["tip_y"] - mu_tip_runs["implicit", 5e-4].channels["tip_y"]).max()
    assert d[1] > 100 * own


#: the channels of the exudyn backend's run of the μ-tip scenario, in its order (backends/exudyn/run.py: the arm's
#: channels, its inputs, then the controller's extra outputs)
EXUDYN_CHANNELS = ["joint_angle_1", "joint_angle_2", "joint_rate_1", "joint_rate_2", "tip_x", "tip_y", "tip_x_rate",
                   "tip_y_rate", "root_moment_1", "root_moment_2", "joint_torque_1", "joint_torque_2",
                   "tip_x_reference", "tip_y_reference"]


def test_run_has_the_channels_of_the_exudyn_backend(mu_tip_runs):
    result = mu_tip_runs["sampled", 2e-3]
    assert list(result.channels) == EXUDYN_CHANNELS
    assert result.units["tip_x_rate"] == "m/s" and result.units["tip_x_reference"] == "m"
    assert result.roles["joint_torque_1"] == "input" and result.roles["tip_x"] == "output"


def test_channel_list_is_the_exudyn_runs():
    """The same scenario on the exudyn backend, 20 ms: the same channels, units and roles."""
    pytest.importorskip("exudyn")
    sc = scenario.load(MU_TIP, {"solver.t_end": 0.02, "mesh.elements": 2, "outputs.every": 1})
    theirs = runner.run(sc)
    ours = runner.run(scenario.load(MU_TIP, {**CUSTOM, "solver.t_end": 0.02, "mesh.elements": 2, "outputs.every": 1}))
    assert list(theirs.channels) == EXUDYN_CHANNELS == list(ours.channels)
    assert theirs.units == ours.units and theirs.roles == ours.roles
    # 20 ms of a 5 s slew from rest: both arms barely moved, the same way (their discretizations differ: 2 ANCF
    # elements of finite EA against 2 Hermite elements of inextensible links)
    np.testing.assert_allclose(ours.channels["tip_x"], theirs.channels["tip_x"], rtol=0, atol=1e-6)


def test_archive_round_trip_and_damaren_layout(tmp_path, mu_tip_runs):
    """The custom run's archive plots in Damaren's Figs 7-8 layout: tip error, tip path, joint rates (recorded)."""
    from flexsim.plots import runs as plotting

    path = archive.write(mu_tip_runs["sampled", 2e-3], tmp_path / "mu_tip.h5")
    loaded = archive.load(path)
    assert list(loaded.channels) == EXUDYN_CHANNELS
    np.testing.assert_array_equal(loaded.channels["tip_y_rate"], mu_tip_runs["sampled", 2e-3].channels["tip_y_rate"])
    fig = plotting.figure([loaded])
    error, tip_path, rates = fig.axes
    assert error.get_ylabel() == r"tip error $|\rho - \rho_d|$ [m]"
    assert [ln.get_linestyle() for ln in tip_path.get_lines()] == ["-", "--"]
    assert "differentiated" not in rates.get_title()  # both joint rates are recorded channels


def test_bad_model_option_is_one_line():
    with pytest.raises(ScenarioError, match=r"solver\.model: unknown model 'nonlinera' \(did you mean 'nonlinear'\?\); allowed: linearized, nonlinear"):
        runner.resolve(scenario.load(MU_TIP, {**CUSTOM, "solver.model": "nonlinera"}))
    with pytest.raises(ScenarioError, match=r"solver\.model: \"nonlinear\" is the two-link arm at large motion"):
        runner.resolve(scenario.load(SCENARIOS / "liu2016_open_loop.toml", {"solver.model": "nonlinear"}))
    with pytest.raises(ScenarioError, match=r"solver\.modes: must be a whole number from 2 to 2 × elements = 8"):
        runner.resolve(scenario.load(MU_TIP, {**CUSTOM, "solver.modes": 9}))
    with pytest.raises(ScenarioError, match=r"initial\.perturbation\.tip_x: the nonlinear two-link arm starts from joint"):
        runner.resolve(scenario.load(MU_TIP, {**CUSTOM, "initial.perturbation": {"tip_x": 0.1}}))


def test_perturbation_sets_the_start_configuration():
    rs = resolved(FEEDFORWARD, {"initial.perturbation": {"joint_angle_2": 0.5}})
    assert rs.backend_options.configuration == (0.0, 0.5)


class _Integrating(Controller):
    name = "integrating_test"
    nstates = 1
    sensors = ("joint_angle_1",)
    actuators = ("joint_torque_1",)


class _RootMoment(Controller):
    name = "root_moment_test"
    sensors = ("root_moment_1",)
    actuators = ("joint_torque_1",)


def test_controllers_the_nonlinear_run_cannot_call_are_refused(params):
    arm = two_link_arm(params, 2, 4)
    with pytest.raises(PluginError, match="has states.*solver.backend = \"exudyn\""):
        two_link_run.ControlLaw(arm, _Integrating({}), {}, params)
    with pytest.raises(PluginError, match=r"reads \['root_moment_1'\].*its sensors: \['joint_angle_1'"):
        two_link_run.ControlLaw(arm, _RootMoment({}), {}, params)


def test_nonlinear_study_observed_orders(params):
    """flexsim converge --model nonlinear on a short slew (0.1 s; 2/4/8 elements, 4/6/8 modes on 4 elements, steps
    1, 0.5, 0.25 ms on 2 elements), each level against the finest. Measured (2026-12-17): mesh 4.2 in the joint
    angles (cubic Hermite links: 4; the level against a reference only twice as fine reads steeper), mode count
    8.2-8.6, step 3.8-4.2 in every channel (Gauss-Legendre: 4). Bounds: mesh and step 4 ± 0.6 where the
    asymptotic range is reached (joint angles; the step in every channel), the mode count faster than 6."""
    from flexsim.studies import refinement

    study = refinement.nonlinear_self_study(refinement.slew_run(params, t_end=0.1), 1e-3, elements=(2, 4, 8),
                                            modes=(4, 6, 8), modes_elements=4)
    for part in ("mesh", "modes", "step"):
        assert all(study[part]["success"]), study[part]["messages"]
        assert all(row[-1] is None for row in study[part]["max_difference"].values())
    for name in ("joint_angle_1", "joint_angle_2"):
        (mesh,) = study["mesh"]["observed_order"][name]
        assert 3.4 < mesh < 4.6, f"{name}: mesh order {mesh:.2f}"
        (modes,) = study["modes"]["observed_order"][name]
        assert modes > 6, f"{name}: mode-count order {modes:.2f}"
    for name, (step,) in study["step"]["observed_order"].items():
        assert 3.4 < step < 4.6, f"{name}: step order {step:.2f}"
    # the finest levels' differences: the 4-element mesh within 2e-5 rad of 8 elements, 1e-6 rad for 6 modes
    assert study["mesh"]["max_difference"]["joint_angle_1"][1] < 2e-5
    assert study["modes"]["max_difference"]["joint_angle_1"][1] < 1e-6


def test_converge_nonlinear_refuses_other_arms(capsys):
    from flexsim.cli.app import main

    assert main(["converge", str(MODELS / "liu2016.toml"), "--model", "nonlinear"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.endswith("--model nonlinear: the nonlinear model is the two-link arm's; "
                        f"{MODELS / 'liu2016.toml'} is a constrained_single_link arm"), err
    assert len(err.splitlines()) == 1


# --------------------------------------------------------------------------- slow: the 10 s runs and the study

#: final tip errors |ρ − ρ_d| at 10 s of the refined exudyn runs (benchmarks/damaren1998_runs.py, 2026-12-17): 32 ANCF
#: elements per link, h = 0.5 ms, the controller in exudyn's load user functions (no delay), EA = 1e8 and 5e7 N
#: extrapolated to inextensible links; and the bound on our difference to them [m]. μ-tip PD: 16 elements lie
#: 6e-8 m from 32 (4e-7 m along the path), ours 2e-8 m: bound 1e-6 m. Feed-forward: 16 elements lie 2.3e-7 m from
#: 32, ours 1.8e-6 m, a gap neither refinement closes (docs/two_link_nonlinear.md, "Closed-loop runs"): bound 3e-6 m.
EXUDYN_FINAL_TIP_ERROR = {"damaren1998_mu_tip_pd": (1.75884e-4, 1e-6), "damaren1998_feedforward": (1.713500e-2, 3e-6)}


@pytest.mark.slow  # two 10 s runs of the nonlinear arm, the μ-tip one with the controller in the Newton loop (~1 min)
@pytest.mark.parametrize("name", ["damaren1998_feedforward", "damaren1998_mu_tip_pd"])
def test_damaren_scenarios_on_the_custom_backend_match_refined_exudyn(name):
    """The scenario as shipped, on the custom backend: its final tip error equals the refined exudyn run's within
    the bound of EXUDYN_FINAL_TIP_ERROR."""
    result = runner.run(scenario.load(SCENARIOS / f"{name}.toml", CUSTOM))
    assert result.success, result.message
    assert result.time[-1] == pytest.approx(10.0)
    ch = result.channels
    error = np.hypot(ch["tip_x"][-1] - ch["tip_x_reference"][-1], ch["tip_y"][-1] - ch["tip_y_reference"][-1])
    reference, bound = EXUDYN_FINAL_TIP_ERROR[name]
    assert abs(error - reference) < bound, f"{error * 1e3:.5f} mm against {reference * 1e3:.5f} mm"


@pytest.mark.slow  # the default study: 11 runs of 1 s of the slew on up to 32 elements, and the energy (~1-2 min)
def test_converge_model_nonlinear_golden(capsys):
    """``flexsim converge models/damaren1998.toml --model nonlinear``. Observed orders: mesh 4.15 in the joint
    angles and the tip (cubic Hermite links: 4), mode count 6.1-7.9, step 4.1 in θ1 (the tip and the root
    moments at 1e-9 m and 1e-5 N m sit near the floor Newton's tolerance leaves over 1000 steps, or outside the
    asymptotic range of the 280 Hz modes), energy drift of the free arm at order 4.05 from 1 to 0.5 ms, then at
    the floor of Newton's tolerance (9e-10). Stored differences (2026-12-17, no exact solution exists) within
    10 %: they are 1e3-1e5 times Newton's tolerance, so only a change of the discretization moves them."""
    import json

    from flexsim.cli.app import main

    assert main(["converge", str(MODELS / "damaren1998.toml"), "--model", "nonlinear", "--json", "--quiet"]) == 0
    out = json.loads(capsys.readouterr().out)
    study, energy = out["nonlinear_study"], out["energy_study"]
    for name in ("joint_angle_1", "joint_angle_2", "tip_x", "tip_y"):
        assert all(3.8 < o < 4.5 for o in study["mesh"]["observed_order"][name]), name
        assert all(5.5 < o < 8.5 for o in study["modes"]["observed_order"][name]), name
    assert 3.6 < study["step"]["observed_order"]["joint_angle_1"][0] < 4.5
    golden = {("mesh", "joint_angle_1"): (2.267e-05, 1.273e-06), ("mesh", "tip_x"): (9.928e-07, 5.579e-08),
              ("modes", "joint_angle_1"): (4.809e-05, 8.290e-06, 2.005e-06, 4.789e-07),
              ("mesh", "root_moment_1"): (3.245e-04, 3.793e-05)}
    for (part, name), values in golden.items():
        np.testing.assert_allclose(study[part]["max_difference"][name][:-1], values, rtol=0.1, err_msg=f"{part} {name}")
    assert energy["relative_drift"][0] < 1e-7 and 3.7 < energy["observed_order"][0] < 4.4


@pytest.mark.slow  # 9 short closed-loop runs with the controller in the Newton loop, and the energy runs (~30 s)
def test_converge_scenario_nonlinear_closed_loop(capsys):
    """``flexsim converge scenarios/damaren1998_mu_tip_pd.toml --model nonlinear`` on 0.1 s: the closed loop keeps
    the method's order in the step (measured 4.03-4.05 in every channel) and the mesh order in the joint angles
    (3.5-3.9 against a reference twice as fine)."""
    import json

    from flexsim.cli.app import main

    assert main(["converge", str(MU_TIP), "--model", "nonlinear", "--t-end", "0.1", "--elements", "2,4,8",
                 "--modes", "4,6,8", "--json", "--quiet"]) == 0
    study = json.loads(capsys.readouterr().out)["nonlinear_study"]
    assert "mu_tip_pd" in study["input"] and "implicit" in study["input"]
    for name, (order,) in study["step"]["observed_order"].items():
        assert 3.7 < order < 4.3, f"{name}: step order {order:.2f}"
    for name in ("joint_angle_1", "joint_angle_2"):
        assert 3.2 < study["mesh"]["observed_order"][name][0] < 4.6
