"""Replay a measurement's inputs through a model, exactly for a linear model: the simulated channels as a Result.

The model is brought to first-order form by the one state-space builder
(``flexsim.linear.statespace``: constraints and multipliers eliminated, the
nonlinear forces an extra input), and its linear part is discretized exactly
for the measurement's input hold (``flexsim.linear.discretize``, one matrix
exponential), so a linear model is replayed with no time-step error at all:
the only discretization left is the mesh, which
``flexsim.judge.refine.converged_replay`` checks by refinement (difference to
the 2N-element model in units of the sensor noise). The recurrence is
evaluated in blocks of samples (state recursion between blocks, Markov
parameters inside), which makes a 6000-sample replay of an 80-element model
take milliseconds. A model with nonlinear forces (friction) is sub-stepped
where the force changes (``flexsim.simulate.nonlinear``).

:func:`simulate_outputs` is the one replay body: :func:`replay` (a
measurement's inputs, returning :class:`flexsim.result.Result`),
:func:`synthesize` (a measurement made from a model) and the fits of
``flexsim.judge.diagnose`` all call it; for the nonlinear two-link arm at large
motion (:class:`flexsim.model.flexible.description.NonlinearTwoLink`) it hands
the replay to that arm's time-stepping body
(``flexsim.simulate.two_link_nonlinear.simulate_model``).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from flexsim.errors import FlexsimError
from flexsim.files.measurement import ARM_PARAMETERS, Channel, Measurement
from flexsim.linear.discretize import discretize
from flexsim.linear.statespace import StateSpace, state_space
from flexsim.model.flexible.description import NonlinearTwoLink
from flexsim.model.form import Model
from flexsim.simulate.initial import initial_state as resolve_initial_state
from flexsim.result import Result
from flexsim.simulate.nonlinear import DEFAULT_CHANGE, DEFAULT_SUBSTEPS, DEFAULT_TOL, nonlinear_response

#: block length of the linear recurrence (samples); any value gives the same result
BLOCK = 64


def _uniform_step(time: np.ndarray) -> float | None:
    dt = np.diff(time)
    h = float(np.median(dt))
    return h if np.all(np.abs(dt - h) <= 1e-9 * h) else None


def linear_response(C: np.ndarray, D: np.ndarray, Phi, G0, G1, U: np.ndarray, x0: np.ndarray) -> np.ndarray:
    """Outputs y_k = C x_k + D u_k, shape (n, ny), of x_{k+1} = Phi x_k + G0 u_k + G1 u_{k+1}.

    Evaluated in blocks of :data:`BLOCK` samples: the state is propagated
    from block to block (Phi^L), and inside a block the outputs are
    C Phi^j x_block plus a Toeplitz product of the Markov parameters with the
    block's inputs; the same numbers as the sample-by-sample loop, in a few
    matrix products.
    """
    n, nu = U.shape
    ny, nx = C.shape
    L = max(1, min(BLOCK, n))
    nb = -(-n // L)
    Upad = np.vstack([U, np.repeat(U[-1:], nb * L + 1 - n, axis=0)])  # inputs u_0 .. u_{nb L}
    # O_j = C Phi^j (j < L); R: block-end state from the inputs of the block
    O = np.empty((L, ny, nx))
    Oj = np.array(C, dtype=float)
    for j in range(L):
        O[j] = Oj
        Oj = Oj @ Phi
    # Markov parameters H0_m = C Phi^m G0, H1_m = C Phi^m G1, m = 0..L-2
    # y_{k0+j} = O_j x_{k0} + sum_{i<j} (H0_{j-1-i} u_{k0+i} + H1_{j-1-i} u_{k0+i+1}) + D u_{k0+j}
    O2 = O.reshape(L * ny, nx)
    H0 = (O2 @ G0).reshape(L, ny, nu)
    H1 = (O2 @ G1).reshape(L, ny, nu)
    # Toeplitz: T[j, i] (ny, nu) acting on u_{k0+i}, i = 0..L
    Tz = np.zeros((L, L + 1, ny, nu))
    diag = np.arange(L)
    Tz[diag, diag] += D
    jj, ii = np.tril_indices(L, -1)  # i < j
    Tz[jj, ii] += H0[jj - 1 - ii]
    Tz[jj, ii + 1] += H1[jj - 1 - ii]
    T2 = Tz.transpose(0, 2, 1, 3).reshape(L * ny, (L + 1) * nu)
    # state at block ends
    PhiL = np.linalg.matrix_power(Phi, L)
    W = np.zeros((nx, L + 1, nu))
    v0, v1 = G0.copy(), G1.copy()
    for i in range(L - 1, -1, -1):  # Phi^{L-1-i} G0 on u_i, Phi^{L-1-i} G1 on u_{i+1}
        W[:, i, :] += v0
        W[:, i + 1, :] += v1
        v0, v1 = Phi @ v0, Phi @ v1
    idx = np.arange(nb)[:, None] * L + np.arange(L + 1)[None, :]  # (nb, L + 1)
    Ublk = Upad[idx].reshape(nb, (L + 1) * nu)
    drive = Ublk @ W.reshape(nx, (L + 1) * nu).T
    X = np.empty((nb, nx))
    x = np.asarray(x0, dtype=float).copy()
    for k in range(nb):
        X[k] = x
        x = PhiL @ x + drive[k]
    Y = X @ O2.T + Ublk @ T2.T  # (nb, L ny)
    return Y.reshape(nb * L, ny)[:n]



def input_matrix(model: Model, measurement) -> np.ndarray:
    """Inputs r_k of the model from the measurement's channels of the same names, shape (n, n_r).

    A channel recorded with role ``output`` (the torque of a closed-loop run,
    where a controller computed it) drives the plant just the same.

    Raises
    ------
    FlexsimError
        A model input is not recorded in the measurement.
    """
    cols = []
    for name in model.inputs:
        channel = measurement.channels.get(name)
        if channel is None:
            have = [c for c, ch in measurement.channels.items() if ch.role == "input"]
            raise FlexsimError(
                f"{measurement.source or 'measurement'}: the model's input {name!r} is not an input channel of the "
                f"measurement (its inputs: {have or 'none'}); record the commanded {name} with role = input"
            )
        cols.append(np.asarray(channel.values, dtype=float))
    return np.column_stack(cols) if cols else np.zeros((measurement.time.size, 0))


def initial_state(model: Model, ss: StateSpace, kind: str, r0: np.ndarray) -> np.ndarray:
    """x_0 for ``initial_state`` ``"rest"`` (zero) or ``"equilibrium"`` (static under r_0)."""
    if kind == "rest":
        return np.zeros(ss.nx)
    x0 = resolve_initial_state(model, {"state": kind}, "initial_state", r=r0)
    return ss.state(x0.q, x0.v, x0.z)


def simulate_outputs(
    model: Model,
    time: np.ndarray,
    U: np.ndarray,
    outputs: Sequence[str],
    hold: str = "linear",
    initial: str = "rest",
    substeps: int | None = None,
    change: float | None = None,
    ss: StateSpace | None = None,
    tol: float | None = None,
) -> tuple[np.ndarray, dict]:
    """Outputs, shape (n, len(outputs)), of ``model`` driven by inputs U on ``time``.

    Parameters
    ----------
    model
        Assembled model.
    time
        Sample times [s], strictly increasing.
    U
        Inputs at the samples, shape (n, n_r), columns in ``model.inputs`` order.
    outputs
        Channel names.
    hold
        ``"linear"`` or ``"zero_order"`` between samples.
    initial
        ``"rest"`` or ``"equilibrium"``.
    substeps
        For nonlinear models: most sub-steps per sample interval (a power of 2; default
        :data:`DEFAULT_SUBSTEPS`); linear models need none.
    change
        Relative force change over a step below which it is accepted (default :data:`DEFAULT_CHANGE`).
    tol
        Step-doubling tolerance on the force, relative to its scale (default :data:`DEFAULT_TOL`).
    ss
        A precomputed :func:`state_space` (to reuse across calls).

    Returns
    -------
    (Y, method)
        The outputs as measured (the constants of :func:`output_offsets` added) and how they
        were computed.
    """
    time = np.asarray(time, dtype=float)
    if isinstance(model, NonlinearTwoLink):
        # the nonlinear two-link arm at large motion (flexsim.model.flexible.description.NonlinearTwoLink): its own
        # replay body, time-stepped from rest at model.initial_angles; ``initial``, ``substeps``, ``change``, ``tol``
        # and ``ss`` are of the linear replay and do not apply
        from flexsim.simulate.two_link_nonlinear import simulate_model  # numba: loaded when first needed

        if initial != "rest":
            raise FlexsimError(f"the nonlinear two-link arm starts at rest (initial_state = 'rest'); got {initial!r}")
        return simulate_model(model, time, np.asarray(U, dtype=float), list(outputs), hold)
    change = DEFAULT_CHANGE if change is None else float(change)
    tol = DEFAULT_TOL if tol is None else float(tol)
    ss = ss or state_space(model, outputs)
    x0 = initial_state(model, ss, initial, U[0])
    nonlinear = ss.B_f.shape[1] > 0
    method = {"discretization": "exact (matrix exponential)", "input_hold": hold,
              "elements": model.info.get("elements"), "states": ss.nx}
    if not nonlinear:
        h = _uniform_step(time)
        if h is not None:
            Phi, G0, G1 = discretize(ss.A, ss.B, h, hold)
            Y = linear_response(ss.C, ss.D, Phi, G0, G1, U, x0)
        else:
            Y = _variable_step_response(ss, time, U, x0, hold)
        return Y + output_offsets(model, outputs)[None, :], method
    m = int(substeps or DEFAULT_SUBSTEPS)
    if m < 1:
        raise FlexsimError(f"substeps must be >= 1; got {m}")
    if _uniform_step(time) is None:
        raise FlexsimError("a nonlinear model is replayed on a uniform time base only; resample the measurement")
    Y, count = nonlinear_response(ss, time, U, x0, hold, m, change, tol)
    method.update({"nonlinear": "force solved at every point (Newton), held linearly between points; adaptive "
                                "bisection of the sample interval by step doubling",
                   "max_substeps": m, "change": change, "tol": tol, "substeps_taken": count})
    return Y + output_offsets(model, outputs)[None, :], method


def _variable_step_response(ss, time, U, x0, hold) -> np.ndarray:
    cache: dict[float, tuple] = {}
    x = np.asarray(x0, dtype=float).copy()
    Y = np.empty((time.size, ss.C.shape[0]))
    Y[0] = ss.C @ x + ss.D @ U[0]
    for k in range(time.size - 1):
        h = float(time[k + 1] - time[k])
        key = round(h, 15)
        if key not in cache:
            cache[key] = discretize(ss.A, ss.B, h, hold)
        Phi, G0, G1 = cache[key]
        x = Phi @ x + G0 @ U[k] + G1 @ U[k + 1]
        Y[k + 1] = ss.C @ x + ss.D @ U[k + 1]
    return Y


def output_offsets(model: Model, outputs: Sequence[str]) -> np.ndarray:
    """Constant added to each output so that it reads as measured, shape (len(outputs),).

    Zero, except for a model linearized about a configuration whose channels
    are deviations from it (``info["channels_are_deviations"]``, the two-link
    arm): joint angles from ``info["configuration"]``, the end-effector
    position from ``info["tip_position"]``.
    """
    out = np.zeros(len(outputs))
    if not model.info.get("channels_are_deviations"):
        return out
    theta = list(model.info.get("configuration", ()))
    tip = list(model.info.get("tip_position", ()))
    for i, name in enumerate(outputs):
        if name.startswith("joint_angle_") and name[-1].isdigit() and int(name[-1]) <= len(theta):
            out[i] = float(theta[int(name[-1]) - 1])
        elif name in ("tip_x", "tip_y") and len(tip) >= 2:
            out[i] = float(tip[0] if name == "tip_x" else tip[1])
    return out



def replay(model: Model, measurement, outputs: Sequence[str] | None = None, substeps: int | None = None,
           change: float | None = None, tol: float | None = None) -> Result:
    """Replay the measurement's inputs through ``model`` from its initial state.

    Parameters
    ----------
    model
        Assembled model (its inputs must be input channels of the measurement).
    measurement
        A :class:`flexsim.files.measurement.Measurement`.
    outputs
        Channels to simulate (default: the measurement's outputs that the model has).
    substeps, change, tol
        For nonlinear models, see :func:`simulate_outputs`.

    Returns
    -------
    flexsim.result.Result
        The simulated output channels on the measurement's time base (as measured: see
        :func:`output_offsets`), the model's parameters, and how they were computed in
        ``metadata["method"]`` (discretization, hold, elements, states; sub-steps when nonlinear).
    """
    if outputs is None:
        outputs = [name for name in measurement.outputs if name in model.channels and name not in model.inputs]
    U = input_matrix(model, measurement)
    Y, method = simulate_outputs(model, measurement.time, U, outputs, measurement.input_hold,
                                 measurement.initial_state, substeps, change, tol=tol)
    return Result(time=np.asarray(measurement.time), channels={n: Y[:, i] for i, n in enumerate(outputs)},
                  units={n: model.channels[n].unit for n in outputs}, roles={n: "output" for n in outputs},
                  params=dict(model.params), metadata={"method": method})


def synthesize(model: Model, time: np.ndarray, inputs: dict[str, np.ndarray], noise_std: dict[str, float],
               seed: int | None = 0, initial_state: str = "rest", input_hold: str = "linear",
               description: str = "synthetic measurement (flexsim.simulate.replay.synthesize)"):
    """A measurement made by replaying ``model``: its outputs plus white Gaussian noise.

    Parameters
    ----------
    model
        The "true" arm (with whatever hidden effects).
    time
        Sample times [s].
    inputs
        Input name -> commanded samples (noise-free, role input).
    noise_std
        Output channel name -> noise std [channel unit]; these channels are recorded.
    seed
        Seed of ``numpy.random.default_rng`` for the noise.
    initial_state, input_hold
        As in the measurement format.

    Returns
    -------
    flexsim.files.measurement.Measurement
        With the nominal parameters of ``model`` (``model.params``, arm parameters only).
    """
    time = np.asarray(time, dtype=float)
    U = np.column_stack([np.asarray(inputs[name], dtype=float) for name in model.inputs])
    outputs = list(noise_std)
    Y, _ = simulate_outputs(model, time, U, outputs, input_hold, initial_state)  # as measured, not as deviations
    rng = np.random.default_rng(seed)
    channels = {name: Channel(name, inputs[name], model.channels[name].unit if name in model.channels else "N m",
                              "input") for name in model.inputs}
    for j, name in enumerate(outputs):
        noisy = Y[:, j] + rng.normal(0.0, float(noise_std[name]), time.size)
        channels[name] = Channel(name, noisy, model.channels[name].unit, "output", float(noise_std[name]))
    params = {k: v for k, v in model.params.items() if k in ARM_PARAMETERS.get(model.arm, {})}
    return Measurement(time=time, channels=channels, arm=model.arm, description=description,
                       initial_state=initial_state, input_hold=input_hold, parameters=params)
