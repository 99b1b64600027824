"""Standard figures: layouts per arm kind, overlays with one legend entry per run, the plot command."""

from __future__ import annotations

import argparse

import numpy as np
import pytest

from flexsim.files import archive
from flexsim.plots import runs as plotting
from flexsim.cli import plot
from flexsim.errors import ArchiveError, FlexsimError
from flexsim.result import Result

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
#: A three-panel figure at 120 dpi is tens of kB; a blank or broken one is far smaller.
MIN_PNG_BYTES = 10_000


def command(module, argv: list[str]) -> int:
    """Run a sub-command as ``flexsim.cli.main`` would, through the module's own ``add_parser``."""
    parser = argparse.ArgumentParser(prog="flexsim")
    module.add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(argv)
    return args.func(args)


CHANNELS = {
    "constrained_single_link": ("hub_torque", "hub_angle", "contact_force", "root_moment",
                                "contact_force_reference", "virtual_contact_force"),
    "two_link": ("joint_torque_1", "joint_torque_2", "joint_angle_1", "joint_angle_2", "tip_x", "tip_y"),
    "test_rig": ("hub_torque", "hub_angle", "tip_deflection"),
}


def make_result(arm: str, name: str, scale: float = 1.0) -> Result:
    time = np.linspace(0.0, 1.0, 201)
    channels = {c: scale * np.sin((k + 1) * 3.0 * time) for k, c in enumerate(CHANNELS[arm])}
    return Result(time=time, channels=channels, metadata={"name": name, "arm": arm})


def write(tmp_path, arm: str, name: str, scale: float = 1.0):
    return archive.write(make_result(arm, name, scale), tmp_path / f"{name}.h5")


def assert_png(path) -> None:
    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE
    assert len(data) > MIN_PNG_BYTES, f"{path} has only {len(data)} bytes"


def legend_labels(fig) -> list[str]:
    """Labels of the figure legend (one per run)."""
    (legend,) = fig.legends
    return [text.get_text() for text in legend.get_texts()]


@pytest.mark.parametrize("arm", list(CHANNELS))
def test_png_is_written(tmp_path, arm):
    path = plotting.plot_archives([archive.load(write(tmp_path, arm, "one"))], tmp_path / "one.png")
    assert path == tmp_path / "one.png"
    assert_png(path)


def test_constrained_single_link_has_the_panels_of_liu_fig5(tmp_path):
    fig = plotting.figure([archive.load(write(tmp_path, "constrained_single_link", "run"))])
    force, angle, torque = fig.axes
    assert force.get_ylabel() == "contact force [N]"
    assert angle.get_ylabel() == r"hub angle $\theta$ [rad]"
    assert torque.get_ylabel() == r"hub torque $\tau$ [N m]"
    assert torque.get_xlabel() == "time $t$ [s]"
    assert force.get_shared_x_axes().joined(force, torque)
    # λ, λ_d and f side by side, told apart by line style
    assert [line.get_linestyle() for line in force.get_lines()] == ["-", "--", ":"]
    # one legend: the run by colour, then the three roles by line style, each named
    assert force.get_legend() is None
    assert legend_labels(fig) == ["run", r"$\lambda$  contact force", r"$\lambda_d$  desired contact force",
                                  r"$f$  virtual contact force"]
    (legend,) = fig.legends
    assert [h.get_linestyle() for h in legend.legend_handles[1:]] == ["-", "--", ":"]


def two_link_result(name: str, offset=(3e-3, 4e-3), reference: bool = True) -> Result:
    """A slew whose tip runs `offset` [m] beside a circular desired path (|offset| = 5 mm by default)."""
    time = np.linspace(0.0, 2.0, 101)
    angle = 0.5 * np.pi * time / 2.0
    ref = np.column_stack([np.cos(angle), np.sin(angle)])
    channels = {"joint_angle_1": angle, "joint_angle_2": angle, "joint_rate_1": np.full_like(time, np.pi / 4),
                "tip_x": ref[:, 0] + offset[0], "tip_y": ref[:, 1] + offset[1],
                "joint_torque_1": 0 * time, "joint_torque_2": 0 * time}
    if reference:
        channels.update(tip_x_reference=ref[:, 0], tip_y_reference=ref[:, 1])
    return Result(time=time, channels=channels, metadata={"name": name, "arm": "two_link"},
                  params={"link1.length": 0.5, "link2.length": 0.5, "link1.mass": 0.1, "link2.mass": 0.1})


