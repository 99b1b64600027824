"""Fit one candidate effect's parameters to a measurement, and judge the fit on the data it did not see.

The objective is the weighted residual (y − ŷ)/σ of all output channels,
each ŷ a replay (``flexsim.simulate.replay.simulate_outputs``) of the model
with the candidate applied, over log-parameters within the effect's bounds:
a log-spaced scan of each parameter on a short initial window
(:func:`fit_stops`), then ``scipy.optimize.least_squares`` (trust-region
reflective) from the two best scan points, on windows twice as long each
time up to the split (the basin of a parameter that shifts frequencies
narrows as the record grows, so each window starts inside the next one's).
Standard uncertainties come from the Jacobian, scaled by the residual
variance and by the residual's correlation time (Bates & Watts, *Nonlinear
Regression Analysis*, 1988, sec. 2.3). :func:`fit_one` judges a fit on the
held-out segment (``flexsim.judge.diagnose``, steps 3 and 4).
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


def fit_parameters(problem: Problem, candidate: Candidate, model0: Model, stops: Sequence[int | None],
         start: dict | None = None, scan: bool = True, nuisance: Sequence = (), info: dict | None = None,
         max_nfev: int = MAX_NFEV) -> tuple[dict, dict, list, np.ndarray]:
    """Fit a candidate's parameters by least squares on the windows ``stops`` in turn (module docstring).

    The scan runs on the first window; each window's fit starts from the
    previous one's. ``nuisance`` options (:class:`EffectOption` with
    ``fit_bounds``) are fitted with the parameters. Returns (values,
    uncertainty, at_bound, residual of the last window); ``info``, when
    given, receives ``names``, ``correlation`` (the correlation matrix of the
    log-parameters, shape (n, n)) and ``jacobian`` (of the last window,
    columns d(residual)/d log(parameter)).
    """
    effect = candidate.effect
    names = [p.name for p in effect.parameters] + [o.name for o in nuisance]
    bounds = {**effect.bounds(model0), **{o.name: tuple(o.fit_bounds) for o in nuisance}}
    lo = np.log([bounds[n][0] for n in names])
    hi = np.log([bounds[n][1] for n in names])
    defaults = {**effect.defaults(model0), **{o.name: float(candidate.options.get(o.name, o.default)) for o in nuisance}}
    start = {**defaults, **(start or {})}
    theta0 = np.log([min(max(start[n], bounds[n][0]), bounds[n][1]) for n in names])
    cache: dict[tuple, np.ndarray] = {}

    def values_of(theta: np.ndarray) -> dict[str, float]:
        # exp(log(x)) may leave the bounds by a rounding error
        return {n: float(min(max(math.exp(t), bounds[n][0]), bounds[n][1])) for n, t in zip(names, theta)}

    def fun(theta: np.ndarray, stop) -> np.ndarray:
        key = (stop,) + tuple(np.round(theta, 12))
        if key not in cache:
            try:
                r = problem.residual(candidate, values_of(theta), stop).ravel()
            except (FlexsimError, np.linalg.LinAlgError, FloatingPointError, ValueError) as exc:
                raise FitFailure(str(exc)) from None
            cache[key] = r if np.all(np.isfinite(r)) else np.full(r.shape, 1e6)
        return cache[key]

    def jac(theta: np.ndarray, stop) -> np.ndarray:
        f0 = fun(theta, stop)
        J = np.empty((f0.size, theta.size))
        for i in range(theta.size):
            step = 1e-3 if theta[i] + 1e-3 <= hi[i] else -1e-3
            t = theta.copy()
            t[i] += step
            J[:, i] = (fun(t, stop) - f0) / step
        return J

    starts = [theta0]
    if scan:
        # coordinate scans on a log grid find each parameter's global basin on the first window; the best
        # point of the last scan and the best one not next to it start the local fits
        theta = theta0.copy()
        for i, name in enumerate(names):
            grid = np.log(log_grid(*bounds[name]))
            costs = []
            for g in grid:
                trial = theta.copy()
                trial[i] = g
                costs.append(float(np.sum(fun(trial, stops[0]) ** 2)))
            order = np.argsort(costs)
            theta = theta.copy()
            theta[i] = grid[order[0]]
            starts = [theta.copy()]
            for j in order[1:]:
                if abs(int(j) - int(order[0])) >= 2:
                    second = theta.copy()
                    second[i] = grid[j]
                    starts.append(second)
                    break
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


def fit_one(job: Job, problem: Problem, model0: Model, cand: Candidate) -> dict:
    """Fit one candidate on the fit segment and judge it on the held-out one; plain data (it crosses processes)."""
    t0 = _time.perf_counter()
    n0 = problem.evaluations
    out: dict = {"key": cand.key}
    try:
        values, unc, at_bound, _ = fit_parameters(problem, cand, model0, job.stops)
        out.update(parameters=values, uncertainty=unc, at_bound=at_bound, **judge(job, problem, cand, values))
    except (FitFailure, PluginError, FlexsimError) as exc:
        out["failure"] = str(exc)
    out["evaluations"] = problem.evaluations - n0
    out["seconds"] = _time.perf_counter() - t0
    return out
