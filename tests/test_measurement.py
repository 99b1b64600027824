"""Tests of flexsim.measurement: the shared examples, round trips, and every rejection."""

from __future__ import annotations

import dataclasses
import os
import re
from decimal import Decimal
from pathlib import Path

import h5py
import numpy as np
import pytest

from flexsim.files import measurement as M
from flexsim.errors import MeasurementFormatError
from flexsim.files.measurement import Channel, Measurement
from flexsim.result import Result

SHARED = Path(os.environ.get("FLEXSIM_SHARED", Path(__file__).resolve().parents[2] / "shared"))
EXAMPLE = SHARED / "data" / "example_damped"
needs_example = pytest.mark.skipif(
    not (EXAMPLE.with_suffix(".h5").is_file() and EXAMPLE.with_suffix(".csv").is_file()),
    reason=f"shared example {EXAMPLE}.h5/.csv not found (set FLEXSIM_SHARED to the shared/ directory)",
)


def same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    """True if `a` and `b` are float64 arrays with identical bit patterns (tells -0.0 from 0.0)."""
    return a.dtype == b.dtype == np.float64 and a.shape == b.shape and np.array_equal(a.view(np.uint64), b.view(np.uint64))


@pytest.fixture
def measurement() -> Measurement:
    """Small measurement whose floats need all 17 digits, plus -0.0, a subnormal and huge values."""
    rng = np.random.default_rng(20240601)
    n = 50
    time = np.cumsum(rng.uniform(1e-4, 1e-3, n))
    angle = rng.normal(0.0, 1e-3, n)
    angle[:3] = (-0.0, 5e-324, 1e300)
    return Measurement(
        time=time,
        channels={
            "hub_torque": Channel("hub_torque", rng.normal(size=n), "N m"),
            "hub_angle": Channel("hub_angle", angle, "rad", noise_std=1e-5 / 3),
            "contact_force": Channel("contact_force", rng.normal(size=n), "N", "output", 0.1 + 0.2),
        },
        arm="constrained_single_link",
        description="synthetic; 'quoted' = with equals, commas, and ünïcode",
        initial_state="equilibrium",
        input_hold="zero_order",
        parameters={"link.EI": 2.9046 / 3, "link.length": 0.9, "hub.inertia": 0.1 + 0.2},
    )


# --------------------------------------------------------------------------- shared example


def printed_bound(cell: str, value: float) -> float:
    """Half a unit in the last printed digit of `cell`, plus the float rounding of `value`."""
    exponent = Decimal(cell.strip()).as_tuple().exponent
    return 0.5 * 10.0**exponent + abs(value) * np.finfo(float).eps


@needs_example
def test_example_encodings_hold_the_same_content():
    h5 = M.read(EXAMPLE.with_suffix(".h5"))
    csv = M.read(EXAMPLE.with_suffix(".csv"))
    assert h5.arm == csv.arm == "constrained_single_link"
    assert h5.description == csv.description and h5.initial_state == csv.initial_state == "rest"
    assert h5.input_hold == csv.input_hold == "linear"  # neither file says: the default
    assert h5.parameters == csv.parameters == {
        "link.length": 0.9, "link.mass_per_length": 0.405, "link.EI": 2.9046, "hub.inertia": 0.01,
    }
    assert h5.inputs == csv.inputs == ["hub_torque"]
    assert h5.outputs == csv.outputs == ["hub_angle", "contact_force", "root_moment"]
    noise = {name: c.noise_std for name, c in h5.channels.items()}
    assert noise == {name: c.noise_std for name, c in csv.channels.items()}
    assert noise == {"hub_torque": None, "hub_angle": 1e-5, "contact_force": 2e-3, "root_moment": 2e-3}
    assert {c.unit for c in h5.channels.values()} == {"N m", "rad", "N"}
    # Time and channels agree to the CSV's printed precision, cell by cell (the CSV is
    # parsed here independently of the reader, to know how many digits each cell has).
    lines = [line for line in EXAMPLE.with_suffix(".csv").read_text().splitlines() if not line.startswith("#")]
    names = [cell.split(" [")[0] for cell in lines[0].split(",")]
    cells = [line.split(",") for line in lines[1:]]
    assert len(cells) == h5.time.size == 6001
    for j, name in enumerate(names):
        expected = h5.time if name == "time" else h5.values(name)
        got = csv.time if name == "time" else csv.values(name)
        bound = np.array([printed_bound(row[j], x) for row, x in zip(cells, expected)])
        assert np.all(np.abs(got - expected) <= bound), name


