"""The nonlinear two-link arm (flexsim.model.flexible, flexsim.simulate.two_link_nonlinear): its equations
against the linearized model and Lagrange's equations, energy of the free undamped arm, the order of the
integrator, a short check against exudyn, and (slow) the study against the converged exudyn reference."""

import sys

import numpy as np
import pytest
import scipy.linalg as la

from flexsim.files import modelfile
from flexsim.model import kinematics
from flexsim.model.arms import two_link
from flexsim.model.flexible.arm import Terms, two_link_arm
from flexsim.model.flexible.links import link_modes
from flexsim.simulate.slew import slew_torques
from flexsim.simulate import driver
from flexsim.simulate.integrators.nonlinear import GaussLegendre
from flexsim.simulate.two_link_nonlinear import simulate_two_link

from conftest import MODELS, REPO


@pytest.fixture(scope="module")
def params():
    return dict(modelfile.load(MODELS / "damaren1998.toml").params)


# ----------------------------------------------------------------------------- one link


@pytest.mark.parametrize("modes", [None, 6], ids=["nodal", "modes-6"])
def test_link_quadrature_integrates_the_hermite_matrices(modes):
    """Point masses and sub-point integration reproduce M_ee, K_ee and ψ = ∫ψ' to round-off (polynomials)."""
    L = link_modes(0.5, 0.1, 1.0, 6, modes)
    scale = np.abs(L.M_ee).max()
    np.testing.assert_allclose(np.einsum("k,ki,kj->ij", L.point_mass, L.psi, L.psi), L.M_ee, rtol=0, atol=1e-13 * scale)
    K = L.EI * np.einsum("k,ki,kj->ij", L.weight, L.ddpsi, L.ddpsi)
    np.testing.assert_allclose(K, L.K_ee, rtol=0, atol=1e-11 * np.abs(L.K_ee).max())
    np.testing.assert_allclose(L.integration @ L.fine_dpsi, np.vstack([L.psi, L.Psi]), rtol=0,
                               atol=1e-13 * np.abs(L.psi).max())


def test_component_modes_converge_to_the_nodal_link():
    """Craig-Bampton modes of the bare link: the first clamped-free frequency converges to the mesh's from above,
    monotonically (measured 5.8e-5, 5.4e-6, 1.0e-6, 2.9e-7 for 4, 6, 8, 10 modes)."""
    full = link_modes(0.5, 0.1, 1.0, 16, None)
    w_full = np.sqrt(la.eigh(full.K_ee, full.M_ee, eigvals_only=True)[0])
    errors = []
    for m in (4, 6, 8, 10):
        red = link_modes(0.5, 0.1, 1.0, 16, m)
        errors.append(np.sqrt(la.eigh(red.K_ee, red.M_ee, eigvals_only=True)[0]) / w_full - 1)
    assert all(e >= -1e-12 for e in errors) and all(np.diff(errors) < 0), errors
    assert errors[-1] < 5e-7, f"10 modes: first frequency off by {errors[-1]:.2e}"


# ----------------------------------------------------------------------------- equations


@pytest.mark.parametrize("theta", [(0.0, np.pi / 2), (0.3, 1.0)], ids=["L-shape", "bent"])
def test_mass_matrix_at_rest_is_the_linearized_model(params, theta):
    """M(θ̄, 0) and K equal two_link.linearized_matrices (Damaren eqs. 16-23) to round-off (same Hermite mesh)."""
    arm = two_link_arm(params, 4, None)
    lin = two_link.linearized_matrices(params, 4, theta)
    q = np.zeros(arm.n)
    q[:2] = theta
    np.testing.assert_allclose(arm.mass_matrix(q), lin.M, rtol=0, atol=1e-13 * np.abs(lin.M).max())
    np.testing.assert_allclose(arm.K, lin.K, rtol=0, atol=0)


@pytest.mark.parametrize("geometry", ["exact", "quadratic", "linear"])
def test_inertia_forces_are_lagranges_equations(params, geometry):
    """Kane's form M a + h equals d/dt ∂T/∂q' − ∂T/∂q with T = ½ q'^T M(q) q' (central differences, step 1e-6)."""
    arm = two_link_arm(params, 3, 4, Terms(geometry))
    rng = np.random.default_rng(1)
    q = rng.normal(size=arm.n) * 0.2
    v, a = rng.normal(size=arm.n), rng.normal(size=arm.n)
    eps, I = 1e-6, np.eye(arm.n)

    def T(q):
        return 0.5 * v @ arm.mass_matrix(q) @ v

    dT = np.array([(T(q + eps * I[i]) - T(q - eps * I[i])) / (2 * eps) for i in range(arm.n)])
    Mdot = (arm.mass_matrix(q + eps * v) - arm.mass_matrix(q - eps * v)) / (2 * eps)
    lagrange = arm.mass_matrix(q) @ a + Mdot @ v - dT
    # central differences of step 1e-6 on O(1) functions: truncation and round-off ~1e-9 relative
    np.testing.assert_allclose(arm.inertia(q, v, a)[0], lagrange, rtol=0, atol=1e-8 * np.abs(lagrange).max())


