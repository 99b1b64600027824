"""Scenario runner: errors, determinism, interruption, every shipped scenario."""

import os
import signal
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from flexsim.files import archive, scenario
from flexsim.cli.app import main
from flexsim.errors import ScenarioError

from conftest import REPO, SCENARIOS

SCENARIO = """
name = "t"
model = "{model}"
[inputs.hub_torque]
type = "raised_cosine_step"
amplitude = 0.9
duration = 0.5
[solver]
dt = 1e-3
t_end = 0.2
elements = 4
"""


def write_scenario(tmp_path, text=None, **replace):
    text = text or SCENARIO.format(model=(REPO / "models" / "liu2016.toml").as_posix())
    for old, new in replace.items():
        text = text.replace(old.replace("_", " "), new)
    path = tmp_path / "s.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    "edit,match",
    [
        (("[solver]", "[solvr]"), r"solvr: unknown key \(did you mean 'solver'\?\)"),
        (("dt = 1e-3", "dtt = 1e-3"), r"solver\.dtt: unknown key \(did you mean 'dt'\?\)"),
        (("dt = 1e-3", 'dt = "fast"'), r"solver\.dt: must be int or float; got 'fast'"),
        (("t_end = 0.2", "t_end = 0.0005"), r"solver\.dt: step 0\.001 s is larger than the end time .* choose dt <= t_end"),
        (("liu2016.toml", "nothere.toml"), r"model: model file .*nothere\.toml.* not found"),
        (("raised_cosine_step", "raised_cosine_stp"), r"inputs\.hub_torque.*did you mean 'raised_cosine_step'"),
        (("amplitude = 0.9", "amplitud = 0.9"), r"inputs\.hub_torque.*amplitud.*did you mean 'amplitude'"),
        (("[inputs.hub_torque]", "[inputs.hub_torq]"), r"inputs\.hub_torq: .*did you mean 'hub_torque'"),
    ],
    ids=["unknown-table", "unknown-key", "wrong-type", "dt-gt-tend", "missing-model", "signal-type", "signal-key", "input-name"],
)
def test_scenario_errors_exit_2_with_one_line(tmp_path, capsys, edit, match):
    path = write_scenario(tmp_path)
    path.write_text(path.read_text().replace(*edit))
    with pytest.raises(ScenarioError, match=match):
        scenario.load(path)
    code = main(["run", str(path), "-o", str(tmp_path / "x.h5")])
    err = capsys.readouterr().err
    assert code == 2
    assert len(err.strip().splitlines()) == 1, err
    assert str(path) in err and "Traceback" not in err
    assert not (tmp_path / "x.h5").exists()


def test_set_overrides_are_validated(tmp_path, capsys):
    path = write_scenario(tmp_path)
    assert main(["run", str(path), "--set", "solver.dtt=1e-4", "-o", str(tmp_path / "x.h5")]) == 2
    assert "did you mean 'dt'" in capsys.readouterr().err
    assert main(["run", str(path), "--set", "link.EJ=1", "-o", str(tmp_path / "x.h5")]) == 2
    assert "did you mean 'link.EI'" in capsys.readouterr().err


def _contents(path):
    """Every dataset and attribute of an archive, except the timing fields."""
    skip = {"created", "wall_time", "stats"}
    out = {}
    with h5py.File(path, "r") as f:
        def visit(name, obj):
            for key, value in obj.attrs.items():
                if key not in skip:
                    out[f"{name}@{key}"] = value
            if isinstance(obj, h5py.Dataset):
                out[name] = obj[()]
        visit("/", f)
        f.visititems(visit)
    return out


def test_running_twice_gives_identical_archives(tmp_path):
    path = write_scenario(tmp_path)
    a, b = tmp_path / "a.h5", tmp_path / "b.h5"
    assert main(["run", str(path), "-o", str(a), "--quiet"]) == 0
    assert main(["run", str(path), "-o", str(b), "--quiet"]) == 0
    ca, cb = _contents(a), _contents(b)
    ca = {k: v for k, v in ca.items() if not k.endswith("@command_line")}
    cb = {k: v for k, v in cb.items() if not k.endswith("@command_line")}
    assert ca.keys() == cb.keys()
    for key in ca:
        np.testing.assert_array_equal(ca[key], cb[key], err_msg=key)


