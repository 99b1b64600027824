"""``flexsim plot ARCHIVE...``: the standard figure of one or more archived runs, as PNG."""

from __future__ import annotations

from pathlib import Path

from flexsim.errors import FlexsimError
from flexsim.files import archive


def add_parser(sub) -> None:
    p = sub.add_parser("plot", help="figure of archived runs, measurements or a sweep (.png, .pdf, .svg)")
    p.add_argument("archives", nargs="+", metavar="ARCHIVE", help="result archive (HDF5), e.g. results/step.h5")
    p.add_argument("-o", "--output", metavar="FILE.png",
                   help="PNG file to write (default: the first archive with suffix .png)")
    p.add_argument("--title", help="figure title (default: the run names)")
    p.set_defaults(func=run)


def output_path(archives: list[str], output: str | None) -> Path:
    """``-o`` if given (it must end in .png), else the first archive with suffix ``.png``."""
    if output is None:
        return Path(archives[0]).with_suffix(".png")
    path = Path(output)
    if path.suffix.lower() != ".png":
        raise FlexsimError(f"-o {output!r}: expected a .png file, e.g. -o {path.with_suffix('.png')}")
    if not path.parent.is_dir():
        raise FlexsimError(f"-o {output!r}: directory {str(path.parent)!r} does not exist; create it first")
    return path


def run(args) -> int:
    # lazy: matplotlib is needed by the commands that draw only, so the others start without it
    from flexsim.plots import runs as plotting

    path = output_path(args.archives, args.output)
    loaded = [archive.load(name) for name in args.archives]
    plotting.plot_archives(loaded, path, title=args.title)
    print(f"wrote {path}")
    return 0
