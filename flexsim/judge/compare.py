"""Residuals and metrics per channel: a model's replay set beside a measurement.

For every output channel of the measurement, the residual e = measured −
simulated is judged against the sensor noise σ (the file's ``noise_std``,
or, when the file has none, an estimate from the residual's second
differences, flagged as such):

* **error**: RMS(e)/RMS(measured), and RMS(e)/σ ("in noise units"; 1 is
  the noise floor);
* **where in time**: RMS(e)/σ in consecutive windows; a window fails when
  its RMS exceeds what white noise explains (n_w RMS²/σ² ~ χ²(n_w); the
  threshold is the 1 − 0.001/n_windows quantile, so that a pure-noise
  record flags no window with probability 0.999);
* **where in frequency**: the residual's power spectral density (Welch,
  Hann, 50 % overlap) against the noise floor 2σ²/f_s; a frequency bin
  fails above the 1 − 0.001/n_bins quantile of χ²(ν)/ν, ν the Welch degrees
  of freedom (Welch 1967; Percival & Walden, *Spectral Analysis for Physical
  Applications*, 1993, sec. 6.17); contiguous failing bins make a band;
* **whiteness**: the Ljung-Box statistic of the residual's first 20
  autocorrelations about zero (Ljung & Box, Biometrika 65, 1978; about zero,
  so that an offset is not white); white when p > 0.01;
* **modes**: natural frequencies and damping ratios identified from the
  data by an output-error fit of a modal model (each mode a second-order
  system driven by the measured input, residues and a feed-through by linear
  least squares, the poles by nonlinear least squares; exact discretization
  of the input hold, so no windowing or leakage), beside the model's own
  eigenvalues.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np
import scipy.linalg as la
from scipy import signal as sps
from scipy import stats
from scipy.optimize import least_squares

from flexsim.errors import FlexsimError
from flexsim.judge.configuration import with_measured_configuration
from flexsim.model.form import Model
from flexsim.simulate.replay import Convergence, Replay, blas_threads, discretize, estimate_noise, state_space

#: a model matches a channel "to the noise" when RMS(residual)/noise_std is at most this
NOISE_MATCH = 1.2
#: false-alarm probability of the window and band tests over a whole record
FALSE_ALARM = 1e-3
#: lags of the Ljung-Box whiteness test
LJUNG_BOX_LAGS = 20


def rms(x: np.ndarray) -> float:
    """Root mean square."""
    return float(np.sqrt(np.mean(np.square(x))))


def finite_json(obj):
    """``obj`` with numpy scalars as Python numbers and NaN or infinite floats as None (strict JSON)."""
    if isinstance(obj, (np.floating, float)):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    if isinstance(obj, dict):
        return {k: finite_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [finite_json(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return finite_json(obj.tolist())
    return obj


@dataclass
class Interval:
    """A time window [t_start, t_end] [s] whose residual exceeds the noise; ``peak`` = max RMS/σ in it."""

    t_start: float
    t_end: float
    peak: float


@dataclass
class Band:
    """A frequency band [f_lo, f_hi] [Hz] where the residual PSD exceeds the noise floor.

    ``peak`` is the largest PSD/noise-floor ratio; ``fraction`` the share of the
    residual's power in the band.
    """

    f_lo: float
    f_hi: float
    peak: float
    fraction: float


@dataclass
class ChannelComparison:
    """Metrics of one output channel (module docstring).

    Attributes
    ----------
    name, unit
        Channel name and unit.
    measured, simulated
        The samples, shape (n,).
    noise_std, noise_source
        σ [unit] and ``"file"`` or ``"estimated"``.
    error, error_noise
        RMS(e)/RMS(measured) and RMS(e)/σ.
    window_times, window_ratio, window_threshold
        Window centres [s], RMS(e)/σ per window, and the noise threshold.
    failing
        Merged failing windows.
    frequency, psd, psd_noise, psd_threshold
        Welch frequencies [Hz], residual PSD [unit²/Hz], noise floor, failure threshold (× floor).
    bands
        Failing bands, largest power first.
    ljung_box_p, white, lag1
        Whiteness p-value, verdict, lag-1 autocorrelation.
    """

    name: str
    unit: str
    measured: np.ndarray
    simulated: np.ndarray
    noise_std: float
    noise_source: str
    error: float
    error_noise: float
    window_times: np.ndarray
    window_ratio: np.ndarray
    window_threshold: float
    failing: list[Interval]
    frequency: np.ndarray
    psd: np.ndarray
    psd_noise: float
    psd_threshold: float
    bands: list[Band]
    ljung_box_p: float
    white: bool
    lag1: float

    @property
    def residual(self) -> np.ndarray:
        return self.measured - self.simulated

    @property
    def matches(self) -> bool:
        """RMS(e) within :data:`NOISE_MATCH` noise_std."""
        return self.error_noise <= NOISE_MATCH

    def describe(self) -> str:
        """One sentence: error, where in time and frequency, whiteness."""
        text = f"{self.name}: RMS error {self.error:.3g} of the signal, {self.error_noise:.3g} x noise"
        if self.matches:
            return text + " (at the noise)"
        if self.failing:
            spans = ", ".join(f"{i.t_start:.2f}-{i.t_end:.2f} s" for i in self.failing[:3])
            more = f" and {len(self.failing) - 3} more" if len(self.failing) > 3 else ""
            text += f"; fails in {spans}{more}"
        if self.bands:
            spans = ", ".join(f"{b.f_lo:.3g}-{b.f_hi:.3g} Hz ({100 * b.fraction:.0f} %)" for b in self.bands[:3])
            text += f"; residual power in {spans}"
        text += "; residual white" if self.white else "; residual not white"
        return text

    def to_dict(self) -> dict:
        return {
            "unit": self.unit,
            "error": self.error,
            "error_noise": self.error_noise,
            "noise_std": self.noise_std,
            "noise_source": self.noise_source,
            "matches_noise": self.matches,
            "failing_windows": [[i.t_start, i.t_end, i.peak] for i in self.failing],
            "failing_bands": [[b.f_lo, b.f_hi, b.peak, b.fraction] for b in self.bands],
            "white": self.white,
            "ljung_box_p": self.ljung_box_p,
            "lag1_autocorrelation": self.lag1,
        }


def _merge(flags: np.ndarray, starts: np.ndarray, ends: np.ndarray, values: np.ndarray) -> list[tuple]:
    out = []
    i = 0
    while i < flags.size:
        if flags[i]:
            j = i
            while j + 1 < flags.size and flags[j + 1]:
                j += 1
            out.append((float(starts[i]), float(ends[j]), float(values[i : j + 1].max()), i, j))
            i = j + 1
        else:
            i += 1
    return out


def time_windows(time: np.ndarray, residual: np.ndarray, sigma: float, windows: int = 40):
    """RMS(e)/σ in ``windows`` consecutive windows, the noise threshold and the merged failing windows."""
    n = residual.size
    nw = max(8, min(windows, n // 25))
    edges = np.linspace(0, n, nw + 1).astype(int)
    ratio = np.array([rms(residual[a:b]) / sigma for a, b in zip(edges[:-1], edges[1:])])
    size = int(np.min(np.diff(edges)))
    threshold = math.sqrt(stats.chi2.ppf(1.0 - FALSE_ALARM / nw, size) / size)
    starts = time[edges[:-1]]
    ends = time[np.minimum(edges[1:], n) - 1]
    centres = 0.5 * (starts + ends)
    failing = [Interval(a, b, p) for a, b, p, _, _ in _merge(ratio > threshold, starts, ends, ratio)]
    return centres, ratio, threshold, failing


def residual_spectrum(residual: np.ndarray, fs: float, sigma: float):
    """Welch PSD of the residual, the noise floor 2σ²/f_s, the failure threshold and the failing bands."""
    n = residual.size
    nperseg = int(min(n, 2 ** max(4, int(round(math.log2(max(n / 6.0, 16)))))))
    f, psd = sps.welch(residual, fs=fs, window="hann", nperseg=nperseg, noverlap=nperseg // 2, detrend=False)
    segments = max(1, 1 + (n - nperseg) // (nperseg // 2))
    # equivalent degrees of freedom of Welch's estimate with a Hann window at 50 % overlap (Percival & Walden, 6.17)
    # correlation of adjacent Hann segments at 50 % overlap: 0.167 (Percival & Walden 1993, sec. 6.17)
    dof = 2.0 * segments / (1.0 + 2.0 * 0.167**2 * (1.0 - 1.0 / segments))
    floor = 2.0 * sigma**2 / fs
    threshold = float(stats.chi2.ppf(1.0 - FALSE_ALARM / max(1, f.size), dof) / dof)
    ratio = psd / floor
    df = f[1] - f[0] if f.size > 1 else fs
    total = float(np.sum(psd) * df) or 1.0
    bands = []
    for a, b, peak, i, j in _merge(ratio > threshold, f - 0.5 * df, f + 0.5 * df, ratio):
        bands.append(Band(max(0.0, a), b, peak, float(np.sum(psd[i : j + 1]) * df / total)))
    bands.sort(key=lambda band: -band.fraction)
    return f, psd, floor, threshold, bands


def ljung_box(residual: np.ndarray, lags: int = LJUNG_BOX_LAGS) -> tuple[float, float]:
    """(p-value, lag-1 autocorrelation) of the Ljung-Box test of whiteness.

    The autocorrelations are taken about zero, not about the mean: a
    residual should be zero-mean white noise, so an offset fails the test.
    """
    e = np.asarray(residual, dtype=float)
    n = e.size
    denom = float(np.dot(e, e)) or 1.0
    lags = min(lags, n // 4)
    rho = np.array([float(np.dot(e[:-k], e[k:])) / denom for k in range(1, lags + 1)])
    q = n * (n + 2.0) * float(np.sum(rho**2 / (n - np.arange(1, lags + 1))))
    return float(stats.chi2.sf(q, lags)), float(rho[0])


def channel_comparison(name: str, unit: str, time: np.ndarray, measured: np.ndarray, simulated: np.ndarray,
                       noise_std: float | None) -> ChannelComparison:
    """Metrics of one channel (module docstring)."""
    measured = np.asarray(measured, dtype=float)
    simulated = np.asarray(simulated, dtype=float)
    e = measured - simulated
    if noise_std:
        sigma, source = float(noise_std), "file"
    else:
        sigma, source = estimate_noise(e), "estimated"
        sigma = sigma if sigma > 0 else max(rms(e), 1e-300) * 1e-3
    fs = 1.0 / float(np.median(np.diff(time)))
    centres, ratio, wthr, failing = time_windows(time, e, sigma)
    f, psd, floor, pthr, bands = residual_spectrum(e, fs, sigma)
    p, lag1 = ljung_box(e)
    scale = rms(measured) or 1.0
    return ChannelComparison(
        name=name, unit=unit, measured=measured, simulated=simulated, noise_std=sigma, noise_source=source,
        error=rms(e) / scale, error_noise=rms(e) / sigma, window_times=centres, window_ratio=ratio,
        window_threshold=wthr, failing=failing, frequency=f, psd=psd, psd_noise=floor, psd_threshold=pthr,
        bands=bands, ljung_box_p=p, white=p > 0.01, lag1=lag1,
    )


# --------------------------------------------------------------------------- modes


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


def _modal_basis(time: np.ndarray, U: np.ndarray, omega: np.ndarray, zeta: np.ndarray, hold: str) -> np.ndarray:
    """Responses (x_k, x_k'/ω_k) of x'' + 2ζω x' + ω² x = ω² u for each mode and input, plus u and 1."""
    h = float(time[1] - time[0])
    columns = [_mode_response(w, z, h, U[:, j], hold) for j in range(U.shape[1]) for w, z in zip(omega, zeta)]
    return np.column_stack(columns + [U, np.ones(time.size)])


def _projection_residual(basis: np.ndarray, Y: np.ndarray) -> np.ndarray:
    scale = np.sqrt(np.sum(basis**2, axis=0))
    scale[scale == 0] = 1.0
    Bs = basis / scale
    coef, *_ = np.linalg.lstsq(Bs, Y, rcond=None)
    return Y - Bs @ coef


def identify_modes(time: np.ndarray, U: np.ndarray, Y: np.ndarray, sigma: np.ndarray, guesses: Sequence[dict],
                   hold: str = "linear", initial: str = "rest", max_nfev: int = 30) -> list[dict]:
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

    def resid(theta):
        w, z = np.exp(theta[:K]), np.exp(theta[K:])
        return _projection_residual(_modal_basis(time, U, w, z, hold), Y).ravel()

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
    for sweep in range(2):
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
               sigma: dict[str, float] | None = None, max_modes: int = 6) -> list[dict]:
    """Model modes beside the modes identified from the data (and from the model's replay, when given).

    The modes compared are the model's oscillatory modes inside the band the
    input excites (and below 0.4 f_s), at most ``max_modes``.
    """
    from flexsim.simulate.replay import input_matrix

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
    data = identify_modes(time, U, Y, sig, modes, measurement.input_hold, measurement.initial_state)
    sim = None
    if simulated is not None:
        Ys = np.column_stack([simulated[name] for name in outputs])
        sim = identify_modes(time, U, Ys, sig, modes, measurement.input_hold, measurement.initial_state)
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


# --------------------------------------------------------------------------- comparison


@dataclass
class Comparison:
    """A model's replay beside a measurement, channel by channel.

    Attributes
    ----------
    model_name, model_path, effects
        The model compared (``effects``: declarations applied, as in ``Model.info``).
    measurement_path
        The measurement file.
    time
        Sample times [s].
    channels
        Output channel -> :class:`ChannelComparison`.
    modes
        Mode table (:func:`mode_table`), possibly empty.
    convergence
        How the replay was checked (:class:`flexsim.simulate.replay.Convergence`), or None.
    replay_method
        How the replay was computed.
    skipped
        Measured output channels the model has no counterpart for.
    """

    model_name: str
    model_path: str
    effects: list
    measurement_path: str
    time: np.ndarray
    channels: dict[str, ChannelComparison]
    modes: list[dict] = field(default_factory=list)
    convergence: Convergence | None = None
    replay_method: dict = field(default_factory=dict)
    skipped: list[str] = field(default_factory=list)

    @property
    def error(self) -> float:
        """RMS(e)/RMS(measured) averaged over the output channels."""
        return float(np.mean([c.error for c in self.channels.values()]))

    @property
    def error_noise(self) -> float:
        """RMS(e)/σ averaged over the output channels."""
        return float(np.mean([c.error_noise for c in self.channels.values()]))

    @property
    def matches(self) -> bool:
        """Every channel within :data:`NOISE_MATCH` of its noise."""
        return all(c.matches for c in self.channels.values())

    def verdict(self) -> str:
        """One line: matches the noise, or where it fails."""
        if self.matches:
            return (f"the model matches the measurement to the noise in every channel "
                    f"(RMS residual <= {NOISE_MATCH} noise_std)")
        worst = sorted(self.channels.values(), key=lambda c: -c.error_noise)
        parts = ", ".join(f"{c.name} {c.error_noise:.3g} x noise" for c in worst if not c.matches)
        return f"the model does not match the measurement: {parts}"

    def to_dict(self) -> dict:
        """Every number of the comparison (strict JSON: non-finite values are None)."""
        conv = None
        if self.convergence is not None:
            c = self.convergence
            conv = {"elements": c.elements, "reference_elements": c.reference_elements,
                    "difference_noise": c.difference, "substeps": c.substeps,
                    "substep_difference_noise": c.substep_difference or None,
                    "tolerance_noise": c.tolerance, "converged": c.converged, "history": c.history}
        return finite_json({
            "model": self.model_name,
            "model_path": self.model_path,
            "effects": [{"name": e["name"], **e.get("options", {}), **e.get("parameters", {})} for e in self.effects],
            "measurement": self.measurement_path,
            "verdict": self.verdict(),
            "matches_noise": self.matches,
            "error": self.error,
            "error_noise": self.error_noise,
            "channels": {name: c.to_dict() for name, c in self.channels.items()},
            "modes": self.modes,
            "replay": {**self.replay_method, "convergence": conv},
            "skipped_channels": self.skipped,
        })


def compared_outputs(model: Model, measurement) -> tuple[list[str], list[str]]:
    """(outputs the model can replay, measured outputs it has no channel for).

    A model input recorded as an output (the torque of a closed-loop run) drives the replay and is
    not compared.
    """
    outputs = [name for name in measurement.outputs if name in model.channels and name not in model.inputs]
    skipped = [name for name in measurement.outputs if name not in model.channels]
    if not outputs:
        raise FlexsimError(f"{measurement.source or 'measurement'}: none of its output channels "
                           f"{measurement.outputs} is a channel of the model ({sorted(model.channels)})")
    return outputs, skipped


def check_compatible(model: Model, measurement, where: str = "") -> None:
    """Raise FlexsimError if the measurement is of another arm or lacks the model's inputs."""
    source = measurement.source or "measurement"
    if measurement.arm != model.arm:
        raise FlexsimError(f"{source}: arm {measurement.arm!r} does not match the model's arm {model.arm!r}"
                           f"{f' ({where})' if where else ''}")
    missing = [name for name in model.inputs if name not in measurement.channels]
    if missing:
        raise FlexsimError(f"{source}: the model's input {missing[0]!r} is not an input channel of the measurement; "
                           f"it has {list(measurement.channels)}")
    if not [name for name in measurement.outputs if name not in model.inputs]:
        raise FlexsimError(f"{source}: no output channels to compare")


def compare(model: Model, measurement, replayed: Replay, convergence: Convergence | None = None,
            model_name: str = "model", model_path: str = "", modes: bool = True,
            replay_modes: bool = True) -> Comparison:
    """Metrics of a replay against the measurement (module docstring).

    ``modes`` identifies natural frequencies and damping ratios from the data (a few seconds);
    ``replay_modes`` also from the replay, by the same fit (it shows the identification's own bias).
    """
    outputs, skipped = compared_outputs(model, measurement)
    time = np.asarray(measurement.time)
    channels = {}
    for name in outputs:
        ch = measurement.channels[name]
        channels[name] = channel_comparison(name, ch.unit, time, ch.values, replayed.outputs[name], ch.noise_std)
    table = []
    if modes:
        with blas_threads(1):
            try:
                table = mode_table(model, measurement, outputs,
                                   {n: replayed.outputs[n] for n in outputs} if replay_modes else None,
                                   {n: c.noise_std for n, c in channels.items()})
            except (np.linalg.LinAlgError, ValueError, FloatingPointError):
                table = []
    return Comparison(model_name=model_name, model_path=model_path, effects=list(model.info.get("effects", [])),
                      measurement_path=str(measurement.source or ""), time=time, channels=channels, modes=table,
                      convergence=convergence, replay_method=dict(replayed.method), skipped=skipped)


def compare_spec(spec, measurement, refine: bool = True, tolerance: float = 0.1, max_elements: int = 128,
                 modes: bool = True, progress: Callable[[str], None] | None = None) -> tuple[Comparison, Model]:
    """Build the model of a model file, replay the measurement on a converged mesh, compare.

    Parameters
    ----------
    spec
        A :class:`flexsim.modelfile.ModelSpec`.
    measurement
        A :class:`flexsim.files.measurement.Measurement`.
    refine
        Double the mesh until the replay changes by less than ``tolerance`` noise_std (else only check).
    """
    from dataclasses import replace

    from flexsim.files import modelfile
    from flexsim.simulate.replay import converged_replay

    spec, note = with_measured_configuration(spec, measurement)
    if note and progress is not None:
        progress(note)

    def build(n: int) -> Model:
        return modelfile.build(replace(spec, elements=int(n)))

    first = build(spec.elements)
    check_compatible(first, measurement, spec.path or spec.name)
    outputs, _ = compared_outputs(first, measurement)
    with blas_threads(1):
        replayed, conv, model = converged_replay(build, measurement, spec.elements, outputs, tolerance=tolerance,
                                                 max_elements=max_elements, refine=refine, progress=progress)
    comparison = compare(model, measurement, replayed, conv, spec.name, spec.path or "", modes=modes)
    return comparison, model
