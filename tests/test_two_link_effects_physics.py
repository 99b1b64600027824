"""The physics of the two-link effects in the nonlinear arm (flexsim.model.flexible.arm, kernel.py) and their replay
(flexsim.simulate.two_link_nonlinear.simulate_model): statics and energy with gravity, the energy balance of
friction and Kelvin-Voigt damping, joint compliance against the rigid joint and the linearized model, the damping
of the links against the linear model, the exact actuator lag, sensor gains; compiled and numpy forms agree.

Short runs on coarse meshes (4 elements, 4-6 modes per link), so that the file costs a few seconds."""

import numpy as np
import pytest
import scipy.linalg as la
from scipy.integrate import simpson, solve_ivp

from flexsim.errors import FlexsimError
from flexsim.files import modelfile
from flexsim.model.arms import two_link
from flexsim.model.effects import apply_effects
from flexsim.model.flexible import kernel
from flexsim.model.flexible.arm import two_link_arm
from flexsim.model.flexible.description import NonlinearTwoLink
from flexsim.simulate import driver
from flexsim.simulate.slew import slew_torques
from flexsim.simulate.two_link_nonlinear import lagged_inputs, simulate_model, simulate_two_link

from conftest import MODELS

#: every effect at once, with two different links and joints (compliance at joint 2 only: drive coordinates differ)
EVERY_EFFECT = dict(gravity=3.0, joint_viscous=(0.02, 0.01), joint_coulomb=(0.03, 0.02), coulomb_smoothing=0.05,
                    joint_stiffness=(np.inf, 200.0))


@pytest.fixture(scope="module")
def params():
    return dict(modelfile.load(MODELS / "damaren1998.toml").params)


def pulses(amplitude=(0.4, -0.2), duration=0.1, t_end=0.5, dt=1e-3):
    """Torque samples: one sine pulse on each joint for ``duration``, then none."""
    t = np.linspace(0.0, t_end, int(round(t_end / dt)) + 1)
    tau = np.zeros((t.size, 2))
    on = t <= duration
    tau[on] = np.stack([amplitude[0] * np.sin(np.pi * t[on] / duration),
                        amplitude[1] * np.sin(2 * np.pi * t[on] / duration)], axis=-1)
    return t, tau


# ----------------------------------------------------------------------------- compiled and numpy forms


@pytest.mark.parametrize("stiffness", [(np.inf, 20.0), (30.0, 20.0), (30.0, np.inf)], ids=["rotor-2", "both", "rotor-1"])
def test_compiled_residual_is_the_numpy_form_with_every_effect(params, stiffness):
    """Gravity, joint friction, compliance and Kelvin-Voigt per link at random large states: the compiled residual
    (kernel.residual, which the compiled Newton calls) equals the numpy statement (the same sums in another
    order: round-off, measured 8e-18 relative; bound 1e-12)."""
    arm = two_link_arm(params, 5, 6, kelvin_voigt=(2e-3, 4e-3), **{**EVERY_EFFECT, "joint_stiffness": stiffness})
    rng = np.random.default_rng(3)
    q, v, a = (rng.normal(size=(3, arm.n)) * s for s in (0.3, 1.0, 1.0))
    tau = rng.normal(size=(3, 2))
    R = kernel.residual(q, v, a, tau, arm.K, arm.C, arm._joints, arm._kernel_args)
    arm.compiled = False
    Rn = arm.residual(q, v, a, tau)
    np.testing.assert_allclose(R, Rn, rtol=0, atol=1e-12 * np.abs(Rn).max())


