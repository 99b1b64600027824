"""Exact solution of Liu (2016): roots against the paper's tables, transfer-function identities,
open- and closed-loop responses against statics, identities and an independent Bromwich inversion."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from flexsim.exact import LIU2016_GAINS, LIU2016_LAMBDA_D, ConstrainedArmParameters, G_f_u, G_lambda_tau, G_lambda_u, G_root_moment_tau, G_tau_u, G_theta_tau, G_theta_u, T_parallel, alpha_roots, beta_roots, closed_loop_poles, closed_loop_response, delta_roots, natural_frequencies, open_loop_residues, open_loop_response, p_roots, passivity_limit_k, theta_roots, z_roots
from flexsim.exact.liu2016 import functions
from flexsim.exact.liu2016.closed_loop import _chi, _count_zeros

PI = math.pi
NOMINAL = ConstrainedArmParameters.nominal()
K, KP, KD = LIU2016_GAINS["k"], LIU2016_GAINS["kp"], LIU2016_GAINS["kd"]
CHANNELS = ("hub_angle", "contact_force", "root_moment")


def raised_cosine(t):
    """The ramp of the brief: 0.9 (1 − cos(π t/0.5))/2 for t < 0.5 s, then 0.9 N m."""
    t = np.asarray(t, dtype=float)
    return np.where(t < 0.5, 0.45 * (1.0 - np.cos(PI * np.clip(t, 0.0, 0.5) / 0.5)), 0.9)


def max_rel(a, b):
    """max |a − b| / max |b|: errors relative to the signal's peak."""
    return float(np.abs(np.asarray(a) - np.asarray(b)).max() / np.abs(np.asarray(b)).max())


# --------------------------------------------------------------------------- roots: printed values

# Table 1 and Appendix of Liu (2016): the square roots of the printed ω's, three decimals.
PRINTED = {
    "alpha (Table 1, k = 0.7)": (lambda n: alpha_roots(0.7, n), [2.847, 4.082, 8.145, 10.777, 14.301, 17.142]),
    "beta (Table 1, A3)": (beta_roots, [3.927, 7.069, 10.210, 13.352, 16.493, 19.635]),
    "delta (Table 1)": (delta_roots, [4.900, 7.725, 11.086, 14.066, 17.336, 20.371]),
    "theta (Table 1, nominal eps)": (
        lambda n: theta_roots(NOMINAL.eps, n),
        [2.686, 4.410, 7.156, 10.238, 13.364, 16.500],
    ),
    "theta (Table 1, printed eps 3.387e-2)": (
        lambda n: theta_roots(3.387e-2, n),
        [2.686, 4.410, 7.156, 10.238, 13.364, 16.500],
    ),
    "z (A1, a_n)": (z_roots, [2.365, 5.498, 8.639, 11.781, 14.923, 18.064]),
    "p (A4)": (p_roots, [1.875, 4.694, 7.855, 10.996, 14.137, 17.279]),
}


@pytest.mark.parametrize("name", list(PRINTED), ids=list(PRINTED))
def test_roots_match_the_printed_three_decimals(name):
    # every printed value is the computed root rounded to 3 decimals (no typo found);
    # the roots are accurate to ~1e-15 relative, so rounding is the only difference
    solver, printed = PRINTED[name]
    computed = solver(len(printed))
    assert [round(float(x), 3) for x in computed] == printed


def test_passivity_limit_is_the_printed_0730():
    # section 6: s G_fu is passive for k < 0.730, where ω_α2 meets ω_β1
    k_star = passivity_limit_k()
    assert round(k_star, 3) == 0.730
    c1 = beta_roots(1)[0]
    below, above = alpha_roots(k_star - 1e-3, 2), alpha_roots(k_star + 1e-3, 2)
    assert below[0] < c1 < below[1]  # interlacing ω_α1 < ω_β1 < ω_α2
    assert above[1] < c1  # broken: both zeros below the first pole


# --------------------------------------------------------------------------- roots: asymptotics, many roots

N_MANY = 60
n_all = np.arange(1, N_MANY + 1)


@pytest.mark.parametrize(
    "name, roots, b0, first_term, third_coefficient",
    [
        # Table 1, ω_αn: (n − ½)π ± 7/(3(n − ½)π); next term (−c² ± c³/6)/b0³, c = 7/3 (docs/exact.md)
        (
            "alpha",
            alpha_roots(0.7, N_MANY),
            (n_all - 0.5) * PI,
            (-1.0) ** (n_all + 1) * (7 / 3),
            -((7 / 3) ** 2) + (-1.0) ** (n_all + 1) * (7 / 3) ** 3 / 6,
        ),
        # Table 1, ω_δn: (n + ½)π ∓ 1/((n + ½)π); next term (−1 − (−1)^n/6)/b0³
        ("delta", delta_roots(N_MANY), (n_all + 0.5) * PI, -((-1.0) ** n_all), -1.0 - (-1.0) ** n_all / 6),
        # Table 1, ω_θn: (n − ¾)π + 29.5/((n − ¾)π)³; the printed 29.5 is 1/ε rounded, whence
        # (1/ε − 29.5)/b0³, and the next term 1/(ε² b0⁶) (docs/exact.md)
        (
            "theta",
            theta_roots(NOMINAL.eps, N_MANY),
            (n_all - 0.75) * PI,
            None,
            1.0 / NOMINAL.eps - 29.5 + 1.0 / (NOMINAL.eps**2 * ((n_all - 0.75) * PI) ** 3),
        ),
    ],
    ids=["alpha", "delta", "theta"],
)
def test_table1_asymptotic_forms_hold_with_their_next_term(name, roots, b0, first_term, third_coefficient):
    if name == "theta":
        asymptotic = b0 + 29.5 / b0**3
    else:
        asymptotic = b0 + first_term / b0
    n = slice(29, None)  # n >= 30
    observed = (roots - asymptotic)[n] * b0[n] ** 3
    expected = np.broadcast_to(third_coefficient, b0.shape)[n]
    # the remainder is O(b0^-2) relative to the b0^-3 term (alpha, delta: < 1e-3 for n >= 30),
    # resp. 3/(ε² b0⁷) against 0.0245/b0³ (theta: < 2e-3 for n >= 30); 2 % covers both
    np.testing.assert_allclose(observed, expected, rtol=2e-2, atol=0)


