"""Writing the model file that ``flexsim diagnose --apply`` makes: the model with the winning effect added."""

from __future__ import annotations

from pathlib import Path

from flexsim.files import modelfile

__all__ = ["default_path", "write_model_text"]


def default_path(model_path: str | Path, effect: str) -> Path:
    """``<model>+<effect>.toml`` beside the model file (``:`` of a parameter effect's name as ``_``)."""
    path = Path(model_path)
    return path.with_name(f"{path.stem}+{effect.replace(':', '_')}.toml")


def write_model_text(text: str, target: str | Path, build=None) -> Path:
    """Write model file `text` to `target` (directories created) and check that it loads and builds.

    ``build`` builds the loaded spec for the check (default :func:`flexsim.files.modelfile.build`; the nonlinear
    two-link arm's builder when the effects need it).

    Raises
    ------
    ModelFileError
        If the written file does not load or build.
    """
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_text(text, encoding="utf-8")
    (build or modelfile.build)(modelfile.load(target))  # the file it wrote must load and build
    return target
