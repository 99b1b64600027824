"""The inertia forces of the nonlinear two-link arm, compiled: one loop over the quadrature points.

The same equations as :meth:`flexsim.model.flexible.arm.TwoLinkArm._inertia`
(its docstring and the module docstring of :mod:`flexsim.model.flexible.arm`
give the physics and the sources), written as plain loops over the
sub-quadrature points, the quadrature points and the modes of each link and
compiled by numba, so that one evaluation costs its arithmetic (a few 1e4
multiply-adds) rather than the ~100 array operations of the numpy form, each
with its call overhead. The numpy form stays the readable statement of the
model and checks this one (``tests/test_two_link_nonlinear.py``).

Layout (:mod:`flexsim.model.flexible.links`): each link has ``E`` elements of
``P`` Gauss points, which are also the integration points. The integral of g
from the root to point (e, g) is the Gauss rule (weights ``wh``) on the whole
elements before e plus the partial rule ``wp[g]`` on the points of e; to the
tip, all elements.

Compilation is cached on disk (``cache=True``): the first call in a fresh
installation compiles for a few seconds, later processes load the machine code.
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: geometry codes of :data:`flexsim.model.flexible.arm.GEOMETRIES`
GEOMETRY_CODES = {"exact": 0, "quadratic": 1, "linear": 2}


@njit(cache=True, fastmath=True)
def _link_kinematics(e, ed, edd, D, wh, wp, E, P, geometry, out_r, tang):
    """Positions r, r', r'' at the points and the tip of one link in its frame, and the tangent.

    e, ed, edd: the link's coordinates and rates (n,); D: ψ' at the integration points (j, n).
    out_r (6, E P + 1): rx, ry, rx', ry', rx'', ry'';
    tang (6, j): X, Y, ∂X/∂φ, ∂Y/∂φ, ∂²X/∂φ², ∂²Y/∂φ²."""
    j, n = D.shape
    g = np.empty((6, j))
    for s in range(j):
        p = 0.0
        dp = 0.0
        ddp = 0.0
        for m in range(n):
            d = D[s, m]
            p += d * e[m]
            dp += d * ed[m]
            ddp += d * edd[m]
        if geometry == 0:
            c = np.cos(p)
            sn = np.sin(p)
            X, Y, X1, Y1, X2, Y2 = c, sn, -sn, c, -c, -sn
        elif geometry == 1:
            X, Y, X1, Y1, X2, Y2 = 1.0 - 0.5 * p * p, p, -p, 1.0, -1.0, 0.0
        else:
            X, Y, X1, Y1, X2, Y2 = 1.0, p, 0.0, 1.0, 0.0, 0.0
        tang[0, s], tang[1, s], tang[2, s], tang[3, s], tang[4, s], tang[5, s] = X, Y, X1, Y1, X2, Y2
        dp2 = dp * dp
        g[0, s] = X
        g[1, s] = Y
        g[2, s] = X1 * dp
        g[3, s] = Y1 * dp
        g[4, s] = X1 * ddp + X2 * dp2
        g[5, s] = Y1 * ddp + Y2 * dp2
    for c in range(6):
        start = 0.0
        for el in range(E):
            base = el * P
            for pt in range(P):
                acc = 0.0
                for i in range(P):
                    acc += wp[pt, i] * g[c, base + i]
                out_r[c, base + pt] = start + acc
            for i in range(P):
                start += wh[i] * g[c, base + i]
        out_r[c, E * P] = start


@njit(cache=True, fastmath=True)
def _link_forces(fx, fy, tang, D, wh, wp, E, P, moment, Phi, Qe, G):
    """Generalized forces of one link's point forces (fx, fy) (E P + 1,) in its frame, carried to
    the integration points and projected on the tangent: Qe (n,) += Σ_s (F·∂r/∂φ)_s ψ'_s + moment Φ, and
    G (j,) = (F·∂²r/∂φ²)_s for the geometric stiffness."""
    j, n = D.shape
    tail_x = fx[E * P]
    tail_y = fy[E * P]
    for m in range(n):
        Qe[m] = moment * Phi[m]
    for el in range(E - 1, -1, -1):
        base = el * P
        # point i of element el carries the forces of every point of the later elements and the
        # tip (the whole-element weights) and of its own element's points (the partial weights)
        for i in range(P):
            s = base + i
            Fx = wh[i] * tail_x
            Fy = wh[i] * tail_y
            for pt in range(P):
                Fx += wp[pt, i] * fx[base + pt]
                Fy += wp[pt, i] * fy[base + pt]
            w = Fx * tang[2, s] + Fy * tang[3, s]
            G[s] = Fx * tang[4, s] + Fy * tang[5, s]
            for m in range(n):
                Qe[m] += w * D[s, m]
        for pt in range(P):
            tail_x += fx[base + pt]
            tail_y += fy[base + pt]


@njit(cache=True, fastmath=True)
def inertia_forces(q, v, a, D1, D2, Phi1, Phi2, wh, wp, E, P, mass, inertias, geometry, coriolis, gravity):
    """Generalized inertia and gravity forces M(q) a + h(q, v) + ∂V_g/∂q, shape (b, n), and F·∂²r/∂φ² at the
    integration points, shape (b, j1 + j2).

    q, v, a (b, n) with n >= 2 + n1 + n2 (the rotor coordinates of compliant joints last: their columns of
    the result are 0 here, :func:`joint_forces` adds them); D1, D2: ψ' at the integration points of each
    link; Phi1, Phi2: ψ'(ℓ); wh (2, P), wp (2, P, P): the integration weights of each link [m]; mass
    (2 (E P + 1),): the point masses [kg] (each link's tip body last); inertias: J_r1, J_r2, J_t1, J_t2
    [kg m²] (J_rn = 0 for a compliant joint: the rotor is a coordinate of its own); geometry: a code of
    :data:`GEOMETRY_CODES`; coriolis: keep 2 α' S r'; gravity: g [m/s²] along −y of the base frame, the
    base accelerating by +g ŷ (in F_1: (g sin θ1, g cos θ1))."""
    b, n = q.shape
    n1 = D1.shape[1]
    n2 = D2.shape[1]
    j1 = D1.shape[0]
    j2 = D2.shape[0]
    k = E * P + 1
    J_r1, J_r2, J_t1, J_t2 = inertias[0], inertias[1], inertias[2], inertias[3]
    Q = np.zeros((b, n))
    Gout = np.empty((b, j1 + j2))
    r1 = np.empty((6, k))
    r2 = np.empty((6, k))
    t1 = np.empty((6, j1))
    t2 = np.empty((6, j2))
    fx1 = np.empty(k)
    fy1 = np.empty(k)
    fx2 = np.empty(k)
    fy2 = np.empty(k)
    Qe1 = np.empty(n1)
    Qe2 = np.empty(n2)
    G1 = np.empty(j1)
    G2 = np.empty(j2)
    for row in range(b):
        _link_kinematics(q[row, 2:2 + n1], v[row, 2:2 + n1], a[row, 2:2 + n1], D1, wh[0], wp[0], E, P, geometry,
                         r1, t1)
        _link_kinematics(q[row, 2 + n1:2 + n1 + n2], v[row, 2 + n1:2 + n1 + n2], a[row, 2 + n1:2 + n1 + n2], D2,
                         wh[1], wp[1], E, P, geometry, r2, t2)
        phi1 = 0.0
        dphi1 = 0.0
        ddphi1 = 0.0
        for m in range(n1):
            phi1 += Phi1[m] * q[row, 2 + m]
            dphi1 += Phi1[m] * v[row, 2 + m]
            ddphi1 += Phi1[m] * a[row, 2 + m]
        ddphi2 = 0.0
        for m in range(n2):
            ddphi2 += Phi2[m] * a[row, 2 + n1 + m]
        om1 = v[row, 0]
        al1 = a[row, 0]
        om2 = v[row, 0] + dphi1 + v[row, 1]
        al2 = a[row, 0] + ddphi1 + a[row, 1]
        c1 = 2.0 * om1 if coriolis else 0.0
        c2 = 2.0 * om2 if coriolis else 0.0
        gx = gravity * np.sin(q[row, 0])
        gy = gravity * np.cos(q[row, 0])
        # ã = R(α1)^T ö + α'' S r − α'² r + 2 α' S r' + r''  (S r = (−r_y, r_x)), link 1; ö = g ŷ
        for i in range(k):
            ax = gx - al1 * r1[1, i] - om1 * om1 * r1[0, i] - c1 * r1[3, i] + r1[4, i]
            ay = gy + al1 * r1[0, i] - om1 * om1 * r1[1, i] + c1 * r1[2, i] + r1[5, i]
            fx1[i] = mass[i] * ax
            fy1[i] = mass[i] * ay
        tipx = ax
        tipy = ay
        # link 2: its origin accelerates with the tip of link 1, turned into F_2 by −γ
        gamma = phi1 + q[row, 1]
        c = np.cos(gamma)
        sn = np.sin(gamma)
        ox = c * tipx + sn * tipy
        oy = -sn * tipx + c * tipy
        F2x = 0.0
        F2y = 0.0
        M2 = 0.0
        for i in range(k):
            ax = -al2 * r2[1, i] - om2 * om2 * r2[0, i] - c2 * r2[3, i] + r2[4, i] + ox
            ay = al2 * r2[0, i] - om2 * om2 * r2[1, i] + c2 * r2[2, i] + r2[5, i] + oy
            fx = mass[k + i] * ax
            fy = mass[k + i] * ay
            fx2[i] = fx
            fy2[i] = fy
            F2x += fx
            F2y += fy
            M2 += r2[0, i] * fy - r2[1, i] * fx
        torque_t2 = J_t2 * (al2 + ddphi2)
        M2 += torque_t2 + J_r2 * al2
        # link 2's resultant acts on the tip of link 1 (in F_1: turned by +γ)
        fx1[k - 1] += c * F2x - sn * F2y
        fy1[k - 1] += sn * F2x + c * F2y
        torque_t1 = J_t1 * (al1 + ddphi1)
        M1 = torque_t1 + J_r1 * al1
        for i in range(k):
            M1 += r1[0, i] * fy1[i] - r1[1, i] * fx1[i]
        Q[row, 0] = M1 + M2
        Q[row, 1] = M2
        _link_forces(fx1, fy1, t1, D1, wh[0], wp[0], E, P, torque_t1 + M2, Phi1, Qe1, G1)
        _link_forces(fx2, fy2, t2, D2, wh[1], wp[1], E, P, torque_t2, Phi2, Qe2, G2)
        for m in range(n1):
            Q[row, 2 + m] = Qe1[m]
        for m in range(n2):
            Q[row, 2 + n1 + m] = Qe2[m]
        for s in range(j1):
            Gout[row, s] = G1[s]
        for s in range(j2):
            Gout[row, j1 + s] = G2[s]
    return Q, Gout


@njit(cache=True, fastmath=True)
def joint_forces(R, v, a, tau, joints, Phi1, n1):
    """Add to R (b, n) the rotors of compliant joints, the joints' Coulomb friction and the torques.

    ``joints`` = (drive, rotor, J_r, coulomb, smoothing): drive (2,) the coordinate τ_n drives and friction
    acts on (θ_n, or rotor n's θ_rn with compliance), rotor (2,) the rotor coordinate of joint n or −1,
    J_r (2,) [kg m²], coulomb (2,) T_c,n [N m], smoothing ω_s [rad/s] (:meth:`TwoLinkArm.joint_forces`,
    :mod:`flexsim.model.flexible.arm`)."""
    drive, rotor, J_r, coulomb, smoothing = joints
    b = R.shape[0]
    for row in range(b):
        if rotor[0] >= 0:  # rotor 1 turns by θ_r1 from the base
            R[row, rotor[0]] += J_r[0] * a[row, rotor[0]]
        if rotor[1] >= 0:  # rotor 2 turns with the link-1 tip body: α_r2 = θ1 + φ1(ℓ) + θ_r2
            alpha = a[row, 0] + a[row, rotor[1]]
            for m in range(n1):
                alpha += Phi1[m] * a[row, 2 + m]
            torque = J_r[1] * alpha
            R[row, rotor[1]] += torque
            R[row, 0] += torque
            for m in range(n1):
                R[row, 2 + m] += torque * Phi1[m]
        for j in range(2):
            d = drive[j]
            if coulomb[j] != 0.0:
                R[row, d] += coulomb[j] * np.tanh(v[row, d] / smoothing)
            R[row, d] -= tau[row, j]


@njit(cache=True, fastmath=True)
def residual(q, v, a, tau, K, C, joints, args):
    """M(q) a + h(q, v) + ∂V_g/∂q + K q + C v + f_c(v) − B τ, shape (b, n)
    (:meth:`~flexsim.model.flexible.arm.TwoLinkArm.residual`); ``joints`` as :func:`joint_forces`, ``args``
    the arrays after ``a`` of :func:`inertia_forces`."""
    D1, D2, Phi1, Phi2, wh, wp, E, P, mass, inertias, geometry, coriolis, gravity = args
    R, _ = inertia_forces(q, v, a, D1, D2, Phi1, Phi2, wh, wp, E, P, mass, inertias, geometry, coriolis, gravity)
    R += q @ K.T
    R += v @ C.T
    joint_forces(R, v, a, tau, joints, Phi1, D1.shape[1])
    return R


@njit(cache=True, fastmath=True)
def coulomb_newton_step(dX, V, J_inv, h, A, joints, slope0):
    """The simplified Newton step dX = −J_0⁻¹ R (J_0: the factored matrix, Coulomb slopes ``slope0`` of the
    factorization) turned into the step of the matrix with the Coulomb slopes at the current stage rates V:
    J = J_0 + P D Pᵀ, P the drive coordinates of both stages, D[(i, n), (j, n)] = h a_ij (s_n(V_i) − s0_n),
    s_n = T_c,n/ω_s sech²(θ_n'/ω_s), by the Woodbury identity (rank 4 at most):

        −J⁻¹ R = dX − J_0⁻¹ P (I + D Pᵀ J_0⁻¹ P)⁻¹ D Pᵀ dX.

    The slope of tanh changes from 0 to T_c/ω_s within a step where a joint reverses: frozen in the matrix, it
    stalled the iteration there (a rotor-against-link mode has an inertia of J_r only)."""
    drive, rotor, J_r, coulomb, smoothing = joints
    s, n = dX.shape
    idx = np.empty(2 * s, dtype=np.int64)
    joint = np.empty(2 * s, dtype=np.int64)
    stage = np.empty(2 * s, dtype=np.int64)
    m = 0
    for i in range(s):
        for j in range(2):
            if coulomb[j] != 0.0:
                idx[m] = i * n + drive[j]
                joint[m] = j
                stage[m] = i
                m += 1
    if m == 0:
        return dX
    ds = np.empty(m)
    for a in range(m):
        x = V[stage[a], drive[joint[a]]] / smoothing
        slope = 0.0 if abs(x) > 40.0 else coulomb[joint[a]] / smoothing / np.cosh(x) ** 2
        ds[a] = slope - slope0[joint[a]]
    D = np.zeros((m, m))
    for a in range(m):
        for b in range(m):
            if joint[a] == joint[b]:
                D[a, b] = ds[a] * h * A[stage[a], stage[b]]
    y = dX.ravel().copy()
    PJP = np.empty((m, m))
    Dy = np.zeros(m)
    for a in range(m):
        for b in range(m):
            PJP[a, b] = J_inv[idx[a], idx[b]]
    for a in range(m):
        for b in range(m):
            Dy[a] += D[a, b] * y[idx[b]]
    w = np.linalg.solve(np.eye(m) + D @ PJP, Dy)
    for r in range(y.size):
        acc = 0.0
        for a in range(m):
            acc += J_inv[r, idx[a]] * w[a]
        y[r] -= acc
    return y.reshape((s, n))


@njit(cache=True, fastmath=True)
def newton_stages(q, v, X, u, h, c, A, A2, J_inv, tol, max_iterations, K, C, joints, args, slope0):
    """The simplified Newton iteration of :meth:`flexsim.simulate.integrators.nonlinear.GaussLegendre._solve_stages`
    (the same steps and stopping rule), compiled: returns the stage accelerations X (s, n), the
    iterations and whether it converged."""
    s, n = X.shape
    X = X.copy()
    Q = np.empty((s, n))
    V = np.empty((s, n))
    previous = np.inf
    for it in range(1, max_iterations + 1):
        AX = A @ X
        A2X = A2 @ X
        for i in range(s):
            for m in range(n):
                V[i, m] = v[m] + h * AX[i, m]
                Q[i, m] = q[m] + h * c[i] * v[m] + h * h * A2X[i, m]
        R = residual(Q, V, X, u, K, C, joints, args)
        dX = coulomb_newton_step(-(J_inv @ R.ravel()).reshape((s, n)), V, J_inv, h, A, joints, slope0)
        X += dX
        change = 0.0
        for i in range(s):
            for m in range(n):
                if not np.isfinite(X[i, m]):
                    return X, it, False
                change = max(change, abs(dX[i, m]))
        change *= h * h
        if change <= tol:
            return X, it, True
        if change < 30 * tol and change > 0.8 * previous:
            return X, it, True  # at the round-off floor of the residual: the corrections stall
        previous = change
    return X, max_iterations, False


@njit(cache=True, fastmath=True)
def acceleration(q, v, a, tau, M_inv, tol, iterations, K, C, joints, args):
    """Accelerations from M(q) a = B τ − f(q, v) by corrections a ← a − M_inv R(q, v, a) from a guess,
    (:meth:`~flexsim.simulate.integrators.nonlinear.GaussLegendre.acceleration`): returns a and
    whether the last correction fell below tol max(1, max |a|)."""
    a = a.copy()
    for _ in range(iterations):
        R = residual(q.reshape((1, -1)), v.reshape((1, -1)), a.reshape((1, -1)), tau, K, C, joints, args)
        da = -(M_inv @ R[0])
        a += da
        if np.max(np.abs(da)) <= tol * max(1.0, np.max(np.abs(a))):
            return a, True
    return a, False


@njit(cache=True, fastmath=True)
def run_steps(state, k, steps, age, stage_inputs, node_inputs, h, c, A, A2, B, BA, J_inv, M_inv, tol, max_iterations,
              reuse_iterations, reuse_steps, every, K, C, joints, args, slope0, Q_out, V_out, A_out, exact, row,
              counters):
    """Steps of :class:`flexsim.simulate.integrators.nonlinear.GaussLegendre` compiled, from step ``k``, while the
    factors may be reused: the predictor, :func:`newton_stages`, the update and, at every ``every``-th step and
    the last, the exact accelerations by :func:`acceleration` into row ``row`` of the outputs.

    ``state`` = (q, v, a, stage_a), updated in place. Returns (k, age, row, code, X): code 0 finished, 1 the
    factors are ``reuse_steps`` old, 2 Newton took more than ``reuse_iterations`` iterations (X: its stage
    accelerations, the step not taken), 3 Newton failed (the step not taken); the caller refactors and goes on
    (:meth:`GaussLegendre.run`). ``exact[row]`` is False where the corrections of the accelerations did not
    converge (the caller solves those afresh); counters[0] += Newton iterations."""
    q, v, a, stage_a = state
    n = q.size
    X0 = np.empty((2, n))
    while k < steps:
        if age >= reuse_steps:
            return k, age, row, 1, X0
        slope = (stage_a[1] - stage_a[0]) / (c[1] - c[0])
        for i in range(2):
            X0[i] = stage_a[0] + slope * (1.0 + c[i] - c[0])
        X, it, ok = newton_stages(q, v, X0, stage_inputs[k], h, c, A, A2, J_inv, tol, max_iterations, K, C, joints,
                                  args, slope0)
        counters[0] += it
        if not ok:
            return k, age, row, 3, X
        if it > reuse_iterations:
            return k, age, row, 2, X
        for m in range(n):
            q[m] = q[m] + h * v[m] + h * h * (BA[0] * X[0, m] + BA[1] * X[1, m])
            v[m] = v[m] + h * (B[0] * X[0, m] + B[1] * X[1, m])
            stage_a[0, m] = X[0, m]
            stage_a[1, m] = X[1, m]
            a[m] = X[0, m] + (X[1, m] - X[0, m]) / (c[1] - c[0]) * (1.0 - c[0])
        k += 1
        age += 1
        if k % every == 0 or k == steps:
            acc, converged = acceleration(q, v, a, node_inputs[k:k + 1], M_inv, 1e-6, 5, K, C, joints, args)
            Q_out[row] = q
            V_out[row] = v
            A_out[row] = acc
            exact[row] = converged
            row += 1
    return k, age, row, 0, X0
