"""Linear runs without a modal basis: the block recurrence, the closed Liu loop on it, and the exact integrator
against the matrix-exponential response of the same FE model."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import scipy.linalg as la

from flexsim.files import scenario
from flexsim.linear import statespace
from flexsim.simulate import runner
from flexsim.simulate.driver import input_function, simulate
from flexsim.simulate.integrators import Newmark
from flexsim.simulate.integrators.blocks import block_recurrence

REPO = Path(__file__).resolve().parents[1]
REGULATION = REPO / "scenarios" / "liu2016_force_regulation.toml"
OPEN = REPO / "scenarios" / "liu2016_open_loop.toml"


@pytest.mark.parametrize("every, length", [(1, None), (1, 7), (10, None), (10, 40), (3, 3)])
def test_block_recurrence_equals_the_step_by_step_product(every, length):
    rng = np.random.default_rng(2)
    nx, nu, p, n = 15, 2, 4, 503   # n not a multiple of the block: the last, padded block and the tail steps
    P = rng.normal(size=(nx, nx))
    P *= 0.98 / np.max(np.abs(np.linalg.eigvals(P)))
    Q, C = rng.normal(size=(nx, nu)), rng.normal(size=(p, nx))
    U, x = rng.normal(size=(n, nu)), rng.normal(size=nx)
    Y, last = block_recurrence(P, Q, U, x, C, every, length)
    ref = [C @ x]
    for k in range(n):
        x = P @ x + Q @ U[k]
        if (k + 1) % every == 0:
            ref.append(C @ x)
    ref = np.array(ref)
    # the same sums of the same powers, associated differently: a few units of 1e-16 per term, here < 1e-13
    np.testing.assert_allclose(Y, ref, rtol=0, atol=1e-13 * np.abs(ref).max())
    np.testing.assert_allclose(last, x, rtol=0, atol=1e-13 * np.abs(x).max())


def test_block_recurrence_stops_at_a_growing_state():
    P = np.array([[1e3]])
    with np.errstate(over="ignore", invalid="ignore"), pytest.raises(FloatingPointError):
        block_recurrence(P, np.ones((1, 1)), np.ones((400, 1)), np.ones(1), np.eye(1), 1)


def _loop(elements: int, t_end: float):
    sc = scenario.load(REGULATION, {"mesh.elements": elements, "solver.t_end": t_end})
    return sc, runner.resolve(sc)


def test_closed_loop_on_the_block_path_is_as_close_to_an_extended_precision_recurrence_as_the_dense_product():
    """The archive's channels of the closed Liu loop: the block path against the same Newmark recurrence in
    80-bit arithmetic, beside today's step-by-step float64 product."""
    sc, rs = _loop(8, 0.2)
    res = runner.execute(rs)
    assert res.metadata["stats"]["linear_path"] == "blocks"
    model = rs.model
    it = Newmark(model, rs.dt, input_function(model, rs.signals), q0=rs.initial.q, v0=rs.initial.v, z0=rs.initial.z)
    P, Q0, Q1 = it.linear_step_matrices()
    L, L_r, E = it._lifting()
    P, Q0, Q1 = E @ P @ L, E @ (P @ L_r + Q0), E @ Q1
    every = int(sc.outputs["every"])
    n = int(round(rs.t_end / rs.dt))
    R = it.inputs(rs.dt * np.arange(n + 1))
    names, blocks = model.channel_matrix(list(res.channels))
    Cs = np.hstack([blocks["q"], blocks["v"], blocks["a"], blocks["mu"], blocks["z"], np.zeros_like(blocks["z"])])
    C, D = Cs @ L, Cs @ L_r + blocks["r"]
    W = R[:-1] @ Q0.T + R[1:] @ Q1.T

    def stepped(dtype):
        x, Pd, Wd = (E @ it.state).astype(dtype), P.astype(dtype), W.astype(dtype)
        out = [x]
        for k in range(n):
            x = Pd @ x + Wd[k]
            if (k + 1) % every == 0:
                out.append(x)
        return np.array(out, dtype=float) @ C.T + R[::every] @ D.T

    ref, dense = stepped(np.longdouble), stepped(np.float64)
    for i, name in enumerate(names):
        peak = max(np.abs(ref[:, i]).max(), 1e-300)
        err_blocks = np.abs(res.channels[name] - ref[:, i]).max() / peak
        err_dense = np.abs(dense[:, i] - ref[:, i]).max() / peak
        # round-off of an ill-conditioned loop (hidden undamped modes; the control input is the small difference
        # of torque and root moment): measured at 32 elements over 3 s, 1.6e-6 (blocks) and 1.9e-6 (dense) of the
        # control input's peak, 1e-10 of the hub angle's; here the blocks may not be worse than 3x the dense product
        assert err_blocks <= max(3.0 * err_dense, 1e-11), (name, err_blocks, err_dense)


