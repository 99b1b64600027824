"""The two-link arm of Damaren (1998): matrices from the kinetic energy, modal identities (eqs. 5-7, 12),
Lemma 1 and Lemma 2, Theorem 1 and the pinned-pinned limit, the Model, the model files and `flexsim modes`."""

import json

import numpy as np
import pytest
import scipy.linalg as la

from flexsim.model import kinematics as kin
from flexsim.linear import modal
from flexsim.files import modelfile
from flexsim.simulate import driver as simulate
from flexsim.model.arms import ARMS, two_link
from flexsim.model.arms import link_shapes as shapes
from flexsim.cli.app import main

from conftest import MODELS


def params(mt=1.0, ml=0.1, Jt=0.0, Jr=0.0, mr=0.0, length=0.5, EI=1.0):
    """Table 1 of Damaren (1998) with the tip and rotor values given (both links alike)."""
    out = {}
    for n in (1, 2):
        out.update({f"link{n}.length": length, f"link{n}.mass": ml, f"link{n}.EI": EI, f"tip{n}.mass": mt,
                    f"tip{n}.inertia": Jt, f"rotor{n}.mass": mr, f"rotor{n}.inertia": Jr})
    return out


GENERIC = {**params(Jt=0.003, Jr=0.002, mr=0.4), "link2.length": 0.4, "link2.mass": 0.15, "tip2.mass": 0.6,
           "link2.EI": 0.7}
CASES = [("hermite", 6), ("cantilever", 3), ("linear", 1)]
CASE_IDS = [f"{b}-{n}" for b, n in CASES]


def pinned_pinned_hz(k, p=params()):
    """Uniform pinned-pinned beam: ω_k = (kπ)² sqrt(EI / (ρ ℓ⁴))."""
    rho = p["link1.mass"] / p["link1.length"]
    return (k * np.pi) ** 2 * np.sqrt(p["link1.EI"] / (rho * p["link1.length"] ** 4)) / (2 * np.pi)


# ----------------------------------------------------------------------------- one link


def test_hermite_momentum_coefficients_exact_for_polynomials():
    """u = x² and u = x³ lie in the clamped Hermite space: P = ρ∫u, H = ρ∫xu, ρ∫u², EI∫(u")² exact to round-off."""
    length, mass, EI = 0.7, 0.3, 2.0
    rho = mass / length
    sh = shapes.link_shapes(length, mass, EI, 5, "hermite")
    x = sh.coordinates[1:]
    L = length
    for q, P, H, MM, KK, tip in (
        (np.ravel(np.column_stack([x**2, 2 * x])), L**3 / 3, L**4 / 4, L**5 / 5, 4 * L, (L**2, 2 * L)),
        (np.ravel(np.column_stack([x**3, 3 * x**2])), L**4 / 4, L**5 / 5, L**7 / 7, 12 * L**3, (L**3, 3 * L**2)),
    ):
        np.testing.assert_allclose([sh.P @ q, sh.H @ q, q @ sh.M_ee @ q, q @ sh.K_ee @ q],
                                   [rho * P, rho * H, rho * MM, EI * KK], rtol=1e-13, atol=0)
        np.testing.assert_allclose([sh.Psi @ q, sh.Phi @ q], tip, rtol=1e-15, atol=0)


