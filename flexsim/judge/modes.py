"""Modal identification: natural frequencies and damping ratios of a model, and identified from input-output data.

The data's modes come from an output-error fit of a modal model (each mode a
second-order system driven by the measured input, residues and a
feed-through by linear least squares, the poles by nonlinear least squares;
exact discretization of the input hold, so no windowing or leakage); the
model's from the eigenvalues of its state matrix (``flexsim.linear.statespace``).
:func:`mode_table` puts them side by side for compare's report.
"""

from __future__ import annotations

import math
from typing import Callable, Sequence

import numpy as np
import scipy.linalg as la
from scipy import signal as sps
from scipy.optimize import least_squares

from flexsim.linear.discretize import discretize
from flexsim.linear.statespace import state_space
from flexsim.model.form import Model
from flexsim.simulate.replay import input_matrix


def model_modes(model: Model, count: int = 12, outputs: Sequence[str] = ()) -> list[dict]:
    """Natural frequencies [Hz] and damping ratios of the model, from the eigenvalues of its state matrix.

    Only oscillatory modes (complex pairs), lowest first; of the linear part when the model has
    nonlinear forces. Damping ratios below 1e-9 in magnitude (round-off of an undamped mode) are 0.
    """
    ss = state_space(model, list(outputs) or [next(iter(model.channels))])
    ev = la.eigvals(ss.A)
    ev = ev[ev.imag > 1e-9 * np.maximum(1.0, np.abs(ev))]
    ev = ev[np.argsort(np.abs(ev))][:count]
    out = []
    for lam in ev:
        zeta = float(-lam.real / abs(lam))
        out.append({"frequency_hz": float(abs(lam) / (2 * math.pi)), "damping_ratio": 0.0 if abs(zeta) < 1e-9 else zeta})
    return out


def excited_band(time: np.ndarray, u: np.ndarray) -> tuple[float, float]:
    """(f_lo, f_hi) [Hz] where the input's rate spectrum is above 1 % of its peak (smoothed over 5 bins)."""
    du = np.diff(u, axis=0)
    if du.ndim > 1:
        du = np.sqrt(np.sum(du**2, axis=1))
    n = du.size
    spec = np.abs(np.fft.rfft(du, n=2 * n))
    spec = np.convolve(spec, np.ones(5) / 5, mode="same")
    f = np.fft.rfftfreq(2 * n, d=float(np.median(np.diff(time))))
    above = np.flatnonzero(spec >= 0.01 * spec.max())
    if above.size == 0:
        return 0.0, 0.0
    return float(f[above[0]]), float(f[above[-1]])


def _mode_response(omega: float, zeta: float, h: float, u: np.ndarray, hold: str) -> np.ndarray:
    """(x, x'/ω) of x'' + 2ζω x' + ω² x = ω² u from rest, exact for the hold, shape (n, 2).

    The exact one-step map x_{k+1} = Φ x_k + G0 u_k + G1 u_{k+1} is a
    second-order recursive filter (its z-transform), run with
    ``scipy.signal.lfilter``: the same numbers as the recurrence, in C.
    """
    A = np.array([[0.0, 1.0], [-omega**2, -2.0 * zeta * omega]])
    B = np.array([[0.0], [omega**2]])
    Phi, G0, G1 = discretize(A, B, h, hold)
    den = np.array([1.0, -np.trace(Phi), np.linalg.det(Phi)])
    # for 2x2 matrices adj(M) = tr(M) I - M, so adj(zI - Phi) = z I - adj(Phi)
    adj1 = np.trace(Phi) * np.eye(2) - Phi
    u_next = np.concatenate([u[1:], u[-1:]])
    out = np.empty((u.size, 2))
    for row in range(2):
        # x_row = [z G0 - adj1 G0]_row / den (u)  +  [z G1 - adj1 G1]_row / den (u_next), one step delayed
        n0 = np.array([0.0, G0[row, 0], -(adj1 @ G0)[row, 0]])
        n1 = np.array([0.0, G1[row, 0], -(adj1 @ G1)[row, 0]])
        out[:, row] = sps.lfilter(n0, den, u) + sps.lfilter(n1, den, u_next)
    out[:, 1] /= omega
    return out


