"""``flexsim sweep TARGET --vary KEYS --values RANGE``: a parameter sweep, its archive and its figure.

TARGET is a model file (modal sweep: frequencies, and J_α for the two-link
arm) or a scenario file (run sweep: final, peak and RMS of every channel).
Damaren (1998), Fig. 2 (J_α against m_t/m_ℓ)::

    flexsim sweep models/damaren1998.toml --vary tip1.mass,tip2.mass --per link1.mass \\
        --values 0.1:100:31:log --set tip1.inertia=0 --set tip2.inertia=0 \\
        --set rotor1.inertia=0 --set rotor2.inertia=0 --basis cantilever --elements 2 --count 4
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from flexsim.cli.common import add_jobs_option, jobs_of, parse_assignments
from flexsim.cli.modes import parse_configuration
from flexsim.cli.run import default_output
from flexsim.errors import FlexsimError, located
from flexsim.files.kinds import KINDS, file_kind
from flexsim.files.output import OutputLock, check_output
from flexsim.files.targets import arm_of
from flexsim.studies import sweep as sweep_mod


def add_parser(sub) -> None:
    p = sub.add_parser("sweep", help="sweep model or scenario parameters over a range; one archive and a figure")
    p.add_argument("target", help="model file (modes at each point) or scenario file (a run at each point)")
    p.add_argument("--vary", required=True, metavar="KEY[,KEY...]",
                   help="key(s) set to each swept value, e.g. tip1.mass,tip2.mass; config.theta2 for the two-link configuration")
    p.add_argument("--values", required=True, metavar="RANGE",
                   help="START:STOP:N (linear), START:STOP:N:log (geometric) or a list a,b,c")
    p.add_argument("--per", default="", metavar="EXPR",
                   help="unit of the values: key = value * EXPR, a product of parameters, numbers, deg, pi, "
                        "e.g. link1.mass or tip1.mass*link1.length^2 (default 1)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override at every point, e.g. tip1.inertia=0")
    p.add_argument("--config", action="append", metavar="KEY=ANGLE", help="two-link configuration of a modal sweep, e.g. theta2=90deg")
    p.add_argument("--basis", choices=("hermite", "cantilever", "linear"), help="two-link link discretization (default hermite)")
    p.add_argument("--elements", type=int, help="elements (or cantilever modes) per link, overrides mesh.elements")
    p.add_argument("--count", type=int, default=4, help="modes per point of a modal sweep (default 4)")
    p.add_argument("--mu", type=float, default=1.0, help="mu of the two-link c_alpha vectors (default 1)")
    p.add_argument("-o", "--output", help="sweep archive (default results/<target stem>-<key>.h5)")
    add_jobs_option(p, "evaluating the points")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="run the points on this Dask scheduler (needs dask.distributed)")
    p.add_argument("--overwrite", action="store_true", help="discard an archive at the output path that holds another sweep")
    p.add_argument("--force", action="store_true", help="replace an existing file at -o that is not a flexsim archive")
    p.add_argument("--plot", action="append", metavar="QUANTITY", help="quantity to plot (repeatable; default J_alpha and frequencies_hz, or the channel peaks)")
    p.add_argument("--no-plot", action="store_true", help="write no figure")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=run)


def run(args) -> int:
    keys = tuple(k.strip() for k in args.vary.split(",") if k.strip())
    values, spacing = sweep_mod.parse_values(args.values)
    overrides = parse_assignments(args.set)
    if args.elements is not None:
        overrides["mesh.elements"] = args.elements
    if args.count < 1:
        raise FlexsimError(f"--count must be >= 1; got {args.count}")
    jobs = jobs_of(args)
    config = parse_configuration(args.config, arm_of(args.target)) if args.config else None
    sw = sweep_mod.plan(args.target, keys, values, spacing=spacing, per=args.per, overrides=overrides, config=config,
                        basis=args.basis, count=args.count, mu=args.mu)
    out = Path(args.output) if args.output else default_output(sw.name)
    option = "-o" if args.output else "default archive"
    # the checks of every -o (directory, suffix, missing or read-only directory, a file not ours) before the work
    check_output(out, "archive", force=args.force, option=option)
    kind = file_kind(out) if out.is_file() else "sweep"  # what a file there holds; --overwrite replaces sweeps only
    if kind in ("archive", "measurement") and not args.force:
        raise FlexsimError(located(f"{option} {out}", None, f"is {KINDS[kind]}, not a sweep archive; refusing to "
                                   "replace it (give --force to replace it, or choose another path)"))
    replace_foreign = args.force and kind != "sweep"
    if not args.no_plot:
        check_output(out.with_suffix(".png"), "figure", option="figure of -o" if args.output else "default figure")
    with OutputLock(out):
        return _run(args, sw, out, jobs, overwrite=args.overwrite or replace_foreign)


def _run(args, sw, out: Path, jobs: int, overwrite: bool) -> int:
    t0 = time.perf_counter()

    def progress(done: int, total: int, reused: int) -> None:
        if not args.quiet:
            print(f"  {done}/{total} points ({reused} reused)  {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)

    where = f"Dask scheduler {args.scheduler}" if args.scheduler else f"{jobs} local core(s)"
    print(f"sweep {sw.name}: {sw.kind}, {len(sw.values)} points of {sw.label}, on {where}")
    state = sweep_mod.run(sw, out, jobs=jobs, scheduler=args.scheduler, overwrite=overwrite, progress=progress)
    print(f"archive: {out}  ({int(state.done.sum())} points, {time.perf_counter() - t0:.2f} s wall)")
    if not args.no_plot:
        # lazy: matplotlib is needed by the commands that draw only, so the others start without it
        from flexsim.plots import sweep as sweep_figure

        png = sweep_figure.plot(state, out.with_suffix(".png"), args.plot)
        print(f"figure: {png}")
    for i in state.failed:
        print(f"point {i} ({sw.label} = {state.values[i]:g}) failed: {state.errors[i]}", file=sys.stderr)
    return 1 if state.failed else 0
