"""The sub-stepped replay of one rate-dependent tanh friction force, compiled (numba).

The same steps, the same step-doubling decisions and the same scalar solve as
:class:`flexsim.simulate.nonlinear._NonlinearStepper` on its scalar fast path
(one force reading one rate, ``f(v) = −T tanh(v/v_s)``: the hub's regularized
Coulomb friction), written as loops so that a 6000-sample replay with tens of
thousands of sub-steps costs milliseconds instead of about a second of Python
(``tests/test_replay.py`` checks it against the Python stepper to round-off), in the eigenvector basis of
the step map, where each sub-step costs O(n) instead of the dense map's O(n²)
(``flexsim.simulate.nonlinear._modal_levels``; where that basis is ill-conditioned the Python stepper runs).
The recursion of ``_advance`` becomes an explicit stack of pending
half-intervals, visited in time order.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def _rate_force(torque, smoothing, v):
    x = v / smoothing
    if abs(x) > 40.0:
        return (-torque if x > 0 else torque), 0.0
    th = math.tanh(x)
    return -torque * th, -torque / smoothing * (1.0 - th * th)


@njit(cache=True)
def _solve_rate(torque, smoothing, scale, v_pred, p_v, tol):
    """Solve v = v_pred + p_v f(v) for the force f (as ``nonlinear._solve_rate_force``)."""
    lo = v_pred - abs(p_v) * scale
    hi = v_pred + abs(p_v) * scale
    v = v_pred
    for _ in range(200):
        f, dfv = _rate_force(torque, smoothing, v)
        g = v - v_pred - p_v * f
        if abs(g) <= tol * (1.0 + abs(v)) + 1e-300:
            return f
        if g > 0:
            hi = v
        else:
            lo = v
        dg = 1.0 - p_v * dfv
        step = v - g / dg if dg > 0 else 0.5 * (lo + hi)
        v = step if lo < step < hi else 0.5 * (lo + hi)
        if hi - lo <= tol * (1.0 + abs(v)):
            return _rate_force(torque, smoothing, v)[0]
    return _rate_force(torque, smoothing, v)[0]


@njit(cache=True)
def _step(LAM, G0, G1, F0, GF1, ev, PV, d, z, f, ua, ub, torque, smoothing, scale, out):
    """One step of level d from (z, f) with inputs ua -> ub, in modal coordinates z = V^-1 x (the transition is
    diagonal, LAM[d]: O(nx nu) a step): the end state in ``out``, the end force returned."""
    nx = z.size
    nu = ua.size
    for i in range(nx):
        s = LAM[d, i] * z[i] + F0[d, i] * f
        for j in range(nu):
            s += G0[d, i, j] * ua[j] + G1[d, i, j] * ub[j]
        out[i] = s
    v_pred = 0.0
    for i in range(nx):
        v_pred += (ev[i] * out[i]).real
    fn = _solve_rate(torque, smoothing, scale, v_pred, PV[d], 1e-13)
    for i in range(nx):
        out[i] += GF1[d, i] * fn
    return fn


@njit(cache=True)
def replay(LAM, G0, G1, F0, GF1, ev, PV, C, D, D_f, U, z0, f0, depth, linear_hold, change, tol, rate_scale,
                 torque, smoothing):
    """Outputs (n, ny) and sub-steps taken of the sub-stepped replay (module docstring), in modal coordinates
    (``flexsim.simulate.nonlinear._compiled_response``): LAM[d] the eigenvalues of level d's transition (2^d
    sub-steps per sample), G0, G1, F0, GF1 its input and force columns, ev the row reading the rate, PV[d] its gain
    on the end force, C the outputs, all in z = V^-1 x (complex: conjugate pairs); the outputs are the real part
    of C z plus D u + D_f f."""
    n, nu = U.shape
    nx = z0.size
    ny = C.shape[0]
    Y = np.empty((n, ny))
    x = z0.copy()
    f = f0
    scale = abs(torque)
    count = 0
    for i in range(ny):
        s = D_f[i] * f
        for j in range(nx):
            s += (C[i, j] * x[j]).real
        for j in range(nu):
            s += D[i, j] * U[0, j]
        Y[0, i] = s
    cap = 2 * depth + 4
    st_d = np.empty(cap, np.int64)
    st_ua = np.empty((cap, nu))
    st_ub = np.empty((cap, nu))
    st_has = np.zeros(cap, np.bool_)
    st_x = np.empty((cap, nx), np.complex128)
    st_f = np.empty(cap)
    one = np.empty(nx, np.complex128)
    first = np.empty(nx, np.complex128)
    second = np.empty(nx, np.complex128)
    um = np.empty(nu)
    for k in range(n - 1):
        st_d[0] = 0
        st_ua[0] = U[k]
        st_ub[0] = U[k + 1]
        st_has[0] = False
        top = 1
        while top > 0:
            top -= 1
            d = st_d[top]
            ua = st_ua[top].copy()
            ub = st_ub[top].copy()
            if st_has[top]:
                one[:] = st_x[top]
                f1 = st_f[top]
            else:
                f1 = _step(LAM, G0, G1, F0, GF1, ev, PV, d, x, f, ua, ub, torque, smoothing, scale, one)
                count += 1
            big = max(scale, abs(f), abs(f1), 1e-300)
            if d == depth or abs(f1 - f) <= change * big:
                x[:] = one
                f = f1
                continue
            if linear_hold:
                for j in range(nu):
                    um[j] = 0.5 * (ua[j] + ub[j])
            else:
                um[:] = ua
            fa = _step(LAM, G0, G1, F0, GF1, ev, PV, d + 1, x, f, ua, um, torque, smoothing, scale, first)
            fb = _step(LAM, G0, G1, F0, GF1, ev, PV, d + 1, first, fa, um, ub, torque, smoothing, scale, second)
            count += 2
            big = max(scale, abs(f), abs(f1), abs(fb), 1e-300)
            agree = abs(fb - f1) <= tol * big
            if agree and rate_scale > 0:
                dv = 0.0
                for i in range(nx):
                    dv += (ev[i] * (one[i] - second[i])).real
                agree = abs(dv) <= tol * rate_scale
            if agree:
                x[:] = second
                f = fb
                continue
            st_d[top] = d + 1
            st_ua[top] = um
            st_ub[top] = ub
            st_has[top] = False
            top += 1
            st_d[top] = d + 1
            st_ua[top] = ua
            st_ub[top] = um
            st_has[top] = True
            st_x[top] = first
            st_f[top] = fa
            top += 1
        for i in range(ny):
            s = D_f[i] * f
            for j in range(nx):
                s += (C[i, j] * x[j]).real
            for j in range(nu):
                s += D[i, j] * U[k + 1, j]
            Y[k + 1, i] = s
    return Y, count


def compile_kernel() -> None:
    """Compile (and cache on disk) :func:`replay` on a tiny problem of the argument types the replay passes;
    ``make venv`` runs it once (``python -m flexsim.simulate.nonlinear_kernel``), as for the two-link kernels."""
    nx, nu, ny, depth = 2, 1, 1, 1
    c = np.complex128
    replay(np.ones((depth + 1, nx), c), np.zeros((depth + 1, nx, nu), c), np.zeros((depth + 1, nx, nu), c),
           np.zeros((depth + 1, nx), c), np.zeros((depth + 1, nx), c), np.zeros(nx, c), np.zeros(depth + 1),
           np.zeros((ny, nx), c), np.zeros((ny, nu)), np.zeros(ny), np.zeros((3, nu)), np.zeros(nx, c), 0.0,
           depth, True, 1e-3, 1e-2, 1e-4, 1e-2, 1e-4)


if __name__ == "__main__":
    compile_kernel()