def test_compiled_newton_follows_the_python_iteration_with_every_effect(params):
    """The compiled stage iteration with every effect takes the steps of the Python loop: 0.15 s of the slew both ways
    agree far below the Newton tolerance's accumulation (bounds 1e-9 rad and 1e-6 N m)."""
    time, tau = slew_torques(params, 0.15, 1e-3)
    run = dict(elements=4, modes=4, kelvin_voigt=(2e-3, 4e-3), actuator_lag=(3e-3, 0.0), **EVERY_EFFECT)
    fast = simulate_two_link(params, (time, tau), 0.15, 1e-3, **run)
    arm_class = two_link_arm(params, 4, 4).__class__
    saved = arm_class.newton_stages, arm_class.corrected_acceleration, arm_class.run_steps
    try:
        arm_class.newton_stages = lambda self, *args: None
        arm_class.corrected_acceleration = lambda self, *args: None
        arm_class.run_steps = lambda self, *args: None
        slow = simulate_two_link(params, (time, tau), 0.15, 1e-3, **run)
    finally:
        arm_class.newton_stages, arm_class.corrected_acceleration, arm_class.run_steps = saved
    assert fast.success and slow.success
    for name, bound in (("joint_angle_1", 1e-9), ("joint_angle_2", 1e-9), ("root_moment_1", 1e-6),
                        ("root_moment_2", 1e-6)):
        np.testing.assert_allclose(fast.channels[name], slow.channels[name], rtol=0, atol=bound)


# ----------------------------------------------------------------------------- gravity


def test_gravity_statics_of_the_horizontal_arm_are_the_cantilever_formulas(params):
    """The arm held horizontal (θ = 0) in g = 1e-3 m/s² along −y: the elastic equations solved for the static
    deflection, the joint torques that hold it are the weights' moments, and the tip sags by the cantilever
    formulas (Euler-Bernoulli, uniform load plus tip force and moment on link 1, then link 2 turned by link 1's tip
    slope and sagging itself), which the Hermite mesh reproduces at the nodes. The geometric nonlinearity is
    relative O(slope²): the slope of link 1's tip is 4e-4 rad, so ~2e-7 (measured 1.9e-5 at g = 0.01, 100 times
    more, as O(g²)); bound 1e-5 relative. (The signs check g along −y: wrong, the torques
    and the sag change sign.)"""
    g = 1e-3
    arm = two_link_arm(params, 4, None, gravity=g)
    q = np.zeros((1, arm.n))
    zero = np.zeros((1, arm.n))
    e = slice(2, arm.n)
    Kee = arm.K[e, e]
    for _ in range(20):  # fixed point on the elastic rows: the gravity load changes little with the sag
        R = arm.residual(q, zero, zero, np.zeros((1, 2)))
        q[0, e] -= la.solve(Kee, R[0, e])
    assert np.abs(arm.residual(q, zero, zero, np.zeros((1, 2)))[0, e]).max() < 1e-14
    tau = arm.residual(q, zero, zero, np.zeros((1, 2)))[0, :2]
    p = params
    l1, l2, EI1, EI2 = p["link1.length"], p["link2.length"], p["link1.EI"], p["link2.EI"]
    m1, m2, mt1, mt2, mr2 = p["link1.mass"], p["link2.mass"], p["tip1.mass"], p["tip2.mass"], p["rotor2.mass"]
    tau2 = g * (m2 * l2 / 2 + mt2 * l2)
    tau1 = g * (m1 * l1 / 2 + (mt1 + mr2) * l1 + m2 * (l1 + l2 / 2) + mt2 * (l1 + l2))
    np.testing.assert_allclose(tau, [tau1, tau2], rtol=1e-5)
    w, P, M = g * m1 / l1, g * (mt1 + mr2 + m2 + mt2), tau2  # link 1: load per length, tip force, tip moment
    sag1 = (w * l1**4 / 8 + P * l1**3 / 3 + M * l1**2 / 2) / EI1
    slope1 = (w * l1**3 / 6 + P * l1**2 / 2 + M * l1) / EI1
    sag2 = (g * m2 / l2 * l2**4 / 8 + g * mt2 * l2**3 / 3) / EI2
    tip = arm.tip_position(q)[0]
    np.testing.assert_allclose(tip[1], -(sag1 + slope1 * l2 + sag2), rtol=1e-5)
    root = arm.outputs(q, zero, zero, tau[None])
    np.testing.assert_allclose([root["root_moment_1"][0], root["root_moment_2"][0]], [tau1, tau2], rtol=1e-5)


