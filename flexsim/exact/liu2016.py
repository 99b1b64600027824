"""Exact solution of the constrained single flexible link of Liu (2016).

A hub of inertia I_h drives a uniform Euler-Bernoulli link (length ℓ, mass per
length ρ, rigidity EI) whose tip is pinned against a rigid surface. This module
gives, without any spatial discretization:

* the natural frequencies (roots of eq. 33, :mod:`flexsim.exact.roots`);
* the transfer functions of eqs. 29, 34, 37, 39-41 as functions of the
  physical Laplace variable s [rad/s], stable for all |s|;
* the open-loop responses to a hub torque, from rest, by residues at the exact
  poles with a static (mode-acceleration) correction;
* the closed-loop poles (eq. 56) and responses (eqs. 46, 52-55) of the
  passivity-based PD force control of section 7.

Conventions (``shared/formats/measurement.md``): hub_torque τ > 0 drives the
arm into the surface; hub_angle θ counter-clockwise positive; contact_force
λ > 0 while pressing; root_moment = EI v_xx(0, t), equal to τ in static
equilibrium (eq. 20: θ = λℓ²/(3EI) = τℓ/(3EI), τ = λℓ). With these signs
eq. 29 holds as printed; eq. 27 must read τ = −C₁ EI (β²/ℓ²)[...] (see
``docs/exact.md``, errata).

Notes
-----
With β⁴ = −ŝ², ŝ = √(ρℓ⁴/EI)·s (eq. 21), every transfer function is a ratio
of the five entire functions of z = ŝ² (each 1 at z = 0, Appendix A1-A4)

* P = sin β sinh β / β²                                  (A2)
* Q = 3 (cosh β sin β − cos β sinh β) / (2 β³)           (A3)
* Z = (sin β + sinh β) / (2 β)                           (A1)
* R = (1 + cosh β cos β) / 2                             (A4)
* Δ = [β (1 + cosh β cos β) − (sin β + sinh β)] / (−11 β⁵/60)   (eq. 38)

which are even in β and unchanged by β → jβ, so the branch of β does not
matter. In terms of them, with D = P + (ε/3) ŝ² Q (eq. 33 / 2β²):

* G_λτ = Z / (ℓ D),  G_θτ = ℓ Q / (3 EI D),  G_Mτ = P / D = 1 − I_h s² G_θτ
* G_λu = 3 Z / (ℓ ε ŝ² Q),  G_fu = 3 (k Z + (1 − k) R) / (ℓ ε ŝ² Q)
* T = G_fu − G_λu = 11 (1 − k) Δ / (40 ℓ ε Q)
* G_θu = 1 / (I_h s²),  G_τu = 3 D / (ε ŝ² Q)

For |β| < 1.5 the functions are summed from their Taylor series in β⁴ = −z
(no 0/0 at s = 0); beyond, from exponentials e^{±β ± jβ} scaled by
e^{−(|Re β| + |Im β|)}, a factor common to all five that cancels in every
ratio (no overflow of cosh at large |s|).

References
----------
L.-Y. Liu, "Stability analysis for a constrained single-link flexible arm using
linear distributed parameter approach", Appl. Math. Inf. Sci. 10(4), 2016.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from scipy.optimize import brentq

from flexsim.exact.roots import alpha_roots, beta_roots, theta_roots

__all__ = [
    "LIU2016_GAINS",
    "LIU2016_LAMBDA_D",
    "ConstrainedArmParameters",
    "G_f_u",
    "G_lambda_tau",
    "G_lambda_u",
    "G_root_moment_tau",
    "G_tau_u",
    "G_theta_tau",
    "G_theta_u",
    "T_parallel",
    "closed_loop_poles",
    "closed_loop_response",
    "natural_frequencies",
    "open_loop_residues",
    "open_loop_response",
]

#: Virtual-output weight and PD gains of Liu (2016) section 8 (dimensionless).
LIU2016_GAINS: dict[str, float] = {"k": 0.7, "kp": 3.054, "kd": 1.847}

#: Desired contact force of Liu (2016) eq. 58, λ_d(t) = 1 − 6 e^{−5t} + 5 e^{−6t} [N]:
#: (constant [N], ((amplitude [N], rate [1/s]), ...)).
LIU2016_LAMBDA_D: tuple[float, tuple[tuple[float, float], ...]] = (1.0, ((-6.0, 5.0), (5.0, 6.0)))


# --------------------------------------------------------------------------- parameters


@dataclass(frozen=True)
class ConstrainedArmParameters:
    """Physical parameters of the hub + tip-pinned link (Liu 2016 section 2).

    Change one with :func:`dataclasses.replace`.
    """

    #: ℓ, link length [m].
    length: float
    #: ρ, mass per unit length of the link [kg/m].
    mass_per_length: float
    #: EI, flexural rigidity of the link [N m²].
    EI: float
    #: I_h, moment of inertia of the hub [kg m²].
    hub_inertia: float

    def __post_init__(self) -> None:
        bad = []
        for name, unit in (("length", "m"), ("mass_per_length", "kg/m"), ("EI", "N m^2"), ("hub_inertia", "kg m^2")):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
                bad.append(f"{name} must be a number [{unit}]; got {value!r}")
            elif not (math.isfinite(value) and value > 0):
                bad.append(f"{name} must be finite and > 0 [{unit}]; got {value!r}")
            else:
                object.__setattr__(self, name, float(value))
        if bad:
            raise ValueError("ConstrainedArmParameters: " + "; ".join(bad))

    @property
    def eps(self) -> float:
        """ε = I_h/(ρℓ³), hub inertia over link inertia scale (eq. 21), dimensionless."""
        return self.hub_inertia / (self.mass_per_length * self.length**3)

    @property
    def time_scale(self) -> float:
        """√(ρℓ⁴/EI) [s]: s = ŝ / time_scale, ω [rad/s] = β² / time_scale (eq. 21)."""
        return math.sqrt(self.mass_per_length * self.length**4 / self.EI)

    @classmethod
    def nominal(cls) -> ConstrainedArmParameters:
        """Liu (2016) section 8 (apparatus of Matsuno & Kasai 1998).

        ρ = 0.405 kg/m, EI = 2.06e11 Pa × 1.41e-11 m⁴ = 2.9046 N m², ℓ = 0.9 m,
        I_h = 0.01 kg m² (ε = 3.387e-2).
        """
        return cls(length=0.9, mass_per_length=0.405, EI=2.06e11 * 1.41e-11, hub_inertia=0.01)


def _check_params(params: Any) -> ConstrainedArmParameters:
    if not isinstance(params, ConstrainedArmParameters):
        raise TypeError(f"params must be a ConstrainedArmParameters; got {type(params).__name__}")
    return params


# --------------------------------------------------------------------------- entire functions

#: |β| below which the Taylor series are summed. At 1.5 the series (largest
#: term ≈ 2) and the closed forms (cancellation of at most one digit, in Δ)
#: agree to ~1e-15.
_SERIES_RADIUS = 1.5
#: Series terms: |β⁴| <= 5.1 and the m-th coefficient is <= 4^m/(4m)!, so
#: 16 terms leave < 1e-30.
_SERIES_TERMS = 16


def _series_coefficients() -> dict[str, np.ndarray]:
    """Taylor coefficients in u = β⁴ of P, Q, Z, R, Δ (from those of cosh·cos, sin·sinh, ...).

    cosh β cos β = Σ (−4)^m β^{4m}/(4m)!, sin β sinh β = Σ 2(−4)^m β^{4m+2}/(4m+2)!,
    cosh β sin β − cos β sinh β = Σ 4(−4)^m β^{4m+3}/(4m+3)!, sin β + sinh β = Σ 2β^{4m+1}/(4m+1)!.
    """
    m = range(_SERIES_TERMS)
    f = math.factorial
    return {
        "P": np.array([2.0 * (-4.0) ** i / f(4 * i + 2) for i in m]),
        "Q": np.array([6.0 * (-4.0) ** i / f(4 * i + 3) for i in m]),
        "Z": np.array([1.0 / f(4 * i + 1) for i in m]),
        "R": np.array([1.0] + [(-4.0) ** i / (2.0 * f(4 * i)) for i in m if i > 0]),
        "Dl": np.array([((-4.0) ** (i + 1) / f(4 * i + 4) - 2.0 / f(4 * i + 5)) / (-11.0 / 60.0) for i in m]),
    }


_SERIES = _series_coefficients()
_SERIES_DERIV = {name: np.polynomial.polynomial.polyder(c) for name, c in _SERIES.items()}


def _beam(shat: np.ndarray, derivatives: bool = False) -> dict[str, np.ndarray]:
    """P, Q, Z, R, Δ at dimensionless ŝ, all times the same factor e^{−μ} (see module Notes).

    Parameters
    ----------
    shat
        Dimensionless Laplace variable ŝ, complex array.
    derivatives
        Also return ``"P_z"``, ``"Q_z"``, ``"Z_z"``, ``"R_z"``: d/dz at z = ŝ²,
        times the same factor.

    Returns
    -------
    dict
        Arrays of the shape of `shat`; ``"mu"`` holds μ (0 where the series is used).
    """
    shat = np.asarray(shat, dtype=complex)
    u = -(shat * shat)  # β⁴
    small = np.abs(u) < _SERIES_RADIUS**4
    out: dict[str, np.ndarray] = {}
    polyval = np.polynomial.polynomial.polyval
    # closed forms, evaluated everywhere except where the series is used
    beta = np.sqrt(1j * np.where(small, 2.0 * _SERIES_RADIUS**2, shat))  # any β with β⁴ = −ŝ²
    mu = np.where(small, 0.0, np.abs(beta.real) + np.abs(beta.imag))
    w1 = (1.0 + 1.0j) * beta  # e^{β + jβ}
    w2 = (1.0 - 1.0j) * beta  # e^{β − jβ}
    a, b, c, d = np.exp(w1 - mu), np.exp(-w1 - mu), np.exp(w2 - mu), np.exp(-w2 - mu)
    ss = (a - c - d + b) / 4.0j  # sinh β sin β
    cc = (a + c + d + b) / 4.0  # cosh β cos β
    cs = (a - c + d - b) / 4.0j  # cosh β sin β
    sc = (a + c - d - b) / 4.0  # sinh β cos β
    ep, em = np.exp(beta - mu), np.exp(-beta - mu)
    fp, fm = np.exp(1j * beta - mu), np.exp(-1j * beta - mu)
    sn, sh = (fp - fm) / 2.0j, (ep - em) / 2.0
    cn, ch = (fp + fm) / 2.0, (ep + em) / 2.0
    one = np.exp(-mu)
    b2 = beta * beta
    b3 = b2 * beta
    num_dl = beta * (one + cc) - (sn + sh)
    closed = {
        "P": ss / b2,
        "Q": 1.5 * (cs - sc) / b3,
        "Z": (sn + sh) / (2.0 * beta),
        "R": (one + cc) / 2.0,
        "Dl": num_dl / (-(11.0 / 60.0) * b2 * b3),
    }
    for name, value in closed.items():
        out[name] = np.where(small, polyval(u, _SERIES[name]), value)
    if derivatives:
        dz = -4.0 * b3  # dz/dβ, z = −β⁴
        closed_d = {
            "P": ((cs + sc) / b2 - 2.0 * ss / b3) / dz,
            "Q": (3.0 * ss / b3 - 4.5 * (cs - sc) / (b2 * b2)) / dz,
            "Z": ((cn + ch) / (2.0 * beta) - (sn + sh) / (2.0 * b2)) / dz,
            "R": ((sc - cs) / 2.0) / dz,
        }
        for name, value in closed_d.items():
            # d/dz = −d/du
            out[name + "_z"] = np.where(small, -polyval(u, _SERIES_DERIV[name]), value)
    out["mu"] = mu
    return out


def _shat(params: ConstrainedArmParameters, s: Any) -> np.ndarray:
    return params.time_scale * np.asarray(s, dtype=complex)


def _shape_like(s: Any, value: np.ndarray):
    value = np.asarray(value)
    return value[()] if np.ndim(s) == 0 else value


def _check_k(k: float) -> float:
    k = float(k)
    if not 0.0 <= k < 1.0:
        raise ValueError(f"k must satisfy 0 <= k < 1; got {k!r}")
    return k


# --------------------------------------------------------------------------- transfer functions


def _torque_factor(eps: float, shat: np.ndarray, f: dict[str, np.ndarray]) -> np.ndarray:
    """P + (ε/3) ŝ² Q: the torque side of the open-loop denominator (eqs. 29, 33), scaled as P and Q."""
    return f["P"] + eps / 3.0 * shat**2 * f["Q"]


def G_lambda_tau(params: ConstrainedArmParameters, s: Any) -> np.ndarray:
    """Contact force over hub torque, λ(s)/τ(s) [1/m] (Liu eq. 29).

    G_λτ = (β/ℓ)(sinh β + sin β) / [2 sinh β sin β − εβ³(cosh β sin β − sinh β cos β)].

    Parameters
    ----------
    params
        Arm parameters.
    s
        Laplace variable [rad/s], complex, any shape.

    Returns
    -------
    numpy.ndarray
        Complex, the shape of `s`. G_λτ(0) = 1/ℓ (statics, eq. 20); poles at
        ±jω_n (:func:`natural_frequencies`); real zeros at ±2a_n²/√(ρℓ⁴/EI)
        (Appendix A1).
    """
    params = _check_params(params)
    shat = _shat(params, s)
    f = _beam(shat)
    return _shape_like(s, f["Z"] / (params.length * _torque_factor(params.eps, shat, f)))


def G_theta_tau(params: ConstrainedArmParameters, s: Any) -> np.ndarray:
    """Hub angle over hub torque, θ(s)/τ(s) [rad/(N m)] (= G_θu/G_τu, eqs. 40, 41).

    G_θτ = (ℓ/(EIβ))(cosh β sin β − sinh β cos β) / [2 sinh β sin β − εβ³(cosh β sin β − sinh β cos β)].

    Parameters
    ----------
    params
        Arm parameters.
    s
        Laplace variable [rad/s], complex, any shape.

    Returns
    -------
    numpy.ndarray
        Complex, the shape of `s`; G_θτ(0) = ℓ/(3EI) (eq. 20).
    """
    params = _check_params(params)
    shat = _shat(params, s)
    f = _beam(shat)
    d = _torque_factor(params.eps, shat, f)
    return _shape_like(s, params.length / (3.0 * params.EI) * f["Q"] / d)


def G_root_moment_tau(params: ConstrainedArmParameters, s: Any) -> np.ndarray:
    """Root bending moment EI v_xx(0) over hub torque (dimensionless): 1 − I_h s² G_θτ (eq. 7).

    Equals 2 sinh β sin β / [2 sinh β sin β − εβ³(cosh β sin β − sinh β cos β)].

    Parameters
    ----------
    params
        Arm parameters.
    s
        Laplace variable [rad/s], complex, any shape.

    Returns
    -------
    numpy.ndarray
        Complex, the shape of `s`; 1 at s = 0 (statics).
    """
    params = _check_params(params)
    shat = _shat(params, s)
    f = _beam(shat)
    return _shape_like(s, f["P"] / _torque_factor(params.eps, shat, f))


def G_lambda_u(params: ConstrainedArmParameters, s: Any) -> np.ndarray:
    """Contact force over the new input u = τ − EI v_xx(0) (eq. 8), λ/u [1/m] (Liu eq. 39).

    G_λu = (1/(ℓεβ²))(sinh β + sin β)/(cos β sinh β − cosh β sin β) = 3/(ℓε ŝ²) Π(1 − ŝ²/ω_zn²)/Π(1 + ŝ²/ω_βn²).

    Parameters
    ----------
    params
        Arm parameters.
    s
        Laplace variable [rad/s], complex, any shape.

    Returns
    -------
    numpy.ndarray
        Complex, the shape of `s`; double pole at s = 0 (not finite there).
    """
    params = _check_params(params)
    shat = _shat(params, s)
    f = _beam(shat)
    with np.errstate(divide="ignore", invalid="ignore"):
        return _shape_like(s, 3.0 * f["Z"] / (params.length * params.eps * shat**2 * f["Q"]))


def G_f_u(params: ConstrainedArmParameters, s: Any, k: float) -> np.ndarray:
    """Virtual contact force over u, f(s, k)/u(s) [1/m] (Liu eq. 34).

    G_fu = (1/(ℓεβ²))[k(sin β + sinh β) + (1 − k)β(1 + cosh β cos β)]/(cos β sinh β − cosh β sin β);
    k = 1 gives G_λu. The zeros are ±jω_αn (:func:`~flexsim.exact.roots.alpha_roots`).

    Parameters
    ----------
    params
        Arm parameters.
    s
        Laplace variable [rad/s], complex, any shape.
    k
        Virtual-output weight, 0 <= k < 1 (0.7 in section 8).

    Returns
    -------
    numpy.ndarray
        Complex, the shape of `s`; double pole at s = 0.
    """
    params = _check_params(params)
    k = _check_k(k)
    shat = _shat(params, s)
    f = _beam(shat)
    with np.errstate(divide="ignore", invalid="ignore"):
        num = 3.0 * (k * f["Z"] + (1.0 - k) * f["R"])
        return _shape_like(s, num / (params.length * params.eps * shat**2 * f["Q"]))


def T_parallel(params: ConstrainedArmParameters, s: Any, k: float) -> np.ndarray:
    """Parallel compensator T(s, k) = G_fu − G_λu [1/m] (Liu eq. 37, fig. 2).

    T = ((1 − k)/(ℓεβ²))[β(1 + cosh β cos β) − (sin β + sinh β)]/(cos β sinh β − cosh β sin β)
      = (11(1 − k)/(40ℓε)) Π(1 + ŝ²/ω_δn²) / Π(1 + ŝ²/ω_βn²).

    The printed product form of eq. 37 has ω_δn in the denominator too; the
    poles are the clamped-pinned ω_βn (A3) (``docs/exact.md``, errata).

    Parameters
    ----------
    params
        Arm parameters.
    s
        Laplace variable [rad/s], complex, any shape.
    k
        Virtual-output weight, 0 <= k < 1.

    Returns
    -------
    numpy.ndarray
        Complex, the shape of `s`; T(0) = 11(1 − k)/(40ℓε).
    """
    params = _check_params(params)
    k = _check_k(k)
    shat = _shat(params, s)
    f = _beam(shat)
    return _shape_like(s, 11.0 * (1.0 - k) / (40.0 * params.length * params.eps) * f["Dl"] / f["Q"])


def G_theta_u(params: ConstrainedArmParameters, s: Any) -> np.ndarray:
    """Hub angle over u, θ/u = 1/(I_h s²) [rad/(N m)] (Liu eqs. 9, 40).

    Parameters
    ----------
    params
        Arm parameters.
    s
        Laplace variable [rad/s], complex, any shape.

    Returns
    -------
    numpy.ndarray
        Complex, the shape of `s`; ℓ/(εEI ŝ²) in the paper's variables.
    """
    params = _check_params(params)
    s_c = np.asarray(s, dtype=complex)
    with np.errstate(divide="ignore", invalid="ignore"):
        return _shape_like(s, 1.0 / (params.hub_inertia * s_c**2))


def G_tau_u(params: ConstrainedArmParameters, s: Any) -> np.ndarray:
    """Hub torque over u, τ/u (dimensionless) (Liu eq. 41).

    G_τu = (1/(εβ³))[2 sinh β sin β − εβ³(cosh β sin β − sinh β cos β)]/(cos β sinh β − cosh β sin β)
         = 3/(εŝ²) Π(1 + ŝ²/ω_θn²)/Π(1 + ŝ²/ω_βn²).

    Parameters
    ----------
    params
        Arm parameters.
    s
        Laplace variable [rad/s], complex, any shape.

    Returns
    -------
    numpy.ndarray
        Complex, the shape of `s`; double pole at s = 0.
    """
    params = _check_params(params)
    shat = _shat(params, s)
    f = _beam(shat)
    with np.errstate(divide="ignore", invalid="ignore"):
        d = _torque_factor(params.eps, shat, f)
        return _shape_like(s, 3.0 * d / (params.eps * shat**2 * f["Q"]))


# --------------------------------------------------------------------------- open loop


def natural_frequencies(params: ConstrainedArmParameters, count: int) -> np.ndarray:
    """Angular natural frequencies ω_n [rad/s] of the hub with the tip-pinned link.

    ω_n = β_n² / √(ρℓ⁴/EI), β_n the roots of eq. 33 (:func:`~flexsim.exact.roots.theta_roots`);
    the poles ±jω_n of G_λτ (eq. 32). Nominal: ω_1/2π = 3.7953 Hz (β_1 = 2.6856).

    Parameters
    ----------
    params
        Arm parameters.
    count
        Number of frequencies.

    Returns
    -------
    numpy.ndarray
        ω_1 < ω_2 < ... [rad/s], shape (count,).

    Examples
    --------
    >>> f = natural_frequencies(ConstrainedArmParameters.nominal(), 3) / (2 * np.pi)
    >>> [round(float(x), 3) for x in f]
    [3.795, 10.234, 26.946]
    """
    params = _check_params(params)
    return theta_roots(params.eps, count) ** 2 / params.time_scale


#: Channels of the open-loop response with their static gains G(0) (eq. 20).
_OPEN_LOOP_CHANNELS = ("hub_angle", "contact_force", "root_moment")


def open_loop_residues(params: ConstrainedArmParameters, count: int) -> dict[str, np.ndarray]:
    """Residue coefficients of the open-loop transfer functions at their poles ±jω_n.

    Near s² = −ω_n², G(s) ≈ c_n/(s² + ω_n²); so that
    G(s) = G(0) + Σ_n c_n [1/(s² + ω_n²) − 1/ω_n²] (Mittag-Leffler; the three
    G vanish as |s| → ∞), and Σ_n c_n/ω_n² = G(0).

    Parameters
    ----------
    params
        Arm parameters.
    count
        Number of poles.

    Returns
    -------
    dict
        ``"omega"``: ω_n [rad/s]; ``"hub_angle"``: c_n of G_θτ [rad/(N m s²)];
        ``"contact_force"``: of G_λτ [1/(m s²)]; ``"root_moment"``: of G_Mτ [1/s²];
        ``"static"``: dict of G(0) per channel. Shapes (count,).

    Notes
    -----
    c_n = A N(z_n) / (T² D'(z_n)), with T = √(ρℓ⁴/EI), z_n = −β_n⁴, G = A N/D
    (module Notes), D' = dD/dz from the analytic derivatives of the exact
    P and Q, not from truncated products. For the hub angle N = Q is replaced
    by its value −3P/(εz_n) at the root, which does not cancel; hence
    c_n(root_moment) = I_h ω_n² c_n(hub_angle) to round-off.
    """
    params = _check_params(params)
    big_t = params.time_scale
    omega_hat = theta_roots(params.eps, count) ** 2
    shat = 1j * omega_hat
    f = _beam(shat, derivatives=True)
    z = shat**2
    d_z = f["P_z"] + params.eps / 3.0 * (f["Q"] + z * f["Q_z"])
    scale = 1.0 / (big_t**2 * d_z)
    gain = {
        "hub_angle": params.length / (3.0 * params.EI),
        "contact_force": 1.0 / params.length,
        "root_moment": 1.0,
    }
    # At a root D = P + (ε/3) z Q = 0, so Q = −3P/(εz). Q itself cancels there (its
    # cosh β (sin β − cos β) has sin β − cos β ≈ √2/(εβ³)), losing ~log10(εβ⁴) digits
    # (0.4 % at n = 2000); P does not.
    numerator = {"hub_angle": -3.0 * f["P"] / (params.eps * z), "contact_force": f["Z"], "root_moment": f["P"]}
    out: dict[str, Any] = {"omega": omega_hat / big_t, "static": dict(gain)}
    for name in _OPEN_LOOP_CHANNELS:
        out[name] = (gain[name] * numerator[name] * scale).real  # real on the imaginary axis
    return out


TorqueInput = Callable[[np.ndarray], np.ndarray] | tuple[Sequence[float], Sequence[float]]


def _kink_sum(omega: np.ndarray, t_knots: np.ndarray, jumps: np.ndarray, t_out: np.ndarray) -> np.ndarray:
    """Σ_{t_k <= t_j} J_k sin(ω_n (t_j − t_k)), shape (modes, outputs); modes in blocks."""
    idx = np.searchsorted(t_knots, t_out, side="right") - 1
    out = np.zeros((omega.size, t_out.size))
    block = max(1, int(4_000_000 // max(t_knots.size, 1)))
    valid = idx >= 0
    for i in range(0, omega.size, block):
        w = omega[i : i + block, None]
        acc = np.cumsum(jumps[None, :] * np.exp(-1j * w * t_knots[None, :]), axis=1)
        picked = np.where(valid[None, :], acc[:, np.where(valid, idx, 0)], 0.0)
        out[i : i + block] = (np.exp(1j * w * t_out[None, :]) * picked).imag
    return out


def _modal_foh(omega: np.ndarray, t_knots: np.ndarray, values: np.ndarray, t_out: np.ndarray) -> np.ndarray:
    """e_n(t) = y_n − τ/ω_n² for τ the first-order hold of samples, held after the last one.

    y_n'' + ω_n² y_n = τ, at rest before t_knots[0] = 0. With m_k the slopes
    and Δm_k their jumps (Δm_0 = m_0, the last one −m_{K−2}):
    e_n = −τ_0 cos(ω_n t)/ω_n² − Σ_k Δm_k sin(ω_n (t − t_k))/ω_n³ (exact).
    """
    slopes = np.diff(values) / np.diff(t_knots)
    jumps = np.diff(np.concatenate([[0.0], slopes, [0.0]]))
    w = omega[:, None]
    return -values[0] * np.cos(w * t_out[None, :]) / w**2 - _kink_sum(omega, t_knots, jumps, t_out) / w**3


#: Largest ω_n h of a mode kept on a hold grid of spacing h: the sawtooth of the hold,
#: at 2πm/h >= 2.1 ω_n, stays off resonance. Measured on the raised-cosine ramp with
#: 40 modes: 3e-12 of the peak against 6e-15 with ω_n h <= 1, for a 7 times smaller grid.
_RESOLVED = 3.0


def _modal_callable(
    omega: np.ndarray, res: dict, torque: Callable, t_out: np.ndarray, tau_out: np.ndarray, rtol: float
) -> np.ndarray:
    """e_n(t_out) for a callable torque: first-order hold on bisected grids, Richardson-extrapolated.

    The base grid holds 0, the output times and 256 uniform intervals over
    [0, max t]; each level bisects every interval. The hold error of e_n
    expands in even powers of the spacing h wherever τ is smooth between base nodes (Euler-Maclaurin for the
    kink sum; the output times being nodes, there are no fractional end
    offsets), so (4 e(h/2) − e(h))/3 is O(h⁴) for the modes with ω_n h ≪ 1.
    A mode with ω_n h > 3 is left out at that level: the hold's sawtooth, of
    frequencies 2πm/h, would excite it near resonance; its true contribution
    c_n e_n ~ c_n τ''/ω_n⁴ is small for a smooth τ, and the convergence test
    sees it when it enters. Levels are added until no channel of the
    extrapolated response changes by more than `rtol` times its peak.
    """
    e_all = np.zeros((omega.size, t_out.size))
    t_end = float(t_out.max()) if t_out.size else 0.0
    if t_end == 0.0:  # only t = 0: the response is the static one
        return e_all
    base = np.unique(np.concatenate([[0.0], t_out, np.linspace(0.0, t_end, 257)]))
    base = base[np.concatenate([[True], np.diff(base) > 1e-12 * t_end])]
    weights = np.stack([res[name] for name in _OPEN_LOOP_CHANNELS])
    static = np.array([res["static"][name] for name in _OPEN_LOOP_CHANNELS])[:, None] * tau_out[None, :]
    grid, e_prev, y_prev, change = base, None, None, np.inf
    while True:
        resolved = int(np.count_nonzero(omega * np.diff(grid).max() <= _RESOLVED))
        e = _modal_foh(omega[:resolved], grid, _evaluate_callable(torque, grid), t_out)
        if e_prev is not None:
            m = e_prev.shape[0]  # the modes resolved on the coarser grid
            e_all = np.zeros_like(e_all)
            e_all[:m] = (4.0 * e[:m] - e_prev) / 3.0
            y = static + weights @ e_all
            if y_prev is not None:
                peak = np.maximum(np.abs(y).max(axis=1), np.finfo(float).tiny)
                change = float((np.abs(y - y_prev).max(axis=1) / peak).max())
                if change <= rtol:
                    return e_all
            y_prev = y
        if grid.size > 2**21:
            warnings.warn(
                f"open_loop_response: the callable torque is not converged to rtol={rtol:g} with "
                f"{grid.size - 1} hold intervals (last change {change:.2e} of the peak); give it as "
                "samples (first-order hold) with its kinks as sample times",
                RuntimeWarning,
                stacklevel=3,
            )
            return e_all
        e_prev = e
        grid = np.sort(np.concatenate([grid, 0.5 * (grid[1:] + grid[:-1])]))


def _evaluate_callable(torque: Callable, t: np.ndarray) -> np.ndarray:
    try:
        values = np.asarray(torque(t), dtype=float)
        if values.shape != t.shape:
            values = np.broadcast_to(values, t.shape).astype(float)
    except (TypeError, ValueError):
        values = np.array([float(torque(float(x))) for x in t])
    if not np.all(np.isfinite(values)):
        raise ValueError("torque: the callable returned NaN or infinite values")
    return values


def open_loop_response(
    params: ConstrainedArmParameters,
    torque: TorqueInput,
    t: Any,
    modes: int = 200,
    rtol: float = 1e-10,
) -> dict[str, np.ndarray]:
    """Exact response of the hub + pinned link to a hub torque, from rest.

    y(t) = G(0) τ(t) + Σ_{n<=modes} c_n e_n(t), e_n = y_n − τ/ω_n², where
    y_n'' + ω_n² y_n = τ from rest and c_n are the residue coefficients of
    :func:`open_loop_residues`: the residue expansion at the exact poles
    ±jω_n with the static (mode-acceleration) correction G(0) τ. The system
    is undamped and the e_n are computed in closed form, so no time step
    enters: only the number of modes and, for a callable, its interpolation.

    Parameters
    ----------
    params
        Arm parameters.
    torque
        Hub torque τ [N m]: a callable τ(t) of time [s] (vectorized or scalar),
        applied from t = 0; or samples ``(t_samples, values)`` joined by
        straight lines (first-order hold, measurement.md) and held after the
        last one, applied from ``t_samples[0]``. A nonzero first value is a step.
    t
        Output times [s], 1-D, >= the start of the torque.
    modes
        Number of modes. Measured truncation error, relative to the peak: for
        the raised-cosine ramp (τ'' jumps) it falls like modes^-6.6 (contact
        force), ^-7.3 (root moment), ^-11 (hub angle), 1e-10 at 20 modes for
        the contact force; for a step like modes^-2.5, ^-3, ^-7
        (``docs/exact.md``).
    rtol
        For a callable only. The exact response of the first-order hold of
        τ on a grid holding the output times is computed on bisected grids and
        Richardson-extrapolated in the spacing h until no channel changes by
        more than ``rtol`` times its peak (a warning is issued if 2^21
        intervals do not get there). Modes with ω_n h > 3 on the finest grid
        are left out (the hold would excite them near resonance); those that
        matter above ``rtol`` enter as the grid is refined. A torque with
        kinks is better given as samples with the kinks among them.

    Returns
    -------
    dict
        ``"time"`` [s], ``"hub_torque"`` [N m], ``"hub_angle"`` [rad],
        ``"contact_force"`` [N], ``"root_moment"`` [N m], each shape (n,)
        for n output times.

    Notes
    -----
    For samples (first-order hold) e_n is exact:
    e_n = −τ_0 cos(ω_n t)/ω_n² − Σ_k Δm_k sin(ω_n (t − t_k))/ω_n³, with Δm_k
    the jumps of slope at the sample times, summed for all modes at once as a
    cumulative sum of Δm_k e^{−jω_n t_k}. It is well conditioned: no
    difference of large numbers and no step-by-step recurrence.

    Examples
    --------
    >>> p = ConstrainedArmParameters.nominal()
    >>> r = open_loop_response(p, ([0.0, 0.5], [0.0, 0.9]), np.linspace(0.0, 2.0, 201))
    >>> sorted(r)
    ['contact_force', 'hub_angle', 'hub_torque', 'root_moment', 'time']
    """
    params = _check_params(params)
    t_out = np.atleast_1d(np.asarray(t, dtype=float))
    if t_out.ndim != 1:
        raise ValueError(f"t must be 1-dimensional; got shape {np.shape(t)}")
    if not np.all(np.isfinite(t_out)):
        raise ValueError("t must be finite")
    if isinstance(modes, bool) or not isinstance(modes, (int, np.integer)) or modes < 1:
        raise ValueError(f"modes must be a positive integer; got {modes!r}")
    res = open_loop_residues(params, int(modes))
    omega = res["omega"]

    def combine(tau_out: np.ndarray, e: np.ndarray) -> dict[str, np.ndarray]:
        out = {"time": t_out.copy(), "hub_torque": tau_out}
        for name in _OPEN_LOOP_CHANNELS:
            out[name] = res["static"][name] * tau_out + res[name] @ e
        return out

    if callable(torque):
        if t_out.size and t_out.min() < 0.0:
            raise ValueError(f"t must be >= 0 for a callable torque (applied from t = 0); got min {t_out.min()!r}")
        tau_out = _evaluate_callable(torque, t_out)
        return combine(tau_out, _modal_callable(omega, res, torque, t_out, tau_out, rtol))

    try:
        t_samples, values = (np.asarray(a, dtype=float) for a in torque)
    except (TypeError, ValueError):
        raise TypeError(
            f"torque must be a callable tau(t) or a pair (t_samples, values); got {type(torque).__name__}"
        ) from None
    if t_samples.ndim != 1 or t_samples.shape != values.shape or t_samples.size < 1:
        raise ValueError(
            f"torque samples: t_samples and values must be 1-D of the same length >= 1; "
            f"got shapes {t_samples.shape} and {values.shape}"
        )
    if not (np.all(np.isfinite(t_samples)) and np.all(np.isfinite(values))):
        raise ValueError("torque samples must be finite")
    if np.any(np.diff(t_samples) <= 0):
        raise ValueError("torque samples: t_samples must be strictly increasing")
    t0 = t_samples[0]
    if t_out.size and t_out.min() < t0:
        raise ValueError(f"t must be >= t_samples[0] = {t0!r} (the arm is at rest before); got min {t_out.min()!r}")
    if t_samples.size == 1:  # a step held for ever
        t_samples, values = np.array([t0, t0 + 1.0]), np.array([values[0], values[0]])
    tau_out = np.interp(t_out, t_samples, values)
    return combine(tau_out, _modal_foh(omega, t_samples - t0, values, t_out - t0))


# --------------------------------------------------------------------------- closed loop

#: Modes of the truncated polynomial of eq. 51 whose roots start the Newton
#: iterations; higher degrees are ill-conditioned (coefficients Π ω^-2 span
#: hundreds of decades), and the higher poles start from ±jω_αn instead.
_TRUNCATED_MODES = 8


def _check_gains(k: float, kp: float, kd: float) -> tuple[float, float, float]:
    k = _check_k(k)
    kp, kd = float(kp), float(kd)
    if not (kp > 0 and kd > 0 and math.isfinite(kp) and math.isfinite(kd)):
        raise ValueError(f"kp and kd must be finite and > 0 (eq. 44); got kp={kp!r}, kd={kd!r}")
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
    RuntimeError
        If Newton's method does not converge to `count` distinct poles, or the
        argument principle counts zeros of χ it did not find.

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
        raise RuntimeError(
            f"closed_loop_poles: Newton's method converged to {found.size} distinct poles; {count + 1} are needed"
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
            raise RuntimeError(
                f"closed_loop_poles: χ has {counted} zeros in |ŝ| < {radius:.6g} but {inside} were found; "
                "Newton's method missed some (try other gains or report this case)"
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
