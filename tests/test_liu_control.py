"""Contact-force control of the constrained arm (Liu 2016, secs. 5-8)."""

import json
import tomllib
import warnings

import numpy as np
import pytest

from flexsim.linear import statespace
from flexsim.studies import poles as loop
from flexsim.simulate import runner
from flexsim.studies import convergence
from flexsim.files import scenario
from flexsim.cli.app import main
from flexsim.errors import IntegrationError

from conftest import SCENARIOS

REGULATION = SCENARIOS / "liu2016_force_regulation.toml"


def poles_upper(data, key):
    p = np.array([complex(*z) for z in data[key]])
    return p[p.imag >= 0]


def test_steady_state_of_the_regulation_run():
    sc = scenario.load(REGULATION, {"solver.t_end": 5.0, "outputs.every": 100})
    res = runner.run(sc)
    # lambda_d(5 s) = 1 - 6e-25 + 5e-30: the references below are met to 1e-4 relative
    # (the slowest closed-loop pole, -13.6 1/s, has decayed by e^-68 at 5 s)
    assert res.channels["contact_force"][-1] == pytest.approx(1.0, rel=1e-4)
    assert res.channels["hub_torque"][-1] == pytest.approx(0.9, rel=1e-4)
    assert res.channels["hub_angle"][-1] == pytest.approx(9.296e-2, rel=1e-4)
    assert res.channels["virtual_contact_force"][-1] == pytest.approx(1.0, rel=1e-4)


@pytest.mark.parametrize("elements", [8, 16, 32], ids=lambda n: f"N={n}")
def test_slow_poles_converge_to_the_roots_of_eq56(elements):
    sc = scenario.load(REGULATION, {"mesh.elements": elements})
    data = loop.loop_poles(sc)
    fe, exact = poles_upper(data, "poles"), poles_upper(data, "exact_poles")
    # the real pole, the low complex pair, then the first five oscillatory pairs
    err = np.abs(fe[:7] - exact[:7]) / np.abs(exact[:7])
    assert np.all(np.abs(exact[2:7].imag) > 50)
    if elements == 32:
        assert err.max() < 1e-3, err
    test_slow_poles_converge_to_the_roots_of_eq56.errors[elements] = err.max()
    if elements == 32:
        e = test_slow_poles_converge_to_the_roots_of_eq56.errors
        if 8 in e and 16 in e:
            assert e[32] < e[16] < e[8], e


test_slow_poles_converge_to_the_roots_of_eq56.errors = {}


@pytest.mark.parametrize("kp", [0.05, 3.054, 300.0], ids=lambda g: f"kp={g}")
@pytest.mark.parametrize("kd", [0.05, 1.847, 100.0], ids=lambda g: f"kd={g}")
def test_loop_is_stable_over_a_grid_of_positive_gains(kp, kd):
    sc = scenario.load(REGULATION, {"mesh.elements": 12, "controller.kp": kp, "controller.kd": kd})
    model, _, _ = loop.closed_loop(sc)
    p = statespace.poles(model)
    # stable: no pole to the right of the imaginary axis beyond round-off of the
    # undamped hidden (cancellation) modes, |Re| <= 1e-9 |p|
    assert np.all(p.real <= 1e-9 * np.maximum(1.0, np.abs(p))), p[p.real > 0]


def test_modal_compensator_spills_over_on_the_undamped_fe_plant():
    # the literal construction (T truncated to N_c modes of Table 1) leaves the FE modes above
    # N_c uncompensated; on the undamped plant they are destabilized: flexsim says so
    sc = scenario.parse({**_data(REGULATION), "controller": {"name": "passive_pd_modal", "k": 0.7, "kp": 3.054,
                                                              "kd": 1.847, "compensator_modes": 6}},
                        str(REGULATION), "", {"mesh.elements": 16})
    model, _, _ = loop.closed_loop(sc)
    assert statespace.poles(model).real.max() > 0
    with pytest.raises(IntegrationError, match="model itself is unstable"):
        runner.run(sc)


def _data(path):
    return tomllib.loads(path.read_text())


def test_warnings_outside_the_validity_range():
    data = _data(REGULATION)
    data["controller"]["k"] = 0.75
    data["inputs"]["contact_force_reference"]["constant"] = 2.0
    sc = scenario.parse(data, str(REGULATION), "", {"mesh.elements": 4, "solver.t_end": 0.01})
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        loop.closed_loop(sc)
    text = " ".join(str(w.message) for w in caught)
    assert "0.73" in text and "small-deflection" in text and "0.1 rad" in text


def test_poles_command_json(capsys):
    assert main(["poles", str(REGULATION), "--json", "--set", "mesh.elements=8"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["elements"] == 8 and data["compensator_modes"] == 15
    assert data["poles"] and data["exact_poles"]
    im = [abs(z[1]) for z in data["poles"]]
    assert im == sorted(im)


def test_disturbance_run_converges_in_the_mesh():
    sc16 = scenario.load(SCENARIOS / "liu2016_disturbance.toml", {"mesh.elements": 8, "solver.t_end": 1.0})
    sc32 = scenario.load(SCENARIOS / "liu2016_disturbance.toml", {"mesh.elements": 16, "solver.t_end": 1.0})
    a, b = runner.run(sc16), runner.run(sc32)
    lam_a, lam_b = a.channels["contact_force"], b.channels["contact_force"]
    # bumpless start: the torque starts at the static value, and the contact force is
    # mesh-converged (8 vs 16 elements within 1e-3 N)
    assert np.abs(lam_a - lam_b).max() < 1e-3
    assert b.channels["control_input"][0] == pytest.approx(0.0, abs=1e-9)


@pytest.fixture(scope="module")
def loop_study():
    return convergence.loop_study(scenario.load(REGULATION))


def test_closed_loop_response_converges_to_the_exact_one(loop_study):
    lam = np.array(loop_study["max_error"]["contact_force"])
    # the exact response (residues of eqs. 46, 52-55 at the roots of eq. 56) is accurate to
    # ~1e-10 N (docs/exact.md), far below the simulated errors compared here
    assert lam[-1] < 1e-3
    assert np.all(np.diff(lam) < 0), lam
    for name in ("hub_angle", "hub_torque"):
        err = np.array(loop_study["max_error"][name])
        assert err[-1] < err[0], (name, err)
    assert loop_study["pole_relative_error"][-1] < 1e-3


def test_no_overshoot_beyond_the_exact_solution(loop_study):
    sc = scenario.load(REGULATION)
    res = runner.run(sc)
    overshoot = res.channels["contact_force"].max() - 1.0
    # the simulated overshoot may exceed the exact one only by the simulation's own error
    assert overshoot <= loop_study["exact_overshoot"] + loop_study["max_error"]["contact_force"][-1]