def test_energy_with_gravity_and_joint_springs_is_conserved(params):
    """The free undamped arm in g = 9.81 m/s² with compliant joints (k = 200 and 300 N m/rad): kinetic energy plus the
    potential (strain, the joint springs, Σ m g y) stays constant after the pulses, as without the effects
    (tests/test_two_link_nonlinear.py: 5.6e-8 there). Bound 1e-6; the potential must change by more than 10 % of
    the total (so the check sees it). (With k = 20 N m/rad at joint 1 the arm falls faster and the simplified
    Newton, whose matrix leaves out the velocity terms, needs more than its 12 iterations for tol = 1e-13 from
    t = 0.275 s on: 46 of the 500 steps are subdivided; the stiffer springs keep this check on whole steps.)"""
    t, tau = pulses()
    res = simulate_two_link(params, (t, tau), 0.5, 1e-3, elements=4, modes=6, theta0=(0.0, np.pi / 2), energy=True,
                            output_every=10, tol=1e-13, gravity=9.81, joint_stiffness=(200.0, 300.0))
    assert res.success and "subdivided_steps" not in res.metadata["stats"], res.message
    free = res.time >= 0.1
    E = (res.channels["kinetic_energy"] + res.channels["potential_energy"])[free]
    assert np.ptp(res.channels["potential_energy"][free]) > 0.1 * abs(E[0])
    drift = np.abs(E - E[0]).max() / np.abs(E).max()
    assert drift < 1e-6, f"energy drift {drift:.2e}"


# ----------------------------------------------------------------------------- dissipation


def test_energy_balance_of_friction_and_kelvin_voigt_damping(params):
    """After the pulses, with every dissipation (viscous and Coulomb friction at both joints, Kelvin-Voigt on each
    link) and gravity and a compliant joint 2: E(t) − E(t0) = −∫ (vᵀ C v + Σ T_c,n tanh(θ_n'/ω_s) θ_n') dt, the
    rates θ_n' those of the drive coordinates (the rotor's at joint 2). Simpson's rule on 1 ms samples and the
    Newton tolerance leave ~1e-6 of the dissipated energy (measured 9e-7); bound 1e-5; the dissipation must take
    more than 2 % of the largest kinetic energy (4 % measured: the arm falls in g, kinetic energy grows to 2.1 J),
    so that the bound is 2e-7 of the energy exchanged."""
    t, tau = pulses()
    run = dict(elements=4, modes=6, kelvin_voigt=(2e-3, 5e-3), **EVERY_EFFECT)
    res = simulate_two_link(params, (t, tau), 0.5, 1e-3, theta0=(0.0, np.pi / 2), energy=True, tol=1e-13, **run)
    assert res.success, res.message
    arm = two_link_arm(params, 4, 6, kelvin_voigt=run["kelvin_voigt"], **EVERY_EFFECT)
    free = res.time >= 0.1
    time, v = res.time[free], res.fields["state.v"][free]
    E = (res.channels["kinetic_energy"] + res.channels["potential_energy"])[free]
    rate = v[:, arm.drive]
    power = np.einsum("bi,ij,bj->b", v, arm.C, v) + (np.asarray(arm.joint_coulomb) * np.tanh(rate / 0.05) * rate).sum(1)
    dissipated = np.array([simpson(power[:k + 1], x=time[:k + 1]) if k else 0.0 for k in range(0, time.size, 50)])
    change = E[::50] - E[0]
    assert dissipated[-1] > 0.02 * res.channels["kinetic_energy"][free].max()
    error = np.abs(change + dissipated).max() / dissipated[-1]
    assert error < 1e-5, f"energy balance off by {error:.2e} of the dissipated energy"


