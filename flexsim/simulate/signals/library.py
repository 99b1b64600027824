"""The library of input signal types: steps, ramps, sweeps, sums of exponentials and sines, tables.

Each type registers itself with :func:`flexsim.simulate.signals.base.register`.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from flexsim.errors import ScenarioError
from flexsim.files.measurement import read
from flexsim.registry import REQUIRED, Parameter
from flexsim.simulate.signals.base import (Signal, _check, _choices, _did_you_mean, _finite, _nonnegative, _param,
                                           _positive, register)


# --------------------------------------------------------------------------- elementary signals


def _unit_interval(t: np.ndarray, start: float, duration: float) -> np.ndarray:
    """Normalized time s = (t - start) / duration clipped to [0, 1]."""
    return np.clip((t - start) / duration, 0.0, 1.0)


def _inside(t: np.ndarray, start: float, duration: float) -> np.ndarray:
    """True on [start, start + duration), where the derivatives below are taken (right-sided)."""
    return (t >= start) & (t < start + duration)


@register
@dataclass(frozen=True)
class Constant(Signal):
    """Constant value."""

    name: ClassVar[str] = "constant"
    parameters: ClassVar[tuple[Parameter, ...]] = (_param("value", "u", REQUIRED, "Value at all times."),)

    value: float

    def __post_init__(self) -> None:
        _finite("value", self.value, "u")

    def _value(self, t: np.ndarray) -> np.ndarray:
        return np.full_like(t, self.value)

    def _derivative(self, t: np.ndarray) -> np.ndarray:
        return np.zeros_like(t)


@register
@dataclass(frozen=True)
class Ramp(Signal):
    """Linear ramp from 0 at `start`, with slope `slope` during `duration`, then held.

    A spec gives `slope` or `final` (= slope · duration, needs a finite duration).

    Notes
    -----
    u(t) = slope · clip(t − start, 0, duration).
    """

    name: ClassVar[str] = "ramp"
    parameters: ClassVar[tuple[Parameter, ...]] = (
        _param("slope", "u/s", None, "Rate of change during the ramp; give this or `final`."),
        _param("final", "u", None, "Value held after the ramp; give this or `slope`."),
        _param("start", "s", 0.0, "Time the ramp begins; 0 before."),
        _param("duration", "s", math.inf, "Length of the ramp; inf ramps for ever."),
    )

    slope: float
    start: float = 0.0
    duration: float = math.inf

    def __post_init__(self) -> None:
        _finite("slope", self.slope, "u/s")
        _finite("start", self.start, "s")
        _check(self.duration > 0.0, "duration", f"must be > 0 [s] (inf for no hold), got {self.duration!r}")

    @classmethod
    def _build(cls, values: dict[str, Any], directory: Path | None) -> Ramp:
        slope, final = values.pop("slope"), values.pop("final")
        if (slope is None) == (final is None):
            raise ScenarioError("slope, final: give exactly one of them")
        if final is not None:
            _finite("final", final, "u")
            _positive("duration", values["duration"], "s")
            slope = final / values["duration"]
        return cls(slope=slope, **values)

    def _value(self, t: np.ndarray) -> np.ndarray:
        return self.slope * np.clip(t - self.start, 0.0, self.duration)

    def _derivative(self, t: np.ndarray) -> np.ndarray:
        return np.where(_inside(t, self.start, self.duration), self.slope, 0.0)


class _Transition(Signal):
    """0 before `start`, `amplitude` after `start + duration`, a smooth shape between."""

    amplitude: float
    duration: float
    start: float

    parameters: ClassVar[tuple[Parameter, ...]] = (
        _param("amplitude", "u", REQUIRED, "Value reached at start + duration and held."),
        _param("duration", "s", REQUIRED, "Length of the transition, > 0."),
        _param("start", "s", 0.0, "Time the transition begins; 0 before."),
    )

    def __post_init__(self) -> None:
        _finite("amplitude", self.amplitude, "u")
        _positive("duration", self.duration, "s")
        _finite("start", self.start, "s")

    def _value(self, t: np.ndarray) -> np.ndarray:
        return self.amplitude * self._shape(_unit_interval(t, self.start, self.duration))

    def _derivative(self, t: np.ndarray) -> np.ndarray:
        s = _unit_interval(t, self.start, self.duration)
        slope = self.amplitude / self.duration * self._shape_slope(s)
        return np.where(_inside(t, self.start, self.duration), slope, 0.0)

    @staticmethod
    def _shape(s: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    @staticmethod
    def _shape_slope(s: np.ndarray) -> np.ndarray:
        raise NotImplementedError


@register
@dataclass(frozen=True)
class RaisedCosineStep(_Transition):
    """Step 0 → `amplitude` along a raised cosine (C1: zero slope at both ends).

    Notes
    -----
    u = amplitude · (1 − cos(π s)) / 2, s = clip((t − start) / duration, 0, 1).
    """

    name: ClassVar[str] = "raised_cosine_step"

    amplitude: float
    duration: float
    start: float = 0.0

    @staticmethod
    def _shape(s: np.ndarray) -> np.ndarray:
        return 0.5 * (1.0 - np.cos(np.pi * s))

    @staticmethod
    def _shape_slope(s: np.ndarray) -> np.ndarray:
        return 0.5 * np.pi * np.sin(np.pi * s)


@register
@dataclass(frozen=True)
class Smoothstep(_Transition):
    """Step 0 → `amplitude` along the quintic smoothstep (C2: zero slope and curvature at both ends).

    The hub-torque ramp of ``shared/data/example_damped``.

    Notes
    -----
    u = amplitude · (10 s³ − 15 s⁴ + 6 s⁵), s = clip((t − start) / duration, 0, 1);
    the quintic with u(0) = u'(0) = u''(0) = 0 and u(1) = 1, u'(1) = u''(1) = 0
    (Perlin 2002, "Improving noise", smootherstep).
    """

    name: ClassVar[str] = "smoothstep"

    amplitude: float
    duration: float
    start: float = 0.0

    @staticmethod
    def _shape(s: np.ndarray) -> np.ndarray:
        # Evaluated through the symmetry p(s) = 1 - p(1 - s) above s = 1/2 (1 - s is exact there),
        # so the value never overshoots the amplitude by round-off and is exactly 1 at s = 1.
        def p(x: np.ndarray) -> np.ndarray:
            return x**3 * (10.0 + x * (-15.0 + 6.0 * x))
        return np.where(s <= 0.5, p(s), 1.0 - p(1.0 - s))

    @staticmethod
    def _shape_slope(s: np.ndarray) -> np.ndarray:
        return 30.0 * s**2 * (1.0 - s) ** 2


@register
@dataclass(frozen=True)
class Exponentials(Signal):
    """Constant plus decaying exponentials.

    Liu (2016) eq. 58, the desired contact force λ_d(t) = 1 − 6 e^{−5t} + 5 e^{−6t} [N],
    is ``constant = 1.0, terms = [[-6.0, 5.0], [5.0, 6.0]]``.

    Notes
    -----
    u(t) = constant + Σ_i a_i exp(−r_i t) for the pairs (a_i, r_i) of `terms`.
    """

    name: ClassVar[str] = "exponentials"
    parameters: ClassVar[tuple[Parameter, ...]] = (
        _param("constant", "u", 0.0, "Value approached as t → ∞."),
        _param("terms", "u, 1/s", (), "Pairs [amplitude a_i, decay rate r_i >= 0].", "pairs"),
    )

    constant: float = 0.0
    terms: tuple[tuple[float, float], ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "terms", tuple((float(a), float(r)) for a, r in self.terms))
        _finite("constant", self.constant, "u")
        for i, (a, r) in enumerate(self.terms):
            _finite(f"terms[{i}] amplitude", a, "u")
            _nonnegative(f"terms[{i}] rate", r, "1/s")

    def _value(self, t: np.ndarray) -> np.ndarray:
        return self.constant + sum((a * np.exp(-r * t) for a, r in self.terms), np.zeros_like(t))

    def _derivative(self, t: np.ndarray) -> np.ndarray:
        return sum((-a * r * np.exp(-r * t) for a, r in self.terms), np.zeros_like(t))


@register
@dataclass(frozen=True)
class Chirp(Signal):
    """Linear chirp (swept sine) from `f0` to `f1` during [start, start + duration], 0 outside.

    Raised-cosine tapers fade it in over `taper_in` and out over `taper_out`,
    as the chirp of ``shared/data/example_damped`` (2 → 200 Hz, tapers 0.15 s, 0.02 s).

    Notes
    -----
    With τ = t − start and D = duration, u = amplitude · w(τ) · sin φ(τ),
    φ(τ) = 2π (f0 τ + (f1 − f0) τ² / (2 D)), so the instantaneous frequency
    φ'/2π goes linearly from f0 to f1. The window w is (1 − cos(π τ/taper_in))/2
    over the first `taper_in`, (1 − cos(π (D − τ)/taper_out))/2 over the last
    `taper_out`, 1 between.
    """

    name: ClassVar[str] = "chirp"
    parameters: ClassVar[tuple[Parameter, ...]] = (
        _param("amplitude", "u", REQUIRED, "Amplitude of the sine."),
        _param("f0", "Hz", REQUIRED, "Frequency at the start, >= 0."),
        _param("f1", "Hz", REQUIRED, "Frequency at the end, > 0."),
        _param("duration", "s", REQUIRED, "Length of the sweep, > 0."),
        _param("start", "s", 0.0, "Time the sweep begins."),
        _param("taper_in", "s", 0.0, "Length of the raised-cosine fade-in."),
        _param("taper_out", "s", 0.0, "Length of the raised-cosine fade-out."),
    )

    amplitude: float
    f0: float
    f1: float
    duration: float
    start: float = 0.0
    taper_in: float = 0.0
    taper_out: float = 0.0

    def __post_init__(self) -> None:
        _finite("amplitude", self.amplitude, "u")
        _nonnegative("f0", self.f0, "Hz")
        _positive("f1", self.f1, "Hz")
        _positive("duration", self.duration, "s")
        _finite("start", self.start, "s")
        _nonnegative("taper_in", self.taper_in, "s")
        _nonnegative("taper_out", self.taper_out, "s")
        _check(
            self.taper_in + self.taper_out <= self.duration, "taper_in, taper_out",
            f"add up to {self.taper_in + self.taper_out!r} s, more than duration {self.duration!r} s",
        )

    def _phase(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Phase φ [rad] and its rate φ' [rad/s] at time τ [s] into the sweep."""
        sweep = (self.f1 - self.f0) / self.duration  # [Hz/s]
        phase = 2.0 * np.pi * (self.f0 * tau + 0.5 * sweep * tau**2)
        return phase, 2.0 * np.pi * (self.f0 + sweep * tau)

    def _window(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Taper w and its derivative w' [1/s] at time τ [s] into the sweep."""
        w, dw = np.ones_like(tau), np.zeros_like(tau)
        for length, x, sign in ((self.taper_in, tau, 1.0), (self.taper_out, self.duration - tau, -1.0)):
            if length > 0.0:
                edge = x < length
                s = np.clip(x / length, 0.0, 1.0)
                w = np.where(edge, 0.5 * (1.0 - np.cos(np.pi * s)), w)
                dw = np.where(edge, sign * 0.5 * np.pi / length * np.sin(np.pi * s), dw)
        return w, dw

    def _value(self, t: np.ndarray) -> np.ndarray:
        tau = t - self.start
        phase, _ = self._phase(tau)
        w, _ = self._window(tau)
        inside = (tau >= 0.0) & (tau <= self.duration)
        return np.where(inside, self.amplitude * w * np.sin(phase), 0.0)

    def _derivative(self, t: np.ndarray) -> np.ndarray:
        tau = t - self.start
        phase, rate = self._phase(tau)
        w, dw = self._window(tau)
        slope = self.amplitude * (dw * np.sin(phase) + w * rate * np.cos(phase))
        return np.where(_inside(t, self.start, self.duration), slope, 0.0)


@register
@dataclass(frozen=True)
class Multisine(Signal):
    """Sum of sines.

    Notes
    -----
    u(t) = Σ_k a_k sin(2π f_k t + φ_k).
    """

    name: ClassVar[str] = "multisine"
    parameters: ClassVar[tuple[Parameter, ...]] = (
        _param("frequencies", "Hz", REQUIRED, "Frequencies f_k, each >= 0.", "numbers"),
        _param("amplitudes", "u", REQUIRED, "Amplitudes a_k, one per frequency.", "numbers"),
        _param("phases", "rad", None, "Phases φ_k, one per frequency; zeros if not given.", "numbers"),
    )

    frequencies: tuple[float, ...]
    amplitudes: tuple[float, ...]
    phases: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        n = len(self.frequencies)
        phases = (0.0,) * n if self.phases is None else self.phases
        for key, values in (("amplitudes", self.amplitudes), ("phases", phases)):
            _check(len(values) == n, key, f"has {len(values)} entries; expected {n}, one per frequency")
        _check(n > 0, "frequencies", "is empty; give at least one frequency")
        for key, values, unit in (("frequencies", self.frequencies, "Hz"), ("amplitudes", self.amplitudes, "u"),
                                  ("phases", phases, "rad")):
            object.__setattr__(self, key, tuple(float(v) for v in values))
            for i, v in enumerate(getattr(self, key)):
                (_nonnegative if key == "frequencies" else _finite)(f"{key}[{i}]", v, unit)

    def _terms(self) -> zip:
        return zip(2.0 * np.pi * np.asarray(self.frequencies), self.amplitudes, self.phases)

    def _value(self, t: np.ndarray) -> np.ndarray:
        return sum((a * np.sin(w * t + p) for w, a, p in self._terms()), np.zeros_like(t))

    def _derivative(self, t: np.ndarray) -> np.ndarray:
        return sum((a * w * np.cos(w * t + p) for w, a, p in self._terms()), np.zeros_like(t))


@register
@dataclass(frozen=True)
class Sum(Signal):
    """Sum of signals, e.g. a smoothstep ramp plus a chirp."""

    name: ClassVar[str] = "sum"
    parameters: ClassVar[tuple[Parameter, ...]] = (
        _param("signals", "", REQUIRED, "Signal tables to add, each with its own type.", "signals"),
    )

    signals: tuple[Signal, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "signals", tuple(self.signals))
        _check(len(self.signals) > 0, "signals", "is empty; give at least one signal")
        for i, signal in enumerate(self.signals):
            _check(isinstance(signal, Signal), f"signals[{i}]", f"is {signal!r}, not a Signal")

    def _value(self, t: np.ndarray) -> np.ndarray:
        return sum((s._value(t) for s in self.signals), np.zeros_like(t))

    def _derivative(self, t: np.ndarray) -> np.ndarray:
        return sum((s._derivative(t) for s in self.signals), np.zeros_like(t))


# --------------------------------------------------------------------------- tabulated signals


HOLDS = ("linear", "zero_order")


@register
@dataclass(frozen=True, eq=False)
class Table(Signal):
    """Tabulated signal between samples, e.g. a measured input replayed.

    A spec gives ``time`` and ``value``, or ``file`` (a measurement file of
    ``shared/formats/measurement.md``) and ``channel``; then `hold` defaults to
    the file's ``input_hold``.

    Notes
    -----
    ``hold = "linear"``: the straight line between samples (first-order hold);
    ``"zero_order"``: the value of the latest sample at or before t. Before the
    first sample and after the last the end values are held. The derivative is
    the slope of the segment (right-sided at samples); for the zero-order hold
    it is 0, which leaves out the impulses at the steps.
    """

    name: ClassVar[str] = "table"
    parameters: ClassVar[tuple[Parameter, ...]] = (
        _param("time", "s", None, "Sample times, strictly increasing.", "numbers"),
        _param("value", "u", None, "Values at the sample times, one per time.", "numbers"),
        _param("hold", "", None, "'linear' or 'zero_order'; default 'linear' (or the file's input_hold).", "text"),
        _param("file", "", None, "Measurement file to take time and value from (a relative path is "
              "taken from `directory` of signal_from_spec).", "text"),
        _param("channel", "", None, "Channel of `file` to replay, e.g. 'hub_torque'.", "text"),
    )

    time: np.ndarray
    value: np.ndarray
    hold: str = "linear"

    def __post_init__(self) -> None:
        time, value = np.array(self.time, dtype=float), np.array(self.value, dtype=float)
        _check(time.ndim == 1 and time.size > 0, "time", f"must be a non-empty 1-D array, got shape {time.shape}")
        _check(value.shape == time.shape, "value", f"has {value.size} entries; expected {time.size}, one per time")
        _check(bool(np.all(np.isfinite(time))), "time", "must be finite")
        _check(bool(np.all(np.isfinite(value))), "value", "must be finite")
        steps = np.flatnonzero(np.diff(time) <= 0.0)
        first = steps[0] + 1 if steps.size else 0
        _check(steps.size == 0, "time", f"must increase strictly; it does not at index {first}")
        _check(self.hold in HOLDS, "hold", f"{self.hold!r} is not allowed; expected one of {_choices(HOLDS)}")
        for key, array in (("time", time), ("value", value)):
            array.setflags(write=False)
            object.__setattr__(self, key, array)

    @classmethod
    def _build(cls, values: dict[str, Any], directory: Path | None) -> Table:
        path, channel, hold = values.pop("file"), values.pop("channel"), values.pop("hold")
        if path is None and channel is None:
            missing = [key for key in ("time", "value") if values[key] is None]
            if missing:
                raise ScenarioError(f"{', '.join(missing)}: missing; give time and value, or file and channel")
            return cls(values["time"], values["value"], hold or "linear")
        if values["time"] is not None or values["value"] is not None or path is None or channel is None:
            raise ScenarioError("time, value, file, channel: give time and value, or file and channel")
        if directory is not None and not Path(path).is_absolute():
            path = directory / path
        return table_from_measurement(path, channel, hold)

    def _segment(self, t: np.ndarray) -> np.ndarray:
        """Index of the latest sample at or before `t` (-1 before the first)."""
        return np.searchsorted(self.time, t, side="right") - 1

    def _value(self, t: np.ndarray) -> np.ndarray:
        if self.hold == "linear":
            return np.interp(t, self.time, self.value)
        return self.value[np.clip(self._segment(t), 0, self.time.size - 1)]

    def _derivative(self, t: np.ndarray) -> np.ndarray:
        if self.hold == "zero_order" or self.time.size < 2:
            return np.zeros_like(t)
        slopes = np.diff(self.value) / np.diff(self.time)
        i = self._segment(t)
        inside = (i >= 0) & (i < slopes.size)
        return np.where(inside, slopes[np.clip(i, 0, slopes.size - 1)], 0.0)


def table_from_measurement(path: str | os.PathLike, channel: str, hold: str | None = None) -> Table:
    """Table signal replaying one channel of a measurement file.

    Parameters
    ----------
    path
        Measurement file (HDF5 or CSV), read with :func:`flexsim.files.measurement.read`.
    channel
        Channel name, e.g. ``"hub_torque"``.
    hold
        ``"linear"`` or ``"zero_order"``; None takes the file's ``input_hold``,
        the hold the experiment was commanded with.

    Raises
    ------
    MeasurementFormatError
        If the file is not a valid measurement.
    ScenarioError
        If the file has no channel `channel`.
    """
    measurement = read(path)
    if channel not in measurement.channels:
        names = list(measurement.channels)
        raise ScenarioError(
            f"{path}: channel {channel!r}: not in the file; it has {_choices(names)}{_did_you_mean(channel, names)}"
        )
    return Table(measurement.time, measurement.values(channel), hold or measurement.input_hold)
