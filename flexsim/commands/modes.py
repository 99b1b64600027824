"""``flexsim modes MODEL``: natural frequencies of the FE model beside the exact ones."""

from __future__ import annotations

import numpy as np

from .. import modal, modelfile
from ..arms import ARMS
from .common import parse_assignments, print_json


def add_parser(sub) -> None:
    p = sub.add_parser("modes", help="natural frequencies [Hz] of a model, beside the exact ones where known")
    p.add_argument("model", help="model file (TOML), e.g. models/liu2016.toml")
    p.add_argument("--elements", type=int, help="beam elements per link (overrides mesh.elements)")
    p.add_argument("--count", type=int, default=6, help="how many frequencies (default 6)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a model parameter, e.g. link.EI=3.0")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run)


def frequencies(spec: modelfile.ModelSpec, count: int) -> dict:
    """FE and exact natural frequencies [Hz] of a model spec."""
    model = modelfile.build(spec)
    omega, _ = modal.natural_frequencies(model, count)
    exact = None
    arm = ARMS[spec.arm]
    if hasattr(arm, "exact_frequencies") and not spec.effects:
        exact = arm.exact_frequencies(spec.params, count)
    return {
        "model": spec.name,
        "elements": spec.elements,
        "frequencies_hz": (omega / (2 * np.pi)).tolist(),
        "exact_frequencies_hz": None if exact is None else (np.asarray(exact) / (2 * np.pi)).tolist(),
    }


def run(args) -> int:
    spec = modelfile.load(args.model)
    overrides = parse_assignments(args.set)
    if args.elements is not None:
        overrides["mesh.elements"] = args.elements
    if overrides:
        spec = spec.with_overrides(overrides)
    if args.count < 1:
        from ..errors import FlexsimError

        raise FlexsimError(f"--count must be >= 1; got {args.count}")
    data = frequencies(spec, args.count)
    if args.json:
        print_json(data)
        return 0
    print(f"model {data['model']} ({spec.arm}), {data['elements']} elements per link")
    exact = data["exact_frequencies_hz"]
    header = f"{'mode':>4}  {'FE [Hz]':>14}" + (f"  {'exact [Hz]':>14}  {'rel. error':>10}" if exact else "")
    print(header)
    for i, f in enumerate(data["frequencies_hz"]):
        line = f"{i + 1:>4}  {f:>14.6f}"
        if exact and i < len(exact):
            line += f"  {exact[i]:>14.6f}  {abs(f - exact[i]) / exact[i]:>10.2e}"
        print(line)
    return 0
