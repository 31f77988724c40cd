"""Overlays on camera frames: command-pixel scaling, PIL annotation, matplotlib helpers,
upscaling."""

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from matplotlib.figure import Figure

from steerlab.viz import (
    annotate,
    draw_boxes,
    draw_motion,
    draw_points,
    draw_trace,
    to_image_coords,
    upscale,
)
from steerlab.viz.overlays import PALETTE, _rgb


def black(h=128, w=128):
    return np.zeros((h, w, 3), np.uint8)


def changed(before, after):
    return np.any(before != after, axis=2)


@given(st.integers(0, 255), st.integers(0, 255), st.integers(16, 640), st.integers(16, 640))
def test_image_coords_invert_the_command_convention(px, py, width, height):
    """DESIGN: pixel = floor(u * 256 / W) for image column u; marks land inside that pixel's
    span."""
    ((x, y),) = to_image_coords([px, py], (height, width))
    u, v = x + 0.5, y + 0.5  # pixel-centre frame back to continuous image coordinates
    assert int(np.floor(u * 256 / width)) == px and int(np.floor(v * 256 / height)) == py


def test_image_coords_on_common_sizes():
    np.testing.assert_allclose(
        to_image_coords([[0, 0], [255, 128]], (256, 256)), [[0, 0], [255, 128]]
    )
    np.testing.assert_allclose(
        to_image_coords([[0, 0], [255, 255]], (128, 128)), [[-0.25, -0.25], [127.25, 127.25]]
    )
    np.testing.assert_allclose(to_image_coords([128, 64], (480, 640)), [[320.75, 120.4375]])


@pytest.mark.parametrize(
    "bad, match",
    [
        ([256, 3], r"points\[0\].*0\.\.255"),
        ([[1, 2], [3, -1]], r"points\[1\]"),
        ([[1, 2, 3]], "pairs"),
        ([np.nan, 4], r"points\[0\]"),
    ],
)
def test_bad_coordinates_name_the_offender(bad, match):
    with pytest.raises(ValueError, match=match):
        annotate(black(), points=bad)


def test_bad_images_and_label_counts_raise():
    with pytest.raises(ValueError, match="uint8"):
        annotate(np.zeros((8, 8, 3), np.float32))
    with pytest.raises(ValueError, match="labels"):
        annotate(black(), points=[[1, 1], [2, 2]], labels=["one"])
    with pytest.raises(ValueError, match="labels given without"):
        annotate(black(), labels=["one"])
    with pytest.raises(ValueError, match=r"boxes\[0\].*x0 <= x1"):
        annotate(black(), boxes=[[50, 10, 40, 20]])
    with pytest.raises(ValueError, match="rows"):
        annotate(black(), boxes=[1, 2, 3])
    with pytest.raises(ValueError, match=r"motions\[0\]"):
        annotate(black(), motions=[([1, 1], [2, 2])])


def test_annotate_points_land_where_the_command_says():
    img = black()
    out = annotate(img, points=[[100, 60]])
    assert out is not img and not img.any()  # the input is untouched
    rows, cols = np.nonzero(changed(img, out))
    assert abs(cols.mean() - 50) < 1 and abs(rows.mean() - 30) < 1
    assert max(np.ptp(rows), np.ptp(cols)) <= 10
    assert tuple(out[30, 50]) == _rgb(PALETTE[0])


def test_annotate_boxes_outline_the_covered_pixels():
    img = black()
    out = annotate(
        img, boxes=[[140, 80, 179, 119], [-1, -1, -1, -1]]
    )  # second: not visible, skipped
    mask = changed(img, out)
    # command [140, 80, 179, 119] covers image columns 70..89 and rows 40..59 of a 128 x 128 frame
    assert (
        mask[40, 70:90].all()
        and mask[59, 70:90].all()
        and mask[40:60, 70].all()
        and mask[40:60, 89].all()
    )
    assert not mask[41:59, 71:89].any() and mask.sum() == 2 * 20 + 2 * 18


def test_annotate_trace_and_motion_follow_their_paths():
    img = black()
    trace = np.array([[20, 200], [120, 200], [120, 40]])
    out = annotate(img, trace=trace)
    rows, cols = np.nonzero(changed(img, out))
    pts = to_image_coords(trace, img.shape)

    def dist_to_segment(p, a, b):
        t = np.clip(np.dot(p - a, b - a) / np.dot(b - a, b - a), 0, 1)
        return np.linalg.norm(p - (a + t * (b - a)))

    dists = [
        min(dist_to_segment(np.array([c, r]), a, b) for a, b in zip(pts[:-1], pts[1:]))
        for r, c in zip(rows, cols)
    ]
    assert max(dists) <= 4.0 and len(rows) > 100
    mask = changed(img, out)
    assert mask[99:101, 35].any() and mask[40, 59:61].any()  # on each leg
    moved = annotate(img, motions=[([60, 60], [120, 60], "move left")])
    assert changed(img, moved)[29:31, 45].any()


def test_annotate_upscales_first_and_scales_marks():
    out = annotate(black(), points=[[100, 60]], labels=["carrot"], size=512)
    assert out.shape == (512, 512, 3)
    centre = out[120:122, 200:202].reshape(
        -1, 3
    )  # command pixel [100, 60] spans these 2 x 2 pixels at 512 px
    assert any(tuple(c) == _rgb(PALETTE[0]) for c in centre)
    assert (
        changed(black(512, 512), out).sum()
        > 4 * changed(black(), annotate(black(), points=[[100, 60]])).sum()
    )


def test_upscale_is_nearest_neighbour():
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (128, 96, 3), dtype=np.uint8)
    big = upscale(img, 256)
    assert big.shape == (256, 192, 3)
    np.testing.assert_array_equal(big, img.repeat(2, 0).repeat(2, 1))
    assert upscale(img, (64, 64)).shape == (64, 64, 3)
    with pytest.raises(ValueError, match="size"):
        upscale(img, 0)


def test_matplotlib_helpers_use_the_shown_image_size():
    fig = Figure()
    ax = fig.subplots()
    with pytest.raises(ValueError, match="image_shape"):
        draw_points(ax, [[10, 10]])
    ax.imshow(black(128, 128))
    artists = draw_points(ax, [[100, 60], [0, 255]], labels=["carrot", None])
    np.testing.assert_allclose(artists[0].get_offsets(), [[49.75, 29.75]])
    assert sum(a.__class__.__name__ == "Annotation" for a in artists) == 1
    (rect,) = draw_boxes(ax, [[140, 80, 179, 119], [-1, -1, -1, -1]])
    assert (rect.get_x(), rect.get_y(), rect.get_width(), rect.get_height()) == pytest.approx(
        (69.5, 39.5, 20, 20)
    )
    arrows = draw_trace(ax, [[0, 0], [0, 0], [100, 100], [200, 100]])
    assert len(arrows) == 1 + 2  # start dot plus one arrow per non-empty segment
    assert len(draw_motion(ax, [10, 10], [50, 10], "move left")) == 2
    ax2 = Figure().subplots()
    (rect,) = draw_boxes(ax2, [0, 0, 255, 255], image_shape=(480, 640))
    assert (rect.get_width(), rect.get_height()) == pytest.approx((640, 480))
