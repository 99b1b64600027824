"""``flexsim converge MODEL|SCENARIO``: refinement study against the exact solution, or against the finest mesh.

For a model file with an exact solution (the constrained arm without
effects): eigenfrequencies as the mesh is refined, and the open-loop response
to a smooth torque as the step is halved. For any other model (the two-link
arm, a model with effects): the eigenfrequencies against those of the finest
mesh (:mod:`flexsim.studies.refinement`), which needs no exact solution. For a
scenario of the Liu force-control loop: the closed-loop response and poles as
elements and step are refined together; for any other scenario, the mesh
study of its model.
"""

from __future__ import annotations

import sys
import time

from flexsim.cli.common import Progress, parse_assignments, print_json
from flexsim.errors import FlexsimError
from flexsim.files import modelfile, scenario
from flexsim.files.targets import is_scenario
from flexsim.model.arms import ARMS
from flexsim.studies import convergence, refinement
from flexsim.studies.poles import exact_loop_poles


def add_parser(sub) -> None:
    p = sub.add_parser("converge", help="refinement study (mesh and step) against the exact solution")
    p.add_argument("file", metavar="MODEL|SCENARIO", help="model file (models/liu2016.toml) or scenario file")
    p.add_argument("--integrator", default="newmark", choices=("newmark", "hht_alpha", "exact"),
                   help="time integrator of the step study and the closed-loop study (default newmark)")
    p.add_argument("--elements", metavar="N1,N2,...",
                   help="mesh levels of the frequency study, increasing (default 2,4,...,64 against the exact "
                        "solution; 2,4,8,16,32 against the finest mesh)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override a model parameter (link.EI=3.0), or a scenario key for a scenario file")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run)


def _levels(text: str | None) -> tuple[int, ...] | None:
    if text is None:
        return None
    try:
        levels = tuple(int(v) for v in text.split(","))
    except ValueError:
        raise FlexsimError(f"--elements {text!r}: expected increasing integers, e.g. --elements 2,4,8,16") from None
    if len(levels) < 2 or levels[0] < 1 or any(b <= a for a, b in zip(levels, levels[1:])):
        raise FlexsimError(f"--elements {text!r}: expected at least two increasing counts >= 1, e.g. 2,4,8,16")
    return levels


def _stage(args, text: str) -> None:
    """One progress line per stage of the study, with the elapsed time."""
    if not args.quiet:
        print(f"  {text} ({time.perf_counter() - args.start:.1f} s)", file=sys.stderr, flush=True)


def _has_exact(spec) -> bool:
    return hasattr(ARMS[spec.arm], "exact_frequencies") and not spec.effects


def _fmt(x, spec="{:9.2e}") -> str:
    return " " * 9 if x is None else spec.format(x)