@pytest.mark.parametrize(
    "roots, asymptotic",
    [(beta_roots(N_MANY), (n_all + 0.25) * PI), (z_roots(N_MANY), (n_all - 0.25) * PI), (p_roots(N_MANY), (n_all - 0.5) * PI)],
    ids=["beta (A3)", "z (A1)", "p (A4)"],
)
def test_appendix_asymptotics_are_exponentially_close(roots, asymptotic):
    # the corrections are ~2 e^{-2 c_n} (A1, A3) and ~2 e^{-b_n} (A4): below round-off for n >= 20;
    # the appendix says three decimals from n >= 5, which holds for these three
    np.testing.assert_allclose(roots[19:], asymptotic[19:], rtol=4e-16, atol=0)
    assert [round(x, 3) for x in roots[4:10]] == [round(x, 3) for x in asymptotic[4:10]]


def test_many_roots_interlace_and_solve_their_equations():
    # interlacing (section 6, A2/A3): ω_α1 < ω_β1 < ω_α2 < ...; c_{n-1} < β_θn < nπ
    al, c, th = alpha_roots(0.7, N_MANY + 1), beta_roots(N_MANY), theta_roots(NOMINAL.eps, N_MANY)
    assert np.all(al[:-1] < c) and np.all(c < al[1:])
    assert np.all(np.concatenate([[0.0], c[:-1]]) < th) and np.all(th < n_all * PI)
    assert np.all(np.diff(delta_roots(N_MANY)) > 0) and np.all(np.diff(z_roots(N_MANY)) > 0)
    # residuals of the equations divided by cosh b (their natural scale): a root error of
    # 4 eps relative moves them by ~4 eps * b * |g'| ~ 1e-13 at b ~ 190 (alpha: times (1-k) b)
    b = al[:N_MANY]
    g = 0.7 * (np.sin(b) / np.cosh(b) + np.tanh(b)) + 0.3 * b * (1 / np.cosh(b) + np.cos(b))
    assert np.abs(g).max() < 1e-10
    assert np.abs(np.tanh(c) - np.tan(c)).max() < 1e-12


@pytest.mark.skipif(np.finfo(np.longdouble).eps > 1e-18, reason="needs an extended-precision long double")
def test_roots_are_accurate_to_an_ulp_in_extended_precision():
    # one Newton step of each unscaled equation in 80-bit arithmetic estimates the error of
    # the double-precision root: measured <= 2.2e-16 relative (one ulp) for n <= 60
    L = np.longdouble
    eps, k = L(NOMINAL.eps), L(0.7)

    def newton_error(roots, g, dg):
        b = np.asarray(roots, dtype=L)
        return float(np.abs(g(b) / dg(b) / b).max())

    cases = [
        (alpha_roots(0.7, N_MANY),
         lambda b: k * (np.sin(b) + np.sinh(b)) + (1 - k) * b * (1 + np.cosh(b) * np.cos(b)),
         lambda b: k * (np.cos(b) + np.cosh(b)) + (1 - k) * (1 + np.cosh(b) * np.cos(b))
         + (1 - k) * b * (np.sinh(b) * np.cos(b) - np.cosh(b) * np.sin(b))),
        (theta_roots(NOMINAL.eps, N_MANY),
         lambda b: 2 * np.sinh(b) * np.sin(b) - eps * b**3 * (np.cosh(b) * np.sin(b) - np.sinh(b) * np.cos(b)),
         lambda b: 2 * (np.cosh(b) * np.sin(b) + np.sinh(b) * np.cos(b))
         - 3 * eps * b**2 * (np.cosh(b) * np.sin(b) - np.sinh(b) * np.cos(b)) - 2 * eps * b**3 * np.sinh(b) * np.sin(b)),
        (delta_roots(N_MANY),
         lambda b: b * (1 + np.cosh(b) * np.cos(b)) - (np.sin(b) + np.sinh(b)),
         lambda b: (1 + np.cosh(b) * np.cos(b)) + b * (np.sinh(b) * np.cos(b) - np.cosh(b) * np.sin(b))
         - (np.cos(b) + np.cosh(b))),
        (beta_roots(N_MANY), lambda c: np.tanh(c) * np.cos(c) - np.sin(c),
         lambda c: np.cos(c) / np.cosh(c) ** 2 - np.tanh(c) * np.sin(c) - np.cos(c)),
    ]
    for roots, g, dg in cases:
        assert newton_error(roots, g, dg) < 4.5e-16  # two ulps


