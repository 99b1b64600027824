"""Positive real roots of the transcendental equations of Liu (2016), Table 1 and Appendix.

Every equation is one of the characteristic equations of a uniform
Euler-Bernoulli beam in the dimensionless variable β, with β⁴ = −ŝ² and
ŝ = √(ρℓ⁴/EI)·s (Liu 2016 eq. 21). A root β_n > 0 is a natural frequency
ω_n = β_n² of the dimensionless time t/√(ρℓ⁴/EI).

Each function returns the first `count` positive roots in increasing order.
The roots are bracketed with the asymptotic forms of the paper (Table 1, last
rows; Appendix A1, A3, A4) widened to an interval that provably holds one sign
change of a scaled, overflow-free form of the equation (stated in each
docstring), and then solved with :func:`scipy.optimize.brentq` to a relative
tolerance of 4 machine epsilons. Below the range where the asymptotic bracket
is valid (only :func:`alpha_roots`, for large k/(1 − k)) the interval is
scanned on a fine grid.

References
----------
L.-Y. Liu, "Stability analysis for a constrained single-link flexible arm using
linear distributed parameter approach", Appl. Math. Inf. Sci. 10(4), 2016.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import brentq

__all__ = [
    "ExactSolutionError",
    "alpha_roots",
    "beta_roots",
    "delta_roots",
    "p_roots",
    "passivity_limit_k",
    "theta_roots",
    "z_roots",
]

#: Relative tolerance of brentq: its smallest allowed value (4 machine epsilons).
_RTOL = 4.0 * np.finfo(float).eps
#: Absolute tolerance of brentq; the roots are > 1, so the relative one governs.
_XTOL = 1e-300
#: Grid points per interval of length π where an interval must be scanned.
_SCAN_POINTS = 4000
#: Largest k of :func:`alpha_roots`: c = k/(1 − k) = 999. The zeros move out to β ≈ c as k → 1 and the
#: interval below 2c + 4 is scanned (about 2.5e6 points here); Liu's controller is passive for k < 0.730 only.
K_MAX = 0.999


class ExactSolutionError(ValueError):
    """An exact solution asked for outside the range where it is computed; the message names the parameter and the range.

    The command line prints it on one line (exit code 2), as it prints every user error.
    """


def _check_count(count: int) -> int:
    if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 0:
        raise ValueError(f"count must be a non-negative integer; got {count!r}")
    return int(count)


def _sech(b: np.ndarray | float) -> np.ndarray | float:
    """1/cosh b without overflow for b >= 0 (exp(-b) underflows gracefully)."""
    e = np.exp(-np.abs(b))
    return 2.0 * e / (1.0 + e * e)


def _solve(g, brackets: list[tuple[float, float]]) -> np.ndarray:
    """brentq in each bracket; the brackets must hold a sign change of `g`."""
    roots = np.empty(len(brackets))
    for i, (lo, hi) in enumerate(brackets):
        g_lo, g_hi = g(lo), g(hi)
        if g_lo == 0.0:
            roots[i] = lo
        elif g_hi == 0.0:
            roots[i] = hi
        elif np.sign(g_lo) == np.sign(g_hi):
            raise ExactSolutionError(
                f"bracket [{float(lo)!r}, {float(hi)!r}] of root {i + 1} holds no sign change "
                f"(g = {float(g_lo)!r}, {float(g_hi)!r}); the asymptotic bracketing failed"
            )
        else:
            roots[i] = brentq(g, lo, hi, xtol=_XTOL, rtol=_RTOL, maxiter=200)
    return roots


def _scan(g, lo: float, hi: float) -> list[float]:
    """All sign changes of vectorized `g` on a fine grid of [lo, hi], refined by brentq."""
    n = max(16, int(math.ceil(_SCAN_POINTS * (hi - lo) / math.pi)))
    b = np.linspace(lo, hi, n + 1)
    v = g(b)
    roots = [float(x) for x in b[v == 0.0]]
    change = np.nonzero(np.sign(v[:-1]) * np.sign(v[1:]) < 0)[0]
    roots += [brentq(g, b[j], b[j + 1], xtol=_XTOL, rtol=_RTOL, maxiter=200) for j in change]
    return sorted(roots)


# --------------------------------------------------------------------------- eq 34/35


def _g_alpha(b, k: float):
    """Numerator of eq 34 divided by cosh b: k (sin b + sinh b) + (1−k) b (1 + cosh b cos b)."""
    sech = _sech(b)
    return k * (np.sin(b) * sech + np.tanh(b)) + (1.0 - k) * b * (sech + np.cos(b))


def alpha_roots(k: float, count: int) -> np.ndarray:
    """Roots β_n of the numerator of Liu eq. 34/35: zeros ±jω_αn = ±jβ_n² of G_fu.

    Solves k (sin β + sinh β) + (1 − k) β (1 + cosh β cos β) = 0 for β > 0.

    Parameters
    ----------
    k
        Weight of the contact force in the virtual output f (eq. 34), 0 <= k < 1.
    count
        Number of roots.

    Returns
    -------
    numpy.ndarray
        The first `count` positive roots, increasing, shape (count,).

    Raises
    ------
    ValueError
        If k is outside [0, 1) (for k = 1, G_fu = G_λu has no zero on the
        imaginary axis: its zeros ±ω_zn are real, Appendix A1).
    ExactSolutionError
        If 0.999 = :data:`K_MAX` < k < 1: the zeros lie beyond β ≈ k/(1 − k) > 999, not computed.

    Notes
    -----
    Divided by cosh β the equation tends to k + (1 − k) β cos β = 0, whence the
    asymptotic form of Table 1, β_n ≈ (n − ½)π + (−1)^(n+1) c/((n − ½)π), with
    c = k/(1 − k) (7/3 for k = 0.7). For β ≥ b_s = 2c + 4 the term (1 − k) β cos β
    dominates the rest wherever |cos β| > 1/√2, so each interval
    [(n − 1)π, nπ] above b_s holds exactly one root, near its centre; below
    b_s the intervals are scanned on a grid of spacing π/4000, so that close
    roots (k near a coalescence, e.g. ω_α2 → ω_β1 at k = 0.7297, see
    :func:`passivity_limit_k`) are not missed.
    For k = 0 the roots are those of 1 + cosh β cos β (:func:`p_roots`).

    References
    ----------
    Liu (2016) eqs. 34, 35 and Table 1 (column ω_αn, k = 0.7).
    """
    count = _check_count(count)
    k = float(k)
    if not 0.0 <= k < 1.0:
        raise ValueError(f"k must satisfy 0 <= k < 1; got {k!r}")
    if k > K_MAX:
        raise ExactSolutionError(f"k = {k!r}: the exact zeros of G_fu (Liu 2016, eq. 34) are computed for "
                                 f"0 <= k <= {K_MAX} (they move out to β ≈ k/(1 − k) as k → 1; passive for k < 0.730)")
    c = k / (1.0 - k)
    b_safe = 2.0 * c + 4.0
    g = lambda b: _g_alpha(b, k)  # noqa: E731
    n_low = int(math.ceil(b_safe / math.pi))  # intervals [(n-1)π, nπ] scanned: n <= n_low
    roots = _scan(g, 1e-9, n_low * math.pi)  # g(0+) = 2β > 0: no root at the left end
    n_more = count - len(roots)
    if n_more > 0:
        first = n_low + 1
        roots += list(_solve(g, [((n - 1) * math.pi, n * math.pi) for n in range(first, first + n_more)]))
    return np.asarray(roots[:count], dtype=float)


def passivity_limit_k() -> float:
    """The weight k at which the second zero ω_α2 of G_fu meets the first pole ω_β1.

    Liu (2016) section 6 states that ŝ G_fu(ŝ) is passive for k < 0.730, the
    bound being this coalescence. It is found here by solving the eq. 35
    numerator at β = c_1 (the first root of :func:`beta_roots`) for k.

    Returns
    -------
    float
        k* (≈ 0.72974), dimensionless.
    """
    c1 = float(beta_roots(1)[0])
    # the numerator of eq 35 is linear in k: k (A - B) + B = 0
    a = math.sin(c1) + math.sinh(c1)
    b = c1 * (1.0 + math.cosh(c1) * math.cos(c1))
    return b / (b - a)


# --------------------------------------------------------------------------- A3, eq 38, A1, A4


def _g_beta(c):
    """(tanh c − tan c) cos c, free of the poles of tan."""
    return np.tanh(c) * np.cos(c) - np.sin(c)


def beta_roots(count: int) -> np.ndarray:
    """Roots c_n of tanh c − tan c = 0 (Appendix A3): clamped-pinned beam, ω_βn = c_n².

    They are the zeros of cosh β sin β − cos β sinh β, the poles ±jω_βn of
    G_fu, G_λu, G_τu (eqs. 34, 39, 41) and the zeros of G_θτ.

    Parameters
    ----------
    count
        Number of roots (the trivial root c = 0 is not counted).

    Returns
    -------
    numpy.ndarray
        c_1 < c_2 < ..., shape (count,).

    Notes
    -----
    tan c = tanh c lies in (0, 1), so c mod π ∈ (0, π/4) and tan c − tanh c
    increases there: exactly one root in [nπ, nπ + π/2], the asymptotic value
    (n + ¼)π (A3) ± π/4. The ends give the signs tanh(nπ)(−1)^n and −(−1)^n.

    References
    ----------
    Liu (2016) Appendix A3 and Table 1 (column ω_βn).
    """
    count = _check_count(count)
    n = np.arange(1, count + 1)
    return _solve(_g_beta, [(m * math.pi, (m + 0.5) * math.pi) for m in n])


def _g_delta(b):
    """Eq 38 divided by cosh b: b (1 + cosh b cos b) − (sin b + sinh b)."""
    sech = _sech(b)
    return b * (sech + np.cos(b)) - (np.sin(b) * sech + np.tanh(b))


def delta_roots(count: int) -> np.ndarray:
    """Roots of β (1 + cosh β cos β) − (sin β + sinh β) = 0 (Liu eq. 38): zeros ±jω_δn of T.

    Parameters
    ----------
    count
        Number of roots (β = 0, a fifth-order zero, is not counted).

    Returns
    -------
    numpy.ndarray
        Increasing, shape (count,).

    Notes
    -----
    The left side is −(11/60) β⁵ (1 − 2.13e-3 β⁴ + ...) near 0 and, divided by
    cosh β, tends to β cos β − 1: the asymptotic form of Table 1 is
    (n + ½)π − (−1)^n/((n + ½)π). The bracket [nπ, (n + 1)π] is that value
    ± π/2; at its ends the scaled function is ≈ ±nπ − 1 and ∓(n + 1)π − 1,
    of opposite signs for n >= 1, and it has no root in (0, π]. The roots do
    not depend on k, although eq. 38 is followed by "β_n(k)" in the paper.

    References
    ----------
    Liu (2016) eqs. 37, 38 and Table 1 (column ω_δn).
    """
    count = _check_count(count)
    n = np.arange(1, count + 1)
    return _solve(_g_delta, [(m * math.pi, (m + 1) * math.pi) for m in n])


def _g_z(a):
    """(tanh a + tan a) cos a."""
    return np.tanh(a) * np.cos(a) + np.sin(a)


def z_roots(count: int) -> np.ndarray:
    """Roots a_n of tanh a + tan a = 0 (Appendix A1); the zeros of G_λτ are ŝ = ±ω_zn = ±2 a_n².

    What is returned is a_n, the numbers printed in A1 (ω_z1 = 2 (2.365)², ...),
    not the zeros themselves: sin β + sinh β vanishes at β = (1 ± j) a_n, where
    β⁴ = −4 a_n⁴ = −ŝ², i.e. at the real (non-minimum phase) ŝ = ±2 a_n².

    Parameters
    ----------
    count
        Number of roots (a = 0 is not counted).

    Returns
    -------
    numpy.ndarray
        a_1 < a_2 < ..., shape (count,).

    Notes
    -----
    tan a = −tanh a ∈ (−1, 0): a mod π ∈ (3π/4, π), where tan a + tanh a
    increases; the bracket [(n − ½)π, nπ] is the asymptotic value (n − ¼)π ± π/4.

    References
    ----------
    Liu (2016) Appendix A1, eqs. 30, 39.
    """
    count = _check_count(count)
    n = np.arange(1, count + 1)
    return _solve(_g_z, [((m - 0.5) * math.pi, m * math.pi) for m in n])


def _g_p(b):
    """(1 + cosh b cos b) / cosh b."""
    return _sech(b) + np.cos(b)


def p_roots(count: int) -> np.ndarray:
    """Roots b_n of cosh b cos b + 1 = 0 (Appendix A4): clamped-free beam, ω_pn = b_n².

    Parameters
    ----------
    count
        Number of roots.

    Returns
    -------
    numpy.ndarray
        b_1 < b_2 < ..., shape (count,).

    Notes
    -----
    cos b = −sech b: the bracket [(n − 1)π, nπ] is the asymptotic value
    (n − ½)π ± π/2; at its ends sech b + cos b is sech ± 1, of opposite signs.

    References
    ----------
    Liu (2016) Appendix A4.
    """
    count = _check_count(count)
    n = np.arange(1, count + 1)
    return _solve(_g_p, [((m - 1) * math.pi, m * math.pi) for m in n])


# --------------------------------------------------------------------------- eq 33

#: Taylor coefficients of Q(β) = 3 (cosh β sin β − cos β sinh β) / (2 β³) in β⁴:
#: 6 (−4)^m / (4m + 3)!, m = 0..7 (enough for β < 1 to round-off).
_Q_SERIES = np.array([6.0 * (-4.0) ** m / math.factorial(4 * m + 3) for m in range(8)])


def _g_theta_small(b, eps: float):
    """Eq 33 divided by 2β²: (sin β/β)(sinh β/β) − (ε/3) β⁴ Q(β), Q from its series.

    Accurate for β < 1 where the closed form of Q cancels; equals 1 at β = 0.
    """
    b = np.asarray(b, dtype=float)
    u = b**4
    q = np.polynomial.polynomial.polyval(u, _Q_SERIES)
    return np.sinc(b / math.pi) * (np.sinh(b) / b) - eps / 3.0 * u * q


def _g_theta(b, eps: float):
    """Eq 33 divided by cosh β: 2 tanh β sin β − ε β³ (sin β − tanh β cos β)."""
    t = np.tanh(b)
    return 2.0 * t * np.sin(b) - eps * b**3 * (np.sin(b) - t * np.cos(b))


def theta_roots(eps: float, count: int) -> np.ndarray:
    """Roots β_n of Liu eq. 33, the natural frequencies ω_θn = β_n² of the constrained arm.

    Solves 2 sinh β sin β − ε β³ (cosh β sin β − sinh β cos β) = 0 for β > 0:
    the denominator of G_λτ (eq. 29), the hub with the tip-pinned link.

    Parameters
    ----------
    eps
        ε = I_h/(ρℓ³) (eq. 21), > 0.
    count
        Number of roots.

    Returns
    -------
    numpy.ndarray
        β_1 < β_2 < ..., shape (count,).

    Notes
    -----
    Bracketed by interlacing, exact for every ε > 0: β_n ∈ (c_{n−1}, nπ) with
    c_0 = 0 and c_n the clamped-pinned roots (:func:`beta_roots`). At β = c_m
    eq. 33 is 2 sinh c_m sin c_m, of sign (−1)^m; at β = nπ it is
    ε (nπ)³ sinh(nπ) (−1)^n, of the opposite sign to the c_{n−1} end. As ε
    grows from 0 to ∞, β_n moves from nπ (hub free, pinned-pinned link) down
    to c_{n−1} (hub clamped), and β_1 → (3/ε)^(1/4) → 0, the hub spinning on
    the link's root stiffness 3EI/ℓ. (Liu states the motion as "from n²π² to
    ω_βn"; Table 1 itself, ω_θ1 = 2.686² < π², shows it is to ω_β,n−1.)
    For large n, β_n ≈ (n − ¾)π + 1/(ε ((n − ¾)π)³) (Table 1, with 1/ε
    printed as 29.5). Where an end of a bracket lies within round-off of the
    root (ε (nπ)³ or 1/(ε c³) below 1e-8), the first-order value at that end is
    the root (:func:`_theta_root`), so every finite ε > 0 has its roots.

    Raises
    ------
    ExactSolutionError
        A root lost to round-off (not met for any ε tried, 5e-324 to 1e300).

    References
    ----------
    Liu (2016) eqs. 29, 31, 33 and Table 1 (column ω_θn, ε = 3.387e-2).
    """
    count = _check_count(count)
    eps = float(eps)
    if not (eps > 0.0 and math.isfinite(eps)):
        raise ValueError(f"eps must be a finite number > 0; got {eps!r}")
    if count == 0:
        return np.empty(0)
    c = beta_roots(count - 1)
    # first root: (0, π); the scaled form 1 - (ε/3)β⁴ ... > 0 at β -> 0 for any ε < 3e24
    lo = min(1e-6, 0.5 * (3.0 / eps) ** 0.25)
    if eps > 3e16:  # eq 33 / 2β² = 1 − (ε/3)β⁴ + O(β⁴): β_1 = (3/ε)^¼ to round-off once β_1⁴ < 1e-16
        first = (3.0 / eps) ** 0.25
    else:  # one scaling on both sides of β = 1: eq 33 / (β² cosh β)
        first = _theta_root(
            lambda b: 2.0 * _g_theta_small(b, eps) / math.cosh(b) if b < 1.0 else _g_theta(b, eps) / (b * b),
            lo, math.pi, eps, None, 1)
    rest = [_theta_root(lambda b: _g_theta(b, eps), c[m - 2], m * math.pi, eps, c[m - 2], m)
            for m in range(2, count + 1)]
    return np.concatenate([[first], rest])


def _theta_root(g, lo: float, hi: float, eps: float, c: float | None, n: int) -> float:
    """Root n of eq. 33 in its interlacing bracket (c_{n−1}, nπ), also where round-off hides an end's sign.

    For ε (nπ)³ below round-off the root is β_n = nπ − ε (nπ)³/2 (the hub free); for 1/(ε c³) below
    round-off it is β_n = c_{n−1} + 1/(ε c_{n−1}³) (the hub clamped): both from eq. 33 to first order
    in the distance to the end, whose second-order term is then below the resolution of β.
    """
    g_lo, g_hi = g(lo), g(hi)
    if g_lo == 0.0:
        return float(lo)
    if g_hi == 0.0:
        return float(hi)
    if np.sign(g_lo) != np.sign(g_hi):
        return float(brentq(g, lo, hi, xtol=_XTOL, rtol=_RTOL, maxiter=200))
    near_free = hi - 0.5 * eps * hi**3
    near_clamped = None if c is None or eps * c**3 < 1e-300 else c + 1.0 / (eps * c**3)
    for root, end in ((near_free, hi), (near_clamped, lo)):
        if root is not None and abs(root - end) <= 1e-8 * end:
            return float(root)
    raise ExactSolutionError(f"eps = {eps!r}: root {n} of Liu (2016) eq. 33 is lost to round-off in "
                             f"[{float(lo)!r}, {float(hi)!r}]; the exact frequencies are computed for the "
                             "inertia ratios I_h/(ρ ℓ³) of docs/model_files.md, [1e-6, 1e6]")