@needs_example
def test_example_time_base():
    m = M.read(EXAMPLE.with_suffix(".h5"))
    # Sampled at 2 kHz over 0 ... 3 s (data/README.md); rtol is a few rounding errors of i/2000.
    np.testing.assert_allclose(m.time, np.arange(6001) / 2000.0, rtol=1e-14, atol=0)


# --------------------------------------------------------------------------- round trips


@pytest.mark.parametrize("suffix", [".h5", ".hdf5", ".csv"], ids=["h5", "hdf5", "csv"])
def test_round_trip_is_bit_exact(tmp_path, measurement, suffix):
    path = tmp_path / f"m{suffix}"
    M.write(measurement, path)
    back = M.read(path)
    assert back == measurement
    assert back.source == str(path)
    assert same_bits(back.time, measurement.time)
    for name, channel in measurement.channels.items():
        assert same_bits(back.values(name), channel.values), name
        assert back.channels[name].noise_std == channel.noise_std  # float ==: exact
    assert back.parameters == measurement.parameters
    assert list(tmp_path.iterdir()) == [path]  # no temporary file left behind


@needs_example
@pytest.mark.parametrize("suffix", [".h5", ".csv"], ids=["h5", "csv"])
def test_example_rewritten_is_bit_exact(tmp_path, suffix):
    original = M.read(EXAMPLE.with_suffix(".h5"))
    M.write(original, tmp_path / f"copy{suffix}")
    back = M.read(tmp_path / f"copy{suffix}")
    assert back == original
    assert all(same_bits(back.values(n), original.values(n)) for n in original.channels)


def test_read_goes_by_content_not_extension(tmp_path, measurement):
    M.write(measurement, tmp_path / "m.h5")
    M.write(measurement, tmp_path / "m.csv")
    (tmp_path / "m.h5").rename(tmp_path / "hdf5_named.csv")
    (tmp_path / "m.csv").rename(tmp_path / "csv_without_extension")
    assert M.read(tmp_path / "hdf5_named.csv") == measurement
    assert M.read(tmp_path / "csv_without_extension") == measurement


# --------------------------------------------------------------------------- writing


def test_write_rejects_unknown_extension(tmp_path, measurement):
    with pytest.raises(MeasurementFormatError, match=r"m\.txt: extension: '\.txt' is not known; use one of"):
        M.write(measurement, tmp_path / "m.txt")
    assert list(tmp_path.iterdir()) == []


def test_write_csv_rejects_multiline_description(tmp_path, measurement):
    m = dataclasses.replace(measurement, description="two\nlines")
    with pytest.raises(MeasurementFormatError, match=r"description: holds a line break"):
        M.write(m, tmp_path / "m.csv")
    M.write(m, tmp_path / "m.h5")  # HDF5 attributes hold any text
    assert M.read(tmp_path / "m.h5").description == "two\nlines"


@pytest.mark.parametrize("suffix, writer", [(".h5", "_write_hdf5"), (".csv", "_write_csv")], ids=["h5", "csv"])
def test_failed_write_leaves_old_file_and_no_partial_file(tmp_path, monkeypatch, measurement, suffix, writer):
    path = tmp_path / f"m{suffix}"
    M.write(measurement, path)
    before = path.read_bytes()

    def half_then_fail(m, target):
        target.write_bytes(b"half a file")
        raise OSError("disk full")

    monkeypatch.setattr(M, writer, half_then_fail)
    with pytest.raises(OSError, match="disk full"):
        M.write(dataclasses.replace(measurement, description="new"), path)
    assert path.read_bytes() == before
    assert list(tmp_path.iterdir()) == [path]


