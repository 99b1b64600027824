"""``flexsim --help`` starts without the heavy dependencies; the command list matches the command modules."""

from __future__ import annotations

import argparse
import json
import importlib
import subprocess
import sys
from pathlib import Path

import pytest

from flexsim.cli import app

#: Packages that take seconds to import under load; ``--help`` needs none of them.
HEAVY = ("numpy", "scipy", "matplotlib", "h5py", "exudyn")


def test_help_imports_no_heavy_dependency():
    code = (
        "import sys\n"
        "from flexsim.cli.app import main\n"
        "try:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
        f"print('loaded:', ','.join(m for m in {HEAVY!r} if m in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    for name, _ in app.SUMMARIES.values():  # every command is listed
        assert f"    {name} " in out
    assert out.strip().splitlines()[-1] == "loaded:", f"flexsim --help imported {out.strip().splitlines()[-1]}"


@pytest.mark.parametrize("module_name", list(app.SUMMARIES))
def test_summary_matches_the_command_module(module_name):
    """The one-line help shown without importing a command is the one its module declares."""
    parser = argparse.ArgumentParser(prog="flexsim")
    sub = parser.add_subparsers(dest="command")
    importlib.import_module(module_name).add_parser(sub)
    (action,) = [a for a in sub._choices_actions]
    name, summary = app.SUMMARIES[module_name]
    assert (action.dest, action.help) == (name, summary)


def test_every_command_has_a_summary():
    assert [app._module_name(m) for m in app.COMMANDS] == list(app.SUMMARIES)


def test_a_command_given_as_module_replaces_its_name(monkeypatch, capsys):
    from flexsim.cli import listing
    monkeypatch.setattr(app, "COMMANDS", [*app.COMMANDS, listing])
    assert app.main(["list", "integrators"]) == 0
    assert "newmark" in capsys.readouterr().out


@pytest.fixture
def registries():
    """Restore the effect and controller registries after a test that loads user files."""
    import flexsim.model.effects as fx
    from flexsim.controllers import CONTROLLERS

    saved = dict(fx.EFFECTS), dict(fx._LOADED_FILES), dict(CONTROLLERS), dict(CONTROLLERS._files)
    yield
    for table, old in zip((fx.EFFECTS, fx._LOADED_FILES, CONTROLLERS, CONTROLLERS._files), saved):
        table.clear()
        table.update(old)


def test_list_loads_a_user_effect_file_and_prints_options(capsys, registries):
    examples = Path(__file__).resolve().parents[1] / "examples"
    assert app.main(["list", "effects", "--effects", str(examples / "user_effect.py")]) == 0
    out = capsys.readouterr().out
    assert "hub_torsional_spring: A linear torsional spring" in out
    # options are listed, with their kind
    assert "    option channel [] (required; text): the channel the gain applies to" in out
    assert "    option smoothing [rad/s] (default 0.0001)" in out


def test_list_json_controllers_file_signals_and_backends(capsys, registries):
    examples = Path(__file__).resolve().parents[1] / "examples"
    assert app.main(["list", "controllers", "--controllers", str(examples / "my_controllers.py"), "--json"]) == 0
    entries = {e["name"]: e for e in json.loads(capsys.readouterr().out)}
    assert entries["hub_pid"]["references"] == ["hub_angle_reference"]
    # a summary that runs over two lines is given whole, not cut mid-sentence
    assert entries["passive_pd"]["doc"].endswith("beam.")
    assert app.main(["list", "signals", "--json"]) == 0
    signals = {e["name"]: e for e in json.loads(capsys.readouterr().out)}
    assert {"chirp", "table", "sum"} <= set(signals)
    assert [p["name"] for p in signals["constant"]["parameters"]] == ["value"]
    assert app.main(["list", "backends"]) == 0
    assert capsys.readouterr().out.startswith("custom: flexsim's own")