def test_cantilever_modes_orthonormal():
    """∫ψ_iψ_j = ℓ δ_ij and EI∫ψ_i''ψ_j'' = K_ee by quadrature; β_1ℓ = 1.87510407 (Meirovitch, table 5.1)."""
    length, mass, EI, count = 0.5, 0.1, 1.0, 10
    sh = shapes.link_shapes(length, mass, EI, count, "cantilever")
    roots = shapes.cantilever_roots(count)
    assert roots[0] == pytest.approx(1.87510407, rel=1e-8)
    x, w = shapes._gauss(length, pieces=64)
    psi = np.array([shapes.cantilever_mode(r, length, x) for r in roots])
    d2 = np.array([shapes.cantilever_mode(r, length, x, 2) for r in roots])
    # the stable form keeps full precision up to β_10 ℓ ≈ 29.8 (cosh βℓ ≈ 4e12)
    np.testing.assert_allclose(psi * w @ psi.T / length, np.eye(count), rtol=0, atol=1e-12)
    np.testing.assert_allclose(EI * d2 * w @ d2.T, sh.K_ee, rtol=1e-10, atol=1e-9 * sh.K_ee.max())
    np.testing.assert_allclose(np.abs(sh.Psi), 2.0, rtol=1e-12)
    # closed form ∫xψ dx = 2/β² of the clamped-free modes (integrate x β⁴ψ = x ψ"" by parts, end conditions)
    np.testing.assert_allclose(sh.H / (mass / length), 2 * (length / roots) ** 2, rtol=1e-12)


def test_basis_errors():
    with pytest.raises(ValueError, match="basis must be one of"):
        shapes.link_shapes(0.5, 0.1, 1.0, 2, "chebyshev")
    with pytest.raises(ValueError, match="elements must be 1"):
        shapes.link_shapes(0.5, 0.1, 1.0, 2, "linear")


# ----------------------------------------------------------------------------- matrices


@pytest.mark.parametrize("basis,n", CASES, ids=CASE_IDS)
def test_matrices_from_the_kinetic_energy(basis, n):
    theta = (0.3, 1.1)
    arm = two_link.linearized_matrices(GENERIC, n, theta, basis)
    scale = np.abs(arm.M).max()
    for name, part in arm.M_parts.items():  # R^T B R with B symmetric: symmetric to round-off
        np.testing.assert_allclose(part, part.T, rtol=0, atol=1e-15 * scale, err_msg=name)
    assert np.linalg.eigvalsh(arm.M)[0] > 0
    # the θθ block is the rigid arm's mass matrix (flexsim.model.kinematics), to round-off
    np.testing.assert_allclose(arm.block("theta", "theta"), kin.mass_matrix(arm.props, theta), rtol=1e-14, atol=0)
    # K: rigid modes Q_r = [1 0]^T exactly, K_ee positive definite
    np.testing.assert_array_equal(arm.K[:, :2], 0.0)
    assert np.linalg.eigvalsh(arm.K[2:, 2:])[0] > 0
    # Jacobians: J_θ rigid, J_e = J_tip · (Ψ1, Φ1, Ψ2) (eq. 19, with the sign of the forward map)
    np.testing.assert_allclose(arm.J_theta, kin.jacobian(arm.props, theta), rtol=1e-14, atol=1e-16)
    s1, s2 = arm.shapes
    T = np.zeros((3, arm.n2 - 2))
    T[0, : s1.n], T[1, : s1.n], T[2, s1.n:] = s1.Psi, s1.Phi, s2.Psi
    np.testing.assert_allclose(arm.J_e, kin.tip_jacobian(arm.props, theta) @ T, rtol=1e-14, atol=1e-16)


