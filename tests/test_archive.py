"""HDF5 result archives: round trip, determinism, refusals, atomic writes; info and export commands."""

from __future__ import annotations

import argparse
import fnmatch
import json

import h5py
import numpy as np
import pytest

from flexsim.cli import export, info
from flexsim.errors import ArchiveError, FlexsimError
from flexsim.files import archive, measurement, modelfile
from flexsim.files.archive import writer
from flexsim.result import Result
from flexsim.simulate import driver as simulate

# Entries that differ between two writes of the same result (docs/archive.md, "Determinism").
TIMING = {("/", "created"), ("/provenance", "wall_time")}


def command(module, argv: list[str]) -> int:
    """Run a sub-command as ``flexsim.cli.main`` would, through the module's own ``add_parser``."""
    parser = argparse.ArgumentParser(prog="flexsim")
    module.add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(argv)
    return args.func(args)


def make_result(n: int = 101, arm: str = "constrained_single_link") -> Result:
    """A run with full-mantissa values (seeded), two fields, one with coordinates, and solver metadata."""
    rng = np.random.default_rng(20160401)
    time = np.linspace(0.0, 0.5, n)
    channels = {
        "hub_torque": 0.2 * np.sin(7.0 * time),
        "hub_angle": rng.standard_normal(n) * 1e-3,
        "contact_force": rng.standard_normal(n),
        "root_moment": rng.standard_normal(n) / 3.0,
        "hub_rate": rng.standard_normal(n) * np.pi,
    }
    nodes = np.linspace(0.0, 0.9, 5)
    return Result(
        time=time,
        channels=channels,
        params={"link.length": 0.9, "link.mass_per_length": 0.405, "link.EI": 2.9046, "hub.inertia": 0.01,
                "mesh.elements": 4},
        success=True,
        message="finished",
        metadata={
            "name": "step",
            "arm": arm,
            "flexsim_version": "0.1.0",
            "solver": {"backend": "custom", "integrator": "newmark", "dt": 0.005, "t_end": 0.5, "elements": 4},
            "stats": {"steps": 100, "factorizations": 1, "wall_time": 0.00123},
            "wall_time": 0.0042,
            "scenario_text": 'model = "models/liu2016.toml"\n[time]\nend = 0.5\n',
            "model_text": "arm = \"constrained_single_link\"\n",
            "command_line": "flexsim run scenarios/step.toml",
            "seed": 7,
            "field_coordinates": {"deflection": nodes},
        },
        fields={"deflection": rng.standard_normal((n, 5)), "state.q": rng.standard_normal((n, 9)),
                "state.z": np.zeros((n, 0))},
    )


@pytest.fixture
def written(tmp_path):
    """(result, path) of a result written as tmp_path/step.h5."""
    result = make_result()
    return result, archive.write(result, tmp_path / "step.h5")


def assert_bit_equal(a: np.ndarray, b: np.ndarray) -> None:
    assert a.dtype == b.dtype == np.float64
    assert a.shape == b.shape
    assert a.tobytes() == b.tobytes()


# --------------------------------------------------------------------------- round trip and layout


def test_round_trip_is_bit_identical(written):
    result, path = written
    back = archive.load(path).to_result()
    assert_bit_equal(back.time, result.time)
    assert list(back.channels) == list(result.channels)
    for name in result.channels:
        assert_bit_equal(back.channels[name], result.channels[name])
    assert back.units == result.units and back.roles == result.roles
    assert back.params == result.params and type(back.params["mesh.elements"]) is int
    assert (back.success, back.message) == (result.success, result.message)
    for name in result.fields:
        assert_bit_equal(back.fields[name], result.fields[name])
    assert_bit_equal(back.metadata["field_coordinates"]["deflection"], result.metadata["field_coordinates"]["deflection"])
    for key, value in result.metadata.items():
        if key != "field_coordinates":
            assert back.metadata[key] == value, key