# --------------------------------------------------------------------------- the data classes


def test_defaults_roles_and_accessors(measurement):
    assert measurement.inputs == ["hub_torque"]
    assert measurement.outputs == ["hub_angle", "contact_force"]
    assert Channel("joint_torque_2", [0.0], "N m").role == "input"
    assert Channel("tip_x", [0.0], "m").role == "output"
    with pytest.raises(KeyError, match=r"no channel 'root_moment'; it has 'hub_torque', 'hub_angle'"):
        measurement.values("root_moment")


def test_measurement_is_frozen(measurement):
    with pytest.raises(dataclasses.FrozenInstanceError):
        measurement.arm = "two_link"
    with pytest.raises(ValueError, match="read-only"):
        measurement.time[0] = 1.0
    with pytest.raises(ValueError, match="read-only"):
        measurement.values("hub_angle")[0] = 1.0


def test_channels_are_kept_in_format_order():
    t = [0.0, 1.0]
    m = Measurement(t, [Channel("root_moment", t, "N m"), Channel("hub_torque", t, "N m")], "constrained_single_link")
    assert list(m.channels) == ["hub_torque", "root_moment"]


@pytest.mark.parametrize(
    "change, match",
    [
        ({"arm": "one_link"}, r"^measurement: arm: unknown arm 'one_link'; known: 'constrained_single_link', 'two_link'"),
        ({"time": [0.0, 1.0, 1.0]}, r"^measurement: time: not strictly increasing at index 2"),
        ({"channels": {"tip_x": Channel("tip_x", [0.0, 1.0, 2.0], "m")}},
         r"^measurement: channel tip_x: unknown channel name for arm 'constrained_single_link'"),
        ({"parameters": {"link1.EI": 1.0}}, r"^measurement: parameter link1.EI: unknown parameter name"),
    ],
    ids=["arm", "time", "channel-of-other-arm", "parameter-of-other-arm"],
)
def test_constructor_validates(change, match):
    fields = {"time": [0.0, 1.0, 2.0], "arm": "constrained_single_link",
              "channels": {"hub_angle": Channel("hub_angle", [0.0, 1.0, 2.0], "rad")}} | change
    with pytest.raises(MeasurementFormatError, match=match):
        Measurement(**fields)


def test_two_link_measurement(tmp_path):
    t = np.linspace(0.0, 1.0, 5)
    m = Measurement(
        t, [Channel(name, np.sin(t), unit) for name, unit in M.ARM_CHANNELS["two_link"].items()], "two_link",
        parameters={name: 1.0 for name in M.ARM_PARAMETERS["two_link"]},
    )
    assert m.inputs == ["joint_torque_1", "joint_torque_2"] and len(m.parameters) == 14
    M.write(m, tmp_path / "two.csv")
    assert M.read(tmp_path / "two.csv") == m


# --------------------------------------------------------------------------- from_result


@pytest.fixture
def result() -> Result:
    t = np.linspace(0.0, 0.1, 11)
    return Result(
        time=t,
        channels={"hub_torque": 0.5 * t, "hub_angle": t**2, "hub_rate": 2 * t, "contact_force": 3 * t},
        params={"link.EI": 2.9046, "link.length": 0.9, "damping.c_kv": 2.5e-3},
    )


def test_from_result_keeps_format_channels_and_parameters(result):
    m = M.from_result(result, "constrained_single_link", "simulated", noise_std={"hub_angle": 1e-5})
    assert list(m.channels) == ["hub_torque", "hub_angle", "contact_force"]  # hub_rate is not a format channel
    assert m.inputs == ["hub_torque"] and m.channels["hub_angle"].noise_std == 1e-5
    assert m.channels["contact_force"].noise_std is None and m.channels["hub_torque"].unit == "N m"
    assert m.parameters == {"link.length": 0.9, "link.EI": 2.9046}  # effect parameters are left out
    assert m.description == "simulated" and m.source is None
    assert same_bits(m.values("hub_angle"), result.channels["hub_angle"])


