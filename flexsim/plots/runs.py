"""Standard figures of runs and measurements: one layout per arm kind, several overlaid.

Uses matplotlib's object interface with the Agg canvas (``Figure`` +
``FigureCanvasAgg``), never pyplot, so it needs no display and leaves the
global backend alone.

Layouts (:data:`LAYOUTS`):

* ``constrained_single_link``: the stacked panels of Liu (2016), Fig. 5, on
  a shared time axis: (a) contact force λ [N] with the reference λ_d and the
  virtual contact force f beside it when present, (b) hub angle θ [rad],
  (c) hub torque τ [N m]. A disturbance-rejection run (λ_d held constant, the
  run started away from rest) gets Fig. 6 instead (:data:`LIU_DISTURBANCE`):
  λ beside λ_d, and θ and τ beside their steady values θ_d = λ_d ℓ²/(3EI) and
  τ_d = λ_d ℓ (eq. 20), with the disturbance Δθ = θ(0) − θ_d.
* ``two_link``: the quantities of Damaren (1998), Figs 7-8: (a) end-effector
  tracking error |ρ − ρ_d| [m] against time, (b) the tip path in the plane
  against the desired one [m], (c) joint rates θ_1', θ_2' [rad/s]. The desired
  path is described in :mod:`flexsim.plots.tracking`; a run without one says
  so on the figure.
* any other arm: one panel per output channel.

``channels=`` replaces the layout: one panel per comma-separated entry,
channels joined by ``+`` share a panel, and ``tip_error`` / ``tip_path`` name
the two derived two-link panels.

One figure legend: colour = run (or measurement); where a panel holds several
signals, their line styles are named in the same legend, in grey, with what
each signal is.

References
----------
L.-Y. Liu, "Contact force control of a constrained flexible arm",
Appl. Math. Inf. Sci. 10(4), 2016, Figs 5-6.
C. J. Damaren, "Modal properties and control system design for two-link
flexible manipulators", Int. J. Robotics Research 17(6), 1998, Figs 7-8.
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

from flexsim.errors import FlexsimError, did_you_mean
from flexsim.files.archive import Archive, load
from flexsim.files.measurement import Measurement
from flexsim.plots import tracking
from flexsim.result import CHANNEL_UNITS, Result

__all__ = ["FORMATS", "LAYOUTS", "LIU_DISTURBANCE", "Panel", "figure", "panels_from", "plot_archives", "plot_result", "save"]

#: Line styles of the signals of one panel, in order.
LINE_STYLES = ("-", "--", ":", "-.")
#: File formats written (matplotlib's own writers), by suffix.
FORMATS = {".png": "png", ".pdf": "pdf", ".svg": "svg"}
#: The derived panels of the two-link layout, by ``channels=`` name.
DERIVED = ("tip_error", "tip_path")


@dataclass(frozen=True)
class Panel:
    """One axes of a figure: its quantity and the signals drawn on it.

    Attributes
    ----------
    quantity
        Axis label without unit, e.g. ``"contact force"``.
    channels
        (channel name, legend label) pairs, drawn in :data:`LINE_STYLES` order;
        the label names the signal's role, e.g. ``"λ_d  reference"``.
    kind
        ``"time"`` (channels against time), ``"tip_error"`` (|ρ − ρ_d| [m]
        against time), ``"tip_path"`` (tip_y against tip_x [m]) or
        ``"steady_state"`` (the first channel against time beside its steady
        value under the constant λ_d, Liu 2016 eq. 20: the second entry names it).
    """

    quantity: str
    channels: tuple[tuple[str, str], ...] = ()
    kind: str = "time"


#: Panels of the standard figure of each arm kind.
LAYOUTS: dict[str, tuple[Panel, ...]] = {
    # Liu (2016), Figs 5-6: (a) λ(t), λ_d(t), f(t, 0.7); (b) θ(t); (c) τ(t)
    "constrained_single_link": (
        Panel("contact force", (
            ("contact_force", r"$\lambda$  contact force"),
            ("contact_force_reference", r"$\lambda_d$  desired contact force"),
            ("virtual_contact_force", r"$f$  virtual contact force"),
        )),
        Panel(r"hub angle $\theta$", (("hub_angle", r"$\theta$"),)),
        Panel(r"hub torque $\tau$", (("hub_torque", r"$\tau$"),)),
    ),
    # Damaren (1998), Figs 7-8: tracking error, tip path against the desired one, joint rates
    "two_link": (
        Panel(r"tip error $|\rho - \rho_d|$", kind="tip_error"),
        Panel("tip path", (("tip", r"$\rho$  tip"), ("tip_reference", r"$\rho_d$  desired tip")), kind="tip_path"),
        Panel("joint rate", (("joint_rate_1", r"$\dot\theta_1$  joint 1"), ("joint_rate_2", r"$\dot\theta_2$  joint 2"))),
    ),
}


#: Liu (2016), Fig. 6, disturbance rejection: (a) λ(t); (b) θ(t); (c) τ(t), each beside the steady state under the
#: constant λ_d that the run was perturbed from: θ_d = λ_d ℓ²/(3EI) and τ_d = λ_d ℓ (eq. 20). Chosen instead of the
#: Fig. 5 layout when every run holds λ_d constant and does not start from rest (:func:`_steady_force`).
LIU_DISTURBANCE: tuple[Panel, ...] = (
    Panel("contact force", (
        ("contact_force", r"$\lambda$  contact force"),
        ("contact_force_reference", r"$\lambda_d$  desired contact force"),
    )),
    Panel(r"hub angle $\theta$", (
        ("hub_angle", r"$\theta$"),
        ("hub_angle_steady", r"$\theta_d = \lambda_d \ell^2/(3EI)$  steady state (eq. 20)"),
    ), kind="steady_state"),
    Panel(r"hub torque $\tau$", (
        ("hub_torque", r"$\tau$"),
        ("hub_torque_steady", r"$\tau_d = \lambda_d \ell$  steady state (eq. 20)"),
    ), kind="steady_state"),
)


@dataclass(frozen=True)
class _Run:
    """What a figure needs of an archive, a result or a measurement."""

    label: str
    arm: str
    time: np.ndarray
    channels: dict[str, np.ndarray]
    units: dict[str, str]
    roles: dict[str, str]
    params: dict[str, object]
    controller: dict[str, object]


def _as_run(item: Archive | Result | Measurement | str | os.PathLike, index: int) -> _Run:
    if isinstance(item, (str, os.PathLike)):
        item = load(item)
    if isinstance(item, Measurement):
        name = Path(item.source).name if item.source else f"measurement {index + 1}"
        return _Run(f"measured: {name}", item.arm, item.time, {n: c.values for n, c in item.channels.items()},
                    {n: c.unit for n, c in item.channels.items()}, {n: c.role for n, c in item.channels.items()},
                    dict(item.parameters), {})
    if isinstance(item, Archive):
        label, arm, success = item.name or item.path.stem, item.arm, item.success
        params, controller = dict(item.params), item.metadata.get("controller")
    elif isinstance(item, Result):
        label = str(item.metadata.get("name") or f"run {index + 1}")
        arm, success = str(item.metadata.get("arm", "")), item.success
        params, controller = dict(item.params), item.metadata.get("controller")
    else:
        raise TypeError(f"archives[{index}] is a {type(item).__name__}; expected an Archive, a Result, "
                        "a Measurement or a path")
    if not success:
        label += " (failed)"
    controller = dict(controller) if isinstance(controller, dict) else {}
    return _Run(label, arm, item.time, item.channels, item.units, item.roles, params, controller)


def _generic_layout(runs: Sequence[_Run]) -> tuple[Panel, ...]:
    """One panel per output channel of any run (all channels when there are no outputs)."""
    names: dict[str, None] = {}
    for run in runs:
        names.update({n: None for n in run.channels if run.roles.get(n, "output") == "output"})
    if not names:
        for run in runs:
            names.update(dict.fromkeys(run.channels))
    return tuple(Panel(name.replace("_", " "), ((name, name),)) for name in names)


def _steady_force(run: _Run) -> float | None:
    """λ_d [N] of a disturbance-rejection run (Liu 2016, Fig. 6), else None.

    Such a run holds ``contact_force_reference`` constant and starts away from rest (θ(0) ≠ 0: perturbed from
    the steady state); the force regulation of Fig. 5 starts from rest and its λ_d varies.
    """
    ref, angle = run.channels.get("contact_force_reference"), run.channels.get("hub_angle")
    if run.arm != "constrained_single_link" or ref is None or angle is None or len(ref) == 0:
        return None
    if not all(isinstance(run.params.get(k), (int, float)) for k in ("link.length", "link.EI")):
        return None
    ref = np.asarray(ref, dtype=float)
    constant = np.ptp(ref) <= 1e-9 * max(1.0, float(np.max(np.abs(ref))))
    return float(ref[0]) if constant and abs(float(angle[0])) > 0 else None


def _steady_values(run: _Run) -> dict[str, float]:
    """θ_d [rad] and τ_d [N m] of the steady state under λ_d (Liu 2016, eq. 20: θ = λℓ²/(3EI), τ = λℓ)."""
    force = _steady_force(run)
    if force is None:
        return {}
    length, ei = float(run.params["link.length"]), float(run.params["link.EI"])
    return {"hub_angle_steady": force * length**2 / (3.0 * ei), "hub_torque_steady": force * length}


def _draw_steady_state(ax, runs: Sequence[_Run], panel: Panel, styles: dict[str, str]) -> bool:
    (name, label), (steady_name, steady_label) = panel.channels
    drawn = False
    for k, run in enumerate(runs):
        if name not in run.channels:
            continue
        ax.plot(run.time, run.channels[name], color=f"C{k % 10}", linestyle=LINE_STYLES[0], linewidth=1.2)
        drawn = True
        steady = _steady_values(run).get(steady_name)
        if steady is not None:
            ax.axhline(steady, color=f"C{k % 10}", linestyle=LINE_STYLES[1], linewidth=1.0)
            styles.setdefault(steady_label, LINE_STYLES[1])
    if drawn and name == "hub_angle" and len(runs) == 1 and "hub_angle_steady" in _steady_values(runs[0]):
        offset = float(runs[0].channels[name][0]) - _steady_values(runs[0])["hub_angle_steady"]
        ax.set_title(rf"disturbance $\Delta\theta = \theta(0) - \theta_d$ = {offset:.4g} rad", fontsize="small")
    return drawn


def _layout(runs: Sequence[_Run]) -> tuple[Panel, ...]:
    if runs and all(_steady_force(run) is not None for run in runs):
        return LIU_DISTURBANCE
    arms = {run.arm for run in runs}
    if len(arms) == 1 and (arm := arms.pop()) in LAYOUTS:
        return LAYOUTS[arm]
    return _generic_layout(runs)


def panels_from(spec: Sequence[str], known: Sequence[str]) -> tuple[Panel, ...]:
    """Panels named on the command line: ``["hub_angle", "contact_force+contact_force_reference", "tip_error"]``.

    Raises
    ------
    FlexsimError
        For a name that is no channel of the runs nor a derived panel (with the known names).
    """
    panels = []
    choices = [*known, *DERIVED]
    for entry in spec:
        names = [n.strip() for n in entry.split("+") if n.strip()]
        for name in names:
            if name not in choices:
                raise FlexsimError(f"--channels {name!r}: not a channel of these files{did_you_mean(name, choices)}; "
                                   f"known: {', '.join(choices)}")
        if names in (["tip_error"], ["tip_path"]):
            panels.append(next(p for p in LAYOUTS["two_link"] if p.kind == names[0]))
        elif any(n in DERIVED for n in names):
            raise FlexsimError(f"--channels {entry!r}: tip_error and tip_path are panels of their own; "
                               "separate them with a comma")
        else:
            quantity = names[0].replace("_", " ") if len(names) == 1 else ", ".join(n.replace("_", " ") for n in names)
            panels.append(Panel(quantity, tuple((n, n.replace("_", " ")) for n in names)))
    return tuple(panels)


def _unit(runs: Sequence[_Run], panel: Panel) -> str:
    """Unit of a panel's channels, from the first run that has one (else the known unit)."""
    if panel.kind in ("tip_error", "tip_path"):
        return "m"
    for name, _ in panel.channels:
        for run in runs:
            if run.units.get(name):
                return run.units[name]
    return next((CHANNEL_UNITS[n] for n, _ in panel.channels if n in CHANNEL_UNITS), "rad/s"
                if all(n.startswith("joint_rate") for n, _ in panel.channels) and panel.channels else "")


