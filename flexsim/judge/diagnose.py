"""Fit candidate effects to a measurement, judge each on data it was not fitted to, rank them.

For every candidate effect (every registered effect that applies to the arm
and is not in the model yet; a sensor gain once per measured output), its
parameters are fitted to the measurement, and it is judged by the error it
leaves on data the fit did not see:

1. **Replay** the nominal model on a converged mesh (``flexsim.simulate.replay``;
   doubling the mesh changes no output by more than 0.1 noise_std).
2. **Split** the record at the time t_s that halves the nominal residual's
   excess energy Σ_c (e_c²/σ_c² − 1)+ (kept within 30-70 % of the record), so
   both parts hold evidence: the fit segment [t_0, t_s] and the held-out
   segment [t_s, t_end]. The replay always starts at t_0 (the recorded
   initial state); only the samples that enter the fit differ.
3. **Fit** on the fit segment: weighted least squares of the residuals
   e_c/σ_c of all output channels over log-parameters within the effect's
   bounds: a log-spaced scan of each parameter on a short initial window
   (:func:`fit_stops`), then ``scipy.optimize.least_squares`` (trust-region
   reflective) from the two best scan points, on windows twice as long each
   time up to t_s (the basin of a parameter that shifts frequencies narrows
   as the record grows, so each window starts inside the next one's).
4. **Judge** on the held-out segment: per channel r_c = RMS(e_c)/σ_c, the
   score sqrt(mean_c r_c²), multiplied by 1.05 per parameter beyond the first
   (a candidate with more parameters must lower the held-out error by 5 %
   per extra parameter to outrank a simpler one). Candidates are ranked by it.
5. **Verdict**: ``"none"`` when the nominal model matches every channel to
   within :data:`NOISE_MATCH` (1.2) noise_std over the whole record (nothing
   is missing); else the best candidate when it removes at least
   :data:`EXPLAINED` (90 %) of the held-out excess error Σ_c sqrt((r_c² − 1 − δ)+)
   (δ = 3 sqrt(2/n), the 3-sigma spread of r² for n samples of white noise, so
   that noise alone is no excess); else ``"unexplained"``, with a
   description of the residual that remains (channels, time windows,
   frequency bands).
6. The best candidates (the top :data:`REFIT`, within 3 times the best
   score) are fitted again on the whole record: the parameters, their
   standard uncertainties (from the Jacobian, scaled by the residual variance
   and by the residual's correlation time; Bates & Watts, *Nonlinear
   Regression Analysis*, 1988, sec. 2.3) and the errors after are those of
   this fit. The winner's nuisance options (``EffectOption.fit_bounds``, e.g.
   the smoothing of the friction law) are refined then too, and kept when
   they lower the error; the winner is verified by a converged replay.

The candidates are fitted side by side in worker processes (two on a
2-core machine), each with one BLAS thread; the results do not depend on it.

Errors in the JSON are RMS(residual)/RMS(measured), averaged over output
channels, over the whole record.
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass, field, replace
from typing import Callable, Sequence

import numpy as np
from scipy.optimize import least_squares

from flexsim.judge.configuration import with_measured_configuration
from flexsim.judge.compare import Comparison, check_compatible, compare, compared_outputs, finite_json, rms
from flexsim.model.effects import EFFECTS, apply_effects, get_effect
from flexsim.errors import FlexsimError, PluginError
from flexsim.model.form import Model
from flexsim.simulate.replay import blas_threads, channel_scales, converged_replay, input_matrix, output_offsets, simulate_outputs

#: nominal RMS(residual)/noise_std at or below which, in every channel, nothing is missing
NOISE_MATCH = 1.2
#: share of the held-out excess error the best candidate must remove to be named
EXPLAINED = 0.9
#: held-out score factor per parameter beyond the first
PARAMETER_PENALTY = 1.05
#: candidates fitted again on the whole record
REFIT = 3
#: least-squares evaluations per start (each is one replay of the fit segment)
MAX_NFEV = 14

Progress = Callable[[str], None]


@dataclass(frozen=True)
class Candidate:
    """One effect with its options, as diagnose tries it."""

    effect: object
    options: dict
    key: str
    label: str

    @property
    def name(self) -> str:
        return self.effect.name


@dataclass
class CandidateFit:
    """A candidate's fit and judgement.

    Attributes
    ----------
    candidate
        What was fitted.
    parameters, uncertainty
        Fitted values and standard uncertainties, by parameter name [the parameter's unit].
    heldout
        Channel -> RMS(e)/σ on the held-out segment with the fit-segment parameters.
    full
        Channel -> (RMS(e)/RMS(y), RMS(e)/σ) over the whole record with the final parameters.
    score
        Held-out score (module docstring, step 4).
    removed
        Share of the held-out excess error removed.
    refit
        True when the final parameters come from the whole record (else from the fit segment).
    at_bound
        Parameters that ended on a bound.
    evidence
        What feature of the residual it explains (text).
    failure
        Why the candidate could not be fitted (then it is ranked last).
    evaluations, seconds
        Replays and wall time of the fit (before the refit).
    nuisance
        Options refined for the winner: name -> (value, standard uncertainty) (module docstring, step 6).
    """

    candidate: Candidate
    parameters: dict[str, float] = field(default_factory=dict)
    uncertainty: dict[str, float] = field(default_factory=dict)
    heldout: dict[str, float] = field(default_factory=dict)
    full: dict[str, tuple[float, float]] = field(default_factory=dict)
    score: float = math.inf
    removed: float = 0.0
    refit: bool = False
    at_bound: list[str] = field(default_factory=list)
    evidence: str = ""
    failure: str = ""
    evaluations: int = 0
    seconds: float = 0.0
    nuisance: dict = field(default_factory=dict)

    @property
    def error_after(self) -> float:
        return float(np.mean([v[0] for v in self.full.values()])) if self.full else math.inf

    def declaration(self) -> dict:
        """The ``[[effects]]`` table of this fit."""
        return {"name": self.candidate.name, **self.candidate.options, **self.parameters}


@dataclass
class Diagnosis:
    """What diagnose found (module docstring).

    Attributes
    ----------
    verdict
        ``"none"``, ``"unexplained"`` or the winning effect's name.
    winner
        The winning fit (None for "none" and "unexplained").
    ranking
        All candidates, best held-out score first.
    nominal
        The nominal model's comparison (whole record).
    final
        The comparison of the model with the winner applied (converged replay), or None.
    split_time
        t_s [s] between the fit and the held-out segment.
    elements
        Mesh used for the fits.
    outputs, noise
        Output channels and the noise std used for each.
    heldout_nominal
        Channel -> nominal RMS(e)/σ on the held-out segment.
    description
        Text: why the verdict, and (unexplained) what the residual looks like.
    seconds
        Wall time.
    """

    verdict: str
    winner: CandidateFit | None
    ranking: list[CandidateFit]
    nominal: Comparison
    final: Comparison | None
    split_time: float
    elements: int
    outputs: list[str]
    noise: dict[str, float]
    heldout_nominal: dict[str, float]
    description: str
    model_name: str = "model"
    seconds: float = 0.0
    skipped: list[str] = field(default_factory=list)

    @property
    def error_before(self) -> float:
        return self.nominal.error

    def to_json(self) -> dict:
        """The JSON of the issue: {"verdict", "ranking": [{effect, parameters, uncertainty, error_before, error_after, evidence}]}.

        Non-finite numbers (an uncertainty the data do not bound) are null.
        """
        return finite_json({
            "verdict": self.verdict,
            "ranking": [
                {
                    "effect": fit.candidate.name,
                    "parameters": dict(fit.parameters),
                    "uncertainty": dict(fit.uncertainty),
                    "error_before": self.error_before,
                    "error_after": fit.error_after,
                    "evidence": fit.evidence,
                }
                for fit in self.ranking
                if not fit.failure
            ],
        })

    def to_dict(self) -> dict:
        """Everything, for the report's JSON file."""
        out = self.to_json()
        out["details"] = {
            "model": self.model_name,
            "measurement": self.nominal.measurement_path,
            "description": self.description,
            "criteria": criteria_text(),
            "split_time": self.split_time,
            "elements": self.elements,
            "noise_std": self.noise,
            "heldout_nominal_noise": self.heldout_nominal,
            "seconds": self.seconds,
            "candidates": [
                {"effect": f.candidate.name, "label": f.candidate.label, "options": f.candidate.options,
                 "parameters": f.parameters, "uncertainty": f.uncertainty, "heldout_noise": f.heldout,
                 "score": f.score if math.isfinite(f.score) else None, "removed": f.removed,
                 "refit_on_whole_record": f.refit, "at_bound": f.at_bound,
                 "refined_options": {n: {"value": v, "uncertainty": u} for n, (v, u) in f.nuisance.items()},
                 "full_record": {c: {"error": v[0], "error_noise": v[1]} for c, v in f.full.items()},
                 "failure": f.failure or None, "evaluations": f.evaluations, "seconds": f.seconds}
                for f in self.ranking
            ],
            "skipped": self.skipped,
        }
        return finite_json(out)


def criteria_text() -> str:
    """The verdict rules in one paragraph (for reports)."""
    return (f"verdict 'none' when the nominal model's RMS residual is within {NOISE_MATCH} noise_std in every output "
            f"channel over the whole record; otherwise the best candidate (lowest held-out error, x{PARAMETER_PENALTY} "
            f"per parameter beyond the first) when it removes at least {100 * EXPLAINED:.0f} % of the held-out excess "
            f"error sum_c sqrt(max(r_c^2 - 1 - delta, 0)), r_c = RMS(residual)/noise_std on the held-out segment, "
            f"delta = 3 sqrt(2/n) the spread of r_c^2 for n samples of white noise; "
            f"otherwise 'unexplained'")


# --------------------------------------------------------------------------- candidates


def candidates(model: Model, outputs: Sequence[str], names: Sequence[str] | None = None) -> tuple[list[Candidate], list[str]]:
    """The candidate effects for ``model`` (all registered when ``names`` is None) and the reasons for those skipped."""
    present = {entry["key"] for entry in model.info.get("effects", [])}
    out, skipped = [], []
    for name in (list(EFFECTS) if names is None else list(names)):
        cls = get_effect(name)
        effect = cls()
        if model.arm not in effect.arms:
            skipped.append(f"{cls.name}: applies to {list(effect.arms)}")
            continue
        for options in effect.candidate_options(model, list(outputs)):
            options = effect.option_values(options)
            key = effect.key(options)
            if key in present:
                skipped.append(f"{effect.label(options)}: already in the model")
                continue
            if not effect.parameters:
                skipped.append(f"{cls.name}: no parameters to fit")
                continue
            out.append(Candidate(effect, options, key, effect.label(options)))
    return out, skipped


# --------------------------------------------------------------------------- the objective


class _Problem:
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
        return self.base_build([{"name": candidate.name, **candidate.options, **values}])

    def simulate(self, model: Model, stop: int | None = None) -> np.ndarray:
        if self.U is None:
            self.U = input_matrix(model, self.m)
        n = self.time.size if stop is None else stop
        Y, _ = simulate_outputs(model, self.time[:n], self.U[:n], self.outputs, self.m.input_hold, self.m.initial_state)
        self.evaluations += 1
        return Y + output_offsets(model, self.outputs)[None, :]

    def residual(self, candidate: Candidate, values: dict, stop: int | None = None) -> np.ndarray:
        """(y − ŷ)/σ on samples [0, stop), shape (stop, n_outputs)."""
        Y = self.simulate(self.model(candidate, values), stop)
        n = Y.shape[0]
        return (self.Y[:n] - Y) / self.sigma[None, :]


def _grid(lo: float, hi: float) -> np.ndarray:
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


def _correlation_time(residual: np.ndarray, max_lag: int = 200) -> float:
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


def _fit(problem: _Problem, candidate: Candidate, model0: Model, stops: Sequence[int | None],
         start: dict | None = None, scan: bool = True, nuisance: Sequence = ()) -> tuple[dict, dict, list, np.ndarray]:
    """Fit a candidate's parameters by least squares on the windows ``stops`` in turn (module docstring, step 3).

    The scan runs on the first window; each window's fit starts from the
    previous one's. ``nuisance`` options (:class:`EffectOption` with
    ``fit_bounds``) are fitted with the parameters. Returns (values,
    uncertainty, at_bound, residual of the last window).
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
                raise _FitFailure(str(exc)) from None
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
            grid = np.log(_grid(*bounds[name]))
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
                                max_nfev=MAX_NFEV if k == 0 else MAX_NFEV // 2, xtol=1e-4, ftol=1e-6, gtol=1e-10)
            if best is None or sol.cost < best.cost:
                best = sol
        theta = best.x
    stop = stops[-1]
    r = fun(theta, stop)
    J = jac(theta, stop)
    dof = max(1, r.size - theta.size)
    s2 = float(np.sum(r**2)) / dof
    tau = _correlation_time(r.reshape(-1, len(problem.outputs)))
    try:
        cov = np.linalg.pinv(J.T @ J) * s2 * tau
        std = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    except np.linalg.LinAlgError:
        std = np.full(theta.size, np.inf)
    values = values_of(theta)
    unc = {n: float(values[n] * s) for n, s in zip(names, std)}
    at_bound = [n for n, t, a, b in zip(names, theta, lo, hi) if t - a < 1e-3 or b - t < 1e-3]
    return values, unc, at_bound, r.reshape(-1, len(problem.outputs))


def _refine_nuisance(problem: _Problem, fit: CandidateFit, model0: Model, S, Y, outputs, say: Progress) -> None:
    """Fit the winner's nuisance options (e.g. the smoothing of a friction law) with its parameters, on the
    whole record, unless every channel is already within 1.05 noise_std; keep them when the RMS residual
    falls by more than 0.5 % (they are not ranked, not in ``parameters``: the applied model and the
    evidence carry them)."""
    nuisance = [o for o in fit.candidate.effect.options if getattr(o, "fit_bounds", None)]
    if not nuisance:
        return
    before = float(np.sqrt(np.mean([v[1] ** 2 for v in fit.full.values()])))
    if max(v[1] for v in fit.full.values()) <= 1.05:
        return  # already at the noise in every channel: nothing for a nuisance setting to explain
    say(f"refining {', '.join(o.name for o in nuisance)} of {fit.candidate.label}")
    try:
        values, unc, _, R = _fit(problem, fit.candidate, model0, [None], start=fit.parameters, scan=False,
                                 nuisance=nuisance)
    except (_FitFailure, PluginError, FlexsimError) as exc:
        say(f"  not refined ({exc})")
        return
    after = float(np.sqrt(np.mean(np.mean(R**2, axis=0))))
    if after >= 0.995 * before:
        say(f"  kept the default ({after:.4g} vs {before:.4g} x noise)")
        return
    options = dict(fit.candidate.options)
    for o in nuisance:
        options[o.name] = values.pop(o.name)
        fit.nuisance[o.name] = (options[o.name], unc.pop(o.name))
    fit.candidate = replace(fit.candidate, options=options)
    fit.parameters, fit.uncertainty = values, unc
    fit.full = {c: (rms(R[:, j] * S[j]) / (rms(Y[:, j]) or 1.0), float(rms(R[:, j]))) for j, c in enumerate(outputs)}
    say("  " + ", ".join(f"{n} = {v:.3g} ± {u:.2g}" for n, (v, u) in fit.nuisance.items())
        + f": {before:.4g} -> {after:.4g} x noise")


class _FitFailure(Exception):
    pass


# --------------------------------------------------------------------------- the driver


def _split_index(excess: np.ndarray) -> int:
    """Sample index halving the cumulative excess energy, clipped to 30-70 % of the record."""
    n = excess.size
    cum = np.cumsum(excess)
    if cum[-1] <= 0:
        return n // 2
    i = int(np.searchsorted(cum, 0.5 * cum[-1]))
    return int(min(max(i, int(0.3 * n)), int(0.7 * n)))


def _channel_ratio(residual: np.ndarray) -> np.ndarray:
    return np.sqrt(np.mean(residual**2, axis=0))


def _excess(r: np.ndarray, n: int) -> np.ndarray:
    """Excess of RMS(e)/σ over the noise: sqrt((r² − 1 − δ)+), δ = 3 sqrt(2/n) the 3-sigma spread of r² for white noise."""
    delta = 3.0 * math.sqrt(2.0 / max(1, n))
    return np.sqrt(np.clip(np.asarray(r) ** 2 - 1.0 - delta, 0.0, None))


def diagnose(
    spec,
    measurement,
    names: Sequence[str] | None = None,
    refine: bool = True,
    tolerance: float = 0.1,
    max_elements: int = 128,
    modes: bool = True,
    progress: Progress | None = None,
    workers: int | None = None,
) -> Diagnosis:
    """Rank the candidate effects by the error they remove on held-out data (module docstring).

    Parameters
    ----------
    spec
        The model file (:class:`flexsim.modelfile.ModelSpec`); its own effects stay in every candidate.
    measurement
        The measurement (:class:`flexsim.files.measurement.Measurement`).
    names
        Effects to try (registry keys); all registered ones when None.
    refine, tolerance, max_elements
        Mesh convergence of the replay (see :func:`flexsim.simulate.replay.converged_replay`).
    modes
        Identify natural frequencies and damping ratios for the report (a few seconds).
    progress
        Called with a line of text at each stage of the fit.
    workers
        Processes that fit candidates side by side (one BLAS thread each); default: the CPU count, at
        most 2. The results do not depend on it.
    """
    import os

    from flexsim.files import modelfile

    wall0 = _time.perf_counter()
    say = progress or (lambda text: None)
    spec, note = with_measured_configuration(spec, measurement)
    if note:
        say(note)
    if workers is None:
        workers = min(2, os.cpu_count() or 1)
    pool = _start_pool(workers) if workers > 1 else None
    try:
        return _diagnose(spec, measurement, names, refine, tolerance, max_elements, modes, say, pool, wall0)
    finally:
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)


def _diagnose(spec, measurement, names, refine, tolerance, max_elements, modes, say, pool, wall0) -> Diagnosis:
    from flexsim.files import modelfile

    where = spec.path or spec.name

    def build_spec(n: int) -> Model:
        return modelfile.build(replace(spec, elements=int(n)))

    with blas_threads(1):
        first = build_spec(spec.elements)
        check_compatible(first, measurement, where)
        outputs, _ = compared_outputs(first, measurement)
        say(f"replaying the nominal model {spec.name} ({len(measurement.time)} samples, {len(outputs)} outputs)")
        rep0, conv0, model0 = converged_replay(build_spec, measurement, spec.elements, outputs, tolerance=tolerance,
                                               max_elements=max_elements, refine=refine, progress=say)
        elements = int(model0.info.get("elements", spec.elements))
        sigma, _ = channel_scales(measurement, outputs, rep0.outputs)
        nominal = compare(model0, measurement, rep0, conv0, spec.name, spec.path or "", modes=modes,
                          replay_modes=False)
        say(f"nominal: {nominal.verdict()}")

        Y = np.column_stack([measurement.channels[n].values for n in outputs])
        S = np.array([sigma[n] for n in outputs])
        R0 = (Y - np.column_stack([rep0.outputs[n] for n in outputs])) / S
        excess = np.sum(np.clip(R0**2 - 1.0, 0.0, None), axis=1)
        split = _split_index(excess)
        stops = fit_stops(excess, split + 1)
        t_split = float(measurement.time[split])
        heldout0 = _channel_ratio(R0[split:])
        full0 = _channel_ratio(R0)
        cands, skipped = candidates(model0, outputs, names)
        say(f"fit on {measurement.time[0]:.3g}-{t_split:.3g} s, judge on {t_split:.3g}-{measurement.time[-1]:.3g} s; "
            f"{len(cands)} candidates, {elements} elements")

        job = _Job(spec=spec, measurement=measurement, outputs=list(outputs), sigma=dict(sigma), split=split,
                   stops=stops, elements=elements, heldout0=heldout0, full0=full0)
        problem = job.problem()
        fits = _fit_all(job, problem, cands, model0, pool, say)

        fits.sort(key=lambda f: (bool(f.failure), f.score))
        matched = bool(np.all(full0 <= NOISE_MATCH))
        best = fits[0] if fits and not fits[0].failure else None
        if matched:
            verdict = "none"
        elif best is not None and best.removed >= EXPLAINED:
            verdict = best.candidate.name
        else:
            verdict = "unexplained"

        # final fits on the whole record for the best candidates
        for fit in fits[:REFIT]:
            if fit.failure or (best is not None and fit.score > 3.0 * best.score):
                continue
            say(f"refitting {fit.candidate.label} on the whole record")
            try:
                values, unc, at_bound, R = _fit(problem, fit.candidate, model0, [None], start=fit.parameters,
                                                scan=False)
            except (_FitFailure, PluginError, FlexsimError) as exc:
                say(f"  refit failed ({exc}); keeping the fit-segment values")
                continue
            fit.parameters, fit.uncertainty, fit.at_bound, fit.refit = values, unc, at_bound, True
            fit.full = {c: (rms(R[:, j] * S[j]) / (rms(Y[:, j]) or 1.0), float(rms(R[:, j])))
                        for j, c in enumerate(outputs)}
            if fit is best and verdict == best.candidate.name:
                _refine_nuisance(problem, fit, model0, S, Y, outputs, say)

        winner = best if verdict not in ("none", "unexplained") else None
        final = None
        if winner is not None:
            say(f"verifying {winner.candidate.label} on a converged mesh")
            declared = replace(spec, effects=tuple(spec.effects) + (winner.declaration(),))

            def build_winner(n: int) -> Model:
                return modelfile.build(replace(declared, elements=int(n)))

            rep1, conv1, model1 = converged_replay(build_winner, measurement, elements,
                                                   outputs, tolerance=tolerance, max_elements=max_elements,
                                                   refine=refine, progress=say)
            final = compare(model1, measurement, rep1, conv1, f"{spec.name} + {winner.candidate.label}",
                            "", modes=modes, replay_modes=False)
            winner.full = {c: (final.channels[c].error, final.channels[c].error_noise) for c in outputs}

        heldout_nominal = dict(zip(outputs, map(float, heldout0)))
        for fit in fits:
            fit.evidence = _evidence(fit, nominal, heldout_nominal, t_split, final if fit is winner else None)
        description = _describe(verdict, best, nominal, heldout_nominal, fits)
    seconds = _time.perf_counter() - wall0
    say(f"verdict: {verdict} ({seconds:.1f} s)")
    return Diagnosis(verdict=verdict, winner=winner, ranking=fits, nominal=nominal, final=final, split_time=t_split,
                     elements=elements, outputs=list(outputs), noise=dict(sigma), heldout_nominal=heldout_nominal,
                     description=description, model_name=spec.name, seconds=seconds, skipped=skipped)


# --------------------------------------------------------------------------- candidate fits, serial or in worker processes


@dataclass
class _Job:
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

    def problem(self) -> "_Problem":
        from flexsim.model.arms import ARMS

        arm = ARMS[self.spec.arm]
        where = self.spec.path or self.spec.name

        def base_build(extra: list) -> Model:
            return apply_effects(arm.build(self.spec.params, self.elements), list(self.spec.effects) + list(extra),
                                 where=where)

        return _Problem(base_build, self.measurement, self.outputs, self.sigma, self.split)


def _fit_one(job: _Job, problem: _Problem, model0: Model, cand: Candidate) -> dict:
    """Fit one candidate on the fit segment and judge it on the held-out one; plain data (it crosses processes)."""
    t0 = _time.perf_counter()
    n0 = problem.evaluations
    out: dict = {"key": cand.key}
    outputs, split = job.outputs, job.split
    S = problem.sigma
    Y = problem.Y
    try:
        values, unc, at_bound, _ = _fit(problem, cand, model0, job.stops)
        R = problem.residual(cand, values)
        r_b = _channel_ratio(R[split:])
        k = len(cand.effect.parameters)
        n_b = R.shape[0] - split
        ex0 = float(np.sum(_excess(job.heldout0, n_b)))
        if ex0 > 0:
            removed = 1.0 - float(np.sum(_excess(r_b, n_b))) / ex0
        else:  # the nominal error is all in the fit segment: judge on the whole record
            n_all = R.shape[0]
            ex_all = float(np.sum(_excess(job.full0, n_all)))
            removed = (1.0 - float(np.sum(_excess(_channel_ratio(R), n_all))) / ex_all) if ex_all > 0 else 0.0
        out.update(
            parameters=values, uncertainty=unc, at_bound=at_bound, removed=removed,
            heldout=dict(zip(outputs, map(float, r_b))),
            score=float(np.sqrt(np.mean(r_b**2))) * PARAMETER_PENALTY ** max(0, k - 1),
            full={c: (rms(R[:, j] * S[j]) / (rms(Y[:, j]) or 1.0), float(rms(R[:, j]))) for j, c in enumerate(outputs)},
        )
    except (_FitFailure, PluginError, FlexsimError) as exc:
        out["failure"] = str(exc)
    out["evaluations"] = problem.evaluations - n0
    out["seconds"] = _time.perf_counter() - t0
    return out


_WORKER: dict = {}


def _worker_init(user_files: list[str]) -> None:
    from flexsim.model.effects import load_user_effects

    blas_threads(1).__enter__()  # for the life of the worker: small matrices run faster on one thread
    for path in user_files:
        load_user_effects(path)


def _worker_ready() -> bool:
    return True


def _worker_fit(token: str, job: _Job, name: str, options: dict) -> dict:
    if _WORKER.get("token") != token:
        problem = job.problem()
        _WORKER.update(token=token, problem=problem, model0=problem.base_build([]))
    cls = get_effect(name)
    effect = cls()
    cand = Candidate(effect, dict(options), effect.key(options), effect.label(options))
    return _fit_one(job, _WORKER["problem"], _WORKER["model0"], cand)


def _start_pool(workers: int):
    """A pool of worker processes, started now so that they are ready when the fits begin.

    Forked where the platform allows it (Linux: no re-import, the user effects already loaded are
    inherited); spawned elsewhere, which re-imports the calling script: guard it with
    ``if __name__ == "__main__":``, as multiprocessing requires.
    """
    try:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        from flexsim.model.effects import _LOADED_FILES

        method = "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"
        pool = ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context(method),
                                   initializer=_worker_init, initargs=(list(_LOADED_FILES),))
        for _ in range(workers):
            pool.submit(_worker_ready)
        return pool
    except Exception:  # no processes in this environment: fit in this one
        return None


def _apply_result(cand: Candidate, result: dict) -> CandidateFit:
    fit = CandidateFit(cand)
    for key in ("parameters", "uncertainty", "at_bound", "removed", "heldout", "score", "full", "evaluations",
                "seconds", "failure"):
        if key in result:
            setattr(fit, key, result[key])
    return fit


def _nonlinear_first(cands: list[Candidate], model0: Model, problem: _Problem) -> list[Candidate]:
    """Candidates with nonlinear forces (the slow replays) first, so that two workers finish together."""
    def slow(c: Candidate) -> bool:
        try:
            return not problem.model(c, c.effect.defaults(model0)).is_linear
        except Exception:
            return False

    return sorted(cands, key=lambda c: not slow(c))


def _fit_all(job: _Job, problem: _Problem, cands: list[Candidate], model0: Model, pool, say: Progress
             ) -> list[CandidateFit]:
    """Fit every candidate, in the worker processes of ``pool`` (one BLAS thread each) or in this one."""
    import uuid

    nominal = float(np.sqrt(np.mean(job.heldout0**2)))
    order = _nonlinear_first(cands, model0, problem)
    results: dict[str, dict] = {}

    def report(cand: Candidate, result: dict) -> None:
        i = len(results)
        if "failure" in result:
            say(f"[{i}/{len(cands)}] {cand.label}: could not be fitted ({result['failure']})")
        else:
            shown = ", ".join(f"{n} = {v:.4g}" for n, v in result["parameters"].items())
            say(f"[{i}/{len(cands)}] {cand.label}: {shown}; held-out error {result['score']:.3g} x noise "
                f"(nominal {nominal:.3g}), {result['evaluations']} replays, {result['seconds']:.1f} s")

    if pool is not None and len(cands) > 1:
        from concurrent.futures import as_completed

        token = uuid.uuid4().hex
        try:
            futures = {pool.submit(_worker_fit, token, job, c.name, c.options): c for c in order}
            for future in as_completed(futures):
                cand = futures[future]
                results[cand.key] = future.result()
                report(cand, results[cand.key])
        except Exception as exc:  # a worker died or the job could not be sent: fit the rest here
            say(f"worker processes failed ({type(exc).__name__}: {exc}); fitting the rest in this process")
    for cand in order:
        if cand.key not in results:
            results[cand.key] = _fit_one(job, problem, model0, cand)
            report(cand, results[cand.key])
    return [_apply_result(c, results[c.key]) for c in cands]


# --------------------------------------------------------------------------- words


def _fmt_params(fit: CandidateFit) -> str:
    parts = []
    for p in fit.candidate.effect.parameters:
        if p.name in fit.parameters:
            v, u = fit.parameters[p.name], fit.uncertainty.get(p.name, float("nan"))
            unit = "" if p.unit in ("1", "") else f" {p.unit}"
            parts.append(f"{p.name} = {v:.4g} ± {u:.2g}{unit}")
    return ", ".join(parts)


def _evidence(fit: CandidateFit, nominal: Comparison, heldout0: dict, t_split: float, final: Comparison | None) -> str:
    if fit.failure:
        return f"could not be fitted: {fit.failure}"
    chans = "; ".join(f"{c} {heldout0[c]:.3g} -> {fit.heldout.get(c, float('nan')):.3g}" for c in heldout0)
    text = (f"fitted on t < {t_split:.3g} s, it removes {100 * max(fit.removed, -9.99):.0f} % of the held-out excess error "
            f"(t > {t_split:.3g} s; RMS residual in noise units, nominal -> with the effect: {chans})")
    if fit.at_bound:
        text += f"; {', '.join(fit.at_bound)} at the bound of its range"
    if fit.nuisance:
        text += "; refined on the whole record: " + ", ".join(f"{n} = {v:.3g} ± {u:.2g}" for n, (v, u) in fit.nuisance.items())
    shown = {k: v for k, v in fit.candidate.options.items() if k not in fit.nuisance and isinstance(v, str)}
    if shown:
        text += "; " + ", ".join(f"{k} = {v}" for k, v in shown.items())
    bands = [(c, b) for c, ch in nominal.channels.items() for b in ch.bands[:1] if not ch.matches]
    if bands and fit.removed > 0.5:
        text += "; it explains the nominal residual's main band" + ("s" if len(bands) > 1 else "") + " (" + ", ".join(
            f"{c} {b.f_lo:.3g}-{b.f_hi:.3g} Hz" for c, b in bands) + ")"
    if final is not None and final.modes and nominal.modes:
        rows = [r for r in final.modes if r.get("identified")][:4]
        if rows:
            text += "; identified modes (f [Hz], damping ratio) data vs model with the effect: " + ", ".join(
                f"({r['data_frequency_hz']:.3g}, {r['data_damping_ratio']:.3g}) vs ({r['model_frequency_hz']:.3g}, "
                f"{r['model_damping_ratio']:.3g})" for r in rows)
    text += f"; signature of {fit.candidate.name}: {fit.candidate.effect.signature}"
    return text


def _residual_description(comparison: Comparison) -> str:
    parts = []
    for c in sorted(comparison.channels.values(), key=lambda c: -c.error_noise):
        if c.matches:
            continue
        bits = [f"{c.name} {c.error_noise:.3g} x noise"]
        if c.failing:
            bits.append("in " + ", ".join(f"{i.t_start:.2f}-{i.t_end:.2f} s" for i in c.failing[:3]))
        if c.bands:
            bits.append("at " + ", ".join(f"{b.f_lo:.3g}-{b.f_hi:.3g} Hz ({100 * b.fraction:.0f} % of its power)"
                                          for b in c.bands[:3]))
        bits.append("white" if c.white else "not white")
        parts.append(" ".join(bits[:1]) + (": " + "; ".join(bits[1:]) if len(bits) > 1 else ""))
    return "; ".join(parts)


def _describe(verdict: str, best: CandidateFit | None, nominal: Comparison, heldout0: dict, fits) -> str:
    if verdict == "none":
        text = (f"nothing is missing: the nominal model matches every channel to within {NOISE_MATCH} noise_std ("
                + ", ".join(f"{c.name} {c.error_noise:.3g}" for c in nominal.channels.values()) + ")")
        if best is not None and best.removed > 0.5 and best.score < 0.97 * math.sqrt(np.mean(np.square(list(heldout0.values())))):
            text += (f"; {best.candidate.label} would lower the held-out error slightly, to {best.score:.3g} x noise, "
                     "below the threshold of a missing effect")
        return text
    residual = _residual_description(nominal)
    if verdict == "unexplained":
        if best is None:
            return "the error is unexplained: no candidate could be fitted; the nominal residual: " + residual
        return (f"the error is unexplained: the best candidate, {best.candidate.label}, removes only "
                f"{100 * best.removed:.0f} % of the held-out excess error (at least {100 * EXPLAINED:.0f} % needed); "
                f"the nominal residual: {residual}")
    text = (f"{best.candidate.label} explains the error: it removes {100 * best.removed:.0f} % of the held-out excess "
            f"error ({_fmt_params(best)})")
    left = [f"{c} {v[1]:.3g} x noise" for c, v in best.full.items() if v[1] > 1.5]
    if left:
        text += "; some error remains (" + ", ".join(left) + "): apply it and run diagnose again for a second effect"
    if len(fits) > 1 and not fits[1].failure and fits[1].removed >= EXPLAINED and fits[1].score < 1.1 * best.score:
        text += f"; {fits[1].candidate.label} explains the data almost as well (held-out {fits[1].score:.3g} vs {best.score:.3g})"
    return text


# --------------------------------------------------------------------------- applying the winner


def applied_model_text(spec, fit: CandidateFit, measurement_path: str = "", name: str | None = None,
                       target=None) -> str:
    """The model file's text with the fitted effect appended as an ``[[effects]]`` table, under a new name.

    The original text (comments included) is kept; only its top-level ``name``
    (before the first table) is replaced, or added. A spec without text (built
    in code) is written out from its fields. A user effect gets a ``file`` key
    (relative to ``target``, the new file's path) so that the new file loads
    without ``--effects``.
    """
    import os
    import re
    import sys
    from pathlib import Path

    from flexsim import __version__

    new_name = name or f"{spec.name}+{fit.candidate.name.replace(':', '_')}"
    text = spec.text or _spec_text(spec)
    first_table = re.search(r"(?m)^\s*\[", text)
    head, tail = (text[: first_table.start()], text[first_table.start():]) if first_table else (text, "")
    if re.search(r"(?m)^name\s*=.*$", head):
        head = re.sub(r"(?m)^name\s*=.*$", f"name = {_toml_value(new_name)}", head, count=1)
    else:
        head = f"name = {_toml_value(new_name)}\n" + head
    text = head + tail
    if not text.endswith("\n"):
        text += "\n"
    lines = ["", f"# added by flexsim diagnose {__version__} --apply"
             + (f", fitted to {measurement_path}" if measurement_path else ""),
             f"# {_fmt_params(fit)}", "[[effects]]", f"name = {_toml_value(fit.candidate.name)}"]
    module = sys.modules.get(type(fit.candidate.effect).__module__)
    if module is not None and not module.__name__.startswith("flexsim.") and getattr(module, "__file__", None):
        where = Path(target).resolve().parent if target is not None else Path.cwd()
        lines.append(f"file = {_toml_value(os.path.relpath(Path(module.__file__).resolve(), where))}")
    for key, value in fit.candidate.options.items():
        if value is not None:
            lines.append(f"{_toml_key(key)} = {_toml_value(value)}")
    for p in fit.candidate.effect.parameters:
        v = fit.parameters[p.name]
        lines.append(f"{_toml_key(p.name)} = {v!r}{' ' * max(1, 24 - len(repr(v)) - len(p.name))}# [{p.unit}] ± "
                     f"{fit.uncertainty.get(p.name, float('nan')):.2g}")
    return text + "\n".join(lines) + "\n"


def _spec_text(spec) -> str:
    """A model file's text from a :class:`flexsim.modelfile.ModelSpec` (for specs built in code)."""
    lines = [f"arm = {_toml_value(spec.arm)}", f"name = {_toml_value(spec.name)}"]
    if spec.description:
        lines.append(f"description = {_toml_value(spec.description)}")
    groups: dict[str, dict] = {}
    for key, value in spec.params.items():
        group, _, sub = key.partition(".")
        groups.setdefault(group, {})[sub] = value
    for group, values in groups.items():
        lines += ["", f"[{group}]"] + [f"{_toml_key(k)} = {_toml_value(float(v))}" for k, v in values.items()]
    lines += ["", "[mesh]", f"elements = {int(spec.elements)}"]
    for effect in spec.effects:
        lines += ["", "[[effects]]"] + [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in effect.items()]
    return "\n".join(lines) + "\n"


def _toml_key(key: str) -> str:
    import re

    return key if re.fullmatch(r"[A-Za-z0-9_-]+", key) else '"' + key.replace('"', '\\"') + '"'


def _toml_value(value) -> str:
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, bool):
        return "true" if value else "false"
    return repr(float(value)) if isinstance(value, float) else repr(value)