def _modal_basis(time: np.ndarray, U: np.ndarray, omega: np.ndarray, zeta: np.ndarray, hold: str,
                 responses: dict | None = None) -> np.ndarray:
    """Responses (x_k, x_k'/ω_k) of x'' + 2ζω x' + ω² x = ω² u for each mode and input, plus u and 1.

    ``responses``, when given, keeps each mode's response by (input, ω, ζ): a trial that moves one mode
    (a grid point, a finite-difference column) recomputes that mode only; the basis is the same numbers.
    """
    h = float(time[1] - time[0])
    columns = []
    for j in range(U.shape[1]):
        for w, z in zip(omega, zeta):
            key = (j, float(w), float(z))
            col = None if responses is None else responses.get(key)
            if col is None:
                col = _mode_response(w, z, h, U[:, j], hold)
                if responses is not None:
                    if len(responses) >= _RESPONSES_KEPT:
                        responses.clear()
                    responses[key] = col
            columns.append(col)
    return np.column_stack(columns + [U, np.ones(time.size)])


#: mode responses kept by one identification (each n x 2; cleared when full)
_RESPONSES_KEPT = 256


def _projection_residual(basis: np.ndarray, Y: np.ndarray) -> np.ndarray:
    scale = np.sqrt(np.sum(basis**2, axis=0))
    scale[scale == 0] = 1.0
    Bs = basis / scale
    coef, *_ = np.linalg.lstsq(Bs, Y, rcond=None)
    return Y - Bs @ coef


def identify_modes(time: np.ndarray, U: np.ndarray, Y: np.ndarray, sigma: np.ndarray, guesses: Sequence[dict],
                   hold: str = "linear", initial: str = "rest", max_nfev: int = 30,
                   progress: Callable[[str], None] | None = None) -> list[dict]:
    """Natural frequencies and damping ratios from input-output data (output-error modal fit).

    Parameters
    ----------
    time, U, Y
        Uniform sample times [s], inputs (n, n_u) and outputs (n, n_y).
    sigma
        Noise std of each output (weights).
    guesses
        Starting modes ``{"frequency_hz", "damping_ratio"}`` (the model's), lowest first.
    hold, initial
        The measurement's input hold and initial state (equilibrium: offsets removed).
    progress
        Called with a line of text at each stage (the grid passes, the least-squares fit).

    Returns
    -------
    list of dict
        Per mode: ``frequency_hz``, ``frequency_std``, ``damping_ratio``, ``damping_std``,
        ``identified`` (relative uncertainties below 5 % in frequency and 30 % in damping).

    Notes
    -----
    Model: y_c = Σ_k (α_ck x_k + β_ck x_k'/ω_k) + d_c u + e_c, each x_k the response of
    x'' + 2ζ_k ω_k x' + ω_k² x = ω_k² u from rest; α, β, d, e by linear least squares (variable
    projection, Golub & Pereyra, SIAM J. Numer. Anal. 10, 1973), (log ω_k, log ζ_k) by
    ``scipy.optimize.least_squares``. Each frequency stays between the geometric midpoints of its guess
    and its neighbours' (modes keep their order), each damping ratio in [1e-4, 1]; the start is the best
    point of a grid of frequency and damping per mode (two passes). Uncertainties from the Jacobian,
    scaled by the residual variance.
    """
    K = len(guesses)
    if K == 0:
        return []
    U = np.asarray(U, dtype=float)
    Y = np.asarray(Y, dtype=float) / np.asarray(sigma, dtype=float)[None, :]
    if initial == "equilibrium":
        U = U - U[0]
    w0 = np.array([2 * math.pi * g["frequency_hz"] for g in guesses])
    z0 = np.array([min(max(g["damping_ratio"], 0.02), 0.9) for g in guesses])

    responses: dict = {}

    def resid(theta):
        w, z = np.exp(theta[:K]), np.exp(theta[K:])
        return _projection_residual(_modal_basis(time, U, w, z, hold, responses), Y).ravel()

    # each mode's frequency stays between the geometric midpoints to its neighbours, so modes keep their order
    edges = np.sqrt(w0[:-1] * w0[1:])
    w_lo = np.concatenate([[0.6 * w0[0]], edges])
    w_hi = np.concatenate([edges, [1.6 * w0[-1]]])
    # underdamped modes only (an overdamped pair is no resonance to identify)
    lo = np.concatenate([np.log(w_lo), np.full(K, math.log(1e-4))])
    hi = np.concatenate([np.log(w_hi), np.full(K, math.log(1.0))])
    theta = np.concatenate([np.log(w0), np.log(z0)])
    # a start in the right basin: a grid over (frequency, damping) of each mode in turn, lowest first, twice
    # (the second pass sees the other modes where the first put them)
    say = progress or (lambda text: None)
    for sweep in range(2):
        say(f"identifying {K} modes: grid pass {sweep + 1}/2 ({K * 46} fits of the modal basis)")
        for k in range(K):
            best, best_cost = (theta[k], theta[K + k]), float(np.sum(resid(theta) ** 2))
            for lw in np.linspace(lo[k], hi[k], 11)[1:-1]:
                for z in (0.003, 0.02, 0.08, 0.3, 0.8):
                    trial = theta.copy()
                    trial[k], trial[K + k] = lw, math.log(z)
                    cost = float(np.sum(resid(trial) ** 2))
                    if cost < best_cost:
                        best, best_cost = (lw, math.log(z)), cost
            theta[k], theta[K + k] = best
    theta = np.clip(theta, lo + 1e-9, hi - 1e-9)
    say(f"identifying {K} modes: least squares on {2 * K} frequencies and damping ratios")
    sol = least_squares(resid, theta, bounds=(lo, hi), diff_step=1e-5, max_nfev=max_nfev, x_scale=1.0)
    J = sol.jac
    dof = max(1, sol.fun.size - sol.x.size)
    s2 = float(np.sum(sol.fun**2)) / dof
    try:
        cov = la.pinv(J.T @ J) * s2
        std = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    except (la.LinAlgError, ValueError):
        std = np.full(2 * K, np.inf)
    out = []
    for k in range(K):
        f = math.exp(sol.x[k]) / (2 * math.pi)
        z = math.exp(sol.x[K + k])
        sf, sz = float(f * std[k]), float(z * std[K + k])
        at_bound = (abs(sol.x[k] - lo[k]) < 1e-6 or abs(sol.x[k] - hi[k]) < 1e-6
                    or abs(sol.x[K + k] - hi[K + k]) < 1e-6)
        out.append({"frequency_hz": f, "frequency_std": sf, "damping_ratio": z, "damping_std": sz,
                    "identified": bool(sf < 0.05 * f and sz < 0.3 * z and not at_bound)})
    return sorted(out, key=lambda mode: mode["frequency_hz"])


