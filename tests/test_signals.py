"""Tests of flexsim.simulate.signals: values, derivatives, continuity, tables and spec errors."""

from __future__ import annotations

import dataclasses
import math
import os
from pathlib import Path

import numpy as np
import pytest

from flexsim.files import measurement
from flexsim.simulate import signals as S
from flexsim.errors import ScenarioError

SHARED = Path(os.environ.get("FLEXSIM_SHARED", Path(__file__).resolve().parents[2] / "shared"))
EXAMPLE_H5 = SHARED / "data" / "example_damped.h5"

LAMBDA_D = {"type": "exponentials", "constant": 1.0, "terms": [[-6.0, 5.0], [5.0, 6.0]]}  # Liu 2016 eq. 58

# Each case: a signal and times inside its smooth pieces (no kinks within 1e-3 s).
SMOOTH_CASES = [
    pytest.param(S.Constant(2.5), np.linspace(-1.0, 1.0, 7), id="constant"),
    pytest.param(S.Ramp(slope=2.0, start=0.1, duration=0.5), np.r_[np.linspace(0.0, 0.09, 4), np.linspace(0.11, 0.59, 9), 0.7], id="ramp"),
    pytest.param(S.RaisedCosineStep(0.9, 0.5, start=0.2), np.linspace(0.0, 1.0, 23), id="raised_cosine_step"),
    pytest.param(S.Smoothstep(0.9, 0.45), np.linspace(-0.1, 0.6, 29), id="smoothstep"),
    pytest.param(S.signal_from_spec(LAMBDA_D, "lambda_d"), np.linspace(0.0, 3.0, 31), id="exponentials"),
    pytest.param(S.Chirp(0.1, 2.0, 200.0, 2.0, start=0.8, taper_in=0.15, taper_out=0.02),
                 np.r_[np.linspace(0.81, 2.79, 101), 0.5, 2.9], id="chirp"),
    pytest.param(S.Multisine((1.0, 7.5, 31.0), (0.2, -0.1, 0.05), (0.0, 1.0, -2.0)), np.linspace(0.0, 1.0, 41), id="multisine"),
    pytest.param(S.Sum((S.Smoothstep(1.0, 0.3), S.Multisine((5.0,), (0.1,)))), np.linspace(0.01, 0.6, 21), id="sum"),
    pytest.param(S.Table([0.0, 0.1, 0.3], [0.0, 1.0, -0.5]), np.array([-0.1, 0.05, 0.15, 0.25, 0.4]), id="table-linear"),
    pytest.param(S.Table([0.0, 0.1, 0.3], [0.0, 1.0, -0.5], "zero_order"), np.array([-0.1, 0.05, 0.15, 0.4]), id="table-zero-order"),
]


@pytest.mark.parametrize("signal, t", SMOOTH_CASES)
def test_derivative_matches_central_difference(signal, t):
    # Central difference with h = 1e-7 s: truncation h²/6·|u'''| and round-off eps·|u|/h are both
    # below 1e-8 of the largest |u'| here (the chirp at 200 Hz has u''' ~ 2e8 N m/s³, u' ~ 1e2 N m/s).
    h = 1e-7
    numerical = (signal(t + h) - signal(t - h)) / (2 * h)
    scale = max(np.max(np.abs(signal.derivative(t))), 1.0)
    np.testing.assert_allclose(signal.derivative(t), numerical, rtol=0, atol=1e-6 * scale)


@pytest.mark.parametrize("signal, t", SMOOTH_CASES)
def test_scalar_and_array_calls_agree(signal, t):
    values = signal(t)
    assert isinstance(values, np.ndarray) and values.shape == t.shape
    assert isinstance(signal(float(t[1])), float) and isinstance(signal.derivative(float(t[1])), float)
    assert signal(float(t[1])) == values[1]
    assert signal(t.reshape(-1, 1)).shape == (t.size, 1)


def test_ramp_then_hold_and_final():
    ramp = S.signal_from_spec({"type": "ramp", "final": 1.5, "start": 1.0, "duration": 2.0}, "x")
    assert ramp.slope == 0.75
    np.testing.assert_array_equal(ramp(np.array([0.0, 1.0, 2.0, 3.0, 10.0])), [0.0, 0.0, 0.75, 1.5, 1.5])
    assert S.Ramp(slope=2.0)(5.0) == 10.0  # duration inf: ramps for ever