def test_coulomb_friction_is_the_tanh_law(params):
    """The joint friction torque is T_c tanh(θ'/ω_s) on the drive coordinate (and its reaction is in the root moment):
    at rates far above ω_s it is ±T_c, at θ' = ω_s it is T_c tanh(1); the Newton matrix carries its slope."""
    arm = two_link_arm(params, 2, 2, joint_coulomb=(0.03, 0.02), coulomb_smoothing=0.05)
    v = np.zeros((3, arm.n))
    v[:, :2] = [(5.0, -5.0), (0.05, 0.0), (0.0, 0.05)]
    _, coulomb = arm.friction_torques(v)
    np.testing.assert_allclose(coulomb, [[0.03, -0.02], [0.03 * np.tanh(1.0), 0.0], [0.0, 0.02 * np.tanh(1.0)]],
                               rtol=1e-9)
    zero = np.zeros((3, arm.n))
    R = arm.residual(zero, v, zero, np.zeros((3, 2))) - arm.residual(zero, zero, zero, np.zeros((3, 2)))
    np.testing.assert_allclose(R[:, :2], coulomb, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(np.diag(arm.damping(np.zeros(arm.n)))[:2], [0.03 / 0.05, 0.02 / 0.05])


# ----------------------------------------------------------------------------- compliance


def test_stiff_joint_compliance_tends_to_the_rigid_joint_as_1_over_k(params):
    """The first 0.3 s of the slew with k = 1e3, 1e4, 1e5 N m/rad at both joints: the joint angles (read on the
    rotors) approach the rigid arm's, the difference falling as 1/k (the spring's twist is the transmitted torque
    over k): measured ratios ~10 per decade; required 6-14."""
    time, tau = slew_torques(params, 0.3, 1e-3)
    run = dict(elements=4, modes=4)
    rigid = simulate_two_link(params, (time, tau), 0.3, 1e-3, **run)
    diffs = []
    for k in (1e3, 1e4, 1e5):
        r = simulate_two_link(params, (time, tau), 0.3, 1e-3, joint_stiffness=(k, k), **run)
        assert r.success, r.message
        diffs.append(max(np.abs(r.channels[n] - rigid.channels[n]).max() for n in ("joint_angle_1", "joint_angle_2")))
    ratios = np.array(diffs[:-1]) / np.array(diffs[1:])
    assert np.all((ratios > 6) & (ratios < 14)), (diffs, ratios)


def test_compliant_joint_frequencies_are_the_linearized_model_with_a_rotor(params):
    """At rest at θ̄ = (0.3, 1.0) the compliant arm's M(q̄) and K are the linear two-link model (Damaren's matrices)
    with rotor n's inertia J_rn moved from the link frame to a coordinate of its own and the spring k_n between
    them: the same frequencies to round-off (measured 1e-14 relative; bound 1e-10)."""
    theta, k = (0.3, 1.0), (40.0, 25.0)
    arm = two_link_arm(params, 4, None, joint_stiffness=k)
    q = np.zeros(arm.n)
    q[:2] = theta
    q[arm.rotor] = theta
    w = np.sqrt(la.eigh(arm.K, arm.mass_matrix(q), eigvals_only=True).clip(0))
    lin = two_link.linearized_matrices(params, 4, theta)
    n = lin.M.shape[0]
    J_r = params["rotor1.inertia"], params["rotor2.inertia"]
    M = np.zeros((n + 2, n + 2))
    M[:n, :n] = lin.M
    K = np.zeros((n + 2, n + 2))
    K[:n, :n] = lin.K
    # rotor n turned with frame n: its kinetic energy ½ J_rn ω_n², ω_n = (frame row of the velocity) q'
    for j, frame in enumerate(("frame1", "frame2")):
        row = np.zeros(n + 2)
        row[:n] = lin.velocity_rows[frame][2]
        M[:n, :n] -= J_r[j] * np.outer(row[:n], row[:n])
        rotor_row = row.copy()
        rotor_row[j] -= 1.0  # ω_rn = ω_n − θ_n' + θ_rn'
        rotor_row[n + j] = 1.0
        M += J_r[j] * np.outer(rotor_row, rotor_row)
        K[np.ix_([j, n + j], [j, n + j])] += k[j] * np.array([[1.0, -1.0], [-1.0, 1.0]])
    w_lin = np.sqrt(la.eigh(K, M, eigvals_only=True).clip(0))
    np.testing.assert_allclose(w[2:], w_lin[2:], rtol=1e-10)
    rigid = np.sqrt(la.eigh(lin.K, lin.M, eigvals_only=True).clip(0))
    assert np.abs(w[2:6] / rigid[2:6] - 1).max() > 1e-2  # the springs change the lowest modes


# ----------------------------------------------------------------------------- Kelvin-Voigt per link


# the free joints' double zero eigenvalue is a Jordan block once C ≠ 0: the exact integrator's modal path warns of
# its ill-conditioned eigenvectors, and the comparison below shows its result is unharmed
@pytest.mark.filterwarnings("ignore::scipy.linalg.LinAlgWarning")
@pytest.mark.parametrize("c", [(4e-3, 0.0), (0.0, 4e-3)], ids=["link-1", "link-2"])
def test_kelvin_voigt_per_link_small_motion_is_the_damped_linear_model(params, c):
    """Torque pulses of 1e-3 N m at θ̄ = (0.3, 1.0) with Kelvin-Voigt damping on one link: the nonlinear arm's
    deviations equal those of the linear two-link model with the same effect (damping blockdiag(0, c_1 K_ee1,
    c_2 K_ee2), root moments the elastic part; exact integrator) to 1e-3 of their peaks, as undamped
    (tests/test_two_link_nonlinear.py: the geometric nonlinearity at this amplitude); the root moments read two
    ways (the nonlinear arm subtracts c EI κ'(0) of the mesh, the linear model filters the reaction) to 1e-2:
    they differ by the 4-element mesh's error of the root curvature in the viscous part (measured 2e-3; a wrong
    sign of that part would leave its double, tens of per cent). The damping must change the response by more
    than 3 % of its peak."""
    theta, t_end = (0.3, 1.0), 0.2

    def torque(t):
        t = np.asarray(t, dtype=float)
        envelope = np.where(t < 0.05, np.sin(np.pi * t / 0.05) ** 2, 0.0)
        return 1e-3 * envelope * np.array([np.sin(2 * np.pi * 7.0 * t + 0.3), -np.sin(2 * np.pi * 11.0 * t + 0.3)])

    model = two_link.build(params, 4, theta)
    link = "1" if c[0] else "2"
    damped = apply_effects(model, [{"name": "kelvin_voigt_damping", "c": max(c), "link": link}])
    sig = {"joint_torque_1": lambda t: torque(t)[0], "joint_torque_2": lambda t: torque(t)[1]}
    lin = driver.simulate(damped, sig, t_end, 1e-3, integrator="exact")
    undamped = driver.simulate(model, sig, t_end, 1e-3, integrator="exact")
    res = simulate_two_link(params, lambda t: torque(t), t_end, 1e-3, elements=4, modes=None, theta0=theta,
                            kelvin_voigt=c)
    tip0 = model.info["tip_position"]
    nonlin = {"joint_angle_1": res.channels["joint_angle_1"] - theta[0],
              "joint_angle_2": res.channels["joint_angle_2"] - theta[1],
              "tip_x": res.channels["tip_x"] - tip0[0], "tip_y": res.channels["tip_y"] - tip0[1],
              "root_moment_1": res.channels["root_moment_1"], "root_moment_2": res.channels["root_moment_2"]}
    changed = 0.0
    for name, y in nonlin.items():
        ref = lin.channels[name]
        peak = np.abs(ref).max()
        assert np.abs(y - ref).max() < (1e-2 if name.startswith("root") else 1e-3) * peak, name
        changed = max(changed, np.abs(ref - undamped.channels[name]).max() / peak)
    assert changed > 0.03, f"the damping changed the response by {changed:.3f} of its peak"


def test_kelvin_voigt_on_both_links_gives_modal_damping_c_omega_over_2(params):
    """With c on both links the damping matrix is c K (K = blockdiag(0, K_ee1, K_ee2)): every mode of the linearized
    arm has ζ_n = c ω_n / 2 exactly (the roots of λ² + c ω² λ + ω² = 0), checked on the state matrix's eigenvalues."""
    c = 2e-3
    arm = two_link_arm(params, 4, 6, kelvin_voigt=c)
    q = np.zeros(arm.n)
    q[:2] = (0.3, 1.0)
    M = arm.mass_matrix(q)
    w = np.sqrt(la.eigh(arm.K, M, eigvals_only=True)[2:])
    n = arm.n
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-la.solve(M, arm.K), -la.solve(M, arm.damping())]])
    lam = la.eigvals(A)
    lam = lam[lam.imag > 1e-6]
    mag = np.abs(lam)
    order = np.argsort(mag)
    zeta = -lam.real[order] / mag[order]
    np.testing.assert_allclose(mag[order], w[:lam.size], rtol=1e-8)
    np.testing.assert_allclose(zeta, c * w[:lam.size] / 2, rtol=1e-8)