@pytest.mark.parametrize("terms", [Terms(), Terms("quadratic"), Terms("linear", coriolis=False)],
                         ids=["exact", "quadratic", "linear-no-coriolis"])
def test_compiled_inertia_forces_are_the_numpy_form(params, terms):
    """The compiled kernel (flexsim.model.flexible.kernel) and the numpy statement of the equations give the same
    inertia forces and geometric-stiffness weights at random large states: the same sums in another order, so
    they agree to round-off (measured 7e-14 relative; bound 1e-12)."""
    arm = two_link_arm(params, 5, 6, terms)
    assert arm.compiled
    rng = np.random.default_rng(7)
    q, v, a = (rng.normal(size=(3, arm.n)) * s for s in (0.3, 1.0, 1.0))
    Q, G = arm._inertia(q, v, a)
    Qn, Gn = arm._inertia_numpy(q, v, a)
    np.testing.assert_allclose(Q, Qn, rtol=0, atol=1e-12 * np.abs(Qn).max())
    np.testing.assert_allclose(G, Gn, rtol=0, atol=1e-12 * max(np.abs(Gn).max(), 1.0))


def test_compiled_newton_follows_the_python_iteration(params):
    """The compiled stage iteration (kernel.newton_stages, kernel.acceleration) takes the steps of the Python loop
    in GaussLegendre: the first 0.2 s of the slew run both ways agrees to far below the Newton tolerance's accumulation
    (bound 1e-9 rad and 1e-6 N m; measured 2e-16 rad, 2e-15 N m)."""
    time, tau = slew_torques(params, 0.2, 1e-3)
    fast = simulate_two_link(params, (time, tau), 0.2, 1e-3, elements=4, modes=4)
    arm_class = two_link_arm(params, 4, 4).__class__
    slow_method, slow_acc, slow_loop = arm_class.newton_stages, arm_class.corrected_acceleration, arm_class.run_steps
    try:
        arm_class.newton_stages = lambda self, *args: None
        arm_class.corrected_acceleration = lambda self, *args: None
        arm_class.run_steps = lambda self, *args: None
        slow = simulate_two_link(params, (time, tau), 0.2, 1e-3, elements=4, modes=4)
    finally:
        arm_class.newton_stages, arm_class.corrected_acceleration, arm_class.run_steps = slow_method, slow_acc, slow_loop
    assert fast.success and slow.success
    for name in ("joint_angle_1", "joint_angle_2"):
        np.testing.assert_allclose(fast.channels[name], slow.channels[name], rtol=0, atol=1e-9)
    for name in ("root_moment_1", "root_moment_2"):
        np.testing.assert_allclose(fast.channels[name], slow.channels[name], rtol=0, atol=1e-6)


@pytest.mark.parametrize("effects", [{}, {"joint_coulomb": (0.05, 0.05), "joint_stiffness": (np.inf, 50.0)}],
                         ids=["nominal", "coulomb-compliance"])
def test_compiled_loop_takes_the_steps_of_the_python_loop(params, effects):
    """GaussLegendre.run (the arm's compiled steps, handing back at each refactorization) and the Python loop of
    GaussLegendre.step take the same steps: the same Newton iterations and factorizations, and states equal to
    round-off (the update summed in another order: measured 1e-15 in q, 1e-12 in v, relative; bound 1e-10), the
    accelerations to the tolerance of their corrections (1e-6 relative: measured 1e-10; bound 1e-7)."""
    from flexsim.simulate.integrators.nonlinear import integrate
    from flexsim.simulate.two_link_nonlinear import _input_function

    time, tau = slew_torques(params, 0.3, 1e-3)
    u, _ = _input_function((time, tau), 0.3, 1e-3)
    arm = two_link_arm(params, 4, 4, **effects)
    runs = [integrate(arm, u, np.zeros(arm.n), np.zeros(arm.n), 0.3, 1e-3, output_every=3, compiled=c)
            for c in (True, False)]
    for key in ("steps", "newton_iterations", "factorizations"):
        assert runs[0]["stats"][key] == runs[1]["stats"][key], key
    assert runs[0]["stats"]["factorizations"] > 5  # the run hands back and resumes
    for key, bound in (("time", 1e-15), ("q", 1e-10), ("v", 1e-10), ("a", 1e-7)):
        np.testing.assert_allclose(runs[0][key], runs[1][key], rtol=0, atol=bound * max(1.0, np.abs(runs[1][key]).max()))


