"""Two-link kinematics and rigid dynamics: Jacobians against the forward map, the mass matrix against an
independent kinetic-energy integral, the inverse dynamics against the Lagrange equations."""

import numpy as np
import pytest

from flexsim.model import kinematics as kin

PROPS = kin.TwoLinkProperties(
    length=(0.5, 0.4), link_mass=(0.1, 0.2), tip_mass=(1.0, 0.7), tip_inertia=(0.002, 0.003),
    rotor_mass=(0.3, 0.6), rotor_inertia=(0.001, 0.004),
)
RNG = np.random.default_rng(1998)
THETAS = [np.array([0.0, np.pi / 2]), np.array([0.3, 1.1]), np.array([-1.2, -2.5]), RNG.uniform(-3, 3, 2)]
IDS = ["L-shape", "generic", "negative-elbow", "random"]


def central(f, x, h):
    """Central difference of f at x along each coordinate, stacked as the last axis."""
    cols = []
    for i in range(x.size):
        e = np.zeros_like(x)
        e[i] = h
        cols.append((f(x + e) - f(x - e)) / (2 * h))
    return np.stack(cols, axis=-1)


@pytest.mark.parametrize("theta", THETAS, ids=IDS)
def test_jacobians_are_derivatives_of_the_forward_map(theta):
    tip = np.array([0.01, -0.03, 0.02])
    # central differences with h = 1e-6: truncation ~h² = 1e-12, rounding ~eps/h = 2e-10 of |ρ| ~ 1
    rtol = 1e-8
    for t in (None, tip):
        J = kin.jacobian(PROPS, theta, t)
        fd = central(lambda th: kin.forward(PROPS, th, t), theta, 1e-6)
        np.testing.assert_allclose(J, fd, rtol=rtol, atol=rtol)
    Jt = kin.tip_jacobian(PROPS, theta, tip)
    fd = central(lambda p: kin.forward(PROPS, theta, p), tip, 1e-6)
    np.testing.assert_allclose(Jt, fd, rtol=rtol, atol=rtol)


@pytest.mark.parametrize("theta", THETAS, ids=IDS)
def test_jacobian_rate(theta):
    theta_dot = np.array([0.7, -1.3])
    h = 1e-6
    fd = (kin.jacobian(PROPS, theta + h * theta_dot) - kin.jacobian(PROPS, theta - h * theta_dot)) / (2 * h)
    np.testing.assert_allclose(kin.jacobian_rate(PROPS, theta, theta_dot), fd, rtol=1e-8, atol=1e-8)


def test_paper_jacobian_sign_erratum():
    """In the frame F_2 the rigid Jacobian is [[+l1 s2, 0], [l1 c2 + l2, l2]]: eq. 19 prints −l1 s2."""
    theta = np.array([0.4, 1.0])
    a = theta.sum()
    C02 = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    Jhat = C02.T @ kin.jacobian(PROPS, theta)
    l1, l2 = PROPS.length
    s2, c2 = np.sin(theta[1]), np.cos(theta[1])
    np.testing.assert_allclose(Jhat, [[l1 * s2, 0.0], [l1 * c2 + l2, l2]], rtol=1e-14, atol=1e-15)


