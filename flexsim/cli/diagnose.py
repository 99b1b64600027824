"""``flexsim diagnose MODEL MEASUREMENT``: find the missing effect, fit it, and (``--apply``) add it to the model."""

from __future__ import annotations

from pathlib import Path

from flexsim.cli.common import StageProgress, add_jobs_option, jobs_of, print_json
from flexsim.cli.compare import add_two_link_options, load_inputs, record_history, two_link_options
from flexsim.errors import FlexsimError, did_you_mean
from flexsim.files import applied, modelfile
from flexsim.model.effects import EFFECTS


def add_parser(sub) -> None:
    p = sub.add_parser(
        "diagnose",
        help="fit every candidate effect, judge it on held-out data, rank them; --apply writes the model with the winner",
        description="For each candidate effect, fit its parameters on one time segment of the measurement and judge "
                    "it on the other; rank by the error it removes. Verdict: the effect, 'none' (the model already "
                    "matches to the noise) or 'unexplained'.",
    )
    p.add_argument("model", help="model file (TOML), e.g. models/liu2016.toml")
    p.add_argument("measurement", help="measurement file (.h5 or .csv)")
    p.add_argument("-o", "--output", metavar="REPORT_DIR", help="write a report directory (summary.md, figures, diagnosis.json)")
    p.add_argument("--json", action="store_true",
                   help='print {"verdict": ..., "ranking": [{"effect", "parameters", "uncertainty", "error_before", '
                        '"error_after", "evidence"}, ...], "effects": [{"effect", "parameters", "uncertainty"}, ...], '
                        '"correlation": {...}, "alternatives": [{"effects", "parameters", "score"}, ...]}')
    p.add_argument("--apply", nargs="?", const="", default=None, metavar="NEW_MODEL",
                   help="write the model with the chosen effects and their fitted parameters to NEW_MODEL "
                        "(default: <model>+<effect>[+<effect>...].toml beside the model file)")
    p.add_argument("--effects", action="append", metavar="FILE", default=[],
                   help="Python file of user effects, added to the candidates (repeatable)")
    p.add_argument("--candidates", metavar="NAMES",
                   help="comma-separated effect names to try (default: every registered effect)")
    p.add_argument("--elements", type=int, help="beam elements to start from (default: the model file's mesh)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override a model parameter before diagnosing, e.g. link.EI=3.0 (as flexsim run --set)")
    p.add_argument("--no-refine", action="store_true", help="do not refine the mesh to convergence")
    p.add_argument("--no-modes", action="store_true", help="skip the identification of natural frequencies")
    add_jobs_option(p, "fitting candidates side by side")
    p.add_argument("--history", metavar="PATH.json",
                   help="comparison history to add the reports to (default: flexsim_history.json beside REPORT_DIR)")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    add_two_link_options(p)
    p.set_defaults(func=run)


def _builder(diagnosis):
    """The build that checks the applied file: the nonlinear two-link arm's when the diagnosis used it."""
    choice = (diagnosis.nominal.large_motion or {}).get("model_choice", {})
    if choice.get("kind") != "nonlinear":
        return None
    from flexsim.judge.large_motion import nonlinear_model

    return nonlinear_model


def run(args) -> int:
    # lazy, as in flexsim.cli.compare: scipy.signal and scipy.stats are needed by compare and diagnose only
    from flexsim.judge.diagnose import applied_model_text, diagnose
    from flexsim.plots.report import write_diagnose_report

    progress = StageProgress(enabled=not args.quiet)
    spec, meas = load_inputs(args)
    names = None
    if args.candidates:
        names = [n.strip() for n in args.candidates.split(",") if n.strip()]
        unknown = [n for n in names if n not in EFFECTS]
        if unknown:
            raise FlexsimError(f"--candidates: unknown effect {unknown[0]!r}{did_you_mean(unknown[0], EFFECTS)}; "
                               f"known: {', '.join(sorted(EFFECTS))}")
    diagnosis = diagnose(spec, meas, names=names, refine=not args.no_refine, modes=not args.no_modes,
                         progress=progress, workers=jobs_of(args), **two_link_options(args))
    applied_path = None
    if args.apply is not None:
        if diagnosis.winner is None:
            progress(f"--apply: nothing written (verdict {diagnosis.verdict!r})")
        else:
            chosen = diagnosis.effects
            target = Path(args.apply) if args.apply else applied.default_path(
                args.model, "+".join(f.candidate.name.replace(":", "_") for f in chosen))
            text = applied_model_text(spec, chosen, args.measurement, name=target.stem, target=target)
            applied.write_model_text(text, target, build=_builder(diagnosis))
            applied_path = str(target)
            progress(f"wrote {target}: {spec.name} with {' + '.join(f.candidate.label for f in chosen)}")
    if args.output:
        out = Path(args.output)
        entries, archive = record_history(diagnosis.nominal, spec, args.measurement, out, "diagnose", args.history)
        if applied_path and diagnosis.final is not None:
            applied_spec = modelfile.load(applied_path)
            diagnosis.final.model_name = applied_spec.name
            diagnosis.final.model_path = applied_path
            entries, archive = record_history(diagnosis.final, applied_spec, args.measurement, out, "diagnose --apply",
                                              args.history)
        path = write_diagnose_report(diagnosis, meas, out, entries, str(archive), applied_path)
        progress(f"report: {path}")
    if args.json:
        print_json(diagnosis.to_json())
        return 0
    print(f"verdict: {diagnosis.verdict}")
    print(f"  {diagnosis.description}")
    print(f"  error before (mean RMS error / RMS signal): {diagnosis.error_before:.4g}")
    print("  ranking (held-out error in noise units; parameters fitted on the whole record for the best):")
    for k, fit in enumerate(diagnosis.ranking, start=1):
        if fit.failure:
            print(f"  {k:2d}. {fit.candidate.label}: could not be fitted ({fit.failure})")
            continue
        params = ", ".join(f"{n} = {v:.4g} ± {fit.uncertainty.get(n, float('nan')):.2g}" for n, v in fit.parameters.items())
        print(f"  {k:2d}. {fit.candidate.label:34s} {params:38s} held-out {fit.score:9.3g}  "
              f"removed {100 * fit.removed:5.1f} %  error after {fit.error_after:.4g}")
    if len(diagnosis.effects) > 1:
        print("  chosen set (joint fit on the whole record), in the order chosen:")
        for fit in diagnosis.effects:
            params = ", ".join(f"{n} = {v:.4g} ± {fit.uncertainty.get(n, float('nan')):.2g}"
                               for n, v in fit.parameters.items())
            print(f"      {fit.candidate.label:34s} {params}")
    if diagnosis.selection is not None and len(diagnosis.selection.steps) > 1:
        print("  search (held-out error in noise units after each step):")
        for step in diagnosis.selection.steps:
            print(f"      {step.action:40s} {step.score:9.3g}")
    if applied_path:
        print(f"model with the effect: {applied_path}")
    if args.output:
        print(f"report: {Path(args.output) / 'summary.md'}")
        print(f"history: {archive}")
    return 0
