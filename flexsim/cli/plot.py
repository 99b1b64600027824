"""``flexsim plot FILE...``: the standard figure of archived runs and measurements, or of a sweep archive."""

from __future__ import annotations

from pathlib import Path

from flexsim.errors import FlexsimError
from flexsim.files import archive, measurement, sweep_archive
from flexsim.files.kinds import KINDS, file_kind
from flexsim.files.output import check_output

#: Figure formats ``-o`` may end in (matplotlib writes them).
SUFFIXES = (".png", ".pdf", ".svg")


def add_parser(sub) -> None:
    p = sub.add_parser("plot", help="figure of archived runs, measurements or a sweep (.png, .pdf, .svg)",
                       description="Overlay runs (result archives) and measurements in the layout of their arm "
                                   "(Liu 2016 Figs 5-6; Damaren 1998 Figs 7-8), or draw a sweep archive.")
    p.add_argument("files", nargs="+", metavar="FILE",
                   help="result archive (results/step.h5), measurement (.h5 or .csv) or one sweep archive")
    p.add_argument("-o", "--output", metavar="FILE.png",
                   help="figure to write, .png, .pdf or .svg (default: the first file with suffix .png)")
    p.add_argument("--title", help="figure title (default: the run names)")
    p.add_argument("--channels", metavar="A,B+C",
                   help="panels instead of the arm's layout: one per comma-separated channel, '+' joins channels "
                        "in one panel; tip_error and tip_path are the two-link tracking panels "
                        "(a sweep: its quantities, e.g. hub_angle.peak)")
    p.set_defaults(func=run)


def output_path(files: list[str], output: str | None) -> Path:
    """``-o`` if given (it must end in .png, .pdf or .svg), else the first file with suffix ``.png``."""
    if output is None:
        return Path(files[0]).with_suffix(".png")
    path = Path(output)
    if path.suffix.lower() not in SUFFIXES:
        raise FlexsimError(f"-o {output!r}: expected a {', '.join(SUFFIXES)} file, e.g. -o {path.with_suffix('.png')}")
    return check_output(path, "figure")


def _load(name: str, kind: str):
    if kind == "archive":
        return archive.load(name)
    if kind == "measurement":
        return measurement.read(name)
    if kind == "unknown" and not Path(name).suffix.lower() == ".csv":
        return archive.load(name)  # its reader names the fault
    if kind == "unknown":
        return measurement.read(name)
    raise FlexsimError(f"{name}: is {KINDS[kind]}; flexsim plot draws result archives, measurements "
                       "and sweep archives" + (" (run it first: flexsim run FILE)" if kind == "scenario" else ""))


def run(args) -> int:
    # lazy: matplotlib is needed by the commands that draw only, so the others start without it
    from flexsim.plots import runs as plotting

    path = output_path(args.files, args.output)
    channels = [c.strip() for c in args.channels.split(",") if c.strip()] if args.channels else None
    kinds = [file_kind(name) for name in args.files]
    if "sweep" in kinds:
        if len(args.files) > 1:
            raise FlexsimError(f"{args.files[kinds.index('sweep')]}: a sweep archive is drawn alone; "
                               "give it as the only file")
        from flexsim.plots import sweep as sweep_figure

        state = sweep_archive.load(args.files[0])
        plotting.save(sweep_figure.figure(state, channels), path)
    else:
        loaded = [_load(name, kind) for name, kind in zip(args.files, kinds)]
        plotting.plot_archives(loaded, path, title=args.title, channels=channels)
    print(f"wrote {path}")
    return 0
