"""Diagnose round trips: measured runs synthesized with one hidden effect at a random value, plus sensor noise.

Each hidden effect of the built-in list is drawn at random (seeded) inside a range where it is visible above
the noise; diagnose must name it, recover its parameter within 10 %, and the model with it applied must match
every channel within 1.5 x noise. Without a hidden effect the verdict is "none"; with an effect no candidate
can represent (a sensor offset) it is "unexplained". Records are short (1 s at 2 kHz) and meshes coarse (6
elements, the same in the synthesis and the fit: the mesh is a property of the model, not of the test), so
that the whole file runs in well under a minute; benchmarks/bench_diagnose.py runs the full-size study.
"""

from __future__ import annotations

import tomllib
import json
import re
import shutil

import numpy as np
import pytest

from flexsim.cli import app as cli
from flexsim.files import history, modelfile
from flexsim.model.arms import ARMS
from flexsim.cli import compare as compare_cmd
from flexsim.cli import diagnose as diagnose_cmd
from flexsim.judge.diagnose import NOISE_MATCH, diagnose
from flexsim.model.effects import apply_effects
from flexsim.files.measurement import Channel, Measurement, read, write
from flexsim.pool import blas_threads
from flexsim.simulate.replay import synthesize

PARAMS = {"link.length": 0.9, "link.mass_per_length": 0.405, "link.EI": 2.9046, "hub.inertia": 0.01}
NOISE = {"hub_angle": 1e-5, "contact_force": 2e-3, "root_moment": 2e-3}  # as shared/data/example_damped.h5
ELEMENTS = 6
MODEL = """
arm = "constrained_single_link"
name = "nominal"
[link]
length = 0.9
mass_per_length = 0.405
EI = 2.9046
[hub]
inertia = 0.01
[mesh]
elements = {elements}
"""

rng = np.random.default_rng(20261214)


def _log_uniform(lo, hi):
    return float(np.exp(rng.uniform(np.log(lo), np.log(hi))))


def _factor():
    """A recalibration factor 8-25 % away from 1, either side."""
    return float(1.0 + rng.choice([-1.0, 1.0]) * rng.uniform(0.08, 0.25))


#: hidden effect -> (declaration drawn at random, the fitted parameter checked). Ranges: physically plausible
#: values whose effect on this 1 s record is well above the noise (below them the right verdict is "none").
HIDDEN = {
    "kelvin_voigt_damping": ({"c": _log_uniform(5e-4, 5e-3)}, "c"),
    "hub_viscous_friction": ({"b": _log_uniform(5e-3, 5e-2)}, "b"),
    "hub_coulomb_friction": ({"torque": _log_uniform(5e-3, 5e-2)}, "torque"),
    "contact_compliance": ({"stiffness": _log_uniform(300.0, 3e4)}, "stiffness"),
    "tip_rotary_inertia": ({"inertia": _log_uniform(1e-3, 1e-2)}, "inertia"),
    "actuator_lag": ({"time_constant": _log_uniform(5e-4, 5e-3)}, "time_constant"),
    "sensor_gain": ({"gain": _factor(), "channel": str(rng.choice(sorted(NOISE)))}, "gain"),
    "parameter:hub.inertia": ({"value": 0.01 * _factor()}, "value"),
    "parameter:link.EI": ({"value": 2.9046 * _factor()}, "value"),
    "parameter:link.mass_per_length": ({"value": 0.405 * _factor()}, "value"),
}


def torque_input(duration: float = 1.0, fs: float = 2000.0):
    """A C2 ramp to 0.9 N m in 0.15 s, held, and a 2 -> 150 Hz chirp of 0.1 N m (as the example, shorter)."""
    t = np.arange(0.0, duration + 0.5 / fs, 1.0 / fs)
    x = np.clip(t / 0.15, 0.0, 1.0)
    ramp = 0.9 * x**3 * (10 - 15 * x + 6 * x * x)
    t0, t1 = 0.2, duration - 0.05
    tc = np.clip(t - t0, 0.0, t1 - t0)
    env = np.where((t >= t0) & (t <= t1), np.minimum(1.0, np.minimum((t - t0) / 0.1, (t1 - t) / 0.02)), 0.0)
    env = 0.5 * (1 - np.cos(np.pi * np.clip(env, 0.0, 1.0)))
    chirp = 0.1 * env * np.sin(2 * np.pi * (2.0 * tc + 0.5 * (148.0 / (t1 - t0)) * tc**2))
    return t, ramp + chirp