@pytest.mark.parametrize("suffix", [".h5", ".csv"], ids=["h5", "csv"])
def test_to_measurement_file(tmp_path, result, suffix):
    written = M.to_measurement_file(result, tmp_path / f"run{suffix}", "constrained_single_link", input_hold="zero_order")
    back = M.read(tmp_path / f"run{suffix}")
    assert back == written and back.input_hold == "zero_order"


@pytest.mark.parametrize(
    "options, match",
    [
        ({"channels": ["hub_rate"]}, r"channel hub_rate: unknown channel name for arm 'constrained_single_link'"),
        ({"channels": ["root_moment"]}, r"channel root_moment: not in the result; it has 'hub_torque'"),
        ({"noise_std": {"hub_rate": 1.0}}, r"noise_std hub_rate: names no exported channel"),
        ({"arm": "three_link"}, r"arm: unknown arm 'three_link'"),
    ],
    ids=["non-format-channel", "missing-channel", "noise-of-missing-channel", "arm"],
)
def test_from_result_rejects(result, options, match):
    options = {"arm": "constrained_single_link"} | options
    with pytest.raises(MeasurementFormatError, match=match):
        M.from_result(result, **options)


def test_from_failed_result_warns(result):
    failed = dataclasses.replace(result, success=False, message="step size too small")
    with pytest.warns(UserWarning, match="exporting a failed run \\(step size too small\\)"):
        M.from_result(failed, "constrained_single_link")


# --------------------------------------------------------------------------- rejections: whole files


def valid_h5(path: Path) -> Path:
    t = np.array([0.0, 1e-3, 2e-3])
    M.write(Measurement(t, [Channel("hub_torque", t, "N m")], "constrained_single_link"), path)
    return path


@pytest.mark.parametrize(
    "name, content, match",
    [
        ("empty.h5", b"", r"empty\.h5: file: is empty \(0 bytes\)"),
        ("empty.csv", b"", r"empty\.csv: file: is empty \(0 bytes\)"),
        ("text.h5", b"hello, this is text\n", r"text\.h5: file: is not HDF5 \(no HDF5 signature"),
        ("csv_named.h5", b"# format = flexsim.measurement\n", r"csv_named\.h5: file: is not HDF5 .*name it \.csv"),
        ("binary.dat", bytes(range(256)), r"binary\.dat: file: neither HDF5 nor UTF-8 text"),
        ("other.csv", b"a,b\n1,2\n", r"other\.csv: file: neither HDF5 nor a CSV measurement \(first line 'a,b'\)"),
    ],
    ids=["empty-h5", "empty-csv", "text-named-h5", "csv-named-h5", "binary", "foreign-csv"],
)
def test_rejects_file(tmp_path, name, content, match):
    (tmp_path / name).write_bytes(content)
    with pytest.raises(MeasurementFormatError, match=match):
        M.read(tmp_path / name)


def test_rejects_truncated_hdf5(tmp_path):
    path = valid_h5(tmp_path / "cut.h5")
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(MeasurementFormatError, match=r"cut\.h5: file: HDF5 file cannot be read \(.*\); it is damaged"):
        M.read(path)


def test_rejects_missing_file(tmp_path):
    with pytest.raises(MeasurementFormatError, match=r"nowhere\.h5: file: not found"):
        M.read(tmp_path / "nowhere.h5")


def test_message_is_one_line(tmp_path):
    path = valid_h5(tmp_path / "cut.h5")
    path.write_bytes(path.read_bytes()[:1000])
    with pytest.raises(MeasurementFormatError) as info:
        M.read(path)
    assert "\n" not in str(info.value)


# --------------------------------------------------------------------------- rejections: HDF5 content


