"""Damaren (1998) controllers: the trajectory, τ_inv, the μ-tip PD law of eq. 39, and the closed loops on exudyn."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexsim.model import kinematics
from flexsim.files import modelfile, scenario
from flexsim.model.arms import two_link
from flexsim.controllers import CONTROLLERS, get_controller
from flexsim.controllers import damaren1998 as dm
from flexsim.simulate import runner

from conftest import MODELS, SCENARIOS

THETA_D, T = math.pi / 2, 5.0


@pytest.fixture(scope="module")
def params():
    return dict(modelfile.load(MODELS / "damaren1998.toml").params)


def ctrl_params(params, **extra):
    return {**params, "theta_d": THETA_D, "duration": T, "mu": 0.96, "omega_p": 4.0, "omega_d": 8.0, **extra}


# --------------------------------------------------------------------------- the trajectory and τ_inv


def test_joint_trajectory_endpoints_and_derivatives():
    t = np.linspace(-1.0, 7.0, 8001)
    angle, rate, acc = dm.joint_trajectory(t, THETA_D, T)
    assert dm.joint_trajectory(0.0, THETA_D, T) == (0.0, 0.0, 0.0)
    assert dm.joint_trajectory(T, THETA_D, T) == pytest.approx((THETA_D, 0.0, 0.0), abs=1e-15)
    assert np.all(angle[t <= 0] == 0) and np.all(angle[t >= T] == THETA_D)
    assert np.all(np.diff(angle) >= 0)  # monotone: θ' = θ_d/T (1 − cos 2πt/T) >= 0
    # central differences of the closed forms (error O(dt²) θ''' ≈ 1e-7 of the peaks)
    dt = t[1] - t[0]
    np.testing.assert_allclose(np.gradient(angle, dt)[1:-1], rate[1:-1], rtol=0, atol=1e-5 * rate.max())
    smooth = (np.abs(t) > 1.5 * dt) & (np.abs(t - T) > 1.5 * dt)  # the jerk jumps at t = 0 and T
    np.testing.assert_allclose(np.gradient(rate, dt)[smooth], acc[smooth], rtol=0, atol=1e-4 * acc.max())


def test_feedforward_is_the_rigid_inverse_dynamics(params):
    ctrl = get_controller("rigid_inverse_dynamics")({"theta_d": THETA_D, "duration": T})
    p = ctrl_params(params)
    props = kinematics.TwoLinkProperties.from_params(params)
    for t in (0.0, 0.7, 2.5, 4.1, 5.0, 8.0):
        a, r, acc = dm.joint_trajectory(t, THETA_D, T)
        out = ctrl.output(t, np.zeros(0), {}, p)
        tau = kinematics.inverse_dynamics(props, np.array([a, a]), np.array([r, r]), np.array([acc, acc]))
        assert [out["joint_torque_1"], out["joint_torque_2"]] == pytest.approx(list(tau), rel=1e-14, abs=1e-14)
        rho = kinematics.forward(props, np.array([a, a]))
        assert [out["tip_x_reference"], out["tip_y_reference"]] == pytest.approx(list(rho), abs=1e-15)
    assert ctrl.output(6.0, np.zeros(0), {}, p)["joint_torque_1"] == 0.0  # at rest on θ_d after T


def test_feedforward_does_no_net_work_over_the_slew(params):
    """The rigid arm starts and ends at rest: ∫ τ_inv · θ' dt = ΔT_kin = 0 (an independent check of h(θ, θ'))."""
    ctrl = dm.RigidInverseDynamics({})
    p = ctrl_params(params)
    t = np.linspace(0.0, T, 4001)
    power = []
    for ti in t:
        tau = ctrl.feedforward(ti, p)
        power.append(tau @ np.full(2, dm.joint_trajectory(ti, THETA_D, T)[1]))
    power = np.array(power)
    work = np.trapezoid(power, t)
    assert abs(work) < 1e-6 * np.trapezoid(np.abs(power), t)  # trapezoidal quadrature error, O(dt²)


def test_rigid_mass_matrix_is_the_theta_block_of_the_flexible_arm(params):
    """'The rigid arm with the same mass properties': M_θθ of the FE arm at q_e = 0 (Damaren eqs. 24, 27, 30)."""
    props = kinematics.TwoLinkProperties.from_params(params)
    for theta in ((0.0, THETA_D), (0.4, 1.1)):
        arm = two_link.linearized_matrices(params, 2, theta)
        np.testing.assert_allclose(arm.block("theta", "theta"), kinematics.mass_matrix(props, np.array(theta)),
                                   rtol=1e-13, atol=0)


# --------------------------------------------------------------------------- the μ-tip PD law


def _state_on_path(props, t):
    a, r, _ = dm.joint_trajectory(t, THETA_D, T)
    theta, rate = np.array([a, a]), np.array([r, r])
    rho = kinematics.forward(props, theta)
    rho_rate = kinematics.jacobian(props, theta) @ rate
    return {"joint_angle_1": a, "joint_angle_2": a, "joint_rate_1": r, "joint_rate_2": r,
            "tip_x": rho[0], "tip_y": rho[1], "tip_x_rate": rho_rate[0], "tip_y_rate": rho_rate[1]}


def test_mu_tip_gains_are_the_papers(params):
    ctrl = dm.MuTipPD({})
    p = ctrl_params(params)
    Kp, Kd = ctrl.gains(p)
    M = kinematics.mass_matrix(kinematics.TwoLinkProperties.from_params(params), np.array([THETA_D, THETA_D]))
    np.testing.assert_allclose(Kp, 16.0 * M, rtol=1e-15)
    np.testing.assert_allclose(Kd, 8.0 * M, rtol=1e-15)


def test_mu_tip_on_the_path_is_the_feedforward(params):
    ctrl, ff = dm.MuTipPD({}), dm.RigidInverseDynamics({})
    p = ctrl_params(params)
    props = kinematics.TwoLinkProperties.from_params(params)
    for t in (0.3, 2.0, 4.9, 7.0):
        out = ctrl.output(t, np.zeros(0), _state_on_path(props, t), p)
        tau = ff.feedforward(t, p)
        assert [out["joint_torque_1"], out["joint_torque_2"]] == pytest.approx(list(tau), rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("mu", [0.0, 0.96, 1.0])
def test_mu_tip_feedback_of_a_tip_error_is_eq_39(params, mu):
    """A measured tip offset δ (joints on the path) gives Δτ = −J_θ^T (K_p μ δ + K_d μ δ')."""
    ctrl = dm.MuTipPD({})
    p = ctrl_params(params, mu=mu)
    props = kinematics.TwoLinkProperties.from_params(params)
    t = 2.0
    y = _state_on_path(props, t)
    base = ctrl.output(t, np.zeros(0), y, p)
    delta, delta_rate = np.array([1e-3, -2e-3]), np.array([0.01, 0.02])
    y2 = dict(y, tip_x=y["tip_x"] + delta[0], tip_y=y["tip_y"] + delta[1],
              tip_x_rate=y["tip_x_rate"] + delta_rate[0], tip_y_rate=y["tip_y_rate"] + delta_rate[1])
    out = ctrl.output(t, np.zeros(0), y2, p)
    Kp, Kd = ctrl.gains(p)
    a = dm.joint_trajectory(t, THETA_D, T)[0]
    J = kinematics.jacobian(props, np.array([a, a]))
    expected = -J.T @ (Kp @ (mu * delta) + Kd @ (mu * delta_rate))
    got = np.array([out["joint_torque_1"] - base["joint_torque_1"], out["joint_torque_2"] - base["joint_torque_2"]])
    np.testing.assert_allclose(got, expected, rtol=1e-10, atol=1e-14)


def test_mu_tip_kinematics_are_the_rigid_arms_and_the_path_cache_is_exact(params):
    """The scalar F(θ, 0), J_θ(θ, 0) of mu_tip equal kinematics.forward/jacobian to round-off, and output at
    times met before (the cache of the path, for implicit steps) equals a fresh controller's output."""
    ctrl = dm.MuTipPD({})
    p = ctrl_params(params, mu=0.0)  # ρ_μ = F(θ, 0): the rigid part alone
    props = kinematics.TwoLinkProperties.from_params(params)
    rng = np.random.default_rng(3)
    for theta in rng.uniform(-3, 3, size=(5, 2)):
        y = {"joint_angle_1": theta[0], "joint_angle_2": theta[1], "joint_rate_1": 0.3, "joint_rate_2": -0.2,
             "tip_x": 0.0, "tip_y": 0.0, "tip_x_rate": 0.0, "tip_y_rate": 0.0}
        rho_mu, rho_mu_rate, J = ctrl.mu_tip(y, p)
        np.testing.assert_allclose(rho_mu, kinematics.forward(props, theta), rtol=0, atol=1e-15)
        np.testing.assert_allclose(J, kinematics.jacobian(props, theta), rtol=0, atol=1e-15)
        np.testing.assert_allclose(rho_mu_rate, J @ [0.3, -0.2], rtol=0, atol=1e-15)
    times = [0.1, 2.0, 0.1, 3.3] + list(np.linspace(0, 6, 20)) + [2.0]
    y = _state_on_path(props, 1.0)
    outs = [ctrl.output(t, np.zeros(0), y, p) for t in times]
    for t, out in zip(times, outs):
        assert out == dm.MuTipPD({}).output(t, np.zeros(0), y, dict(p))


def test_controllers_are_registered_with_documented_parameters():
    for name, cls in (("rigid_inverse_dynamics", dm.RigidInverseDynamics), ("mu_tip_pd", dm.MuTipPD)):
        assert CONTROLLERS[name] is cls
        for p in cls.parameters:
            assert p.doc and p.unit, p.name
        assert cls.actuators == ("joint_torque_1", "joint_torque_2")
    assert dm.MuTipPD.sensors == ("joint_angle_1", "joint_angle_2", "joint_rate_1", "joint_rate_2",
                                  "tip_x", "tip_y", "tip_x_rate", "tip_y_rate")  # no elastic coordinates


@pytest.mark.parametrize("name,controller", [("damaren1998_feedforward", "rigid_inverse_dynamics"),
                                             ("damaren1998_mu_tip_pd", "mu_tip_pd")])
def test_scenarios_have_the_papers_values(name, controller):
    sc = scenario.load(SCENARIOS / f"{name}.toml")
    assert sc.model.arm == "two_link" and sc.solver["backend"] == "exudyn" and sc.solver["model"] == "nonlinear"
    assert sc.controller["name"] == controller
    assert sc.controller["theta_d"] == pytest.approx(THETA_D, rel=1e-15)
    assert sc.controller["duration"] == T and sc.solver["t_end"] == 10.0
    if controller == "mu_tip_pd":
        assert (sc.controller["mu"], sc.controller["omega_p"], sc.controller["omega_d"]) == (0.96, 4.0, 8.0)
    p = sc.model.params
    assert (p["link1.length"], p["link1.mass"], p["link1.EI"], p["tip1.mass"], p["tip1.inertia"],
            p["rotor1.inertia"]) == (0.5, 0.1, 1.0, 1.0, 0.001, 0.001)  # Table 1


# --------------------------------------------------------------------------- closed loops on exudyn


fx = pytest.importorskip("flexsim.backends.exudyn")


def _run(params, controller, elements=2, dt=1e-3, t_end=10.0, **options):
    arm = fx.build("two_link", params, elements, fx.ExudynOptions(**options))
    result = fx.simulate(arm, {}, t_end, dt, controller=controller, output_every=50)
    assert result.success, result.message
    error = np.hypot(result.channels["tip_x"] - result.channels["tip_x_reference"],
                     result.channels["tip_y"] - result.channels["tip_y_reference"])
    return result, error


@pytest.fixture(scope="module")
def feedforward_run(params):
    return _run(params, dm.RigidInverseDynamics({"theta_d": THETA_D, "duration": T}))


def test_stiff_links_track_the_rigid_trajectory(params, feedforward_run):
    """Links 10^4 times stiffer: the end-effector follows the rigid path to 1e-5 m (17 mm with EI = 1 N m²)."""
    stiff = {**params, "link1.EI": 1e4 * params["link1.EI"], "link2.EI": 1e4 * params["link2.EI"]}
    # EA kept at its nominal 4e6 N (1e6 EI/ℓ² for EI = 1): EA = 4e10 N stalls exudyn's Newton
    # iteration at round-off (docs/exudyn_backend.md); axially the links stay 100 times stiffer
    _, error = _run(stiff, dm.RigidInverseDynamics({"theta_d": THETA_D, "duration": T}), axial_stiffness=4e6)
    _, flexible = feedforward_run
    assert error.max() < 1e-5, f"max tracking error {error.max():.3e} m"
    assert flexible[-1] > 1e3 * error.max()


@pytest.mark.slow  # two 10 s slews on exudyn (~5 s)
def test_mu_tip_pd_tracks_better_than_feedforward_at_10_s(params, feedforward_run):
    _, ff = feedforward_run
    result, pd = _run(params, dm.MuTipPD({"theta_d": THETA_D, "duration": T, "mu": 0.96}))
    assert result.time[-1] == pytest.approx(10.0)
    # measured: 0.15 mm with the μ-tip PD, 17.1 mm with feed-forward alone (Figs. 7-8)
    assert pd[-1] < 0.05 * ff[-1], (pd[-1], ff[-1])
    assert abs(result.channels["joint_angle_1"][-1] - THETA_D) < 1e-3


@pytest.mark.parametrize("name", ["damaren1998_feedforward", "damaren1998_mu_tip_pd"])
def test_damaren_scenarios_run_shortened_on_exudyn(name):
    sc = scenario.load(SCENARIOS / f"{name}.toml", {"solver.t_end": 0.05})
    result = runner.run(sc)
    assert result.success, result.message
    for channel in ("joint_torque_1", "joint_torque_2", "tip_x", "tip_y", "tip_x_reference", "joint_rate_2"):
        assert channel in result.channels
    assert result.units["joint_torque_1"] == "N m" and result.units["tip_x_reference"] == "m"
    assert result.metadata["controller"]["name"] == sc.controller["name"]
