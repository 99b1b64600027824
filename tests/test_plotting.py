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
    assert [t.get_text() for t in force.get_legend().get_texts()] == [r"$\lambda$", r"$\lambda_d$", r"$f$"]


def test_two_link_layout(tmp_path):
    fig = plotting.figure([archive.load(write(tmp_path, "two_link", "run"))])
    assert [ax.get_ylabel() for ax in fig.axes] == ["joint angle [rad]", "end effector [m]", "joint torque [N m]"]
    assert all(len(ax.get_lines()) == 2 for ax in fig.axes)


def test_overlay_of_two_archives_names_each(tmp_path):
    runs = [archive.load(write(tmp_path, "constrained_single_link", n, s)) for n, s in (("nominal", 1.0), ("stiff", 0.5))]
    fig = plotting.figure(runs)
    assert legend_labels(fig) == ["nominal", "stiff"]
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
    assert legend_labels(plotting.figure([result])) == ["broken (failed)"]
    assert_png(plotting.plot_result(result, tmp_path / "r.png"))


def test_plot_command_writes_beside_the_first_archive(tmp_path, capsys):
    a, b = write(tmp_path, "two_link", "a"), write(tmp_path, "two_link", "b")
    assert command(plot, ["plot", str(a), str(b)]) == 0
    assert capsys.readouterr().out.strip() == f"wrote {tmp_path / 'a.png'}"
    assert_png(tmp_path / "a.png")
    assert command(plot, ["plot", str(a), "-o", str(tmp_path / "x.png"), "--title", "T"]) == 0
    assert_png(tmp_path / "x.png")


@pytest.mark.parametrize("output,match", [("fig.pdf", "expected a .png file"), ("no/dir/fig.png", "does not exist")])
def test_plot_command_rejects_bad_output(tmp_path, output, match):
    a = write(tmp_path, "two_link", "a")
    with pytest.raises(FlexsimError, match=match):
        command(plot, ["plot", str(a), "-o", str(tmp_path / output)])


def test_plot_command_reports_a_bad_archive(tmp_path):
    with pytest.raises(ArchiveError, match="file not found"):
        command(plot, ["plot", str(tmp_path / "missing.h5")])
    assert not (tmp_path / "missing.png").exists()