def h5_layout() -> dict:
    """Content of a small valid HDF5 measurement, as plain dicts a test can spoil."""
    t = np.array([0.0, 1e-3, 2e-3, 3e-3])
    return {
        "attrs": {"format": "flexsim.measurement", "format_version": 1, "arm": "constrained_single_link"},
        "time": t,
        "channels": {
            "hub_torque": [0.5 * t, {"unit": "N m", "role": "input"}],
            "hub_angle": [t**2, {"unit": "rad", "noise_std": 1e-5}],
        },
        "parameters": {"link.EI": 2.9046},
    }


def write_h5_layout(path: Path, layout: dict) -> Path:
    with h5py.File(path, "w") as f:
        f.attrs.update(layout["attrs"])
        if layout.get("time") is not None:
            f["time"] = layout["time"]
        if layout.get("channels") is not None:
            group = f.create_group("channels")
            for name, (values, attrs) in layout["channels"].items():
                group[name] = values
                group[name].attrs.update(attrs)
        if layout.get("parameters") is not None:
            f.create_group("parameters").attrs.update(layout["parameters"])
        for name, value in layout.get("extra", {}).items():
            f[name] = value
    return path


def _set(*keys_and_value):
    """Modifier setting layout[k1][k2]... = value."""
    *keys, value = keys_and_value

    def change(layout):
        target = layout
        for key in keys[:-1]:
            target = target[key]
        target[keys[-1]] = value
    return change


def _drop(*keys):
    """Modifier deleting layout[k1][k2]..."""
    def change(layout):
        target = layout
        for key in keys[:-1]:
            target = target[key]
        del target[keys[-1]]
    return change


