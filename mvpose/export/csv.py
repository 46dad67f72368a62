"""Long-form CSV of joints: header ``frame,joint,x,y,z``, one row per frame and joint, metres,
world frame (Z up). The same layout as the ground truth's ``ground_truth/joints.csv``."""
from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np

from ..io.atomic import write_text
from ..skeleton import JOINTS


def _as_frames(joints) -> np.ndarray:
    J = np.asarray(joints, float)
    if J.ndim == 2:
        J = J[None]
    if J.ndim != 3 or J.shape[1:] != (len(JOINTS), 3):
        raise ValueError(f"expected joints of shape (T, {len(JOINTS)}, 3), got {J.shape}")
    return J


def csv_text(joints, frames=None) -> str:
    """Long CSV text: header ``frame,joint,x,y,z``, one row per frame and joint (metres).

    joints: (T, 15, 3) metres. frames: (T,) frame numbers (default 0..T-1).
    """
    J = _as_frames(joints)
    fr = np.arange(J.shape[0]) if frames is None else np.asarray(frames, int)
    out = io.StringIO()
    out.write("frame,joint,x,y,z\n")
    for t, f in enumerate(fr):
        for k, name in enumerate(JOINTS):
            x, y, z = J[t, k]
            out.write(f"{int(f)},{name},{x:.6f},{y:.6f},{z:.6f}\n")
    return out.getvalue()


def write_csv(path: str | os.PathLike, joints, frames=None) -> None:
    """Write :func:`csv_text` to ``path`` atomically."""
    write_text(path, csv_text(joints, frames))


def read_csv(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read a long joints CSV: returns (frames (T,), joints (T, 15, 3) metres; NaN if missing).

    The same reader as the ground truth's (:func:`mvpose.io.footage.read_joints_csv`).
    """
    from ..io.footage import read_joints_csv

    frames, J = read_joints_csv(Path(path))
    return np.asarray(frames), J
