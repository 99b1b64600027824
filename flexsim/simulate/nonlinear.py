"""The response of a model with nonlinear forces (friction) to held inputs, sub-stepped where the force changes.

A nonlinear force is an input that depends on the state (``B_f``, ``D_f``, ``E``
of :class:`flexsim.linear.statespace.StateSpace`). It is held linearly between
solution points (trapezoidal, second order) and solved for at every point
with a safeguarded Newton iteration on the few DOFs it acts on (the force's
``dofs``; a bracketed scalar iteration for a force of the rate alone). A
sample interval is taken in one step where the force hardly changes;
elsewhere it is bisected by step doubling (one step against two half steps,
on the force and on the rates it reads) down to ``substeps`` sub-steps, so
that the sharp transitions of dry friction are resolved at little cost. The
linear part of every sub-step is exact for the input hold
(``flexsim.linear.discretize``). Its convergence is checked by replaying
again with twice the sub-steps and a quarter of the tolerance
(``flexsim.judge.refine.converged_replay``).
"""

from __future__ import annotations

import hashlib
import math
from collections import OrderedDict

import numpy as np

from flexsim.errors import IntegrationError
from flexsim.linear.discretize import discretize
from flexsim.linear.statespace import StateSpace
from flexsim.simulate.integrators.modal import balanced

#: most sub-steps of a sample interval for a nonlinear model (a power of 2; checked against twice as many)
DEFAULT_SUBSTEPS = 128
#: relative change of a nonlinear force over a step below which the step is accepted as it is
DEFAULT_CHANGE = 1e-3
#: step-doubling tolerance on the end force and on the rates, relative to their scales (checked against a quarter)
DEFAULT_TOL = 1e-2


def _force_eval(ss: StateSpace, t: float, s: np.ndarray):
    """Forces f(s) at the local coordinates s = (q_d, v_d) and the Jacobian df/ds, shape (nf, 2 nf)."""
    nf = s.size // 2
    f = np.empty(nf)
    J = np.zeros((nf, 2 * nf))
    for force, sl in zip(ss.forces, ss.force_slices):
        fi, dq, dv = force.local(t, s[:nf][sl], s[nf:][sl])
        f[sl] = fi
        if dq is not None:
            J[sl, sl] = np.atleast_2d(dq)
        if dv is not None:
            J[sl, nf + sl.start : nf + sl.stop] = np.atleast_2d(dv)
    return f, J


def _solve_force(ss: StateSpace, t: float, s_pred: np.ndarray, P: np.ndarray, tol: float = 1e-12,
                 max_iter: int = 60) -> np.ndarray:
    """Solve s = s_pred + P f(s) for the local coordinates s = (q_d, v_d); return f(s).

    Damped Newton (the step is halved until the residual falls, as the
    regularized friction is steep near zero rate).
    """
    s = s_pred.copy()
    f, J = _force_eval(ss, t, s)
    R = s - s_pred - P @ f
    for _ in range(max_iter):
        r0 = np.abs(R).max()
        if r0 <= tol * (1.0 + np.abs(s).max()):
            return f
        ds = np.linalg.solve(np.eye(s.size) - P @ J, R)
        lam = 1.0
        while True:
            trial = s - lam * ds
            ft, Jt = _force_eval(ss, t, trial)
            Rt = trial - s_pred - P @ ft
            if np.abs(Rt).max() < r0 or lam < 1e-8:
                break
            lam *= 0.5
        s, f, J, R = trial, ft, Jt, Rt
    raise IntegrationError(f"the nonlinear force could not be solved for at t = {t:.6g} s; use more substeps")


def _solve_rate_force(force, t: float, v_pred: float, p_v: float, tol: float = 1e-13) -> float:
    """Scalar case: solve v = v_pred + p_v f(v) for a force that reads the rate only; return f.

    With p_v > 0 and f non-increasing in v (dissipative), the residual is
    increasing, so the root is unique and bracketed by v_pred ± p_v max|f|:
    Newton steps, falling back to bisection when they leave the bracket.
    """
    scale = abs(force.scale)
    lo, hi = v_pred - abs(p_v) * scale, v_pred + abs(p_v) * scale
    v = v_pred
    for _ in range(200):
        f, dfv = force.rate_force(t, v)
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
            return force.rate_force(t, v)[0]
    return force.rate_force(t, v)[0]


