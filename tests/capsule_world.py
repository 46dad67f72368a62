"""A capsule world for the fitting tests: three cameras on a 4 m ring round a known pose, and
the oracle features of its rendered capsules (mvpose.fit.oracle)."""
from __future__ import annotations

import numpy as np

from mvpose.cameras import Camera, Rig
from mvpose.fit.oracle import oracle_features, render_capsules
from mvpose.skeleton import standing_params


def ring_rig(height: float, size: tuple[int, int]) -> Rig:
    """Cameras c0-c2 at 0, 2.1 and 4.2 rad on a 4 m circle, ``height`` m up, aimed at (0, 0, 0.9)."""
    cams = []
    for k, ang in enumerate([0.0, 2.1, 4.2]):
        pos = [4 * np.sin(ang), 4 * np.cos(ang), height]
        cams.append(Camera.look_at(f"c{k}", pos, [0, 0, 0.9], f=500, size=size))
    return Rig(tuple(cams))


def walking_pose(sk) -> np.ndarray:
    """Turned 0.3 rad, the legs apart and bent, the arms away from the body."""
    p = standing_params(sk, yaw=0.3)
    p[6], p[9], p[10], p[13] = 0.4, -0.5, -0.3, -0.2
    p[19], p[20], p[22], p[25], p[26], p[28] = 0.5, 0.6, 0.6, -0.4, -0.6, 0.3
    return p


def oracle_views(joints: np.ndarray, rig: Rig) -> list:
    """Each camera's oracle ViewFeatures of the capsule body at ``joints``."""
    return [oracle_features(*render_capsules(joints, c), c.name, c.project(joints)) for c in rig]
