"""``flexsim run SCENARIO``: simulate, print a summary, write the archive."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from flexsim.cli.common import Progress, parse_assignments, print_json
from flexsim.errors import FlexsimError
from flexsim.files import archive, scenario
from flexsim.files.output import OutputLock, check_output
from flexsim.simulate import runner


def add_parser(sub) -> None:
    p = sub.add_parser("run", help="run a scenario file and write its HDF5 archive")
    p.add_argument("scenario", help="scenario file (TOML), e.g. scenarios/liu2016_open_loop.toml")
    p.add_argument("-o", "--output", help="archive path (default results/<scenario name>.h5)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override a scenario key (solver.dt=1e-4) or a model parameter (link.EI=3.0)")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.add_argument("--force", action="store_true", help="replace an existing file at -o that is not a flexsim archive")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=run)


def summary(result) -> str:
    """Final and peak values of each channel, and the wall time."""
    lines = [f"{'channel':<26} {'unit':<6} {'final':>13} {'peak |.|':>13}"]
    for name, values in result.channels.items():
        unit = result.units.get(name, "")
        lines.append(f"{name:<26} {unit:<6} {values[-1]:>13.6g} {np.abs(values).max():>13.6g}")
    lines.append(f"wall time {result.metadata.get('wall_time', float('nan')):.3f} s; "
                 f"{result.metadata.get('stats', {}).get('steps', '?')} steps")
    return "\n".join(lines)


def default_output(name: str) -> Path:
    """``results/<name>.h5``; the scenario's name was checked to hold no path separator."""
    results = Path("results")
    if results.exists() and not results.is_dir():
        raise FlexsimError("results: is a regular file; the default archive goes to results/<name>.h5; give -o")
    results.mkdir(exist_ok=True)
    return results / f"{name}.h5"


def run(args) -> int:
    sc = scenario.load(args.scenario, parse_assignments(args.set))
    out = Path(args.output) if args.output else default_output(sc.name)
    check_output(out, "archive", force=args.force, option="-o" if args.output else "default archive")
    with OutputLock(out):
        progress = Progress(enabled=not args.quiet)
        try:
            result = runner.run(sc, progress=progress)
        finally:
            progress.close()
        try:
            archive.write(result, out, provenance={"command_line": ["flexsim", *sys.argv[1:]]})
        except OSError as exc:
            raise FlexsimError(f"{out}: cannot write the archive: {exc.strerror or exc}") from None
    if args.json:
        print_json({"scenario": sc.name, "success": result.success, "message": result.message, "archive": str(out),
                    "wall_time": result.metadata.get("wall_time"), "steps": result.metadata.get("stats", {}).get("steps"),
                    "channels": {name: {"unit": result.units.get(name, ""), "final": float(v[-1]),
                                        "peak": float(np.abs(v).max())} for name, v in result.channels.items()}})
        return 0 if result.success else 1
    print(f"scenario {sc.name}: {result.message or 'finished'}")
    print(summary(result))
    print(f"archive: {out}")
    return 0 if result.success else 1
