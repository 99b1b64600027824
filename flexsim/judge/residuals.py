"""Residual statistics of one channel: error in noise units, where in time and in frequency it fails, whiteness.

For an output channel, the residual e = measured − simulated is judged
against the sensor noise σ (the file's ``noise_std``, or, when the file has
none, an estimate from the residual's second differences, flagged as such):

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
  so that an offset is not white); white when p > 0.01.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
from scipy import signal as sps
from scipy import stats

#: a model matches a channel "to the noise" when RMS(residual)/noise_std is at most this
NOISE_MATCH = 1.2
#: false-alarm probability of the window and band tests over a whole record
FALSE_ALARM = 1e-3
#: lags of the Ljung-Box whiteness test
LJUNG_BOX_LAGS = 20


def rms(x: np.ndarray) -> float:
    """Root mean square."""
    return float(np.sqrt(np.mean(np.square(x))))


def estimate_noise(residual: np.ndarray) -> float:
    """Noise std estimated from second differences: for white noise var(Δ²e) = 6σ² (robust: MAD)."""
    d2 = np.diff(np.asarray(residual, dtype=float), 2)
    mad = float(np.median(np.abs(d2 - np.median(d2))))
    return 1.4826 * mad / math.sqrt(6.0)


def channel_scales(measurement, names: Sequence[str], simulated: dict[str, np.ndarray] | None = None
                   ) -> tuple[dict[str, float], dict[str, str]]:
    """Noise scale of each channel: its noise_std, or (not given) an estimate from the residual's second differences."""
    scale, kind = {}, {}
    for name in names:
        ch = measurement.channels[name]
        if ch.noise_std:
            scale[name], kind[name] = float(ch.noise_std), "noise_std"
            continue
        values = np.asarray(ch.values, dtype=float)
        resid = values - simulated[name] if simulated is not None else values
        floor = 1e-9 * (float(np.sqrt(np.mean(values**2))) or 1.0)
        scale[name], kind[name] = max(estimate_noise(resid), floor), "estimated noise"
    return scale, kind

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
    if lags < 1:  # fewer than 4 samples: no lag to test (the p-value and lag-1 autocorrelation are undefined)
        return float("nan"), float("nan")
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

