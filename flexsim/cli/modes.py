"""``flexsim modes MODEL``: natural frequencies of the FE model beside the exact ones.

For the two-link arm (Damaren 1998) the frequencies are those of the
unconstrained modes at a configuration θ̄ (``--config theta2=90deg``, default
θ̄ = (0, 90°)), with the tip-motion ratio J_α of each mode (eq. 33).
"""

from __future__ import annotations

import math

from flexsim.cli.common import parse_assignments, print_json
from flexsim.errors import FlexsimError
from flexsim.files import modelfile
from flexsim.model.arms import ARM_CONFIGURATIONS
from flexsim.studies.frequencies import frequencies

#: accepted angle units (suffix of a --config value) -> radians per unit
ANGLE_UNITS = {"deg": math.pi / 180, "rad": 1.0}


def add_parser(sub) -> None:
    p = sub.add_parser("modes", help="natural frequencies [Hz] of a model, beside the exact ones where known")
    p.add_argument("model", help="model file (TOML), e.g. models/liu2016.toml")
    p.add_argument("--elements", type=int, help="beam elements per link (overrides mesh.elements)")
    p.add_argument("--count", type=int, default=6, help="how many frequencies (default 6)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a model parameter, e.g. link.EI=3.0")
    p.add_argument("--config", action="append", metavar="KEY=ANGLE",
                   help="two-link configuration: theta1=..., theta2=... in rad, or with a unit, 90deg (default theta1=0, theta2=90deg)")
    p.add_argument("--basis", choices=("hermite", "cantilever", "linear"),
                   help="two-link link discretization (default hermite): Hermite elements, exact cantilever modes "
                        "(--elements per link), or one linear shape on a root spring (always 1 per link)")
    p.add_argument("--mu", type=float, default=1.0, help="two-link: the mu of the mu-tip output vectors c_alpha (default 1)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run)


def parse_angle(text: object, where: str) -> float:
    """An angle [rad] from a number (radians) or text with a unit: ``"90deg"``, ``"1.2rad"``."""
    if isinstance(text, (int, float)) and not isinstance(text, bool):
        return float(text)
    s = str(text).strip()
    for unit, factor in ANGLE_UNITS.items():
        if s.endswith(unit):
            try:
                return float(s[: -len(unit)]) * factor
            except ValueError:
                break
    raise FlexsimError(f"{where}: {text!r} is not an angle; give radians (1.5708) or a unit, e.g. 90deg")


def parse_configuration(items: list[str] | None, arm: str) -> dict[str, float] | None:
    """The angles [rad] that ``--config`` assignments (``["theta2=90deg"]``) give, by key; None when none are given.
    The rest come from the model file's ``[configuration]`` and the arm's defaults
    (:func:`flexsim.files.modelfile.configuration_angles`)."""
    if not items:
        return None
    defaults = ARM_CONFIGURATIONS.get(arm)
    if defaults is None:
        owners = ", ".join(ARM_CONFIGURATIONS)
        raise FlexsimError(f"--config: arm {arm!r} has no configuration to linearize about; it applies to {owners} models")
    given = {}
    for key, value in parse_assignments(items, "--config").items():
        if key not in defaults:
            raise FlexsimError(f"--config {key}: unknown configuration key; known: {', '.join(defaults)}")
        angle = parse_angle(value, f"--config {key}")
        if not math.isfinite(angle):
            raise FlexsimError(f"--config {key}: must be a finite angle; got {value!r}")
        given[key] = angle
    return given


def run(args) -> int:
    spec = modelfile.load(args.model)
    overrides = parse_assignments(args.set)
    if args.elements is not None:
        overrides["mesh.elements"] = args.elements
    if overrides:
        spec = spec.with_overrides(overrides)
    if args.count < 1:
        raise FlexsimError(f"--count must be >= 1; got {args.count}")
    theta = modelfile.configuration_angles(spec, parse_configuration(args.config, spec.arm))   # --config over the file
    data = frequencies(spec, args.count, theta, args.basis, args.mu)
    if not data["frequencies_hz"]:
        raise FlexsimError(f"{args.model}: the model has no nonzero natural frequency that can be resolved in double "
                           "precision; check the parameters (docs/model_files.md, Bounds)")
    if args.json:
        print_json(data)
        return 0
    if spec.arm == "two_link":
        cfg = data["configuration_rad"]
        print(f"model {data['model']} ({spec.arm}), {data['elements']} {'modes' if data['basis'] == 'cantilever' else 'elements'} "
              f"per link ({data['basis']}), " + ", ".join(f"{key} = {math.degrees(angle):g} deg" for key, angle in cfg.items()))
        print(f"{'mode':>4}  {'f [Hz]':>14}  {'J_alpha':>12}")
        for i, (f, j) in enumerate(zip(data["frequencies_hz"], data["J_alpha"])):
            print(f"{i + 1:>4}  {'inf' if f is None else f'{f:14.6f}':>14}  {j:>12.6g}")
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
