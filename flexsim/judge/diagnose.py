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
   Every candidate is scanned first; one that cannot win (a Gauss-Newton
   step from its best scan point predicts a first-window cost above
   ``flexsim.judge.fit.CANNOT_WIN`` times the best scan cost) stops there
   and is judged at that point (``flexsim.judge.fit.can_win``).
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
2-core machine, :class:`flexsim.pool.Pool`, forked so that they share the
problem), each with one BLAS thread; the refits and the search for several
effects (``flexsim.judge.combine``) use the same pool. The results do not
depend on it.

Errors in the JSON are RMS(residual)/RMS(measured), averaged over output
channels, over the whole record.

The steps live in their own modules: the candidates (``flexsim.judge.candidates``),
the fit of one candidate (``flexsim.judge.fit``), the verdict's words
(``flexsim.judge.verdict``) and the model file with the winner applied
(``flexsim.judge.apply``, re-exported here as :func:`applied_model_text`).
"""

from __future__ import annotations

import functools
import math
import os
import time as _time
import uuid
from dataclasses import dataclass, field, replace
from typing import Callable, Sequence

import numpy as np

from flexsim.errors import FlexsimError, PluginError
from flexsim.files import modelfile
from flexsim.judge.apply import applied_model_text
from flexsim.judge.candidates import Candidate, CandidateFit, candidates
from flexsim.judge.combine import TASKS, Selection, excess_left, select
from flexsim.judge import large_motion
from flexsim.judge.configuration import with_measured_configuration
from flexsim.judge.compare import (NONLINEAR_MAX_ELEMENTS, Comparison, check_compatible, compare, compared_outputs,
                                   finite_json)
from flexsim.judge.fit import (FitFailure, Job, Problem, can_win, channel_ratio, fit_one, fit_parameters, fit_stops,
                               screen_one, stop_one)
from flexsim.judge.refine import converged_replay
from flexsim.judge.sensor_only import sensor_only
from flexsim.judge.residuals import NOISE_MATCH, channel_scales, rms
from flexsim.judge.verdict import EXPLAINED, LEFT, criteria_text, describe, evidence, leftover
from flexsim.model.effects import _LOADED_FILES, get_effect, load_user_effects
from flexsim.model.form import Model
from flexsim.pool import Pool, blas_threads

__all__ = ["NOISE_MATCH", "EXPLAINED", "LEFT", "REFIT", "Diagnosis", "applied_model_text", "criteria_text", "diagnose"]

#: candidates fitted again on the whole record
REFIT = 3

Progress = Callable[[str], None]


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
    selection: Selection | None = None

    @property
    def effects(self) -> list[CandidateFit]:
        """The chosen set, in the order chosen (empty for "none" and "unexplained"); a single effect is a set of one."""
        if self.winner is None or self.selection is None:
            return []
        return list(self.selection.fits)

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
            "effects": [{"effect": f.candidate.name, "parameters": dict(f.parameters), "uncertainty": dict(f.uncertainty)}
                        for f in self.effects],
            "correlation": dict(self.selection.correlation) if self.effects and self.selection else {},
            # other sets the held-out data cannot tell from the chosen one (flexsim.judge.combine.alternatives)
            "alternatives": list(self.selection.alternatives) if self.selection else [],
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
                 "failure": f.failure or None, "stopped_after_scan": f.stopped, "evaluations": f.evaluations,
                 "seconds": f.seconds}
                for f in self.ranking
            ],
            "skipped": self.skipped,
            "search": None if self.selection is None else {
                "steps": [st.to_json() for st in self.selection.steps],
                "set": [{"effect": f.candidate.name, "label": f.candidate.label, "options": f.candidate.options,
                         "parameters": f.parameters, "uncertainty": f.uncertainty} for f in self.selection.fits],
                "identifiability": list(self.selection.notes),
                "heldout_score": self.selection.score, "removed": self.selection.removed},
        }
        return finite_json(out)



def _refine_nuisance(problem: Problem, fit: CandidateFit, model0: Model, S, Y, outputs, say: Progress) -> None:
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
        values, unc, _, R = fit_parameters(problem, fit.candidate, model0, [None], start=fit.parameters, scan=False,
                                 nuisance=nuisance)
    except (FitFailure, PluginError, FlexsimError) as exc:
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



def _split_index(excess: np.ndarray) -> int:
    """Sample index halving the cumulative excess energy, clipped to 30-70 % of the record."""
    n = excess.size
    cum = np.cumsum(excess)
    if cum[-1] <= 0:
        return n // 2
    i = int(np.searchsorted(cum, 0.5 * cum[-1]))
    return int(min(max(i, int(0.3 * n)), int(0.7 * n)))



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
    screen: bool = True,
    two_link_model: str = "auto",
    initial_angles=None,
) -> Diagnosis:
    """Rank the candidate effects by the error they remove on held-out data (module docstring).

    Parameters
    ----------
    spec
        The model file (:class:`flexsim.files.modelfile.ModelSpec`); its own effects stay in every candidate.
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
    screen
        Scan every candidate first and fit fully only those that can win (``flexsim.judge.fit.can_win``);
        False fits every candidate fully (the reference the screen is tested against).
    two_link_model, initial_angles
        Two-link records: the model (``"auto"`` from the motion, ``"linear"``, ``"nonlinear"``) and the joint
        angles at t = 0 when known (``flexsim.judge.large_motion``).
    """
    wall0 = _time.perf_counter()
    say = progress or (lambda text: None)
    large = large_motion.prepare(spec, measurement, two_link_model, initial_angles, progress=say)
    chosen_model = large.to_dict() if large is not None else {}
    if large is None or not large.nonlinear:
        large = None
    spec, note = (spec, "") if large else with_measured_configuration(spec, measurement)
    if note:
        say(note)
    if workers is None:
        workers = min(2, os.cpu_count() or 1)
    pool = _start_pool(workers) if workers > 1 else None
    try:
        diagnosis = _diagnose(spec, measurement, names, refine, tolerance, max_elements, modes, say, pool, wall0, screen, large)
        if chosen_model and large is None:  # a two-link record replayed by the linear model: say so
            for comparison in (diagnosis.nominal, diagnosis.final):
                if comparison is not None:
                    comparison.large_motion = chosen_model
        return diagnosis
    finally:
        if pool is not None:
            pool.close()


def _diagnose(spec, measurement, names, refine, tolerance, max_elements, modes, say, pool, wall0,
              screen: bool = True, large=None) -> Diagnosis:
    where = spec.path or spec.name

    def build_spec(n: int) -> Model:
        return modelfile.build(replace(spec, elements=int(n)))

    if large is not None:  # the nonlinear two-link arm (flexsim.judge.large_motion)
        build_spec = large.build
        max_elements = min(max_elements, NONLINEAR_MAX_ELEMENTS)
        modes = False

    with blas_threads(1):
        first = build_spec(spec.elements)
        check_compatible(first, measurement, where)
        outputs, _ = compared_outputs(first, measurement)
        say(f"replaying the nominal model {spec.name} ({len(measurement.time)} samples, {len(outputs)} outputs)")
        rep0, conv0, model0 = converged_replay(build_spec, measurement, spec.elements, outputs, tolerance=tolerance,
                                               max_elements=max_elements, refine=refine, progress=say)
        elements = int(model0.elements if large is not None else model0.info.get("elements", spec.elements))
        if large is not None:
            large.step = model0.step  # the step the nominal replay converged at
        sigma, _ = channel_scales(measurement, outputs, rep0.channels)
        nominal = compare(model0, measurement, rep0, conv0, spec.name, spec.path or "", modes=modes,
                          replay_modes=False, progress=say)
        say(f"nominal: {nominal.verdict()}")

        Y = np.column_stack([measurement.channels[n].values for n in outputs])
        S = np.array([sigma[n] for n in outputs])
        R0 = (Y - np.column_stack([rep0.channels[n] for n in outputs])) / S
        excess = np.sum(np.clip(R0**2 - 1.0, 0.0, None), axis=1)
        split = _split_index(excess)
        stops = fit_stops(excess, split + 1)
        t_split = float(measurement.time[split])
        heldout0 = channel_ratio(R0[split:])
        full0 = channel_ratio(R0)
        cands, skipped = candidates(model0, outputs, names)
        fit_settings = None
        if large is not None:
            say(f"fit replays on {large_motion.FIT_ELEMENTS} elements with the correction to {elements}")
            fit_settings = large_motion.fit_settings(large, measurement, outputs, rep0.channels,
                                                     fine_elements=elements)
        say(f"fit on {measurement.time[0]:.3g}-{t_split:.3g} s, judge on {t_split:.3g}-{measurement.time[-1]:.3g} s; "
            f"{len(cands)} candidates, {elements} elements")

        job = Job(spec=spec, measurement=measurement, outputs=list(outputs), sigma=dict(sigma), split=split,
                   stops=stops, elements=elements, heldout0=heldout0, full0=full0, large_motion=fit_settings)
        problem = job.problem()
        token = uuid.uuid4().hex
        runner = _Runner(job, problem, model0, pool, token, say)
        every = list(cands)
        if large is not None:
            cands, screened = large_motion.screen(problem, cands, problem.base_build([]), split + 1, progress=say,
                                                  run=runner)
            skipped += screened
        # the screen that stops candidates after their scan was measured on the constrained arm; two-link records
        # at large motion are screened by large_motion.screen above and fit their few candidates fully
        fits = _fit_all(job, problem, cands, model0, pool, say, screen=screen and large is None, token=token)

        fits.sort(key=lambda f: (bool(f.failure), f.score))
        matched = bool(np.all(full0 <= NOISE_MATCH))
        best = fits[0] if fits and not fits[0].failure else None
        if matched:
            verdict = "none"
        elif best is not None and best.removed >= EXPLAINED:
            verdict = best.candidate.name
        else:
            verdict = "unexplained"

        # final fits on the whole record for the best candidates (side by side)
        refits = [fit for fit in fits[:REFIT]
                  if not fit.failure and not (best is not None and fit.score > 3.0 * best.score)]
        # a two-link record: the winner alone first; its polish moves its score from the coarse fit mesh's to the
        # converged model's (443 -> 1.02 x noise on the example), and the others are refitted only if still within
        # 3x of that
        later = refits[1:] if large is not None else []
        refits = refits[: len(refits) - len(later)]

        def take(fit, out) -> bool:
            """The whole-record values of a refit into ``fit``; False (fit-segment values kept) when it failed."""
            if "failure" in out:
                say(f"  refit of {fit.candidate.label} failed ({out['failure']}); keeping the fit-segment values")
                return False
            fit.parameters, fit.uncertainty, fit.at_bound, fit.refit = (out["values"], out["uncertainty"],
                                                                        out["at_bound"], True)
            fit.full = {c: (rms(out["R"][:, j] * S[j]) / (rms(Y[:, j]) or 1.0), float(rms(out["R"][:, j])))
                        for j, c in enumerate(outputs)}
            return True

        if refits:
            say(f"refitting {', '.join(f.candidate.label for f in refits)} on the whole record")
        for fit, out in zip(refits, runner("refit", [([f.candidate], dict(f.parameters)) for f in refits])):
            if not take(fit, out):
                continue
            if fit is best and large is not None:  # the fit mesh's bias (flexsim.judge.large_motion.polish)
                large_motion.polish(problem, fit, model0, lambda extra: large.build(elements, extra), progress=say,
                                    job=job)
                verdict = best.candidate.name if best.removed >= EXPLAINED and not matched else verdict
            if fit is best and verdict == best.candidate.name:
                _refine_nuisance(problem, fit, model0, S, Y, outputs, say)
        later = [fit for fit in later if best is None or fit.score <= 3.0 * best.score]
        if later:
            say(f"refitting {', '.join(f.candidate.label for f in later)} on the whole record")
        for fit, out in zip(later, runner("refit", [([f.candidate], dict(f.parameters)) for f in later])):
            take(fit, out)

        # several effects at once: forward selection with backward checks (flexsim.judge.combine)
        selection = None
        if not matched and best is not None:
            search = fits
            if large is not None and excess_left(job, best.heldout) > 0:
                # the set's next effects are screened again with the winner (large_motion.additions)
                say(f"screening the candidates for a second effect with {best.candidate.label}")
                search = [best] + large_motion.additions(problem, [best], every, model0, split + 1, progress=say,
                                                               run=runner)
            selection = select(job, problem, model0, search, say, run=runner,
                               grow=runner.correct_at_set if large is not None else None)
            if large is not None and len(selection.fits) > 1:  # the fit mesh's bias (large_motion.polish_set)
                large_motion.polish_set(job, problem, model0, selection, progress=say)
            verdict = selection.fits[0].candidate.name if selection.removed >= EXPLAINED else "unexplained"
        final = None
        if selection is not None:
            chosen = selection.fits
            label = " + ".join(f.candidate.label for f in chosen)
            say(f"verifying {label} on a converged mesh")
            declared = replace(spec, effects=tuple(spec.effects) + tuple(f.declaration() for f in chosen))

            def build_winner(n: int) -> Model:
                return modelfile.build(replace(declared, elements=int(n)))

            if large is not None:
                if len(chosen) == 1 and chosen[0] is not best:  # the fit mesh's bias (large_motion.polish)
                    large_motion.polish(problem, chosen[0], model0, lambda extra: large.build(elements, extra),
                                        progress=say)
                extra = tuple(f.declaration() for f in chosen)
                large.refit_angles(extra, measurement, outputs, sigma, progress=say)

                def build_winner(n: int):
                    return large.build(n, extra)

            start = elements if large is None else max(spec.elements, elements // 2)  # the nonlinear arm: n vs 2n
            rep1, conv1, model1 = converged_replay(build_winner, measurement, start,
                                                   outputs, tolerance=tolerance, max_elements=max_elements,
                                                   refine=refine, progress=say)
            final = compare(model1, measurement, rep1, conv1, f"{spec.name} + {label}",
                            "", modes=modes and verdict != "unexplained", replay_modes=False, progress=say)
            for f in chosen:
                f.full = {c: (final.channels[c].error, final.channels[c].error_noise) for c in outputs}
            far = [c for c in outputs if final.channels[c].error_noise > LEFT]
            if far and verdict != "unexplained":
                say(f"{label} leaves {', '.join(far)} above {LEFT} x noise: unexplained")
                verdict = "unexplained"
        winner = selection.fits[0] if verdict not in ("none", "unexplained") else None
        alone = None
        if verdict == "unexplained" and final is not None and large is None:
            far = [c for c in outputs if final.channels[c].error_noise > LEFT]
            if len(far) > 1:  # one sensor may have pulled the set's fit off the others (flexsim.judge.sensor_only)
                say("refitting the set without each channel in turn (a sensor-only effect?)")
                alone = sensor_only(job, problem, model0, [f.candidate for f in selection.fits],
                                    [dict(f.parameters) for f in selection.fits])

        heldout_nominal = dict(zip(outputs, map(float, heldout0)))
        for fit in fits:
            fit.evidence = evidence(fit, nominal, heldout_nominal, t_split, final if fit is winner else None)
        if winner is not None:
            for f in selection.fits:
                f.evidence = evidence(f, nominal, heldout_nominal, t_split, final)
        description = describe(verdict, best, nominal, heldout_nominal, fits, selection,
                               leftover(final, selection, nominal, alone)
                               if selection is not None and final is not None else "")
    seconds = _time.perf_counter() - wall0
    say(f"verdict: {verdict} ({seconds:.1f} s)")
    if large is not None:
        nominal.large_motion = large.to_dict()
        if final is not None:
            final.large_motion = large.to_dict()
    return Diagnosis(verdict=verdict, winner=winner, ranking=fits, nominal=nominal, final=final, split_time=t_split,
                     elements=elements, outputs=list(outputs), noise=dict(sigma), heldout_nominal=heldout_nominal,
                     description=description, model_name=spec.name, seconds=seconds, skipped=skipped,
                     selection=selection)


# --------------------------------------------------------------------------- candidate fits, serial or in worker processes


_WORKER: dict = {}


def _worker_init(user_files: list[str]) -> None:
    """Start of a worker process: the user effect files of the parent (a spawned worker has none loaded)."""
    for path in user_files:
        load_user_effects(path)


def _worker_problem(token: str, job: Job) -> None:
    """The worker's problem of the run ``token`` (built at its first task), with the task's fit correction.

    The correction of a two-link record's fit replays (``flexsim.judge.large_motion.FitSettings``) changes in
    the parent (the polished winner, the sets the search tries) after the worker built its problem: it comes
    with every task's job and replaces the worker's (the replays cached there carry none).
    """
    if _WORKER.get("token") != token:
        problem = job.problem()
        _WORKER.update(token=token, problem=problem, model0=problem.base_build([]))
    elif job.large_motion is not None:
        _WORKER["problem"].settings.correction = job.large_motion.correction


def _worker_fit(token: str, job: Job, name: str, options: dict, stage: str = "fit", screened: dict | None = None
                ) -> dict:
    _worker_problem(token, job)
    cls = get_effect(name)
    effect = cls()
    cand = Candidate(effect, dict(options), effect.key(options), effect.label(options))
    return _STAGES[stage](job, _WORKER["problem"], _WORKER["model0"], cand, *(() if screened is None else (screened,)))


#: the stages of a candidate's fit: the scan, then the fit from it or the judgement at the scan point
_STAGES = {"screen": screen_one, "fit": fit_one, "stop": stop_one}


def _candidate(name: str, options: dict) -> Candidate:
    effect = get_effect(name)()
    return Candidate(effect, dict(options), effect.key(options), effect.label(options))


def _refit(job: Job, problem: Problem, model0: Model, members: list, start: dict) -> dict:
    """A single candidate fitted on the whole record from ``start`` (step 6); plain data."""
    try:
        values, unc, at_bound, R = fit_parameters(problem, members[0], model0, [None], start=start, scan=False)
    except (FitFailure, PluginError, FlexsimError) as exc:
        return {"failure": str(exc)}
    return {"values": values, "uncertainty": unc, "at_bound": at_bound, "R": R}


def _worker_task(token: str, job: Job, kind: str, members: list[tuple[str, dict]], payload) -> object:
    """A task of the search (``flexsim.judge.combine.TASKS``) or a refit, in a worker process."""
    _worker_problem(token, job)
    cands = [_candidate(name, options) for name, options in members]
    return _task(kind, job)(job, _WORKER["problem"], _WORKER["model0"], cands, payload)


def _task(kind: str, job: Job) -> Callable:
    """The function of a task: a refit, or a task of the search; a two-link record's trials are polished at
    their own values (``flexsim.judge.large_motion.polished_trial``)."""
    if kind == "refit":
        return _refit
    if kind == "columns":
        return large_motion.columns_task
    if kind == "trial" and job.large_motion is not None:
        return functools.partial(large_motion.polished_trial, TASKS[kind])
    return TASKS[kind]


class _Runner:
    """Tasks on the candidates' worker processes when there are any (else here); results in order."""

    def __init__(self, job: Job, problem: Problem, model0: Model, pool, token: str, say: Progress):
        self.job, self.problem, self.model0, self.pool, self.token, self.say = job, problem, model0, pool, token, say

    def __call__(self, kind: str, items: list) -> list:
        results: dict[int, object] = {}
        if self.pool is not None and len(items) > 1:
            try:
                args = [(self.token, self.job, kind, [(m.name, dict(m.options)) for m in members], payload)
                        for members, payload in items]
                for batch in self.pool.batches(_worker_task, args):
                    results.update(batch)
            except Exception as exc:  # a worker died or the task could not be sent: the rest here
                self.say(f"worker processes failed ({type(exc).__name__}: {exc}); continuing in this process")
                self.pool = None
        fn = _task(kind, self.job)
        for i, (members, payload) in enumerate(items):
            if i not in results:
                results[i] = fn(self.job, self.problem, self.model0, list(members), payload)
        return [results[i] for i in range(len(items))]

    def correct_at_set(self, members: list, tables: list) -> None:
        """A two-link record's correction at the set a forward step grows (``flexsim.judge.combine.select``'s
        ``grow``): the step's screening fits then start from it, its trials polish it."""
        try:
            self.problem.settings.correction = large_motion.correction_at(
                self.problem, [d for m, t in zip(members, tables) for d in m.declarations(t)])
        except FlexsimError as exc:
            self.say(f"  the correction kept ({exc})")


