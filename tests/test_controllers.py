"""Controller plugin layer: registry contract, user controllers, closed-loop assembly."""

import numpy as np
import pytest

from flexsim.files import modelfile, scenario
from flexsim.simulate import runner
from flexsim.linear import statespace
from flexsim.controllers import CONTROLLERS, Controller, close_loop_linear, get_controller, register_controller
from flexsim.controllers.base import LinearRealization
from flexsim.errors import PluginError, ScenarioError

from conftest import MODELS, REPO


@pytest.mark.parametrize("name", sorted(CONTROLLERS), ids=str)
def test_every_registered_controller_documents_its_contract(name):
    cls = CONTROLLERS[name]
    assert cls.name == name and cls.__doc__
    assert cls.actuators and all(isinstance(s, str) for s in cls.sensors)
    for p in cls.parameters:
        assert p.doc and p.unit


def test_duplicate_names_are_rejected():
    class Again(Controller):
        name = "hub_pd"

    with pytest.raises(PluginError, match="registered twice"):
        register_controller(Again)
    with pytest.raises(PluginError, match="did you mean 'hub_pd'"):
        get_controller("hub_pdd")


def test_user_controller_from_a_file_runs(tmp_path):
    sc = scenario.load(REPO / "examples" / "hub_pid.toml")
    res = runner.run(sc)
    # the PID's integral action removes the static error of the hub angle
    assert res.channels["hub_angle"][-1] == pytest.approx(0.05, rel=2e-2)
    assert "hub_pid.integral" in res.metadata["controller"]["states"]


def test_hub_pd_matches_the_hand_assembled_loop():
    # tau = kp (r - theta) - kd theta' added to K and C by hand must give the same poles
    plant = modelfile.build(modelfile.load(MODELS / "liu2016.toml").with_overrides({"mesh.elements": 6}))
    ctrl = get_controller("hub_pd")({"kp": 5.0, "kd": 0.3})
    closed = close_loop_linear(plant, ctrl.realization(plant))
    K = plant.block("K").copy()
    C = plant.block("C").copy()
    i = plant.info["theta_dof"]
    K[i, i] += 5.0
    C[i, i] += 0.3
    from dataclasses import replace

    by_hand = replace(plant, K=K, C=C)
    np.testing.assert_allclose(np.sort_complex(statespace.poles(closed)), np.sort_complex(statespace.poles(by_hand)),
                               rtol=1e-9, atol=1e-9)


def test_algebraic_loop_is_rejected():
    plant = modelfile.build(modelfile.load(MODELS / "liu2016.toml").with_overrides({"mesh.elements": 2}))
    real = LinearRealization(
        A=np.zeros((0, 0)), B_y=np.zeros((0, 1)), B_r=np.zeros((0, 0)), C=np.zeros((1, 0)), D_y=np.ones((1, 1)),
        D_r=np.zeros((1, 0)), sensors=("hub_torque",), references=(), actuators=("hub_torque",), state_names=(),
    )
    with pytest.raises(PluginError, match="algebraic loop"):
        close_loop_linear(plant, real)


def test_controller_table_errors(tmp_path):
    text = (REPO / "scenarios" / "liu2016_force_regulation.toml").read_text().replace("../models", str(MODELS))
    for old, new, match in [
        ('name = "passive_pd"', 'name = "pasive_pd"', "did you mean 'passive_pd'"),
        ("kp = 3.054", "kpp = 3.054", "controller.kpp: unknown parameter"),
        ("kd = 1.847", "kd = -1.0", "controller.kd: must be > 0"),
    ]:
        path = tmp_path / "s.toml"
        path.write_text(text.replace(old, new))
        with pytest.raises(ScenarioError, match=match):
            scenario.load(path)


@pytest.mark.parametrize("kind", ["controllers", "integrators", "arms"])
def test_list_command(capsys, kind):
    from flexsim.cli.app import main

    assert main(["list", kind]) == 0
    out = capsys.readouterr().out
    expected = {"controllers": "passive_pd", "integrators": "hht_alpha", "arms": "two_link"}[kind]
    assert expected in out


def test_list_effects(capsys):
    from flexsim.cli.app import main

    assert main(["list", "effects"]) == 0
    out = capsys.readouterr().out
    assert "kelvin_voigt_damping" in out and "bounds" in out and "nominal" in out
