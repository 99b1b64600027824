"""Closed loop of Liu (2016) section 7: poles of the PD force control (eq. 56) and its response to λ_d (eqs. 46, 52-55)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy.optimize import brentq

from flexsim.exact.liu2016.functions import _beam, _torque_factor
from flexsim.exact.liu2016.parameters import ConstrainedArmParameters, _check_k, _check_params
from flexsim.exact.roots import ExactSolutionError, alpha_roots, beta_roots

#: Modes of the truncated polynomial of eq. 51 whose roots start the Newton
#: iterations; higher degrees are ill-conditioned (coefficients Π ω^-2 span
#: hundreds of decades), and the higher poles start from ±jω_αn instead.
_TRUNCATED_MODES = 8


def _check_gains(k: float, kp: float, kd: float) -> tuple[float, float, float]:
    k = _check_k(k)
    kp, kd = float(kp), float(kd)
    if not (kp > 0 and kd > 0 and math.isfinite(kp) and math.isfinite(kd)):
        raise ExactSolutionError(f"kp and kd must be finite and > 0 (eq. 44); got kp={kp!r}, kd={kd!r}")
    return k, kp, kd


def _chi(shat: np.ndarray, k: float, kp: float, kd: float, derivative: bool = False):
    """χ = ŝ² Q + 3 (k_p + k_d ŝ)(k Z + (1 − k) R), the characteristic function of the loop.

    χ = (ℓεŝ²Q/3)(1 + (k_p + k_d ŝ) ℓε G_fu) (eq. 47), and the left side of
    eq. 56 is (2β/3) χ; entire in ŝ, χ(0) = 3k_p. Returns χ (and dχ/dŝ) and
    the beam functions, all times the factor e^{−μ} of :func:`_beam`.
    """
    f = _beam(shat, derivatives=derivative)
    a = k * f["Z"] + (1.0 - k) * f["R"]
    pd = kp + kd * shat
    chi = shat**2 * f["Q"] + 3.0 * pd * a
    if not derivative:
        return chi, f
    a_z = k * f["Z_z"] + (1.0 - k) * f["R_z"]
    dchi = 2.0 * shat * f["Q"] + 2.0 * shat**3 * f["Q_z"] + 3.0 * kd * a + 6.0 * shat * pd * a_z
    return chi, dchi, f


def _newton(shat0: np.ndarray, k: float, kp: float, kd: float, iterations: int = 60) -> tuple[np.ndarray, np.ndarray]:
    """Vectorized complex Newton on χ; returns the roots and a converged flag."""
    x = np.array(shat0, dtype=complex)
    done = np.zeros(x.shape, dtype=bool)
    for _ in range(iterations):
        chi, dchi, _ = _chi(x, k, kp, kd, derivative=True)
        step = np.where(done, 0.0, chi / dchi)
        x = x - step
        done |= np.abs(step) <= 1e-14 * np.maximum(1.0, np.abs(x))
        if done.all():
            break
    return x, done


def closed_loop_poles(params: ConstrainedArmParameters, k: float, kp: float, kd: float, count: int) -> np.ndarray:
    """Poles of the PD force-control loop of Liu section 7: the zeros of eq. 56, in s [rad/s].

    1 + (k_p + k_d ŝ) ℓε G_fu(ŝ, k) = 0 (eq. 47) with the exact G_fu of eq. 34,
    i.e. ŝ² Q + 3 (k_p + k_d ŝ)(k Z + (1 − k) R) = 0 (module Notes).

    Parameters
    ----------
    params
        Arm parameters.
    k
        Virtual-output weight, 0 <= k < 1.
    kp, kd
        PD gains of eq. 44 (dimensionless; k_d multiplies ŝ), > 0.
    count
        Number of poles returned.

    Returns
    -------
    numpy.ndarray
        The `count` poles with Im s >= 0 [rad/s], complex, sorted by |Im s|,
        then |Re s|; the other poles are their conjugates.

    Raises
    ------
    ExactSolutionError
        If Newton's method does not converge to `count` distinct poles, or the
        argument principle counts zeros of χ it did not find (the message names the gains).

    Notes
    -----
    Newton's iterations on the exact χ start from the complex roots of the
    truncated polynomial of eq. 51 with 8 modes (those below ω_α8) and, above,
    from ±jω_αn: at high frequency the D term dominates and the poles approach
    the zeros of G_fu. The real poles are bracketed by a scan of the negative
    real axis out to beyond an asymptotic bound (``_real_zeros``) and solved
    with brentq: for small k_d one of them lies far out (e.g. ŝ = −989.8 for
    k = 0.5, k_p = 10, k_d = 0.1), where no truncated polynomial sees it.
    The truncated polynomial also has a large negative real root near
    −3k_d Π(ω_βn/ω_αn)², which grows without bound with the number of modes
    and is not a zero of χ (the paper's −10302.250 is this root); it is not
    used. The paper lists its poles in rad/s although it writes ŝ.
    The result is checked by the argument principle on a circle between the
    last pole returned and the next.

    Examples
    --------
    >>> p = ConstrainedArmParameters.nominal()
    >>> s = closed_loop_poles(p, 0.7, 3.054, 1.847, 3)
    >>> [complex(round(x.real, 3), round(x.imag, 3)) for x in s]
    [(-13.642+0j), (-17.496+4.458j), (-1.982+52.928j)]
    """
    params = _check_params(params)
    k, kp, kd = _check_gains(k, kp, kd)
    if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 1:
        raise ValueError(f"count must be a positive integer; got {count!r}")
    n_trunc = _TRUNCATED_MODES
    n_alpha = count + n_trunc + 4
    al = alpha_roots(k, n_alpha)
    be = beta_roots(n_trunc)
    poly = np.polynomial.polynomial
    pa, pb = np.array([1.0]), np.array([1.0])
    for n in range(n_trunc):  # eq 51: 3(kp + kd ŝ) Π(1 + ŝ²/ω_αn²) + ŝ² Π(1 + ŝ²/ω_βn²)
        pa = poly.polymul(pa, [1.0, 0.0, al[n] ** -4])
        pb = poly.polymul(pb, [1.0, 0.0, be[n] ** -4])
    eq51 = poly.polyadd(3.0 * poly.polymul([kp, kd], pa), poly.polymul([0.0, 0.0, 1.0], pb))
    start = poly.polyroots(eq51)
    start = start[(start.imag > 1e-9 * np.abs(start)) & (np.abs(start) < al[n_trunc - 1] ** 2)]
    start = np.concatenate([start, 1j * al[n_trunc - 1 :] ** 2])
    roots, ok = _newton(start, k, kp, kd)
    roots = roots[ok & (np.abs(roots.imag) > 1e-12 * np.abs(roots))]
    roots = np.where(roots.imag < 0, np.conj(roots), roots)  # a conjugate stands for its pole
    roots = np.concatenate([_real_zeros(k, kp, kd), roots])
    roots = roots[np.lexsort((np.abs(roots.real), np.abs(roots.imag)))]
    same = np.abs(np.diff(roots)) <= 1e-9 * np.maximum(1.0, np.abs(roots[1:]))
    found = roots[np.concatenate([[True], ~same])]
    if found.size <= count:
        raise ExactSolutionError(
            f"closed_loop_poles: at k = {k:g}, kp = {kp:g}, kd = {kd:g} Newton's method converged to {found.size} "
            f"distinct poles of eq. 56; {count + 1} are needed (they are found in the passive range k < 0.730 of "
            "Liu 2016, sec. 6, and were checked up to k = 0.75)"
        )
    # none missed: the zeros of χ inside a circle through the gap above the returned poles
    # (argument principle) must be the found ones there, conjugates included
    moduli = np.sort(np.abs(np.concatenate([found, np.conj(found[found.imag > 0])])))
    last = np.abs(found[:count]).max()
    above = moduli[moduli > last * (1 + 1e-9)]
    if above.size:
        radius = 0.5 * (last + above[0])
        inside = int(np.count_nonzero(moduli < radius))
        counted = _count_zeros(k, kp, kd, radius)
        if counted != inside:
            raise ExactSolutionError(
                f"closed_loop_poles: at k = {k:g}, kp = {kp:g}, kd = {kd:g} χ has {counted} zeros in "
                f"|ŝ| < {radius:.6g} but {inside} were found; Newton's method missed some (they are found in the passive "
                "range k < 0.730 of Liu 2016, sec. 6, and were checked up to k = 0.75)"
            )
    return found[:count] / params.time_scale


def _real_zeros(k: float, kp: float, kd: float) -> np.ndarray:
    """The real zeros of χ (all negative), by a scan of the real axis and brentq.

    χ(0) = 3k_p > 0, χ > 0 for ŝ > 0, and on ŝ = −2a² (β = a(1 − j)) χ e^{−2a} →
    (3/4) a + (3/8)(1 − k)(k_p − 2k_d a²) + O(e^{−a}): the last real zero is near
    a* = [1 + √(1 + 2(1 − k)² k_p k_d)] / (2(1 − k) k_d). The axis is scanned
    out to 4 × 2a*² on 20000 geometric points.
    """
    a_star = (1.0 + math.sqrt(1.0 + 2.0 * (1.0 - k) ** 2 * kp * kd)) / (2.0 * (1.0 - k) * kd)
    x = np.geomspace(1e-6, 8.0 * a_star**2 + 100.0, 20000)
    g = lambda y: _chi(np.asarray(-y, dtype=complex), k, kp, kd)[0].real  # noqa: E731
    v = g(x)
    change = np.nonzero(np.sign(v[:-1]) * np.sign(v[1:]) < 0)[0]
    zeros = [-brentq(lambda y: float(g(y)), x[i], x[i + 1], xtol=1e-300, rtol=4 * np.finfo(float).eps) for i in change]
    return np.asarray(zeros, dtype=complex)


def _count_zeros(k: float, kp: float, kd: float, radius: float) -> int:
    """Zeros of χ in |ŝ| < radius, by the argument principle.

    The phase of χ is sampled at max(4096, 200 √radius) points of the circle:
    the zeros nearest to it are ~π√radius away (the ω_αn spacing), so the phase
    moves by well under π between samples. The factor e^{−μ} of the values is
    real and positive and leaves the phase unchanged.
    """
    points = int(max(4096, 200 * math.sqrt(radius)))
    chi, _ = _chi(radius * np.exp(2j * np.pi * np.arange(points + 1) / points), k, kp, kd)
    return int(round(float(np.sum(np.angle(chi[1:] / chi[:-1]))) / (2 * np.pi)))


def _as_exponentials(lambda_d: Any) -> tuple[float, tuple[tuple[float, float], ...]]:
    """(constant, ((a_i, r_i), ...)) from a pair or an object with ``constant`` and ``terms``."""
    if hasattr(lambda_d, "constant") and hasattr(lambda_d, "terms"):
        constant, terms = lambda_d.constant, lambda_d.terms
    else:
        try:
            constant, terms = lambda_d
        except (TypeError, ValueError):
            raise TypeError(
                "lambda_d must be (constant, [(amplitude, rate), ...]) or an object with "
                f"'constant' and 'terms' (flexsim.simulate.signals.Exponentials); got {lambda_d!r}"
            ) from None
    constant = float(constant)
    merged: dict[float, float] = {}
    for i, pair in enumerate(terms):
        a, r = (float(x) for x in pair)
        if not (math.isfinite(a) and math.isfinite(r) and r >= 0):
            raise ValueError(f"lambda_d terms[{i}]: amplitude and rate must be finite, rate >= 0 [1/s]; got {pair!r}")
        if r == 0.0:
            constant += a
        else:
            merged[r] = merged.get(r, 0.0) + a
    return constant, tuple((a, r) for r, a in merged.items())


def _closed_loop_numerators(params: ConstrainedArmParameters, shat: np.ndarray, k: float, kp: float, kd: float, f):
    """N_y of y/λ_d = N_y/χ (eqs. 46, 52-55), times the factor of χ; dict by channel."""
    pd = kp + kd * shat
    l, eps = params.length, params.eps
    a = k * f["Z"] + (1.0 - k) * f["R"]
    return {
        "contact_force": 3.0 * pd * f["Z"],
        "virtual_contact_force": 3.0 * pd * a,
        "hub_angle": l * l / params.EI * pd * f["Q"],
        "hub_torque": 3.0 * l * pd * _torque_factor(eps, shat, f),
        "control_input": l * eps * pd * shat**2 * f["Q"],
        "root_moment": 3.0 * l * pd * f["P"],
    }


def closed_loop_response(
    params: ConstrainedArmParameters,
    k: float,
    kp: float,
    kd: float,
    lambda_d: Any,
    t: Any,
    poles: int = 200,
) -> dict[str, np.ndarray]:
    """Exact response of the PD force-control loop (Liu section 7, fig. 2) to λ_d, from rest.

    The law is u = −(k_p + k_d ŝ) ℓε (f − λ_d) (eq. 44, ŝ = √(ρℓ⁴/EI) s: the
    derivative gain acts on d/dt scaled by √(ρℓ⁴/EI)), u = τ − EI v_xx(0) (eq. 8).
    Each output is y = H_y Λ_d with H_y = N_y/χ (eqs. 46, 52-55 with the
    exact G's), inverted as the sum of the residues of H_y(s) Λ_d(s) e^{st} at
    the closed-loop poles and at the poles 0, −r_i of Λ_d.

    Parameters
    ----------
    params
        Arm parameters.
    k
        Virtual-output weight, 0 <= k < 1.
    kp, kd
        PD gains of eq. 44, > 0.
    lambda_d
        Desired contact force [N], λ_d(t) = constant + Σ a_i exp(−r_i t):
        ``(constant, [(a_i, r_i), ...])`` or an object with ``constant`` and
        ``terms`` (:class:`flexsim.simulate.signals.Exponentials`); rates r_i [1/s] >= 0,
        distinct from −(closed-loop poles). Eq. 58 is :data:`LIU2016_LAMBDA_D`.
    t
        Output times [s], >= 0.
    poles
        Number of closed-loop poles with Im s >= 0 summed (a complex one with
        its conjugate), in the order of :func:`closed_loop_poles`.

    Returns
    -------
    dict
        ``"time"`` [s], ``"contact_force"`` λ [N], ``"virtual_contact_force"``
        f [N], ``"hub_angle"`` θ [rad], ``"hub_torque"`` τ [N m],
        ``"control_input"`` u [N m], ``"root_moment"`` EI v_xx(0) = τ − u [N m],
        ``"contact_force_reference"`` λ_d [N]; each shape (n,) for n output times.

    Notes
    -----
    The residues at a pole s_i are N_y(ŝ_i) Λ_d(s_i) e^{s_i t} / (T χ'(ŝ_i)),
    with the analytic χ'. With Λ_d ~ 1/s³ (eq. 58: λ_d(0) = λ_d'(0) = 0) the
    series converges like poles^-5.5 for λ and f, ^-6 for the root moment,
    ^-7 for θ, ^-3 for τ and u, whose transfer functions from λ_d grow like
    |s|^½ (measured, ``docs/exact.md``).
    """
    params = _check_params(params)
    k, kp, kd = _check_gains(k, kp, kd)
    constant, terms = _as_exponentials(lambda_d)
    t_out = np.atleast_1d(np.asarray(t, dtype=float))
    if t_out.ndim != 1 or not np.all(np.isfinite(t_out)):
        raise ValueError(f"t must be a finite 1-D array; got shape {np.shape(t)}")
    if t_out.size and t_out.min() < 0:
        raise ValueError(f"t must be >= 0 (the loop is at rest before); got min {t_out.min()!r}")
    big_t = params.time_scale
    s_poles = closed_loop_poles(params, k, kp, kd, poles)
    for _, r in terms:
        if np.any(np.abs(s_poles + r) <= 1e-9 * r):
            raise ValueError(f"lambda_d: the rate {r!r} [1/s] is (minus) a closed-loop pole; the residues need simple poles")
    shat = s_poles * big_t
    chi, dchi, f = _chi(shat, k, kp, kd, derivative=True)
    numerators = _closed_loop_numerators(params, shat, k, kp, kd, f)
    # at a pole χ = 0: 3(k_p + k_d ŝ)(k Z + (1 − k) R) = −ŝ² Q, without the cancellation of k Z + (1 − k) R
    numerators["virtual_contact_force"] = -(shat**2) * f["Q"]
    lam_hat = constant / s_poles + sum((a / (s_poles + r) for a, r in terms), np.zeros_like(s_poles))
    weight = np.where(s_poles.imag > 0, 2.0, 1.0)  # a complex pole stands for its conjugate too
    exp_st = np.exp(np.outer(s_poles, t_out))
    # poles of Λ_d: 0 and −r_i, where H_y = N_y/χ is regular
    s_ref = np.array([0.0] + [-r for _, r in terms], dtype=complex)
    amp_ref = np.array([constant] + [a for a, _ in terms], dtype=complex)
    chi_ref, f_ref = _chi(s_ref * big_t, k, kp, kd)
    num_ref = _closed_loop_numerators(params, s_ref * big_t, k, kp, kd, f_ref)
    exp_ref = np.exp(np.outer(s_ref, t_out))
    out: dict[str, np.ndarray] = {"time": t_out.copy()}
    for name, num in numerators.items():
        residue = weight * num / (big_t * dchi) * lam_hat
        y = (residue @ exp_st).real
        y += ((num_ref[name] / chi_ref * amp_ref) @ exp_ref).real
        out[name] = y
    out["contact_force_reference"] = constant + sum((a * np.exp(-r * t_out) for a, r in terms), np.zeros_like(t_out))
    return out
