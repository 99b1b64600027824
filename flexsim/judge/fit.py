"""Fit one candidate effect's parameters to a measurement, and judge the fit on the data it did not see.

The objective is the weighted residual (y − ŷ)/σ of all output channels,
each ŷ a replay (``flexsim.simulate.replay.simulate_outputs``) of the model
with the candidate applied, over log-parameters within the effect's bounds:
a log-spaced scan of each parameter on a short initial window
(:func:`fit_stops`; every other grid point, then around the best, see
:meth:`Objective.scan`), then ``scipy.optimize.least_squares`` (trust-region
reflective) from the two best scan points, on windows twice as long each
time up to the split (the basin of a parameter that shifts frequencies
narrows as the record grows, so each window starts inside the next one's).
Standard uncertainties come from the Jacobian, scaled by the residual
variance and by the residual's correlation time (Bates & Watts, *Nonlinear
Regression Analysis*, 1988, sec. 2.3). :func:`fit_one` judges a fit on the
held-out segment (``flexsim.judge.diagnose``, steps 3 and 4);
:func:`screen_one` scans a candidate first and :func:`can_win` decides from a
Gauss-Newton prediction whether it is fitted on (:func:`fit_one` with the
scan's start points: the same values) or judged at its best scan point
(:func:`stop_one`).
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
from scipy.optimize import least_squares

from flexsim.errors import FlexsimError, PluginError
from flexsim.judge.candidates import Candidate
from flexsim.judge.residuals import rms
from flexsim.model.arms import ARMS
from flexsim.model.effects import apply_effects
from flexsim.model.form import Model
from flexsim.simulate.replay import input_matrix, simulate_outputs

#: held-out score factor per parameter beyond the first
PARAMETER_PENALTY = 1.05
#: least-squares evaluations per start (each is one replay of the fit segment)
MAX_NFEV = 14
#: a candidate whose first-window cost after a predicted Gauss-Newton step exceeds this multiple of the best
#: scan cost is stopped after its scan: diagnose refits the candidates within 3x the best held-out score
#: (9x in cost, which grows as the score squared), and a factor 2 covers the difference between the first
#: window and the held-out segment and the linear prediction of the step
CANNOT_WIN = 18.0


class FitFailure(Exception):
    """A candidate could not be fitted (its replay failed); the message says why."""


class Problem:
    """Replays of candidate models on the fit segment (and on the whole record), with a cache."""

    def __init__(self, base_build: Callable[[list], Model], measurement, outputs, sigma, split: int):
        self.base_build = base_build
        self.m = measurement
        self.outputs = list(outputs)
        self.sigma = np.array([sigma[n] for n in outputs])
        self.time = np.asarray(measurement.time)
        self.Y = np.column_stack([measurement.channels[n].values for n in outputs])
        self.split = int(split)
        self.U = None
        self.evaluations = 0

    def model(self, candidate: Candidate, values: dict) -> Model:
        return self.base_build(candidate.declarations(values))

    def simulate(self, model: Model, stop: int | None = None) -> np.ndarray:
        if self.U is None:
            self.U = input_matrix(model, self.m)
        n = self.time.size if stop is None else stop
        Y, _ = simulate_outputs(model, self.time[:n], self.U[:n], self.outputs, self.m.input_hold, self.m.initial_state)
        self.evaluations += 1
        return Y

    def residual(self, candidate: Candidate, values: dict, stop: int | None = None) -> np.ndarray:
        """(y − ŷ)/σ on samples [0, stop), shape (stop, n_outputs)."""
        Y = self.simulate(self.model(candidate, values), stop)
        n = Y.shape[0]
        return (self.Y[:n] - Y) / self.sigma[None, :]


def log_grid(lo: float, hi: float) -> np.ndarray:
    """Log-spaced scan points over [lo, hi]: 8 per decade, 11 to 33 in all."""
    decades = math.log10(hi / lo)
    points = int(min(33, max(11, math.ceil(8 * decades) + 1)))
    return np.exp(np.linspace(math.log(lo), math.log(hi), points))


def fit_stops(excess: np.ndarray, stop: int, first_share: float = 0.2) -> list[int]:
    """Growing fit windows [0, w) ending at ``stop``: the first holds ``first_share`` of the excess energy.

    Fitting on a short window first, then on windows twice as long from the
    previous optimum, keeps the parameters of oscillatory misfits (frequency
    shifts) inside their basin, which narrows as the record grows.
    """
    cum = np.cumsum(excess[:stop])
    first = int(np.searchsorted(cum, first_share * cum[-1])) + 1 if cum[-1] > 0 else stop
    first = min(stop, max(first, stop // 10, 50))
    stops = [first]
    while stops[-1] < stop:
        stops.append(min(stop, 2 * stops[-1]))
    return stops


def correlation_time(residual: np.ndarray, max_lag: int = 200) -> float:
    """Integrated correlation time 1 + 2 Σ ρ_k (summed while ρ_k > 0.05), mean over channels, >= 1."""
    taus = []
    for e in np.atleast_2d(residual.T):
        e = e - e.mean()
        d = float(np.dot(e, e)) or 1.0
        tau = 1.0
        for k in range(1, min(max_lag, e.size // 4)):
            rho = float(np.dot(e[:-k], e[k:])) / d
            if rho < 0.05:
                break
            tau += 2.0 * rho
        taus.append(tau)
    return max(1.0, float(np.mean(taus)))


class Objective:
    """The weighted residual of a candidate over its log-parameters, with bounds and a cache of replays."""

    def __init__(self, problem: Problem, candidate: Candidate, model0: Model, nuisance: Sequence = (),
                 start: dict | None = None):
        effect = candidate.effect
        self.problem, self.candidate = problem, candidate
        self.names = names = [p.name for p in effect.parameters] + [o.name for o in nuisance]
        self.bounds = bounds = {**effect.bounds(model0), **{o.name: tuple(o.fit_bounds) for o in nuisance}}
        self.lo = np.log([bounds[n][0] for n in names])
        self.hi = np.log([bounds[n][1] for n in names])
        defaults = {**effect.defaults(model0),
                    **{o.name: float(candidate.options.get(o.name, o.default)) for o in nuisance}}
        start = {**defaults, **(start or {})}
        self.theta0 = np.log([min(max(start[n], bounds[n][0]), bounds[n][1]) for n in names])
        self.cache: dict[tuple, np.ndarray] = {}

    def values_of(self, theta: np.ndarray) -> dict[str, float]:
        # exp(log(x)) may leave the bounds by a rounding error
        return {n: float(min(max(math.exp(t), self.bounds[n][0]), self.bounds[n][1]))
                for n, t in zip(self.names, theta)}

    def fun(self, theta: np.ndarray, stop) -> np.ndarray:
        key = (stop,) + tuple(np.round(theta, 12))
        if key not in self.cache:
            try:
                r = self.problem.residual(self.candidate, self.values_of(theta), stop).ravel()
            except (FlexsimError, np.linalg.LinAlgError, FloatingPointError, ValueError) as exc:
                raise FitFailure(str(exc)) from None
            self.cache[key] = r if np.all(np.isfinite(r)) else np.full(r.shape, 1e6)
        return self.cache[key]

    def jac(self, theta: np.ndarray, stop) -> np.ndarray:
        return self.jac_columns(theta, stop, range(theta.size))

    def scan(self, stop, indices: Sequence[int] | None = None, profiled: Sequence[int] = (),
             stride: int = 2) -> list[np.ndarray]:
        """Coordinate scans on a log grid (:func:`log_grid`) on the window ``stop``: the start points of the fit.

        They find each parameter's global basin; the best point of the last scan and the best one not next
        to it start the local fits. ``indices`` limits the scans to those parameters (the others stay at
        their start values). The parameters ``profiled`` are refitted at each scan point by one
        Gauss-Newton step on their Jacobian at the start (a linearized profile: the cost is that of the
        residual with its projection on those columns removed), and the start points carry that step:
        two effects that shift the same frequencies lie along a valley that a scan with the other held
        fixed does not follow. ``stride``: the first pass takes every ``stride``-th grid point.
        """
        theta = self.theta0.copy()
        starts = [theta]
        profiled = [i for i in profiled if indices is None or i not in indices]
        basis = step = None
        if profiled:
            J = self.jac_columns(theta, stop, profiled)
            basis = np.linalg.qr(J)[0]
            pinv = np.linalg.pinv(J)

            def step(r: np.ndarray) -> np.ndarray:
                return -(pinv @ r)

        def objective(r: np.ndarray) -> float:
            if basis is not None:
                r = r - basis @ (basis.T @ r)
            return float(np.sum(r**2))

        for i, name in enumerate(self.names):
            if indices is not None and i not in indices:
                continue
            grid = np.log(log_grid(*self.bounds[name]))
            costs = np.full(grid.size, np.inf)

            def cost(j: int) -> float:
                if 0 <= j < grid.size and not np.isfinite(costs[j]):
                    trial = theta.copy()
                    trial[i] = grid[j]
                    costs[j] = objective(self.fun(trial, stop))
                return costs[j] if 0 <= j < grid.size else np.inf

            # every other grid point, then the neighbours of the best one and the points two away from the
            # best: the same two starts as the whole grid when the cost falls monotonically towards one
            # minimum along the grid (half the grid points fewer replays)
            for j in range(0, grid.size, stride):
                cost(j)
            cost(grid.size - 1)
            b = int(np.argmin(costs))
            while True:
                cost(b - 1), cost(b + 1)
                nb = int(np.argmin(costs))
                if nb == b:
                    break
                b = nb
            cost(b - 2), cost(b + 2)
            order = np.argsort(costs, kind="stable")
            theta = theta.copy()
            theta[i] = grid[order[0]]
            starts = [theta.copy()]
            for j in order[1:]:
                if np.isfinite(costs[j]) and abs(int(j) - int(order[0])) >= 2:
                    second = theta.copy()
                    second[i] = grid[j]
                    starts.append(second)
                    break
        if step is not None:
            for t in starts:
                t[profiled] = np.clip(t[profiled] + step(self.fun(t, stop)), self.lo[profiled], self.hi[profiled])
        return starts

    def jac_columns(self, theta: np.ndarray, stop, columns: Sequence[int]) -> np.ndarray:
        """Finite-difference columns of the Jacobian for the parameters ``columns`` (as :meth:`jac`)."""
        f0 = self.fun(theta, stop)
        J = np.empty((f0.size, len(columns)))
        for k, i in enumerate(columns):
            step = 1e-3 if theta[i] + 1e-3 <= self.hi[i] else -1e-3
            t = theta.copy()
            t[i] += step
            J[:, k] = (self.fun(t, stop) - f0) / step
        return J


def screen_parameters(problem: Problem, candidate: Candidate, model0: Model, stops: Sequence[int | None]) -> dict:
    """The scan of :func:`fit_parameters` on the first window, and what a full fit could still gain there.

    Returns ``starts`` (the fit's start points, log-parameters), ``values`` (the best scan point),
    ``cost`` (its sum of squared weighted residuals on the first window) and ``predicted``: the cost after
    one Gauss-Newton step from that point, ||r||² − ||P_J r||² (P_J the projection on the columns of the
    Jacobian, the same finite differences as the fit), the local linear model's estimate of the lowest
    cost the fit can reach there. The scan has already placed the point in the global basin (8 points
    per decade), so a fit starting from it gains about that much and no more.
    """
    obj = Objective(problem, candidate, model0)
    starts = obj.scan(stops[0])
    r = obj.fun(starts[0], stops[0])
    cost = float(np.sum(r**2))
    J = obj.jac(starts[0], stops[0])
    coef, *_ = np.linalg.lstsq(J, r, rcond=None)
    predicted = float(max(0.0, cost - float(np.sum((J @ coef) ** 2))))
    return {"starts": [np.array(t) for t in starts], "values": obj.values_of(starts[0]), "cost": cost,
            "predicted": predicted}


def fit_parameters(problem: Problem, candidate: Candidate, model0: Model, stops: Sequence[int | None],
         start: dict | None = None, scan: bool = True, nuisance: Sequence = (), info: dict | None = None,
         max_nfev: int = MAX_NFEV, starts: Sequence[np.ndarray] | None = None) -> tuple[dict, dict, list, np.ndarray]:
    """Fit a candidate's parameters by least squares on the windows ``stops`` in turn (module docstring).

    The scan runs on the first window; each window's fit starts from the
    previous one's. ``nuisance`` options (:class:`EffectOption` with
    ``fit_bounds``) are fitted with the parameters. ``starts`` (the
    ``starts`` of :func:`screen_parameters`, log-parameters) replaces the
    scan: the same fit as ``scan=True``, the scan done before. Returns (values,
    uncertainty, at_bound, residual of the last window); ``info``, when
    given, receives ``names``, ``correlation`` (the correlation matrix of the
    log-parameters, shape (n, n)) and ``jacobian`` (of the last window,
    columns d(residual)/d log(parameter)).
    """
    obj = Objective(problem, candidate, model0, nuisance, start)
    names, lo, hi, fun, jac, values_of = obj.names, obj.lo, obj.hi, obj.fun, obj.jac, obj.values_of
    if starts is not None:
        starts = [np.asarray(t, dtype=float) for t in starts]
    elif scan:
        starts = obj.scan(stops[0])
    else:
        starts = [obj.theta0]
    theta = None
    for k, stop in enumerate(stops):
        best = None
        for s0 in (starts if k == 0 else [theta]):
            sol = least_squares(fun, np.clip(s0, lo, hi), jac=jac, bounds=(lo, hi), method="trf", args=(stop,),
                                max_nfev=max_nfev if k == 0 else max_nfev // 2, xtol=1e-4, ftol=1e-6, gtol=1e-10)
            if best is None or sol.cost < best.cost:
                best = sol
        theta = best.x
    stop = stops[-1]
    r = fun(theta, stop)
    J = jac(theta, stop)
    dof = max(1, r.size - theta.size)
    s2 = float(np.sum(r**2)) / dof
    tau = correlation_time(r.reshape(-1, len(problem.outputs)))
    try:
        cov = np.linalg.pinv(J.T @ J) * s2 * tau
        std = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    except np.linalg.LinAlgError:
        cov = np.full((theta.size, theta.size), np.nan)
        std = np.full(theta.size, np.inf)
    if info is not None:
        with np.errstate(invalid="ignore", divide="ignore"):
            corr = cov / np.outer(std, std)
        info.update(names=names, correlation=np.clip(np.nan_to_num(corr), -1.0, 1.0), jacobian=J)
    values = values_of(theta)
    unc = {n: float(values[n] * s) for n, s in zip(names, std)}
    at_bound = [n for n, t, a, b in zip(names, theta, lo, hi) if t - a < 1e-3 or b - t < 1e-3]
    return values, unc, at_bound, r.reshape(-1, len(problem.outputs))



def channel_ratio(residual: np.ndarray) -> np.ndarray:
    """RMS over samples of each channel of a residual in noise units, shape (n_outputs,)."""
    return np.sqrt(np.mean(residual**2, axis=0))


def excess(r: np.ndarray, n: int) -> np.ndarray:
    """Excess of RMS(e)/σ over the noise: sqrt((r² − 1 − δ)+), δ = 3 sqrt(2/n) the 3-sigma spread of r² for white noise."""
    delta = 3.0 * math.sqrt(2.0 / max(1, n))
    return np.sqrt(np.clip(np.asarray(r) ** 2 - 1.0 - delta, 0.0, None))


@dataclass
class Job:
    """What every candidate fit needs (sent once to each worker process)."""

    spec: object
    measurement: object
    outputs: list[str]
    sigma: dict[str, float]
    split: int
    stops: list[int]
    elements: int
    heldout0: np.ndarray
    full0: np.ndarray
    #: the nonlinear two-link arm's fit settings (flexsim.judge.large_motion.FitSettings), None for a linear model
    large_motion: object = None

    def problem(self) -> "Problem":
        if self.large_motion is not None:
            return self.large_motion.problem(self)
        arm = ARMS[self.spec.arm]
        where = self.spec.path or self.spec.name

        def base_build(extra: list) -> Model:
            return apply_effects(arm.build(self.spec.params, self.elements), list(self.spec.effects) + list(extra),
                                 where=where)

        return Problem(base_build, self.measurement, self.outputs, self.sigma, self.split)


def judge(job: Job, problem: Problem, cand, values: dict) -> dict:
    """Replay the whole record with ``values`` and judge it on the held-out segment (``flexsim.judge.diagnose``,
    step 4): ``removed``, ``heldout`` (channel -> RMS(e)/σ), ``score`` (with the parameter penalty), ``full``."""
    outputs, split = job.outputs, job.split
    S, Y = problem.sigma, problem.Y
    R = problem.residual(cand, values)
    r_b = channel_ratio(R[split:])
    k = len(cand.effect.parameters)
    n_b = R.shape[0] - split
    ex0 = float(np.sum(excess(job.heldout0, n_b)))
    if ex0 > 0:
        removed = 1.0 - float(np.sum(excess(r_b, n_b))) / ex0
    else:  # the nominal error is all in the fit segment: judge on the whole record
        n_all = R.shape[0]
        ex_all = float(np.sum(excess(job.full0, n_all)))
        removed = (1.0 - float(np.sum(excess(channel_ratio(R), n_all))) / ex_all) if ex_all > 0 else 0.0
    return dict(
        removed=removed, heldout=dict(zip(outputs, map(float, r_b))),
        score=float(np.sqrt(np.mean(r_b**2))) * PARAMETER_PENALTY ** max(0, k - 1),
        full={c: (rms(R[:, j] * S[j]) / (rms(Y[:, j]) or 1.0), float(rms(R[:, j]))) for j, c in enumerate(outputs)},
    )


def fit_one(job: Job, problem: Problem, model0: Model, cand: Candidate, screened: dict | None = None) -> dict:
    """Fit one candidate on the fit segment and judge it on the held-out one; plain data (it crosses processes).

    ``screened`` (a :func:`screen_one` result) continues the fit from its scan; the same values as without.
    """
    t0 = _time.perf_counter()
    n0 = problem.evaluations
    out: dict = {"key": cand.key}
    try:
        values, unc, at_bound, _ = fit_parameters(problem, cand, model0, job.stops,
                                                  starts=None if screened is None else screened["starts"])
        out.update(parameters=values, uncertainty=unc, at_bound=at_bound, **judge(job, problem, cand, values))
    except (FitFailure, PluginError, FlexsimError) as exc:
        out["failure"] = str(exc)
    out["evaluations"] = problem.evaluations - n0 + (screened or {}).get("evaluations", 0)
    out["seconds"] = _time.perf_counter() - t0 + (screened or {}).get("seconds", 0.0)
    return out


def screen_one(job: Job, problem: Problem, model0: Model, cand: Candidate) -> dict:
    """The scan of one candidate on the first fit window (:func:`screen_parameters`); plain data."""
    t0 = _time.perf_counter()
    n0 = problem.evaluations
    out: dict = {"key": cand.key}
    try:
        out.update(screen_parameters(problem, cand, model0, job.stops))
    except (FitFailure, PluginError, FlexsimError) as exc:
        out["failure"] = str(exc)
    out["evaluations"] = problem.evaluations - n0
    out["seconds"] = _time.perf_counter() - t0
    return out


def stop_one(job: Job, problem: Problem, model0: Model, cand: Candidate, screened: dict) -> dict:
    """A candidate stopped after its scan: judged at its best scan point, no uncertainty (it was not fitted)."""
    t0 = _time.perf_counter()
    n0 = problem.evaluations
    values = dict(screened["values"])
    out: dict = {"key": cand.key, "parameters": values, "uncertainty": {n: math.inf for n in values},
                 "at_bound": [], "stopped": True}
    try:
        out.update(judge(job, problem, cand, values))
    except (FitFailure, PluginError, FlexsimError) as exc:
        out["failure"] = str(exc)
    out["evaluations"] = problem.evaluations - n0 + screened.get("evaluations", 0)
    out["seconds"] = _time.perf_counter() - t0 + screened.get("seconds", 0.0)
    return out


def can_win(screened: dict, best_cost: float) -> bool:
    """Whether a screened candidate is fitted fully: its predicted first-window cost is within
    :data:`CANNOT_WIN` times the best scan cost of all candidates (``best_cost``)."""
    return "failure" not in screened and screened["predicted"] <= CANNOT_WIN * best_cost
