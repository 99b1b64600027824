"""The model file with diagnose's winning effect applied (``flexsim diagnose --apply``), as TOML text."""

from __future__ import annotations

import os
import re
import sys
from pathlib import Path

from flexsim import __version__
from flexsim.judge.candidates import CandidateFit
from flexsim.judge.verdict import format_parameters


def applied_model_text(spec, fit: CandidateFit | list[CandidateFit], measurement_path: str = "",
                       name: str | None = None, target=None) -> str:
    """The model file's text with the fitted effect (or the chosen set, in order) appended as ``[[effects]]``
    tables, under a new name.

    The original text (comments included) is kept; only its top-level ``name``
    (before the first table) is replaced, or added. A spec without text (built
    in code) is written out from its fields. A user effect gets a ``file`` key
    (relative to ``target``, the new file's path) so that the new file loads
    without ``--effects``.
    """
    fits = list(fit) if isinstance(fit, (list, tuple)) else [fit]
    new_name = name or spec.name + "".join(f"+{f.candidate.name.replace(':', '_')}" for f in fits)
    text = spec.text or _spec_text(spec)
    first_table = re.search(r"(?m)^\s*\[", text)
    head, tail = (text[: first_table.start()], text[first_table.start():]) if first_table else (text, "")
    if re.search(r"(?m)^name\s*=.*$", head):
        head = re.sub(r"(?m)^name\s*=.*$", f"name = {_toml_value(new_name)}", head, count=1)
    else:
        head = f"name = {_toml_value(new_name)}\n" + head
    text = head + tail
    if not text.endswith("\n"):
        text += "\n"
    lines = []
    for k, fit in enumerate(fits):
        lines += _effect_lines(fit, measurement_path, target, joint=len(fits) > 1 and k == 0)
    return text + "\n".join(lines) + "\n"


def _effect_lines(fit: CandidateFit, measurement_path: str, target, joint: bool) -> list[str]:
    lines = ["", f"# added by flexsim diagnose {__version__} --apply"
             + (f", fitted to {measurement_path}" if measurement_path else "")
             + ("; the effects below were fitted jointly" if joint else ""),
             f"# {format_parameters(fit)}", "[[effects]]", f"name = {_toml_value(fit.candidate.name)}"]
    module = sys.modules.get(type(fit.candidate.effect).__module__)
    if module is not None and not module.__name__.startswith("flexsim.") and getattr(module, "__file__", None):
        where = Path(target).resolve().parent if target is not None else Path.cwd()
        lines.append(f"file = {_toml_value(os.path.relpath(Path(module.__file__).resolve(), where))}")
    for key, value in fit.candidate.options.items():
        if value is not None:
            lines.append(f"{_toml_key(key)} = {_toml_value(value)}")
    for p in fit.candidate.effect.parameters:
        v = fit.parameters[p.name]
        lines.append(f"{_toml_key(p.name)} = {v!r}{' ' * max(1, 24 - len(repr(v)) - len(p.name))}# [{p.unit}] ± "
                     f"{fit.uncertainty.get(p.name, float('nan')):.2g}")
    return lines


def _spec_text(spec) -> str:
    """A model file's text from a :class:`flexsim.files.modelfile.ModelSpec` (for specs built in code)."""
    lines = [f"arm = {_toml_value(spec.arm)}", f"name = {_toml_value(spec.name)}"]
    if spec.description:
        lines.append(f"description = {_toml_value(spec.description)}")
    groups: dict[str, dict] = {}
    for key, value in spec.params.items():
        group, _, sub = key.partition(".")
        groups.setdefault(group, {})[sub] = value
    for group, values in groups.items():
        lines += ["", f"[{group}]"] + [f"{_toml_key(k)} = {_toml_value(float(v))}" for k, v in values.items()]
    lines += ["", "[mesh]", f"elements = {int(spec.elements)}"]
    for effect in spec.effects:
        lines += ["", "[[effects]]"] + [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in effect.items()]
    return "\n".join(lines) + "\n"


def _toml_key(key: str) -> str:
    return key if re.fullmatch(r"[A-Za-z0-9_-]+", key) else '"' + key.replace('"', '\\"') + '"'


def _toml_value(value) -> str:
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, bool):
        return "true" if value else "false"
    return repr(float(value)) if isinstance(value, float) else repr(value)
