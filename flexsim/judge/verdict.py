"""The verdict rules of diagnose, in words: the criteria, the evidence of each fit, the description of the verdict."""

from __future__ import annotations

import math

import numpy as np

from flexsim.judge.candidates import CandidateFit
from flexsim.judge.compare import Comparison
from flexsim.judge.fit import PARAMETER_PENALTY
from flexsim.judge.residuals import NOISE_MATCH

#: share of the held-out excess error the best candidate must remove to be named
EXPLAINED = 0.9
#: RMS residual [noise_std] over the whole record that no channel may keep once the chosen set is applied
LEFT = 1.5


def criteria_text() -> str:
    """The verdict rules in one paragraph (for reports)."""
    return (f"verdict 'none' when the nominal model's RMS residual is within {NOISE_MATCH} noise_std in every output "
            f"channel over the whole record; otherwise the best candidate (lowest held-out error, x{PARAMETER_PENALTY} "
            f"per parameter beyond the first) when it removes at least {100 * EXPLAINED:.0f} % of the held-out excess "
            f"error sum_c sqrt(max(r_c^2 - 1 - delta, 0)), r_c = RMS(residual)/noise_std on the held-out segment, "
            f"delta = 3 sqrt(2/n) the spread of r_c^2 for n samples of white noise; "
            f"otherwise 'unexplained'; when the best single candidate leaves held-out error above the noise, "
            f"effects are added by forward selection (joint refits, backward checks) and the verdict is the first "
            f"effect of the set; 'unexplained' also when the set leaves a channel above {LEFT} noise_std over the "
            f"whole record (nothing is applied then)")


def format_parameters(fit: CandidateFit) -> str:
    """'name = value ± uncertainty unit' of every fitted parameter."""
    parts = []
    for p in fit.candidate.effect.parameters:
        if p.name in fit.parameters:
            v, u = fit.parameters[p.name], fit.uncertainty.get(p.name, float("nan"))
            unit = "" if p.unit in ("1", "") else f" {p.unit}"
            parts.append(f"{p.name} = {v:.4g} ± {u:.2g}{unit}")
    return ", ".join(parts)


def evidence(fit: CandidateFit, nominal: Comparison, heldout0: dict, t_split: float, final: Comparison | None) -> str:
    """What a fit explains: held-out error before and after, bounds hit, bands and modes explained, the signature."""
    if fit.failure:
        return f"could not be fitted: {fit.failure}"
    chans = "; ".join(f"{c} {heldout0[c]:.3g} -> {fit.heldout.get(c, float('nan')):.3g}" for c in heldout0)
    text = (f"fitted on t < {t_split:.3g} s, it removes {100 * max(fit.removed, -9.99):.0f} % of the held-out excess error "
            f"(t > {t_split:.3g} s; RMS residual in noise units, nominal -> with the effect: {chans})")
    if fit.stopped:
        text += "; at the best point of its scan (stopped there: it cannot win)"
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


def residual_description(comparison: Comparison) -> str:
    """The channels off the noise, worst first: where in time and frequency, whiteness."""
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