@pytest.mark.parametrize(
    "signal, order",
    [(S.RaisedCosineStep(0.9, 0.5, start=0.2), 2), (S.Smoothstep(0.9, 0.5, start=0.2), 3)],
    ids=["raised_cosine_step", "smoothstep"],
)
def test_transition_is_continuous_at_its_ends(signal, order):
    start, end, a = signal.start, signal.start + signal.duration, signal.amplitude
    assert signal(start) == 0.0 and signal(end) == a and signal(end + 10.0) == a  # exact: cos(π) = -1, 10-15+6 = 1
    assert signal.derivative(start) == 0.0 and signal.derivative(end) == 0.0
    # Near the ends the value leaves 0 and reaches a like x^order, x = δ/duration (raised cosine
    # (π²/4) x², C1; smoothstep 10 x³, C2). Next-order terms are relatively π²x²/12 and 1.5 x,
    # at most 0.3 % for x <= 2e-3, so 1 % is a safe bound.
    coefficient = {2: math.pi**2 / 4, 3: 10.0}[order]
    for delta in (1e-4, 1e-3):
        x = delta / signal.duration
        assert signal(start + delta) == pytest.approx(a * coefficient * x**order, rel=1e-2)
        assert a - signal(end - delta) == pytest.approx(a * coefficient * x**order, rel=1e-2)
        assert signal(start - delta) == 0.0 and signal(end + delta) == a


def test_smoothstep_curvature_vanishes_at_ends():
    # u' = 30 s² (1 - s)² is 0 outside [0, 1], so the central difference of u' across an end is
    # 30 h² (1 - h)² / (2 h) <= 15 h -> 0: u'' is continuous (C2). The raised cosine gives π²/4 there (C1).
    h = 1e-4
    step, cosine = S.Smoothstep(1.0, 1.0), S.RaisedCosineStep(1.0, 1.0)
    for t in (0.0, 1.0):
        assert abs(step.derivative(t + h) - step.derivative(t - h)) / (2 * h) <= 15 * h
        assert abs(cosine.derivative(t + h) - cosine.derivative(t - h)) / (2 * h) == pytest.approx(math.pi**2 / 4, rel=1e-6)


def test_exponentials_liu_lambda_d():
    lam = S.signal_from_spec(LAMBDA_D, "lambda_d")
    assert lam(0.0) == 0.0 and lam.derivative(0.0) == 0.0  # 1 - 6 + 5; 30 - 30, exact in floats
    assert lam(1e3) == 1.0 and lam(np.inf) == 1.0
    t = np.linspace(0.0, 2.0, 9)
    np.testing.assert_allclose(lam(t), 1 - 6 * np.exp(-5 * t) + 5 * np.exp(-6 * t), rtol=1e-15, atol=1e-15)


def test_chirp_instantaneous_frequency_and_support():
    chirp = S.Chirp(1.0, 2.0, 10.0, 4.0, start=1.0)
    assert chirp(0.999) == 0.0 and chirp(5.001) == 0.0 and chirp.derivative(0.5) == 0.0
    # Zero crossings of sin φ: φ(τ) = 2π(2τ + τ²) = kπ; the first after τ = 0 is at 2τ + τ² = 1/2.
    tau = -1.0 + math.sqrt(1.5)
    assert abs(chirp(1.0 + tau)) < 1e-14  # round-off of sin near a zero, amplitude 1


def test_chirp_tapers():
    chirp = S.Chirp(1.0, 50.0, 50.0, 1.0, taper_in=0.2, taper_out=0.1)
    t = np.linspace(0.0, 1.0, 100001)
    envelope = np.abs(chirp(t))
    assert chirp(0.0) == 0.0 and abs(chirp(1.0)) < 1e-15
    assert np.max(envelope[t < 0.01]) < 0.01 and np.max(envelope[t > 0.99]) < 0.03
    assert np.max(envelope[(t > 0.4) & (t < 0.6)]) == pytest.approx(1.0, rel=1e-6)  # 100 kHz grid: peak within 1e-6


@pytest.mark.skipif(not EXAMPLE_H5.is_file(), reason=f"shared example {EXAMPLE_H5} not found (set FLEXSIM_SHARED)")
def test_reproduces_example_hub_torque():
    m = measurement.read(EXAMPLE_H5)
    torque = S.signal_from_spec(
        {"type": "sum", "signals": [
            {"type": "smoothstep", "amplitude": 0.9, "duration": 0.45},
            {"type": "chirp", "amplitude": 0.1, "f0": 2.0, "f1": 200.0, "start": 0.8, "duration": 2.0,
             "taper_in": 0.15, "taper_out": 0.02},
        ]},
        "example",
    )
    # data/README.md describes the command in words; this is it to round-off: the chirp phase reaches
    # ~1.3e3 rad, whose rounding (~3e-13 rad) times 0.1 N m is the size of the difference allowed.
    np.testing.assert_allclose(torque(m.time), m.values("hub_torque"), rtol=0, atol=1e-12 * 0.9)


