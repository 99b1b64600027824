"""Fuzz the command line with the shipped model, scenario and measurement files, mutated by each class of fault.

Each mutation must end in exit code 2 with one line on stderr that names the file and the key, and
no traceback; a run whose state turns non-finite must not be stored as a success. The mutations are
drawn with a fixed seed, so a failure is reproducible; the classes are those of issue 13.
"""

from __future__ import annotations

import random
import re
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

from conftest import MODELS, SCENARIOS
from flexsim.cli.app import main

SEED = 20261217
#: values at the edges of floating point and of physics, as TOML text
EXTREMES = ["1e300", "1e-300", "1e308", "-1e308", "1e20", "1e-20", "0", "-1", "inf", "-inf", "nan", '"x"', "true"]
SIZES = ["100000", "200000", "9223372036854775807", "0", "-3", "1.5"]


def cli(args: list[str], capsys) -> tuple[int, str, str]:
    code = main([str(a) for a in args])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def assert_one_line(code: int, err: str, *named: str) -> None:
    """Exit 2, one line on stderr (besides the plugin notices), no traceback, every name in ``named`` present."""
    lines = [line for line in err.splitlines() if line.strip() and not line.startswith("flexsim: loaded ")]
    assert code == 2, err
    assert len(lines) == 1, err
    assert "Traceback" not in err
    for name in named:
        assert name in lines[0], (name, lines[0])


@pytest.fixture
def tree(tmp_path) -> Path:
    """models/ and scenarios/ copied, so that mutated files keep their relative paths."""
    shutil.copytree(MODELS, tmp_path / "models")
    shutil.copytree(SCENARIOS, tmp_path / "scenarios")
    return tmp_path


def set_key(text: str, table: str, key: str, value: str) -> str:
    """``text`` with ``key = value`` in ``[table]`` (replaced when there, else added under the header)."""
    lines, current = text.splitlines(), ""
    for i, line in enumerate(lines):
        stripped = line.strip()
        if stripped.startswith("[") and not stripped.startswith("[["):
            current = stripped.split("]")[0].strip("[ ")
        elif current == table and re.match(rf"{re.escape(key)}\s*=", stripped):
            lines[i] = f"{key} = {value}"
            return "\n".join(lines) + "\n"
    lines.insert(lines.index(f"[{table}]") + 1, f"{key} = {value}")
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- model files

def model_mutations() -> list[tuple[str, str, str, str]]:
    """(model file, table, key, value): each parameter of each arm at a sampled extreme, and the mesh size."""
    rng = random.Random(SEED)
    cases = []
    for group, key in (("link", "length"), ("link", "mass_per_length"), ("link", "EI"), ("hub", "inertia")):
        for value in rng.sample(EXTREMES, 4):
            cases.append(("liu2016.toml", group, key, value))
    for group, key in (("link1", "EI"), ("link2", "length"), ("tip2", "inertia")):
        for value in rng.sample(EXTREMES, 3):
            cases.append(("damaren1998.toml", group, key, value))
    for value in SIZES:
        cases.append((rng.choice(["liu2016.toml", "damaren1998.toml"]), "mesh", "elements", value))
    return cases


@pytest.mark.parametrize("model,table,key,value", model_mutations())
def test_model_file_faults(tree, capsys, model, table, key, value):
    path = tree / "models" / model
    path.write_text(set_key(path.read_text(), table, key, value))
    code, _, err = cli(["modes", path], capsys)
    if code == 0 and table == "tip2" and value in ("0", "1e-20", "1e-300"):  # zero inertias are allowed
        return
    assert_one_line(code, err, str(path), f"{table}.{key}")


@pytest.mark.parametrize("text,key", [
    ("link = 5\n", "link"),
    ("mesh = 32\n", "mesh"),
])
def test_model_table_given_as_value(tree, capsys, text, key):
    path = tree / "models" / "liu2016.toml"
    body = path.read_text()
    body = re.sub(rf"^\[{key}\][^\[]*", "", body, flags=re.M)
    path.write_text(text + body)
    assert_one_line(*cli(["modes", path], capsys)[::2], str(path), key)


