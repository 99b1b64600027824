"""What a TOML file on the command line is, before it is loaded: a model file or a scenario file, and its arm."""

from __future__ import annotations

import tomllib
from pathlib import Path

from flexsim.errors import ModelFileError

__all__ = ["arm_of", "is_scenario"]


def is_scenario(path: str | Path) -> bool:
    """True for a scenario file (a ``model`` key and no ``arm``), False for a model file.

    Raises
    ------
    ModelFileError
        If the file is missing or not readable TOML.
    """
    try:
        data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ModelFileError(f"{path}: file not found") from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ModelFileError(f"{path}: not a readable TOML file: {exc}") from None
    return "model" in data and "arm" not in data


def arm_of(path: str | Path) -> str:
    """The ``arm`` key of a model file; ``""`` when it has none or cannot be read (its loader reports the fault)."""
    try:
        return str(tomllib.loads(Path(path).read_text(encoding="utf-8")).get("arm", ""))
    except (OSError, tomllib.TOMLDecodeError):
        return ""
