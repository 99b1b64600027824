"""Replay: exact discretization, against closed forms, Newmark refinement and the example measurement."""

from __future__ import annotations

import numpy as np
import pytest

from flexsim.model.arms import ARMS
from flexsim.model.effects import apply_effects
from flexsim.errors import FlexsimError
from flexsim.files.measurement import Channel, Measurement, read
from flexsim.judge.refine import converged_replay
from flexsim.linear.discretize import discretize
from flexsim.linear.statespace import state_space
from flexsim.pool import blas_threads
from flexsim.simulate.replay import linear_response, replay, simulate_outputs, synthesize
from flexsim.simulate.driver import simulate
from flexsim.linear.statics import static_outputs

PARAMS = {"link.length": 0.9, "link.mass_per_length": 0.405, "link.EI": 2.9046, "hub.inertia": 0.01}
OUTPUTS = ["hub_angle", "contact_force", "root_moment"]


def arm(n: int = 6):
    return ARMS["constrained_single_link"].build(PARAMS, n)


def rms(x):
    return float(np.sqrt(np.mean(np.square(x))))


def torque(t):
    return 0.5 * np.sin(2 * np.pi * 7 * t) * np.minimum(t / 0.05, 1.0) + 0.1 * np.sin(2 * np.pi * 43 * t)


def measurement_of(t, tau, hold="linear", initial="rest"):
    zeros = np.zeros_like(t)
    return Measurement(time=t, channels={"hub_torque": Channel("hub_torque", tau, "N m", "input"),
                                         **{n: Channel(n, zeros, u, "output") for n, u in
                                            (("hub_angle", "rad"), ("contact_force", "N"), ("root_moment", "N m"))}},
                       arm="constrained_single_link", input_hold=hold, initial_state=initial)


@pytest.mark.parametrize("lam", [-3.0, -400.0, 2.0j - 0.5], ids=["slow", "stiff", "oscillatory"])
def test_discretize_closed_form(lam):
    """Scalar x' = λx + u: ZOH G = (e^{λh} − 1)/λ; FOH G1 = (e^{λh} − 1 − λh)/(λ²h), G0 = ZOH − G1 (exact)."""
    h = 1e-2
    if isinstance(lam, complex):  # as a real 2x2 system: x = (Re, Im)
        A = np.array([[lam.real, -lam.imag], [lam.imag, lam.real]])
        B = np.array([[1.0], [0.0]])
    else:
        A, B = np.array([[lam]]), np.array([[1.0]])
    e = np.exp(lam * h)
    zoh = (e - 1) / lam
    g1 = (e - 1 - lam * h) / (lam**2 * h)
    g0 = zoh - g1
    pick = (lambda z: np.array([z.real, z.imag])) if isinstance(lam, complex) else (lambda z: np.array([z]))
    Phi, G, G_none = discretize(A, B, h, "zero_order")
    np.testing.assert_allclose(G[:, 0], pick(zoh), rtol=1e-12, atol=0)
    assert not np.any(G_none)
    Phi, G0, G1 = discretize(A, B, h, "linear")
    np.testing.assert_allclose(G1[:, 0], pick(g1), rtol=1e-11, atol=0)
    np.testing.assert_allclose(G0[:, 0], pick(g0), rtol=1e-11, atol=0)
    np.testing.assert_allclose(Phi[:, 0], pick(e), rtol=1e-12, atol=0)


def test_block_recurrence_equals_loop():
    """The block evaluation gives the numbers of the sample-by-sample recurrence (round-off, rtol 1e-10)."""
    rng = np.random.default_rng(3)
    nx, nu, ny, n = 7, 2, 3, 301  # n not a multiple of the block length
    A = rng.standard_normal((nx, nx)) - 3 * np.eye(nx)
    B, C, D = rng.standard_normal((nx, nu)), rng.standard_normal((ny, nx)), rng.standard_normal((ny, nu))
    Phi, G0, G1 = discretize(A, B, 0.01, "linear")
    U = rng.standard_normal((n, nu))
    x = rng.standard_normal(nx)
    Y = linear_response(C, D, Phi, G0, G1, U, x)
    ref = np.empty_like(Y)
    for k in range(n):
        ref[k] = C @ x + D @ U[k]
        if k + 1 < n:
            x = Phi @ x + G0 @ U[k] + G1 @ U[k + 1]
    np.testing.assert_allclose(Y, ref, rtol=1e-10, atol=1e-12 * np.abs(ref).max())