H5_FAULTS = [
    (_set("attrs", "format", "hdf5.thing"), r"format: 'hdf5.thing' is not known; expected 'flexsim.measurement'", "format-unknown"),
    (_set("attrs", "format", "flexsim.archive"), r"format: 'flexsim.archive' is not known; .*read it with flexsim.files.archive.load", "format-archive"),
    (_drop("attrs", "format"), r"format: missing; a measurement file says format = 'flexsim.measurement'", "format-missing"),
    (_set("attrs", "format_version", 2), r"format_version: 2 is not known; this reader knows version 1 only", "version-2"),
    (_set("attrs", "format_version", "1.1"), r"format_version: 1.1 is not known", "version-text"),
    (_drop("attrs", "format_version"), r"format_version: missing; expected format_version = 1", "version-missing"),
    (_drop("attrs", "arm"), r"arm: missing; give arm = one of 'constrained_single_link', 'two_link'", "arm-missing"),
    (_set("attrs", "arm", "two_links"), r"arm: unknown arm 'two_links'; known: .*; did you mean 'two_link'\?", "arm-unknown"),
    (_set("attrs", "initial_state", "moving"), r"initial_state: 'moving' is not allowed; expected one of 'rest', 'equilibrium'", "initial-state"),
    (_set("attrs", "input_hold", "cubic"), r"input_hold: 'cubic' is not allowed; expected one of 'linear', 'zero_order'", "input-hold"),
    (_set("time", None), r"time: missing; expected dataset /time", "time-missing"),
    (_set("time", np.array([], dtype=float)), r"time: has 0 sample\(s\); a measurement needs at least 2", "time-empty"),
    (_set("time", np.zeros((4, 1))), r"time: has shape \(4, 1\); expected 1-D", "time-2d"),
    (_set("time", np.array([0.0, 1e-3, 1e-3, 3e-3])), r"time: not strictly increasing at index 2 \(t\[2\] = 0.001 s after t\[1\] = 0.001 s\)", "time-repeated"),
    (_set("time", np.array([0.0, 2e-3, 1e-3, 3e-3])), r"time: not strictly increasing at index 2", "time-decreasing"),
    (_set("time", np.array([0.0, np.nan, 2e-3, 3e-3])), r"time: nan at index 1 \(first non-finite value\)", "time-nan"),
    (_set("time", np.array(["a", "b", "c", "d"], dtype="S1")), r"time: has dtype \|S1; expected float64", "time-text"),
    (_set("channels", None), r"channels: missing; expected group /channels", "channels-missing"),
    (_set("channels", {}), r"channels: none; a measurement needs at least one of 'hub_torque'", "channels-empty"),
    (_set("channels", "hub_angle", 0, np.zeros(3)), r"channel hub_angle: has 3 samples; expected 4 like time", "length"),
    (_set("channels", "hub_angle", 0, np.array([0.0, 1.0, np.nan, np.nan])), r"channel hub_angle: nan at index 2 \(first non-finite value\); all values must be finite", "nan"),
    (_set("channels", "hub_torque", 0, np.array([0.0, -np.inf, 1.0, 1.0])), r"channel hub_torque: -inf at index 1", "inf"),
    (_set("channels", "hub_angel", [np.zeros(4), {"unit": "rad"}]),
     r"channel hub_angel: unknown channel name for arm 'constrained_single_link': 'hub_angel'; known: 'hub_torque', 'hub_angle', 'contact_force', 'root_moment', 'contact_force_reference'; did you mean 'hub_angle'\?",
     "channel-unknown"),
    (_drop("channels", "hub_angle", 1, "unit"), r"channel hub_angle: has no unit; give unit 'rad' \(units are never guessed\)", "unit-missing"),
    (_set("channels", "hub_angle", 1, "unit", "deg"), r"channel hub_angle: unit 'deg' does not match 'rad'", "unit-wrong"),
    (_set("channels", "hub_torque", 1, "unit", "Nm"), r"channel hub_torque: unit 'Nm' does not match 'N m'", "unit-spelling"),
    (_set("channels", "hub_angle", 1, "role", "sensor"), r"channel hub_angle: role: 'sensor' is not allowed; expected one of 'input', 'output'", "role"),
    (_set("channels", "hub_angle", 1, "noise_std", -1.0), r"channel hub_angle: noise_std: is -1.0; expected a finite value >= 0", "noise-negative"),
    (_set("channels", "hub_angle", 1, "noise_std", "small"), r"channel hub_angle: noise_std: 'small' is not a number", "noise-text"),
    (_set("parameters", "link.E", 2.0), r"parameter link.E: unknown parameter name for arm 'constrained_single_link': 'link.E'; known: 'link.length', 'link.mass_per_length', 'link.EI', 'hub.inertia'; did you mean 'link.EI'\?", "parameter-unknown"),
    (_set("parameters", "link.EI", "stiff"), r"parameter link.EI: 'stiff' is not a number", "parameter-text"),
]


@pytest.mark.parametrize("spoil, match", [f[:2] for f in H5_FAULTS], ids=[f[2] for f in H5_FAULTS])
def test_rejects_hdf5_content(tmp_path, spoil, match):
    layout = h5_layout()
    spoil(layout)
    path = write_h5_layout(tmp_path / "bad.h5", layout)
    with pytest.raises(MeasurementFormatError, match=rf"^{re.escape(str(path))}: {match}"):
        M.read(path)


def test_hdf5_defaults_when_not_given(tmp_path):
    layout = h5_layout()
    del layout["channels"]["hub_torque"][1]["role"]
    layout["parameters"] = None
    m = M.read(write_h5_layout(tmp_path / "m.h5", layout))
    assert (m.initial_state, m.input_hold, m.inputs, m.outputs) == ("rest", "linear", ["hub_torque"], ["hub_angle"])
    assert m.parameters == {} and m.description == ""


# --------------------------------------------------------------------------- rejections: CSV content


VALID_CSV = """\
# format = flexsim.measurement
# format_version = 1
# arm = constrained_single_link
# parameter.link.EI = 2.9046
# role.hub_torque = input
# noise_std.hub_angle = 1e-05
time [s],hub_torque [N m],hub_angle [rad]
0.0,0.0,0.0
0.001,0.5,0.25
0.002,1.0,0.5
"""

