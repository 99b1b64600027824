"""Fuzz the command line with the shipped model, scenario and measurement files, mutated by each class of fault.

Each mutation must end in exit code 2 with one line on stderr that names the file and the key, and
no traceback; a run whose state turns non-finite must not be stored as a success. The mutations are
drawn with a fixed seed, so a failure is reproducible; the classes are those of issue 13.
"""

from __future__ import annotations

import json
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



# --------------------------------------------------------------------------- the edges of the physical ranges

def edge_models() -> list[dict[str, float]]:
    """Liu arms at the corners of the conditioning box: inertia ratio ε = I_h/(ρℓ³) in {1e-6, 1e6} and frequency
    scale sqrt(EI/(ρℓ⁴)) in {1e-3, 1e7} rad/s, each parameter inside its PHYSICAL_RANGES (a seeded choice of ℓ, ρ)."""
    from flexsim.files.modelfile import PHYSICAL_RANGES

    rng = random.Random(SEED)
    inside = lambda value, unit: PHYSICAL_RANGES[unit][0] <= value <= PHYSICAL_RANGES[unit][1]  # noqa: E731
    cases = []
    for ratio in (1e-6, 1e6):
        for scale in (1e-3, 1e7):
            options = [(length, rho) for length in (1e-2, 1e-1, 1.0, 10.0) for rho in (1e-4, 1e-2, 1.0, 1e2, 1e4)
                       if inside(scale**2 * rho * length**4, "N m^2") and inside(ratio * rho * length**3, "kg m^2")]
            length, rho = rng.choice(options)
            cases.append({"link.length": length, "link.mass_per_length": rho, "link.EI": scale**2 * rho * length**4,
                          "hub.inertia": ratio * rho * length**3})
    return cases


@pytest.mark.parametrize("params", edge_models())
def test_modes_at_the_edges_of_the_ranges(capsys, params):
    """At every corner `flexsim modes` runs and its FE frequencies meet the exact roots of eq. 33.

    The problem is the same in dimensionless form at every scale: 32 elements converge the first three
    frequencies to 1e-5 (5e-6 measured at ε = 1e-6), from above (Rayleigh-Ritz) up to 1e-7 of round-off.
    """
    sets = [x for k, v in params.items() for x in ("--set", f"{k}={v!r}")]
    code, out, err = cli(["modes", MODELS / "liu2016.toml", *sets, "--count", "3", "--json"], capsys)
    assert code == 0, err
    data = json.loads(out)
    rel = (np.array(data["frequencies_hz"]) - data["exact_frequencies_hz"]) / np.array(data["exact_frequencies_hz"])
    assert np.all(np.abs(rel) < 1e-5) and np.all(rel > -1e-7), rel


@pytest.mark.parametrize("params", edge_models()[:2])
def test_just_outside_the_ranges(capsys, params):
    """A step of 1 % past a corner is refused in one line that names the group and its range."""
    params = dict(params, **{"hub.inertia": params["hub.inertia"] * (0.99 if params["hub.inertia"] < 1e-3 else 1.01)})
    sets = [x for k, v in params.items() for x in ("--set", f"{k}={v!r}")]
    assert_one_line(*cli(["modes", MODELS / "liu2016.toml", *sets], capsys)[::2], "inertia ratio", "--set")


def test_poles_with_a_negative_k_is_refused_in_one_line(tree, capsys):
    path = tree / "scenarios" / "liu2016_force_regulation.toml"
    code, _, err = cli(["poles", path, "--set", "controller.k=-0.1", "--set", "solver.elements=4"], capsys)
    assert_one_line(code, err, "k")


@pytest.mark.parametrize("k", ["0.85", "0.9999", "1.5"])
def test_exact_poles_outside_their_range(tree, capsys, k):
    """`flexsim poles` where the exact solution is not computed (k past passivity, k >= 0.999): the FE
    loop's poles without the exact column, and one line saying why, naming k; no traceback."""
    path = tree / "scenarios" / "liu2016_force_regulation.toml"
    code, out, err = cli(["poles", path, "--set", f"controller.k={k}", "--set", "solver.elements=4"], capsys)
    assert code == 0, err
    assert "Traceback" not in err and "error" not in err
    reason = [line for line in out.splitlines() if "no exact column" in line]
    assert len(reason) == 1 and "k" in reason[0].split("no exact column")[1], out
    rows = [line for line in out.splitlines() if line.strip()[:1].isdigit()]
    assert len(rows) >= 4 and all(line.count("j") == 1 for line in rows), out   # FE poles only, no exact beside them
    code, out, _ = cli(["poles", path, "--set", f"controller.k={k}", "--set", "solver.elements=4", "--json"], capsys)
    data = json.loads(out)
    assert code == 0 and data["exact_poles"] is None and "k" in data["exact_unavailable"] and data["poles"]


# --------------------------------------------------------------------------- --set values that are not TOML

#: (command, file, key, text): each a value TOML cannot read, so that --set takes it as text
SET_TEXT = [
    ("run", "scenarios/liu2016_open_loop.toml", "solver.dt", "abc"),
    ("run", "scenarios/liu2016_open_loop.toml", "solver.t_end", "1s"),
    ("run", "scenarios/liu2016_open_loop.toml", "solver.elements", "eight"),
    ("run", "scenarios/liu2016_open_loop.toml", "outputs.every", "1/2"),
    ("run", "scenarios/liu2016_open_loop.toml", "outputs.channels", "hub_angle"),
    ("run", "scenarios/liu2016_open_loop.toml", "inputs.hub_torque.amplitude", "0.1Nm"),
    ("run", "scenarios/liu2016_open_loop.toml", "link.EI", "2,9"),
    ("run", "scenarios/liu2016_force_regulation.toml", "controller.kp", "1e-3s"),
    ("modes", "models/liu2016.toml", "link.EI", "abc"),
    ("modes", "models/liu2016.toml", "mesh.elements", "many"),
    ("modes", "models/damaren1998.toml", "tip2.mass", "0.5kg"),
]