#: sub-step maps of the latest models replayed, by their linear part (:func:`_maps_key`): a fit that changes only
#: the force (a friction torque) builds them once, not once per replay
_MAPS: "OrderedDict[tuple, dict]" = OrderedDict()
#: how many models' maps are kept (each ~ (depth + 1) n² numbers)
MAPS_KEPT = 4


def _maps_key(ss: StateSpace, h: float, hold: str, depth: int) -> tuple:
    """What the sub-step maps depend on: the linear part (A, B, B_f, E), the sample interval, hold and depth."""
    digest = hashlib.blake2b(digest_size=16)
    for a in (ss.A, ss.B, ss.B_f, ss.E):
        a = np.ascontiguousarray(a, dtype=float)
        digest.update(str(a.shape).encode())
        digest.update(a.tobytes())
    return digest.hexdigest(), float(h), hold, int(depth)


class _NonlinearStepper:
    """Sample intervals of a model with nonlinear forces (module docstring).

    The force is held linearly between solution points (trapezoidal). An
    interval is taken in one step when the force hardly changes over it
    (by at most ``change`` of its scale: sliding under dry friction);
    otherwise it is also taken in two half steps, and bisected further
    wherever the two disagree (step doubling) on the end force by more than
    ``tol`` of its scale, or on the rates the force reads by more than
    ``tol`` of the force's ``rate_scale`` (the width v_s of a regularized
    friction law), down to ``substeps`` sub-steps per sample. The
    sub-step maps are exact for the input hold; the coarser ones are built
    from the finest by composition (x -> Phi^2 x, inputs combined exactly),
    so one matrix exponential serves all levels.
    """

    def __init__(self, ss: StateSpace, h: float, hold: str, substeps: int, change: float, tol: float) -> None:
        self.ss, self.hold, self.change, self.tol = ss, hold, float(change), float(tol)
        depth = max(0, int(round(math.log2(max(1, int(substeps))))))
        self.depth = depth
        nf = ss.B_f.shape[1]
        key = _maps_key(ss, h, hold, depth)
        cached = _MAPS.get(key)
        if cached is not None:
            _MAPS.move_to_end(key)
        self.key = key
        self.fast = nf == 1 and hasattr(ss.forces[0], "rate_force") and hasattr(ss.forces[0], "scale")
        if self.fast:
            self.force = ss.forces[0]
        self.scale = max((abs(getattr(f, "scale", 0.0)) for f in ss.forces), default=0.0)
        rates = [getattr(force, "rate_scale", None) for force in ss.forces for _ in force.dofs]
        self.rate_scale = None if any(r is None for r in rates) or not rates else np.array(rates, dtype=float)
        self.substeps = 0
        if cached is not None:
            self.levels = cached["levels"]
            if self.fast and cached["fast_levels"] is None:  # first built for a force without the scalar path
                cached["fast_levels"] = self._fast_levels(ss)
            self.fast_levels = cached["fast_levels"] if self.fast else None
            return
        tau = h / 2**depth
        Phi, G0, G1 = discretize(ss.A, ss.B, tau, hold)
        _, Gf0, Gf1 = discretize(ss.A, ss.B_f, tau, "linear")
        levels = [None] * (depth + 1)
        levels[depth] = (Phi, G0, G1, Gf0, Gf1)
        for d in range(depth - 1, -1, -1):
            # two steps of the finer level: x2 = Phi^2 x0 + Phi (G0 u0 + G1 u1) + G0 u1 + G1 u2, u1 = (u0 + u2)/2
            P, A0, A1, F0, F1 = levels[d + 1]
            if hold == "linear":
                B0 = P @ A0 + 0.5 * (P @ A1 + A0)
                B1 = 0.5 * (P @ A1 + A0) + A1
            else:
                B0, B1 = P @ A0 + A0, np.zeros_like(A0)
            H0 = P @ F0 + 0.5 * (P @ F1 + F0)
            H1 = 0.5 * (P @ F1 + F0) + F1
            levels[d] = (P @ P, B0, B1, H0, H1)
        self.levels = [lev + (ss.E @ lev[4],) for lev in levels]
        self.fast_levels = self._fast_levels(ss) if self.fast else None
        _MAPS[key] = {"levels": self.levels, "fast_levels": self.fast_levels}
        while len(_MAPS) > MAPS_KEPT:
            _MAPS.popitem(last=False)

    def _fast_levels(self, ss: StateSpace) -> list:
        # one matrix product per step: [Phi | G0 | G1 | Gf0] @ (x, u_a, u_b, f)
        return [(np.hstack([P, A0, A1, F0]), F1[:, 0].copy(), ss.E[1].copy(), float((ss.E[1] @ F1)[0]))
                for P, A0, A1, F0, F1, _ in self.levels]

    def solve(self, t: float, s_pred: np.ndarray, P: np.ndarray) -> np.ndarray:
        if self.fast:
            return np.array([_solve_rate_force(self.ss.forces[0], t, s_pred[1], P[1, 0])])
        return _solve_force(self.ss, t, s_pred, P)

    def _step(self, d: int, x, f, t1: float, ua, ub):
        self.substeps += 1
        if self.fast:
            M, gf1, ev, pv = self.fast_levels[d]
            base = M @ np.concatenate((x, ua, ub, f))
            fn = _solve_rate_force(self.force, t1, float(ev @ base), pv)
            base += gf1 * fn
            return base, np.array([fn])
        Phi, G0, G1, Gf0, Gf1, P = self.levels[d]
        base = Phi @ x + G0 @ ua + G1 @ ub + Gf0 @ f
        fn = self.solve(t1, self.ss.E @ base, P)
        return base + Gf1 @ fn, fn

    def _rates_agree(self, xa, xb) -> bool:
        """Step doubling on the rates the forces read, relative to their ``rate_scale`` (e.g. v_s of tanh(v/v_s))."""
        if self.rate_scale is None:
            return True
        nf = self.ss.B_f.shape[1]
        dv = np.abs(self.ss.E[nf:] @ (xa - xb))
        return bool(np.all(dv <= self.tol * self.rate_scale))

    def _scale(self, *forces) -> float:
        return max(self.scale, max(float(np.abs(g).max()) for g in forces), 1e-300)

    def _advance(self, d: int, x, f, t0: float, span: float, ua, ub, one=None):
        if one is None:
            one = self._step(d, x, f, t0 + span, ua, ub)
        x1, f1 = one
        if d == self.depth or float(np.abs(f1 - f).max()) <= self.change * self._scale(f, f1):
            return one
        um = 0.5 * (ua + ub) if self.hold == "linear" else ua
        first = self._step(d + 1, x, f, t0 + 0.5 * span, ua, um)
        second = self._step(d + 1, first[0], first[1], t0 + span, um, ub)
        if (float(np.abs(second[1] - f1).max()) <= self.tol * self._scale(f, f1, second[1])
                and self._rates_agree(x1, second[0])):
            return second
        first = self._advance(d + 1, x, f, t0, 0.5 * span, ua, um, one=first)
        return self._advance(d + 1, first[0], first[1], t0 + 0.5 * span, 0.5 * span, um, ub)

    def interval(self, x, f, t0: float, h: float, u0, u1):
        return self._advance(0, x, f, t0, h, u0, u1)


