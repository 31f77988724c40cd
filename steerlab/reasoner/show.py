"""Pictures of reasoner answers: each frame with its command's points and trace drawn in, the
rationale beneath.

Taught in notebook 05_embodied_reasoner.
"""

from __future__ import annotations

import textwrap

import numpy as np


def command_marks(command: str) -> dict:
    """``{"points": (N, 2) or None, "trace": (M, 2) or None}`` pixel marks of a command (empty for a
    bad one)."""
    from steerlab.commands import parse

    try:
        cmd = parse(command)
    except ValueError:
        return {"points": None, "trace": None}
    points = [
        p for p in (getattr(cmd, "start", None), getattr(cmd, "point", None)) if p is not None
    ]
    trace = getattr(cmd, "points", None)
    return {
        "points": np.array(points) if points else None,
        "trace": np.array(trace) if trace else None,
    }


def answers_figure(
    images: list[np.ndarray],
    answers: list,
    titles: list[str] | None = None,
    ncols: int = 3,
    width: int = 38,
    size: int = 256,
):
    """A `steerlab.viz.PlotFigure`: per answer (any object with ``command`` and ``rationale``) the
    marked frame, the command in bold and the wrapped rationale. ``images`` are ``(H, W, 3)`` uint8
    camera frames."""
    from steerlab.viz import PlotFigure, annotate

    if len(images) != len(answers) or not answers:
        raise ValueError(
            f"answers_figure: {len(images)} images for {len(answers)} answers (want the same, >= 1)"
        )
    rows = -(-len(answers) // ncols)
    fig = PlotFigure(figsize=(3.4 * ncols, 5.2 * rows), layout="constrained")
    axes = fig.subplots(rows, ncols, squeeze=False)
    for k, ax in enumerate(axes.flat):
        ax.axis("off")
        if k >= len(answers):
            continue
        answer = answers[k]
        ax.imshow(annotate(images[k], size=size, **command_marks(answer.command)))
        head = f"{titles[k]}\n" if titles else ""
        ax.set_title(
            head + "\n".join(textwrap.wrap(answer.command, width)), fontsize=8, fontweight="bold"
        )
        if answer.rationale:
            ax.text(
                0,
                1.02 * size,
                "\n".join(textwrap.wrap(answer.rationale, width + 8)),
                fontsize=7,
                va="top",
            )
    return fig
