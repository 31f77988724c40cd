"""Matplotlib figures for the course: filmstrips, top-down gripper paths, bars, loss curves, rates.

Every function returns a `PlotFigure` (a ``matplotlib.figure.Figure``) built without
pyplot, so nothing is shown twice and nothing piles up in pyplot's figure list; a
notebook displays the returned figure as PNG, a script calls ``fig.savefig``. Pass
``ax`` to draw into an existing figure instead.
"""

from __future__ import annotations

import io
import math
from collections.abc import Mapping, Sequence

import numpy as np
from matplotlib.figure import Figure

from steerlab.viz.overlays import PALETTE, check_image


class PlotFigure(Figure):
    """A pyplot-free figure that Jupyter shows as PNG (IPython has no formatter for it until pyplot
    loads)."""

    def _repr_png_(self) -> bytes:
        buf = io.BytesIO()
        self.savefig(buf, format="png")
        return buf.getvalue()


def _figure(ax, figsize):
    """(figure, axes): ``ax``'s own, or a fresh single-axes figure."""
    if ax is not None:
        return ax.figure, ax
    fig = PlotFigure(figsize=figsize, layout="constrained")
    return fig, fig.subplots()


def frame_grid(images, titles=None, ncols: int = 8, tile_inches: float = 1.6) -> PlotFigure:
    """A filmstrip of frames (each uint8 H x W x 3) in rows of ``ncols``, each with an optional
    title."""
    images = [check_image(im, f"images[{i}]") for i, im in enumerate(images)]
    if not images:
        raise ValueError("images: nothing to show")
    if int(ncols) <= 0:
        raise ValueError(f"ncols {ncols}: must be positive")
    if titles is not None and len(titles) != len(images):
        raise ValueError(f"titles: {len(titles)} titles for {len(images)} images")
    ncols = min(int(ncols), len(images))
    nrows = math.ceil(len(images) / ncols)
    fig = PlotFigure(
        figsize=(tile_inches * ncols, (tile_inches + 0.2) * nrows), layout="constrained"
    )
    axes = np.atleast_1d(fig.subplots(nrows, ncols, squeeze=False)).ravel()
    for i, ax in enumerate(axes):
        ax.set_axis_off()
        if i < len(images):
            ax.imshow(images[i], interpolation="nearest")
            if titles is not None:
                ax.set_title(str(titles[i]), fontsize=8)
    return fig


def plot_gripper_paths(paths_xy, labels=None, ax=None, title: str | None = None) -> PlotFigure:
    """Top-down gripper paths in the base frame: x (forward) up the page, y (left) to the left.

    Each path is (T, >= 2) with columns x, y first (so 7-D states work as given); a
    circle marks the start, a cross the end, a triangle the robot base.
    """
    paths = []
    for i, p in enumerate(paths_xy):
        arr = np.asarray(p, dtype=float)
        if (
            arr.ndim != 2
            or arr.shape[1] < 2
            or len(arr) == 0
            or not np.all(np.isfinite(arr[:, :2]))
        ):
            raise ValueError(
                f"paths_xy[{i}]: expected a finite (T >= 1, >= 2) array of x, y, got shape "
                f"{arr.shape}"
            )
        paths.append(arr[:, :2])
    if labels is not None and len(labels) != len(paths):
        raise ValueError(f"labels: {len(labels)} labels for {len(paths)} paths")
    fig, ax = _figure(ax, (4.5, 4.5))
    ax.scatter([0], [0], marker="^", s=80, color="black", label="robot base")
    for i, path in enumerate(paths):
        color = PALETTE[i % len(PALETTE)]
        ax.plot(
            path[:, 1],
            path[:, 0],
            color=color,
            lw=1.5,
            label=None if labels is None else str(labels[i]),
        )
        ax.scatter(path[:1, 1], path[:1, 0], marker="o", s=25, color=color)
        ax.scatter(path[-1:, 1], path[-1:, 0], marker="x", s=40, color=color)
    ax.set_xlabel("y (m, left is +)")
    ax.set_ylabel("x (m, forward)")
    if not ax.xaxis_inverted():
        ax.invert_xaxis()  # +y (the robot's left) on the left of the page
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    if title:
        ax.set_title(title)
    return fig


