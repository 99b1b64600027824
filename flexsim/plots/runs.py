"""Standard figures of runs: one layout per arm kind, several runs overlaid.

Uses matplotlib's object interface with the Agg canvas (``Figure`` +
``FigureCanvasAgg``), never pyplot, so it needs no display and leaves the
global backend alone.

Layouts (:data:`LAYOUTS`):

* ``constrained_single_link``: the three stacked panels of Fig. 5 of Liu
  (2016), on a shared time axis: (a) contact force λ [N] with the reference
  λ_d and the virtual contact force f beside it when present, (b) hub angle θ
  [rad], (c) hub torque τ [N m].
* ``two_link``: joint angles [rad], end-effector tip_x, tip_y [m], joint
  torques [N m] (Damaren 1998).
* any other arm: one panel per output channel.

Runs are told apart by colour, one legend entry each (the run name); the
channels of a panel by line style, with a legend of their own.

References
----------
L.-Y. Liu, "Contact force control of a constrained flexible arm",
Appl. Math. Inf. Sci. 10(4), 2016, Fig. 5.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from flexsim.files.archive import Archive, load
from flexsim.result import CHANNEL_UNITS, Result

__all__ = ["LAYOUTS", "Panel", "figure", "plot_archives", "plot_result"]

#: Line styles of the channels of one panel, in order.
LINE_STYLES = ("-", "--", ":", "-.")


@dataclass(frozen=True)
class Panel:
    """One axes of a figure: its quantity and the channels drawn on it.

    Attributes
    ----------
    quantity
        Axis label without unit, e.g. ``"contact force"``.
    channels
        (channel name, legend label) pairs, drawn in :data:`LINE_STYLES` order.
    """

    quantity: str
    channels: tuple[tuple[str, str], ...]


#: Panels of the standard figure of each arm kind.
LAYOUTS: dict[str, tuple[Panel, ...]] = {
    # Liu (2016), Fig. 5: (a) λ(t), f(t, 0.7), λ_d(t); (b) θ(t); (c) τ(t)
    "constrained_single_link": (
        Panel("contact force", (
            ("contact_force", r"$\lambda$"),
            ("contact_force_reference", r"$\lambda_d$"),
            ("virtual_contact_force", r"$f$"),
        )),
        Panel(r"hub angle $\theta$", (("hub_angle", r"$\theta$"),)),
        Panel(r"hub torque $\tau$", (("hub_torque", r"$\tau$"),)),
    ),
    # Damaren (1998): joint angles, end-effector position, joint torques
    "two_link": (
        Panel("joint angle", (("joint_angle_1", r"$\theta_1$"), ("joint_angle_2", r"$\theta_2$"))),
        Panel("end effector", (("tip_x", r"$x$"), ("tip_y", r"$y$"))),
        Panel("joint torque", (("joint_torque_1", r"$\tau_1$"), ("joint_torque_2", r"$\tau_2$"))),
    ),
}


@dataclass(frozen=True)
class _Run:
    """What a figure needs of an archive or a result."""

    label: str
    arm: str
    time: np.ndarray
    channels: dict[str, np.ndarray]
    units: dict[str, str]
    roles: dict[str, str]


def _as_run(item: Archive | Result | str | os.PathLike, index: int) -> _Run:
    if isinstance(item, (str, os.PathLike)):
        item = load(item)
    if isinstance(item, Archive):
        label, arm, success = item.name or item.path.stem, item.arm, item.success
    elif isinstance(item, Result):
        label = str(item.metadata.get("name") or f"run {index + 1}")
        arm, success = str(item.metadata.get("arm", "")), item.success
    else:
        raise TypeError(f"archives[{index}] is a {type(item).__name__}; expected an Archive, a Result or a path")
    if not success:
        label += " (failed)"
    return _Run(label, arm, item.time, item.channels, item.units, item.roles)


def _generic_layout(runs: Sequence[_Run]) -> tuple[Panel, ...]:
    """One panel per output channel of any run (all channels when there are no outputs)."""
    names: dict[str, None] = {}
    for run in runs:
        names.update({n: None for n in run.channels if run.roles.get(n, "output") == "output"})
    if not names:
        for run in runs:
            names.update(dict.fromkeys(run.channels))
    return tuple(Panel(name.replace("_", " "), ((name, name),)) for name in names)


def _layout(runs: Sequence[_Run]) -> tuple[Panel, ...]:
    arms = {run.arm for run in runs}
    if len(arms) == 1 and (arm := arms.pop()) in LAYOUTS:
        return LAYOUTS[arm]
    return _generic_layout(runs)


def _unit(runs: Sequence[_Run], panel: Panel) -> str:
    """Unit of a panel's channels, from the first run that has one (else the known unit)."""
    for name, _ in panel.channels:
        for run in runs:
            if run.units.get(name):
                return run.units[name]
    return next((CHANNEL_UNITS[n] for n, _ in panel.channels if n in CHANNEL_UNITS), "")