def measured_run(declarations: list[dict], seed: int = 7, elements: int = ELEMENTS) -> Measurement:
    t, tau = torque_input()
    true = apply_effects(ARMS["constrained_single_link"].build(PARAMS, elements), declarations)
    with blas_threads(1):
        return synthesize(true, t, {"hub_torque": tau}, NOISE, seed=seed)


@pytest.fixture(scope="module")
def spec():
    return modelfile.parse(tomllib.loads(MODEL.format(elements=ELEMENTS)), None)


def run_cli(monkeypatch, argv):
    commands = list(cli.COMMANDS)
    for module in (compare_cmd, diagnose_cmd):
        if module not in commands:
            commands.append(module)
    monkeypatch.setattr(cli, "COMMANDS", commands)
    return cli.main(argv)


#: hidden effects tried in the default suite (one of each kind of physics: material damping, a lag of the input, a
#: sensor); the others run with ``-m slow`` (about 6 s each on the 2-core machine)
FAST_HIDDEN = ("kelvin_voigt_damping", "actuator_lag", "sensor_gain")


@pytest.mark.parametrize("name", [pytest.param(n, id=n, marks=() if n in FAST_HIDDEN else pytest.mark.slow)
                                  for n in HIDDEN])
def test_hidden_effect_found(spec, name):
    values, key = HIDDEN[name]
    m = measured_run([{"name": name, **values}])
    d = diagnose(spec, m, refine=False, modes=False)
    assert d.verdict == name, f"{name} {values}: verdict {d.verdict}; {d.description}"
    top = d.ranking[0]
    assert top.candidate.name == name and top is d.winner
    if name == "sensor_gain":
        assert top.candidate.options["channel"] == values["channel"]
    # recovered within 10 % (it is far better: the fit's standard uncertainty is quoted beside it)
    assert top.parameters[key] == pytest.approx(values[key], rel=0.10)
    assert abs(top.parameters[key] - values[key]) <= 5 * top.uncertainty[key] + 1e-3 * values[key]
    for channel, ch in d.final.channels.items():
        assert ch.error_noise <= 1.5, f"{channel}: {ch.error_noise:.3g} x noise with {name} applied"
    assert top.error_after < d.error_before


def test_no_hidden_effect(spec):
    m = measured_run([])
    d = diagnose(spec, m, refine=False, modes=False)
    assert d.verdict == "none" and d.winner is None and d.final is None
    assert all(c.error_noise <= NOISE_MATCH for c in d.nominal.channels.values())
    assert d.description.startswith("nothing is missing")


@pytest.mark.slow  # an unexplained sensor offset on the full example mesh (~7 s); tests/test_diagnose_sets.py keeps an unexplained case in the default suite
def test_unexplained_sensor_offset(spec):
    """A constant offset of 10 x noise on the contact force: no candidate removes most of it."""
    m = measured_run([])
    channels = dict(m.channels)
    c = channels["contact_force"]
    channels["contact_force"] = Channel("contact_force", c.values + 0.02, "N", "output", c.noise_std)
    m = Measurement(time=m.time, channels=channels, arm=m.arm, parameters=m.parameters)
    d = diagnose(spec, m, refine=False, modes=False)
    assert d.verdict == "unexplained" and d.winner is None
    assert d.description.startswith("the error is unexplained") and "contact_force" in d.description


@pytest.mark.slow  # the whole example end to end (~20 s); the golden diagnose test holds the same JSON
def test_example_kelvin_voigt(shared, spec):
    """shared/data/example_damped.h5: verdict kelvin_voigt_damping, c = 2.5e-3 s (README) within 10 %.

    16 elements and no refinement keep it short; the full-size run (converged mesh, modes) is
    benchmarks/bench_diagnose.py, which finds c = 2.4997e-3 s.
    """
    from dataclasses import replace

    m = read(shared / "data" / "example_damped.h5")
    d = diagnose(replace(spec, elements=16), m, refine=False, modes=False)
    assert d.verdict == "kelvin_voigt_damping"
    assert d.winner.parameters["c"] == pytest.approx(2.5e-3, rel=0.10)
    assert all(0.98 <= c.error_noise <= 1.05 for c in d.final.channels.values())


