"""``flexsim list controllers|effects|integrators|arms``: the registered plugins and their parameters."""

from __future__ import annotations

from flexsim.controllers import CONTROLLERS
from flexsim.model.arms import ARMS
from flexsim.model.effects import EFFECTS
from flexsim.simulate.integrators import INTEGRATORS
from flexsim.registry import REQUIRED

KINDS = ("controllers", "effects", "integrators", "arms")


def add_parser(sub) -> None:
    p = sub.add_parser("list", help="list registered controllers, effects, integrators or arm kinds")
    p.add_argument("kind", choices=KINDS, help="what to list")
    p.set_defaults(func=run)


def _first_line(doc: str | None) -> str:
    return (doc or "").strip().splitlines()[0] if doc and doc.strip() else ""


def _rows(kind: str):
    if kind == "controllers":
        for name, cls in sorted(CONTROLLERS.items()):
            params = [(p.name, p.unit, p.default, p.doc) for p in cls.parameters]
            extra = f"sensors {', '.join(cls.sensors) or '-'}; references {', '.join(cls.references) or '-'}; " \
                    f"actuators {', '.join(cls.actuators)}"
            yield name, _first_line(cls.__doc__), params, extra
    elif kind == "effects":
        for name, cls in sorted(EFFECTS.items()):
            params = []
            for p in getattr(cls, "parameters", ()):
                pname, unit, default, bounds, doc = (p.name, p.unit, p.default, getattr(p, "bounds", None), p.doc) \
                    if hasattr(p, "name") else tuple(p)[:5]
                default = "nominal" if default is None else default
                params.append((pname, unit, default, f"{doc} (bounds {bounds[0]:g} ... {bounds[1]:g})" if bounds else doc))
            arms = ", ".join(getattr(cls, "arms", ()) or ())
            yield name, _first_line(cls.__doc__), params, f"arms {arms}" if arms else ""
    elif kind == "integrators":
        for name, cls in sorted(INTEGRATORS.items()):
            yield name, _first_line(cls.__doc__), [], f"order {cls.order}"
    else:
        for name, module in sorted(ARMS.items()):
            params = [(p.name, p.unit, p.default, p.doc) for p in module.PARAMETERS]
            yield name, _first_line(module.__doc__), params, f"inputs {', '.join(module.INPUTS)}"


def run(args) -> int:
    for name, doc, params, extra in _rows(args.kind):
        print(f"{name}: {doc}")
        if extra:
            print(f"    {extra}")
        for pname, unit, default, pdoc in params:
            d = "required" if default is None or default is REQUIRED else (default if isinstance(default, str) else f"default {default}")
            print(f"    {pname} [{unit}] ({d}): {pdoc}")
    return 0
