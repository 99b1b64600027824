"""The O(n)-per-step linear paths: the modal Newmark recurrence and the exact integrator."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from flexsim.errors import IntegrationError
from flexsim.exact import open_loop_response
from flexsim.files import modelfile
from flexsim.model.arms import ARMS
from flexsim.simulate.driver import simulate
from flexsim.simulate.integrators import Exact, Newmark, newmark
from flexsim.simulate.integrators.exact import phi_functions
from flexsim.simulate.integrators.modal import ModalRecurrence
from flexsim.studies.convergence import smooth_torque

REPO = Path(__file__).resolve().parents[1]
CHANNELS = ("hub_angle", "contact_force", "root_moment")


def _liu(elements: int):
    spec = replace(modelfile.load(REPO / "models" / "liu2016.toml"), elements=elements)
    return spec, modelfile.build(spec)


@pytest.mark.parametrize("every", [1, 3, 7, 400])
def test_modal_recurrence_equals_the_dense_product(every):
    """Stepped from output to output (e steps at a time, the tail of 300 % e steps after the last output, e > n):
    the states at the outputs and the last state of the step-by-step product, with an input inside the step."""
    rng = np.random.default_rng(1)
    P = rng.normal(size=(12, 12))
    P *= 0.97 / np.max(np.abs(np.linalg.eigvals(P)))
    Q0, Q1, Qi = rng.normal(size=(12, 2)), rng.normal(size=(12, 2)), rng.normal(size=(12, 2))
    R, S = rng.normal(size=(301, 2)), rng.normal(size=(300, 2))
    x = rng.normal(size=12)
    lam, V = np.linalg.eig(P)
    rec = ModalRecurrence.from_eig(lam, V, Q0, Q1, inner=[(Qi, np.ones(12))])
    X, last = rec.run(x, R, every=every, inner=[S])
    ref = [x]
    for k in range(300):
        x = P @ x + Q0 @ R[k] + Q1 @ R[k + 1] + Qi @ S[k]
        ref.append(x)
    ref = np.array(ref)
    # round-off: cond(V) (here < 1e3) units of 1e-16 per step, accumulated over 300 steps
    np.testing.assert_allclose(X, ref[::every], rtol=0, atol=1e-10 * np.abs(ref).max())
    np.testing.assert_allclose(last, ref[-1], rtol=0, atol=1e-10 * np.abs(ref).max())


def test_modal_recurrence_declines_a_jordan_block():
    # a rigid-body mode: q' = v, v' = 0 stepped exactly is [[1, h], [0, 1]], not diagonalizable
    P = np.array([[1.0, 1e-3], [0.0, 1.0]])
    assert ModalRecurrence.of(P, np.zeros((2, 1)), np.zeros((2, 1))) is None


def test_modal_newmark_is_closer_to_an_extended_precision_reference_than_the_block_recurrence(monkeypatch):
    """The same Newmark recurrence in 80-bit arithmetic is the reference of both float64 paths."""
    _, model = _liu(8)
    tau = smooth_torque()
    r = lambda t: tau(np.asarray(t))[:, None]
    h, n = 2.5e-4, 400
    it = Newmark(model, h, r)
    P, Q0, Q1 = it.linear_step_matrices()
    L, L_r, E = it._lifting()
    P, Q0, Q1 = E @ P @ L, E @ (P @ L_r + Q0), E @ Q1
    R = r(h * np.arange(n + 1))
    ld = np.longdouble
    s, Pl, W = (E @ it.state).astype(ld), P.astype(ld), (R[:-1] @ Q0.T + R[1:] @ Q1.T).astype(ld)
    for k in range(n):
        s = Pl @ s + W[k]
    ref = s.astype(float)
    modal = Newmark(model, h, r)
    modal.run(n * h)
    assert modal.stats["linear_path"] == "modal"
    monkeypatch.setattr(newmark.NewmarkFamily, "_modal", lambda *a, **k: (None, None))
    dense = Newmark(model, h, r)
    dense.run(n * h)
    assert dense.stats["linear_path"] == "blocks"
    err = {name: np.abs(E @ run.state - ref).max() / np.abs(ref).max()
           for name, run in (("modal", modal), ("dense", dense))}
    assert err["modal"] <= max(err["dense"], 1e-12), err
    # the two float64 paths agree to round-off: measured 5e-12 (hub angle) and 7e-10 (contact force) at 32 elements
    q_m, q_d = E @ modal.state, E @ dense.state
    assert np.abs(q_m - q_d).max() <= 1e-9 * np.abs(q_d).max()


def test_phi_functions_series_and_closed_form_agree_at_the_switch():
    z = np.array([2.0 + 0.5j])
    phi1, phi2, phi3, _ = phi_functions(z, 4)
    np.testing.assert_allclose(phi1, np.expm1(z) / z, rtol=1e-14, atol=0)
    np.testing.assert_allclose(phi3, (np.exp(z) - 1 - z - z * z / 2) / z**3, rtol=1e-13, atol=0)
    near = phi_functions(np.array([0.9999999]), 4)
    far = phi_functions(np.array([1.0000001]), 4)
    for p, q in zip(near, far):
        np.testing.assert_allclose(p, q, rtol=1e-6, atol=0)  # 2e-7 apart in z: |phi'| < 1, so < 2e-7 apart


def test_exact_integrator_reaches_the_exact_open_loop_response_independently_of_the_step():
    spec, model = _liu(32)
    tau = smooth_torque()
    t_end = 1.0
    t = np.arange(0.0, t_end + 1e-9, 4e-3)
    exact = open_loop_response(ARMS[spec.arm].exact_parameters(spec.params), tau, t)
    errors = []
    for dt in (4e-3, 1e-3):
        res = simulate(model, {"hub_torque": tau}, t_end, dt, integrator="exact", output_every=int(round(4e-3 / dt)),
                       channels=CHANNELS)
        assert res.metadata["stats"]["linear_path"] == "modal"
        errors.append({c: np.abs(res.channels[c] - exact[c]).max() / np.abs(exact[c]).max() for c in CHANNELS})
    for c in CHANNELS:
        # no step error left: the remaining error is the FE mesh's (measured 4.9e-8 of the peak for the hub
        # angle at 32 elements, 4.6e-9 at 64, order 4 in the element length), the same at 4 ms and 1 ms
        assert errors[0][c] < 5e-7, (c, errors)
        assert abs(errors[0][c] - errors[1][c]) <= 0.01 * errors[1][c], (c, errors)


def test_exact_integrator_agrees_with_newmark_as_its_step_shrinks():
    _, model = _liu(8)
    tau = smooth_torque()
    ex = simulate(model, {"hub_torque": tau}, 0.6, 2e-3, integrator="exact", channels=CHANNELS)
    diffs = []
    for dt in (5e-4, 2.5e-4):
        nm = simulate(model, {"hub_torque": tau}, 0.6, dt, output_every=int(round(2e-3 / dt)), channels=CHANNELS)
        diffs.append(np.abs(nm.channels["hub_angle"] - ex.channels["hub_angle"]).max())
    # Newmark's error is second order in dt: halving dt divides it by 4 (observed rate within 0.1 of 2)
    rate = np.log2(diffs[0] / diffs[1])
    assert abs(rate - Newmark.order) < 0.1, rate


def test_exact_integrator_rejects_a_nonlinear_model():
    _, model = _liu(4)
    nl = replace(model, nonlinear_forces=(lambda t, q, v: (np.zeros_like(q), None, None),))
    with pytest.raises(IntegrationError, match="exact integrator needs a linear model"):
        Exact(nl, 1e-3, lambda t: np.zeros((np.size(t), 1)))


@pytest.mark.parametrize("integrator", ["newmark", "exact"])
def test_channels_alone_equal_the_channels_of_the_kept_states(integrator):
    _, model = _liu(8)
    tau = smooth_torque()
    kw = dict(integrator=integrator, output_every=4)
    alone = simulate(model, {"hub_torque": tau}, 0.4, 1e-3, **kw)
    full = simulate(model, {"hub_torque": tau}, 0.4, 1e-3, keep_states=True, **kw)
    assert alone.metadata["stats"]["linear_path"] == "modal"
    for name, y in full.channels.items():
        # the same modal sums in another order: round-off of the change of basis (cond(V) = 25 at 8 elements)
        np.testing.assert_allclose(alone.channels[name], y, rtol=0, atol=1e-11 * max(np.abs(y).max(), 1e-300))


def test_lifted_step_map_by_row_selection_is_the_product_of_the_lifting():
    """E P L, E (P L_r + Q0), E Q1 with E applied by indexing: the same numbers as the products (E selects rows)."""
    _, model = _liu(8)
    it = Newmark(model, 2.5e-4, lambda t: np.zeros((np.size(t), 1)))
    P, Q0, Q1 = it.linear_step_matrices()
    L, L_r, E = it._lifting()
    for got, ref in zip(it._lifted_step_matrices(L, L_r, E), (E @ P @ L, E @ (P @ L_r + Q0), E @ Q1)):
        np.testing.assert_array_equal(got, ref)