def test_alpha_at_k0_are_the_clamped_free_roots():
    # k = 0: the numerator of eq. 34 is β (1 + cosh β cos β) (A4); round-off level
    np.testing.assert_allclose(alpha_roots(0.0, 50), p_roots(50), rtol=1e-15, atol=0)


def test_theta_roots_tend_to_their_limits_in_eps():
    # hub clamped (eps -> inf): β_1 -> (3/ε)^(1/4) (hub on the root stiffness 3EI/ℓ), β_{n+1} -> c_n;
    # hub free (eps -> 0): β_n -> nπ. Tolerances: first-order perturbations in 1/ε, resp. ε
    big, small = 1e8, 1e-8
    r = theta_roots(big, 4)
    assert r[0] == pytest.approx((3 / big) ** 0.25, rel=1e-3)
    np.testing.assert_allclose(r[1:], beta_roots(3), rtol=1e-6, atol=0)
    np.testing.assert_allclose(theta_roots(small, 4), PI * np.arange(1, 5), rtol=1e-6, atol=0)


def test_root_arguments_are_checked():
    with pytest.raises(ValueError, match="count must be a non-negative integer"):
        beta_roots(-1)
    with pytest.raises(ValueError, match="k must satisfy 0 <= k < 1"):
        alpha_roots(1.0, 3)
    with pytest.raises(ValueError, match="eps must be a finite number > 0"):
        theta_roots(0.0, 3)
    assert theta_roots(0.1, 0).shape == (0,)


# --------------------------------------------------------------------------- parameters, frequencies


def test_nominal_parameters_and_derived_scales():
    p = NOMINAL
    assert (p.length, p.mass_per_length, p.hub_inertia) == (0.9, 0.405, 0.01)
    assert p.EI == pytest.approx(2.9046, rel=1e-15)  # 2.06e11 * 1.41e-11, round-off
    assert round(p.eps, 6) == 0.033870  # printed 3.387e-2
    assert p.time_scale == pytest.approx(math.sqrt(0.405 * 0.9**4 / 2.9046), rel=1e-15)
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.length = 1.0  # type: ignore[misc]
    with pytest.raises(ValueError, match="EI must be finite and > 0"):
        dataclasses.replace(p, EI=-1.0)
    with pytest.raises(ValueError, match="length must be a number"):
        ConstrainedArmParameters("0.9", 0.405, 2.9, 0.01)  # type: ignore[arg-type]


def test_natural_frequencies_nominal():
    f = natural_frequencies(NOMINAL, 5) / (2 * PI)
    # β_1 = 2.686 (Table 1) gives 3.795 Hz; printed to 3 decimals, compared by rounding
    assert [round(float(x), 3) for x in f] == [3.795, 10.234, 26.946, 55.159, 93.982]


# --------------------------------------------------------------------------- transfer functions

S_TEST = np.array([1e-9, 0.3 + 2.0j, -4.0 + 1.0j, 50.0j, 120.0 + 300.0j, -2e3 + 5e3j, 1e5j, 3e6 - 1e6j])


def test_static_gains():
    # statics (eq. 20): λ = τ/ℓ, θ = τℓ/(3EI), root moment = τ; at s = 0 the series is used,
    # exact to round-off
    p = NOMINAL
    for s in (0.0, 1e-9, 1e-7j):  # G(s) − G(0) = O(ŝ²) < 1e-15 here
        assert G_lambda_tau(p, s) == pytest.approx(1 / p.length, rel=1e-12)
        assert G_theta_tau(p, s) == pytest.approx(p.length / (3 * p.EI), rel=1e-12)
        assert G_root_moment_tau(p, s) == pytest.approx(1.0, rel=1e-12)
    assert T_parallel(p, 0.0, K) == pytest.approx(11 * (1 - K) / (40 * p.length * p.eps), rel=1e-14)


def test_transfer_function_identities():
    p = NOMINAL
    s = S_TEST
    # G_λτ = G_λu/G_τu, G_θτ = G_θu/G_τu (eqs. 29, 39-41); G_Mτ = 1 − I_h s² G_θτ (eq. 7);
    # T = G_fu − G_λu (eq. 37): identities, so round-off (1e-12 for a few operations)
    np.testing.assert_allclose(G_lambda_tau(p, s), G_lambda_u(p, s) / G_tau_u(p, s), rtol=1e-12, atol=0)
    np.testing.assert_allclose(G_theta_tau(p, s), G_theta_u(p, s) / G_tau_u(p, s), rtol=1e-12, atol=0)
    # 1 − I_h s² G_θτ cancels where G_Mτ is small (|s| large: 1e-11): absolute round-off ~1e-16
    np.testing.assert_allclose(
        G_root_moment_tau(p, s), 1 - p.hub_inertia * s**2 * G_theta_tau(p, s), rtol=1e-10, atol=1e-15
    )
    # G_fu and G_λu are both ~3/(ℓε ŝ²) at small |s| and T is their difference: at s = 1e-9
    # rad/s it would lose 17 digits, so that point is left out
    s_t = s[1:]
    np.testing.assert_allclose(T_parallel(p, s_t, K), G_f_u(p, s_t, K) - G_lambda_u(p, s_t), rtol=1e-12, atol=0)


