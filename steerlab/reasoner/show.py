"""Pictures of reasoner answers: each frame with its command's points and trace drawn in, the
rationale beneath; the scenes and the pixels of the held-out-object comparison.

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


def pointed_pixels(answer) -> dict:
    """``{"command": (2,) or None, "grounded": (2,) or None}``: the first point of an answer's
    command (a trace's start) and its grounding head's point (`steerlab.reasoner.Decoded`)."""
    marks = command_marks(answer.command)
    first = next((m[0] for m in (marks["points"], marks["trace"]) if m is not None), None)
    return {"command": first, "grounded": getattr(answer, "grounded", None)}


def held_out_scene(family: str, seed: int) -> dict:
    """The first frame of a seeded semantic-split task, whose object is one of
    `steerlab.sim.HELD_OUT_NAMES`: ``{"image": (H, W, 3) uint8, "state": (7,), "task": str,
    "name": the held-out kind, "centre": (2,) its pixel}``."""
    from steerlab import sim

    task, layout = sim.sample_task(family, np.random.default_rng(seed), "semantic")
    env = sim.SteerEnv(task)
    try:
        obs, _ = env.reset(seed=seed, options={"layout": layout})
        truth = env.privileged()
    finally:
        env.close()
    names = truth["object_names"]
    name = next(n for n in names if n in sim.HELD_OUT_NAMES)
    return {
        "image": obs["image"],
        "state": obs["state"],
        "task": task.instruction,
        "name": name,
        "centre": truth["object_pixels"][names.index(name)],
    }


def answers_figure(
    images: list[np.ndarray],
    answers: list,
    titles: list[str] | None = None,
    ncols: int = 3,
    width: int = 38,
    size: int = 256,
    marks: list[dict] | None = None,
):
    """A `steerlab.viz.PlotFigure`: per answer (any object with ``command`` and ``rationale``) the
    marked frame, the command in bold and the wrapped rationale. ``images`` are ``(H, W, 3)`` uint8
    camera frames; ``marks``, per answer, more points to draw before the command's:
    ``{"points": (K, 2) pixels, "labels": K names}``."""
    from steerlab.viz import PlotFigure, annotate

    if len(images) != len(answers) or not answers:
        raise ValueError(
            f"answers_figure: {len(images)} images for {len(answers)} answers (want the same, >= 1)"
        )
    if marks is not None and len(marks) != len(answers):
        raise ValueError(f"answers_figure: {len(marks)} marks for {len(answers)} answers")
    rows = -(-len(answers) // ncols)
    fig = PlotFigure(figsize=(3.4 * ncols, 5.2 * rows), layout="constrained")
    axes = fig.subplots(rows, ncols, squeeze=False)
    for k, ax in enumerate(axes.flat):
        ax.axis("off")
        if k >= len(answers):
            continue
        answer = answers[k]
        drawn = command_marks(answer.command)
        if marks is not None and marks[k]:
            extra = np.asarray(marks[k]["points"]).reshape(-1, 2)
            own = np.zeros((0, 2)) if drawn["points"] is None else drawn["points"]
            drawn["points"] = np.concatenate([extra, own])
            drawn["labels"] = [*marks[k]["labels"], *[""] * len(own)]
        ax.imshow(annotate(images[k], size=size, **drawn))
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