def test_archive_attributes_and_layout(written):
    result, path = written
    run = archive.load(path)
    assert (run.name, run.arm, run.completed, run.success) == ("step", "constrained_single_link", True, True)
    assert run.units["contact_force"] == "N" and run.roles["hub_torque"] == "input"
    assert run.field_units == {"deflection": "m", "state.q": "", "state.z": ""}
    with h5py.File(path) as f:
        assert f.attrs["format"] == "flexsim.archive" and f.attrs["format_version"] == 1
        assert f["time"].attrs["unit"] == "s"
        assert f["fields/deflection_coordinates"].attrs["unit"] == "m"
        assert json.loads(f["provenance"].attrs["solver"]) == result.metadata["solver"]
        assert f["provenance"].attrs["scenario_text"] == result.metadata["scenario_text"]
        assert f["provenance"].attrs["wall_time"].dtype == np.float64
        assert all(key in f.attrs for key in ("created", "git_commit", "platform", "success", "message"))
    assert run.metadata["created"].endswith("Z") and "numpy" in run.metadata["platform"]


def test_simulated_run_round_trips(tmp_path, liu_model_path):
    spec = modelfile.load(liu_model_path).with_overrides({"mesh.elements": 4})
    model = modelfile.build(spec)
    result = simulate.simulate(model, {"hub_torque": lambda t: 0.05 * np.minimum(t, 0.05)}, 0.1, 0.001, keep_states=True)
    path = archive.write(result, tmp_path / "liu.h5", provenance={"arm": model.arm, "model_text": spec.text})
    back = archive.load(path).to_result()
    for name in result.channels:
        assert_bit_equal(back.channels[name], result.channels[name])
    assert back.metadata["solver"] == result.metadata["solver"]
    assert back.metadata["model_text"] == spec.text


def _contents(path) -> dict:
    """Every dataset (bytes, dtype) and attribute of a file, by (object, name)."""
    out = {}
    with h5py.File(path) as f:
        def visit(name, obj):
            where = "/" + name if name else "/"
            for key, value in obj.attrs.items():
                out[(where, key)] = value
            if isinstance(obj, h5py.Dataset):
                out[(where, None)] = repr((obj.dtype.str, obj.shape, obj[()].tobytes()))
        visit("", f)
        f.visititems(visit)
    return out


def test_two_writes_are_equal_apart_from_timestamps(tmp_path):
    result = make_result()
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    first = _contents(archive.write(result, tmp_path / "a" / "step.h5"))
    result.metadata["wall_time"] = 9.9  # a second run takes another wall time ...
    result.metadata["stats"] = {**result.metadata["stats"], "wall_time": 8.8}  # ... and its stats say so
    second = _contents(archive.write(result, tmp_path / "b" / "step.h5"))
    assert first.keys() == second.keys()
    differing = {key for key in first if repr(first[key]) != repr(second[key])}
    assert ("/provenance", "wall_time") in differing  # the comparison sees attribute values
    assert differing <= TIMING | {("/provenance", "stats")}
    stats = [json.loads(c[("/provenance", "stats")]) for c in (first, second)]
    assert {k: v for k, v in stats[0].items() if k != "wall_time"} == {k: v for k, v in stats[1].items() if k != "wall_time"}


def test_same_result_same_second_gives_the_same_bytes(tmp_path, monkeypatch):
    # stronger than the content check above: nothing in the file is random or timestamped but `created`
    monkeypatch.setattr(writer, "_utc_now", lambda: "2016-04-01T00:00:00Z")
    result = make_result()
    files = []
    for sub in ("a", "b"):
        (tmp_path / sub).mkdir()
        files.append(archive.write(result, tmp_path / sub / "step.h5").read_bytes())
    assert files[0] == files[1]


# --------------------------------------------------------------------------- refusals


def _edit(path, **attrs) -> None:
    with h5py.File(path, "r+") as f:
        for key, value in attrs.items():
            if value is None:
                del f.attrs[key]
            else:
                f.attrs[key] = value


def _truncate_channel(path) -> None:
    with h5py.File(path, "r+") as f:
        values = f["channels/contact_force"][:-1]
        del f["channels/contact_force"]
        f["channels"].create_dataset("contact_force", data=values)