def printed_forms(p, s, k):
    """Eqs. 29, 34, 37 (first form), 39, 41 evaluated as printed, with numpy's sinh/cosh."""
    shat = p.time_scale * s
    beta = np.sqrt(1j * shat)
    sb, cb, shb, chb = np.sin(beta), np.cos(beta), np.sinh(beta), np.cosh(beta)
    l, e = p.length, p.eps
    den29 = 2 * shb * sb - e * beta**3 * (chb * sb - shb * cb)
    kk = cb * shb - chb * sb
    return {
        "G_lambda_tau": beta / l * (shb + sb) / den29,
        "G_f_u": (k * (sb + shb) + (1 - k) * beta * (1 + chb * cb)) / (l * e * beta**2 * kk),
        "T_parallel": (1 - k) * (beta * (1 + chb * cb) - (sb + shb)) / (l * e * beta**2 * kk),
        "G_lambda_u": (shb + sb) / (l * e * beta**2 * kk),
        "G_tau_u": den29 / (e * beta**3 * kk),
    }


def test_agrees_with_the_printed_closed_forms_where_those_are_well_conditioned():
    # 1.5 < |β| < 12: no overflow and little cancellation in the printed forms; the
    # printed forms lose ~|β|^3 eps to cancellation near the low end (1e-12 covers it)
    p = NOMINAL
    beta = np.array([1.6, 3.0 + 0.5j, 5.0j, 7.0 + 7.0j, 11.0, 2.0 - 9.0j])
    s = -1j * beta**2 / p.time_scale  # β² = j ŝ
    ref = printed_forms(p, s, K)
    for name, fn in [("G_lambda_tau", G_lambda_tau), ("G_lambda_u", G_lambda_u), ("G_tau_u", G_tau_u)]:
        np.testing.assert_allclose(fn(p, s), ref[name], rtol=1e-12, atol=0, err_msg=name)
    np.testing.assert_allclose(G_f_u(p, s, K), ref["G_f_u"], rtol=1e-12, atol=0)
    np.testing.assert_allclose(T_parallel(p, s, K), ref["T_parallel"], rtol=1e-11, atol=0)


def test_series_and_closed_forms_join_continuously(monkeypatch):
    # at |β| = 1.5 the kernel switches from the Taylor series to the exponentials: forcing
    # one or the other at the same points gives the same P, Q, Z, R, Δ and z-derivatives
    # (measured 1e-15 for the values, 1e-14 for the z-derivatives, whose closed forms cancel
    # ~30-fold at |β| = 1.5; allowed 1e-14 and 5e-14)
    beta = 1.5 * np.exp(1j * np.linspace(0, 2 * PI, 17))
    shat = -1j * beta**2
    monkeypatch.setattr(functions, "_SERIES_RADIUS", 10.0)
    series = functions._beam(shat, derivatives=True)
    monkeypatch.setattr(functions, "_SERIES_RADIUS", 0.0)
    closed = functions._beam(shat, derivatives=True)
    scale = np.exp(closed["mu"])
    for name in ("P", "Q", "Z", "R", "Dl", "P_z", "Q_z", "Z_z", "R_z"):
        tol = 5e-14 if name.endswith("_z") else 1e-14
        np.testing.assert_allclose(closed[name] * scale, series[name], rtol=tol, atol=0, err_msg=name)


def test_even_in_s_conjugate_symmetric_finite_at_large_s():
    p = NOMINAL
    s = S_TEST
    for G in (G_lambda_tau, G_theta_tau, G_root_moment_tau, G_lambda_u, G_tau_u):
        # functions of s² with real coefficients: round-off level
        np.testing.assert_allclose(G(p, -s), G(p, s), rtol=1e-13, atol=0)
        np.testing.assert_allclose(G(p, np.conj(s)), np.conj(G(p, s)), rtol=1e-13, atol=0)
    huge = np.array([1e8j, 1e10 * (1 + 1j), -1e12, 1e12j])  # cosh would overflow at |β| > 710
    for G in (G_lambda_tau, G_theta_tau, G_root_moment_tau):
        assert np.all(np.isfinite(G(p, huge)))
    # |G_λτ| ~ 2/(ε ℓ β²) on the imaginary axis away from poles: decays
    assert abs(G_lambda_tau(p, 1e8j)) < 1e-3 / p.length


