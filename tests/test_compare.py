"""Compare: residual metrics, mode identification, bad measurement files, reports and the history archive."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

from flexsim.cli import app as cli
from flexsim.files import history, modelfile
from flexsim.model.arms import ARMS
from flexsim.cli import compare as compare_cmd
from flexsim.cli import diagnose as diagnose_cmd
from flexsim.judge.compare import compare_spec
from flexsim.judge.modes import identify_modes, model_modes
from flexsim.judge.residuals import channel_comparison
from flexsim.model.effects import apply_effects
from flexsim.files.measurement import read
from flexsim.pool import blas_threads
from flexsim.simulate.replay import simulate_outputs

PARAMS = {"link.length": 0.9, "link.mass_per_length": 0.405, "link.EI": 2.9046, "hub.inertia": 0.01}

MODEL = """
arm = "constrained_single_link"
name = "{name}"
[link]
length = 0.9
mass_per_length = 0.405
EI = 2.9046
[hub]
inertia = 0.01
[mesh]
elements = {elements}
"""


def run_cli(monkeypatch, argv: list[str]) -> int:
    """flexsim.cli.main with the compare and diagnose commands wired in (as the lead wires them)."""
    commands = list(cli.COMMANDS)
    for module in (compare_cmd, diagnose_cmd):
        if module not in commands:
            commands.append(module)
    monkeypatch.setattr(cli, "COMMANDS", commands)
    return cli.main(argv)


# --------------------------------------------------------------------------- metrics


def test_noise_only_residual():
    """A residual that is white noise of the stated std: ~1 x noise, no failing window or band, white."""
    rng = np.random.default_rng(0)
    t = np.arange(0.0, 3.0, 5e-4)
    y = np.sin(2 * np.pi * t)
    ch = channel_comparison("contact_force", "N", t, y + rng.normal(0, 2e-3, t.size), y, 2e-3)
    assert ch.error_noise == pytest.approx(1.0, abs=0.03)  # 6000 samples: standard error 0.9 %
    assert ch.failing == [] and ch.bands == [] and ch.white and ch.matches


def test_failures_located_in_time_and_frequency():
    """A 37 Hz tone of 1 noise_std from 1.0 to 1.6 s fails in that window and in the band around 37 Hz."""
    rng = np.random.default_rng(1)
    t = np.arange(0.0, 3.0, 5e-4)
    extra = np.where((t > 1.0) & (t < 1.6), 2e-3 * np.sqrt(2) * np.sin(2 * np.pi * 37 * t), 0.0)
    ch = channel_comparison("contact_force", "N", t, rng.normal(0, 2e-3, t.size) + extra, np.zeros_like(t), 2e-3)
    assert ch.failing and not ch.white
    assert any(i.t_start <= 1.3 <= i.t_end for i in ch.failing)
    assert all(i.t_end >= 0.95 and i.t_start <= 1.65 for i in ch.failing)
    assert ch.bands and ch.bands[0].f_lo <= 37 <= ch.bands[0].f_hi


def test_offset_is_not_white():
    rng = np.random.default_rng(2)
    t = np.arange(0.0, 1.0, 5e-4)
    ch = channel_comparison("hub_angle", "rad", t, rng.normal(0, 1e-5, t.size) + 1e-5, np.zeros_like(t), 1e-5)
    assert not ch.white


def test_noise_estimated_when_not_given():
    rng = np.random.default_rng(3)
    t = np.arange(0.0, 2.0, 5e-4)
    y = 0.5 * np.sin(2 * np.pi * 3 * t)
    ch = channel_comparison("root_moment", "N m", t, y + rng.normal(0, 2e-3, t.size), y * 1.01, None)
    assert ch.noise_source == "estimated"
    assert ch.noise_std == pytest.approx(2e-3, rel=0.1)  # MAD of second differences of 4000 samples


def test_identify_modes_recovers_damping():
    """Modal output-error fit on a synthetic damped run: f and ζ of the first three modes within 1 % and 3 %."""
    model = apply_effects(ARMS["constrained_single_link"].build(PARAMS, 8), [{"name": "kelvin_voigt_damping", "c": 1e-3}])
    t = np.arange(0.0, 1.5, 5e-4)
    u = 0.9 * np.clip(t / 0.2, 0, 1) + 0.1 * np.sin(2 * np.pi * (2 * t + 40 * t**2))
    outputs = ["hub_angle", "contact_force", "root_moment"]
    with blas_threads(1):
        Y, _ = simulate_outputs(model, t, u[:, None], outputs)
        sigma = np.array([1e-5, 2e-3, 2e-3])
        Y = Y + np.random.default_rng(4).normal(0, 1, Y.shape) * sigma
        # every mode the input excites (up to 122 Hz) is fitted, the first three judged: a truncated modal model
        # would bias the highest modes it keeps
        true = [m for m in model_modes(model, 12, outputs) if m["frequency_hz"] < 150]
        guesses = [{"frequency_hz": m["frequency_hz"] * 1.05, "damping_ratio": 0.0} for m in true]
        found = identify_modes(t, u[:, None], Y, sigma, guesses)
    for got, ref in zip(found[:3], true[:3]):
        assert got["frequency_hz"] == pytest.approx(ref["frequency_hz"], rel=0.01)
        assert got["damping_ratio"] == pytest.approx(ref["damping_ratio"], rel=0.03)
        assert got["identified"]


# --------------------------------------------------------------------------- compare on the example


def test_compare_example_with_damping(shared, tmp_path):
    """The model with c = 2.5e-3 s matches the example to the noise; the replay is checked against 2N elements."""
    path = tmp_path / "kv.toml"
    path.write_text(MODEL.format(name="kv", elements=32) + '\n[[effects]]\nname = "kelvin_voigt_damping"\nc = 2.5e-3\n')
    m = read(shared / "data" / "example_damped.h5")
    comparison, model = compare_spec(modelfile.load(path), m, modes=False)
    assert comparison.matches
    for ch in comparison.channels.values():
        assert 0.98 <= ch.error_noise <= 1.025 and ch.white and not ch.failing
    assert comparison.convergence.converged and comparison.convergence.worst < 0.1
    assert comparison.convergence.elements == 32 and comparison.convergence.reference_elements == 64
    data = comparison.to_dict()
    assert set(data["channels"]) == {"hub_angle", "contact_force", "root_moment"}
    assert data["effects"] == [{"name": "kelvin_voigt_damping", "c": 2.5e-3}]


@pytest.mark.slow  # the whole example with its report and history (~25 s); the golden compare test holds its JSON
def test_compare_command_report_and_history(shared, tmp_path, monkeypatch, capsys):
    """compare -o writes the report; the archive beside it keeps one entry per model version."""
    meas = tmp_path / "run.h5"
    shutil.copy(shared / "data" / "example_damped.h5", meas)
    nominal = tmp_path / "nominal.toml"
    nominal.write_text(MODEL.format(name="nominal", elements=16))
    damped = tmp_path / "damped.toml"
    damped.write_text(MODEL.format(name="damped", elements=16) + '\n[[effects]]\nname = "kelvin_voigt_damping"\nc = 2.5e-3\n')
    reports = tmp_path / "reports"
    assert run_cli(monkeypatch, ["compare", str(nominal), str(meas), "-o", str(reports / "v1"), "--quiet",
                                 "--no-refine"]) == 0
    assert "does not match" in capsys.readouterr().out
    assert run_cli(monkeypatch, ["compare", str(damped), str(meas), "-o", str(reports / "v2"), "--quiet",
                                 "--json", "--no-modes"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["matches_noise"] is True and out["replay"]["convergence"]["converged"] is True
    files = {p.name for p in (reports / "v1").iterdir()}
    assert {"summary.md", "comparison.json", "frf.png", "modes.png", "history.png"} <= files
    assert {f"overlay_{n}.png" for n in ("hub_angle", "contact_force", "root_moment")} <= files
    assert {f"spectrum_{n}.png" for n in ("hub_angle", "contact_force", "root_moment")} <= files
    summary = (reports / "v1" / "summary.md").read_text()
    assert "does not match" in summary and "| mode |" in summary and "convergence check" in summary
    entries = history.entries(reports / history.FILENAME, meas)
    assert [e["version"] for e in entries] == [1, 2]
    assert entries[0]["error_noise"] > 10 and entries[1]["matches_noise"]
    # comparing version 1 again updates its entry instead of adding one
    assert run_cli(monkeypatch, ["compare", str(nominal), str(meas), "-o", str(reports / "v1"), "--quiet",
                                 "--no-refine", "--no-modes"]) == 0
    assert [e["version"] for e in history.entries(reports / history.FILENAME, meas)] == [1, 2]
    assert "| 2 | damped |" in (reports / "v1" / "summary.md").read_text()


# --------------------------------------------------------------------------- bad measurement files


def _copy(shared, tmp_path, name="bad.h5") -> Path:
    path = tmp_path / name
    shutil.copy(shared / "data" / "example_damped.h5", path)
    path.chmod(0o644)
    return path


def _edit(path: Path, how: str) -> None:
    with h5py.File(path, "r+") as f:
        if how == "format":
            f.attrs["format"] = "someone.else"
        elif how == "version":
            f.attrs["format_version"] = 2
        elif how == "time":
            t = f["time"][()]
            t[100] = t[99]
            f["time"][...] = t
        elif how == "length":
            v = f["channels/hub_angle"][()]
            attrs = dict(f["channels/hub_angle"].attrs)
            del f["channels/hub_angle"]
            d = f["channels"].create_dataset("hub_angle", data=v[:-1])
            d.attrs.update(attrs)
        elif how in ("nan", "inf"):
            v = f["channels/contact_force"][()]
            v[17] = np.nan if how == "nan" else np.inf
            f["channels/contact_force"][...] = v
        elif how == "unit":
            del f["channels/root_moment"].attrs["unit"]
        elif how == "channel":
            f["channels"].move("hub_angle", "hub_angel")
        elif how == "arm":
            f.attrs["arm"] = "two_link"


@pytest.mark.parametrize(
    "fault,match",
    [
        ("format", r"format: 'someone\.else' is not known; expected 'flexsim\.measurement'"),
        ("version", r"format_version: 2 is not known"),
        ("time", r"time: not strictly increasing at index 100"),
        ("length", r"channel hub_angle: has 6000 samples; expected 6001 like time"),
        ("nan", r"channel contact_force: nan at index 17"),
        ("inf", r"channel contact_force: inf at index 17"),
        ("unit", r"channel root_moment: has no unit; give unit 'N m' \(units are never guessed\)"),
        ("channel", r"channel hub_angel: unknown channel name .*did you mean 'hub_angle'"),
        ("arm", r"unknown channel name for arm 'two_link'"),
        ("empty", r"file: is empty \(0 bytes\)"),
        ("text", r"file: is not HDF5 \(no HDF5 signature"),
        ("csv-garbage", r"neither HDF5 nor a CSV measurement"),
        ("missing", r"file: not found"),
    ],
    ids=["format", "version", "time", "length", "nan", "inf", "unit", "channel", "arm", "empty", "text",
         "csv-garbage", "missing"],
)
@pytest.mark.parametrize("command", ["compare", "diagnose"])
def test_bad_measurement_files(shared, tmp_path, monkeypatch, capsys, fault, match, command):
    """Every fault the format lists (and an unknown channel, an empty file, a non-HDF5 file): one line, exit 2."""
    model = tmp_path / "m.toml"
    model.write_text(MODEL.format(name="m", elements=4))
    if fault == "empty":
        path = tmp_path / "empty.h5"
        path.write_bytes(b"")
    elif fault == "text":
        path = tmp_path / "notes.h5"
        path.write_text("time,hub_angle\n0,0\n")
    elif fault == "csv-garbage":
        path = tmp_path / "notes.csv"
        path.write_text("hello\n")
    elif fault == "missing":
        path = tmp_path / "nowhere.h5"
    else:
        path = _copy(shared, tmp_path)
        _edit(path, fault)
    code = run_cli(monkeypatch, [command, str(model), str(path), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith(f"flexsim {command}: error: {path}")
    import re

    assert re.search(match, lines[0]), lines[0]


def test_incompatible_measurement(shared, tmp_path, monkeypatch, capsys):
    """A measurement without the model's input: one line, exit 2."""
    path = _copy(shared, tmp_path)
    with h5py.File(path, "r+") as f:
        del f["channels/hub_torque"]
    model = tmp_path / "m.toml"
    model.write_text(MODEL.format(name="m", elements=4))
    assert run_cli(monkeypatch, ["compare", str(model), str(path), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert "the model's input 'hub_torque' is not an input channel of the measurement" in err and "\n" not in err
