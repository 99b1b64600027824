"""Parameter sweeps: specification, points equal to direct evaluation, local processes and Dask giving the same
numbers, atomic storage and reuse after an interruption, run sweeps over a scenario, the command line."""

import re

import h5py
import numpy as np
import pytest

from flexsim.cli import app as cli
from flexsim.studies import sweep, sweep_point
from flexsim.model.arms import two_link
from flexsim.cli import sweep as sweep_cmd
from flexsim.plots import sweep as sweep_figure
from flexsim import pool
from flexsim.errors import FlexsimError

from conftest import MODELS, REPO

MODEL = MODELS / "damaren1998.toml"
ZERO_INERTIA = {"tip1.inertia": 0, "tip2.inertia": 0, "rotor1.inertia": 0, "rotor2.inertia": 0}


def fig2(values=(0.1, 1.0, 10.0, 30.0, 100.0), **kw):
    """J_α against m_t/m_ℓ (Damaren 1998, Fig. 2), two cantilever modes per link."""
    return sweep.plan(MODEL, ("tip1.mass", "tip2.mass"), values, spacing="log", per="link1.mass",
                      overrides={**ZERO_INERTIA, "mesh.elements": 2}, basis="cantilever", count=4, **kw)


@pytest.fixture
def with_sweep_command(monkeypatch):
    """`flexsim sweep` through cli.main, whether or not the command list has it yet."""
    if sweep_cmd not in cli.COMMANDS:
        monkeypatch.setattr(cli, "COMMANDS", [*cli.COMMANDS, sweep_cmd])


# ----------------------------------------------------------------------------- specification


@pytest.mark.parametrize(
    "text,expected,spacing",
    [("1:3:3", [1, 2, 3], "lin"), ("1:100:3:log", [1, 10, 100], "log"), ("0.5, 2,7", [0.5, 2, 7], "list"),
     ("4:4:1", [4], "lin")],
    ids=["lin", "log", "list", "single"],
)
def test_parse_values(text, expected, spacing):
    values, got = sweep.parse_values(text)
    np.testing.assert_allclose(values, expected, rtol=1e-15)
    assert got == spacing


@pytest.mark.parametrize(
    "text,match",
    [("1:2", "expected START:STOP:N"), ("0:1:3:log", "log spacing needs START and STOP > 0"),
     ("1:2:0", "N must be >= 1"), ("a,b", "expected START:STOP:N"), ("1:2:3:cubic", "expected START:STOP:N")],
    ids=["too-few", "log-zero", "no-points", "words", "bad-spacing"],
)
def test_parse_values_errors(text, match):
    with pytest.raises(FlexsimError, match=re.escape(match)):
        sweep.parse_values(text)


def test_scale_of():
    p = {"tip1.mass": 2.0, "link1.length": 0.5}
    assert sweep.scale_of("tip1.mass*link1.length^2", p) == pytest.approx(0.5, rel=1e-15)
    assert sweep.scale_of("deg", p) == pytest.approx(np.pi / 180, rel=1e-15)
    assert sweep.scale_of("", p) == 1.0 and sweep.scale_of("2*pi", p) == pytest.approx(2 * np.pi)
    with pytest.raises(FlexsimError, match=r"'tip3\.mass' is neither a number.*parameters: link1\.length, tip1\.mass"):
        sweep.scale_of("tip3.mass", p)


@pytest.mark.parametrize(
    "kwargs,match",
    [
        (dict(target=MODEL, keys="tip.mass", values=[1.0]), r"tip\.mass: unknown parameter"),
        (dict(target=MODEL, keys="tip1.mass", values=[-1.0]), r"sweep point 0: tip1\.mass: must be >= 0"),
        (dict(target=MODELS / "liu2016.toml", keys="config.theta2", values=[1.0]), r"config\.\* applies to two_link"),
        (dict(target=MODEL, keys="tip1.mass", values=[1.0], per="link9.mass"), r"'link9\.mass' is neither"),
        (dict(target=MODEL, keys=(), values=[1.0]), r"--vary: give at least one key"),
    ],
    ids=["unknown-key", "bad-value", "config-single-link", "bad-per", "no-key"],
)
def test_plan_errors(kwargs, match):
    with pytest.raises(FlexsimError, match=match):
        sweep.plan(**kwargs)