@pytest.mark.parametrize(
    "effects",
    [[], [{"name": "kelvin_voigt_damping", "c": 2e-3}],
     [{"name": "contact_compliance", "stiffness": 300.0}, {"name": "actuator_lag", "time_constant": 3e-3},
      {"name": "tip_rotary_inertia", "inertia": 3e-3}]],
    ids=["nominal", "kelvin-voigt", "compliance+lag+tip"],
)
def test_newmark_converges_to_exact_replay(effects):
    """Average-acceleration Newmark (order 2, an independent path through constraints and states) converges to
    the exact replay at its order: observed slope 2 ± 0.15 over three halvings of dt."""
    model = apply_effects(arm(4), effects)
    t = np.arange(0.0, 0.2 + 1e-12, 1e-3)
    m = measurement_of(t, torque(t))
    exact = replay(model, m, OUTPUTS).channels
    steps, errors = [1e-4, 5e-5, 2.5e-5], []
    for dt in steps:
        res = simulate(model, {"hub_torque": lambda s: np.interp(s, t, torque(t))}, 0.2, dt, channels=OUTPUTS)
        every = int(round(1e-3 / dt))
        errors.append(max(rms(res.channels[n][::every] - exact[n]) / rms(exact[n]) for n in OUTPUTS))
    slope = np.polyfit(np.log(steps), np.log(errors), 1)[0]
    assert abs(slope - 2.0) < 0.15, f"observed order {slope:.2f}, errors {errors}"
    assert errors[-1] < 1e-4  # the finest Newmark run agrees with the exact replay


def test_zero_order_hold_is_a_staircase():
    """ZOH replay = FOH replay of the staircase input sampled finely (the FOH of a staircase is exact but for
    the ramps of width h/64 at the jumps, hence rtol 2e-2 of the step response)."""
    model = arm(4)
    t = np.arange(0.0, 0.1 + 1e-12, 1e-3)
    u = np.round(torque(t) * 4) / 4
    zoh = replay(model, measurement_of(t, u, hold="zero_order"), OUTPUTS).channels
    fine = np.linspace(0.0, 0.1, 100 * 64 + 1)
    stair = u[np.minimum(np.floor(fine / 1e-3 + 1e-9).astype(int), t.size - 1)]
    ref, _ = simulate_outputs(model, fine, stair[:, None], OUTPUTS, "linear")
    for j, n in enumerate(OUTPUTS):
        assert rms(ref[::64, j] - zoh[n]) <= 2e-2 * rms(zoh[n])


def test_equilibrium_initial_state():
    """initial_state = equilibrium: a constant torque leaves every output at its static value (rtol 1e-9)."""
    model = apply_effects(arm(6), [{"name": "kelvin_voigt_damping", "c": 1e-3}, {"name": "actuator_lag", "time_constant": 1e-3}])
    t = np.arange(0.0, 0.05 + 1e-12, 5e-4)
    out = replay(model, measurement_of(t, np.full_like(t, 0.9), initial="equilibrium"), OUTPUTS).channels
    static = static_outputs(model, np.array([0.9]))
    for n in OUTPUTS:
        np.testing.assert_allclose(out[n], static[n], rtol=1e-9, atol=0)


@pytest.mark.slow  # a sub-step refinement study of the friction replay (~4 s)
def test_nonlinear_replay_converges():
    """Coulomb friction: the adaptive per-point solve converges as the sub-steps and tolerance are refined, and
    agrees with Newmark at a small step (Newmark's own error, ~1e-4 of the signal, sets the tolerance)."""
    model = apply_effects(arm(4), [{"name": "hub_coulomb_friction", "torque": 0.05}])
    t = np.arange(0.0, 0.15 + 1e-12, 1e-3)
    m = measurement_of(t, torque(t))
    ref = replay(model, m, OUTPUTS, substeps=1024, tol=1e-4).channels
    coarse = replay(model, m, OUTPUTS).channels
    for n in OUTPUTS:
        assert rms(coarse[n] - ref[n]) <= 1e-4 * rms(ref[n])
    res = simulate(model, {"hub_torque": lambda s: np.interp(s, t, torque(t))}, 0.15, 2.5e-5, channels=OUTPUTS)
    for n in OUTPUTS:
        assert rms(res.channels[n][::40] - ref[n]) <= 2e-3 * rms(ref[n])