def _note(ax, text: str) -> None:
    ax.text(0.5, 0.5, text, transform=ax.transAxes, ha="center", va="center", color="0.4", wrap=True)


def _draw_time(ax, runs: Sequence[_Run], panel: Panel, styles: dict[str, str]) -> bool:
    drawn, differentiated = False, False
    for k, run in enumerate(runs):
        channels = run.channels
        if any(n.startswith("joint_rate") for n, _ in panel.channels):
            rates, diff = tracking.joint_rates(run.time, run.channels)
            channels, differentiated = {**run.channels, **rates}, differentiated or diff
        for (name, label), style in zip(panel.channels, LINE_STYLES):
            if name in channels:
                ax.plot(run.time, channels[name], color=f"C{k % 10}", linestyle=style, linewidth=1.2)
                drawn = True
                if len(panel.channels) > 1:
                    styles.setdefault(label, style)
    if differentiated:
        ax.set_title("rates differentiated from the joint angles (no rate channel recorded)", fontsize="small")
    return drawn


def _desired(run: _Run) -> tuple[np.ndarray, str] | None:
    return tracking.desired_tip_path(run.time, run.channels, run.params, run.controller)


def _draw_tip_error(ax, runs: Sequence[_Run]) -> bool:
    drawn, missing, finals = False, [], []
    for k, run in enumerate(runs):
        desired = _desired(run)
        error = None if desired is None else tracking.tip_error(run.channels, desired[0])
        if error is None:
            missing.append(run.label)
            continue
        ax.plot(run.time, error, color=f"C{k % 10}", linewidth=1.2)
        finals.append((k, error[-1]))
        drawn = True
    if drawn:
        positive = np.concatenate([line.get_ydata() for line in ax.get_lines()])
        if np.all(positive[np.isfinite(positive)] > 0):
            ax.set_yscale("log")
        text = "final: " + ", ".join(f"{e * 1e3:.3g} mm" for _, e in finals)
        ax.text(0.99, 0.95, text, transform=ax.transAxes, ha="right", va="top", fontsize="small")
    if missing:
        message = "no desired trajectory in " + ", ".join(missing)
        if drawn:
            ax.set_title(message, fontsize="small")
        else:
            _note(ax, message)
    return drawn