def mode_table(model: Model, measurement, outputs: Sequence[str], simulated: dict[str, np.ndarray] | None = None,
               sigma: dict[str, float] | None = None, max_modes: int = 6,
               progress: Callable[[str], None] | None = None) -> list[dict]:
    """Model modes beside the modes identified from the data (and from the model's replay, when given).

    The modes compared are the model's oscillatory modes inside the band the
    input excites (and below 0.4 f_s), at most ``max_modes``. ``progress`` is
    called with a line of text at each stage of each identification.
    """
    time = np.asarray(measurement.time)
    if np.any(np.abs(np.diff(time) - (time[1] - time[0])) > 1e-9 * (time[1] - time[0])):
        return []
    U = input_matrix(model, measurement)
    fs = 1.0 / (time[1] - time[0])
    f_lo, f_hi = excited_band(time, U)
    modes = [m for m in model_modes(model, 24, outputs) if m["frequency_hz"] <= min(1.1 * f_hi, 0.4 * fs)]
    modes = modes[:max_modes]
    if not modes:
        return []
    sig = np.array([(sigma or {}).get(name) or measurement.channels[name].noise_std or 1.0 for name in outputs])
    Y = np.column_stack([measurement.channels[name].values for name in outputs])
    say = progress or (lambda text: None)
    data = identify_modes(time, U, Y, sig, modes, measurement.input_hold, measurement.initial_state,
                          progress=lambda text: say(f"data: {text}"))
    sim = None
    if simulated is not None:
        Ys = np.column_stack([simulated[name] for name in outputs])
        sim = identify_modes(time, U, Ys, sig, modes, measurement.input_hold, measurement.initial_state,
                             progress=lambda text: say(f"replay: {text}"))
    table = []
    for k, mode in enumerate(modes):
        row = {"mode": k + 1, "model_frequency_hz": mode["frequency_hz"], "model_damping_ratio": mode["damping_ratio"],
               "data_frequency_hz": data[k]["frequency_hz"], "data_frequency_std": data[k]["frequency_std"],
               "data_damping_ratio": data[k]["damping_ratio"], "data_damping_std": data[k]["damping_std"],
               "identified": data[k]["identified"]}
        if sim is not None:
            row["replay_frequency_hz"] = sim[k]["frequency_hz"]
            row["replay_damping_ratio"] = sim[k]["damping_ratio"]
        table.append(row)
    return table
