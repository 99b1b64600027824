"""``flexsim converge MODEL|SCENARIO``: refinement study against the exact solution, or against the finest mesh.

For a model file with an exact solution (the constrained arm without
effects): eigenfrequencies as the mesh is refined, and the open-loop response
to a smooth torque as the step is halved. For any other model (the two-link
arm, a model with effects): the eigenfrequencies against those of the finest
mesh (:mod:`flexsim.studies.refinement`), which needs no exact solution. For a
scenario of the Liu force-control loop: the closed-loop response and poles as
elements and step are refined together; for any other scenario, the mesh
study of its model.

``--model nonlinear`` (two-link arm; implied by a scenario with ``solver.model = "nonlinear"`` on the custom
backend): the nonlinear arm at large motion (:mod:`flexsim.simulate.two_link_run`) refined in its mesh, its
mode count and its step, each against the finest level, with observed orders
(:func:`flexsim.studies.refinement.nonlinear_self_study`), on the open-loop 90° slew (a model file) or the
scenario's closed loop; and the energy balance of the free undamped arm
(:func:`flexsim.studies.refinement.free_arm_energy`).
"""

from __future__ import annotations

import sys
import time

from flexsim.cli.common import Progress, parse_assignments, print_json
from flexsim.errors import FlexsimError
from flexsim.files import modelfile, scenario
from flexsim.files.targets import is_scenario
from flexsim.model.arms import ARMS
from flexsim.simulate import runner, two_link_run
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
    p.add_argument("--model", choices=("linearized", "nonlinear"),
                   help="two-link arm: the linearized frequency study (default for a model file) or the nonlinear "
                        "arm's time study (default for a scenario with solver.model = \"nonlinear\" on the custom backend)")
    p.add_argument("--modes", metavar="M1,M2,...", help="nonlinear study: mode counts per link (default 6,8,10,12,14)")
    p.add_argument("--dt", type=float, help="nonlinear study: coarsest step [s] (default 1e-3 for a model file, the "
                                            "scenario's solver.dt); the step study halves it twice")
    p.add_argument("--t-end", type=float, help="nonlinear study: length of each run [s] (default 1 s of the slew "
                                               "for a model file, the scenario's solver.t_end)")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run)


def _levels(text: str | None, option: str = "--elements", example: str = "2,4,8,16") -> tuple[int, ...] | None:
    if text is None:
        return None
    try:
        levels = tuple(int(v) for v in text.split(","))
    except ValueError:
        raise FlexsimError(f"{option} {text!r}: expected increasing integers, e.g. {option} {example}") from None
    if len(levels) < 2 or levels[0] < 1 or any(b <= a for a, b in zip(levels, levels[1:])):
        raise FlexsimError(f"{option} {text!r}: expected at least two increasing counts >= 1, e.g. {example}")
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
        if args.model == "nonlinear":
            overrides = {"solver.backend": "custom", "solver.model": "nonlinear", **overrides}
        sc = scenario.load(args.file, overrides)
        if args.model != "linearized" and two_link_run.nonlinear_model(sc.solver, sc.model.arm, sc.path or sc.name):
            return run_nonlinear(args, sc.model, levels, runner.resolve(sc))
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
    if args.model == "nonlinear":
        if spec.arm != "two_link":
            raise FlexsimError(f"--model nonlinear: the nonlinear model is the two-link arm's; {spec.path or spec.name} "
                               f"is a {spec.arm} arm")
        if spec.effects:
            raise FlexsimError(f"--model nonlinear: effects {[e.get('name') for e in spec.effects]} of "
                               f"{spec.path or spec.name} are not modelled by the nonlinear two-link arm")
        return run_nonlinear(args, spec, levels, None)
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


def run_nonlinear(args, spec, levels, resolved) -> int:
    """Mesh, mode-count and step study of the nonlinear two-link arm against its finest levels, and its energy."""
    modes = _levels(args.modes, "--modes", "6,8,10,12") or refinement.NONLINEAR_MODES
    elements = levels or refinement.NONLINEAR_ELEMENTS
    if resolved is None:
        dt, t_end = args.dt or 1e-3, args.t_end or 1.0
        run = refinement.slew_run(dict(spec.params), t_end=t_end)
        what = f"open-loop 90-degree slew (flexsim.simulate.slew), {t_end:g} s"
    else:
        dt, t_end = args.dt or resolved.dt, args.t_end or resolved.t_end
        run = refinement.scenario_run(resolved, t_end=t_end)
        name = resolved.controller.name if resolved.controller is not None else "open loop"
        what = (f"scenario {resolved.provenance.get('name')} ({name}, controller coupling "
                f"{resolved.backend_options.coupling}), {t_end:g} s")
    modes_elements = max(elements[-2] if len(elements) > 2 else elements[-1], (modes[-1] + 1) // 2)
    _stage(args, f"nonlinear study of {spec.name}: {what}; {len(elements) + len(modes) + 3} runs")
    progress = Progress(enabled=not args.quiet)
    try:
        study = refinement.nonlinear_self_study(run, dt, elements=elements, modes=modes, modes_elements=modes_elements,
                                                progress=progress)
    except ValueError as exc:
        raise FlexsimError(f"converge --model nonlinear: {exc}") from None
    finally:
        progress.close()
    _stage(args, "energy of the free undamped arm")
    energy = refinement.free_arm_energy(dict(spec.params))
    _stage(args, "done")
    study["input"] = what
    if args.json:
        print_json({"nonlinear_study": study, "energy_study": energy})
        return 0
    channels = study["channels"]
    print(f"Nonlinear two-link study of {spec.name} ({what}), each level against the finest: "
          "max over time of |y - y_finest|")
    headers = {"mesh": ("elements", f"{study['mesh']['modes']} modes, dt = {study['mesh']['dt']:g} s"),
               "modes": ("modes", f"{study['modes']['elements']} elements, dt = {study['modes']['dt']:g} s"),
               "step": ("dt", f"{study['step']['elements']} elements, {study['step']['modes']} modes")}
    for part, (key, setting) in headers.items():
        part_study = study[part]
        print(f"  {part} ({setting}):")
        print(f"    {key:>9}  " + "  ".join(f"{n:>13}" for n in channels))
        last = len(part_study[key]) - 1
        for k, value in enumerate(part_study[key]):
            label = f"{value:9.3e}" if key == "dt" else f"{value:9d}"
            cells = [part_study["max_difference"][n][k] for n in channels]
            text = "  ".join(f"{'(reference)' if k == last else '-':>13}" if c is None else f"{c:13.3e}" for c in cells)
            flag = "" if part_study["success"][k] else f"  FAILED: {part_study['messages'][k]}"
            print(f"    {label}  {text}{flag}")
        print("    observed order: " + "; ".join(
            f"{n} " + ", ".join("-" if o is None else f"{o:.2f}" for o in part_study["observed_order"][n])
            for n in channels))
    print(f"Energy of the free undamped arm ({energy['elements']} elements, {energy['modes']} modes, Newton tolerance "
          f"{energy['tol']:g}; torque pulses for 0.1 s, then 0.4 s free): max |E/E0 - 1|")
    for h, d, f in zip(energy["dt"], energy["relative_drift"], energy["strain_fraction"]):
        print(f"    dt = {h:9.3e} s  " + ("FAILED" if d is None else f"{d:9.2e}  (strain energy up to {f:.0%} of E)"))
    print("    observed order: " + ", ".join("-" if o is None else f"{o:.2f}" for o in energy["observed_order"]))
    return 0