def test_closed_loop_step_map_eigenvalues_are_the_cayley_transform_of_the_loop_poles():
    """Average acceleration is the trapezoidal rule: its step map has the eigenvalues (1 + s h/2)/(1 - s h/2)
    of the continuous closed-loop poles s (statespace.poles), an identity of the path the block recurrence steps."""
    sc, rs = _loop(6, 0.01)
    h = rs.dt
    it = Newmark(rs.model, h, input_function(rs.model, rs.signals))
    P = it.linear_step_matrices()[0]
    L, _, E = it._lifting()
    lam = la.eigvals(E @ P @ L)
    s = statespace.poles(rs.model)
    cayley = (1 + s * h / 2) / (1 - s * h / 2)
    # the constrained directions (G q = G v = 0) add eigenvalues 0 to the lifted map (q, v, z), and the
    # algebraic rows of the PD law (u, the compensator pin: poles at infinity) the eigenvalues -1; the others match
    lam = lam[(np.abs(lam) > 1e-8) & (np.abs(lam + 1.0) > 1e-8)]
    assert lam.size == cayley.size
    for c in cayley:
        # eigenvalues of the non-normal loop to ~1e-8 (repeated hidden modes: square-root sensitivity to round-off)
        assert np.min(np.abs(lam - c)) <= 1e-7, c


def _exponential_response(ss, x0, rates_and_amplitudes, t):
    """y(t) of x' = A x + B r, y = C x + D r for r(t) = Σ a_j e^{s_j t}: x = e^{At}(x0 - x_p(0)) + x_p(t) with the
    particular solution x_p(t) = Σ (s_j I - A)⁻¹ B a_j e^{s_j t}, e^{At} by one matrix exponential of the output
    step. A is balanced first (x = D x̃, LAPACK dgebal): the closed loop's A has cond 5.6e9 at 8 elements, and
    unbalanced the same reference computed two ways (recursion, expm at each t) differed by 1e-9."""
    d = la.matrix_balance(ss.A, permute=False, separate=True)[1][0]
    A, B, C, D = ss.A * d[None, :] / d[:, None], ss.B / d[:, None], ss.C * d[None, :], ss.D
    eye = np.eye(A.shape[0])
    parts = [(s, la.solve(s * eye - A, B[:, 0] * a)) for s, a in rates_and_amplitudes]
    xp = lambda tt: sum(np.exp(s * tt) * v for s, v in parts)   # noqa: E731
    r = lambda tt: sum(a * np.exp(s * tt) for s, a in rates_and_amplitudes)   # noqa: E731
    step = la.expm(A * (t[1] - t[0]))
    xh = x0 / d - xp(0.0)
    out = []
    for tk in t:
        out.append(C @ (xh + xp(tk)) + D[:, 0] * r(tk))
        xh = step @ xh
    return np.array(out)


@pytest.mark.parametrize("loop", ["open", "closed"])
def test_exact_integrator_reproduces_the_exact_response_of_the_same_fe_model(loop):
    """To 1e-9 of each channel's peak. The reference is the FE model's own exact response (matrix exponential and
    resolvent, no input interpolation), not the papers' series: Liu's closed-loop series converges like
    poles^-3 for the torques and the FE loop's poles differ from eq. 56 by 6e-5 at 32 elements; the open loop's
    FE error is 4.6e-9 of the peak at 64 elements and did not fall below 1e-8 at 128 (round-off of the
    stiff mesh), so neither paper comparison can show 1e-9 (test_linear_paths holds the mesh-limited one)."""
    # lambda_d of eq. 58 for the loop; the same exponentials as a hub torque [N m] for the open loop
    terms = [(0.0, 1.0), (-5.0, -6.0), (-6.0, 5.0)]   # (rate s_j [1/s], amplitude a_j)
    if loop == "closed":
        _, rs = _loop(8, 1.0)
        model, q0, v0, z0 = rs.model, rs.initial.q, rs.initial.v, rs.initial.z
        name = "contact_force_reference"
    else:
        sc = scenario.load(OPEN, {"mesh.elements": 8})
        model, q0, v0, z0 = runner.resolve(sc).model, None, None, None
        name = "hub_torque"
    signal = lambda t: sum(a * np.exp(s * np.asarray(t)) for s, a in terms)   # noqa: E731
    res = simulate(model, {name: signal}, 1.0, 1e-3, integrator="exact", q0=q0, v0=v0, z0=z0, output_every=5)
    ss = statespace.state_space(model)
    x0 = ss.state(*(np.zeros(model.n2) if x is None else x for x in (q0, v0)),
                  np.zeros(model.n1) if z0 is None else z0)
    ref = _exponential_response(ss, x0, terms, res.time)
    assert res.metadata["stats"]["linear_path"] == ("blocks" if loop == "closed" else "modal")
    peaks = {c: np.abs(ref[:, i]).max() for i, c in enumerate(ss.outputs)}
    for i, channel in enumerate(ss.outputs):
        if channel not in res.channels or peaks[channel] == 0.0:
            continue
        # the control input u = hub torque - root moment is their small difference (peak 1.6e-2 N m against
        # 0.9 N m): its round-off is the torque's, so it is held to 1e-9 of the torque's peak (measured 2.3e-9 of
        # its own, 4e-11 of the torque's); every other channel to 1e-9 of its own peak (measured <= 4.2e-10).
        # The cubic input interpolation errs by ~h^4 |r''''| / 384 = 4e-15 per step at h = 1 ms, rates <= 6/s.
        peak = peaks["hub_torque"] if channel == "control_input" else peaks[channel]
        err = np.abs(res.channels[channel] - ref[:, i]).max() / peak
        assert err <= 1e-9, (channel, err)