@pytest.mark.slow  # the whole example end to end (~20 s); the golden diagnose test holds the same JSON
def test_json_apply_compare_history(tmp_path, monkeypatch, capsys):
    """diagnose --json --apply -o: the exact JSON; the new model file compares at the noise; two versions in the history."""
    values, _ = HIDDEN["hub_viscous_friction"]
    meas = tmp_path / "run.h5"
    write(measured_run([{"name": "hub_viscous_friction", **values}], seed=11), meas)
    model = tmp_path / "nominal.toml"
    model.write_text(MODEL.format(elements=ELEMENTS))
    reports = tmp_path / "reports"
    code = run_cli(monkeypatch, ["diagnose", str(model), str(meas), "--json", "--apply", "--no-refine", "--no-modes",
                                 "-o", str(reports / "diagnose")])
    captured = capsys.readouterr()
    assert code == 0
    data = json.loads(captured.out)
    assert set(data) == {"verdict", "ranking", "effects", "correlation"} and data["verdict"] == "hub_viscous_friction"
    assert [e["effect"] for e in data["effects"]] == ["hub_viscous_friction"]  # a single effect is a set of one
    assert data["effects"][0]["parameters"] == data["ranking"][0]["parameters"]
    for entry in data["ranking"]:
        assert set(entry) == {"effect", "parameters", "uncertainty", "error_before", "error_after", "evidence"}
        assert set(entry["parameters"]) == set(entry["uncertainty"])
        assert all(isinstance(v, float) for v in entry["parameters"].values())
    assert data["ranking"][0]["error_after"] < 0.1 * data["ranking"][0]["error_before"]
    assert re.search(r"\[\d+/\d+\] hub_viscous_friction: b = ", captured.err)  # progress while it fits
    applied = tmp_path / "nominal+hub_viscous_friction.toml"
    assert applied.exists()
    spec = modelfile.load(applied)
    assert spec.effects[-1]["name"] == "hub_viscous_friction"
    assert spec.effects[-1]["b"] == pytest.approx(values["b"], rel=0.02)
    assert run_cli(monkeypatch, ["compare", str(applied), str(meas), "--no-refine", "--no-modes", "--quiet", "--json",
                                 "-o", str(reports / "applied")]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["matches_noise"] and all(c["error_noise"] <= 1.5 for c in result["channels"].values())
    entries = history.entries(reports / history.FILENAME, meas)
    assert [e["version"] for e in entries] == [1, 2]
    assert entries[0]["effects"] == [] and entries[1]["effects"][0]["name"] == "hub_viscous_friction"
    assert entries[1]["error_noise"] < 1.5 < entries[0]["error_noise"]
    summary = (reports / "diagnose" / "summary.md").read_text()
    assert "## Verdict: `hub_viscous_friction`" in summary and "ranking.png" in summary
    assert (reports / "diagnose" / "ranking.png").exists() and (reports / "applied" / "history.png").exists()


def test_user_effect_is_a_candidate(tmp_path, monkeypatch, capsys):
    """A user's effect (examples/user_effect.py, outside flexsim/) is found by diagnose when it is the hidden one."""
    import flexsim.model.effects as fx
    from pathlib import Path

    saved, loaded = dict(fx.EFFECTS), dict(fx._LOADED_FILES)
    try:
        example = Path(__file__).resolve().parents[1] / "examples" / "user_effect.py"
        user = tmp_path / "my_effects.py"
        shutil.copy(example, user)
        fx.load_user_effects(user)
        meas = tmp_path / "run.h5"
        write(measured_run([{"name": "hub_torsional_spring", "stiffness": 0.4}]), meas)
        model = tmp_path / "nominal.toml"
        model.write_text(MODEL.format(elements=ELEMENTS))
        code = run_cli(monkeypatch, ["diagnose", str(model), str(meas), "--json", "--quiet", "--no-refine",
                                     "--no-modes", "--effects", str(user), "--candidates",
                                     "hub_torsional_spring,hub_viscous_friction,parameter:link.EI,contact_compliance",
                                     "--apply", str(tmp_path / "models" / "with_spring.toml")])
        assert code == 0
        data = json.loads(capsys.readouterr().out)
        assert data["verdict"] == "hub_torsional_spring"
        assert data["ranking"][0]["parameters"]["stiffness"] == pytest.approx(0.4, rel=0.02)
        # the model file written by --apply names the user's file (relative to itself), so it loads alone
        applied = modelfile.load(tmp_path / "models" / "with_spring.toml")
        assert applied.effects[-1]["file"] == "../my_effects.py"
        modelfile.build(applied)
    finally:
        fx.EFFECTS.clear()
        fx.EFFECTS.update(saved)
        fx._LOADED_FILES.clear()
        fx._LOADED_FILES.update(loaded)


def test_unknown_candidate(tmp_path, monkeypatch, capsys, shared):
    model = tmp_path / "m.toml"
    model.write_text(MODEL.format(elements=4))
    code = run_cli(monkeypatch, ["diagnose", str(model), str(shared / "data" / "example_damped.h5"), "--candidates",
                                 "kelvin_voigt", "--quiet"])
    assert code == 2
    assert "--candidates: unknown effect 'kelvin_voigt'" in capsys.readouterr().err