def test_root_moment_reads_the_elastic_part_under_kelvin_voigt(params):
    """root_moment_n is the strain gauge's EI κ(0), not the clamp's total moment EI (κ + c κ')(0): on 0.15 s of the
    slew it matches the mesh's own root curvature −EI ψ''(0)·e within the same discretization error (at 8
    elements measured 6e-4 of the peak with c = 5e-3 s, 9e-4 with c = 0; bound 5e-3), while the total moment
    differs by the viscous part (4.5 % of the peak; bound: more than 1 %)."""
    time, tau = slew_torques(params, 0.15, 1e-3)
    c = 5e-3
    res = simulate_two_link(params, (time, tau), 0.15, 1e-3, elements=8, modes=None, kelvin_voigt=c)
    arm = two_link_arm(params, 8, None, kelvin_voigt=c)
    q, v = res.fields["state.q"], res.fields["state.v"]
    for j, (link, e) in enumerate(zip(arm.links, (arm.e1, arm.e2))):
        gauge = -link.EI * q[:, e] @ link.root_curvature
        y = res.channels[f"root_moment_{j + 1}"]
        peak = np.abs(gauge).max()
        assert np.abs(y - gauge).max() < 5e-3 * peak
        viscous = c * link.EI * v[:, e] @ link.root_curvature
        assert np.abs(viscous).max() > 1e-2 * peak