def run(args) -> int:
    args.start = time.perf_counter()
    levels = _levels(args.elements)
    overrides = parse_assignments(args.set)
    if is_scenario(args.file):
        if args.integrator != "newmark":
            overrides = {**overrides, "solver.integrator": args.integrator}
        sc = scenario.load(args.file, overrides)
        if exact_loop_poles(sc, 1) is not None:
            if levels is not None:
                raise FlexsimError("--elements: the closed-loop study refines elements and step together on its own "
                                   "levels; give --elements with a model file")
            return run_loop(args, sc)
        _stage(args, f"{sc.name}: no exact closed-loop solution; refining the mesh of its model against the finest")
        return run_self(args, sc.model, levels)
    spec = modelfile.load(args.file)
    if overrides:
        spec = spec.with_overrides(overrides)
    if not _has_exact(spec):
        return run_self(args, spec, levels)
    _stage(args, f"frequency study: {len(levels or convergence.ELEMENT_LEVELS)} meshes")
    freq = convergence.frequency_study(spec, **({"levels": levels} if levels else {}))
    _stage(args, f"time study: {len(convergence.STEP_LEVELS)} steps of the open-loop response")
    time_study = convergence.time_study(spec, integrator=args.integrator)
    _stage(args, "done")
    if args.json:
        print_json({"frequency_study": freq, "time_study": time_study})
        return 0
    print(f"Frequency study: relative error of modes 1-{len(freq['exact_frequencies_hz'])} (exact [Hz]: "
          + ", ".join(f"{f:.4f}" for f in freq["exact_frequencies_hz"]) + ")")
    for n, row in zip(freq["elements"], freq["relative_error"]):
        print(f"  N = {n:3d}  " + " ".join(_fmt(e) for e in row))
    print("  observed order between levels:")
    for k, row in enumerate(freq["observed_order"]):
        print(f"  {freq['elements'][k]:3d}->{freq['elements'][k + 1]:<3d}  " + " ".join(_fmt(o, '{:9.2f}') for o in row))
    label = {"newmark": "Newmark average acceleration", "hht_alpha": "HHT-alpha",
             "exact": "exact stepping of the cubic input interpolation"}[args.integrator]
    print(f"Time study ({time_study['input']}, {time_study['elements']} elements, {label}):")
    print("  dt [s]     " + "  ".join(f"{name:>13}" for name in convergence.TIME_CHANNELS))
    for k, dt in enumerate(time_study["dt"]):
        print(f"  {dt:9.3e}  " + "  ".join(f"{time_study['max_error'][n][k]:13.3e}" for n in convergence.TIME_CHANNELS))
    print("  observed order: " + "; ".join(
        f"{n} " + ", ".join(_fmt(o, '{:.2f}').strip() for o in time_study["observed_order"][n]) for n in convergence.TIME_CHANNELS))
    return 0


def run_self(args, spec, levels) -> int:
    """The frequency study against the finest mesh (no exact solution needed)."""
    levels = levels or refinement.LEVELS
    _stage(args, f"{spec.name} ({spec.arm}{', with effects' if spec.effects else ''}) has no exact solution: "
                 f"frequencies on {len(levels)} meshes against the finest (N = {levels[-1]})")
    progress = Progress(enabled=not args.quiet)
    try:
        study = refinement.frequency_self_study(spec, levels, progress=progress)
    finally:
        progress.close()
    if args.json:
        print_json({"self_refinement_study": study})
        return 0
    print(f"Mesh study of {spec.name} ({spec.arm}) against its finest mesh, N = {levels[-1]} elements per link "
          "(no exact solution): relative difference of modes 1-" + str(len(study["frequencies_hz"][0])))
    print("  reference [Hz]: " + ", ".join("-" if f is None else f"{f:.6g}" for f in study["frequencies_hz"][-1]))
    for n, row in zip(study["elements"][:-1], study["relative_difference"]):
        print(f"  N = {n:3d}  " + " ".join(_fmt(e) for e in row))
    print("  observed order between levels (cubic elements: 4, until the reference's own error is reached):")
    for k, row in enumerate(study["observed_order"]):
        print(f"  {levels[k]:3d}->{levels[k + 1]:<3d}  " + " ".join(_fmt(o, '{:9.2f}') for o in row))
    return 0


def run_loop(args, sc) -> int:
    _stage(args, f"closed-loop study of {sc.name}: {len(convergence.LOOP_LEVELS)} levels")
    study = convergence.loop_study(sc)
    if args.json:
        print_json({"loop_study": study})
        return 0
    print(f"Closed-loop study of {sc.name} against the exact solution (Liu eqs. 46, 52-56):")
    print("  elements  dt [s]     " + "  ".join(f"{n:>21}" for n in convergence.LOOP_CHANNELS) + "  poles (rel.)")
    for k, lvl in enumerate(study["levels"]):
        print(f"  {lvl['elements']:8d}  {lvl['dt']:9.3e}  "
              + "  ".join(f"{study['max_error'][n][k]:21.3e}" for n in convergence.LOOP_CHANNELS)
              + f"  {study['pole_relative_error'][k]:.2e}")
    print("  units: " + ", ".join(f"{n} [{u}]" for n, u in study["units"].items()))
    print(f"  exact overshoot of the contact force: {study['exact_overshoot']:.4e} N")
    return 0
