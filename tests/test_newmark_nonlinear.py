"""The Newton path of the Newmark family: the iteration reduced to the forces' coordinates is the full Newton."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import scipy.linalg as la

from flexsim.errors import IntegrationError
from flexsim.files import scenario
from flexsim.model.form import Model
from flexsim.simulate import runner
from flexsim.simulate.integrators import HHTAlpha, Newmark, newmark_nonlinear
from flexsim.simulate.integrators.newmark_nonlinear import BandedLU, LocalForces, band_order

REPO = Path(__file__).resolve().parents[1]

#: The reduced and the full Newton are the same iteration; they differ by round-off alone, which the undamped
#: high modes of average acceleration carry along: over these runs two factorizations of the same step matrix
#: (band and dense LU, one reduced iteration) differ by up to 2e-10 of the contact force's peak (0.6 s at
#: 32 elements; 2e-9 over 2 s at 64: benchmarks/bench_nonlinear.py, docs/nonlinear_newton.md). 1e-8 bounds that
#: with a margin of 50. A wrong Jacobian or stopping test shows in the Newton counts, which must be equal; a wrong
#: right-hand side in the states.
RTOL = 1e-8


class CubicSpring:
    """A hardening spring −k q³ on one coordinate (a force of the position), with the Jacobian."""

    rate_scale = None

    def __init__(self, dof: int, k: float) -> None:
        self.dofs, self.k, self.scale = (int(dof),), float(k), 1.0

    def local(self, t, q_d, v_d):
        return -self.k * q_d**3, np.atleast_2d(-3.0 * self.k * q_d**2), None


class CubicDamper:
    """A damper −c v³ on two coordinates, coupled: −c (v₀ + v₁)³ on both (a force of the rates)."""

    def __init__(self, dofs, c: float) -> None:
        self.dofs, self.c, self.scale, self.rate_scale = tuple(int(d) for d in dofs), float(c), 1.0, 1.0

    def local(self, t, q_d, v_d):
        s = v_d.sum()
        return -self.c * s**3 * np.ones(2), None, -3.0 * self.c * s**2 * np.ones((2, 2))


class Plain:
    """A force as a plain callable f(t, q, v) on all n2 coordinates (no ``dofs``, ``local``): the full Newton."""

    def __init__(self, force, n2: int) -> None:
        self.force, self.n2, self.dofs = force, n2, np.asarray(force.dofs)

    def __call__(self, t, q, v):
        f_d, dq_d, dv_d = self.force.local(t, q[self.dofs], v[self.dofs])
        f = np.zeros(self.n2)
        f[self.dofs] = f_d
        ix = np.ix_(self.dofs, self.dofs)
        dq = dv = None
        if dq_d is not None:
            dq = np.zeros((self.n2, self.n2))
            dq[ix] = dq_d
        if dv_d is not None:
            dv = np.zeros((self.n2, self.n2))
            dv[ix] = dv_d
        return f, dq, dv


@pytest.fixture(scope="module")
def friction_files(tmp_path_factory):
    """Liu's arm with hub Coulomb friction (T_c = 0.02 N m), in the open-loop and the force-regulation scenario."""
    folder = tmp_path_factory.mktemp("friction")
    model = (REPO / "models" / "liu2016.toml").read_text()
    (folder / "model.toml").write_text(model + '\n[[effects]]\nname = "hub_coulomb_friction"\ntorque = 0.02\n')
    for name in ("liu2016_open_loop", "liu2016_force_regulation"):
        text = (REPO / "scenarios" / f"{name}.toml").read_text().replace("../models/liu2016.toml", "model.toml")
        (folder / f"{name}.toml").write_text(text)
    return folder


def resolved(folder, name, **overrides):
    sets = {"outputs.fields": False, **{key.replace("__", "."): value for key, value in overrides.items()}}
    return runner.resolve(scenario.load(folder / f"{name}.toml", sets))


