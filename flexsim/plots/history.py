"""The figure of the comparison history: error against model version, one line per channel."""

from __future__ import annotations

from matplotlib.figure import Figure

__all__ = ["figure"]


def figure(entries: list[dict], title: str = ""):
    """Error against model version: RMS error / noise per channel (log scale), one point per version."""
    # constrained layout makes room for the tick labels, however long the effect names
    fig = Figure(figsize=(max(7.5, 1.3 * len(entries)), 4.6), layout="constrained")
    ax = fig.add_subplot(1, 1, 1)
    versions = [e["version"] for e in entries]
    channels = sorted({c for e in entries for c in e["errors"]})
    for c in channels:
        ys = [e["errors"].get(c, {}).get("error_noise", float("nan")) for e in entries]
        ax.plot(versions, ys, "o-", label=c)
    ax.axhline(1.0, color="0.3", lw=1, ls="--", label="noise level")
    ax.set_yscale("log")
    ax.set_xlabel("model version")
    ax.set_ylabel("RMS residual / noise_std")
    ax.set_xticks(versions)
    labels = []
    for e in entries:
        names = "\n+ ".join(x["name"].replace("parameter:", "") for x in e["effects"]) or "nominal"
        labels.append(f"{e['version']}\n{names}")
    ax.set_xticklabels(labels, fontsize=7)
    ax.legend(fontsize=8)
    ax.set_title(title or "comparison history: error against model version", fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    return fig