def test_default_archive_path_and_summary(tmp_path, capsys, monkeypatch):
    path = write_scenario(tmp_path)
    monkeypatch.chdir(tmp_path)
    assert main(["run", str(path), "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "results/t.h5" in out and "wall time" in out and "contact_force" in out
    arc = archive.load(tmp_path / "results" / "t.h5")
    assert arc.metadata["scenario_text"] == path.read_text()
    assert arc.metadata["solver"]["dt"] == 1e-3


def test_ctrl_c_leaves_no_complete_archive(tmp_path):
    path = write_scenario(tmp_path)
    out = tmp_path / "long.h5"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "flexsim.cli", "run", str(path), "-o", str(out),
         "--set", "solver.t_end=2000.0", "--set", "solver.dt=1e-4", "--set", "mesh.elements=16",
         "--set", "outputs.every=100"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, cwd=tmp_path,
    )
    # wait for the run's first progress line (it is then stepping, past the imports), not for a fixed time:
    # on a loaded machine the imports alone can take longer than any fixed sleep
    # (2e7 steps, about 100 s on this machine: the first line comes at a few per cent, however loaded the machine)
    first = proc.stderr.readline()
    assert b"%" in first and b"100.0 %" not in first and proc.poll() is None, first + proc.communicate()[1]
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    err = first + err
    assert proc.returncode == 130, err
    assert b"interrupted" in err
    assert not out.exists()
    assert not list(tmp_path.glob(".long.h5*"))


@pytest.mark.parametrize("path", sorted(SCENARIOS.glob("*.toml")), ids=lambda p: p.stem)
def test_every_shipped_scenario_runs_shortened(tmp_path, path):
    sc = scenario.load(path)
    dt = sc.solver["dt"]
    t_end = dt * 20
    out = tmp_path / "x.h5"
    code = main(["run", str(path), "-o", str(out), "--quiet", "--set", f"solver.t_end={t_end!r}"])
    assert code == 0
    assert archive.load(out).completed


# --------------------------------------------------------------------------- output paths, locks, leftovers


def test_second_writer_to_one_path_fails_while_the_first_holds_the_lock(tmp_path, capsys):
    from flexsim.files.output import OutputLock, lock_path

    out = tmp_path / "run.h5"
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        lock_path(out).write_text(str(sleeper.pid))  # a live process holds the lock
        code = main(["run", str(write_scenario(tmp_path)), "-o", str(out), "--quiet"])
        err = capsys.readouterr().err
        assert code == 2 and f"pid {sleeper.pid}" in err and len(err.strip().splitlines()) == 1
        assert not out.exists()
    finally:
        sleeper.kill()
        sleeper.wait()
    # its holder is dead now: the lock is taken over, and released after the run
    assert main(["run", str(write_scenario(tmp_path)), "-o", str(out), "--quiet"]) == 0
    assert out.exists() and not lock_path(out).exists()
    with OutputLock(out):
        # the lock of this very process, seen from a second process
        second = subprocess.run([sys.executable, "-c", f"from flexsim.files.output import OutputLock; "
                                 f"OutputLock({str(out)!r}).acquire()"], capture_output=True, text=True)
        assert second.returncode != 0 and f"another flexsim process (pid {os.getpid()})" in second.stderr


def test_stale_temporaries_of_dead_writers_are_removed(tmp_path):
    out = tmp_path / "run.h5"
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = tmp_path / f".run.h5.tmp-{dead.pid}"
    stale.write_bytes(b"partial")
    assert main(["run", str(write_scenario(tmp_path)), "-o", str(out), "--quiet"]) == 0
    assert not stale.exists() and archive.load(out).success


def test_non_archive_replaced_only_with_force(tmp_path, capsys):
    out = tmp_path / "notes.h5"
    out.write_text("my notes")
    assert main(["run", str(write_scenario(tmp_path)), "-o", str(out), "--quiet"]) == 2
    assert "--force" in capsys.readouterr().err and out.read_text() == "my notes"
    assert main(["run", str(write_scenario(tmp_path)), "-o", str(out), "--quiet", "--force"]) == 0
    assert archive.load(out).success


def test_run_name_with_separators_is_refused(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    path = write_scenario(tmp_path, text=SCENARIO.replace('name = "t"', 'name = "../../x"').format(
        model=(REPO / "models" / "liu2016.toml").as_posix()))
    assert main(["run", str(path), "--quiet"]) == 2
    assert "name" in capsys.readouterr().err
    assert not (tmp_path.parent.parent / "x.h5").exists()


def test_loaded_plugin_files_are_named(tmp_path, capsys):
    plugin = tmp_path / "noop_controllers.py"
    plugin.write_text("X = 1\n")  # registers nothing; importing it still runs it
    path = write_scenario(tmp_path, text=SCENARIO.format(model=(REPO / "models" / "liu2016.toml").as_posix())
                          + f'[controller]\nfile = "{plugin.as_posix()}"\nname = "hub_pd"\nkp = 1.0\nkd = 0.1\n')
    main(["run", str(path), "-o", str(tmp_path / "r.h5"), "--quiet"])
    err = capsys.readouterr().err
    assert f"loaded controller file {plugin}" in err and "its code ran" in err
