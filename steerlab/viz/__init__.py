"""Pictures of the sim and its data: the meshcat 3-D viewer, camera-frame overlays and matplotlib
plots."""

from steerlab.viz.meshcat_view import MeshcatViewer, Recording, close_all
from steerlab.viz.overlays import (
    annotate,
    draw_boxes,
    draw_motion,
    draw_points,
    draw_trace,
    to_image_coords,
    upscale,
)
from steerlab.viz.plots import (
    PlotFigure,
    bar_chart_with_errors,
    frame_grid,
    loss_curves,
    plot_gripper_paths,
    rate_heatmap,
)

__all__ = [
    "MeshcatViewer",
    "Recording",
    "close_all",
    "annotate",
    "draw_boxes",
    "draw_motion",
    "draw_points",
    "draw_trace",
    "to_image_coords",
    "upscale",
    "PlotFigure",
    "bar_chart_with_errors",
    "frame_grid",
    "loss_curves",
    "plot_gripper_paths",
    "rate_heatmap",
]
