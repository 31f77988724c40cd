"""Pictures of the sim and its data: the meshcat 3-D viewer, camera-frame overlays and matplotlib plots."""

from steerlab.viz.meshcat_view import MeshcatViewer, Recording, close_all

__all__ = ["MeshcatViewer", "Recording", "close_all"]