def test_product_forms_with_the_computed_roots():
    # eqs. 30, 32, 36, 37 (corrected), 39, 41 truncated at N = 3000 factors at ŝ = 1.3 + 2j: the
    # tail Σ_{n>N} |ŝ|²/ω_n² ≈ |ŝ|²/(3π⁴N³) ≈ 7e-13 per product (rtol 1e-9 keeps a margin)
    p = NOMINAL
    shat = 1.3 + 2.0j
    s = shat / p.time_scale
    n = 3000
    prod = lambda w, sign=+1: np.prod(1 + sign * shat**2 / w**2)  # noqa: E731
    w_a, w_b, w_d = alpha_roots(K, n) ** 2, beta_roots(n) ** 2, delta_roots(n) ** 2
    w_z, w_th = 2 * z_roots(n) ** 2, theta_roots(p.eps, n + 1) ** 2
    w_pp = (PI * np.arange(1, n + 1)) ** 2
    l, e = p.length, p.eps
    eq30 = prod(w_z, -1) / (l * (prod(w_pp) + e * shat**2 / 3 * prod(w_b)))
    eq32 = prod(w_z, -1) / (l * prod(w_th))
    eq36 = 3 / (l * e) * prod(w_a) / (shat**2 * prod(w_b))
    eq37 = 11 * (1 - K) / (40 * l * e) * prod(w_d) / prod(w_b)
    eq39 = 3 / (l * e) * prod(w_z, -1) / (shat**2 * prod(w_b))
    eq41 = 3 / (e * shat**2) * prod(w_th) / prod(w_b)
    assert eq30 == pytest.approx(G_lambda_tau(p, s), rel=1e-9)
    assert eq32 == pytest.approx(G_lambda_tau(p, s), rel=1e-9)
    assert eq36 == pytest.approx(G_f_u(p, s, K), rel=1e-9)
    assert eq37 == pytest.approx(T_parallel(p, s, K), rel=1e-9)
    assert eq39 == pytest.approx(G_lambda_u(p, s), rel=1e-9)
    assert eq41 == pytest.approx(G_tau_u(p, s), rel=1e-9)
    # eq. 37 as printed (ω_δn above and below) is the constant 11(1 − k)/(40ℓε), without the
    # poles of T at ±jω_βn that its first form (and G_fu − G_λu) has: an erratum
    near_pole = 1j * w_b[0] * (1 + 1e-6) / p.time_scale
    assert abs(T_parallel(p, near_pole, K)) > 1e4 * 11 * (1 - K) / (40 * l * e)


def test_poles_and_residues():
    p = NOMINAL
    res = open_loop_residues(p, 2000)
    omega = res["omega"]
    np.testing.assert_allclose(omega, natural_frequencies(p, 2000), rtol=1e-15, atol=0)  # same roots
    # near the pole, f(δ) = (s² + ω_n²) G(s) at s = jω_n (1 + δ) is c_n + a δ + b δ² + ...: the
    # mean over ±δ is even in δ and (4 f(δ) − f(2δ))/3 leaves O(δ⁴); with δ = 3e-5 the remaining
    # error is the cancellation in s² + ω_n², eps/δ ~ 1e-11 (measured <= 2e-10)
    def near(G, w, d):
        s = 1j * w * (1 + np.array([d, -d]))
        return np.mean((s**2 + w**2) * G(p, s))

    for n in (0, 1, 5, 30):
        for name, G in (("contact_force", G_lambda_tau), ("hub_angle", G_theta_tau), ("root_moment", G_root_moment_tau)):
            c = (4 * near(G, omega[n], 3e-5) - near(G, omega[n], 6e-5)) / 3
            assert c == pytest.approx(res[name][n], rel=1e-9), (name, n)
    # Mittag-Leffler at s = 0: Σ c_n/ω_n² = G(0); tails ~N^-2 (contact force, c_n ∝ n), faster for the others
    for name, tol in (("contact_force", 1e-9), ("hub_angle", 1e-15), ("root_moment", 1e-10)):
        assert np.sum(res[name] / omega**2) == pytest.approx(res["static"][name], rel=tol), name
    # root moment = τ − I_h θ'': c^M_n = I_h ω_n² c^θ_n (round-off)
    np.testing.assert_allclose(res["root_moment"], p.hub_inertia * omega**2 * res["hub_angle"], rtol=1e-12, atol=0)


# --------------------------------------------------------------------------- open-loop responses


def test_statics_at_the_end_of_a_slow_ramp():
    # septic smoothstep 0 -> 0.9 N m over 10 s: derivatives up to the third vanish at both ends,
    # so the free vibration left is ~c_1 Δτ''''/ω_1^6 ≈ 3e-7 of the static value (docs/exact.md)
    p = NOMINAL

    def ramp(t):
        x = np.clip(np.asarray(t) / 10.0, 0.0, 1.0)
        return 0.9 * x**4 * (35 - 84 * x + 70 * x**2 - 20 * x**3)

    t = np.linspace(10.0, 12.0, 201)
    r = open_loop_response(p, ramp, t)
    np.testing.assert_allclose(r["hub_angle"], 0.9 * p.length / (3 * p.EI), rtol=2e-6, atol=0)
    np.testing.assert_allclose(r["contact_force"], 0.9 / p.length, rtol=2e-6, atol=0)
    np.testing.assert_allclose(r["root_moment"], 0.9, rtol=2e-6, atol=0)
    np.testing.assert_allclose(r["hub_torque"], 0.9, rtol=1e-15, atol=0)  # the held value, round-off


@pytest.fixture(scope="module")
def raised_cosine_runs():
    # the ramp as 20001 samples (first-order hold, kink at 0.5 s a sample): its response is exact
    # for every number of modes, so the runs differ by the mode truncation only (the callable path
    # would leave out the modes its hold grid does not resolve)
    t = np.linspace(0.0, 2.0, 401)
    ts = np.linspace(0.0, 2.0, 20001)
    return t, {m: open_loop_response(NOMINAL, (ts, raised_cosine(ts)), t, modes=m) for m in (25, 50, 100)}