def test_paper_mass_blocks():
    """Sec. 3: the tip bodies balance (M_θθ J_θ^{-1} J_e = M_θe) when J_t = 0, or for any J_t when Ψ = ℓΦ;
    the links balance when 2P = m_ℓΨ and 3H = m_ℓℓΨ (linear shapes); the rotor blocks are eqs. 31-32."""
    theta = (0.2, 0.9)

    def balance(arm, names):
        Mtt = sum(arm.M_parts[n] for n in names)[:2, :2]
        Mte = sum(arm.M_parts[n] for n in names)[:2, 2:]
        return Mtt @ la.solve(arm.J_theta, arm.J_e) - Mte, np.abs(Mte).max()

    arm = two_link.linearized_matrices({**GENERIC, "tip1.inertia": 0.0, "tip2.inertia": 0.0}, 3, theta, "cantilever")
    r, scale = balance(arm, ("tip1", "tip2"))
    np.testing.assert_allclose(r, 0.0, rtol=0, atol=1e-13 * scale)
    r, scale = balance(two_link.linearized_matrices(GENERIC, 3, theta, "cantilever"), ("tip1", "tip2"))
    assert np.abs(r).max() > 1e-3 * scale  # J_t ≠ 0 with cantilever shapes (Ψ ≠ ℓΦ): no balance
    lin = two_link.linearized_matrices(GENERIC, 1, theta, "linear")
    for names in (("tip1", "tip2"), ("link1", "link2")):
        r, scale = balance(lin, names)
        np.testing.assert_allclose(r, 0.0, rtol=0, atol=1e-13 * scale, err_msg=str(names))
    # eqs. 31-32: rotor blocks, J_θ^{-1} J_e = [[Ψ1/ℓ1, 0], [Φ1 − Ψ1/ℓ1, Ψ2/ℓ2]] at any θ̄
    s1, s2 = arm.shapes
    l1, l2 = arm.props.length
    Jr1, Jr2 = arm.props.rotor_inertia
    mr2 = arm.props.rotor_mass[1]
    rot = (arm.M_parts["rotor1"] + arm.M_parts["rotor2"])[:2]
    eq31 = np.block([[(mr2 * l1 * s1.Psi + Jr2 * s1.Phi + Jr1 * s1.Psi / l1)[None], (Jr2 * s2.Psi / l2)[None]],
                     [(Jr2 * s1.Phi)[None], (Jr2 * s2.Psi / l2)[None]]])
    eq32 = np.block([[(mr2 * l1 * s1.Psi + Jr2 * s1.Phi)[None], np.zeros((1, s2.n))],
                     [(Jr2 * s1.Phi)[None], np.zeros((1, s2.n))]])
    np.testing.assert_allclose(rot[:, :2] @ la.solve(arm.J_theta, arm.J_e), eq31, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(rot[:, 2:], eq32, rtol=1e-13, atol=0)


# ----------------------------------------------------------------------------- modes


@pytest.mark.parametrize("basis,n", CASES[:2], ids=CASE_IDS[:2])
def test_modal_identities(basis, n):
    mq = two_link.modal_quantities(GENERIC, n, (0.3, 1.1), mu=0.8, basis=basis)
    arm = mq.arm
    Q = mq.shapes
    Qr = np.vstack([np.eye(2), np.zeros((arm.n2 - 2, 2))])
    w2 = mq.omega**2
    # eqs. 6-7; eigh's residuals are ~eps·cond: 1e-10 relative to ω_max² covers the 14-coordinate problems
    np.testing.assert_allclose(Q.T @ arm.M @ Q, np.eye(Q.shape[1]), rtol=0, atol=1e-10)
    np.testing.assert_allclose(Q.T @ arm.K @ Q, np.diag(w2), rtol=0, atol=1e-10 * w2.max())
    np.testing.assert_allclose(Q.T @ arm.M @ Qr, 0.0, rtol=0, atol=1e-12 * np.abs(arm.M).max())
    np.testing.assert_array_equal(arm.K @ Qr, 0.0)
    # eq. 5 residual per mode
    for a in range(Q.shape[1]):
        r = arm.K @ Q[:, a] - w2[a] * arm.M @ Q[:, a]
        assert np.linalg.norm(r) <= 1e-9 * w2[a] * np.linalg.norm(arm.M @ Q[:, a])
    # eq. 12 and eq. 33
    np.testing.assert_allclose(mq.b_alpha, arm.J_theta @ mq.theta_alpha, rtol=1e-14, atol=0)
    np.testing.assert_allclose(mq.c_alpha, mq.b_alpha + 0.8 * arm.J_e @ mq.qe_alpha, rtol=1e-13, atol=1e-16)
    np.testing.assert_allclose(mq.J_alpha, np.linalg.norm(mq.rho_alpha, axis=0) / np.linalg.norm(mq.b_alpha, axis=0),
                               rtol=1e-14)
    # the same frequencies from the Model through flexsim.linear.modal (full problem, rigid modes dropped there)
    model = two_link.build(GENERIC, n, (0.3, 1.1), basis)
    omega, _ = modal.natural_frequencies(model)
    np.testing.assert_allclose(omega, mq.omega, rtol=1e-9)


def test_lemma1_identity():
    """ρ_α = J_θ M_θθ^{-1} (M_θθ J_θ^{-1} J_e − M_θe) q_eα for every mode (proof of Lemma 1)."""
    mq = two_link.modal_quantities(GENERIC, 6, (0.3, 1.1))
    Mtt = mq.arm.block("theta", "theta")
    rho = mq.arm.J_theta @ la.solve(Mtt, mq.lemma1_residual @ mq.qe_alpha)
    np.testing.assert_allclose(rho, mq.rho_alpha, rtol=1e-9, atol=1e-12 * np.abs(mq.b_alpha).max())


LEMMA2 = [params(mt=1.0, ml=0.1, Jt=0.001), {**params(mt=0.2, ml=0.5, Jt=0.02, mr=0.7), "link2.length": 0.3,
                                               "link2.mass": 0.05, "tip2.mass": 3.0, "tip1.inertia": 0.0}]


@pytest.mark.parametrize("theta2", [0.2, np.pi / 2, 2.9], ids=["theta2=0.2", "theta2=pi/2", "theta2=2.9"])
@pytest.mark.parametrize("p", LEMMA2, ids=["table1", "unequal"])
def test_lemma2_linear_shapes_tip_is_a_node(p, theta2):
    """Lemma 2: one linear shape per link (rigid links on root springs), J_rn = 0: J_α = 0 for both modes.

    With J_rn = 0 each root spring carries no inertia of its own, so both frequencies are infinite; the
    mode shapes are still defined and their tips are nodes to round-off.
    """
    mq = two_link.modal_quantities(p, 1, (0.4, theta2), basis="linear")
    assert mq.J_alpha.shape == (2,)
    np.testing.assert_allclose(mq.J_alpha, 0.0, rtol=0, atol=1e-13)
    np.testing.assert_allclose(mq.lemma1_residual, 0.0, rtol=0, atol=1e-14 * np.abs(mq.arm.M).max())
    assert np.all(np.isinf(mq.omega))


@pytest.mark.parametrize("theta2", [0.2, np.pi / 2, 2.9], ids=["theta2=0.2", "theta2=pi/2", "theta2=2.9"])
def test_lemma2_rotor_inertia_breaks_the_balance_at_first_order(theta2):
    """Linear shapes with J_r > 0: J_α ∝ J_r (the J_rn Ψ_n/ℓ_n terms of eq. 31 missing from eq. 32).

    Unequal links keep the two modes apart (equal links give nearly double frequencies whose shapes mix)."""
    p = LEMMA2[1]
    J = [two_link.modal_quantities({**p, "rotor1.inertia": jr, "rotor2.inertia": jr}, 1, (0.4, theta2),
                                   basis="linear").J_alpha for jr in (1e-7, 1e-6)]
    assert np.all(J[0] > 0)
    np.testing.assert_allclose(J[1] / J[0], 10.0, rtol=1e-4)  # second-order terms ~J_r relative


def test_theorem1_large_tip_mass():
    """m_t/m_ℓ >= 10, θ̄2 = π/2, J_t = J_r = 0: J_α < 0.01 with two modes per link, and J_α = O(m_ℓ/m_t)."""
    J = {}
    for ratio in (10, 30, 100, 1000):
        J[ratio] = two_link.modal_quantities(params(mt=0.1 * ratio), 2, basis="cantilever").J_alpha
        assert J[ratio].max() < 0.01, (ratio, J[ratio])
        fe = two_link.modal_quantities(params(mt=0.1 * ratio), 16).J_alpha[:4]  # the FE model's lowest four
        assert fe.max() < 0.01, (ratio, fe)
    np.testing.assert_allclose(J[1000] / J[100], 0.1, rtol=0.05)  # O(ε2): ratio of J_α 1/10 within 5 %


def test_pinned_pinned_limit():
    """Refined FE, m_t/m_ℓ growing: modes 1-2 and 3-4 approach 14.05 Hz and 56.20 Hz (paper, sec. 5)."""
    exact = np.array([pinned_pinned_hz(1)] * 2 + [pinned_pinned_hz(2)] * 2)
    np.testing.assert_allclose(exact, [14.05, 14.05, 56.20, 56.20], rtol=5e-4)  # the paper's rounding
    gaps = []
    for ratio in (10, 100, 1000):
        f = two_link.modal_quantities(params(mt=0.1 * ratio), 16).frequencies_hz[:4]
        gaps.append(np.abs(f / exact - 1).max())
    assert gaps[0] > gaps[1] > gaps[2]
    assert gaps[1] < 1.5e-3 and gaps[2] < 2e-4, gaps


def test_hermite_frequencies_converge_at_order_4():
    """Hermite elements: observed order 4 ± 0.1 of the lowest four frequencies (reference: 128 elements,
    whose error is ~(16/128)^4 = 2e-4 of that of the finest mesh; 2 elements are pre-asymptotic for mode 3)."""
    p = params(mt=1.0, Jt=0.001, Jr=0.001)
    ref = two_link.modal_quantities(p, 128).omega[:4]
    meshes = (4, 8, 16)
    err = np.array([np.abs(two_link.modal_quantities(p, n).omega[:4] / ref - 1) for n in meshes])
    h = 0.5 / np.array(meshes)
    for k in range(4):
        slope = np.polyfit(np.log(h), np.log(err[:, k]), 1)[0]
        assert abs(slope - 4) < 0.1, f"mode {k + 1}: observed order {slope:.3f}"
    assert err[-1].max() < 2e-7


def test_singular_configuration():
    mq = two_link.modal_quantities(params(), 4, (0.0, 0.0))
    assert np.all(np.isnan(mq.lemma1_residual)) and np.all(np.isfinite(mq.J_alpha))


# ----------------------------------------------------------------------------- Model


def test_model_contract():
    assert ARMS["two_link"] is two_link
    names = {p.name for p in two_link.PARAMETERS}
    assert names == {f"{g}{n}.{k}" for n in (1, 2) for g, ks in (("link", ("length", "mass", "EI")),
                     ("tip", ("mass", "inertia")), ("rotor", ("mass", "inertia"))) for k in ks}
    model = two_link.build(GENERIC, 4, (0.3, 1.1))
    assert model.m == 0 and model.G.shape == (0, model.n2) and model.inputs == ("joint_torque_1", "joint_torque_2")
    assert {"joint_angle_1", "joint_angle_2", "tip_x", "tip_y", "root_moment_1", "root_moment_2"} <= set(model.channels)
    np.testing.assert_allclose(model.info["tip_position"], kin.forward(model.info["linearized"].props, (0.3, 1.1)))
    assert model.info["configuration"] == (0.3, 1.1)
    assert two_link.build(GENERIC, 2).info["configuration"] == two_link.DEFAULT_CONFIGURATION


def test_root_moments_are_torque_minus_rotor_inertia():
    """With M a + K q = B τ: root_moment_n = τ_n − J_rn ω_n' (ω_1 = θ1', ω_2 = θ1' + θ2' + Φ1 q_e1')."""
    model = two_link.build(GENERIC, 4, (0.3, 1.1))
    arm = model.info["linearized"]
    rng = np.random.default_rng(7)
    q, tau = rng.normal(size=model.n2) * 1e-2, np.array([0.3, -0.2])
    a = la.solve(model.M, model.B @ tau - model.K @ q)
    Jr1, Jr2 = arm.props.rotor_inertia
    omega1 = arm.velocity_rows["frame1"][2] @ a
    omega2 = arm.velocity_rows["frame2"][2] @ a
    for n, expected in ((1, tau[0] - Jr1 * omega1), (2, tau[1] - Jr2 * omega2)):
        ch = model.channels[f"root_moment_{n}"]
        assert ch.q is None and ch.r is None  # no algebraic loop through the input
        assert ch.a @ a == pytest.approx(expected, rel=1e-10, abs=1e-14)


def test_linear_run_keeps_energy():
    """The linear model runs in the Newmark integrator; trapezoidal Newmark keeps the energy of the free arm."""
    model = two_link.build(params(Jt=0.001, Jr=0.001), 4)
    arm = model.info["linearized"]
    q0 = np.zeros(model.n2)
    q0[arm.link_dofs[0][-2]] = 1e-3  # link 1 tip deflected, at rest
    r = simulate.simulate(model, {}, 0.05, 1e-4, q0=q0, keep_states=True)
    assert r.success
    q, v = r.fields["state.q"], r.fields["state.v"]
    E = 0.5 * np.einsum("ti,ij,tj->t", v, model.M, v) + 0.5 * np.einsum("ti,ij,tj->t", q, model.K, q)
    np.testing.assert_allclose(E, E[0], rtol=1e-9)  # round-off of 500 steps with implicit solves


# ----------------------------------------------------------------------------- files and CLI


def test_model_files():
    d = modelfile.load(MODELS / "damaren1998.toml")
    assert d.arm == "two_link"
    assert d.params == params(mt=1.0, ml=0.1, Jt=0.001, Jr=0.001)
    oc = modelfile.load(MODELS / "oakley_cannon.toml")
    assert oc.params["rotor2.mass"] == 1.34 and oc.params["tip2.inertia"] == 0.00077


def test_oakley_cannon_regression():
    """Oakley-Cannon arm without its offsets (not in the paper), θ̄2 = 90°, 10 cantilever modes per link.

    Stored 2026-12-14 as a regression value: nothing exact exists. The paper's model with offsets gives
    3.4, 4.0, 8.9, 12.2 Hz and J_α = 0.010, 0.100, 0.011, 0.016 (docs/two_link.md)."""
    spec = modelfile.load(MODELS / "oakley_cannon.toml")
    mq = two_link.modal_quantities(spec.params, 10, basis="cantilever")
    np.testing.assert_allclose(mq.frequencies_hz[:4], [4.0749, 4.7262, 9.6616, 11.1297], rtol=1e-4)
    np.testing.assert_allclose(mq.J_alpha[:4], [0.007231, 0.080862, 0.003047, 0.029667], rtol=1e-3)


def test_modes_cli_json(capsys):
    path = str(MODELS / "damaren1998.toml")
    assert main(["modes", path, "--config", "theta2=90deg", "--json", "--count", "4"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert {"frequencies_hz", "J_alpha", "elements"} <= set(data)
    mq = two_link.modal_quantities(modelfile.load(path).params, 16)
    np.testing.assert_allclose(data["frequencies_hz"], mq.frequencies_hz[:4], rtol=1e-12)
    np.testing.assert_allclose(data["J_alpha"], mq.J_alpha[:4], rtol=1e-12)
    assert main(["modes", path, "--set", "tip1.inertia=0", "--set", "tip2.inertia=0", "--set", "rotor1.inertia=0",
                 "--set", "rotor2.inertia=0", "--json", "--count", "4", "--elements", "32",
                 "--config", "theta2=1.5707963267948966"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert max(data["J_alpha"]) < 0.01 and data["elements"] == 32
    assert main(["modes", path, "--basis", "linear", "--set", "rotor1.inertia=0", "--set", "rotor2.inertia=0",
                 "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["frequencies_hz"] == [None, None] and max(data["J_alpha"]) < 1e-13


@pytest.mark.parametrize(
    "argv,match",
    [
        (["--config", "theta3=1"], r"--config theta3: unknown configuration key; known: theta1, theta2"),
        (["--config", "theta2=ninety"], r"--config theta2: 'ninety' is not an angle"),
        (["--set", "tip1.inertia=-1"], r"tip1\.inertia: must be >= 0"),
        (["--set", "tip.mass=1"], r"tip\.mass: unknown parameter"),
    ],
    ids=["unknown-key", "bad-angle", "negative-inertia", "unknown-parameter"],
)
def test_modes_cli_errors(capsys, argv, match):
    import re

    assert main(["modes", str(MODELS / "damaren1998.toml"), *argv]) == 2
    err = capsys.readouterr().err
    assert re.search(match, err) and len(err.strip().splitlines()) == 1, err


def test_modes_config_on_single_link(capsys):
    assert main(["modes", str(MODELS / "liu2016.toml"), "--config", "theta2=1"]) == 2
    assert "applies to two_link models" in capsys.readouterr().err


def test_modes_config_overrides_only_the_angles_it_names(tmp_path, capsys):
    """`--config theta2=...` on a model file with [configuration]: theta1 stays the file's (it once fell back to 0)."""
    path = tmp_path / "bent.toml"
    path.write_text((MODELS / "damaren1998.toml").read_text(encoding="utf-8")
                    + "\n[configuration]\ntheta1 = 0.2\ntheta2 = 0.5\n", encoding="utf-8")
    assert main(["modes", str(path), "--elements", "2", "--config", "theta2=1.0", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["configuration_rad"] == {"theta1": 0.2, "theta2": 1.0}


def test_model_file_configuration_and_the_measured_default(tmp_path):
    import numpy as np

    from flexsim.judge import compare as compare_mod
    from flexsim.files import modelfile
    from flexsim.errors import ModelFileError
    from flexsim.simulate.replay import synthesize

    from conftest import MODELS

    text = (MODELS / "damaren1998.toml").read_text().replace("elements = 16", "elements = 4")
    path = tmp_path / "arm.toml"
    path.write_text(text + "\n[configuration]\ntheta1 = 0.3\ntheta2 = 1.2\n")
    spec = modelfile.load(path)
    assert spec.configuration == {"theta1": 0.3, "theta2": 1.2}
    assert tuple(modelfile.build(spec).info["configuration"]) == (0.3, 1.2)
    bad = tmp_path / "bad.toml"
    bad.write_text(text + "\n[configuration]\ntheta3 = 0.3\n")
    with pytest.raises(ModelFileError, match=r"configuration\.theta3: unknown key"):
        modelfile.load(bad)
    # a measurement made about (0.3, 1.2) is compared about its own initial angles by default
    truth = modelfile.build(spec)
    t = np.arange(0.0, 0.5 + 1e-9, 1e-3)
    tau = 1e-3 * np.sin(2 * np.pi * 3.0 * t)
    noise = {"joint_angle_1": 1e-6, "joint_angle_2": 1e-6, "tip_x": 1e-6, "tip_y": 1e-6}
    meas = synthesize(truth, t, {"joint_torque_1": tau, "joint_torque_2": 0.5 * tau}, noise, seed=1)
    plain = modelfile.load(tmp_path / "arm.toml")
    plain = modelfile.ModelSpec(**{**plain.__dict__, "configuration": {}})
    lines = []
    comparison, _ = compare_mod.compare_spec(plain, meas, refine=False, modes=False, progress=lines.append)
    assert any("measured joint angles" in line for line in lines)
    assert all(ch.error_noise < 1.5 for ch in comparison.channels.values())
