"""Camera-frame overlays: points, boxes, gripper traces and motion arrows in command pixel
coordinates.

Inputs use the command convention (`steerlab.conventions`): integers 0..255 written ``[x, y]``
(column from the left, row from the top) whatever the image size. Pixel ``p`` covers image
columns ``[p W/256, (p+1) W/256)``; marks go to its centre. Each overlay exists twice: as a
matplotlib helper drawing on an ``Axes`` that shows the image (``draw_*``) and inside
`annotate`, which returns a new uint8 image drawn with PIL (for widgets).
"""

from __future__ import annotations

import numpy as np
from matplotlib.patches import Rectangle
from PIL import Image, ImageDraw, ImageFont

from steerlab.conventions import COORD_MAX, frame_to_image

#: overlay colours, cycled per item (tab10)
PALETTE = [
    "#1f77b4",
    "#ff7f0e",
    "#2ca02c",
    "#d62728",
    "#9467bd",
    "#8c564b",
    "#e377c2",
    "#7f7f7f",
    "#bcbd22",
    "#17becf",
]
TRACE_COLOR = "#ff00ff"
MOTION_COLOR = "#00e5ff"


# ----- coordinates -----------------------------------------------------------------------


def check_image(image, name: str = "image") -> np.ndarray:
    """``image`` as a uint8 H x W x 3 array, or a ValueError naming ``name``."""
    arr = np.asarray(image)
    if arr.dtype != np.uint8 or arr.ndim != 3 or arr.shape[2] != 3 or min(arr.shape[:2]) == 0:
        raise ValueError(f"{name}: expected a uint8 H x W x 3 array, got {arr.dtype} {arr.shape}")
    return arr


def command_points(points, name: str = "points") -> np.ndarray:
    """``points`` as an (N, 2) array of command pixels (a single ``[x, y]`` gives N = 1)."""
    arr = np.asarray(points, dtype=float)
    if arr.ndim == 1 and arr.shape == (2,):
        arr = arr[None]
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{name}: expected [x, y] pairs, got shape {arr.shape}")
    bad = np.flatnonzero(~np.all(np.isfinite(arr) & (arr >= 0) & (arr <= COORD_MAX), axis=1))
    if bad.size:
        raise ValueError(
            f"{name}[{bad[0]}] = {arr[bad[0]].tolist()}: coordinates must lie in 0..{COORD_MAX}"
        )
    return arr


def to_image_coords(points, image_shape, name: str = "points") -> np.ndarray:
    """Command pixels (N, 2) to image pixel-centre coordinates (N, 2) for an image of
    ``image_shape`` (H, W, ...).

    The result is in the frame matplotlib's ``imshow`` and PIL use: pixel ``i`` is centred on ``i``.
    """
    pts = command_points(points, name)
    height, width = image_shape[:2]
    return frame_to_image(pts + 0.5, np.array([width, height])) - 0.5


def _box_coords(boxes, image_shape, name: str = "boxes") -> tuple[int, np.ndarray, np.ndarray]:
    """(box count, indices of visible boxes, their image-frame edges ``[left, top, right, bottom]``
    (K, 4)).

    Boxes holding -1 (the episode schema's "not visible") are skipped.
    """
    arr = np.asarray(boxes, dtype=float)
    if arr.ndim == 1:
        arr = arr.reshape(-1, 4) if arr.size in (0, 4) else arr[None]
    if arr.ndim != 2 or arr.shape[1] != 4:
        raise ValueError(f"{name}: expected rows [x0, y0, x1, y1], got shape {np.shape(boxes)}")
    kept = np.flatnonzero(~np.any(arr == -1, axis=1))
    corners = arr[kept]
    command_points(corners.reshape(-1, 2), name)
    flipped = np.flatnonzero((corners[:, 2] < corners[:, 0]) | (corners[:, 3] < corners[:, 1]))
    if flipped.size:
        raise ValueError(
            f"{name}[{kept[flipped[0]]}] = {corners[flipped[0]].tolist()}: want x0 <= x1 and y0 "
            "<= y1"
        )
    height, width = image_shape[:2]
    edges = frame_to_image(corners + [0, 0, 1, 1], np.array([width, height, width, height]))
    return len(arr), kept, edges - 0.5


def _labels(labels, count: int, name: str) -> list[str | None]:
    if labels is None:
        return [None] * count
    labels = list(labels)
    if len(labels) != count:
        raise ValueError(f"{name}: {len(labels)} labels for {count} items")
    return [None if s is None else str(s) for s in labels]


def _shape_of(ax, image_shape):
    if image_shape is not None:
        return tuple(image_shape)
    if not ax.images:
        raise ValueError(
            "image_shape: the axes show no image; imshow the frame first or pass image_shape=(H, W)"
        )
    return ax.images[-1].get_array().shape


