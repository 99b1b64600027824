"""``flexsim converge MODEL``: refinement study against the exact solution."""

from __future__ import annotations

from .. import convergence, modelfile
from .common import print_json


def add_parser(sub) -> None:
    p = sub.add_parser("converge", help="refinement study (mesh and step) against the exact solution")
    p.add_argument("model", help="model file (TOML), e.g. models/liu2016.toml")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run)


def _fmt(x, spec="{:9.2e}") -> str:
    return " " * 9 if x is None else spec.format(x)


def run(args) -> int:
    spec = modelfile.load(args.model)
    freq = convergence.frequency_study(spec)
    time = convergence.time_study(spec)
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
    print(f"Time study ({time['input']}, {time['elements']} elements, Newmark average acceleration):")
    print("  dt [s]     " + "  ".join(f"{name:>13}" for name in convergence.TIME_CHANNELS))
    for k, dt in enumerate(time["dt"]):
        print(f"  {dt:9.3e}  " + "  ".join(f"{time['max_error'][n][k]:13.3e}" for n in convergence.TIME_CHANNELS))
    print("  observed order: " + "; ".join(
        f"{n} " + ", ".join(_fmt(o, '{:.2f}').strip() for o in time["observed_order"][n]) for n in convergence.TIME_CHANNELS))
    return 0