# ----------------------------------------------------------------------------- actuator lag, sensor gain, replay


def test_actuator_lag_is_the_exact_solution_between_samples():
    """lagged_inputs against a fine numerical integration of T τ_a' + τ_a = τ(t) (the samples held linearly; RK45
    at rtol 1e-11 between the samples): equal to 1e-9 of the command at and between the samples, for T below,
    near and above the sample interval; T = 0 passes the command through."""
    rng = np.random.default_rng(5)
    time = np.arange(0.0, 0.02 + 1e-12, 1e-3)
    values = np.cumsum(rng.normal(size=(time.size, 2)), axis=0)
    lag = (2e-4, 5e-3)
    u = lagged_inputs(time, values, lag)
    t_eval = np.sort(np.concatenate([time, time[:-1] + 0.21e-3, time[:-1] + 0.79e-3]))
    for j, T in enumerate(lag):
        def rhs(t, y, j=j, T=T):
            return (np.interp(t, time, values[:, j]) - y) / T
        y, ref = values[0, j], [values[0, j]]
        for a, b in zip(time[:-1], time[1:]):
            inner = t_eval[(t_eval > a) & (t_eval <= b)]
            sol = solve_ivp(rhs, (a, b), [y], t_eval=inner, rtol=1e-11, atol=1e-13, method="RK45")
            ref.extend(sol.y[0])
            y = sol.y[0, -1]
        np.testing.assert_allclose(u(t_eval)[:, j], ref, rtol=0, atol=1e-9 * np.abs(values[:, j]).max())
    np.testing.assert_allclose(lagged_inputs(time, values, (0.0, 0.0))(t_eval),
                               np.column_stack([np.interp(t_eval, time, values[:, j]) for j in range(2)]), atol=1e-12)


def test_simulate_model_replays_every_field_and_sensor_gains_scale(params):
    """simulate_model on a NonlinearTwoLink with every effect applied through the registry runs (no refusal), and
    a sensor gain scales its channel only: Y(gain 1.3 on tip_x) = 1.3 Y(no gain) there, the rest equal."""
    time, tau = slew_torques(params, 0.05, 1e-3)
    base = NonlinearTwoLink(params, elements=4, modes=4)
    model = apply_effects(base, [
        {"name": "gravity", "g": 1.0}, {"name": "joint_viscous_friction", "b": 0.01, "joint": "all"},
        {"name": "joint_coulomb_friction", "torque": 0.01, "joint": "1"},
        {"name": "joint_compliance", "k": 50.0, "joint": "2"}, {"name": "kelvin_voigt_damping", "c": 1e-3, "link": "1"},
        {"name": "actuator_lag", "time_constant": 2e-3, "input": "all"}])
    outputs = ["joint_angle_1", "joint_angle_2", "tip_x", "tip_y", "root_moment_1", "root_moment_2"]
    Y, method = simulate_model(model, time, tau, outputs)
    assert np.all(np.isfinite(Y)) and Y.shape == (time.size, 6)
    nominal, _ = simulate_model(base, time, tau, outputs)
    assert np.abs(Y - nominal).max() > 1e-4  # the effects act
    gained, _ = simulate_model(apply_effects(model, [{"name": "sensor_gain", "gain": 1.3, "channel": "tip_x"}]),
                               time, tau, outputs)
    np.testing.assert_allclose(gained[:, 2], 1.3 * Y[:, 2], rtol=1e-15)
    np.testing.assert_array_equal(np.delete(gained, 2, axis=1), np.delete(Y, 2, axis=1))