def nonlinear_response(ss: StateSpace, time: np.ndarray, U: np.ndarray, x0: np.ndarray, hold: str, substeps: int,
                       change: float, tol: float) -> tuple[np.ndarray, int]:
    """Outputs of a model with nonlinear forces, sample by sample; also the number of sub-steps taken."""
    n = time.size
    Y = np.empty((n, ss.C.shape[0]))
    h = float(time[1] - time[0])
    stepper = _NonlinearStepper(ss, h, hold, substeps, change, tol)
    x = np.asarray(x0, dtype=float).copy()
    f = _force_eval(ss, time[0], ss.E @ x)[0]  # the forces do not depend on the accelerations
    if stepper.fast and getattr(stepper.force, "compiled_law", None) == "tanh":
        compiled = _compiled_response(stepper, ss, np.asarray(U, dtype=float), x, float(f[0]))
        if compiled is not None:
            return compiled
    Y[0] = ss.C @ x + ss.D @ U[0] + ss.D_f @ f
    for k in range(n - 1):
        x, f = stepper.interval(x, f, time[k], h, U[k], U[k + 1])
        Y[k + 1] = ss.C @ x + ss.D @ U[k + 1] + ss.D_f @ f
    return Y, stepper.substeps



def _compiled_response(stepper: _NonlinearStepper, ss: StateSpace, U: np.ndarray, x0: np.ndarray,
                       f0: float) -> tuple[np.ndarray, int] | None:
    """:func:`nonlinear_response` of one tanh friction force by the compiled stepper
    (:mod:`flexsim.simulate.nonlinear_kernel`): the same steps and decisions, as loops; in the eigenvector basis
    of the step map (each sub-step O(n)); None where that basis is ill-conditioned (:data:`MODAL_CONDITION`):
    the Python stepper runs then."""
    from flexsim.simulate import nonlinear_kernel

    levels = stepper.fast_levels
    force = stepper.force
    rate_scale = float(stepper.rate_scale[0]) if stepper.rate_scale is not None else -1.0
    entry = _MAPS.get(stepper.key)
    if entry is not None and ("modal", MODAL_CONDITION) in entry:
        modal = entry["modal", MODAL_CONDITION]
    else:
        modal = _modal_levels(levels, ss, U.shape[1])
        if entry is not None:
            entry["modal", MODAL_CONDITION] = modal
    if modal is not None:
        V, W, LAM, G0, G1, F0, GF1, ev = modal
        Y, count = nonlinear_kernel.replay(
            LAM, G0, G1, F0, GF1, ev, np.array([lev[3] for lev in levels]),
            np.ascontiguousarray(ss.C @ V), np.ascontiguousarray(ss.D, dtype=float),
            np.ascontiguousarray(ss.D_f[:, 0], dtype=float), np.ascontiguousarray(U), np.ascontiguousarray(W @ x0),
            f0, stepper.depth, stepper.hold == "linear", stepper.change, stepper.tol, rate_scale,
            float(force.torque), float(force.smoothing))
        stepper.substeps = int(count)
        return Y, int(count)
    return None


