"""Options shared by the commands: one --jobs default, --history PATH, and the -o checks of flexsim sweep."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

import flexsim.cli
from conftest import MODELS
from flexsim.cli.app import build_parser, main
from flexsim.files.output import lock_path
from flexsim.pool import default_jobs

LIU = MODELS / "liu2016.toml"


def cli(args, capsys):
    code = main([str(a) for a in args])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def one_line(code, err, *named):
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2, err
    assert len(lines) == 1 and "Traceback" not in err, err
    for name in named:
        assert name in lines[0], (name, lines[0])


def test_one_jobs_default_in_every_help():
    """Every command with --jobs declares it through the one helper and documents the same default."""
    cli_dir = Path(flexsim.cli.__file__).parent
    declaring = sorted(f.stem for f in cli_dir.glob("*.py") if '"--jobs"' in f.read_text())
    assert declaring == ["common"]
    assert default_jobs() == len(os.sched_getaffinity(0))
    for name in ("sweep", "diagnose"):
        text = build_parser(name)._subparsers._group_actions[0].choices[name].format_help()
        assert f"the cores this process may use, {default_jobs()} here" in " ".join(text.split()), name


@pytest.mark.parametrize("command", ["sweep", "diagnose"])
def test_jobs_below_one(capsys, command, tmp_path, shared):
    args = {"sweep": ["sweep", LIU, "--vary", "link.EI", "--values", "1:2:2", "-o", tmp_path / "x.h5"],
            "diagnose": ["diagnose", LIU, shared / "data" / "example_damped.h5"]}[command]
    one_line(*cli(args + ["--jobs", "0"], capsys)[::2], "--jobs")


def test_sweep_output_faults(tmp_path, capsys):
    """flexsim sweep -o goes through the same checks as flexsim run -o, before any point is evaluated."""
    (tmp_path / "plain.txt").write_text("not an archive")
    (tmp_path / "notes.h5").write_text("not an archive")
    locked = tmp_path / "busy.h5"
    lock_path(locked).write_text(str(os.getppid()))  # a live process other than this one holds it
    sweep = ["sweep", LIU, "--vary", "link.EI", "--values", "2:3:2", "--quiet", "--no-plot", "--jobs", "1"]
    for output, named in [(tmp_path, "is a directory"), (tmp_path / "plain.txt" / "x.h5", "regular file"),
                          (tmp_path / "missing" / "x.h5", "does not exist"), (tmp_path / "x.csv", "suffix"),
                          (tmp_path / "notes.h5", "--force"), (locked, "another flexsim process")]:
        one_line(*cli(sweep + ["-o", output], capsys)[::2], str(output), named)
    assert (tmp_path / "notes.h5").read_text() == "not an archive"
    assert not locked.exists()


def test_history_path_faults(tmp_path, capsys, shared):
    measurement = shared / "data" / "example_damped.h5"
    (tmp_path / "other.json").write_text('{"format": "something else"}')
    compare = ["compare", LIU, measurement, "--no-refine", "--no-modes", "--quiet"]
    one_line(*cli(compare + ["--history", tmp_path / "h.json"], capsys)[::2], "--history", "-o REPORT_DIR")
    for history, named in [(tmp_path / "missing" / "h.json", "does not exist"), (tmp_path / "h.txt", "suffix"),
                           (tmp_path / "other.json", "not a comparison history")]:
        one_line(*cli(compare + ["-o", tmp_path / "report", "--history", history], capsys)[::2], str(history), named)


def test_history_where_asked_and_named(tmp_path, capsys, shared):
    """--history PATH holds the entry; the report and the output name it; nothing lands beside the report."""
    measurement = shared / "data" / "example_damped.h5"
    history = tmp_path / "histories" / "liu.json"
    history.parent.mkdir()
    code, out, _ = cli(["compare", LIU, measurement, "--no-refine", "--no-modes", "--quiet", "--elements", "4",
                        "-o", tmp_path / "reports" / "nominal", "--history", history], capsys)
    assert code == 0
    data = json.loads(history.read_text())
    (group,) = data["measurements"].values()
    assert [e["version"] for e in group["entries"]] == [1]
    assert f"history: {history}" in out
    assert str(history) in (tmp_path / "reports" / "nominal" / "summary.md").read_text()
    assert not (tmp_path / "reports" / "flexsim_history.json").exists()
