"""mvpose: markerless multi-camera 3D human pose estimation, every intermediate recorded in Rerun."""

__version__ = "0.1.0"