# ----- matplotlib ------------------------------------------------------------------------


def draw_points(ax, points, labels=None, image_shape=None, colors=None, size: float = 60.0) -> list:
    """Mark command pixels on ``ax`` (which shows the frame) with rings and optional text labels;
    returns the artists."""
    xy = to_image_coords(points, _shape_of(ax, image_shape))
    labels = _labels(labels, len(xy), "labels")
    artists = []
    for i, ((x, y), label) in enumerate(zip(xy, labels)):
        color = colors[i % len(colors)] if colors else PALETTE[i % len(PALETTE)]
        artists.append(
            ax.scatter(
                [x], [y], s=size, facecolors="none", edgecolors=color, linewidths=2, zorder=3
            )
        )
        artists.append(ax.scatter([x], [y], s=size / 8, color=color, zorder=3))
        if label:
            artists.append(
                ax.annotate(
                    label,
                    (x, y),
                    xytext=(6, -6),
                    textcoords="offset points",
                    fontsize=8,
                    color="black",
                    bbox=dict(boxstyle="round,pad=0.2", fc=color, alpha=0.8, lw=0),
                )
            )
    return artists


def draw_trace(ax, trace, image_shape=None, color: str = TRACE_COLOR, width: float = 2.0) -> list:
    """Draw a gripper trace (command pixels, in order) as a polyline with an arrowhead on each
    segment."""
    xy = to_image_coords(trace, _shape_of(ax, image_shape), "trace")
    artists = [ax.scatter(xy[:1, 0], xy[:1, 1], s=30, color=color, zorder=3)]
    for p, q in zip(xy[:-1], xy[1:]):
        if np.allclose(p, q):
            continue
        artists.append(
            ax.annotate(
                "",
                xy=q,
                xytext=p,
                arrowprops=dict(
                    arrowstyle="-|>", color=color, lw=width, shrinkA=0, shrinkB=0, mutation_scale=12
                ),
            )
        )
    return artists


def draw_boxes(ax, boxes, labels=None, image_shape=None, colors=None, width: float = 1.5) -> list:
    """Outline boxes ``[x0, y0, x1, y1]`` (command pixels, inclusive; rows with -1 are skipped as
    not visible)."""
    count, kept, edges = _box_coords(boxes, _shape_of(ax, image_shape))
    labels = _labels(labels, count, "labels")
    artists = []
    for i, (left, top, right, bottom) in zip(kept, edges):
        color = colors[i % len(colors)] if colors else PALETTE[i % len(PALETTE)]
        rect = Rectangle(
            (left, top),
            right - left,
            bottom - top,
            fill=False,
            edgecolor=color,
            linewidth=width,
            zorder=3,
        )
        artists.append(ax.add_patch(rect))
        if labels[i]:
            artists.append(
                ax.text(
                    left,
                    top,
                    labels[i],
                    fontsize=7,
                    va="bottom",
                    color="black",
                    bbox=dict(boxstyle="square,pad=0.1", fc=color, alpha=0.8, lw=0),
                )
            )
    return artists


def draw_motion(
    ax, start, end, label: str | None = None, image_shape=None, color: str = MOTION_COLOR
) -> list:
    """A bold arrow from ``start`` to ``end`` (command pixels), e.g. an atomic motion, with an
    optional label."""
    (p, q) = to_image_coords([start, end], _shape_of(ax, image_shape), "motion")
    artists = [
        ax.annotate(
            "",
            xy=q,
            xytext=p,
            arrowprops=dict(
                arrowstyle="simple", color=color, alpha=0.9, shrinkA=0, shrinkB=0, mutation_scale=18
            ),
        )
    ]
    if label:
        artists.append(
            ax.annotate(
                label,
                p,
                xytext=(0, 8),
                textcoords="offset points",
                ha="center",
                fontsize=8,
                bbox=dict(boxstyle="round,pad=0.2", fc=color, alpha=0.8, lw=0),
            )
        )
    return artists


# ----- pure numpy (PIL) ------------------------------------------------------------------


def upscale(image, size) -> np.ndarray:
    """Nearest-neighbour resize: ``size`` is the longer side in pixels (aspect kept) or ``(height,
    width)``."""
    arr = check_image(image)
    height, width = arr.shape[:2]
    if np.ndim(size) == 0:
        if int(size) <= 0:
            raise ValueError(f"size {size}: must be a positive number of pixels")
        factor = int(size) / max(height, width)
        out_h, out_w = max(1, round(height * factor)), max(1, round(width * factor))
    else:
        out_h, out_w = (int(s) for s in size)
        if out_h <= 0 or out_w <= 0:
            raise ValueError(f"size {tuple(size)}: (height, width) must be positive")
    return np.asarray(Image.fromarray(arr).resize((out_w, out_h), Image.NEAREST))