# --------------------------------------------------------------------------- tables


def test_table_hold_modes():
    time, value = [0.0, 1.0, 3.0], [0.0, 2.0, -2.0]
    t = np.array([-1.0, 0.0, 0.5, 1.0, 2.0, 3.0, 4.0])
    linear, zoh = S.Table(time, value), S.Table(time, value, "zero_order")
    np.testing.assert_array_equal(linear(t), [0.0, 0.0, 1.0, 2.0, 0.0, -2.0, -2.0])
    np.testing.assert_array_equal(zoh(t), [0.0, 0.0, 0.0, 2.0, 2.0, -2.0, -2.0])
    np.testing.assert_array_equal(linear.derivative(t), [0.0, 2.0, 2.0, -2.0, -2.0, 0.0, 0.0])  # right-sided
    np.testing.assert_array_equal(zoh.derivative(t), np.zeros(7))
    assert S.Table([1.0], [3.0])(np.array([0.0, 5.0])).tolist() == [3.0, 3.0]


@pytest.mark.parametrize("suffix", [".h5", ".csv"], ids=["h5", "csv"])
def test_table_from_measurement(tmp_path, suffix):
    t = np.linspace(0.0, 1.0, 11)
    m = measurement.Measurement(
        t, [measurement.Channel("hub_torque", t**2, "N m")], "constrained_single_link", input_hold="zero_order"
    )
    measurement.write(m, tmp_path / f"m{suffix}")
    table = S.table_from_measurement(tmp_path / f"m{suffix}", "hub_torque")
    assert table.hold == "zero_order" and table(0.25) == 0.2**2
    spec = {"type": "table", "file": f"m{suffix}", "channel": "hub_torque", "hold": "linear"}
    table = S.signal_from_spec(spec, "inputs.hub_torque", directory=tmp_path)
    assert table.hold == "linear" and table(0.25) == pytest.approx(0.5 * (0.2**2 + 0.3**2), rel=1e-15)
    with pytest.raises(ScenarioError, match=r"m\.(h5|csv): channel 'hub_angle': not in the file; it has 'hub_torque'"):
        S.table_from_measurement(tmp_path / f"m{suffix}", "hub_angle")


# --------------------------------------------------------------------------- registry contract


@pytest.mark.parametrize("cls", list(S.SIGNALS.values()), ids=list(S.SIGNALS))
def test_registry_entry_is_documented(cls):
    assert S.SIGNALS[cls.name] is cls and dataclasses.is_dataclass(cls) and cls.__dataclass_params__.frozen
    keys = [p.name for p in cls.parameters]
    assert {f.name for f in dataclasses.fields(cls)} <= set(keys)
    assert "Parameters\n----------" in cls.__doc__
    for p in cls.parameters:
        assert f"\n{p.name} : " in cls.__doc__ and p.doc, p.name


def test_register_rejects_duplicate_name():
    with pytest.raises(ValueError, match="signal name 'chirp' already registered by Chirp"):
        S.register(type("Other", (S.Signal,), {"name": "chirp", "parameters": ()}))


# --------------------------------------------------------------------------- spec errors