def run(rs, forces=None):
    """The integrator of ``rs`` on its model (with ``forces`` instead of its own), run with the states kept."""
    model = rs.model if forces is None else Model(**{**rs.model.__dict__, "nonlinear_forces": tuple(forces)})
    cls = {"newmark": Newmark, "hht_alpha": HHTAlpha}[rs.integrator]
    names = list(model.inputs)

    def inputs(t):
        t = np.atleast_1d(t)
        return np.column_stack([np.broadcast_to(rs.signals[n](t), t.shape) if n in rs.signals else np.zeros(t.size)
                                for n in names])

    return cls(model, rs.dt, inputs, **rs.integrator_options).run(rs.t_end, keep_states=True)


def assert_same_run(a, b):
    sa, sb = a.metadata["stats"], b.metadata["stats"]
    assert sa["newton_iterations"] == sb["newton_iterations"], (sa, sb)
    for table_a, table_b in ((a.channels, b.channels), (a.states, b.states)):
        for name in table_b:
            ref = np.asarray(table_b[name])
            if ref.size == 0:
                continue
            err = np.max(np.abs(np.asarray(table_a[name]) - ref)) / max(np.max(np.abs(ref)), 1e-300)
            assert err <= RTOL, f"{name}: reduced and full Newton differ by {err:.2e} of the peak"


@pytest.mark.parametrize("name, elements, integrator, t_end", [
    ("liu2016_open_loop", 16, "newmark", 0.6),      # the first reversal of the hub at 0.52 s
    ("liu2016_open_loop", 32, "newmark", 0.6),
    ("liu2016_open_loop", 8, "hht_alpha", 0.3),     # the forces at t_n enter (weight −α)
    ("liu2016_force_regulation", 8, "newmark", 0.15),  # controller states, algebraic rows, a dense LU
], ids=["open-16", "open-32", "hht-8", "closed-loop-8"])
def test_reduced_newton_is_the_full_newton(friction_files, name, elements, integrator, t_end):
    rs = resolved(friction_files, name, mesh__elements=elements, solver__integrator=integrator, solver__t_end=t_end)
    reduced = run(rs)
    full = run(rs, [Plain(force, rs.model.n2) for force in rs.model.nonlinear_forces])
    assert reduced.metadata["stats"]["newton_path"].startswith("reduced")
    assert full.metadata["stats"]["newton_path"] == "full, dense"
    assert reduced.success and full.success
    assert_same_run(reduced, full)


def test_the_dense_factors_give_the_banded_ones(friction_files, monkeypatch):
    rs = resolved(friction_files, "liu2016_open_loop", mesh__elements=16, solver__t_end=0.6)
    banded = run(rs)
    monkeypatch.setattr(newmark_nonlinear, "BAND_SHARE", -1.0)
    dense = run(rs)
    assert banded.metadata["stats"]["newton_path"] == "reduced, banded LU (kl = 3, ku = 3)"
    assert dense.metadata["stats"]["newton_path"] == "reduced, dense LU"
    assert_same_run(banded, dense)


def test_several_forces_on_shared_and_separate_coordinates(friction_files):
    """Coulomb friction and a hardening spring on the hub, a coupled cubic damper on the hub and a link slope:
    d = 2 coordinates, Jacobians of the position and of the rates; the general (non-scalar) reduced iteration."""
    rs = resolved(friction_files, "liu2016_open_loop", mesh__elements=8, solver__t_end=0.15)
    (coulomb,) = rs.model.nonlinear_forces
    theta = coulomb.dof
    forces = [coulomb, CubicSpring(theta, 50.0), CubicDamper((theta, theta + 2), 0.5)]
    local = LocalForces(forces)
    assert local.dofs.tolist() == [theta, theta + 2] and not local.single
    reduced = run(rs, forces)
    full = run(rs, [Plain(force, rs.model.n2) for force in forces])
    assert reduced.metadata["stats"]["newton_path"].startswith("reduced")
    assert_same_run(reduced, full)
    # the forces change the run: the test is not one of the arm without them
    alone = run(rs)
    assert np.max(np.abs(alone.channels["hub_angle"] - reduced.channels["hub_angle"])) > 1e-6


