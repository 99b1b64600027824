"""A user controller's reference channel keeps the unit of the channel it sets."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from flexsim.files import scenario
from flexsim.simulate import runner

REPO = Path(__file__).resolve().parents[1]


def test_reference_channel_has_the_unit_of_its_channel():
    sc = scenario.load(REPO / "examples" / "hub_pid.toml", {"solver.t_end": 0.01})
    result = runner.run(sc)
    assert result.units["hub_angle_reference"] == "rad"


def test_example_nonlinear_controller_limits_the_torque():
    """examples/saturated_pd.toml: τ = τ_max tanh((k_p e − k_d θ')/τ_max) stays within ±τ_max; with τ_max = 0.1 N m,
    below the 0.22 N m that holds the arm at θ_ref = 0.05 rad (measured with the example's 0.3 N m), it saturates."""
    pytest.importorskip("exudyn")
    sc = scenario.load(REPO / "examples" / "saturated_pd.toml", {"solver.t_end": 0.6, "controller.torque_limit": 0.1})
    result = runner.run(sc)
    assert result.success, result.message
    tau = result.channels["hub_torque"]
    assert np.all(np.abs(tau) < 0.1)
    assert np.abs(tau).max() > 0.09  # tanh(x) > 0.9 of the limit: saturating, not a linear PD
    assert result.units["hub_angle_reference"] == "rad"
