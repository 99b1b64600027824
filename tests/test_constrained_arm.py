"""The constrained arm in finite elements against the exact solution (issue 2)."""

import numpy as np
import pytest

from flexsim.studies import convergence
from flexsim.linear import modal, statics
from flexsim.files import modelfile
from flexsim.cli.app import main
from flexsim.simulate.integrators import Newmark


@pytest.fixture(scope="module")
def spec():
    from conftest import MODELS

    return modelfile.load(MODELS / "liu2016.toml")


@pytest.fixture(scope="module")
def frequency_study(spec):
    return convergence.frequency_study(spec)


def test_frequencies_converge_at_order_four(frequency_study):
    levels = frequency_study["elements"]
    err = np.array([[np.nan if e is None else e for e in row] for row in frequency_study["relative_error"]])
    sel = [levels.index(n) for n in (8, 16, 32)]
    h = 1.0 / np.array([8.0, 16.0, 32.0])
    for mode in range(6):
        slope = np.polyfit(np.log(h), np.log(err[sel, mode]), 1)[0]
        # Hermite cubics with consistent mass: order 4 in h (Strang & Fix); 3.8 allows the
        # pre-asymptotic bend of mode 6 at 8 elements
        assert slope >= 3.8, f"mode {mode + 1}: observed order {slope:.3f} between 8 and 32 elements"
    at32 = err[levels.index(32)]
    assert at32[0] < 1e-7, at32
    assert at32[:3].max() < 1e-5, at32


def test_fe_frequencies_approach_the_exact_ones_from_above(frequency_study):
    # Rayleigh-Ritz with consistent mass bounds the eigenfrequencies from above
    exact = np.array(frequency_study["exact_frequencies_hz"])
    for row in frequency_study["frequencies_hz"]:
        got = np.array([np.nan if f is None else f for f in row])
        ok = ~np.isnan(got)
        assert np.all(got[ok] >= exact[ok] * (1 - 1e-12))


def test_statics_match_eq20(spec):
    model = modelfile.build(spec.with_overrides({"mesh.elements": 5}))
    p = spec.params
    tau = 0.9
    out = statics.static_outputs(model, np.array([tau]))
    lam = out["contact_force"]
    # cubic static deflection: Hermite elements are exact to round-off (1e-11 with the
    # conditioning of the constrained system)
    assert lam == pytest.approx(tau / p["link.length"], rel=1e-11)
    assert out["hub_angle"] == pytest.approx(lam * p["link.length"] ** 2 / (3 * p["link.EI"]), rel=1e-11)
    assert out["root_moment"] == pytest.approx(tau, rel=1e-11)
    assert out["tip_deflection"] == pytest.approx(p["link.length"] * out["hub_angle"], rel=1e-11)


def test_open_loop_response_converges_at_order_two(spec):
    study = convergence.time_study(spec, steps=(2e-3, 1e-3, 5e-4, 2.5e-4, 1.25e-4))
    h = np.array(study["dt"])
    for name, err in study["max_error"].items():
        err = np.array(err)
        slope = np.polyfit(np.log(h), np.log(err), 1)[0]
        # Newmark average acceleration is second order (Newmark.order); +-0.15 for the
        # FE mesh's own (step-independent) error that the finest level starts to feel
        assert abs(slope - Newmark.order) < 0.15, f"{name}: observed order {slope:.3f}"
        assert err[-1] < 1e-4, f"{name}: finest error {err[-1]:.2e} relative to the peak"


def test_hub_equation_holds_in_the_simulation(spec):
    # I_h theta'' = tau - root moment (Liu eq. 7): theta'' by a central difference of the
    # samples (error O(dt^2) of the smooth response, far below 1e-3 of the peak)
    from flexsim.simulate.driver import simulate

    model = modelfile.build(spec.with_overrides({"mesh.elements": 8}))
    tau = convergence.smooth_torque()
    res = simulate(model, {"hub_torque": tau}, 1.0, 1e-4)
    th, t = res.channels["hub_angle"], res.time
    acc = (th[2:] - 2 * th[1:-1] + th[:-2]) / 1e-8
    lhs = spec.params["hub.inertia"] * acc
    rhs = res.channels["hub_torque"][1:-1] - res.channels["root_moment"][1:-1]
    assert np.abs(lhs - rhs).max() < 1e-3 * np.abs(rhs).max()


def test_modes_command_json(capsys, liu_model_path):
    import json

    assert main(["modes", str(liu_model_path), "--elements", "16", "--count", "4", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["model"] == "liu2016" and data["elements"] == 16
    assert len(data["frequencies_hz"]) == 4 and len(data["exact_frequencies_hz"]) == 4
    assert data["exact_frequencies_hz"][0] == pytest.approx(3.7953, rel=1e-4)