@pytest.mark.parametrize("text,key", [
    ("[configuration]\ntheta2 = inf\n", "configuration.theta2"),
    ("[configuration]\ntheta1 = nan\n", "configuration.theta1"),
    ("[configuration]\ntheta3 = 1.0\n", "configuration.theta3"),
])
def test_configuration_faults(tree, capsys, text, key):
    path = tree / "models" / "damaren1998.toml"
    path.write_text(path.read_text() + "\n" + text)
    assert_one_line(*cli(["modes", path], capsys)[::2], str(path), key)


def test_configuration_not_a_table(tree, capsys):
    path = tree / "models" / "damaren1998.toml"
    path.write_text("configuration = 0\n" + path.read_text())
    assert_one_line(*cli(["modes", path], capsys)[::2], str(path), "configuration")


def test_modes_honours_the_configuration(tree, capsys):
    path = tree / "models" / "damaren1998.toml"
    path.write_text(path.read_text() + "\n[configuration]\ntheta1 = 0.3\ntheta2 = 1.2\n")
    code, out, _ = cli(["modes", path, "--elements", "4", "--count", "2"], capsys)
    assert code == 0
    assert f"theta2 = {np.degrees(1.2):g} deg" in out


# --------------------------------------------------------------------------- scenario files

#: (key, value as TOML, the key the message must name)
SCENARIO_FAULTS = [
    ("solver.t_end", "inf", "solver.t_end"),
    ("solver.t_end", "1e300", "solver.t_end"),
    ("solver.t_end", "nan", "solver.t_end"),
    ("solver.t_end", "-1", "solver.t_end"),
    ("solver.dt", "abc", "solver.dt"),
    ("solver.dt", "0", "solver.dt"),
    ("solver.beta", "0", "solver.beta"),
    ("solver.beta", "-1", "solver.beta"),
    ("solver.gamma", "0.3", "solver"),
    ("solver.elements", "0", "solver.elements"),
    ("solver.elements", "200000", "solver.elements"),
    ("outputs.channels", '["hub_angel"]', "outputs.channels"),
    ("outputs.channels", "[]", "outputs.channels"),
    ("outputs.every", "1000000", "outputs.every"),
    ("outputs.every", "0", "outputs.every"),
    ("name", '"../../x"', "name"),
    ("name", '"/tmp/abs"', "name"),
    ("nonsense", "1", "nonsense"),
    ("link.EI", "1e300", "link.EI"),
    ("mesh.elements", "9223372036854775807", "mesh.elements"),
]


@pytest.mark.parametrize("key,value,named", SCENARIO_FAULTS)
def test_scenario_faults_on_the_command_line(tree, capsys, key, value, named):
    path = tree / "scenarios" / "liu2016_open_loop.toml"
    code, _, err = cli(["run", path, "--set", f"{key}={value}", "-o", tree / "out.h5", "--quiet"], capsys)
    assert_one_line(code, err, str(path), named, "--set")
    assert not (tree / "out.h5").exists()


@pytest.mark.parametrize("key,value,named", [(k, '"abc"' if v == "abc" else v, n) for k, v, n in SCENARIO_FAULTS
                                              if k.split(".")[0] in ("solver", "outputs")])
def test_scenario_faults_in_the_file(tree, capsys, key, value, named):
    path = tree / "scenarios" / "liu2016_open_loop.toml"
    table, sub = key.split(".")
    path.write_text(set_key(path.read_text(), table, sub, value))
    code, _, err = cli(["run", path, "-o", tree / "out.h5", "--quiet"], capsys)
    assert_one_line(code, err, str(path), named)
    assert "--set" not in err


@pytest.mark.parametrize("model,named", [('""', "model"), ('"."', "model"), ('"../models"', "model")])
def test_model_path_faults(tree, capsys, model, named):
    path = tree / "scenarios" / "liu2016_open_loop.toml"
    path.write_text(re.sub(r"^model = .*$", f"model = {model}", path.read_text(), flags=re.M))
    assert_one_line(*cli(["run", path, "-o", tree / "out.h5"], capsys)[::2], str(path), named)


def test_controller_for_the_other_arm(tree, capsys):
    path = tree / "scenarios" / "liu2016_force_regulation.toml"
    path.write_text(path.read_text().replace("../models/liu2016.toml", "../models/damaren1998.toml"))
    code, _, err = cli(["run", path, "-o", tree / "out.h5"], capsys)
    assert_one_line(code, err, str(path), "controller", "constrained_single_link")