BROKEN = {
    "missing": (lambda p: p.unlink(), "file not found"),
    "not-hdf5": (lambda p: p.write_text("time [s],hub_angle [rad]\n0.0,0.0\n"), r"not an HDF5 file \(starts with b'time \[s\]'"),
    "empty": (lambda p: p.write_bytes(b""), "not an HDF5 file"),
    "truncated": (lambda p: p.write_bytes(p.read_bytes()[:2000]), "HDF5 file cannot be read"),
    "measurement": (lambda p: _edit(p, format="flexsim.measurement"), "not a flexsim archive .*measurement file"),
    "no-format": (lambda p: _edit(p, format=None), r"not a flexsim archive \(format = None"),
    "version": (lambda p: _edit(p, format_version=np.int64(2)), "unknown format_version 2"),
    "not-completed": (lambda p: _edit(p, completed=np.bool_(False)), "incomplete archive: the run that wrote it did not finish"),
    "no-completed": (lambda p: _edit(p, completed=None), "incomplete archive: the run that wrote it did not finish"),
    "length": (_truncate_channel, "channel length mismatch: /channels/contact_force has 100 samples, /time has 101"),
}


@pytest.mark.parametrize("damage,match", BROKEN.values(), ids=BROKEN.keys())
def test_load_refuses_broken_files_naming_file_and_fault(written, damage, match):
    _, path = written
    damage(path)
    with pytest.raises(ArchiveError, match=match) as info_:
        archive.load(path)
    message = str(info_.value)
    assert message.startswith(str(path)) and "\n" not in message


def test_incomplete_archive_can_still_be_inspected(written):
    _, path = written
    _edit(path, completed=np.bool_(False))
    run = archive.load(path, allow_incomplete=True)
    assert not run.completed and run.time.size == 101


# --------------------------------------------------------------------------- atomic writes


@pytest.mark.parametrize("exc", [RuntimeError("disk on fire"), KeyboardInterrupt()], ids=["error", "interrupt"])
@pytest.mark.parametrize("existing", [False, True], ids=["new", "overwrite"])
def test_failure_in_the_middle_leaves_no_file_and_no_temp(tmp_path, monkeypatch, exc, existing):
    target = tmp_path / "step.h5"
    if existing:
        archive.write(make_result(), target)
    before = target.read_bytes() if existing else None

    def explode(f, plan):
        assert archive.temporary_path(target).exists()  # we really are in the middle of writing
        raise exc

    monkeypatch.setattr(writer, "_write_fields", explode)
    with pytest.raises(type(exc)):
        archive.write(make_result(), target)
    assert sorted(p.name for p in tmp_path.iterdir()) == (["step.h5"] if existing else [])
    if existing:
        assert target.read_bytes() == before


def test_temporary_name_is_hidden_pid_tagged_and_git_ignored(tmp_path):
    tmp = archive.temporary_path(tmp_path / "step.h5")
    assert tmp.parent == tmp_path and tmp.name.startswith(".step.h5.tmp-")
    assert fnmatch.fnmatch(tmp.name, "*.h5.tmp*")  # the pattern in .gitignore


@pytest.mark.parametrize("edit,match", [
    (lambda r: r.metadata.update(solver={"f": object()}), "metadata 'solver': cannot be stored as JSON"),
    (lambda r: r.channels.update({"a/b": r.time}), "channel 'a/b': is not a valid name"),
    (lambda r: r.fields.update(bad=np.zeros(3)), r"field bad: has shape \(3,\); expected \(101, k\)"),
    (lambda r: r.metadata["field_coordinates"].update(deflection=np.zeros(4)), r"have shape \(4,\); expected \(5,\)"),
], ids=["json", "slash", "field-shape", "coordinates"])
def test_unstorable_results_are_refused_before_a_file_is_made(tmp_path, edit, match):
    result = make_result()
    edit(result)
    with pytest.raises(ArchiveError, match=match):
        archive.write(result, tmp_path / "step.h5")
    assert list(tmp_path.iterdir()) == []


def test_missing_directory_is_a_user_error(tmp_path):
    with pytest.raises(ArchiveError, match="does not exist; create it first"):
        archive.write(make_result(), tmp_path / "nowhere" / "step.h5")


# --------------------------------------------------------------------------- flexsim info