@pytest.mark.parametrize("hold", ["linear", "zero_order"])
@pytest.mark.parametrize("form", ["modal", "dense"])
def test_compiled_friction_replay_takes_the_python_steps(hold, form, monkeypatch):
    """The compiled replay of the tanh friction law (flexsim.simulate.nonlinear_kernel, in the eigenvector basis of
    the step map) takes the same sub-steps as the Python stepper (equal counts: the same decisions) and gives the
    same outputs to round-off: 1e-7 of each channel's peak (round-off amplified by the eigenvectors' condition,
    ~1e7 from the scales of positions and rates; measured 2e-8 on the 32-element arm), far below any sensor noise
    (the example's: 2e-4 of the peak). Where the basis is refused ("dense": the threshold set to 0) the dense
    Python stepper runs, 1e-9 the bound there."""
    from flexsim.model.effects.hub import CoulombTorque
    from flexsim.simulate import nonlinear

    if form == "dense":
        monkeypatch.setattr(nonlinear, "MODAL_CONDITION", 0.0)
    model = apply_effects(arm(4), [{"name": "hub_coulomb_friction", "torque": 0.05, "smoothing": 1e-3}])
    t = np.arange(0.0, 0.3 + 1e-12, 1e-3)
    U = torque(t)[:, None]
    ss = state_space(model, OUTPUTS)
    stepper = nonlinear._NonlinearStepper(ss, 1e-3, hold, 128, 1e-3, 1e-2)
    assert (nonlinear._modal_levels(stepper.fast_levels, ss, 1) is not None) == (form == "modal")
    compiled, how = simulate_outputs(model, t, U, OUTPUTS, hold=hold)
    monkeypatch.setattr(CoulombTorque, "compiled_law", None)
    python, how_python = simulate_outputs(model, t, U, OUTPUTS, hold=hold)
    assert how["substeps_taken"] == how_python["substeps_taken"] > t.size  # intervals were bisected
    tol = 1e-7 if form == "modal" else 1e-9
    np.testing.assert_allclose(compiled, python, rtol=0, atol=tol * np.abs(python).max(axis=0).min())


@pytest.mark.parametrize("effect", [{"name": "kelvin_voigt_damping", "c": 2.7e-3},
                                    {"name": "contact_compliance", "stiffness": 800.0}], ids=["kelvin-voigt", "compliance"])
def test_compiled_friction_replay_at_64_elements_with_a_damping_or_a_compliance(effect, monkeypatch):
    """Beside a Kelvin-Voigt damping or a contact compliance at 64 elements the unbalanced eigenvectors of the
    step map have cond 1e8-2.5e8 (over MODAL_CONDITION: the Python stepper ran, 4x slower), 1e7 balanced, and
    the damping's modes near critical damping leave off-diagonal terms of 1.1e-9 in the coarser levels: the
    compiled replay runs, the same sub-steps as the Python stepper and the same outputs to 1e-8 of the peaks
    (measured 3.6e-9 on 3 s of the example's torque)."""
    from flexsim.model.effects.hub import CoulombTorque
    from flexsim.simulate import nonlinear

    model = apply_effects(arm(64), [{"name": "hub_coulomb_friction", "torque": 0.0265}, effect])
    t = np.arange(0.0, 0.2 + 1e-12, 5e-4)
    U = torque(t)[:, None]
    ss = state_space(model, OUTPUTS)
    stepper = nonlinear._NonlinearStepper(ss, 5e-4, "linear", 128, 1e-3, 1e-2)
    assert nonlinear._modal_levels(stepper.fast_levels, ss, 1) is not None
    compiled, how = simulate_outputs(model, t, U, OUTPUTS, hold="linear")
    monkeypatch.setattr(CoulombTorque, "compiled_law", None)
    python, how_python = simulate_outputs(model, t, U, OUTPUTS, hold="linear")
    assert how["substeps_taken"] == how_python["substeps_taken"] > t.size
    off = np.abs(compiled - python).max(axis=0) / np.abs(python).max(axis=0)
    assert np.all(off <= 1e-8), off


