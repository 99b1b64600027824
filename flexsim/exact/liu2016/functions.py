"""The five entire functions P, Q, Z, R, Δ of Liu (2016), Appendix A1-A4 and eq. 38, stable for all |s|.

See the Notes of :mod:`flexsim.exact.liu2016`: they are summed from their Taylor series for |β| < 1.5 and
from scaled exponentials beyond, all times one factor e^{−μ} that cancels in every ratio.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from flexsim.exact.liu2016.parameters import ConstrainedArmParameters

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


def _torque_factor(eps: float, shat: np.ndarray, f: dict[str, np.ndarray]) -> np.ndarray:
    """P + (ε/3) ŝ² Q: the torque side of the open-loop denominator (eqs. 29, 33), scaled as P and Q."""
    return f["P"] + eps / 3.0 * shat**2 * f["Q"]