def test_info_prints_provenance_and_channels(written, capsys):
    result, path = written
    assert command(info, ["info", str(path)]) == 0
    out = capsys.readouterr().out
    for text in ("name        step", "completed   yes", "status      success: finished", "flexsim     0.1.0",
                 "integrator  newmark", "link.EI", "2.9046", "command     flexsim run scenarios/step.toml",
                 "deflection  shape (101, 5) [m] with coordinates [m]", "seed  7"):
        assert text in out, text
    assert "\n    [time]\n    end = 0.5\n" in out  # scenario text, indented
    line = next(l for l in out.splitlines() if l.lstrip().startswith("contact_force"))
    values = result.channels["contact_force"]
    k = int(np.argmax(np.abs(values)))
    assert line.split()[1:] == ["[N]", "output", f"{values[-1]:.5g}", f"{values[k]:.5g}", f"{result.time[k]:.5g}"]


def test_info_shows_an_incomplete_archive(written, capsys):
    _, path = written
    _edit(path, completed=np.bool_(False))
    command(info, ["info", str(path)])
    assert "completed   NO: the run that wrote it did not finish" in capsys.readouterr().out


# --------------------------------------------------------------------------- flexsim export


@pytest.mark.parametrize("suffix", [".h5", ".csv"])
def test_export_to_measurement_loses_nothing(written, tmp_path, suffix, capsys):
    result, path = written
    out = tmp_path / f"step{suffix}"
    assert command(export, ["export", str(path), "-o", str(out), "--noise-std", "contact_force=0.01"]) == 0
    assert "left out, not in the measurement format: hub_rate" in capsys.readouterr().out
    m = measurement.read(out)
    # both encodings are exact: HDF5 stores float64, the CSV writer uses repr (shortest round-tripping form)
    assert_bit_equal(np.asarray(m.time), result.time)
    assert list(m.channels) == ["hub_torque", "hub_angle", "contact_force", "root_moment"]
    for name, channel in m.channels.items():
        assert_bit_equal(np.asarray(channel.values), result.channels[name])
        assert (channel.unit, channel.role) == (result.units[name], result.roles[name])
    assert m.channels["contact_force"].noise_std == 0.01 and m.channels["hub_angle"].noise_std is None
    assert m.parameters == {k: v for k, v in result.params.items() if k != "mesh.elements"}
    assert m.arm == "constrained_single_link" and "run 'step'" in m.description
    assert m == measurement.from_result(result, m.arm, description=m.description, noise_std={"contact_force": 0.01})


@pytest.mark.parametrize("item", ["contact_force", "contact_force=-1", "=0.1", "contact_force=abc", "contact_force=nan"])
def test_export_rejects_bad_noise_std(written, tmp_path, item):
    _, path = written
    with pytest.raises(FlexsimError, match="--noise-std .*expected CHANNEL=VALUE"):
        command(export, ["export", str(path), "-o", str(tmp_path / "m.h5"), "--noise-std", item])


def test_export_of_an_arm_without_measurement_format_is_refused(tmp_path):
    path = archive.write(make_result(arm="test_rig"), tmp_path / "rig.h5")
    with pytest.raises(ArchiveError, match=r"rig.h5: arm: 'test_rig' has no measurement format; known arms"):
        command(export, ["export", str(path), "-o", str(tmp_path / "m.csv")])
    assert not (tmp_path / "m.csv").exists()


def test_export_names_noise_std_of_a_channel_left_out(written, tmp_path):
    _, path = written
    with pytest.raises(FlexsimError, match="--noise-std hub_rate: not a channel of the exported measurement; it has hub_torque"):
        command(export, ["export", str(path), "-o", str(tmp_path / "m.h5"), "--noise-std", "hub_rate=0.1"])


@pytest.mark.parametrize("scenario_text,metadata,expected", [
    ("[initial]\nstate = \"equilibrium\"\ncontact_force = 1.0\n", {}, "equilibrium"),
    ("[initial]\nstate = \"equilibrium\"\n", {"initial_state": "rest"}, "rest"),  # metadata first
    ("not = [toml", {}, "rest"),
], ids=["scenario", "metadata", "unreadable"])
def test_export_records_the_initial_state_of_the_run(tmp_path, scenario_text, metadata, expected):
    result = make_result()
    result.metadata.update(scenario_text=scenario_text, **metadata)
    path = archive.write(result, tmp_path / "step.h5")
    command(export, ["export", str(path), "-o", str(tmp_path / "m.h5")])
    assert measurement.read(tmp_path / "m.h5").initial_state == expected