def test_plugin_calling_system_exit(tree, capsys):
    plugin = tree / "exits.py"
    plugin.write_text("raise SystemExit(0)\n")
    path = tree / "scenarios" / "liu2016_force_regulation.toml"
    path.write_text(path.read_text().replace('name = "passive_pd"', f'name = "mine"\nfile = "{plugin.as_posix()}"'))
    code, _, err = cli(["run", path, "-o", tree / "out.h5"], capsys)
    assert_one_line(code, err, str(plugin), "SystemExit")


# --------------------------------------------------------------------------- output paths

def test_output_path_faults(tree, capsys):
    path = tree / "scenarios" / "liu2016_open_loop.toml"
    (tree / "plain.txt").write_text("not an archive")
    (tree / "notes.h5").write_text("not an archive")
    for output, named in [(tree, "is a directory"), (tree / "plain.txt" / "x.h5", "regular file"),
                          (tree / "missing" / "x.h5", "does not exist"), (tree / "x.csv", "suffix"),
                          (tree / "notes.h5", "--force")]:
        code, _, err = cli(["run", path, "-o", output, "--set", "solver.t_end=0.01"], capsys)
        assert_one_line(code, err, str(output), named)
    assert (tree / "notes.h5").read_text() == "not an archive"


# --------------------------------------------------------------------------- runs that turn non-finite

def test_non_finite_run_is_stored_as_failed(tree, capsys):
    path = tree / "scenarios" / "liu2016_open_loop.toml"
    out = tree / "nan.h5"
    code, stdout, _ = cli(["run", path, "-o", out, "--quiet", "--set", "solver.t_end=0.05",
                           "--set", "inputs.hub_torque.amplitude=1e306"], capsys)
    assert code == 1
    assert "non-finite at t = " in stdout
    with h5py.File(out, "r") as f:
        assert not bool(f.attrs["success"])
        for name in f["channels"]:
            assert np.all(np.isfinite(f["channels"][name][()])), name


# --------------------------------------------------------------------------- measurements

def measurement_faults(shared: Path, tmp: Path) -> list[tuple[Path, str]]:
    """(mutated measurement file, the field the message must name)."""
    rng = np.random.default_rng(SEED)
    cases = []
    shared = shared / "data" if (shared / "data").is_dir() else shared
    lines = (shared / "example_damped.csv").read_text().splitlines()
    header = [line for line in lines if line.startswith("#") or line.startswith("time")]
    rows = [line for line in lines if line not in header]
    short = tmp / "two_samples.csv"
    short.write_text("\n".join(header + rows[:2]) + "\n")
    cases.append((short, "time"))
    zeroed = tmp / "zeroed.h5"
    data = bytearray((shared / "example_damped.h5").read_bytes())
    start = int(rng.integers(96, 2048))  # inside the superblock and the root object's header and attributes
    data[start:start + 1024] = bytes(1024)
    zeroed.write_bytes(bytes(data))
    cases.append((zeroed, ""))
    killed = tmp / ".run.h5.tmp-999999"
    with h5py.File(killed, "w") as f:
        f.attrs["format"] = "flexsim.archive"
    cases.append((killed, "format"))
    for name, factor in (("hub_torque", 1e200), ("hub_angle", 1e300)):
        big = tmp / f"{name}_huge.h5"
        shutil.copy(shared / "example_damped.h5", big)
        with h5py.File(big, "a") as f:
            f["channels"][name][...] = f["channels"][name][()] * factor
        cases.append((big, name))
    return cases


def test_measurement_faults(tree, capsys, shared):
    for path, named in measurement_faults(shared, tree):
        for command in ("compare", "diagnose"):
            code, _, err = cli([command, tree / "models" / "liu2016.toml", path], capsys)
            assert_one_line(code, err, str(path), named)


def test_partial_archive_on_info_export_plot(tree, capsys):
    partial = tree / ".run.h5.tmp-999999"
    with h5py.File(partial, "w") as f:
        f.attrs["format"] = "flexsim.archive"
        f.attrs["format_version"] = 1
        f.create_group("channels")
    for args in (["info", partial], ["export", partial, "-o", tree / "m.csv"], ["plot", partial, "-o", tree / "p.png"]):
        assert_one_line(*cli(args, capsys)[::2], str(partial))