# ----------------------------------------------------------------------------- evaluation


def test_modal_points_equal_direct_evaluation(tmp_path):
    sw = fig2()
    state = sweep.run(sw, tmp_path / "fig2.h5", in_process=True)
    assert state.completed and not state.failed
    for i, x in enumerate(sw.values):
        p = {**sweep_point.prepare(sw.task(i))[0].params}
        assert p["tip1.mass"] == p["tip2.mass"] == pytest.approx(x * 0.1, rel=1e-15)
        mq = two_link.modal_quantities(p, 2, basis="cantilever")
        np.testing.assert_array_equal(state.results["J_alpha"][i], mq.J_alpha[:4])
        np.testing.assert_array_equal(state.results["frequencies_hz"][i], mq.frequencies_hz[:4])
    # Damaren (1998), sec. 5: for m_t/m_ℓ >= 10, J_α < 0.01
    assert np.all(state.results["J_alpha"][np.array(sw.values) >= 10] < 0.01)
    np.testing.assert_array_equal(state.assignments["tip2.mass"], np.array(sw.values) * 0.1)


def test_configuration_sweep():
    """Fig. 3: J_α against θ̄2 at m_t/m_ℓ = 10; the paper: J_α < 0.03 for all configurations."""
    sw = sweep.plan(MODEL, "config.theta2", [15, 60, 90, 135, 170], per="deg",
                    overrides={**ZERO_INERTIA, "mesh.elements": 2}, basis="cantilever")
    points = [sweep.evaluate_point(sw.task(i)) for i in range(5)]
    J = np.array([p["results"]["J_alpha"] for p in points])
    assert J.max() < 0.03
    direct = two_link.modal_quantities(sweep_point.prepare(sw.task(2))[0].params, 2, (0.0, np.pi / 2), basis="cantilever")
    np.testing.assert_allclose(J[2], direct.J_alpha[:4], rtol=1e-13)


def test_modal_sweep_keeps_the_model_files_configuration(tmp_path):
    """A model file's [configuration] is the θ̄ of its modal sweep, as of `flexsim modes`; --config overrides only the
    angles it names, and `config.*` varies one over the file's other (the sweep once ran at the default (0, 90°))."""
    path = tmp_path / "bent.toml"
    path.write_text(MODEL.read_text(encoding="utf-8") + "\n[configuration]\ntheta1 = 0.2\ntheta2 = 0.5\n", encoding="utf-8")
    over = {**ZERO_INERTIA, "mesh.elements": 2}

    def frequencies(sw):
        return np.array([sweep.evaluate_point(sw.task(i))["results"]["frequencies_hz"] for i in range(len(sw.values))])

    def direct(theta):
        params = sweep_point.prepare(sw.task(0))[0].params
        return two_link.modal_quantities(params, 2, theta, basis="cantilever").frequencies_hz[:4]

    sw = sweep.plan(path, "tip1.mass", [1.0], overrides=over, basis="cantilever")
    assert sw.config == (0.2, 0.5)
    np.testing.assert_array_equal(frequencies(sw)[0], direct((0.2, 0.5)))
    assert not np.allclose(direct((0.2, 0.5)), direct(two_link.DEFAULT_CONFIGURATION), rtol=1e-4)
    sw = sweep.plan(path, "tip1.mass", [1.0], overrides=over, basis="cantilever", config={"theta2": 1.0})
    assert sw.config == (0.2, 1.0)
    sw = sweep.plan(path, "config.theta2", [1.0], overrides=over, basis="cantilever")
    np.testing.assert_array_equal(frequencies(sw)[0], direct((0.2, 1.0)))


def test_failed_point_is_recorded():
    sw = fig2(values=(1.0,))
    task = {**sw.task(0), "basis": "nonsense"}
    point = sweep.evaluate_point(task)
    assert point["results"] == {} and "basis must be one of" in point["error"]