def test_local_forces_are_the_sum_of_the_forces_on_their_coordinates():
    forces = [CubicSpring(0, 2.0), CubicDamper((0, 3), 0.5), CubicSpring(3, 1.5)]
    local = LocalForces(forces)
    rng = np.random.default_rng(1)
    q, v = rng.normal(size=5), rng.normal(size=5)
    f, dq, dv = local(0.0, q[local.dofs], v[local.dofs])
    full = [Plain(force, 5)(0.0, q, v) for force in forces]
    D = np.ix_(local.dofs, local.dofs)
    np.testing.assert_allclose(f, sum(x[0] for x in full)[local.dofs], rtol=1e-15, atol=0)
    np.testing.assert_allclose(dq, sum(x[1] for x in full if x[1] is not None)[D], rtol=1e-15, atol=0)
    np.testing.assert_allclose(dv, sum(x[2] for x in full if x[2] is not None)[D], rtol=1e-15, atol=0)


def test_step_operators_are_the_step_right_hand_side(friction_files):
    """The right-hand-side operator and the predictor are the integrator's ``_rhs``, as maps (round-off)."""
    rs = resolved(friction_files, "liu2016_force_regulation", mesh__elements=4, solver__integrator="hht_alpha",
                  solver__t_end=0.01)
    stepper = HHTAlpha(rs.model, rs.dt, lambda t: np.zeros((np.size(t), rs.model.nr)))
    newton = stepper._newton
    D = newton.forces.dofs
    rng = np.random.default_rng(0)
    s, r0, r1 = rng.normal(size=stepper.state.size), rng.normal(size=rs.model.nr), rng.normal(size=rs.model.nr)
    f0 = np.zeros(rs.model.n2)
    f0[D] = rng.normal(size=D.size)
    rhs, pred = stepper._rhs(s, r0, r1, f0, 0.0)
    ours = newton.rhs_op @ np.concatenate((s, r0, r1)) + newton.rhs_f0 @ f0[D]
    # the same products summed in another order: round-off of the largest term (S carries 1/(beta h^2) rows)
    scale = np.max(np.abs(newton.rhs_op)) * np.max(np.abs(s))
    assert np.max(np.abs(ours - rhs)) <= 1e-13 * scale
    ours_pred = newton.pred_op @ s
    np.testing.assert_allclose(ours_pred, np.concatenate(pred), rtol=0, atol=1e-13 * np.max(np.abs(s)))


def test_banded_lu_solves_the_step_matrix(friction_files):
    rs = resolved(friction_files, "liu2016_open_loop", mesh__elements=24, solver__t_end=0.01)
    S = Newmark(rs.model, rs.dt, lambda t: np.zeros((np.size(t), 1))).S
    order, kl, ku = band_order(S)
    assert sorted(order.tolist()) == list(range(S.shape[0]))
    assert kl + ku <= 8  # the FE bands and one pin constraint, renumbered: not the n = 50 of the natural order
    rng = np.random.default_rng(2)
    for b in (rng.normal(size=S.shape[0]), rng.normal(size=(S.shape[0], 3))):
        x = BandedLU(S).solve(b)
        # backward stable (partial pivoting): the residual is round-off of |S| |x|
        assert np.max(np.abs(S @ x - b)) <= 1e-13 * np.max(np.abs(S)) * np.max(np.abs(x)) * S.shape[0]
        np.testing.assert_allclose(x, la.solve(S, b), rtol=1e-9, atol=0)
    singular = S.copy()
    singular[:, 3] = 0.0
    with pytest.raises(IntegrationError, match="singular"):
        BandedLU(singular)