@pytest.mark.parametrize("command,target,key,text", SET_TEXT)
def test_set_text_that_is_not_toml(tree, capsys, command, target, key, text):
    """One line naming --set KEY, what was expected (the check's own words) and how to write it."""
    extra = ["-o", tree / "out.h5", "--quiet"] if command == "run" else []
    code, _, err = cli([command, tree / target, "--set", f"{key}={text}", *extra], capsys)
    assert_one_line(code, err, key, f"--set {key}={text} is not a TOML value", f"e.g. --set {key}=")
    assert not (tree / "out.h5").exists()


#: (command, file, key, TOML value of the wrong kind, the kind the hint names)
SET_KINDS = [
    ("run", "scenarios/liu2016_open_loop.toml", "solver.dt", "true", "a number"),
    ("run", "scenarios/liu2016_open_loop.toml", "solver.dt", '"0.001"', "a number"),
    ("run", "scenarios/liu2016_open_loop.toml", "solver.t_end", "[1.0]", "a number"),
    ("run", "scenarios/liu2016_open_loop.toml", "outputs.channels", '"hub_angle"', "an array"),
    ("run", "scenarios/liu2016_open_loop.toml", "outputs.every", "2.5", "a whole number"),
    ("modes", "models/liu2016.toml", "mesh.elements", "1.5", "a whole number"),
    ("modes", "models/liu2016.toml", "hub.inertia", "false", "a number"),
]


@pytest.mark.parametrize("command,target,key,value,kind", SET_KINDS)
def test_set_value_of_the_wrong_kind(tree, capsys, command, target, key, value, kind):
    """A TOML value of the wrong kind (a boolean, a quoted number, ...): the line names it and shows the right one."""
    extra = ["-o", tree / "out.h5", "--quiet"] if command == "run" else []
    code, _, err = cli([command, tree / target, "--set", f"{key}={value}", *extra], capsys)
    assert_one_line(code, err, f"--set {key}={value} is a TOML", f"{kind} is written", f"e.g. --set {key}=")


def test_set_value_of_the_right_kind_out_of_range(tree, capsys):
    """A number where a number is wanted, but out of range: the check's own line, no hint about writing numbers."""
    path = tree / "scenarios" / "liu2016_open_loop.toml"
    for value in ("0", "-1", "1.5"):  # not > 0; not > 0; does not divide t_end
        code, _, err = cli(["run", path, "--set", f"solver.dt={value}", "-o", tree / "out.h5"], capsys)
        assert_one_line(code, err, "solver.dt")
        assert "is written" not in err


def test_set_text_where_text_is_expected(tree, capsys):
    """An unknown name given as bare text gets the name check's line, without a misleading number hint."""
    path = tree / "scenarios" / "liu2016_force_regulation.toml"
    code, _, err = cli(["run", path, "--set", "controller.name=pasive_pd", "-o", tree / "out.h5"], capsys)
    assert_one_line(code, err, "controller.name", "did you mean 'passive_pd'")
    assert "TOML" not in err


# --------------------------------------------------------------------------- sweep and history output paths

def test_sweep_output_path_faults(tree, capsys, shared):
    """The -o faults of flexsim run, met by flexsim sweep before a point is evaluated (seeded variants); a run
    archive or a measurement at -o is not a sweep for --overwrite to discard: it needs --force."""
    from flexsim.files import archive
    from flexsim.result import Result

    rng = random.Random(SEED)
    (tree / "plain.txt").write_text("not an archive")
    (tree / "notes.hdf5").write_text("not an archive")
    archive.write(Result(time=np.linspace(0, 1, 3), channels={"hub_angle": np.zeros(3)},
                         metadata={"name": "run", "arm": "constrained_single_link"}), tree / "run.h5")
    shutil.copyfile(shared / "data" / "example_damped.h5", tree / "measured.h5")
    faults = [(tree, "is a directory"), (tree / "models", "is a directory"),
              (tree / "plain.txt" / "a" / "x.h5", "regular file"),
              (tree / "missing" / "deeper" / "x.h5", "does not exist"),
              (tree / "notes.hdf5", "--force"), (tree / "run.h5", "--force"), (tree / "measured.h5", "--force")]
    faults += [(tree / f"x{suffix}", "suffix") for suffix in rng.sample([".csv", ".png", ".json", ".txt", ""], 3)]
    sweep = ["sweep", tree / "models" / "liu2016.toml", "--vary", "link.EI", "--values", "2:3:2", "--quiet",
             "--jobs", "1"]
    for output, named in faults:
        assert_one_line(*cli(sweep + ["-o", output], capsys)[::2], str(output), named)
        if output.name in ("run.h5", "measured.h5"):  # --overwrite discards other sweeps only
            assert_one_line(*cli(sweep + ["-o", output, "--overwrite"], capsys)[::2], str(output), named)
    assert (tree / "notes.hdf5").read_text() == "not an archive"
    assert not list(tree.glob("*.png"))