def test_raised_cosine_ramp_converges_in_modes(raised_cosine_runs):
    # brief: converged to 1e-8 of the peak in the number of modes (measured, contact force:
    # 3e-11 from 25 to 100 modes, 5e-12 from 50 to 100; the others faster)
    t, runs = raised_cosine_runs
    for name in CHANNELS:
        assert max_rel(runs[50][name], runs[100][name]) < 1e-8, name
        assert max_rel(runs[25][name], runs[100][name]) < 1e-8, name
    # the callable path agrees with the 20001 samples to their hold error, h² τ''/12 = 1.5e-8 of
    # τ, passed through the dynamics (measured 3e-8 to 8e-8 of the peaks)
    callable_run = open_loop_response(NOMINAL, raised_cosine, t, modes=100)
    for name in CHANNELS:
        assert max_rel(callable_run[name], runs[100][name]) < 3e-7, name
    # the response is that of the ramp: peak overshoot of λ above its static 1/ℓ value (not
    # a regression value: a sanity bound, the undamped arm must overshoot)
    assert runs[100]["contact_force"].max() > 0.9 / NOMINAL.length


def test_hub_equation_holds_in_the_time_domain():
    # eq. 7: I_h θ'' = τ − root moment, θ'' by central second differences; their error is
    # h²/12 θ'''' (observed O(h²): 6e-6 at h = 3e-4, 4e-7 at 1e-4), far above round-off
    p = NOMINAL
    errors = []
    for h in (2e-4, 1e-4):
        t = np.concatenate([0.1 + h * np.arange(300), 1.0 + h * np.arange(300)])
        r = open_loop_response(p, raised_cosine, t, modes=30)  # θ: modes^-11, converged
        lhs, rhs = [], []
        for part in (slice(0, 300), slice(300, 600)):
            th = r["hub_angle"][part]
            lhs.append(p.hub_inertia * (th[2:] - 2 * th[1:-1] + th[:-2]) / h**2)
            rhs.append((r["hub_torque"] - r["root_moment"])[part][1:-1])
        errors.append(max_rel(np.concatenate(lhs), np.concatenate(rhs)))
    assert errors[1] < 2e-6
    assert 3.0 < errors[0] / errors[1] < 5.0  # second order: ratio 4


def test_samples_and_callable_agree_on_a_piecewise_linear_torque():
    # the callable path holds the output times as grid nodes, so a piecewise-linear torque
    # with its kinks at output times is exact on every level: both paths agree to round-off
    p = NOMINAL
    ts, vs = np.array([0.0, 0.3, 0.8, 2.0]), np.array([0.0, 0.9, 0.5, 0.5])
    t = np.linspace(0.0, 2.5, 251)  # holds 0.3, 0.8 and 2.0
    # (10 modes: a kinked callable brings every mode in as the grid resolves it, ~N^-4: costly)
    a = open_loop_response(p, (ts, vs), t, modes=10)
    b = open_loop_response(p, lambda x: np.interp(x, ts, vs), t, modes=10)
    for name in CHANNELS:
        assert max_rel(a[name], b[name]) < 1e-12, name
    # time shift: samples starting at 1 s give the same response 1 s later
    c = open_loop_response(p, (ts + 1.0, vs), t + 1.0, modes=10)
    for name in CHANNELS:
        assert max_rel(c[name], a[name]) < 1e-12, name


def test_bromwich_inversion_agrees_without_residues():
    # y(t) = e^{σt}/(2π) ∫ G(σ + jω) τ̂(σ + jω) e^{jωt} dω, by FFT, for τ = 100 t⁵ e^{-5t} [N m]
    # (τ̂ = 100·5!/(s+5)⁶): uses only the transfer functions, not the poles. Errors: aliasing
    # e^{-σL} e^{σt} < 1e-15; truncation at ω_max = 1.3e4 rad/s ~|τ̂| ω_max^-5, negligible;
    # measured agreement 3e-12 of the peak (contact force), 1e-10 allowed
    p = NOMINAL
    length, sigma, n = 16.0, 2.5, 2**16
    omega = 2 * PI * np.fft.fftfreq(n, d=length / n)
    s = sigma + 1j * omega
    tau_hat = 100.0 * 120.0 / (s + 5.0) ** 6
    t = np.arange(n) * length / n
    keep = t <= 2.0
    r = open_loop_response(p, lambda x: 100.0 * np.asarray(x) ** 5 * np.exp(-5.0 * np.asarray(x)), t[keep], modes=100)
    for name, G in (("hub_angle", G_theta_tau), ("contact_force", G_lambda_tau), ("root_moment", G_root_moment_tau)):
        y = (np.fft.ifft(G(p, s) * tau_hat) * n / length * np.exp(sigma * t)).real
        assert max_rel(y[keep], r[name]) < 1e-10, name


def test_open_loop_arguments_are_checked():
    p = NOMINAL
    with pytest.raises(ValueError, match="t must be >= 0"):
        open_loop_response(p, raised_cosine, [-1.0, 0.0])
    with pytest.raises(ValueError, match="strictly increasing"):
        open_loop_response(p, ([0.0, 0.0], [0.0, 1.0]), [0.0])
    with pytest.raises(ValueError, match=r"t must be >= t_samples\[0\]"):
        open_loop_response(p, ([1.0, 2.0], [0.0, 1.0]), [0.5])
    with pytest.raises(TypeError, match="torque must be a callable"):
        open_loop_response(p, 3.0, [0.0])
    with pytest.raises(ValueError, match="modes must be a positive integer"):
        open_loop_response(p, raised_cosine, [0.0], modes=0)


