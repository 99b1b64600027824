"""The code blocks of the documentation: excerpts are the files' own text, complete Python examples run.

A Python block is complete when every name it reads is bound in it (imports, assignments, definitions) or a
builtin; such a block claims to run, and is run here from a copy of the repository's layout (models/,
scenarios/, examples/ and shared/ beside it, as the README lays them out), each in a fresh interpreter so that
the plugins it registers do not meet this process's. Blocks that read names they do not define are
fragments (signatures, continuations) and are only compiled where they are Python at all. A block whose first
line names a file of examples/ (``# my_controllers.py``, ``# examples/saturated_pd.toml``) must be a verbatim
excerpt of it.
"""

from __future__ import annotations

import ast
import builtins
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import REPO, shared_dir

DOCS = sorted((REPO / "docs").glob("*.md")) + [REPO / "README.md"]
FENCE = re.compile(r"^```(\w*)\n(.*?)^```", re.S | re.M)
#: a first line naming a file of examples/: "# my_controllers.py (continued)", "# examples/saturated_pd.toml"
EXCERPT = re.compile(r"#\s*(?:examples/)?([\w.]+\.(?:py|toml))\b")
#: complete blocks that run for long (a compare and a diagnose of a measurement, 4 s of the nonlinear two-link
#: slew: 20 s and more on two cores): in the slow set
SLOW_CALLS = ("diagnose(", "compare(", "simulate_two_link(")


def blocks(language: str | None = None) -> list[tuple[str, str, str]]:
    """(where, language, text) of every fenced block of the docs, ``where`` = ``file:line``."""
    out = []
    for path in DOCS:
        text = path.read_text(encoding="utf-8")
        for match in FENCE.finditer(text):
            if language is None or match.group(1) == language:
                where = f"{path.relative_to(REPO)}:{text[:match.start()].count(chr(10)) + 1}"
                out.append((where, match.group(1), match.group(2)))
    return out


def free_names(source: str) -> set[str]:
    """Names the block reads that it never binds (nor are builtins); empty for a complete block."""
    tree = ast.parse(source)
    bound, read = set(dir(builtins)), set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Name):
            (bound if isinstance(node.ctx, (ast.Store, ast.Del)) else read).add(node.id)
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            bound.update((a.asname or a.name).split(".")[0] for a in node.names)
        elif isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            bound.add(node.name)
        elif isinstance(node, ast.arg):
            bound.add(node.arg)
    return read - bound


def python_blocks() -> tuple[list, list]:
    """(complete, fragments) of the Python blocks."""
    complete, fragments = [], []
    for where, _, text in blocks("python"):
        try:
            missing = free_names(text)
        except SyntaxError:
            fragments.append((where, text))
            continue
        (fragments if missing else complete).append((where, text))
    return complete, fragments


def test_excerpts_are_the_files_own_text():
    checked = 0
    for where, _, text in blocks():
        first, _, rest = text.partition("\n")
        match = EXCERPT.match(first)
        if not match or not (REPO / "examples" / match.group(1)).is_file():
            continue
        source = (REPO / "examples" / match.group(1)).read_text(encoding="utf-8")
        assert rest.strip() and rest.strip() in source, f"{where}: not the text of examples/{match.group(1)}"
        checked += 1
    assert checked >= 3  # the two controllers of my_controllers.py and saturated_pd.toml


def test_the_docs_have_complete_examples():
    """The classification finds the examples that claim to run; a typo in one would make it a fragment."""
    complete, _ = python_blocks()
    where = {w.split(":")[0] for w, _ in complete}
    assert {"README.md", "docs/architecture.md", "docs/controllers.md", "docs/effects.md"} <= where


@pytest.fixture(scope="module")
def layout(tmp_path_factory) -> Path:
    """repo/ with models, scenarios, examples (symbolic links), results/, and shared/ beside it."""
    shared = shared_dir()
    if shared is None:
        pytest.skip("shared/ folder not found beside the repository (set FLEXSIM_SHARED)")
    root = tmp_path_factory.mktemp("docs")
    repo = root / "repo"
    repo.mkdir()
    for name in ("models", "scenarios", "examples"):
        (repo / name).symlink_to(REPO / name)
    (repo / "results").mkdir()
    (root / "shared").symlink_to(shared)
    return repo


def _run(block: str, cwd: Path) -> None:
    env = {**os.environ, "MPLBACKEND": "Agg"}
    done = subprocess.run([sys.executable, "-c", block], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=900)
    assert done.returncode == 0, done.stderr[-3000:]


def _complete(slow: bool) -> list:
    complete, _ = python_blocks()
    return [pytest.param(text, id=where) for where, text in complete if any(c in text for c in SLOW_CALLS) == slow]


@pytest.mark.parametrize("block", _complete(slow=False))
def test_complete_examples_run(layout, block):
    _run(block, layout)


@pytest.mark.slow(reason="compares and diagnoses the example measurement, slews the nonlinear two-link arm "
                         "(minutes on two cores)")
@pytest.mark.parametrize("block", _complete(slow=True))
def test_long_complete_examples_run(layout, block):
    _run(block, layout)
