"""``flexsim export ARCHIVE -o FILE``: an archived run as a measurement file (HDF5 or CSV).

So that simulated runs can be treated as data: the file follows
``shared/formats/measurement.md`` and is read by ``flexsim.files.measurement.read``.
"""

from __future__ import annotations

import math

from flexsim.cli.common import print_json
from flexsim.errors import FlexsimError
from flexsim.files import archive
from flexsim.files.export import export
from flexsim.files.output import check_output


def add_parser(sub) -> None:
    p = sub.add_parser("export", help="write an archived run as a measurement file (.h5 or .csv)")
    p.add_argument("archive", metavar="ARCHIVE", help="result archive (HDF5), e.g. results/step.h5")
    p.add_argument("-o", "--output", required=True, metavar="FILE",
                   help="measurement file to write: .h5/.hdf5 (HDF5) or .csv")
    p.add_argument("--noise-std", action="append", metavar="CHANNEL=VALUE", default=[],
                   help="record the sensor noise standard deviation of a channel [channel unit], "
                        "e.g. contact_force=0.01; the values are not changed")
    p.add_argument("--json", action="store_true", help="print what was written as JSON")
    p.set_defaults(func=run)


def parse_noise(items: list[str]) -> dict[str, float]:
    """``["contact_force=0.01"]`` -> ``{"contact_force": 0.01}``; values finite and >= 0."""
    out: dict[str, float] = {}
    for item in items:
        name, sep, text = item.partition("=")
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not sep or not name.strip() or not (math.isfinite(value) and value >= 0.0):
            raise FlexsimError(f"--noise-std {item!r}: expected CHANNEL=VALUE with VALUE >= 0, e.g. contact_force=0.01")
        out[name.strip()] = value
    return out


def run(args) -> int:
    check_output(args.output, "measurement")
    source = archive.load(args.archive)
    m = export(source, args.output, parse_noise(args.noise_std))
    left_out = [name for name in source.channels if name not in m.channels]
    if args.json:
        print_json({"output": str(args.output), "channels": list(m.channels), "samples": int(m.time.size),
                    "left_out": left_out})
        return 0
    print(f"wrote {args.output} ({len(m.channels)} channels, {m.time.size} samples"
          + (f"; left out, not in the measurement format: {', '.join(left_out)})" if left_out else ")"))
    return 0