def _start_pool(workers: int) -> Pool | None:
    """A pool of worker processes, started now so that they are ready when the fits begin.

    Forked where the platform allows it (Linux: no re-import, the user effects already loaded are
    inherited); spawned elsewhere, which re-imports the calling script: guard it with
    ``if __name__ == "__main__":``, as multiprocessing requires.
    """
    try:
        return Pool(workers, start="fork", initializer=_worker_init, initargs=(list(_LOADED_FILES),), warm=True)
    except Exception:  # no processes in this environment: fit in this one
        return None


def _apply_result(cand: Candidate, result: dict) -> CandidateFit:
    fit = CandidateFit(cand)
    for key in ("parameters", "uncertainty", "at_bound", "removed", "heldout", "score", "full", "evaluations",
                "seconds", "failure", "stopped"):
        if key in result:
            setattr(fit, key, result[key])
    return fit


def _nonlinear_first(cands: list[Candidate], model0: Model, problem: Problem) -> list[Candidate]:
    """Candidates with nonlinear forces (the slow replays) first, so that two workers finish together."""
    def slow(c: Candidate) -> bool:
        try:
            return not problem.model(c, c.effect.defaults(model0)).is_linear
        except Exception:
            return False

    return sorted(cands, key=lambda c: not slow(c))