def leftover(final: Comparison, selection, nominal: Comparison | None = None, refit=None) -> str:
    """What the chosen set leaves above :data:`LEFT` noise_std: channels, windows, bands, and whether it looks
    like a sensor-only effect (one channel alone is off while the others match: with the set, once the set is
    fitted without that channel (``refit``, a :class:`flexsim.judge.sensor_only.SensorOnly`), or already in
    the nominal model) or a missing dynamic (several channels off together)."""
    far = [c for c in final.channels.values() if c.error_noise > LEFT]
    if not far:
        return ""
    label = " + ".join(f.candidate.label for f in selection.fits)
    text = f"with {label} applied, left: {residual_description(final)}"
    sensor = "(a filter, offset or nonlinearity of that sensor)"
    if len(far) > 1 and refit is not None:
        others = [c for c in refit.errors if c != refit.channel]
        return text + (f"; fitted without {refit.channel}, {label} matches "
                       + ", ".join(f"{c} {refit.errors[c]:.3g}" for c in others)
                       + f" x noise and leaves {refit.channel} at {refit.errors[refit.channel]:.3g}: only "
                       f"{refit.channel} is off, and it pulled the joint fit off the other channels; it looks like "
                       f"a sensor-only effect on {refit.channel} {sensor}")
    alone = None
    if len(far) == 1 and len(final.channels) > 1:
        alone = far[0].name
    elif nominal is not None:
        nominal_far = [c.name for c in nominal.channels.values() if c.error_noise > LEFT]
        if len(nominal_far) == 1 and len(nominal.channels) > 1:
            alone = nominal_far[0]
            worse = [f"{c.name} {nominal.channels[c.name].error_noise:.3g} -> {c.error_noise:.3g}"
                     for c in far if c.name != alone]
            if worse:
                text += f"; the set makes channels that matched worse ({', '.join(worse)} x noise)"
    if alone is not None:
        others = [c for c in final.channels if c != alone]
        text += (f"; only {alone} is off while {', '.join(others)} match"
                 f"{'' if len(far) == 1 else ' in the nominal model'}: it looks like a sensor-only effect on "
                 f"{alone} {sensor}")
    else:
        text += ("; several channels are off together: it looks like a missing dynamic (a lag or a resonance the "
                 "candidates lack)")
    return text


def describe(verdict: str, best: CandidateFit | None, nominal: Comparison, heldout0: dict, fits,
             selection=None, left: str = "") -> str:
    """Why the verdict (:func:`criteria_text`), in a few sentences; for 'unexplained', what the residual looks like."""
    if verdict == "none":
        text = (f"nothing is missing: the nominal model matches every channel to within {NOISE_MATCH} noise_std ("
                + ", ".join(f"{c.name} {c.error_noise:.3g}" for c in nominal.channels.values()) + ")")
        if best is not None and best.removed > 0.5 and best.score < 0.97 * math.sqrt(np.mean(np.square(list(heldout0.values())))):
            text += (f"; {best.candidate.label} would lower the held-out error slightly, to {best.score:.3g} x noise, "
                     "below the threshold of a missing effect")
        return text
    residual = residual_description(nominal)
    if verdict == "unexplained":
        if left:
            return (f"the error is unexplained: the best set of candidates leaves a channel above {LEFT} x noise; "
                    f"{left}; the nominal residual: {residual}")
        if best is None:
            return "the error is unexplained: no candidate could be fitted; the nominal residual: " + residual
        return (f"the error is unexplained: the best candidate, {best.candidate.label}, removes only "
                f"{100 * best.removed:.0f} % of the held-out excess error (at least {100 * EXPLAINED:.0f} % needed); "
                f"the nominal residual: {residual}")
    if selection is not None and len(selection.fits) > 1:
        steps = "; ".join(f"{st.action}: {st.score:.3g}" for st in selection.steps)
        text = (" + ".join(f.candidate.label for f in selection.fits) + " explain the error together: they remove "
                f"{100 * selection.removed:.0f} % of the held-out excess error ("
                + "; ".join(format_parameters(f) for f in selection.fits)
                + f"); held-out error [noise_std] after each step: {steps}")
        if selection.notes:
            text += "; " + "; ".join(selection.notes)
        return text
    text = (f"{best.candidate.label} explains the error: it removes {100 * best.removed:.0f} % of the held-out excess "
            f"error ({format_parameters(best)})")
    if selection is not None and selection.notes:
        text += "; " + "; ".join(selection.notes)
    left = [f"{c} {v[1]:.3g} x noise" for c, v in best.full.items() if v[1] > 1.5]
    if left:
        text += "; some error remains (" + ", ".join(left) + "): apply it and run diagnose again for a second effect"
    if len(fits) > 1 and not fits[1].failure and fits[1].removed >= EXPLAINED and fits[1].score < 1.1 * best.score:
        text += f"; {fits[1].candidate.label} explains the data almost as well (held-out {fits[1].score:.3g} vs {best.score:.3g})"
    return text
