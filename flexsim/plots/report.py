"""Report directories of ``flexsim compare`` and ``flexsim diagnose``: figures and a Markdown summary.

A compare report holds ``summary.md`` (open it in any Markdown viewer),
``comparison.json`` (every number of the summary), and the figures:

* ``overlay_<channel>.png``: measured and simulated, the residual with the
  ±noise band, and the residual's RMS per time window against the noise
  threshold (failing windows shaded);
* ``spectrum_<channel>.png``: the residual's power spectral density against
  the noise floor and the failure threshold (failing bands shaded);
* ``frf.png``: input-output frequency responses |Y/U| of the data and of the
  model (same estimator, so the same bias);
* ``modes.png``: natural frequencies and damping ratios, model and data;
* ``history.png``: error against model version (the archive beside the report).

A diagnose report adds ``ranking.png`` (held-out error of every candidate),
``winner_<channel>.png`` (the residual before and after the winning
effect), ``diagnosis.json``, and the compare figures of the nominal model
(``nominal/``) and of the model with the winner (``applied/``).

Figures use matplotlib's object interface with the Agg canvas (no pyplot,
no display), as ``flexsim.plots.runs``, with fixed margins (the constrained
layout engine took half the writing time of a report).
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from scipy import signal as sps

from flexsim import __version__
from flexsim.files import history
from flexsim.plots.history import figure as history_figure
from flexsim.judge.verdict import criteria_text


def _save(fig: Figure, path: Path) -> str:
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=110)
    return path.name


#: figures of the report being written: (path, builder, arguments), drawn by :func:`_draw_pending`
_PENDING: list[tuple[Path, object, tuple]] = []


def _defer(path: Path, builder, *args) -> str:
    """Queue a figure ``builder(*args)`` for ``path``; return its file name (what the markdown links)."""
    _PENDING.append((Path(path), builder, args))
    return Path(path).name


def _draw_one(index: int) -> None:
    path, builder, args = _PENDING[index]
    _save(builder(*args), path)


def _draw_pending(workers: int | None = None) -> None:
    """Draw the queued figures, side by side in forked workers of the one pool (:class:`flexsim.pool.Pool`).

    Drawing is most of a report's cost (about 0.3 s per figure, 1 s for the frequency responses, 16-21 figures
    in a diagnose report: 5.4 s in one process, 2.9 s in two on the idle 2-core machine); the figures are
    independent, so they are drawn by ``workers`` processes (default: the cores this process may use, at most
    4), each inheriting the queued data by the fork (a task sends only its index: the data need not pickle).
    One process draws them where fork is not available, or for a handful of figures.
    """
    import multiprocessing

    from flexsim.pool import Pool, default_jobs

    workers = min(4, default_jobs()) if workers is None else int(workers)
    if workers < 2 or len(_PENDING) <= 3 or "fork" not in multiprocessing.get_all_start_methods():
        workers = 0  # in the calling process
    # longest first (the frequency responses), then the rest as workers free up
    order = sorted(range(len(_PENDING)), key=lambda i: _PENDING[i][1] is not frf_figure)
    try:
        with Pool(min(workers, len(order)), start="fork") as pool:
            for _ in pool.batches(_draw_one, [(i,) for i in order]):
                pass
    finally:
        _PENDING.clear()


def _json_default(obj):
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer, np.bool_)):
        return obj.item()
    raise TypeError(f"not JSON serializable: {type(obj).__name__}")


def write_json(data, path: str | os.PathLike) -> None:
    """Write ``data`` as JSON (numpy values converted, non-finite numbers as null)."""
    text = json.dumps(_finite(data), indent=1, default=_json_default)
    Path(path).write_text(text + "\n", encoding="utf-8")


def _finite(obj):
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    return obj


# --------------------------------------------------------------------------- figures


def overlay_figure(time: np.ndarray, ch, label: str = "model") -> Figure:
    """Measured vs simulated, residual with ±σ, and windowed RMS/σ of one channel."""
    fig = Figure(figsize=(8.5, 7.0))
    fig.subplots_adjust(left=0.11, right=0.97, top=0.95, bottom=0.07, hspace=0.12)
    ax1, ax2, ax3 = fig.subplots(3, 1, sharex=True, gridspec_kw={"height_ratios": [2, 1.5, 1]})
    ax1.plot(time, ch.measured, color="k", lw=0.8, label="measured")
    ax1.plot(time, ch.simulated, color="tab:red", lw=0.8, alpha=0.85, label=label)
    ax1.set_ylabel(f"{ch.name} [{ch.unit}]")
    ax1.legend(fontsize=8, loc="best")
    ax1.set_title(f"{ch.name}: RMS error {ch.error:.3g} of the signal, {ch.error_noise:.3g} x noise", fontsize=10)
    ax2.plot(time, ch.residual, color="tab:blue", lw=0.6, label="residual (measured - model)")
    ax2.axhspan(-ch.noise_std, ch.noise_std, color="0.8", alpha=0.7, label=f"±noise std ({ch.noise_source})")
    for interval in ch.failing:
        for ax in (ax2, ax3):
            ax.axvspan(interval.t_start, interval.t_end, color="tab:orange", alpha=0.15)
    ax2.set_ylabel(f"residual [{ch.unit}]")
    ax2.legend(fontsize=8, loc="best")
    ax3.step(ch.window_times, ch.window_ratio, where="mid", color="tab:blue", label="window RMS / noise")
    ax3.axhline(ch.window_threshold, color="tab:orange", ls="--", lw=1, label="what noise explains (p = 0.999)")
    ax3.set_yscale("log")
    ax3.set_ylabel("RMS / noise")
    ax3.set_xlabel("time [s]")
    ax3.legend(fontsize=8, loc="best")
    return fig


def spectrum_figure(ch, fs: float) -> Figure:
    """Residual PSD against the noise floor, with the measured signal's PSD for scale."""
    fig = Figure(figsize=(8.5, 4.5))
    fig.subplots_adjust(left=0.1, right=0.97, top=0.92, bottom=0.12)
    ax = fig.add_subplot(1, 1, 1)
    n = ch.measured.size
    nperseg = int(min(n, max(16, 2 ** int(round(math.log2(max(n / 6.0, 16)))))))
    f, p_meas = sps.welch(ch.measured - np.mean(ch.measured), fs=fs, nperseg=nperseg, noverlap=nperseg // 2)
    ax.semilogy(f, p_meas, color="0.6", lw=0.8, label="measured signal")
    ax.semilogy(ch.frequency, ch.psd, color="tab:blue", lw=1.0, label="residual")
    ax.axhline(ch.psd_noise, color="k", ls="--", lw=1, label="noise floor 2σ²/fs")
    ax.axhline(ch.psd_noise * ch.psd_threshold, color="tab:orange", ls=":", lw=1, label="failure threshold")
    for band in ch.bands:
        ax.axvspan(band.f_lo, band.f_hi, color="tab:orange", alpha=0.15)
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel(f"PSD [{ch.unit}²/Hz]")
    ax.set_xlim(0, fs / 2)
    ax.set_title(f"{ch.name}: where in frequency the residual exceeds the noise", fontsize=10)
    ax.legend(fontsize=8)
    return fig


def frequency_response(time: np.ndarray, u: np.ndarray, y: np.ndarray, nperseg: int | None = None):
    """H1 estimate Y/U, complex (Welch cross-spectra of the differenced signals, Hann window).

    H1 = P_yu / P_uu (Bendat & Piersol, *Random Data*, 4th ed., 2010, sec. 9.1.2);
    the differencing cancels between Y and U, whitening a ramp-like input.
    """
    fs = 1.0 / float(np.median(np.diff(time)))
    du, dy = np.diff(u), np.diff(y)
    n = du.size
    nperseg = nperseg or int(min(n, 2 ** int(math.log2(max(n / 2.0, 16)))))
    f, puu = sps.welch(du, fs=fs, nperseg=nperseg, noverlap=nperseg // 2, detrend=False)
    _, pyu = sps.csd(dy, du, fs=fs, nperseg=nperseg, noverlap=nperseg // 2, detrend=False)
    with np.errstate(divide="ignore", invalid="ignore"):
        h = pyu / puu
    keep = puu > 1e-3 * puu.max()
    return f[keep], h[keep]


def frf_figure(comparison, measurement) -> Figure:
    """Frequency responses of data and model, one panel per output channel."""
    names = list(comparison.channels)
    # per output: magnitude [output unit / input unit] above its phase [deg]
    height = 4.2 * len(names) + 0.6
    fig = Figure(figsize=(8.5, height))
    # fixed margins (in inches, so any number of panels fits): a constrained layout costs ~1 s a figure
    fig.subplots_adjust(left=1.25 / 8.5, right=0.97, top=1 - 0.45 / height, bottom=0.55 / height, hspace=0.12)
    axes = np.atleast_1d(fig.subplots(2 * len(names), 1, sharex=True))
    inputs = [n for n, c in measurement.channels.items() if c.role == "input"]
    u = measurement.channels[inputs[0]].values if inputs else None
    u_unit = measurement.channels[inputs[0]].unit if inputs else ""
    for k, name in enumerate(names):
        ax, ax_phase = axes[2 * k], axes[2 * k + 1]
        ch = comparison.channels[name]
        if u is None:
            continue
        f, hm = frequency_response(comparison.time, u, ch.measured)
        _, hs = frequency_response(comparison.time, u, ch.simulated)
        ax.semilogy(f, np.abs(hm), color="k", lw=0.8, label="data")
        ax.semilogy(f, np.abs(hs), color="tab:red", lw=0.8, alpha=0.85, label="model")
        ax.set_ylabel(f"|{name}/{inputs[0]}|\n[{ch.unit}/({u_unit})]")
        ax.legend(fontsize=8)
        ax.grid(True, which="both", alpha=0.3)
        ax_phase.plot(f, np.degrees(np.angle(hm)), color="k", lw=0.8)
        ax_phase.plot(f, np.degrees(np.angle(hs)), color="tab:red", lw=0.8, alpha=0.85)
        ax_phase.set_ylabel("phase [deg]")
        ax_phase.set_ylim(-185, 185)
        ax_phase.set_yticks([-180, -90, 0, 90, 180])
        ax_phase.grid(True, which="both", alpha=0.3)
    for row in comparison.modes:
        for ax in axes:
            ax.axvline(row["model_frequency_hz"], color="tab:red", lw=0.5, ls=":")
    axes[-1].set_xlabel("frequency [Hz]")
    axes[0].set_title("input-output frequency response (H1 estimate; dotted: model natural frequencies)", fontsize=10)
    return fig


#: the smallest damping ratio the log axis of modes.png draws (an undamped mode is drawn here)
ZETA_FLOOR = 1e-5


def modes_figure(modes: list[dict]) -> Figure:
    """Damping ratio against natural frequency: model eigenvalues and modes identified from the data."""
    fig = Figure(figsize=(7.0, 4.5))
    fig.subplots_adjust(left=0.12, right=0.97, top=0.92, bottom=0.12)
    ax = fig.add_subplot(1, 1, 1)
    fm = [r["model_frequency_hz"] for r in modes]
    # an undamped model has ζ = 0, which a log axis cannot show: drawn at the floor, and the legend says so
    zm = [max(r["model_damping_ratio"], ZETA_FLOOR) for r in modes]
    floored = any(r["model_damping_ratio"] < ZETA_FLOOR for r in modes)
    ax.plot(fm, zm, "s", color="tab:red", mfc="none",
            label="model (eigenvalues)" + (f"; undamped drawn at ζ = {ZETA_FLOOR:g}" if floored else ""))
    good = [r for r in modes if r["identified"]]
    bad = [r for r in modes if not r["identified"]]
    if good:
        ax.errorbar([r["data_frequency_hz"] for r in good], [max(r["data_damping_ratio"], ZETA_FLOOR) for r in good],
                    xerr=[r["data_frequency_std"] for r in good], yerr=[r["data_damping_std"] for r in good],
                    fmt="o", color="k", label="data (identified)")
    if bad:
        ax.plot([r["data_frequency_hz"] for r in bad], [max(r["data_damping_ratio"], ZETA_FLOOR) for r in bad], "x",
                color="0.5", label="data (poorly identified)")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("natural frequency [Hz]")
    ax.set_ylabel("damping ratio ζ [-]")
    ax.set_title("modes: model against data", fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    return fig


def ranking_figure(diagnosis) -> Figure:
    """Held-out error of every candidate (x noise), with the nominal error and the noise level."""
    fits = [f for f in diagnosis.ranking if not f.failure]
    fig = Figure(figsize=(8.0, 0.45 * len(fits) + 1.6))
    fig.subplots_adjust(left=0.33, right=0.97, top=1 - 0.5 / (0.45 * len(fits) + 1.6), bottom=0.7 / (0.45 * len(fits) + 1.6))
    ax = fig.add_subplot(1, 1, 1)
    labels = [f.candidate.label for f in fits][::-1]
    scores = [f.score for f in fits][::-1]
    colors = ["tab:green" if f is diagnosis.winner else "tab:blue" for f in fits][::-1]
    ax.barh(labels, scores, color=colors)
    nominal = float(np.sqrt(np.mean(np.square(list(diagnosis.heldout_nominal.values())))))
    ax.axvline(nominal, color="tab:red", ls="--", lw=1, label=f"nominal model ({nominal:.3g})")
    ax.axvline(1.0, color="k", ls=":", lw=1, label="noise level")
    ax.set_xscale("log")
    ax.set_xlabel("held-out RMS residual / noise_std (data the fit did not see)")
    ax.set_title(f"candidates ranked; verdict: {diagnosis.verdict}", fontsize=10)
    ax.legend(fontsize=8, loc="lower right")
    return fig


def winner_figure(nominal_ch, final_ch, time: np.ndarray, label: str, t_split: float) -> Figure:
    """The residual of one channel before and after the winning effect."""
    fig = Figure(figsize=(8.5, 3.8))
    fig.subplots_adjust(left=0.1, right=0.97, top=0.91, bottom=0.13)
    ax = fig.add_subplot(1, 1, 1)
    ax.plot(time, nominal_ch.residual, color="tab:red", lw=0.6, alpha=0.8,
            label=f"nominal ({nominal_ch.error_noise:.3g} x noise)")
    ax.plot(time, final_ch.residual, color="tab:green", lw=0.6, label=f"with {label} ({final_ch.error_noise:.3g} x noise)")
    ax.axhspan(-nominal_ch.noise_std, nominal_ch.noise_std, color="0.8", alpha=0.7, label="±noise std")
    ax.axvline(t_split, color="k", ls="--", lw=1, label="fit | held out")
    ax.set_xlabel("time [s]")
    ax.set_ylabel(f"residual [{nominal_ch.unit}]")
    ax.set_title(f"{nominal_ch.name}: residual before and after", fontsize=10)
    ax.legend(fontsize=8)
    return fig


# --------------------------------------------------------------------------- Markdown


def _g(x, fmt="{:.3g}") -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return fmt.format(x)


def channel_table(comparison) -> str:
    rows = ["| channel | RMS error / RMS signal | RMS error / noise | noise std | fails in time | fails in frequency | residual white |",
            "|---|---|---|---|---|---|---|"]
    for c in comparison.channels.values():
        times = ", ".join(f"{i.t_start:.2f}–{i.t_end:.2f} s" for i in c.failing[:3]) or "nowhere"
        if len(c.failing) > 3:
            times += f" (+{len(c.failing) - 3})"
        bands = ", ".join(f"{b.f_lo:.3g}–{b.f_hi:.3g} Hz ({100 * b.fraction:.0f} %)" for b in c.bands[:3]) or "nowhere"
        white = f"yes (p = {c.ljung_box_p:.2g})" if c.white else f"no (p = {c.ljung_box_p:.2g}, lag-1 corr. {c.lag1:.2f})"
        rows.append(f"| `{c.name}` | {c.error:.3g} | **{c.error_noise:.3g}** | {c.noise_std:.3g} {c.unit} ({c.noise_source}) "
                    f"| {times} | {bands} | {white} |")
    return "\n".join(rows)


def mode_table_markdown(modes: list[dict]) -> str:
    if not modes:
        return "No modes in the excited band could be compared."
    replay = "replay_frequency_hz" in modes[0]
    head = "| mode | model f [Hz] | model ζ | data f [Hz] | data ζ | identified |"
    sep = "|---|---|---|---|---|---|"
    if replay:
        head += " same fit on the replay: f [Hz], ζ |"
        sep += "---|"
    rows = [head, sep]
    for r in modes:
        line = (f"| {r['mode']} | {r['model_frequency_hz']:.4g} | {r['model_damping_ratio']:.3g} | "
                f"{r['data_frequency_hz']:.4g} ± {r['data_frequency_std']:.2g} | {r['data_damping_ratio']:.3g} ± "
                f"{r['data_damping_std']:.2g} | {'yes' if r['identified'] else 'no'} |")
        if replay:
            line += f" {r['replay_frequency_hz']:.4g}, {r['replay_damping_ratio']:.3g} |"
        rows.append(line)
    return "\n".join(rows)


def replay_text(comparison) -> str:
    method = comparison.replay_method
    if comparison.large_motion and comparison.large_motion["model_choice"]["kind"] == "nonlinear":
        return _large_motion_replay_text(comparison)
    lines = [f"- model: {comparison.large_motion['model_choice']['reason']}"] if comparison.large_motion else []
    lines += [f"- discretization: {method.get('discretization', '-')}, input hold `{method.get('input_hold', '-')}` "
             f"(as the measurement file says), {method.get('elements', '-')} beam elements, {method.get('states', '-')} states"]
    if method.get("nonlinear"):
        lines.append(f"- nonlinear forces: {method['nonlinear']} (at most {method.get('max_substeps')} sub-steps per sample)")
    if comparison.convergence is not None:
        lines.append(f"- convergence check: {comparison.convergence.describe()}. The check replays the same "
                     "measurement on the doubled mesh (and, for nonlinear models, with twice the sub-steps and a "
                     "quarter of the step-doubling tolerance) and reports the RMS difference of each output in units "
                     "of its noise_std; a linear model has no time-step error (exact discretization).")
    if comparison.skipped:
        lines.append(f"- measured outputs without a model channel (not compared): {', '.join(comparison.skipped)}")
    return "\n".join(lines)


def _large_motion_replay_text(comparison) -> str:
    """The replay section of a two-link record replayed by the nonlinear arm (``flexsim.judge.large_motion``)."""
    from flexsim.judge.large_motion import lines_of

    method = comparison.replay_method
    data = comparison.large_motion
    lines = [f"- model: {line}" for line in lines_of(data)[:1]]
    lines += [f"- initial state: {line}" for line in lines_of(data)[1:]]
    if method.get("elements") is not None and "model" in method:
        lines.append(f"- discretization: {method['model']}; {method.get('elements')} Hermite elements and "
                     f"{method.get('modes')} component modes per link, {method.get('integrator', '-')} "
                     f"(order {method.get('order', '-')}) at step {method.get('step', float('nan')):g} s, input hold "
                     f"`{method.get('input_hold', '-')}` (as the measurement file says)")
    if comparison.convergence is not None:
        lines.append(f"- convergence check: {comparison.convergence.describe()}. The check replays the same "
                     "measurement on the doubled mesh (with twice the modes) and with half the step, and reports "
                     "the RMS difference of each output in units of its noise_std.")
    if comparison.skipped:
        lines.append(f"- measured outputs without a model channel (not compared): {', '.join(comparison.skipped)}")
    return "\n".join(lines)


def _history_section(entries: list[dict] | None, archive: str | None) -> str:
    if not entries:
        return ""
    return ("\n## History of this measurement\n\n"
            f"Every model version compared with this measurement (archive `{archive}`):\n\n"
            f"{history.markdown(entries)}\n\n![error against model version](history.png)\n")


def compare_markdown(comparison, figures: dict[str, dict], entries=None, archive=None, title=None) -> str:
    """The summary of a comparison (Markdown)."""
    meas = Path(comparison.measurement_path).name if comparison.measurement_path else "measurement"
    lines = [f"# {title or f'Model `{comparison.model_name}` against measurement `{meas}`'}", ""]
    lines.append(f"**Verdict:** {comparison.verdict()}.")
    lines.append("")
    effects = ", ".join(f"`{e['name']}` ({', '.join(f'{k} = {v:.4g}' for k, v in e.get('parameters', {}).items())})"
                        for e in comparison.effects) or "none"
    lines += [f"- model: `{comparison.model_path or comparison.model_name}`; effects: {effects}",
              f"- measurement: `{comparison.measurement_path}` ({comparison.time.size} samples, "
              f"{comparison.time[0]:.4g}–{comparison.time[-1]:.4g} s)",
              f"- mean RMS error over output channels: {comparison.error:.3g} of the signal RMS, "
              f"{comparison.error_noise:.3g} x noise", ""]
    lines += ["## Error per channel", "",
              "RMS of the residual (measured − model) relative to the channel's RMS and to its sensor noise "
              "(1 = the noise floor; a model that is right scores about 1). A time window fails when its residual "
              "exceeds what white noise of that std explains (p = 0.999 over the record); a frequency band fails "
              "when the residual's spectrum exceeds the noise floor likewise; whiteness is the Ljung-Box test of 20 lags.",
              "", channel_table(comparison), ""]
    for name, figs in figures.items():
        lines.append(f"### `{name}`")
        lines.append("")
        lines.append(comparison.channels[name].describe() + ".")
        lines.append("")
        lines.append(f"![{name}: measured, model, residual]({figs['overlay']})")
        lines.append(f"![{name}: residual spectrum]({figs['spectrum']})")
        lines.append("")
    lines += ["## Natural frequencies and damping ratios", "",
              "Model: eigenvalues of the replayed model. Data: output-error fit of a modal model (each mode a "
              "second-order system driven by the measured input; standard uncertainties from the fit). Modes whose "
              "uncertainty is large (heavily damped, weakly excited) are marked not identified.", "",
              mode_table_markdown(comparison.modes), ""]
    if comparison.modes:
        lines += ["![modes](modes.png)", ""]
    lines += ["![frequency responses](frf.png)", ""]
    lines += ["## How the replay was computed and checked", "", replay_text(comparison), ""]
    lines.append(_history_section(entries, archive))
    lines += ["", f"---\nWritten by flexsim {__version__}. All numbers: `comparison.json`."]
    return "\n".join(lines)


def write_compare_figures(comparison, measurement, directory: Path) -> dict[str, dict]:
    directory.mkdir(parents=True, exist_ok=True)
    fs = 1.0 / float(np.median(np.diff(comparison.time)))
    figures = {}
    for name, ch in comparison.channels.items():
        figures[name] = {
            "overlay": _defer(directory / f"overlay_{name}.png", overlay_figure, comparison.time, ch),
            "spectrum": _defer(directory / f"spectrum_{name}.png", spectrum_figure, ch, fs),
        }
    _defer(directory / "frf.png", frf_figure, comparison, measurement)
    if comparison.modes:
        _defer(directory / "modes.png", modes_figure, comparison.modes)
    return figures


def write_compare_report(comparison, measurement, directory: str | os.PathLike, entries=None,
                         archive: str | None = None) -> Path:
    """Write a compare report directory; return the path of ``summary.md``."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    figures = write_compare_figures(comparison, measurement, directory)
    if entries:
        _defer(directory / "history.png", history_figure, entries)
    _draw_pending()
    write_json(comparison.to_dict(), directory / "comparison.json")
    path = directory / "summary.md"
    path.write_text(compare_markdown(comparison, figures, entries, archive), encoding="utf-8")
    return path


def _params_text(fit) -> str:
    parts = []
    for p in fit.candidate.effect.parameters:
        if p.name in fit.parameters:
            unit = "" if p.unit in ("1", "") else f" {p.unit}"
            parts.append(f"{p.name} = {fit.parameters[p.name]:.4g} ± {fit.uncertainty.get(p.name, float('nan')):.2g}{unit}")
    for name, (value, unc) in fit.nuisance.items():
        parts.append(f"{name} = {value:.3g} ± {unc:.2g} (refined option)")
    return "; ".join(parts)


def diagnose_markdown(diagnosis, entries=None, archive=None, applied_path: str | None = None) -> str:
    """The summary of a diagnosis (Markdown)."""
    nom = diagnosis.nominal
    meas = Path(nom.measurement_path).name if nom.measurement_path else "measurement"
    lines = [f"# Diagnosis of model `{diagnosis.model_name}` against measurement `{meas}`", "",
             f"## Verdict: `{diagnosis.verdict}`", "", diagnosis.description + ".", "",
             f"*Rule:* {criteria_text()}.", ""]
    lines += ["## How the candidates were judged", "",
              f"Each candidate effect was fitted (weighted least squares in log-parameters, within its bounds) on "
              f"t ≤ {diagnosis.split_time:.3g} s and judged on t > {diagnosis.split_time:.3g} s, data the fit did not see "
              f"(the split halves the nominal model's excess residual energy). The replay starts at the recorded initial "
              f"state in both cases; {diagnosis.elements} beam elements. The best candidates were then fitted again on "
              f"the whole record: their parameters, uncertainties (1 standard deviation, from the Jacobian, scaled by the "
              f"residual variance and correlation time) and errors after are those of that fit. Wall time "
              f"{diagnosis.seconds:.1f} s.", ""]
    lines += ["| rank | effect | fitted parameters | held-out error [x noise] | excess removed | error before → after |",
              "|---|---|---|---|---|---|"]
    for k, fit in enumerate(diagnosis.ranking, start=1):
        if fit.failure:
            lines.append(f"| {k} | {fit.candidate.label} | could not be fitted: {fit.failure} | - | - | - |")
            continue
        mark = " **(verdict)**" if fit is diagnosis.winner else ""
        lines.append(f"| {k} | `{fit.candidate.label}`{mark} | {_params_text(fit)}{'' if fit.refit else ' (fit segment only)'} | "
                     f"{fit.score:.3g} | {100 * fit.removed:.0f} % | {diagnosis.error_before:.3g} → {fit.error_after:.3g} |")
    nominal_score = float(np.sqrt(np.mean(np.square(list(diagnosis.heldout_nominal.values())))))
    lines += ["", f"Nominal held-out error: {nominal_score:.3g} x noise "
              f"({', '.join(f'{c} {v:.3g}' for c, v in diagnosis.heldout_nominal.items())}). Errors before/after: RMS "
              "residual / RMS signal, mean over output channels, whole record.", "", "![ranking](ranking.png)", ""]
    sel = diagnosis.selection
    if sel is not None and len(sel.steps) > 1:
        lines += ["## The search for several effects", "",
                  "Forward selection on the held-out error, joint refits, backward checks (docs/diagnose.md).", "",
                  "| step | set | held-out error [x noise] | excess removed |", "|---|---|---|---|"]
        for st in sel.steps:
            lines.append(f"| {st.action} | {' + '.join(st.effects)} | {st.score:.3g} | {100 * st.removed:.0f} % |")
        lines.append("")
        if len(sel.fits) > 1:
            lines += ["Joint fit of the set on the whole record: "
                      + "; ".join(f"`{f.candidate.label}` {_params_text(f)}" for f in sel.fits) + ".", ""]
    if sel is not None and sel.notes:
        lines += ["Identifiability: " + "; ".join(sel.notes) + ".", ""]
    lines += ["## Evidence", ""]
    for fit in diagnosis.ranking[:5]:
        lines.append(f"- **{fit.candidate.label}**: {fit.evidence}.")
    lines.append("")
    if diagnosis.final is not None and diagnosis.winner is not None:
        label = " + ".join(f.candidate.label for f in diagnosis.effects) or diagnosis.winner.candidate.label
        lines += [f"## With `{label}` applied", "", f"{diagnosis.final.verdict()}.", "",
                  channel_table(diagnosis.final), ""]
        for name in diagnosis.final.channels:
            lines.append(f"![{name} before and after](winner_{name}.png)")
        lines += ["", f"Mode table with the effect (model eigenvalues beside the data):", "",
                  mode_table_markdown(diagnosis.final.modes), "",
                  f"Full comparison figures: `applied/` (overlays, spectra, modes). {replay_text(diagnosis.final)}", ""]
        if applied_path:
            lines += [f"The model with the effect was written to `{applied_path}`; "
                      f"`flexsim compare {applied_path} {nom.measurement_path}` shows its error.", ""]
    lines += ["## The nominal model's residual", "", nom.verdict() + ".", "", channel_table(nom), "",
              "Figures: `nominal/` (overlays, spectra, frequency responses, modes).", "",
              "Modes of the nominal model beside the data:", "", mode_table_markdown(nom.modes), ""]
    if diagnosis.skipped:
        lines += ["Not tried: " + "; ".join(diagnosis.skipped) + ".", ""]
    lines.append(_history_section(entries, archive))
    lines += ["", f"---\nWritten by flexsim {__version__}. All numbers: `diagnosis.json`."]
    return "\n".join(lines)


def write_diagnose_report(diagnosis, measurement, directory: str | os.PathLike, entries=None, archive=None,
                          applied_path: str | None = None) -> Path:
    """Write a diagnose report directory; return the path of ``summary.md``."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    _defer(directory / "ranking.png", ranking_figure, diagnosis)
    write_compare_figures(diagnosis.nominal, measurement, directory / "nominal")
    if diagnosis.final is not None and diagnosis.winner is not None:
        write_compare_figures(diagnosis.final, measurement, directory / "applied")
        for name, ch in diagnosis.final.channels.items():
            _defer(directory / f"winner_{name}.png", winner_figure, diagnosis.nominal.channels[name], ch,
                   diagnosis.final.time, diagnosis.winner.candidate.label, diagnosis.split_time)
    if entries:
        _defer(directory / "history.png", history_figure, entries)
    _draw_pending()
    data = diagnosis.to_dict()
    data["details"]["nominal_comparison"] = diagnosis.nominal.to_dict()
    if diagnosis.final is not None:
        data["details"]["applied_comparison"] = diagnosis.final.to_dict()
    if applied_path:
        data["details"]["applied_model_file"] = applied_path
    write_json(data, directory / "diagnosis.json")
    path = directory / "summary.md"
    path.write_text(diagnose_markdown(diagnosis, entries, archive, applied_path), encoding="utf-8")
    return path