def _fit_all(job: Job, problem: Problem, cands: list[Candidate], model0: Model, pool, say: Progress,
             screen: bool = True, token: str | None = None) -> list[CandidateFit]:
    """Fit every candidate, in the worker processes of ``pool`` (one BLAS thread each) or in this one.

    With ``screen``, in two rounds: every candidate's scan on the first window (``flexsim.judge.fit.screen_one``),
    then the fit from it for those that can win (``can_win``) and, for the others, the judgement at the best
    scan point (``stop_one``). The candidates fitted fully get the same values as without the screen.
    """
    nominal = float(np.sqrt(np.mean(job.heldout0**2)))
    order = _nonlinear_first(cands, model0, problem)
    results: dict[str, dict] = {}
    token = token or uuid.uuid4().hex
    use_pool = [pool is not None and len(cands) > 1]

    def run(tasks: list[tuple[Candidate, str, dict | None]]) -> dict[str, dict]:
        done: dict[str, dict] = {}
        if use_pool[0]:
            try:
                for batch in pool.batches(_worker_fit, [(token, job, c.name, c.options, stage, sc)
                                                        for c, stage, sc in tasks]):
                    for i, result in batch:
                        done[tasks[i][0].key] = result
                        if tasks[i][1] != "screen":
                            report(tasks[i][0], result)
            except Exception as exc:  # a worker died or the job could not be sent: fit the rest here
                say(f"worker processes failed ({type(exc).__name__}: {exc}); fitting the rest in this process")
                use_pool[0] = False
        for cand, stage, sc in tasks:
            if cand.key not in done:
                done[cand.key] = _STAGES[stage](job, problem, model0, cand, *(() if sc is None else (sc,)))
                if stage != "screen":
                    report(cand, done[cand.key])
        return done

    def report(cand: Candidate, result: dict) -> None:
        results[cand.key] = result
        i = len(results)
        if "failure" in result:
            say(f"[{i}/{len(cands)}] {cand.label}: could not be fitted ({result['failure']})")
        else:
            shown = ", ".join(f"{n} = {v:.4g}" for n, v in result["parameters"].items())
            how = "stopped after the scan (it cannot win), " if result.get("stopped") else ""
            say(f"[{i}/{len(cands)}] {cand.label}: {shown}; held-out error {result['score']:.3g} x noise "
                f"(nominal {nominal:.3g}), {how}{result['evaluations']} replays, {result['seconds']:.1f} s")

    if not screen:
        run([(c, "fit", None) for c in order])
    else:
        say(f"scanning {len(cands)} candidates on the first {job.stops[0]} samples")
        screened = run([(c, "screen", None) for c in order])
        costs = [sc["cost"] for sc in screened.values() if "failure" not in sc]
        best = min(costs) if costs else math.inf
        tasks = []
        for c in order:
            sc = screened[c.key]
            if "failure" in sc:
                report(c, sc)
            else:
                tasks.append((c, "fit" if can_win(sc, best) else "stop", sc))
        stopped = sum(stage == "stop" for _, stage, _ in tasks)
        say(f"fitting {len(tasks) - stopped} candidates that can win; {stopped} stopped after the scan")
        run(tasks)
    return [_apply_result(c, results[c.key]) for c in cands]