def _check_results(results) -> tuple[list[str], list[str]]:
    """(methods, splits in first-seen order) of ``{method: {split: (mean, sem)}}``; ValueError on
    bad entries."""
    if not isinstance(results, Mapping) or not results:
        raise ValueError("results: expected a non-empty {method: {split: (mean, sem)}} mapping")
    splits: list[str] = []
    for method, per_split in results.items():
        if not isinstance(per_split, Mapping):
            raise ValueError(
                f"results[{method!r}]: expected {{split: (mean, sem)}}, got "
                f"{type(per_split).__name__}"
            )
        for split, value in per_split.items():
            pair = np.asarray(value, dtype=float)
            if pair.shape != (2,) or not np.all(np.isfinite(pair)) or pair[1] < 0:
                raise ValueError(
                    f"results[{method!r}][{split!r}] = {value!r}: expected finite (mean, sem) "
                    "with sem >= 0"
                )
            if split not in splits:
                splits.append(split)
    return list(results), splits


def bar_chart_with_errors(
    results, title: str | None = None, paper=None, ax=None, ylabel: str = "success rate"
) -> PlotFigure:
    """Grouped bars: one group per split, one bar per method, ±1 standard error whiskers.

    ``results`` is ``{method: {split: (mean, sem)}}``; ``paper`` (optional) is
    ``{method: {split: value}}`` drawn as hollow diamonds on the matching bars.
    """
    methods, splits = _check_results(results)
    for method, per_split in (paper or {}).items():
        for split, value in per_split.items():
            if method not in results or split not in results[method]:
                raise ValueError(
                    f"paper[{method!r}][{split!r}]: no measured bar to compare it with"
                )
            if not np.isfinite(float(value)):
                raise ValueError(
                    f"paper[{method!r}][{split!r}] = {value!r}: must be a finite number"
                )
    fig, ax = _figure(ax, (max(4.0, 1.1 * len(splits) * max(1, len(methods)) ** 0.5 + 2), 3.2))
    width = 0.8 / len(methods)
    centres = np.arange(len(splits))
    paper_drawn = False
    for m, method in enumerate(methods):
        offsets = centres - 0.4 + width * (m + 0.5)
        here = [(x, results[method][s]) for x, s in zip(offsets, splits) if s in results[method]]
        xs = [x for x, _ in here]
        means = [float(v[0]) for _, v in here]
        sems = [float(v[1]) for _, v in here]
        color = PALETTE[m % len(PALETTE)]
        ax.bar(
            xs,
            means,
            width * 0.95,
            yerr=sems,
            capsize=3,
            color=color,
            label=str(method),
            error_kw=dict(lw=1, ecolor="black"),
        )
        for x, split in zip(offsets, splits):
            if paper and split in paper.get(method, {}):
                ax.scatter(
                    [x],
                    [float(paper[method][split])],
                    marker="D",
                    s=40,
                    facecolors="none",
                    edgecolors="black",
                    linewidths=1.5,
                    zorder=4,
                    label=None if paper_drawn else "paper",
                )
                paper_drawn = True
    ax.set_xticks(centres, [str(s) for s in splits])
    ax.set_ylabel(ylabel)
    values = [float(v[0]) + float(v[1]) for r in results.values() for v in r.values()]
    values += [float(v) for r in (paper or {}).values() for v in r.values()]
    if min(values + [0.0]) >= 0 and max(values) <= 1.0:
        ax.set_ylim(0, 1.05)
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    if title:
        ax.set_title(title)
    return fig