def test_local_processes_equal_in_process(tmp_path):
    """Small matrices (n2 = 6): OpenBLAS does not split them across threads, so the numbers agree to the bit."""
    sw = fig2(values=tuple(np.geomspace(0.1, 100, 7)))
    a = sweep.run(sw, tmp_path / "serial.h5", in_process=True)
    b = sweep.run(sw, tmp_path / "pool.h5", jobs=2)
    for name in a.results:
        np.testing.assert_array_equal(a.results[name], b.results[name])


@pytest.mark.slow(reason="starts a dask cluster: 5.5 s on the idle 2-core machine; the process pool's equality test "
                         "stays in the default suite")
def test_dask_equals_local(tmp_path):
    pytest.importorskip("distributed", reason="dask.distributed not installed (pip install 'flexsim[dask]')")
    from distributed import LocalCluster  # lazy: dask.distributed is optional; the test is skipped without it

    # the FE model (16 Hermite elements per link, n2 = 66), 9 points; both run one BLAS thread per worker
    sw = sweep.plan(MODEL, ("tip1.mass", "tip2.mass"), np.geomspace(0.1, 100, 9), spacing="log", per="link1.mass",
                    overrides=ZERO_INERTIA, count=6)
    local = sweep.run(sw, tmp_path / "local.h5", jobs=2)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address="127.0.0.1:0") as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        remote = sweep.run(sw, tmp_path / "dask.h5", scheduler=cluster.scheduler_address)
    assert remote.completed
    for name in local.results:
        np.testing.assert_array_equal(local.results[name], remote.results[name])


def test_unreachable_scheduler(tmp_path, monkeypatch):
    pytest.importorskip("distributed", reason="dask.distributed not installed")
    monkeypatch.setattr(pool, "CONNECT_TIMEOUT", "1s")  # the one worker pool connects to the scheduler
    with pytest.raises(FlexsimError, match="cannot connect to the Dask scheduler"):
        sweep.run(fig2(values=(1.0,)), tmp_path / "x.h5", scheduler="tcp://127.0.0.1:1")


# ----------------------------------------------------------------------------- archive and resumption


def test_interrupted_sweep_resumes(tmp_path):
    sw = fig2(values=tuple(np.geomspace(0.1, 100, 6)))
    path = tmp_path / "s.h5"
    seen = []

    def stop_after_three(done, total, reused):
        seen.append(done)
        if done == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        sweep.run(sw, path, in_process=True, progress=stop_after_three)
    partial = sweep.load(path)  # the file on disk is whole: three points stored
    assert partial.done.tolist() == [True, True, True, False, False, False] and not partial.completed
    assert np.all(np.isnan(partial.results["J_alpha"][3:]))
    assert not list(tmp_path.glob(".*tmp*"))  # no temporary file left beside it
    calls = []
    resumed = sweep.run(sw, path, in_process=True, progress=lambda d, t, r: calls.append((d, r)))
    assert calls[0] == (3, 3) and calls[-1] == (6, 3)  # three reused, three computed
    fresh = sweep.run(sw, tmp_path / "fresh.h5", in_process=True)
    for name in fresh.results:
        np.testing.assert_array_equal(resumed.results[name], fresh.results[name])
    with h5py.File(path) as f:
        assert f.attrs["format"] == "flexsim.sweep" and bool(f.attrs["completed"]) and f.attrs["points_done"] == 6


def test_archive_of_another_sweep(tmp_path):
    path = tmp_path / "s.h5"
    sweep.run(fig2(values=(1.0, 10.0)), path, in_process=True)
    other = fig2(values=(2.0, 20.0))
    with pytest.raises(FlexsimError, match="holds another sweep .* --overwrite"):
        sweep.run(other, path, in_process=True)
    state = sweep.run(other, path, in_process=True, overwrite=True)
    np.testing.assert_array_equal(state.values, [2.0, 20.0])
    with pytest.raises(FlexsimError, match="not a sweep archive"):
        bad = tmp_path / "bad.h5"
        with h5py.File(bad, "w") as f:
            f.attrs["format"] = "flexsim.archive"
        sweep.load(bad)


