"""A constant linear recurrence x_{k+1} = P x_k + Q u_k evaluated in blocks of steps by matrix products.

Lifting the recurrence over a block of L steps (Meyer & Burrus, "A unified
analysis of multirate and periodically time-varying digital filters", IEEE
Trans. Circuits Syst. 22, 1975, 162-168) gives, for the block that starts at
step k0 and the outputs y = C x at the steps k0 + j,

    x_{k0+L}  = P^L x_{k0} + Σ_{i<L} P^{L-1-i} Q u_{k0+i}
    y_{k0+j}  = C P^j x_{k0} + Σ_{i<j} C P^{j-1-i} Q u_{k0+i}      (the Markov parameters C P^m Q)

The input terms of all blocks are one matrix product each, and only the
block-to-block propagation x ← P^L x is sequential: one matrix-vector
product per block, n²/L per step instead of the n² of the step-by-step
product, whatever the conditioning of P's eigenvectors: this is the path of
the closed loops, whose eigenvectors are too ill-conditioned for the modal
recurrence (:mod:`flexsim.simulate.integrators.modal`). L would be ∝ n for
O(n) work per step, but round-off bounds it (:data:`MAX_BLOCK_STATES`), so
the propagation costs n³/16 000 per step (1/60 of the product at n = 259,
1/30 at n = 515). The one-time set-up (the powers P^m Q, C P^j, P^L) is O(n³).

The numbers are those of the step-by-step product to round-off: the same sums
of the same powers of P, associated differently (for the ill-conditioned
closed loop, as close to an extended-precision recurrence as the product:
``tests/test_closed_loop_paths.py``).
"""

from __future__ import annotations

import time as _time

import numpy as np

#: steps evaluated per chunk of blocks (bounds the memory of the block inputs; progress is reported between chunks)
CHUNK = 65536

#: bound on L · nx (steps per block times states): the Markov sums of the undamped closed loop (hidden modes that
#: do not decay) gather round-off with the block length and the mesh. Measured on the Liu force regulation against
#: an extended-precision recurrence, the control input (the small difference of torque and root moment) is off by
#: 1.6-1.9e-6 of its peak for L = 10..60 at 32 elements (nx = 259; the step-by-step product: 1.9e-6; L = 80..190:
#: 4e-6 to 6e-6) and by 5.4e-6 / 1.4e-5 / 1.0e-4 for L = 10 / 30 / 60 at 64 elements (nx = 515, 0.5 s; the
#: step-by-step product: 1.6e-5). So L · nx <= 16 000 keeps the block path as close as the product; the
#: propagation then costs nx²/L = nx³/16 000 per step, below the product's nx² for any nx < 16 000.
MAX_BLOCK_STATES = 16000


def block_length(nx: int, p: int, nu: int, every: int, n_steps: int) -> int:
    """Steps per block, a multiple of ``every``: about the L that minimizes the work per step.

    Per step the block form costs nx²/L (the propagation) + p L nu / every
    (the Toeplitz product of the Markov parameters at the outputs), least at
    L = nx sqrt(every / (p nu)); at most :data:`MAX_BLOCK_STATES` / nx (round-off) and the run's length.
    """
    best = min(nx * np.sqrt(every / max(p * nu, 1)), MAX_BLOCK_STATES / max(nx, 1))
    m = int(max(1, round(best / every)))
    return every * max(1, min(m, n_steps // every if n_steps >= every else 1))


def block_recurrence(P: np.ndarray, Q: np.ndarray, U: np.ndarray, x0: np.ndarray, C: np.ndarray, every: int,
                     length: int | None = None, progress=None) -> tuple[np.ndarray, np.ndarray]:
    """Outputs C x_k at k = 0, every, 2 every, ... <= n and the last state x_n of x_{k+1} = P x_k + Q U[k].

    Parameters
    ----------
    P, Q
        Step map (nx, nx) and input matrix (nx, nu).
    U
        Inputs of the steps, shape (n, nu): u_k drives the step from k to k + 1.
    x0
        Initial state, shape (nx,).
    C
        Output rows, shape (p, nx) (the identity for the states themselves).
    every
        Output every ``every`` steps.
    length
        Steps per block (a multiple of ``every``); :func:`block_length` when None.
    progress
        Called with the fraction of the steps done, about twice a second on long runs.

    Returns
    -------
    Y, x_n
        Shapes (n // every + 1, p) and (nx,).

    Raises
    ------
    FloatingPointError
        A state is not finite (a growing recurrence).
    """
    n, nu = U.shape
    nx, p = P.shape[0], C.shape[0]
    L = block_length(nx, p, nu, every, n) if length is None else int(length)
    m = L // every                                   # outputs per block, at j = 0, every, ..., L - every
    n_out = n // every + 1
    nb = -(-n_out // m)                              # blocks holding the outputs (the last one padded)
    Upad = np.zeros((nb * L, nu))
    Upad[:n] = U                                     # zero inputs past step n reach no output at k <= n
    # Markov parameters: G[j] = P^j Q, j < L; O[a] = C P^(a every), a < m
    G = np.empty((L, nx, nu))
    g = np.array(Q, dtype=float)
    for j in range(L):
        G[j] = g
        g = P @ g
    P_every = np.linalg.matrix_power(P, every)
    O = np.empty((m, p, nx))
    o = np.array(C, dtype=float)
    for a in range(m):
        O[a] = o
        o = o @ P_every
    P_L = np.linalg.matrix_power(P_every, m)
    # block-end state from the block's inputs: column block i carries P^(L-1-i) Q
    drive_matrix = G[::-1].transpose(1, 0, 2).reshape(nx, L * nu)
    # Toeplitz of the Markov parameters H[j] = C P^j Q: output a reads u_i, i < a every, through H[a every - 1 - i]
    H = np.einsum("pn,jnu->jpu", C, G)
    T = np.zeros((m, p, L, nu))
    for a in range(1, m):
        j = a * every
        T[a, :, :j, :] = H[j - 1 :: -1].transpose(1, 0, 2)
    T = T.reshape(m * p, L * nu)
    O = O.reshape(m * p, nx)
    Y = np.empty((nb * m, p))
    x = np.array(x0, dtype=float)
    b_last = n // L                                  # the block of the last step
    x_last_block = None
    chunk = max(1, CHUNK // L)
    last_report = _time.perf_counter()
    for c0 in range(0, nb, chunk):
        c1 = min(nb, c0 + chunk)
        blocks = Upad[c0 * L : c1 * L].reshape(c1 - c0, L * nu)
        drive = blocks @ drive_matrix.T              # (blocks, nx)
        X = np.empty((c1 - c0, nx))
        for b in range(c1 - c0):
            X[b] = x
            x = P_L @ x + drive[b]
        if not np.all(np.isfinite(X)):
            raise FloatingPointError("non-finite state")
        Y[c0 * m : c1 * m] = (X @ O.T + blocks @ T.T).reshape((c1 - c0) * m, p)
        if c0 <= b_last < c1:
            x_last_block = X[b_last - c0].copy()
        if progress is not None and _time.perf_counter() - last_report > 0.5:
            progress(min(1.0, c1 * L / n))
            last_report = _time.perf_counter()
    Y = Y[:n_out]
    # the last state: from the start of its block, step by step (fewer than L steps)
    x = x_last_block
    for k in range(b_last * L, n):
        x = P @ x + Q @ U[k]
    if not np.all(np.isfinite(x)):
        raise FloatingPointError("non-finite state")
    return Y, x
