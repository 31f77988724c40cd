"""Course figures: filmstrip, top-down gripper paths, grouped success bars, loss curves."""

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest
from matplotlib.figure import Figure

from steerlab.viz import (
    PlotFigure,
    bar_chart_with_errors,
    frame_grid,
    loss_curves,
    plot_gripper_paths,
)

RESULTS = {
    "task only": {"in-distribution": (0.8, 0.05), "motion": (0.3, 0.07), "spatial": (0.4, 0.06)},
    "oracle": {"in-distribution": (0.9, 0.04), "motion": (0.7, 0.07), "semantic": (0.5, 0.1)},
}


def frames(n, seed=0):
    rng = np.random.default_rng(seed)
    return [rng.integers(0, 256, (32, 32, 3), dtype=np.uint8) for _ in range(n)]


def test_frame_grid_lays_out_every_frame():
    images = frames(10)
    fig = frame_grid(images, titles=[f"t={i}" for i in range(10)], ncols=4)
    shown = [ax for ax in fig.axes if ax.images]
    assert len(fig.axes) == 12 and len(shown) == 10
    assert shown[3].get_title() == "t=3"
    np.testing.assert_array_equal(shown[9].images[0].get_array(), images[9])
    assert fig._repr_png_().startswith(b"\x89PNG")
    with pytest.raises(ValueError, match="titles"):
        frame_grid(images, titles=["one"])
    with pytest.raises(ValueError, match=r"images\[1\]"):
        frame_grid([images[0], np.zeros((4, 4))])
    with pytest.raises(ValueError, match="nothing"):
        frame_grid([])


def test_gripper_paths_are_drawn_top_down():
    states = np.zeros((5, 7))
    states[:, 0] = np.linspace(0.2, 0.4, 5)  # forward
    states[:, 1] = np.linspace(0.0, 0.1, 5)  # to the left
    fig = plot_gripper_paths([states, [[0.3, -0.1], [0.3, -0.2]]], labels=["reach", "slide"])
    (ax,) = fig.axes
    lines = [ln for ln in ax.get_lines() if ln.get_label() in ("reach", "slide")]
    np.testing.assert_allclose(lines[0].get_xdata(), states[:, 1])  # horizontal axis is y
    np.testing.assert_allclose(lines[0].get_ydata(), states[:, 0])
    assert ax.xaxis_inverted()  # +y, the robot's left, on the left of the page
    own = Figure().subplots()
    assert plot_gripper_paths([states], ax=own) is own.figure
    with pytest.raises(ValueError, match=r"paths_xy\[0\]"):
        plot_gripper_paths([np.zeros((3, 1))])
    with pytest.raises(ValueError, match="labels"):
        plot_gripper_paths([states], labels=["a", "b"])


def test_bar_chart_groups_bars_by_split_with_errors_and_paper_marks():
    paper = {"oracle": {"motion": 0.75}, "task only": {"spatial": 0.35}}
    fig = bar_chart_with_errors(RESULTS, title="oracle steering", paper=paper)
    (ax,) = fig.axes
    bars = ax.patches
    assert len(bars) == 6  # one per (method, split) measured
    assert sorted(round(b.get_height(), 3) for b in bars) == [0.3, 0.4, 0.5, 0.7, 0.8, 0.9]
    assert [t.get_text() for t in ax.get_xticklabels()] == [
        "in-distribution",
        "motion",
        "spatial",
        "semantic",
    ]
    oracle_motion = next(b for b in bars if b.get_height() == pytest.approx(0.7))
    paper_marks = [
        c for c in ax.collections if type(c).__name__ == "PathCollection"
    ]  # scatter, not error bars
    assert len(paper_marks) == 2
    offsets = np.concatenate([c.get_offsets() for c in paper_marks])
    bar_x = oracle_motion.get_x() + oracle_motion.get_width() / 2
    assert any(np.allclose(o, [bar_x, 0.75]) for o in offsets)
    whiskers = [ln for c in ax.containers if hasattr(c, "lines") and c.lines for ln in c.lines[2]]
    assert len(whiskers) == 2  # one error-bar collection per method
    segs = np.concatenate([w.get_segments() for w in whiskers])
    assert any(np.allclose(s[:, 1], [0.63, 0.77]) for s in segs)  # 0.7 ± 0.07
    assert ax.get_ylim() == pytest.approx((0, 1.05)) and ax.get_title() == "oracle steering"


@pytest.mark.parametrize(
    "results, paper, match",
    [
        ({}, None, "non-empty"),
        ({"a": {"x": (0.5, -0.1)}}, None, r"results\['a'\]\['x'\]"),
        ({"a": {"x": 0.5}}, None, "mean, sem"),
        ({"a": {"x": (0.5, 0.1)}}, {"a": {"y": 0.4}}, r"paper\['a'\]\['y'\]"),
        ({"a": {"x": (0.5, 0.1)}}, {"b": {"x": 0.4}}, r"paper\['b'\]"),
    ],
)
def test_bar_chart_rejects_malformed_results(results, paper, match):
    with pytest.raises(ValueError, match=match):
        bar_chart_with_errors(results, paper=paper)


def test_loss_curves_accept_series_and_records():
    fig = loss_curves({"train": [1.0, 0.5, 0.25], "val": [1.2, 0.7, 0.4]}, log=True)
    (ax,) = fig.axes
    assert [ln.get_label() for ln in ax.get_lines()] == ["train", "val"]
    assert ax.get_yscale() == "log"
    np.testing.assert_allclose(ax.get_lines()[1].get_ydata(), [1.2, 0.7, 0.4])
    records = [{"epoch": e, "train_loss": 1 / (e + 1), "lr": 0.001} for e in range(0, 10, 2)]
    fig = loss_curves(records, keys=["train_loss"])
    (line,) = fig.axes[0].get_lines()
    np.testing.assert_allclose(line.get_xdata(), [0, 2, 4, 6, 8])
    assert fig.axes[0].get_xlabel() == "epoch" and isinstance(fig, PlotFigure)
    with pytest.raises(ValueError, match="not in history"):
        loss_curves(records, keys=["val_loss"])
    with pytest.raises(ValueError, match="log"):
        loss_curves({"a": [1.0, 0.0]}, log=True)
    with pytest.raises(ValueError, match=r"history\[1\]\['x'\]"):
        loss_curves([{"x": 1.0}, {"x": "nan?"}])
    with pytest.raises(ValueError, match="history"):
        loss_curves(42)
