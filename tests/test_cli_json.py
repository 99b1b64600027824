"""``--json`` on run, info and export: the same numbers as the text, machine-readable."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from flexsim.cli.app import main
from flexsim.files import archive

REPO = Path(__file__).resolve().parents[1]


def test_run_info_export_json(tmp_path, capsys):
    out = tmp_path / "r.h5"
    assert main(["run", str(REPO / "scenarios" / "liu2016_open_loop.toml"), "-o", str(out), "--quiet", "--json",
                 "--set", "solver.t_end=0.01", "--set", "mesh.elements=4"]) == 0
    summary = json.loads(capsys.readouterr().out)
    run = archive.load(out)
    assert summary["archive"] == str(out) and summary["success"] is True
    assert summary["channels"]["hub_angle"]["unit"] == "rad"
    assert summary["channels"]["hub_angle"]["final"] == float(run.channels["hub_angle"][-1])

    assert main(["info", str(out), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["name"] == "liu2016_open_loop" and info["completed"] is True
    k = int(np.argmax(np.abs(run.channels["contact_force"])))
    assert info["channels"]["contact_force"]["peak"] == float(run.channels["contact_force"][k])
    assert info["channels"]["contact_force"]["peak_time"] == float(run.time[k])

    assert main(["export", str(out), "-o", str(tmp_path / "m.csv"), "--json"]) == 0
    exported = json.loads(capsys.readouterr().out)
    assert exported["samples"] == run.time.size and "hub_angle" in exported["channels"]