def test_simulate_model_says_what_is_wrong(params):
    """A compliant joint without rotor inertia cannot be simulated: one line naming the parameter."""
    model = NonlinearTwoLink({**params, "rotor1.inertia": 0.0}, elements=2, modes=2, joint_stiffness=(10.0, np.inf))
    time, tau = slew_torques(params, 0.01, 1e-3)
    with pytest.raises(FlexsimError, match="rotor1.inertia > 0"):
        simulate_model(model, time, tau, ["joint_angle_1"])


def test_coulomb_newton_step_is_the_step_of_the_current_slopes(params):
    """kernel.coulomb_newton_step turns the simplified Newton step of the factored matrix J_0 (Coulomb slopes of the
    factorization) into that of J_0 + P D Pᵀ with the slopes at the current stage rates (Woodbury): equal to a
    direct solve with that matrix to round-off (bound 1e-9 relative; the matrices are well conditioned)."""
    from flexsim.simulate.integrators.nonlinear import A, C, A2

    arm = two_link_arm(params, 2, 3, joint_coulomb=(0.05, 0.03), coulomb_smoothing=0.01,
                       joint_stiffness=(np.inf, 40.0))
    n, h = arm.n, 1e-3
    rng = np.random.default_rng(11)
    q, v = rng.normal(size=n) * 0.1, rng.normal(size=n) * 0.01
    M, Kt = arm.mass_matrix(q), arm.tangent_stiffness(q)
    C0 = arm.damping(v)  # records the slopes of the factorization
    J0 = np.block([[(i == j) * M + h * A[i, j] * C0 + h * h * A2[i, j] * Kt for j in range(2)] for i in range(2)])
    V = v + rng.normal(size=(2, n)) * 0.01  # stage rates near the reversal, slopes far from the factored ones
    R = rng.normal(size=2 * n)
    dX = -(la.inv(J0) @ R).reshape(2, n)
    step = arm.newton_correction(V, dX, la.inv(J0), h, A)
    J = J0.copy()
    for i in range(2):
        for j in range(2):
            for k, d in enumerate(arm.drive):
                x = V[i, d] / 0.01
                J[i * n + d, j * n + d] += h * A[i, j] * (arm.joint_coulomb[k] / 0.01 / np.cosh(x) ** 2 - arm._slope0[k])
    np.testing.assert_allclose(step.ravel(), -la.solve(J, R), rtol=0, atol=1e-9 * np.abs(step).max())
    assert np.abs(step - dX).max() > 1e-3 * np.abs(dX).max()  # the correction matters here


def test_a_joint_reversal_under_coulomb_friction_is_stepped_through(params):
    """Coulomb friction T_c = 0.05 N m, ω_s = 1e-3 rad/s, on 0.6 s of the slew: joint 2 reverses at t ≈ 0.49 s,
    its rate crossing the whole tanh core within one step of 1 ms, where Newton from the predictor cycles; the step
    is taken as sub-steps (GaussLegendre._subdivided) and the run finishes, close to a run at h/4 everywhere
    (measured 1.9e-6 rad, 3e-5 N m: the reversal resolved 4 times finer; bounds 1e-5 rad, 3e-4 N m)."""
    time, tau = slew_torques(params, 0.6, 1e-3)
    run = dict(elements=4, modes=4, joint_coulomb=(0.05, 0.05), coulomb_smoothing=1e-3)
    res = simulate_two_link(params, (time, tau), 0.6, 1e-3, **run)
    assert res.success, res.message
    assert res.metadata["stats"].get("subdivided_steps", 0) >= 1
    fine = simulate_two_link(params, (time, tau), 0.6, 2.5e-4, output_every=4, **run)
    for name, bound in (("joint_angle_1", 1e-5), ("joint_angle_2", 1e-5), ("root_moment_1", 3e-4),
                        ("root_moment_2", 3e-4)):
        assert np.abs(res.channels[name] - fine.channels[name]).max() < bound, name
