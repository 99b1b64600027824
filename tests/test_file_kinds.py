"""flexsim's files told apart by content, and named when one is given where another is expected."""

from __future__ import annotations

from pathlib import Path

import pytest

from flexsim.cli.app import main
from flexsim.files.kinds import file_kind

REPO = Path(__file__).resolve().parents[1]


def test_kinds_of_the_repository_files(shared):
    assert file_kind(REPO / "scenarios" / "liu2016_open_loop.toml") == "scenario"
    assert file_kind(REPO / "models" / "liu2016.toml") == "model"
    assert file_kind(shared / "data" / "example_damped.h5") == "measurement"
    assert file_kind(shared / "data" / "example_damped.csv") == "measurement"
    assert file_kind(REPO / "README.md") == "unknown"
    assert file_kind(REPO / "no such file") == "unknown"


@pytest.mark.parametrize("command", ["compare", "diagnose"])
def test_a_scenario_given_as_measurement_is_named(capsys, command):
    scenario = REPO / "scenarios" / "liu2016_open_loop.toml"
    assert main([command, str(REPO / "models" / "liu2016.toml"), str(scenario)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (f"flexsim {command}: error: {scenario}: is a scenario file, not a measurement file "
                   "(HDF5 or CSV, shared/formats/measurement.md)")


def test_set_on_compare_is_checked_and_candidates_suggest(capsys, shared):
    measurement = shared / "data" / "example_damped.h5"
    assert main(["compare", str(REPO / "models" / "liu2016.toml"), str(measurement), "--set", "link.EJ=3"]) == 2
    assert "link.EJ: unknown parameter (did you mean 'link.EI'?)" in capsys.readouterr().err
    assert main(["diagnose", str(REPO / "models" / "liu2016.toml"), str(measurement),
                 "--candidates", "kelvin_voigt_dampin"]) == 2
    assert "(did you mean 'kelvin_voigt_damping'?)" in capsys.readouterr().err
    assert main(["diagnose", str(REPO / "models" / "liu2016.toml"), str(measurement), "--set", "link.EI=3",
                 "--apply"]) == 2
    assert "--apply with --set" in capsys.readouterr().err