def test_two_link_layout_is_damaren_fig7(tmp_path):
    """Tip error against time, tip path in the plane against the desired one, joint rates."""
    path = archive.write(two_link_result("slew"), tmp_path / "slew.h5")
    fig = plotting.figure([archive.load(path)])
    error, tip_path, rates = fig.axes
    assert error.get_ylabel() == r"tip error $|\rho - \rho_d|$ [m]"
    assert (tip_path.get_xlabel(), tip_path.get_ylabel()) == ("tip x [m]", "tip y [m]")
    assert rates.get_ylabel() == "joint rate [rad/s]"
    assert rates.get_xlabel() == "time $t$ [s]" and error.get_shared_x_axes().joined(error, rates)
    # the plotted error is |ρ − ρ_d| = |(3, 4)| mm = 5 mm at every sample (to rounding)
    (line,) = error.get_lines()
    np.testing.assert_allclose(line.get_ydata(), 5e-3, rtol=1e-12)
    assert "final: 5 mm" in [t.get_text() for t in error.texts]
    # tip and desired path, solid and dashed
    assert [ln.get_linestyle() for ln in tip_path.get_lines()] == ["-", "--"]
    # θ1' recorded; θ2' differentiated from θ2 (and the figure says so): π/4 rad/s both
    assert len(rates.get_lines()) == 2
    np.testing.assert_allclose(rates.get_lines()[1].get_ydata(), np.pi / 4, rtol=1e-9)
    assert "differentiated" in rates.get_title()


def test_desired_path_rebuilt_from_damaren_trajectory():
    """Without reference channels ρ_d = F(θ_n(t), 0): (ℓ1 + ℓ2, 0) at t = 0 and (−ℓ2, ℓ1) once θ_n = π/2."""
    from flexsim.plots import tracking

    time = np.array([0.0, 1.0, 5.0, 6.0])
    params = {"link1.length": 0.5, "link2.length": 0.4, "link1.mass": 0.1, "link2.mass": 0.1}
    controller = {"name": "mu_tip_pd", "parameters": {"theta_d": np.pi / 2, "duration": 5.0}}
    desired, source = tracking.desired_tip_path(time, {}, params, controller)
    np.testing.assert_allclose(desired[[0, 2, 3]], [[0.9, 0.0], [-0.4, 0.5], [-0.4, 0.5]], atol=1e-15)
    assert source.startswith("rigid path")
    assert tracking.desired_tip_path(time, {}, params, {"name": "pd"}) is None


def test_two_link_run_without_desired_path_says_so():
    fig = plotting.figure([two_link_result("free", reference=False)])
    error = fig.axes[0]
    assert not error.get_lines()
    assert "no desired trajectory in free" in [t.get_text() for t in error.texts]


def test_feedforward_and_mu_tip_pd_overlaid_differ_in_tip_error():
    fig = plotting.figure([two_link_result("ff", (0.0171, 0.0)), two_link_result("pd", (1.56e-4, 0.0))])
    finals = [line.get_ydata()[-1] for line in fig.axes[0].get_lines()]
    np.testing.assert_allclose(finals, [0.0171, 1.56e-4], rtol=1e-9)
    assert legend_labels(fig)[:2] == ["ff", "pd"]


def test_channels_choose_the_panels():
    fig = plotting.figure([two_link_result("slew")], channels=["tip_error", "joint_angle_1+joint_angle_2"])
    assert [ax.get_ylabel() for ax in fig.axes] == [r"tip error $|\rho - \rho_d|$ [m]",
                                                    "joint angle 1, joint angle 2 [rad]"]
    assert len(fig.axes[1].get_lines()) == 2
    with pytest.raises(FlexsimError, match=r"'joint_angle_3'.*did you mean 'joint_angle_[12]'"):
        plotting.figure([two_link_result("slew")], channels=["joint_angle_3"])


