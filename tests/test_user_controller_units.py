"""A user controller's reference channel keeps the unit of the channel it sets."""

from __future__ import annotations

from pathlib import Path

from flexsim.files import scenario
from flexsim.simulate import runner

REPO = Path(__file__).resolve().parents[1]


def test_reference_channel_has_the_unit_of_its_channel():
    sc = scenario.load(REPO / "examples" / "hub_pid.toml", {"solver.t_end": 0.01})
    result = runner.run(sc)
    assert result.units["hub_angle_reference"] == "rad"
