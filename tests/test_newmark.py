"""Newmark-family integrators: order, energy, stability, contract."""

from pathlib import Path

import numpy as np
import pytest

from flexsim.errors import IntegrationError
from flexsim.files import scenario
from flexsim.simulate import runner
from flexsim.simulate.integrators import HHTAlpha, Newmark
from flexsim.model.form import Channel, Model


def oscillator(omega=2.0 * np.pi, mass=1.5, damping=0.0, constrained=False) -> Model:
    """A mass on a spring (optionally a second, pinned coordinate to exercise constraints)."""
    n = 2 if constrained else 1
    M = np.eye(n) * mass
    K = np.eye(n) * mass * omega**2
    C = np.eye(n) * damping
    G = np.array([[0.0, 1.0]]) if constrained else np.zeros((0, n))
    e = np.eye(n)
    channels = {"x": Channel("x", "m", q=e[0]), "xdot": Channel("xdot", "m/s", v=e[0])}
    if constrained:
        channels["reaction"] = Channel("reaction", "N", mu=np.array([1.0]))
    return Model(
        arm="test", M=M, C=C, K=K, B=e[:, :1], inputs=("force",), G=G, channels=channels,
        dof_names=tuple(f"x{i}" for i in range(n)), params={},
    )


def zero(t):
    return np.zeros((np.size(t), 1))


def test_average_acceleration_conserves_energy_to_round_off():
    # trapezoidal Newmark keeps the energy of an undamped linear system exactly
    # (the recurrence is symplectic-like for linear problems): rtol 1e-12 is round-off
    model = oscillator()
    solver = Newmark(model, 0.013, zero, q0=np.array([0.1]), v0=np.array([0.3]))
    traj = solver.run(0.013 * 2000)
    x, v = traj.channels["x"], traj.channels["xdot"]
    energy = 0.5 * 1.5 * v**2 + 0.5 * 1.5 * (2 * np.pi) ** 2 * x**2
    np.testing.assert_allclose(energy, energy[0], rtol=1e-12, atol=0)


@pytest.mark.parametrize("cls,opts", [(Newmark, {}), (HHTAlpha, {"spectral_radius": 0.8})], ids=["newmark", "hht0.8"])
def test_second_order_convergence_on_a_forced_oscillator(cls, opts):
    omega = 2 * np.pi
    w_f = 3.0
    model = oscillator(omega, mass=1.0)

    def force(t):
        return np.sin(w_f * np.asarray(t, dtype=float)).reshape(-1, 1)

    T = 2.0
    # exact: x = (sin(w_f t) - (w_f/omega) sin(omega t)) / (omega^2 - w_f^2)
    exact = (np.sin(w_f * T) - w_f / omega * np.sin(omega * T)) / (omega**2 - w_f**2)
    steps = np.array([0.02, 0.01, 0.005, 0.0025])
    errs = []
    for h in steps:
        traj = cls(model, h, force, **opts).run(T)
        errs.append(abs(traj.channels["x"][-1] - exact))
    slope = np.polyfit(np.log(steps), np.log(errs), 1)[0]
    assert abs(slope - cls.order) < 0.1, f"observed order {slope:.3f}, expected {cls.order}"


def test_constraint_reaction_and_position_level_enforcement():
    # pinned second coordinate under a force: its reaction balances the force exactly
    model = oscillator(constrained=True)
    model = Model(**{**model.__dict__, "B": np.array([[1.0], [1.0]])})

    def force(t):
        return np.full((np.size(t), 1), 0.5)

    traj = Newmark(model, 0.01, force).run(1.0, keep_states=True)
    np.testing.assert_allclose(traj.states["q"][:, 1], 0.0, rtol=0, atol=1e-15)
    # generalized force on the pinned coordinate: 0.5 + G^T mu = 0
    np.testing.assert_allclose(traj.channels["reaction"], -0.5, rtol=1e-12, atol=0)


def test_hht_dissipates_high_frequencies():
    model = oscillator(omega=1000.0)
    traj = HHTAlpha(model, 0.01, zero, q0=np.array([1.0]), spectral_radius=0.5).run(1.0)
    assert abs(traj.channels["x"][-1]) < 1e-6


def test_unstable_explicit_step_is_rejected_with_a_clear_message():
    model = oscillator(omega=100.0)
    solver = Newmark(model, 0.05, zero, q0=np.array([1.0]), beta=0.0, gamma=0.5)
    with pytest.raises(IntegrationError, match="unstable.*smaller solver.dt"):
        solver.run(1.0)


def test_step_after_finish_is_an_error():
    solver = Newmark(oscillator(), 0.1, zero)
    solver.run(0.5)
    with pytest.raises(RuntimeError, match="after the integration finished"):
        solver.step()


def test_step_must_divide_the_span():
    with pytest.raises(IntegrationError, match="whole number"):
        Newmark(oscillator(), 0.3, zero).run(1.0)


def test_bad_parameters():
    with pytest.raises(IntegrationError, match="positive"):
        Newmark(oscillator(), -0.1, zero)
    with pytest.raises(IntegrationError, match=r"\[0.5, 1\]"):
        HHTAlpha(oscillator(), 0.1, zero, spectral_radius=0.2)


def test_nonlinear_force_newton_matches_linear_equivalent():
    # a "nonlinear" force that is in fact linear (-k2 x) must give the linear answer
    k2 = 30.0
    base = oscillator(omega=2.0, mass=1.0)

    def spring(t, q, v):
        return -k2 * q, -k2 * np.eye(1), None

    nonlin = Model(**{**base.__dict__, "nonlinear_forces": (spring,)})
    lin = Model(**{**base.__dict__, "K": base.K + k2})
    a = Newmark(nonlin, 0.01, zero, q0=np.array([0.2])).run(1.0)
    b = Newmark(lin, 0.01, zero, q0=np.array([0.2])).run(1.0)
    np.testing.assert_allclose(a.channels["x"], b.channels["x"], rtol=0, atol=1e-12)


@pytest.mark.parametrize("integrator, options", [("newmark", {"beta": 0.3, "gamma": 0.6}),
                                                 ("hht_alpha", {"spectral_radius": 0.8}), ("exact", {})])
def test_a_scenarios_integrator_options_are_the_integrators_declared_parameters(integrator, options):
    path = Path(__file__).resolve().parents[1] / "scenarios" / "liu2016_open_loop.toml"
    overrides = {"solver.integrator": integrator, "mesh.elements": 2, **{f"solver.{k}": v for k, v in options.items()}}
    rs = runner.resolve(scenario.load(path, overrides))
    assert rs.integrator_options == options