@pytest.mark.parametrize("suffix,signature", [(".pdf", b"%PDF"), (".svg", b"<?xml")])
def test_pdf_and_svg_are_written(tmp_path, suffix, signature):
    a = write(tmp_path, "two_link", "a")
    out = tmp_path / f"fig{suffix}"
    assert command(plot, ["plot", str(a), "-o", str(out)]) == 0
    assert out.read_bytes().startswith(signature)


def test_measurement_beside_a_run(tmp_path, shared):
    from flexsim.files import measurement

    run = write(tmp_path, "constrained_single_link", "model")
    out = tmp_path / "both.png"
    assert command(plot, ["plot", str(shared / "data" / "example_damped.csv"), str(run), "-o", str(out),
                          "--channels", "hub_angle,contact_force"]) == 0
    assert_png(out)
    fig = plotting.figure([measurement.read(shared / "data" / "example_damped.h5"), archive.load(run)])
    assert legend_labels(fig)[:2] == ["measured: example_damped.h5", "model"]
    assert [ax.get_ylabel() for ax in fig.axes][:2] == ["contact force [N]", r"hub angle $\theta$ [rad]"]


def test_plot_names_a_scenario_file_given_instead(tmp_path):
    scenario = tmp_path / "s.toml"
    scenario.write_text('name = "s"\nmodel = "m.toml"\n')
    with pytest.raises(FlexsimError, match="is a scenario file; flexsim plot draws"):
        command(plot, ["plot", str(scenario), "-o", str(tmp_path / "s.png")])


def test_overlay_of_two_archives_names_each(tmp_path):
    runs = [archive.load(write(tmp_path, "constrained_single_link", n, s)) for n, s in (("nominal", 1.0), ("stiff", 0.5))]
    fig = plotting.figure(runs)
    assert legend_labels(fig)[:2] == ["nominal", "stiff"]
    assert len(fig.axes[1].get_lines()) == 2  # one hub angle line per run, in two colours
    assert len({line.get_color() for line in fig.axes[1].get_lines()}) == 2
    assert_png(plotting.plot_archives(runs, tmp_path / "both.png", title="two runs"))


def test_unknown_arm_falls_back_to_one_panel_per_output(tmp_path):
    fig = plotting.figure([archive.load(write(tmp_path, "test_rig", "rig"))])
    # hub_torque is an input, so two panels: hub angle and tip deflection
    assert [ax.get_ylabel() for ax in fig.axes] == ["hub angle [rad]", "tip deflection [m]"]


def test_mixed_arms_fall_back_too(tmp_path):
    fig = plotting.figure([write(tmp_path, "constrained_single_link", "a"), write(tmp_path, "two_link", "b")])
    # every output channel of either run: all but the torques (the inputs), 5 + 4
    assert len(fig.axes) == 5 + 4
    assert legend_labels(fig) == ["a", "b"]


def test_plot_result_and_failed_run_label(tmp_path):
    result = make_result("constrained_single_link", "broken")
    result.success = False
    assert legend_labels(plotting.figure([result]))[0] == "broken (failed)"
    assert_png(plotting.plot_result(result, tmp_path / "r.png"))


def test_plot_command_writes_beside_the_first_archive(tmp_path, capsys):
    a, b = write(tmp_path, "two_link", "a"), write(tmp_path, "two_link", "b")
    assert command(plot, ["plot", str(a), str(b)]) == 0
    assert capsys.readouterr().out.strip() == f"wrote {tmp_path / 'a.png'}"
    assert_png(tmp_path / "a.png")
    assert command(plot, ["plot", str(a), "-o", str(tmp_path / "x.png"), "--title", "T"]) == 0
    assert_png(tmp_path / "x.png")