# --------------------------------------------------------------------------- closed loop

# Liu (2016) section 8, "the first six pairs of closed-loop poles", read as s [rad/s]
PAPER_POLES = [-1.983 + 52.906j, -14.594 + 216.364j, -8.762 + 382.309j, -11.146 + 675.169j]


@pytest.fixture(scope="module")
def poles():
    return closed_loop_poles(NOMINAL, K, KP, KD, 60)


def count_zeros(radius: float) -> int:
    """Zeros of χ (eq. 56) in |ŝ| < radius by the argument principle, for the paper's gains."""
    return _count_zeros(K, KP, KD, radius)


def test_closed_loop_poles_solve_eq56_and_none_is_missed(poles):
    shat = poles * NOMINAL.time_scale
    chi, dchi, f = _chi(shat, K, KP, KD, derivative=True)
    # Newton's last step |χ/χ'| is below 1e-14 |ŝ| (its stopping rule); allow 1e-12
    assert np.all(np.abs(chi / dchi) < 1e-12 * np.abs(shat))
    assert np.all(np.diff(np.abs(poles.imag)) >= 0) and np.all(poles.imag >= 0)
    # argument principle: all zeros below |ŝ| = R are among the returned ones (each complex
    # one with its conjugate); R between consecutive poles
    full = np.sort(np.abs(np.concatenate([shat, np.conj(shat[shat.imag > 0])])))
    for radius in (10.0, 100.0, 1000.0, 3200.0):
        assert count_zeros(radius) == np.count_nonzero(full < radius), radius
    # in particular no real zero near the paper's −10302.250 rad/s (ŝ = −3116): the truncated
    # polynomial's root there is spurious
    assert not np.any(np.abs(shat + 3116.0) < 500.0)


def test_closed_loop_finds_a_far_real_pole():
    # for small k_d the last real zero of χ lies far out, near ŝ = −2a², a* = [1 + √(1 + 2(1−k)² k_p k_d)]
    # / (2(1−k) k_d) (the balance of ŝ²Q and k_d ŝ R on the negative axis, corrections e^{-a*}, a* = 22;
    # the O(1/a*) terms left out of the balance: 1e-3 relative); the argument-principle check passes
    k, kp, kd = 0.5, 10.0, 0.1
    a = (1 + math.sqrt(1 + 2 * (1 - k) ** 2 * kp * kd)) / (2 * (1 - k) * kd)
    poles = closed_loop_poles(NOMINAL, k, kp, kd, 20) * NOMINAL.time_scale
    assert poles[0].imag == 0 and poles[0].real == pytest.approx(-2 * a**2, rel=1e-3)
    assert np.all(poles[1:].imag > 0)


def test_closed_loop_poles_against_the_paper(poles):
    # The paper's values are in rad/s (not ŝ) and come from a truncated model (N ≈ 6): they match
    # the exact imaginary parts to 0.1 % and the first real part to 0.2 %; the real parts of the
    # higher pairs differ by up to 20 % (docs/exact.md).
    exact = poles[2:6]
    np.testing.assert_allclose(exact.imag, [q.imag for q in PAPER_POLES], rtol=1e-3, atol=0)
    assert exact[0].real == pytest.approx(PAPER_POLES[0].real, rel=2e-3)
    # Where the paper prints a triple −16.381, there are three poles (argument principle, |s| < 30
    # rad/s), but one real (−13.64) and a complex pair (−17.50 ± 4.46j), not a triple root.
    assert count_zeros(30.0 * NOMINAL.time_scale) == 3
    assert poles[0].imag == 0.0 and poles[1].imag > 4.0
    assert abs(poles[0] - poles[1]) > 3.0
    assert np.all(poles.real < 0)  # stable (section 7)


@pytest.fixture(scope="module")
def closed_loop_runs():
    t = np.linspace(0.0, 3.0, 601)
    return t, {m: closed_loop_response(NOMINAL, K, KP, KD, LIU2016_LAMBDA_D, t, poles=m) for m in (40, 80, 160)}


def test_closed_loop_converges_in_poles(closed_loop_runs):
    # measured: λ changes 1e-9 (40 -> 80) and 3e-11 (80 -> 160) of its peak, ~poles^-5;
    # τ and u converge like poles^-3 (u/λ_d grows like |s|^1/2)
    _, runs = closed_loop_runs
    for name, tol in (("contact_force", 1e-8), ("virtual_contact_force", 1e-8), ("hub_angle", 1e-10), ("hub_torque", 1e-6)):
        assert max_rel(runs[80][name], runs[160][name]) < tol, name


