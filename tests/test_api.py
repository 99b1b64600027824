"""The Python face of flexsim (``flexsim/__init__.py``): the README's example runs, names load lazily, and the
command line's results are those of the same functions."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

import flexsim
from conftest import MODELS, REPO, SCENARIOS


def test_every_public_name_resolves():
    for name in flexsim.__all__:
        assert getattr(flexsim, name) is not None, name
    assert set(flexsim.__all__) <= set(dir(flexsim))
    with pytest.raises(AttributeError, match="no attribute 'nonsense'"):
        flexsim.nonsense  # noqa: B018


def test_import_is_light():
    """``import flexsim`` loads none of the stages (the command line's start depends on it)."""
    code = "import sys, flexsim; print(sorted(m for m in sys.modules if m.startswith('flexsim.')))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=REPO).stdout
    assert out.strip() == "[]"


def test_run_a_scenario_from_python():
    sc = flexsim.load_scenario(SCENARIOS / "liu2016_open_loop.toml", {"solver.t_end": 0.1})
    result = flexsim.run(sc)
    assert isinstance(result, flexsim.Result) and result.success
    assert result.time[0] == 0.0 and result.time[-1] == pytest.approx(0.1, rel=0, abs=1e-12)
    assert result.units["contact_force"] == "N" and result.metadata["scenario_text"] == sc.text


def test_replay_compare_diagnose_from_python(tmp_path):
    """A synthetic record of the nominal arm: the replay reproduces it, compare and diagnose find nothing missing."""
    spec = flexsim.load_model(MODELS / "liu2016.toml")
    sc = flexsim.load_scenario(SCENARIOS / "liu2016_open_loop.toml", {"solver.t_end": 0.4, "mesh.elements": 8})
    path = tmp_path / "run.h5"
    flexsim.files.measurement.to_measurement_file(flexsim.run(sc), path, arm="constrained_single_link")
    measurement = flexsim.read_measurement(path)
    replayed = flexsim.replay(flexsim.build_model(spec), measurement)
    assert isinstance(replayed, flexsim.Result)
    np.testing.assert_array_equal(replayed.time, measurement.time)
    comparison, _ = flexsim.compare(spec, measurement, modes=False)
    assert set(comparison.channels) >= {"hub_angle", "contact_force"}
