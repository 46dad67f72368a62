"""The synthetic multi-camera studio: mocap-driven volumetric body, blue studio, exact ground truth.

Modules: :mod:`.bvh` (BVH reader, forward kinematics), :mod:`.mocap` (BVH -> 15 mvpose joints),
:mod:`.rig` (the camera circle), :mod:`.render` (analytic ray casting), :mod:`.sequence`
(options, sequences, writing a data folder).
"""
from .bvh import Motion, forward_kinematics, load_bvh
from .mocap import default_motion_path, joints_from_bvh, load_walk
from .render import Appearance, Rendered, background_plate, body_primitives, render_view
from .rig import DEFAULT_CAMERAS, studio_rig
from .sequence import SynthOptions, SyntheticSequence, default_sequence, read_joints_csv, write_sequence

__all__ = [
    "Motion", "load_bvh", "forward_kinematics", "default_motion_path", "joints_from_bvh", "load_walk",
    "Appearance", "Rendered", "render_view", "background_plate", "body_primitives",
    "DEFAULT_CAMERAS", "studio_rig",
    "SynthOptions", "SyntheticSequence", "default_sequence", "write_sequence", "read_joints_csv",
]