def test_closed_loop_initial_and_final_values(closed_loop_runs):
    t, runs = closed_loop_runs
    r = runs[160]
    # λ_d(0) = λ_d'(0) = 0: all start at rest. Measured: λ, f, θ ~1e-13 of their peaks (round-off
    # of the residue sum); τ and u 6e-8 (their series converge like poles^-3: truncation)
    for name, tol in (("contact_force", 1e-11), ("virtual_contact_force", 1e-11), ("hub_angle", 1e-11),
                      ("hub_torque", 1e-6), ("control_input", 1e-6)):
        assert abs(r[name][0]) < tol * np.abs(r[name]).max(), name
    p = NOMINAL
    late = closed_loop_response(p, K, KP, KD, LIU2016_LAMBDA_D, [40.0], poles=40)
    # slowest pole −1.98 rad/s: e^{-79} at 40 s, so the final values are exact to round-off
    assert late["contact_force"][0] == pytest.approx(1.0, rel=1e-12)
    assert late["hub_torque"][0] == pytest.approx(0.9, rel=1e-12)
    assert late["hub_angle"][0] == pytest.approx(p.length**2 / (3 * p.EI), rel=1e-12)
    assert late["hub_angle"][0] == pytest.approx(9.296e-2, rel=1e-4)  # section 8, to its 4 digits


def test_closed_loop_obeys_the_pd_law_and_the_hub_equation():
    # u = −ℓε (k_p e + k_d T ė), e = f − λ_d (eq. 44 in dimensionless time), and I_h θ'' = u (eq. 9);
    # derivatives by central differences, error O(h²): measured 4e-6 and 2e-6 relative at h = 1e-4 s
    # (abs: u passes near 0 at 1.1 s)
    p = NOMINAL
    h = 1e-4
    t = np.concatenate([0.2 + h * np.arange(-1, 2), 1.1 + h * np.arange(-1, 2)])
    r = closed_loop_response(p, K, KP, KD, LIU2016_LAMBDA_D, t, poles=400)
    e = r["virtual_contact_force"] - r["contact_force_reference"]
    for i in (1, 4):
        de = (e[i + 1] - e[i - 1]) / (2 * h)
        u = -p.length * p.eps * (KP * e[i] + KD * p.time_scale * de)
        assert u == pytest.approx(r["control_input"][i], rel=1e-5, abs=1e-7)
        dd_theta = (r["hub_angle"][i + 1] - 2 * r["hub_angle"][i] + r["hub_angle"][i - 1]) / h**2
        assert p.hub_inertia * dd_theta == pytest.approx(r["control_input"][i], rel=1e-4, abs=1e-6)
    # the residues of M, τ and u have N_M = N_τ − N_u exactly: round-off (atol near zero crossings)
    np.testing.assert_allclose(r["root_moment"], r["hub_torque"] - r["control_input"], rtol=1e-12, atol=1e-14)


def test_closed_loop_bromwich_inversion_agrees_without_residues():
    # λ_d = (1 − e^{-5t})⁴ (a smoother reference, Λ_d ~ s^-5) through H = C/(1 + C G_fu) with
    # C = (k_p + k_d ŝ) ℓε (eq. 46) and the exact G's, by FFT on Re s = 1: aliasing e^{-40} e^{3},
    # truncation ~|Λ_d| ~ 1.5e4/ω⁵ at 5e3 rad/s: negligible; measured 3e-11 of the peaks, 1e-9 allowed
    p = NOMINAL
    lam = (1.0, [(-4.0, 5.0), (6.0, 10.0), (-4.0, 15.0), (1.0, 20.0)])
    length, sigma, n = 40.0, 1.0, 2**16
    s = sigma + 1j * 2 * PI * np.fft.fftfreq(n, d=length / n)
    lam_hat = lam[0] / s + sum(a / (s + r) for a, r in lam[1])
    c = (KP + KD * p.time_scale * s) * p.length * p.eps
    u = c / (1 + c * G_f_u(p, s, K)) * lam_hat
    t = np.arange(n) * length / n
    keep = t <= 3.0
    r = closed_loop_response(p, K, KP, KD, lam, t[keep], poles=200)
    for name, y_hat in (("contact_force", G_lambda_u(p, s) * u), ("hub_angle", G_theta_u(p, s) * u),
                        ("hub_torque", G_tau_u(p, s) * u), ("virtual_contact_force", G_f_u(p, s, K) * u)):
        y = (np.fft.ifft(y_hat) * n / length * np.exp(sigma * t)).real
        assert max_rel(y[keep], r[name]) < 1e-9, name


def test_closed_loop_accepts_the_signal_class():
    signals = pytest.importorskip("flexsim.simulate.signals")
    lam = signals.Exponentials(constant=1.0, terms=((-6.0, 5.0), (5.0, 6.0)))
    t = np.array([0.0, 0.5, 1.0])
    a = closed_loop_response(NOMINAL, K, KP, KD, lam, t, poles=20)
    b = closed_loop_response(NOMINAL, K, KP, KD, LIU2016_LAMBDA_D, t, poles=20)
    np.testing.assert_allclose(a["contact_force"], b["contact_force"], rtol=0, atol=0)  # same numbers
    # two evaluations of the same sum: round-off (atol for λ_d(0) = 0)
    np.testing.assert_allclose(a["contact_force_reference"], lam(t), rtol=1e-15, atol=1e-15)


def test_closed_loop_arguments_are_checked():
    with pytest.raises(ValueError, match="kp and kd must be finite and > 0"):
        closed_loop_poles(NOMINAL, K, -1.0, KD, 3)
    with pytest.raises(TypeError, match="lambda_d must be"):
        closed_loop_response(NOMINAL, K, KP, KD, 1.0, [0.0])
    with pytest.raises(ValueError, match="t must be >= 0"):
        closed_loop_response(NOMINAL, K, KP, KD, LIU2016_LAMBDA_D, [-1.0])
