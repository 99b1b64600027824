"""Shared fixtures: paths of the repository, its models and the shared/ folder."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
MODELS = REPO / "models"
SCENARIOS = REPO / "scenarios"


def shared_dir() -> Path | None:
    """shared/ beside the repository (as CI lays it), or $FLEXSIM_SHARED."""
    env = os.environ.get("FLEXSIM_SHARED")
    for candidate in ([Path(env)] if env else []) + [REPO.parent / "shared", REPO.parents[1] / "shared"]:
        if candidate.is_dir():
            return candidate
    return None


@pytest.fixture
def shared() -> Path:
    path = shared_dir()
    if path is None:
        pytest.skip("shared/ folder not found beside the repository (set FLEXSIM_SHARED)")
    return path


@pytest.fixture
def liu_model_path() -> Path:
    return MODELS / "liu2016.toml"
