"""The figure of a parameter sweep: one panel per quantity against the swept values."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from flexsim.errors import SweepError
from flexsim.files.sweep_archive import SweepArchive, axis_label
from flexsim.plots.runs import save

__all__ = ["default_quantities", "figure", "plot"]


def _columns(values: np.ndarray) -> np.ndarray:
    return values[:, None] if values.ndim == 1 else values


def default_quantities(state: SweepArchive) -> list[str]:
    """Modal sweeps: J_alpha and frequencies_hz; run sweeps: the peak of every channel (at most 6)."""
    if state.spec["kind"] == "modes":
        return [q for q in ("J_alpha", "frequencies_hz") if q in state.results]
    return [q for q in state.results if q.endswith(".peak")][:6]


def figure(state: SweepArchive, quantities: list[str] | None = None):
    """Figure of a sweep: one panel per quantity against x (J_α on a log axis, one line per mode)."""
    quantities = quantities or default_quantities(state)
    unknown = [q for q in quantities if q not in state.results]
    if unknown:
        raise SweepError(f"--plot {unknown[0]!r}: not a quantity of this sweep; known: {', '.join(state.results)}")
    fig = Figure(figsize=(6.5, 1.2 + 2.6 * max(len(quantities), 1)), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(max(len(quantities), 1), 1, sharex=True, squeeze=False)[:, 0]
    x = state.values
    spec = state.spec
    for ax, q in zip(axes, quantities):
        y = _columns(state.results[q])
        for k in range(y.shape[1]):
            label = rf"$\alpha$ = {k + 1}" if q in ("J_alpha", "frequencies_hz") else None
            ax.plot(x, y[:, k], marker=".", linewidth=1.2, label=label)
        positive = y[np.isfinite(y)]
        if q == "J_alpha" and positive.size and np.all(positive > 0):
            ax.set_yscale("log")
        # archives written before units were stored: the modal quantities' units are known
        unit = state.units.get(q) or {"frequencies_hz": "Hz", "J_alpha": "-"}.get(q, "")
        name = {"J_alpha": r"$J_\alpha$", "frequencies_hz": "frequency"}.get(q, q)
        ax.set_ylabel(f"{name} [{unit}]" if unit else name)
        ax.grid(True, which="both", alpha=0.3)
        if y.shape[1] > 1:
            ax.legend(fontsize="small")
    if spec.get("spacing") == "log":
        axes[-1].set_xscale("log")
    axes[-1].set_xlabel(axis_label(spec["keys"], spec["per"]))
    fig.suptitle(f"{spec['name']}: {Path(spec['target']).name}")
    return fig


def plot(state: SweepArchive, path: str | os.PathLike, quantities: list[str] | None = None) -> Path:
    """Write :func:`figure` of a sweep as PNG, PDF or SVG (by the suffix of `path`)."""
    return save(figure(state, quantities), path)
