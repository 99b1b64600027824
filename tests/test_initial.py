"""The one initial-state routine: rest, equilibrium (by torque, by contact force, by given inputs), perturbation."""

import numpy as np
import pytest

from flexsim.errors import ScenarioError
from flexsim.files import modelfile
from flexsim.linear.statics import static_outputs
from flexsim.simulate import replay
from flexsim.simulate.initial import initial_state

from conftest import MODELS


@pytest.fixture(scope="module")
def model():
    return modelfile.build(modelfile.load(MODELS / "liu2016.toml").with_overrides({"mesh.elements": 4}))


def test_rest_is_zero(model):
    x0 = initial_state(model, {"state": "rest"})
    assert x0.state == "rest" and not x0.inputs and not x0.targets
    assert not (np.any(x0.q) or np.any(x0.v) or np.any(x0.z))


def test_equilibrium_by_contact_force_meets_it_and_names_its_torque(model):
    x0 = initial_state(model, {"state": "equilibrium", "contact_force": 1.0})
    r = np.array([x0.inputs["hub_torque"]])
    # linear statics: the torque that holds the state gives the asked contact force (round-off)
    assert static_outputs(model, r)["contact_force"] == pytest.approx(1.0, rel=1e-12)
    assert x0.targets == {"contact_force": 1.0}
    same = initial_state(model, {"state": "equilibrium", "hub_torque": x0.inputs["hub_torque"]})
    np.testing.assert_allclose(same.q, x0.q, rtol=1e-12, atol=0)


def test_replay_uses_the_same_equilibrium(model):
    ss = replay.state_space(model, ["hub_angle"])
    r0 = np.array([0.9])
    x_replay = replay.initial_state(model, ss, "equilibrium", r0)
    x0 = initial_state(model, {"state": "equilibrium"}, r=r0)
    np.testing.assert_allclose(x_replay, ss.state(x0.q, x0.v, x0.z), rtol=1e-12, atol=0)


def test_coordinates_false_resolves_the_inputs_only(model):
    x0 = initial_state(model, {"state": "equilibrium", "hub_torque": 0.9}, coordinates=False)
    assert x0.inputs == {"hub_torque": 0.9} and not np.any(x0.q)


def test_perturbation_of_a_non_coordinate_channel_is_rejected(model):
    with pytest.raises(ScenarioError, match=r"s\.toml: initial\.perturbation\.contact_force: must be a coordinate channel"):
        initial_state(model, {"perturbation": {"contact_force": 0.1}}, "s.toml")
