"""``flexsim converge MODEL|SCENARIO``: refinement study against the exact solution.

For a model file: eigenfrequencies as the mesh is refined, and the open-loop
response to a smooth torque as the step is halved. For a scenario of the
Liu force-control loop: the closed-loop response and poles as elements and
step are refined together.
"""

from __future__ import annotations

from flexsim.cli.common import print_json
from flexsim.files import modelfile, scenario
from flexsim.files.targets import is_scenario
from flexsim.studies import convergence


def add_parser(sub) -> None:
    p = sub.add_parser("converge", help="refinement study (mesh and step) against the exact solution")
    p.add_argument("file", metavar="MODEL|SCENARIO", help="model file (models/liu2016.toml) or scenario file")
    p.add_argument("--integrator", default="newmark", choices=("newmark", "hht_alpha", "exact"),
                   help="time integrator of the step study and the closed-loop study (default newmark)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run)


def _fmt(x, spec="{:9.2e}") -> str:
    return " " * 9 if x is None else spec.format(x)


def run(args) -> int:
    if is_scenario(args.file):
        return run_loop(args)
    spec = modelfile.load(args.file)
    freq = convergence.frequency_study(spec)
    time = convergence.time_study(spec, integrator=args.integrator)
    if args.json:
        print_json({"frequency_study": freq, "time_study": time})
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
    print(f"Time study ({time['input']}, {time['elements']} elements, {label}):")
    print("  dt [s]     " + "  ".join(f"{name:>13}" for name in convergence.TIME_CHANNELS))
    for k, dt in enumerate(time["dt"]):
        print(f"  {dt:9.3e}  " + "  ".join(f"{time['max_error'][n][k]:13.3e}" for n in convergence.TIME_CHANNELS))
    print("  observed order: " + "; ".join(
        f"{n} " + ", ".join(_fmt(o, '{:.2f}').strip() for o in time["observed_order"][n]) for n in convergence.TIME_CHANNELS))
    return 0


def run_loop(args) -> int:
    sc = scenario.load(args.file, {"solver.integrator": args.integrator} if args.integrator != "newmark" else {})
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
