"""``flexsim compare MODEL MEASUREMENT``: replay the measured inputs through the model and set outputs side by side."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from flexsim.cli.common import StageProgress, parse_assignments, print_json
from flexsim.errors import FlexsimError
from flexsim.files import history, measurement, modelfile
from flexsim.files.measurement.data import check_comparable
from flexsim.files.output import check_output_directory
from flexsim.files.kinds import KINDS, file_kind
from flexsim.model.effects import load_user_effects


def add_parser(sub) -> None:
    p = sub.add_parser(
        "compare",
        help="replay a measurement's inputs through a model; error per channel, where in time and frequency it fails",
        description="Replay the measured inputs (with the file's input hold, from its initial state) through the "
                    "model on a converged mesh and compare every output with its measured twin.",
    )
    p.add_argument("model", help="model file (TOML), e.g. models/liu2016.toml")
    p.add_argument("measurement", help="measurement file (.h5 or .csv, shared/formats/measurement.md)")
    p.add_argument("-o", "--output", metavar="REPORT_DIR",
                   help="write a report directory (summary.md, figures, comparison.json); the comparison history "
                        "is kept beside it in flexsim_history.json")
    p.add_argument("--history", metavar="PATH.json",
                   help="comparison history to add this report to (default: flexsim_history.json beside REPORT_DIR)")
    p.add_argument("--json", action="store_true", help="print the comparison as JSON")
    p.add_argument("--effects", action="append", metavar="FILE", default=[],
                   help="Python file of user effects to load (repeatable)")
    p.add_argument("--elements", type=int, help="beam elements to start from (default: the model file's mesh)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override a model parameter before comparing, e.g. link.EI=3.0 (as flexsim run --set)")
    p.add_argument("--no-refine", action="store_true",
                   help="do not refine the mesh to convergence (only report the check against the doubled mesh)")
    p.add_argument("--no-modes", action="store_true", help="skip the identification of natural frequencies")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    add_two_link_options(p)
    p.set_defaults(func=run)


def add_two_link_options(p) -> None:
    """The two-link options of compare and diagnose (docs/diagnose.md, "Two-link arm at large motion")."""
    p.add_argument("--two-link-model", choices=("auto", "linear", "nonlinear"), default="auto",
                   help="two-link records: replay by the model linearized about the measured configuration or by "
                        "the nonlinear arm at large motion; auto (default) chooses from the joint excursion")
    p.add_argument("--initial-angles", metavar="THETA1,THETA2",
                   help="two-link records, nonlinear model: the joint angles at t = 0 [rad] when known exactly "
                        "(default: as stated in the file's description, else estimated from the record)")


def two_link_options(args) -> dict:
    """Keywords of compare_spec and diagnose from the two-link options (FlexsimError on a malformed value)."""
    angles = None
    text = getattr(args, "initial_angles", None)
    if text:
        try:
            angles = tuple(float(v) for v in text.split(","))
        except ValueError:
            angles = ()
        if len(angles) != 2:
            raise FlexsimError(f"--initial-angles {text!r}: give two angles in rad, e.g. --initial-angles 0,0.5")
    return {"two_link_model": getattr(args, "two_link_model", "auto") or "auto", "initial_angles": angles}


def load_inputs(args):
    """Model spec and measurement of the command line (user effect files loaded first)."""
    if getattr(args, "output", None):
        check_output_directory(args.output)  # before the work, not after it
    if getattr(args, "history", None):
        history.check_archive_path(args.history, getattr(args, "output", None))
    for file in args.effects:
        load_user_effects(file)
    spec = modelfile.load(args.model)
    if getattr(args, "set", None):
        if getattr(args, "apply", None) is not None:
            raise FlexsimError("--apply with --set: the applied model would lose the override; write it into the "
                               "model file first")
        overrides = parse_assignments(args.set)
        # the overrides enter the text, so the history counts the overridden model as a version of its own
        spec = replace(spec.with_overrides(overrides),
                       text=spec.text + "".join(f"\n# --set {k}={v!r}" for k, v in overrides.items()))
    if getattr(args, "elements", None) is not None:
        if args.elements < 1:
            raise FlexsimError(f"--elements must be >= 1; got {args.elements}")
        spec = spec.with_overrides({"mesh.elements": args.elements})
    kind = file_kind(args.measurement)
    if kind not in ("measurement", "unknown"):  # an unknown file gets the reader's own fault
        hint = {"archive": "; write it as one first: flexsim export ARCHIVE -o run.h5"}.get(kind, "")
        raise FlexsimError(f"{args.measurement}: is {KINDS[kind]}, not a measurement file (HDF5 or CSV, "
                           f"shared/formats/measurement.md){hint}")
    meas = measurement.read(args.measurement)
    check_comparable(meas, str(args.measurement))
    return spec, meas


def text_summary(comparison) -> str:
    lines = [f"model {comparison.model_name} against {comparison.measurement_path}:", f"  {comparison.verdict()}"]
    for c in comparison.channels.values():
        lines.append(f"  {c.describe()}")
    if comparison.modes:
        lines.append("  modes (model f [Hz], zeta | data f [Hz], zeta):")
        for r in comparison.modes:
            flag = "" if r["identified"] else "  (poorly identified)"
            lines.append(f"    {r['mode']}: {r['model_frequency_hz']:9.4g} {r['model_damping_ratio']:7.3g} | "
                         f"{r['data_frequency_hz']:9.4g} {r['data_damping_ratio']:7.3g}{flag}")
    if comparison.convergence is not None:
        lines.append(f"  {comparison.convergence.describe()}")
    if comparison.large_motion:
        from flexsim.judge.large_motion import lines_of

        lines.extend(f"  {line}" for line in lines_of(comparison.large_motion))
    if comparison.skipped:
        lines.append(f"  not compared (no model channel): {', '.join(comparison.skipped)}")
    return "\n".join(lines)


def record_history(comparison, spec, measurement_path: str, report_dir: Path, command: str, archive=None):
    """Add the comparison to the archive (``--history``, default beside the report); return (entries, archive path)."""
    archive = history.archive_path(report_dir, archive)
    entry = history.entry_of(comparison, spec.text, command, str(report_dir))
    entries = history.record(archive, measurement_path, entry)
    return entries, archive


def run(args) -> int:
    # lazy: the judge and the report pull in scipy.signal and scipy.stats (about half the start-up time of
    # the command line); only compare and diagnose need them, so the other commands start without them
    from flexsim.judge.compare import compare_spec
    from flexsim.plots.report import write_compare_report

    progress = StageProgress(enabled=not args.quiet)
    spec, meas = load_inputs(args)
    comparison, _ = compare_spec(spec, meas, refine=not args.no_refine, modes=not args.no_modes, progress=progress,
                                 **two_link_options(args))
    if args.output:
        out = Path(args.output)
        entries, archive = record_history(comparison, spec, args.measurement, out, "compare", args.history)
        path = write_compare_report(comparison, meas, out, entries, str(archive))
        progress(f"report: {path}; history: {archive} ({len(entries)} model versions)")
    if args.json:
        print_json(comparison.to_dict())
    else:
        print(text_summary(comparison))
        if args.output:
            print(f"report: {Path(args.output) / 'summary.md'}")
            print(f"history: {archive} ({len(entries)} model versions of this measurement, told apart by content)")
    return 0
