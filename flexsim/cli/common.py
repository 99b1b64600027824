"""Argument helpers shared by the sub-commands."""

from __future__ import annotations

import json
import tomllib

import numpy as np

from flexsim.errors import FlexsimError


def parse_assignments(items: list[str] | None, option: str = "--set") -> dict[str, object]:
    """``["link.EI=1.2", "mesh.elements=8"]`` -> ``{"link.EI": 1.2, "mesh.elements": 8}`` (TOML values)."""
    out: dict[str, object] = {}
    for item in items or []:
        if "=" not in item:
            raise FlexsimError(f"{option} {item!r}: expected key=value, e.g. {option} link.EI=2.9")
        key, text = item.split("=", 1)
        key, text = key.strip(), text.strip()
        try:
            value = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            value = text
        out[key] = value
    return out


def print_json(data: object) -> None:
    """Print ``data`` as JSON (numpy scalars and arrays converted)."""
    print(json.dumps(data, indent=2, default=_to_builtin))


def _to_builtin(obj):
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    raise TypeError(f"not JSON serializable: {type(obj).__name__}")