def _draw_panel(ax, runs: Sequence[_Run], panel: Panel, tag: str) -> None:
    drawn = []
    for k, run in enumerate(runs):
        for (name, label), style in zip(panel.channels, LINE_STYLES):
            if name in run.channels:
                ax.plot(run.time, run.channels[name], color=f"C{k % 10}", linestyle=style, linewidth=1.2)
                if label not in [d[0] for d in drawn]:
                    drawn.append((label, style))
    unit = _unit(runs, panel)
    ax.set_ylabel(f"{panel.quantity} [{unit}]" if unit else panel.quantity)
    ax.text(0.01, 0.95, tag, transform=ax.transAxes, va="top", ha="left", fontweight="bold")
    ax.grid(True, alpha=0.3)
    if not drawn:
        ax.text(0.5, 0.5, "no data", transform=ax.transAxes, ha="center", va="center", color="0.5")
    elif len(panel.channels) > 1:  # the channels of a panel are told apart by line style
        handles = [Line2D([], [], color="k", linestyle=style) for _, style in drawn]
        ax.legend(handles, [label for label, _ in drawn], loc="upper right", fontsize="small", title=None)


def figure(archives: Sequence[Archive | Result | str | os.PathLike], title: str | None = None) -> Figure:
    """Build the standard figure of one or more runs (see the module docstring).

    Parameters
    ----------
    archives
        Archives (or results, or archive paths) to overlay, at least one; the
        layout is that of their arm kind when all share one, else one panel per
        output channel.
    title
        Figure title; default the run names.

    Returns
    -------
    Figure
        Its figure legend has one entry per run, named after it.
    """
    if len(archives) == 0:
        raise ValueError("archives must hold at least one archive")
    runs = [_as_run(item, k) for k, item in enumerate(archives)]
    panels = _layout(runs)
    fig = Figure(figsize=(7.0, 1.0 + 2.2 * max(len(panels), 1)), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(max(len(panels), 1), 1, sharex=True, squeeze=False)[:, 0]
    for k, (ax, panel) in enumerate(zip(axes, panels)):
        _draw_panel(ax, runs, panel, f"({chr(ord('a') + k)})")
    axes[-1].set_xlabel("time $t$ [s]")
    handles = [Line2D([], [], color=f"C{k % 10}") for k in range(len(runs))]
    fig.legend(handles, [run.label for run in runs], loc="outside lower center", ncols=min(len(runs), 4))
    fig.suptitle(title if title is not None else ", ".join(run.label for run in runs)[:120])
    return fig


def plot_archives(archives: Sequence[Archive | Result | str | os.PathLike], path: str | os.PathLike,
                  title: str | None = None) -> Path:
    """Write the standard figure of `archives` (see :func:`figure`) as a PNG file.

    Parameters
    ----------
    archives
        Archives (or results, or archive paths) to overlay.
    path
        PNG file to write.
    title
        Figure title; default the run names.

    Returns
    -------
    Path
        `path`.
    """
    path = Path(path)
    figure(archives, title).savefig(path, format="png", dpi=120)
    return path


def plot_result(result: Result, path: str | os.PathLike, title: str | None = None) -> Path:
    """Write the standard figure of one :class:`~flexsim.result.Result` as a PNG file.

    The layout follows ``result.metadata["arm"]``; the legend names
    ``result.metadata["name"]``.
    """
    return plot_archives([result], path, title)