def _series(history) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray], str]:
    """(x per series, values per series, x label) from either history layout `loss_curves`
    accepts."""
    if isinstance(history, Mapping):
        ys = {str(k): np.asarray(v, dtype=float) for k, v in history.items()}
        for k, v in ys.items():
            if v.ndim != 1:
                raise ValueError(
                    f"history[{k!r}]: expected a 1-D sequence of numbers, got shape {v.shape}"
                )
        return {k: np.arange(len(v)) for k, v in ys.items()}, ys, "step"
    if isinstance(history, Sequence) and history and all(isinstance(r, Mapping) for r in history):
        x_key = next((k for k in ("step", "epoch") if all(k in r for r in history)), None)
        xs, ys = {}, {}
        for i, record in enumerate(history):
            for k, v in record.items():
                if k == x_key:
                    continue
                try:
                    value = float(v)
                except (TypeError, ValueError):
                    raise ValueError(f"history[{i}][{k!r}] = {v!r}: not a number") from None
                xs.setdefault(k, []).append(float(record[x_key]) if x_key else i)
                ys.setdefault(k, []).append(value)
        return (
            {k: np.asarray(v) for k, v in xs.items()},
            {k: np.asarray(v) for k, v in ys.items()},
            x_key or "record",
        )
    raise ValueError(
        "history: expected {name: [values]} or a non-empty list of {name: value} records"
    )


def loss_curves(
    history, keys=None, ax=None, log: bool = False, title: str | None = None
) -> PlotFigure:
    """Training curves: ``history`` is ``{name: [value per step]}`` or a list of per-step/epoch
    records ``[{"epoch": 0, "train_loss": ..., "val_loss": ...}, ...]`` (``step``/``epoch`` is the x
    axis).

    ``keys`` selects series (default: all); ``log`` uses a log y axis.
    """
    xs, ys, x_label = _series(history)
    keys = list(ys) if keys is None else list(keys)
    missing = [k for k in keys if k not in ys]
    if missing or not keys:
        raise ValueError(f"keys {missing or keys}: not in history (has {sorted(ys)})")
    if log and any(np.any(ys[k] <= 0) for k in keys):
        raise ValueError("log: every plotted value must be positive for a log axis")
    fig, ax = _figure(ax, (5.0, 3.2))
    for i, k in enumerate(keys):
        ax.plot(
            xs[k],
            ys[k],
            color=PALETTE[i % len(PALETTE)],
            lw=1.5,
            label=k,
            marker="o" if len(ys[k]) < 30 else None,
            ms=3,
        )
    if log:
        ax.set_yscale("log")
    ax.set_xlabel(x_label)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    if title:
        ax.set_title(title)
    return fig


def rate_heatmap(
    means,
    sems,
    counts,
    row_labels: Sequence[str],
    col_labels: Sequence[str],
    title: str | None = None,
    ax=None,
) -> PlotFigure:
    """Rates in 0..1 as a heat map: ``means``, ``sems`` (R, C) floats (NaN: no data, drawn grey),
    ``counts`` (R, C) ints; each cell reads "mean ± sem" over "n = count"."""
    means, sems = np.asarray(means, dtype=float), np.asarray(sems, dtype=float)
    counts = np.asarray(counts)
    shape = (len(row_labels), len(col_labels))
    if means.shape != shape or sems.shape != shape or counts.shape != shape:
        raise ValueError(
            f"rate_heatmap: means {means.shape}, sems {sems.shape} and counts {counts.shape} "
            f"must all be (rows, columns) = {shape}"
        )
    seen = means[np.isfinite(means)]
    if seen.size and (seen.min() < 0 or seen.max() > 1):
        raise ValueError(f"rate_heatmap: means must lie in 0..1, got {seen.min()}..{seen.max()}")
    fig, ax = _figure(ax, (1.5 * shape[1] + 2.4, 0.6 * shape[0] + 1.4))
    ax.set_facecolor("0.85")
    image = ax.imshow(np.ma.masked_invalid(means), cmap="viridis", vmin=0, vmax=1, aspect="auto")
    for i in range(shape[0]):
        for j in range(shape[1]):
            text = "-" if not np.isfinite(means[i, j]) else f"{means[i, j]:.2f} ± {sems[i, j]:.2f}"
            ax.text(
                j,
                i,
                f"{text}\nn = {counts[i, j]}",
                ha="center",
                va="center",
                fontsize=7,
                color="black" if not np.isfinite(means[i, j]) or means[i, j] > 0.6 else "white",
            )
    ax.set_xticks(range(shape[1]), [str(c) for c in col_labels])
    ax.set_yticks(range(shape[0]), [str(r) for r in row_labels])
    fig.colorbar(image, ax=ax, shrink=0.8, label="rate")
    if title:
        ax.set_title(title, fontsize=9)
    return fig