CSV_FAULTS = [
    ("flexsim.measurement", "other.thing", r"format: 'other.thing' is not known", "format-unknown"),
    ("# format = flexsim.measurement\n", "", r"format: missing", "format-missing"),
    ("format_version = 1", "format_version = 2", r"format_version: 2 is not known; this reader knows version 1 only", "version-2"),
    ("# arm = constrained_single_link\n", "", r"arm: missing; give arm = one of", "arm-missing"),
    ("arm = constrained_single_link", "arm = constrained_single_lnk", r"arm: unknown arm .*did you mean 'constrained_single_link'\?", "arm-unknown"),
    ("# role", "# initial_state = moving\n# role", r"initial_state: 'moving' is not allowed", "initial-state"),
    ("# role", "# input_hold = spline\n# role", r"input_hold: 'spline' is not allowed; expected one of 'linear', 'zero_order'", "input-hold"),
    ("# role", "# a free comment\n# role", r"line 5: '# a free comment' is not '# key = value'", "not-key-value"),
    ("# role", "# arm = two_link\n# role", r"line 5: key 'arm' repeated \(first on line 3\)", "key-repeated"),
    ("0.002,1.0,0.5", "0.0005,1.0,0.5", r"time: not strictly increasing at index 2", "time-decreasing"),
    ("0.001,0.5,0.25\n0.002,1.0,0.5\n", "", r"time: has 1 sample\(s\); a measurement needs at least 2", "one-row"),
    ("0.0,0.0,0.0\n0.001,0.5,0.25\n0.002,1.0,0.5\n", "", r"time: no samples; data rows follow the header", "no-rows"),
    ("time [s],hub_torque [N m],hub_angle [rad]\n0.0,0.0,0.0\n0.001,0.5,0.25\n0.002,1.0,0.5\n", "", r"header: missing", "no-header"),
    ("0.001,0.5,0.25", "0.001,abc,0.25", r"line 9, column 2 \(hub_torque\): 'abc' is not a number", "cell-text"),
    ("0.001,0.5,0.25", "0.001,0.5,", r"line 9, column 3 \(hub_angle\): '' is not a number", "cell-empty"),
    ("0.001,0.5,0.25", "0.001,0.5", r"line 9: has 2 cells; expected 3 like the header", "row-short"),
    ("0.001,0.5,0.25", "0.001,0.5,nan", r"channel hub_angle: nan at index 1 \(first non-finite value\)", "nan"),
    ("0.002,1.0,0.5", "0.002,inf,0.5", r"channel hub_torque: inf at index 2", "inf"),
    ("hub_angle [rad]", "hub_angle", r"channel hub_angle: has no unit; give unit 'rad' \(units are never guessed\)", "unit-missing"),
    ("hub_angle [rad]", "hub_angle []", r"channel hub_angle: has no unit", "unit-empty"),
    ("[rad]", "[deg]", r"channel hub_angle: unit 'deg' does not match 'rad'", "unit-wrong"),
    ("time [s]", "time [ms]", r"line 7, column 1: header cell 'time \[ms\]'; the first column must be 'time \[s\]'", "time-unit"),
    ("time [s],", "", r"line 7, column 1: header cell 'hub_torque \[N m\]'; the first column must be 'time \[s\]'", "time-not-first"),
    ("hub_angle [rad]", "hub_torque [N m]", r"line 7, column 3: column 'hub_torque' repeated", "column-repeated"),
    ("hub_angle [rad]", "hub_angle [rad] [deg]", r"line 7, column 3: header cell 'hub_angle \[rad\] \[deg\]' is not 'name \[unit\]'", "header-cell"),
    ("hub_angle", "hub_angel", r"channel hub_angel: unknown channel name .*; did you mean 'hub_angle'\?", "channel-unknown"),
    ("role.hub_torque = input", "role.hub_torque = actuator", r"channel hub_torque: role: 'actuator' is not allowed", "role"),
    ("# role", "# role.root_moment = output\n# role", r"line 5: role.root_moment: no column 'root_moment'; columns: 'hub_torque', 'hub_angle'", "role-no-column"),
    ("noise_std.hub_angle = 1e-05", "noise_std.hub_angle = -1e-05", r"channel hub_angle: noise_std: is -1e-05; expected a finite value >= 0", "noise-negative"),
    ("noise_std.hub_angle = 1e-05", "noise_std.hub_angle = low", r"line 6: noise_std.hub_angle: 'low' is not a number", "noise-text"),
    ("parameter.link.EI", "parameter.link.E", r"parameter link.E: unknown parameter name .*known: 'link.length', .*did you mean 'link.EI'\?", "parameter-unknown"),
    ("= 2.9046", "= stiff", r"line 4: parameter.link.EI: 'stiff' is not a number", "parameter-text"),
]