def _font(px: int):
    return ImageFont.load_default(size=max(8, px))


def _rgb(color: str) -> tuple[int, int, int]:
    color = color.lstrip("#")
    return tuple(int(color[i : i + 2], 16) for i in (0, 2, 4))


def _text(draw: ImageDraw.ImageDraw, xy, text: str, fill, font) -> None:
    x0, y0, x1, y1 = draw.textbbox(xy, text, font=font)
    draw.rectangle([x0 - 1, y0 - 1, x1 + 1, y1 + 1], fill=fill)
    draw.text(xy, text, fill=(0, 0, 0), font=font)


def _arrow(draw: ImageDraw.ImageDraw, p, q, fill, width: int, head: float) -> None:
    d = np.asarray(q, float) - np.asarray(p, float)
    length = float(np.hypot(*d))
    if length < 1e-9:
        return
    d /= length
    n = np.array([-d[1], d[0]])
    base = np.asarray(q) - min(head, length) * d
    draw.line([tuple(p), tuple(base)], fill=fill, width=width)
    draw.polygon([tuple(q), tuple(base + 0.5 * head * n), tuple(base - 0.5 * head * n)], fill=fill)


def annotate(
    image,
    points=None,
    labels=None,
    trace=None,
    boxes=None,
    box_labels=None,
    motions=None,
    size=None,
) -> np.ndarray:
    """A copy of ``image`` (uint8 H x W x 3) with overlays drawn in; command pixel coordinates
    throughout.

    ``points`` (N, 2) with optional ``labels``; ``trace`` (M, 2) drawn as arrows in order;
    ``boxes`` (K, 4) with optional ``box_labels``; ``motions`` a list of ``(start, end, label)``.
    ``size`` first upscales the frame (see `upscale`) so marks stay crisp on 128 x 128 images.
    """
    arr = check_image(image)
    for given, needs, what in ((labels, points, "labels"), (box_labels, boxes, "box_labels")):
        if given is not None and needs is None:
            raise ValueError(f"{what} given without the items they name")
    if size is not None:
        arr = upscale(arr, size)
    canvas = Image.fromarray(arr.copy())
    draw = ImageDraw.Draw(canvas)
    shape = arr.shape
    unit = max(1, round(max(shape[:2]) / 128))  # line width and mark size grow with the image
    font = _font(6 * unit + 4)
    if boxes is not None:
        count, kept, edges = _box_coords(boxes, shape)
        names = _labels(box_labels, count, "box_labels")
        # PIL outlines pixels inclusively: the first and last covered pixel of each side
        inner = np.round(edges + [0.5, 0.5, -0.5, -0.5])
        inner[:, 2:] = np.maximum(inner[:, 2:], inner[:, :2])
        for i, (left, top, right, bottom) in zip(kept, inner):
            color = _rgb(PALETTE[i % len(PALETTE)])
            draw.rectangle([left, top, right, bottom], outline=color, width=unit)
            if names[i]:
                _text(draw, (left, max(0, top - (8 * unit + 4))), names[i], color, font)
    if trace is not None:
        xy = to_image_coords(trace, shape, "trace")
        fill = _rgb(TRACE_COLOR)
        r = 1.5 * unit
        draw.ellipse([xy[0, 0] - r, xy[0, 1] - r, xy[0, 0] + r, xy[0, 1] + r], fill=fill)
        for p, q in zip(xy[:-1], xy[1:]):
            _arrow(draw, p, q, fill, width=unit, head=4 * unit + 2)
    for k, motion in enumerate(motions or []):
        if len(motion) != 3:
            raise ValueError(f"motions[{k}]: expected (start, end, label), got {motion!r}")
        start, end, label = motion
        p, q = to_image_coords([start, end], shape, f"motions[{k}]")
        fill = _rgb(MOTION_COLOR)
        _arrow(draw, p, q, fill, width=2 * unit, head=6 * unit + 2)
        if label:
            _text(draw, (p[0] + 2 * unit, p[1] + 2 * unit), str(label), fill, font)
    if points is not None:
        xy = to_image_coords(points, shape)
        names = _labels(labels, len(xy), "labels")
        r = 3 * unit + 1
        for i, ((x, y), name) in enumerate(zip(xy, names)):
            color = _rgb(PALETTE[i % len(PALETTE)])
            draw.ellipse([x - r, y - r, x + r, y + r], outline=color, width=unit)
            draw.point((round(x), round(y)), fill=color)
            if name:
                _text(draw, (x + r + 1, y + r + 1), name, color, font)
    return np.asarray(canvas)