#: largest condition number of the eigenvectors (of the balanced step map) for the compiled modal replay of friction
#: (else the Python one). Unbalanced, the scale between positions and rates gave about 9e6 for the 32-element
#: constrained arm (8e2 once balanced); there the modal replay differed from the Python (dense) stepper by about 1e-8
#: of each output's peak, four orders below the sensor noise of the example (hub angle: 2e-4 of its peak)
MODAL_CONDITION = 1e8


def _modal_levels(levels, ss: StateSpace, nu: int):
    """The step maps of every level in the eigenvector basis of the finest one: (V, W = V^-1, eigenvalues of each
    level, its input columns, the rate row), or None where the basis is ill-conditioned or does not diagonalize a
    coarser level to round-off (then the Python stepper is used).

    A level's transition is the finest one's power (two steps composed per level), so one eigen-decomposition
    serves all; each level is transformed as built (W P_d V), not recomputed from powers, and its off-diagonal
    part must vanish to 1e-8 of its diagonal: the round-off of a basis of condition 1e7 (a Kelvin-Voigt damping
    of 2.7e-3 s at 64 elements makes modes near critical damping: off-diagonal 1.1e-9 at the finest level; the
    replay differs from the Python stepper's by 3.6e-9 of each output's peak, with the same sub-steps, in 0.3 s
    instead of 1.4 s)."""
    finest = levels[-1][0]
    nx = finest.shape[0]
    try:
        # balanced first (a diagonal similarity by powers of two, exact): the scale between positions and rates
        # alone gives the eigenvectors cond 7e7 at 64 elements (over MODAL_CONDITION with a Kelvin-Voigt damping
        # or a contact compliance, so the Python stepper ran), 1e3 once balanced
        d = balanced(finest[:, :nx])
        mu, Vb = np.linalg.eig(finest[:, :nx] * d[None, :] / d[:, None])
        if not np.all(np.isfinite(mu)) or np.linalg.cond(Vb) > MODAL_CONDITION:
            return None
        V, W = Vb * d[:, None], np.linalg.inv(Vb) / d[None, :]
    except (np.linalg.LinAlgError, ValueError):
        return None
    LAM, G0, G1, F0, GF1 = [], [], [], [], []
    for M, gf1, ev, pv in levels:
        D = W @ M[:, :nx] @ V
        lam = np.diag(D).copy()
        if np.max(np.abs(D - np.diag(lam))) > 1e-8 * max(np.max(np.abs(lam)), 1e-300):
            return None
        LAM.append(lam)
        G0.append(W @ M[:, nx:nx + nu])
        G1.append(W @ M[:, nx + nu:nx + 2 * nu])
        F0.append(W @ M[:, nx + 2 * nu])
        GF1.append(W @ gf1)
    ev = np.ascontiguousarray(levels[0][2] @ V)
    return (V, W, np.ascontiguousarray(np.array(LAM)), np.ascontiguousarray(np.array(G0)),
            np.ascontiguousarray(np.array(G1)), np.ascontiguousarray(np.array(F0)), np.ascontiguousarray(np.array(GF1)),
            ev)