def test_tip_position_of_the_undeformed_arm_is_the_rigid_kinematics(params):
    arm = two_link_arm(params, 4, 6)
    q = np.zeros((3, arm.n))
    q[:, :2] = [(0.0, 0.0), (0.3, 1.0), (-1.0, 2.5)]
    expected = kinematics.forward(kinematics.TwoLinkProperties.from_params(params), q[:, :2])
    np.testing.assert_allclose(arm.tip_position(q), expected, rtol=0, atol=1e-15)


# ----------------------------------------------------------------------------- dynamics


def test_small_motion_agrees_with_the_linearized_model(params):
    """Torque pulses of 1e-3 N m at θ̄ = (0.3, 1.0): the nonlinear arm's deviations equal the linear model's
    (two_link.build, Newmark at h = 2.5e-5 s) to 1e-3 of their peaks. The difference is the geometric
    nonlinearity, proportional to the amplitude: measured at most 3.6e-5, 3.6e-4, 3.6e-3 (tip_y) at
    1e-4, 1e-3, 1e-2 N m; 2e-5 to 2e-4 in the other channels at 1e-3 N m."""
    theta = (0.3, 1.0)
    t_end = 0.1

    def pulse(t, amplitude, f):
        t = np.asarray(t, dtype=float)
        return amplitude * np.where(t < 0.05, np.sin(np.pi * t / 0.05) ** 2, 0.0) * np.sin(2 * np.pi * f * t + 0.3)

    sig = {"joint_torque_1": lambda t: pulse(t, 1e-3, 7.0), "joint_torque_2": lambda t: pulse(t, -1e-3, 11.0)}
    model = two_link.build(params, 4, theta)
    lin = driver.simulate(model, sig, t_end, 2.5e-5, integrator="newmark", output_every=40)
    res = simulate_two_link(params, lambda t: np.array([sig["joint_torque_1"](t), sig["joint_torque_2"](t)]),
                            t_end, 1e-3, elements=4, modes=None, theta0=theta)
    tip0 = model.info["tip_position"]
    nonlin = {"joint_angle_1": res.channels["joint_angle_1"] - theta[0],
              "joint_angle_2": res.channels["joint_angle_2"] - theta[1],
              "tip_x": res.channels["tip_x"] - tip0[0], "tip_y": res.channels["tip_y"] - tip0[1],
              "root_moment_1": res.channels["root_moment_1"], "root_moment_2": res.channels["root_moment_2"]}
    for name, y in nonlin.items():
        ref = lin.channels[name]
        peak = np.abs(ref).max()
        err = np.abs(y - ref).max() / peak
        assert err < 1e-3, f"{name}: {err:.2e} of the peak {peak:.3g}"


def test_energy_of_the_free_undamped_arm_is_conserved(params):
    """Torque pulses for 0.1 s bend the links (strain energy up to 97 % of the total) and spin the arm (joint rates
    to 22 rad/s), then no torque: Gauss-Legendre is symplectic and the energy of the free arm stays constant.
    Measured over 0.4 s: 5.6e-8 relative at h = 1 ms, the floor left by Newton's tolerance 1e-13, not the O(h⁴)
    of the method; bound 1e-6. (Pulses twice as strong spin the arm to 43 rad/s and Newton stops converging in
    12 iterations at t = 0.29 s: the run must finish.)"""
    t = np.linspace(0.0, 0.5, 501)
    tau = np.zeros((t.size, 2))
    on = t <= 0.1
    tau[on] = np.stack([0.75 * np.sin(np.pi * t[on] / 0.1), -0.4 * np.sin(2 * np.pi * t[on] / 0.1)], axis=-1)
    res = simulate_two_link(params, (t, tau), 0.5, 1e-3, elements=4, modes=6, theta0=(0.0, np.pi / 2),
                            energy=True, output_every=10, tol=1e-13)
    assert res.success and res.time[-1] == pytest.approx(0.5), res.message
    free = res.time >= 0.1
    E = (res.channels["kinetic_energy"] + res.channels["potential_energy"])[free]
    assert res.channels["potential_energy"][free].max() > 0.5 * E[0], "the links must bend"
    drift = np.abs(E / E[0] - 1).max()
    assert drift < 1e-6, f"energy drift {drift:.2e} at h = 1e-3 s"


