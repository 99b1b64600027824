"""The worked nonlinear effect of examples/dead_band_spring.py: contract, limits and a replay through it."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from flexsim.files.measurement import Channel, Measurement
from flexsim.model.arms import ARMS
from flexsim.model.effects import EFFECTS, apply_effects, load_user_effects
from flexsim.simulate.replay import replay

REPO = Path(__file__).resolve().parents[1]
PARAMS = {"link.length": 0.9, "link.mass_per_length": 0.405, "link.EI": 2.9046, "hub.inertia": 0.01}
OUTPUTS = ["hub_angle", "contact_force", "root_moment"]


@pytest.fixture(scope="module")
def example():
    """The example's effect (and the linear spring of user_effect.py), registered for this module only."""
    import flexsim.model.effects as fx

    saved, loaded = dict(EFFECTS), dict(fx._LOADED_FILES)
    load_user_effects(REPO / "examples" / "dead_band_spring.py")
    load_user_effects(REPO / "examples" / "user_effect.py")
    yield EFFECTS["hub_dead_band_spring"]
    EFFECTS.clear()
    EFFECTS.update(saved)
    fx._LOADED_FILES.clear()
    fx._LOADED_FILES.update(loaded)


def arm():
    return ARMS["constrained_single_link"].build(PARAMS, 4)


def measurement(t, tau):
    zeros = np.zeros_like(t)
    return Measurement(time=t, channels={"hub_torque": Channel("hub_torque", tau, "N m", "input"),
                                         **{n: Channel(n, zeros, u, "output") for n, u in
                                            (("hub_angle", "rad"), ("contact_force", "N"), ("root_moment", "N m"))}},
                       arm="constrained_single_link")


def rms(x):
    return float(np.sqrt(np.mean(np.square(x))))


def test_local_jacobian_is_the_derivative(example):
    model = apply_effects(arm(), [{"name": "hub_dead_band_spring", "stiffness": 2.0, "gap": 0.01}])
    (force,) = model.nonlinear_forces
    assert force.rate_scale is None and force.dofs == (model.info["theta_dof"],)
    for theta in (-0.03, -0.0101, 0.0, 0.0099, 0.0102, 0.05):
        f, dq, dv = force.local(0.0, np.array([theta]), np.array([0.0]))
        h = 1e-7  # central difference: error O(h² f''') ~ 1e-10 against the smoothing s = 1e-4 rad
        fd = (force.local(0.0, np.array([theta + h]), np.array([0.0]))[0]
              - force.local(0.0, np.array([theta - h]), np.array([0.0]))[0]) / (2 * h)
        np.testing.assert_allclose(dq[0, 0], fd[0], rtol=1e-6, atol=1e-6)
        assert dv is None
    # inside the gap no torque (to e^(−δ/s) = e^-100), outside −k (|θ| − δ) to the smoothing's s log 2
    assert abs(force.local(0.0, np.array([0.005]), np.array([0.0]))[0][0]) < 1e-12
    np.testing.assert_allclose(force.local(0.0, np.array([0.03]), np.array([0.0]))[0], -2.0 * 0.02, atol=1e-9)


def test_replay_limits(example):
    """No gap: the linear spring of examples/user_effect.py; a gap wider than the motion: the arm without it."""
    t = np.arange(0.0, 0.15 + 1e-12, 1e-3)
    tau = 0.5 * np.sin(2 * np.pi * 7 * t) * np.minimum(t / 0.05, 1.0)
    m = measurement(t, tau)
    k = 2.0
    linear = replay(apply_effects(arm(), [{"name": "hub_torsional_spring", "stiffness": k}]), m, OUTPUTS).channels
    no_gap = apply_effects(arm(), [{"name": "hub_dead_band_spring", "stiffness": k, "gap": 0.01}])
    (force,) = no_gap.nonlinear_forces
    force.gap = 0.0  # below the fitting bounds, so set on the force: dz(θ) = θ exactly
    got = replay(no_gap, m, OUTPUTS).channels
    for n in OUTPUTS:
        # the replay holds the force linearly between points (second order) with step-doubling tolerance 1e-2
        # of its scale; against the exact linear model that leaves ~1e-4 of the signal (measured 1e-5 ... 1e-4)
        assert rms(got[n] - linear[n]) <= 1e-3 * rms(linear[n]), n
    nominal = replay(arm(), m, OUTPUTS).channels
    # the spring matters: without it the hub angle differs by far more than the tolerance above
    assert rms(nominal["hub_angle"] - linear["hub_angle"]) > 1e-2 * rms(linear["hub_angle"])
    assert float(np.abs(nominal["hub_angle"]).max()) < 0.2  # the motion stays inside a 0.5 rad gap
    wide = replay(apply_effects(arm(), [{"name": "hub_dead_band_spring", "stiffness": k, "gap": 0.5}]), m,
                  OUTPUTS).channels
    for n in OUTPUTS:
        np.testing.assert_allclose(wide[n], nominal[n], rtol=0, atol=1e-9 * rms(nominal[n]) + 1e-15)
