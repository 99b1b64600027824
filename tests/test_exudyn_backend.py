"""The exudyn backend: cross-checks of the two assembly routes, signs, energy, the pre-step hold, NaN.

Short runs on coarse meshes (the whole file takes about half a minute on two
cores); the long runs are benchmarks/bench_mu_tip.py.
"""

from __future__ import annotations

import builtins

import numpy as np
import pytest

from flexsim.linear import modal
from flexsim.files import modelfile, scenario
from flexsim.simulate import runner
from flexsim.simulate import driver as custom
from flexsim.model.arms import two_link
from flexsim.model.arms.constrained_single_link import exact_parameters
from flexsim.controllers import get_controller
from flexsim.controllers.base import Controller, LinearRealization, close_loop_linear
from flexsim.controllers.damaren1998 import MuTipPD
from flexsim.simulate.signals import signal_from_spec

from conftest import MODELS, SCENARIOS

fx = pytest.importorskip("flexsim.backends.exudyn")
pytest.importorskip("exudyn")


@pytest.fixture(scope="module")
def liu():
    return modelfile.load(MODELS / "liu2016.toml")


@pytest.fixture(scope="module")
def damaren():
    return modelfile.load(MODELS / "damaren1998.toml")


def ramp(amplitude: float, duration: float = 0.5):
    return signal_from_spec({"type": "raised_cosine_step", "amplitude": amplitude, "duration": duration}, "test")


# --------------------------------------------------------------------------- the optional dependency


