"""``flexsim list KIND``: the registered plugins (and a user's files), their parameters, options and contracts.

Kinds: controllers, effects, integrators, arms, signals (the input signal
types of a scenario's ``[inputs]``), backends. ``--effects FILE`` and
``--controllers FILE`` load a user's plugin file first, as a model or
scenario file's ``file = "..."`` would.
"""

from __future__ import annotations

import importlib.util

from flexsim.cli.common import print_json
from flexsim.controllers import CONTROLLERS, load_user_controllers
from flexsim.files.scenario import BACKENDS
from flexsim.model.arms import ARMS
from flexsim.model.effects import EFFECTS, load_user_effects
from flexsim.registry import REQUIRED
from flexsim.simulate.integrators import INTEGRATORS
from flexsim.simulate.signals import SIGNALS

KINDS = ("controllers", "effects", "integrators", "arms", "signals", "backends")

#: What each backend is (docs/architecture.md).
BACKEND_NOTES = {
    "custom": "flexsim's own FE models: the linear arms with Newmark-family and exact integrators (linear "
              "controllers closed into the implicit system), and the nonlinear two-link arm at large motion "
              "(solver.model = \"nonlinear\", Gauss-Legendre, its controller in the stage equations); always available",
    "exudyn": "the exudyn multibody code: ANCF beams, nonlinear large motion, controllers called from its pre-step "
              "hook; optional dependency",
}


def add_parser(sub) -> None:
    p = sub.add_parser("list", help="list registered controllers, effects, integrators, arm kinds, input signals or backends")
    p.add_argument("kind", choices=KINDS, help="what to list")
    p.add_argument("--effects", action="append", metavar="FILE", help="a user's effect file to load first (repeatable)")
    p.add_argument("--controllers", action="append", metavar="FILE",
                   help="a user's controller file to load first (repeatable)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run)


def first_paragraph(doc: str | None) -> str:
    """The docstring's first paragraph on one line (a summary that runs over lines is not cut)."""
    lines = []
    for line in (doc or "").strip().splitlines():
        if not line.strip():
            break
        lines.append(line.strip())
    return " ".join(lines)


def _default(p) -> object:
    return "required" if p.default is None or p.default is REQUIRED else p.default


def _parameter(p, fitted: bool = False) -> dict:
    # a fitted effect parameter without a default starts from the model's nominal value (Effect.defaults)
    default = "nominal" if fitted and p.default is None else _default(p)
    row = {"name": p.name, "unit": p.unit, "default": default, "doc": p.doc}
    if fitted and getattr(p, "bounds", None):
        row["bounds"] = list(p.bounds)
    if getattr(p, "kind", "number") != "number":
        row["kind"] = p.kind
    return row


def _entries(kind: str) -> list[dict]:
    if kind == "controllers":
        return [{"name": name, "doc": first_paragraph(cls.__doc__),
                 "parameters": [_parameter(p) for p in cls.parameters],
                 "sensors": list(cls.sensors), "references": list(cls.references), "actuators": list(cls.actuators),
                 "output_units": dict(getattr(cls, "output_units", {}) or {})}
                for name, cls in sorted(CONTROLLERS.items())]
    if kind == "effects":
        return [{"name": name, "doc": first_paragraph(cls.__doc__),
                 "parameters": [_parameter(p, fitted=True) for p in cls.parameters],
                 "options": [_parameter(o) for o in cls.options], "arms": list(getattr(cls, "arms", ()) or ())}
                for name, cls in sorted(EFFECTS.items())]
    if kind == "integrators":
        return [{"name": name, "doc": first_paragraph(cls.__doc__), "order": cls.order,
                 "parameters": [_parameter(p) for p in getattr(cls, "parameters", ())]}
                for name, cls in sorted(INTEGRATORS.items())]
    if kind == "signals":
        return [{"name": name, "doc": first_paragraph(cls.__doc__), "parameters": [_parameter(p) for p in cls.parameters]}
                for name, cls in sorted(SIGNALS.items())]
    if kind == "backends":
        return [{"name": name, "doc": BACKEND_NOTES.get(name, ""),
                 "available": name != "exudyn" or importlib.util.find_spec("exudyn") is not None}
                for name in BACKENDS]
    return [{"name": name, "doc": first_paragraph(module.__doc__),
             "parameters": [_parameter(p) for p in module.PARAMETERS], "inputs": list(module.INPUTS)}
            for name, module in sorted(ARMS.items())]


def _print(kind: str, entry: dict) -> None:
    print(f"{entry['name']}: {entry['doc']}")
    if kind == "controllers":
        print(f"    sensors {', '.join(entry['sensors']) or '-'}; references {', '.join(entry['references']) or '-'}; "
              f"actuators {', '.join(entry['actuators'])}")
    elif kind == "effects" and entry["arms"]:
        print(f"    arms {', '.join(entry['arms'])}")
    elif kind == "integrators":
        print(f"    order {entry['order']}")
    elif kind == "arms":
        print(f"    inputs {', '.join(entry['inputs'])}")
    elif kind == "backends":
        print(f"    {'available' if entry['available'] else 'not installed (pip install exudyn)'}")
    for group in ("parameters", "options"):
        for p in entry.get(group, []):
            default = p["default"] if p["default"] in ("required", "nominal") else f"default {p['default']}"
            extra = f"; bounds {p['bounds'][0]:g} ... {p['bounds'][1]:g}" if "bounds" in p else ""
            extra += f"; {p['kind']}" if "kind" in p else ""
            print(f"    {'option ' if group == 'options' else ''}{p['name']} [{p['unit']}] ({default}{extra}): {p['doc']}")


def run(args) -> int:
    for path in args.effects or []:
        load_user_effects(path)
    for path in args.controllers or []:
        load_user_controllers(path)
    entries = _entries(args.kind)
    if args.json:
        print_json(entries)
        return 0
    for entry in entries:
        _print(args.kind, entry)
    return 0
