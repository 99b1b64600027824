"""Reading TOML files (model and scenario files) with one-line errors naming the file."""

from __future__ import annotations

import tomllib
from pathlib import Path

from flexsim.errors import FlexsimError, located


def read_toml(path: str | Path, error: type[FlexsimError], what: str) -> tuple[dict, str]:
    """(tables, text) of a TOML file; ``error`` (e.g. ModelFileError) when missing, unreadable or not TOML.

    ``what`` names the kind of file in the message, e.g. ``"model file"``.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise error(located(path, None, f"{what} not found")) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise error(located(path, None, f"cannot read {what}: {exc}")) from None
    try:
        return tomllib.loads(text), text
    except tomllib.TOMLDecodeError as exc:
        raise error(located(path, None, f"not valid TOML: {exc}")) from None