def test_integrator_observed_order_is_four(params):
    """Joint angles of a smooth torque (0.1 s, 2 elements, 2 modes): error against h = 1.25e-4 s, three steps
    halving h from 2e-3 s; observed order within GaussLegendre.order ± 0.3."""
    arm_args = dict(elements=2, modes=2)

    def torque(t):
        return np.array([2.0 * np.sin(5 * t), -1.0 * np.sin(7 * t)]) * min(1.0, t / 0.05) ** 3

    hs = np.array([2e-3, 1e-3, 5e-4])
    ref = simulate_two_link(params, torque, 0.1, 1.25e-4, output_every=16, **arm_args)
    errors = []
    for h in hs:
        r = simulate_two_link(params, torque, 0.1, h, output_every=int(round(2e-3 / h)), **arm_args)
        errors.append(max(np.abs(r.channels[k] - ref.channels[k]).max() for k in ("joint_angle_1", "joint_angle_2")))
    slope = np.polyfit(np.log(hs), np.log(errors), 1)[0]
    assert abs(slope - GaussLegendre.order) < 0.3, f"observed order {slope:.2f}; errors {errors}"


def test_result_channels_units_and_roles(params):
    t, tau = slew_torques(params, 0.02, 1e-3)
    res = simulate_two_link(params, (t, tau), 0.02, 5e-4, elements=2, modes=4, output_every=2)
    assert res.success, res.message
    assert res.time.shape == (21,)
    assert res.units["tip_x"] == "m" and res.units["root_moment_2"] == "N m"
    assert res.roles["joint_torque_1"] == "input" and res.roles["joint_angle_1"] == "output"
    np.testing.assert_allclose(res.channels["joint_torque_2"], tau[:, 1], rtol=0, atol=0)


def test_step_must_divide_the_torque_samples(params):
    t, tau = slew_torques(params, 0.02, 1e-3)
    with pytest.raises(ValueError, match="must divide the sample intervals"):
        simulate_two_link(params, (t, tau), 0.02, 3e-4 * 2 / 2 * 1.5, elements=2, modes=4)
    with pytest.raises(ValueError, match=r"Wrong shape of the torque samples"):
        simulate_two_link(params, (t, tau[:, 0]), 0.02, 1e-3, elements=2, modes=4)


def test_geometry_must_be_known():
    with pytest.raises(ValueError, match="geometry must be one of"):
        Terms("cubic")


# ----------------------------------------------------------------------------- against exudyn


def test_short_slew_agrees_with_exudyn_at_a_coarse_level(params):
    """0.15 s of the slew; ours at 8 elements per link (nodal), exudyn ANCF at 8 and 16 elements, h = 5e-5 s,
    EA = 1e8 N. exudyn's joint angles converge slowly (``shared/notes/exudyn.md`` sec. c): refined from 8 to
    16 elements it comes 7.8x closer to ours (measured 7.7e-4 -> 9.8e-5 rad in θ1, 5.1e-3 -> 4.3e-4 N m in
    the root moment 1, 9.8e-6 -> 3.1e-7 m in tip_x); 16 elements lie within 2e-4 rad, 1e-6 m, 1e-3 N m."""
    pytest.importorskip("exudyn")
    sys.path.insert(0, str(REPO / "benchmarks"))
    import two_link_nonlinear as bench

    t_end = 0.15
    res = simulate_two_link(params, bench.torques("slew"), t_end, 1e-3, elements=8, modes=None)
    errors = {}
    for elements in (8, 16):
        ex = bench.run_exudyn("slew", elements, 5e-5, 1e8, t_end=t_end)
        assert ex["success"], ex["message"]
        errors[elements] = {name: np.abs(res.channels[name] - ex[name]).max() for name in bench.TOLERANCES}
    for name, tol in (("joint_angle_1", 2e-4), ("joint_angle_2", 2e-4), ("tip_x", 1e-6), ("tip_y", 1e-6),
                      ("root_moment_1", 1e-3), ("root_moment_2", 1e-3)):
        assert errors[16][name] < tol, f"{name}: {errors[16][name]:.2e} at 16 elements"
        assert errors[16][name] < errors[8][name] / 3, f"{name}: exudyn does not approach ours: {errors}"


@pytest.mark.slow
def test_study_against_the_converged_exudyn_reference():
    """benchmarks/two_link_nonlinear.py study: the 4 s slew with and without multisine within the issue's
    tolerances (3e-6 rad, 3e-6 m, 3e-4 N m RMS); needs the stored reference (``reference`` command)."""
    sys.path.insert(0, str(REPO / "benchmarks"))
    import two_link_nonlinear as bench

    for case in bench.CASES:
        if not all(bench.reference_path(case, 64, 1.25e-5, EA).exists() for EA in (1e8, 5e7)):
            pytest.skip("run `python benchmarks/two_link_nonlinear.py reference` first")
    for case in bench.CASES:
        errors = bench.errors_against_reference(case)
        for name, tol in bench.TOLERANCES.items():
            assert errors[name] < tol, f"{case} {name}: RMS {errors[name]:.2e} >= {tol:g}"