@pytest.mark.parametrize("old, new, match", [f[:3] for f in CSV_FAULTS], ids=[f[3] for f in CSV_FAULTS])
def test_rejects_csv_content(tmp_path, old, new, match):
    assert old in VALID_CSV, "test case does not apply to VALID_CSV"
    path = tmp_path / "bad.csv"
    path.write_text(VALID_CSV.replace(old, new))
    with pytest.raises(MeasurementFormatError, match=rf"^{re.escape(str(path))}: {match}"):
        M.read(path)


def test_csv_valid_and_defaults(tmp_path):
    path = tmp_path / "ok.csv"
    path.write_text(VALID_CSV.replace("# role.hub_torque = input\n", ""))
    m = M.read(path)
    assert (m.initial_state, m.input_hold, m.inputs, m.outputs) == ("rest", "linear", ["hub_torque"], ["hub_angle"])
    assert m.parameters == {"link.EI": 2.9046} and m.channels["hub_angle"].noise_std == 1e-5
    np.testing.assert_array_equal(m.values("hub_torque"), [0.0, 0.5, 1.0])



# Extra attributes, members and CSV keys are not among the faults the format prescribes:
# the reader warns (MeasurementWarning) and ignores them, so a lab file with additions still reads.
EXTRAS_HDF5 = [
    (_set("attrs", "sample_rate", 2000.0), r"/: unknown root attribute 'sample_rate'; known: 'format'", "root-attr-unknown"),
    (_set("extra", {"notes": [1.0]}), r"/: unknown member 'notes'; known: 'time', 'channels', 'parameters'", "root-member-unknown"),
    (_set("channels", "hub_angle", 1, "scale", 2.0), r"channel hub_angle: unknown attribute 'scale'; known: 'unit', 'role', 'noise_std'", "channel-attr-unknown"),
]


@pytest.mark.parametrize("spoil,match", [c[:2] for c in EXTRAS_HDF5], ids=[c[2] for c in EXTRAS_HDF5])
def test_warns_about_hdf5_extras(tmp_path, spoil, match):
    layout = h5_layout()
    spoil(layout)
    path = write_h5_layout(tmp_path / "extra.h5", layout)
    with pytest.warns(M.MeasurementWarning, match=match):
        m = M.read(path)
    assert m.channels["hub_angle"].unit == "rad"


EXTRAS_CSV = [
    ("# role", "# sample_rate = 2000\n# role", r"line 5: unknown key 'sample_rate'; known: format, format_version, arm, description", "key-unknown"),
    ("# role", "# input_hod = linear\n# role", r"line 5: unknown key 'input_hod'; .*did you mean 'input_hold'\?", "key-typo"),
]


@pytest.mark.parametrize("old,new,match", [c[:3] for c in EXTRAS_CSV], ids=[c[3] for c in EXTRAS_CSV])
def test_warns_about_csv_extras(tmp_path, old, new, match):
    path = tmp_path / "extra.csv"
    path.write_text(VALID_CSV.replace(old, new))
    with pytest.warns(M.MeasurementWarning, match=match):
        m = M.read(path)
    assert m.input_hold == "linear"