SPEC_ERRORS = [
    ([1.0], r"^w: must be a table with a 'type' key", "not-a-table"),
    ({"amplitude": 1.0}, r"^w: type: missing; give type = one of 'constant', 'ramp'", "type-missing"),
    ({"type": "raised_cosine"}, r"^w: type: unknown signal type 'raised_cosine'; known: .*; did you mean 'raised_cosine_step'\?", "type-unknown"),
    ({"type": "raised_cosine_step", "amplitude": 0.9, "durtion": 0.5},
     r"^w: durtion: unknown key for type 'raised_cosine_step'; allowed keys: 'type', 'amplitude', 'duration', 'start'; did you mean 'duration'\?",
     "key-unknown"),
    ({"type": "chirp", "amplitude": 1.0}, r"^w: type 'chirp': missing required key\(s\) 'f0', 'f1', 'duration'", "keys-missing"),
    ({"type": "constant", "value": "one"}, r"^w: value: must be a number, got 'one'", "not-a-number"),
    ({"type": "constant", "value": True}, r"^w: value: must be a number, got True", "boolean"),
    ({"type": "smoothstep", "amplitude": 1.0, "duration": -0.5}, r"^w: duration: must be finite and > 0 \[s\], got -0.5", "duration-negative"),
    ({"type": "raised_cosine_step", "amplitude": 1.0, "duration": 0.0}, r"^w: duration: must be finite and > 0 \[s\], got 0.0", "duration-zero"),
    ({"type": "ramp", "slope": 1.0, "duration": -1.0}, r"^w: duration: must be > 0 \[s\]", "ramp-duration"),
    ({"type": "ramp", "slope": 1.0, "final": 2.0, "duration": 1.0}, r"^w: slope, final: give exactly one of them", "ramp-both"),
    ({"type": "ramp", "final": 2.0}, r"^w: duration: must be finite and > 0 \[s\], got inf", "ramp-final-no-duration"),
    ({"type": "chirp", "amplitude": 1.0, "f0": 1.0, "f1": 0.0, "duration": 1.0}, r"^w: f1: must be finite and > 0 \[Hz\], got 0.0", "f1-zero"),
    ({"type": "chirp", "amplitude": 1.0, "f0": -1.0, "f1": 2.0, "duration": 1.0}, r"^w: f0: must be finite and >= 0 \[Hz\]", "f0-negative"),
    ({"type": "chirp", "amplitude": 1.0, "f0": 1.0, "f1": 2.0, "duration": 1.0, "taper_in": 0.7, "taper_out": 0.5},
     r"^w: taper_in, taper_out: add up to 1.2 s, more than duration 1.0 s", "tapers-too-long"),
    ({"type": "multisine", "frequencies": [1.0, 2.0], "amplitudes": [1.0]}, r"^w: amplitudes: has 1 entries; expected 2, one per frequency", "multisine-lengths"),
    ({"type": "multisine", "frequencies": [1.0], "amplitudes": [1.0], "phases": [0.0, 1.0]}, r"^w: phases: has 2 entries; expected 1", "phases-length"),
    ({"type": "multisine", "frequencies": [1.0, "x"], "amplitudes": [1.0, 1.0]}, r"^w: frequencies\[1\]: must be a number, got 'x'", "frequency-text"),
    ({"type": "exponentials", "terms": [[1.0, 2.0, 3.0]]}, r"^w: terms\[0\]: must be a pair \[amplitude, rate\], got 3 numbers", "pair-length"),
    ({"type": "exponentials", "terms": [[1.0, -2.0]]}, r"^w: terms\[0\] rate: must be finite and >= 0 \[1/s\], got -2.0", "rate-negative"),
    ({"type": "table", "time": [0.0, 1.0], "value": [1.0]}, r"^w: value: has 1 entries; expected 2, one per time", "table-lengths"),
    ({"type": "table", "time": [0.0, 1.0, 1.0], "value": [1.0, 2.0, 3.0]}, r"^w: time: must increase strictly; it does not at index 2", "table-time"),
    ({"type": "table", "time": [0.0, 1.0], "value": [1.0, 2.0], "hold": "cubic"}, r"^w: hold: 'cubic' is not allowed; expected one of 'linear', 'zero_order'", "table-hold"),
    ({"type": "table", "time": [0.0, 1.0]}, r"^w: value: missing; give time and value, or file and channel", "table-value-missing"),
    ({"type": "table", "time": [0.0], "value": [0.0], "channel": "hub_torque"}, r"^w: time, value, file, channel: give time and value, or", "table-mixed"),
    ({"type": "sum", "signals": [{"type": "constant", "value": 1.0}, {"type": "chirp", "amplitude": 1.0, "f0": 1.0, "f1": -1.0, "duration": 1.0}]},
     r"^w: signals\[1\]: f1: must be finite and > 0 \[Hz\], got -1.0", "sum-nested"),
    ({"type": "sum", "signals": []}, r"^w: signals: is empty; give at least one signal", "sum-empty"),
]


@pytest.mark.parametrize("spec, match", [e[:2] for e in SPEC_ERRORS], ids=[e[2] for e in SPEC_ERRORS])
def test_spec_errors(spec, match):
    with pytest.raises(ScenarioError, match=match):
        S.signal_from_spec(spec, "w")


def test_constructor_errors_name_the_key():
    with pytest.raises(ScenarioError, match=r"^duration: must be finite and > 0 \[s\], got -1.0"):
        S.Smoothstep(1.0, -1.0)
    with pytest.raises(ScenarioError, match=r"^amplitudes: has 2 entries; expected 1"):
        S.Multisine((1.0,), (1.0, 2.0))
