"""Exact transfer functions of Liu (2016), eqs. 29, 34, 37, 39-41, in the physical Laplace variable s [rad/s]."""

from __future__ import annotations

from typing import Any

import numpy as np

from flexsim.exact.liu2016.functions import _beam, _shape_like, _shat, _torque_factor
from flexsim.exact.liu2016.parameters import ConstrainedArmParameters, _check_k, _check_params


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
