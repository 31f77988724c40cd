"""Pictures of what the chooser learned: the style-by-situation heat map and the learning curve.

Both return a `steerlab.viz.PlotFigure` (pyplot-free; a notebook shows it as PNG).

Taught in notebook 07_learning_which_abstraction.
"""

from __future__ import annotations

import numpy as np

from steerlab.viz import PlotFigure
from steerlab.viz.overlays import PALETTE


def heatmap(
    data: dict, title: str = "posterior success rate per situation and style"
) -> PlotFigure:
    """``data`` from `heatmap_data` (or a result's ``"heatmap"``): rows are situations, columns
    styles, each cell the posterior mean with the trials behind it; the best style of each row is
    boxed."""
    means, counts = np.asarray(data["means"], float), np.asarray(data["counts"], int)
    if not data["labels"]:
        raise ValueError("heatmap: no situations to show (the chooser has seen no trials)")
    if (
        means.ndim != 2
        or means.shape != counts.shape
        or means.shape != (len(data["labels"]), len(data["arms"]))
    ):
        raise ValueError(
            f"heatmap: means {means.shape} and counts {counts.shape} must be (rows, arms) "
            f"= ({len(data['labels'])}, {len(data['arms'])})"
        )
    fig = PlotFigure(
        figsize=(1.1 * len(data["arms"]) + 2.6, 0.45 * len(data["labels"]) + 1.4),
        layout="constrained",
    )
    ax = fig.subplots()
    image = ax.imshow(
        means, cmap="viridis", vmin=0.0, vmax=max(1e-6, float(means.max())), aspect="auto"
    )
    for i in range(means.shape[0]):
        best = int(np.argmax(means[i]))
        for j in range(means.shape[1]):
            ax.text(
                j,
                i,
                f"{means[i, j]:.2f}\n{counts[i, j]}",
                ha="center",
                va="center",
                fontsize=7,
                color="black" if means[i, j] > 0.6 * means.max() else "white",
                fontweight="bold" if j == best else "normal",
            )
        ax.add_patch(_box(best, i))
    ax.set_xticks(range(len(data["arms"])), data["arms"], rotation=30, ha="right")
    ax.set_yticks(range(len(data["labels"])), data["labels"])
    ax.set_title(title, fontsize=9)
    fig.colorbar(image, ax=ax, shrink=0.8, label="success rate")
    return fig


def _box(x: int, y: int):
    from matplotlib.patches import Rectangle

    return Rectangle((x - 0.5, y - 0.5), 1, 1, fill=False, edgecolor="white", lw=2)


def learning_curve_figure(
    curve: list[dict], title: str = "held-out success of the chosen style"
) -> PlotFigure:
    """The learned chooser's held-out success (±1 s.e.) against trials seen, offline then online,
    with the references (hand-written rules, best single style, random style, best possible) as
    dashed lines."""
    if not curve:
        raise ValueError("learning_curve_figure: the curve has no points")
    fig = PlotFigure(figsize=(5.5, 3.2), layout="constrained")
    ax = fig.subplots()
    x = np.array([p["trials"] for p in curve])
    mean, sem = (np.array([p["learned"][k] for p in curve], float) for k in (0, 1))
    ax.plot(x, mean, "o-", color=PALETTE[0], lw=1.5, ms=4, label="learned chooser")
    ax.fill_between(x, mean - sem, mean + sem, color=PALETTE[0], alpha=0.2)
    for k, name in enumerate(("rules", "single style", "random style", "best possible"), 1):
        ax.plot(
            x, [p[name][0] for p in curve], "--", color=PALETTE[k % len(PALETTE)], lw=1, label=name
        )
    offline = [p["trials"] for p in curve if p["phase"] == "offline"]
    if offline and len(offline) < len(curve):
        ax.axvline(max(offline), color="grey", lw=0.8, ls=":")
        ax.text(max(offline), ax.get_ylim()[1], " online", va="top", fontsize=7, color="grey")
    ax.set_xlabel("trials seen")
    ax.set_ylabel("success rate")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title(title, fontsize=9)
    return fig