def test_run_sweep_over_a_scenario(tmp_path):
    scenario = tmp_path / "s.toml"
    scenario.write_text(f"""
name = "t"
model = "{(REPO / 'models' / 'liu2016.toml').as_posix()}"
[inputs.hub_torque]
type = "raised_cosine_step"
amplitude = 0.9
duration = 0.5
[solver]
dt = 1e-3
t_end = 0.02
elements = 4
""")
    sw = sweep.plan(scenario, "link.EI", [2.0, 4.0])
    assert sw.kind == "run"
    state = sweep.run(sw, tmp_path / "r.h5", in_process=True)
    assert state.completed and not state.failed
    np.testing.assert_array_equal(state.results["success"], [1.0, 1.0])
    peak = state.results["contact_force.peak"]
    assert np.all(peak > 0) and peak[1] > peak[0]  # a stiffer link presses harder early in the ramp
    png = sweep_figure.plot(state, tmp_path / "r.png")
    assert png.stat().st_size > 0
    # the archive keeps the unit of every peak/final/RMS (the channel's unit), and the figure shows it
    stored = sweep.load(tmp_path / "r.h5")
    assert stored.units["contact_force.peak"] == stored.units["contact_force.rms"] == "N"
    assert stored.units["hub_angle.final"] == "rad" and stored.units["success"] == ""
    fig = sweep_figure.figure(stored, ["contact_force.peak", "hub_angle.final"])
    assert [ax.get_ylabel() for ax in fig.axes] == ["contact_force.peak [N]", "hub_angle.final [rad]"]
    assert fig.axes[-1].get_xlabel() == "link.EI"
    # flexsim plot recognises a sweep archive and writes any of matplotlib's formats
    assert cli.main(["plot", str(tmp_path / "r.h5"), "-o", str(tmp_path / "r.svg"),
                     "--channels", "contact_force.rms"]) == 0
    assert (tmp_path / "r.svg").read_bytes().startswith(b"<?xml")


# ----------------------------------------------------------------------------- command line


def test_sweep_cli(tmp_path, capsys, with_sweep_command):
    out = tmp_path / "fig2.h5"
    argv = ["sweep", str(MODEL), "--vary", "tip1.mass,tip2.mass", "--per", "link1.mass", "--values", "1:100:3:log",
            "--basis", "cantilever", "--elements", "2", "--jobs", "1", "-o", str(out), "--quiet"]
    for key in ZERO_INERTIA:
        argv += ["--set", f"{key}=0"]
    assert cli.main(argv) == 0
    text = capsys.readouterr().out
    assert f"archive: {out}" in text and out.with_suffix(".png").is_file()
    state = sweep.load(out)
    assert state.completed and state.results["J_alpha"].shape == (3, 4)
    assert state.units["frequencies_hz"] == "Hz"
    fig = sweep_figure.figure(state)
    assert [ax.get_ylabel() for ax in fig.axes] == [r"$J_\alpha$ [-]", "frequency [Hz]"]
    assert fig.axes[-1].get_xlabel() == "tip1.mass = tip2.mass, in units of link1.mass"
    assert cli.main(argv) == 0  # again: every point reused
    assert "(3 points" in capsys.readouterr().out


@pytest.mark.parametrize(
    "extra,match",
    [
        (["--vary", "tip1.mas", "--values", "1,2"], r"tip1\.mas: unknown parameter \(did you mean 'tip1\.mass'\?\)"),
        (["--vary", "tip1.mass", "--values", "1:2"], r"--values '1:2': expected START:STOP:N"),
        (["--vary", "config.theta2", "--values", "1,2", "--config", "theta9=1"], r"unknown configuration key"),
    ],
    ids=["unknown-key", "bad-values", "bad-config"],
)
def test_sweep_cli_errors(tmp_path, capsys, with_sweep_command, extra, match):
    assert cli.main(["sweep", str(MODEL), *extra, "--jobs", "1", "-o", str(tmp_path / "x.h5")]) == 2
    err = capsys.readouterr().err
    assert re.search(match, err) and len(err.strip().splitlines()) == 1, err