def _draw_tip_path(ax, runs: Sequence[_Run], panel: Panel, styles: dict[str, str]) -> bool:
    drawn, missing = False, []
    (_, tip_label), (_, desired_label) = panel.channels
    for k, run in enumerate(runs):
        if "tip_x" in run.channels and "tip_y" in run.channels:
            ax.plot(run.channels["tip_x"], run.channels["tip_y"], color=f"C{k % 10}", linewidth=1.2)
            styles.setdefault(tip_label, "-")
            drawn = True
        desired = _desired(run)
        if desired is None:
            missing.append(run.label)
        else:
            ax.plot(desired[0][:, 0], desired[0][:, 1], color=f"C{k % 10}", linestyle="--", linewidth=1.0)
            styles.setdefault(desired_label, "--")
    ax.set_xlabel("tip x [m]")
    ax.set_aspect("equal", adjustable="datalim")
    if missing and drawn:
        ax.set_title("no desired trajectory in " + ", ".join(missing), fontsize="small")
    return drawn


def figure(archives: Sequence[Archive | Result | Measurement | str | os.PathLike], title: str | None = None,
           channels: Sequence[str] | None = None) -> Figure:
    """Build the standard figure of one or more runs or measurements (see the module docstring).

    Parameters
    ----------
    archives
        Archives, results, measurements (or archive paths) to overlay, at least
        one; the layout is that of their arm kind when all share one, else one
        panel per output channel.
    title
        Figure title; default the run names.
    channels
        Panels to draw instead of the layout (:func:`panels_from`).

    Returns
    -------
    Figure
        Its one figure legend names each run by colour, then the signals of the
        panels that hold several, by line style.
    """
    if len(archives) == 0:
        raise ValueError("archives must hold at least one archive")
    runs = [_as_run(item, k) for k, item in enumerate(archives)]
    if channels:
        panels = panels_from(channels, list(dict.fromkeys(n for run in runs for n in run.channels)))
    else:
        panels = _layout(runs)
    fig = Figure(figsize=(7.0, 1.4 + 2.4 * max(len(panels), 1)), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(max(len(panels), 1), 1, squeeze=False)[:, 0]
    styles: dict[str, str] = {}
    time_axes = [ax for ax, panel in zip(axes, panels) if panel.kind != "tip_path"]
    for k, (ax, panel) in enumerate(zip(axes, panels)):
        if panel.kind == "tip_error":
            drawn = _draw_tip_error(ax, runs)
        elif panel.kind == "tip_path":
            drawn = _draw_tip_path(ax, runs, panel, styles)
        elif panel.kind == "steady_state":
            drawn = _draw_steady_state(ax, runs, panel, styles)
        else:
            drawn = _draw_time(ax, runs, panel, styles)
        unit = _unit(runs, panel)
        ylabel = "tip y" if panel.kind == "tip_path" else panel.quantity
        ax.set_ylabel(f"{ylabel} [{unit}]" if unit else ylabel)
        ax.text(0.01, 0.95, f"({chr(ord('a') + k)})", transform=ax.transAxes, va="top", ha="left", fontweight="bold")
        ax.grid(True, which="both", alpha=0.3)
        if not drawn and panel.kind != "tip_error":  # the tip error says why it has none
            _note(ax, "no data")
    for ax in time_axes[1:]:
        ax.sharex(time_axes[0])
    if time_axes:
        time_axes[-1].set_xlabel("time $t$ [s]")
    handles = [Line2D([], [], color=f"C{k % 10}", linewidth=2.0) for k in range(len(runs))]
    labels = [run.label for run in runs]
    handles += [Line2D([], [], color="0.45", linestyle=style) for style in styles.values()]
    labels += list(styles)
    fig.legend(handles, labels, loc="outside lower center", ncols=min(len(labels), 3), fontsize="small",
               title="colour: run" + ("; line style: signal" if styles else ""), title_fontsize="small")
    fig.suptitle(title if title is not None else ", ".join(run.label for run in runs)[:120])
    return fig


def save(fig: Figure, path: str | os.PathLike) -> Path:
    """Write `fig` in the format of the suffix of `path` (:data:`FORMATS`)."""
    path = Path(path)
    fmt = FORMATS.get(path.suffix.lower())
    if fmt is None:
        raise FlexsimError(f"{path}: unknown figure format {path.suffix!r}; use one of {', '.join(FORMATS)}")
    fig.savefig(path, format=fmt, dpi=120)
    return path


def plot_archives(archives: Sequence[Archive | Result | Measurement | str | os.PathLike], path: str | os.PathLike,
                  title: str | None = None, channels: Sequence[str] | None = None) -> Path:
    """Write the standard figure of `archives` (see :func:`figure`) as PNG, PDF or SVG (by the suffix of `path`).

    Returns
    -------
    Path
        `path`.
    """
    return save(figure(archives, title, channels), path)


def plot_result(result: Result, path: str | os.PathLike, title: str | None = None) -> Path:
    """Write the standard figure of one :class:`~flexsim.result.Result` (PNG, PDF or SVG by suffix).

    The layout follows ``result.metadata["arm"]``; the legend names
    ``result.metadata["name"]``.
    """
    return plot_archives([result], path, title)