def test_missing_exudyn_is_named_on_first_use(monkeypatch):
    real_import = builtins.__import__

    def no_exudyn(name, *args, **kwargs):
        if name == "exudyn" or name.startswith("exudyn."):
            raise ImportError("No module named 'exudyn'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(fx.dependency, "_EXU", None)
    monkeypatch.setattr(builtins, "__import__", no_exudyn)
    with pytest.raises(fx.ExudynUnavailable, match=r"needs the Python package exudyn==1\.13\.6.*pip install exudyn==1\.13\.6"):
        fx.build("constrained_single_link", {}, 2)


# --------------------------------------------------------------------------- linearized frequencies


@pytest.mark.parametrize("elements", [2, 4, 8], ids=lambda n: f"N{n}")
def test_constrained_arm_frequencies_equal_custom_fe(liu, elements):
    omega_fe, _ = modal.natural_frequencies(modelfile.build(liu.with_overrides({"mesh.elements": elements})), 6)
    # all bending modes of the mesh (2N for N < 3) lie below the first axial mode (5.2e3 rad/s)
    omega_exu = fx.linearized_frequencies("constrained_single_link", liu.params, elements, count=omega_fe.size)
    rel = np.abs(omega_exu - omega_fe) / omega_fe
    # round-off: linearized about the straight link at rest the ANCF cable element is the Hermite
    # element transversely, and its axial motion decouples (measured 1e-9)
    assert rel.max() < 1e-7, f"relative differences {rel}"


@pytest.mark.parametrize("configuration", [(0.0, np.pi / 2), (0.3, 1.0), (0.0, 0.0)], ids=["L", "bent", "extended"])
@pytest.mark.parametrize("elements", [2, 4], ids=lambda n: f"N{n}")
def test_two_link_frequencies_equal_custom_fe(damaren, configuration, elements):
    options = fx.ExudynOptions(configuration=configuration)
    omega_exu = fx.linearized_frequencies("two_link", damaren.params, elements, count=6, options=options)
    omega_fe = two_link.modal_quantities(damaren.params, elements, configuration).omega[:6]
    rel = np.abs(omega_exu - omega_fe) / omega_fe
    # 1e-4 (issue 5): the custom links are inextensible; exudyn's have EA = 1e6 EI/l^2, whose
    # axial compliance lowers the frequencies of a bent arm by up to 5e-5 (next test); round-off
    # when the arm is straight, where axial and transverse motions decouple
    assert rel.max() < 1e-4, f"relative differences {rel}"


def test_two_link_frequency_difference_is_the_axial_compliance(damaren):
    """The difference to the inextensible custom model falls like 1/EA."""
    config = (0.3, 1.0)
    omega_fe = two_link.modal_quantities(damaren.params, 2, config).omega[:6]
    diffs = []
    for ratio in (1e5, 1e6):
        options = fx.ExudynOptions(configuration=config, axial_stiffness_ratio=ratio)
        omega = fx.linearized_frequencies("two_link", damaren.params, 2, count=6, options=options)
        diffs.append(np.abs(omega - omega_fe).max() / omega_fe.max())
    assert diffs[0] / diffs[1] == pytest.approx(10.0, rel=0.15), diffs  # measured 11.0: second-order terms


# --------------------------------------------------------------------------- signs of the reactions


def test_contact_force_and_root_moment_signs_from_a_static_case(liu):
    """Calibration: in equilibrium under τ the surface pushes back with λ = τ/ℓ and the root moment is τ.

    Read in both of exudyn's solvers: its static solver returns the multipliers
    with the opposite sign of its dynamic solver, which the backend corrects.
    """
    tau = 0.009  # small: the geometric nonlinearity changes λ by 1e-5 relative
    arm = fx.build("constrained_single_link", liu.params, 4)
    s = fx.settings(arm.exu, arm.options, "hht_alpha", {}, 1e-3, 1e-3)
    arm.apply({"hub_torque": tau})
    fx.solve_static(arm, s)
    static = arm.measure()
    raw = arm.mbs.GetObjectOutput(arm.contact, arm.exu.OutputVariableType.Force)
    result = fx.simulate(arm, {"hub_torque": lambda t: tau}, 0.01, 1e-3, initial={"hub_torque": tau})
    assert result.success, result.message
    lam = tau / liu.params["link.length"]
    for values in (static, {k: v[-1] for k, v in result.channels.items()}):
        assert values["contact_force"] == pytest.approx(lam, rel=1e-4)  # statics, Liu eq. 20
        assert values["root_moment"] == pytest.approx(tau, rel=1e-6)  # equilibrium of the hub, eq. 7
        assert values["hub_angle"] == pytest.approx(tau * liu.params["link.length"] / (3 * liu.params["link.EI"]), rel=1e-4)
    assert raw * fx.STATIC_MULTIPLIER_SIGN * fx.CONTACT_SIGN > 0
    assert fx.STATIC_MULTIPLIER_SIGN == -1.0


# --------------------------------------------------------------------------- small motions in time


def test_constrained_arm_small_motion_matches_custom_backend_and_exact(liu):
    elements, dt, t_end = 8, 2.5e-4, 0.5
    signals = {"hub_torque": ramp(0.009)}
    arm = fx.build("constrained_single_link", liu.params, elements)
    exu = fx.simulate(arm, signals, t_end, dt, integrator="newmark", output_every=4)
    assert exu.success, exu.message
    model = modelfile.build(liu.with_overrides({"mesh.elements": elements}))
    ref = custom.simulate(model, signals, t_end, dt, integrator="newmark", output_every=4)
    np.testing.assert_allclose(exu.time, ref.time, rtol=0, atol=1e-12)
    for name in ("hub_angle", "hub_rate", "contact_force", "root_moment", "tip_deflection"):
        peak = np.abs(ref.channels[name]).max()
        err = np.abs(exu.channels[name] - ref.channels[name]).max() / peak
        # the same Newmark scheme on the same mesh: what is left is the geometric nonlinearity,
        # proportional to the amplitude (1e-6 measured at this torque, 1e-3 at 0.9 N m)
        assert err < 1e-5, f"{name}: {err:.2e} of its peak"
        assert exu.units[name] == ref.units[name]
    exact_mod = pytest.importorskip("flexsim.exact")
    exact = exact_mod.open_loop_response(exact_parameters(liu.params), signals["hub_torque"], exu.time)
    for name in ("hub_angle", "contact_force", "root_moment"):
        peak = np.abs(exact[name]).max()
        # mesh and time step (the custom backend's own error is 2e-5 here)
        assert np.abs(exu.channels[name] - exact[name]).max() / peak < 1e-4, name


def test_constrained_scenario_runs_on_exudyn_through_the_runner():
    sc = scenario.load(SCENARIOS / "liu2016_open_loop_exudyn.toml",
                       {"solver.t_end": 0.25, "mesh.elements": 8, "outputs.fields": False})
    ref = runner.run(scenario.load(SCENARIOS / "liu2016_open_loop.toml",
                                   {"solver.t_end": 0.25, "mesh.elements": 8, "outputs.fields": False}))
    result = runner.run(sc)
    assert result.success, result.message
    assert result.metadata["solver"]["backend"] == "exudyn"
    assert set(result.channels) == set(ref.channels)
    for name in ref.channels:
        assert result.units[name] == ref.units[name]
        peak = np.abs(ref.channels[name]).max()
        # 0.9 N m ramp: geometric nonlinearity up to 0.5 % of the peaks (1e-3 of the torque here)
        assert np.abs(result.channels[name] - ref.channels[name]).max() <= 5e-3 * peak, name


def test_two_link_small_motion_matches_custom_linearized_model(damaren):
    elements, dt, t_end = 2, 5e-4, 0.5
    config = (0.0, np.pi / 2)
    pulse = {"joint_torque_1": ramp(2e-3, 0.05), "joint_torque_2": ramp(-1e-3, 0.05)}
    arm = fx.build("two_link", damaren.params, elements, fx.ExudynOptions(configuration=config))
    exu = fx.simulate(arm, pulse, t_end, dt, integrator="newmark", output_every=2)
    assert exu.success, exu.message
    model = two_link.build(damaren.params, elements, config)
    ref = custom.simulate(model, pulse, t_end, dt, integrator="newmark", output_every=2)
    tip0 = model.info["tip_position"]
    offsets = {"joint_angle_1": config[0], "joint_angle_2": config[1], "tip_x": tip0[0], "tip_y": tip0[1]}
    for name in ("joint_angle_1", "joint_angle_2", "joint_rate_1", "joint_rate_2", "tip_x", "tip_y",
                 "root_moment_1", "root_moment_2"):
        dev = exu.channels[name] - offsets.get(name, 0.0)
        peak = np.abs(ref.channels[name]).max()
        err = np.abs(dev - ref.channels[name]).max() / peak
        # same scheme; left: the nonlinearity (rotations ~1e-3 rad) and the axial compliance
        # (measured at most 2.8e-4, and 8e-5 at a tenth of the torques)
        assert err < 1e-3, f"{name}: {err:.2e} of its peak"


# --------------------------------------------------------------------------- energy


def test_unforced_undamped_arm_conserves_energy(damaren):
    """Free two-link arm, started turning: total energy constant to 1e-5 over 10 s.

    exudyn's generalized-α with spectral radius 0.9 (the undissipative radius 1
    diverges with index-3 constraints): the energy error is an oscillation of
    O(h²) amplitude (3e-6 at h = 5e-4 s, 1.2e-5 at 1e-3 s), not a drift.
    """
    arm = fx.build("two_link", damaren.params, 2, fx.ExudynOptions(configuration=(0.0, np.pi / 2)))
    arm.set_initial_rates((1.0, 2.0))
    result = fx.simulate(arm, {}, 10.0, 5e-4, output_every=100, energy=True)
    assert result.success, result.message
    energy = result.channels["kinetic_energy"] + result.channels["potential_energy"]
    assert result.channels["potential_energy"].max() > 1e-5 * energy[0]  # the links do vibrate
    drift = np.abs(energy - energy[0]).max() / energy[0]
    assert drift < 1e-5, f"relative energy error {drift:.2e}"


# --------------------------------------------------------------------------- the pre-step hold


@pytest.mark.slow  # a three-step order study on exudyn (~6 s)
def test_prestep_hold_is_a_first_order_delay(damaren):
    """Halving h halves the difference between the pre-step controller and the implicit reference."""
    def run(h, coupling):
        arm = fx.build("two_link", damaren.params, 2, fx.ExudynOptions(coupling=coupling))
        ctrl = MuTipPD({"theta_d": np.pi / 2, "duration": 5.0})
        result = fx.simulate(arm, {}, 1.0, h, controller=ctrl, output_every=int(round(0.01 / h)))
        assert result.success, result.message
        return result

    diffs = []
    for h in (1e-3, 5e-4):
        pre, imp = run(h, "prestep"), run(h, "implicit")
        diffs.append(max(np.abs(pre.channels[c] - imp.channels[c]).max() for c in ("tip_x", "tip_y")))
    rate = np.log2(diffs[0] / diffs[1])
    assert rate == pytest.approx(1.0, abs=0.1), f"observed order {rate:.3f} (differences {diffs})"


# --------------------------------------------------------------------------- failures


class _Exploding(Controller):
    name = "exploding_test_controller"
    sensors = ("hub_angle",)
    actuators = ("hub_torque",)

    def output(self, t, xc, y, params):
        return {"hub_torque": np.nan if t > 0.005 else 0.0}


def test_nan_is_reported_as_failure(liu):
    arm = fx.build("constrained_single_link", liu.params, 2)
    result = fx.simulate(arm, {}, 0.02, 1e-3, controller=_Exploding({}))
    assert not result.success
    assert "controller 'exploding_test_controller' gave non-finite hub_torque at t = 0.006 s" in result.message
    assert 0.005 <= result.time[-1] <= 0.006  # the samples before the fault are kept, all finite
    assert all(np.all(np.isfinite(v)) for v in result.channels.values())


def test_unknown_sensor_names_the_arm_channels(liu):
    class WantsTip(_Exploding):
        sensors = ("tip_x",)

    arm = fx.build("constrained_single_link", liu.params, 2)
    with pytest.raises(Exception, match=r"reads \['tip_x'\].*channels: \['contact_force'"):
        fx.simulate(arm, {}, 0.01, 1e-3, controller=WantsTip({}))


def test_linear_controller_runs_through_its_realization(liu):
    """hub_pd (a linear realization) on the exudyn arm agrees with the custom backend's implicit closed loop."""
    ctrl = get_controller("hub_pd")({"kp": 5.0, "kd": 0.1})
    model = modelfile.build(liu.with_overrides({"mesh.elements": 4}))
    reference = {"hub_angle_reference": ramp(1e-3, 0.2)}
    arm = fx.build("constrained_single_link", liu.params, 4)
    result = fx.simulate(arm, reference, 0.5, 2.5e-4, controller=ctrl, plant_model=model, integrator="newmark")
    assert result.success, result.message
    closed = close_loop_linear(model, ctrl.realization(model))
    ref = custom.simulate(closed, reference, 0.5, 2.5e-4, integrator="newmark")
    for name in ("hub_angle", "contact_force", "hub_torque"):
        peak = np.abs(ref.channels[name]).max()
        # the pre-step hold delays the feedback by one step: O(h) (2.5e-4 s of a 0.2 s ramp)
        assert np.abs(result.channels[name] - ref.channels[name]).max() < 1e-2 * peak, name


class _Raising(_Exploding):
    name = "raising_test_controller"

    def output(self, t, xc, y, params):
        if t > 0.003:
            raise ValueError("broken controller")
        return {"hub_torque": 0.0}


@pytest.mark.parametrize("coupling", ["prestep", "implicit"])
def test_controller_exceptions_propagate_unchanged(liu, coupling):
    """exudyn wraps exceptions of user functions (Ctrl-C too) in its ModelError; the backend re-raises the original."""
    arm = fx.build("constrained_single_link", liu.params, 2, fx.ExudynOptions(coupling=coupling))
    with pytest.raises(ValueError, match="broken controller"):
        fx.simulate(arm, {}, 0.02, 1e-3, controller=_Raising({}))


class _LaggedPD(Controller):
    """τ = x, x' = (k_p (θ_ref − θ) − k_d θ' − x)/T_a: a PD through a first-order actuator lag (test only)."""

    name = "lagged_pd_test_controller"
    sensors = ("hub_angle", "hub_rate")
    references = ("hub_angle_reference",)
    actuators = ("hub_torque",)

    def realization(self, plant):
        kp, kd, lag = 5.0, 0.1, 0.02
        return LinearRealization(
            A=[[-1.0 / lag]], B_y=[[-kp / lag, -kd / lag]], B_r=[[kp / lag]], C=[[1.0]], D_y=[[0.0, 0.0]],
            D_r=[[0.0]], sensors=self.sensors, references=self.references, actuators=self.actuators,
            state_names=("lag.x",),
        )


def test_controller_states_are_stepped_for_the_held_input(liu):
    """A realization with a state: exact zero-order-hold stepping, O(h) from the implicit custom loop."""
    ctrl = _LaggedPD({})
    model = modelfile.build(liu.with_overrides({"mesh.elements": 4}))
    reference = {"hub_angle_reference": ramp(1e-3, 0.2)}
    errors = []
    closed = close_loop_linear(model, ctrl.realization(model))
    for dt in (5e-4, 2.5e-4):
        arm = fx.build("constrained_single_link", liu.params, 4)
        result = fx.simulate(arm, reference, 0.5, dt, controller=ctrl, plant_model=model, integrator="newmark",
                             output_every=int(round(1e-3 / dt)))
        assert result.success, result.message
        ref = custom.simulate(closed, reference, 0.5, dt, integrator="newmark", output_every=int(round(1e-3 / dt)))
        errors.append(np.abs(result.channels["hub_torque"] - ref.channels["hub_torque"]).max())
    assert errors[1] < 0.6 * errors[0], errors  # first order in h (the hold), ratio 0.5
    assert errors[1] < 2e-2 * np.abs(ref.channels["hub_torque"]).max()
