"""Open loop of Liu (2016): natural frequencies, residues at the exact poles, response to a hub torque from rest."""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from flexsim.exact.liu2016.functions import _beam
from flexsim.exact.liu2016.parameters import ConstrainedArmParameters, _check_params
from flexsim.exact.roots import theta_roots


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
