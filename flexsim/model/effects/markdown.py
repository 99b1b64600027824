"""The reference of docs/effects.md, generated from the effect classes (after SfePy's ``SolverMeta``)."""

from __future__ import annotations

from typing import Iterable

from flexsim.model.effects.registry import EFFECTS


def _fmt(x) -> str:
    return "nominal" if x is None else f"{x:g}"


def effect_markdown(cls: type) -> str:
    """Markdown section of one effect, generated from its class (physics, parameters, options)."""
    effect = cls()
    lines = [f"### `{cls.name}`: {cls.title}", ""]
    doc = (cls.__doc__ or "").strip()
    lines += [" ".join(part.split()) for part in doc.split("\n\n")]
    lines = [lines[0], ""] + [p + "\n" for p in lines[2:]]
    lines += ["| parameter | unit | default | bounds | meaning |", "|---|---|---|---|---|"]
    for p in effect.parameters:
        if p.bounds is None:
            lo, hi = getattr(cls, "relative_bounds", (None, None))
            bounds = f"{lo:g} – {hi:g} × {getattr(cls, 'bounds_scale', 'nominal')}" if lo else "computed"
        else:
            bounds = f"{p.bounds[0]:g} – {p.bounds[1]:g}"
        alias = f" (also `{'`, `'.join(p.aliases)}`)" if p.aliases else ""
        lines.append(f"| `{p.name}`{alias} | {p.unit} | {_fmt(p.default)} | {bounds} | {p.doc} |")
    if effect.options:
        lines += ["", "| option | unit | default | meaning |", "|---|---|---|---|"]
        for o in effect.options:
            default = "required" if o.required else f"`{o.default}`"
            if o.fit_bounds:
                default += f" (diagnose may refine it within {o.fit_bounds[0]:g} – {o.fit_bounds[1]:g})"
            lines.append(f"| `{o.name}` | {o.unit or '-'} | {default} | {o.doc} |")
    lines += ["", f"Applies to: {', '.join(f'`{a}`' for a in effect.arms)}. Stage {effect.stage} "
              f"({['recalibration', 'mechanics', 'actuators', 'sensors'][effect.stage] if 0 <= effect.stage <= 3 else 'custom'}). "
              f"Residual signature: {cls.signature}.", ""]
    return "\n".join(lines)


def effects_markdown(names: Iterable[str] | None = None) -> str:
    """The generated reference of docs/effects.md (built-ins, in registry order)."""
    names = list(EFFECTS) if names is None else list(names)
    return "\n".join(effect_markdown(EFFECTS[name]) for name in names)