@pytest.mark.parametrize("output,match", [("fig.jpg", "expected a .png, .pdf, .svg file"), ("no/dir/fig.png", "does not exist")])
def test_plot_command_rejects_bad_output(tmp_path, output, match):
    a = write(tmp_path, "two_link", "a")
    with pytest.raises(FlexsimError, match=match):
        command(plot, ["plot", str(a), "-o", str(tmp_path / output)])


def test_plot_command_reports_a_bad_archive(tmp_path):
    with pytest.raises(ArchiveError, match="file not found"):
        command(plot, ["plot", str(tmp_path / "missing.h5")])
    assert not (tmp_path / "missing.png").exists()


def disturbance_result(name: str = "disturbance") -> Result:
    """Liu's Fig. 6 run in outline: λ_d = 1 N held, θ starting 0.1 rad below θ_d and decaying back to it."""
    length, ei = 0.9, 2.9046
    theta_d = 1.0 * length**2 / (3 * ei)  # eq. 20: 9.296e-2 rad
    time = np.linspace(0.0, 3.0, 301)
    decay = np.exp(-2.0 * time) * np.cos(8.0 * time)
    channels = {"contact_force": 1.0 - 1.07 * decay, "contact_force_reference": np.ones_like(time),
                "hub_angle": theta_d - 0.1 * decay, "hub_torque": length * (1.0 - 3.0 * decay),
                "virtual_contact_force": 1.0 - decay, "root_moment": 0 * time}
    return Result(time=time, channels=channels, metadata={"name": name, "arm": "constrained_single_link"},
                  params={"link.length": length, "link.EI": ei, "link.mass_per_length": 0.405, "hub.inertia": 0.01})


def test_disturbance_run_has_the_panels_of_liu_fig6(tmp_path):
    """Fig. 6: (a) λ(t), (b) θ(t), (c) τ(t), θ and τ beside their steady state θ_d = λ_d ℓ²/(3EI), τ_d = λ_d ℓ."""
    fig = plotting.figure([disturbance_result()])
    force, angle, torque = fig.axes
    assert force.get_ylabel() == "contact force [N]"
    assert angle.get_ylabel() == r"hub angle $\theta$ [rad]"
    assert torque.get_ylabel() == r"hub torque $\tau$ [N m]"
    assert torque.get_xlabel() == "time $t$ [s]"
    assert force.get_shared_x_axes().joined(force, torque)
    # (a): λ and λ_d only (Fig. 6 has no virtual force f)
    assert [line.get_linestyle() for line in force.get_lines()] == ["-", "--"]
    # (b), (c): the run, then its steady value as a dashed horizontal line at eq. 20
    theta_line, theta_steady = angle.get_lines()
    np.testing.assert_allclose(theta_steady.get_ydata(), 0.9**2 / (3 * 2.9046), rtol=1e-12)
    np.testing.assert_allclose(torque.get_lines()[1].get_ydata(), 0.9, rtol=1e-12)
    assert theta_steady.get_linestyle() == "--"
    assert "-0.1 rad" in angle.get_title()
    labels = legend_labels(fig)
    assert labels[0] == "disturbance"
    assert r"$\theta_d = \lambda_d \ell^2/(3EI)$  steady state (eq. 20)" in labels
    assert_png(plotting.plot_archives([archive.load(archive.write(disturbance_result(), tmp_path / "d.h5"))],
                                      tmp_path / "d.png"))


def test_force_regulation_from_rest_keeps_fig5():
    """A run from rest, or with a varying λ_d, is Fig. 5's regulation: not the disturbance layout."""
    run = disturbance_result()
    from_rest = Result(time=run.time, channels={**run.channels, "hub_angle": run.channels["hub_angle"] - run.channels["hub_angle"][0]},
                       metadata=run.metadata, params=run.params)
    varying = Result(time=run.time, channels={**run.channels, "contact_force_reference": 1 - np.exp(-run.time)},
                     metadata=run.metadata, params=run.params)
    for result in (from_rest, varying):
        force, _, _ = plotting.figure([result]).axes
        assert len(force.get_lines()) == 3  # λ, λ_d, f: the Fig. 5 panel