def test_friction_maps_cached_for_another_force_serve_the_scalar_path(monkeypatch):
    """The sub-step maps are cached by the model's linear part: a first replay whose force has no scalar rate law
    (the generic Newton path) must not leave the next one, with the scalar law, without its stacked maps."""
    from flexsim.model.effects.hub import CoulombTorque
    from flexsim.simulate import nonlinear

    monkeypatch.setattr(nonlinear, "_MAPS", type(nonlinear._MAPS)())
    model = apply_effects(arm(4), [{"name": "hub_coulomb_friction", "torque": 0.05, "smoothing": 1e-3}])
    t = np.arange(0.0, 0.1 + 1e-12, 1e-3)
    U = torque(t)[:, None]
    with monkeypatch.context() as m:
        m.delattr(CoulombTorque, "rate_force")  # the generic path
        generic, _ = simulate_outputs(model, t, U, OUTPUTS)
    scalar, _ = simulate_outputs(model, t, U, OUTPUTS)
    np.testing.assert_allclose(scalar, generic, rtol=0, atol=1e-6 * np.abs(generic).max(axis=0).min())


def test_example_residuals(shared):
    """shared/data/README.md: nominal residual 2.4e-2 / 209, 0.20 / 97, 5.7e-2 / 25; with Kelvin-Voigt
    c = 2.5e-3 s at the noise (1.00-1.02 noise_std); 40 elements, as the README says."""
    m = read(shared / "data" / "example_damped.h5")
    expected = {"hub_angle": (2.4e-2, 209), "contact_force": (0.20, 97), "root_moment": (5.7e-2, 25)}
    base = ARMS["constrained_single_link"].build(m.parameters, 40)
    with blas_threads(1):
        nominal = replay(base, m).channels
        damped = replay(apply_effects(base, [{"name": "kelvin_voigt_damping", "c": 2.5e-3}]), m).channels
    for n, (rel, noise) in expected.items():
        ch = m.channels[n]
        e = ch.values - nominal[n]
        # the README gives 2-3 significant digits
        assert rms(e) / rms(ch.values) == pytest.approx(rel, rel=0.03)
        assert rms(e) / ch.noise_std == pytest.approx(noise, rel=0.03)
        assert 0.98 <= rms(ch.values - damped[n]) / ch.noise_std <= 1.025


def test_converged_replay_refines_mesh(shared):
    """Starting from 16 elements the undamped nominal model is refined until doubling changes < 0.1 noise_std."""
    m = read(shared / "data" / "example_damped.h5")
    build = lambda n: ARMS["constrained_single_link"].build(m.parameters, n)  # noqa: E731
    with blas_threads(1):
        rep, conv, model = converged_replay(build, m, 16, tolerance=0.1)
        assert conv.converged and conv.worst <= 0.1
        assert conv.elements == 64 and conv.reference_elements == 128  # 32 vs 64 leaves 0.39 noise_std
        assert [n for n, _ in conv.history] == [16, 32, 64]
        _, unrefined, _ = converged_replay(build, m, 16, refine=False)
    assert not unrefined.converged and unrefined.elements == 16
    assert "NOT converged" in unrefined.describe()


def test_input_missing():
    t = np.arange(0.0, 0.01, 1e-3)
    m = Measurement(time=t, channels={"hub_angle": Channel("hub_angle", 0 * t, "rad")}, arm="constrained_single_link")
    with pytest.raises(FlexsimError, match=r"the model's input 'hub_torque' is not an input channel of the measurement"):
        replay(arm(2), m)


def test_synthesize_noise_and_seed():
    model = arm(4)
    t = np.arange(0.0, 0.5, 1e-3)
    a = synthesize(model, t, {"hub_torque": torque(t)}, {"hub_angle": 1e-5, "contact_force": 2e-3}, seed=4)
    b = synthesize(model, t, {"hub_torque": torque(t)}, {"hub_angle": 1e-5, "contact_force": 2e-3}, seed=4)
    assert a == b and a.channels["contact_force"].noise_std == 2e-3
    clean = replay(model, a, ["contact_force"]).channels["contact_force"]
    # sample std of 500 normal values: within 4 standard errors (sqrt(1/(2n)) = 3 %)
    assert rms(a.channels["contact_force"].values - clean) == pytest.approx(2e-3, rel=0.13)


def test_blas_threads_restores():
    import flexsim.pool as rp

    libs = rp.blas_threads._libraries()
    before = [int(get()) for get, _ in libs]
    with blas_threads(1):
        assert all(int(get()) == 1 for get, _ in libs)
    assert [int(get()) for get, _ in libs] == before


def test_state_space_unknown_channel():
    with pytest.raises(FlexsimError, match=r"model has no channel 'hub_angel'"):
        state_space(arm(2), ["hub_angel"])