@pytest.mark.parametrize("elbow", [1, -1], ids=["elbow+", "elbow-"])
def test_inverse_kinematics_round_trip(elbow):
    theta = np.array([[0.3, 1.1], [2.0, 0.2], [-1.0, 2.9]]) * np.array([1, elbow])
    rho = kin.forward(PROPS, theta)
    back = kin.inverse_kinematics(PROPS, rho, elbow)
    np.testing.assert_allclose(kin.forward(PROPS, back), rho, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(back, theta, rtol=1e-10, atol=1e-12)
    with pytest.raises(ValueError, match="out of reach"):
        kin.inverse_kinematics(PROPS, [1.0, 0.0])


def kinetic_energy(props, theta, theta_dot, points=64):
    """½ Σ m v² of the rigid arm by Gauss quadrature over the links, plus the tip bodies and rotors,
    with point velocities from the forward map of points along the links (independent of mass_matrix)."""
    l1, l2 = props.length
    xi, wi = np.polynomial.legendre.leggauss(points)
    T = 0.0
    t1, t2 = theta
    d1, d2 = theta_dot
    w1, w2 = d1, d1 + d2
    for s, w in zip(0.5 * (xi + 1), 0.5 * wi):
        # link 1 point at s l1, link 2 point at s l2: velocities ω × r
        v1 = w1 * s * l1
        p2_rate = np.array([-l1 * np.sin(t1) * d1, l1 * np.cos(t1) * d1]) \
            + w2 * s * l2 * np.array([-np.sin(t1 + t2), np.cos(t1 + t2)])
        T += 0.5 * w * (props.link_mass[0] * v1**2 + props.link_mass[1] * p2_rate @ p2_rate)
    joint2_rate = l1 * d1
    tip_rate = kin.jacobian(props, theta) @ theta_dot
    T += 0.5 * (props.tip_mass[0] + props.rotor_mass[1]) * joint2_rate**2
    T += 0.5 * props.tip_mass[1] * tip_rate @ tip_rate
    T += 0.5 * (props.tip_inertia[0] + props.rotor_inertia[0]) * w1**2
    T += 0.5 * (props.tip_inertia[1] + props.rotor_inertia[1]) * w2**2
    return T


@pytest.mark.parametrize("theta", THETAS, ids=IDS)
def test_mass_matrix_from_the_kinetic_energy(theta):
    M = kin.mass_matrix(PROPS, theta)
    np.testing.assert_array_equal(M, M.T)
    assert np.all(np.linalg.eigvalsh(M) > 0)
    for theta_dot in (np.array([1.0, 0.0]), np.array([0.0, 1.0]), np.array([0.6, -1.7])):
        # Gauss quadrature of a quadratic integrand is exact: agreement to round-off
        np.testing.assert_allclose(0.5 * theta_dot @ M @ theta_dot, kinetic_energy(PROPS, theta, theta_dot),
                                   rtol=1e-13, atol=0)


@pytest.mark.parametrize("theta", THETAS, ids=IDS)
def test_inverse_dynamics_solves_the_lagrange_equations(theta):
    """h_i = Σ_jk (∂M_ij/∂θ_k − ½ ∂M_jk/∂θ_i) θ'_j θ'_k with ∂M/∂θ by central differences."""
    theta_dot = np.array([0.8, -1.4])
    theta_ddot = np.array([-0.5, 2.0])
    dM = central(lambda th: kin.mass_matrix(PROPS, th), theta, 1e-6)  # dM[i, j, k] = ∂M_ij/∂θ_k
    h = np.einsum("ijk,j,k->i", dM, theta_dot, theta_dot) - 0.5 * np.einsum("jki,j,k->i", dM, theta_dot, theta_dot)
    tau = kin.mass_matrix(PROPS, theta) @ theta_ddot + h
    # differences with h = 1e-6: rounding ~eps/h relative to |M| ~ 1
    np.testing.assert_allclose(kin.inverse_dynamics(PROPS, theta, theta_dot, theta_ddot), tau, rtol=1e-8, atol=1e-9)


def test_power_balance_along_a_trajectory():
    """θ'·τ_inv = d/dt (½ θ'ᵀ M θ') along θ(t) of Damaren (1998), sec. 5 (θ_d = π/2, T = 5 s)."""
    T_end, th_d = 5.0, np.pi / 2
    t = np.linspace(0.2, 4.8, 9)
    s = th_d * (t / T_end - np.sin(2 * np.pi * t / T_end) / (2 * np.pi))
    sd = th_d * (1 - np.cos(2 * np.pi * t / T_end)) / T_end
    sdd = th_d * 2 * np.pi * np.sin(2 * np.pi * t / T_end) / T_end**2
    theta, theta_dot, theta_ddot = (np.stack([x, x], axis=-1) for x in (s, sd, sdd))
    tau = kin.inverse_dynamics(PROPS, theta, theta_dot, theta_ddot)
    assert tau.shape == (t.size, 2)

    def energy(tt):
        ss = th_d * (tt / T_end - np.sin(2 * np.pi * tt / T_end) / (2 * np.pi))
        dd = th_d * (1 - np.cos(2 * np.pi * tt / T_end)) / T_end
        th, thd = np.stack([ss, ss], -1), np.stack([dd, dd], -1)
        return 0.5 * np.einsum("...i,...ij,...j->...", thd, kin.mass_matrix(PROPS, th), thd)

    h = 1e-5
    dE = (energy(t + h) - energy(t - h)) / (2 * h)
    np.testing.assert_allclose(np.einsum("...i,...i->...", theta_dot, tau), dE, rtol=1e-7, atol=1e-10)


def test_from_params_and_shapes():
    params = {f"link{n}.{k}": v for n in (1, 2) for k, v in (("length", 0.5), ("mass", 0.1))}
    props = kin.TwoLinkProperties.from_params(params)
    assert props.length == (0.5, 0.5) and props.tip_mass == (0.0, 0.0)
    with pytest.raises(KeyError, match="link2.mass"):
        kin.TwoLinkProperties.from_params({k: v for k, v in params.items() if k != "link2.mass"})
    with pytest.raises(ValueError, match=r"Wrong shape of theta: \(3,\)"):
        kin.forward(props, [0.0, 1.0, 2.0])
    np.testing.assert_allclose(kin.forward(props, [0.0, np.pi / 2]), [0.5, 0.5], rtol=1e-15, atol=1e-16)
    assert kin.mass_matrix(props, np.zeros((5, 2))).shape == (5, 2, 2)
