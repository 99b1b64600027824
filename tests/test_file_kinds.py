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
